"""The move-count linear programme of the lattice time bound across wind changes (model.md "The
lattice time bound": "From the start").

The lattice time bound takes, from a voxel reached before the last wind change, the most of
``y·R - Σ_s T_s ρ_s(y)`` over the vertices ``y`` of the last segment's dual polyhedron, where the
exact least time of a lattice path in free space is the most of it over the whole polyhedron (its
earlier segments' rates ``ρ_s`` are convex in ``y``, so the most may lie on an edge or a face).
:func:`start_dual` solves that programme once, for the search's start: its ``y`` is one more row of
the bound's table, exact at the start and tight along the first part of the path, where the
vertices alone leave the search a band of voxels to expand before the change.

The programme is small (three rows for the offset and one per earlier wind segment, a column per
move and segment) and solved once per search, so it is solved here, by the simplex method on a
dense tableau, rather than by a general solver whose set-up alone takes longer than the searches it
serves.  Nothing rests on the solver being right: the ``y`` it returns is checked against the
polyhedron (scaled onto it where rounding put it out), and every ``y`` in the polyhedron gives an
admissible and consistent bound.
"""

from __future__ import annotations

import numpy as np

#: The fewest steps (the offset's largest component, in voxels) of a transit whose search takes the
#: start row: the programme costs 0.1-0.2 ms, as much as a search of a few hundred voxels.
START_DUAL_MIN_STEPS = 32

#: The most earlier wind segments :func:`start_dual` takes: a wind of many segments (a long linear
#: one) has a programme of as many rows, and the vertices alone serve it.
START_DUAL_MAX_SEGMENTS = 16


def _pivot(tableau: np.ndarray, basis: np.ndarray, row: int, col: int) -> None:
    pivot_row = tableau[row] / tableau[row, col]
    tableau -= np.outer(tableau[:, col], pivot_row)
    tableau[row] = pivot_row
    basis[row] = col


#: Pivots by the most negative reduced cost before :func:`_optimise` falls back to Bland's rule.
DANTZIG_PIVOTS = 64


def _optimise(tableau: np.ndarray, basis: np.ndarray, entering: int, tol: float) -> bool:
    """Pivot until no reduced cost of the first ``entering`` columns is negative: the column of
    the most negative enters, then after :data:`DANTZIG_PIVOTS` pivots the first such column
    (Bland's rule, with the first row of least ratio leaving, under which no basis repeats).  False
    where the programme is unbounded or the pivots run out."""
    m = tableau.shape[0] - 1
    for pivots in range(DANTZIG_PIVOTS + 50 * (tableau.shape[1] + m)):
        costs = tableau[m, :entering]
        if pivots < DANTZIG_PIVOTS:
            col = int(np.argmin(costs))
            if costs[col] >= -tol:
                return True
        else:
            candidates = np.nonzero(costs < -tol)[0]
            if len(candidates) == 0:
                return True
            col = int(candidates[0])
        column = tableau[:m, col]
        rows = np.nonzero(column > tol)[0]
        if len(rows) == 0:
            return False
        ratios = tableau[rows, -1] / column[rows]
        least = ratios.min()
        tied = rows[ratios <= least + tol * max(1.0, abs(least))]
        _pivot(tableau, basis, int(tied[np.argmin(basis[tied])]), col)
    return False


def least_cost_dual(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[float, np.ndarray] | None:
    """``(min c·x, y)`` of the linear programme ``min c·x`` subject to ``a x = b``, ``x >= 0``
    (``a`` of shape ``(m, n)``), with ``y`` (``(m,)``) its dual at the optimal basis (``y·a[:, j] <=
    c[j]`` for every column, to rounding); ``None`` where it has no feasible point or is unbounded.
    Two phases: the first drives artificial variables out, the second minimises ``c·x``."""
    m, n = a.shape
    flip = np.where(b < 0.0, -1.0, 1.0)
    tableau = np.zeros((m + 1, n + m + 1))
    tableau[:m, :n] = a * flip[:, None]
    tableau[:m, n : n + m] = np.eye(m)
    tableau[:m, -1] = b * flip
    basis = np.arange(n, n + m)
    tol = 1e-12 * max(1.0, float(np.abs(tableau).max()))
    # The last row holds the reduced costs and, in its last entry, minus the objective's value.
    tableau[m, n : n + m] = 1.0
    tableau[m] -= tableau[:m].sum(axis=0)
    if not _optimise(tableau, basis, n + m, tol) or -tableau[m, -1] > 1e-9 * max(1.0, float(np.abs(b).max())):
        return None
    for row in range(m):  # an artificial left in the basis at 0: swapped for a column of its row
        if basis[row] >= n:
            cols = np.nonzero(np.abs(tableau[row, :n]) > tol)[0]
            if len(cols):
                _pivot(tableau, basis, row, int(cols[0]))
    tableau[m] = 0.0
    tableau[m, :n] = c
    for row in range(m):
        if basis[row] < n:
            tableau[m] -= tableau[m, basis[row]] * tableau[row]
    if not _optimise(tableau, basis, n, tol):
        return None
    # An artificial column is e_i with cost 0: its reduced cost is -y_i of the flipped rows.
    return -float(tableau[m, -1]), -tableau[m, n : n + m] * flip


def start_dual(
    delta_m: np.ndarray, step_s: np.ndarray, seg_start: np.ndarray, offset_m: np.ndarray, t0_s: float = 0.0
) -> np.ndarray | None:
    """The ``y`` (s/m, ``(3,)``) of the least time of a lattice path in free space over
    ``offset_m`` (m) leaving at ``t0_s`` (s), its moves ``delta_m`` (``(nmoves, 3)`` m) taking
    ``step_s`` (``(nmoves, nseg)`` s, ``inf``: infeasible) in each wind segment of ``seg_start``
    (s): the programme ``min Σ_q n_q τ_q`` over the last segment's move counts, subject to all moves
    covering the offset and the moves of each earlier segment taking at most what is left of it.
    ``None`` where the wind has one segment, more than :data:`START_DUAL_MAX_SEGMENTS` earlier ones
    from ``t0_s``, or no lattice path reaches the offset in that relaxation.

    Its value is ``Σ_s T_s`` plus the least time after the last change, for a path that reaches the
    goal after it; the ``y`` of its dual lies in the last segment's polyhedron (``y·d_q <= τ_q``),
    where the kernel's rates and sums make it a row of the bound like a vertex
    (:func:`core.planner.lattice_time_tables`)."""
    nseg = len(seg_start)
    first = int(np.searchsorted(seg_start, t0_s, side="right")) - 1
    earlier = list(range(max(first, 0), nseg - 1))
    if not earlier or len(earlier) > START_DUAL_MAX_SEGMENTS:
        return None
    rows = 3 + len(earlier)
    blocks = []  # (columns, costs) of the last segment's moves, then each earlier segment's and its idle time
    last = np.isfinite(step_s[:, -1])
    blocks.append((np.vstack([delta_m[last].T, np.zeros((len(earlier), last.sum()))]), step_s[last, -1]))
    for e, s in enumerate(earlier):
        flown = np.isfinite(step_s[:, s])
        block = np.zeros((rows, flown.sum() + 1))
        block[:3, :-1] = delta_m[flown].T
        block[3 + e, :-1] = step_s[flown, s]
        block[3 + e, -1] = 1.0  # time left unflown: the rate's floor at 0
        blocks.append((block, np.zeros(flown.sum() + 1)))
    left = [seg_start[s + 1] - max(t0_s, seg_start[s]) for s in earlier]
    solved = least_cost_dual(
        np.hstack([block for block, _ in blocks]),
        np.concatenate([np.asarray(offset_m, dtype=np.float64), left]),
        np.concatenate([cost for _, cost in blocks]),
    )
    return None if solved is None else solved[1][:3]
