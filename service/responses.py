"""OpenAPI descriptions of the problem responses each route can give."""

from __future__ import annotations

import json
from typing import Any

from fastapi import Response

from service.schemas import Problem

_DESCRIPTIONS = {
    401: "`unauthorized`: a missing or wrong API key.",
    404: "`terrain_not_found`, `plan_not_found` or `job_not_found`.",
    413: "`too_large`: over a configured size limit (the limit is in the detail and `limit`).",
    415: "`unsupported_media_type`: the body is neither JSON nor multipart/form-data.",
    422: "`invalid_request` (with `errors` [{loc, msg}]), `out_of_bounds`, `start_blocked`, `goal_blocked`, "
    "`no_path`, `search_limit`; for DEMs and geographic points `invalid_raster`, `invalid_crs`, "
    "`not_georeferenced`, `below_ground` or `nodata_point`.",
    503: "`overloaded` (with Retry-After) or `unavailable` (a worker died, or the store is down).",
}


def problems(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """``responses=`` entries for these statuses, as ``application/problem+json``."""
    ref = {"$ref": "#/components/schemas/Problem"}
    return {
        s: {
            "model": Problem,
            "description": _DESCRIPTIONS[s],
            "content": {"application/problem+json": {"schema": ref}},
        }
        for s in statuses
    }


def json_response(
    body: dict[str, Any], status_code: int = 200, headers: dict[str, str] | None = None
) -> Response:
    """``body`` as compact JSON (no NaN), without a second validation by the response model."""
    data = json.dumps(body, separators=(",", ":"), allow_nan=False).encode()
    return Response(data, status_code=status_code, media_type="application/json", headers=headers)
