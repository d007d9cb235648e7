"""/v1/winds: upload and describe gridded wind fields (model.md "Wind")."""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, Depends, Path, Request, Response

from core.windfile import read_wind_file
from service import uploads
from service.deps import CallerDep, SettingsDep, WindsDep, require_api_key
from service.errors import ApiError
from service.responses import problems
from service.schemas import WindFieldIn, WindFieldOut
from service.translate import grid_of
from service.winds import describe

router = APIRouter(
    prefix="/v1/winds", tags=["winds"], dependencies=[Depends(require_api_key)], responses=problems(401)
)

WindId = Path(min_length=1, max_length=100, description="A wind id from POST /v1/winds.")


@router.post(
    "",
    status_code=201,
    response_model=WindFieldOut,
    responses=problems(400, 413, 415, 422, 503),
    openapi_extra={
        "requestBody": {
            "content": {
                "application/json": {
                    "schema": WindFieldIn.model_json_schema(ref_template="#/components/schemas/{model}")
                },
                "multipart/form-data": {
                    "schema": {
                        "type": "object",
                        "required": ["file"],
                        "properties": {
                            "file": {"type": "string", "format": "binary", "description": "NetCDF or GRIB"}
                        },
                    }
                },
            }
        }
    },
)
async def create_wind(
    request: Request, winds: WindsDep, settings: SettingsDep, caller: CallerDep, response: Response
) -> dict:
    """Store a gridded wind field, as JSON or as a NetCDF or GRIB file (multipart, field `file`); the
    id comes from the content, and a field already known answers `created: false`."""
    if uploads.is_multipart(request):
        data = await uploads.wind_file_upload(request, settings.max_upload_bytes)
        fmt = uploads.wind_file_format(data)
        if fmt is None:
            raise ApiError("invalid_wind_field", "the file is neither NetCDF nor GRIB (by its first bytes)")
        grid = await asyncio.to_thread(read_wind_file, data, fmt)
    elif uploads.is_json(request):
        grid = grid_of(await uploads.json_wind_field(request))
    else:
        raise ApiError(
            "unsupported_media_type",
            "send a wind field as application/json, or a NetCDF or GRIB file as multipart/form-data "
            "(field `file`)",
        )
    body = await winds.create(grid, caller)
    response.headers["Location"] = f"/v1/winds/{body['wind_id']}"
    return body


@router.get("/{wind_id}", response_model=WindFieldOut, responses=problems(404, 503))
async def get_wind(winds: WindsDep, caller: CallerDep, wind_id: str = WindId) -> dict:
    """A stored wind field's description."""
    return describe(wind_id, await winds.grid(wind_id, caller), False)
