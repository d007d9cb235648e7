"""What planning in the wind field is worth: a plan made in a gridded field against one made in the
field's mean vector, both flown in the field (model.md "Wind").

On the 400 x 400 benchmark terrain and on a window of the real DEM, three fields: a sheared headwind
and a sheared tailwind along the transit (the power law, alpha 0.2: 2.5 m/s at 10 m above the
ground, 5.7 m/s at 640 m), and a valley/ridge field (2.5 m/s of tailwind over the valleys turning
into as much headwind over the ridges, on a coarse grid that follows the ground).  For each, (a)
the time-optimal plan in the field and (b) the time-optimal plan in the field's mean vector as a
uniform wind, the mean of the winds the terrain's free voxels feel (the field at every voxel the
search may fly, not at its grid points, which weight the heights above the terrain's ceiling as much
as those flown); both lattice paths are flown in the field
(:func:`core.path_metrics`, the kernel's own arithmetic) with the 40 kg spraying hexacopter.  The
table gives the flight time and energy of each, the saving of (a) over (b), each path's mean height
above the ground, and the search time and expansions of each search (the lattice time bound of the
uniform wind against that of the field's relaxed aircraft, model.md "The lattice time bound in a wind
that varies").

With ``--objective energy`` the table is instead (a) the least-energy plan in the field against (b)
the time-optimal plan in the field, both measured in the field: energy, flight time, the saving in
energy, and each search's time and expansions (model.md "The energy objective": ``P_min`` times the
field's relaxed time bound).

    taskset -c 0 python benchmarks/wind_field.py [--objective energy]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from numba import njit

import core
from benchmarks._terrains import TERRAINS
from core.scenarios import read_dem_south_up
from core.windfield import FieldArrays, field_wind, free_voxels

DEM = Path(__file__).resolve().parent.parent / "data" / "whitebox_DEM.tif"
LEVELS_M = np.array([0.0, 10.0, 20.0, 40.0, 80.0, 160.0, 320.0, 640.0])
SHEAR_ALPHA = 0.2
SPEED_AT_10_M = 2.5


def _axes(terrain: core.Terrain, points: int) -> tuple[np.ndarray, np.ndarray]:
    nx, ny, _ = terrain.shape
    cell = terrain.params.cell_m
    return np.linspace(0.0, (nx - 1) * cell, points), np.linspace(0.0, (ny - 1) * cell, points)


def sheared(terrain: core.Terrain, along: np.ndarray) -> core.WindGrid:
    """A wind along the unit vector ``along`` that grows with height by the power law."""
    x, y = _axes(terrain, 2)
    scale = (np.maximum(LEVELS_M, 1.0) / 10.0) ** SHEAR_ALPHA * SPEED_AT_10_M
    uvw = np.zeros((1, len(LEVELS_M), 2, 2, 3))
    uvw[0, :, :, :, 0] = scale[:, None, None] * along[0]
    uvw[0, :, :, :, 1] = scale[:, None, None] * along[1]
    return core.WindGrid(np.zeros(1), LEVELS_M, x, y, uvw)


def valley_ridge(terrain: core.Terrain, along: np.ndarray, points: int = 21) -> core.WindGrid:
    """Along the transit: +2.5 m/s over the lowest ground, -2.5 m/s over the highest, linear between,
    on a ``points`` x ``points`` grid; the same at every height."""
    x, y = _axes(terrain, points)
    cell = terrain.params.cell_m
    heights = np.nan_to_num(terrain.heights_m, nan=0.0)
    ground = heights[np.rint(y / cell).astype(int)[:, None], np.rint(x / cell).astype(int)[None, :]]
    low, high = float(ground.min()), float(ground.max())
    signed = SPEED_AT_10_M * (1.0 - 2.0 * (ground - low) / max(high - low, 1e-9))  # (y, x)
    uvw = np.zeros((1, 2, points, points, 3))
    for level in range(2):
        uvw[0, level, :, :, 0] = signed * along[0]
        uvw[0, level, :, :, 1] = signed * along[1]
    return core.WindGrid(np.zeros(1), np.array([10.0, 100.0]), x, y, uvw)


@njit(cache=True)
def _mean_wind(field: FieldArrays, voxels: np.ndarray) -> np.ndarray:
    """The mean of the field's wind (m/s) at the centres of ``voxels`` (``(n, 3)``) in segment 0."""
    total = np.zeros(3)
    for n in range(voxels.shape[0]):
        wx, wy, wz = field_wind(field, voxels[n, 0], voxels[n, 1], voxels[n, 2], 0)
        total[0] += wx
        total[1] += wy
        total[2] += wz
    return total / max(voxels.shape[0], 1)


def mean_agl(terrain: core.Terrain, voxels: np.ndarray) -> float:
    """The mean height of a path's voxel centres above the ground of their columns, m."""
    ground = np.nan_to_num(terrain.heights_m, nan=0.0)[voxels[:, 1], voxels[:, 0]]
    return float((voxels[:, 2] * terrain.params.dz_m - ground).mean())


def cases() -> list[tuple[str, core.Terrain, tuple[int, int, int], tuple[int, int, int]]]:
    spec = TERRAINS["400x400x60 open"]
    out = [(spec.name, spec.build(), spec.start, spec.goal)]
    dem, cell_x, _ = read_dem_south_up(str(DEM))
    window = dem[:100, :100] - np.nanmin(dem[:100, :100])
    terrain = core.voxelise(
        window, core.VoxelParams(cell_m=cell_x, dz_m=10.0, z_max_m=float(np.nanmax(window)) + 200.0)
    )
    level = int(np.nanmax(window) * 0.7 / 10.0)
    free = [tuple(int(v) for v in c) + (level,) for c in np.argwhere(terrain.free[:, :, level])]
    start = min(free, key=lambda c: c[0] + c[1])
    goal = max(free, key=lambda c: c[0] + c[1])
    out.append((f"real DEM {terrain.shape[0]}x{terrain.shape[1]}x{terrain.shape[2]}", terrain, start, goal))
    return out


def _fields(terrain: core.Terrain, start, goal) -> dict[str, core.WindSeries]:
    """The three fields along the transit, placed on the terrain."""
    offset = np.subtract(goal, start)[:2].astype(float)
    along = offset / np.linalg.norm(offset)
    grids = {
        "sheared headwind": sheared(terrain, -along),
        "sheared tailwind": sheared(terrain, along),
        "valley/ridge": valley_ridge(terrain, along),
    }
    nx, ny, _ = terrain.shape
    return {
        name: core.WindSeries.from_field(core.place_on_terrain_frame(grid, (nx, ny), terrain.params.cell_m))
        for name, grid in grids.items()
    }


def energy_table(aircraft: core.Aircraft) -> None:
    """The least-energy plan in each field against the time-optimal plan in the same field."""
    print(
        "| terrain | field | energy plan Wh | time plan Wh | energy saved | energy plan s | time plan s "
        "| energy search ms | time search ms | energy expanded | time expanded |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, terrain, start, goal in cases():
        for field_name, wind in _fields(terrain, start, goal).items():
            row = []
            for objective in ("energy", "time"):
                options = core.PlanOptions(objective=objective, aircraft=aircraft)
                result = core.plan(terrain, start, goal, wind, options, keep_all_voxels=True)
                row.append((result.metrics, result.search.elapsed_ms, result.search.expanded))
            (e, e_ms, e_n), (t, t_ms, t_n) = row
            print(
                f"| {name} | {field_name} | {e.energy_wh:.1f} | {t.energy_wh:.1f} "
                f"| {100 * (1 - e.energy_wh / t.energy_wh):.1f} % | {e.flight_time_s:.1f} "
                f"| {t.flight_time_s:.1f} | {e_ms:.0f} | {t_ms:.0f} | {e_n} | {t_n} |",
                flush=True,
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--objective",
        choices=["time", "energy"],
        default="time",
        help="time: plans in the field against plans in its mean vector; energy: the least-energy "
        "plan against the time-optimal plan, both in the field",
    )
    args = parser.parse_args()
    aircraft = core.Aircraft.of_profile("spraying_hex_40kg")
    if args.objective == "energy":
        energy_table(aircraft)
        return
    options = core.PlanOptions(objective="time", aircraft=aircraft)
    print(
        "| terrain | field | (a) s | (b) s | time saved | (a) Wh | (b) Wh | energy saved | (a) mean AGL m "
        "| (b) mean AGL m | (a) search ms | (b) search ms | (a) expanded | (b) expanded |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, terrain, start, goal in cases():
        offset = np.subtract(goal, start)[:2].astype(float)
        along = offset / np.linalg.norm(offset)
        fields = {
            "sheared headwind": sheared(terrain, -along),
            "sheared tailwind": sheared(terrain, along),
            "valley/ridge": valley_ridge(terrain, along),
        }
        nx, ny, _ = terrain.shape
        for field_name, grid in fields.items():
            in_field = core.WindSeries.from_field(
                core.place_on_terrain_frame(grid, (nx, ny), terrain.params.cell_m)
            )
            arrays = in_field.field_arrays(terrain.heights_m, terrain.params.dz_m)
            mean = _mean_wind(arrays, free_voxels(terrain))
            uniform = core.WindSeries.constant((float(mean[0]), float(mean[1]), float(mean[2])))
            row = []
            for wind in (in_field, uniform):
                result = core.plan(terrain, start, goal, wind, options, keep_all_voxels=True)
                search_ms = result.search.elapsed_ms
                flown, _ = core.path_metrics(terrain, result.voxels, in_field, aircraft, "wind_triangle")
                row.append((flown, mean_agl(terrain, result.voxels), search_ms, result.search.expanded))
            (a, a_agl, a_ms, a_n), (b, b_agl, b_ms, b_n) = row
            print(
                f"| {name} | {field_name} | {a.flight_time_s:.1f} | {b.flight_time_s:.1f} "
                f"| {100 * (1 - a.flight_time_s / b.flight_time_s):.1f} % "
                f"| {a.energy_wh:.1f} | {b.energy_wh:.1f} "
                f"| {100 * (1 - a.energy_wh / b.energy_wh):.1f} % | {a_agl:.0f} | {b_agl:.0f} "
                f"| {a_ms:.0f} | {b_ms:.0f} | {a_n} | {b_n} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
