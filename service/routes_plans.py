"""/v1/plans: plan a transit, fetch a plan again."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Body, Depends, Path, Query, Response

from service.deps import CallerDep, PlansDep, require_api_key
from service.responses import problems
from service.schemas import PAPER_FIXED, PAPER_VARIABLE, PlanOut, PlanRequest

router = APIRouter(
    prefix="/v1/plans", tags=["plans"], dependencies=[Depends(require_api_key)], responses=problems(401)
)

_EXAMPLES = {
    "paper_fixed_wind": {"summary": "Paper, fixed downwind [1,1,1], λ = (0.6, 0.4)", "value": PAPER_FIXED},
    "paper_variable_wind": {"summary": "Paper, wind changes at t = 20 s", "value": PAPER_VARIABLE},
    "minimal": {
        "summary": "Only the required fields (the paper's classic A*, no wind)",
        "value": {
            "terrain_id": "t_ac7ed1e6e0652b71de4f6de3",
            "start": {"index": [0, 5, 6]},
            "goal": {"position_m": [200.0, 170.0, 170.0]},
        },
    },
}


@router.post("", response_model=PlanOut, responses=problems(400, 404, 413, 422, 503))
async def create_plan(
    plans: PlansDep, caller: CallerDep, body: Annotated[PlanRequest, Body(openapi_examples=_EXAMPLES)]
) -> Response:
    """Plan a wind-aware transit on a cached terrain."""
    # The worker already serialised the body; re-validating it here would only cost event-loop time.
    return Response(await plans.create(body, caller), media_type="application/json")


@router.get("/{plan_id}", response_model=PlanOut, responses=problems(404, 503))
async def get_plan(
    plans: PlansDep,
    caller: CallerDep,
    plan_id: str = Path(min_length=1, max_length=100, description="A plan id."),
) -> Response:
    """A stored plan, until its time-to-live runs out."""
    return Response(await plans.get(plan_id, caller), media_type="application/json")


_EXPORT_CONTENT = {
    "application/geo+json": {"schema": {"type": "object"}},
    "application/json": {"schema": {"type": "object"}},
    "text/plain": {"schema": {"type": "string"}},
    "application/vnd.google-earth.kml+xml": {"schema": {"type": "string"}},
}


@router.get(
    "/{plan_id}/export",
    response_class=Response,
    responses={
        200: {
            "description": "The plan as a file: GeoJSON (geojson), a QGroundControl .plan (qgc-plan), "
            "QGC WPL 110 text (wpl) or KML (kml). `Content-Disposition` names the file.",
            "content": _EXPORT_CONTENT,
        },
        **problems(404, 422, 503),
    },
)
async def export_plan(
    plans: PlansDep,
    caller: CallerDep,
    plan_id: str = Path(min_length=1, max_length=100, description="A plan id."),
    format: Literal["geojson", "qgc-plan", "wpl", "kml"] = Query(
        "geojson", description="GeoJSON works on every terrain; the others need a georeferenced one."
    ),
) -> Response:
    """A stored plan in another tool's format (422 `not_georeferenced` where it needs lon/lat)."""
    body, content_type, filename = await plans.export(plan_id, format, caller)
    return Response(
        body, media_type=content_type, headers={"Content-Disposition": f'attachment; filename="{filename}"'}
    )
