"""Async jobs: a batch or matrix accepted at once (202), run unit by unit, fetched later (docs/fleet.md).

Scheduling: without a broker a job is an asyncio task over
:func:`run_units_locally` on the in-process pool, its record in a
:class:`~service.jobstores.MemoryJobStore`; with one, its units go to the
queue (:mod:`service.queue`) and its record lives in a
:class:`~service.jobstores.RedisJobStore`.  :class:`JobService` is what the
routes call.  The records and stores are :mod:`service.jobstores`'.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable
from typing import Any, Literal, Protocol, cast

from pydantic import BaseModel, Field
from redis.exceptions import RedisError

from service import units as work_units
from service import worker
from service.errors import ApiError, unavailable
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
from service.pool import Overloaded, PlannerPool, WorkerDied
from service.terrains import TerrainService

log = logging.getLogger("service.jobs")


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


# -------------------------------------------------------------------------------------------- stores


# ------------------------------------------------------------------------------------ local running


async def run_units_locally(
    pool,
    terrains,
    keep_plan: Callable[[str, bytes], Awaitable[None]],
    terrain_id: str | None,
    units: list[dict],
    *,
    on_result: Callable[[int, dict], Awaitable[None]] | None = None,
    is_cancelled: Callable[[], bool] = lambda: False,
    concurrency: int | None = None,
    wait_when_busy: bool = False,
    retry_after_s: int = 1,
) -> list[dict | None]:
    """Run ``units`` on the in-process pool, at most ``concurrency`` (default: the pool's size) at once.

    The terrain is acquired once (404 ``terrain_not_found``, 503 when the store
    is down).  Plan bodies the units return go to ``keep_plan``; ``on_result``
    is awaited with each unit's index and result as it comes.  Once
    ``is_cancelled()`` is true the units not yet started are skipped (their
    slot stays None).  A unit whose worker dies is run once more, then the call
    fails with 503 ``unavailable``.  When every worker is busy and the pool's
    queue is full, the call fails with 503 ``overloaded``, or with
    ``wait_when_busy`` waits for room (what a job does).
    """
    if terrain_id is None:  # the service's region: every worker holds it
        call: tuple = (worker.run_region_unit,)
    else:
        local = await terrains.acquire(terrain_id)
        call = (worker.run_unit, local.ref)
    results: list[dict | None] = [None] * len(units)
    indices = iter(range(len(units)))

    async def run_one(unit: dict) -> tuple[dict, dict[str, bytes]]:
        died = 0
        while True:
            try:
                return await pool.run(*call, unit)
            except Overloaded as exc:
                if not wait_when_busy:
                    raise ApiError(
                        "overloaded",
                        f"all planner workers are busy and the queue is full ({exc}); retry shortly",
                        headers={"Retry-After": str(retry_after_s)},
                    ) from exc
                await asyncio.sleep(0.05)
            except WorkerDied as exc:
                died += 1
                if died > 1:
                    raise unavailable(f"{exc}, twice for the same item; retry", retry_after_s) from exc

    async def runner() -> None:
        for i in indices:  # a shared iterator: each index goes to one runner
            if is_cancelled():
                return
            result, plans = await run_one(units[i])
            for plan_id, body in plans.items():
                await keep_plan(plan_id, body)
            results[i] = result
            if on_result is not None:
                await on_result(i, result)

    n = max(1, min(concurrency or pool.size, len(units)))
    tasks = [asyncio.ensure_future(runner()) for _ in range(n)]
    try:
        await asyncio.gather(*tasks)
    except BaseException:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        raise
    return results


# ---------------------------------------------------------------------------------------- the service


class _Queue(Protocol):
    """What the service asks of the broker's queue (:class:`service.queue.JobQueue`)."""

    def enqueue(self, job_id: str, count: int) -> None: ...

    def close(self) -> None: ...


class JobService:
    """Submit, follow and cancel jobs.  Build it with :meth:`local` or :meth:`distributed`."""

    def __init__(self, store: JobStore, settings, *, in_thread: bool) -> None:
        self.store = store
        self._settings = settings
        self._in_thread = in_thread  # a blocking store (Redis) is called off the event loop
        self._tasks: set[asyncio.Task] = set()
        # local mode
        self._pool: PlannerPool | None = None
        self._terrains: TerrainService | None = None
        self._keep_plan: Callable[[str, bytes], Awaitable[None]] | None = None
        # distributed mode
        self._queue: _Queue | None = None

    @classmethod
    def local(cls, pool, terrains, keep_plan, settings) -> JobService:
        """Jobs on the in-process pool, records in memory (no broker)."""
        service = cls(MemoryJobStore(), settings, in_thread=False)
        service._pool, service._terrains, service._keep_plan = pool, terrains, keep_plan
        return service

    @staticmethod
    def check_settings(settings) -> None:
        """Raise RuntimeError, saying what to set, for a broker without the Redis store."""
        if settings.broker_url and not settings.redis_url:
            raise RuntimeError(
                "DOWNWIND_BROKER_URL is set but DOWNWIND_REDIS_URL is not: the job workers load terrains "
                "from the Redis store and store their plans there, so set DOWNWIND_REDIS_URL as well"
            )

    @classmethod
    def distributed(cls, settings, terrains=None) -> JobService:
        """Jobs through the dramatiq broker at ``settings.broker_url``, run by ``downwind-worker``s."""
        if not settings.broker_url:
            raise RuntimeError("DOWNWIND_BROKER_URL is not set")
        cls.check_settings(settings)
        from service import queue  # dramatiq is needed only here

        service = cls(
            RedisJobStore(settings.broker_url, settings.redis_timeout_s * 4), settings, in_thread=True
        )
        service._queue = queue.JobQueue(settings)
        service._terrains = terrains
        return service

    @classmethod
    def build(cls, settings, pool, terrains, keep_plan) -> JobService:
        """By the settings: distributed when a broker is configured, else local."""
        if settings.broker_url:
            return cls.distributed(settings, terrains)
        return cls.local(pool, terrains, keep_plan, settings)

    @property
    def mode(self) -> str:
        return "local" if self._queue is None else "dramatiq"

    async def _call(self, method: str, *args):
        fn = getattr(self.store, method)
        try:
            if self._in_thread:
                return await asyncio.to_thread(fn, *args)
            return fn(*args)
        except (RedisError, OSError) as exc:
            raise unavailable(f"the job store is down ({exc})", self._settings.retry_after_s) from exc

    async def ping(self) -> str:
        """``up``, or ``down: <reason>`` when the broker's Redis does not answer (distributed mode)."""
        if self._queue is None:
            return "up"
        try:
            # A queue is only set up with its RedisJobStore (distributed()).
            await asyncio.to_thread(cast(RedisJobStore, self.store).client.ping)
        except (RedisError, OSError) as exc:
            log.warning("readiness: the job broker does not answer: %s", exc)
            return "down: the job broker does not answer"
        return "up"

    async def durability_warning(self) -> str | None:
        """Why accepted jobs could be lost with the broker's Redis, or None: it must persist them
        (``appendonly yes``), since a queue, unlike the store's cache, may not forget."""
        if self._queue is None:
            return None
        client = cast(RedisJobStore, self.store).client
        try:
            config = await asyncio.to_thread(client.config_get, "appendonly")
        except (RedisError, OSError):
            return None  # down (ping says so), or CONFIG refused (a managed Redis): nothing to tell
        if str(config.get("appendonly", "")).lower() != "yes":
            return (
                "the job broker's Redis keeps no append-only file (appendonly is off): a restart of it "
                "loses every accepted job; run it with --appendonly yes"
            )
        return None

    # --------------------------------------------------------------------------------- operations

    async def submit(self, kind: str, context: dict, units: list[dict]) -> dict:
        """Accept a job: its record first, then its units go to the workers.  Returns the 202 body."""
        s = self._settings
        job_id = new_job_id()
        total = sum(work_units.unit_weight(u) for u in units)
        if self._queue is not None and self._terrains is not None and context["terrain_id"] is not None:
            await self._ensure_terrain_stored(context["terrain_id"])
        await self._call("create", job_id, kind, context, units, total, s.job_max_age_s)
        if units:
            if self._queue is not None:
                try:
                    await asyncio.to_thread(self._queue.enqueue, job_id, len(units))
                except Exception as exc:  # the broker is down: no job was promised
                    log.warning("job %s not enqueued: %s", job_id, exc)
                    try:
                        await self._call("delete", job_id)
                    except ApiError:
                        pass
                    raise unavailable(f"the job broker is down ({exc})", s.retry_after_s) from exc
            else:
                task = asyncio.get_running_loop().create_task(self._run_local(job_id, context, units))
                self._tasks.add(task)
                task.add_done_callback(self._tasks.discard)
        return {
            "job_id": job_id,
            "kind": kind,
            "state": QUEUED if units else DONE,
            "progress": {"done": 0, "total": total},
        }

    async def _ensure_terrain_stored(self, terrain_id: str) -> None:
        """The workers read the terrain from the store: put it back if this process holds it and the
        store lost it (evicted), so that an accepted job does not fail for that."""
        terrains = self._terrains
        if terrains is None:
            raise RuntimeError("this job service was built without the terrain service")
        local = await terrains.acquire(terrain_id)
        await terrains.ensure_stored(local)

    async def get(self, job_id: str) -> dict:
        """The job as ``GET /v1/jobs/{job_id}`` answers (404 ``job_not_found``)."""
        record = await self._call("get", job_id) if JOB_ID.fullmatch(job_id) else None
        if record is None:
            raise not_found(job_id, self._settings.job_ttl_s)
        result = None
        if record["state"] == DONE:
            results = await self._call("results", job_id)
            results += [None] * (record["count"] - len(results))
            if any(r is None for r in results):  # cannot be, unless the results expired in between
                raise not_found(job_id, self._settings.job_ttl_s)
            try:
                result = await asyncio.to_thread(
                    work_units.assemble, record["kind"], record["context"], results
                )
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

    async def cancel(self, job_id: str) -> dict:
        """Cancel a queued or running job; a finished one is left as it is.  Returns the job."""
        state = (
            await self._call("cancel", job_id, self._settings.job_ttl_s) if JOB_ID.fullmatch(job_id) else None
        )
        if state is None:
            raise not_found(job_id, self._settings.job_ttl_s)
        return await self.get(job_id)

    # ------------------------------------------------------------------------------- local running

    async def _run_local(self, job_id: str, context: dict, units: list[dict]) -> None:
        s, store = self._settings, self.store

        def cancelled() -> bool:
            record = store.get(job_id)
            return record is None or record["state"] in FINISHED

        async def on_result(index: int, result: dict) -> None:
            store.record(job_id, index, result, work_units.unit_weight(units[index]), s.job_ttl_s)

        try:
            if store.start(job_id) in FINISHED:
                return
            if self._keep_plan is None:
                raise RuntimeError("a local job service needs keep_plan, where its plans go")
            await run_units_locally(
                self._pool,
                self._terrains,
                self._keep_plan,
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
        except Exception as exc:  # a bug: the job says so instead of running forever
            log.exception("job %s failed", job_id)
            error = ApiError("unavailable", f"the job failed: {type(exc).__name__}: {exc}").body()
            store.fail(job_id, error, s.job_ttl_s)

    async def close(self) -> None:
        """Stop local jobs (lost: the embedded mode keeps nothing) and release connections."""
        for task in list(self._tasks):
            task.cancel()
        if self._tasks:
            await asyncio.gather(*self._tasks, return_exceptions=True)
        if self._queue is not None:
            self._queue.close()
        self.store.close()
