"""Region plans under a shear and a gridded field: what the region's envelope costs.

A seeded region of 600 m relief under a 120 m AGL ceiling (10 m voxels, tiles of 32 cells) and a
diagonal transit, planned under a uniform westerly, the same wind with a power-law shear
(alpha 0.2), and a gridded field (a westerly growing with height that turns across the region, in
the region's frame).  For each wind the table gives the corridor plan's time (assembly, placement
and every widening; the median of alternating runs), its expansions, and the expansions of
:func:`core.plan` on the whole region with the terrain's own bounds (what the envelope of model.md
"Wind on a region" loosens), and whether the two paths are the same.  A benchmark, not a test.

    taskset -c 0 python benchmarks/region_wind.py
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parents[1])]

import core  # noqa: E402
from benchmarks.corridor import tiles_of  # noqa: E402
from core.corridor import KeptCorridors, RegionField, plan_corridor  # noqa: E402
from core.scenarios import hilly_heights  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--nx", type=int, default=320)
    parser.add_argument("--ny", type=int, default=200)
    parser.add_argument("--tile", type=int, default=32)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    heights = hilly_heights(args.nx, args.ny, 600.0, hills=20, seed=9)
    params = core.VoxelParams(z_max_m=10.0 * math.ceil((heights.max() + 130.0) / 10.0), max_agl_m=120.0)
    whole = core.voxelise_banded(heights, params)
    get_tile = tiles_of(heights, params, args.tile)
    cells = (args.nx, args.ny)

    def point(i: int, j: int) -> tuple[int, int, int]:
        return i, j, int(math.ceil((heights[j, i] + 40.0) / params.dz_m))

    start, goal = point(10, 10), point(args.nx - 10, args.ny - 10)
    westerly = core.WindSeries.from_samples([(0.0, (2.0, 0.5, 0.0))])
    xs = np.linspace(0.0, (args.nx - 1) * params.cell_m, 5)
    ys = np.linspace(0.0, (args.ny - 1) * params.cell_m, 4)
    levels = np.array([0.0, 20.0, 60.0, 150.0])
    uvw = np.zeros((1, len(levels), len(ys), len(xs), 3))
    for lz, level in enumerate(levels):
        for y in range(len(ys)):
            for x in range(len(xs)):
                uvw[0, lz, y, x] = (1.0 + level / 75.0, 0.8 * (x - 2) / 2 - 0.4 * (y - 1.5), 0.0)
    grid = core.WindGrid(np.array([0.0]), levels, xs, ys, uvw)
    winds = {
        "uniform": (westerly, westerly),
        "shear": (westerly.with_profile(core.HeightProfile("power", 0.2)),) * 2,
        "field": (
            RegionField(grid, key="bench"),
            core.WindSeries.from_field(core.place_on_terrain_frame(grid, cells, params.cell_m)),
        ),
    }
    options = core.PlanOptions(objective="time")
    times: dict[str, list[float]] = {name: [] for name in winds}
    results = {}
    for _ in range(args.rounds):
        for name, (taken, _whole_wind) in winds.items():  # alternating, each with corridors kept
            kept = KeptCorridors(1 << 30)
            began = time.perf_counter()
            results[name] = plan_corridor(
                get_tile, cells, args.tile, params, start, goal, taken, options, corridors=kept
            )
            times[name].append((time.perf_counter() - began) * 1000.0)
    print(f"region {args.nx} x {args.ny} cells, tiles of {args.tile}, transit {start} -> {goal}")
    print("| wind | corridor plan ms | tiles | widenings | expanded | whole region: expanded | same path |")
    print("|---|---|---|---|---|---|---|")
    for name, (_, whole_wind) in winds.items():
        plan, stats = results[name]
        own = core.plan(whole, start, goal, whole_wind, options)
        same = own.voxels.tobytes() == plan.voxels.tobytes() and own.metrics == plan.metrics
        print(
            f"| {name} | {statistics.median(times[name]):.0f} | {stats.tiles} | {stats.widenings} | "
            f"{plan.search.expanded} | {own.search.expanded} | {same} |"
        )


if __name__ == "__main__":
    main()
