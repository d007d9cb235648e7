"""The job queue: dramatiq on Redis, and the actor that runs one unit of a job in a ``downwind-worker``.

A job's units are messages ``run_job_unit(job_id, index)`` on the queue
``downwind`` (Redis keys under ``downwind:v1:dramatiq:``).  dramatiq acks a
message only after the actor returns; a worker process that dies leaves its
unacked messages behind, and once its heartbeat is older than
``DOWNWIND_JOB_HEARTBEAT_TIMEOUT_S`` another worker's maintenance puts them
back on the queue.  Each worker process beats (and runs that maintenance)
every third of the timeout from a thread of its own, also while its only
worker thread is busy with a long unit.

The actor reads the typed unit from the job store
(:class:`service.jobstores.RedisJobStore`), the terrain from the store
(:class:`service.store.SyncStore`: the same values the API keeps), runs it
with :func:`service.execution.runner.run`, stores the plans as
``GET /v1/plans/{id}`` expects them, and records the result in one atomic
step: a redelivered unit counts once.  Redis errors raise, and dramatiq
retries the unit with backoff.
"""

from __future__ import annotations

import logging
import threading
from uuid import uuid4

import dramatiq
import redis
from dramatiq.brokers.redis import RedisBroker
from dramatiq.common import current_millis, dq_name
from dramatiq.middleware import Middleware
from pydantic import ValidationError
from redis.exceptions import RedisError

from service.auth import PUBLIC
from service.errors import ApiError
from service.execution import process, runner
from service.execution.planners import Planner, TerrainPlanner
from service.execution.tasks import unit_weight
from service.jobstores import FINISHED, RedisJobStore
from service.keys import QUEUE_NAMESPACE
from service.lru import LRU
from service.region import RegionConfig, RegionRuntime
from service.settings import Settings
from service.store import SyncStore
from service.terrains import planner_of

log = logging.getLogger("service.execution.queue")

QUEUE = "downwind"
ACTOR = "downwind_run_unit"
GAVE_UP = "downwind_unit_gave_up"
#: Retries of a unit whose Redis calls failed, with backoff from 0.5 s up to 30 s (about 8 minutes
#: in all); then the job fails with 503 ``unavailable`` instead of waiting forever.
MAX_RETRIES = 20
#: How often an idle or fully busy worker process asks the queue for a unit, milliseconds.
POLL_MS = 100
#: A unit runs at most this long (dramatiq's time limit; each search also has its own deadline).
TIME_LIMIT_MS = 6 * 3600 * 1000


class DownwindBroker(RedisBroker):
    """dramatiq's Redis broker; the heartbeat's queue-size call always runs the maintenance
    (requeueing dead workers' unacked messages), instead of one call in a thousand."""

    def _should_do_maintenance(self, command: str) -> int:
        if command == "qsize":
            return 1
        return super()._should_do_maintenance(command)


class Heartbeat(Middleware):
    """A thread per worker process that beats every ``interval_s``, with the maintenance."""

    def __init__(self, interval_s: float) -> None:
        self.interval_s = interval_s
        self._stop = threading.Event()

    def before_worker_boot(self, broker, worker) -> None:
        # One unit in hand per worker thread and none waiting, so that an idle worker takes the next
        # one; a consumer that holds its full share asks again after at most worker_timeout (ms).
        worker.queue_prefetch = worker.worker_threads
        worker.worker_timeout = POLL_MS

    def after_worker_boot(self, broker, worker) -> None:
        self._stop.clear()
        threading.Thread(target=self._beat, args=(broker,), name="downwind-heartbeat", daemon=True).start()

    def after_worker_shutdown(self, broker, worker) -> None:
        self._stop.set()

    def _beat(self, broker) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                broker.do_qsize(QUEUE)
                broker.do_qsize(dq_name(QUEUE))
            except Exception as exc:  # Redis down: the next beat tries again
                log.warning("heartbeat failed: %s", exc)


class Warm(Middleware):
    """Load the compiled kernel once per worker process, before it takes a unit."""

    def after_process_boot(self, broker) -> None:
        process.warm()
        log.info("worker process ready: kernel loaded, dramatiq id %s", broker.broker_id)


def _retry_when(retries: int, exc: BaseException) -> bool:
    return retries < MAX_RETRIES and isinstance(exc, RedisError | OSError)


def build_broker(settings: Settings) -> DownwindBroker:
    """The broker at ``settings.broker_url`` (default: the Redis store), with the actor declared."""
    url = settings.broker_url or settings.redis_url
    if not url:
        raise RuntimeError("the job broker needs DOWNWIND_BROKER_URL or DOWNWIND_REDIS_URL")
    if not url.startswith(("redis://", "rediss://", "unix://")):
        raise RuntimeError(f"DOWNWIND_BROKER_URL must be a Redis URL (redis://...), not {url!r}")
    client = redis.Redis.from_url(url, socket_connect_timeout=5, socket_timeout=30, health_check_interval=30)
    timeout_ms = int(settings.job_heartbeat_timeout_s * 1000)
    broker = DownwindBroker(client=client, namespace=QUEUE_NAMESPACE, heartbeat_timeout=timeout_ms)
    broker.add_middleware(Heartbeat(settings.job_heartbeat_timeout_s / 3))
    broker.add_middleware(Warm())
    dramatiq.actor(
        broker=broker,
        actor_name=ACTOR,
        queue_name=QUEUE,
        max_retries=MAX_RETRIES,
        min_backoff=500,
        max_backoff=30_000,
        retry_when=_retry_when,
        on_retry_exhausted=GAVE_UP,
        time_limit=TIME_LIMIT_MS,
    )(run_job_unit)
    dramatiq.actor(broker=broker, actor_name=GAVE_UP, queue_name=QUEUE, max_retries=MAX_RETRIES)(unit_gave_up)
    return broker


class JobQueue:
    """The API's side: enqueue a job's units."""

    def __init__(self, settings: Settings) -> None:
        self.broker = build_broker(settings)
        self.actor = self.broker.get_actor(ACTOR)

    def enqueue(self, job_id: str, count: int, chunk: int = 500) -> None:
        """One message per unit (blocking: call it from a thread).

        What :meth:`RedisBroker.enqueue` does per message, through a pipeline:
        one round trip per ``chunk`` messages instead of one each (10 000 units
        take a few tenths of a second instead of seconds).  The script and its
        arguments are dramatiq's own (``dispatch.lua``; dramatiq is pinned below 3).
        """
        broker = self.broker
        dispatch = broker.scripts["dispatch"]
        for start in range(0, count, chunk):
            pipe = broker.client.pipeline(transaction=False)
            sent = []
            for index in range(start, min(start + chunk, count)):
                message = self.actor.message(job_id, index).copy(options={"redis_message_id": str(uuid4())})
                broker.emit_before("enqueue", message, None)
                args = [
                    "enqueue",
                    current_millis(),
                    message.queue_name,
                    broker.broker_id,
                    broker.heartbeat_timeout,
                    broker.dead_message_ttl,
                    0,  # no maintenance from the API
                    broker._max_unpack_size(),
                    message.options["redis_message_id"],
                    message.encode(),
                ]
                dispatch(keys=[broker.namespace], args=args, client=pipe)
                sent.append(message)
            pipe.execute()
            for message in sent:
                broker.emit_after("enqueue", message, None)

    def close(self) -> None:
        self.broker.client.close()


# ------------------------------------------------------------------------------- the worker's side


class TerrainGone(Exception):
    """The job's terrain is not in the store (deleted, or never stored)."""


def _held_bytes(planner: TerrainPlanner) -> int:
    return process.held_bytes(planner.frame.heights_m.shape, planner.frame.shape)


class JobWorker:
    """What a job worker process keeps: its clients, and an LRU of the terrains it planned on."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        if settings.redis_url is None:
            raise RuntimeError(
                "a job worker needs DOWNWIND_REDIS_URL: it loads terrains and stores plans there"
            )
        self.jobs = RedisJobStore(settings.broker_url or settings.redis_url, timeout_s=10.0)
        self.store = SyncStore(settings.redis_url)
        self.terrains: LRU[str, TerrainPlanner] = LRU(settings.worker_terrain_bytes, getsizeof=_held_bytes)
        self.lock = threading.Lock()
        config = RegionConfig.from_settings(settings)
        self.region = None if config is None else RegionRuntime(config)  # the service's region, if any

    def planner(self, terrain_id: str | None) -> Planner:
        """What a job's units run on: its terrain (TerrainGone if the store lost it), or the region."""
        if terrain_id is None:
            if self.region is None:
                raise TerrainGone("the region: this worker has no DOWNWIND_DEM")
            return self.region
        with self.lock:
            hit = self.terrains.get(terrain_id)
        if hit is not None:
            if self.store.deleted(terrain_id):
                with self.lock:
                    self.terrains.pop(terrain_id, None)
                raise TerrainGone(terrain_id)
            return hit
        stored = self.store.get_terrain(terrain_id)
        if stored is None:
            raise TerrainGone(terrain_id)
        planner = planner_of(stored)
        with self.lock:
            self.terrains[terrain_id] = planner
        return planner


_worker: JobWorker | None = None


def configure() -> None:
    """Entry point of dramatiq's CLI in each worker process: the broker from the DOWNWIND_* settings."""
    global _worker
    settings = Settings()
    if not settings.redis_url:
        raise RuntimeError("downwind-worker needs DOWNWIND_REDIS_URL (the store of terrains and plans)")
    logging.getLogger("service").setLevel(settings.log_level.upper())
    _worker = JobWorker(settings)
    dramatiq.set_broker(build_broker(settings))


def run_job_unit(job_id: str, index: int) -> None:
    """The actor: run unit ``index`` of job ``job_id`` once, whatever the number of deliveries."""
    w = _worker
    if w is None:
        raise RuntimeError("service.execution.queue.configure() has not run in this process")
    ttl = w.settings.job_ttl_s
    record = w.jobs.get(job_id)
    if record is None or record["state"] in FINISHED or w.jobs.has_result(job_id, index):
        return  # cancelled, finished, expired, or this unit is already in
    try:
        unit = w.jobs.unit(job_id, index)
    except ValidationError:
        log.error("job %s: unit %d in the store is not a unit", job_id, index)
        w.jobs.fail(
            job_id,
            ApiError("unavailable", f"unit {index} of the job is corrupt: submit it again").body(),
            ttl,
        )
        return
    if unit is None:
        return
    if w.jobs.start(job_id) in FINISHED:
        return
    terrain_id = record["context"]["terrain_id"]
    try:
        planner = w.planner(terrain_id)
    except TerrainGone:
        problem = ApiError(
            "terrain_not_found",
            f"terrain {terrain_id} is no longer in the store: upload it again and resubmit the job",
            terrain_id=terrain_id,
        ).body()
        w.jobs.fail(job_id, problem, ttl)
        return
    try:
        outcome = runner.run(unit, planner)
    except Exception:  # a bug, not the request: the job says so instead of retrying forever
        log.exception("job %s unit %d failed", job_id, index)
        # What failed, not the Python exception's text (the worker's log has it, with the traceback).
        error = ApiError("unavailable", f"a worker failed on unit {index} of the job: submit it again")
        w.jobs.fail(job_id, error.body(), ttl)
        return
    for plan_id, body in outcome.plans.items():
        w.store.put_plan(plan_id, body, w.settings.plan_ttl_s, record["context"].get("tenant", PUBLIC))
    w.jobs.record(job_id, index, outcome.result, unit_weight(unit), ttl)


def unit_gave_up(message: dict, retry_info: dict) -> None:
    """A unit failed for good (its Redis calls, ``MAX_RETRIES`` times): the job fails, 503 ``unavailable``."""
    w = _worker
    if w is None:
        raise RuntimeError("service.execution.queue.configure() has not run in this process")
    job_id, index = message["args"]
    detail = (
        f"unit {index} failed {retry_info.get('retries', 0) + 1} times (Redis unreachable, or see the "
        "worker's log); resubmit the job"
    )
    w.jobs.fail(job_id, ApiError("unavailable", detail).body(), w.settings.job_ttl_s)
