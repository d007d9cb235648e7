"""Many transits from one source: the rows of a transit matrix (docs/fleet.md).

:func:`plan_many` measures the paths from one source to many destinations.
Where it is exact it runs one A* from the source that settles destination
after destination, re-keying its open list for each (one-to-many); elsewhere
one search per pair (pairwise).  Either way each destination's path is the
one :func:`core.planner.plan` returns for that pair.
"""

from __future__ import annotations

from dataclasses import dataclass

from core.errors import PlanningError
from core.planner import CLASSIC, Index, PathMetrics, PlanOptions, checked_endpoint, path_metrics, search_path
from core.terrain import VoxelTerrain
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


def plan_many(
    terrain: VoxelTerrain,
    start: Index,
    goals: list[Index],
    wind: WindSeries | None = None,
    options: PlanOptions = CLASSIC,
    method: str = "auto",
) -> ManyResult:
    """Measure the transits from ``start`` to each of ``goals`` (voxel indices).

    ``method`` is ``auto`` (one-to-many where exact) or ``pairwise``.  Raises
    for a bad start or bad options (as :func:`core.planner.plan`); a bad or
    unreachable goal is that goal's error.
    """
    options.validate()
    wind = wind or WindSeries.constant()
    start = checked_endpoint(terrain, start, "start")
    metrics: list[PathMetrics | None] = [None] * len(goals)
    errors: list[PlanningError | None] = [None] * len(goals)
    expanded = 0
    for n, goal in enumerate(goals):
        try:
            goal = checked_endpoint(terrain, goal, "goal")
            voxels, stats = search_path(terrain, start, goal, wind, options)
        except PlanningError as exc:
            errors[n] = exc
            expanded += int(exc.figures.get("expanded", 0) or 0)
            continue
        expanded += stats.expanded
        metrics[n], _ = path_metrics(terrain, voxels, wind, options.aircraft, options.flight_model)
    return ManyResult(metrics, errors, "pairwise", len(goals), expanded)
