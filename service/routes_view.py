"""GET /v1/plans/{plan_id}/view: a stored plan drawn in the browser (service/viewer.py)."""

from __future__ import annotations

import asyncio
import json
from typing import Any, Literal

from fastapi import APIRouter, Depends, FastAPI, Path, Query
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from service import viewer
from service.deps import CallerDep, PlansDep, SettingsDep, TerrainsDep, require_api_key
from service.responses import problems
from service.schemas import PlanRequest

router = APIRouter(
    prefix="/v1/plans", tags=["plans"], dependencies=[Depends(require_api_key)], responses=problems(401)
)


@router.get(
    "/{plan_id}/view",
    response_class=HTMLResponse,
    responses={
        200: {
            "description": "An HTML page drawing the plan: the terrain as a hillshade with contours, the "
            "track coloured by ground speed, wind arrows, the altitude profile over the ground with the "
            "clearance, the wind along the timeline and the plan's figures (with an aircraft's energy "
            "model the energy in Wh; with a battery whether the transit fits; the airspeed planned and a "
            "choice's table). Its scripts come from this "
            "service (`/viewer/assets`), or are inlined with `standalone=true`.",
            "content": {"text/html": {"schema": {"type": "string"}}},
        },
        **problems(404, 413, 422, 503),
    },
)
async def view_plan(
    plans: PlansDep,
    terrains: TerrainsDep,
    settings: SettingsDep,
    caller: CallerDep,
    plan_id: str = Path(min_length=1, max_length=100, description="A plan id."),
    compare: Literal["classic"] | None = Query(
        None,
        description="`classic`: also draw the paper's classic A* between the same voxels, re-planned "
        "in the wind the plan's waypoints met (the re-plan is a stored plan too).",
    ),
    standalone: bool = Query(
        False, description="Inline the scripts (about 5 MB) so that the page opens as a file, offline."
    ),
) -> HTMLResponse:
    """A stored plan drawn over its terrain, optionally beside the classic A*'s path."""
    plan = json.loads(await plans.get(plan_id, caller))
    heights = meta = None
    if plan.get("terrain_id") is not None:  # a plan on the region has no height field to draw
        meta = await terrains.get(plan["terrain_id"], caller)
        heights = await terrains.heights(plan["terrain_id"], caller)
    classic = note = None
    if compare == "classic":
        request = viewer.classic_request(plan, settings.max_wind_samples)
        classic = json.loads(await plans.create(PlanRequest.model_validate(request), caller))
        note = viewer.classic_note(plan, classic)
    data = await asyncio.to_thread(
        viewer.page_data, plan, heights_m=heights, meta=meta, classic=classic, note=note
    )
    page = await asyncio.to_thread(viewer.render, data, standalone=standalone)
    return HTMLResponse(page)


def install(app: FastAPI, responses: dict[int | str, dict[str, Any]] | None = None) -> None:
    """Add the route (with the app's common ``responses``) and serve the page's scripts (open, like
    /docs/assets: they hold no data)."""
    app.include_router(router, responses=responses)
    app.mount(viewer.ASSETS_URL, StaticFiles(directory=viewer.STATIC_DIR), name="viewer-assets")
