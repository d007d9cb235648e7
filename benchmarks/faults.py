"""What a process's death costs: plans lost when a planner process dies, and what a SIGKILLed API
leaves behind (planner processes still alive, shared-memory segments still in /dev/shm).

Runs real ``python -m service`` processes on loopback (the code on ``PYTHONPATH``, so the same
script measures two checkouts) and prints one table.  Not a test: the fault suite asserts the
behaviour, this counts it.

    PYTHONPATH=. taskset -c 0 python benchmarks/faults.py [--rounds 3]

1. Worker death: two planner processes, four slow plans in flight (two running, two queued),
   one process SIGKILLed mid-plan.  Counts the plans that fail.
2. API death: a terrain uploaded and planned on, then the API process (not its children)
   SIGKILLed.  Counts, after 5 s, the processes it had started that are still alive, and the
   segments and named semaphores of its own left in /dev/shm (those its processes mapped); then
   starts a new service and counts those segments again.
3. The same with the API's whole group SIGKILLed (multiprocessing's resource tracker too, as a
   container's or a systemd unit's kill does).
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import threading
import time
from pathlib import Path

import httpx
from _processes import start_service

from core.scenarios import hilly_heights

SHM_DIR = Path("/dev/shm")
#: A search of about 2.5 M expansions (0.5-2 s): λ = (0, 1) with the admissible heuristic is blind.
SLOW_TERRAIN = {"heights_m": hilly_heights(250, 250, 300.0, hills=20, seed=7).tolist(), "z_max_m": 400}
SLOW_PLAN = {
    "start": {"index": [2, 2, 12]},
    "goal": {"index": [246, 245, 12]},
    "wind": {"samples": [{"t_s": 0, "vector_mps": [-3, -3, 0]}]},
    "weights": {"lambda1": 0, "lambda2": 1},
    "heuristic": "admissible",
    "neighborhood": "full26",
}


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


def mapped_shm(pids: set[int]) -> set[str]:
    """The /dev/shm files (segments and named semaphores) these processes have mapped: theirs, unlike a
    before/after listing, which other programs on the machine change too."""
    names: set[str] = set()
    for pid in pids:
        try:
            maps = Path(f"/proc/{pid}/maps").read_text()
        except OSError:
            continue
        names.update(re.findall(r"/dev/shm/(\S+)", maps))
    return names


class Service:
    def __init__(self, workers: int) -> None:
        self.proc, self.url = start_service({"DOWNWIND_WORKERS": str(workers)}, timeout_s=300)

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


def worker_death_round() -> tuple[int, int]:
    """Plans failed and succeeded of four in flight when one of two planner processes is SIGKILLed."""
    s = Service(workers=2)
    try:
        with httpx.Client(timeout=120) as c:
            tid = c.post(s.url + "/v1/terrains", json=SLOW_TERRAIN).json()["terrain_id"]
            codes: list[int] = []
            threads = [
                threading.Thread(
                    target=lambda: codes.append(
                        c.post(s.url + "/v1/plans", json={"terrain_id": tid, **SLOW_PLAN}).status_code
                    )
                )
                for _ in range(4)
            ]
            for t in threads:
                t.start()
            deadline = time.monotonic() + 20
            while "downwind_pool_pending 4.0" not in c.get(s.url + "/metrics").text:
                if time.monotonic() > deadline:
                    raise RuntimeError("the four plans never reached the pool")
                time.sleep(0.005)
            time.sleep(0.1)  # both processes are searching
            os.kill(planner_pids(s.proc.pid)[0], signal.SIGKILL)
            for t in threads:
                t.join(timeout=120)
        failed = sum(code != 200 for code in codes)
        return failed, len(codes) - failed
    finally:
        s.stop()


def api_death_round(whole_group: bool) -> tuple[int, int, int, int]:
    """SIGKILL of the API process alone, or of it and everything it started (``whole_group``: a
    container's or a unit's kill).  Returns the processes it started still alive 5 s later, its
    segments left in /dev/shm then, those still there once a new service has started, and the named
    semaphores it left."""
    s = Service(workers=2)
    with httpx.Client(timeout=60) as c:
        tid = c.post(s.url + "/v1/terrains", json=SLOW_TERRAIN).json()["terrain_id"]
        c.post(s.url + "/v1/plans", json={"terrain_id": tid, **SLOW_PLAN})
    started = descendants(s.proc.pid)
    created = mapped_shm({s.proc.pid, *started})
    for pid in started if whole_group else ():
        os.kill(pid, signal.SIGKILL)
    s.proc.kill()
    s.proc.wait()
    time.sleep(5)
    orphans = [p for p in started if alive(p)]
    left = created & shm_entries()
    segments_left = [n for n in left if not n.startswith("sem.")]
    semaphores_left = [n for n in left if n.startswith("sem.")]
    restarted = Service(workers=1)
    try:
        after_restart = [n for n in segments_left if (SHM_DIR / n).exists()]
    finally:
        restarted.stop()
    # Leave the machine as it was.
    for pid in orphans:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    for name in left:
        (SHM_DIR / name).unlink(missing_ok=True)
    return len(orphans), len(segments_left), len(after_restart), len(semaphores_left)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    print("Per round: a worker's death (plans failed, ok of 4); the API's SIGKILL, alone and with its group")
    print("(processes alive at 5 s, segments left, segments left after a restart, semaphores left).\n")
    header = "round | failed | ok | API: alive | segments | restarted | sem. | group: segm. | restart | sem."
    print(f"| {header} |")
    print("| --- " * len(header.split("|")) + "|")
    for n in range(args.rounds):
        failed, ok = worker_death_round()
        orphans, segments, after_restart, semaphores = api_death_round(whole_group=False)
        _, group_segments, group_after_restart, group_semaphores = api_death_round(whole_group=True)
        row = [n + 1, failed, ok, orphans, segments, after_restart, semaphores]
        row += [group_segments, group_after_restart, group_semaphores]
        print("| " + " | ".join(map(str, row)) + " |", flush=True)


if __name__ == "__main__":
    main()
