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
- **The objective.**  A shortest-path pass over the turning points in path
  order (a DAG), with each leg's cost from the time the UAV reaches its first
  point: the wind triangle along the leg, integrated across wind changes.
  The lattice path is one of the DAG's paths, so the result is never worse.

The functions are numba-compiled and use :mod:`core.flight`'s arithmetic, so a
leg's predicted time here equals its measured time to the bit.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from core.flight import leg_time, segment_at, travel_time, wind_cost_term
from core.kernel import grown
from core.power import leg_energy_j
from core.windfield import LAW_NONE, FieldArrays, field_wind, voxel_scale

#: Objectives of :func:`shorten` (model.md "Search").
LEG_WEIGHTED = 0
LEG_TIME = 1
LEG_DISTANCE = 2
LEG_ENERGY = 3

#: Two costs within this relative distance count as equal (the kernel's rule, model.md "Ties").
COST_TIE_RTOL = 1e-12


@njit(cache=True)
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


@njit(cache=True)
def _later(n1: int, d1: int, n2: int, d2: int) -> bool:
    """``n1/d1 > n2/d2`` for positive denominators, exactly."""
    return n1 * d2 > n2 * d1


@njit(cache=True)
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


@njit(cache=True)
def _cells(a: int, d: int, lo_n: int, lo_d: int, hi_n: int, hi_d: int) -> tuple[int, int]:
    """A range of cells along one axis that holds every cell the segment can touch for ``t`` in
    ``[lo, hi]``: floats widened by one cell, clipped to the segment's span (the exact test follows)."""
    y0 = a + d * (lo_n / lo_d)
    y1 = a + d * (hi_n / hi_d)
    first = int(math.floor(min(y0, y1) + 0.5)) - 1
    last = int(math.floor(max(y0, y1) + 0.5)) + 1
    return max(first, min(a, a + d)), min(last, max(a, a + d))


@njit(cache=True)
def _free(
    base: np.ndarray, lo: np.ndarray, count: np.ndarray, free: np.ndarray, ny: int, i: int, j: int, k: int
) -> bool:
    """Whether voxel ``(i, j, k)`` is free in a terrain's stored columns (``Terrain.stored_columns``)."""
    c = i * ny + j
    level = k - lo[c]
    if level < 0 or level >= count[c]:
        return False
    return free[base[c] + level] != 0


@njit(cache=True)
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
            yl_n, yl_d, yh_n, yh_d, ok = _meet(xl_n, xl_d, xh_n, xh_d, a[1], dy, cy)
            if not ok:
                continue
            z_first, z_last = _cells(a[2], dz, yl_n, yl_d, yh_n, yh_d)
            for cz in range(z_first, z_last + 1):
                _, _, _, _, ok = _meet(yl_n, yl_d, yh_n, yh_d, a[2], dz, cz)
                if not ok:
                    continue
                if collect:
                    if n == out.shape[0]:
                        out = grown(out, n)
                    out[n, 0], out[n, 1], out[n, 2] = cx, cy, cz
                    n += 1
                elif not _free(base, lo, count, free, ny, cx, cy, cz):
                    return False, out
    return True, out[:n]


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


@njit(cache=True)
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
    clear, _ = _walk(a, b, base, lo, count, free, ny, False)
    return clear


@njit(cache=True)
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
    total = 0.0
    for q in range(steps):
        t = t0_s if q == 0 else t0_s + travel_time(seg_start_s, speeds, segment, t0_s, q * length / steps)
        s = segment_at(seg_start_s, t)
        term = wind_cost_term(seg_wind[s, 0], seg_wind[s, 1], seg_wind[s, 2], ux, uy, uz)
        total += term * per_metre_j * length / steps if per_metre_j > 0.0 else term
    return total


class LegModel(NamedTuple):
    """What a leg's time and cost depend on, for the compiled functions here: the grid's spacing
    (m), the wind's segments (:meth:`core.wind.WindSeries.segments`), the airspeed (m/s), the
    flight model's code, the climb and descent limits (m/s, ``inf`` for none), the objective's
    code and its weights (Eq. 6's λ1, λ2; Eq. 7's r1, r2 in J/m; the wind cost's J per metre for
    ``energy_scaled``, else 0), and for ``LEG_ENERGY`` the mass (kg) and the power curve's arrays
    (:meth:`core.power.PowerCurve.arrays`; placeholders otherwise), the wind's height profile
    (:attr:`core.wind.WindSeries.profile_code`, ``LAW_NONE`` for none) with the terrain's ``(ny,
    nx)`` ground heights (m), and a gridded ``field`` (:class:`core.windfield.FieldArrays`, empty
    for none).  Built by :func:`core.planner.leg_model`."""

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


@njit(cache=True)
def substep_voxel(a: int, d: int, q: int, n: int) -> int:
    """Along one axis, the voxel nearest the start of sub-step ``q`` of ``n`` of a leg from voxel
    ``a`` over ``d`` voxels: ``a + q*d/n`` rounded, halves up, in integers (model.md "Straight
    legs")."""
    return a + (2 * q * d + n) // (2 * n)


@njit(cache=True)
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


@njit(cache=True)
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
                )
        t = t + dt
        energy += step_j
        if t == np.inf:
            return np.inf, np.inf, np.inf
    return t, wind, energy


@njit(cache=True)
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
        _field,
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
        )
    dt = leg_time(
        seg_start_s, seg_wind, speeds, dx, dy, dz, t0_s, airspeed, model, max_climb_mps, max_descent_mps
    )
    if dt == np.inf:
        return np.inf, np.inf
    if objective == LEG_TIME:
        return dt, dt
    if objective == LEG_DISTANCE:
        return dt, math.sqrt(dx * dx + dy * dy + dz * dz)
    energy = r1_j_per_m * (abs(dx) + abs(dy)) + r2_j_per_m * abs(dz)  # Eq. 7
    wind = leg_wind_cost(seg_start_s, seg_wind, speeds, di, dj, dk, cell_m, dz_m, t0_s, wind_per_metre_j)
    return dt, lambda1 * energy + lambda2 * wind


@njit(cache=True)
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


@njit(cache=True)
def shorten(
    points: np.ndarray,
    base: np.ndarray,
    lo: np.ndarray,
    count: np.ndarray,
    free: np.ndarray,
    ny: int,
    m: LegModel,
    patience: int,
) -> np.ndarray:
    """The points of ``points`` (``(n, 3)`` voxel indices: a lattice path's turning points, the
    legs between neighbours being its runs of identical moves) that the best straight legs join.

    Labels are set in path order: each point keeps its least cost (``objective``: ``LEG_TIME``
    the arrival time, ``LEG_DISTANCE`` the track, ``LEG_WEIGHTED`` Eq. 6's ``l1 D + l2 W1``,
    ``LEG_ENERGY`` the energy in J) and
    the arrival time it came with, and offers a leg to every later point it sees (a clear
    :func:`segment_clear`), stopping at the first it does not.  Between neighbours the leg is the
    lattice's own run, always allowed.  Under the time objective, where every leg is FIFO, the
    result is the earliest arrival over all these legs; for any objective it is never worse than
    the lattice path, which is among them (its cost ties go to the earlier arrival).

    Returns
    -------
    numpy.ndarray
        Indices into ``points``, first 0 and last ``n - 1``.
    """
    n = points.shape[0]
    cost = np.full(n, np.inf)
    arrival = np.full(n, np.inf)
    pred = np.full(n, -1, dtype=np.int64)
    speeds = np.zeros(m.seg_start_s.shape[0])
    powers = np.zeros(m.seg_start_s.shape[0])
    cost[0] = 0.0
    arrival[0] = 0.0
    for i in range(n - 1):
        if cost[i] == np.inf:
            continue
        misses = 0
        for j in range(i + 1, n):
            if j > i + 1 and not segment_clear(points[i], points[j], base, lo, count, free, ny):
                misses += 1
                if misses > patience:
                    break
                continue
            misses = 0
            dt, step_cost = _leg_cost(
                m,
                speeds,
                powers,
                points[i],
                points[j, 0] - points[i, 0],
                points[j, 1] - points[i, 1],
                points[j, 2] - points[i, 2],
                arrival[i],
            )
            if dt == np.inf:
                continue
            c = cost[i] + step_cost
            t = arrival[i] + dt
            # Costs within COST_TIE_RTOL are equal (sums of one path's steps in another order):
            # the earlier arrival, and so the shorter leg, wins the tie.
            tie = COST_TIE_RTOL * max(1.0, abs(cost[j])) if cost[j] != np.inf else 0.0
            if c < cost[j] - tie or (abs(c - cost[j]) <= tie and t < arrival[j]):
                cost[j] = c
                arrival[j] = t
                pred[j] = i
    if cost[n - 1] == np.inf:  # no leg is feasible: keep every point (the caller measures the lattice)
        return np.arange(n)
    chain = [n - 1]
    while chain[-1] != 0:
        chain.append(pred[chain[-1]])
    return np.array(chain[::-1], dtype=np.int64)
