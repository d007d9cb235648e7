"""An independent least-energy planner for the tests (model.md "Energy and battery"): a
time-dependent Dijkstra over voxels, heapq over dicts, with the rotary-wing power model written
from Zeng, Xu and Zhang (2019) as printed.  It shares no code with ``core``.  The wind is one series
of samples, or a function of the voxel a step leaves giving the samples that step feels (a wind
that varies with height or place, model.md "Wind"; field_oracle.py's ``scaled`` and
``grid_samples`` build them)."""

from __future__ import annotations

import heapq
import math

from tests.core.oracle import ground_speed, moves, wind_at

G = 9.80665


def zeng_power_w(v, p0, pi, u_tip, v0, d0, rho, s, area):
    """Zeng et al.'s P(V), term by term as printed."""
    return (
        p0 * (1 + 3 * v**2 / u_tip**2)
        + pi * math.sqrt(math.sqrt(1 + v**4 / (4 * v0**4)) - v**2 / (2 * v0**2))
        + 0.5 * d0 * rho * s * area * v**3
    )


def limited_ground_speed(w, u, airspeed, max_climb, max_descent):
    """model.md "Climb and descent limits": the wind triangle's ground speed along u, lowered to
    limit / |u_z| where it would climb or sink faster; 0.0 where that is infeasible (at most 0.1 m/s,
    or slower than w_par - sqrt(Va^2 - w_perp^2), the least ground speed the airspeed holds)."""
    v = ground_speed(w, u, airspeed, "wind_triangle")
    if v == 0.0 or u[2] == 0.0:
        return v
    cap = (max_climb if u[2] > 0 else max_descent) / abs(u[2])
    if v <= cap:
        return v
    w_par = sum(a * b for a, b in zip(w, u, strict=True))
    w_perp2 = max(sum(a * a for a in w) - w_par**2, 0.0)
    if cap <= 0.1 or cap < w_par - math.sqrt(airspeed**2 - w_perp2):
        return 0.0
    return cap


def step_energy(samples, t0, delta_m, airspeed, power_w, mass_kg, max_climb=math.inf, max_descent=math.inf):
    """(energy J, time s) of a straight step leaving at t0 under a step wind: the power for each piece
    flown at constant wind, plus m g x climb; (inf, inf) if infeasible.  ``power_w`` is watts, or a
    function of the airspeed flown, |V_g u - w| (Va unless a limit slowed the step)."""
    length = math.sqrt(sum(d * d for d in delta_m))
    u = [d / length for d in delta_m]
    changes = sorted(ts for ts, _ in samples if ts > t0)
    t, remaining, energy = t0, length, mass_kg * G * max(delta_m[2], 0.0)
    while True:
        w = wind_at(samples, t)
        v = limited_ground_speed(w, u, airspeed, max_climb, max_descent)
        if v == 0.0:
            return math.inf, math.inf
        if callable(power_w):
            power = power_w(math.sqrt(sum((v * a - b) ** 2 for a, b in zip(u, w, strict=True))))
        else:
            power = power_w
        nxt = next((c for c in changes if c > t), None)
        if nxt is not None and v * (nxt - t) < remaining:
            energy += power * (nxt - t)
            remaining -= v * (nxt - t)
            t = nxt
            continue
        return energy + power * remaining / v, (t - t0) + remaining / v


def _wind_of(samples):
    """The samples a step leaving a voxel feels: ``samples`` itself, or its value at that voxel."""
    return samples if callable(samples) else (lambda node: samples)


def least_energy(
    free,
    start,
    goal,
    samples,
    airspeed,
    power_w,
    mass_kg,
    cell=10.0,
    dz=10.0,
    neighborhood="full26",
    max_climb=math.inf,
    max_descent=math.inf,
):
    """Least energy (J) from start to goal over free voxels, the step cost P dt + m g climb
    with the wind at the step's own times; labels (energy, arrival time), ties to the earlier.
    Label-setting on voxels, as the kernel: under a changing wind it keeps one label per voxel, the
    kernel's own when the kernel's heuristic does not depend on the time (model.md "When it is exact")."""
    nx, ny, nz = free.shape
    wind_of = _wind_of(samples)
    best = {start: (0.0, 0.0)}
    heap = [(0.0, 0.0, start)]
    done = set()
    steps = moves(neighborhood, start, goal)
    while heap:
        e, t, n = heapq.heappop(heap)
        if n in done:
            continue
        done.add(n)
        if n == goal:
            return e, t
        here = wind_of(n)
        for d in steps:
            m = (n[0] + d[0], n[1] + d[1], n[2] + d[2])
            if not (0 <= m[0] < nx and 0 <= m[1] < ny and 0 <= m[2] < nz) or not free[m] or m in done:
                continue
            de, dt = step_energy(
                here,
                t,
                (d[0] * cell, d[1] * cell, d[2] * dz),
                airspeed,
                power_w,
                mass_kg,
                max_climb,
                max_descent,
            )
            if de == math.inf:
                continue
            cand = (e + de, t + dt)
            if m not in best or cand < best[m]:
                best[m] = cand
                heapq.heappush(heap, (cand[0], cand[1], m))
    return math.inf, math.inf


def path_energy(voxels, samples, airspeed, power_w, mass_kg, cell=10.0, dz=10.0, **limits):
    """(energy J, time s) of a given voxel path, leaving at t = 0, as :func:`least_energy` counts it."""
    e, t = 0.0, 0.0
    wind_of = _wind_of(samples)
    for a, b in zip(voxels[:-1], voxels[1:], strict=True):
        d = [int(q) - int(p) for p, q in zip(a, b, strict=True)]
        de, dt = step_energy(
            wind_of(tuple(int(c) for c in a)),
            t,
            (d[0] * cell, d[1] * cell, d[2] * dz),
            airspeed,
            power_w,
            mass_kg,
            **limits,
        )
        e, t = e + de, t + dt
    return e, t
