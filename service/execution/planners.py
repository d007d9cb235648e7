"""What plans run on in a planner process or a job worker: an uploaded terrain, or the service's region.

A :class:`Planner` turns a :class:`~service.execution.tasks.PlanTask` into a
response body, and a matrix row's points into metrics.  :class:`TerrainPlanner`
runs :func:`core.plan` on a terrain held in the process;
:class:`service.region.RegionRuntime` runs the corridor search on the region's
tiles.  Core errors are raised as they are (they pickle): the API maps them
to problems in one place (:func:`service.problems.from_core`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from core import Plan, PlanOptions, WindSeries, plan
from core.corridor import RegionField
from core.geo import Georeference
from core.matrix import ManyResult, plan_many
from core.terrain import Terrain
from service import formatter
from service.lru import LRU
from service.schemas import PlanRequest, WindIn
from service.translate import plan_options, snap, wind_of

Index = tuple[int, int, int]
#: Gridded wind fields a terrain's planner keeps placed on its columns (the region's: decoded).
PLACED_FIELDS = 4
#: A plan's wind as a planner's search takes it: a series (which may carry a field placed on the
#: terrain), or a field over the region, placed on each corridor (:class:`core.corridor.RegionField`).
PlanWind = WindSeries | RegionField


def field_key(wind: WindIn) -> tuple[str, str | None, str]:
    """What a gridded field's placement depends on: its id, the departure and the interpolation."""
    assert wind.wind_id is not None
    return wind.wind_id, None if wind.depart_at is None else wind.depart_at.isoformat(), wind.interpolation


@dataclass(frozen=True)
class PlanBody:
    """A plan's response body (a dict, not yet serialised) and what the search took."""

    body: dict[str, Any]
    elapsed_ms: float
    expanded: int


class Planner:
    """Plans on one terrain-like frame: snapping, the core's search, the response body."""

    #: The terrain (or the region's view of one) that points snap to and bodies are formatted on.
    frame: Terrain
    georef: Georeference | None
    terrain_id: str | None = None

    def search(
        self, start: Index, goal: Index, wind: PlanWind | None, options: PlanOptions, request: PlanRequest
    ) -> tuple[Plan, dict[str, Any]]:
        """The core's plan for ``request`` and the fields it adds to the body (keyword arguments of
        :func:`service.formatter.plan`)."""
        raise NotImplementedError

    def plan_many(
        self,
        start: Index,
        goals: list[Index],
        wind: PlanWind | None,
        options: PlanOptions,
        method: str,
        accuracy: str = "exact",
        path: str = "waypoints",
    ) -> ManyResult:
        """One source to many goals (a matrix row), as :func:`core.matrix.plan_many`."""
        raise NotImplementedError

    def wind_series(self, wind: WindIn | None) -> PlanWind | None:
        """The core's wind of a request's ``wind`` (:func:`service.translate.wind_of`)."""
        raise NotImplementedError

    def plan_body(self, plan_id: str, request: PlanRequest) -> PlanBody:
        """The response body of one plan; raises the core's :class:`~core.PlanningError`."""
        start, start_m = snap(self.frame, self.georef, request.start, "start")
        goal, goal_m = snap(self.frame, self.georef, request.goal, "goal")
        wind = self.wind_series(request.wind)
        result, extra = self.search(start, goal, wind, plan_options(request), request)
        body = formatter.plan(
            result,
            plan_id=plan_id,
            terrain_id=self.terrain_id,
            terrain=self.frame,
            path=request.path,
            requested_start_m=start_m,
            requested_goal_m=goal_m,
            georef=self.georef,
            wind_planned=formatter.planned_wind(request.wind, wind),
            **extra,
        )
        return PlanBody(body, result.search.elapsed_ms, result.search.expanded)


class TerrainPlanner(Planner):
    """An uploaded terrain held in this process."""

    def __init__(self, terrain: Terrain, terrain_id: str, georef: Georeference | None) -> None:
        self.frame, self.terrain_id, self.georef = terrain, terrain_id, georef

        #: Gridded fields placed on this terrain, by (wind id, departure, interpolation): a field is
        #: placed on the columns once per terrain, not once per plan.
        self._placed: LRU[tuple[str, str | None, str], WindSeries] = LRU(PLACED_FIELDS)

    def wind_series(self, wind: WindIn | None) -> WindSeries | None:
        if wind is None or wind.wind_id is None:
            return wind_of(wind)
        key = field_key(wind)
        series = self._placed.get(key)
        if series is None:
            series = wind_of(wind, self.frame, self.georef)
            if series is not None:
                self._placed[key] = series
        return series

    def search(
        self, start: Index, goal: Index, wind: PlanWind | None, options: PlanOptions, request: PlanRequest
    ) -> tuple[Plan, dict[str, Any]]:
        assert not isinstance(wind, RegionField)  # wind_series places a field on the terrain
        result = plan(
            self.frame,
            start,
            goal,
            wind,
            options,
            compare_classic=request.compare_classic,
            keep_all_voxels=request.path == "voxels",
        )
        return result, {}

    def plan_many(
        self,
        start: Index,
        goals: list[Index],
        wind: PlanWind | None,
        options: PlanOptions,
        method: str,
        accuracy: str = "exact",
        path: str = "waypoints",
    ) -> ManyResult:
        assert not isinstance(wind, RegionField)
        return plan_many(self.frame, start, goals, wind, options, method=method, accuracy=accuracy, path=path)
