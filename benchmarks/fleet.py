"""Fleet speed: a 20 x 20 transit matrix and a 200-item batch on a 400 x 400 x 60 terrain, as async jobs
run by one `downwind-worker` and by two, and the one-to-many matrix beside the same pairs planned one by one.

    python benchmarks/fleet.py                     # about 5-10 minutes on 2 cores
    python benchmarks/fleet.py --points 8 --items 40 --objective weighted   # a quick look
    python benchmarks/fleet.py --workers 2 --items 0 --methods auto --accuracy exact bounded   # the matrix

It starts its own Redis (a private redis-server on a free port), one API process in broker mode and the
workers (each `downwind-worker --processes 1`), uploads the terrain through the Python client and times
each job from submission to `done` with `Client.wait_for_job`.  The points are seeded random plots at the
transit altitude (level 45, 450 m: the hills reach 400 m, so every pair has a path) and the wind turns
after two minutes, as a scheduler's afternoon forecast would.  Every matrix is checked to be identical
whatever the method and the number of workers.
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from downwind_client import Client

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _terrains import TERRAINS  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
WIND = "0:2,1,0;120:-1,2,0"
LEVEL = 45


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Processes:
    """The benchmark's Redis, API and workers; all stopped on exit."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: list[subprocess.Popen] = []
        self.workers: list[subprocess.Popen] = []

    def start(self, args: list[str], env: dict[str, str], log: str) -> subprocess.Popen:
        out = open(self.tmp / log, "ab")  # noqa: SIM115 - closed with the process
        proc = subprocess.Popen(args, env=env, cwd=REPO, stdout=out, stderr=subprocess.STDOUT)
        self.procs.append(proc)
        return proc

    def stop(self, proc: subprocess.Popen) -> None:
        proc.terminate()
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()

    def close(self) -> None:
        for proc in reversed(self.procs):
            if proc.poll() is None:
                self.stop(proc)


def env_for(redis_url: str, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("DOWNWIND_")}
    env.update(DOWNWIND_REDIS_URL=redis_url, DOWNWIND_BROKER_URL=redis_url, DOWNWIND_WORKERS="1", **extra)
    return env


def wait_until(ready, what: str, timeout_s: float = 120) -> None:
    deadline = time.monotonic() + timeout_s
    while not ready():
        if time.monotonic() > deadline:
            raise SystemExit(f"{what} did not come up within {timeout_s:.0f} s")
        time.sleep(0.2)


def plots(terrain, count: int, seed: int) -> list[list[int]]:
    """``count`` distinct free voxels at the transit level, seeded."""
    rng = np.random.default_rng(seed)
    nx, ny, _ = terrain.shape
    out: list[list[int]] = []
    while len(out) < count:
        i, j = (int(v) for v in rng.integers(0, [nx, ny]))
        if terrain.is_free((i, j, LEVEL)) and [i, j, LEVEL] not in out:
            out.append([i, j, LEVEL])
    return out


def run_job(dw: Client, submit) -> tuple[float, dict]:
    began = time.perf_counter()
    job = submit()
    result = dw.wait_for_job(job, poll_s=0.2)
    return time.perf_counter() - began, result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=20, help="matrix points (default 20: a 20 x 20 matrix)")
    ap.add_argument("--items", type=int, default=200, help="batch items (default 200)")
    ap.add_argument("--objective", default="time", choices=["time", "weighted", "distance"])
    ap.add_argument("--neighborhood", default="forward17", choices=["forward17", "full26"])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts to run")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument(
        "--methods",
        nargs="+",
        default=["auto", "pairwise"],
        choices=["auto", "pairwise"],
        help="matrix methods (pairwise runs with the most workers only)",
    )
    ap.add_argument(
        "--accuracy",
        nargs="+",
        default=["exact"],
        choices=["exact", "bounded"],
        help="matrix accuracies; bounded needs --objective time and runs with method auto",
    )
    ap.add_argument(
        "--path",
        nargs="+",
        default=["waypoints"],
        choices=["waypoints", "legs"],
        help="what the matrix cells measure: the lattice path, or the straight legs (exact accuracy only)",
    )
    args = ap.parse_args()
    if shutil.which("redis-server") is None:
        raise SystemExit("redis-server is not on PATH")

    spec = TERRAINS["400x400x60 hills"]
    terrain = spec.build()
    points = plots(terrain, args.points, args.seed)
    ends = plots(terrain, 2 * args.items, args.seed + 2)  # batch transits: their own plots
    items = [{"id": f"t{n}", "start": ends[2 * n], "goal": ends[2 * n + 1]} for n in range(args.items)]
    fields = {"wind": WIND, "objective": args.objective, "neighborhood": args.neighborhood}

    tmp = Path(tempfile.mkdtemp(prefix="downwind-fleet-"))
    procs = Processes(tmp)
    rows: list[tuple[str, int, float, int]] = []
    matrices: dict[tuple[str, int], dict] = {}
    try:
        redis_port = free_port()
        procs.start(
            [
                "redis-server",
                "--port",
                str(redis_port),
                "--bind",
                "127.0.0.1",
                "--save",
                "",
                "--appendonly",
                "no",
            ],
            {**os.environ},
            "redis.log",
        )
        redis_url = f"redis://127.0.0.1:{redis_port}/0"
        api_port = free_port()
        procs.start(
            [sys.executable, "-m", "service"],
            env_for(redis_url, DOWNWIND_PORT=str(api_port), DOWNWIND_HOST="127.0.0.1"),
            "api.log",
        )
        base = f"http://127.0.0.1:{api_port}"
        with Client(base, timeout=300) as dw:
            wait_until(lambda: _ready(dw), "the API")
            tid = dw.upload_terrain(terrain.heights_m.tolist(), cell_m=10, dz_m=10, z_max_m=spec.z_max_m)[
                "terrain_id"
            ]
            print(
                f"terrain {tid}: {'x'.join(map(str, terrain.shape))} voxels, {terrain.free_voxels} free; "
                f"{args.points} matrix points and {args.items} batch transits at {LEVEL * 10} m; "
                f"objective {args.objective}, {args.neighborhood}, wind {WIND}",
                flush=True,
            )
            for n_workers in sorted(set(args.workers)):
                workers = [
                    procs.start(
                        [sys.executable, "-m", "service.execution.jobworker", "--processes", "1"],
                        env_for(redis_url),
                        f"worker-{n_workers}-{w}.log",
                    )
                    for w in range(n_workers)
                ]
                for w in range(n_workers):
                    log = tmp / f"worker-{n_workers}-{w}.log"
                    wait_until(
                        lambda log=log: "ready for action" in log.read_text(errors="replace"), "a worker"
                    )
                runs = [
                    ("auto" if a == "bounded" else m, a, p)
                    for p in args.path
                    for a in args.accuracy
                    for m in args.methods
                    if not (a == "bounded" and p == "legs")  # legs are the exact cells' only
                ]
                runs = list(
                    dict.fromkeys(r for r in runs if r[0] == "auto" or n_workers == max(args.workers))
                )
                for method, accuracy, path in runs:
                    wall, result = run_job(
                        dw,
                        lambda method=method, accuracy=accuracy, path=path: dw.matrix(
                            tid, points, method=method, accuracy=accuracy, path=path, async_=True, **fields
                        ),
                    )
                    how = f"{result['method']}, {accuracy}, {path}, {result['searches']} searches"
                    name = f"matrix {args.points}x{args.points} ({how})"
                    rows.append((name, n_workers, wall, args.points * args.points))
                    matrices[(method, accuracy, path, n_workers)] = result
                    cells = args.points * args.points
                    print(
                        f"  {name}, {n_workers} worker(s): {wall:.1f} s, "
                        f"{result['expanded'] / cells:.0f} expansions per cell",
                        flush=True,
                    )
                    if accuracy == "bounded":
                        print(f"    widest bound: upper/lower = {_widest(result):.10f}", flush=True)
                if args.items == 0:
                    for proc in workers:
                        procs.stop(proc)
                    continue
                wall, result = run_job(
                    dw,
                    lambda: dw.plan_batch(
                        tid, items, defaults=_defaults(fields), detail="summary", async_=True
                    ),
                )
                failed = result["failed"]
                rows.append((f"batch {args.items} items ({failed} failed)", n_workers, wall, args.items))
                print(f"  batch, {n_workers} worker(s): {wall:.1f} s", flush=True)
                for proc in workers:
                    procs.stop(proc)
    finally:
        procs.close()

    # Exact matrices are identical whatever the method and workers; a bounded one's cells may be
    # other paths of least time, so it is held to its bounds (and those to the exact times) instead.
    # Legs matrices are held to each other alike (their cells are the exact cells' legs).
    keys = ("flight_time_s", "distance_energy_j", "length_m")
    identical = True
    for kind in args.path:
        same = [m for (_, accuracy, path, _), m in matrices.items() if accuracy == "exact" and path == kind]
        identical = identical and all(m[key] == same[0][key] for m in same for key in keys)
    exact = [m for (_, a, p, _), m in matrices.items() if a == "exact" and p == "waypoints"]
    for (_, accuracy, _, _), m in matrices.items():
        if accuracy == "bounded" and exact:
            identical = identical and _holds(m, exact[0]["flight_time_s"])
    print()
    print("| run | workers | wall s | per pair ms | speed-up from the second worker |")
    print("|---|---:|---:|---:|---:|")
    for name, n_workers, wall, count in rows:
        one = next((w for nm, nw, w, _ in rows if nm == name and nw == 1), None)
        speedup = f"{one / wall:.2f}x" if one is not None and n_workers == 2 else ""
        print(f"| {name} | {n_workers} | {wall:.1f} | {1000 * wall / count:.1f} | {speedup} |")
    two = max(args.workers)
    if ("pairwise", "exact", "waypoints", two) in matrices and (
        "auto",
        "exact",
        "waypoints",
        two,
    ) in matrices:
        auto = next(w for nm, nw, w, _ in rows if "one_to_many, exact, waypoints" in nm and nw == two)
        pair = next(w for nm, nw, w, _ in rows if "pairwise, exact, waypoints" in nm and nw == two)
        print(
            f"\none-to-many vs one by one ({two} workers): {auto:.1f} s vs {pair:.1f} s = {pair / auto:.2f}x"
        )
    lattice = matrices.get(("auto", "exact", "waypoints", two))
    legs = matrices.get(("auto", "exact", "legs", two))
    if lattice is not None and legs is not None:
        pairs = [
            (a, b)
            for ra, rb in zip(legs["flight_time_s"], lattice["flight_time_s"], strict=True)
            for a, b in zip(ra, rb, strict=True)
            if a is not None and b is not None and b > 0.0
        ]
        ratios = [a / b for a, b in pairs]
        print(
            f"\nlegs vs lattice flight time per pair: mean {sum(ratios) / len(ratios):.3f}, "
            f"least {min(ratios):.3f}, greatest {max(ratios):.3f} ({len(ratios)} pairs)"
        )
    print(
        "all exact matrices identical (methods and worker counts), every exact time within the bounded "
        f"cells' bounds: {'yes' if identical else 'NO'}"
    )
    return 0 if identical else 1


def _widest(result: dict) -> float:
    """The largest upper / lower bound of a bounded matrix's cells (1 where both are 0)."""
    widest = 1.0
    for uppers, lowers in zip(result["flight_time_s"], result["flight_time_lower_s"], strict=True):
        for upper, lower in zip(uppers, lowers, strict=True):
            if upper is not None and lower:
                widest = max(widest, upper / lower)
    return widest


def _holds(bounded: dict, exact_times: list) -> bool:
    """Whether every exact time lies within the bounded cell's bounds (the exact plan is the least time
    up to the kernel's tie tolerance, 1e-12 relative), and every bound within 1 %."""
    rows = zip(bounded["flight_time_s"], bounded["flight_time_lower_s"], exact_times, strict=True)
    for uppers, lowers, times in rows:
        for upper, lower, t in zip(uppers, lowers, times, strict=True):
            if (t is None) != (upper is None):
                return False
            if t is not None and not (lower <= t <= upper * (1 + 1e-12) and upper <= 1.01 * lower + 1e-12):
                return False
    return True


def _defaults(fields: dict) -> dict:
    from downwind_client import wind_body

    return {
        "wind": wind_body(fields["wind"]),
        "objective": fields["objective"],
        "neighborhood": fields["neighborhood"],
    }


def _ready(dw: Client) -> bool:
    try:
        dw.health()
        return True
    except Exception:  # noqa: BLE001 - not up yet
        return False


if __name__ == "__main__":
    sys.exit(main())
