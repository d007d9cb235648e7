"""Flight physics (paper Eqs. 11-15, corrected as model.md says).

These are numba functions so that the search kernel and the path metrics use
the very same arithmetic: a metric recomputed from the final path therefore
equals what the search predicted, to the last bit.  They are callable from
Python too.
"""

from __future__ import annotations

import math

import numpy as np

from core.jit import jit, jit_ir_inline
from core.windfield import NO_FIELD, FieldArrays, field_wind

WIND_TRIANGLE = 0
PAPER = 1
FLIGHT_MODELS = {"wind_triangle": WIND_TRIANGLE, "paper": PAPER}

#: Below this ground speed (m/s) a step counts as infeasible (model.md).
MIN_GROUND_SPEED_MPS = 0.1


@jit
def ground_speed(
    wx: float, wy: float, wz: float, ux: float, uy: float, uz: float, airspeed: float, model: int
) -> float:
    """Ground speed in m/s along the unit direction ``u`` in wind ``w`` (m/s).

    ``WIND_TRIANGLE``: the UAV crabs to hold its track,
    ``V_g = w_par + sqrt(Va^2 - w_perp^2)``.  ``PAPER``: Eq. 11 with its sign
    corrected, ``sqrt(Va^2 + Vw^2 + 2 Va Vw cos(Omega))``, i.e. ``|Va*u + w|``.
    Returns 0.0 for an infeasible step (``Va^2 <= w_perp^2`` or
    ``V_g <= 0.1 m/s``).
    """
    w_par = wx * ux + wy * uy + wz * uz
    w2 = wx * wx + wy * wy + wz * wz
    if model == WIND_TRIANGLE:
        w_perp2 = max(w2 - w_par * w_par, 0.0)
        a2 = airspeed * airspeed
        if a2 <= w_perp2:
            return 0.0
        v = w_par + math.sqrt(a2 - w_perp2)
    else:
        # Va*Vw*cos(Omega) is airspeed * (w . u).
        v = math.sqrt(max(airspeed * airspeed + w2 + 2.0 * airspeed * w_par, 0.0))
    if v <= MIN_GROUND_SPEED_MPS:
        return 0.0
    return v


@jit
def limited_speed(
    wx: float,
    wy: float,
    wz: float,
    ux: float,
    uy: float,
    uz: float,
    airspeed: float,
    model: int,
    max_climb_mps: float,
    max_descent_mps: float,
) -> float:
    """Ground speed in m/s along the unit direction ``u``, slowed to the climb and descent limits.

    model.md "Climb and descent limits": where :func:`ground_speed` would climb faster than
    ``max_climb_mps`` (or sink faster than ``max_descent_mps``; both m/s, ``inf`` for none) the UAV
    flies slower along the same track, at ``limit / |u_z|``.  Under the wind triangle it can fly
    slower only down to ``w_par - sqrt(Va^2 - w_perp^2)``, the slowest ground speed an airspeed of
    at most ``Va`` holds on this track (a tailwind can push it faster): below that the step is
    infeasible.  Returns 0.0 for an infeasible step.
    """
    v = ground_speed(wx, wy, wz, ux, uy, uz, airspeed, model)
    if v <= 0.0:
        return 0.0
    if uz > 0.0:
        cap = max_climb_mps / uz
    elif uz < 0.0:
        cap = max_descent_mps / -uz
    else:
        return v
    if v <= cap:
        return v
    if cap <= MIN_GROUND_SPEED_MPS:
        return 0.0
    if model == WIND_TRIANGLE:
        w_par = wx * ux + wy * uy + wz * uz
        w_perp2 = max(wx * wx + wy * wy + wz * wz - w_par * w_par, 0.0)
        if cap < w_par - math.sqrt(airspeed * airspeed - w_perp2):
            return 0.0
    return cap


@jit
def vertical_time_bound(dz_m: float, max_climb_mps: float, max_descent_mps: float) -> float:
    """A lower bound in seconds on the time to change height by ``dz_m`` (m, up positive) under
    the climb and descent limits (m/s, ``inf`` for none): no step of :func:`limited_speed` climbs
    or sinks faster.  Consistent, so the time objective's heuristic may take the larger of it and
    the Zermelo bound (model.md "Climb and descent limits")."""
    if dz_m > 0.0:
        return dz_m / max_climb_mps
    return -dz_m / max_descent_mps


@jit
def wind_cost_term(wx: float, wy: float, wz: float, ux: float, uy: float, uz: float) -> float:
    """Eq. 8: ``|cos(Omega) - 1|`` between the wind and the unit step direction ``u``;
    0 in calm air."""
    w = math.sqrt(wx * wx + wy * wy + wz * wz)
    if w == 0.0:
        return 0.0
    return abs((wx * ux + wy * uy + wz * uz) / w - 1.0)


@jit
def segment_at(seg_start_s: np.ndarray, t_s: float) -> int:
    """Index of the wind segment that holds at ``t_s`` (binary search)."""
    lo = 0
    hi = seg_start_s.shape[0] - 1
    while lo < hi:
        mid = (lo + hi + 1) >> 1
        if seg_start_s[mid] <= t_s:
            lo = mid
        else:
            hi = mid - 1
    return lo


@jit
def travel_time(
    seg_start_s: np.ndarray, speeds_mps: np.ndarray, segment: int, t0_s: float, length_m: float
) -> float:
    """Seconds to fly ``length_m`` from ``t0_s``, integrated exactly across
    wind changes (Eqs. 13, 15): fly at one segment's ground speed until the
    next change, then at the next.

    ``speeds_mps[s]`` is the ground speed along this step in segment ``s``
    (0 = infeasible) and ``segment`` the one that holds at ``t0_s``.  Returns
    ``inf`` when any part of the step is infeasible.  Arrival is strictly
    increasing in ``t0_s``, so the network is FIFO.
    """
    n = seg_start_s.shape[0]
    s = segment
    t = t0_s
    remaining = length_m
    while True:
        v = speeds_mps[s]
        if v <= 0.0:
            return math.inf
        if s + 1 < n:
            reach = v * (seg_start_s[s + 1] - t)
            if reach < remaining:
                remaining -= reach
                t = seg_start_s[s + 1]
                s += 1
                continue
        return (t - t0_s) + remaining / v


# Inlined where the search calls it, once per neighbour pushed: a call there cost 10-20 % of the
# time objective's search.
@jit_ir_inline
def zermelo_time(
    rx: float,
    ry: float,
    rz: float,
    t0_s: float,
    seg_start_s: np.ndarray,
    seg_wind: np.ndarray,
    airspeed: float,
) -> float:
    """Exact free-space earliest arrival (model.md, the "Zermelo" bound).

    The smallest ``tau >= 0`` with ``|R - D(tau)| <= Va*tau``, where ``R`` (m)
    is the goal minus the current position and ``D(tau)`` the integral of the
    wind over ``[t0, t0 + tau]``.  Walks the wind segments from ``t0_s`` and
    solves one quadratic per segment in its cancellation-free form.  Returns
    seconds, or ``inf`` when the goal is never reachable.
    """
    n = seg_start_s.shape[0]
    s = segment_at(seg_start_s, t0_s)
    va2 = airspeed * airspeed
    tau_a = 0.0  # time already spent when segment s starts (relative to t0)
    px, py, pz = rx, ry, rz  # R - D(tau_a)
    while True:
        wx, wy, wz = seg_wind[s, 0], seg_wind[s, 1], seg_wind[s, 2]
        span = math.inf if s + 1 >= n else seg_start_s[s + 1] - (t0_s + tau_a)
        # |P - W u|^2 <= Va^2 (tau_a + u)^2  <=>  a u^2 + b u + c <= 0
        a = wx * wx + wy * wy + wz * wz - va2
        b = -2.0 * (px * wx + py * wy + pz * wz + va2 * tau_a)
        c = px * px + py * py + pz * pz - va2 * tau_a * tau_a
        if c <= 0.0:
            return tau_a
        u = math.inf
        if a == 0.0:
            if b < 0.0:
                u = -c / b
        else:
            disc = b * b - 4.0 * a * c
            if disc >= 0.0:
                q = -0.5 * (b + math.copysign(math.sqrt(disc), b))
                r1 = q / a
                r2 = c / q if q != 0.0 else math.inf
                if a < 0.0:
                    u = max(r1, r2)  # c > 0 and a < 0: one root each side of 0
                elif b < 0.0:
                    u = min(r1, r2)  # both roots positive; the first crossing
        if u <= span:
            return tau_a + u
        if span == math.inf:
            return math.inf
        px -= wx * span
        py -= wy * span
        pz -= wz * span
        tau_a += span
        s += 1


def speed_table(
    seg_wind: np.ndarray,
    unit_dirs: np.ndarray,
    airspeed: float,
    model: int,
    max_climb_mps: float = math.inf,
    max_descent_mps: float = math.inf,
) -> np.ndarray:
    """Ground speed (m/s) for every (direction, wind segment): ``(ndirs, nseg)``, slowed to the
    climb and descent limits (m/s; :func:`limited_speed`)."""
    out = np.empty((len(unit_dirs), len(seg_wind)))
    for m, (ux, uy, uz) in enumerate(unit_dirs):
        for s, (wx, wy, wz) in enumerate(seg_wind):
            out[m, s] = limited_speed(wx, wy, wz, ux, uy, uz, airspeed, model, max_climb_mps, max_descent_mps)
    return out


#: Relative margin of :func:`relaxed_speed_table` over the bound it computes: a voxel's speed and the
#: table's are each rounded, and a wind on the ball's surface may round a few ulps past it.
RELAXED_SPEED_SLACK = 1e-12


@jit
def relaxed_speed(
    cx: float,
    cy: float,
    cz: float,
    radius: float,
    ux: float,
    uy: float,
    uz: float,
    airspeed: float,
    model: int,
    max_climb_mps: float,
    max_descent_mps: float,
) -> float:
    """An upper bound in m/s on :func:`limited_speed` along the unit direction ``u`` over every wind
    within ``radius`` (m/s) of ``c`` (m/s); 0.0 only where every such wind makes the step
    infeasible.

    model.md "The lattice time bound in a wind that varies": under the wind triangle it is the
    limited speed in the wind ``c`` at the airspeed ``Va + radius`` (the ground velocities of every
    such wind lie in that relaxed aircraft's sphere); under the paper's model ``|Va u + c| + radius``
    slowed to the same limits.
    """
    if model == WIND_TRIANGLE:
        return limited_speed(cx, cy, cz, ux, uy, uz, airspeed + radius, model, max_climb_mps, max_descent_mps)
    # |Va u + w| <= |Va u + c| + |w - c| (the triangle inequality), attained by w on the ray from c
    # along Va u + c.
    c_par = cx * ux + cy * uy + cz * uz
    c2 = cx * cx + cy * cy + cz * cz
    v = math.sqrt(max(airspeed * airspeed + c2 + 2.0 * airspeed * c_par, 0.0)) + radius
    if v <= MIN_GROUND_SPEED_MPS:
        return 0.0
    if uz > 0.0:
        cap = max_climb_mps / uz
    elif uz < 0.0:
        cap = max_descent_mps / -uz
    else:
        return v
    if v <= cap:
        return v
    if cap <= MIN_GROUND_SPEED_MPS:
        return 0.0
    return cap


def relaxed_speed_table(
    centre_wind: np.ndarray,
    radius_mps: np.ndarray,
    unit_dirs: np.ndarray,
    airspeed: float,
    model: int,
    max_climb_mps: float = math.inf,
    max_descent_mps: float = math.inf,
) -> np.ndarray:
    """Per (direction, wind segment) a ground speed (m/s) that no step along the direction beats in
    any wind within ``radius_mps[s]`` of ``centre_wind[s]`` (``(nseg, 3)`` m/s): ``(ndirs, nseg)``,
    :func:`relaxed_speed` widened by ``RELAXED_SPEED_SLACK``, 0 where every such wind rules the step
    out.  With a zero radius it is :func:`speed_table`, but for that margin."""
    out = np.empty((len(unit_dirs), len(centre_wind)))
    for m, (ux, uy, uz) in enumerate(unit_dirs):
        for s, (cx, cy, cz) in enumerate(centre_wind):
            out[m, s] = relaxed_speed(
                cx, cy, cz, radius_mps[s], ux, uy, uz, airspeed, model, max_climb_mps, max_descent_mps
            )
    return out * (1.0 + RELAXED_SPEED_SLACK)


def wind_cost_table(seg_wind: np.ndarray, unit_dirs: np.ndarray) -> np.ndarray:
    """Eq. 8's ``|cos(Omega) - 1|`` for every (direction, wind segment)."""
    out = np.empty((len(unit_dirs), len(seg_wind)))
    for m, (ux, uy, uz) in enumerate(unit_dirs):
        for s, (wx, wy, wz) in enumerate(seg_wind):
            out[m, s] = wind_cost_term(wx, wy, wz, ux, uy, uz)
    return out


@jit
def leg_time(
    seg_start_s: np.ndarray,
    seg_wind: np.ndarray,
    speeds: np.ndarray,
    dx: float,
    dy: float,
    dz: float,
    t0_s: float,
    airspeed: float,
    model: int,
    max_climb_mps: float,
    max_descent_mps: float,
    scale: float,
    field: FieldArrays,
    vi: int,
    vj: int,
    vk: int,
) -> float:
    """Seconds to fly the straight leg ``(dx, dy, dz)`` (m) leaving at ``t0_s``, the wind triangle
    along it integrated across wind changes (:func:`travel_time`, the arithmetic of
    :func:`fly_path`); ``inf`` where it is infeasible.  The leg feels every segment's wind times
    ``scale`` (a height profile's, model.md "Wind"; 1 for none), or, given a gridded ``field``
    (:class:`core.windfield.FieldArrays`; an empty one, :data:`core.windfield.NO_FIELD`, for
    none), the field's wind at the centre of voxel ``(vi, vj, vk)``, the voxel it leaves.
    ``speeds`` is scratch space of one float per wind segment; it is left holding the leg's
    ground speed in every segment it flies through (the only ones :func:`travel_time` reads).

    Every argument is required, of one type whatever the wind: numba compiles a function once per
    combination of argument types, and omitted defaults or a ``None`` field would each be one."""
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    ux, uy, uz = dx / length, dy / length, dz / length
    segment = segment_at(seg_start_s, t0_s)
    n = seg_start_s.shape[0]
    # The speeds of the segments the leg reaches, found as travel_time walks them (a long
    # linear wind has thousands of segments, and a leg flies through a few).
    t = t0_s
    remaining = length
    fielded = field.uvw.shape[0] != 0
    for s in range(segment, n):
        if fielded:
            wx, wy, wz = field_wind(field, vi, vj, vk, s)
        else:
            wx, wy, wz = scale * seg_wind[s, 0], scale * seg_wind[s, 1], scale * seg_wind[s, 2]
        v = limited_speed(
            wx,
            wy,
            wz,
            ux,
            uy,
            uz,
            airspeed,
            model,
            max_climb_mps,
            max_descent_mps,
        )
        speeds[s] = v
        if v <= 0.0 or s + 1 >= n:
            break
        reach = v * (seg_start_s[s + 1] - t)
        if reach >= remaining:
            break
        remaining -= reach
        t = seg_start_s[s + 1]
    return travel_time(seg_start_s, speeds, segment, t0_s, length)


def fly_path(
    seg_start_s: np.ndarray,
    seg_wind: np.ndarray,
    deltas_m: np.ndarray,
    airspeed: float,
    model: int,
    max_climb_mps: float = math.inf,
    max_descent_mps: float = math.inf,
) -> tuple[np.ndarray, float]:
    """Arrival time (s) at every point of a path of straight steps ``deltas_m``
    (``(n, 3)`` metres), leaving at t = 0, and the path's Eq. 8 wind cost (the
    wind at each step's start time).  Uses the kernel's own arithmetic, with the
    climb and descent limits (m/s) of :func:`limited_speed`."""
    return fly_field_path(
        seg_start_s,
        seg_wind,
        np.ascontiguousarray(deltas_m, dtype=np.float64),
        np.ones(len(deltas_m)),
        airspeed,
        model,
        max_climb_mps,
        max_descent_mps,
        NO_FIELD,
        NO_STEP_VOXELS,
    )


@jit
def departure_winds(
    seg_start_s: np.ndarray,
    seg_wind: np.ndarray,
    voxels: np.ndarray,
    keep: np.ndarray,
    arrival_s: np.ndarray,
    scales: np.ndarray,
    field: FieldArrays,
    cell_m: float,
    dz_m: float,
    airspeed: float,
    model: int,
    max_climb_mps: float,
    max_descent_mps: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The wind (m/s, ``(len(keep), 3)``) at each kept point ``voxels[keep[n]]`` on arrival
    (``arrival_s``, s) and the ground speed (m/s) of the step or leg that leaves it toward the next
    point of ``voxels`` (:func:`limited_speed`; NaN at the last): the point's voxel feels the wind
    times ``scales`` (its height profile's factor), or in a gridded ``field`` the field's wind there."""
    fielded = field.uvw.shape[0] != 0
    winds = np.empty((keep.shape[0], 3))
    speeds = np.full(keep.shape[0], np.nan)
    last = voxels.shape[0] - 1
    for n in range(keep.shape[0]):
        at = keep[n]
        i, j, k = voxels[at, 0], voxels[at, 1], voxels[at, 2]
        segment = segment_at(seg_start_s, arrival_s[at])
        if fielded:
            wx, wy, wz = field_wind(field, i, j, k, segment)
        else:
            scale = scales[at]
            wx, wy, wz = (
                scale * seg_wind[segment, 0],
                scale * seg_wind[segment, 1],
                scale * seg_wind[segment, 2],
            )
        winds[n, 0], winds[n, 1], winds[n, 2] = wx, wy, wz
        if at < last:
            dx = (voxels[at + 1, 0] - i) * cell_m
            dy = (voxels[at + 1, 1] - j) * cell_m
            dz = (voxels[at + 1, 2] - k) * dz_m
            norm = math.sqrt(dx * dx + dy * dy + dz * dz)
            speeds[n] = limited_speed(
                wx, wy, wz, dx / norm, dy / norm, dz / norm, airspeed, model, max_climb_mps, max_descent_mps
            )
    return winds, speeds


#: The ``step_voxels`` of a path flown without a gridded field.
NO_STEP_VOXELS = np.zeros((0, 3), dtype=np.int64)


@jit
def fly_field_path(
    seg_start_s: np.ndarray,
    seg_wind: np.ndarray,
    deltas_m: np.ndarray,
    step_scale: np.ndarray,
    airspeed: float,
    model: int,
    max_climb_mps: float,
    max_descent_mps: float,
    field: FieldArrays,
    step_voxels: np.ndarray,
) -> tuple[np.ndarray, float]:
    """:func:`fly_path` in a wind that step ``n`` feels times ``step_scale[n]`` (the height
    profile's scale at the voxel it leaves, model.md "Wind").  Eq. 8's wind cost depends on the
    wind's direction only, which a scale keeps, so it reads the unscaled wind.  Given a gridded
    ``field`` (:class:`core.windfield.FieldArrays`; :data:`core.windfield.NO_FIELD` and
    :data:`NO_STEP_VOXELS` for none), step ``n`` feels the field's wind at the centre of voxel
    ``step_voxels[n]`` instead, in its time and its cost."""
    n = deltas_m.shape[0]
    nseg = seg_start_s.shape[0]
    arrival = np.zeros(n + 1)
    speeds = np.empty(nseg)
    wind_cost = 0.0
    fielded = field.uvw.shape[0] != 0
    for step in range(n):
        dx, dy, dz = deltas_m[step, 0], deltas_m[step, 1], deltas_m[step, 2]
        t0 = arrival[step]
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        segment = segment_at(seg_start_s, t0)
        vi = vj = vk = 0
        if fielded:
            vi, vj, vk = step_voxels[step, 0], step_voxels[step, 1], step_voxels[step, 2]
        arrival[step + 1] = t0 + leg_time(
            seg_start_s,
            seg_wind,
            speeds,
            dx,
            dy,
            dz,
            t0,
            airspeed,
            model,
            max_climb_mps,
            max_descent_mps,
            1.0 if fielded else step_scale[step],
            field,
            vi,
            vj,
            vk,
        )
        if fielded:
            wx, wy, wz = field_wind(field, vi, vj, vk, segment)
        else:
            wx, wy, wz = seg_wind[segment, 0], seg_wind[segment, 1], seg_wind[segment, 2]
        wind_cost += wind_cost_term(wx, wy, wz, dx / length, dy / length, dz / length)
    return arrival, wind_cost


@jit
def track_sums(deltas_m: np.ndarray) -> tuple[float, float, float, float]:
    """What the straight steps ``deltas_m`` (``(n, 3)`` m) add up to, in m: the horizontal
    ``|dx| + |dy|`` and vertical ``|dz|`` that Eq. 7 weighs, the climb and the descent (each
    positive).  One compiled pass where numpy would make a call per sum."""
    horizontal = vertical = climb = descent = 0.0
    for step in range(deltas_m.shape[0]):
        dx, dy, dz = deltas_m[step, 0], deltas_m[step, 1], deltas_m[step, 2]
        horizontal += abs(dx) + abs(dy)
        vertical += abs(dz)
        if dz > 0.0:
            climb += dz
        elif dz < 0.0:
            descent -= dz
    return horizontal, vertical, climb, descent
