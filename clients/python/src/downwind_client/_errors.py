"""The client's exceptions: one class per stable problem ``code`` of api.md.

Every failure the client raises is a :class:`DownwindError`.  Transport
failures (refused connection, timeout) are :class:`DownwindConnectionError`;
an HTTP error answer is an :class:`APIStatusError` subclass picked by its
``code``, or, for a code this client does not know yet, by its HTTP status.
"""

from __future__ import annotations

from typing import Any

import httpx


class DownwindError(Exception):
    """Base of every error this client raises.

    ``code`` is the stable machine name, ``status`` the HTTP status (``None``
    when no answer came), ``detail`` the human explanation.
    """

    code: str = "error"
    status: int | None = None

    def __init__(self, detail: str, *, code: str | None = None, status: int | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        if code is not None:
            self.code = code
        if status is not None:
            self.status = status

    def __str__(self) -> str:
        where = f"{self.status} " if self.status is not None else ""
        return f"{where}{self.code}: {self.detail}"


class DownwindConnectionError(DownwindError):
    """No HTTP answer: the connection failed or broke."""

    code = "connection_error"


class DownwindTimeoutError(DownwindConnectionError):
    """No answer within the client's ``timeout`` (seconds)."""

    code = "timeout"


class APIStatusError(DownwindError):
    """The service answered with an HTTP error (an RFC 9457 problem).

    ``problem`` is the whole problem+json body (empty if the body was not
    JSON); ``errors`` is its list of offending fields (``loc``, ``msg``);
    ``response`` is the httpx response.
    """

    code = "http_error"

    def __init__(
        self,
        detail: str,
        *,
        code: str | None = None,
        status: int | None = None,
        problem: dict[str, Any] | None = None,
        response: httpx.Response | None = None,
    ) -> None:
        super().__init__(detail, code=code, status=status)
        self.problem: dict[str, Any] = problem or {}
        self.title: str | None = self.problem.get("title")
        self.type: str | None = self.problem.get("type")
        self.errors: list[dict[str, Any]] = list(self.problem.get("errors") or [])
        self.response = response


class JobError(DownwindError):
    """An async job (``/v1/jobs/{id}``) ended without a result; ``job`` is its last state."""

    code = "job_error"

    def __init__(self, detail: str, *, job: dict[str, Any] | None = None, code: str | None = None) -> None:
        super().__init__(detail, code=code)
        self.job: dict[str, Any] = dict(job or {})
        self.job_id: str | None = self.job.get("job_id")


class JobFailedError(JobError):
    """The job's state is ``failed``: ``problem`` is its ``error`` (a problem object, with
    ``code``, ``detail`` and maybe ``errors``), ``problem_code`` that code.  ``status`` stays
    ``None``: the service answered the poll, the job itself failed."""

    code = "job_failed"

    def __init__(self, job: dict[str, Any]) -> None:
        problem = job.get("error") if isinstance(job.get("error"), dict) else {}
        self.problem: dict[str, Any] = dict(problem or {})
        self.problem_code: str | None = self.problem.get("code")
        self.errors: list[dict[str, Any]] = list(self.problem.get("errors") or [])
        reason = self.problem.get("detail") or self.problem.get("title") or "no reason given"
        where = f"{self.problem_code}: " if self.problem_code else ""
        super().__init__(f"job {job.get('job_id', '?')} failed: {where}{reason}", job=job)


class JobCancelledError(JobError):
    """The job's state is ``cancelled`` (``DELETE /v1/jobs/{id}``, by this client or another)."""

    code = "job_cancelled"

    def __init__(self, job: dict[str, Any]) -> None:
        progress = job.get("progress") or {}
        super().__init__(
            f"job {job.get('job_id', '?')} was cancelled after {progress.get('done', '?')} of "
            f"{progress.get('total', '?')}",
            job=job,
        )


# One base per HTTP status, so that a code added to the API later still lands
# on a class a caller can catch.
class BadRequestError(APIStatusError):
    """400."""

    status = 400
    code = "bad_request"


class AuthenticationError(APIStatusError):
    """401: missing or wrong API key."""

    status = 401
    code = "unauthorized"


class ForbiddenError(APIStatusError):
    """403."""

    status = 403
    code = "forbidden"


class NotFoundError(APIStatusError):
    """404: a terrain, plan, job or path that does not exist (or has expired)."""

    status = 404
    code = "not_found"


class MethodNotAllowedError(APIStatusError):
    """405."""

    status = 405
    code = "method_not_allowed"


class PayloadTooLargeError(APIStatusError):
    """413: over a configured size limit; ``detail`` gives the limit."""

    status = 413
    code = "too_large"


class UnsupportedMediaTypeError(APIStatusError):
    """415: a body type the service does not take (for example multipart before it takes rasters)."""

    status = 415
    code = "unsupported_media_type"


class UnprocessableEntityError(APIStatusError):
    """422: a request that is well-formed but cannot be planned."""

    status = 422
    code = "unprocessable"


class RateLimitError(APIStatusError):
    """429: too many requests."""

    status = 429
    code = "rate_limited"


class InternalServerError(APIStatusError):
    """500 and other 5xx answers without a more specific class."""

    status = 500
    code = "internal_error"


class ServiceUnavailableError(InternalServerError):
    """503: the service is overloaded or a dependency is down (retried)."""

    status = 503
    code = "unavailable"


# One class per stable api.md code.
class MalformedBodyError(BadRequestError):
    """400 ``malformed_body``: the request's body does not parse (a bug in the caller, not its data)."""

    code = "malformed_body"


class InvalidRequestError(UnprocessableEntityError):
    """422 ``invalid_request``: validation failed; see ``errors``."""

    code = "invalid_request"


class InvalidRasterError(InvalidRequestError):
    """422 ``invalid_raster``: the uploaded DEM is not a raster the service can read."""

    code = "invalid_raster"


class InvalidCrsError(InvalidRequestError):
    """422 ``invalid_crs``: a CRS that cannot be parsed, or one that contradicts the file's."""

    code = "invalid_crs"


class WindNotFoundError(NotFoundError):
    """404 ``wind_not_found``."""

    code = "wind_not_found"


class InvalidWindFieldError(InvalidRequestError):
    """422 ``invalid_wind_field``: an uploaded wind field (JSON, NetCDF or GRIB) does not read."""

    code = "invalid_wind_field"


class TerrainNotFoundError(NotFoundError):
    """404 ``terrain_not_found``."""

    code = "terrain_not_found"


class PlanNotFoundError(NotFoundError):
    """404 ``plan_not_found`` (unknown, or its time-to-live ran out)."""

    code = "plan_not_found"


class JobNotFoundError(NotFoundError):
    """404 ``job_not_found``."""

    code = "job_not_found"


class RegionNotConfiguredError(NotFoundError):
    """404 ``region_not_configured``: a plan without a terrain (or ``region()``) on a service that has
    no region."""

    code = "region_not_configured"


class NotGeoreferencedError(UnprocessableEntityError):
    """422 ``not_georeferenced``: the request needs a georeferenced terrain."""

    code = "not_georeferenced"


class OutOfBoundsError(UnprocessableEntityError):
    """422 ``out_of_bounds``: a start or goal outside the voxel grid."""

    code = "out_of_bounds"


class BelowGroundError(OutOfBoundsError):
    """422 ``below_ground``: a point's altitude is below the terrain at that spot."""

    code = "below_ground"


class NodataPointError(OutOfBoundsError):
    """422 ``nodata_point``: a point lies over a nodata column of the DEM."""

    code = "nodata_point"


class StartBlockedError(UnprocessableEntityError):
    """422 ``start_blocked``: the start is inside the terrain or its clearance."""

    code = "start_blocked"


class GoalBlockedError(UnprocessableEntityError):
    """422 ``goal_blocked``: the goal is inside the terrain or its clearance."""

    code = "goal_blocked"


class NoPathError(UnprocessableEntityError):
    """422 ``no_path``: no feasible path; ``detail`` says why."""

    code = "no_path"


class SearchLimitError(UnprocessableEntityError):
    """422 ``search_limit``: the expansion or time budget ran out."""

    code = "search_limit"


class TooLargeError(PayloadTooLargeError):
    """413 ``too_large``."""

    code = "too_large"


class UnauthorizedError(AuthenticationError):
    """401 ``unauthorized``."""

    code = "unauthorized"


class RequestTimeoutError(APIStatusError):
    """408 ``request_timeout``: the request body did not reach the service in time."""

    status = 408
    code = "request_timeout"


class RateLimitedError(RateLimitError):
    """429 ``rate_limited``."""

    code = "rate_limited"


class OverloadedError(ServiceUnavailableError):
    """503 ``overloaded``: busy; the answer carries ``Retry-After``."""

    code = "overloaded"


class UnavailableError(ServiceUnavailableError):
    """503 ``unavailable``: a dependency (such as the store) is down."""

    code = "unavailable"


ERROR_CLASSES: dict[str, type[APIStatusError]] = {
    cls.code: cls
    for cls in (
        MalformedBodyError,
        InvalidRequestError,
        InvalidRasterError,
        InvalidCrsError,
        InvalidWindFieldError,
        TerrainNotFoundError,
        WindNotFoundError,
        PlanNotFoundError,
        JobNotFoundError,
        RegionNotConfiguredError,
        NotFoundError,
        MethodNotAllowedError,
        UnsupportedMediaTypeError,
        NotGeoreferencedError,
        OutOfBoundsError,
        BelowGroundError,
        NodataPointError,
        StartBlockedError,
        GoalBlockedError,
        NoPathError,
        SearchLimitError,
        TooLargeError,
        UnauthorizedError,
        RequestTimeoutError,
        RateLimitedError,
        OverloadedError,
        UnavailableError,
    )
}

STATUS_CLASSES: dict[int, type[APIStatusError]] = {
    400: BadRequestError,
    401: AuthenticationError,
    403: ForbiddenError,
    404: NotFoundError,
    405: MethodNotAllowedError,
    408: RequestTimeoutError,
    413: PayloadTooLargeError,
    415: UnsupportedMediaTypeError,
    422: UnprocessableEntityError,
    429: RateLimitError,
    500: InternalServerError,
    503: ServiceUnavailableError,
}


def error_from_response(response: httpx.Response) -> APIStatusError:
    """Build the exception for an HTTP error ``response`` (status >= 400).

    The class comes from the problem's ``code`` if this client knows it, else
    from the status; a body that is not a JSON object still gives an error.
    """
    problem: dict[str, Any] = {}
    try:
        body = response.json()
        if isinstance(body, dict):
            problem = body
    except ValueError:
        pass
    status = response.status_code
    code = problem.get("code") if isinstance(problem.get("code"), str) else None
    cls = ERROR_CLASSES.get(code or "")
    if cls is None:
        cls = STATUS_CLASSES.get(status) or (InternalServerError if status >= 500 else APIStatusError)
    detail = problem.get("detail") or problem.get("title") or response.reason_phrase or f"HTTP {status}"
    if not isinstance(detail, str):
        detail = str(detail)  # FastAPI's default 422 puts a list in "detail"
    return cls(detail, code=code or cls.code, status=status, problem=problem, response=response)
