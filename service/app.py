"""The application factory: settings, routers, handlers and a lifespan that owns every resource."""

from __future__ import annotations

import asyncio
import logging
from contextlib import asynccontextmanager
from importlib.metadata import version

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware

from service import (
    errors,
    routes_docs,
    routes_fleet,
    routes_jobs,
    routes_ops,
    routes_plans,
    routes_region,
    routes_terrains,
    routes_view,
    routes_wind,
    routes_winds,
    uploads,
)
from service.auth import KeyTable
from service.execution.pool import PlannerPool
from service.jobs import build_jobs, check_settings
from service.metrics import Metrics
from service.middleware import ServiceMiddleware
from service.planning import PlanService
from service.ratelimit import LimiterSlot, RateLimiter
from service.region import RegionConfig, describe
from service.responses import problems
from service.settings import Settings
from service.store import StoreUnavailable, build_store
from service.terrains import TerrainService
from service.winds import WindService

log = logging.getLogger("service")


def _log_start_failure(task: asyncio.Task) -> None:
    if not task.cancelled() and task.exception() is not None:
        log.error("the planner workers did not start: %s", task.exception())


#: The service's version, from its package metadata (pyproject.toml is the one place it is written).
__version__ = version("downwind")

DESCRIPTION = """Wind-aware 3D transit planning for crop-spraying UAVs (Sun et al. 2020, improved A*).

1. `POST /v1/terrains` a height field (metres, row 0 = south) to voxelise it; keep the `terrain_id`.
   Or upload a GeoTIFF / ESRI ASCII DEM as `multipart/form-data` (field `file`).
2. `POST /v1/plans` with the terrain id, a start and a goal (`{"index": [i, j, k]}`,
   `{"position_m": [x, y, z]}`, or on a DEM `{"lonlat": [lon, lat], "alt_m": 30, "alt_ref": "agl"}`)
   and optionally a wind series, weights and an aircraft.
3. `GET /v1/plans/{plan_id}/export?format=geojson|qgc-plan|wpl|kml` for other tools.

Units are SI and in each field's name (`length_m`, `t_s`, `airspeed_mps`).  Errors are RFC 9457
problem details with a stable `code`.  The examples are the paper's scenarios on its 21 x 21 terrain.
"""


async def _resync_store(store, plans: PlanService, terrains: TerrainService, every_s: float) -> None:
    """Give the store back what this process holds and it lacks: the plans and terrains it could not
    take while it was down, and, when it comes back empty (a restart without persistence, seen as a
    new instance id), every plan and terrain this process still holds."""
    try:
        seen: str | None = await store.instance()
    except StoreUnavailable:
        seen = None  # down at start: the first answer is the instance to compare with
    while True:
        await asyncio.sleep(every_s)
        try:
            instance = await store.instance()
            restarted = seen is not None and instance != seen
            if restarted:
                log.warning("the store restarted empty: giving it back the plans and terrains held here")
            await plans.resync(restarted)
            await terrains.resync(restarted)
            seen = instance
        except StoreUnavailable:
            continue  # down: the next round tries again
        except Exception:  # a bug here must not end the loop that keeps plans from being lost
            log.exception("store resync failed")


def create_app(
    settings: Settings | None = None, *, pool: PlannerPool | None = None, own_pool: bool = False
) -> FastAPI:
    """Build the app.  Nothing connects or starts here: the store, the pool and
    the terrain cache are created in the lifespan and closed on shutdown.

    ``pool`` injects an already started pool, which the app then uses but
    neither starts nor stops (tests share one across many apps).  With
    ``own_pool`` the app launches and closes it as if it had built it:
    ``python -m service`` spawns its planner processes before importing the app
    (:meth:`PlannerPool.spawn`), so that they load the kernel meanwhile.
    """
    settings = settings or Settings()
    metrics = Metrics()
    limiter_slot = LimiterSlot()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        check_settings(settings)  # before anything starts: a broker needs the Redis store
        store = build_store(settings.redis_url, settings.redis_timeout_s, settings.store_retry_s)
        store.on_lookup = metrics.lookup

        def on_depth(n: int) -> None:
            metrics.pending.set(n)
            metrics.queue_depth.set(max(0, n - planner.size))

        region_config = RegionConfig.from_settings(settings)
        region = None if region_config is None else await asyncio.to_thread(region_config.open)
        if pool is None or own_pool:
            planner = pool or PlannerPool(
                settings.workers, settings.queue_size, settings.worker_terrain_bytes, region=region_config
            )
            # Requests are served while the workers load the kernel (/readyz answers 503 "warming";
            # a plan waits for its worker): a first install compiles it, tens of seconds.
            warming = planner.launch()
            warming.add_done_callback(_log_start_failure)
        else:
            planner = pool
        if region_config is not None and planner.region != region_config:
            raise RuntimeError("the planner pool was built for another region than DOWNWIND_DEM")
        planner.on_depth = on_depth
        terrains = TerrainService(store, settings, metrics)
        app.state.store, app.state.pool, app.state.terrains = store, planner, terrains
        # region is opened from region_config, so both are None or neither is
        app.state.region = (
            None if region is None or region_config is None else describe(region_config, region)
        )
        app.state.winds = WindService(store, settings, metrics)
        app.state.plans = PlanService(store, planner, terrains, settings, metrics, region, app.state.winds)
        # Async batch/matrix jobs: through the broker to downwind-workers, or on this pool without one.
        jobs = build_jobs(settings, planner, terrains, app.state.plans.keep)
        app.state.jobs = jobs
        warning = await jobs.durability_warning()
        if warning:
            log.warning("%s", warning)
        log.info(
            "downwind ready: %d workers, %s store%s",
            planner.size,
            store.name,
            "" if region is None else f", region {settings.dem} ({region.nx} x {region.ny} cells)",
        )
        resync = asyncio.create_task(_resync_store(store, app.state.plans, terrains, settings.store_resync_s))
        # The middleware stack is built before the lifespan runs: it finds the limiter in this slot.
        limiter = RateLimiter(
            settings.rate_limit,
            settings.auth_fail_limit,
            metrics,
            settings.redis_url,
            settings.redis_timeout_s,
            settings.store_retry_s,
        )
        limiter_slot.limiter = limiter
        try:
            yield
        finally:
            # uvicorn has already let in-flight requests finish (SIGTERM); now stop the workers.
            resync.cancel()
            limiter_slot.limiter = None
            await limiter.close()
            await jobs.close()
            if pool is None or own_pool:
                await planner.close()
            terrains.close()
            if region is not None:
                region.close()
            await store.close()
            log.info("downwind stopped")

    app = FastAPI(
        title="Downwind",
        version=__version__,
        summary="Wind-aware transit planning for spraying UAVs",
        description=DESCRIPTION,
        lifespan=lifespan,
        docs_url=None,
        redoc_url=None,
    )
    # No redirect to the path with or without a trailing slash: it would be built from the Host header.
    app.router.redirect_slashes = False
    app.state.settings = settings
    app.state.metrics = metrics
    errors.install(app)
    for module in (
        routes_terrains,
        routes_region,
        routes_plans,
        routes_fleet,
        routes_jobs,
        routes_wind,
        routes_winds,
        routes_ops,
    ):
        # Any /v1 request may be refused for its rate (429) or a body that is too slow (408).
        app.include_router(module.router, responses=None if module is routes_ops else problems(408, 429))
    routes_view.install(app, responses=problems(408, 429))
    routes_docs.install(app)
    uploads.install_openapi(app)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST", "DELETE"],
            allow_headers=["Content-Type", "Authorization", "X-API-Key", "X-Request-ID"],
            expose_headers=["Location", "Retry-After", "X-Request-ID"],
        )
    keys = KeyTable.from_settings(settings.api_keys, settings.api_keys_file, settings.admin_keys)
    app.state.keys = keys
    app.add_middleware(
        ServiceMiddleware,
        metrics=metrics,
        max_body_bytes=settings.max_body_bytes,
        max_upload_bytes=settings.max_upload_bytes,
        keys=keys,
        limiter=limiter_slot,
        body_timeout_s=settings.body_timeout_s,
        body_deadline_s=settings.body_deadline_s,
    )
    return app
