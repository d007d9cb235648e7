"""Problem details (RFC 9457) and the one mapping from core errors to api.md codes."""

from __future__ import annotations

import logging
import math
import re
from typing import Any, NamedTuple, TypeVar

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

import core.errors as ce
import core.geo as geo

log = logging.getLogger("service.errors")

PROBLEM_JSON = "application/problem+json"
TYPE_BASE = "https://downwind.dev/errors/"


class ProblemCode(NamedTuple):
    """One stable problem code of docs/api.md: its HTTP status, title and meaning."""

    status: int
    title: str
    meaning: str


#: The one table of problem codes.  docs/api.md's table, the OpenAPI descriptions of the problem
#: responses (:mod:`service.responses`) and the client's exception classes are checked against it
#: (tests/clients/test_client_contract.py, tests/test_docs.py).  The codes never change in /v1.
CODES: dict[str, ProblemCode] = {
    "malformed_body": ProblemCode(
        400,
        "Malformed body",
        "the body does not parse: not JSON, not UTF-8, nested too deeply, or broken multipart framing "
        "(also: a request that is not HTTP/1.1, such as a negative `Content-Length`; the connection closes)",
    ),
    "invalid_request": ProblemCode(
        422,
        "Invalid request",
        "the body or a parameter is malformed or out of range (also: options that contradict each "
        "other, a bad wind series, a bad height field, no free voxel)",
    ),
    "out_of_bounds": ProblemCode(
        422, "Point is outside the terrain", "a point lies outside the voxel grid, or above its ceiling"
    ),
    "below_ground": ProblemCode(
        422, "Point is below the ground", "a point's altitude is below the terrain at that spot"
    ),
    "nodata_point": ProblemCode(422, "Point is over a nodata column", "a point lies over a nodata column"),
    "not_georeferenced": ProblemCode(
        422,
        "Terrain is not georeferenced",
        "lon/lat or CRS coordinates, or an export other than GeoJSON, on a terrain without the needed CRS",
    ),
    "invalid_raster": ProblemCode(
        422,
        "Not a readable raster",
        "the uploaded file is not a raster Downwind can read (truncated, rotated, non-metric local "
        "units, no cell size, no valid height, ...)",
    ),
    "invalid_wind_field": ProblemCode(
        422,
        "Not a readable wind field",
        "an uploaded wind field (JSON, NetCDF or GRIB) does not read, has no u and v, or its arrays do "
        "not fit its axes",
    ),
    "invalid_crs": ProblemCode(
        422,
        "Invalid coordinate reference system",
        "a CRS that cannot be parsed, or one that contradicts the file's",
    ),
    "start_blocked": ProblemCode(
        422,
        "Start is inside terrain",
        "the start voxel is inside the terrain, its clearance or a no-fly volume (the detail says which)",
    ),
    "goal_blocked": ProblemCode(422, "Goal is inside terrain", "the same for the goal"),
    "no_path": ProblemCode(
        422,
        "No feasible path",
        "no feasible path joins start and goal (`figures.reason`: `wind` or `terrain`)",
    ),
    "search_limit": ProblemCode(
        422,
        "Search budget used up",
        "the search used up its expansion or time budget (`figures.limit`)",
    ),
    "terrain_not_found": ProblemCode(
        404, "Terrain not found", "no such terrain (never uploaded, or deleted)"
    ),
    "wind_not_found": ProblemCode(404, "Wind field not found", "no such wind field (never uploaded)"),
    "plan_not_found": ProblemCode(404, "Plan not found", "no such plan, or its time-to-live ran out"),
    "job_not_found": ProblemCode(
        404, "Job not found", "no such job, or it finished more than `DOWNWIND_JOB_TTL_S` ago"
    ),
    "region_not_configured": ProblemCode(
        404,
        "No region",
        "a plan without a `terrain_id`, or `GET /v1/region`, on a service without a region (`DOWNWIND_DEM`)",
    ),
    "not_found": ProblemCode(404, "Not found", "no such URL"),
    "method_not_allowed": ProblemCode(405, "Method not allowed", "the URL exists, the method does not"),
    "too_large": ProblemCode(
        413,
        "Request too large",
        "over a configured size limit (`limit`, `value` and the `setting` that sets it)",
    ),
    "unsupported_media_type": ProblemCode(
        415, "Unsupported media type", "a terrain body that is neither JSON nor multipart/form-data"
    ),
    "unauthorized": ProblemCode(401, "Unauthorized", "a missing or wrong API key"),
    "request_timeout": ProblemCode(
        408,
        "Request body too slow",
        "the request body did not arrive in time (`DOWNWIND_BODY_TIMEOUT_S` between two of its parts, "
        "`DOWNWIND_BODY_DEADLINE_S` in all); the connection is closed",
    ),
    "rate_limited": ProblemCode(
        429,
        "Too many requests",
        "over a rate limit: requests per API key (`DOWNWIND_RATE_LIMIT`) or failed authentications per "
        "address (`DOWNWIND_AUTH_FAIL_LIMIT`); retry after `Retry-After` (`limit` and `setting` say which)",
    ),
    "overloaded": ProblemCode(
        503,
        "Service overloaded",
        "every planner worker is busy and the queue is full; retry after `Retry-After`",
    ),
    "unavailable": ProblemCode(
        503,
        "Service unavailable",
        "a store, the job broker or a worker failed, not the request; retry after `Retry-After`",
    ),
}


def codes_markdown() -> str:
    """docs/api.md's table of problem codes, from :data:`CODES`."""
    rows = ["| code | status | meaning |", "|---|---:|---|"]
    rows += [f"| `{code}` | {c.status} | {c.meaning} |" for code, c in CODES.items()]
    return "\n".join(rows)


#: Core exception class -> problem code.  The only place that translates them.  Looked up in
#: order with isinstance, so a subclass comes before its base (InvalidRaster is an InvalidRequest,
#: BelowGround an OutOfBounds).
CORE_CODES: dict[type[ce.PlanningError], str] = {
    geo.InvalidRaster: "invalid_raster",
    ce.InvalidWindField: "invalid_wind_field",
    geo.InvalidCRS: "invalid_crs",
    geo.TooLarge: "too_large",
    geo.NotGeoreferenced: "not_georeferenced",
    geo.BelowGround: "below_ground",
    geo.NodataPoint: "nodata_point",
    ce.InvalidTerrain: "invalid_request",
    ce.InvalidWind: "invalid_request",
    ce.InvalidRequest: "invalid_request",
    ce.OutOfBounds: "out_of_bounds",
    ce.StartBlocked: "start_blocked",
    ce.GoalBlocked: "goal_blocked",
    ce.NoPath: "no_path",
    ce.SearchLimit: "search_limit",
}


class ApiError(Exception):
    """An error with a stable api.md ``code``; rendered as problem+json."""

    def __init__(
        self,
        code: str,
        detail: str,
        *,
        errors: list[dict[str, Any]] | None = None,
        headers: dict[str, str] | None = None,
        **extra: Any,
    ) -> None:
        super().__init__(detail)
        self.code = code
        self.status, self.title = CODES[code].status, CODES[code].title
        self.detail = detail
        self.errors = errors
        self.headers = headers or {}
        self.extra = extra

    def body(self) -> dict[str, Any]:
        """The problem object as a JSON-ready dict."""
        out: dict[str, Any] = {
            "type": TYPE_BASE + self.code.replace("_", "-"),
            "title": self.title,
            "status": self.status,
            "code": self.code,
            "detail": self.detail,
        }
        if self.errors is not None:
            out["errors"] = self.errors
        out.update(self.extra)
        return out


def too_large(
    what: str, value: int, unit: str, limit: int, setting: str, *, advice: str = "", **extra: Any
) -> ApiError:
    """413 ``too_large`` naming the setting that sets the limit, its value and the request's value.

    ``what`` says what was counted, ``unit`` in what: ``too_large("this voxel grid (413 x 301 x 400)
    needs", 49703360, "voxels", 20000000, "DOWNWIND_MAX_TERRAIN_VOXELS")`` reads
    ``DOWNWIND_MAX_TERRAIN_VOXELS = 20000000; this voxel grid (413 x 301 x 400) needs 49,703,360
    voxels``.  ``advice`` may follow (how to stay within the limit).
    """
    detail = f"{setting} = {limit}; {what} {value:,} {unit}" + (f". {advice}" if advice else "")
    return ApiError("too_large", detail, limit=limit, value=value, setting=setting, **extra)


def overloaded(why: str, retry_after_s: int) -> ApiError:
    """503 ``overloaded`` with ``Retry-After``: every planner process is busy and the queue is full."""
    return ApiError(
        "overloaded",
        f"all planner workers are busy and the queue is full ({why}); retry shortly",
        headers={"Retry-After": str(retry_after_s)},
    )


def unavailable(detail: str, retry_after_s: int) -> ApiError:
    """503 ``unavailable`` with ``Retry-After``: a store or a worker failed, not the request."""
    return ApiError("unavailable", detail, headers={"Retry-After": str(retry_after_s)})


def rate_limited(what: str, limit: str, setting: str, retry_after_s: int) -> ApiError:
    """429 ``rate_limited`` with ``Retry-After`` (seconds): ``what`` has used up ``limit``, in the
    notation of ``setting`` (``"600/minute"``)."""
    return ApiError(
        "rate_limited",
        f"{setting} = {limit}; {what} used it up; retry after {retry_after_s} s",
        headers={"Retry-After": str(retry_after_s)},
        limit=limit,
        setting=setting,
    )


def request_timeout(setting: str, limit_s: float) -> ApiError:
    """408 ``request_timeout``: the request body did not arrive within ``limit_s`` seconds."""
    return ApiError(
        "request_timeout",
        f"{setting} = {limit_s:g}; the request body did not arrive in time",
        limit=limit_s,
        setting=setting,
    )


def _json_safe(value: Any) -> Any:
    """Figures from the core, made JSON-safe (no NaN/inf, no numpy scalars)."""
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return value
    try:
        f = float(value)  # numpy scalars
    except (TypeError, ValueError):
        return str(value)
    if f.is_integer() and abs(f) < 2**53 and not isinstance(value, float):
        return int(f)
    return f if math.isfinite(f) else None


def from_core(exc: ce.PlanningError) -> ApiError:
    """Translate a core error into its api.md problem (the figures go along)."""
    code = next((c for cls, c in CORE_CODES.items() if isinstance(exc, cls)), None)
    if code is None:  # a PlanningError subclass this table does not know yet: a bug to surface
        raise exc
    errors = None
    extra: dict[str, Any] = {}
    if code in ("invalid_request", "invalid_raster", "invalid_crs"):
        field = exc.figures.get("field")
        errors = [{"loc": ["body", str(field)] if field else ["body"], "msg": exc.message}]
    if code == "too_large":  # like the service's own too_large: the limit at the top level
        extra = {
            "limit": _json_safe(exc.figures.get("limit")),
            "value": _json_safe(exc.figures.get("actual")),
            **({"setting": exc.figures["setting"]} if "setting" in exc.figures else {}),
        }
    return ApiError(code, exc.message, errors=errors, figures=_json_safe(exc.figures), **extra)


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
