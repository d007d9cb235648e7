"""Async jobs: a batch or matrix accepted at once (202), run unit by unit, fetched later (docs/fleet.md).

:class:`JobService` is what the routes call: it keeps the records in a job
store (:mod:`service.jobstores`) and hands the units to a scheduler.  Without
a broker, :class:`LocalScheduler` runs them as an asyncio task on the
in-process pool (:func:`service.execution.local.run_units`), the records in a
:class:`~service.jobstores.MemoryJobStore`; with one, :class:`QueueScheduler`
puts them on the queue (:mod:`service.execution.queue`) for
``downwind-worker``s, the records in a :class:`~service.jobstores.RedisJobStore`.
"""

from __future__ import annotations

import asyncio
import functools
import logging
from collections.abc import Awaitable, Callable, Sequence
from typing import Any, Literal, Protocol

from pydantic import BaseModel, Field
from redis.exceptions import RedisError

from service.auth import ANYONE, PUBLIC, Caller
from service.errors import ApiError, unavailable
from service.execution.local import run_units
from service.execution.pool import PlannerPool
from service.execution.runner import assemble
from service.execution.tasks import BatchItemUnit, MatrixRowUnit, unit_weight
from service.jobstores import (
    DONE,
    FINISHED,
    JOB_ID,
    QUEUED,
    JobStore,
    MemoryJobStore,
    RedisJobStore,
    corrupt_record,
    new_job_id,
)
from service.settings import Settings
from service.terrains import TerrainService

log = logging.getLogger("service.jobs")

Units = Sequence[BatchItemUnit | MatrixRowUnit]


def _owner(record: dict[str, Any]) -> str:
    context = record.get("context")
    return context.get("tenant", PUBLIC) if isinstance(context, dict) else PUBLIC


def not_found(job_id: str, ttl_s: int) -> ApiError:
    return ApiError(
        "job_not_found",
        f"no job {job_id}: it never existed, or it finished more than {ttl_s} s ago (DOWNWIND_JOB_TTL_S)",
        job_id=job_id,
    )


# ------------------------------------------------------------------------------------------- schemas


class JobProgress(BaseModel):
    done: int = Field(description="Work done: pairs of a matrix, items of a batch.")
    total: int = Field(description="All the work of the job, in the same units.")


class JobAccepted(BaseModel):
    """The 202 answer of an async batch or matrix."""

    job_id: str = Field(description="`j_` + 24 hex digits; `GET /v1/jobs/{job_id}` follows it.")
    kind: Literal["batch", "matrix"]
    state: Literal["queued", "running", "done", "failed", "cancelled"]
    progress: JobProgress


class JobOut(JobAccepted):
    """A job: its state, its progress and, once done, its result."""

    created_at: str = Field(description="When it was accepted, ISO-8601 UTC.")
    updated_at: str = Field(description="Its last change, ISO-8601 UTC.")
    result: dict[str, Any] | None = Field(
        None, description="The body the synchronous call returns, once `state` is `done`."
    )
    error: dict[str, Any] | None = Field(None, description="A problem object, when `state` is `failed`.")


# ------------------------------------------------------------------------------------------ schedulers


class Scheduler(Protocol):
    """Who runs a job's units once its record exists."""

    mode: str

    async def admit(self, context: dict[str, Any]) -> None:
        """Check, before the record exists, that the units will find what they need."""
        ...

    async def schedule(self, job_id: str, context: dict[str, Any], units: Units) -> None:
        """Start the units (raise :class:`ApiError` 503 if they cannot be handed over)."""
        ...

    async def ping(self) -> str: ...

    async def durability_warning(self) -> str | None: ...

    async def close(self) -> None: ...


class LocalScheduler:
    """A job as an asyncio task over the in-process pool (a restart loses the jobs in flight)."""

    mode = "local"

    def __init__(
        self,
        store: MemoryJobStore,
        pool: PlannerPool,
        terrains: TerrainService,
        keep_plan: Callable[..., Awaitable[None]],
        settings: Settings,
    ) -> None:
        self._store, self._pool, self._terrains, self._keep_plan = store, pool, terrains, keep_plan
        self._settings = settings
        self._tasks: set[asyncio.Task] = set()

    async def admit(self, context: dict[str, Any]) -> None:
        return None  # the pool's processes get the terrain from this process

    async def schedule(self, job_id: str, context: dict[str, Any], units: Units) -> None:
        task = asyncio.get_running_loop().create_task(self._run(job_id, context, units))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _run(self, job_id: str, context: dict[str, Any], units: Units) -> None:
        s, store = self._settings, self._store

        def cancelled() -> bool:
            record = store.get(job_id)
            return record is None or record["state"] in FINISHED

        async def on_result(index: int, result: dict[str, Any]) -> None:
            store.record(job_id, index, result, unit_weight(units[index]), s.job_ttl_s)

        try:
            if store.start(job_id) in FINISHED:
                return
            await run_units(
                self._pool,
                self._terrains,
                functools.partial(self._keep_plan, tenant=context.get("tenant", PUBLIC)),
                context["terrain_id"],
                units,
                on_result=on_result,
                is_cancelled=cancelled,
                wait_when_busy=True,
                retry_after_s=s.retry_after_s,
            )
        except asyncio.CancelledError:
            raise
        except ApiError as exc:
            store.fail(job_id, exc.body(), s.job_ttl_s)
        except Exception:  # a bug: the job says so instead of running forever
            log.exception("job %s failed", job_id)
            store.fail(job_id, ApiError("unavailable", "the job failed: submit it again").body(), s.job_ttl_s)

    async def ping(self) -> str:
        return "up"

    async def durability_warning(self) -> str | None:
        return None

    async def close(self) -> None:
        """Stop the jobs in flight (lost: the embedded mode keeps nothing)."""
        for task in list(self._tasks):
            task.cancel()
        if self._tasks:
            await asyncio.gather(*self._tasks, return_exceptions=True)


class QueueScheduler:
    """A job's units as messages on the broker, for ``downwind-worker``s."""

    mode = "dramatiq"

    def __init__(self, store: RedisJobStore, settings: Settings, terrains: TerrainService | None) -> None:
        from service.execution.queue import JobQueue  # dramatiq is imported only with a broker

        self._store, self._settings, self._terrains = store, settings, terrains
        self._queue = JobQueue(settings)

    async def admit(self, context: dict[str, Any]) -> None:
        terrain_id = context["terrain_id"]
        if self._terrains is not None and terrain_id is not None:
            # The workers read the terrain from the store: put it back if this process holds it and the
            # store lost it (evicted) or holds a corrupt value, so that an accepted job does not fail for it.
            local = await self._terrains.acquire(terrain_id)
            await self._terrains.ensure_stored(local, verify=True)

    async def schedule(self, job_id: str, context: dict[str, Any], units: Units) -> None:
        try:
            await asyncio.to_thread(self._queue.enqueue, job_id, len(units))
        except Exception as exc:  # the broker is down: no job was promised
            log.warning("job %s not enqueued: %s", job_id, exc)
            try:
                await asyncio.to_thread(self._store.delete, job_id)
            except (RedisError, OSError):
                pass
            raise unavailable("the job broker is down", self._settings.retry_after_s) from exc

    async def ping(self) -> str:
        """``up``, or ``down: ...`` when the broker's Redis does not answer."""
        try:
            await asyncio.to_thread(self._store.client.ping)
        except (RedisError, OSError) as exc:
            log.warning("readiness: the job broker does not answer: %s", exc)
            return "down: the job broker does not answer"
        return "up"

    async def durability_warning(self) -> str | None:
        """Why accepted jobs could be lost with the broker's Redis, or None: it must persist them
        (``appendonly yes``), since a queue, unlike the store's cache, may not forget."""
        try:
            config = await asyncio.to_thread(self._store.client.config_get, "appendonly")
        except (RedisError, OSError):
            return None  # down (ping says so), or CONFIG refused (a managed Redis): nothing to tell
        if str(config.get("appendonly", "")).lower() != "yes":
            return (
                "the job broker's Redis keeps no append-only file (appendonly is off): a restart of it "
                "loses every accepted job; run it with --appendonly yes"
            )
        return None

    async def close(self) -> None:
        self._queue.close()


def check_settings(settings: Settings) -> None:
    """Raise RuntimeError, saying what to set, for a broker without the Redis store."""
    if settings.broker_url and not settings.redis_url:
        raise RuntimeError(
            "DOWNWIND_BROKER_URL is set but DOWNWIND_REDIS_URL is not: the job workers load terrains "
            "from the Redis store and store their plans there, so set DOWNWIND_REDIS_URL as well"
        )


def local_jobs(
    pool: PlannerPool,
    terrains: TerrainService,
    keep_plan: Callable[..., Awaitable[None]],
    settings: Settings,
) -> JobService:
    """Jobs on the in-process pool, records in memory (no broker)."""
    store = MemoryJobStore()
    return JobService(
        store, settings, LocalScheduler(store, pool, terrains, keep_plan, settings), in_thread=False
    )


def broker_jobs(settings: Settings, terrains: TerrainService | None = None) -> JobService:
    """Jobs through the dramatiq broker at ``settings.broker_url``, run by ``downwind-worker``s."""
    if not settings.broker_url:
        raise RuntimeError("DOWNWIND_BROKER_URL is not set")
    check_settings(settings)
    store = RedisJobStore(settings.broker_url, settings.redis_timeout_s * 4)
    return JobService(store, settings, QueueScheduler(store, settings, terrains), in_thread=True)


def build_jobs(
    settings: Settings,
    pool: PlannerPool,
    terrains: TerrainService,
    keep_plan: Callable[..., Awaitable[None]],
) -> JobService:
    """By the settings: through the broker when one is configured, else on the local pool."""
    if settings.broker_url:
        return broker_jobs(settings, terrains)
    return local_jobs(pool, terrains, keep_plan, settings)


# ---------------------------------------------------------------------------------------- the service


class JobService:
    """Submit, follow and cancel jobs: the records in ``store``, the units run by ``scheduler``."""

    def __init__(self, store: JobStore, settings: Settings, scheduler: Scheduler, *, in_thread: bool) -> None:
        self.store = store
        self.scheduler = scheduler
        self._settings = settings
        self._in_thread = in_thread  # a blocking store (Redis) is called off the event loop

    @property
    def mode(self) -> str:
        return self.scheduler.mode

    async def _call(self, method: str, *args: Any) -> Any:
        fn = getattr(self.store, method)
        try:
            if self._in_thread:
                return await asyncio.to_thread(fn, *args)
            return fn(*args)
        except (RedisError, OSError) as exc:
            log.warning("the job store is down: %s", exc)
            raise unavailable("the job store is down", self._settings.retry_after_s) from exc

    async def ping(self) -> str:
        """``up``, or ``down: <reason>`` when the broker's Redis does not answer."""
        return await self.scheduler.ping()

    async def durability_warning(self) -> str | None:
        """Why accepted jobs could be lost, or None."""
        return await self.scheduler.durability_warning()

    async def submit(self, kind: str, context: dict[str, Any], units: Units) -> dict[str, Any]:
        """Accept a job: its record first, then its units go to the scheduler.  Returns the 202 body."""
        job_id = new_job_id()
        total = sum(unit_weight(u) for u in units)
        await self.scheduler.admit(context)
        await self._call("create", job_id, kind, context, list(units), total, self._settings.job_max_age_s)
        if units:
            await self.scheduler.schedule(job_id, context, units)
        return {
            "job_id": job_id,
            "kind": kind,
            "state": QUEUED if units else DONE,
            "progress": {"done": 0, "total": total},
        }

    async def get(self, job_id: str, caller: Caller = ANYONE) -> dict[str, Any]:
        """The job as ``GET /v1/jobs/{job_id}`` answers (404 ``job_not_found``, also for another
        tenant's job)."""
        record = await self._call("get", job_id) if JOB_ID.fullmatch(job_id) else None
        if record is None or not caller.owns(_owner(record)):
            raise not_found(job_id, self._settings.job_ttl_s)
        result = None
        if record["state"] == DONE:
            results = await self._call("results", job_id)
            results += [None] * (record["count"] - len(results))
            if any(r is None for r in results):  # cannot be, unless the results expired in between
                raise not_found(job_id, self._settings.job_ttl_s)
            try:
                result = await asyncio.to_thread(assemble, record["kind"], record["context"], results)
            except (KeyError, TypeError, ValueError, IndexError) as exc:  # results of the wrong shape
                record = corrupt_record(job_id, f"its results do not assemble ({type(exc).__name__}: {exc})")
        return {
            "job_id": job_id,
            "kind": record["kind"],
            "state": record["state"],
            "progress": {"done": record["done"], "total": record["total"]},
            "created_at": record["created_at"],
            "updated_at": record["updated_at"],
            "result": result,
            "error": record["error"],
        }

    async def cancel(self, job_id: str, caller: Caller = ANYONE) -> dict[str, Any]:
        """Cancel a queued or running job; a finished one is left as it is.  Returns the job."""
        await self.get(job_id, caller)  # 404 unless it is there and the caller's
        state = await self._call("cancel", job_id, self._settings.job_ttl_s)
        if state is None:
            raise not_found(job_id, self._settings.job_ttl_s)
        return await self.get(job_id, caller)

    async def close(self) -> None:
        """Stop local jobs and release connections."""
        await self.scheduler.close()
        self.store.close()
