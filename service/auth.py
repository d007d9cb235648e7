"""API keys: the one check, used by the routes' dependency and, before any body is read, the middleware."""

from __future__ import annotations

import hmac

from service.errors import ApiError


def api_key_problem(keys: list[str], given: str | None) -> ApiError | None:
    """401 ``unauthorized`` unless ``given`` is one of ``keys`` (no keys: no authentication)."""
    if not keys:
        return None
    # Compare against every key, each in constant time: timing tells nothing about which one nearly matched.
    ok = False
    if given is not None:
        for key in keys:
            ok |= hmac.compare_digest(given.encode(), key.encode())
    if ok:
        return None
    return ApiError(
        "unauthorized",
        "a valid API key is required (X-API-Key or Authorization: Bearer)"
        if given is None
        else "the API key is not valid",
        headers={"WWW-Authenticate": 'Bearer realm="downwind"'},
    )


def key_of(headers: dict[bytes, bytes]) -> str | None:
    """The key a request carries: ``X-API-Key``, else ``Authorization: Bearer <key>`` (raw ASGI headers)."""
    if b"x-api-key" in headers:
        return headers[b"x-api-key"].decode("latin-1")
    scheme, _, credentials = headers.get(b"authorization", b"").decode("latin-1").partition(" ")
    return credentials.strip() if scheme.lower() == "bearer" and credentials.strip() else None
