"""Jobs: the stores' semantics (memory and Redis alike), and the embedded mode's job life over HTTP."""

from __future__ import annotations

import asyncio
import random
import threading
import time

import pytest

from service.errors import ApiError
from service.execution.tasks import BatchItemUnit, MatrixRowUnit, unit_weight
from service.jobs import broker_jobs
from service.jobstores import (
    CANCELLED,
    DONE,
    FAILED,
    QUEUED,
    RUNNING,
    MemoryJobStore,
    RedisJobStore,
    new_job_id,
)
from service.keys import job_key, results_key, units_key
from service.schemas import IndexPoint, SearchFields
from service.settings import Settings
from tests.conftest import free_port
from tests.service.conftest import TEST_REDIS_URL

PAPER = {"start": {"index": [0, 5, 6]}, "goal": {"index": [20, 17, 17]}}


def row_unit(row: int, n: int) -> MatrixRowUnit:
    return MatrixRowUnit(
        row=row,
        source=IndexPoint(index=[row, 0, 6]),
        destinations=[IndexPoint(index=[j, 5, 6]) for j in range(n)],
        search=SearchFields(),
        method="auto",
    )


@pytest.fixture(params=["memory", "redis"])
def store(request):
    if request.param == "memory":
        yield MemoryJobStore()
        return
    request.getfixturevalue("flushed_redis")
    s = RedisJobStore(TEST_REDIS_URL)
    yield s
    s.close()


def make_job(store, count: int = 4, n: int = 3, max_age_s: int = 3600) -> tuple[str, list[MatrixRowUnit]]:
    work = [row_unit(r, n) for r in range(count)]
    job_id = new_job_id()
    store.create(job_id, "matrix", {"terrain_id": "t_x"}, work, sum(map(unit_weight, work)), max_age_s)
    return job_id, work


def test_life_and_idempotent_record(store):
    job_id, work = make_job(store, count=4, n=3)
    rec = store.get(job_id)
    assert (rec["state"], rec["done"], rec["total"], rec["kind"]) == (QUEUED, 0, 12, "matrix")
    assert rec["context"] == {"terrain_id": "t_x"} and rec["created_at"].endswith("Z")
    assert store.unit(job_id, 2) == work[2]
    assert store.start(job_id) == RUNNING
    assert store.record(job_id, 1, {"row": 1}, 3, 60) == 1
    assert store.record(job_id, 1, {"row": "again"}, 3, 60) == 0  # a redelivery: nothing changes
    rec = store.get(job_id)
    assert (rec["state"], rec["done"]) == (RUNNING, 3)
    assert store.has_result(job_id, 1) and not store.has_result(job_id, 0)
    for i in (3, 0, 2):
        assert store.record(job_id, i, {"row": i}, 3, 60) == 1
    rec = store.get(job_id)
    assert (rec["state"], rec["done"]) == (DONE, 12)
    assert store.results(job_id) == [{"row": 0}, {"row": 1}, {"row": 2}, {"row": 3}]
    assert store.record(job_id, 0, {"row": 0}, 3, 60) == 0
    assert store.unit(job_id, 0) is None  # the units go once the job is finished
    assert store.cancel(job_id, 60) == DONE  # cancelling a finished job changes nothing
    assert store.get(job_id)["state"] == DONE


def test_cancel_and_fail(store):
    job_id, _ = make_job(store)
    store.record(job_id, 0, {"row": 0}, 3, 60)
    assert store.cancel(job_id, 60) == CANCELLED
    assert store.record(job_id, 1, {"row": 1}, 3, 60) == 0  # a unit finishing after the cancel is dropped
    rec = store.get(job_id)
    assert (rec["state"], rec["done"]) == (CANCELLED, 3)
    assert store.start(job_id) == CANCELLED and store.fail(job_id, {"code": "x"}, 60) == CANCELLED

    other, _ = make_job(store)
    assert store.fail(other, {"code": "terrain_not_found"}, 60) == FAILED
    rec = store.get(other)
    assert rec["state"] == FAILED and rec["error"] == {"code": "terrain_not_found"}
    assert store.cancel(other, 60) == FAILED
    unknown = new_job_id()
    assert store.get(unknown) is None and store.cancel(unknown, 60) is None
    assert store.record(unknown, 0, {}, 1, 60) == -1 and store.start(unknown) is None


def test_finished_job_expires_after_its_ttl(store):
    job_id, _ = make_job(store, count=1, n=2)
    store.record(job_id, 0, {"row": 0}, 2, 1)  # done, with a TTL of 1 s
    assert store.get(job_id)["state"] == DONE
    time.sleep(1.2)
    assert store.get(job_id) is None and store.results(job_id) == []


def test_redis_ttls_and_keys(flushed_redis):
    s = RedisJobStore(TEST_REDIS_URL)
    job_id, _ = make_job(s, count=2, n=2, max_age_s=5000)
    assert 4990 < flushed_redis.ttl(job_key(job_id)) <= 5000  # the safety TTL of an unfinished job
    assert 4990 < flushed_redis.ttl(units_key(job_id)) <= 5000
    s.record(job_id, 0, {"row": 0}, 2, 77)
    s.record(job_id, 1, {"row": 1}, 2, 77)
    assert 70 < flushed_redis.ttl(job_key(job_id)) <= 77 and 70 < flushed_redis.ttl(results_key(job_id)) <= 77
    assert not flushed_redis.exists(units_key(job_id))
    assert job_key(job_id).startswith("downwind:v1:job:j_")
    s.close()


def test_concurrent_duplicate_deliveries_count_once(flushed_redis):
    """Eight workers deliver every unit of one job, in random orders, at once: each counts once."""
    job_id, work = make_job(RedisJobStore(TEST_REDIS_URL), count=30, n=2)
    recorded = []

    def deliver(seed: int) -> None:
        s = RedisJobStore(TEST_REDIS_URL)
        order = list(range(len(work)))
        random.Random(seed).shuffle(order)
        for i in order:
            if s.record(job_id, i, {"row": i, "by": seed}, 2, 60) == 1:
                recorded.append(i)
        s.close()

    threads = [threading.Thread(target=deliver, args=(seed,)) for seed in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    s = RedisJobStore(TEST_REDIS_URL)
    rec = s.get(job_id)
    assert sorted(recorded) == list(range(30))
    assert (rec["state"], rec["done"], rec["total"]) == (DONE, 60, 60)
    assert [r["row"] for r in s.results(job_id)] == list(range(30))
    s.close()


async def test_service_not_found_and_redis_down():
    dead = f"redis://127.0.0.1:{free_port()}/0"
    settings = Settings(workers=1, redis_url=dead, broker_url=dead, redis_timeout_s=0.2)
    jobs = broker_jobs(settings)
    try:
        with pytest.raises(ApiError) as err:
            await jobs.get(new_job_id())
        assert (
            err.value.code == "unavailable" and err.value.status == 503 and "Retry-After" in err.value.headers
        )
        with pytest.raises(ApiError) as err:
            await jobs.submit("batch", {"terrain_id": "t_x"}, [row_unit(0, 1)])
        assert err.value.code == "unavailable"
        with pytest.raises(ApiError) as err:
            await jobs.get("not-a-job-id")  # malformed: 404 without asking the store
        assert err.value.code == "job_not_found" and err.value.status == 404
    finally:
        await jobs.close()


def test_broker_without_store_fails_at_startup():
    with pytest.raises(RuntimeError, match="DOWNWIND_REDIS_URL"):
        broker_jobs(Settings(workers=1, broker_url="redis://127.0.0.1:1/0"))


# ------------------------------------------------------------------------------- embedded, over HTTP


def batch_body(tid: str, n: int, **extra) -> dict:
    items = [
        {"id": f"to-{j}", "start": {"index": [0, 5, 6]}, "goal": {"index": [20, 17 - j % 12, 17]}}
        for j in range(n)
    ]
    items.append({"id": "blocked", "start": {"index": [0, 5, 0]}, "goal": {"index": [20, 17, 17]}})
    return {"terrain_id": tid, "items": items, **extra}


def comparable(batch: dict) -> list[dict]:
    """A batch's results without what differs between two runs of the same items (ids, timings)."""
    out = []
    for r in batch["results"]:
        r = {k: v for k, v in r.items() if k != "plan_id"}
        if "search" in r:
            r["search"] = {k: v for k, v in r["search"].items() if "elapsed" not in k and "_ms" not in k}
        out.append(r)
    return out


async def poll(client, url: str, until=frozenset({DONE, FAILED, CANCELLED}), timeout_s: float = 30) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        r = await client.get(url)
        assert r.status_code == 200, r.text
        job = r.json()
        if job["state"] in until:
            return job
        assert time.monotonic() < deadline, job
        await asyncio.sleep(0.02)


async def test_local_job_over_http(app, paper_terrain):
    c = app.client
    body = batch_body(paper_terrain, 6, defaults={"wind": {"samples": [{"t_s": 0, "vector_mps": [1, 1, 0]}]}})
    r = await c.post("/v1/plans/batch", json={**body, "async": True})
    assert r.status_code == 202, r.text
    accepted = r.json()
    assert r.headers["location"] == f"/v1/jobs/{accepted['job_id']}"
    assert accepted["state"] == QUEUED and accepted["progress"] == {"done": 0, "total": 7}
    job = await poll(c, r.headers["location"])
    assert job["state"] == DONE and job["progress"] == {"done": 7, "total": 7} and job["error"] is None
    sync = (await c.post("/v1/plans/batch", json=body)).json()
    assert comparable(job["result"]) == comparable(sync)
    assert job["result"]["succeeded"] == 6 and job["result"]["results"][-1]["code"] == "start_blocked"
    plan_id = job["result"]["results"][0]["plan_id"]
    fetched = await c.get(f"/v1/plans/{plan_id}")
    assert fetched.status_code == 200 and fetched.json() == {
        k: v for k, v in job["result"]["results"][0].items() if k not in ("id", "ok")
    }
    # DELETE of a finished job changes nothing.
    again = await c.delete(r.headers["location"])
    assert again.status_code == 200 and again.json()["state"] == DONE and again.json()["result"] is not None


@pytest.mark.parametrize(
    "extra",
    [
        {},
        {"path": "legs", "aircraft": {"profile": "zeng2019_quad"}},
        {"aircraft": {"profile": "zeng2019_quad", "airspeed_mps": [6, 10]}},
    ],
    ids=["waypoints", "legs", "airspeeds"],
)
async def test_local_matrix_job_equals_sync(app, paper_terrain, extra):
    c = app.client
    body = {
        **extra,
        "terrain_id": paper_terrain,
        "points": [
            {"index": [0, 5, 6]},
            {"index": [20, 17, 17]},
            {"index": [4, 4, 7]},
            {"index": [10, 10, 0]},
        ],
        "objective": "time",
    }
    r = await c.post("/v1/matrix", json={**body, "async": True})
    assert r.status_code == 202 and r.json()["progress"] == {"done": 0, "total": 16}
    job = await poll(c, r.headers["location"])
    sync = (await c.post("/v1/matrix", json=body)).json()
    for key in ("flight_time_s", "distance_energy_j", "length_m", "unreachable", "sources", "destinations"):
        assert job["result"][key] == sync[key], key
    assert job["result"]["path"] == sync["path"] == extra.get("path", "waypoints")
    assert job["result"].get("energy_wh") == sync.get("energy_wh")
    assert ("energy_wh" in sync) is ("aircraft" in extra)
    assert job["result"].get("airspeed_mps") == sync.get("airspeed_mps")
    assert ("airspeed_mps" in sync) is ("airspeed_mps" in extra.get("aircraft", {}))
    assert job["result"]["unreachable"], "the blocked point should make pairs unreachable"


async def test_local_cancel(make_app, paper_heights):
    app = await make_app("memory")
    c = app.client
    slow = {"heights_m": paper_heights, "z_max_m": 300}
    tid = (await c.post("/v1/terrains", json=slow)).json()["terrain_id"]
    body = batch_body(tid, 60, defaults={"weights": {"lambda1": 0, "lambda2": 1}, "heuristic": "admissible"})
    r = await c.post("/v1/plans/batch", json={**body, "async": True})
    url = r.headers["location"]
    cancelled = await c.delete(url)
    assert cancelled.status_code == 200 and cancelled.json()["state"] == CANCELLED
    await asyncio.sleep(0.5)
    job = (await c.get(url)).json()
    assert job["state"] == CANCELLED and job["result"] is None
    assert job["progress"]["done"] < job["progress"]["total"] == 61


async def test_unknown_job_and_expiry(make_app, paper_heights):
    app = await make_app("memory", job_ttl_s=1)
    c = app.client
    r = await c.get("/v1/jobs/j_000000000000000000000000")
    assert r.status_code == 404 and r.json()["code"] == "job_not_found"
    assert r.headers["content-type"].startswith("application/problem+json")
    assert (await c.delete("/v1/jobs/nope")).status_code == 404
    tid = (await c.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
    r = await c.post("/v1/plans/batch", json={**batch_body(tid, 1), "async": True})
    await poll(c, r.headers["location"])
    await asyncio.sleep(1.2)
    assert (await c.get(r.headers["location"])).status_code == 404


async def test_local_job_on_a_deleted_terrain_fails(make_app, paper_heights):
    app = await make_app("memory")
    c = app.client
    tid = (await c.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
    work = [BatchItemUnit(index=0, item_id="a", detail="full", problem={"code": "x"})]
    await c.delete(f"/v1/terrains/{tid}")
    accepted = await app.state.jobs.submit("batch", {"terrain_id": tid}, work)
    job = await poll(c, f"/v1/jobs/{accepted['job_id']}")
    assert job["state"] == FAILED and job["error"]["code"] == "terrain_not_found"


# ------------------------------------------------------------------------- the actor, in this process


async def test_actor_runs_a_unit_once_and_stores_its_plan(
    make_app, flushed_redis, paper_heights, monkeypatch
):
    from service.execution import queue
    from service.schemas import PlanRequest

    app = await make_app("redis")  # terrains and plans in the suite's Redis, as the workers see them
    tid = (await app.client.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
    settings = Settings(workers=1, redis_url=TEST_REDIS_URL, broker_url=TEST_REDIS_URL)
    monkeypatch.setattr(queue, "_worker", queue.JobWorker(settings))
    task = app.state.plans.task(PlanRequest.model_validate({"terrain_id": tid, **PAPER}))
    work = [
        BatchItemUnit(
            index=i,
            item_id=f"i{i}",
            detail="full",
            task=task.model_copy(update={"plan_id": "p_" + f"{i:x}" * 24}),
        )
        for i in range(2)
    ]
    jobs = queue._worker.jobs
    job_id = new_job_id()
    jobs.create(job_id, "batch", {"terrain_id": tid}, work, 2, 600)

    await asyncio.to_thread(queue.run_job_unit, job_id, 0)
    await asyncio.to_thread(queue.run_job_unit, job_id, 0)  # delivered twice: counted once
    rec = jobs.get(job_id)
    assert (rec["state"], rec["done"]) == (RUNNING, 1)
    sync = (await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER})).json()
    stored = (
        await app.client.get(f"/v1/plans/{work[0].task.plan_id}")
    ).json()  # the API finds the worker's plan
    assert stored["metrics"] == sync["metrics"] and stored["waypoints"] == sync["waypoints"]
    assert jobs.results(job_id)[0]["metrics"] == sync["metrics"]

    assert jobs.cancel(job_id, 60) == CANCELLED
    await asyncio.to_thread(queue.run_job_unit, job_id, 1)  # skipped: nothing runs, nothing is stored
    assert jobs.get(job_id)["done"] == 1
    assert (await app.client.get(f"/v1/plans/{work[1].task.plan_id}")).status_code == 404


def test_actor_redis_errors_are_retried(monkeypatch):
    from redis.exceptions import ConnectionError as RedisConnectionError

    from service.execution import queue

    dead = f"redis://127.0.0.1:{free_port()}/0"
    monkeypatch.setattr(
        queue, "_worker", queue.JobWorker(Settings(workers=1, redis_url=dead, broker_url=dead))
    )
    with pytest.raises(RedisConnectionError):
        queue.run_job_unit(new_job_id(), 0)
    assert queue._retry_when(0, RedisConnectionError("down"))
    assert not queue._retry_when(queue.MAX_RETRIES, RedisConnectionError("down"))  # bounded
    assert not queue._retry_when(0, ValueError("a bug"))  # only Redis errors are retried


def test_actor_gave_up_fails_the_job(flushed_redis, monkeypatch):
    from service.execution import queue

    settings = Settings(workers=1, redis_url=TEST_REDIS_URL, broker_url=TEST_REDIS_URL)
    monkeypatch.setattr(queue, "_worker", queue.JobWorker(settings))
    job_id, _ = make_job(queue._worker.jobs)
    broker = queue.build_broker(settings)
    assert broker.get_actor(queue.ACTOR).options["on_retry_exhausted"] == queue.GAVE_UP
    queue.unit_gave_up({"args": [job_id, 3]}, {"retries": queue.MAX_RETRIES})
    rec = queue._worker.jobs.get(job_id)
    assert (
        rec["state"] == FAILED
        and rec["error"]["code"] == "unavailable"
        and "unit 3" in rec["error"]["detail"]
    )
    broker.client.close()


async def test_readyz_tells_whether_the_broker_answers(make_app, flushed_redis):
    dead = await make_app("redis", broker_url=f"redis://127.0.0.1:{free_port()}/0")
    r = await dead.client.get("/readyz")
    assert r.status_code == 503
    assert r.json()["jobs"].startswith("down") and r.json()["jobs_kind"] == "dramatiq"
    live = await make_app("redis", broker_url=TEST_REDIS_URL)
    r = await live.client.get("/readyz")
    assert r.status_code == 200 and r.json()["jobs"] == "up"
    local = await make_app("memory")
    assert (await local.client.get("/readyz")).json()["jobs_kind"] == "local"


@pytest.mark.parametrize(
    ("field", "value"),
    [("done", "abc"), ("context", "{not json"), ("state", "exploded"), ("kind", "poem"), ("total", "")],
    ids=["done-not-a-number", "context-not-json", "state-outside-the-enum", "kind-unknown", "total-empty"],
)
async def test_a_corrupt_job_record_reads_as_a_failed_job_not_a_500(make_app, flushed_redis, field, value):
    app = await make_app("redis", broker_url=TEST_REDIS_URL)
    store = RedisJobStore(TEST_REDIS_URL)
    job_id, _ = make_job(store)
    flushed_redis.hset(job_key(job_id), field, value)
    r = await app.client.get(f"/v1/jobs/{job_id}")
    assert r.status_code == 200, r.text
    assert r.json()["state"] == "failed" and r.json()["error"]["code"] == "unavailable"
    store.close()


async def test_a_job_key_of_another_type_and_results_of_the_wrong_shape(make_app, flushed_redis):
    app = await make_app("redis", broker_url=TEST_REDIS_URL)
    store = RedisJobStore(TEST_REDIS_URL)
    flushed_redis.set(job_key("j_" + "0" * 24), b"a string, not a hash")
    r = await app.client.get("/v1/jobs/j_" + "0" * 24)
    assert r.status_code == 200 and r.json()["state"] == "failed", r.text
    job_id, work = make_job(store, count=2, n=1)
    for index in range(2):
        store.record(job_id, index, {"row": index, "nothing": "a matrix row would have"}, 1, 60)
    assert store.get(job_id)["state"] == DONE
    r = await app.client.get(f"/v1/jobs/{job_id}")
    assert r.status_code == 200 and r.json()["state"] == "failed", r.text
    flushed_redis.hset(results_key(job_id), "x", "not json")  # an entry that does not parse is no result
    assert len(store.results(job_id)) == 2
    store.close()


async def test_readyz_warns_when_the_broker_keeps_nothing_on_disk(make_app, flushed_redis):
    """The suite's Redis runs without an append-only file: as a broker it would lose accepted jobs on
    a restart, and /readyz says so (still ready: it works)."""
    assert flushed_redis.config_get("appendonly")["appendonly"] == "no"
    broker = await make_app("redis", broker_url=TEST_REDIS_URL)
    r = await broker.client.get("/readyz")
    assert r.status_code == 200 and any("appendonly" in w for w in r.json()["warnings"])
    local = await make_app("memory")
    assert (await local.client.get("/readyz")).json()["warnings"] == []
