"""Async jobs: a batch or matrix accepted at once (202), run unit by unit, fetched later (docs/fleet.md).

A job is its record (kind, state, progress, timestamps, the context that
:func:`service.units.assemble` needs), its units and the results recorded so
far.  Two stores keep them:

- :class:`MemoryJobStore`, the embedded mode (no broker): the job runs as an
  asyncio task over :func:`run_units_locally` on the in-process pool; a
  restart loses the jobs in flight.
- :class:`RedisJobStore`, whenever a broker is configured: keys
  ``downwind:v1:job:{id}`` (a hash), ``...:units`` and ``...:results`` (hashes
  by unit index), on the broker's Redis, whose units ``downwind-worker``
  processes run (:mod:`service.queue`).  Every change of state is one Lua
  script, so a unit delivered twice is recorded and counted once, and a
  cancelled job stays cancelled.

The stores are synchronous (the workers are plain threads); the API calls the
Redis one through :func:`asyncio.to_thread`.
"""

from __future__ import annotations

import asyncio
import json
import logging
import re
import secrets
import threading
import time
from collections.abc import Awaitable, Callable
from datetime import UTC, datetime
from typing import Any, Literal, Protocol, cast

import redis
from pydantic import BaseModel, Field
from redis.exceptions import RedisError

from service import units as work_units
from service import worker
from service.errors import ApiError, unavailable
from service.pool import Overloaded, PlannerPool, WorkerDied
from service.store import PREFIX
from service.terrains import TerrainService

log = logging.getLogger("service.jobs")

QUEUED, RUNNING, DONE, FAILED, CANCELLED = "queued", "running", "done", "failed", "cancelled"
FINISHED = frozenset({DONE, FAILED, CANCELLED})
JOB_ID = re.compile(r"j_[0-9a-f]{24}")


def new_job_id() -> str:
    """``j_`` + 24 hex digits."""
    return "j_" + secrets.token_hex(12)


def job_key(job_id: str) -> str:
    """The job's record (a hash)."""
    return f"{PREFIX}job:{job_id}"


def units_key(job_id: str) -> str:
    """The job's units, JSON by index (a hash; dropped when the job finishes)."""
    return f"{PREFIX}job:{job_id}:units"


def results_key(job_id: str) -> str:
    """The job's unit results, JSON by index (a hash)."""
    return f"{PREFIX}job:{job_id}:results"


def now_iso() -> str:
    """The time now, ISO-8601 UTC to the second (``2026-12-13T19:30:00Z``)."""
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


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


def new_record(job_id: str, kind: str, context: dict, count: int, total: int) -> dict[str, Any]:
    """A new job's record: ``queued``, or ``done`` at once when it has no units."""
    stamp = now_iso()
    return {
        "job_id": job_id,
        "kind": kind,
        "state": QUEUED if count else DONE,
        "done": 0,
        "total": total,
        "count": count,
        "created_at": stamp,
        "updated_at": stamp,
        "context": context,
        "error": None,
    }


class JobStore:
    """Job records.  Every method is synchronous and each change is atomic."""

    def create(
        self, job_id: str, kind: str, context: dict, units: list[dict], total: int, max_age_s: int
    ) -> None:
        """A new ``queued`` job (``done`` at once if it has no work), kept ``max_age_s`` at most."""
        raise NotImplementedError

    def get(self, job_id: str) -> dict[str, Any] | None:
        """The record: job_id, kind, state, done, total, created_at, updated_at, context, error."""
        raise NotImplementedError

    def unit(self, job_id: str, index: int) -> dict[str, Any] | None:
        """A unit of an unfinished job."""
        raise NotImplementedError

    def has_result(self, job_id: str, index: int) -> bool:
        raise NotImplementedError

    def results(self, job_id: str) -> list[dict[str, Any] | None]:
        """The recorded results in unit order (None where none is)."""
        raise NotImplementedError

    def start(self, job_id: str) -> str | None:
        """``queued`` -> ``running``; returns the state after, None for an unknown job."""
        raise NotImplementedError

    def record(self, job_id: str, index: int, result: dict, weight: int, ttl_s: int) -> int:
        """Store a unit's result unless it is there already, and count its weight; the job is ``done``
        when all is counted.  Returns 1 if recorded, 0 if not (already there, or the job finished),
        -1 for an unknown job.  One step: however often a unit is delivered, it counts once."""
        raise NotImplementedError

    def cancel(self, job_id: str, ttl_s: int) -> str | None:
        """``queued``/``running`` -> ``cancelled``; returns the state after, None for an unknown job."""
        raise NotImplementedError

    def fail(self, job_id: str, error: dict, ttl_s: int) -> str | None:
        """``queued``/``running`` -> ``failed`` with ``error``; returns the state after."""
        raise NotImplementedError

    def delete(self, job_id: str) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Release connections."""


class _MemoryJob:
    __slots__ = ("record", "units", "results", "expires")

    def __init__(self, record: dict, units: list[dict], expires: float) -> None:
        self.results: dict[int, dict] = {}
        self.record, self.units, self.expires = record, units, expires


class MemoryJobStore(JobStore):
    """The embedded store: jobs in this process, expiring on the monotonic clock (lost on restart)."""

    def __init__(self) -> None:
        self._jobs: dict[str, _MemoryJob] = {}
        self._lock = threading.Lock()
        self._swept = 0.0

    def _live(self, job_id: str) -> _MemoryJob | None:
        now = time.monotonic()
        if now - self._swept > 1.0:  # expired jobs go, at most once a second
            self._swept = now
            for key in [k for k, j in self._jobs.items() if j.expires <= now]:
                del self._jobs[key]
        job = self._jobs.get(job_id)
        if job is not None and job.expires <= now:
            del self._jobs[job_id]
            return None
        return job

    def _finish(self, job: _MemoryJob, state: str, ttl_s: int) -> None:
        job.record["state"] = state
        job.record["updated_at"] = now_iso()
        job.units = []
        job.expires = time.monotonic() + ttl_s

    def create(self, job_id, kind, context, units, total, max_age_s):
        record = new_record(job_id, kind, context, len(units), total)
        with self._lock:
            self._jobs[job_id] = _MemoryJob(record, list(units), time.monotonic() + max_age_s)

    def get(self, job_id):
        with self._lock:
            job = self._live(job_id)
            return None if job is None else dict(job.record)

    def unit(self, job_id, index):
        with self._lock:
            job = self._live(job_id)
            if job is None or job.record["state"] in FINISHED or not 0 <= index < len(job.units):
                return None
            return job.units[index]

    def has_result(self, job_id, index):
        with self._lock:
            job = self._live(job_id)
            return job is not None and index in job.results

    def results(self, job_id):
        with self._lock:
            job = self._live(job_id)
            if job is None:
                return []
            return [job.results.get(i) for i in range(job.record["count"])]

    def start(self, job_id):
        with self._lock:
            job = self._live(job_id)
            if job is None:
                return None
            if job.record["state"] == QUEUED:
                job.record["state"] = RUNNING
                job.record["updated_at"] = now_iso()
            return job.record["state"]

    def record(self, job_id, index, result, weight, ttl_s):
        with self._lock:
            job = self._live(job_id)
            if job is None:
                return -1
            r = job.record
            if r["state"] in FINISHED or index in job.results:
                return 0
            job.results[index] = result
            r["done"] += weight
            r["updated_at"] = now_iso()
            if r["state"] == QUEUED:
                r["state"] = RUNNING
            if r["done"] >= r["total"]:
                self._finish(job, DONE, ttl_s)
            return 1

    def cancel(self, job_id, ttl_s):
        with self._lock:
            job = self._live(job_id)
            if job is None:
                return None
            if job.record["state"] not in FINISHED:
                self._finish(job, CANCELLED, ttl_s)
            return job.record["state"]

    def fail(self, job_id, error, ttl_s):
        with self._lock:
            job = self._live(job_id)
            if job is None:
                return None
            if job.record["state"] not in FINISHED:
                job.record["error"] = error
                self._finish(job, FAILED, ttl_s)
            return job.record["state"]

    def delete(self, job_id):
        with self._lock:
            self._jobs.pop(job_id, None)


# KEYS: job, units, results.  ARGV: index, result JSON, weight, now, ttl_s.
_RECORD = """
local state = redis.call('HGET', KEYS[1], 'state')
if not state then return -1 end
if state == 'done' or state == 'failed' or state == 'cancelled' then return 0 end
if redis.call('HSETNX', KEYS[3], ARGV[1], ARGV[2]) == 0 then return 0 end
local done = redis.call('HINCRBY', KEYS[1], 'done', ARGV[3])
local total = tonumber(redis.call('HGET', KEYS[1], 'total'))
if done >= total then
  redis.call('HSET', KEYS[1], 'state', 'done', 'updated_at', ARGV[4])
  redis.call('DEL', KEYS[2])
  redis.call('EXPIRE', KEYS[1], ARGV[5])
  redis.call('EXPIRE', KEYS[3], ARGV[5])
else
  redis.call('HSET', KEYS[1], 'state', 'running', 'updated_at', ARGV[4])
end
return 1
"""

# KEYS: job, units, results.  ARGV: new state (cancelled/failed), now, ttl_s, error JSON or ''.
_FINISH = """
local state = redis.call('HGET', KEYS[1], 'state')
if not state then return false end
if state == 'done' or state == 'failed' or state == 'cancelled' then return state end
redis.call('HSET', KEYS[1], 'state', ARGV[1], 'updated_at', ARGV[2])
if ARGV[4] ~= '' then redis.call('HSET', KEYS[1], 'error', ARGV[4]) end
redis.call('DEL', KEYS[2])
redis.call('EXPIRE', KEYS[1], ARGV[3])
redis.call('EXPIRE', KEYS[3], ARGV[3])
return ARGV[1]
"""

# KEYS: job.  ARGV: now.
_START = """
local state = redis.call('HGET', KEYS[1], 'state')
if not state then return false end
if state == 'queued' then
  redis.call('HSET', KEYS[1], 'state', 'running', 'updated_at', ARGV[1])
  return 'running'
end
return state
"""


def _text(value: bytes | str | None) -> str | None:
    return value.decode() if isinstance(value, bytes) else value


class RedisJobStore(JobStore):
    """Jobs in Redis (a sync client, with short timeouts); shared by every API process and worker."""

    def __init__(self, url: str, timeout_s: float = 2.0) -> None:
        self.client = redis.Redis.from_url(
            url, socket_timeout=timeout_s, socket_connect_timeout=timeout_s, retry_on_timeout=False
        )
        self._record = self.client.register_script(_RECORD)
        self._finish = self.client.register_script(_FINISH)
        self._start = self.client.register_script(_START)

    @staticmethod
    def _keys(job_id: str) -> list[str]:
        return [job_key(job_id), units_key(job_id), results_key(job_id)]

    def create(self, job_id, kind, context, units, total, max_age_s):
        record = new_record(job_id, kind, context, len(units), total)
        del record["job_id"], record["error"]  # the key says the one; the other is set on failure
        record["context"] = json.dumps(context, separators=(",", ":"))
        pipe = self.client.pipeline(transaction=True)
        pipe.hset(job_key(job_id), mapping=record)
        pipe.expire(job_key(job_id), max_age_s)
        chunk = 1000
        for start in range(0, len(units), chunk):
            pipe.hset(
                units_key(job_id),
                mapping={
                    str(i): json.dumps(u, separators=(",", ":"))
                    for i, u in enumerate(units[start : start + chunk], start)
                },
            )
        if units:
            pipe.expire(units_key(job_id), max_age_s)
        pipe.execute()

    def get(self, job_id):
        raw = self.client.hgetall(job_key(job_id))
        if not raw:
            return None
        r = {_text(k): _text(v) for k, v in raw.items()}
        return {
            "job_id": job_id,
            "kind": r["kind"],
            "state": r["state"],
            "done": int(r["done"]),
            "total": int(r["total"]),
            "count": int(r["count"]),
            "created_at": r["created_at"],
            "updated_at": r["updated_at"],
            "context": json.loads(r["context"]),
            "error": json.loads(r["error"]) if r.get("error") else None,
        }

    def unit(self, job_id, index):
        raw = self.client.hget(units_key(job_id), str(index))
        return None if raw is None else json.loads(raw)

    def has_result(self, job_id, index):
        return bool(self.client.hexists(results_key(job_id), str(index)))

    def results(self, job_id):
        raw = self.client.hgetall(results_key(job_id))
        count = max((int(k) for k in raw), default=-1) + 1
        out: list[dict | None] = [None] * count
        for k, v in raw.items():
            out[int(k)] = json.loads(v)
        return out

    def start(self, job_id):
        return _text(self._start(keys=[job_key(job_id)], args=[now_iso()]))

    def record(self, job_id, index, result, weight, ttl_s):
        data = json.dumps(result, separators=(",", ":"), allow_nan=False)
        return int(self._record(keys=self._keys(job_id), args=[index, data, weight, now_iso(), ttl_s]))

    def cancel(self, job_id, ttl_s):
        return _text(self._finish(keys=self._keys(job_id), args=[CANCELLED, now_iso(), ttl_s, ""]))

    def fail(self, job_id, error, ttl_s):
        data = json.dumps(error, separators=(",", ":"))
        return _text(self._finish(keys=self._keys(job_id), args=[FAILED, now_iso(), ttl_s, data]))

    def delete(self, job_id):
        self.client.delete(*self._keys(job_id))

    def close(self):
        self.client.close()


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
            return f"down: {exc}"
        return "up"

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
            result = await asyncio.to_thread(work_units.assemble, record["kind"], record["context"], results)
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
