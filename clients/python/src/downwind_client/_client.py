"""The sync :class:`Client` and the :class:`AsyncClient`.

Both send every request through one choke point, ``_request``, which adds the
headers, retries a 503 (and a 429 of the per-client rate limit) after its
``Retry-After``, and turns each transport or
status failure into this package's exceptions (``_errors``).
"""

from __future__ import annotations

import asyncio
import email.utils
import json as jsonlib
import os
import time
from collections.abc import AsyncIterator, Callable, Iterable, Iterator, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, cast

import httpx

from downwind_client import _bodies
from downwind_client._errors import (
    DownwindConnectionError,
    DownwindError,
    DownwindTimeoutError,
    JobCancelledError,
    JobFailedError,
    error_from_response,
)
from downwind_client._models import (
    BatchResults,
    Health,
    Job,
    Matrix,
    Plan,
    TelemetrySample,
    TerrainInfo,
    WindEstimate,
    WindFieldInfo,
)

__all__ = ["AsyncClient", "Client", "DEFAULT_BASE_URL", "JobProgressCallback", "ProgressCallback"]

DEFAULT_BASE_URL = "http://127.0.0.1:8000"
DEFAULT_TIMEOUT_S = 60.0
DEFAULT_MAX_RETRIES = 2
DEFAULT_MAX_RETRY_WAIT_S = 30.0
_CHUNK = 64 * 1024
USER_AGENT = "downwind-client/0.1.0"

#: ``progress(sent_bytes, total_bytes)``, called as an upload body is sent.
ProgressCallback = Callable[[int, int], None]

#: ``on_progress(done, total, state)``, called by ``wait_for_job`` when a job's progress or state changes.
JobProgressCallback = Callable[[int, int, str], None]

JobRef = str | Mapping[str, Any]

_MULTIPART_SUFFIXES = {".asc", ".tif", ".tiff"}


def _job_id(job: JobRef) -> str:
    """A job's id, from the id itself or a job body (the 202 of an async call)."""
    if isinstance(job, Mapping):
        if not isinstance(job.get("job_id"), str):
            raise ValueError(f"not a job: {dict(job)!r}")
        return cast(str, job["job_id"])
    return job


class _JobWatch:
    """The bookkeeping of ``wait_for_job``, shared by the sync and async clients."""

    def __init__(self, job: JobRef, poll_s: float, timeout_s: float | None, clock: Callable[[], float]):
        if poll_s < 0:
            raise ValueError("poll_s must be >= 0")
        self.job_id = _job_id(job)
        self.poll_s, self.timeout_s, self.clock = poll_s, timeout_s, clock
        self.deadline = None if timeout_s is None else clock() + timeout_s
        self.seen: tuple[int, int, str] | None = None

    def step(self, job: Job, on_progress: JobProgressCallback | None) -> tuple[bool, float]:
        """``(finished, seconds to wait)`` after one poll; raises when the job failed, was
        cancelled, or the deadline passed."""
        state = str(job.get("state"))
        progress: Mapping[str, Any] = job.get("progress") or {}
        now = (int(progress.get("done") or 0), int(progress.get("total") or 0), state)
        if on_progress is not None and now != self.seen:
            on_progress(*now)
        self.seen = now
        if state == "done":
            return True, 0.0
        if state == "failed":
            raise JobFailedError(dict(job))
        if state == "cancelled":
            raise JobCancelledError(dict(job))
        if self.deadline is None:
            return False, self.poll_s
        remaining = self.deadline - self.clock()
        if remaining <= 0:
            raise DownwindTimeoutError(
                f"job {self.job_id} is still {state} ({now[0]} of {now[1]} done) after {self.timeout_s} s; "
                "it goes on running on the service (cancel_job stops it)"
            )
        return False, min(self.poll_s, remaining)


def _rate_limited(response: httpx.Response) -> bool:
    """Whether ``response`` is the per-client rate limit's 429 (docs/api.md "Rate limits")."""
    if response.status_code != 429:
        return False
    try:
        body = response.json()
    except ValueError:
        return False
    return isinstance(body, dict) and body.get("setting") == "DOWNWIND_RATE_LIMIT"


def _retry_after_s(response: httpx.Response) -> float | None:
    """``Retry-After`` in seconds: delta-seconds or an HTTP date; None if absent or unreadable."""
    value = response.headers.get("retry-after")
    if not value:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    return max(0.0, (when - datetime.now(UTC)).total_seconds())


class _SyncProgressStream:
    """An upload body sent in chunks, reporting progress; fresh per attempt."""

    def __init__(self, data: bytes, progress: ProgressCallback) -> None:
        self.data, self.progress = data, progress

    def __iter__(self) -> Iterator[bytes]:
        total = len(self.data)
        self.progress(0, total)
        for offset in range(0, total, _CHUNK):
            chunk = self.data[offset : offset + _CHUNK]
            yield chunk
            self.progress(offset + len(chunk), total)


class _AsyncProgressStream(_SyncProgressStream):
    async def __aiter__(self) -> AsyncIterator[bytes]:
        for chunk in self.__iter__():
            yield chunk


_WIND_FILE_SUFFIXES = {
    ".nc": "application/x-netcdf",
    ".nc4": "application/x-netcdf",
    ".grib": "application/x-grib",
    ".grib2": "application/x-grib",
    ".grb": "application/x-grib",
    ".grb2": "application/x-grib",
}


def wind_file_body(path: str | os.PathLike[str]) -> tuple[bytes, str]:
    """Encode a wind field file for ``POST /v1/winds``: ``(body, content_type)``.  A ``.json`` file
    is the JSON field itself; NetCDF and GRIB files go as ``multipart/form-data``, field ``file``."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".json":
        return p.read_bytes(), "application/json"
    if suffix not in _WIND_FILE_SUFFIXES:
        raise ValueError(f"{p}: unsupported wind file type {suffix!r} (use .json, .nc or .grib2)")
    request = httpx.Request(
        "POST",
        "http://upload.invalid/",
        files={"file": (p.name, p.read_bytes(), _WIND_FILE_SUFFIXES[suffix])},
    )
    return request.read(), request.headers["content-type"]


def terrain_file_body(path: str | os.PathLike[str], params: Mapping[str, Any]) -> tuple[bytes, str]:
    """Encode a terrain file for ``POST /v1/terrains``: ``(body, content_type)``.

    - ``.json``: a list of rows of heights (m), or an object with ``heights_m``
      (and optionally voxel parameters, which ``params`` override);
    - ``.npy``: a 2-D array of heights (m), ``[j][i]`` (needs numpy);
    - ``.asc`` (ESRI ASCII grid), ``.tif``/``.tiff`` (GeoTIFF): sent as
      ``multipart/form-data`` with the raster in the field ``file`` and the
      parameters as form fields, as api.md says.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in _MULTIPART_SUFFIXES:
        data = {
            k: ("" if v is None else jsonlib.dumps(v) if isinstance(v, list | dict) else str(v))
            for k, v in params.items()
        }
        ctype = "image/tiff" if suffix in {".tif", ".tiff"} else "text/plain"
        request = httpx.Request(
            "POST", "http://upload.invalid/", data=data, files={"file": (p.name, p.read_bytes(), ctype)}
        )
        return request.read(), request.headers["content-type"]
    if suffix == ".json":
        loaded = jsonlib.loads(p.read_text())
        body = dict(loaded) if isinstance(loaded, dict) else {"heights_m": loaded}
        if "heights_m" not in body:
            raise ValueError(f"{p}: a JSON terrain is a list of rows or an object with 'heights_m'")
    elif suffix == ".npy":
        try:
            import numpy as np
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise DownwindError("reading .npy needs numpy: pip install 'downwind-client[plot]'") from exc
        arr = np.load(p, allow_pickle=False)
        if arr.ndim != 2:
            raise ValueError(f"{p}: expected a 2-D height array, got shape {arr.shape}")
        body = {"heights_m": _bodies.heights_list(arr.astype(float))}
    else:
        raise ValueError(f"{p}: unsupported terrain file type {suffix!r} (use .npy, .json, .asc or .tif)")
    dem_only = sorted(set(params) & {"resampling", "crs"})
    if dem_only:
        raise ValueError(f"{p}: {', '.join(dem_only)} apply to DEM files (.asc, .tif) only")
    body.update(params)
    return jsonlib.dumps(body, allow_nan=False).encode(), "application/json"


def asc_json_body(path: str | os.PathLike[str], params: Mapping[str, Any]) -> bytes:
    """An ESRI ASCII grid as a JSON ``POST /v1/terrains`` body (heights in metres).

    The grid's first row is its northern edge, so rows are reversed (ours run
    south to north); ``NODATA_value`` cells become ``null``; ``cellsize``
    gives ``cell_m`` unless ``params`` has one.  The georeference is dropped.
    """
    header: dict[str, str] = {}
    rows: list[list[float | None]] = []
    for line in Path(path).read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0][0].isalpha():
            header[parts[0].lower()] = parts[1]
            continue
        rows.append([float(v) for v in parts])
    nodata = float(header["nodata_value"]) if "nodata_value" in header else None
    heights = [[None if v == nodata else v for v in row] for row in reversed(rows)]
    body: dict[str, Any] = {"heights_m": heights}
    if "cellsize" in header:
        body["cell_m"] = float(header["cellsize"])
    body.update({k: v for k, v in params.items() if k not in ("resampling", "crs")})  # DEM-only fields
    return jsonlib.dumps(body, allow_nan=False).encode()


def _multipart_refused(exc: DownwindError) -> bool:
    """True when a service refused a multipart body as such (415, or a 422 on
    the body as a whole): it predates raster uploads."""
    status = getattr(exc, "status", None)
    if status == 415:
        return True
    errors = getattr(exc, "errors", None) or []
    return status == 422 and bool(errors) and all(list(e.get("loc") or []) == ["body"] for e in errors)


def _heights_of(result: Any) -> list[list[float | None]]:
    if isinstance(result, dict) and isinstance(result.get("heights_m"), list):
        return cast("list[list[float | None]]", result["heights_m"])
    if isinstance(result, list):
        return cast("list[list[float | None]]", result)
    raise DownwindError("the heights answer has no 'heights_m'", code="invalid_response")


def _raise_unless_asc_fallback(path: str | os.PathLike[str], exc: DownwindError) -> None:
    """Re-raise ``exc`` unless it is a multipart refusal that JSON can work around (``.asc``)."""
    suffix = Path(path).suffix.lower()
    if not _multipart_refused(exc):
        raise exc
    if suffix in {".tif", ".tiff"}:
        raise DownwindError(
            f"this service does not take GeoTIFF uploads (multipart/form-data) yet: {exc.detail}",
            code=exc.code,
            status=exc.status,
        ) from exc
    if suffix != ".asc":
        raise exc


def _view_compare(compare_classic: bool) -> dict[str, str]:
    return {"compare": "classic"} if compare_classic else {}


class _BaseClient:
    """Configuration shared by :class:`Client` and :class:`AsyncClient`."""

    def __init__(
        self,
        base_url: str | None = None,
        *,
        api_key: str | None = None,
        timeout: float | httpx.Timeout | None = DEFAULT_TIMEOUT_S,
        max_retries: int = DEFAULT_MAX_RETRIES,
        max_retry_wait_s: float = DEFAULT_MAX_RETRY_WAIT_S,
        headers: Mapping[str, str] | None = None,
    ) -> None:
        self.base_url = (base_url or os.environ.get("DOWNWIND_URL") or DEFAULT_BASE_URL).rstrip("/")
        self.api_key = api_key if api_key is not None else os.environ.get("DOWNWIND_API_KEY")
        self.timeout = timeout
        if max_retries < 0:
            raise ValueError("max_retries must be >= 0")
        self.max_retries = max_retries
        self.max_retry_wait_s = max_retry_wait_s
        self._extra_headers = dict(headers or {})

    @staticmethod
    def _clock() -> float:
        """Monotonic seconds, for ``wait_for_job``'s deadline (tests replace it)."""
        return time.monotonic()

    def _headers(self, extra: Mapping[str, str] | None = None) -> dict[str, str]:
        h = {"Accept": "application/json, application/problem+json", "User-Agent": USER_AGENT}
        if self.api_key:
            # The service accepts either header; sending both suits proxies that strip one.
            h["Authorization"] = f"Bearer {self.api_key}"
            h["X-API-Key"] = self.api_key
        h.update(self._extra_headers)
        h.update(extra or {})
        return h

    def _retry_wait_s(self, response: httpx.Response, attempt: int) -> float | None:
        """Seconds to wait before retrying ``response``, or None to give up: a 503, or a 429 of the
        per-client limit (``DOWNWIND_RATE_LIMIT``; one for failed authentication is not worth waiting
        out, the key is wrong)."""
        if attempt >= self.max_retries:
            return None
        if response.status_code != 503 and not _rate_limited(response):
            return None
        wait = _retry_after_s(response)
        if wait is None:
            wait = 0.5 * 2**attempt  # no Retry-After: exponential back-off
        return min(wait, self.max_retry_wait_s)

    def _request_kwargs(
        self,
        method: str,
        path: str,
        *,
        json: Any = None,
        content: bytes | None = None,
        params: Mapping[str, Any] | None = None,
        headers: Mapping[str, str] | None = None,
    ) -> dict[str, Any]:
        kw: dict[str, Any] = {
            "method": method,
            "url": f"{self.base_url}{path}",
            "headers": self._headers(headers),
            "timeout": self.timeout,
        }
        if json is not None:
            kw["content"] = jsonlib.dumps(json, allow_nan=False).encode()
            kw["headers"].setdefault("Content-Type", "application/json")
        elif content is not None:
            kw["content"] = content
        if params:
            kw["params"] = dict(params)
        return kw

    @staticmethod
    def _decode(response: httpx.Response) -> Any:
        if response.status_code >= 400:
            raise error_from_response(response)
        if response.status_code == 204 or not response.content:
            return None
        ctype = response.headers.get("content-type", "")
        if "json" in ctype:
            try:
                return response.json()
            except ValueError as exc:
                raise DownwindError(
                    f"the service sent invalid JSON: {exc}",
                    code="invalid_response",
                    status=response.status_code,
                ) from exc
        return response.text

    @staticmethod
    def _transport_error(exc: httpx.TransportError, url: str) -> DownwindConnectionError:
        if isinstance(exc, httpx.TimeoutException):
            return DownwindTimeoutError(f"no answer from {url} in time ({type(exc).__name__})")
        return DownwindConnectionError(f"cannot reach {url}: {exc or type(exc).__name__}")


class Client(_BaseClient):
    """Synchronous client of the Downwind HTTP API v1.

    Parameters
    ----------
    base_url:
        The service's root, e.g. ``http://127.0.0.1:8000``; default
        ``$DOWNWIND_URL``, else ``http://127.0.0.1:8000``.
    api_key:
        Sent as ``Authorization: Bearer`` and ``X-API-Key``; default ``$DOWNWIND_API_KEY``.
    timeout:
        Seconds (or an ``httpx.Timeout``) for each request; ``None`` waits forever.
    max_retries:
        How many times a 503 answer is retried (0: never).
    max_retry_wait_s:
        Cap on one wait between retries, in seconds, whatever ``Retry-After`` says.
    http_client:
        An ``httpx.Client`` to send through (for tests: one with a
        ``MockTransport`` or the ASGI app); it is not closed by :meth:`close`.

    Example
    -------
    >>> with Client("http://127.0.0.1:8000") as dw:          # doctest: +SKIP
    ...     t = dw.upload_terrain([[0, 0], [0, 0]])
    ...     p = dw.plan(t["terrain_id"], (0, 0, 2), (1, 1, 2))
    """

    def __init__(
        self,
        base_url: str | None = None,
        *,
        api_key: str | None = None,
        timeout: float | httpx.Timeout | None = DEFAULT_TIMEOUT_S,
        max_retries: int = DEFAULT_MAX_RETRIES,
        max_retry_wait_s: float = DEFAULT_MAX_RETRY_WAIT_S,
        headers: Mapping[str, str] | None = None,
        http_client: httpx.Client | None = None,
    ) -> None:
        super().__init__(
            base_url,
            api_key=api_key,
            timeout=timeout,
            max_retries=max_retries,
            max_retry_wait_s=max_retry_wait_s,
            headers=headers,
        )
        self._owns_http = http_client is None
        self._http = http_client if http_client is not None else httpx.Client()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the connection pool, unless it was injected."""
        if self._owns_http:
            self._http.close()

    @staticmethod
    def _sleep(seconds: float) -> None:
        time.sleep(seconds)

    def _request(
        self,
        method: str,
        path: str,
        *,
        json: Any = None,
        content: bytes | None = None,
        params: Mapping[str, Any] | None = None,
        headers: Mapping[str, str] | None = None,
        progress: ProgressCallback | None = None,
    ) -> Any:
        """Send one API call: the only place that talks to the network."""
        kw = self._request_kwargs(method, path, json=json, content=content, params=params, headers=headers)
        body = kw.get("content")
        if progress is not None and body is not None:
            kw["headers"]["Content-Length"] = str(len(body))
        attempt = 0
        while True:
            if progress is not None and body is not None:
                kw["content"] = _SyncProgressStream(body, progress)
            try:
                response = self._http.request(**kw)
            except httpx.TransportError as exc:
                raise self._transport_error(exc, kw["url"]) from exc
            wait = self._retry_wait_s(response, attempt)
            if wait is None:
                return self._decode(response)
            response.close()
            self._sleep(wait)
            attempt += 1

    # -- terrains ---------------------------------------------------------------------------------
    def upload_terrain(
        self,
        heights_m: Any,
        *,
        cell_m: float | None = None,
        dz_m: float | None = None,
        z_max_m: float | None = None,
        clearance_m: float | None = None,
        side_rule: str | None = None,
        max_agl_m: float | None = None,
        progress: ProgressCallback | None = None,
    ) -> TerrainInfo:
        """Voxelise and store a height field (``POST /v1/terrains``).

        ``heights_m`` is a 2-D array or list of rows, ``heights_m[j][i]`` in
        metres (i east, j north, row 0 south).  ``cell_m`` (horizontal cell)
        and ``dz_m`` (voxel height), ``z_max_m`` (ceiling), ``clearance_m``
        and ``max_agl_m`` are metres; omitted ones take the service's
        defaults (the paper's 10, 10, 200, 10, none).  Uploading the same
        content twice returns the same id with ``created: False``.
        """
        body = {
            "heights_m": _bodies.heights_list(heights_m),
            **_bodies.voxel_params(cell_m, dz_m, z_max_m, clearance_m, side_rule, max_agl_m),
        }
        data = jsonlib.dumps(body, allow_nan=False).encode()
        return cast(
            TerrainInfo,
            self._request(
                "POST",
                "/v1/terrains",
                content=data,
                headers={"Content-Type": "application/json"},
                progress=progress,
            ),
        )

    def upload_terrain_file(
        self,
        path: str | os.PathLike[str],
        *,
        cell_m: float | None = None,
        dz_m: float | None = None,
        z_max_m: float | None = None,
        clearance_m: float | None = None,
        side_rule: str | None = None,
        max_agl_m: float | None = None,
        resampling: str | None = None,
        crs: str | None = None,
        nofly: Sequence[Mapping[str, Any]] | None = None,
        progress: ProgressCallback | None = None,
    ) -> TerrainInfo:
        """Upload a terrain file (``.npy``, ``.json``, ``.asc``, ``.tif``); see
        :func:`terrain_file_body`.  Parameters as :meth:`upload_terrain` (metres);
        for a DEM (``.asc``, ``.tif``) ``cell_m`` is the resampling target (default: the
        file's own), ``resampling`` the method (``bilinear``, ``nearest``, ...), ``crs``
        the CRS of a file without one (``"EPSG:4326"``), and ``nofly`` no-fly volumes
        (api.md ``NoFlyVolume`` objects) for any file type.

        A service that does not take multipart rasters yet gets an ``.asc``
        grid as JSON heights instead (:func:`asc_json_body`).
        """
        params = _bodies.voxel_params(cell_m, dz_m, z_max_m, clearance_m, side_rule, max_agl_m)
        params.update(_bodies.dem_params(resampling, crs, nofly))
        content, ctype = terrain_file_body(path, params)
        try:
            return cast(
                TerrainInfo,
                self._request(
                    "POST",
                    "/v1/terrains",
                    content=content,
                    headers={"Content-Type": ctype},
                    progress=progress,
                ),
            )
        except DownwindError as exc:
            _raise_unless_asc_fallback(path, exc)
        return cast(
            TerrainInfo,
            self._request(
                "POST",
                "/v1/terrains",
                content=asc_json_body(path, params),
                headers={"Content-Type": "application/json"},
                progress=progress,
            ),
        )

    def get_terrain(self, terrain_id: str) -> TerrainInfo:
        """A stored terrain's metadata (``GET /v1/terrains/{id}``)."""
        return cast(TerrainInfo, self._request("GET", f"/v1/terrains/{terrain_id}"))

    def upload_wind_file(self, path: str | os.PathLike[str]) -> WindFieldInfo:
        """Store a gridded wind field (``POST /v1/winds``): a ``.json`` field as api.md gives it, or a
        NetCDF (``.nc``) or GRIB (``.grib``, ``.grib2``, ``.grb``) file; its ``wind_id`` goes in a
        plan's ``wind_id``."""
        content, ctype = wind_file_body(path)
        return cast(
            WindFieldInfo,
            self._request("POST", "/v1/winds", content=content, headers={"Content-Type": ctype}),
        )

    def get_wind(self, wind_id: str) -> WindFieldInfo:
        """A stored wind field's description (``GET /v1/winds/{id}``)."""
        return cast(WindFieldInfo, self._request("GET", f"/v1/winds/{wind_id}"))

    def region(self) -> dict[str, Any]:
        """The service's region (``GET /v1/region``): its CRS, bounds in lon/lat, resolution and the
        voxel settings of its tiles; :class:`NotFoundError` where the service has none."""
        return cast(dict[str, Any], self._request("GET", "/v1/region"))

    def get_terrain_heights(self, terrain_id: str) -> list[list[float | None]]:
        """A stored terrain's height field in metres, ``[j][i]``
        (``GET /v1/terrains/{id}/heights``; not in api.md v1 yet, so a service
        without it answers 404)."""
        result = self._request("GET", f"/v1/terrains/{terrain_id}/heights")
        return _heights_of(result)

    def delete_terrain(self, terrain_id: str) -> None:
        """Remove a stored terrain (``DELETE /v1/terrains/{id}``, 204)."""
        self._request("DELETE", f"/v1/terrains/{terrain_id}")

    # -- plans ------------------------------------------------------------------------------------
    def plan(
        self,
        terrain_id: str | None,
        start: _bodies.Point,
        goal: _bodies.Point,
        *,
        wind: _bodies.WindLike = None,
        interpolation: str = "step",
        shear: float | str | Mapping[str, Any] | None = None,
        wind_id: str | None = None,
        depart_at: str | None = None,
        objective: str | None = None,
        lambdas: Sequence[float] | None = None,
        heuristic: str | None = None,
        wind_cost: str | None = None,
        neighborhood: str | None = None,
        flight_model: str | None = None,
        airspeed_mps: float | Sequence[float] | Mapping[str, float] | None = None,
        r1_j_per_m: float | None = None,
        r2_j_per_m: float | None = None,
        power_w: float | None = None,
        aircraft: Mapping[str, Any] | None = None,
        compare_classic: bool | None = None,
        path: str | None = None,
        extra: Mapping[str, Any] | None = None,
    ) -> Plan:
        """Plan a transit (``POST /v1/plans``).

        ``terrain_id``: an uploaded terrain, or None to plan on the service's
        region.  ``start``/``goal``: a grid index ``(i, j, k)`` or a point object
        (``{"position_m": [x, y, z]}`` in metres, :func:`lonlat_point`).  ``wind``: a vector in m/s, a
        list of ``(t_s, (wx, wy, wz))`` (seconds, m/s), a wind object, or the
        CLI string ``"0:1,1,1;20:-1,1,0"``; ``interpolation`` ``step`` or
        ``linear``; ``shear`` a power-law exponent (``0.14``), ``"log:0.03"`` or a shear object
        (the samples then hold at 10 m above the ground); ``wind_id`` a field from
        :meth:`upload_wind_file` instead, ``depart_at`` (ISO 8601, UTC) its departure.
        ``lambdas`` = (λ1, λ2), summing to 1.  ``airspeed_mps``
        in m/s, ``r1_j_per_m``/``r2_j_per_m`` in J/m, ``power_w`` in W; ``aircraft`` the other
        aircraft fields as the API names them (``profile``, ``battery_wh``, ...).
        Options left ``None`` take the service's (the paper's) defaults;
        ``extra`` adds fields this client has no argument for.
        """
        body = _bodies.plan_body(
            terrain_id,
            start,
            goal,
            wind=wind,
            interpolation=interpolation,
            shear=shear,
            wind_id=wind_id,
            depart_at=depart_at,
            objective=objective,
            lambdas=lambdas,
            heuristic=heuristic,
            wind_cost=wind_cost,
            neighborhood=neighborhood,
            flight_model=flight_model,
            airspeed_mps=airspeed_mps,
            r1_j_per_m=r1_j_per_m,
            r2_j_per_m=r2_j_per_m,
            power_w=power_w,
            aircraft=aircraft,
            compare_classic=compare_classic,
            path=path,
            extra=extra,
        )
        return cast(Plan, self._request("POST", "/v1/plans", json=body))

    def plan_request(self, body: Mapping[str, Any]) -> Plan:
        """Send a ready-made ``POST /v1/plans`` body (as in the curl examples)."""
        return cast(Plan, self._request("POST", "/v1/plans", json=dict(body)))

    def get_plan(self, plan_id: str) -> Plan:
        """A stored plan again (``GET /v1/plans/{id}``), until its time-to-live runs out."""
        return cast(Plan, self._request("GET", f"/v1/plans/{plan_id}"))

    def export_plan(self, plan_id: str, format: str = "geojson") -> str:
        """A plan in another tool's format (``GET /v1/plans/{id}/export``):
        ``geojson``, ``qgc-plan``, ``wpl`` or ``kml``; returned as text."""
        result = self._request("GET", f"/v1/plans/{plan_id}/export", params={"format": format})
        return result if isinstance(result, str) else jsonlib.dumps(result, indent=2)

    def view(self, plan_id: str, *, compare_classic: bool = False, standalone: bool = True) -> str:
        """The plan viewer's HTML page (``GET /v1/plans/{id}/view``).

        ``compare_classic`` draws the classic A*'s path beside the plan's; ``standalone`` (the
        default) inlines the page's scripts (about 5 MB), so the page opens as a file, offline.
        """
        params = {"standalone": "true" if standalone else "false", **_view_compare(compare_classic)}
        return str(self._request("GET", f"/v1/plans/{plan_id}/view", params=params))

    # -- many transits (docs/fleet.md) ------------------------------------------------------------
    def plan_batch(
        self,
        terrain_id: str,
        items: Iterable[Mapping[str, Any]],
        *,
        defaults: Mapping[str, Any] | None = None,
        detail: str = "full",
        async_: bool = False,
    ) -> BatchResults | Job:
        """Plan many transits on one terrain (``POST /v1/plans/batch``).

        ``items``: mappings with ``id`` (default: the item's position), ``start`` and ``goal``
        (as :meth:`plan` takes them: ``(i, j, k)`` or a point object) and any plan field that
        replaces the default's, either as :meth:`plan`'s keyword (``objective="time"``,
        ``lambdas=(0.6, 0.4)``, ``airspeed_mps=7``) or as the API field (``weights``,
        ``aircraft``, ``max_expansions``).  ``defaults``: plan fields for every item, the same way.
        ``detail``: ``full`` (each plan as :meth:`plan` returns it) or ``summary``
        (``plan_id``, ``metrics``, ``search``).

        Returns the results (``results`` in the items' order, each with ``id`` and ``ok``; a
        failed item is a problem object in its slot, not an exception), or with
        ``async_=True`` the queued job: pass it to :meth:`wait_for_job`.
        """
        body = _bodies.batch_body(terrain_id, items, defaults=defaults, detail=detail, async_=async_)
        return cast("BatchResults | Job", self._request("POST", "/v1/plans/batch", json=body))

    def matrix(
        self,
        terrain_id: str,
        points: Iterable[_bodies.Point] | None = None,
        *,
        sources: Iterable[_bodies.Point] | None = None,
        destinations: Iterable[_bodies.Point] | None = None,
        method: str = "auto",
        async_: bool = False,
        accuracy: str = "exact",
        path: str = "waypoints",
        **plan_fields: Any,
    ) -> Matrix | Job:
        """Flight time (s), distance energy (J) and track length (m) between every source and
        destination (``POST /v1/matrix``): ``points`` serve as both, or give ``sources`` and
        ``destinations``.  ``plan_fields``: :meth:`plan`'s keywords that apply (``wind``,
        ``interpolation``, ``objective``, ``lambdas``, ``heuristic``, ``wind_cost``,
        ``neighborhood``, ``flight_model``, ``airspeed_mps``, ``r1_j_per_m``, ``r2_j_per_m``,
        ``power_w``) or API fields (``max_expansions``, ``deadline_s``).  ``method``: ``auto``
        or ``pairwise``.  ``accuracy``: ``exact`` (every cell the single plan's) or ``bounded``
        (objective ``time``: each cell a path of least time, not always the single plan's among
        equally fast ones, with a proven lower bound in ``flight_time_lower_s``).  ``path``:
        ``waypoints`` (each cell the lattice path's figures) or ``legs`` (the straight legs'
        figures, as :meth:`plan` with ``path="legs"`` reports; accuracy ``exact``).  With an
        aircraft's energy model ``energy_wh`` holds each cell's energy (Wh).  ``airspeed_mps`` may
        be a list or a range ``{"min_mps", "max_mps", "step_mps"}`` (m/s; accuracy ``exact``): each
        pair is then planned at its own best, which ``airspeed_mps`` names per cell.  Returns the
        matrices (``None`` where a pair has no result, the reason in ``unreachable``), or with
        ``async_=True`` the queued job.
        """
        body = _bodies.matrix_body(
            terrain_id,
            points,
            sources=sources,
            destinations=destinations,
            method=method,
            async_=async_,
            accuracy=accuracy,
            path=path,
            **plan_fields,
        )
        return cast("Matrix | Job", self._request("POST", "/v1/matrix", json=body))

    def get_job(self, job_id: JobRef) -> Job:
        """An async job's state, progress and, once done, result (``GET /v1/jobs/{id}``);
        ``job_id`` is the id or the job body."""
        return cast(Job, self._request("GET", f"/v1/jobs/{_job_id(job_id)}"))

    def cancel_job(self, job_id: JobRef) -> Job:
        """Cancel a queued or running job (``DELETE /v1/jobs/{id}``); returns the job (``cancelled``,
        or as it was if it had finished)."""
        return cast(Job, self._request("DELETE", f"/v1/jobs/{_job_id(job_id)}"))

    def wait_for_job(
        self,
        job_id: JobRef,
        *,
        poll_s: float = 0.5,
        timeout_s: float | None = None,
        on_progress: JobProgressCallback | None = None,
    ) -> BatchResults | Matrix:
        """Poll a job every ``poll_s`` seconds until it finishes; return its ``result`` (what the
        synchronous call returns).  ``on_progress(done, total, state)`` is called whenever the
        progress or the state changes.  Raises :class:`JobFailedError` (with the job's problem)
        if it failed, :class:`JobCancelledError` if it was cancelled, and
        :class:`DownwindTimeoutError` after ``timeout_s`` seconds (the job goes on; see
        :meth:`cancel_job`)."""
        watch = _JobWatch(job_id, poll_s, timeout_s, self._clock)
        while True:
            job = self.get_job(watch.job_id)
            finished, wait = watch.step(job, on_progress)
            if finished:
                return cast("BatchResults | Matrix", job.get("result"))
            self._sleep(wait)

    # -- wind & operations ------------------------------------------------------------------------
    def estimate_wind(
        self, samples: Sequence[TelemetrySample | Mapping[str, Any]], *, bin_s: float | None = None
    ) -> WindEstimate:
        """Wind from telemetry (``POST /v1/wind/estimate``).

        Each sample has ``t_s`` (s), ``gps_velocity_ned_mps`` (m/s, NED),
        ``body_velocity_mps`` (m/s, forward-right-down) and ``attitude_rad``
        (roll, pitch, yaw in radians).  With ``bin_s`` (seconds) the answer
        adds a mean wind ``series`` that :meth:`plan` takes as its ``wind``.
        """
        body: dict[str, Any] = {"samples": [dict(s) for s in samples]}
        if bin_s is not None:
            body["bin_s"] = bin_s
        return cast(WindEstimate, self._request("POST", "/v1/wind/estimate", json=body))

    def health(self) -> Health:
        """Liveness (``GET /healthz``); raises if the service does not answer 2xx."""
        result = self._request("GET", "/healthz")
        return cast(Health, result) if isinstance(result, dict) else {"status": str(result)}


class AsyncClient(_BaseClient):
    """Asynchronous client of the Downwind HTTP API v1: :class:`Client`'s
    methods as coroutines, with the same parameters (and units)."""

    def __init__(
        self,
        base_url: str | None = None,
        *,
        api_key: str | None = None,
        timeout: float | httpx.Timeout | None = DEFAULT_TIMEOUT_S,
        max_retries: int = DEFAULT_MAX_RETRIES,
        max_retry_wait_s: float = DEFAULT_MAX_RETRY_WAIT_S,
        headers: Mapping[str, str] | None = None,
        http_client: httpx.AsyncClient | None = None,
    ) -> None:
        super().__init__(
            base_url,
            api_key=api_key,
            timeout=timeout,
            max_retries=max_retries,
            max_retry_wait_s=max_retry_wait_s,
            headers=headers,
        )
        self._owns_http = http_client is None
        self._http = http_client if http_client is not None else httpx.AsyncClient()

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def close(self) -> None:
        """Close the connection pool, unless it was injected."""
        if self._owns_http:
            await self._http.aclose()

    @staticmethod
    async def _sleep(seconds: float) -> None:
        await asyncio.sleep(seconds)

    async def _request(
        self,
        method: str,
        path: str,
        *,
        json: Any = None,
        content: bytes | None = None,
        params: Mapping[str, Any] | None = None,
        headers: Mapping[str, str] | None = None,
        progress: ProgressCallback | None = None,
    ) -> Any:
        """Send one API call: the only place that talks to the network."""
        kw = self._request_kwargs(method, path, json=json, content=content, params=params, headers=headers)
        body = kw.get("content")
        if progress is not None and body is not None:
            kw["headers"]["Content-Length"] = str(len(body))
        attempt = 0
        while True:
            if progress is not None and body is not None:
                kw["content"] = _AsyncProgressStream(body, progress)
            try:
                response = await self._http.request(**kw)
            except httpx.TransportError as exc:
                raise self._transport_error(exc, kw["url"]) from exc
            wait = self._retry_wait_s(response, attempt)
            if wait is None:
                return self._decode(response)
            await response.aclose()
            await self._sleep(wait)
            attempt += 1

    async def upload_terrain(
        self,
        heights_m: Any,
        *,
        cell_m: float | None = None,
        dz_m: float | None = None,
        z_max_m: float | None = None,
        clearance_m: float | None = None,
        side_rule: str | None = None,
        max_agl_m: float | None = None,
        progress: ProgressCallback | None = None,
    ) -> TerrainInfo:
        """See :meth:`Client.upload_terrain` (heights and lengths in metres)."""
        body = {
            "heights_m": _bodies.heights_list(heights_m),
            **_bodies.voxel_params(cell_m, dz_m, z_max_m, clearance_m, side_rule, max_agl_m),
        }
        data = jsonlib.dumps(body, allow_nan=False).encode()
        return cast(
            TerrainInfo,
            await self._request(
                "POST",
                "/v1/terrains",
                content=data,
                headers={"Content-Type": "application/json"},
                progress=progress,
            ),
        )

    async def upload_terrain_file(
        self,
        path: str | os.PathLike[str],
        *,
        cell_m: float | None = None,
        dz_m: float | None = None,
        z_max_m: float | None = None,
        clearance_m: float | None = None,
        side_rule: str | None = None,
        max_agl_m: float | None = None,
        resampling: str | None = None,
        crs: str | None = None,
        nofly: Sequence[Mapping[str, Any]] | None = None,
        progress: ProgressCallback | None = None,
    ) -> TerrainInfo:
        """See :meth:`Client.upload_terrain_file` (lengths in metres)."""
        params = _bodies.voxel_params(cell_m, dz_m, z_max_m, clearance_m, side_rule, max_agl_m)
        params.update(_bodies.dem_params(resampling, crs, nofly))
        content, ctype = terrain_file_body(path, params)
        try:
            return cast(
                TerrainInfo,
                await self._request(
                    "POST",
                    "/v1/terrains",
                    content=content,
                    headers={"Content-Type": ctype},
                    progress=progress,
                ),
            )
        except DownwindError as exc:
            _raise_unless_asc_fallback(path, exc)
        return cast(
            TerrainInfo,
            await self._request(
                "POST",
                "/v1/terrains",
                content=asc_json_body(path, params),
                headers={"Content-Type": "application/json"},
                progress=progress,
            ),
        )

    async def upload_wind_file(self, path: str | os.PathLike[str]) -> WindFieldInfo:
        """As :meth:`Client.upload_wind_file`."""
        content, ctype = wind_file_body(path)
        return cast(
            WindFieldInfo,
            await self._request("POST", "/v1/winds", content=content, headers={"Content-Type": ctype}),
        )

    async def get_wind(self, wind_id: str) -> WindFieldInfo:
        """As :meth:`Client.get_wind`."""
        return cast(WindFieldInfo, await self._request("GET", f"/v1/winds/{wind_id}"))

    async def get_terrain(self, terrain_id: str) -> TerrainInfo:
        """See :meth:`Client.get_terrain`."""
        return cast(TerrainInfo, await self._request("GET", f"/v1/terrains/{terrain_id}"))

    async def region(self) -> dict[str, Any]:
        """See :meth:`Client.region`."""
        return cast(dict[str, Any], await self._request("GET", "/v1/region"))

    async def get_terrain_heights(self, terrain_id: str) -> list[list[float | None]]:
        """See :meth:`Client.get_terrain_heights` (metres)."""
        result = await self._request("GET", f"/v1/terrains/{terrain_id}/heights")
        return _heights_of(result)

    async def delete_terrain(self, terrain_id: str) -> None:
        """See :meth:`Client.delete_terrain`."""
        await self._request("DELETE", f"/v1/terrains/{terrain_id}")

    async def plan(
        self,
        terrain_id: str | None,
        start: _bodies.Point,
        goal: _bodies.Point,
        *,
        wind: _bodies.WindLike = None,
        interpolation: str = "step",
        shear: float | str | Mapping[str, Any] | None = None,
        wind_id: str | None = None,
        depart_at: str | None = None,
        objective: str | None = None,
        lambdas: Sequence[float] | None = None,
        heuristic: str | None = None,
        wind_cost: str | None = None,
        neighborhood: str | None = None,
        flight_model: str | None = None,
        airspeed_mps: float | Sequence[float] | Mapping[str, float] | None = None,
        r1_j_per_m: float | None = None,
        r2_j_per_m: float | None = None,
        power_w: float | None = None,
        aircraft: Mapping[str, Any] | None = None,
        compare_classic: bool | None = None,
        path: str | None = None,
        extra: Mapping[str, Any] | None = None,
    ) -> Plan:
        """See :meth:`Client.plan` (s, m/s, J/m, W)."""
        body = _bodies.plan_body(
            terrain_id,
            start,
            goal,
            wind=wind,
            interpolation=interpolation,
            shear=shear,
            wind_id=wind_id,
            depart_at=depart_at,
            objective=objective,
            lambdas=lambdas,
            heuristic=heuristic,
            wind_cost=wind_cost,
            neighborhood=neighborhood,
            flight_model=flight_model,
            airspeed_mps=airspeed_mps,
            r1_j_per_m=r1_j_per_m,
            r2_j_per_m=r2_j_per_m,
            power_w=power_w,
            aircraft=aircraft,
            compare_classic=compare_classic,
            path=path,
            extra=extra,
        )
        return cast(Plan, await self._request("POST", "/v1/plans", json=body))

    async def plan_request(self, body: Mapping[str, Any]) -> Plan:
        """See :meth:`Client.plan_request`."""
        return cast(Plan, await self._request("POST", "/v1/plans", json=dict(body)))

    async def get_plan(self, plan_id: str) -> Plan:
        """See :meth:`Client.get_plan`."""
        return cast(Plan, await self._request("GET", f"/v1/plans/{plan_id}"))

    async def export_plan(self, plan_id: str, format: str = "geojson") -> str:
        """See :meth:`Client.export_plan`."""
        result = await self._request("GET", f"/v1/plans/{plan_id}/export", params={"format": format})
        return result if isinstance(result, str) else jsonlib.dumps(result, indent=2)

    async def view(self, plan_id: str, *, compare_classic: bool = False, standalone: bool = True) -> str:
        """See :meth:`Client.view`."""
        params = {"standalone": "true" if standalone else "false", **_view_compare(compare_classic)}
        return str(await self._request("GET", f"/v1/plans/{plan_id}/view", params=params))

    async def plan_batch(
        self,
        terrain_id: str,
        items: Iterable[Mapping[str, Any]],
        *,
        defaults: Mapping[str, Any] | None = None,
        detail: str = "full",
        async_: bool = False,
    ) -> BatchResults | Job:
        """See :meth:`Client.plan_batch`."""
        body = _bodies.batch_body(terrain_id, items, defaults=defaults, detail=detail, async_=async_)
        return cast("BatchResults | Job", await self._request("POST", "/v1/plans/batch", json=body))

    async def matrix(
        self,
        terrain_id: str,
        points: Iterable[_bodies.Point] | None = None,
        *,
        sources: Iterable[_bodies.Point] | None = None,
        destinations: Iterable[_bodies.Point] | None = None,
        method: str = "auto",
        async_: bool = False,
        accuracy: str = "exact",
        path: str = "waypoints",
        **plan_fields: Any,
    ) -> Matrix | Job:
        """See :meth:`Client.matrix` (s, J, m)."""
        body = _bodies.matrix_body(
            terrain_id,
            points,
            sources=sources,
            destinations=destinations,
            method=method,
            async_=async_,
            accuracy=accuracy,
            path=path,
            **plan_fields,
        )
        return cast("Matrix | Job", await self._request("POST", "/v1/matrix", json=body))

    async def get_job(self, job_id: JobRef) -> Job:
        """See :meth:`Client.get_job`."""
        return cast(Job, await self._request("GET", f"/v1/jobs/{_job_id(job_id)}"))

    async def cancel_job(self, job_id: JobRef) -> Job:
        """See :meth:`Client.cancel_job`."""
        return cast(Job, await self._request("DELETE", f"/v1/jobs/{_job_id(job_id)}"))

    async def wait_for_job(
        self,
        job_id: JobRef,
        *,
        poll_s: float = 0.5,
        timeout_s: float | None = None,
        on_progress: JobProgressCallback | None = None,
    ) -> BatchResults | Matrix:
        """See :meth:`Client.wait_for_job` (seconds)."""
        watch = _JobWatch(job_id, poll_s, timeout_s, self._clock)
        while True:
            job = await self.get_job(watch.job_id)
            finished, wait = watch.step(job, on_progress)
            if finished:
                return cast("BatchResults | Matrix", job.get("result"))
            await self._sleep(wait)

    async def estimate_wind(
        self, samples: Sequence[TelemetrySample | Mapping[str, Any]], *, bin_s: float | None = None
    ) -> WindEstimate:
        """See :meth:`Client.estimate_wind` (s, m/s, rad)."""
        body: dict[str, Any] = {"samples": [dict(s) for s in samples]}
        if bin_s is not None:
            body["bin_s"] = bin_s
        return cast(WindEstimate, await self._request("POST", "/v1/wind/estimate", json=body))

    async def health(self) -> Health:
        """See :meth:`Client.health`."""
        result = await self._request("GET", "/healthz")
        return cast(Health, result) if isinstance(result, dict) else {"status": str(result)}
