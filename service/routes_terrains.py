"""/v1/terrains: upload, fetch and delete voxelised terrains."""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter, Depends, Path, Request, Response

from service import uploads
from service.deps import CallerDep, SettingsDep, TerrainsDep, require_api_key
from service.errors import ApiError
from service.responses import problems
from service.schemas import TerrainHeightsOut, TerrainOut

router = APIRouter(
    prefix="/v1/terrains", tags=["terrains"], dependencies=[Depends(require_api_key)], responses=problems(401)
)

TerrainId = Path(min_length=1, max_length=100, description="A terrain id from POST /v1/terrains.")


@router.post(
    "",
    status_code=201,
    response_model=TerrainOut,
    responses=problems(400, 413, 415, 422, 503),
    openapi_extra=uploads.terrain_request_body(),
)
async def create_terrain(
    request: Request, terrains: TerrainsDep, settings: SettingsDep, caller: CallerDep, response: Response
) -> dict:
    """Voxelise a height field (JSON) or a GeoTIFF / ESRI ASCII DEM (multipart, field `file`) and
    cache it; the id comes from the content, and an upload already known answers `created: false`."""
    if uploads.is_multipart(request):
        data, form = await uploads.dem_upload(request, settings.max_upload_bytes)
        meta, created = await terrains.create_from_dem(data, form, caller)
    elif uploads.is_json(request):
        meta, created = await terrains.create_from_json(await uploads.json_terrain(request), caller)
    else:
        raise ApiError(
            "unsupported_media_type",
            "send a height field as application/json, or a DEM as multipart/form-data (field `file`)",
        )
    # api.md: 201 with Location, also for a terrain already known (then `created: false`
    # and no work done), so that clients written against it see one status.
    response.headers["Location"] = f"/v1/terrains/{meta['terrain_id']}"
    return {**meta, "created": created}


@router.get("/{terrain_id}", response_model=TerrainOut, responses=problems(404, 503))
async def get_terrain(terrains: TerrainsDep, caller: CallerDep, terrain_id: str = TerrainId) -> dict:
    """A terrain's metadata."""
    return {**await terrains.get(terrain_id, caller), "created": False}


@router.get("/{terrain_id}/heights", response_model=TerrainHeightsOut, responses=problems(404, 503))
async def get_terrain_heights(terrains: TerrainsDep, caller: CallerDep, terrain_id: str = TerrainId) -> dict:
    """A terrain's height field in metres (`heights_m[j][i]`, row 0 south, null for nodata)."""
    meta = await terrains.get(terrain_id, caller)
    h = await terrains.heights(terrain_id, caller)
    cells = h.astype(object)  # Python floats, and None (JSON null) for nodata
    cells[np.isnan(h)] = None
    rows = cells.tolist()
    return {"terrain_id": terrain_id, "cell_m": meta["cell_m"], "heights_m": rows}


@router.delete("/{terrain_id}", status_code=204, response_class=Response, responses=problems(404, 503))
async def delete_terrain(terrains: TerrainsDep, caller: CallerDep, terrain_id: str = TerrainId) -> Response:
    """Remove a terrain from the cache."""
    await terrains.delete(terrain_id, caller)
    return Response(status_code=204)
