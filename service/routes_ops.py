"""Operations: liveness, readiness and Prometheus metrics (open even with API keys set)."""

from __future__ import annotations

import logging

from fastapi import APIRouter
from fastapi.responses import JSONResponse, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from service.deps import JobsDep, MetricsDep, PlansDep, PoolDep, StoreDep, TerrainsDep
from service.schemas import Health, Ready
from service.store import StoreUnavailable

log = logging.getLogger("service.ops")

router = APIRouter(tags=["operations"])


@router.get("/healthz", response_model=Health)
async def healthz() -> dict:
    """Cheap liveness: the process answers."""
    return {"status": "ok"}


@router.get("/readyz", response_model=Ready, responses={503: {"model": Ready, "description": "Not ready."}})
async def readyz(
    store: StoreDep, pool: PoolDep, jobs: JobsDep, plans: PlansDep, terrains: TerrainsDep
) -> JSONResponse:
    """200 when the store (and the job broker, if any) answers and the worker pool is alive,
    503 with the reason otherwise: ``warming`` while the workers load or compile the kernel."""
    try:
        await store.ping()
        store_state = "up"
    except StoreUnavailable as exc:
        # What failed, not where: the store's address and the error's text go to the log only.
        log.warning("readiness: the store does not answer: %s", exc)
        store_state = f"down: the {store.name} store does not answer"
    pool_state = "warming" if pool.warming else "up" if pool.alive() else "down"
    jobs_state = await jobs.ping()
    warnings = [w for w in [await jobs.durability_warning()] if w]
    ready = store_state == "up" and pool_state == "up" and jobs_state == "up"
    body = {
        "status": "ready" if ready else "warming" if pool_state == "warming" else "unready",
        "store": store_state,
        "store_kind": store.name,
        "pool": pool_state,
        "workers": pool.size,
        "jobs": jobs_state,
        "jobs_kind": jobs.mode,
        "pending": {"plans": plans.pending, "terrains": terrains.pending},
        "warnings": warnings,
    }
    return JSONResponse(body, status_code=200 if ready else 503)


@router.get(
    "/metrics",
    response_class=Response,
    responses={
        200: {
            "content": {"text/plain": {"schema": {"type": "string"}}},
            "description": "Prometheus text format.",
        }
    },
)
async def metrics(m: MetricsDep) -> Response:
    """Request counts and latencies, plan search time, expansions, cache hits and misses, queue depth."""
    return Response(generate_latest(m.registry), media_type=CONTENT_TYPE_LATEST)
