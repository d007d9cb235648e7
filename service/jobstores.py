"""Job records and their stores (docs/fleet.md): what a job is, kept where.

A job is its record (kind, state, progress, timestamps, the context that
:func:`service.execution.runner.assemble` needs), its units and the results recorded so
far.  Two stores keep them:

- :class:`MemoryJobStore`, the embedded mode (no broker): the job runs as an
  asyncio task on the in-process pool (:mod:`service.jobs`); a restart loses
  the jobs in flight.
- :class:`RedisJobStore`, whenever a broker is configured: keys
  ``downwind:v1:job:{id}`` (a hash), ``...:units`` and ``...:results`` (hashes
  by unit index), on the broker's Redis, whose units ``downwind-worker``
  processes run (:mod:`service.execution.queue`).  Every change of state is one Lua
  script, so a unit delivered twice is recorded and counted once, and a
  cancelled job stays cancelled.

The stores are synchronous (the workers are plain threads); the API calls the
Redis one through :func:`asyncio.to_thread`.  Scheduling (which runner takes
a job's units) is :mod:`service.jobs`'s.
"""

from __future__ import annotations

import json
import logging
import re
import secrets
import threading
import time
from datetime import UTC, datetime
from typing import Any

import redis
from redis.exceptions import ResponseError

from service.execution.tasks import UNIT, BatchItemUnit, MatrixRowUnit
from service.keys import job_key, results_key, units_key

log = logging.getLogger("service.jobstores")

Unit = BatchItemUnit | MatrixRowUnit

QUEUED, RUNNING, DONE, FAILED, CANCELLED = "queued", "running", "done", "failed", "cancelled"
FINISHED = frozenset({DONE, FAILED, CANCELLED})
JOB_ID = re.compile(r"j_[0-9a-f]{24}")


def new_job_id() -> str:
    """``j_`` + 24 hex digits."""
    return "j_" + secrets.token_hex(12)


def now_iso() -> str:
    """The time now, ISO-8601 UTC to the second (``2026-12-13T19:30:00Z``)."""
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


STATES = (QUEUED, RUNNING, DONE, FAILED, CANCELLED)
KINDS = ("batch", "matrix")


def record_problem(record: dict[str, Any]) -> str | None:
    """What is wrong with a job record read from a store, or None when it is one of docs/fleet.md's."""
    if record["state"] not in STATES:
        return f"state {record['state']!r} is none of {', '.join(STATES)}"
    if record["kind"] not in KINDS:
        return f"kind {record['kind']!r} is neither batch nor matrix"
    if not isinstance(record["context"], dict) or not (0 <= record["done"] <= record["total"]):
        return "its context or progress is malformed"
    if record["count"] < 0 or (record["error"] is not None and not isinstance(record["error"], dict)):
        return "its unit count or error is malformed"
    return None


def corrupt_record(job_id: str, why: str) -> dict[str, Any]:
    """The record a corrupt job reads as: ``failed`` with 503 ``unavailable``, saying so; never a 500."""
    log.warning("job %s: corrupt record in the store: %s", job_id, why)
    stamp = now_iso()
    record = new_record(job_id, "batch", {"terrain_id": None}, 0, 0)
    record.update(
        state=FAILED,
        created_at=stamp,
        updated_at=stamp,
        corrupt=True,
        error={
            "type": "https://downwind.dev/errors/unavailable",
            "title": "Service unavailable",
            "status": 503,
            "code": "unavailable",
            "detail": "this job's record in the job store is corrupt: submit the job again",
        },
    )
    return record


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
        self, job_id: str, kind: str, context: dict, units: list[Unit], total: int, max_age_s: int
    ) -> None:
        """A new ``queued`` job (``done`` at once if it has no work), kept ``max_age_s`` at most."""
        raise NotImplementedError

    def get(self, job_id: str) -> dict[str, Any] | None:
        """The record: job_id, kind, state, done, total, created_at, updated_at, context, error."""
        raise NotImplementedError

    def unit(self, job_id: str, index: int) -> Unit | None:
        """A unit of an unfinished job (``pydantic.ValidationError`` for a stored unit that is not one)."""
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

    def __init__(self, record: dict, units: list[Unit], expires: float) -> None:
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
                    str(i): UNIT.dump_json(u) for i, u in enumerate(units[start : start + chunk], start)
                },
            )
        if units:
            pipe.expire(units_key(job_id), max_age_s)
        pipe.execute()

    def get(self, job_id):
        try:
            raw = self.client.hgetall(job_key(job_id))
        except ResponseError as exc:  # another Redis type under this key: this job's problem alone
            return corrupt_record(job_id, f"the key holds no job record ({exc})")
        if not raw:
            return None
        try:
            r = {_text(k): _text(v) for k, v in raw.items()}
            record = {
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
        except (KeyError, ValueError, TypeError, AttributeError) as exc:
            return corrupt_record(job_id, f"a field does not parse ({type(exc).__name__}: {exc})")
        problem = record_problem(record)
        return record if problem is None else corrupt_record(job_id, problem)

    def unit(self, job_id, index):
        raw = self.client.hget(units_key(job_id), str(index))
        return None if raw is None else UNIT.validate_json(raw)  # pydantic.ValidationError if corrupt

    def has_result(self, job_id, index):
        return bool(self.client.hexists(results_key(job_id), str(index)))

    def results(self, job_id):
        try:
            raw = self.client.hgetall(results_key(job_id))
        except ResponseError:
            return []  # not a hash of results: none recorded (the job then reads as corrupt)
        found: dict[int, dict] = {}
        for k, v in raw.items():
            try:
                index, result = int(k), json.loads(v)
            except ValueError:
                continue  # an entry that does not parse is no result
            if index >= 0 and isinstance(result, dict):
                found[index] = result
        out: list[dict | None] = [None] * (max(found, default=-1) + 1)
        for index, result in found.items():
            out[index] = result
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
