"""Faults: Redis dying mid-run, a worker SIGKILLed, overload, SIGTERM, two processes on one Redis."""

from __future__ import annotations

import asyncio
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

from core.scenarios import hilly_heights
from service.execution.pool import PlannerPool
from tests.conftest import RedisProcess, free_port

PAPER_FIXED = {
    "start": {"index": [0, 5, 6]},
    "goal": {"index": [20, 17, 17]},
    "wind": {"samples": [{"t_s": 0, "vector_mps": [1, 1, 1]}]},
}
#: A plan of 0.1-0.5 s with its straight legs: the default time objective against a 3 m/s headwind over
#: 250 x 250 hills, about 26,000 expansions (the weights and heuristic are the weighted objective's).
SLOW_TERRAIN = {"heights_m": hilly_heights(250, 250, 300.0, hills=20, seed=7).tolist(), "z_max_m": 400}
SLOW_PLAN = {
    "start": {"index": [2, 2, 12]},
    "goal": {"index": [246, 245, 12]},
    "wind": {"samples": [{"t_s": 0, "vector_mps": [-3, -3, 0]}]},
    "weights": {"lambda1": 0, "lambda2": 1},
    "heuristic": "admissible",
    "neighborhood": "full26",
}


@pytest.fixture
def own_pool():
    """A one-worker pool of this test's own, since the test breaks it."""
    pool = PlannerPool(size=1, queue_size=1)
    asyncio.run(pool.start())
    yield pool
    asyncio.run(pool.close())


async def wait_until(predicate, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError("condition not reached")
        await asyncio.sleep(0.005)


async def test_redis_killed_mid_run(make_app, redis_process, paper_heights):
    app = await make_app("memory", redis_url=redis_process.url, store_retry_s=0.2)
    tid = (await app.client.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
    before = (await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_FIXED})).json()
    assert (await app.client.get("/readyz")).status_code == 200

    redis_process.kill()
    # Plans on a terrain this process holds keep working, and stay fetchable from this process.
    r = await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_FIXED})
    assert r.status_code == 200, r.text
    assert r.json()["metrics"] == before["metrics"]
    assert (await app.client.get(f"/v1/plans/{r.json()['plan_id']}")).status_code == 200
    ready = await app.client.get("/readyz")
    assert ready.status_code == 503 and ready.json()["store"].startswith("down")
    # What this process does not hold cannot be had: 503, never a 500.
    r = await app.client.get("/v1/terrains/t_000000000000000000000000")
    assert r.status_code == 503 and r.json()["code"] == "unavailable" and "retry-after" in r.headers
    r = await app.client.post("/v1/terrains", json={"heights_m": [[1.0, 2.0], [3.0, 4.0]]})
    assert r.status_code == 503 and r.json()["code"] == "unavailable"
    assert "downwind_store_errors_total" in (await app.client.get("/metrics")).text

    # A Redis back on the same port: ready again, and new uploads work.
    revived = RedisProcess(port=redis_process.port)
    try:
        await asyncio.sleep(0.3)  # past store_retry_s
        assert (await app.client.get("/readyz")).status_code == 200
        r = await app.client.post("/v1/terrains", json={"heights_m": [[1.0, 2.0], [3.0, 4.0]]})
        assert r.status_code == 201, r.text
    finally:
        revived.kill()


async def test_worker_sigkilled_during_plan(make_app, own_pool, paper_heights):
    app = await make_app("memory", pool=own_pool)
    slow = (await app.client.post("/v1/terrains", json=SLOW_TERRAIN)).json()["terrain_id"]
    tid = (await app.client.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
    in_flight = asyncio.create_task(app.client.post("/v1/plans", json={"terrain_id": slow, **SLOW_PLAN}))
    await wait_until(lambda: own_pool.pending == 1)
    (pid,) = own_pool.worker_pids()
    os.kill(pid, signal.SIGKILL)
    r = await in_flight
    assert r.status_code == 503, r.text
    assert r.json()["code"] == "unavailable" and "retry-after" in r.headers
    # The pool has been rebuilt: the next request succeeds, on a new worker.
    r = await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_FIXED})
    assert r.status_code == 200, r.text
    assert own_pool.worker_pids() and own_pool.worker_pids() != [pid]
    assert (await app.client.get("/readyz")).status_code == 200
    assert "downwind_pool_restarts_total 1.0" in (await app.client.get("/metrics")).text


@pytest.fixture
def two_pool():
    """A two-worker pool of this test's own, with room for two plans to wait."""
    pool = PlannerPool(size=2, queue_size=2)
    asyncio.run(pool.start())
    yield pool
    asyncio.run(pool.close())


@pytest.mark.slow
async def test_a_worker_death_fails_only_its_own_plan(make_app, two_pool, paper_heights):
    app = await make_app("memory", pool=two_pool)
    slow = (await app.client.post("/v1/terrains", json=SLOW_TERRAIN)).json()["terrain_id"]
    tid = (await app.client.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
    before = set(two_pool.worker_pids())
    plans = [
        asyncio.create_task(app.client.post("/v1/plans", json={"terrain_id": slow, **SLOW_PLAN}))
        for _ in range(4)
    ]
    await wait_until(lambda: two_pool.pending == 4)  # two running, two waiting for a process
    await asyncio.sleep(0.1)
    victim = two_pool.worker_pids()[0]
    os.kill(victim, signal.SIGKILL)
    answers = await asyncio.gather(*plans)
    failed = [r for r in answers if r.status_code != 200]
    assert len(failed) == 1, [r.text for r in answers]
    assert failed[0].status_code == 503 and failed[0].json()["code"] == "unavailable"
    assert "retry-after" in failed[0].headers
    ok = [r.json() for r in answers if r.status_code == 200]
    assert all(body["metrics"] == ok[0]["metrics"] for body in ok)  # the same plan, on either process
    # Whole again: the dead process alone was replaced, and both processes take plans.
    after = set(two_pool.worker_pids())
    assert len(after) == 2 and victim not in after and len(after & before) == 1
    assert two_pool.alive()
    again = await asyncio.gather(
        *(app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_FIXED}) for _ in range(2))
    )
    assert [r.status_code for r in again] == [200, 200]
    assert (await app.client.get("/readyz")).status_code == 200
    assert "downwind_pool_restarts_total 1.0" in (await app.client.get("/metrics")).text


async def test_a_cancelled_plan_keeps_its_process_until_it_ends(make_app, own_pool, paper_heights):
    """A caller that stops waiting does not make its process idle: a task queued behind it in that
    process would die with it."""
    app = await make_app("memory", pool=own_pool)
    slow = (await app.client.post("/v1/terrains", json=SLOW_TERRAIN)).json()["terrain_id"]
    tid = (await app.client.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
    abandoned = asyncio.create_task(app.client.post("/v1/plans", json={"terrain_id": slow, **SLOW_PLAN}))
    await wait_until(lambda: own_pool.pending == 1)
    await asyncio.sleep(0.02)  # in its process, which searches for 0.5 s or more
    abandoned.cancel()
    await asyncio.gather(abandoned, return_exceptions=True)
    waiting = asyncio.create_task(app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_FIXED}))
    await wait_until(lambda: own_pool.pending == 1)
    (pid,) = own_pool.worker_pids()
    os.kill(pid, signal.SIGKILL)  # still searching for the abandoned plan
    r = await waiting
    assert r.status_code == 200, r.text
    assert own_pool.worker_pids() != [pid]


async def test_a_plan_that_stops_waiting_gives_its_turn_away(make_app, paper_heights):
    """A plan cancelled while it waits for a process holds none: the next plans get theirs, in turn."""
    pool = PlannerPool(size=1, queue_size=3)
    await pool.start()
    try:
        app = await make_app("memory", pool=pool)
        slow = (await app.client.post("/v1/terrains", json=SLOW_TERRAIN)).json()["terrain_id"]
        tid = (await app.client.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
        running = asyncio.create_task(app.client.post("/v1/plans", json={"terrain_id": slow, **SLOW_PLAN}))
        await wait_until(lambda: pool.pending == 1)
        given_up = asyncio.create_task(app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_FIXED}))
        await wait_until(lambda: pool.pending == 2)
        after = asyncio.create_task(app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_FIXED}))
        await wait_until(lambda: pool.pending == 3)
        given_up.cancel()
        await asyncio.gather(given_up, return_exceptions=True)
        assert (await running).status_code == 200
        assert (await after).status_code == 200
        assert pool.pending == 0
        r = await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_FIXED})
        assert r.status_code == 200, r.text
    finally:
        await pool.close()


async def test_idle_worker_killed_is_replaced_silently(make_app, own_pool, paper_heights):
    app = await make_app("memory", pool=own_pool)
    tid = (await app.client.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
    (pid,) = own_pool.worker_pids()
    os.kill(pid, signal.SIGKILL)
    await asyncio.sleep(0.3)  # the executor notices the death on its own
    assert own_pool.alive()  # a look at it replaces the dead process, which held no task
    assert own_pool.worker_pids() and own_pool.worker_pids() != [pid]
    r = await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_FIXED})
    assert r.status_code == 200, r.text


async def test_deadline_is_enforced(make_app):
    app = await make_app("memory")
    tid = (await app.client.post("/v1/terrains", json=SLOW_TERRAIN)).json()["terrain_id"]
    # The clock is read every 1024 expansions: a millisecond is past by the second look (the search
    # needs about 26 of them), where 20 ms was as long as the whole search on a fast machine.
    r = await app.client.post("/v1/plans", json={"terrain_id": tid, **SLOW_PLAN, "deadline_s": 0.001})
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["code"] == "search_limit" and body["figures"]["limit"] == "deadline"
    assert body["figures"]["deadline_s"] == 0.001


async def test_overload_then_recovery(make_app, own_pool, paper_heights):
    app = await make_app("memory", pool=own_pool)  # 1 worker + a queue of 1: two plans may be pending
    slow = (await app.client.post("/v1/terrains", json=SLOW_TERRAIN)).json()["terrain_id"]
    tid = (await app.client.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
    burst = await asyncio.gather(
        *(app.client.post("/v1/plans", json={"terrain_id": slow, **SLOW_PLAN}) for _ in range(6))
    )
    codes = sorted(r.status_code for r in burst)
    assert codes == [200, 200, 503, 503, 503, 503], codes
    for r in burst:
        if r.status_code == 503:
            assert r.json()["code"] == "overloaded" and r.headers["retry-after"] == "1"
    r = await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_FIXED})
    assert r.status_code == 200
    assert 'downwind_plans_total{outcome="overloaded"} 4.0' in (await app.client.get("/metrics")).text


# ----------------------------------------------------------------------------- real processes


def descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (from /proc)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            children.setdefault(ppid, []).append(int(entry.name))
    out, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.add(child)
            todo.append(child)
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


class ServiceProcess:
    """``python -m service`` on a free port, as an operator would start it."""

    def __init__(self, tmp_path: Path, **env: str) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = tmp_path / f"service-{self.port}.log"
        full_env = {**os.environ, "DOWNWIND_PORT": str(self.port), "DOWNWIND_WORKERS": "1", **env}
        with open(self.log, "wb") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "service"], env=full_env, stdout=out, stderr=subprocess.STDOUT
            )
        deadline = time.monotonic() + 90
        while True:
            try:
                if httpx.get(self.url + "/readyz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.kill()
                raise RuntimeError(f"service did not start:\n{self.log.read_text()}")
            time.sleep(0.1)

    def terminate(self, timeout_s: float = 60) -> int:
        """SIGTERM and wait; returns the exit code."""
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=timeout_s)

    def kill(self) -> None:
        if self.proc.poll() is None:
            for pid in descendants(self.proc.pid):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            self.proc.kill()
            self.proc.wait(timeout=10)


@pytest.fixture
def services(tmp_path):
    started: list[ServiceProcess] = []

    def start(**env: str) -> ServiceProcess:
        s = ServiceProcess(tmp_path, **env)
        started.append(s)
        return s

    yield start
    for s in started:
        # Gracefully first: a SIGKILLed service leaves its pool's named semaphores behind in /dev/shm.
        if s.proc.poll() is None:
            try:
                s.terminate(timeout_s=30)
            except subprocess.TimeoutExpired:
                pass
        s.kill()


@pytest.mark.slow
def test_two_processes_share_one_redis(services, redis_process):
    a = services(DOWNWIND_REDIS_URL=redis_process.url)
    b = services(DOWNWIND_REDIS_URL=redis_process.url)
    heights = hilly_heights().tolist()
    with httpx.Client(timeout=30) as c:
        up = c.post(a.url + "/v1/terrains", json={"heights_m": heights})
        assert up.status_code == 201, up.text
        tid = up.json()["terrain_id"]
        again = c.post(b.url + "/v1/terrains", json={"heights_m": heights})
        assert again.status_code == 201 and again.json()["created"] is False  # b found it in Redis
        r = c.post(b.url + "/v1/plans", json={"terrain_id": tid, **PAPER_FIXED})
        assert r.status_code == 200, r.text
        assert c.get(a.url + f"/v1/plans/{r.json()['plan_id']}").json() == r.json()
        assert c.delete(a.url + f"/v1/terrains/{tid}").status_code == 204
        gone = c.post(b.url + "/v1/plans", json={"terrain_id": tid, **PAPER_FIXED})
        assert gone.status_code == 404 and gone.json()["code"] == "terrain_not_found"


@pytest.mark.slow
def test_sigterm_finishes_in_flight_plan_and_leaves_no_orphans(services):
    s = services()
    with httpx.Client(timeout=60) as c:
        tid = c.post(s.url + "/v1/terrains", json=SLOW_TERRAIN).json()["terrain_id"]
        kids = descendants(s.proc.pid)
        assert kids, "the pool's worker should be a child process"
        result = {}

        def plan() -> None:
            result["r"] = c.post(s.url + "/v1/plans", json={"terrain_id": tid, **SLOW_PLAN})
            result["done"] = time.monotonic()

        t = threading.Thread(target=plan)
        t.start()
        deadline = time.monotonic() + 10
        while "downwind_pool_pending 1.0" not in c.get(s.url + "/metrics").text:
            assert time.monotonic() < deadline, "the plan never reached the pool"
            time.sleep(0.005)
        sent = time.monotonic()
        # uvicorn shuts down gracefully, then re-raises the signal it caught: -SIGTERM is a clean exit.
        assert s.terminate() in (0, -signal.SIGTERM)
        t.join(timeout=30)
    assert result["done"] > sent, "the plan finished before SIGTERM: it did not test an in-flight plan"
    assert result["r"].status_code == 200, result["r"].text
    deadline = time.monotonic() + 10
    while any(alive(pid) for pid in kids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [pid for pid in kids if alive(pid)], "worker processes outlived the service"
    assert "downwind stopped" in s.log.read_text()


def segments_of(pid: int) -> set[str]:
    """The shared-memory segments a service process named for itself (service/segments.py)."""
    return {name for name in os.listdir("/dev/shm") if re.match(rf"dw{pid}_[0-9a-f]{{6}}_", name)}


def semaphores_of(pid: int) -> set[str]:
    """The named semaphores of a service process's planner pool (multiprocessing's queues' locks,
    named under a tag of the API process: service/segments.py)."""
    return {name for name in os.listdir("/dev/shm") if re.match(rf"sem\.dw{pid}_[0-9a-f]{{6}}_mp-", name)}


def wait_for(predicate, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


@pytest.mark.slow
def test_sigkilled_api_leaves_no_process_and_a_restart_no_segment(services, paper_heights):
    with httpx.Client(timeout=60) as c:
        s = services(DOWNWIND_WORKERS="2")
        tid = c.post(s.url + "/v1/terrains", json={"heights_m": paper_heights}).json()["terrain_id"]
        assert c.post(s.url + "/v1/plans", json={"terrain_id": tid, **PAPER_FIXED}).status_code == 200
        started, segments = descendants(s.proc.pid), segments_of(s.proc.pid)
        assert len(started) >= 2, "two planner processes at least"
        s.proc.kill()  # the API alone: its children are left to fend for themselves
        s.proc.wait(timeout=10)
        assert wait_for(lambda: not any(alive(pid) for pid in started), 5), [
            pid for pid in started if alive(pid)
        ]
        assert segments, "the terrain's segment is named for the API process"
        restarted = services()
        assert not segments & set(os.listdir("/dev/shm"))

        # Killed with everything it started, its resource tracker among them (a container's or a unit's
        # SIGKILL), nothing is left to unlink its segments and its pool's named semaphores but the next
        # start.
        tid = c.post(restarted.url + "/v1/terrains", json={"heights_m": paper_heights}).json()["terrain_id"]
        assert c.get(restarted.url + f"/v1/terrains/{tid}").status_code == 200
        segments = segments_of(restarted.proc.pid)
        semaphores = semaphores_of(restarted.proc.pid)
        restarted.kill()
        try:
            assert segments and segments <= set(os.listdir("/dev/shm"))
            # Two queues of one executor per planner process: five locks (service/segments.py).
            assert len(semaphores) >= 5 and semaphores <= set(os.listdir("/dev/shm")), semaphores
            services()
            assert not segments & set(os.listdir("/dev/shm"))
            assert not semaphores & set(os.listdir("/dev/shm"))
        finally:
            for name in semaphores:  # left by a failed assertion above, not by the service
                Path("/dev/shm", name).unlink(missing_ok=True)


async def test_less_said_to_strangers(make_app, redis_process):
    """Problems say what failed, not where: no store address in /readyz, no server path from GDAL."""
    app = await make_app("memory", redis_url=redis_process.url)
    redis_process.kill()
    ready = (await app.client.get("/readyz")).json()
    assert ready["store"].startswith("down") and str(redis_process.port) not in str(ready)
    assert "127.0.0.1" not in str(ready)
    r = await app.client.post(
        "/v1/terrains", files={"file": ("x.tif", b"II*\x00garbage that is not a tiff", "image/tiff")}
    )
    assert r.status_code == 422 and r.json()["code"] == "invalid_raster"
    assert "/vsimem/" not in r.text and "/tmp/" not in r.text
