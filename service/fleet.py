"""Batches and matrices: requests become typed units (:mod:`service.execution.tasks`), run now or as a job."""

from __future__ import annotations

import functools
import time
from typing import Any

from pydantic import ValidationError

from core.planner import airspeed_choices
from service.auth import ANYONE, Caller
from service.errors import ApiError, too_large, validation_problem
from service.execution.local import run_units
from service.execution.runner import assemble
from service.execution.tasks import BatchItemUnit, MatrixRowUnit
from service.planning import PlanService
from service.schemas import BatchRequest, MatrixRequest, PlanRequest, SearchFields
from service.settings import Settings
from service.terrains import TerrainService
from service.translate import aircraft_of


class FleetService:
    """Turns batch and matrix requests into units and runs them.

    Synchronous calls run the units on the in-process pool, at most one per
    worker at a time; ``"async": true`` hands them to the job service.
    """

    def __init__(self, plans: PlanService, terrains: TerrainService, pool, jobs, settings: Settings) -> None:
        self._plans, self._terrains, self._pool = plans, terrains, pool
        self._jobs, self._settings = jobs, settings

    async def _require_terrain(self, terrain_id: str | None, caller: Caller) -> None:
        """404 if the terrain is unknown; without one, 422 unless the service has a region."""
        if terrain_id is None:
            self._plans.require_region()
        else:
            await self._terrains.acquire(terrain_id, caller)

    async def _run(
        self, terrain_id: str | None, work: list[BatchItemUnit] | list[MatrixRowUnit], caller: Caller
    ) -> list[dict[str, Any]]:
        keep = functools.partial(self._plans.keep, tenant=caller.tenant)
        rows = await run_units(self._pool, self._terrains, keep, terrain_id, work)
        # Nothing cancels these units, so every slot holds its unit's result.
        done = [r for r in rows if r is not None]
        if len(done) != len(rows):
            raise RuntimeError(f"{len(rows) - len(done)} of {len(rows)} units returned no result")
        return done

    # ------------------------------------------------------------------------------------- batch

    def batch_units(self, req: BatchRequest) -> list[BatchItemUnit]:
        """One unit per item; an item that is not a valid plan request carries its problem instead."""
        s = self._settings
        limit, setting = (
            (s.job_max_items, "DOWNWIND_JOB_MAX_ITEMS")
            if req.run_async
            else (s.batch_max_items, "DOWNWIND_BATCH_MAX_ITEMS")
        )
        if len(req.items) > limit:
            raise too_large("this batch has", len(req.items), "items", limit, setting)
        seen: dict[str, int] = {}
        for n, item in enumerate(req.items):
            if item.id in seen:
                raise ApiError(
                    "invalid_request",
                    f"items {seen[item.id]} and {n} share the id {item.id!r}: ids must be unique",
                    errors=[{"loc": ["body", "items", n, "id"], "msg": "duplicate id"}],
                )
            seen[item.id] = n
        defaults = req.defaults.model_dump(exclude_unset=True)
        out = []
        for n, item in enumerate(req.items):
            body = {**defaults, **(item.model_extra or {}), "terrain_id": req.terrain_id}
            unit = BatchItemUnit(index=n, item_id=item.id, detail=req.detail)
            try:
                task = self._plans.task(PlanRequest.model_validate(body))
            except ValidationError as exc:
                problem = validation_problem(exc, ("body", "items", n)).body()
                out.append(unit.model_copy(update={"problem": problem}))
                continue
            except ApiError as exc:  # e.g. a wind with too many samples
                out.append(unit.model_copy(update={"problem": exc.body()}))
                continue
            out.append(unit.model_copy(update={"task": task}))
        return out

    async def batch(self, req: BatchRequest, caller: Caller = ANYONE) -> tuple[int, dict[str, Any]]:
        """``(200, results)``, or ``(202, job)`` for an async batch."""
        await self._require_terrain(
            req.terrain_id, caller
        )  # 404 for the whole batch if the terrain is unknown
        work = [
            unit
            if unit.task is None
            else unit.model_copy(
                update={
                    "task": unit.task.model_copy(
                        update={"request": await self._plans.winds.resolve(unit.task.request, caller)}
                    )
                }
            )
            for unit in self.batch_units(req)
        ]
        context: dict[str, Any] = {"terrain_id": req.terrain_id, "tenant": caller.tenant}
        if req.run_async:
            return 202, await self._jobs.submit("batch", context, work)
        results = await self._run(req.terrain_id, work, caller)
        return 200, assemble("batch", context, results)

    # ------------------------------------------------------------------------------------ matrix

    def matrix_units(self, req: MatrixRequest) -> list[MatrixRowUnit]:
        """One unit per source row."""
        if req.points is not None and (req.sources is not None or req.destinations is not None):
            raise ApiError(
                "invalid_request",
                "give either points, or sources and destinations, not both",
                errors=[{"loc": ["body", "points"], "msg": "points excludes sources/destinations"}],
            )
        if req.points is not None:
            sources = destinations = req.points
        elif req.sources is not None and req.destinations is not None:
            sources, destinations = req.sources, req.destinations
        else:
            raise ApiError(
                "invalid_request",
                "a matrix needs points, or both sources and destinations",
                errors=[{"loc": ["body", "points"], "msg": "field required"}],
            )
        if req.terrain_id is None and req.path == "legs":
            # A region's rows run on corridors, each a frame of its own (docs/fleet.md "Regions").
            raise ApiError(
                "invalid_request",
                "path legs is for uploaded terrains; a region's matrix measures the waypoints",
                errors=[{"loc": ["body", "path"], "msg": "legs needs a terrain_id"}],
            )
        # A choice of airspeeds is made on each pair's legs (docs/fleet.md): the aircraft as the rows plan it.
        aircraft = aircraft_of(req.aircraft.model_dump())
        if aircraft.airspeed_choices_mps and req.terrain_id is None:
            # A region's matrix does not measure the single plans' legs.
            raise ApiError(
                "invalid_request",
                "a region's matrix plans at one airspeed: give aircraft.airspeed_mps as a number",
                errors=[{"loc": ["body", "aircraft", "airspeed_mps"], "msg": "one airspeed on a region"}],
            )
        if aircraft.airspeed_choices_mps and req.accuracy == "bounded":
            raise ApiError(
                "invalid_request",
                "several airspeeds are chosen between on the single plans' legs: they need accuracy exact",
                errors=[{"loc": ["body", "accuracy"], "msg": "several airspeeds need accuracy exact"}],
            )
        airspeeds = max(1, len(airspeed_choices(aircraft)))
        s = self._settings
        limit, setting = (
            (s.job_max_pairs, "DOWNWIND_JOB_MAX_PAIRS")
            if req.run_async
            else (s.matrix_max_pairs, "DOWNWIND_MATRIX_MAX_PAIRS")
        )
        # A choice of airspeeds plans every pair at each (docs/fleet.md "Limits").
        pairs = len(sources) * len(destinations) * airspeeds
        if pairs > limit:
            at = f" at {airspeeds} airspeeds" if airspeeds > 1 else ""
            raise too_large(
                f"this matrix ({len(sources)} sources x {len(destinations)} destinations{at}) has",
                pairs,
                "pairs",
                limit,
                setting,
            )
        search = self._plans.with_caps(
            SearchFields(**{f: getattr(req, f) for f in SearchFields.model_fields})
        )
        return [
            MatrixRowUnit(
                row=row,
                source=p,
                destinations=list(destinations),
                search=search,
                method=req.method,
                accuracy=req.accuracy,
                path=req.path,
            )
            for row, p in enumerate(sources)
        ]

    async def matrix(self, req: MatrixRequest, caller: Caller = ANYONE) -> tuple[int, dict[str, Any]]:
        """``(200, matrix)``, or ``(202, job)`` for an async matrix."""
        await self._require_terrain(req.terrain_id, caller)
        units = self.matrix_units(req)
        search = await self._plans.winds.resolve(units[0].search, caller) if units else None
        work = [unit.model_copy(update={"search": search}) for unit in units]
        context: dict[str, Any] = {"terrain_id": req.terrain_id, "tenant": caller.tenant}
        if req.run_async:
            return 202, await self._jobs.submit("matrix", context, work)
        began = time.perf_counter()
        rows = await self._run(req.terrain_id, work, caller)
        context["elapsed_ms"] = (time.perf_counter() - began) * 1000.0
        return 200, assemble("matrix", context, rows)
