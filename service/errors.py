"""Problem details (RFC 9457) as responses, and the handlers that render every error as one.

The codes and the mapping from core errors live in :mod:`service.problems` (no web framework), and
are re-exported here."""

from __future__ import annotations

import logging
import re
from typing import Any, TypeVar

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

import core.errors as ce
from service.problems import (
    CODES,
    CORE_CODES,
    PROBLEM_JSON,
    TYPE_BASE,
    ApiError,
    ProblemCode,
    from_core,
    overloaded,
    rate_limited,
    request_timeout,
    too_large,
    unavailable,
)

__all__ = [
    "CODES",
    "CORE_CODES",
    "PROBLEM_JSON",
    "TYPE_BASE",
    "ApiError",
    "ProblemCode",
    "from_core",
    "overloaded",
    "rate_limited",
    "request_timeout",
    "too_large",
    "unavailable",
]

log = logging.getLogger("service.errors")


def codes_markdown() -> str:
    """docs/api.md's table of problem codes, from :data:`CODES`."""
    rows = ["| code | status | meaning |", "|---|---:|---|"]
    rows += [f"| `{code}` | {c.status} | {c.meaning} |" for code, c in CODES.items()]
    return "\n".join(rows)


def problem_response(err: ApiError) -> JSONResponse:
    """Render an :class:`ApiError` as an ``application/problem+json`` response."""
    return JSONResponse(err.body(), status_code=err.status, headers=err.headers, media_type=PROBLEM_JSON)


def _loc_item(item: Any) -> str | int:
    return item if isinstance(item, int) and not isinstance(item, bool) else str(item)


def validation_problem(exc: RequestValidationError | ValidationError, loc_prefix: tuple = ()) -> ApiError:
    """A 422 ``invalid_request`` listing each offending field (never echoing its value,
    which may be NaN and would not even serialise); ``loc_prefix`` places a part of
    the body (a batch item) within it."""
    errors: list[dict[str, Any]] = [
        {"loc": [*loc_prefix, *(_loc_item(x) for x in e.get("loc", ()))], "msg": str(e.get("msg", "invalid"))}
        for e in exc.errors()
    ]
    first: dict[str, Any] = errors[0] if errors else {"loc": [], "msg": "invalid request"}
    where = ".".join(str(x) for x in first["loc"])
    return ApiError("invalid_request", f"{where}: {first['msg']}" if where else first["msg"], errors=errors)


_E = TypeVar("_E", bound=Exception)


def _handled(exc: Exception, kind: type[_E]) -> _E:
    """``exc`` as the class its handler was added for: Starlette types every handler's argument as
    Exception, but calls it only with that class (or a subclass)."""
    if not isinstance(exc, kind):
        raise TypeError(f"the {kind.__name__} handler was given a {type(exc).__name__}") from exc
    return exc


def allowed_methods(request: Request) -> list[str]:
    """The methods the API document gives the request's path, over every path template it matches.

    Where a template names the path itself (``/v1/plans/batch``), only such templates count: the path
    is that resource, not a value of another template's parameter (``/v1/plans/{plan_id}``)."""
    templates = getattr(request.app.state, "allow_templates", None)
    if templates is None:
        templates = []
        for path, operations in request.app.openapi().get("paths", {}).items():
            pattern = re.compile("^" + re.sub(r"\\{[^/]+?\\}", "[^/]+", re.escape(path)) + "$")
            methods = {
                m.upper() for m in operations if m in ("get", "head", "post", "put", "patch", "delete")
            }
            templates.append((pattern, "{" not in path, methods))
        request.app.state.allow_templates = templates
    matched = [(fixed, methods) for pattern, fixed, methods in templates if pattern.match(request.url.path)]
    if any(fixed for fixed, _ in matched):
        matched = [m for m in matched if m[0]]
    allowed = set().union(*(methods for _, methods in matched)) if matched else set()
    order = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE")
    return [m for m in order if m in allowed]


def install(app: FastAPI) -> None:
    """Register the exception handlers: ApiError, core errors, validation and HTTP errors.

    Deliberately no catch-all: any other exception is a bug and stays a 500.
    """

    async def on_api_error(request: Request, exc: Exception) -> JSONResponse:
        return problem_response(_handled(exc, ApiError))

    async def on_core_error(request: Request, exc: Exception) -> JSONResponse:
        return problem_response(from_core(_handled(exc, ce.PlanningError)))

    async def on_validation(request: Request, exc: Exception) -> JSONResponse:
        return problem_response(validation_problem(_handled(exc, RequestValidationError)))

    async def on_http(request: Request, exc: Exception) -> JSONResponse:
        exc = _handled(exc, StarletteHTTPException)
        code = {
            400: "malformed_body",
            404: "not_found",
            405: "method_not_allowed",
            413: "too_large",
            401: "unauthorized",
            415: "unsupported_media_type",
        }.get(exc.status_code)
        if code is None:
            code = "invalid_request" if 400 <= exc.status_code < 500 else "unavailable"
        err = ApiError(code, str(exc.detail), headers=dict(exc.headers or {}))
        err.status = exc.status_code
        if exc.status_code == 405:  # every method of the path, not only those of the first route that matched
            err.headers["Allow"] = ", ".join(allowed_methods(request))
        return problem_response(err)

    app.add_exception_handler(ApiError, on_api_error)
    app.add_exception_handler(ce.PlanningError, on_core_error)
    app.add_exception_handler(RequestValidationError, on_validation)
    app.add_exception_handler(StarletteHTTPException, on_http)


# ------------------------------------------------------------------------------------ OpenAPI examples

#: For each code of :data:`CODES`, a detail and the fields such a problem carries, as the service
#: sends them (api.md "Errors"); the OpenAPI document shows them as the problem responses' examples.
_EXAMPLES: dict[str, tuple[str, dict[str, Any]]] = {
    "malformed_body": ("There was an error parsing the body", {}),
    "request_timeout": (
        "DOWNWIND_BODY_TIMEOUT_S = 30; the request body did not arrive in time",
        {"limit": 30.0, "setting": "DOWNWIND_BODY_TIMEOUT_S"},
    ),
    "invalid_request": (
        "body.aircraft.airspeed_mps: Input should be greater than or equal to 1",
        {
            "errors": [
                {
                    "loc": ["body", "aircraft", "airspeed_mps"],
                    "msg": "Input should be greater than or equal to 1",
                }
            ]
        },
    ),
    "out_of_bounds": (
        "index [25, 3, 4] is outside the voxel grid of shape [21, 21, 21]",
        {"figures": {"index": [25, 3, 4], "shape": [21, 21, 21]}},
    ),
    "below_ground": (
        "the point's altitude 12.0 m is below the ground (35.2 m) of its column",
        {"figures": {"alt_amsl_m": 12.0, "ground_m": 35.2}},
    ),
    "nodata_point": ("the point lies over a nodata column [3, 7]", {"figures": {"column": [3, 7]}}),
    "not_georeferenced": (
        "lon/lat needs a terrain with an Earth CRS; this one is a plain height field",
        {"figures": {}},
    ),
    "invalid_raster": (
        "not a GeoTIFF or ESRI ASCII grid Downwind can read",
        {"errors": [{"loc": ["body", "file"], "msg": "not a GeoTIFF or ESRI ASCII grid Downwind can read"}]},
    ),
    "invalid_crs": (
        "crs 'EPSG:99999' cannot be parsed",
        {"errors": [{"loc": ["body", "crs"], "msg": "crs 'EPSG:99999' cannot be parsed"}]},
    ),
    "start_blocked": (
        "voxel [4, 4, 0] at 0 m lies within the 10 m clearance of the terrain "
        "(ground 14.5 m, side rule paper)",
        {"figures": {"index": [4, 4, 0]}},
    ),
    "goal_blocked": (
        "voxel [19, 19, 1] at 10 m lies within the 10 m clearance of the terrain "
        "(ground 21.3 m, side rule paper)",
        {"figures": {"index": [19, 19, 1]}},
    ),
    "no_path": (
        "no feasible path: the wind (12.0 m/s) is stronger than the airspeed (6.0 m/s) on every way out",
        {"figures": {"reason": "wind", "expanded": 1, "infeasible_steps": 17}},
    ),
    "search_limit": (
        "the search used up its budget of 1000 expansions",
        {"figures": {"limit": "expansions", "max_expansions": 1000, "expanded": 1000, "elapsed_ms": 2.1}},
    ),
    "terrain_not_found": (
        "no terrain t_000000000000000000000000",
        {"terrain_id": "t_000000000000000000000000"},
    ),
    "wind_not_found": ("no wind field w_000000000000000000000000", {"wind_id": "w_000000000000000000000000"}),
    "invalid_wind_field": (
        "the netcdf file does not read as a wind field: a wind file needs eastward and northward wind "
        "variables (u and v, or CF standard names eastward_wind and northward_wind)",
        {},
    ),
    "plan_not_found": (
        "no plan p_000000000000000000000000: it never existed or its time-to-live (86400 s) ran out",
        {"plan_id": "p_000000000000000000000000"},
    ),
    "job_not_found": ("no job j_000000000000000000000000", {"job_id": "j_000000000000000000000000"}),
    "region_not_configured": ("this service has no region (DOWNWIND_DEM is not set)", {}),
    "not_found": ("Not Found", {}),
    "method_not_allowed": ("Method Not Allowed", {}),
    "too_large": (
        "DOWNWIND_MAX_TERRAIN_VOXELS = 20000000; this voxel grid (413 x 301 x 400) needs 49,703,360 voxels",
        {"limit": 20000000, "value": 49703360, "setting": "DOWNWIND_MAX_TERRAIN_VOXELS"},
    ),
    "unsupported_media_type": (
        "send a height field as application/json, or a DEM as multipart/form-data (field `file`)",
        {},
    ),
    "unauthorized": ("a valid API key is required (X-API-Key or Authorization: Bearer)", {}),
    "rate_limited": ("too many requests; retry after Retry-After", {}),
    "overloaded": ("all planner workers are busy and the queue is full; retry shortly", {}),
    "unavailable": ("the plan store is down; retry the request", {}),
}


def example_problem(code: str) -> dict[str, Any]:
    """The problem object the service sends for ``code``, with a typical detail and figures."""
    detail, extra = _EXAMPLES[code]
    extra = dict(extra)
    return ApiError(code, detail, errors=extra.pop("errors", None), **extra).body()
