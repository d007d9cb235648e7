"""Flyable plans: straight legs against the lattice path (model.md "Straight legs").

On the paper terrain, a 200x200 hilly terrain (a 2.4 km transit), the 400x400
benchmark terrain and a window of the real DEM,
each planned with the time objective in a turning wind with the spraying
multirotor profile (mass, power curve, climb and descent limits), prints a
markdown table: waypoints of the lattice path and of the legs, track length
against the straight line and the lattice, flight time and energy before and
after, and the time the shortening adds against the search's (the kernel's, as
``search.elapsed_ms`` reports it) and against the whole ``core.plan`` call; once with the
time objective, once with the energy objective and once with the paper's classic A* (weighted,
lambda = (1, 0)).  The targets:
the legs' turning points (waypoints between the two ends) at most 1/4 of the lattice's, objective never worse,
shortening at most 20 % of the search time.  Where a quarter of the lattice's turning points
is less than one and the straight line is blocked, no legs reach the first target, and the row
says so.  A benchmark, not a test: it
reports PASS/FAIL and never asserts.

    taskset -c 0 python benchmarks/flyable.py              # every terrain
    taskset -c 0 python benchmarks/flyable.py --repeat 5   # median of 5 runs each
    taskset -c 0 python benchmarks/flyable.py --objective energy
    taskset -c 0 python benchmarks/flyable.py --only "real DEM"

Search and shortening are timed in the same run, one after the other, so their
ratio holds on a shared machine whose absolute speed moves.  An energy plan's
legs compete with the time plan's (model.md "Straight legs"): its search time
counts that second search, its shortening time the three shortenings.
"""

from __future__ import annotations

import argparse
import itertools
import math
import statistics
import time
from pathlib import Path

import numpy as np

import core
from benchmarks._terrains import TERRAINS
from core.legs import segment_clear
from core.planner import Index, legs_objective
from core.scenarios import (
    PAPER_FIXED_GOAL,
    PAPER_FIXED_START,
    hilly_heights,
    paper_terrain,
    read_dem_south_up,
)
from core.wind import wind_vector_from

#: The objectives planned on every transit.
OBJECTIVES = ("time", "energy", "weighted")
DEM = Path(__file__).resolve().parent.parent / "data" / "whitebox_DEM.tif"


def cases() -> list[tuple[str, core.VoxelTerrain, tuple[int, int, int], tuple[int, int, int]]]:
    """(name, terrain, start, goal) of each benchmark transit."""
    out = [
        (
            "paper 21x21x21",
            core.voxelise(paper_terrain(), core.VoxelParams()),
            PAPER_FIXED_START,
            PAPER_FIXED_GOAL,
        )
    ]
    # A 2.4 km transit across a 200 x 200 hilly terrain, at a level where hills stand in the way.
    hilly = core.voxelise(hilly_heights(200, 200, 300.0, hills=20, seed=11), core.VoxelParams(z_max_m=390.0))
    start, goal = _free_near(hilly, (3, 3, 15)), _free_near(hilly, (170, 170, 15))
    out.append(("200x200x40 hilly, 2.4 km", hilly, start, goal))
    for name in ("400x400x60 open", "400x400x60 hills"):
        spec = TERRAINS[name]
        out.append((name, spec.build(), spec.start, spec.goal))
    dem, cell_x, _ = read_dem_south_up(str(DEM))
    window = dem[:100, :100] - np.nanmin(dem[:100, :100])  # 100 x 100 native cells, heights as measured
    terrain = core.voxelise(
        window, core.VoxelParams(cell_m=cell_x, dz_m=10.0, z_max_m=float(np.nanmax(window)) + 60)
    )
    level = int(np.nanmax(window) * 0.7 / 10.0)  # below the highest ground: hills stand in the way
    free = [tuple(int(v) for v in c) + (level,) for c in np.argwhere(terrain.free[:, :, level])]
    start = min(free, key=lambda c: c[0] + c[1])
    goal = max(free, key=lambda c: c[0] + c[1])
    out.append(
        (
            f"real DEM {terrain.shape[0]}x{terrain.shape[1]}x{terrain.shape[2]} ({cell_x:.0f} m cells)",
            terrain,
            start,
            goal,
        )
    )
    return out


def _free_near(terrain: core.VoxelTerrain, index: tuple[int, int, int]) -> tuple[int, int, int]:
    """The free voxel of ``index``'s level nearest to it."""
    i, j, k = index
    free = np.argwhere(terrain.free[:, :, k])
    n = int(np.argmin(((free - (i, j)) ** 2).sum(axis=1)))
    return int(free[n, 0]), int(free[n, 1]), k


def _line_of_sight(terrain: core.VoxelTerrain, start: Index, goal: Index) -> bool:
    """Whether the straight leg from ``start`` to ``goal`` stays in free space (an exact traversal)."""
    ends = np.asarray([start, goal], dtype=np.int64)
    return bool(segment_clear(ends[0], ends[1], *terrain.segment_columns()))


def turning_wind(seconds: float) -> core.WindSeries:
    """4 m/s from the west turning to 6 m/s from the south-west halfway through the transit."""
    return core.WindSeries.from_samples(
        [(0.0, wind_vector_from(4.0, 270.0)), (round(seconds / 2, 1), wind_vector_from(6.0, 225.0))]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--repeat",
        type=int,
        default=3,
        help="least runs per terrain (a small plan runs more, for 0.5 s); medians are printed",
    )
    parser.add_argument(
        "--objective",
        action="append",
        choices=OBJECTIVES,
        help="an objective to run (repeatable); default all of them",
    )
    parser.add_argument("--only", help="run only the transits whose name contains this")
    args = parser.parse_args()
    aircraft = core.Aircraft.of_profile("spraying_hex_40kg")
    print(
        "| transit | objective | lattice waypoints | legs waypoints | straight m | lattice m | legs m "
        "| lattice s | legs s | lattice Wh | legs Wh | search ms | legs ms | legs/search | plan ms "
        "| legs/plan | targets |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    chosen = [c for c in cases() if args.only is None or args.only in c[0]]
    for (name, terrain, start, goal), objective in itertools.product(chosen, args.objective or OBJECTIVES):
        # weighted: the paper's classic A* (lambda = (1, 0)), whose Eq. 7 ties make the zig-zags
        options = core.PlanOptions(objective=objective, aircraft=aircraft)
        p = terrain.params
        straight = math.dist(
            np.multiply(start, (p.cell_m, p.cell_m, p.dz_m)), np.multiply(goal, (p.cell_m, p.cell_m, p.dz_m))
        )
        wind = turning_wind(straight / aircraft.airspeed_mps)
        core.plan(terrain, start, goal, wind, options)  # compiled and cached before timing
        search_ms, legs_ms, plan_ms = [], [], []
        # at least --repeat runs, and more for a small plan, whose sub-millisecond times move most
        while len(search_ms) < args.repeat or (
            sum(search_ms) + sum(legs_ms) < 500.0 and len(search_ms) < 100
        ):
            began = time.perf_counter()
            result = core.plan(terrain, start, goal, wind, options)
            plan_ms.append((time.perf_counter() - began) * 1000.0)
            legs = result.legs
            assert legs is not None
            # an energy plan's legs also search with the time objective: a search, not shortening
            search_ms.append(result.search.elapsed_ms + legs.searched_ms)
            legs_ms.append(legs.elapsed_ms - legs.searched_ms)
        lattice, flown = result.metrics, legs.metrics
        ratio = statistics.median(legs_ms) / statistics.median(search_ms)
        # to rounding: the lattice's turning points sum its steps leg by leg, in another order
        worse = legs_objective(terrain.params, legs.points, wind, options) > legs_objective(
            terrain.params, result.voxels, wind, options
        ) * (1 + 1e-12)
        targets = [
            # turning points: the waypoints between the two ends
            "waypoints" if (len(legs.points) - 2) * 4 <= len(result.waypoints) - 2 else "",
            "" if worse else "objective",
            "time" if ratio <= 0.20 else "",
        ]
        failed = [t for t, ok in zip(("waypoints", "objective", "time"), targets, strict=True) if not ok]
        few = len(result.waypoints) - 2 < 4
        if "waypoints" in failed and few and not _line_of_sight(terrain, start, goal):
            # a quarter of fewer than 4 turning points allows none, and only a clear straight line has none
            failed[0] = "waypoints: unattainable, the straight line is blocked"
        verdict = "PASS" if not failed else "FAIL (" + ", ".join(failed) + ")"
        print(
            f"| {name} | {objective} | {len(result.waypoints)} | {len(legs.points)} | {straight:.0f} "
            f"| {lattice.length_m:.0f} | {flown.length_m:.0f} "
            f"| {lattice.flight_time_s:.1f} | {flown.flight_time_s:.1f} "
            f"| {lattice.energy_wh:.1f} | {flown.energy_wh:.1f} | {statistics.median(search_ms):.1f} "
            f"| {statistics.median(legs_ms):.1f} | {ratio:.2f} | {statistics.median(plan_ms):.1f} "
            f"| {statistics.median(legs_ms) / statistics.median(plan_ms):.2f} | {verdict} |"
        )


if __name__ == "__main__":
    main()
