"""Jobs through the broker, with real processes: a Redis, API servers (`python -m service`) and
`downwind-worker`s, all started here on loopback.

The whole life of a job across two APIs and two workers, a cancel, a worker SIGKILLed mid-job
(its unit goes to another worker, every item is there exactly once) and an API restarted mid-job.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
import redis

from core.scenarios import hilly_heights
from service.execution.queue import QUEUE
from service.keys import QUEUE_NAMESPACE as NAMESPACE
from tests.conftest import RedisProcess, free_port

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("redis-server") is None, reason="redis-server is not on PATH"),
]

REPO = Path(__file__).resolve().parents[2]
HEARTBEAT_S = "3"
FINISHED = ("done", "failed", "cancelled")
#: Searches of a few milliseconds each, with the default time objective (the weights and heuristic are
#: the weighted objective's, unused here).
TERRAIN = {"heights_m": hilly_heights(60, 60, 200.0, hills=8, seed=3).tolist(), "z_max_m": 260}
SLOW = {
    "weights": {"lambda1": 0, "lambda2": 1},
    "heuristic": "admissible",
    "neighborhood": "full26",
    "wind": {"samples": [{"t_s": 0, "vector_mps": [-3, -3, 0]}]},
}


def batch(tid: str, n: int) -> dict:
    items = [
        {"id": f"item-{j}", "start": {"index": [1, 1 + j % 5, 8]}, "goal": {"index": [58, 57 - j, 8]}}
        for j in range(n)
    ]
    return {"terrain_id": tid, "defaults": SLOW, "items": items, "detail": "summary"}


def comparable(result: dict) -> list[dict]:
    """Results without what differs between two runs (plan ids, timings)."""
    out = []
    for r in result["results"]:
        r = {k: v for k, v in r.items() if k != "plan_id"}
        if "search" in r:
            r["search"] = {k: v for k, v in r["search"].items() if not k.endswith("_ms")}
        out.append(r)
    return out


def env_for(redis_url: str, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("DOWNWIND_")}
    env.update(
        DOWNWIND_REDIS_URL=redis_url,
        DOWNWIND_BROKER_URL=redis_url,
        DOWNWIND_WORKERS="1",
        DOWNWIND_JOB_HEARTBEAT_TIMEOUT_S=HEARTBEAT_S,
        PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
        **extra,
    )
    return env


class Proc:
    """A subprocess in a session of its own (so that its whole group can be killed), logging to a file."""

    def __init__(self, args: list[str], env: dict[str, str], log: Path) -> None:
        self.log = log
        with open(log, "ab") as out:
            self.proc = subprocess.Popen(
                args, env=env, cwd=REPO, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
            )

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def wait_for(self, ready, what: str, timeout_s: float = 90) -> None:
        deadline = time.monotonic() + timeout_s
        while not ready():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.kill()
                raise RuntimeError(f"{what} did not start:\n{self.text()[-3000:]}")
            time.sleep(0.1)

    def terminate(self, timeout_s: float = 30) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=timeout_s)

    def kill(self) -> None:
        """SIGKILL the whole process group, as a crashed machine would."""
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(timeout=10)

    def stop(self) -> None:
        try:
            self.terminate()
        except subprocess.TimeoutExpired:
            pass
        self.kill()


class Api(Proc):
    def __init__(self, tmp: Path, redis_url: str, port: int | None = None) -> None:
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = env_for(redis_url, DOWNWIND_HOST="127.0.0.1", DOWNWIND_PORT=str(self.port))
        super().__init__([sys.executable, "-m", "service"], env, tmp / f"api-{self.port}.log")
        self.wait_for(self._ready, "the API")

    def _ready(self) -> bool:
        try:
            return httpx.get(self.url + "/readyz", timeout=1).status_code == 200
        except httpx.HTTPError:
            return False


class Worker(Proc):
    """``downwind-worker`` with one process (call :meth:`ready` before counting on it)."""

    count = 0

    def __init__(self, tmp: Path, redis_url: str) -> None:
        Worker.count += 1
        args = [sys.executable, "-m", "service.execution.jobworker", "--processes", "1", "--threads", "1"]
        super().__init__(args, env_for(redis_url), tmp / f"worker-{Worker.count}.log")

    def ready(self) -> Worker:
        self.wait_for(lambda: "Worker process is ready for action" in self.text(), "downwind-worker")
        return self

    @property
    def ids(self) -> set[bytes]:
        """The dramatiq ids of its processes (in the broker's heartbeats and ack sets)."""
        return {m.encode() for m in re.findall(r"dramatiq id ([0-9a-f-]{36})", self.text())}


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A Redis, two API processes on it, the terrain uploaded, and the batch computed synchronously."""
    tmp = tmp_path_factory.mktemp("jobs")
    server = RedisProcess()
    apis: list[Api] = []
    try:
        apis = [Api(tmp, server.url), Api(tmp, server.url)]
        with httpx.Client(timeout=120) as c:
            up = c.post(apis[0].url + "/v1/terrains", json=TERRAIN)
            assert up.status_code == 201, up.text
            tid = up.json()["terrain_id"]
            body = batch(tid, 16)
            sync = c.post(apis[0].url + "/v1/plans/batch", json=body)
            assert sync.status_code == 200, sync.text
        assert sync.json()["succeeded"] >= 8, sync.json()  # most items are real searches
        yield {"tmp": tmp, "redis": server, "apis": apis, "tid": tid, "body": body, "sync": sync.json()}
    finally:
        for api in apis:
            api.stop()
        server.kill()


@pytest.fixture
def workers(cluster):
    started: list[Worker] = []

    def start(n: int = 1) -> Worker | list[Worker]:
        """Start ``n`` workers at once and wait until each is ready."""
        new = [Worker(cluster["tmp"], cluster["redis"].url) for _ in range(n)]
        started.extend(new)
        for w in new:
            w.ready()
        return new[0] if n == 1 else new

    yield start
    for w in started:
        w.stop()


def submit(c: httpx.Client, api: Api, body: dict) -> str:
    r = c.post(api.url + "/v1/plans/batch", json={**body, "async": True})
    assert r.status_code == 202, r.text
    assert r.json()["state"] == "queued" and r.json()["progress"]["done"] == 0
    return r.headers["location"]


def poll(c: httpx.Client, url: str, until, timeout_s: float = 60) -> tuple[dict, list[dict]]:
    """GET the job until ``until(job)``; returns it and every answer seen."""
    seen = []
    deadline = time.monotonic() + timeout_s
    while True:
        r = c.get(url)
        assert r.status_code == 200, r.text
        seen.append(r.json())
        if until(seen[-1]):
            return seen[-1], seen
        assert time.monotonic() < deadline, f"timed out: {seen[-1]}"
        time.sleep(0.02)


def test_job_life_two_apis_two_workers(cluster, workers):
    a, b = cluster["apis"]
    workers(2)
    with httpx.Client(timeout=30) as c:
        location = submit(c, a, cluster["body"])
        job, seen = poll(c, b.url + location, lambda j: j["state"] in FINISHED)  # read from the other API
        assert job["state"] == "done", job
        assert job["progress"] == {"done": 16, "total": 16} and job["error"] is None
        running = [s["progress"]["done"] for s in seen if s["state"] == "running"]
        assert running and any(0 < d < 16 for d in running), [(s["state"], s["progress"]) for s in seen]
        dones = [s["progress"]["done"] for s in seen]
        assert dones == sorted(dones)  # progress only rises
        assert job["created_at"] <= job["updated_at"]
        assert comparable(job["result"]) == comparable(cluster["sync"])
        # A plan a worker made is served by either API.
        plan_id = next(r["plan_id"] for r in job["result"]["results"] if r["ok"])
        for api in (a, b):
            plan = c.get(api.url + f"/v1/plans/{plan_id}")
            assert plan.status_code == 200 and plan.json()["plan_id"] == plan_id

        # A matrix as a job equals the synchronous matrix.
        points = [{"index": [1, 1, 8]}, {"index": [58, 50, 8]}, {"index": [30, 5, 12]}]
        matrix = {"terrain_id": cluster["tid"], "points": points, "objective": "time"}
        r = c.post(b.url + "/v1/matrix", json={**matrix, "async": True})
        assert r.status_code == 202 and r.json()["progress"] == {"done": 0, "total": 9}
        job, _ = poll(c, a.url + r.headers["location"], lambda j: j["state"] in FINISHED)
        sync = c.post(a.url + "/v1/matrix", json=matrix).json()
        assert job["state"] == "done"
        for key in ("flight_time_s", "distance_energy_j", "length_m", "unreachable", "sources"):
            assert job["result"][key] == sync[key], key


def test_cancel_skips_the_rest(cluster, workers):
    a, b = cluster["apis"]
    workers()
    body = batch(cluster["tid"], 40)
    with httpx.Client(timeout=30) as c:
        location = submit(c, a, body)
        poll(c, a.url + location, lambda j: j["progress"]["done"] >= 2)
        r = c.delete(b.url + location)
        assert r.status_code == 200, r.text
        cancelled = r.json()
        assert cancelled["state"] == "cancelled" and cancelled["result"] is None
        queue = redis.Redis.from_url(cluster["redis"].url)
        deadline = time.monotonic() + 20
        while queue.llen(f"{NAMESPACE}:{QUEUE}") and time.monotonic() < deadline:
            time.sleep(0.05)  # the worker takes the remaining messages and skips them at once
        assert queue.llen(f"{NAMESPACE}:{QUEUE}") == 0
        queue.close()
        later = c.get(a.url + location).json()
        assert later["state"] == "cancelled" and later["progress"] == cancelled["progress"]
        assert later["progress"]["done"] < 40
        # DELETE again: nothing changes.
        assert c.delete(a.url + location).json()["state"] == "cancelled"


def held_units(broker: redis.Redis, worker_ids: set[bytes] | None = None) -> list[bytes]:
    """The ack sets (fetched, unacked units) that are not empty, of the given dramatiq worker ids."""
    keys = [k for k in broker.keys(f"{NAMESPACE}:__acks__.*") if broker.scard(k)]
    if worker_ids is None:
        return keys
    return [k for k in keys if k.split(b"__acks__.", 1)[1].split(b".", 1)[0] in worker_ids]


def wait_holding(broker: redis.Redis, worker_ids: set[bytes] | None = None) -> None:
    deadline = time.monotonic() + 10
    while not held_units(broker, worker_ids):
        assert time.monotonic() < deadline, "the worker holds no unit: nothing would test the redelivery"
        time.sleep(0.005)


def test_worker_killed_mid_job_is_redelivered(cluster, workers):
    a, _ = cluster["apis"]
    broker = redis.Redis.from_url(cluster["redis"].url)
    doomed, _ = workers(2)  # the other one shares the job, and takes over
    doomed_ids = doomed.ids
    assert len(doomed_ids) == 1
    with httpx.Client(timeout=30) as c:
        location = submit(c, a, cluster["body"])
        poll(c, a.url + location, lambda j: j["progress"]["done"] >= 2)
        wait_holding(broker, doomed_ids)
        doomed.kill()  # SIGKILL to its whole process group, with a unit in hand
        at_kill = c.get(a.url + location).json()
        assert at_kill["state"] == "running" and at_kill["progress"]["done"] < 16
        assert held_units(broker, doomed_ids), "the dead worker's unit should wait for its redelivery"
        # The dead worker's unacked unit comes back once its heartbeat is HEARTBEAT_S old.
        job, _ = poll(c, a.url + location, lambda j: j["state"] in FINISHED, timeout_s=60)
        # A unit whose result was recorded just before the kill, but not acked, finishes the job
        # without its redelivery; the redelivery still comes (and counts nothing): wait for it.
        deadline = time.monotonic() + 4 * float(HEARTBEAT_S) + 10
        while held_units(broker, doomed_ids) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not held_units(broker, doomed_ids)
        assert c.get(a.url + location).json()["progress"] == {"done": 16, "total": 16}
    broker.close()
    assert job["state"] == "done" and job["progress"] == {"done": 16, "total": 16}
    results = job["result"]["results"]
    assert [r["id"] for r in results] == [f"item-{j}" for j in range(16)]  # each item exactly once
    assert comparable(job["result"]) == comparable(cluster["sync"])


def test_worker_sigterm_finishes_the_unit_in_hand(cluster, workers):
    a, _ = cluster["apis"]
    leaving, _ = workers(2)
    broker = redis.Redis.from_url(cluster["redis"].url)
    with httpx.Client(timeout=30) as c:
        location = submit(c, a, cluster["body"])
        poll(c, a.url + location, lambda j: j["progress"]["done"] >= 2)
        wait_holding(broker, leaving.ids)
        assert leaving.terminate(timeout_s=30) == 0
        assert "Worker has been shut down" in leaving.text()
        assert not held_units(broker, leaving.ids), "a worker stopped by SIGTERM leaves no unit unacked"
        job, _ = poll(c, a.url + location, lambda j: j["state"] in FINISHED, timeout_s=60)
    broker.close()
    assert job["state"] == "done" and comparable(job["result"]) == comparable(cluster["sync"])


def test_job_on_a_deleted_terrain_fails(cluster, workers):
    a, b = cluster["apis"]
    with httpx.Client(timeout=30) as c:
        up = c.post(a.url + "/v1/terrains", json={"heights_m": hilly_heights(seed=11).tolist()})
        tid = up.json()["terrain_id"]
        body = {
            "terrain_id": tid,
            "items": [{"id": "x", "start": {"index": [0, 5, 6]}, "goal": {"index": [20, 17, 17]}}],
        }
        location = submit(c, a, body)
        assert c.delete(b.url + f"/v1/terrains/{tid}").status_code == 204
        workers()  # the first worker to look for the terrain finds it gone
        job, _ = poll(c, b.url + location, lambda j: j["state"] in FINISHED)
    assert job["state"] == "failed" and job["result"] is None
    assert job["error"]["code"] == "terrain_not_found" and job["error"]["status"] == 404


def test_api_restarted_mid_job(cluster, workers):
    """Last of the module: it replaces the second API by a new process on the same port."""
    apis = cluster["apis"]
    workers()
    with httpx.Client(timeout=30) as c:
        location = submit(c, apis[1], cluster["body"])
        poll(c, apis[1].url + location, lambda j: j["progress"]["done"] >= 1)
        assert apis[1].terminate() in (0, -signal.SIGTERM)
        apis[1] = Api(cluster["tmp"], cluster["redis"].url, port=apis[1].port)  # same address, new process
        job, _ = poll(c, apis[1].url + location, lambda j: j["state"] in FINISHED)
    assert job["state"] == "done"
    assert comparable(job["result"]) == comparable(cluster["sync"])
