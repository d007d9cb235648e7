"""What a fault costs: the plans and jobs it fails or loses, and what it leaves behind (processes
still alive, shared-memory segments and named semaphores still in /dev/shm).

Runs real ``python -m service`` processes (and a redis-server) on loopback, the code on ``PYTHONPATH``
so that the same script measures two checkouts, and prints one table, a row per fault and round.  Not
a test: the fault suites assert the behaviour, this counts it.

    PYTHONPATH=. taskset -c 0 python benchmarks/faults.py [--rounds 1]

- planner SIGKILL: two planner processes, four slow plans in flight (two running, two queued), one
  process SIGKILLed mid-plan.
- API SIGKILL: four slow plans in flight, then the API process alone SIGKILLed.
- API + tracker SIGKILL: the same with the API's whole group SIGKILLed (multiprocessing's resource
  tracker too, as a container's or a systemd unit's kill does).
- Redis SIGKILL, empty: two service processes on one Redis, plans and async batch jobs sent to both;
  Redis SIGKILLed mid-load and started again empty on its port (a row for the plans, one for the jobs).
- downwind-worker SIGKILL: an API on a broker, two ``downwind-worker`` processes sharing an async
  batch job of slow items; one worker's whole group SIGKILLed while it holds a unit.  The job must
  finish, every item in it exactly once.

*sent*: the plans or jobs asked for; *failed*: answered with an error (a 503, retryable), or a job
that ended other than ``done``; *lost*: no answer (the connection dropped), or a plan or job answered
and then no longer to be had (its id 404 on the other process, a job that never finishes, or one whose
result lacks an item or repeats one).  *left*: the processes the service started still alive 5 s after
it ended, and its segments and named semaphores (named for it, service/segments.py) still in /dev/shm
once a new service has started (after a SIGKILL) or once it has stopped (SIGTERM).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import httpx
from _processes import free_port, start_service

from core.scenarios import hilly_heights

SHM_DIR = Path("/dev/shm")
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
#: A plan of a few milliseconds, for load: the paper's 21 x 21 stand-in terrain.
QUICK_TERRAIN = {"heights_m": hilly_heights().tolist()}
QUICK_PLAN = {
    "start": {"index": [0, 5, 6]},
    "goal": {"index": [20, 17, 17]},
    "wind": {"samples": [{"t_s": 0, "vector_mps": [1, 1, 1]}]},
}
#: Searches of a few milliseconds each for the job workers, with the default time objective (the weights
#: and heuristic are the weighted objective's, unused here).
JOB_TERRAIN = {"heights_m": hilly_heights(60, 60, 200.0, hills=8, seed=3).tolist(), "z_max_m": 260}
JOB_DEFAULTS = {
    "weights": {"lambda1": 0, "lambda2": 1},
    "heuristic": "admissible",
    "neighborhood": "full26",
    "wind": {"samples": [{"t_s": 0, "vector_mps": [-3, -3, 0]}]},
}
#: How old a dead worker's heartbeat is before its units go to another (DOWNWIND_JOB_HEARTBEAT_TIMEOUT_S).
WORKER_HEARTBEAT_S = "3"
FINISHED = ("done", "failed", "cancelled")
BATCH_ITEMS = [
    {"id": f"item{i}", "start": {"index": [0, 5, 6]}, "goal": {"index": [20, 17 - i, 17]}} for i in range(5)
]


def descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (from /proc)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            children.setdefault(int(stat.rsplit(")", 1)[1].split()[1]), []).append(int(entry.name))
    out, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.add(child)
            todo.append(child)
    return out


def alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def planner_pids(api_pid: int) -> list[int]:
    """The API's planner processes: its spawned children other than multiprocessing's resource tracker."""
    return sorted(p for p in descendants(api_pid) if "resource_tracker" not in cmdline(p))


def shm_entries() -> set[str]:
    return set(os.listdir(SHM_DIR))


class Service:
    def __init__(self, workers: int, env: dict[str, str] | None = None) -> None:
        self.proc, self.url = start_service({"DOWNWIND_WORKERS": str(workers), **(env or {})}, timeout_s=300)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                for pid in descendants(self.proc.pid):
                    os.kill(pid, signal.SIGKILL)
                self.proc.kill()
                self.proc.wait()


@dataclass
class Row:
    """One fault's cost: requests sent, failed (an error answer), lost (no answer, or gone later), and
    what the service left (processes, /dev/shm segments, named semaphores)."""

    fault: str
    unit: str = "plans"
    sent: int = 0
    failed: int = 0
    lost: int = 0
    processes: int = 0
    segments: int = 0
    semaphores: int = 0
    #: False for a second row of one round, whose leftovers its first row counts.
    counts_left: bool = True

    def cells(self) -> list[str]:
        left = f"{self.processes} processes, {self.segments} segments, {self.semaphores} semaphores"
        left = left if self.counts_left else "(the row above)"
        return [self.fault, f"{self.sent} {self.unit}", str(self.failed), str(self.lost), left]


COLUMNS = ["fault", "sent", "failed", "lost", "left"]


def own_shm(api_pid: int) -> tuple[set[str], set[str]]:
    """The segments and the named semaphores in /dev/shm named for this API process."""
    names = shm_entries()
    segments = {n for n in names if re.match(rf"dw{api_pid}_[0-9a-f]{{6}}_", n)}
    semaphores = {n for n in names if re.match(rf"sem\.dw{api_pid}_[0-9a-f]{{6}}_mp-", n)}
    return segments, semaphores


def slow_plans(c: httpx.Client, s: Service, tid: str, n: int) -> tuple[list[threading.Thread], list]:
    """``n`` slow plans sent at once from threads, started once all are in the pool; their answers
    (a status code, or None for no answer) are appended to the list as they come."""
    answers: list[int | None] = []

    def one() -> None:
        try:
            answers.append(c.post(s.url + "/v1/plans", json={"terrain_id": tid, **SLOW_PLAN}).status_code)
        except httpx.HTTPError:
            answers.append(None)

    threads = [threading.Thread(target=one) for _ in range(n)]
    for t in threads:
        t.start()
    deadline = time.monotonic() + 20
    while f"downwind_pool_pending {n}.0" not in c.get(s.url + "/metrics").text:
        if time.monotonic() > deadline:
            raise RuntimeError(f"the {n} plans never reached the pool")
        time.sleep(0.005)
    time.sleep(0.1)  # both processes are searching
    return threads, answers


def tally(row: Row, answers: list) -> None:
    row.sent += len(answers)
    row.failed += sum(a is not None and a >= 400 for a in answers)
    row.lost += sum(a is None for a in answers)


def left_after_stop(row: Row, *services: Service) -> None:
    """Stop the services (SIGTERM) and count what each left."""
    started = {pid for s in services for pid in descendants(s.proc.pid)}
    for s in services:
        s.stop()
    time.sleep(5)
    row.processes += sum(alive(p) for p in started)
    for s in services:
        segments, semaphores = own_shm(s.proc.pid)
        row.segments += len(segments)
        row.semaphores += len(semaphores)


def planner_death_round() -> Row:
    """Four slow plans in flight when one of two planner processes is SIGKILLed."""
    row = Row("planner SIGKILL")
    s = Service(workers=2)
    try:
        with httpx.Client(timeout=120) as c:
            tid = c.post(s.url + "/v1/terrains", json=SLOW_TERRAIN).json()["terrain_id"]
            threads, answers = slow_plans(c, s, tid, 4)
            os.kill(planner_pids(s.proc.pid)[0], signal.SIGKILL)
            for t in threads:
                t.join(timeout=120)
        tally(row, answers)
    finally:
        left_after_stop(row, s)
    return row


def api_death_round(whole_group: bool) -> Row:
    """Four slow plans in flight when the API process is SIGKILLed, alone or with everything it
    started (``whole_group``: a container's or a unit's kill)."""
    row = Row("API + tracker SIGKILL" if whole_group else "API SIGKILL")
    s = Service(workers=2)
    with httpx.Client(timeout=60) as c:
        tid = c.post(s.url + "/v1/terrains", json=SLOW_TERRAIN).json()["terrain_id"]
        threads, answers = slow_plans(c, s, tid, 4)
        started = descendants(s.proc.pid)
        for pid in started if whole_group else ():
            os.kill(pid, signal.SIGKILL)
        s.proc.kill()
        s.proc.wait()
        for t in threads:
            t.join(timeout=60)
    tally(row, answers)
    time.sleep(5)
    orphans = [p for p in started if alive(p)]
    row.processes = len(orphans)
    restarted = Service(workers=1)
    try:
        segments, semaphores = own_shm(s.proc.pid)
        row.segments, row.semaphores = len(segments), len(semaphores)
    finally:
        restarted.stop()
    # Leave the machine as it was.
    for pid in orphans:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    for name in segments | semaphores:
        (SHM_DIR / name).unlink(missing_ok=True)
    return row


class Redis:
    """A redis-server without persistence on a port of its own; started again empty on the same port."""

    def __init__(self, port: int | None = None) -> None:
        self.port = port or free_port()
        args = ["redis-server", "--port", str(self.port), "--bind", "127.0.0.1", "--save", ""]
        self.proc = subprocess.Popen([*args, "--appendonly", "no"], stdout=subprocess.DEVNULL)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                    return
            except OSError:
                time.sleep(0.05)
        raise RuntimeError("redis-server did not start")

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait()


def redis_restart_round(plans: int = 80, jobs: int = 8) -> list[Row]:
    """Two service processes on one Redis, plans and async batch jobs sent to both from four threads;
    midway Redis is SIGKILLed and started again, empty, on its port.  A row for the plans, one for
    the jobs."""
    plan_row, job_row = (
        Row("Redis SIGKILL, empty"),
        Row("Redis SIGKILL, empty", unit="jobs", counts_left=False),
    )
    redis = Redis()
    env = {"DOWNWIND_REDIS_URL": redis.url, "DOWNWIND_STORE_RETRY_S": "0.2", "DOWNWIND_STORE_RESYNC_S": "0.5"}
    services = [Service(workers=1, env=env) for _ in range(2)]
    try:
        with httpx.Client(timeout=60) as c:
            tid = c.post(services[0].url + "/v1/terrains", json=QUICK_TERRAIN).json()["terrain_id"]
            time.sleep(1)  # both processes have seen this store instance
            made: list[tuple[int, str, str]] = []  # (service index, "plan" or "job", id)
            answers: dict[str, list[int | None]] = {"plan": [], "job": []}

            def send(i: int) -> None:
                which = i % 2
                url = services[which].url
                kind = "job" if i % (plans // jobs) == 0 else "plan"
                try:
                    if kind == "job":
                        body = {"terrain_id": tid, "items": BATCH_ITEMS, "detail": "summary", "async": True}
                        r = c.post(url + "/v1/plans/batch", json=body)
                    else:
                        r = c.post(url + "/v1/plans", json={"terrain_id": tid, **QUICK_PLAN})
                except httpx.HTTPError:
                    answers[kind].append(None)
                    return
                answers[kind].append(r.status_code)
                if r.status_code in (200, 202):
                    made.append((which, kind, r.json()["job_id" if kind == "job" else "plan_id"]))

            with concurrent.futures.ThreadPoolExecutor(4) as threads:
                sent = [threads.submit(send, i) for i in range(plans)]
                while sum(f.done() for f in sent) < plans // 3:
                    time.sleep(0.01)
                redis.kill()
                time.sleep(1)
                redis = Redis(redis.port)
                concurrent.futures.wait(sent)
            tally(plan_row, answers["plan"])
            tally(job_row, answers["job"])
            # What was answered must still be had: a plan from the other process once the stores are
            # given back what they lack, a job from its own process once it has finished.
            deadline = time.monotonic() + 60
            for which, kind, ident in made:
                while True:
                    if kind == "plan":
                        r = c.get(services[1 - which].url + f"/v1/plans/{ident}")
                        settled = r.status_code == 200
                    else:
                        r = c.get(services[which].url + f"/v1/jobs/{ident}")
                        settled = r.status_code == 200 and r.json()["state"] in FINISHED
                        job_row.failed += int(settled and r.json()["state"] != "done")
                    if settled:
                        break
                    if time.monotonic() > deadline:
                        (job_row if kind == "job" else plan_row).lost += 1
                        break
                    time.sleep(0.2)
    finally:
        left_after_stop(plan_row, *services)
        redis.kill()
    return [plan_row, job_row]


class Worker:
    """``downwind-worker`` with one process, in a session of its own (so that its whole group can be
    SIGKILLed, as a container's end does), logging to a file."""

    def __init__(self, redis_url: str, log: Path) -> None:
        self.log = log
        env = {**os.environ, "DOWNWIND_REDIS_URL": redis_url, "DOWNWIND_BROKER_URL": redis_url}
        env["DOWNWIND_JOB_HEARTBEAT_TIMEOUT_S"] = WORKER_HEARTBEAT_S
        args = [sys.executable, "-m", "service.execution.jobworker", "--processes", "1", "--threads", "1"]
        with open(log, "wb") as out:
            self.proc = subprocess.Popen(
                args, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
            )
        deadline = time.monotonic() + 300
        while "Worker process is ready for action" not in log.read_text(errors="replace"):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.kill()
                raise RuntimeError(
                    "downwind-worker did not start:\n" + log.read_text(errors="replace")[-2000:]
                )
            time.sleep(0.1)

    @property
    def dramatiq_id(self) -> bytes:
        """Its process's dramatiq id (in the broker's ack sets)."""
        return re.findall(r"dramatiq id ([0-9a-f-]{36})", self.log.read_text(errors="replace"))[0].encode()

    def kill(self) -> None:
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                pass
        self.kill()


def holds_a_unit(broker_url: str, dramatiq_id: bytes) -> bool:
    """Whether this dramatiq worker has fetched a unit and not acked it (its ack set is not empty)."""
    import redis  # the service's own dependency, here only for a look at the broker

    client = redis.Redis.from_url(broker_url)
    try:
        # dramatiq's ack sets, under the queue's namespace (service.keys.QUEUE_NAMESPACE; run as a script,
        # benchmarks/service.py would shadow the package)
        acks = client.keys(f"*:__acks__.{dramatiq_id.decode()}.*")
        return any(client.scard(k) for k in acks)
    finally:
        client.close()


def worker_death_round(items: int = 16) -> Row:
    """An async batch job shared by two ``downwind-worker`` processes; one of them SIGKILLed (its whole
    group) while it holds a unit.  The job must end ``done`` with every item exactly once."""
    row = Row("downwind-worker SIGKILL", unit="jobs")
    redis = Redis()
    env = {"DOWNWIND_REDIS_URL": redis.url, "DOWNWIND_BROKER_URL": redis.url}
    env["DOWNWIND_JOB_HEARTBEAT_TIMEOUT_S"] = WORKER_HEARTBEAT_S
    api = Service(workers=1, env=env)
    logs = Path(tempfile.mkdtemp(prefix="downwind-faults-"))
    workers = [Worker(redis.url, logs / f"worker-{i}.log") for i in range(2)]
    try:
        with httpx.Client(timeout=60) as c:
            tid = c.post(api.url + "/v1/terrains", json=JOB_TERRAIN).json()["terrain_id"]
            job_items = [
                {"id": f"item-{j}", "start": {"index": [1, 1 + j % 5, 8]}, "goal": {"index": [58, 57 - j, 8]}}
                for j in range(items)
            ]
            body = {"terrain_id": tid, "defaults": JOB_DEFAULTS, "items": job_items, "detail": "summary"}
            r = c.post(api.url + "/v1/plans/batch", json={**body, "async": True})
            row.sent = 1
            if r.status_code != 202:
                row.failed = 1
                return row
            location = api.url + r.headers["location"]
            doomed = workers[0]
            deadline = time.monotonic() + 60
            while (
                not holds_a_unit(redis.url, doomed.dramatiq_id)
                or c.get(location).json()["progress"]["done"] < 2
            ):
                if time.monotonic() > deadline:
                    raise RuntimeError("the worker never held a unit: nothing to kill")
                time.sleep(0.01)
            doomed.kill()
            # The dead worker's unit comes back once its heartbeat is WORKER_HEARTBEAT_S old.
            deadline = time.monotonic() + 120
            while (job := c.get(location).json())["state"] not in FINISHED:
                if time.monotonic() > deadline:
                    row.lost = 1
                    return row
                time.sleep(0.1)
            ids = [item["id"] for item in job["result"]["results"]] if job["state"] == "done" else []
            row.failed = int(job["state"] != "done")
            row.lost = int(job["state"] == "done" and ids != [item["id"] for item in job_items])
    finally:
        started = descendants(api.proc.pid)
        for w in workers:
            w.stop()
        api.stop()
        time.sleep(5)
        row.processes = sum(alive(p) for p in started) + sum(w.proc.poll() is None for w in workers)
        segments, semaphores = own_shm(api.proc.pid)
        row.segments, row.semaphores = len(segments), len(semaphores)
        redis.kill()
        shutil.rmtree(logs, ignore_errors=True)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=1)
    args = parser.parse_args()
    print("| " + " | ".join(COLUMNS) + " |")
    print("|---" * len(COLUMNS) + "|")
    rounds = (
        lambda: [planner_death_round()],
        lambda: [api_death_round(False)],
        lambda: [api_death_round(True)],
        redis_restart_round,
        lambda: [worker_death_round()],
    )
    for _ in range(args.rounds):
        for round_ in rounds:
            for row in round_():
                print("| " + " | ".join(row.cells()) + " |", flush=True)


if __name__ == "__main__":
    main()
