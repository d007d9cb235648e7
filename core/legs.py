"""Straight legs from a lattice path (model.md "Straight legs").

The search returns a path of voxel steps; an autopilot flies straight legs
between waypoints.  :func:`shorten` replaces runs of the lattice path by
straight legs between its turning points where a leg stays in free space and
the plan's objective does not get worse.

- **Exact traversal.**  :func:`segment_clear` visits every voxel whose closed
  box the segment touches, corners and edges included (a conservative
  supercover in the manner of Amanatides and Woo's traversal), and decides each
  touch in integer arithmetic: voxel centres are integers in index units and
  box faces half-integers, so every crossing parameter is a ratio of integers
  and no rounding can let a graze through.
- **The objective.**  Rounds of labels over the candidates in path order (a
  DAG): round ``c`` holds each one's least cost over ``c`` legs, each leg's cost
  from the time the UAV reaches its first point (the wind triangle along it,
  integrated across wind changes).  The legs are the fewest within a slack of
  the least found and never above the lattice path, which is among them.
- **The candidates.**  The turning points, then again with the free voxels a
  few levels above those near the waypoints they leave: from there a leg sees
  over the terrain the lattice path hugs.  Then two turning points at a time
  merge into one further along a leg, where a leg sees round what the lattice
  path went along.

The functions are numba-compiled and use :mod:`core.flight`'s arithmetic, so a
leg's predicted time here equals its measured time to the bit.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from core.flight import leg_time, segment_at, track_sums, travel_time, wind_cost_term
from core.jit import jit
from core.kernel import COST_TIE_RTOL, grown
from core.power import G_MPS2, leg_energy_j
from core.windfield import LAW_NONE, FieldArrays, field_wind, voxel_scale

#: Objectives of :func:`shorten` (model.md "Search").
LEG_WEIGHTED = 0
LEG_TIME = 1
LEG_DISTANCE = 2
LEG_ENERGY = 3


@jit
def _slab(a: int, d: int, c: int) -> tuple[int, int, int, int]:
    """The parameters ``t`` where ``|a + t*d - c| <= 1/2`` on one axis, as the fractions
    ``(lo_num, lo_den, hi_num, hi_den)`` with positive denominators: ``[0, 1]`` or empty when
    ``d == 0``.  In half units ``2a + 2td`` meets the face ``2c -/+ 1`` at ``t = (2(c-a) -/+ 1) / 2d``."""
    if d == 0:
        if a == c:
            return 0, 1, 1, 1
        return 1, 1, 0, 1
    n1 = 2 * (c - a) - 1
    n2 = 2 * (c - a) + 1
    den = 2 * d
    if den < 0:
        return -n2, -den, -n1, -den
    return n1, den, n2, den


@jit
def _later(n1: int, d1: int, n2: int, d2: int) -> bool:
    """``n1/d1 > n2/d2`` for positive denominators, exactly."""
    return n1 * d2 > n2 * d1


@jit
def _meet(
    lo_n: int, lo_d: int, hi_n: int, hi_d: int, a: int, d: int, c: int
) -> tuple[int, int, int, int, bool]:
    """The interval ``[lo, hi]`` cut by axis ``(a, d)``'s slab of cell ``c``, and whether it is not
    empty (a single point counts: a touch at a corner or an edge is a touch)."""
    sl_n, sl_d, sh_n, sh_d = _slab(a, d, c)
    if _later(sl_n, sl_d, lo_n, lo_d):
        lo_n, lo_d = sl_n, sl_d
    if _later(hi_n, hi_d, sh_n, sh_d):
        hi_n, hi_d = sh_n, sh_d
    return lo_n, lo_d, hi_n, hi_d, not _later(lo_n, lo_d, hi_n, hi_d)


@jit
def _cells(a: int, d: int, lo_n: int, lo_d: int, hi_n: int, hi_d: int) -> tuple[int, int]:
    """The cells along one axis that the segment touches for ``t`` in ``[lo, hi]`` (not empty),
    exactly: those ``c`` with ``|a + t*d - c| <= 1/2`` for some such ``t``.  The axis's position runs
    from its least, ``y0 = a + d*n0/d0``, to its most, ``y1``, so ``c`` runs from ``ceil(y0 - 1/2)``
    to ``floor(y1 + 1/2)``: integer divisions in half units."""
    if d >= 0:
        n0, d0, n1, d1 = lo_n, lo_d, hi_n, hi_d
    else:
        n0, d0, n1, d1 = hi_n, hi_d, lo_n, lo_d
    first = -((d0 - 2 * (a * d0 + d * n0)) // (2 * d0))  # ceil(p / q) = -((-p) // q) for q > 0
    last = (2 * (a * d1 + d * n1) + d1) // (2 * d1)
    return first, last


@jit
def _free(
    base: np.ndarray, lo: np.ndarray, count: np.ndarray, free: np.ndarray, ny: int, i: int, j: int, k: int
) -> bool:
    """Whether voxel ``(i, j, k)`` is free in a terrain's stored columns (``Terrain.stored_columns``)."""
    c = i * ny + j
    level = k - lo[c]
    if level < 0 or level >= count[c]:
        return False
    return free[base[c] + level] != 0


@jit
def _walk(
    a: np.ndarray,
    b: np.ndarray,
    base: np.ndarray,
    lo: np.ndarray,
    count: np.ndarray,
    free: np.ndarray,
    ny: int,
    collect: bool,
) -> tuple[bool, np.ndarray]:
    """Every voxel the segment from centre ``a`` to centre ``b`` touches: with ``collect``, their
    indices in traversal order; without, whether all are free (stopping at the first that is not)."""
    dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    out = np.empty((16 if collect else 0, 3), dtype=np.int64)
    n = 0
    step = 1 if dx >= 0 else -1
    for cx in range(a[0], b[0] + step, step):
        xl_n, xl_d, xh_n, xh_d, ok = _meet(0, 1, 1, 1, a[0], dx, cx)
        if not ok:
            continue
        y_first, y_last = _cells(a[1], dy, xl_n, xl_d, xh_n, xh_d)
        for cy in range(y_first, y_last + 1):
            if dz == 0:
                # A level segment touches its own level only (|k - c| <= 1/2 for integers), and every
                # column of the slab's exact run: no fractions to cut.
                z_first = z_last = a[2]
            else:
                yl_n, yl_d, yh_n, yh_d, ok = _meet(xl_n, xl_d, xh_n, xh_d, a[1], dy, cy)
                if not ok:
                    continue
                # Every level of the exact range is touched: the column's run of them, in one go.
                z_first, z_last = _cells(a[2], dz, yl_n, yl_d, yh_n, yh_d)
            if collect:
                for cz in range(z_first, z_last + 1):
                    if n == out.shape[0]:
                        out = grown(out, n)
                    out[n, 0], out[n, 1], out[n, 2] = cx, cy, cz
                    n += 1
                continue
            column = cx * ny + cy
            first, last = z_first - lo[column], z_last - lo[column]
            if first < 0 or last >= count[column]:
                return False, out  # below or above the column's band
            for level in range(base[column] + first, base[column] + last + 1):
                if free[level] == 0:
                    return False, out
    return True, out[:n]


@jit
def path_turns(voxels: np.ndarray) -> np.ndarray:
    """Indices into the voxel path ``voxels`` (``(n, 3)``) of its start, its goal and every voxel
    where the step direction changes: the ends of its runs of identical moves."""
    n = voxels.shape[0]
    out = np.empty(n, dtype=np.int64)
    size = 0
    for q in range(n):
        if (
            q == 0
            or q == n - 1
            or voxels[q, 0] - voxels[q - 1, 0] != voxels[q + 1, 0] - voxels[q, 0]
            or voxels[q, 1] - voxels[q - 1, 1] != voxels[q + 1, 1] - voxels[q, 1]
            or voxels[q, 2] - voxels[q - 1, 2] != voxels[q + 1, 2] - voxels[q, 2]
        ):
            out[size] = q
            size += 1
    return out[:size]


def segment_voxels(a: tuple[int, int, int], b: tuple[int, int, int]) -> np.ndarray:
    """Every voxel whose closed box the segment between the centres of voxels ``a`` and ``b`` touches.

    Parameters
    ----------
    a, b:
        Voxel indices ``[i, j, k]``; the segment joins their centres, the aircraft a point on it.

    Returns
    -------
    numpy.ndarray
        ``(n, 3)`` int64 voxel indices, each once, slab by slab from ``a``'s x to ``b``'s; a voxel
        touched only at a corner or along an edge is included.
    """
    empty = np.zeros(1, dtype=np.int64)
    _, voxels = _walk(
        np.asarray(a, dtype=np.int64),
        np.asarray(b, dtype=np.int64),
        empty,
        empty.astype(np.int32),
        empty.astype(np.int32),
        np.zeros(1, dtype=np.uint8),
        1,
        True,
    )
    return voxels


@jit
def segment_clear(
    a: np.ndarray,
    b: np.ndarray,
    base: np.ndarray,
    lo: np.ndarray,
    count: np.ndarray,
    free: np.ndarray,
    ny: int,
) -> bool:
    """Whether every voxel the segment between the centres of voxels ``a`` and ``b`` touches
    (:func:`segment_voxels`) is free in the stored columns ``(base, lo, count)`` and ``free``
    mask of a terrain (``Terrain.stored_columns``, ``Terrain.stored_free``)."""
    # A few points of the segment first, halving the spacing each round: a segment through a hill
    # is seen blocked after a handful of lookups, where the walk would go voxel by voxel up to it.
    # The voxel whose centre is nearest a point of the segment is one the segment touches (the
    # point lies in its closed box), so a blocked one there is a blocked one of the walk.
    for depth in range(1, PROBE_DEPTH + 1):
        parts = 1 << depth
        for p in range(1, parts, 2):  # the points t = p / parts not probed yet
            i = (2 * parts * a[0] + 2 * p * (b[0] - a[0]) + parts) // (2 * parts)
            j = (2 * parts * a[1] + 2 * p * (b[1] - a[1]) + parts) // (2 * parts)
            k = (2 * parts * a[2] + 2 * p * (b[2] - a[2]) + parts) // (2 * parts)
            if not _free(base, lo, count, free, ny, i, j, k):
                return False
    clear, _ = _walk(a, b, base, lo, count, free, ny, False)
    return clear


#: The probes :func:`segment_clear` makes before its walk: ``2**PROBE_DEPTH - 1`` points.
PROBE_DEPTH = 4


@jit
def leg_wind_cost(
    seg_start_s: np.ndarray,
    seg_wind: np.ndarray,
    speeds: np.ndarray,
    di: int,
    dj: int,
    dk: int,
    cell_m: float,
    dz_m: float,
    t0_s: float,
    per_metre_j: float,
) -> float:
    """Eq. 8's wind cost of a leg of ``(di, dj, dk)`` voxels leaving at ``t0_s`` (model.md
    "Straight legs"): the leg counts as ``max(|di|, |dj|, |dk|)`` equal steps, as many as the
    lattice moves it stands for, each with the wind at its start time.  ``speeds`` holds the leg's
    ground speeds (:func:`leg_time`); ``per_metre_j`` > 0 scales each term by that many J per metre
    of step (the ``energy_scaled`` wind cost, r1), 0 keeps it as printed."""
    steps = max(abs(di), abs(dj), abs(dk))
    dx, dy, dz = di * cell_m, dj * cell_m, dk * dz_m
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    ux, uy, uz = dx / length, dy / length, dz / length
    segment = segment_at(seg_start_s, t0_s)
    last = seg_start_s.shape[0] - 1
    # Step q starts at q * length / steps along the leg; its start time grows with q, so the steps
    # that start in one wind segment are a run of q, and each of them adds the same term: a leg
    # costs a binary search per wind change, not a walk over its steps.
    total = 0.0
    first = 0  # the first step not counted yet
    s = segment
    while first < steps:
        end = steps
        if s < last:  # the first step that starts after this segment: a binary search over q
            below, above = first, steps
            while below < above:
                q = (below + above) >> 1
                t = t0_s
                if q > 0:
                    t += travel_time(seg_start_s, speeds, segment, t0_s, q * length / steps)
                if segment_at(seg_start_s, t) > s:
                    above = q
                else:
                    below = q + 1
            end = below
        if end > first:
            term = wind_cost_term(seg_wind[s, 0], seg_wind[s, 1], seg_wind[s, 2], ux, uy, uz)
            total += (end - first) * (term * per_metre_j * length / steps if per_metre_j > 0.0 else term)
        first = end
        s += 1
    return total


@jit
def fly_legs(
    points: np.ndarray,
    cell_m: float,
    dz_m: float,
    seg_start_s: np.ndarray,
    seg_wind: np.ndarray,
    airspeed: float,
    model: int,
    max_climb_mps: float,
    max_descent_mps: float,
    no_field: FieldArrays,
) -> tuple[np.ndarray, np.ndarray, float, tuple[float, float, float, float], np.ndarray, np.ndarray]:
    """The straight legs between the voxels ``points`` (``(m, 3)``) flown in one wind everywhere
    (airspeed in m/s, the flight model's code, the climb and descent limits in m/s), in one pass.

    Returns the legs (``(m - 1, 3)`` m), the arrival at each point (s: each leg's wind triangle
    integrated across wind changes, as :func:`core.flight.fly_field_path` flies a step), their
    Eq. 8 wind cost (each leg as :func:`leg_wind_cost` counts it, as printed), their
    :func:`core.flight.track_sums` (m), and at each point the wind on arrival (m/s, ``(m, 3)``) and
    the ground speed of the leg that leaves it (m/s, NaN at the last), as
    :func:`core.flight.departure_winds` gives them.  Their energy is not flown here: numba
    optimises a compiled caller's callees again, and :func:`core.power.leg_energy_j` called from
    here made a first compile about a second longer.  ``no_field`` is
    :data:`core.windfield.NO_FIELD`, passed rather than read as a global: numba freezes a global's
    arrays read-only, and :func:`core.flight.leg_time` would compile again."""
    legs = points.shape[0] - 1
    deltas_m = np.empty((legs, 3))
    arrival = np.zeros(legs + 1)
    # Filled element by element: numba's np.full and a row assigned as a slice took 3 s more of a
    # first compile here.
    winds = np.empty((legs + 1, 3))
    departure = np.empty(legs + 1)
    departure[legs] = np.nan
    speeds = np.zeros(seg_start_s.shape[0])
    wind_cost = 0.0
    for n in range(legs + 1):
        segment = segment_at(seg_start_s, arrival[n])
        for axis in range(3):
            winds[n, axis] = seg_wind[segment, axis]
        if n == legs:
            break
        di = points[n + 1, 0] - points[n, 0]
        dj = points[n + 1, 1] - points[n, 1]
        dk = points[n + 1, 2] - points[n, 2]
        dx, dy, dz = di * cell_m, dj * cell_m, dk * dz_m
        deltas_m[n, 0], deltas_m[n, 1], deltas_m[n, 2] = dx, dy, dz
        # the leg's time, and its ground speeds in the segments it flies through for the wind cost
        arrival[n + 1] = arrival[n] + leg_time(
            seg_start_s,
            seg_wind,
            speeds,
            dx,
            dy,
            dz,
            arrival[n],
            airspeed,
            model,
            max_climb_mps,
            max_descent_mps,
            1.0,
            no_field,
            # the voxel it leaves, which no field reads: constants would be literal types here, and
            # leg_time would compile again for them
            points[n, 0],
            points[n, 1],
            points[n, 2],
        )
        departure[n] = speeds[segment]  # the leg's ground speed as it leaves (leg_time leaves it there)
        wind_cost += leg_wind_cost(seg_start_s, seg_wind, speeds, di, dj, dk, cell_m, dz_m, arrival[n], 0.0)
    return deltas_m, arrival, wind_cost, track_sums(deltas_m), winds, departure


class LegModel(NamedTuple):
    """What a leg's time and cost depend on, for the compiled functions here: the grid's spacing
    (m), the wind's segments (:meth:`core.wind.WindSeries.segments`), the airspeed (m/s), the
    flight model's code, the climb and descent limits (m/s, ``inf`` for none), the objective's
    code and its weights (Eq. 6's λ1, λ2; Eq. 7's r1, r2 in J/m; the wind cost's J per metre for
    ``energy_scaled``, else 0), and for ``LEG_ENERGY`` the mass (kg) and the power curve's arrays
    (:meth:`core.power.PowerCurve.arrays`; placeholders otherwise), the wind's height profile
    (:attr:`core.wind.WindSeries.profile_code`, ``LAW_NONE`` for none) with the terrain's ``(ny,
    nx)`` ground heights (m), and a gridded ``field`` (:class:`core.windfield.FieldArrays`, empty
    for none), and what bounds the objective to go (:func:`cost_to_go_floor`): the fastest ground
    speed any leg flies at (m/s, ``inf`` where none is known) and the least power any leg draws (W,
    0 where none is known).  Built by :func:`core.planner.leg_model`."""

    cell_m: float
    dz_m: float
    seg_start_s: np.ndarray
    seg_wind: np.ndarray
    airspeed: float
    model: int
    max_climb_mps: float
    max_descent_mps: float
    objective: int
    lambda1: float
    lambda2: float
    r1_j_per_m: float
    r2_j_per_m: float
    wind_per_metre_j: float
    mass_kg: float
    power_kind: int
    power_rotary: np.ndarray
    power_table_v: np.ndarray
    power_table_w: np.ndarray
    profile_law: int
    profile_parameter: float
    profile_ref_m: float
    heights_m: np.ndarray
    field: FieldArrays
    fastest_mps: float
    least_power_w: float


@jit
def substep_voxel(a: int, d: int, q: int, n: int) -> int:
    """Along one axis, the voxel nearest the start of sub-step ``q`` of ``n`` of a leg from voxel
    ``a`` over ``d`` voxels: ``a + q*d/n`` rounded, halves up, in integers (model.md "Straight
    legs")."""
    return a + (2 * q * d + n) // (2 * n)


@jit
def leg_substeps(points: np.ndarray, cell_m: float, dz_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sub-steps that straight legs between the voxel centres ``points`` (``(m, 3)``) are flown
    as in a wind that varies with height (model.md "Straight legs"): each leg of ``(di, dj, dk)``
    voxels in ``max(|di|, |dj|, |dk|)`` equal sub-steps.  Returns their ``(N, 3)`` offsets (m),
    the ``(N, 3)`` voxels whose wind each feels (:func:`substep_voxel`) and, per point, the
    number of sub-steps before it."""
    total = 0
    for n in range(points.shape[0] - 1):
        d = points[n + 1] - points[n]
        total += max(abs(d[0]), abs(d[1]), abs(d[2]))
    deltas = np.empty((total, 3))
    voxels = np.empty((total, 3), dtype=np.int64)
    ends = np.zeros(points.shape[0], dtype=np.int64)
    at = 0
    for n in range(points.shape[0] - 1):
        di, dj, dk = (
            points[n + 1, 0] - points[n, 0],
            points[n + 1, 1] - points[n, 1],
            points[n + 1, 2] - points[n, 2],
        )
        steps = max(abs(di), abs(dj), abs(dk))
        for q in range(steps):
            deltas[at, 0] = di * cell_m / steps
            deltas[at, 1] = dj * cell_m / steps
            deltas[at, 2] = dk * dz_m / steps
            voxels[at, 0] = substep_voxel(points[n, 0], di, q, steps)
            voxels[at, 1] = substep_voxel(points[n, 1], dj, q, steps)
            voxels[at, 2] = substep_voxel(points[n, 2], dk, q, steps)
            at += 1
        ends[n + 1] = at
    return deltas, voxels, ends


@jit
def _field_leg(
    m: LegModel,
    speeds: np.ndarray,
    powers: np.ndarray,
    ai: int,
    aj: int,
    ak: int,
    di: int,
    dj: int,
    dk: int,
    t0_s: float,
) -> tuple[float, float, float]:
    """``(arrival s, Eq. 8 wind cost, energy J)`` of a leg in a wind that varies with height or
    place: its :func:`leg_substeps`, each in the wind of its voxel and from the time the one before
    ends (the arithmetic of :func:`core.flight.fly_field_path` over them, and for ``LEG_ENERGY``
    of :func:`core.power.path_field_energy_j`; the energy is 0 for the other objectives); ``inf``
    where infeasible."""
    steps = max(abs(di), abs(dj), abs(dk))
    dx, dy, dz = di * m.cell_m / steps, dj * m.cell_m / steps, dk * m.dz_m / steps
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    t = t0_s
    wind = 0.0
    energy = 0.0
    fielded = m.field.uvw.shape[0] != 0
    for q in range(steps):
        vi = substep_voxel(ai, di, q, steps)
        vj = substep_voxel(aj, dj, q, steps)
        vk = substep_voxel(ak, dk, q, steps)
        s = segment_at(m.seg_start_s, t)
        step_j = 0.0
        if fielded:
            wx, wy, wz = field_wind(m.field, vi, vj, vk, s)
            w = wind_cost_term(wx, wy, wz, dx / length, dy / length, dz / length)
            wind += w * m.wind_per_metre_j * length if m.wind_per_metre_j > 0.0 else w
            if m.objective == LEG_ENERGY:
                dt, step_j = leg_energy_j(
                    m.seg_start_s,
                    m.seg_wind,
                    speeds,
                    powers,
                    dx,
                    dy,
                    dz,
                    t,
                    m.airspeed,
                    m.model,
                    m.max_climb_mps,
                    m.max_descent_mps,
                    m.power_kind,
                    m.power_rotary,
                    m.power_table_v,
                    m.power_table_w,
                    m.mass_kg,
                    1.0,
                    m.field,
                    vi,
                    vj,
                    vk,
                )
            else:
                dt = leg_time(
                    m.seg_start_s,
                    m.seg_wind,
                    speeds,
                    dx,
                    dy,
                    dz,
                    t,
                    m.airspeed,
                    m.model,
                    m.max_climb_mps,
                    m.max_descent_mps,
                    1.0,
                    m.field,
                    vi,
                    vj,
                    vk,
                )
        else:
            scale = voxel_scale(
                m.profile_law, m.profile_parameter, m.profile_ref_m, m.heights_m, m.dz_m, vi, vj, vk
            )
            w = wind_cost_term(
                m.seg_wind[s, 0], m.seg_wind[s, 1], m.seg_wind[s, 2], dx / length, dy / length, dz / length
            )
            wind += w * m.wind_per_metre_j * length if m.wind_per_metre_j > 0.0 else w
            if m.objective == LEG_ENERGY:
                dt, step_j = leg_energy_j(
                    m.seg_start_s,
                    m.seg_wind,
                    speeds,
                    powers,
                    dx,
                    dy,
                    dz,
                    t,
                    m.airspeed,
                    m.model,
                    m.max_climb_mps,
                    m.max_descent_mps,
                    m.power_kind,
                    m.power_rotary,
                    m.power_table_v,
                    m.power_table_w,
                    m.mass_kg,
                    scale,
                    m.field,
                    vi,
                    vj,
                    vk,
                )
            else:
                dt = leg_time(
                    m.seg_start_s,
                    m.seg_wind,
                    speeds,
                    dx,
                    dy,
                    dz,
                    t,
                    m.airspeed,
                    m.model,
                    m.max_climb_mps,
                    m.max_descent_mps,
                    scale,
                    m.field,
                    vi,
                    vj,
                    vk,
                )
        t = t + dt
        energy += step_j
        if t == np.inf:
            return np.inf, np.inf, np.inf
    return t, wind, energy


@jit
def _leg_cost(
    m: LegModel, speeds: np.ndarray, powers: np.ndarray, a: np.ndarray, di: int, dj: int, dk: int, t0_s: float
) -> tuple[float, float]:
    """``(time s, cost)`` of the leg of ``(di, dj, dk)`` voxels from voxel ``a`` leaving at ``t0_s``
    under the objective (see :func:`shorten`); ``(inf, inf)`` where it is infeasible.  ``speeds``
    and ``powers`` are scratch space of one float per wind segment."""
    if m.profile_law != LAW_NONE or m.field.uvw.shape[0] != 0:
        t1, wind, leg_j = _field_leg(m, speeds, powers, a[0], a[1], a[2], di, dj, dk, t0_s)
        if t1 == np.inf:
            return np.inf, np.inf
        if m.objective == LEG_ENERGY:
            return t1 - t0_s, leg_j
        dx, dy, dz = di * m.cell_m, dj * m.cell_m, dk * m.dz_m
        if m.objective == LEG_TIME:
            return t1 - t0_s, t1 - t0_s
        if m.objective == LEG_DISTANCE:
            return t1 - t0_s, math.sqrt(dx * dx + dy * dy + dz * dz)
        energy = m.r1_j_per_m * (abs(dx) + abs(dy)) + m.r2_j_per_m * abs(dz)  # Eq. 7
        return t1 - t0_s, m.lambda1 * energy + m.lambda2 * wind
    (
        cell_m,
        dz_m,
        seg_start_s,
        seg_wind,
        airspeed,
        model,
        max_climb_mps,
        max_descent_mps,
        objective,
        lambda1,
        lambda2,
        r1_j_per_m,
        r2_j_per_m,
        wind_per_metre_j,
        mass_kg,
        power_kind,
        power_rotary,
        power_table_v,
        power_table_w,
        _law,
        _parameter,
        _ref,
        _heights,
        field,
        _fastest,
        _least_power,
    ) = m
    dx, dy, dz = di * cell_m, dj * cell_m, dk * dz_m
    if objective == LEG_ENERGY:
        # model.md "Energy and battery": P at the airspeed flown x dt per wind segment + m g x climb,
        # the arithmetic of core.power.path_energy_j, so a leg predicts its measured energy.
        return leg_energy_j(
            seg_start_s,
            seg_wind,
            speeds,
            powers,
            dx,
            dy,
            dz,
            t0_s,
            airspeed,
            model,
            max_climb_mps,
            max_descent_mps,
            power_kind,
            power_rotary,
            power_table_v,
            power_table_w,
            mass_kg,
            1.0,
            field,
            a[0],
            a[1],
            a[2],
        )
    dt = leg_time(
        seg_start_s,
        seg_wind,
        speeds,
        dx,
        dy,
        dz,
        t0_s,
        airspeed,
        model,
        max_climb_mps,
        max_descent_mps,
        1.0,
        field,
        a[0],
        a[1],
        a[2],
    )
    if dt == np.inf:
        return np.inf, np.inf
    if objective == LEG_TIME:
        return dt, dt
    if objective == LEG_DISTANCE:
        return dt, math.sqrt(dx * dx + dy * dy + dz * dz)
    energy = r1_j_per_m * (abs(dx) + abs(dy)) + r2_j_per_m * abs(dz)  # Eq. 7
    if lambda2 == 0.0:  # the classic A*: the wind cost (a walk over the leg's steps) weighs nothing
        return dt, lambda1 * energy
    wind = leg_wind_cost(seg_start_s, seg_wind, speeds, di, dj, dk, cell_m, dz_m, t0_s, wind_per_metre_j)
    return dt, lambda1 * energy + lambda2 * wind


@jit
def cost_to_go_floor(m: LegModel, a: np.ndarray, goal: np.ndarray) -> float:
    """At most the objective of any legs from voxel ``a`` to voxel ``goal``, whatever their
    departure time: the straight line's track (m) for ``LEG_DISTANCE``; λ1 times Eq. 7 of the
    offset for ``LEG_WEIGHTED`` (a leg's Eq. 7 is linear in its offset's absolute components, and
    Eq. 8's terms are never negative); the straight line at the fastest ground speed (s) for
    ``LEG_TIME``; the least power over that time plus ``m g`` times the climb left (J) for
    ``LEG_ENERGY``."""
    dx = (goal[0] - a[0]) * m.cell_m
    dy = (goal[1] - a[1]) * m.cell_m
    dz = (goal[2] - a[2]) * m.dz_m
    line = math.sqrt(dx * dx + dy * dy + dz * dz)
    if m.objective == LEG_DISTANCE:
        return line
    if m.objective == LEG_WEIGHTED:
        return m.lambda1 * (m.r1_j_per_m * (abs(dx) + abs(dy)) + m.r2_j_per_m * abs(dz))
    least_s = line / m.fastest_mps
    if m.objective == LEG_TIME:
        return least_s
    return m.least_power_w * least_s + m.mass_kg * G_MPS2 * max(dz, 0.0)


@jit
def path_objective(points: np.ndarray, m: LegModel) -> float:
    """The objective of straight legs between the voxel centres ``points`` (``(m, 3)``), leaving
    at t = 0, as :func:`shorten` counts it: a lattice path given voxel by voxel measures as the
    search measures it.  ``inf`` where a leg is infeasible."""
    speeds = np.zeros(m.seg_start_s.shape[0])
    powers = np.zeros(m.seg_start_s.shape[0])
    t = 0.0
    total = 0.0
    for n in range(points.shape[0] - 1):
        dt, c = _leg_cost(
            m,
            speeds,
            powers,
            points[n],
            points[n + 1, 0] - points[n, 0],
            points[n + 1, 1] - points[n, 1],
            points[n + 1, 2] - points[n, 2],
            t,
        )
        if dt == np.inf:
            return np.inf  # the legs after an infeasible one have no departure time
        t += dt
        total += c
    return total


#: Above this many possible candidates (turning points times ``lift + 1``) :func:`shorten` decides
#: each leg's visibility anew rather than keep a candidate-by-candidate table (its bytes: the square
#: of this).
VISIBILITY_TABLE_MAX = 4096


def visibility_table(turning_points: int, lift: int) -> np.ndarray:
    """The visibility table :func:`shorten` fills for a path of ``turning_points`` turning points
    with candidates up to ``lift`` levels above them (``int8``, 0 undecided, 1 clear, 2 not; empty
    above :data:`VISIBILITY_TABLE_MAX`): shortenings of one path under several objectives share it,
    since what a leg touches does not depend on the objective."""
    keys = turning_points * (lift + 1)
    return np.zeros((keys, keys) if keys <= VISIBILITY_TABLE_MAX else (0, 0), dtype=np.int8)


@jit
def lifted_candidates(
    points: np.ndarray,
    base: np.ndarray,
    lo: np.ndarray,
    count: np.ndarray,
    free: np.ndarray,
    ny: int,
    lifts: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points a leg may end at (model.md "Straight legs"): each of ``points`` (``(n, 3)``
    voxel indices, the lattice's turning points) and the free voxels up to ``lifts[s]`` levels
    above point ``s``, stopping at the first that is not free.  Returns their ``(N, 3)`` indices,
    the turning point each stands on and how many levels above it it lies, in path order."""
    n = points.shape[0]
    size = n
    for s in range(n):
        size += lifts[s]
    out = np.empty((size, 3), dtype=np.int64)
    along = np.empty(size, dtype=np.int64)
    up = np.empty(size, dtype=np.int64)
    size = 0
    for s in range(n):
        for d in range(lifts[s] + 1):
            if d > 0 and not _free(base, lo, count, free, ny, points[s, 0], points[s, 1], points[s, 2] + d):
                break
            out[size, 0], out[size, 1], out[size, 2] = points[s, 0], points[s, 1], points[s, 2] + d
            along[size], up[size] = s, d
            size += 1
    return out[:size], along[:size], up[:size]


@jit
def _better(c: float, t: float, c_ref: float, t_ref: float) -> bool:
    """Whether the label ``(c, t)`` beats ``(c_ref, t_ref)``: a lower cost, or within
    :data:`COST_TIE_RTOL` (sums of one path's steps in another order) the earlier arrival."""
    if c_ref == np.inf:
        return c < np.inf
    tie = COST_TIE_RTOL * max(1.0, abs(c_ref))
    return c < c_ref - tie or (abs(c - c_ref) <= tie and t < t_ref)


@jit
def _fewest_legs(
    cand: np.ndarray,
    along: np.ndarray,
    up: np.ndarray,
    base: np.ndarray,
    lo: np.ndarray,
    count: np.ndarray,
    free: np.ndarray,
    ny: int,
    m: LegModel,
    slack: float,
    bound: float,
    stop_within: float,
    seen: np.ndarray,
    stride: int,
) -> tuple[np.ndarray, float, float]:
    """The candidates (indices into ``cand``, first 0, last the goal) the fewest legs join whose
    cost is within ``slack`` of the least found and at most ``bound``, that cost (an empty chain
    where no round's goal label qualifies) and the least found.  The rounds end at the first
    whose goal label costs at most ``stop_within`` (``-inf``: never early): that round's legs are
    the fewest within it.  (A float, not a flag: numba compiles a function again for each literal
    value of a constant argument.)  No label is kept whose cost and :func:`cost_to_go_floor`
    together exceed ``bound``.  ``seen`` is the visibility table (:func:`visibility_table`),
    candidate ``c`` its row ``along[c] * stride + up[c]``: what an earlier pass decided is not
    walked again.  The rounds of :func:`shorten`."""
    n_cand = cand.shape[0]
    goal = n_cand - 1
    n_along = along[goal] + 1
    speeds = np.zeros(m.seg_start_s.shape[0])
    powers = np.zeros(m.seg_start_s.shape[0])
    # A label whose cost with the least to go exceeds the bound starts no chain that can be chosen.
    beyond = bound + COST_TIE_RTOL * max(1.0, abs(bound)) if bound != np.inf else np.inf
    to_go = np.empty(n_cand)
    for b in range(n_cand):
        to_go[b] = cost_to_go_floor(m, cand[b], cand[goal])
    table = seen.shape[0] != 0
    best_c = np.full(n_cand, np.inf)  # the least cost over fewer legs than this round's
    # the legs to one target from the last round's labels: cost, arrival s, label
    pending_c = np.empty(n_cand)
    pending_t = np.empty(n_cand)
    pending_la = np.empty(n_cand, dtype=np.int64)
    # labels: (candidate, the label it came from) and (cost, arrival s)
    ids = np.empty((64, 2), dtype=np.int64)
    vals = np.empty((64, 2))
    ids[0, 0], ids[0, 1], vals[0, 0], vals[0, 1] = 0, -1, 0.0, 0.0
    size = 1
    round_start = np.zeros(n_along + 1, dtype=np.int64)  # the label where each round starts
    round_start[1] = 1
    goal_label = np.full(n_along + 1, -1, dtype=np.int64)  # each round's label at the goal
    rounds = 1
    # Legs go forward in path order, so the lattice path's n - 1 runs are the most a chain needs.
    while round_start[rounds] > round_start[rounds - 1] and rounds < n_along:
        previous, here = round_start[rounds - 1], round_start[rounds]
        # Target by target: the legs to ``b`` from every label of the last round are costed first
        # (a few flops each), then walked cheapest first until one is clear, so that a leg is walked
        # only when it would set b's label.  A round's labels are set in candidate order, so the
        # labels before ``b`` are a run from ``previous``.  Where the rounds may end early the goal
        # comes first: if its label ends them, the other candidates' labels over as many legs are
        # never needed; if not, it is set last, as costed first.
        early = stop_within != -np.inf
        goal_la, goal_c, goal_t = -1, np.inf, np.inf
        for step in range(n_cand if early else n_cand - 1):
            b = (goal if step == 0 else step) if early else step + 1
            if early and step == n_cand - 1:  # the goal, costed first
                if goal_la < 0:
                    break
                la_b, c_b, t_b = goal_la, goal_c, goal_t
            else:
                tie_b = COST_TIE_RTOL * max(1.0, abs(best_c[b])) if best_c[b] != np.inf else 0.0
                k = 0
                la = previous
                while la < here and ids[la, 0] < b:
                    a = ids[la, 0]
                    if along[b] == along[a] or (
                        cand[b, 0] == cand[a, 0] and cand[b, 1] == cand[a, 1] and cand[b, 2] == cand[a, 2]
                    ):
                        la += 1
                        continue  # a lift of a turning point may be a later one (a vertical run)
                    # The leg's floor first (a few flops, where its cost walks the wind and power curve):
                    # a leg that could not keep its label is not costed.
                    lower = vals[la, 0] + cost_to_go_floor(m, cand[a], cand[b]) * (1.0 - COST_TIE_RTOL)
                    if lower + to_go[b] > beyond or (best_c[b] != np.inf and lower >= best_c[b] - tie_b):
                        la += 1
                        continue
                    dt, step_cost = _leg_cost(
                        m,
                        speeds,
                        powers,
                        cand[a],
                        cand[b, 0] - cand[a, 0],
                        cand[b, 1] - cand[a, 1],
                        cand[b, 2] - cand[a, 2],
                        vals[la, 1],
                    )
                    c = vals[la, 0] + step_cost
                    # An infeasible leg, or fewer legs do as well: they win a tie whatever its arrival.
                    if (
                        dt != np.inf
                        and (best_c[b] == np.inf or c < best_c[b] - tie_b)
                        and c + to_go[b] <= beyond
                    ):
                        pending_c[k], pending_t[k], pending_la[k] = c, vals[la, 1] + dt, la
                        k += 1
                    la += 1
                if k == 0:
                    continue
                chosen_q = -1
                for q in np.argsort(pending_c[:k], kind="mergesort"):  # equal costs: the earlier label
                    c, t = pending_c[q], pending_t[q]
                    if chosen_q >= 0:
                        c_ref = pending_c[chosen_q]
                        if c > c_ref + COST_TIE_RTOL * max(1.0, abs(c_ref)):
                            break  # every later one costs more: none can beat the chosen
                        if not _better(c, t, c_ref, pending_t[chosen_q]):
                            continue
                    a = ids[pending_la[q], 0]
                    # A lattice run is allowed; any other leg must be clear.
                    if not (up[a] == 0 and up[b] == 0 and along[b] == along[a] + 1):
                        if not table:
                            visible = segment_clear(cand[a], cand[b], base, lo, count, free, ny)
                        else:
                            ka, kb = along[a] * stride + up[a], along[b] * stride + up[b]
                            if seen[ka, kb] == 0:
                                clear = segment_clear(cand[a], cand[b], base, lo, count, free, ny)
                                seen[ka, kb] = 1 if clear else 2
                            visible = seen[ka, kb] == 1
                        if not visible:
                            continue
                    chosen_q = q
                if chosen_q < 0:
                    continue
                la_b, c_b, t_b = pending_la[chosen_q], pending_c[chosen_q], pending_t[chosen_q]
                if early and step == 0:
                    goal_la, goal_c, goal_t = la_b, c_b, t_b
                    if c_b > stop_within:
                        continue  # set last, in candidate order
            if size == ids.shape[0]:
                ids = grown(ids, size)
                vals = grown(vals, size)
            ids[size, 0], ids[size, 1] = b, la_b
            vals[size, 0], vals[size, 1] = c_b, t_b
            size += 1
            if early and step == 0:
                break  # the goal's label ends the rounds
        for la in range(here, size):
            b = ids[la, 0]
            best_c[b] = vals[la, 0]
            if b == goal:
                goal_label[rounds] = la
        rounds += 1
        round_start[rounds] = size
        if goal_label[rounds - 1] >= 0 and vals[goal_label[rounds - 1], 0] <= stop_within:
            break
    least = np.inf
    for r in range(rounds):
        if goal_label[r] >= 0:
            least = min(least, vals[goal_label[r], 0])
    chosen = -1
    for r in range(rounds):
        if goal_label[r] >= 0 and vals[goal_label[r], 0] <= min(least + slack * abs(least), bound):
            chosen = goal_label[r]
            break
    if chosen < 0:
        return np.zeros(0, dtype=np.int64), np.inf, least
    chain = [chosen]
    while ids[chain[-1], 1] >= 0:
        chain.append(ids[chain[-1], 1])
    out = np.empty(len(chain), dtype=np.int64)
    for q in range(len(chain)):
        out[q] = ids[chain[len(chain) - 1 - q], 0]
    return out, vals[chosen, 0], least


#: How many voxels :func:`ray_merge` extends a leg beyond its end, at most.
MERGE_REACH = 64


@jit
def ray_merge(
    origin: np.ndarray,
    through: np.ndarray,
    target: np.ndarray,
    base: np.ndarray,
    lo: np.ndarray,
    count: np.ndarray,
    free: np.ndarray,
    ny: int,
) -> tuple[np.ndarray, bool]:
    """Where legs ``origin -> through -> w -> target`` may become two (model.md "Straight legs",
    "Merging corners"): the first voxel centre on the ray from ``origin`` through ``through``, beyond
    ``through`` and nearest first, up to :data:`MERGE_REACH` voxels and until the ray's leg is
    blocked, that sees ``target``; and whether the ray runs through ``target`` itself, so that one
    leg replaces the three (its voxels are those of its two parts, both clear).  ``x[0] == -1``
    where none does."""
    nx = base.shape[0] // ny
    di, dj, dk = through[0] - origin[0], through[1] - origin[1], through[2] - origin[2]
    g = math.gcd(math.gcd(di, dj), dk)
    step = np.array([di // g, dj // g, dk // g])
    ex, ey, ez = target[0] - origin[0], target[1] - origin[1], target[2] - origin[2]
    onto = (
        ey * step[2] == ez * step[1]
        and ez * step[0] == ex * step[2]
        and ex * step[1] == ey * step[0]
        and ex * step[0] + ey * step[1] + ez * step[2] > 0
    )
    x = through.copy()
    for _ in range(MERGE_REACH):
        x = x + step
        if not (0 <= x[0] < nx and 0 <= x[1] < ny) or not _free(base, lo, count, free, ny, x[0], x[1], x[2]):
            break
        if not segment_clear(origin, x, base, lo, count, free, ny):
            break  # the ray's leg is blocked from here on
        reached = x[0] == target[0] and x[1] == target[1] and x[2] == target[2]
        if reached or segment_clear(x, target, base, lo, count, free, ny):
            return x, onto
    x[0] = -1
    return x, False


@jit
def shorten(
    points: np.ndarray,
    base: np.ndarray,
    lo: np.ndarray,
    count: np.ndarray,
    free: np.ndarray,
    ny: int,
    m: LegModel,
    lift: int,
    window: int,
    slack: float,
    seen: np.ndarray,
) -> tuple[np.ndarray, float]:
    """The straight legs' ends that replace a lattice path with turning points ``points`` (``(n,
    3)`` voxel indices; the legs between neighbours are its runs of identical moves): the fewest
    legs whose objective is within ``slack`` (relative) of the least found and never above the
    lattice path's (model.md "Straight legs").

    A leg joins two candidates that lie in path order and see each other (:func:`segment_clear`);
    a lattice run between neighbouring turning points is always allowed.  Labels are set in
    rounds, round ``c`` holding each candidate's least cost over ``c`` legs (``objective``:
    ``LEG_TIME`` the arrival time, ``LEG_DISTANCE`` the track, ``LEG_WEIGHTED`` Eq. 6's ``l1 D +
    l2 W1``, ``LEG_ENERGY`` the energy in J) with the arrival time it came with, each leg costed
    from that arrival; a label no better than one with fewer legs is dropped, and a leg's
    visibility is decided only for a label it would set, and kept in ``seen``
    (:func:`visibility_table` of ``n`` and ``lift``, filled in place: a later shortening of the same
    path under another objective walks none of them again).  The rounds end when none sets a label.
    The first pass's candidates are the turning points; the second adds the free voxels up to
    ``lift`` levels above the turning points within ``window`` of the first pass's waypoints,
    where a leg can see over what stopped the first, ends at the first round whose goal label is
    within ``slack`` of the first pass's least (and the lattice's), and is kept where it needs
    fewer legs (or as many at a lower cost).  Under the time objective, where every leg is FIFO,
    round ``c``'s goal label is the earliest arrival over ``c`` legs; the lattice path is among
    the legs, so the least found is never worse than the lattice's unless a label it needed was
    dropped for one with fewer legs that arrived later; the legs returned never measure above the
    lattice path, to rounding (:func:`path_objective`).

    Returns
    -------
    tuple
        The legs' ends, ``(k, 3)`` voxel indices from ``points[0]`` to ``points[-1]`` (all of
        ``points`` where no leg is feasible or the legs would measure above them), and the most a
        merge of their corners may cost (:func:`ray_merge`): within ``slack`` of the least found and
        not above the lattice's (``-inf`` where the legs are ``points``).
    """
    n = points.shape[0]
    if seen.shape[0] != 0 and (seen.shape[0] != n * (lift + 1) or seen.shape[1] != seen.shape[0]):
        raise ValueError("shorten: the visibility table is not this path's (visibility_table)")
    lattice = path_objective(points, m)
    bound = lattice + COST_TIE_RTOL * max(1.0, abs(lattice))
    lifts = np.zeros(n, dtype=np.int64)
    cand, along, up = lifted_candidates(points, base, lo, count, free, ny, lifts)
    chain, cost, least = _fewest_legs(
        cand, along, up, base, lo, count, free, ny, m, slack, bound, -np.inf, seen, lift + 1
    )
    if chain.shape[0] == 0:  # no leg is feasible: keep every point (the caller measures the lattice)
        return points.copy(), -np.inf
    out = cand[chain]
    # within slack of the first pass's least: the first round of the lifted pass that gets there has
    # the fewest legs, and a merge of the corners may cost as much
    within = min(bound, least + slack * abs(least))
    if lift > 0 and chain.shape[0] > 2:
        for q in range(1, chain.shape[0] - 1):
            s = along[chain[q]]
            for r in range(max(1, s - window), min(n - 1, s + window + 1)):
                lifts[r] = lift
        cand, along, up = lifted_candidates(points, base, lo, count, free, ny, lifts)
        lifted, lifted_cost, _ = _fewest_legs(
            cand, along, up, base, lo, count, free, ny, m, slack, within, within, seen, lift + 1
        )
        if lifted.shape[0] != 0 and (
            lifted.shape[0] < chain.shape[0] or (lifted.shape[0] == chain.shape[0] and lifted_cost < cost)
        ):
            out = cand[lifted]
    # The bound, whatever the objective's FIFO status: a chain is chosen only at or below it, and
    # its legs are measured here as a plan measures them (the lattice path's runs flown as legs
    # measure as its steps do: model.md "Straight legs").
    if path_objective(out, m) > bound:
        return points.copy(), -np.inf
    return out, within
