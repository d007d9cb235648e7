"""An independent reference for winds that vary with height: plain Dijkstra over dicts, the wind of a
step the time series' wind at the voxel it leaves times the height profile's scale there, written from
model.md "Wind" with no code from ``core`` (the flight physics are oracle.py's)."""

from __future__ import annotations

import heapq
import math

import numpy as np

from tests.core import energy_oracle, oracle


def profile_factor(law, parameter, ref_m, height_m):
    """model.md's profile: (h/h_ref)^alpha or ln(h/z0)/ln(h_ref/z0), h held at 1 m or more."""
    h = max(height_m, 1.0)
    if law == "power":
        return (h / ref_m) ** parameter
    return math.log(h / parameter) / math.log(ref_m / parameter)


def voxel_factor(heights, dz, law, parameter, ref_m, node):
    """The scale of a voxel: its centre's altitude k*dz minus the ground of its column."""
    i, j, k = node
    return profile_factor(law, parameter, ref_m, k * dz - float(heights[j][i]))


def scaled(samples, factor):
    """The wind series times a factor."""
    return [(t, tuple(factor * c for c in w)) for t, w in samples]


def dijkstra_time(free, heights, start, goal, samples, profile, *, dz=10.0, cell=10.0, airspeed=6.0, moves):
    """The least flight time from start to goal (time-dependent Dijkstra, FIFO), or None."""
    law, parameter, ref_m = profile
    nx, ny, nz = free.shape
    best = {start: 0.0}
    heap = [(0.0, start)]
    done = set()
    while heap:
        t0, node = heapq.heappop(heap)
        if node in done:
            continue
        done.add(node)
        if node == goal:
            return t0
        wind = scaled(samples, voxel_factor(heights, dz, law, parameter, ref_m, node))
        for d in moves:
            nb = (node[0] + d[0], node[1] + d[1], node[2] + d[2])
            if not (0 <= nb[0] < nx and 0 <= nb[1] < ny and 0 <= nb[2] < nz) or not free[nb]:
                continue
            dt = oracle.step_time(wind, t0, (d[0] * cell, d[1] * cell, d[2] * dz), airspeed, "wind_triangle")
            if math.isinf(dt):
                continue
            if nb not in best or t0 + dt < best[nb]:
                best[nb] = t0 + dt
                heapq.heappush(heap, (t0 + dt, nb))
    return None


def path_time(voxels, heights, samples, profile, *, dz=10.0, cell=10.0, airspeed=6.0):
    """The flight time of a voxel path under the same rule."""
    law, parameter, ref_m = profile
    t = 0.0
    for a, b in zip(voxels[:-1], voxels[1:], strict=True):
        a = tuple(int(v) for v in a)
        d = np.subtract(b, a)
        wind = scaled(samples, voxel_factor(heights, dz, law, parameter, ref_m, a))
        t += oracle.step_time(wind, t, (d[0] * cell, d[1] * cell, d[2] * dz), airspeed, "wind_triangle")
    return t


# A gridded field (model.md "Wind"): trilinear in space at the voxel centre, step in time.


def _bracket(axis, x):
    """(lower index, weight of the upper) of x on an increasing axis, held at its ends."""
    if len(axis) == 1 or x <= axis[0]:
        return 0, 0.0
    if x >= axis[-1]:
        return len(axis) - 2, 1.0
    lower = max(n for n in range(len(axis) - 1) if axis[n] <= x)
    return lower, (x - axis[lower]) / (axis[lower + 1] - axis[lower])


def grid_vector(times, levels, xs, ys, uvw, n, x, y, h):
    """The field's vector at time sample n, at (x, y) m and h m above the ground."""
    out = [0.0, 0.0, 0.0]
    corners = []
    for axis, value in ((levels, h), (ys, y), (xs, x)):
        lower, w = _bracket(list(axis), value)
        corners.append([(lower, 1.0 - w)] + ([(lower + 1, w)] if len(axis) > 1 else []))
    for lz, wz in corners[0]:
        for ly, wy in corners[1]:
            for lx, wx in corners[2]:
                for c in range(3):
                    out[c] += wz * wy * wx * float(uvw[n][lz][ly][lx][c])
    return tuple(out)


def grid_samples(field, heights, node, *, dz=10.0, cell=10.0):
    """The step-wind samples voxel ``node`` feels in ``field = (times, levels, xs, ys, uvw)`` (xs, ys
    in metres from the terrain's first cell centre)."""
    times, levels, xs, ys, uvw = field
    i, j, k = node
    ground = float(heights[j][i])
    ground = 0.0 if ground != ground else ground
    return [
        (float(t), grid_vector(times, levels, xs, ys, uvw, n, i * cell, j * cell, k * dz - ground))
        for n, t in enumerate(times)
    ]


def step_time(wind, t0, delta_m, airspeed, max_climb=math.inf, max_descent=math.inf):
    """A step's time in the step-wind samples ``wind``: oracle.py's wind triangle, or under climb
    and descent limits (m/s) energy_oracle.py's limited ground speed; inf if infeasible."""
    if max_climb == max_descent == math.inf:
        return oracle.step_time(wind, t0, delta_m, airspeed, "wind_triangle")
    return energy_oracle.step_energy(wind, t0, delta_m, airspeed, 0.0, 0.0, max_climb, max_descent)[1]


def dijkstra_field_time(
    free,
    heights,
    start,
    goal,
    field,
    *,
    dz=10.0,
    cell=10.0,
    airspeed=6.0,
    moves,
    max_climb=math.inf,
    max_descent=math.inf,
):
    """The least flight time from start to goal in a gridded field (time-dependent Dijkstra), or None;
    under the climb and descent limits (m/s) given."""
    nx, ny, nz = free.shape
    best = {start: 0.0}
    heap = [(0.0, start)]
    done = set()
    while heap:
        t0, node = heapq.heappop(heap)
        if node in done:
            continue
        done.add(node)
        if node == goal:
            return t0
        wind = grid_samples(field, heights, node, dz=dz, cell=cell)
        for d in moves:
            nb = (node[0] + d[0], node[1] + d[1], node[2] + d[2])
            if not (0 <= nb[0] < nx and 0 <= nb[1] < ny and 0 <= nb[2] < nz) or not free[nb]:
                continue
            dt = step_time(wind, t0, (d[0] * cell, d[1] * cell, d[2] * dz), airspeed, max_climb, max_descent)
            if math.isinf(dt):
                continue
            if nb not in best or t0 + dt < best[nb]:
                best[nb] = t0 + dt
                heapq.heappush(heap, (t0 + dt, nb))
    return None


def path_field_time(voxels, heights, field, *, dz=10.0, cell=10.0, airspeed=6.0):
    """The flight time of a voxel path in a gridded field, under the same rule."""
    t = 0.0
    for a, b in zip(voxels[:-1], voxels[1:], strict=True):
        a = tuple(int(v) for v in a)
        d = np.subtract(b, a)
        wind = grid_samples(field, heights, a, dz=dz, cell=cell)
        t += oracle.step_time(wind, t, (d[0] * cell, d[1] * cell, d[2] * dz), airspeed, "wind_triangle")
    return t
