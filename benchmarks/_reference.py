"""Downwind's kernel against the C++ reference kernel, side by side on one CPU.

The reference is a plain C++17 A* of the same planning model, kept outside this repository: give
its ``kernel.cpp`` with ``--reference-source PATH`` or the environment variable
``DOWNWIND_REFERENCE_KERNEL``.  This module builds it with the flags its README gives, writes the
benchmark grid as the raw voxel mask it reads, and times both kernels on the same searches:
per round and case one reference process (its state reused, one untimed warm-up search, then
``repeat`` timed ones) and ``repeat`` searches of one long-lived Downwind process, in alternating
order (reference first in even rounds, Downwind first in odd ones), all on the CPU the script was
pinned to.  Times are search times as each kernel reports them: Downwind's ``search.elapsed_ms``
(the kernel call: labels, open list, path trace not included), the reference's ``median_search_s``
(search and path, state reset included).

    taskset -c 0 python benchmarks/search.py --vs-reference --reference-source PATH/kernel.cpp \
        [--rounds 5 --repeat 3]
"""

from __future__ import annotations

import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
#: Where the reference kernel's source is named when --reference-source is not given.
REFERENCE_ENV = "DOWNWIND_REFERENCE_KERNEL"
COMPILE = ["g++", "-O2", "-march=native", "-ffp-contract=off", "-std=c++17"]

#: The reference's benchmark case: a 400 x 400 hilly terrain of 10 m cells, 61 levels of 10 m (up to
#: 600 m), corner to corner at the lowest level where both corners are free; the wind [1, 1, 1] m/s
#: turns to [-1, 1, 0] m/s at t = 60 s (step).
GRID = {"nx": 400, "ny": 400, "max_height_m": 400.0, "hills": 40, "seed": 7, "z_max_m": 600.0}
WIND_SAMPLES = [(0.0, (1.0, 1.0, 1.0)), (60.0, (-1.0, 1.0, 0.0))]


@dataclass(frozen=True)
class Case:
    """One search, as Downwind's options and as the reference's arguments."""

    label: str
    objective: str
    neighborhood: str
    lambda1: float
    lambda2: float
    heuristic: str  # Downwind's weighted heuristic (``paper`` elsewhere: unused)
    bound: str  # Downwind's time, distance and admissible weighted bound: ``lattice`` or ``free_space``
    reference: tuple[str, ...]


CASES = [
    Case("distance, full26", "distance", "full26", 1.0, 0.0, "paper", "free_space", ("objective=distance",)),
    Case(
        "weighted (0.6, 0.4), admissible, forward17",
        "weighted",
        "forward17",
        0.6,
        0.4,
        "admissible",
        "free_space",
        ("objective=weighted", "heuristic=admissible", "l1=0.6", "l2=0.4"),
    ),
    Case(
        "time, Zermelo, forward17",
        "time",
        "forward17",
        1.0,
        0.0,
        "paper",
        "free_space",
        ("objective=time", "heuristic=zermelo"),
    ),
    Case(
        "time, Zermelo, full26",
        "time",
        "full26",
        1.0,
        0.0,
        "paper",
        "free_space",
        ("objective=time", "heuristic=zermelo"),
    ),
]
#: The same searches with Downwind's lattice bounds, against the reference's free-space ones.
LATTICE_CASES = [
    Case(
        c.label.replace("Zermelo", "lattice bound").replace("admissible", "lattice bound")
        + (" (lattice)" if c.objective == "distance" else ""),
        c.objective,
        c.neighborhood,
        c.lambda1,
        c.lambda2,
        c.heuristic,
        "lattice",
        c.reference,
    )
    for c in CASES
]


def build_terrain():
    """The benchmark terrain and its corner-to-corner endpoints."""
    import core
    from core.scenarios import hilly_heights

    g = GRID
    heights = hilly_heights(g["nx"], g["ny"], g["max_height_m"], hills=g["hills"], seed=g["seed"])
    terrain = core.voxelise(heights, core.VoxelParams(z_max_m=g["z_max_m"]))
    nx, ny, _ = terrain.shape
    level = next(
        k for k in range(terrain.shape[2]) if terrain.free[0, 0, k] and terrain.free[nx - 1, ny - 1, k]
    )
    return terrain, (0, 0, level), (nx - 1, ny - 1, level)


def _our_search(terrain, start, goal, wind, case: Case) -> tuple[float, int, float]:
    """(search seconds, expansions, cost) of one Downwind search."""
    import core
    from core.planner import measure_path, search_path

    options = core.PlanOptions(
        objective=case.objective,  # type: ignore[arg-type]
        lambda1=case.lambda1,
        lambda2=case.lambda2,
        heuristic=case.heuristic,  # type: ignore[arg-type]
        neighborhood=case.neighborhood,  # type: ignore[arg-type]
    )
    voxels, stats = search_path(terrain, start, goal, wind, options, bound=case.bound)
    m, _ = measure_path(terrain.params, voxels, wind, options.aircraft, options.flight_model)
    cost = {
        "time": m.flight_time_s,
        "distance": m.length_m,
        "weighted": case.lambda1 * m.distance_energy_j + case.lambda2 * m.wind_cost,
    }[case.objective]
    return stats.elapsed_ms / 1e3, stats.expanded, cost


def worker() -> None:
    """Downwind's side: reads ``<case index> <lattice 0|1> <repeat>`` lines, answers a JSON line each."""
    import core

    terrain, start, goal = build_terrain()
    wind = core.WindSeries.from_samples(WIND_SAMPLES)
    warmed: set[str] = set()
    print("READY", flush=True)
    for line in sys.stdin:
        index, lattice, repeat = (int(x) for x in line.split())
        case = (LATTICE_CASES if lattice else CASES)[index]
        if case.label not in warmed:  # compile, page faults
            _our_search(terrain, start, goal, wind, case)
            warmed.add(case.label)
        times, expanded, cost = [], 0, math.nan
        for _ in range(repeat):
            seconds, expanded, cost = _our_search(terrain, start, goal, wind, case)
            times.append(seconds)
        print(json.dumps({"s": statistics.median(times), "expanded": expanded, "cost": cost}), flush=True)


def build_reference(build_dir: Path, source: Path) -> Path:
    """Compile the reference kernel into ``build_dir``; the executable's path."""
    if not source.is_file():
        raise SystemExit(f"the reference kernel is not at {source} (--reference-source)")
    if shutil.which("g++") is None:
        raise SystemExit("g++ is needed to build the reference kernel")
    build_dir.mkdir(parents=True, exist_ok=True)
    exe = build_dir / "refkernel"
    subprocess.run([*COMPILE, "-o", str(exe), str(source)], check=True)
    return exe


def _reference_search(exe: Path, raw: Path, shape, start, goal, case: Case, repeat: int) -> dict:
    wind = ",".join(f"{t:g},{w[0]:g},{w[1]:g},{w[2]:g}" for t, w in WIND_SAMPLES)
    cmd = [str(exe), str(raw), *map(str, shape), *map(str, start), *map(str, goal)]
    cmd += [*case.reference, f"neighborhood={case.neighborhood}", f"wind={wind}"]
    cmd += ["reuse=1", "warmup=1", f"repeats={repeat}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode not in (0, 1) or not proc.stdout.strip():
        raise SystemExit(f"reference kernel failed: {proc.stderr.strip()}")
    out = json.loads(proc.stdout)
    return {"s": out["median_search_s"], "expanded": out["expansions"], "cost": out["cost"]}


def main(rounds: int, repeat: int, build_dir: str | None, source: str | None) -> None:
    """Build the reference, run both kernels alternating and print the tables."""
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    if len(cpus) > 1:  # both kernels on one CPU: the first this process may use
        os.sched_setaffinity(0, {cpus[0]})
    build = Path(build_dir) if build_dir else Path(tempfile.mkdtemp(prefix="downwind-refkernel-"))
    began = time.perf_counter()
    source = source or os.environ.get(REFERENCE_ENV)
    if not source:
        sys.exit(
            "the reference kernel is not part of this repository: give its kernel.cpp with "
            f"--reference-source PATH or {REFERENCE_ENV}=PATH"
        )
    exe = build_reference(build, Path(source))
    print(f"... reference built in {time.perf_counter() - began:.1f} s: {exe}", file=sys.stderr)

    sys.path[:0] = [str(ROOT), str(HERE)]
    terrain, start, goal = build_terrain()
    raw = build / "grid.raw"
    raw.write_bytes((terrain.free != 0).astype("uint8").tobytes(order="C"))
    shape = terrain.shape
    ours = subprocess.Popen(
        [sys.executable, str(HERE / "search.py"), "--worker", "reference-ours"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert ours.stdin is not None and ours.stdout is not None
    if ours.stdout.readline().strip() != "READY":
        raise SystemExit("Downwind's worker did not start")

    def run_ours(index: int, lattice: bool) -> dict:
        assert ours.stdin is not None and ours.stdout is not None
        ours.stdin.write(f"{index} {int(lattice)} {repeat}\n")
        ours.stdin.flush()
        return json.loads(ours.stdout.readline())

    suites = (("same bound", CASES, False), ("lattice bounds", LATTICE_CASES, True))
    results: dict[str, dict[str, list[dict]]] = {}
    for r in range(rounds):
        for _suite, cases, lattice in suites:
            for index, case in enumerate(cases):
                key = f"{lattice}|{case.label}"
                runs = results.setdefault(key, {"ours": [], "ref": []})
                order = ("ref", "ours") if r % 2 == 0 else ("ours", "ref")
                for who in order:
                    if who == "ref":
                        runs["ref"].append(_reference_search(exe, raw, shape, start, goal, case, repeat))
                    else:
                        runs["ours"].append(run_ours(index, lattice))
        print(f"... round {r + 1}/{rounds} done", file=sys.stderr, flush=True)
    ours.stdin.close()
    ours.wait()

    print("\n## Against the C++ reference kernel\n")
    print(
        f"{shape[0]} x {shape[1]} x {shape[2]} voxels ({terrain.free_voxels:,} free), {start} to {goal}, "
        f"wind {WIND_SAMPLES} (step), CPU {cpus[0] if cpus else '?'} for both; {rounds} rounds "
        f"alternating, each the median of {repeat} searches; the table gives the median over rounds.\n"
    )
    for title, cases, lattice in suites:
        print(f"### {title}\n")
        print(
            "| case | ours s | reference s | time ratio | ours expanded | reference expanded "
            "| per-expansion ratio | same cost |"
        )
        print("|---|---:|---:|---:|---:|---:|---:|---|")
        for case in cases:
            runs = results[f"{lattice}|{case.label}"]
            o = statistics.median(x["s"] for x in runs["ours"])
            f = statistics.median(x["s"] for x in runs["ref"])
            eo, ef = runs["ours"][-1]["expanded"], runs["ref"][-1]["expanded"]
            co, cf = runs["ours"][-1]["cost"], runs["ref"][-1]["cost"]
            same = abs(co - cf) <= 1e-9 * max(1.0, abs(cf))
            per = (o / max(eo, 1)) / (f / max(ef, 1))
            print(
                f"| {case.label} | {o:.4f} | {f:.4f} | {o / f:.2f} | {eo:,} | {ef:,} | {per:.2f} | "
                f"{same} ({co:.6f} / {cf:.6f}) |"
            )
        print()
