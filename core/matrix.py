"""Many transits from one source: the rows of a transit matrix (docs/fleet.md).

:func:`plan_many` measures the paths from one source to many destinations.
Where it is exact it runs one A* from the source that settles destination
after destination, re-keying its open list for each (one-to-many); elsewhere
one search per pair (pairwise).  Either way each destination's path is the
one :func:`core.planner.plan` returns for that pair.  The ``bounded`` accuracy
gives up that last point for speed: each pair's search may return any path of
least time, and the cell carries a proven lower bound beside the time of the
path flown (docs/fleet.md "Bounded accuracy").  ``path="legs"`` measures each cell on
the straight legs the single plan flies instead of its lattice path
(:func:`core.planner.plan_legs`), as a single plan with ``path: legs`` reports.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import SupportsInt, cast

import numpy as np

from core import kernel
from core.errors import InvalidRequest, PlanningError
from core.neighborhoods import main_axis
from core.planner import (
    CLASSIC,
    Index,
    PathMetrics,
    PlanOptions,
    airspeed_choices,
    airspeed_figure,
    at_airspeed,
    checked_endpoint,
    path_metrics,
    plan_legs,
    prepare_search,
    search_path,
    searching,
)
from core.terrain import Terrain
from core.wind import WindSeries


@dataclass(frozen=True)
class ManyResult:
    """Per destination, in the order given: the path's metrics or the error a single plan would raise.

    ``method`` is ``one_to_many`` or ``pairwise``; ``searches`` counts kernel
    searches and ``expanded`` their expansions.
    """

    metrics: list[PathMetrics | None]
    errors: list[PlanningError | None]
    method: str
    searches: int
    expanded: int
    #: ``bounded`` accuracy only: per destination a proven lower bound (s) of the least flight time,
    #: at most the flight time of the path measured (its upper bound); None where there is no path.
    time_lower_s: list[float | None] | None = None
    #: With a choice of airspeeds: per destination the airspeed its cell is measured at (m/s, the
    #: single plan's best), None where there is no path.
    airspeed_mps: list[float | None] | None = None


#: The matrix accuracies: ``exact``, every cell the single plan's; ``bounded``, every cell the time of
#: a path of least time (not always the single plan's among equal ones) with a proven lower bound.
ACCURACIES = ("exact", "bounded")

#: What a cell measures: ``waypoints``, the lattice path; ``legs``, the straight legs flown instead.
PATHS = ("waypoints", "legs")

#: The bounded cells' lower bound is the time found times (1 - this).  A* with a consistent heuristic
#: closes the goal at the least cost but for two roundings (model.md "Ties"): the heap keys' grid,
#: 2**-34 of the search's scale, and the tie tolerance of a relaxation, 1e-12 of the cost per step;
#: 1e-8 covers both for paths of up to 10,000 steps.
BOUND_RTOL = 1e-8


def one_to_many_exact(options: PlanOptions) -> bool:
    """Whether one search from a source gives every destination the single plan's path.

    It does where the single search is exact, which needs a consistent
    heuristic: the time, distance and energy objectives, and the weighted one with the
    admissible heuristic (the paper's equals it for λ1 = 1).  The paper's
    heuristic with λ1 < 1 overestimates, so its path depends on the search order.
    """
    if options.objective != "weighted":
        return True
    return options.heuristic == "admissible" or options.lambda1 == 1.0


def plan_many(
    terrain: Terrain,
    start: Index,
    goals: list[Index],
    wind: WindSeries | None = None,
    options: PlanOptions = CLASSIC,
    method: str = "auto",
    searched: Callable[[], None] | None = None,
    accuracy: str = "exact",
    path: str = "waypoints",
) -> ManyResult:
    """Measure the transits from ``start`` to each of ``goals`` (voxel indices).

    ``method`` is ``auto`` (one-to-many where :func:`one_to_many_exact` and
    :func:`feasibility_is_fixed`) or ``pairwise``.  Raises for a bad start or bad options (as
    :func:`core.planner.plan`); a bad or unreachable goal is that goal's error.
    ``searched``, if given, is called as each search ends (a pairwise search,
    or a one-to-many tree), while the terrain's workspace still holds the
    voxels it closed (:func:`core.planner.closed_voxels`).

    ``accuracy`` is ``exact`` (every cell the single plan's) or ``bounded`` (the time objective only:
    one search per pair that may return any path of least time, far fewer expansions in open air;
    ``time_lower_s`` then holds each cell's proven lower bound, see :data:`BOUND_RTOL`).

    ``path`` is ``waypoints`` (each cell the lattice path's metrics) or ``legs`` (the metrics of the
    straight legs :func:`core.planner.plan` returns for that pair, ``Plan.legs.metrics``; exact
    accuracy only: the bounded path is not always the single plan's, nor then its legs).

    With a choice of airspeeds (``options.aircraft.airspeed_choices_mps``) every cell is the single
    plan's at its best airspeed (:func:`core.planner.plan_best_airspeed`): the row is measured at
    each airspeed, each cell keeps the one whose legs rank first (:func:`core.planner.airspeed_figure`),
    and ``ManyResult.airspeed_mps`` says which (exact accuracy only: the choice is made on legs).
    """
    if method not in ("auto", "pairwise"):
        raise InvalidRequest(f"method must be auto or pairwise, got {method!r}", field="method")
    if accuracy not in ACCURACIES:
        raise InvalidRequest(f"accuracy must be one of {ACCURACIES}, got {accuracy!r}", field="accuracy")
    if accuracy == "bounded" and options.objective != "time":
        raise InvalidRequest(
            f"accuracy bounded bounds the flight time: it needs objective time, got {options.objective!r}",
            field="accuracy",
        )
    if path not in PATHS:
        raise InvalidRequest(f"path must be one of {PATHS}, got {path!r}", field="path")
    if path == "legs" and accuracy == "bounded":
        raise InvalidRequest(
            "path legs measures the single plan's legs: it needs accuracy exact, got 'bounded'", field="path"
        )
    if options.aircraft.airspeed_choices_mps and accuracy == "bounded":
        raise InvalidRequest(
            "several airspeeds are chosen between on the single plans' legs: they need accuracy exact, "
            "got 'bounded'",
            field="airspeed_mps",
        )
    options.validate()
    wind = wind or WindSeries.constant()
    start = checked_endpoint(terrain, start, "start")
    if options.aircraft.airspeed_choices_mps:
        return _at_best_airspeeds(terrain, start, goals, wind, options, method, searched, path)
    row = _searched_row(terrain, start, goals, wind, options, method, searched, accuracy, legs=path == "legs")
    return row.result(row.legs_metrics(terrain, start, wind, options) if path == "legs" else row.metrics)


def _searched_row(
    terrain: Terrain,
    start: Index,
    goals: list[Index],
    wind: WindSeries,
    options: PlanOptions,
    method: str,
    searched: Callable[[], None] | None,
    accuracy: str,
    legs: bool,
) -> _Row:
    """The searches of :func:`plan_many` from the checked ``start`` at one airspeed: each goal's
    lattice path measured (and with ``legs`` kept for :meth:`_Row.legs_metrics`), or its error."""
    row = _Row(len(goals), searched, legs=legs)
    valid: list[tuple[int, Index]] = []
    for n, goal in enumerate(goals):
        try:
            valid.append((n, checked_endpoint(terrain, goal, "goal")))
        except PlanningError as exc:
            row.errors[n] = exc
    if accuracy == "bounded":
        row.time_lower_s = [None] * len(goals)
        for n, goal in valid:
            row.bounded(terrain, start, n, goal, wind, options)
        return row
    if method == "pairwise" or not one_to_many_exact(options):
        for n, goal in valid:
            row.pairwise(terrain, start, n, goal, wind, options)
        return row
    # forward17's moves depend on the main axis toward the goal: one search per axis.
    groups: dict[tuple | None, list[tuple[int, Index]]] = {}
    for n, goal in valid:
        axis = main_axis(start, goal) if options.neighborhood == "forward17" else None
        groups.setdefault(axis, []).append((n, goal))
    searched_many = [_one_to_many(terrain, start, group, wind, options, row) for group in groups.values()]
    row.method = "one_to_many" if any(searched_many) else "pairwise"
    return row


def _at_best_airspeeds(
    terrain: Terrain,
    start: Index,
    goals: list[Index],
    wind: WindSeries,
    options: PlanOptions,
    method: str,
    searched: Callable[[], None] | None,
    path: str,
) -> ManyResult:
    """:func:`plan_many` with a choice of airspeeds: the row at each airspeed, in the order
    :func:`core.planner.plan_best_airspeed` plans them, each cell keeping the airspeed whose legs
    rank first and measured as ``path`` says; a cell with no path at any airspeed has the first
    airspeed's error, as the single plan raises it.  ``method`` is ``one_to_many`` where any
    airspeed's row ran so; ``searches`` and ``expanded`` count every airspeed's."""
    n = len(goals)
    ranks = [(math.inf, math.inf)] * n
    metrics: list[PathMetrics | None] = [None] * n
    chosen: list[float | None] = [None] * n
    first_errors: list[PlanningError | None] = [None] * n
    searches = expanded = 0
    methods = set()
    for v in airspeed_choices(options.aircraft):
        single = at_airspeed(options, v)
        row = _searched_row(terrain, start, goals, wind, single, method, searched, "exact", legs=True)
        flown = row.legs_metrics(terrain, start, wind, single)
        searches, expanded = searches + row.searches, expanded + row.expanded
        methods.add(row.method)
        for k, (cell, error) in enumerate(zip(flown, row.errors, strict=True)):
            if cell is None:
                first_errors[k] = first_errors[k] or error
                continue
            rank = (airspeed_figure(cell, options.aircraft), v)  # ties to the lower airspeed
            if rank < ranks[k]:
                ranks[k], chosen[k] = rank, v
                metrics[k] = cell if path == "legs" else row.metrics[k]
    errors = [None if v is not None else error for v, error in zip(chosen, first_errors, strict=True)]
    ran = "one_to_many" if "one_to_many" in methods else "pairwise"
    return ManyResult(metrics, errors, ran, searches, expanded, airspeed_mps=chosen)


class _Row:
    """The results of one source, filled in destination by destination."""

    def __init__(self, n: int, searched: Callable[[], None] | None = None, legs: bool = False) -> None:
        self.metrics: list[PathMetrics | None] = [None] * n
        #: With ``legs``, each destination's lattice path, for :meth:`done` to shorten once the
        #: searches are over (the energy objective's legs search the terrain themselves).
        self.paths: dict[int, np.ndarray] | None = {} if legs else None
        self.errors: list[PlanningError | None] = [None] * n
        self.searches = 0
        self.expanded = 0
        self.searched = searched
        self.time_lower_s: list[float | None] | None = None
        #: ``one_to_many`` once a one-to-many search has served the row.
        self.method = "pairwise"

    def search_ended(self) -> None:
        if self.searched is not None:
            self.searched()

    def measure(self, terrain: Terrain, n: int, voxels, wind: WindSeries, options: PlanOptions) -> None:
        if self.paths is not None:
            self.paths[n] = np.array(voxels)  # a copy: the workspace's next search reuses its buffers
        self.metrics[n], _ = path_metrics(terrain, voxels, wind, options.aircraft, options.flight_model)

    def pairwise(self, terrain, start, n, goal, wind, options) -> None:
        self.searches += 1
        try:
            voxels, stats = search_path(terrain, start, goal, wind, options)
        except PlanningError as exc:
            self.errors[n] = exc
            # A search error's "expanded" figure is an int where it is raised (core.planner).
            self.expanded += int(cast(SupportsInt, exc.figures.get("expanded", 0) or 0))
            self.search_ended()
            return
        self.search_ended()
        self.expanded += stats.expanded
        self.measure(terrain, n, voxels, wind, options)

    def bounded(self, terrain, start, n, goal, wind, options) -> None:
        """One search that may return any path of least time; the cell gets its lower bound too."""
        self.searches += 1
        prep = prepare_search(terrain, start, goal, wind, options, any_tie=True)
        with searching(terrain) as ws:
            flat_goal = prep.flat(goal)
            began = time.perf_counter()
            status, expanded, infeasible, ws.heap, _peak = kernel.astar(
                ws.grid,
                prep.flat(start),
                flat_goal,
                prep.kernel_moves,
                prep.wind_tables,
                prep.cost,
                prep.labels(ws, ws.next_generation()),
                ws.heap,
                prep.max_expansions,
                prep.deadline(began),
            )
            self.expanded += int(expanded)
            if status != kernel.FOUND:
                try:
                    prep.raise_for(status, expanded, infeasible, (time.perf_counter() - began) * 1000.0)
                except PlanningError as exc:
                    self.errors[n] = exc
                self.search_ended()
                return
            label, columns = ws.labels(prep.objective)
            found_s = float(label[_stored_index(ws.grid, flat_goal), columns[0]])
            self.measure(terrain, n, prep.path(ws, flat_goal), wind, options)
            self.search_ended()
        upper = self.metrics[n]
        assert upper is not None and self.time_lower_s is not None
        self.time_lower_s[n] = min(found_s, upper.flight_time_s) * (1.0 - BOUND_RTOL)

    def legs_metrics(
        self, terrain: Terrain, start: Index, wind: WindSeries, options: PlanOptions
    ) -> list[PathMetrics | None]:
        """Each destination's metrics measured on the single plan's straight legs (the row must
        keep its paths: ``legs``); None where it has no path."""
        assert self.paths is not None
        flown = list(self.metrics)
        for n, voxels in self.paths.items():
            goal = cast(Index, tuple(int(v) for v in voxels[-1]))
            flown[n] = plan_legs(terrain, start, goal, voxels, wind, options).metrics
        return flown

    def result(self, metrics: list[PathMetrics | None]) -> ManyResult:
        """The row's result, each destination measured as ``metrics``."""
        return ManyResult(metrics, self.errors, self.method, self.searches, self.expanded, self.time_lower_s)


def _stored_index(grid: kernel.Grid, flat: int) -> int:
    """Where the workspace stores voxel ``flat`` (the :class:`core.kernel.Grid` layout): the flat index
    itself in a dense grid, its column's base plus its level in a banded one."""
    if grid.band.shape[0] == 0:
        return flat
    return int(grid.band[flat // grid.nz, 0]) + flat % grid.nz


def feasibility_is_fixed(ground_speed_mps: np.ndarray) -> bool:
    """Whether every move is feasible in every wind segment or in none (model.md "When it is exact").

    ``ground_speed_mps`` is the search's ``(nmoves, nseg)`` table (m/s, 0 = infeasible).  Only then is
    the network FIFO, so that a voxel's earliest arrival is the one label worth keeping and every
    search closes each voxel with the same label whatever goal it aims at.  Where a spell of wind rules
    some move out, the time bounds can fall as a voxel is reached later (Zermelo's under a wind faster
    than the airspeed: an early arrival is blown further off), a search aiming at one goal can close a
    voxel on a later arrival than the single plan to it finds, and the destinations after it inherit
    that label; such rows run one search per pair.
    """
    feasible = ground_speed_mps > 0.0
    return bool(np.all(feasible == feasible[:, :1]))


#: Going on toward the next goal re-keys the whole open list, one random access into the labels per
#: entry (about a tenth of an expansion's cost).  Where the open list holds more than this many entries
#: per expansion each settled goal has needed, a fresh search is cheaper: where the heuristic is nearly
#: exact (the classic A* in open air) the searches are thin corridors with wide frontiers.
RESUME_OPEN_PER_EXPANSION = 10.0


def _one_to_many(
    terrain: Terrain,
    start: Index,
    group: list[tuple[int, Index]],
    wind: WindSeries,
    options: PlanOptions,
    row: _Row,
) -> bool:
    """Searches from ``start`` settling the goals of ``group`` in turn (all on one main axis); returns
    whether it did, rather than one search per pair where the wind rules a move out for a while only
    (:func:`feasibility_is_fixed`).

    The nearest goal (straight line) comes first, so that the voxels settled
    for it lie on the way to the next.  A search goes on toward the next goal
    while that is cheaper than starting afresh (:data:`RESUME_OPEN_PER_EXPANSION`).
    A search tree has a single plan's expansion budget in all (so it never
    finds what the single plan would not), and each goal's part of it a single
    plan's deadline; a goal it cannot reach within these, and those after it,
    get single searches, each with the same budget.
    """
    prep = prepare_search(terrain, start, group[0][1], wind, options)
    if not feasibility_is_fixed(prep.wind_tables.speed):
        for n, goal in group:
            row.pairwise(terrain, start, n, goal, wind, options)
        return False
    with searching(terrain) as ws:
        p = terrain.params
        scale = np.array([p.cell_m, p.cell_m, p.dz_m])
        order = sorted(
            group,
            key=lambda item: (
                float(np.linalg.norm((np.subtract(item[1], start)) * scale)),
                prep.flat(item[1]),
            ),
        )
        resume, settled, size, expanded = False, 0, 0, 0
        generation, carry, infeasible, began = 0, -1, 0, 0.0
        for position, (n, goal) in enumerate(order):
            if resume and size > RESUME_OPEN_PER_EXPANSION * expanded / settled:
                row.expanded += int(expanded)
                row.search_ended()
                resume = False
            if not resume:
                generation = ws.next_generation()
                size, carry, expanded, infeasible, settled = 0, -1, 0, 0, 0  # a fresh tree
                began = time.perf_counter()
                row.searches += 1
            flat_goal = prep.flat(goal)
            status, expanded, infeasible, ws.heap, size, _peak, carry = kernel.run_search(
                ws.grid,
                prep.flat(start),
                flat_goal,
                prep.kernel_moves,
                prep.wind_tables,
                prep.cost,
                prep.labels(ws, generation),
                ws.heap,
                kernel.Resume(size, resume, carry, expanded, infeasible),
                prep.max_expansions,  # for the whole tree: never more than the single plan gets
                prep.deadline(time.perf_counter()),  # per goal, as its single plan
            )
            resume, settled = True, settled + 1
            if status == kernel.FOUND:
                row.measure(terrain, n, prep.path(ws, flat_goal), wind, options)
                continue
            if status == kernel.EXHAUSTED:
                try:  # every voxel the source reaches is settled: this goal is not among them
                    prep.raise_for(status, expanded, infeasible, (time.perf_counter() - began) * 1000.0)
                except PlanningError as exc:
                    row.errors[n] = exc
                continue
            # Out of budget: the paths found so far stand; the rest get searches of their own.
            row.expanded += int(expanded)
            row.search_ended()
            for m, other in order[position:]:
                row.pairwise(terrain, start, m, other, wind, options)
            return True
        row.expanded += int(expanded)
        row.search_ended()
    return True
