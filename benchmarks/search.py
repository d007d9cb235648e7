"""Search speed: Downwind's compiled A* against three Python path-finding libraries.

Prints markdown tables of median search time, nodes expanded, expansions per
second, peak memory and compile time, on seeded hilly terrains of 20x20x21
(the paper's), 100x100x40 and 400x400x60 voxels, and checks the speed targets
on the 400 terrain.  A benchmark, not a test: it reports
PASS/FAIL and never asserts.

Every measurement runs in its own child process pinned to one CPU, so that
each method's peak RSS is its own and numba's cache can be cold or warm.

    python benchmarks/search.py            # everything (several minutes)
    python benchmarks/search.py --quick    # the two small terrains only
    python benchmarks/search.py --repeat 3 --level400 30
    taskset -c 0 python benchmarks/search.py --vs-reference --reference-source PATH/kernel.cpp  # vs C++
    taskset -c 0 python benchmarks/search.py --scale          # growth with the grid and the transit
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path[:0] = [str(ROOT), str(HERE)]

WIND_SAMPLES = [(0.0, (1.0, 1.0, 1.0)), (20.0, (-1.0, 1.0, 0.0))]  # the paper's change at t = 20 s
#: (label, objective, lambda1, lambda2, heuristic); distance flies in calm air.
CONFIGS = [
    ("weighted classic (1,0)", "weighted", 1.0, 0.0, "paper"),
    ("weighted (0.6,0.4) paper", "weighted", 0.6, 0.4, "paper"),
    ("weighted (0.6,0.4) admissible", "weighted", 0.6, 0.4, "admissible"),
    ("time", "time", 1.0, 0.0, "paper"),
    ("distance (calm)", "distance", 1.0, 0.0, "paper"),
]
NEIGHBORHOODS = ("forward17", "full26")
LIBRARIES = ("skimage MCP_Geometric", "networkx astar_path", "pathfinding3d A*")


# --------------------------------------------------------------------------- worker side


def _pin_one_cpu() -> None:
    # Targets are "on one core": the kernel is single-threaded anyway, but
    # pinning keeps numpy/BLAS threads and the scheduler from blurring that.
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})


def _peak_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux reports KiB


def _median_ms(samples: list[float]) -> float:
    return float(statistics.median(samples))


def _ours(spec, repeat: int) -> dict:
    import numpy as np

    import core

    terrain = spec.build()
    wind = core.WindSeries.from_samples(WIND_SAMPLES)
    base_rss = _peak_rss_bytes()
    rows = []
    for nb in NEIGHBORHOODS:
        for label, objective, l1, l2, heuristic in CONFIGS:
            options = core.PlanOptions(
                objective=objective, lambda1=l1, lambda2=l2, heuristic=heuristic, neighborhood=nb
            )
            w = None if objective == "distance" else wind
            core.plan(terrain, spec.start, spec.goal, w, options)  # warm-up (compile, page faults)
            times, result = [], None
            for _ in range(repeat):
                result = core.plan(terrain, spec.start, spec.goal, w, options)
                times.append(result.search.elapsed_ms)
            rows.append(
                {
                    "label": label,
                    "objective": objective,
                    "neighborhood": nb,
                    "ms": _median_ms(times),
                    "expanded": result.search.expanded,
                    "heap_peak": result.search.heap_peak,
                    "length_m": result.metrics.length_m,
                    "flight_time_s": result.metrics.flight_time_s,
                }
            )
    ws = terrain._workspace
    out = {
        "rows": rows,
        "voxels": int(terrain.free.size),
        "free": terrain.free_voxels,
        "bytes_per_voxel": float(ws.bytes_per_voxel),
        "heap_bytes": int(ws.heap_bytes),
        "state_bytes": int(ws.bytes_per_voxel * ws.voxels),
        "base_rss": base_rss,
    }

    # Reuse: the first plan on a fresh terrain object allocates the workspace,
    # the second finds it on the terrain.  The classic weighted search (forward17).
    options = core.PlanOptions()
    first, second, first_search, second_search, same = [], [], [], [], True
    for _ in range(repeat):
        fresh = core.VoxelTerrain(terrain.heights_m, terrain.params, terrain.free)
        began = time.perf_counter()
        p1 = core.plan(fresh, spec.start, spec.goal, wind, options)
        first.append((time.perf_counter() - began) * 1e3)
        ws1 = fresh._workspace
        began = time.perf_counter()
        p2 = core.plan(fresh, spec.start, spec.goal, wind, options)
        second.append((time.perf_counter() - began) * 1e3)
        same = same and fresh._workspace is ws1
        first_search.append(p1.search.elapsed_ms)
        second_search.append(p2.search.elapsed_ms)
        del fresh, ws1
    # What a kernel without generation stamps would pay per search: allocate
    # and initialise arrays like the workspace's per-voxel ones (same shapes
    # and dtypes, whatever the kernel currently keeps).  np.zeros alone is
    # lazy (calloc maps zero pages), so fill() is what really touches memory.
    ws = terrain._workspace
    like = [v for v in vars(ws).values() if isinstance(v, np.ndarray) and v.size % ws.voxels == 0]
    zeros_ms, fill_ms = [], []
    for _ in range(repeat):
        began = time.perf_counter()
        arrays = [np.zeros(a.shape, a.dtype) for a in like]
        zeros_ms.append((time.perf_counter() - began) * 1e3)
        del arrays
        began = time.perf_counter()
        arrays = [np.empty(a.shape, a.dtype) for a in like]
        for a in arrays:
            a.fill(-1)
        fill_ms.append((time.perf_counter() - began) * 1e3)
        del arrays
    out["reuse"] = {
        "first_plan_ms": _median_ms(first),
        "second_plan_ms": _median_ms(second),
        "first_search_ms": _median_ms(first_search),
        "second_search_ms": _median_ms(second_search),
        "same_workspace": same,
        "zeros_ms": _median_ms(zeros_ms),
        "empty_fill_ms": _median_ms(fill_ms),
    }
    out["peak_rss"] = _peak_rss_bytes()
    return out


def _lib_skimage(terrain, spec, repeat: int) -> dict:
    import numpy as np
    from skimage.graph import MCP_Geometric

    p = terrain.params
    build, search, cost, length, reached = [], [], None, None, None
    for _ in range(repeat):
        began = time.perf_counter()
        costs = np.where(terrain.free != 0, 1.0, np.inf)
        # fully_connected (the default) is the 26-neighbourhood; sampling makes steps metres.
        mcp = MCP_Geometric(costs, sampling=(p.cell_m, p.cell_m, p.dz_m))
        build.append((time.perf_counter() - began) * 1e3)
        began = time.perf_counter()
        cumulative, _ = mcp.find_costs(starts=[spec.start], ends=[spec.goal])
        route = mcp.traceback(spec.goal)
        search.append((time.perf_counter() - began) * 1e3)
        cost = float(cumulative[spec.goal])
        from _terrains import path_length_m

        length = path_length_m(np.array(route), p.cell_m, p.dz_m)
        reached = int(np.count_nonzero(np.isfinite(cumulative)))
        del mcp, cumulative, costs
    return {
        "build_ms": _median_ms(build),
        "search_ms": _median_ms(search),
        "cost_m": cost,
        "path_length_m": length,
        "expanded": reached,
        "expanded_note": "reached",
    }


def _lib_networkx(terrain, spec, repeat: int) -> dict:
    import networkx as nx
    import numpy as np
    from _terrains import edges26

    p = terrain.params
    shape = terrain.free.shape
    began = time.perf_counter()
    graph = nx.Graph()
    for u, v, w in edges26(terrain.free, p.cell_m, p.dz_m):
        graph.add_weighted_edges_from(zip(u.tolist(), v.tolist(), [w] * len(u), strict=False))
    build_ms = (time.perf_counter() - began) * 1e3
    nyz, nz = shape[1] * shape[2], shape[2]
    cell2, dz2 = p.cell_m**2, p.dz_m**2

    def heuristic(a, b):
        # Straight-line metres between flat indices, in plain integer
        # arithmetic (np.unravel_index per call would slow networkx unfairly).
        di = a // nyz - b // nyz
        dj = (a // nz) % shape[1] - (b // nz) % shape[1]
        dk = a % nz - b % nz
        return math.sqrt((di * di + dj * dj) * cell2 + dk * dk * dz2)

    source = int(np.ravel_multi_index(spec.start, shape))
    target = int(np.ravel_multi_index(spec.goal, shape))
    search, path = [], None
    for _ in range(repeat):
        began = time.perf_counter()
        path = nx.astar_path(graph, source, target, heuristic=heuristic, weight="weight")
        search.append((time.perf_counter() - began) * 1e3)
    cost = float(nx.path_weight(graph, path, "weight"))
    # Expansions, counted in an untimed run: a weight function is called for
    # the edges of each node as it is expanded.
    expanded_nodes = set()

    def counting_weight(u, v, d):
        expanded_nodes.add(u)
        return d["weight"]

    nx.astar_path(graph, source, target, heuristic=heuristic, weight=counting_weight)
    return {
        "build_ms": build_ms,
        "search_ms": _median_ms(search),
        "cost_m": cost,
        "path_length_m": cost,
        "expanded": len(expanded_nodes),
        "expanded_note": "expanded",
        "edges": graph.number_of_edges(),
    }


def _lib_pathfinding3d(terrain, spec, repeat: int) -> dict:
    import numpy as np
    from _terrains import path_length_m
    from pathfinding3d.core.diagonal_movement import DiagonalMovement
    from pathfinding3d.core.grid import Grid
    from pathfinding3d.core.heuristic import euclidean
    from pathfinding3d.finder.a_star import AStarFinder

    p = terrain.params
    if p.cell_m != p.dz_m:
        raise SystemExit("pathfinding3d's steps cost 1, sqrt 2, sqrt 3: it needs cubic voxels")
    began = time.perf_counter()
    grid = Grid(matrix=terrain.free)  # matrix[x][y][z] >= 1 is walkable
    build_ms = (time.perf_counter() - began) * 1e3
    # DiagonalMovement.always: all 26 moves, corners cut freely, as our kernel does.
    finder = AStarFinder(heuristic=euclidean, diagonal_movement=DiagonalMovement.always)
    search, path, runs = [], None, 0
    for _ in range(repeat):
        grid.cleanup()
        began = time.perf_counter()
        path, runs = finder.find_path(grid.node(*spec.start), grid.node(*spec.goal), grid)
        search.append((time.perf_counter() - began) * 1e3)
    voxels = np.array([(n.x, n.y, n.z) for n in path])
    length = path_length_m(voxels, p.cell_m, p.dz_m)
    return {
        "build_ms": build_ms,
        "search_ms": _median_ms(search),
        "cost_m": float(path[-1].g) * p.cell_m,
        "path_length_m": length,
        "expanded": int(runs),
        "expanded_note": "expanded",
        "version": _version("pathfinding3d"),
    }


def _version(dist: str) -> str:
    from importlib.metadata import version

    return version(dist)


def _library(name: str, spec, repeat: int) -> dict:
    terrain = spec.build()
    base_rss = _peak_rss_bytes()
    runner = {
        "skimage MCP_Geometric": _lib_skimage,
        "networkx astar_path": _lib_networkx,
        "pathfinding3d A*": _lib_pathfinding3d,
    }[name]
    out = runner(terrain, spec, repeat)
    out.update(
        base_rss=base_rss, peak_rss=_peak_rss_bytes(), voxels=int(terrain.free.size), free=terrain.free_voxels
    )
    return out


def _compile(spec, import_s: float) -> dict:
    import core

    terrain = spec.build()
    wind = core.WindSeries.from_samples(WIND_SAMPLES)
    out = {"import_s": import_s}
    for objective in ("weighted", "time", "distance"):
        options = core.PlanOptions(objective=objective)
        began = time.perf_counter()
        core.plan(terrain, spec.start, spec.goal, wind, options)
        out[f"first_{objective}_s"] = time.perf_counter() - began
    began = time.perf_counter()
    core.plan(terrain, spec.start, spec.goal, wind, core.PlanOptions())
    out["second_s"] = time.perf_counter() - began
    return out


def worker(args: argparse.Namespace) -> None:
    _pin_one_cpu()
    began = time.perf_counter()
    import core  # noqa: F401  (timed: numba's import is part of a cold start)

    import_s = time.perf_counter() - began
    from _terrains import TERRAINS

    spec = TERRAINS[args.terrain]
    if args.level is not None:
        spec = spec.at_level(args.level)
    if args.worker == "ours":
        out = _ours(spec, args.repeat)
    elif args.worker == "compile":
        out = _compile(spec, import_s)
    else:
        out = _library(args.worker, spec, args.repeat)
    print("RESULT " + json.dumps(out))


# --------------------------------------------------------------------------- driver side


def run_worker(
    kind: str, terrain: str, repeat: int, level: int | None = None, env: dict | None = None
) -> dict:
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--worker",
        kind,
        "--terrain",
        terrain,
        "--repeat",
        str(repeat),
    ]
    if level is not None:
        cmd += ["--level", str(level)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env or os.environ.copy())
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[len("RESULT ") :])
    return {"error": (proc.stderr.strip().splitlines() or [f"exit {proc.returncode}"])[-1]}


def fmt_mb(n: float) -> str:
    return f"{n / 2**20:,.0f} MB" if n >= 2**20 else f"{n / 2**10:,.0f} kB"


def fmt_ms(ms: float) -> str:
    return f"{ms:,.1f}" if ms >= 10 else f"{ms:,.3f}"


def fmt_rate(expanded: int, ms: float) -> str:
    if ms <= 0:
        return "-"
    r = expanded / (ms / 1e3)
    return f"{r / 1e6:.2f} M" if r >= 1e6 else f"{r / 1e3:,.0f} k"


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def library_estimate(
    name: str, small: dict, small_ours: dict, big_voxels: int, big_free: int, big_ours_expanded: int
) -> tuple[float, float]:
    """(bytes, seconds) a library would need on the big terrain, scaled from the
    100 terrain: memory per voxel (pathfinding3d holds every voxel as an
    object, networkx every free one), build time likewise, search time per
    expansion of our own distance search (the same A* on the same graph)."""
    per = big_voxels / small["voxels"] if name == "pathfinding3d A*" else big_free / small["free"]
    mem = (small["peak_rss"] - small["base_rss"]) * per
    ours_small = next(
        r for r in small_ours["rows"] if r["objective"] == "distance" and r["neighborhood"] == "full26"
    )
    search_s = small["search_ms"] / 1e3 * big_ours_expanded / max(ours_small["expanded"], 1)
    return mem, small["build_ms"] / 1e3 * per + search_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="only the two small terrains")
    parser.add_argument(
        "--repeat", type=int, default=None, help="runs per measurement (default 5, 3 on the 400 terrain)"
    )
    parser.add_argument(
        "--level400",
        type=int,
        default=None,
        help="start/goal level for both 400 transits (default: 45 open, 20 hills)",
    )
    parser.add_argument(
        "--mem-limit-gb",
        type=float,
        default=4.0,
        help="skip a library estimated to need more memory than this",
    )
    parser.add_argument(
        "--time-limit-s", type=float, default=300.0, help="skip a library estimated to take longer than this"
    )
    parser.add_argument(
        "--vs-reference",
        action="store_true",
        help="only the C++ reference kernel against ours, alternating on one CPU (benchmarks/_reference.py)",
    )
    parser.add_argument(
        "--scale",
        action="store_true",
        help="only how time and memory grow with the grid (benchmarks/_scale.py)",
    )
    parser.add_argument("--rounds", type=int, default=5, help="--vs-reference: rounds (default 5)")
    parser.add_argument("--reference-build", help="--vs-reference: folder to build the reference in")
    parser.add_argument("--reference-source", help="--vs-reference: the reference's kernel.cpp")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--terrain", help=argparse.SUPPRESS)
    parser.add_argument("--level", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker == "reference-ours":
        import _reference

        _reference.worker()
        return
    if args.worker == "scale":
        import _scale

        _scale.worker(args.level, args.repeat or 3)
        return
    if args.scale:
        import _scale

        _scale.main(args.repeat or 3)
        return
    if args.vs_reference:
        import _reference

        _reference.main(args.rounds, args.repeat or 3, args.reference_build, args.reference_source)
        return
    if args.worker:
        args.repeat = args.repeat or 5
        worker(args)
        return

    from _terrains import BIG, SMALL, TERRAINS

    names = list(SMALL) if args.quick else list(TERRAINS)
    print("# Downwind search benchmark\n")
    print(
        f"Python {sys.version.split()[0]}, {os.cpu_count()} CPUs (each measurement in its own "
        f"process pinned to one CPU). Wind {WIND_SAMPLES} (step), calm for `distance`. "
        f"Times are the kernel's `search.elapsed_ms`, medians.\n"
    )

    ours, libs = {}, {}
    for name in names:
        repeat = args.repeat or (3 if name in BIG else 5)
        level = args.level400 if name in BIG else None
        spec = TERRAINS[name] if level is None else TERRAINS[name].at_level(level)
        print(
            f"... {name}: start {spec.start} goal {spec.goal}, repeat {repeat}", file=sys.stderr, flush=True
        )
        ours[name] = run_worker("ours", name, repeat, level)
        if "error" in ours[name]:
            raise SystemExit(f"{name}: our kernel failed: {ours[name]['error']}")
        libs[name] = {}
        for lib in LIBRARIES:
            if name in BIG and "100x100x40" in libs and "error" not in libs["100x100x40"][lib]:
                o = ours[name]
                big_expanded = next(
                    r["expanded"]
                    for r in o["rows"]
                    if r["objective"] == "distance" and r["neighborhood"] == "full26"
                )
                mem, secs = library_estimate(
                    lib, libs["100x100x40"][lib], ours["100x100x40"], o["voxels"], o["free"], big_expanded
                )
                if mem > args.mem_limit_gb * 2**30 or secs > args.time_limit_s:
                    libs[name][lib] = {
                        "skipped": f"skipped: would need ~{mem / 2**30:.1f} GB "
                        f"and ~{secs:,.0f} s (scaled from 100x100x40)"
                    }
                    continue
            lib_repeat = 1 if name in BIG and lib != "skimage MCP_Geometric" else repeat
            print(f"...   {lib}", file=sys.stderr, flush=True)
            libs[name][lib] = run_worker(lib, name, lib_repeat, level)

    targets = report(names, ours, libs)
    compile_table()
    print("\n## Targets (400x400x60, one core, per transit)\n")
    if not targets:
        print("(not measured: --quick)")
    for line in targets:
        print(f"- {line}")


def report(names: list[str], ours: dict, libs: dict) -> list[str]:
    from _terrains import BIG, TERRAINS

    targets: list[str] = []
    for name in names:
        o = ours[name]
        print(f"\n## {name} ({o['voxels']:,} voxels, {o['free']:,} free)\n")
        print(
            f"Kernel state {o['bytes_per_voxel']:.1f} bytes/voxel = {fmt_mb(o['state_bytes'])}, "
            f"heap {fmt_mb(o['heap_bytes'])}; process peak RSS {fmt_mb(o['peak_rss'])} "
            f"(after building the terrain: {fmt_mb(o['base_rss'])}).\n"
        )
        print("| method | neighbourhood | search ms | expanded | expansions/s | heap peak | length m |")
        print("|---|---|---:|---:|---:|---:|---:|")
        for r in o["rows"]:
            print(
                f"| {r['label']} | {r['neighborhood']} | {fmt_ms(r['ms'])} | {r['expanded']:,} | "
                f"{fmt_rate(r['expanded'], r['ms'])} | {r['heap_peak']:,} | {r['length_m']:.2f} |"
            )
        ref = next(r for r in o["rows"] if r["objective"] == "distance" and r["neighborhood"] == "full26")
        print(
            f"\nThe static graph (distance, full26, calm): ours {fmt_ms(ref['ms'])} ms, "
            f"{ref['expanded']:,} expanded, length {ref['length_m']:.6f} m.\n"
        )
        print(
            "| library | build ms | search ms | expanded | expansions/s | peak RSS (Δ over terrain) "
            "| search / ours | (build+search) / ours "
            "| cost matches |"
        )
        print("|---|---:|---:|---:|---:|---:|---:|---:|---|")
        fastest = None
        for lib, r in libs[name].items():
            if "skipped" in r or "error" in r:
                print(f"| {lib} | {r.get('skipped') or 'error: ' + r['error']} | | | | | | | |")
                continue
            rel = abs(r["cost_m"] - ref["length_m"]) / ref["length_m"]
            rel_path = abs(r["path_length_m"] - ref["length_m"]) / ref["length_m"]
            match = f"{verdict(max(rel, rel_path) <= 1e-6)} (rel {max(rel, rel_path):.1e})"
            note = "" if r["expanded_note"] == "expanded" else " reached"
            print(
                f"| {lib} | {fmt_ms(r['build_ms'])} | {fmt_ms(r['search_ms'])} | {r['expanded']:,}{note} | "
                f"{fmt_rate(r['expanded'], r['search_ms'])} | {fmt_mb(r['peak_rss'])} "
                f"({fmt_mb(r['peak_rss'] - r['base_rss'])}) | {r['search_ms'] / ref['ms']:,.1f}x | "
                f"{(r['build_ms'] + r['search_ms']) / ref['ms']:,.1f}x | {match} |"
            )
            if fastest is None or r["search_ms"] < fastest[1]["search_ms"]:
                fastest = (lib, r)
        ru = o["reuse"]
        print(
            f"\nReuse (classic weighted, forward17): first plan on a fresh terrain object "
            f"{fmt_ms(ru['first_plan_ms'])} ms (search {fmt_ms(ru['first_search_ms'])} ms), second "
            f"{fmt_ms(ru['second_plan_ms'])} ms (search {fmt_ms(ru['second_search_ms'])} ms), "
            f"workspace reused: {ru['same_workspace']}. "
            f"Allocating {o['bytes_per_voxel']:.0f} bytes/voxel afresh: "
            f"np.zeros {fmt_ms(ru['zeros_ms'])} ms (lazy), "
            f"np.empty + fill {fmt_ms(ru['empty_fill_ms'])} ms."
        )
        if name not in BIG:
            continue
        if fastest:
            lib, r = fastest
            ratio = r["search_ms"] / ref["ms"]
            ratio_b = (r["build_ms"] + r["search_ms"]) / ref["ms"]
            targets.append(f"**{name}**")
            targets.append(
                f"{verdict(ratio >= 10)} distance/full26 >= 10x faster than the fastest library "
                f"in search alone: {lib} {fmt_ms(r['search_ms'])} ms "
                f"vs ours {fmt_ms(ref['ms'])} ms "
                f"= {ratio:.1f}x ({ratio_b:.1f}x with its build)"
            )
        else:
            targets.append("FAIL distance/full26 vs libraries: no library ran")
        for r in o["rows"]:
            if r["objective"] == "weighted":
                rate = r["expanded"] / (r["ms"] / 1e3)
                short = " (too short a search for a rate; not counted)" if r["expanded"] < 10_000 else ""
                v = "n/a " if short else verdict(rate >= 1.5e6) + " "
                targets.append(
                    f"{v}weighted >= 1.5 M expansions/s, time-varying wind, {r['label']}, "
                    f"{r['neighborhood']}: {rate / 1e6:.2f} M/s ({r['expanded']:,} in "
                    f"{fmt_ms(r['ms'])} ms){short}"
                )
        t = next(r for r in o["rows"] if r["objective"] == "time" and r["neighborhood"] == "forward17")
        targets.append(
            f"{verdict(t['ms'] <= 300)} time objective, changing wind, forward17 <= 0.3 s: "
            f"{t['ms'] / 1e3:.3f} s ({t['expanded']:,} expanded)"
        )
        targets.append(
            f"{verdict(o['bytes_per_voxel'] <= 40)} kernel state <= 40 bytes/voxel: "
            f"{o['bytes_per_voxel']:.1f} (+ heap {fmt_mb(o['heap_bytes'])})"
        )
        ok = ru["same_workspace"] and ru["second_plan_ms"] <= ru["first_plan_ms"]
        targets.append(
            f"{verdict(ok)} second search reuses the state: "
            f"first plan {fmt_ms(ru['first_plan_ms'])} ms, "
            f"second {fmt_ms(ru['second_plan_ms'])} ms "
            f"(searches {fmt_ms(ru['first_search_ms'])} / "
            f"{fmt_ms(ru['second_search_ms'])} ms), same workspace {ru['same_workspace']}; "
            f"fresh {o['bytes_per_voxel']:.0f} B/voxel: "
            f"np.empty+fill {fmt_ms(ru['empty_fill_ms'])} ms, "
            f"np.zeros {fmt_ms(ru['zeros_ms'])} ms"
        )
    del TERRAINS
    return targets


def compile_table() -> None:
    with tempfile.TemporaryDirectory(prefix="downwind-numba-") as cache:
        env = os.environ.copy()
        env["NUMBA_CACHE_DIR"] = cache
        cold = run_worker("compile", "20x20x21", 1, env=env)
        warm = run_worker("compile", "20x20x21", 1, env=env)
    print("\n## Compile time (20x20x21, first calls in a fresh process)\n")
    print(
        "| numba cache | import core s | first weighted plan s | first time plan s "
        "| first distance plan s | a later plan s |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for label, r in (("cold (empty NUMBA_CACHE_DIR)", cold), ("warm (same dir, new process)", warm)):
        if "error" in r:
            print(f"| {label} | error: {r['error']} | | | | |")
            continue
        print(
            f"| {label} | {r['import_s']:.3f} | {r['first_weighted_s']:.3f} | {r['first_time_s']:.3f} | "
            f"{r['first_distance_s']:.3f} | {r['second_s']:.4f} |"
        )


if __name__ == "__main__":
    main()
