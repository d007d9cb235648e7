"""Independent searches for the paper reproduction (benchmarks/paper.py).

* :func:`least_energy_band`: every path of least Eq. 7 energy (all the paths a correct classic A*
  may return, whatever its tie rule), and the shortest and longest track and the least and greatest
  flight time among them.  Dijkstra from both ends (scipy) finds the least energy; the moves on some
  least-energy path form a DAG (energy rises strictly along them), over which the extremes are a
  dynamic programme in energy order.
* :func:`exhaustive_weighted`: the least G = λ1·D + λ2·W1 (Eq. 6) under a wind that changes over
  time, by enumerating every (voxel, arrival time) label until the last change and plain Dijkstra
  after it, where the costs no longer depend on time.  Meant for small grids.

Both use ``core.flight`` for the physics only (a step's ground speed and time), never the search.
"""

from __future__ import annotations

import heapq
import math
import os
import sys

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

if __package__ in (None, ""):
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from core import Aircraft, WindSeries  # noqa: E402
from core.flight import FLIGHT_MODELS, ground_speed, segment_at, travel_time, wind_cost_term  # noqa: E402

FORWARD17_X = tuple(
    (di, dj, dk) for di in (0, 1) for dj in (-1, 0, 1) for dk in (-1, 0, 1) if (di, dj, dk) != (0, 0, 0)
)


def _edges(free: np.ndarray, moves=FORWARD17_X):
    """(u, v, move index) arrays of the moves between free voxels (flat C-order indices)."""
    nx, ny, nz = free.shape
    flat = np.arange(free.size).reshape(free.shape)
    us, vs, ms = [], [], []
    for m, (di, dj, dk) in enumerate(moves):
        src = tuple(slice(max(0, -d), n - max(0, d)) for d, n in zip((di, dj, dk), (nx, ny, nz), strict=True))
        dst = tuple(slice(max(0, d), n - max(0, -d)) for d, n in zip((di, dj, dk), (nx, ny, nz), strict=True))
        both = free[src] & free[dst]
        us.append(flat[src][both])
        vs.append(flat[dst][both])
        ms.append(np.full(int(both.sum()), m))
    return np.concatenate(us), np.concatenate(vs), np.concatenate(ms)


def least_energy_band(terrain, start, goal, wind: WindSeries, aircraft=None, flight_model="paper") -> dict:
    """The extremes over every least-energy ``forward17`` path (+x main axis) from ``start`` to
    ``goal``: ``{"energy_j", "track_m": (shortest, longest), "time_s": (least, greatest), "paths"}``
    with the two track-extreme paths as voxel arrays.  Energies are summed in integer units of
    ``r1 * cell`` and ``r2 * dz`` (exact)."""
    aircraft = aircraft or Aircraft()
    p = terrain.params
    free = np.asarray(terrain.free, dtype=bool)
    shape = free.shape
    u, v, m = _edges(free)
    moves = np.array(FORWARD17_X)
    de = aircraft.r1_j_per_m * p.cell_m * np.abs(moves[:, :2]).sum(1) + aircraft.r2_j_per_m * p.dz_m * np.abs(
        moves[:, 2]
    )
    w = de[m]
    n = free.size
    graph = scipy.sparse.csr_matrix((w, (u, v)), shape=(n, n))
    s = np.ravel_multi_index(start, shape)
    g = np.ravel_multi_index(goal, shape)
    d_s = scipy.sparse.csgraph.dijkstra(graph, indices=s)
    d_g = scipy.sparse.csgraph.dijkstra(graph.T.tocsr(), indices=g)
    best = d_s[g]
    if not np.isfinite(best):
        raise ValueError("goal unreachable")
    tight = np.isclose(d_s[u] + w + d_g[v], best, rtol=0, atol=1e-6 * max(1.0, best))
    u, v, m = u[tight], v[tight], m[tight]
    lengths = np.sqrt(((moves * np.array([p.cell_m, p.cell_m, p.dz_m])) ** 2).sum(1))
    order = np.argsort(d_s[u], kind="stable")
    u, v, m = u[order], v[order], m[order]
    # Every tight edge raises the energy from the start, so processing edges by the energy of their
    # tail visits each voxel's incoming edges before its outgoing ones (a topological order).
    short = np.full(n, np.inf)
    long_ = np.full(n, -np.inf)
    early = np.full(n, np.inf)
    late = np.full(n, -np.inf)
    par_s = np.full(n, -1)
    par_l = np.full(n, -1)
    short[s] = long_[s] = early[s] = late[s] = 0.0
    delta_m = moves * np.array([p.cell_m, p.cell_m, p.dz_m])
    seg_start, seg_wind = wind.segments()
    units = delta_m / lengths[:, None]
    model = FLIGHT_MODELS[flight_model]
    speeds = np.array(
        [[ground_speed(*wv, *uv, aircraft.airspeed_mps, model) for wv in seg_wind] for uv in units]
    )

    def step(t0: float, k: int) -> float:
        return float(travel_time(seg_start, speeds[k], segment_at(seg_start, t0), t0, lengths[k]))

    for a, b, k in zip(u.tolist(), v.tolist(), m.tolist(), strict=True):
        if not np.isfinite(short[a]):
            continue
        if short[a] + lengths[k] < short[b]:
            short[b], par_s[b] = short[a] + lengths[k], a
        if long_[a] + lengths[k] > long_[b]:
            long_[b], par_l[b] = long_[a] + lengths[k], a
        # FIFO (model.md "The time objective"): the earliest (latest) arrival at a voxel gives the
        # earliest (latest) arrival along each move out of it.
        early[b] = min(early[b], early[a] + step(early[a], k))
        late[b] = max(late[b], late[a] + step(late[a], k))

    def walk(par):
        out = [g]
        while out[-1] != s:
            out.append(par[out[-1]])
        return np.array([np.unravel_index(i, shape) for i in out[::-1]], dtype=np.int64)

    return {
        "energy_j": float(best),
        "track_m": (float(short[g]), float(long_[g])),
        "time_s": (float(early[g]), float(late[g])),
        "paths": {"shortest": walk(par_s), "longest": walk(par_l)},
    }


def exhaustive_weighted(
    free: np.ndarray,
    start,
    goal,
    wind: WindSeries,
    lambda1: float,
    cell_m: float = 10.0,
    dz_m: float = 10.0,
    aircraft=None,
    flight_model: str = "wind_triangle",
    moves=FORWARD17_X,
    wind_cost: str = "paper",
) -> float:
    """The least G = λ1·D + λ2·W1 (paper Eqs. 6-8; ``wind_cost`` as in ``PlanOptions``) from
    ``start`` to ``goal`` over the free voxels, exactly, with each move's wind term taken at its start time.

    Before the wind's last change a label is a (voxel, arrival time) pair and every one is kept
    (two labels merge only when both agree to 1e-9 s, then the cheaper stays): this is the search
    that does not assume FIFO.  A label at or after the last change continues in a constant wind,
    whose least cost to go is a plain Dijkstra from the goal backwards.  Returns ``inf`` when no
    path exists."""
    aircraft = aircraft or Aircraft()
    lambda2 = 1.0 - lambda1
    seg_start, seg_wind = wind.segments()
    last = float(seg_start[-1])
    shape = free.shape
    moves = np.array(moves)
    dm = moves * np.array([cell_m, cell_m, dz_m])
    lengths = np.sqrt((dm**2).sum(1))
    units = dm / lengths[:, None]
    energy = aircraft.r1_j_per_m * np.abs(dm[:, :2]).sum(1) + aircraft.r2_j_per_m * np.abs(dm[:, 2])
    model = FLIGHT_MODELS[flight_model]
    speeds = np.array([[ground_speed(*w, *u, aircraft.airspeed_mps, model) for w in seg_wind] for u in units])
    wcost = np.array([[wind_cost_term(*w, *u) for w in seg_wind] for u in units])
    if wind_cost == "energy_scaled":  # model.md: each move's wind term times r1 x its length
        wcost = wcost * (aircraft.r1_j_per_m * lengths)[:, None]

    def inside(c):
        return all(0 <= c[i] < shape[i] for i in range(3)) and free[c]

    # Cost to go after the last change: Dijkstra on reversed moves under the final wind.  A move
    # infeasible in the final wind is not taken (speed 0).
    final = len(seg_start) - 1
    to_go = {tuple(goal): 0.0}
    heap = [(0.0, tuple(goal))]
    while heap:
        c, node = heapq.heappop(heap)
        if c > to_go.get(node, math.inf):
            continue
        for k in range(len(moves)):
            prev = tuple(int(x) for x in np.array(node) - moves[k])
            if not inside(prev) or speeds[k, final] <= 0.0:
                continue
            nc = c + lambda1 * energy[k] + lambda2 * wcost[k, final]
            if nc < to_go.get(prev, math.inf) - 1e-12:
                to_go[prev] = nc
                heapq.heappush(heap, (nc, prev))
    best = math.inf
    labels = {(tuple(start), 0.0): 0.0}
    frontier = [(tuple(start), 0.0, 0.0)]
    while frontier:
        nxt = []
        for node, t, g in frontier:
            if labels.get((node, round(t, 9)), math.inf) < g:
                continue
            if t >= last:
                best = min(best, g + to_go.get(node, math.inf))
                continue
            if node == tuple(goal):
                best = min(best, g)
                # going on could reach the goal again more cheaply only with a negative cost: no
                continue
            seg = segment_at(seg_start, t)
            for k in range(len(moves)):
                nb = tuple(int(x) for x in np.array(node) + moves[k])
                if not inside(nb):
                    continue
                dt = travel_time(seg_start, speeds[k], seg, t, lengths[k])
                if not math.isfinite(dt):
                    continue
                ng = g + lambda1 * energy[k] + lambda2 * wcost[k, seg]
                if ng >= best:
                    continue  # costs are non-negative: this label cannot lead to a better path
                key = (nb, round(t + dt, 9))
                if ng < labels.get(key, math.inf) - 1e-12:
                    labels[key] = ng
                    nxt.append((nb, t + dt, ng))
        frontier = nxt
    return best
