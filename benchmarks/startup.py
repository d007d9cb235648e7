"""How long ``python -m service`` takes to answer, and to answer its first plan, from a checkout.

Starts the service of ``--repo`` with ``--python`` (a fresh virtualenv's, for a fresh install), on a
free loopback port with the in-process store and the default worker count, and prints the seconds from
the start to the first 200 of ``/healthz``, to ``/readyz`` saying ``ready`` (the planner kernel loaded,
or compiled on a fresh install), and to the first plan of the README's "Try it" (the paper terrain
uploaded, then the variable-wind transit planned).  Then, as a process that plans with the library
(``downwind plan --local``, a notebook, a batch script) starts, the seconds from spawning ``python`` to
its exit after importing ``core`` and planning that transit on the terrain's heights.  The kernel's
compiled code is cached beside the sources, so the first run on a fresh clone compiles it and the
later ones only load it.  Not a test: it prints one line per run.

    python benchmarks/startup.py --repo /tmp/rc --python /tmp/rv/bin/python --runs 3
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx


def free_port() -> int:
    """A TCP port on loopback that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def measure(repo: Path, python: str) -> dict[str, float]:
    """One start of the service: seconds to healthz, to ready and to the first plan."""
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("DOWNWIND_", "PYTHONPATH"))}
    env.update({"DOWNWIND_HOST": "127.0.0.1", "DOWNWIND_PORT": str(port)})
    url = f"http://127.0.0.1:{port}"
    body = json.loads((repo / "clients" / "curl" / "plan-variable-wind.json").read_text())
    heights = (repo / "clients" / "curl" / "terrain-paper-21.json").read_bytes()
    began = time.perf_counter()
    proc = subprocess.Popen(
        [python, "-m", "service"], cwd=repo, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    times: dict[str, float] = {}
    try:
        with httpx.Client(base_url=url, timeout=120) as http:
            while "healthz_s" not in times or "ready_s" not in times:
                if proc.poll() is not None:
                    raise RuntimeError(f"python -m service exited with {proc.returncode}")
                try:
                    if "healthz_s" not in times and http.get("/healthz").status_code == 200:
                        times["healthz_s"] = time.perf_counter() - began
                    if "healthz_s" in times and http.get("/readyz").json().get("status") == "ready":
                        times["ready_s"] = time.perf_counter() - began
                except httpx.TransportError:
                    pass
                time.sleep(0.05)
            terrain = http.post("/v1/terrains", content=heights, headers={"Content-Type": "application/json"})
            body["terrain_id"] = terrain.raise_for_status().json()["terrain_id"]
            http.post("/v1/plans", json=body).raise_for_status()
            times["first_plan_s"] = time.perf_counter() - began
    finally:
        proc.terminate()
        proc.wait(timeout=60)
    return times


#: What the library process runs: the README's variable-wind transit on the paper-like terrain.
LIBRARY_PLAN = """
import json
import numpy as np
from core import PlanOptions, VoxelParams, WindSeries, plan, voxelise
heights = np.array(json.load(open("clients/curl/terrain-paper-21.json"))["heights_m"])
wind = WindSeries.from_samples([(0.0, (1.0, 1.0, 1.0)), (20.0, (-1.0, 1.0, 0.0))], interpolation="step")
options = PlanOptions(objective="weighted", lambda1=0.6, lambda2=0.4, neighborhood="forward17")
plan(voxelise(heights, VoxelParams()), (4, 4, 7), (19, 19, 14), wind, options)
"""


def library_plan_s(repo: Path, python: str) -> float:
    """Seconds from spawning ``python`` to its exit after it imported ``core`` and planned one transit."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("DOWNWIND_", "PYTHONPATH"))}
    began = time.perf_counter()
    subprocess.run([python, "-c", LIBRARY_PLAN], cwd=repo, env=env, check=True)
    return time.perf_counter() - began


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repo", type=Path, default=Path(__file__).resolve().parents[1], help="checkout")
    parser.add_argument("--python", default=sys.executable, help="interpreter of the install to start")
    parser.add_argument("--runs", type=int, default=3, help="starts, one after the other")
    args = parser.parse_args()
    for run in range(1, args.runs + 1):
        t = measure(args.repo.resolve(), args.python)
        library_s = library_plan_s(args.repo.resolve(), args.python)
        print(
            f"run {run}: healthz {t['healthz_s']:.1f} s, ready {t['ready_s']:.1f} s, "
            f"first plan {t['first_plan_s']:.1f} s; a library process's plan {library_s:.2f} s",
            flush=True,
        )


if __name__ == "__main__":
    main()
