"""Pure ASGI middleware: request ids, API keys, rate limits, the body's size and time limits, access
logs and HTTP metrics."""

from __future__ import annotations

import asyncio
import contextvars
import json
import logging
import re
import time
import uuid

from service.auth import KeyTable, key_of, unauthorized
from service.errors import PROBLEM_JSON, ApiError, request_timeout, too_large
from service.metrics import Metrics
from service.ratelimit import LimiterSlot, RateLimiter, client_of_address, client_of_key
from service.uploads import FORM_SLACK_BYTES

log = logging.getLogger("service.access")

#: The current request's id, for log records (see :class:`RequestIdFilter`).
request_id_var: contextvars.ContextVar[str] = contextvars.ContextVar("request_id", default="-")

_SAFE_ID = re.compile(r"^[A-Za-z0-9._:\-]{1,128}$")


def _address(scope) -> str:
    """The client's address (uvicorn takes it from ``X-Forwarded-For`` of a trusted proxy)."""
    client = scope.get("client")
    return str(client[0]) if client else "unknown"


class RequestIdFilter(logging.Filter):
    """Adds ``record.request_id`` so that log formats can show it."""

    def filter(self, record: logging.LogRecord) -> bool:
        record.request_id = request_id_var.get()
        return True


class ServiceMiddleware:
    """Echo or make ``X-Request-ID``; refuse a ``/v1`` request without a valid API key (401) and one
    over a rate limit (429); refuse bodies over ``max_body_bytes`` with 413 (by Content-Length, and by
    counting a streamed body) and bodies that arrive too slowly with 408; log and measure every request.

    A ``multipart/form-data`` body (a DEM upload) may instead be as large as
    ``max_upload_bytes`` plus room for its form fields; the route then caps
    the file itself at ``max_upload_bytes``.  ``body_timeout_s`` bounds the wait for each part of a
    body, ``body_deadline_s`` the whole body (seconds).
    """

    def __init__(
        self,
        app,
        metrics: Metrics,
        max_body_bytes: int,
        max_upload_bytes: int | None = None,
        keys: KeyTable | None = None,
        limiter: LimiterSlot | None = None,
        body_timeout_s: float = 30.0,
        body_deadline_s: float = 300.0,
    ) -> None:
        self.app = app
        self.metrics = metrics
        self.keys = keys or KeyTable([])
        self.limiter_slot = limiter or LimiterSlot()
        self.body_timeout_s, self.body_deadline_s = body_timeout_s, body_deadline_s
        self.max_body_bytes = max_body_bytes
        self.max_multipart_bytes = max(max_body_bytes, (max_upload_bytes or 0) + FORM_SLACK_BYTES)

    def _limit(self, headers: dict) -> tuple[int, str]:
        """The body limit for this request's content type, in bytes, and the setting behind it."""
        ctype = headers.get(b"content-type", b"").lower()
        if ctype.startswith(b"multipart/form-data") and self.max_multipart_bytes > self.max_body_bytes:
            return self.max_multipart_bytes, "DOWNWIND_MAX_UPLOAD_BYTES (+ 1 MiB for the form fields)"
        return self.max_body_bytes, "DOWNWIND_MAX_BODY_BYTES"

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        rid = headers.get(b"x-request-id", b"").decode("latin-1")
        if not _SAFE_ID.match(rid):
            rid = uuid.uuid4().hex
        token = request_id_var.set(rid)
        began = time.perf_counter()
        status_holder = {"status": 500}
        rid_header = (b"x-request-id", rid.encode())

        async def send_wrapper(message) -> None:
            if message["type"] == "http.response.start":
                status_holder["status"] = message["status"]
                message = {**message, "headers": [*message.get("headers", []), rid_header]}
            await send(message)

        try:
            # The key first: a stranger's request is refused before its body is read or parsed.
            refused = None
            if scope["path"].startswith("/v1/"):
                given = key_of(headers)
                caller = self.keys.caller(given)
                if caller is None:
                    refused = unauthorized(given)
                else:  # the routes' CallerDep reads it (request.state.caller)
                    scope.setdefault("state", {})["caller"] = caller
            refused = await self._rate_limit(scope, headers, refused)
            limit = self._limit(headers)
            if refused is None:
                refused = self._too_large(headers, limit)
            if refused is None:
                refused, receive = await self._buffer(receive, limit)
            if refused is not None:
                await self._problem(refused, send_wrapper)
            else:
                await self.app(scope, receive, send_wrapper)
        finally:
            elapsed = time.perf_counter() - began
            route = scope.get("route")
            template = getattr(route, "path", None) or "unmatched"
            status = status_holder["status"]
            limiter = self.limiter
            if status == 401 and refused is None and limiter is not None:
                await limiter.failed(_address(scope))  # a route's own key check (/metrics)
            self.metrics.requests.labels(scope["method"], template, str(status)).inc()
            self.metrics.latency.labels(scope["method"], template).observe(elapsed)
            log.info("%s %s %d %.1fms", scope["method"], scope["path"], status, elapsed * 1000)
            request_id_var.reset(token)

    @property
    def limiter(self) -> RateLimiter | None:
        """The app's rate limiter, when it has one with a limit set."""
        limiter = self.limiter_slot.limiter
        return limiter if limiter is not None and limiter.enabled else None

    async def _rate_limit(self, scope, headers: dict, refused: ApiError | None) -> ApiError | None:
        """The problem to answer instead of ``refused`` (the API key's verdict), if any: a failed
        authentication counts against its address (401, then 429 once the address has used up
        DOWNWIND_AUTH_FAIL_LIMIT); any other ``/v1`` request against its client's DOWNWIND_RATE_LIMIT
        (its key, or its address when the service takes no keys) and its address's failed ones."""
        limiter = self.limiter
        if limiter is None:
            return refused
        address = _address(scope)
        if refused is not None:
            if refused.code == "unauthorized":
                return await limiter.failed(address) or refused
            return refused
        if not scope["path"].startswith("/v1/"):
            # Operational endpoints and the docs are not counted; a key offered to one (/metrics's)
            # is refused once its address has used up its failed authentications, like a /v1 request.
            return None if key_of(headers) is None else await limiter.screen(address)
        key = key_of(headers) if self.keys.enabled else None
        client = client_of_key(key) if key is not None else client_of_address(address)
        return await limiter.admit(client, address)

    def _too_large(self, headers: dict, limit: tuple[int, str]) -> ApiError | None:
        length = headers.get(b"content-length")
        if length is None:
            return None
        try:
            n = int(length)
        except ValueError:
            return None
        return self._error(n, limit) if n > limit[0] else None

    @staticmethod
    def _error(n: int | None, limit: tuple[int, str]) -> ApiError:
        size, setting = limit
        if n is None:  # a chunked body that ran past the limit
            return too_large("the request body has more than", size, "bytes", size, setting)
        return too_large("the request body has", n, "bytes", size, setting)

    async def _buffer(self, receive, limit: tuple[int, str]):
        """Read the whole body (bounded in size and in time), then replay it: a chunked body over the
        limit never reaches a route, and a client that stops sending frees its connection."""
        chunks, total = [], 0
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.body_deadline_s
        while True:
            idle = deadline - loop.time() > self.body_timeout_s
            try:
                async with asyncio.timeout_at(min(loop.time() + self.body_timeout_s, deadline)):
                    message = await receive()
            except TimeoutError:
                if idle:
                    return request_timeout("DOWNWIND_BODY_TIMEOUT_S", self.body_timeout_s), receive
                return request_timeout("DOWNWIND_BODY_DEADLINE_S", self.body_deadline_s), receive
            if message["type"] != "http.request":
                chunks.append(message)  # disconnect: replay as is
                break
            total += len(message.get("body", b""))
            if total > limit[0]:
                return self._error(None, limit), receive
            chunks.append(message)
            if not message.get("more_body", False):
                break

        async def replay():
            if chunks:
                return chunks.pop(0)
            return await receive()

        return None, replay

    @staticmethod
    async def _problem(err: ApiError, send) -> None:
        body = json.dumps(err.body(), separators=(",", ":")).encode()
        headers = [
            (b"content-type", PROBLEM_JSON.encode()),
            (b"content-length", str(len(body)).encode()),
            (b"connection", b"close"),
            *((k.lower().encode("latin-1"), v.encode("latin-1")) for k, v in err.headers.items()),
        ]
        await send({"type": "http.response.start", "status": err.status, "headers": headers})
        await send({"type": "http.response.body", "body": body})
