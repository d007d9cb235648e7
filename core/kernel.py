"""The compiled A* kernel: array-based, no Python object per node.

One kernel serves the four objectives.  Per stored voxel it keeps the cost
so far, the arrival time and the track length (float64 each; time and
distance searches share a column, see :meth:`Workspace.labels`) and one int32
that packs a generation stamp with the move that reached the voxel: 28 bytes.
The stamp makes a new search on the same workspace free of any reset: a voxel
whose stamp predates this search's generation is simply unseen.  The open list
is a binary heap of (f, second key, track, node[, stored index]) rows with
lazy deletion, kept between searches and grown only when needed.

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

from core.flight import leg_time, segment_at, travel_time, vertical_time_bound, zermelo_time
from core.jit import jit, jit_inline, jit_ir_inline
from core.power import G_MPS2, CurveArrays, leg_energy_j, step_energy_j
from core.windfield import FieldArrays

OBJ_WEIGHTED = 0
OBJ_TIME = 1
OBJ_DISTANCE = 2
OBJ_ENERGY = 3  # model.md "Energy and battery": P(Va flown) x time + m g x climb, J

H_WEIGHTED = 0  # (scaled) Eq. 9
H_EUCLIDEAN_TIME = 1  # distance / fastest conceivable ground speed
H_ZERMELO = 2  # model.md's free-space earliest arrival
H_EUCLIDEAN = 3  # straight-line metres
H_LATTICE = 4  # model.md's lattice distance: the shortest lattice path in free space (metres)
H_LATTICE_TIME = 5  # model.md's lattice time bound: the least time of a lattice path in free space
H_LATTICE_WEIGHTED = 6  # model.md's lattice weighted bound: the least Eq. 6 cost of a lattice path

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
    (move, segment) the ground speed (m/s, 0 = infeasible), Eq. 8's wind cost and the power drawn at
    the airspeed flown (W, :func:`core.power.power_table`; read by the energy objective only).

    A wind that varies with height (model.md "Wind") has ``voxel_scale``, per stored voxel the
    factor its segments' winds are felt with by a step that leaves it; a step's time is then
    :func:`core.flight.leg_time` of the move's ``delta_m`` (m) with the ``flight`` figures
    (airspeed m/s, flight model code, climb and descent limits m/s), the arithmetic the path
    metrics use.  Empty: the same wind everywhere, and the speed table holds.  ``heuristic_wind``
    is the per-segment wind the time heuristic assumes (the segments' own without a profile).
    A gridded ``field`` (:class:`core.windfield.FieldArrays`, empty ``uvw`` for none) takes the
    place of both: a step then feels the field's wind at the centre of the voxel it leaves.  Under
    either the energy objective computes each step's power from that wind with the power ``curve``
    (:class:`core.power.CurveArrays`, :data:`core.power.NO_CURVE` for the other objectives):
    :func:`core.power.leg_energy_j`, the arithmetic of the path metrics."""

    seg_start_s: np.ndarray
    seg_wind: np.ndarray
    speed: np.ndarray
    wind_cost: np.ndarray
    power: np.ndarray
    voxel_scale: np.ndarray
    delta_m: np.ndarray
    flight: np.ndarray
    heuristic_wind: np.ndarray
    field: FieldArrays
    curve: CurveArrays


class Cost(NamedTuple):
    """What the search minimises and how it estimates the rest: ``OBJ_*``, ``H_*``, whether some wind
    is as fast as the aircraft (the Zermelo bound then needs the straight-line floor), the floats
    named ``P_*``, and for ``H_LATTICE_TIME`` its free-space floor (``H_ZERMELO`` or
    ``H_EUCLIDEAN_TIME``) and tables (:class:`LatticeBound`); ``H_LATTICE_WEIGHTED`` reads the
    tables' ``duals`` only."""

    objective: int
    heuristic: int
    strong_wind: bool
    params: np.ndarray
    free_kind: int
    lattice: LatticeBound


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


@jit_ir_inline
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


@jit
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


@jit_inline
def _grid(scale):
    """A power of two about 2**-KEY_GRID_BITS times ``scale`` (>= 1)."""
    return 2.0 ** (np.floor(np.log2(max(scale, 1.0))) - KEY_GRID_BITS)


@jit_inline
def _snap(x, grid):
    # grid is a power of two, so 1 / grid is exact and multiplying by it rounds nothing.
    return np.floor(x * (1.0 / grid) + 0.5) * grid  # np.floor: stays a float (and inf stays inf)


#: Open-list rows: (f, second key, track, node[, stored index]).  In a dense grid the node is its own
#: stored index and the row ends with it.  One row per entry keeps an entry in one or two cache
#: lines: the same entries as parallel arrays (one per column) touched four or five lines per move
#: of the heap and searched 20-40 % slower.
HEAP_COLUMNS_DENSE = 4
HEAP_COLUMNS_BANDED = 5


def new_heap(capacity: int, banded: bool) -> np.ndarray:
    """An empty open list with room for ``capacity`` entries: rows of :data:`HEAP_COLUMNS_DENSE` or,
    for a banded grid, :data:`HEAP_COLUMNS_BANDED` float64 (node indices are exact in a float64)."""
    return aligned_rows(capacity, HEAP_COLUMNS_BANDED if banded else HEAP_COLUMNS_DENSE)


@jit
def aligned_rows(capacity, columns):
    """An uninitialised float64 array of ``capacity`` rows of ``columns``, placed so that row 1
    starts a 64-byte cache line.  With 4 columns (32 bytes) the two children ``2i + 1, 2i + 2`` of
    every heap row then share one line, so that a step of the sift-down reads one line, not two;
    numpy only aligns to 16 bytes."""
    flat = np.empty(capacity * columns + 8, dtype=np.float64)
    skip = ((32 - flat.ctypes.data) % 64) // 8  # in float64s: row 0 at 32 bytes before a line
    return flat[skip : skip + capacity * columns].reshape((capacity, columns))


@jit_ir_inline
def _before(heap, a, f, second, track, node) -> bool | np.bool_:
    # (np.bool_: numpy scalars compare to one when the function runs uncompiled.)
    # Whether row a comes before the entry (f, second, track, node).  Keys never change while an
    # entry is in the heap: f and the second key were rounded to the search's grid when pushed
    # (KEY_GRID_BITS), the track is the voxel's when pushed.  Between otherwise equal entries the
    # track decides, so a voxel always comes after every predecessor that ties with it on (f, second
    # key): its parent among equal-cost paths is then chosen from all of them, whatever order the
    # search ran in (model.md "Ties"; this is what lets one-to-many searches give each goal the
    # single plan's path).  The node index last keeps every search deterministic.
    if heap[a, 0] != f:
        return heap[a, 0] < f
    if heap[a, 1] != second:
        return heap[a, 1] < second
    if heap[a, 2] != track:
        return heap[a, 2] < track
    return heap[a, 3] < node


@jit_ir_inline
def _heap_put(heap, i, f, second, track, node, at):
    heap[i, 0] = f
    heap[i, 1] = second
    heap[i, 2] = track
    heap[i, 3] = node
    if heap.shape[1] != HEAP_COLUMNS_DENSE:
        heap[i, 4] = at


@jit_ir_inline
def _heap_move(heap, to, fro):
    for c in range(HEAP_COLUMNS_DENSE):
        heap[to, c] = heap[fro, c]
    if heap.shape[1] != HEAP_COLUMNS_DENSE:
        heap[to, 4] = heap[fro, 4]


@jit_ir_inline
def _push(heap, size, f, second, track, node, at):
    one = np.uint64(1)
    i = np.uint64(size)  # unsigned: see _sift
    while i > np.uint64(0):  # move parents down into the hole until the entry fits
        parent = (i - one) >> one
        if _before(heap, parent, f, second, track, node):
            break
        _heap_move(heap, i, parent)
        i = parent
    _heap_put(heap, i, f, second, track, node, at)
    return size + 1


@jit_ir_inline
def _sift(heap, size, i):
    f, second, track, node = heap[i, 0], heap[i, 1], heap[i, 2], heap[i, 3]
    at = heap[i, 4] if heap.shape[1] != HEAP_COLUMNS_DENSE else node
    # Unsigned positions: numba wraps a negative signed index around (a test and an add before every
    # access), on the path from one level's comparison to the next level's loads; unsigned, the
    # searches took 0.77-0.95x the time (the heap and the neighbour loop's voxel indices together).
    one = np.uint64(1)
    u = np.uint64(i)
    usize = np.uint64(size)
    while True:
        child = (u << one) + one
        if child >= usize:
            break
        right = child + one
        if right < usize and _before(
            heap, right, heap[child, 0], heap[child, 1], heap[child, 2], heap[child, 3]
        ):
            child = right
        if not _before(heap, child, f, second, track, node):
            break
        _heap_move(heap, u, child)
        u = child
    _heap_put(heap, u, f, second, track, node, at)


@jit_ir_inline
def _pop(heap, size):
    size -= 1
    if size > 0:
        _heap_move(heap, 0, size)
        _sift(heap, size, 0)
    return size


@jit
def _heap_push(heap, size, f, second, track, node, at):
    """Add an entry; return the new size (the heap must have room)."""
    return _push(heap, size, f, second, track, node, at)


@jit
def _sift_down(heap, size, i):
    """Move row ``i`` down to where it belongs among the first ``size``."""
    _sift(heap, size, i)


@jit
def _heap_pop(heap, size):
    """Remove the root; return the new size.  The caller reads row 0 first."""
    return _pop(heap, size)


@jit
def grown(rows, size):
    """``rows`` (a 2-D array) with twice the room, its first ``size`` rows kept.

    The copy is an explicit loop: a slice assignment would make numba compile its
    broadcasting error messages (string formatting), some 4 s of a first start.
    """
    bigger = np.empty((2 * size, rows.shape[1]), dtype=rows.dtype)
    for r in range(size):
        for c in range(rows.shape[1]):
            bigger[r, c] = rows[r, c]
    return bigger


@jit
def grown_heap(heap, size):
    """The open list ``heap`` with twice the room (:func:`grown`), its rows placed as
    :func:`aligned_rows` places them."""
    bigger = aligned_rows(2 * size, heap.shape[1])
    for r in range(size):
        for c in range(heap.shape[1]):
            bigger[r, c] = heap[r, c]
    return bigger


# Slots of the kernel's float parameter vector.
(
    P_CELL,
    P_DZ,
    P_LAMBDA1,
    P_LAMBDA2,
    P_H_WEIGHT,
    P_R1,
    P_R2,
    P_H_SPEED,
    P_ZERMELO_VA,
    P_LEN_XY,
    P_LEN_XZ,
    P_LEN_XYZ,
    P_MASS,
    P_LEAST_POWER,
    P_MAX_CLIMB,
    P_MAX_DESCENT,
    P_VERTICAL,
    P_ANY_TIE,
) = range(18)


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
    mass_kg: float = 0.0,
    least_power_w: float = 0.0,
    max_climb_mps: float = math.inf,
    max_descent_mps: float = math.inf,
    any_tie: bool = False,
) -> np.ndarray:
    """The kernel's float parameters, in the order of the ``P_*`` slots (the lattice's diagonal
    step lengths, m, are derived from the cell and level sizes).

    ``mass_kg`` and ``least_power_w`` (W, at most the least power any step of the search draws) serve the
    energy objective; ``max_climb_mps`` and ``max_descent_mps`` (m/s, ``inf`` for none) the time
    bounds' vertical floor, taken only where some limit is finite (``P_VERTICAL``).  ``any_tie``:
    the search may return any of the paths of least cost (:func:`search`, "Any tie").
    """
    return np.array(
        [
            cell_m,
            dz_m,
            lambda1,
            lambda2,
            h_weight,
            r1_j_per_m,
            r2_j_per_m,
            h_speed_mps,
            zermelo_airspeed_mps,
            math.sqrt(2.0 * cell_m * cell_m),
            math.sqrt(cell_m * cell_m + dz_m * dz_m),
            math.sqrt(2.0 * cell_m * cell_m + dz_m * dz_m),
            mass_kg,
            least_power_w,
            max_climb_mps,
            max_descent_mps,
            1.0 if math.isfinite(max_climb_mps) or math.isfinite(max_descent_mps) else 0.0,
            1.0 if any_tie else 0.0,
        ],
        dtype=np.float64,
    )


@jit_inline
def _param_values(p):
    """The float parameters (:func:`pack_params`) as a tuple, indexed by the ``P_*`` slots like the
    array.  A tuple's fields are values, not memory: the search keeps them in registers, where
    loads from the array would be repeated after every store to the labels or the heap (numba
    cannot tell the compiler that those arrays do not overlap)."""
    return (
        p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8],
        p[9], p[10], p[11], p[12], p[13], p[14], p[15], p[16], p[17],
    )  # fmt: skip


class LatticeBound(NamedTuple):
    """The lattice time bound's tables (model.md "The lattice time bound"), from
    :func:`core.planner.lattice_time_tables`: ``duals`` ``(V, 3)`` s/m, the vertices of the dual of
    the last wind segment's move-count LP; ``rate`` ``(V, nseg)``, the most any move gains per second
    along a dual in each segment; ``ahead`` ``(V, nseg + 1)``, the gain of flying every earlier
    segment from its start to the last one's (``ahead[v, s]`` from segment ``s`` on)."""

    duals: np.ndarray
    rate: np.ndarray
    ahead: np.ndarray


#: No lattice time bound (every other heuristic).
NO_LATTICE = LatticeBound(np.zeros((0, 3)), np.zeros((0, 1)), np.zeros((0, 2)))


@jit_ir_inline
def _lattice_distance(a, b, c, params):
    """The shortest lattice path in free space (m) over ``a``, ``b`` cells and ``c`` levels (each
    >= 0): the chain decomposition, which is the least for a submodular step length (model.md
    "The lattice distance")."""
    cell, dz = params[P_CELL], params[P_DZ]
    p = max(a, b)
    q = min(a, b)
    if c <= q:
        return c * params[P_LEN_XYZ] + (q - c) * params[P_LEN_XY] + (p - q) * cell
    if c <= p:
        return q * params[P_LEN_XYZ] + (c - q) * params[P_LEN_XZ] + (p - c) * cell
    return q * params[P_LEN_XYZ] + (p - q) * params[P_LEN_XZ] + (c - p) * dz


@jit_ir_inline
def _free_space_time(kind, rx, ry, rz, t, params, seg_start, seg_wind, strong_wind):
    """The free-space time bound (s) from the offset ``(rx, ry, rz)`` (m) at time ``t``: Zermelo's
    (with the straight-line floor under a strong wind) or the straight line at the fastest speed."""
    if kind == H_ZERMELO:
        bound = zermelo_time(rx, ry, rz, t, seg_start, seg_wind, params[P_ZERMELO_VA])
        if not strong_wind:
            return bound  # the exact free-space time is never below the straight-line bound
        return max(bound, math.sqrt(rx * rx + ry * ry + rz * rz) / params[P_H_SPEED])
    return math.sqrt(rx * rx + ry * ry + rz * rz) / params[P_H_SPEED]


@jit_ir_inline
def _dual_max(duals, rx, ry, rz, floor):
    """The larger of ``floor`` and a move-count LP's value over the offset ``(rx, ry, rz)`` (m): the
    most ``y.R`` over the vertices ``y`` of its dual (``duals``, ``(V, 3)``)."""
    best = floor
    for v in range(duals.shape[0]):
        x = duals[v, 0] * rx + duals[v, 1] * ry + duals[v, 2] * rz
        if x > best:
            best = x
    return best


@jit_ir_inline
def _lattice_time(rx, ry, rz, t, seg_start, free, lattice):
    """The lattice time bound (s), model.md "The lattice time bound", with ``free`` the free-space
    bound (s) from the same offset and time."""
    duals, rate, ahead = lattice
    last = seg_start.shape[0] - 1
    t_last = seg_start[last]
    # The free-space bound is taken with the lattice's everywhere: where the LP has no solution (a
    # voxel behind the goal on forward17's main axis, a direction the wind rules out) its dual's
    # vertices give less than the free-space bound, and a switch from one to the other along a step
    # would not be consistent.
    if t >= t_last:  # the last wind holds from here on: the move-count LP
        return _dual_max(duals, rx, ry, rz, free)
    if t + free < t_last:
        return free  # the goal may be reached before the last wind: only the free-space bound holds
    # Every path flies each earlier segment to its end: at most rate[v, s] per second gained along
    # dual v there, at most 1 per second in the last.
    s = segment_at(seg_start, t)
    first = seg_start[s + 1] - t
    best = 0.0
    for v in range(duals.shape[0]):
        x = duals[v, 0] * rx + duals[v, 1] * ry + duals[v, 2] * rz
        x -= first * rate[v, s] + ahead[v, s + 1]
        if x > best:
            best = x
    return max(free, (t_last - t) + best)


@jit_ir_inline
def _reads_no_table(kind):
    """Whether the heuristic ``kind`` is a function of the offset alone (:func:`_tableless_bound`)."""
    return kind == H_WEIGHTED or kind == H_LATTICE or kind == H_EUCLIDEAN


@jit_ir_inline
def _tableless_bound(kind, ei, ej, ek, params):
    """The heuristics that read no array, from the offset ``(ei, ej, ek)`` (cells, levels): Eq. 9
    (weighted), the lattice distance or the straight line (m).  The search calls it apart from
    :func:`_heuristic` because an array handed to an inlined function is reference-counted at
    every call: at every push, the wind and lattice tables cost two atomic operations each (a
    profile of the weighted search found a tenth of its time in them)."""
    cell, dz = params[P_CELL], params[P_DZ]
    if kind == H_WEIGHTED:
        # Eq. 9 in metres, times 1 (paper) or lambda1 (admissible).
        return params[P_H_WEIGHT] * (params[P_R1] * (abs(ei) + abs(ej)) * cell + params[P_R2] * abs(ek) * dz)
    if kind == H_LATTICE:
        return _lattice_distance(abs(ei), abs(ej), abs(ek), params)
    rx = ei * cell
    ry = ej * cell
    rz = ek * dz
    return math.sqrt(rx * rx + ry * ry + rz * rz)


@jit_ir_inline
def _lattice_weighted(duals, ei, ej, ek, params):
    """The lattice weighted bound (model.md "The lattice weighted bound"), never below Eq. 9's, from
    the offset ``(ei, ej, ek)`` (cells, levels) and its LP's dual vertices ``duals``."""
    bound = _tableless_bound(H_WEIGHTED, ei, ej, ek, params)
    return _dual_max(duals, ei * params[P_CELL], ej * params[P_CELL], ek * params[P_DZ], bound)


@jit_ir_inline
def _heuristic(kind, ei, ej, ek, t, params, seg_start, seg_wind, strong_wind, free_kind, lattice):
    """Cost-to-go estimate from the offset ``(ei, ej, ek)`` (cells, levels) to the goal at time ``t`` (s).

    For the time kinds it is a time bound (s): the lattice's or the free-space one, and under climb
    or descent limits at least :func:`core.flight.vertical_time_bound` of the height left (model.md
    "Climb and descent limits"); the larger of two consistent bounds is consistent.
    """
    if _reads_no_table(kind):
        return _tableless_bound(kind, ei, ej, ek, params)
    if kind == H_LATTICE_WEIGHTED:
        return _lattice_weighted(lattice.duals, ei, ej, ek, params)
    cell, dz = params[P_CELL], params[P_DZ]
    rx = ei * cell
    ry = ej * cell
    rz = ek * dz
    # One call site of the free-space bound (zermelo_time is inlined at each).
    lattice_kind = kind == H_LATTICE_TIME
    free_bound = free_kind if lattice_kind else kind
    bound = _free_space_time(free_bound, rx, ry, rz, t, params, seg_start, seg_wind, strong_wind)
    if lattice_kind:
        bound = _lattice_time(rx, ry, rz, t, seg_start, bound, lattice)
    if params[P_VERTICAL] != 0.0:
        bound = max(bound, vertical_time_bound(rz, params[P_MAX_CLIMB], params[P_MAX_DESCENT]))
    return bound


@jit_inline
def _cost_to_go(objective, kind, ei, ej, ek, t, params, seg_start, seg_wind, strong_wind, free_kind, lattice):
    """The search's heuristic in its objective's unit: :func:`_heuristic`, and for the energy
    objective ``P_min x (time bound) + m g x max(z_goal - z, 0)`` (J).  Every step draws at least
    ``P_min`` (the least entry of the power table, or in a wind that varies with height or place the
    curve's least over the airspeeds any wind lets a step fly) for at least the time bound's share
    of the time and climbs at least its share of the height, so this is admissible and consistent
    when the time bound is (model.md "The energy objective")."""
    bound = _heuristic(kind, ei, ej, ek, t, params, seg_start, seg_wind, strong_wind, free_kind, lattice)
    if objective != OBJ_ENERGY:
        return bound
    climb = max(ek * params[P_DZ], 0.0)
    lift = params[P_MASS] * G_MPS2 * climb
    if bound == math.inf:
        return math.inf  # unreachable: no 0 W x inf
    return params[P_LEAST_POWER] * bound + lift


@jit
def _cost_to_go_once(
    objective, kind, ei, ej, ek, t, params, seg_start, seg_wind, strong_wind, free_kind, lattice
):
    """:func:`_cost_to_go` behind a call, for the search's cold call sites (its start and the
    re-keying of a resumed open list): LLVM inlines :func:`_cost_to_go` wherever it is called, and a
    copy at each cold site would add to a first compile and nothing to the speed."""
    return _cost_to_go(
        objective, kind, ei, ej, ek, t, params, seg_start, seg_wind, strong_wind, free_kind, lattice
    )


def astar(grid, start, goal, moves, wind, cost, labels, heap, max_expansions, deadline_s):
    """Run one A* search from ``start`` to ``goal``; see :func:`search`.

    Returns ``(status, expanded, infeasible_steps, heap, heap_peak)``.
    """
    status, expanded, infeasible, heap, _size, peak, _carry = run_search(
        grid, start, goal, moves, wind, cost, labels, heap, NEW_SEARCH, max_expansions, deadline_s
    )
    return status, expanded, infeasible, heap, peak


def run_search(grid, start, goal, moves, wind, cost, labels, heap, resume_from, max_expansions, deadline_s):
    """:func:`search`, which the first call in a process loads from numba's cache (on a fresh install:
    compiles) before it runs: that time, seconds, is not the search's, so ``deadline_s`` (the
    ``time.perf_counter()`` at which the search gives up) moves by it."""
    args = (grid, start, goal, moves, wind, cost, labels, heap, resume_from, max_expansions, deadline_s)
    if not search.overloads:  # not .signatures, which lists them: 10 us a call, every search
        began = time.perf_counter()
        search.compile(tuple(search.typeof_pyval(a) for a in args))
        args = (*args[:-1], deadline_s + (time.perf_counter() - began))
    return search(*args)


@jit_inline
def _second_key(objective, track, ei, ej, ek, params, any_tie):
    """The heap's second key from the offset ``(ei, ej, ek)`` (cells, levels) to the goal: the track
    plus the straight line to the goal, an admissible and consistent estimate of the final track.
    For the distance objective that is f itself, so 0 (the track then decides).  With ``any_tie``
    the lattice distance replaces the straight line: exact in open air, so that every voxel of a
    plateau of equal-cost paths ties on it with the goal, and the deepest-first order then reaches
    the goal along one of them instead of sweeping the plateau."""
    if objective == OBJ_DISTANCE:
        return 0.0
    if any_tie:
        return track + _lattice_distance(abs(ei), abs(ej), abs(ek), params)
    rx, ry, rz = ei * params[P_CELL], ej * params[P_CELL], ek * params[P_DZ]
    return track + math.sqrt(rx * rx + ry * ry + rz * rz)


@jit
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
    search; ``heap`` the open list's rows (:func:`new_heap`).

    The open list is ordered by (f, second key, track, node), f and the second
    key rounded to a grid when pushed.  The second key is the track plus the
    straight-line distance to the goal, an admissible and consistent heuristic
    for the track, so the search is A* on the lexicographic cost (g, track):
    of the paths of equal cost it returns the shortest track (model.md
    "Ties"), and among the many nodes of equal f it expands those on the
    straight line first instead of sweeping the whole plateau.  The rounding
    makes keys that are equal but for rounding equal, and the track then puts
    every tied predecessor of a voxel before it (see :func:`_before`), so that
    among paths equal in (g, track) the parent with the lower index wins
    whatever the search order.

    Any tie (``params[P_ANY_TIE]``, model.md "Any tie"): the second key takes
    the lattice distance and the track orders the open list deepest first.
    The cost found is still the least (the heuristic is consistent, whatever
    breaks its ties), but the path is one of the paths of least cost, not the
    one the tie rule picks: ties are no longer resolved before a voxel closes,
    which is what saves sweeping the plateau of tied paths in open air.

    Returns ``(status, expanded, infeasible_steps, heap, size, heap_peak,
    carry)``; the heap is returned because it may have grown, and ``carry`` is
    the voxel closed but not expanded (the goal found), or -1.
    """
    nx, ny, nz, band = grid
    dense = band.shape[0] == 0
    move_di, move_dj, move_dk, move_len, move_energy = moves
    (
        seg_start,
        seg_wind,
        speed_tab,
        wcost_tab,
        power_tab,
        voxel_scale,
        delta_m,
        flight,
        h_wind,
        field,
        curve,
    ) = wind
    p_kind, p_rotary, p_table_v, p_table_w = curve
    scaled = voxel_scale.shape[0] != 0
    fielded = field.uvw.shape[0] != 0
    airspeed, flight_model, max_climb, max_descent = flight[0], np.int64(flight[1]), flight[2], flight[3]
    objective, kind, strong_wind, param_array, free_kind, lattice = cost
    params = _param_values(param_array)
    label, columns, meta, generation = labels
    size, resume, carry, expanded, infeasible = resume_from
    lambda1, lambda2 = params[P_LAMBDA1], params[P_LAMBDA2]
    any_tie = params[P_ANY_TIE] != 0.0
    # Where _cost_to_go is the bound itself, the push computes it apart (see _tableless_bound), the
    # lattice weighted bound with its one table taken out of its tuple here, once.
    tableless = objective != OBJ_ENERGY and _reads_no_table(kind)
    weighted_duals = objective != OBJ_ENERGY and kind == H_LATTICE_WEIGHTED
    duals = lattice.duals
    nyz = ny * nz
    nmoves = move_di.shape[0]
    nseg = seg_start.shape[0]
    mass = params[P_MASS]
    # Per (segment, move), each segment's row contiguous: the step time of a step that stays in one
    # segment (a division-free lookup in the inner loop; inf = infeasible) and the step's cost: for the
    # weighted objective G (Eq. 6: lambda1*D + lambda2*W1, the wind at the step's start), for the
    # energy objective P x dt + m g x climb (step_energy_j's arithmetic for a step in one segment).
    step_tab = np.empty((nseg, nmoves))
    step_cost = np.empty((nseg, nmoves))
    move_climb = np.empty(nmoves)  # m
    speeds = np.empty(nseg)  # scratch for leg_time
    powers = np.empty(nseg)  # scratch for leg_energy_j
    step_j = 0.0  # a step's energy where the wind varies (J), from leg_energy_j
    for m in range(nmoves):
        move_climb[m] = move_dk[m] * params[P_DZ]
        for s in range(nseg):
            v = speed_tab[m, s]
            step_tab[s, m] = move_len[m] / v if v > 0.0 else math.inf
            if objective == OBJ_ENERGY:
                lift = mass * G_MPS2 * max(move_climb[m], 0.0)
                step_cost[s, m] = lift + power_tab[m, s] * (move_len[m] / v) if v > 0.0 else math.inf
            else:
                step_cost[s, m] = lambda1 * move_energy[m] + lambda2 * wcost_tab[m, s]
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
    cell, dz = params[P_CELL], params[P_DZ]

    col_g, col_t, col_l = columns
    # The key grids, from the search's scale: the heuristic and the straight line from start to goal.
    si, sj, sk = start // nyz, (start // nz) % ny, start % nz
    h0 = _cost_to_go_once(
        objective,
        kind,
        gi - si,
        gj - sj,
        gk - sk,
        0.0,
        params,
        seg_start,
        h_wind,
        strong_wind,
        free_kind,
        lattice,
    )
    rx0, ry0, rz0 = (gi - si) * cell, (gj - sj) * cell, (gk - sk) * dz
    f_grid = _grid(h0 if h0 < math.inf else 1.0)
    s_grid = _grid(math.sqrt(rx0 * rx0 + ry0 * ry0 + rz0 * rz0))
    if not resume:
        at = _stored(band, nz, start)
        label[at, col_g] = 0.0
        label[at, col_t] = 0.0
        label[at, col_l] = 0.0
        meta[at] = (seen << MOVE_BITS) | NO_MOVE
        size = _heap_push(heap, 0, h0, 0.0, 0.0, start, at)  # the start's keys are never compared
    else:
        if (meta[_stored(band, nz, goal)] >> MOVE_BITS) == closed:
            return (
                FOUND,
                expanded,
                infeasible,
                heap,
                size,
                size,
                carry,
            )  # settled for an earlier goal
        # Re-key the open list for the new goal; entries of closed voxels go.
        kept = np.int64(0)  # not the literal 0: numba would compile _sift_down for it too
        for e in range(size):
            node = np.int64(heap[e, 3])
            at = node if dense else np.int64(heap[e, 4])
            if (meta[at] >> MOVE_BITS) == closed:
                continue
            ni, nj, nk = node // nyz, (node // nz) % ny, node % nz
            h = _cost_to_go_once(
                objective,
                kind,
                gi - ni,
                gj - nj,
                gk - nk,
                label[at, col_t],
                params,
                seg_start,
                h_wind,
                strong_wind,
                free_kind,
                lattice,
            )
            track = label[at, col_l]
            second = _second_key(objective, track, gi - ni, gj - nj, gk - nk, params, any_tie)
            f = _snap(label[at, col_g] + h, f_grid)
            _heap_put(heap, kept, f, _snap(second, s_grid), -track if any_tie else track, node, at)
            kept += 1
        size = kept
        for e in range(size // 2 - 1, -1, -1):
            _sift_down(heap, size, e)
    peak = size

    while size > 0 or carry >= 0:
        if carry >= 0:
            node = carry  # the previous goal: closed when found, expanded now
            carry = -1
            at = _stored(band, nz, node)
        else:
            node = np.int64(heap[0, 3])
            at = node if dense else np.int64(heap[0, 4])
            size = _pop(heap, size)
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
        at = np.uint64(at)  # unsigned where it indexes: see _sift
        g0 = label[at, col_g]
        t0 = label[at, col_t]
        l0 = label[at, col_l]
        segment = segment_at(seg_start, t0)
        # Time left in this wind segment: a step that ends before the next
        # change needs no integration across segments.
        window = math.inf if segment == nseg - 1 else seg_start[segment + 1] - t0
        ei0 = gi - i
        ej0 = gj - j
        ek0 = gk - k
        for m in range(nmoves):
            if not interior:
                ni = i + move_di[m]
                nj = j + move_dj[m]
                nk = k + move_dk[m]
                if ni < 0 or ni >= nx or nj < 0 or nj >= ny or nk < 0 or nk >= nz:
                    continue
            if dense:
                nb_at = node + offsets[m]  # the stored index is the flat index
            else:
                nk = k + move_dk[m]
                nc = column + column_steps[m]
                levels = band[nc, 1]
                if nk < (levels & BAND_MASK) or nk >= (levels >> BAND_BITS):
                    continue  # outside the column's band: blocked, and not stored
                nb_at = band[nc, 0] + nk
            nb_at = np.uint64(nb_at)  # unsigned where it indexes: see _sift
            nb_meta = meta[nb_at]
            nb_stamp = nb_meta >> MOVE_BITS
            if nb_meta < 0 or nb_stamp == closed:
                continue  # blocked by the terrain, or already closed
            if fielded and objective == OBJ_ENERGY:  # model.md "The energy objective"
                dt, step_j = leg_energy_j(
                    seg_start,
                    seg_wind,
                    speeds,
                    powers,
                    delta_m[m, 0],
                    delta_m[m, 1],
                    delta_m[m, 2],
                    t0,
                    airspeed,
                    flight_model,
                    max_climb,
                    max_descent,
                    p_kind,
                    p_rotary,
                    p_table_v,
                    p_table_w,
                    mass,
                    1.0,
                    field,
                    i,
                    j,
                    k,
                )
            elif fielded:  # the field's wind at the voxel left, held along the step (model.md "Wind")
                dt = leg_time(
                    seg_start,
                    seg_wind,
                    speeds,
                    delta_m[m, 0],
                    delta_m[m, 1],
                    delta_m[m, 2],
                    t0,
                    airspeed,
                    flight_model,
                    max_climb,
                    max_descent,
                    1.0,
                    field,
                    i,
                    j,
                    k,
                )
            elif scaled and objective == OBJ_ENERGY:
                dt, step_j = leg_energy_j(
                    seg_start,
                    seg_wind,
                    speeds,
                    powers,
                    delta_m[m, 0],
                    delta_m[m, 1],
                    delta_m[m, 2],
                    t0,
                    airspeed,
                    flight_model,
                    max_climb,
                    max_descent,
                    p_kind,
                    p_rotary,
                    p_table_v,
                    p_table_w,
                    mass,
                    voxel_scale[at],
                    field,
                    i,
                    j,
                    k,
                )
            elif scaled:  # the wind of the voxel left, held along the step (model.md "Wind")
                dt = leg_time(
                    seg_start,
                    seg_wind,
                    speeds,
                    delta_m[m, 0],
                    delta_m[m, 1],
                    delta_m[m, 2],
                    t0,
                    airspeed,
                    flight_model,
                    max_climb,
                    max_descent,
                    voxel_scale[at],
                    field,
                    i,
                    j,
                    k,
                )
            else:
                dt = step_tab[segment, m]  # the step's time if the wind holds throughout
                if dt > window:
                    dt = travel_time(seg_start, speed_tab[m], segment, t0, move_len[m])
            if dt == math.inf:
                infeasible += 1  # the wind is too strong for this step
                continue
            t1 = t0 + dt
            l1 = l0 + move_len[m]
            if objective == OBJ_WEIGHTED:
                # G = lambda1*D + lambda2*W1 (Eqs. 5-8), wind at the step's start time.
                g1 = g0 + step_cost[segment, m]
            elif objective == OBJ_TIME:
                g1 = t1
            elif objective == OBJ_DISTANCE:
                g1 = l1
            elif fielded or scaled:
                g1 = g0 + step_j  # P x dt per segment flown in the voxel's wind + m g x climb
            elif step_tab[segment, m] > window:
                # Energy across a wind change: P x dt per segment flown (as travel_time integrates dt).
                g1 = g0 + step_energy_j(
                    seg_start, speed_tab[m], power_tab[m], segment, t0, move_len[m], move_climb[m], mass
                )
            else:
                g1 = g0 + step_cost[segment, m]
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
                    if l1 >= l_old - TRACK_TIE_M:
                        if node >= nb - offsets[nb_meta & MOVE_MASK]:
                            continue
                        # The lower parent index wins a tie in cost and track: a new parent, the
                        # same keys, so the voxel's entry in the open list stands for it.
                        meta[nb_at] = (seen << MOVE_BITS) | m
                        label[nb_at, col_g] = g1
                        label[nb_at, col_t] = t1
                        label[nb_at, col_l] = l1
                        continue
            meta[nb_at] = (seen << MOVE_BITS) | m
            label[nb_at, col_g] = g1  # where columns are shared the values are equal
            label[nb_at, col_t] = t1
            label[nb_at, col_l] = l1
            ei = ei0 - move_di[m]
            ej = ej0 - move_dj[m]
            ek = ek0 - move_dk[m]
            if tableless:
                h = _tableless_bound(kind, ei, ej, ek, params)
            elif weighted_duals:
                h = _lattice_weighted(duals, ei, ej, ek, params)
            else:
                h = _cost_to_go(
                    objective,
                    kind,
                    ei,
                    ej,
                    ek,
                    t1,
                    params,
                    seg_start,
                    h_wind,
                    strong_wind,
                    free_kind,
                    lattice,
                )
            if size == heap.shape[0]:
                heap = grown_heap(heap, size)
            f1 = _snap(g1 + h, f_grid)
            second = _snap(_second_key(objective, l1, ei, ej, ek, params, any_tie), s_grid)
            size = _push(heap, size, f1, second, -l1 if any_tie else l1, nb, nb_at)
            if size > peak:
                peak = size
    return EXHAUSTED, expanded, infeasible, heap, size, peak, -1


@jit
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


@jit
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
    column).  The open list's rows carry the stored index only where it is not
    the node itself (:data:`HEAP_COLUMNS_BANDED`).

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
        self.heap = new_heap(self.INITIAL_HEAP, banded=grid.band.shape[0] != 0)

    def labels(self, objective: int) -> tuple[np.ndarray, tuple[int, int, int]]:
        """The label array for a search and its (g, t, track) columns.

        The weighted and energy objectives need all three.  For ``time`` the cost is the
        arrival time and for ``distance`` the track, so two columns do: a
        16-byte row instead of 24, which matters when the search is bound by
        memory traffic.  Both views share one buffer.
        """
        if objective == OBJ_WEIGHTED or objective == OBJ_ENERGY:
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
        return self._labels.nbytes + self.meta.nbytes + self.grid.band.nbytes + self.heap_bytes
