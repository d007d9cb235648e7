"""API keys and tenants: which caller a request's key is, checked once, before any body is read.

``DOWNWIND_API_KEYS`` (and the lines of ``DOWNWIND_API_KEYS_FILE``) are
``tenant:key`` pairs; a key without a tenant belongs to the tenant
``default``.  A tenant sees, plans on and deletes only its own terrains, plans
and jobs; a key of ``DOWNWIND_ADMIN_KEYS`` sees everyone's.  Without any key
the service is open, and every caller is the one tenant ``public``.
"""

from __future__ import annotations

import hmac
from dataclasses import dataclass
from pathlib import Path

from service.errors import ApiError

#: The one tenant of a service without keys: what it stores is everyone's.
PUBLIC = "public"
#: The tenant of a key given without one.
DEFAULT_TENANT = "default"


@dataclass(frozen=True)
class Caller:
    """Who is asking: a tenant, and whether it may see every tenant's resources."""

    tenant: str
    admin: bool = False

    def owns(self, owner: str | None) -> bool:
        """Whether this caller may see and change a resource owned by ``owner`` (None: stored before
        tenants were recorded, which counts as :data:`PUBLIC`)."""
        return self.admin or (owner or PUBLIC) == self.tenant


#: The caller of a service without keys.
ANYONE = Caller(PUBLIC, admin=True)


def _parse(entry: str) -> tuple[str, str]:
    tenant, sep, key = entry.strip().partition(":")
    if not sep:
        return DEFAULT_TENANT, tenant
    if not tenant or not key:
        raise ValueError(f"an API key entry is tenant:key, not {entry!r}")
    return tenant, key


class KeyTable:
    """The service's keys, each with its caller."""

    def __init__(self, entries: list[str], admin_keys: list[str] | None = None) -> None:
        self._keys: list[tuple[bytes, Caller]] = []
        for entry in entries:
            if entry.strip():
                tenant, key = _parse(entry)
                self._keys.append((key.encode(), Caller(tenant)))
        for key in admin_keys or []:
            if key.strip():
                self._keys.append((key.strip().encode(), Caller("admin", admin=True)))

    @classmethod
    def from_settings(cls, api_keys: list[str], keys_file: Path | None, admin_keys: list[str]) -> KeyTable:
        """From ``DOWNWIND_API_KEYS``, the lines of ``DOWNWIND_API_KEYS_FILE`` (``#`` starts a comment)
        and ``DOWNWIND_ADMIN_KEYS``."""
        entries = list(api_keys)
        if keys_file is not None:
            for line in keys_file.read_text().splitlines():
                line = line.split("#", 1)[0].strip()
                if line:
                    entries.append(line)
        return cls(entries, admin_keys)

    @property
    def enabled(self) -> bool:
        """Whether the service asks for keys at all."""
        return bool(self._keys)

    def caller(self, given: str | None) -> Caller | None:
        """The caller of key ``given``; None for a missing or unknown key.  :data:`ANYONE` when the
        service has no keys."""
        if not self._keys:
            return ANYONE
        if given is None:
            return None
        # Compare against every key, each in constant time: timing tells nothing about which one
        # nearly matched, nor where in the table it is.
        found: Caller | None = None
        raw = given.encode()
        for key, caller in self._keys:
            if hmac.compare_digest(raw, key):
                found = caller
        return found


def unauthorized(given: str | None) -> ApiError:
    """401 ``unauthorized``: a missing key, or one the service does not know."""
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
