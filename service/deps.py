"""Dependencies as ``Annotated`` aliases; the objects themselves are built in the app's lifespan.

They are ``async def`` on purpose: FastAPI runs a plain ``def`` dependency in a
thread, which costs every request a dozen thread hops for nothing.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request, Security
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer

from service.auth import ANYONE, Caller, KeyTable, unauthorized
from service.execution.pool import PlannerPool
from service.jobs import JobService
from service.metrics import Metrics
from service.planning import PlanService
from service.settings import Settings
from service.store import Store
from service.terrains import TerrainService
from service.winds import WindService


async def _settings(request: Request) -> Settings:
    return request.app.state.settings


async def _store(request: Request) -> Store:
    return request.app.state.store


async def _pool(request: Request) -> PlannerPool:
    return request.app.state.pool


async def _terrains(request: Request) -> TerrainService:
    return request.app.state.terrains


async def _winds(request: Request) -> WindService:
    return request.app.state.winds


async def _plans(request: Request) -> PlanService:
    return request.app.state.plans


async def _jobs(request: Request) -> JobService:
    return request.app.state.jobs


async def _metrics(request: Request) -> Metrics:
    return request.app.state.metrics


SettingsDep = Annotated[Settings, Depends(_settings)]
StoreDep = Annotated[Store, Depends(_store)]
PoolDep = Annotated[PlannerPool, Depends(_pool)]
TerrainsDep = Annotated[TerrainService, Depends(_terrains)]
PlansDep = Annotated[PlanService, Depends(_plans)]
WindsDep = Annotated[WindService, Depends(_winds)]
MetricsDep = Annotated[Metrics, Depends(_metrics)]
JobsDep = Annotated[JobService, Depends(_jobs)]

_api_key_header = APIKeyHeader(
    name="X-API-Key", auto_error=False, description="An API key (when the server sets DOWNWIND_API_KEYS)."
)
_bearer = HTTPBearer(auto_error=False, description="`Authorization: Bearer <API key>`, the same keys.")


async def require_api_key(
    request: Request,
    api_key: Annotated[str | None, Security(_api_key_header)] = None,
    bearer: Annotated[HTTPAuthorizationCredentials | None, Security(_bearer)] = None,
) -> None:
    """401 ``unauthorized`` unless the request carries one of the service's keys (when it has any).

    The middleware has already refused a request without a valid key under ``/v1`` before reading its
    body; this dependency puts the scheme in the OpenAPI document and guards any route alike."""
    keys: KeyTable = request.app.state.keys
    given = api_key or (bearer.credentials if bearer else None)
    if keys.caller(given) is None:
        raise unauthorized(given)


async def _caller(request: Request) -> Caller:
    # Set by the middleware from the request's key; a service without keys has one caller.
    return getattr(request.state, "caller", ANYONE)


CallerDep = Annotated[Caller, Depends(_caller)]
