"""Plan creation and retrieval: the service logic behind /v1/plans."""

from __future__ import annotations

import asyncio
import functools
import json
import logging
import math
import secrets
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, TypeVar

from core import PlanningError
from core.exports import export_plan
from core.geo import Georeference
from core.region import RegionDEM
from service.auth import ANYONE, PUBLIC, Caller
from service.errors import ApiError, from_core, overloaded, too_large, unavailable
from service.execution.pool import Overloaded, PlannerPool, WorkerDied
from service.execution.tasks import PlanTask
from service.lru import LRU
from service.metrics import Metrics
from service.schemas import PlanRequest, SearchFields
from service.settings import Settings
from service.store import Store, StoredPlan, StoreUnavailable
from service.terrains import TerrainService, georeference_of
from service.winds import WindService

log = logging.getLogger("service.planning")

#: Plans a process keeps while the store is down, to give it back (the oldest go first past this).
MAX_UNSTORED_PLANS = 100_000

SearchFieldsT = TypeVar("SearchFieldsT", bound=SearchFields)


class WaypointGround:
    """``heights_m[j, i]`` of the columns a region plan's waypoints stand on (their altitude above
    the datum less their altitude above the ground), for the exports: no DEM is read again."""

    def __init__(self, waypoints: list[dict[str, Any]]) -> None:
        self._ground = {
            (w["index"][1], w["index"][0]): w["alt_amsl_m"] - w["alt_agl_m"]
            for w in waypoints
            if w.get("alt_agl_m") is not None
        }

    def __getitem__(self, key: tuple[int, int]) -> float:
        return self._ground.get((int(key[0]), int(key[1])), math.nan)


@dataclass(frozen=True)
class _Held:
    """A plan this process holds, until ``expires`` (monotonic clock, s)."""

    plan: StoredPlan
    expires: float


class PlanService:
    """Runs plans in the pool and keeps their bodies for ``GET /v1/plans/{id}``.

    Finished plans go to the store with a TTL and to a small local LRU, so a
    plan made while Redis is down can still be fetched from this process.
    """

    def __init__(
        self,
        store: Store,
        pool: PlannerPool,
        terrains: TerrainService,
        settings: Settings,
        metrics: Metrics,
        region: RegionDEM | None = None,
        winds: WindService | None = None,
    ) -> None:
        self._store, self._pool, self._terrains = store, pool, terrains
        self.winds = winds if winds is not None else WindService(store, settings, metrics)
        self._settings, self._metrics = settings, metrics
        self._region = region  # the service's region (opened for its georeference), or None
        self._local: LRU[str, _Held] = LRU(max(settings.local_plans, 1))
        #: Plans the store did not take (it was down), by id: kept apart from the LRU until stored.
        self._unstored: OrderedDict[str, _Held] = OrderedDict()

    def with_caps(self, fields: SearchFieldsT) -> SearchFieldsT:
        """The request's fields with the server's caps on every search, whatever the request asks
        (enforced inside the kernel); 413 for a wind over the sample limit."""
        s = self._settings
        samples = len(fields.wind.samples) if fields.wind else 0
        if samples > s.max_wind_samples:
            raise too_large(
                "the wind has", samples, "samples", s.max_wind_samples, "DOWNWIND_MAX_WIND_SAMPLES"
            )
        return fields.model_copy(
            update={
                "deadline_s": min(fields.deadline_s or s.default_deadline_s, s.max_deadline_s),
                "max_expansions": min(fields.max_expansions or s.max_expansions, s.max_expansions),
            }
        )

    def task(self, req: PlanRequest) -> PlanTask:
        """The planner's task for a plan request: a new plan id, the request with the server's caps."""
        return PlanTask(plan_id="p_" + secrets.token_hex(12), request=self.with_caps(req))

    async def create(self, req: PlanRequest, caller: Caller = ANYONE) -> bytes:
        """Plan ``req`` on the caller's terrain (or the region) and return the response's JSON bytes."""
        task = self.task(await self.winds.resolve(req, caller))
        if req.terrain_id is None:
            self.require_region()
            ref = None
        else:
            ref = (await self._terrains.acquire(req.terrain_id, caller)).ref
        try:
            outcome = await self._pool.run(ref, task)
        except Overloaded as exc:
            self._metrics.plans.labels("overloaded").inc()
            raise overloaded(str(exc), self._settings.retry_after_s) from exc
        except WorkerDied as exc:
            self._metrics.plans.labels("unavailable").inc()
            self._metrics.pool_restarts.inc()
            raise unavailable(f"{exc}; retry the request", self._settings.retry_after_s) from exc
        except PlanningError as exc:
            problem = from_core(exc)
            self._metrics.plans.labels(problem.code).inc()
            raise problem from exc
        self._metrics.plans.labels("ok").inc()
        self._metrics.search_time.labels(req.objective).observe(outcome.elapsed_ms / 1000.0)
        self._metrics.expansions.observe(outcome.expanded)
        await self.keep(task.plan_id, outcome.body, caller.tenant)
        return outcome.body

    def require_region(self) -> RegionDEM:
        """The region; 422 for a request without a ``terrain_id`` on a service that has no region."""
        if self._region is None:
            raise ApiError(
                "invalid_request",
                "terrain_id is required: this service has no region to plan on without one (DOWNWIND_DEM)",
                errors=[{"loc": ["body", "terrain_id"], "msg": "field required (the service has no region)"}],
            )
        return self._region

    async def keep(self, plan_id: str, body: bytes, tenant: str = PUBLIC) -> None:
        """Keep a finished plan, ``tenant``'s, for ``GET /v1/plans/{plan_id}`` (store and local LRU)."""
        ttl = self._settings.plan_ttl_s
        held = _Held(StoredPlan(body, tenant), time.monotonic() + ttl)
        if self._settings.local_plans:
            self._local[plan_id] = held
        try:
            await self._store.put_plan(plan_id, body, ttl, tenant)
        except StoreUnavailable as exc:
            # The plan is still returned and served from here; it goes to the store once it is back.
            self._metrics.store_errors.inc()
            self._unstored[plan_id] = held
            while len(self._unstored) > MAX_UNSTORED_PLANS:
                self._unstored.popitem(last=False)
            log.warning("plan %s not stored yet: %s", plan_id, exc)

    @property
    def pending(self) -> int:
        """Plans made here that the store has not taken yet."""
        return len(self._unstored)

    async def resync(self, restarted: bool) -> None:
        """Give the store the plans it lacks: those it refused while down and, when it came back empty
        (``restarted``), every plan this process still holds, each with the rest of its time-to-live."""
        now = time.monotonic()
        held = dict(self._local) if restarted else {}
        held.update(self._unstored)
        for plan_id, item in held.items():
            if item.expires <= now:
                self._unstored.pop(plan_id, None)
                continue
            ttl_s = max(1, int(item.expires - now))
            await self._store.put_plan(
                plan_id, item.plan.body, ttl_s, item.plan.tenant
            )  # StoreUnavailable: later
            self._unstored.pop(plan_id, None)

    async def get(self, plan_id: str, caller: Caller = ANYONE) -> bytes:
        """A stored plan's JSON bytes (404 ``plan_not_found`` once its TTL has run out, or for another
        tenant's plan: the caller learns nothing of it)."""
        item = self._local.get(plan_id) or self._unstored.get(plan_id)
        plan: StoredPlan | None
        if item is not None and time.monotonic() < item.expires:
            plan = item.plan
        else:
            try:
                plan = await self._store.get_plan(plan_id)
            except StoreUnavailable as exc:
                self._metrics.store_errors.inc()
                raise unavailable(f"the plan store is down ({exc})", self._settings.retry_after_s) from exc
        if plan is None or not caller.owns(plan.tenant):
            raise ApiError(
                "plan_not_found",
                f"no plan {plan_id}: it never existed or its time-to-live "
                f"({self._settings.plan_ttl_s} s) ran out",
                plan_id=plan_id,
            )
        return plan.body

    async def export(self, plan_id: str, fmt: str, caller: Caller = ANYONE) -> tuple[bytes, str, str]:
        """A stored plan as ``(body, content_type, filename)`` in ``fmt`` (:func:`core.exports.export_plan`).

        The georeference and heights come from the plan's terrain (404
        ``terrain_not_found`` if it has been deleted since).
        """
        plan = json.loads(await self.get(plan_id, caller))
        if plan.get("terrain_id") is None:  # a region plan: its waypoints carry their ground heights
            georef: Georeference | None = self.require_region().georeference
            heights: Any = WaypointGround(plan["waypoints"])
        else:
            local = await self._terrains.acquire(plan["terrain_id"], caller)
            georef = georeference_of(local.meta)
            heights = local.heights()
        properties = {
            "plan_id": plan_id,
            "terrain_id": plan["terrain_id"],
            "objective": plan.get("objective"),
            "metrics": plan.get("metrics"),
        }
        aircraft = plan.get("aircraft") or {}  # the speed change where the plan flies another airspeed
        return await asyncio.to_thread(
            functools.partial(
                export_plan,
                fmt,
                plan["waypoints"],
                georef,
                heights,
                name=plan_id,
                properties=properties,
                airspeed_mps=aircraft.get("airspeed_mps"),
                default_airspeed_mps=aircraft.get("default_airspeed_mps"),
            )
        )
