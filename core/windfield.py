"""Wind that varies with height above the ground: a height profile of the wind (model.md "Wind").

A plan's wind samples are the wind at a reference height ``ref_height_m`` above the ground.  At a
height ``h`` above the ground of its column a voxel feels that wind times the profile's scale:

- ``power``: ``(h / h_ref) ** alpha`` (the power law of the wind profile),
- ``log``: ``ln(h / z0) / ln(h_ref / z0)`` (the neutral logarithmic profile over roughness ``z0``).

``h`` is held at or above ``MIN_HEIGHT_M``, so every scale is finite and positive: the wind keeps
its direction and only its speed changes with height.  The scale is a numba function so that the
search kernel, the straight legs and the path metrics compute the very same float for a voxel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from core.errors import InvalidWind, InvalidWindField
from core.jit import jit

ProfileLaw = Literal["power", "log"]
#: Law codes of :func:`profile_scale` (``LAW_NONE``: the wind is the same at every height).
LAW_NONE = 0
LAW_POWER = 1
LAW_LOG = 2
LAWS = {"power": LAW_POWER, "log": LAW_LOG}

#: Open farmland: the power law's exponent 1/7 and the roughness length 0.03 m of the
#: Davenport-Wieringa roughness classification adopted by the WMO (model.md "Wind").
DEFAULT_ALPHA = 1.0 / 7.0
DEFAULT_Z0_M = 0.03
DEFAULT_REF_HEIGHT_M = 10.0
#: Heights above the ground are held at or above this (m): a voxel centre at or below the ground
#: of its column (a cell beside a cliff) still feels a small, positive wind.
MIN_HEIGHT_M = 1.0
#: Bounds of the parameters (beyond them the profile is no wind profile).
ALPHA_RANGE = (0.0, 1.0)
MAX_Z0_M = 0.5  # below MIN_HEIGHT_M, so that ln(h / z0) > 0 for every h
REF_HEIGHT_RANGE_M = (MIN_HEIGHT_M, 1000.0)


@dataclass(frozen=True)
class HeightProfile:
    """How the wind grows with height above the ground (model.md "Wind").

    ``law`` is ``power`` (exponent ``alpha``) or ``log`` (roughness length ``z0_m``, metres);
    ``ref_height_m`` (m above the ground) is the height the wind samples are given at.
    """

    law: ProfileLaw = "power"
    alpha: float = DEFAULT_ALPHA
    z0_m: float = DEFAULT_Z0_M
    ref_height_m: float = DEFAULT_REF_HEIGHT_M

    def __post_init__(self) -> None:
        if self.law not in LAWS:
            raise InvalidWind(f"profile law must be 'power' or 'log', got {self.law!r}")
        low, high = ALPHA_RANGE
        if not (math.isfinite(self.alpha) and low <= self.alpha <= high):
            raise InvalidWind(f"profile alpha must be within [{low:g}, {high:g}], got {self.alpha!r}")
        if not (math.isfinite(self.z0_m) and 0.0 < self.z0_m <= MAX_Z0_M):
            raise InvalidWind(f"profile z0_m must be within (0, {MAX_Z0_M:g}] m, got {self.z0_m!r}")
        low, high = REF_HEIGHT_RANGE_M
        if not (math.isfinite(self.ref_height_m) and low <= self.ref_height_m <= high):
            raise InvalidWind(
                f"profile ref_height_m must be within [{low:g}, {high:g}] m, got {self.ref_height_m!r}"
            )

    @property
    def code(self) -> tuple[int, float, float]:
        """``(law code, parameter, reference height m)`` for :func:`profile_scale`."""
        parameter = self.alpha if self.law == "power" else self.z0_m
        return LAWS[self.law], float(parameter), float(self.ref_height_m)

    def scale(self, height_m: float) -> float:
        """The wind's scale at ``height_m`` metres above the ground (1 at the reference height)."""
        law, parameter, ref = self.code
        return float(profile_scale(law, parameter, ref, float(height_m)))


#: The profile of a wind that is the same at every height.
NO_PROFILE = (LAW_NONE, 0.0, DEFAULT_REF_HEIGHT_M)


@jit
def profile_scale(law: int, parameter: float, ref_m: float, height_m: float) -> float:
    """The wind's scale (dimensionless) at ``height_m`` metres above the ground, for a profile's
    law code, parameter (``alpha``, or ``z0`` in m) and reference height (m); 1 for ``LAW_NONE``."""
    if law == LAW_NONE:
        return 1.0
    h = max(height_m, MIN_HEIGHT_M)
    if law == LAW_POWER:
        return math.pow(h / ref_m, parameter)
    return math.log(h / parameter) / math.log(ref_m / parameter)


@jit
def voxel_scale(
    law: int, parameter: float, ref_m: float, heights_m: np.ndarray, dz_m: float, i: int, j: int, k: int
) -> float:
    """The scale of voxel ``(i, j, k)``: its centre's altitude ``k*dz_m`` minus the ground height
    ``heights_m[j, i]`` of its column (nodata counts as height 0), through :func:`profile_scale`."""
    ground = heights_m[j, i]
    if ground != ground:  # NaN: a nodata column (all blocked; its scale is never flown)
        ground = 0.0
    return profile_scale(law, parameter, ref_m, k * dz_m - ground)


@jit
def _stored_scales(
    law: int,
    parameter: float,
    ref_m: float,
    heights_m: np.ndarray,
    dz_m: float,
    ny: int,
    base: np.ndarray,
    lo: np.ndarray,
    count: np.ndarray,
    total: int,
) -> np.ndarray:
    out = np.ones(total)
    for c in range(base.shape[0]):
        i = c // ny
        j = c - i * ny
        for level in range(count[c]):
            out[base[c] + level] = voxel_scale(law, parameter, ref_m, heights_m, dz_m, i, j, lo[c] + level)
    return out


def stored_scales(terrain, profile: tuple[int, float, float]) -> np.ndarray:
    """The scale of every stored voxel of ``terrain`` (a :class:`core.terrain.Terrain`), in stored
    order, for a profile's :attr:`HeightProfile.code`."""
    base, lo, count = terrain.stored_columns()
    law, parameter, ref = profile
    return _stored_scales(
        law,
        parameter,
        ref,
        np.ascontiguousarray(terrain.heights_m, dtype=np.float64),
        float(terrain.params.dz_m),
        terrain.shape[1],
        np.asarray(base, dtype=np.int64),
        np.asarray(lo, dtype=np.int64),
        np.asarray(count, dtype=np.int64),
        int(terrain.stored_voxels),
    )


@jit
def path_scales(
    law: int, parameter: float, ref_m: float, heights_m: np.ndarray, dz_m: float, voxels: np.ndarray
) -> np.ndarray:
    """The scale of each voxel of ``voxels`` (``(n, 3)`` indices in the frame of ``heights_m``)."""
    out = np.empty(voxels.shape[0])
    for n in range(voxels.shape[0]):
        out[n] = voxel_scale(law, parameter, ref_m, heights_m, dz_m, voxels[n, 0], voxels[n, 1], voxels[n, 2])
    return out


# ------------------------------------------------------------------------------------- gridded fields


class FieldArrays(NamedTuple):
    """A gridded wind field placed on a terrain, for the compiled code (model.md "Wind").

    ``uvw`` ``(nt, nh, gy, gx, 3)`` holds the field's vectors (east, north, up; m/s) at its times,
    at its heights above the ground ``levels_m`` (``(nh,)``, increasing, m) and at its grid
    points; ``col_x``, ``col_y`` ``(nx, ny)`` are the fractional grid indices of each terrain
    column's centre (held inside the grid); ``ground_m`` ``(ny, nx)`` the terrain's ground (m,
    NaN for nodata) and ``dz_m`` its layer height.  ``seg_sample``, ``seg_weight`` give each wind
    segment (:meth:`core.wind.WindSeries.segments`) its field time: sample ``n`` and the weight of
    sample ``n + 1`` (0 for a ``step`` wind).  An empty ``uvw`` (``nt == 0``): no field.
    """

    uvw: np.ndarray
    levels_m: np.ndarray
    col_x: np.ndarray
    col_y: np.ndarray
    ground_m: np.ndarray
    dz_m: float
    seg_sample: np.ndarray
    seg_weight: np.ndarray


#: The :class:`FieldArrays` of a wind without a gridded field, for the compiled code's calls (never
#: written to).
NO_FIELD = FieldArrays(
    np.zeros((0, 1, 1, 1, 3)),
    np.zeros(1),
    np.zeros((1, 1)),
    np.zeros((1, 1)),
    np.zeros((1, 1)),
    1.0,
    np.zeros(1, dtype=np.int64),
    np.zeros(1),
)


@jit
def _bracket(x: float, size: int) -> tuple[int, float]:
    """``(lower index, weight of the upper)`` of the fractional index ``x`` in ``[0, size - 1]``."""
    if size == 1:
        return 0, 0.0
    lower = min(int(math.floor(x)), size - 2)
    return lower, x - lower


@jit
def field_wind(field: FieldArrays, i: int, j: int, k: int, segment: int) -> tuple[float, float, float]:
    """The wind (east, north, up; m/s) at the centre of voxel ``(i, j, k)`` in wind segment
    ``segment``: trilinear in space over the field's grid (bilinear at the column's fractional
    grid position, linear in height above the ground ``k*dz_m - ground``, held at the lowest and
    the highest level beyond them), then linear between the segment's two field times
    (model.md "Wind")."""
    ground = field.ground_m[j, i]
    if ground != ground:  # NaN: a nodata column (all blocked; never flown)
        ground = 0.0
    levels = field.levels_m
    nh = levels.shape[0]
    h = min(max(k * field.dz_m - ground, levels[0]), levels[nh - 1])
    lz = 0
    while lz < nh - 2 and h > levels[lz + 1]:
        lz += 1
    fz = 0.0 if nh == 1 else (h - levels[lz]) / (levels[lz + 1] - levels[lz])
    nt, _, gy, gx, _ = field.uvw.shape
    lx, fx = _bracket(field.col_x[i, j], gx)
    ly, fy = _bracket(field.col_y[i, j], gy)
    n = field.seg_sample[segment]
    ft = field.seg_weight[segment]
    out = np.zeros(3)
    for dt in range(2):
        wt = ft if dt == 1 else 1.0 - ft
        if wt == 0.0:
            continue
        tn = min(n + dt, nt - 1)
        for dz in range(2):
            wz = fz if dz == 1 else 1.0 - fz
            if wz == 0.0:
                continue
            for dy in range(2):
                wy = fy if dy == 1 else 1.0 - fy
                if wy == 0.0:
                    continue
                for dx in range(2):
                    wx = fx if dx == 1 else 1.0 - fx
                    if wx == 0.0:
                        continue
                    weight = wt * wz * wy * wx
                    for c in range(3):
                        out[c] += weight * field.uvw[tn, lz + dz, ly + dy, lx + dx, c]
    return out[0], out[1], out[2]


@jit
def field_extremes(field: FieldArrays, free_voxels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per wind segment, over the voxels ``free_voxels`` (``(n, 3)``): the least and the largest
    component of the field's wind (``(nseg, 3)`` each, m/s) and its largest speed (``(nseg,)``)."""
    nseg = field.seg_sample.shape[0]
    low = np.full((nseg, 3), np.inf)
    high = np.full((nseg, 3), -np.inf)
    top = np.zeros(nseg)
    for s in range(nseg):
        for v in range(free_voxels.shape[0]):
            w = field_wind(field, free_voxels[v, 0], free_voxels[v, 1], free_voxels[v, 2], s)
            speed2 = 0.0
            for c in range(3):
                low[s, c] = min(low[s, c], w[c])
                high[s, c] = max(high[s, c], w[c])
                speed2 += w[c] * w[c]
            top[s] = max(top[s], math.sqrt(speed2))
    return low, high, top


@dataclass(frozen=True)
class WindGrid:
    """A gridded wind field (model.md "Wind"): ``uvw[n, l, y, x] = [u, v, w]`` (east, north, up;
    m/s) at times ``times_s[n]`` (s since departure, increasing), at heights ``levels_m[l]`` (m
    above the ground, increasing) and at grid points ``(x_coords[x], y_coords[y])`` (each axis
    increasing, in the coordinates of ``crs``: ``"terrain"`` for metres from the terrain's first
    cell centre, else a CRS such as ``EPSG:4326`` for longitude and latitude)."""

    times_s: np.ndarray
    levels_m: np.ndarray
    x_coords: np.ndarray
    y_coords: np.ndarray
    uvw: np.ndarray
    crs: str = "terrain"
    #: Times are POSIX seconds (UTC) rather than seconds since departure: see :meth:`departing`.
    absolute: bool = False

    def __post_init__(self) -> None:
        nt, nh, gy, gx = len(self.times_s), len(self.levels_m), len(self.y_coords), len(self.x_coords)
        if self.uvw.shape != (nt, nh, gy, gx, 3):
            raise InvalidWindField(
                f"a wind field's vectors must have the shape (times, levels, y, x, 3) = "
                f"{(nt, nh, gy, gx, 3)}, got {self.uvw.shape}"
            )
        if min(nt, nh, gy, gx) < 1:
            raise InvalidWindField("a wind field needs at least one time, level and grid point")
        for name, axis in (
            ("times_s", self.times_s),
            ("levels_m", self.levels_m),
            ("x", self.x_coords),
            ("y", self.y_coords),
        ):
            if not np.isfinite(axis).all() or np.any(np.diff(axis) <= 0):
                raise InvalidWindField(f"a wind field's {name} must be finite and strictly increasing")
        if not np.isfinite(self.uvw).all():
            raise InvalidWindField("a wind field's vectors must be finite numbers")
        if self.times_s[0] < 0 and not self.absolute:
            raise InvalidWindField("a wind field's times are seconds since departure and cannot be negative")
        if self.levels_m[0] < 0:
            raise InvalidWindField(
                "a wind field's levels are heights above the ground and cannot be negative"
            )

    def departing(self, depart_s: float | None, interpolation: str = "step") -> WindGrid:
        """The field in seconds since a departure at ``depart_s`` (POSIX seconds, UTC) for a field
        with absolute times: from the sample in effect at departure on (``linear``: the field
        interpolated to the departure), earlier ones dropped.  A field in seconds since departure
        is returned as it is; with absolute times it needs ``depart_s``."""
        if not self.absolute:
            return self
        if depart_s is None or not math.isfinite(depart_s):
            raise InvalidWind("a wind field with absolute times needs the plan's departure time (depart_at)")
        rel = self.times_s - float(depart_s)
        first = max(int(np.searchsorted(rel, 0.0, side="right")) - 1, 0)
        times, uvw = rel[first:].copy(), self.uvw[first:].copy()
        if times[0] < 0.0:
            if interpolation == "linear" and len(times) > 1:
                f = -times[0] / (times[1] - times[0])
                uvw[0] = uvw[0] + f * (uvw[1] - uvw[0])
            times[0] = 0.0
        return WindGrid(times, self.levels_m, self.x_coords, self.y_coords, uvw, self.crs)

    def fractional_index(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The fractional grid indices of the points ``(x, y)`` (in the field's ``crs``), held
        inside the grid (a point beyond its edge feels the edge's wind)."""
        fx = np.interp(x, self.x_coords, np.arange(len(self.x_coords), dtype=np.float64))
        fy = np.interp(y, self.y_coords, np.arange(len(self.y_coords), dtype=np.float64))
        return fx, fy

    def speed_mps(self) -> np.ndarray:
        """The field's largest speed per time (m/s, ``(nt,)``)."""
        return np.sqrt((self.uvw**2).sum(axis=-1)).reshape(len(self.times_s), -1).max(axis=1)


@dataclass(frozen=True)
class PlacedField:
    """A :class:`WindGrid` placed on a terrain's columns: ``col_x``, ``col_y`` ``(nx, ny)`` are each
    column centre's fractional grid indices (:meth:`WindGrid.fractional_index`), computed once per
    terrain and field."""

    grid: WindGrid
    col_x: np.ndarray
    col_y: np.ndarray


def place_on_columns(grid: WindGrid, column_x: np.ndarray, column_y: np.ndarray) -> PlacedField:
    """Place ``grid`` on a terrain whose column centres are at ``(column_x, column_y)`` (``(nx,
    ny)`` each, in the grid's ``crs``)."""
    fx, fy = grid.fractional_index(
        np.asarray(column_x, dtype=np.float64), np.asarray(column_y, dtype=np.float64)
    )
    return PlacedField(
        grid,
        np.ascontiguousarray(fx.reshape(np.shape(column_x))),
        np.ascontiguousarray(fy.reshape(np.shape(column_y))),
    )


def place_on_terrain_frame(grid: WindGrid, shape: tuple[int, int], cell_m: float) -> PlacedField:
    """Place a field given in the terrain's own frame (``crs == "terrain"``: metres from the
    first cell centre) on ``shape = (nx, ny)`` columns of ``cell_m`` metres."""
    nx, ny = shape
    x = np.repeat(np.arange(nx, dtype=np.float64)[:, None] * cell_m, ny, axis=1)
    y = np.repeat(np.arange(ny, dtype=np.float64)[None, :] * cell_m, nx, axis=0)
    return place_on_columns(grid, x, y)


@jit
def _stored_voxels(ny: int, base: np.ndarray, lo: np.ndarray, count: np.ndarray, total: int) -> np.ndarray:
    out = np.empty((total, 3), dtype=np.int64)
    for c in range(base.shape[0]):
        i = c // ny
        j = c - i * ny
        for level in range(count[c]):
            at = base[c] + level
            out[at, 0] = i
            out[at, 1] = j
            out[at, 2] = lo[c] + level
    return out


def free_voxels(terrain) -> np.ndarray:
    """The ``(n, 3)`` indices of the free voxels of ``terrain`` (a :class:`core.terrain.Terrain`)."""
    base, lo, count = terrain.stored_columns()
    every = _stored_voxels(
        terrain.shape[1],
        np.asarray(base, dtype=np.int64),
        np.asarray(lo, dtype=np.int64),
        np.asarray(count, dtype=np.int64),
        int(terrain.stored_voxels),
    )
    return np.ascontiguousarray(every[np.asarray(terrain.stored_free()) != 0])


def field_bounds(field: FieldArrays, voxels: np.ndarray) -> tuple[np.ndarray, float, float]:
    """What the time heuristic in a gridded field assumes (model.md "The time heuristic in a wind
    that varies with height and place"): per wind segment the centre of the box that holds the
    field's wind at every voxel of ``voxels`` (``(nseg, 3)`` m/s), the largest half-diagonal of
    those boxes (m/s) and the field's largest speed (m/s).

    The boxes are taken at the field's own times and blended for a segment between two of them:
    a blend of two vectors lies in the blend of their boxes.
    """
    nt = field.uvw.shape[0]
    at_samples = field._replace(seg_sample=np.arange(nt, dtype=np.int64), seg_weight=np.zeros(nt))
    low, high, top = field_extremes(at_samples, np.ascontiguousarray(voxels, dtype=np.int64))
    return blended_bounds(field, low, high, top)


def blended_bounds(
    field: FieldArrays, low: np.ndarray, high: np.ndarray, top: np.ndarray
) -> tuple[np.ndarray, float, float]:
    """:func:`field_bounds` of the boxes ``[low[n], high[n]]`` (``(nt, 3)`` m/s) and the largest
    speeds ``top[n]`` (m/s) that hold the wind at the field's time ``n``: blended per segment."""
    nt = field.uvw.shape[0]
    n = field.seg_sample
    nxt = np.minimum(n + 1, nt - 1)
    f = field.seg_weight[:, None]
    seg_low = (1.0 - f) * low[n] + f * low[nxt]
    seg_high = (1.0 - f) * high[n] + f * high[nxt]
    centre = np.ascontiguousarray(0.5 * (seg_low + seg_high))
    radius = float(np.max(np.linalg.norm(0.5 * (high - low), axis=1)))
    return centre, radius, float(np.max(top))


# ------------------------------------------------------------------------------ envelopes of a region


@dataclass(frozen=True)
class WindEnvelope:
    """Bounds on the wind of every free voxel of a frame wider than the terrain searched (a region,
    searched on corridors of its tiles): the time heuristic takes them instead of those over the
    terrain's own free voxels, so that it is the same, and admissible, on every corridor (model.md
    "Wind on a region").

    ``scale_range`` holds a height profile's scale at every free voxel (``(lo, hi)``; None without a
    profile).  ``field_low``, ``field_high`` (``(nt, 3)`` m/s) and ``field_top`` (``(nt,)`` m/s) hold a
    gridded field's wind at each of its times, and its largest speed (None without a field).
    """

    scale_range: tuple[float, float] | None = None
    field_low: np.ndarray | None = None
    field_high: np.ndarray | None = None
    field_top: np.ndarray | None = None

    def field_bounds(self, field: FieldArrays) -> tuple[np.ndarray, float, float]:
        """:func:`field_bounds` from the envelope's boxes (the field's segments from ``field``)."""
        if self.field_low is None or self.field_high is None or self.field_top is None:
            raise ValueError("this wind envelope has no field boxes")
        return blended_bounds(field, self.field_low, self.field_high, self.field_top)


#: Relative widening of a field's envelope (see :func:`field_envelope`).
ENVELOPE_SLACK = 1e-9


def profile_envelope(profile: tuple[int, float, float], max_agl_m: float) -> tuple[float, float]:
    """The least and largest scale of a profile (its :attr:`HeightProfile.code`) over every voxel at
    most ``max_agl_m`` above the ground of its column.

    The scale rises with height under both laws (``alpha >= 0``; ``h_ref > z0``), and heights are
    held at ``MIN_HEIGHT_M`` or more, so the range is the scale at ``MIN_HEIGHT_M`` to that at
    ``max_agl_m``: it holds on any terrain whose bands end ``max_agl_m`` above the ground."""
    law, parameter, ref = profile
    # Widened as a field's envelope is: a voxel's k*dz - ground may pass max_agl_m by an ulp.
    return (
        float(profile_scale(law, parameter, ref, MIN_HEIGHT_M)) * (1.0 - ENVELOPE_SLACK),
        float(profile_scale(law, parameter, ref, max(max_agl_m, MIN_HEIGHT_M))) * (1.0 + ENVELOPE_SLACK),
    )


def field_envelope(
    grid: WindGrid, col_x: np.ndarray, col_y: np.ndarray, max_agl_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per time of ``grid``, the box (``low``, ``high``, ``(nt, 3)`` m/s) and the largest speed
    (``(nt,)`` m/s) of its wind at any voxel at most ``max_agl_m`` above the ground whose column's
    fractional grid indices lie within the ranges of ``col_x``, ``col_y`` (any shape: the columns of
    a frame's edge bound those of its inside, the placement being continuous and one to one).

    :func:`field_wind` blends, with weights summing to 1, the grid points of the brackets around a
    voxel's position and height, so its wind lies in the box of those points' vectors, and its speed
    is at most their largest speed: the bounds are the box over the grid points a voxel may blend.
    """
    _, nh, gy, gx, _ = grid.uvw.shape

    def span(values: np.ndarray, size: int) -> slice:
        lo, hi = float(np.min(values)), float(np.max(values))
        return slice(max(int(math.floor(lo)), 0), min(int(math.ceil(hi)), size - 1) + 1)

    # Heights above the ground are held within the levels; a voxel at most max_agl_m up blends
    # levels up to the first at or above max_agl_m.
    top_level = min(int(np.searchsorted(grid.levels_m, max_agl_m, side="left")), nh - 1)
    box = grid.uvw[:, : top_level + 1, span(col_y, gy), span(col_x, gx), :]
    nt = box.shape[0]
    flat = box.reshape(nt, -1, 3)
    # A blend's rounding can land an ulp beyond its points' box: widen it by far more than that.
    slack = ENVELOPE_SLACK * max(1.0, float(np.abs(flat).max()))
    top = np.sqrt((flat**2).sum(axis=-1)).max(axis=1)
    return flat.min(axis=1) - slack, flat.max(axis=1) + slack, top * (1.0 + ENVELOPE_SLACK) + slack
