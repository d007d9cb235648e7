"""The compiled A* kernel: array-based, no Python object per node.

One kernel serves the three objectives.  Per stored voxel it keeps the cost
so far, the arrival time and the track length (float64 each; time and
distance searches share a column, see :meth:`Workspace.labels`) and one int32
that packs a generation stamp with the move that reached the voxel: 28 bytes.
The stamp makes a new search on the same workspace free of any reset: a voxel
whose stamp predates this search's generation is simply unseen.  The open list
is a binary heap of (f, second key, node[, stored index]) rows with lazy
deletion, kept between searches and grown only when needed.

Voxels are stored by column bands (:class:`Grid`): column ``c = i*ny + j``
keeps the levels ``[lo, hi)`` of its band at consecutive stored indices, and a
voxel outside its column's band is blocked and has no storage.  A dense grid
is the band ``[0, nz)`` of every column, where the stored index is the flat
index.  Nodes are named by the flat index ``(i*ny + j)*nz + k`` of the whole
box all the same (in the heap, the tie rule and :func:`trace_back`): its order
is the lexicographic order of ``(i, j, k)``, which a search on a sub-rectangle
of a grid shares with a search on the whole grid, so both break every tie
alike.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numba
import numpy as np
from numba import njit

from core.flight import segment_at, travel_time, zermelo_time

OBJ_WEIGHTED = 0
OBJ_TIME = 1
OBJ_DISTANCE = 2

H_WEIGHTED = 0  # (scaled) Eq. 9
H_EUCLIDEAN_TIME = 1  # distance / fastest conceivable ground speed
H_ZERMELO = 2  # model.md's free-space earliest arrival
H_EUCLIDEAN = 3  # straight-line metres

FOUND = 0
EXHAUSTED = 1
EXPANSION_LIMIT = 2
DEADLINE = 3

#: The wall clock is read once every this many expansions (a power of two).
CLOCK_EVERY = 1024

#: ``meta`` packs the search stamp above the parent move (a move index < 32).
MOVE_BITS = 5
MOVE_MASK = (1 << MOVE_BITS) - 1
NO_MOVE = MOVE_MASK
#: ``meta`` of a voxel the terrain blocks: negative, so one load tells both.
BLOCKED = -1

#: A band table row packs ``lo`` in its low and ``hi`` in its high 32 bits.
BAND_BITS = 32
BAND_MASK = (1 << BAND_BITS) - 1


class Grid(NamedTuple):
    """The voxel box ``(nx, ny, nz)`` and where each column's band is stored.

    ``band`` is ``(nx*ny, 2)`` int64 (:func:`band_table`): per column ``c``,
    ``band[c, 0]`` is the stored index of level 0 (``base - lo``, so that level
    ``k`` is at ``band[c, 0] + k``) and ``band[c, 1]`` packs the band's levels
    ``[lo, hi)``.  Both sit in one 16-byte row, and the nine columns around a
    voxel in three stretches of the table, so a neighbour costs one row's
    loads.  A dense grid, where every column stores ``[0, nz)`` and the stored
    index is the flat index, has an empty table: the kernel then skips the
    look-up altogether.
    """

    nx: int
    ny: int
    nz: int
    band: np.ndarray


class Moves(NamedTuple):
    """The search's moves, one entry each: voxel steps ``(di, dj, dk)``, length (m) and Eq. 7's
    distance energy (J)."""

    di: np.ndarray
    dj: np.ndarray
    dk: np.ndarray
    length_m: np.ndarray
    energy_j: np.ndarray


class WindTables(NamedTuple):
    """The wind over time as the search reads it: segment start times (s) and winds (m/s), and per
    (move, segment) the ground speed (m/s, 0 = infeasible) and Eq. 8's wind cost."""

    seg_start_s: np.ndarray
    seg_wind: np.ndarray
    speed: np.ndarray
    wind_cost: np.ndarray


class Cost(NamedTuple):
    """What the search minimises and how it estimates the rest: ``OBJ_*``, ``H_*``, whether some wind
    is as fast as the aircraft (the Zermelo bound then needs the straight-line floor), and the floats
    named ``P_*``."""

    objective: int
    heuristic: int
    strong_wind: bool
    params: np.ndarray


class Labels(NamedTuple):
    """Per stored voxel: ``label`` rows of (cost, arrival time, track) in ``columns`` (g, t, track)
    (:meth:`Workspace.labels`), ``meta`` the stamp and parent move, and this search's ``generation``."""

    label: np.ndarray
    columns: tuple[int, int, int]
    meta: np.ndarray
    generation: int


class Resume(NamedTuple):
    """Where a search goes on from (:func:`search`): the open list's size, whether to re-key it for
    a new goal, the voxel carried over (-1: none), and the counts so far."""

    size: int
    resume: bool
    carry: int
    expanded: int
    infeasible: int


#: A new search.
NEW_SEARCH = Resume(0, False, -1, 0, 0)


def band_table(base: np.ndarray, lo: np.ndarray, count: np.ndarray, nz: int) -> np.ndarray:
    """The :class:`Grid` band table from per-column stored offsets and bands.

    ``base[c]`` is the stored index of level ``lo[c]`` of column ``c``; the
    column has ``count[c]`` levels (0: fully blocked, no storage).  The dense
    layout (``base = c*nz``, ``lo = 0``, ``count = nz``) gives the empty table.
    """
    base = np.asarray(base, dtype=np.int64).reshape(-1)
    lo = np.asarray(lo, dtype=np.int64).reshape(-1)
    count = np.asarray(count, dtype=np.int64).reshape(-1)
    if not lo.any() and np.all(count == nz) and np.array_equal(base, np.arange(base.size) * nz):
        return np.empty((0, 2), dtype=np.int64)
    table = np.empty((base.size, 2), dtype=np.int64)
    table[:, 0] = base - lo
    table[:, 1] = lo | ((lo + count) << BAND_BITS)
    return table


@njit(cache=True, inline="always")
def _stored(band, nz, node):
    """The stored index of flat ``node``, or -1 where it lies outside its column's band."""
    if band.shape[0] == 0:
        return node  # dense
    c = node // nz
    k = node - c * nz
    levels = band[c, 1]
    if k < (levels & BAND_MASK) or k >= (levels >> BAND_BITS):
        return np.int64(-1)
    return band[c, 0] + k


@njit(cache=True)
def monotonic_s() -> float:
    """``time.perf_counter()`` from inside compiled code."""
    with numba.objmode(now="float64"):
        now = time.perf_counter()
    return now


# Two tie mechanisms, for two questions (model.md "Ties").  Relaxing a voxel asks "is this path as
# cheap as the one it has?": costs summed in another order differ by rounding, so equal means equal
# within COST_TIE_RTOL of the cost (relative), then the track decides within TRACK_TIE_M (metres: a
# lattice path's track is a sum of at most a few thousand step lengths), then the lower parent index.
# The open list asks "which voxel comes first?": there its keys are rounded once, when pushed
# (KEY_GRID_BITS below), so that its comparisons stay exact and cheap.
#: Relative tolerance under which two costs of a voxel are equal (rounding of sums in another order).
COST_TIE_RTOL = 1e-12
#: Tracks (m) closer than this are equal when two paths of equal cost reach a voxel.
TRACK_TIE_M = 1e-9

#: Heap keys are rounded to a grid of about this much relative to the search's scale: sums of the same
#: steps in another order, or f = g + h along a step where h is tight, differ only by rounding, and
#: must not decide which of two tied voxels comes first.  Rounding once at the push keeps the heap's
#: comparisons exact (and fast); a tolerance in every comparison cost 20 % of the search speed.
KEY_GRID_BITS = 34


@njit(cache=True, inline="always")
def _grid(scale):
    """A power of two about 2**-KEY_GRID_BITS times ``scale`` (>= 1)."""
    return 2.0 ** (np.floor(np.log2(max(scale, 1.0))) - KEY_GRID_BITS)


@njit(cache=True, inline="always")
def _snap(x, grid):
    # grid is a power of two, so 1 / grid is exact and multiplying by it rounds nothing.
    return np.floor(x * (1.0 / grid) + 0.5) * grid  # np.floor: stays a float (and inf stays inf)


#: Heap rows: (f, second key, flat node, stored index).  In a dense grid the
#: node is its own stored index and the row ends with it: three columns, which
#: is a few per cent faster to sift than four.
HEAP_COLUMNS_DENSE = 3
HEAP_COLUMNS_BANDED = 4


@njit(cache=True, inline="always")
def _entry_less(heap, a, b, label, col_l) -> bool | np.bool_:
    # (np.bool_: numpy scalars compare to one when the function runs uncompiled.)
    # Rows are (f, second key, node[, stored index]), compared lexicographically
    # on the first three; f and the second key were rounded to the search's
    # grid when pushed (KEY_GRID_BITS).  Between otherwise equal entries the
    # voxel's track decides (read from its label at the stored index, the
    # row's last column: such ties are frequent, and a look-up of the band
    # here would double the search's time), so a voxel
    # always comes after every predecessor that ties with it on (f, second
    # key): its parent among equal-cost paths is then chosen from all of them,
    # whatever order the search ran in (model.md "Ties"; this is what lets
    # one-to-many searches give each goal the single plan's path).  The node
    # index last keeps every search deterministic.
    if heap[a, 0] != heap[b, 0]:
        return heap[a, 0] < heap[b, 0]
    if heap[a, 1] != heap[b, 1]:
        return heap[a, 1] < heap[b, 1]
    na = np.int64(heap[a, 2])
    nb = np.int64(heap[b, 2])
    if heap.shape[1] == HEAP_COLUMNS_DENSE:
        la = label[na, col_l]
        lb = label[nb, col_l]
    else:
        la = label[np.int64(heap[a, 3]), col_l]
        lb = label[np.int64(heap[b, 3]), col_l]
    if la != lb:
        return la < lb
    return na < nb


@njit(cache=True, inline="always")
def _swap(heap, a, b):
    for c in range(HEAP_COLUMNS_DENSE):
        heap[a, c], heap[b, c] = heap[b, c], heap[a, c]
    if heap.shape[1] != HEAP_COLUMNS_DENSE:
        heap[a, 3], heap[b, 3] = heap[b, 3], heap[a, 3]


@njit(cache=True)
def _heap_push(heap, size, f, second, node, at, label, col_l):
    i = size
    heap[i, 0] = f
    heap[i, 1] = second
    heap[i, 2] = node
    if heap.shape[1] != HEAP_COLUMNS_DENSE:
        heap[i, 3] = at
    while i > 0:
        parent = (i - 1) >> 1
        if not _entry_less(heap, i, parent, label, col_l):
            break
        _swap(heap, i, parent)
        i = parent
    return size + 1


@njit(cache=True)
def _sift_down(heap, size, i, label, col_l):
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and _entry_less(heap, child + 1, child, label, col_l):
            child += 1
        if not _entry_less(heap, child, i, label, col_l):
            break
        _swap(heap, i, child)
        i = child


@njit(cache=True)
def _heap_pop(heap, size, label, col_l):
    """Remove the root; return the new size.  The caller reads heap[0] first."""
    size -= 1
    for c in range(HEAP_COLUMNS_DENSE):
        heap[0, c] = heap[size, c]
    if heap.shape[1] != HEAP_COLUMNS_DENSE:
        heap[0, 3] = heap[size, 3]
    _sift_down(heap, size, 0, label, col_l)
    return size


# Slots of the kernel's float parameter vector.
P_CELL, P_DZ, P_LAMBDA1, P_LAMBDA2, P_H_WEIGHT, P_R1, P_R2, P_H_SPEED, P_ZERMELO_VA = range(9)


def pack_params(
    *,
    cell_m: float,
    dz_m: float,
    lambda1: float,
    lambda2: float,
    h_weight: float,
    r1_j_per_m: float,
    r2_j_per_m: float,
    h_speed_mps: float,
    zermelo_airspeed_mps: float,
) -> np.ndarray:
    """The kernel's float parameters, in the order of the ``P_*`` slots."""
    return np.array(
        [cell_m, dz_m, lambda1, lambda2, h_weight, r1_j_per_m, r2_j_per_m, h_speed_mps, zermelo_airspeed_mps],
        dtype=np.float64,
    )


@njit(cache=True, inline="always")
def _heuristic(kind, rx, ry, rz, t, params, seg_start, seg_wind, strong_wind):
    """Cost-to-go estimate from the offset ``(rx, ry, rz)`` (m) to the goal at time ``t`` (s)."""
    if kind == H_WEIGHTED:
        # Eq. 9 in metres, times 1 (paper) or lambda1 (admissible).
        return params[P_H_WEIGHT] * (params[P_R1] * (abs(rx) + abs(ry)) + params[P_R2] * abs(rz))
    if kind == H_ZERMELO:
        bound = zermelo_time(rx, ry, rz, t, seg_start, seg_wind, params[P_ZERMELO_VA])
        if not strong_wind:
            return bound  # the exact free-space time is never below the straight-line bound
        return max(bound, math.sqrt(rx * rx + ry * ry + rz * rz) / params[P_H_SPEED])
    dist = math.sqrt(rx * rx + ry * ry + rz * rz)
    if kind == H_EUCLIDEAN:
        return dist
    return dist / params[P_H_SPEED]


def astar(grid, start, goal, moves, wind, cost, labels, heap, max_expansions, deadline_s):
    """Run one A* search from ``start`` to ``goal``; see :func:`search`.

    Returns ``(status, expanded, infeasible_steps, heap, heap_peak)``.
    """
    status, expanded, infeasible, heap, _size, peak, _carry = search(
        grid, start, goal, moves, wind, cost, labels, heap, NEW_SEARCH, max_expansions, deadline_s
    )
    return status, expanded, infeasible, heap, peak


@njit(cache=True)
def _key(cost, seg_start, seg_wind, label, columns, node, stored, goal_ijk, ny, nz):
    """The open list's (f, second key) of flat ``node`` (stored at ``stored``) from its labels, for
    the goal ``goal_ijk``."""
    objective, heuristic, strong_wind, params = cost
    gi, gj, gk = goal_ijk
    cell, dz = params[P_CELL], params[P_DZ]
    col_g, col_t, col_l = columns
    rx = (gi - node // (ny * nz)) * cell
    ry = (gj - (node // nz) % ny) * cell
    rz = (gk - node % nz) * dz
    h = _heuristic(heuristic, rx, ry, rz, label[stored, col_t], params, seg_start, seg_wind, strong_wind)
    return label[stored, col_g] + h, _second_key(objective, label[stored, col_l], rx, ry, rz)


@njit(cache=True, inline="always")
def _second_key(objective, track, rx, ry, rz):
    """The heap's second key: the track plus the straight line to the goal, an
    admissible and consistent estimate of the final track.  For the distance
    objective that is f itself, so 0 (the track then decides)."""
    if objective == OBJ_DISTANCE:
        return 0.0
    return track + math.sqrt(rx * rx + ry * ry + rz * rz)


@njit(cache=True)
def search(grid, start, goal, moves, wind, cost, labels, heap, resume_from, max_expansions, deadline_s):
    """Run an A* search on a banded voxel grid, or go on with one toward another goal.

    A new search passes ``resume_from=NEW_SEARCH``.  To go on toward a new
    ``goal`` with the same generation, pass a :class:`Resume` with ``resume``
    true, the open list's ``size`` and the ``carry`` the last call returned: the open list is re-keyed
    for the new goal (every closed voxel keeps its final label), the carried
    voxel, closed but not yet expanded, is expanded first, and the search
    resumes.  With a consistent heuristic each goal gets the labels a fresh
    A* would give it, and the voxels expanded for one goal serve the next
    (docs/fleet.md, one-to-many).  ``expanded`` and ``infeasible`` carry the
    counts on, and ``max_expansions`` bounds their total.

    ``grid`` is a :class:`Grid`; ``start``/``goal`` are flat indices of its box.
    ``moves`` are :class:`Moves`, ``wind`` :class:`WindTables` (tables
    ``(nmoves, nseg)``), ``cost`` a :class:`Cost`, ``labels`` the
    :class:`Labels` of the workspace: ``label`` holds per stored voxel the cost
    so far, the arrival time and the track in its ``columns`` (g, t, track);
    objectives whose cost is the time or the track share one column (see
    :meth:`Workspace.labels`); ``meta`` the stamp and parent move, or
    ``BLOCKED`` (see :class:`Workspace`); ``generation`` must be new for every
    search.

    The open list is ordered by (f, second key, track, node), f and the second
    key rounded to a grid when pushed.  The second key is the track plus the
    straight-line distance to the goal, an admissible and consistent heuristic
    for the track, so the search is A* on the lexicographic cost (g, track):
    of the paths of equal cost it returns the shortest track (model.md
    "Ties"), and among the many nodes of equal f it expands those on the
    straight line first instead of sweeping the whole plateau.  The rounding
    makes keys that are equal but for rounding equal, and the track then puts
    every tied predecessor of a voxel before it (see ``_entry_less``), so that
    among paths equal in (g, track) the parent with the lower index wins
    whatever the search order.

    Returns ``(status, expanded, infeasible_steps, heap, size, heap_peak,
    carry)``; the heap is returned because it may have grown, and ``carry`` is
    the voxel closed but not expanded (the goal found), or -1.
    """
    nx, ny, nz, band = grid
    dense = band.shape[0] == 0
    move_di, move_dj, move_dk, move_len, move_energy = moves
    seg_start, seg_wind, speed_tab, wcost_tab = wind
    objective, heuristic, strong_wind, params = cost
    label, columns, meta, generation = labels
    size, resume, carry, expanded, infeasible = resume_from
    cell, dz = params[P_CELL], params[P_DZ]
    lambda1, lambda2 = params[P_LAMBDA1], params[P_LAMBDA2]
    nyz = ny * nz
    nmoves = move_di.shape[0]
    nseg = seg_start.shape[0]
    # Step time per (move, segment) for a step that stays in one segment: a
    # division-free lookup in the inner loop.  inf = infeasible.
    step_tab = np.empty_like(speed_tab)
    for m in range(nmoves):
        for s in range(nseg):
            v = speed_tab[m, s]
            step_tab[m, s] = move_len[m] / v if v > 0.0 else math.inf
    seen = np.int32(2 * generation)
    closed = np.int32(2 * generation + 1)
    offsets = np.empty(nmoves, dtype=np.int64)  # flat index steps
    column_steps = np.empty(nmoves, dtype=np.int64)  # column index steps
    for m in range(nmoves):
        offsets[m] = move_di[m] * nyz + move_dj[m] * nz + move_dk[m]
        column_steps[m] = move_di[m] * ny + move_dj[m]
    gi = goal // nyz
    gj = (goal // nz) % ny
    gk = goal % nz

    col_g, col_t, col_l = columns
    # The key grids, from the search's scale: the heuristic and the straight line from start to goal.
    rx0, ry0, rz0 = (gi - start // nyz) * cell, (gj - (start // nz) % ny) * cell, (gk - start % nz) * dz
    h0 = _heuristic(heuristic, rx0, ry0, rz0, 0.0, params, seg_start, seg_wind, strong_wind)
    f_grid = _grid(h0 if h0 < math.inf else 1.0)
    s_grid = _grid(math.sqrt(rx0 * rx0 + ry0 * ry0 + rz0 * rz0))
    if not resume:
        at = _stored(band, nz, start)
        label[at, col_g] = 0.0
        label[at, col_t] = 0.0
        label[at, col_l] = 0.0
        meta[at] = (seen << MOVE_BITS) | NO_MOVE
        size = _heap_push(heap, 0, h0, 0.0, start, at, label, col_l)  # the start's keys are never compared
    else:
        if (meta[_stored(band, nz, goal)] >> MOVE_BITS) == closed:
            return FOUND, expanded, infeasible, heap, size, size, carry  # settled for an earlier goal
        # Re-key the open list for the new goal; entries of closed voxels go.
        kept = 0
        for e in range(size):
            node = np.int64(heap[e, 2])
            at = _stored(band, nz, node)
            if (meta[at] >> MOVE_BITS) == closed:
                continue
            f, second = _key(cost, seg_start, seg_wind, label, columns, node, at, (gi, gj, gk), ny, nz)
            heap[kept, 0] = _snap(f, f_grid)
            heap[kept, 1] = _snap(second, s_grid)
            heap[kept, 2] = node
            if heap.shape[1] != HEAP_COLUMNS_DENSE:
                heap[kept, 3] = at
            kept += 1
        size = kept
        for e in range(size // 2 - 1, -1, -1):
            _sift_down(heap, size, e, label, col_l)
    peak = size

    while size > 0 or carry >= 0:
        if carry >= 0:
            node = carry  # the previous goal: closed when found, expanded now
            carry = -1
            at = _stored(band, nz, node)
        else:
            node = np.int64(heap[0, 2])
            at = node if dense else np.int64(heap[0, 3])
            size = _heap_pop(heap, size, label, col_l)
            node_meta = meta[at]
            if (node_meta >> MOVE_BITS) == closed:
                continue  # a stale entry: the node was closed from a better one
            meta[at] = (closed << MOVE_BITS) | (node_meta & MOVE_MASK)
            if node == goal:
                return FOUND, expanded, infeasible, heap, size, peak, node
        if expanded >= max_expansions:
            return EXPANSION_LIMIT, expanded, infeasible, heap, size, peak, -1
        expanded += 1
        if (expanded & (CLOCK_EVERY - 1)) == 0 and monotonic_s() > deadline_s:
            return DEADLINE, expanded, infeasible, heap, size, peak, -1

        column = node // nz
        k = node - column * nz
        i = column // ny
        j = column - i * ny
        # Off the box only from its edge voxels.  In a banded grid a step up or
        # down may leave the column's band anywhere, and the band decides.
        interior = 0 < i < nx - 1 and 0 < j < ny - 1 and (not dense or 0 < k < nz - 1)
        g0 = label[at, col_g]
        t0 = label[at, col_t]
        l0 = label[at, col_l]
        segment = segment_at(seg_start, t0)
        # Time left in this wind segment: a step that ends before the next
        # change needs no integration across segments.
        window = math.inf if segment == nseg - 1 else seg_start[segment + 1] - t0
        for m in range(nmoves):
            ni = i + move_di[m]
            nj = j + move_dj[m]
            nk = k + move_dk[m]
            if not interior and (ni < 0 or ni >= nx or nj < 0 or nj >= ny or nk < 0 or nk >= nz):
                continue
            if dense:
                nb_at = node + offsets[m]  # the stored index is the flat index
            else:
                nc = column + column_steps[m]
                levels = band[nc, 1]
                if nk < (levels & BAND_MASK) or nk >= (levels >> BAND_BITS):
                    continue  # outside the column's band: blocked, and not stored
                nb_at = band[nc, 0] + nk
            nb_meta = meta[nb_at]
            nb_stamp = nb_meta >> MOVE_BITS
            if nb_meta < 0 or nb_stamp == closed:
                continue  # blocked by the terrain, or already closed
            dt = step_tab[m, segment]  # the step's time if the wind holds throughout
            if dt > window:
                dt = travel_time(seg_start, speed_tab[m], segment, t0, move_len[m])
            if dt == math.inf:
                infeasible += 1  # the wind is too strong for this step
                continue
            t1 = t0 + dt
            l1 = l0 + move_len[m]
            if objective == OBJ_WEIGHTED:
                # G = lambda1*D + lambda2*W1 (Eqs. 5-8), wind at the step's start time.
                g1 = g0 + lambda1 * move_energy[m] + lambda2 * wcost_tab[m, segment]
            elif objective == OBJ_TIME:
                g1 = t1
            else:
                g1 = l1
            nb = node + offsets[m]
            if nb_stamp == seen:
                g_old = label[nb_at, col_g]
                tol = COST_TIE_RTOL * max(1.0, abs(g_old))
                if g1 > g_old - tol:
                    if g1 > g_old + tol:
                        continue
                    # Equal cost: prefer the shorter track, then the lower parent index.
                    l_old = label[nb_at, col_l]
                    if l1 > l_old + TRACK_TIE_M:
                        continue
                    if l1 >= l_old - TRACK_TIE_M and node >= nb - offsets[nb_meta & MOVE_MASK]:
                        continue
            meta[nb_at] = (seen << MOVE_BITS) | m
            label[nb_at, col_g] = g1  # where columns are shared the values are equal
            label[nb_at, col_t] = t1
            label[nb_at, col_l] = l1
            rx = (gi - ni) * cell
            ry = (gj - nj) * cell
            rz = (gk - nk) * dz
            h = _heuristic(heuristic, rx, ry, rz, t1, params, seg_start, seg_wind, strong_wind)
            if size == heap.shape[0]:
                grown = np.empty((2 * size, heap.shape[1]), dtype=heap.dtype)
                grown[:size] = heap[:size]
                heap = grown
            f1 = _snap(g1 + h, f_grid)
            second = _snap(_second_key(objective, l1, rx, ry, rz), s_grid)
            size = _heap_push(heap, size, f1, second, nb, nb_at, label, col_l)
            if size > peak:
                peak = size
    return EXHAUSTED, expanded, infeasible, heap, size, peak, -1


@njit(cache=True)
def trace_back(grid, meta, offsets, goal):
    """Flat indices of the path from start to goal, following the parent moves."""
    band, nz = grid.band, grid.nz
    count = 1
    node = goal
    while (meta[_stored(band, nz, node)] & MOVE_MASK) != NO_MOVE:
        node -= offsets[meta[_stored(band, nz, node)] & MOVE_MASK]
        count += 1
    path = np.empty(count, dtype=np.int64)
    node = goal
    for n in range(count - 1, -1, -1):
        path[n] = node
        if n > 0:
            node -= offsets[meta[_stored(band, nz, node)] & MOVE_MASK]
    return path


@njit(cache=True)
def closed_in(grid, meta, generation, voxels):
    """Per ``(i, j, k)`` row of ``voxels``: whether the search of ``generation`` closed it.

    A voxel off the box, outside its column's band or blocked was never closed.
    """
    nx, ny, nz, band = grid
    closed = np.int32(2 * generation + 1)
    out = np.zeros(voxels.shape[0], dtype=np.bool_)
    for n in range(voxels.shape[0]):
        i, j, k = voxels[n, 0], voxels[n, 1], voxels[n, 2]
        if not (0 <= i < nx and 0 <= j < ny and 0 <= k < nz):
            continue
        at = _stored(band, nz, (i * ny + j) * nz + k)
        out[n] = at >= 0 and (meta[at] >> MOVE_BITS) == closed
    return out


class Workspace:
    """The kernel's per-voxel state, reused by every search on one terrain.

    The labels are float64 rows of cost so far, arrival time (s) and track
    length (m), side by side so that one cache line serves a relaxation
    (:meth:`labels`).
    ``meta`` is int32: the search stamp in the high bits and the parent move in
    the low ``MOVE_BITS``, or ``BLOCKED`` for a voxel the UAV may not enter,
    which spares the kernel a separate load of the free mask.  28 bytes per
    stored voxel, plus, for a banded grid, its band table (16 bytes per
    column).  The heap's rows carry the stored index only where it is not the
    node itself (:data:`HEAP_COLUMNS_BANDED`).

    Nothing is reset between searches: each search takes a new generation, and
    stamps of older generations read as "unseen".  Only when the generations
    run out (after 2**24 searches) is ``meta`` cleared.
    """

    INITIAL_HEAP = 1 << 16

    def __init__(self, grid: Grid, free: np.ndarray) -> None:
        """``free`` is the uint8 mask of the stored voxels, in stored order (1 = free)."""
        self.grid = grid
        self.voxels = free.size
        self._labels = np.empty(3 * self.voxels, dtype=np.float64)
        self.meta = np.where(free.reshape(-1) != 0, 0, BLOCKED).astype(np.int32)
        self.generation = 0
        width = HEAP_COLUMNS_DENSE if grid.band.shape[0] == 0 else HEAP_COLUMNS_BANDED
        self.heap = np.empty((self.INITIAL_HEAP, width), dtype=np.float64)

    def labels(self, objective: int) -> tuple[np.ndarray, tuple[int, int, int]]:
        """The label array for a search and its (g, t, track) columns.

        The weighted objective needs all three.  For ``time`` the cost is the
        arrival time and for ``distance`` the track, so two columns do: a
        16-byte row instead of 24, which matters when the search is bound by
        memory traffic.  Both views share one buffer.
        """
        if objective == OBJ_WEIGHTED:
            return self._labels.reshape(self.voxels, 3), (0, 1, 2)
        rows = self._labels[: 2 * self.voxels].reshape(self.voxels, 2)
        return rows, ((0, 0, 1) if objective == OBJ_TIME else (0, 1, 0))

    def next_generation(self) -> int:
        """A generation no voxel's stamp carries yet."""
        self.generation += 1
        if 2 * self.generation + 1 >= (1 << (31 - MOVE_BITS)):
            self.meta[self.meta >= 0] = 0
            self.generation = 1
        return self.generation

    @property
    def bytes_per_voxel(self) -> float:
        """Per-voxel state, in bytes (the heap, which grows with the search
        rather than the grid, is reported by :attr:`heap_bytes`, the band
        table by :attr:`nbytes`)."""
        return (self._labels.nbytes + self.meta.nbytes) / max(self.voxels, 1)

    @property
    def heap_bytes(self) -> int:
        """Bytes held by the open list."""
        return self.heap.nbytes

    @property
    def nbytes(self) -> int:
        """Bytes of the whole workspace: per-voxel state, band table and open list."""
        return self._labels.nbytes + self.meta.nbytes + self.grid.band.nbytes + self.heap.nbytes
