"""/v1/region: the region the service plans on without a terrain id (docs/api.md "Regions")."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request

from service.deps import require_api_key
from service.errors import ApiError
from service.responses import problems
from service.schemas import RegionOut

router = APIRouter(
    prefix="/v1/region", tags=["region"], dependencies=[Depends(require_api_key)], responses=problems(401)
)


@router.get("", response_model=RegionOut, responses=problems(404))
async def get_region(request: Request) -> dict:
    """The region's CRS, bounds in lon/lat, resolution and the voxel settings of its tiles."""
    region = request.app.state.region
    if region is None:
        raise ApiError(
            "region_not_configured",
            "this service has no region: its operator sets DOWNWIND_DEM to a DEM covering one",
        )
    return region
