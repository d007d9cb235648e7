"""A corridor of tiles against the whole region: memory and time of the same plans.

A seeded region of 600 m relief under a 120 m AGL ceiling (10 m voxels) is
cut into tiles; each transit is planned by :func:`core.planner.plan` on the
whole region voxelised densely and by :func:`core.corridor.plan_corridor`,
and the table gives their per-voxel state, times (the corridor's including
assembling its tiles and every widening) and whether the plans are equal.
A benchmark, not a test.

    taskset -c 0 python benchmarks/corridor.py
    taskset -c 0 python benchmarks/corridor.py --nx 600 --ny 300 --tile 64
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path[:0] = [str(Path(__file__).resolve().parents[1])]

import core  # noqa: E402
from core.corridor import Tile, plan_corridor  # noqa: E402
from core.planner import workspace  # noqa: E402
from core.scenarios import hilly_heights  # noqa: E402
from core.terrain import column_bands  # noqa: E402


def tiles_of(heights: np.ndarray, params: core.VoxelParams, size: int):
    """``get_tile`` over a region's whole height field (what a tile store would serve)."""
    lo, count = column_bands(heights, params)
    ny, nx = heights.shape
    shape = (-(-ny // size) * size + 2, -(-nx // size) * size + 2)
    h, b_lo, b_count = np.full(shape, np.nan), np.zeros(shape, np.int32), np.zeros(shape, np.int32)
    h[1 : ny + 1, 1 : nx + 1], b_lo[1 : ny + 1, 1 : nx + 1], b_count[1 : ny + 1, 1 : nx + 1] = (
        heights,
        lo.T,
        count.T,
    )

    def get_tile(tx: int, ty: int) -> Tile:
        w = (slice(ty * size, ty * size + size + 2), slice(tx * size, tx * size + size + 2))
        return Tile(tx, ty, size, h[w].copy(), b_lo[w].copy(), b_count[w].copy())

    return get_tile


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--nx", type=int, default=480)
    parser.add_argument("--ny", type=int, default=240)
    parser.add_argument("--tile", type=int, default=32)
    args = parser.parse_args()
    heights = hilly_heights(args.nx, args.ny, 600.0, hills=30, seed=9)
    params = core.VoxelParams(z_max_m=10.0 * math.ceil((heights.max() + 130.0) / 10.0), max_agl_m=120.0)
    began = time.perf_counter()
    whole = core.voxelise(heights, params)
    voxelise_s = time.perf_counter() - began
    get_tile = tiles_of(heights, params, args.tile)
    lo, _ = column_bands(heights, params)
    nx, ny = args.nx, args.ny
    transits = {
        "east, low": (
            (5, ny // 2, int(lo[5, ny // 2]) + 3),
            (nx - 6, ny // 2 + 7, int(lo[nx - 6, ny // 2 + 7]) + 3),
        ),
        "diagonal": ((5, 5, int(lo[5, 5]) + 4), (nx - 6, ny - 6, int(lo[nx - 6, ny - 6]) + 4)),
        "short": (
            (nx // 3, ny // 3, int(lo[nx // 3, ny // 3]) + 2),
            (nx // 3 + 40, ny // 3 + 25, int(lo[nx // 3 + 40, ny // 3 + 25]) + 2),
        ),
    }
    wind = core.WindSeries.from_samples([(0.0, (2.0, 1.0, 0.0)), (60.0, (-1.0, 2.0, 0.0))])
    print(
        f"Region {nx} x {ny} cells of 10 m, {params.nz} levels (relief {heights.max():.0f} m, "
        f"ceiling 120 m AGL), tiles of {args.tile}: dense box {whole.free.size:,} voxels, "
        f"{whole.free_voxels:,} free (voxelised in {voxelise_s:.2f} s).\n"
    )
    print(
        "| transit | objective | whole: state MB | whole: plan ms | corridor: tiles | widenings "
        "| band voxels | box voxels | state MB | plan ms | equal |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    for name, (start, goal) in transits.items():
        for options in (core.PlanOptions(), core.PlanOptions(objective="time")):
            fresh = core.VoxelTerrain(whole.heights_m, whole.params, whole.free)
            began = time.perf_counter()
            expected = core.plan(fresh, start, goal, wind, options)
            whole_ms = (time.perf_counter() - began) * 1e3
            whole_mb = workspace(fresh).nbytes / 2**20
            del fresh
            began = time.perf_counter()
            got, stats = plan_corridor(get_tile, (nx, ny), args.tile, params, start, goal, wind, options)
            corridor_ms = (time.perf_counter() - began) * 1e3
            equal = (
                np.array_equal(expected.voxels, got.voxels)
                and expected.metrics == got.metrics
                and expected.search.expanded == got.search.expanded
            )
            print(
                f"| {name} | {options.objective} | {whole_mb:,.0f} | {whole_ms:,.0f} | {stats.tiles} | "
                f"{stats.widenings} | {stats.band_voxels:,} | {stats.box_voxels:,} | "
                f"{stats.workspace_bytes / 2**20:,.1f} | {corridor_ms:,.0f} | {equal} |"
            )


if __name__ == "__main__":
    main()
