"""Problem codes (docs/api.md) and the one mapping from core errors to them, with no web framework:
a planner process and a job worker map core errors to problems too, and import this alone.
:mod:`service.errors` renders them as problem+json and installs the handlers."""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import core.errors as ce
import core.geo as geo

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
