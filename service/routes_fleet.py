"""/v1/plans/batch and /v1/matrix: many transits in one call (docs/fleet.md)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Request, Response

from service.deps import CallerDep, require_api_key
from service.fleet import FleetService
from service.jobs import JobAccepted
from service.responses import json_response, problems
from service.schemas import BatchOut, BatchRequest, MatrixOut, MatrixRequest

router = APIRouter(tags=["fleet"], dependencies=[Depends(require_api_key)], responses=problems(401))

_ACCEPTED: dict[int | str, dict[str, Any]] = {
    202: {
        "model": JobAccepted,
        "description": 'With `"async": true`: the job, `queued`; `Location` is `/v1/jobs/{job_id}`.',
        "headers": {"Location": {"schema": {"type": "string"}, "description": "The job's URL."}},
    }
}


async def _fleet(request: Request) -> FleetService:
    state = request.app.state
    fleet = getattr(state, "fleet", None)
    if fleet is None:  # built on first use from what the lifespan made
        fleet = state.fleet = FleetService(
            state.plans, state.terrains, state.pool, getattr(state, "jobs", None), state.settings
        )
    return fleet


FleetDep = Annotated[FleetService, Depends(_fleet)]


def _answer(status: int, body: dict[str, Any]) -> Response:
    headers = {"Location": f"/v1/jobs/{body['job_id']}"} if status == 202 else None
    return json_response(body, status, headers)


@router.post(
    "/v1/plans/batch",
    response_model=BatchOut,
    responses={**_ACCEPTED, **problems(400, 404, 413, 422, 503)},
)
async def plan_batch(fleet: FleetDep, caller: CallerDep, body: BatchRequest) -> Response:
    """Plan many transits on one terrain; one bad item fails only itself."""
    return _answer(*await fleet.batch(body, caller))


@router.post(
    "/v1/matrix", response_model=MatrixOut, responses={**_ACCEPTED, **problems(400, 404, 413, 422, 503)}
)
async def transit_matrix(fleet: FleetDep, caller: CallerDep, body: MatrixRequest) -> Response:
    """Flight time, distance energy and track length between every source and destination."""
    return _answer(*await fleet.matrix(body, caller))
