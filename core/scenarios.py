"""Seeded hilly terrains like the paper's, for tests, benchmarks and docs."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def hilly_heights(
    nx: int = 21, ny: int = 21, max_height_m: float = 196.5, hills: int = 6, seed: int = 2020
) -> np.ndarray:
    """A smooth ``(ny, nx)`` height field of Gaussian hills, scaled to
    ``[0, max_height_m]`` metres, reproducible from ``seed``.

    The paper's measured terrain (200 m x 200 m, 0-196.5 m) is not published;
    this stands in for it.  Hill widths scale with the grid so that a larger
    grid looks like the same landscape sampled more finely.
    """
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:ny, 0:nx].astype(np.float64)
    h = np.zeros((ny, nx))
    for _ in range(hills):
        cx, cy = rng.uniform(0.15, 0.85) * (nx - 1), rng.uniform(0.15, 0.85) * (ny - 1)
        sx, sy = rng.uniform(0.08, 0.2) * nx, rng.uniform(0.08, 0.2) * ny
        h += rng.uniform(0.4, 1.0) * np.exp(-((x - cx) ** 2 / (2 * sx**2) + (y - cy) ** 2 / (2 * sy**2)))
    h -= h.min()
    # Rounded to micrometres: np.exp's last bits differ between CPUs (its SIMD paths), and a
    # terrain's content id hashes the heights' bits, so the same call must give the same bits anywhere.
    return np.round(h * (max_height_m / h.max()), 6)


#: The paper's endpoints in our 0-based voxel indices (model.md): the fixed-wind
#: transit [1,6,7] -> [21,18,18] and the variable-wind one [5,5,8] -> [20,20,15].
PAPER_FIXED_START, PAPER_FIXED_GOAL = (0, 5, 6), (20, 17, 17)
PAPER_VARIABLE_START, PAPER_VARIABLE_GOAL = (4, 4, 7), (19, 19, 14)


def paper_terrain(nx: int = 21, ny: int = 21, max_height_m: float = 196.5, seed: int = 2020) -> np.ndarray:
    """A ``(ny, nx)`` height field that mimics the paper's experiment terrain:
    at 10 m cells 200 m x 200 m, heights rebased to ``[0, max_height_m]``, and
    hills *between* the start and goal of both of the paper's transits.

    Built from Gaussian hills, reproducible from ``seed``:

    * a main peak (the map's highest point) across the middle of the diagonal,
      where both start-goal lines cross, so the planner must choose a side or
      climb over its shoulder;
    * a lower ridge south-east of it and a knoll north-west of it, flanking
      the two ways round, so neither side is free;
    * four small seeded hills for texture, kept away from the endpoints.

    The south-west corner (both starts) stays low, as in the paper's figures,
    so its start voxels at 60-70 m are free; hilly_heights() stays as it was.
    """
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:ny, 0:nx].astype(np.float64)
    sx, sy = (nx - 1) / 20.0, (ny - 1) / 20.0  # grid units per paper cell

    def hill(cx: float, cy: float, wx: float, wy: float, amp: float) -> np.ndarray:
        return amp * np.exp(-(((x - cx * sx) / (wx * sx)) ** 2 + ((y - cy * sy) / (wy * sy)) ** 2) / 2.0)

    h = hill(10.5, 11.0, 2.6, 2.6, 1.0)  # the main peak on the diagonal
    h += hill(14.5, 6.5, 3.5, 1.8, 0.55)  # a ridge south-east of it
    h += hill(5.5, 15.5, 2.0, 3.0, 0.6)  # a knoll north-west of it
    ends = [(0, 5), (20, 17), (4, 4), (19, 19)]
    placed = 0
    while placed < 4:
        cx, cy = rng.uniform(2, 18), rng.uniform(2, 18)
        if min(np.hypot(cx - ex, cy - ey) for ex, ey in ends) < 5.0:
            continue
        h += hill(cx, cy, rng.uniform(1.2, 2.2), rng.uniform(1.2, 2.2), rng.uniform(0.15, 0.3))
        placed += 1
    h -= h.min()
    return h * (max_height_m / h.max())


def read_dem_south_up(path: str) -> tuple[np.ndarray, float, float]:
    """Read band 1 of a GeoTIFF as ``(ny, nx)`` metres with row 0 at the
    south (model.md "Frames": a raster's row 0 is its north edge, so the rows
    are flipped) and nodata as NaN.  Returns ``(heights, cell_x_m, cell_y_m)``."""
    import rasterio  # only this helper needs it

    with rasterio.open(path) as src:
        band = src.read(1, masked=True).astype(np.float64)
        cell_x, cell_y = abs(src.transform.a), abs(src.transform.e)
    return np.ma.filled(band, np.nan)[::-1].copy(), float(cell_x), float(cell_y)


def resample_window(
    dem: np.ndarray,
    dem_cell_m: tuple[float, float],
    origin: tuple[int, int],
    n: int = 21,
    cell_m: float = 10.0,
) -> np.ndarray:
    """Bilinearly resample ``dem`` (south-up, cells ``dem_cell_m = (x, y)`` in
    metres) onto an ``n x n`` grid of ``cell_m`` spacing whose south-west
    corner is the DEM cell centre ``origin = (row, col)``.  Heights are
    rebased so the window's minimum is 0.  Bilinear interpolation adds no
    detail the DEM does not have; NaN anywhere nearby makes the result NaN."""
    r0, c0 = origin
    s = np.arange(n) * cell_m
    rows = r0 + s / dem_cell_m[1]
    cols = c0 + s / dem_cell_m[0]
    ri, ci = np.floor(rows).astype(int), np.floor(cols).astype(int)
    fr, fc = rows - ri, cols - ci
    ri1 = np.minimum(ri + 1, dem.shape[0] - 1)
    ci1 = np.minimum(ci + 1, dem.shape[1] - 1)
    a, b = dem[np.ix_(ri, ci)], dem[np.ix_(ri, ci1)]
    c, d = dem[np.ix_(ri1, ci)], dem[np.ix_(ri1, ci1)]
    fr, fc = fr[:, None], fc[None, :]
    h = (a * (1 - fc) + b * fc) * (1 - fr) + (c * (1 - fc) + d * fc) * fr
    return h - np.nanmin(h)


_PAPER_LOW = ((0, 5, 40.0), (4, 4, 50.0), (20, 17, 150.0), (19, 19, 120.0))


def _line_obstruction(
    h: np.ndarray, start: tuple[int, int, int], goal: tuple[int, int, int], dz_m: float = 10.0
) -> float:
    """How far (m) the terrain rises above the straight start-goal segment at
    its highest crossing: the height of the hill "between start and goal"."""
    t = np.linspace(0.0, 1.0, 41)
    i = np.rint(start[0] + t * (goal[0] - start[0])).astype(int)
    j = np.rint(start[1] + t * (goal[1] - start[1])).astype(int)
    z = (start[2] + t * (goal[2] - start[2])) * dz_m
    return float(np.max(h[j, i] - z))


def pick_dem_window(
    dem: np.ndarray,
    dem_cell_m: tuple[float, float],
    n: int = 21,
    cell_m: float = 10.0,
    rescale_to_m: float | None = None,
    score: str = "relief",
    low: tuple[tuple[int, int, float], ...] = _PAPER_LOW,
) -> tuple[int, int]:
    """Choose the DEM origin ``(row, col)`` of an ``n x n`` window (see
    :func:`resample_window`; ``cell_m`` is the spacing at which the DEM is
    sampled) deterministically.

    Candidates have no nodata, and the cells ``(i, j)`` listed in ``low`` and
    their 8 neighbours lie below the given rebased height (m) after the
    optional rescaling to ``[0, rescale_to_m]``; the defaults keep the paper's
    four endpoint voxels free at their own levels (60, 70, 170 and 140 m less
    the 10 m clearance and a 10 m margin for the side rule).  Among them the
    winner maximises ``score``: ``"relief"`` (the window's height range) or
    ``"obstruction"`` (how far the terrain rises above the straight line of the
    paper's fixed-wind transit, i.e. the hill between start and goal).  Ties go
    to the lowest row, then column.
    """
    span_r = int(np.ceil((n - 1) * cell_m / dem_cell_m[1])) + 1
    span_c = int(np.ceil((n - 1) * cell_m / dem_cell_m[0])) + 1
    best, best_origin = -np.inf, None
    for r0 in range(dem.shape[0] - span_r):
        for c0 in range(dem.shape[1] - span_c):
            cells = dem[r0 : r0 + span_r + 1, c0 : c0 + span_c + 1]
            if np.isnan(cells).any():
                continue
            if score == "relief" and rescale_to_m is None and np.ptp(cells) <= best:
                continue  # the window can be no steeper than the cells under it
            h = resample_window(dem, dem_cell_m, (r0, c0), n, cell_m)
            if rescale_to_m is not None:
                if h.max() <= 0:
                    continue
                h = h * (rescale_to_m / h.max())
            value = (
                float(h.max())
                if score == "relief"
                else _line_obstruction(h, PAPER_FIXED_START, PAPER_FIXED_GOAL)
            )
            if value <= best:
                continue
            if all(h[max(j - 1, 0) : j + 2, max(i - 1, 0) : i + 2].max() < limit for i, j, limit in low):
                best, best_origin = value, (r0, c0)
    if best_origin is None:
        raise ValueError("no window of the DEM keeps the paper's endpoints free")
    return best_origin


def dem_terrain(
    path: str, mode: str = "true_scale", n: int = 21, max_height_m: float = 196.5
) -> tuple[np.ndarray, dict]:
    """A paper-sized ``(n, n)`` height field cut from a real DEM, south-up and
    rebased so its minimum is 0, for planning at 10 m cells.

    ``mode="true_scale"``: a 200 m x 200 m window bilinearly resampled to 10 m,
    heights as measured; the window is the one of largest relief
    (:func:`pick_dem_window`).  A 90 m DEM holds only about 3 x 3 samples in
    200 m, so this is close to a tilted plane: real, but with no hills.

    ``mode="landform"``: ``n x n`` native DEM cells (at 90 m, 1.8 km of real
    landscape) treated as 10 m cells, heights rescaled to
    ``[0, max_height_m]`` like the paper's; the window is the one whose
    terrain rises highest above the straight line of the paper's fixed-wind
    transit.  A real landform's shape at the paper's scale, with a real hill
    between start and goal.

    Returns the heights and a dict describing the window.
    """
    dem, cx, cy = read_dem_south_up(path)
    if mode == "true_scale":
        origin = pick_dem_window(dem, (cx, cy), n, 10.0, None, "relief")
        h = resample_window(dem, (cx, cy), origin, n, 10.0)
        scale = 1.0
    elif mode == "landform":
        origin = pick_dem_window(dem, (cx, cy), n, cx, max_height_m, "obstruction")
        h = resample_window(dem, (cx, cy), origin, n, cx)
        scale = max_height_m / h.max()
        h = h * scale
    else:
        raise ValueError(f"mode must be true_scale or landform, got {mode!r}")
    info = {
        "mode": mode,
        "origin_row_south_up": int(origin[0]),
        "origin_col": int(origin[1]),
        "dem_cell_m": (round(cx, 3), round(cy, 3)),
        "dem_shape": tuple(int(v) for v in dem.shape),
        "height_scale": float(scale),
        "max_height_m": float(h.max()),
    }
    return h, info


# ---------------------------------------------------------------- the calibrated ensemble

#: The shortest track (m) the paper reports for each experiment, the length of a path the paper's
#: terrain allowed: 319.74 m under the fixed wind (Table 2, λ1 = 0.2) and 268.99 m under the variable
#: wind (Table 4, downwind -> lateral, λ1 = 0.2).  In open air the same endpoints need only 284.67 m
#: and 234.38 m, so the paper's terrain forced a detour of about 12 % and 15 %.
PAPER_SHORTEST_TRACK_M = {"fixed": 319.74, "variable": 268.99}
PAPER_TRANSITS = {
    "fixed": (PAPER_FIXED_START, PAPER_FIXED_GOAL),
    "variable": (PAPER_VARIABLE_START, PAPER_VARIABLE_GOAL),
}
#: The exponents tried when calibrating: h = peak * base**gamma raises every height as gamma falls,
#: so the blocked set, and with it the shortest free track, only grows as gamma falls.
CALIBRATION_GAMMAS = tuple(float(g) for g in np.geomspace(0.15, 3.0, 40))
#: A calibrated terrain's shortest free track is within this fraction of the paper's.
CALIBRATION_TOLERANCE = 0.02


def _endpoint_cap_m(nx: int, ny: int, slope: float = 2.0) -> np.ndarray:
    """The highest ground (m) that keeps every paper endpoint free: 25 m below each endpoint's own
    height within 1.5 cells of it (the 10 m clearance and the side rule's neighbours, with margin),
    rising ``slope`` levels per cell beyond."""
    y, x = np.mgrid[0:ny, 0:nx].astype(np.float64)
    cap = np.full((ny, nx), np.inf)
    for i, j, k in (PAPER_FIXED_START, PAPER_FIXED_GOAL, PAPER_VARIABLE_START, PAPER_VARIABLE_GOAL):
        d = np.hypot(x - i, y - j)
        cap = np.minimum(cap, 10.0 * k - 25.0 + 10.0 * slope * np.maximum(d - 1.5, 0.0))
    return cap


def ensemble_base(seed: int, roughness: float = 1.0, nx: int = 21, ny: int = 21) -> np.ndarray:
    """The seeded landform of one ensemble terrain, ``(ny, nx)`` in ``[0, 1]``.

    A ridge across the paper's fixed-wind start-goal line (where both transits must pass: the two
    lines run two cells apart), at a random place between 40 % and 70 % of the way, turned up to
    about 17 degrees off square and 4-9 cells long, plus four smaller seeded hills for texture.
    ``roughness`` divides every width and multiplies the number of texture hills by its square:
    the same relief at a finer grain.
    """
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:ny, 0:nx].astype(np.float64)
    sx, sy = (nx - 1) / 20.0, (ny - 1) / 20.0  # grid units per paper cell
    (x0, y0, _), (x1, y1, _) = PAPER_FIXED_START, PAPER_FIXED_GOAL
    t = rng.uniform(0.4, 0.7)
    normal = np.array([-(y1 - y0), x1 - x0], dtype=np.float64) / math.hypot(x1 - x0, y1 - y0)
    offset = rng.normal(0.0, 1.5)
    cx = x0 + t * (x1 - x0) + offset * normal[0]
    cy = y0 + t * (y1 - y0) + offset * normal[1]
    angle = math.atan2(normal[1], normal[0]) + rng.normal(0.0, 0.3)
    narrow, length = rng.uniform(1.2, 2.0) / roughness, rng.uniform(4.0, 9.0) / roughness
    u = (x / sx - cx) * math.cos(angle) + (y / sy - cy) * math.sin(angle)
    v = -(x / sx - cx) * math.sin(angle) + (y / sy - cy) * math.cos(angle)
    h = np.exp(-(u**2 / (2 * length**2) + v**2 / (2 * narrow**2)))
    for _ in range(max(1, round(4 * roughness**2))):
        hx, hy = rng.uniform(2, 18), rng.uniform(2, 18)
        width = rng.uniform(1.2, 2.5) / roughness
        h += rng.uniform(0.25, 0.6) * np.exp(-((x / sx - hx) ** 2 + (y / sy - hy) ** 2) / (2 * width**2))
    h -= h.min()
    return np.asarray(h / h.max())


def ensemble_heights(
    seed: int, gamma: float, roughness: float = 1.0, max_height_m: float = 196.5
) -> np.ndarray:
    """``(21, 21)`` heights (m) of one ensemble terrain: ``max_height_m * base**gamma``, lowered where
    it would block one of the paper's endpoints (:func:`ensemble_base`)."""
    base = ensemble_base(seed, roughness)
    h = np.minimum(max_height_m * base**gamma, _endpoint_cap_m(*base.shape[::-1]))
    return np.asarray(np.maximum(h, 0.0))


@dataclass(frozen=True)
class CalibratedTerrain:
    """One ensemble terrain calibrated to one of the paper's experiments (``"fixed"`` or
    ``"variable"``): its heights (m), the exponent chosen and the shortest free track (m) between
    the experiment's endpoints (``objective="distance"``, ``forward17``)."""

    seed: int
    experiment: str
    roughness: float
    gamma: float
    heights_m: np.ndarray
    shortest_track_m: float


def calibrate_terrain(
    seed: int,
    experiment: str,
    roughness: float = 1.0,
    tolerance: float = CALIBRATION_TOLERANCE,
    max_height_m: float = 196.5,
) -> CalibratedTerrain | None:
    """Calibrate the ensemble terrain of ``seed`` so that the shortest free track of the paper's
    ``experiment`` transit is the paper's (:data:`PAPER_SHORTEST_TRACK_M`).

    Tries every exponent of :data:`CALIBRATION_GAMMAS` and keeps the one whose shortest track is
    nearest the paper's, among those whose peak is ``max_height_m`` (the paper's 196.5 m) and whose
    four endpoints are free.

    Returns
    -------
    CalibratedTerrain or None
        None when no exponent comes within ``tolerance`` (a fraction) of the paper's track.
    """
    # Imported here, not at the top: the planner is a heavier import than the rest of this module
    # needs, and hilly_heights() users should not pay for it.  (No cycle: the planner never imports
    # scenarios.)
    from core.errors import NoPath
    from core.planner import PlanOptions, plan
    from core.terrain import VoxelParams, voxelise

    start, goal = PAPER_TRANSITS[experiment]
    target = PAPER_SHORTEST_TRACK_M[experiment]
    shortest = PlanOptions(objective="distance")
    best: CalibratedTerrain | None = None
    for gamma in CALIBRATION_GAMMAS:
        h = ensemble_heights(seed, gamma, roughness, max_height_m)
        if h.max() < max_height_m - 1e-9:
            continue
        terrain = voxelise(h, VoxelParams())
        ends = (PAPER_FIXED_START, PAPER_FIXED_GOAL, PAPER_VARIABLE_START, PAPER_VARIABLE_GOAL)
        if not all(terrain.is_free(e) for e in ends):
            continue
        try:
            length = plan(terrain, start, goal, None, shortest, legs=False).metrics.length_m
        except NoPath:
            continue
        if best is None or abs(length - target) < abs(best.shortest_track_m - target):
            best = CalibratedTerrain(seed, experiment, roughness, gamma, h, length)
    if best is None or abs(best.shortest_track_m / target - 1.0) > tolerance:
        return None
    return best


def paper_ensemble(
    size: int = 16, roughness: float = 1.0, first_seed: int = 0, max_seeds: int = 200
) -> list[tuple[CalibratedTerrain, CalibratedTerrain]]:
    """The first ``size`` seeds from ``first_seed`` on whose landform calibrates to both of the
    paper's experiments: ``[(fixed, variable)]``, one pair of :class:`CalibratedTerrain` per seed,
    sharing the landform and differing in the exponent.  Deterministic; stops after ``max_seeds``
    seeds (the list is then shorter)."""
    out = []
    for seed in range(first_seed, first_seed + max_seeds):
        fixed = calibrate_terrain(seed, "fixed", roughness)
        if fixed is None:
            continue
        variable = calibrate_terrain(seed, "variable", roughness)
        if variable is None:
            continue
        out.append((fixed, variable))
        if len(out) == size:
            break
    return out
