"""Rate limits (api.md "Rate limits"): requests per client, and failed authentications per address.

Counted by the `limits` library's sliding-window counter: in Redis when the service has one, so that
every replica counts against the same budget, and in this process otherwise.  A Redis that fails
must not take the service down with it: the check is counted (``downwind_rate_limit_store_errors_total``),
logged once per outage and made against this process's own counters instead, and Redis is tried
again after ``retry_s``.  The limits then hold per process, which is looser by the replica count and
never stricter.
"""

from __future__ import annotations

import hashlib
import logging
import math
import time
from collections.abc import Awaitable, Callable
from typing import TypeVar

import limits
import redis.asyncio as aioredis
from limits.aio.storage import MemoryStorage, RedisStorage
from limits.aio.strategies import RateLimiter as Strategy
from limits.aio.strategies import SlidingWindowCounterRateLimiter
from limits.errors import StorageError
from limits.util import WindowStats

from service.errors import ApiError, rate_limited
from service.keys import RATE_LIMIT_PREFIX
from service.metrics import Metrics

log = logging.getLogger("service.ratelimit")

_T = TypeVar("_T")

REQUESTS_SETTING = "DOWNWIND_RATE_LIMIT"
FAILED_AUTH_SETTING = "DOWNWIND_AUTH_FAIL_LIMIT"


def parse_limit(text: str | None) -> list[limits.RateLimitItem]:
    """The items of a limit in the `limits` notation (``"600/minute"``, ``"10/second;1000/hour"``).

    Parameters
    ----------
    text
        The setting's value; empty or None means no limit.

    Returns
    -------
    list of limits.RateLimitItem
        Every window the limit sets (empty: none).

    Raises
    ------
    ValueError
        ``text`` is not in the notation.
    """
    if text is None or not text.strip():
        return []
    return limits.parse_many(text)


def client_of_key(api_key: str) -> str:
    """The identity a rate limit counts for an API key: a digest, so that no key is written to Redis."""
    return "key:" + hashlib.sha256(api_key.encode()).hexdigest()[:32]


def client_of_address(address: str) -> str:
    """The identity a rate limit counts for a client address (the service takes no keys)."""
    return "addr:" + address


class RateLimiter:
    """The service's two limits, checked by :class:`service.middleware.ServiceMiddleware`.

    Parameters
    ----------
    requests
        Requests per client under ``/v1`` (``DOWNWIND_RATE_LIMIT``); empty: none.
    failed_auth
        Requests with a missing or wrong key per client address (``DOWNWIND_AUTH_FAIL_LIMIT``);
        empty: none.
    metrics
        Where refusals and Redis failures are counted.
    redis_url
        The store's Redis (``redis://``, ``rediss://`` or ``unix://``); None counts in this process.
    timeout_s
        Redis connect and socket timeout, seconds: a Redis that hangs delays a request by at most this.
    retry_s
        After a Redis failure, how long to count in this process before trying Redis again, seconds.
    """

    def __init__(
        self,
        requests: str | None,
        failed_auth: str | None,
        metrics: Metrics,
        redis_url: str | None = None,
        timeout_s: float = 0.5,
        retry_s: float = 1.0,
    ) -> None:
        self.requests_text, self.failed_auth_text = requests or "", failed_auth or ""
        self.requests = parse_limit(requests)
        self.failed_auth = parse_limit(failed_auth)
        self.metrics = metrics
        self.retry_s = retry_s
        self._local: Strategy = SlidingWindowCounterRateLimiter(MemoryStorage())
        self._pool: aioredis.BlockingConnectionPool | None = None
        self._shared: Strategy | None = None
        if redis_url:
            # Our own connection pool, so that closing it is ours too (limits' storage has no close).
            # Blocking: a burst waits up to timeout_s for one of its connections instead of failing.
            self._pool = aioredis.BlockingConnectionPool.from_url(
                redis_url,
                max_connections=64,
                timeout=timeout_s,
                socket_timeout=timeout_s,
                socket_connect_timeout=timeout_s,
            )
            storage = RedisStorage(
                _limits_uri(redis_url),
                wrap_exceptions=True,
                implementation="redispy",
                key_prefix=RATE_LIMIT_PREFIX,
                connection_pool=self._pool,  # type: ignore[arg-type]  # passed on to redis-py as is
            )
            self._shared = SlidingWindowCounterRateLimiter(storage)
        self._skip_shared_until = 0.0
        self._shared_down = False

    @property
    def enabled(self) -> bool:
        """Whether either limit is set."""
        return bool(self.requests or self.failed_auth)

    async def admit(self, client: str, address: str) -> ApiError | None:
        """Count one request of ``client`` (:func:`client_of_key` or :func:`client_of_address`).

        Returns
        -------
        ApiError or None
            429 ``rate_limited`` when ``address`` has used up its failed authentications (a right
            key from it is refused too: else the 429s would tell which guesses were right) or
            ``client`` its requests; None to let the request through.
        """
        refused_address = await self.screen(address)
        if refused_address is not None:
            return refused_address
        if self.requests:
            refused = await self._refusal(self.requests, ("requests", client), count=True)
            if refused is not None:
                return self._refused("requests", "this client", *refused)
        return None

    async def screen(self, address: str) -> ApiError | None:
        """429 ``rate_limited`` when ``address`` has used up its failed authentications, else None
        (nothing is counted)."""
        if not self.failed_auth:
            return None
        refused = await self._refusal(self.failed_auth, ("failed_auth", address), count=False)
        if refused is None:
            return None
        return self._refused("failed_auth", "this address's failed authentications", *refused)

    async def failed(self, address: str) -> ApiError | None:
        """Count one failed authentication from ``address``.

        Returns
        -------
        ApiError or None
            429 ``rate_limited`` once ``address`` has used up DOWNWIND_AUTH_FAIL_LIMIT (then it replaces
            the 401), None while the 401 stands.
        """
        if not self.failed_auth:
            return None
        refused = await self._refusal(self.failed_auth, ("failed_auth", address), count=True)
        if refused is None:
            return None
        return self._refused("failed_auth", "this address's failed authentications", *refused)

    async def close(self) -> None:
        """Close the Redis connections."""
        if self._pool is not None:
            await self._pool.disconnect()

    def _refused(self, limit: str, what: str, item: limits.RateLimitItem, retry_after_s: int) -> ApiError:
        self.metrics.rate_limited.labels(limit).inc()
        setting, text = (
            (REQUESTS_SETTING, self.requests_text)
            if limit == "requests"
            else (FAILED_AUTH_SETTING, self.failed_auth_text)
        )
        return rate_limited(what, text, setting, retry_after_s)

    async def _refusal(
        self, items: list[limits.RateLimitItem], identifiers: tuple[str, ...], *, count: bool
    ) -> tuple[limits.RateLimitItem, int] | None:
        """The first of ``items`` that ``identifiers`` have used up, and the seconds until it lets one
        more through; None when none is used up.  ``count`` takes one from each (a hit), else only
        looks."""
        for item in items:

            def take(strategy: Strategy, item: limits.RateLimitItem = item) -> Awaitable[bool]:
                return strategy.hit(item, *identifiers) if count else strategy.test(item, *identifiers)

            def window(strategy: Strategy, item: limits.RateLimitItem = item) -> Awaitable[WindowStats]:
                return strategy.get_window_stats(item, *identifiers)

            if not await self._call(take):
                stats = await self._call(window)
                return item, max(1, math.ceil(stats.reset_time - time.time()))
        return None

    async def _call(self, check: Callable[[Strategy], Awaitable[_T]]) -> _T:
        """``check`` on Redis, or on this process's counters while Redis fails."""
        if self._shared is not None and time.monotonic() >= self._skip_shared_until:
            try:
                result = await check(self._shared)
            except StorageError as exc:
                self.metrics.rate_limit_errors.inc()
                self._skip_shared_until = time.monotonic() + self.retry_s
                if not self._shared_down:
                    log.warning("rate limits: Redis failed (%s); counting in this process", exc.storage_error)
                self._shared_down = True
            else:
                if self._shared_down:
                    log.info("rate limits: Redis answers again; counting there")
                self._shared_down = False
                return result
        return await check(self._local)


class LimiterSlot:
    """Where the middleware finds the app's :class:`RateLimiter`: the middleware stack is built before
    the lifespan that makes the limiter runs.  Empty (None) outside the lifespan."""

    def __init__(self) -> None:
        self.limiter: RateLimiter | None = None


def _limits_uri(redis_url: str) -> str:
    """The `limits` storage URI of a redis-py URL (``redis://h`` -> ``async+redis://h``)."""
    scheme, sep, rest = redis_url.partition("://")
    if not sep or scheme not in ("redis", "rediss", "unix"):
        raise ValueError(f"not a Redis URL: scheme {scheme!r}")
    return f"async+{'redis+unix' if scheme == 'unix' else scheme}://{rest}"
