"""Operations: liveness and readiness (open even with API keys set) and Prometheus metrics (behind
DOWNWIND_METRICS_KEY, or the API keys)."""

from __future__ import annotations

import logging
from typing import Annotated

from fastapi import APIRouter, Depends, Request, Security
from fastapi.responses import JSONResponse, Response
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from service.auth import KeyTable, unauthorized
from service.deps import JobsDep, MetricsDep, PlansDep, PoolDep, SettingsDep, StoreDep, TerrainsDep
from service.responses import problems
from service.schemas import Health, Ready
from service.store import StoreUnavailable

log = logging.getLogger("service.ops")

router = APIRouter(tags=["operations"])

_metrics_key_header = APIKeyHeader(
    name="X-API-Key",
    scheme_name="MetricsKey",
    auto_error=False,
    description="DOWNWIND_METRICS_KEY (or, without it, an API key), for `GET /metrics`.",
)
_metrics_bearer = HTTPBearer(
    scheme_name="MetricsBearer", auto_error=False, description="`Authorization: Bearer <metrics key>`."
)


async def require_metrics_key(
    request: Request,
    settings: SettingsDep,
    api_key: Annotated[str | None, Security(_metrics_key_header)] = None,
    bearer: Annotated[HTTPAuthorizationCredentials | None, Security(_metrics_bearer)] = None,
) -> None:
    """401 ``unauthorized`` unless the request carries DOWNWIND_METRICS_KEY, or, when that is unset,
    one of the service's keys (none set: open).  What the service counts, and how often it fails,
    is for its operators, not for strangers."""
    keys: KeyTable = KeyTable([], [settings.metrics_key]) if settings.metrics_key else request.app.state.keys
    given = api_key or (bearer.credentials if bearer else None)
    if keys.caller(given) is None:
        raise unauthorized(given)


@router.get("/healthz", response_model=Health)
async def healthz() -> dict:
    """Cheap liveness: the process answers."""
    return {"status": "ok"}


@router.get("/readyz", response_model=Ready, responses={503: {"model": Ready, "description": "Not ready."}})
async def readyz(
    store: StoreDep, pool: PoolDep, jobs: JobsDep, plans: PlansDep, terrains: TerrainsDep
) -> JSONResponse:
    """200 when the store (and the job broker, if any) answers and the worker pool is alive,
    503 with the reason otherwise: ``warming`` until a first worker has loaded (or compiled) the kernel."""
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
        },
        **problems(401, 429),
    },
    dependencies=[Depends(require_metrics_key)],
)
async def metrics(m: MetricsDep) -> Response:
    """Request counts and latencies, plan search time, expansions, cache hits and misses, queue depth."""
    return Response(generate_latest(m.registry), media_type=CONTENT_TYPE_LATEST)
