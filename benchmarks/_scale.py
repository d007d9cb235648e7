"""How search time and memory grow with the grid and with the transit.

Grids of 100², 200², 400² and 800² cells of 10 m x 61 levels (to 600 m), hilly as the reference
case (:mod:`_reference`: the same height and hill density, seeded), each in its own process pinned
to one CPU so that its peak RSS is its own.  Per grid two transits corner to corner: "hills" at the
lowest level where both corners are free, "open" at 450 m, above the hills; then, on the 400² grid,
transits of growing length along the diagonal.  Time objective (lattice bound, forward17, the
reference's turning wind) and distance objective (lattice distance, full26, calm).

    taskset -c 0 python benchmarks/search.py --scale
"""

from __future__ import annotations

import json
import resource
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SIZES = (100, 200, 400, 800)
#: Fractions of the 400² grid's diagonal for the transit-length rows.
LENGTHS = (0.125, 0.25, 0.5, 1.0)
OPEN_LEVEL = 45


def _terrain(n: int):
    import core
    from core.scenarios import hilly_heights

    hills = max(1, round(40 * (n / 400) ** 2))  # the reference grid's density of hills
    heights = hilly_heights(n, n, 400.0, hills=hills, seed=7)
    return core.voxelise(heights, core.VoxelParams(z_max_m=600.0))


def _measure(terrain, start, goal, repeat: int) -> list[dict]:
    from _reference import WIND_SAMPLES

    import core

    rows = []
    for label, objective, neighborhood, wind in (
        ("time, lattice bound, forward17", "time", "forward17", WIND_SAMPLES),
        ("distance, lattice, full26, calm", "distance", "full26", None),
    ):
        options = core.PlanOptions(objective=objective, neighborhood=neighborhood)
        w = core.WindSeries.from_samples(wind) if wind else None
        p = core.plan(terrain, start, goal, w, options)  # warm-up: compile, page faults
        times = []
        for _ in range(repeat):
            p = core.plan(terrain, start, goal, w, options)
            times.append(p.search.elapsed_ms)
        rows.append(
            {
                "case": label,
                "ms": statistics.median(times),
                "expanded": p.search.expanded,
                "heap_peak": p.search.heap_peak,
                "path_voxels": len(p.voxels),
                "length_m": p.metrics.length_m,
            }
        )
    return rows


def worker(n: int, repeat: int) -> None:
    """One grid: its transits, workspace and peak RSS, as a RESULT line."""
    terrain = _terrain(n)
    nx, ny, nz = terrain.shape
    low = next(k for k in range(nz) if terrain.free[0, 0, k] and terrain.free[nx - 1, ny - 1, k])
    out: dict = {"n": n, "voxels": int(terrain.free.size), "free": terrain.free_voxels, "transits": {}}
    for name, level in (("hills", low), ("open", OPEN_LEVEL)):
        out["transits"][name] = _measure(terrain, (0, 0, level), (nx - 1, ny - 1, level), repeat)
    if n == 400:
        out["lengths"] = {}
        for fraction in LENGTHS:
            far = round((n - 1) * fraction)
            k = next(k for k in range(OPEN_LEVEL, nz) if terrain.free[far, far, k])
            out["lengths"][str(fraction)] = _measure(terrain, (0, 0, OPEN_LEVEL), (far, far, k), repeat)
    ws = terrain._workspace
    out["workspace_bytes"] = int(ws.nbytes)
    out["bytes_per_voxel"] = float(ws.bytes_per_voxel)
    out["heap_bytes"] = int(ws.heap_bytes)
    out["peak_rss"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print("RESULT " + json.dumps(out), flush=True)


def main(repeat: int) -> None:
    """Run every grid in its own process and print the tables."""
    results = []
    for n in SIZES:
        print(f"... {n}x{n}x61", file=sys.stderr, flush=True)
        proc = subprocess.run(
            [
                sys.executable,
                str(HERE / "search.py"),
                "--worker",
                "scale",
                "--level",
                str(n),
                "--repeat",
                str(repeat),
            ],
            capture_output=True,
            text=True,
            check=False,
        )
        line = next((x for x in proc.stdout.splitlines() if x.startswith("RESULT ")), None)
        if line is None:
            print(f"| {n}² | failed: {proc.stderr.strip()[-300:]} |")
            continue
        results.append(json.loads(line[len("RESULT ") :]))
    print("\n## Scale: grid size and transit length\n")
    print(f"Median of {repeat} searches after a warm-up, one CPU; search ms as `search.elapsed_ms`.\n")
    print(
        "| grid | voxels | free | transit | case | search ms | expanded | ns / expansion | path voxels "
        "| heap peak | workspace MB | peak RSS MB |"
    )
    print("|---|---:|---:|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for r in results:
        for transit, rows in r["transits"].items():
            for row in rows:
                print(
                    f"| {r['n']}² x 61 | {r['voxels']:,} | {r['free']:,} | {transit} | {row['case']} | "
                    f"{row['ms']:,.1f} | {row['expanded']:,} | "
                    f"{row['ms'] * 1e6 / max(row['expanded'], 1):,.0f} | "
                    f"{row['path_voxels']:,} | {row['heap_peak']:,} | {r['workspace_bytes'] / 2**20:,.0f} | "
                    f"{r['peak_rss'] / 2**20:,.0f} |"
                )
    for r in results:
        if "lengths" not in r:
            continue
        print("\nTransit length on the 400² grid, from (0, 0, 45) along the diagonal:\n")
        print("| fraction of the diagonal | case | length m | search ms | expanded | path voxels |")
        print("|---:|---|---:|---:|---:|---:|")
        for fraction, rows in r["lengths"].items():
            for row in rows:
                print(
                    f"| {fraction} | {row['case']} | {row['length_m']:,.0f} | {row['ms']:,.2f} | "
                    f"{row['expanded']:,} | {row['path_voxels']:,} |"
                )
