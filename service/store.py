"""The cache of terrains and plans: Redis, or an in-process store.

Keys are :mod:`service.keys`', values are :mod:`service.codec` bytes, encoded
and checked against their key by the functions here alone: the API's async
:class:`Store` and the job workers' :class:`SyncStore` read and write the same
values.  A value that does not decode is logged, counted and treated as a
miss, never a 500.
"""

from __future__ import annotations

import abc
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import numpy as np
import redis
import redis.asyncio as aioredis
from redis.exceptions import RedisError, ResponseError

from service import codec
from service.auth import PUBLIC
from service.keys import plan_key, terrain_key, tombstone_key
from service.lru import LRU

log = logging.getLogger("service.store")


class StoreUnavailable(Exception):
    """The store cannot be reached (Redis down or timing out)."""


class WrongType(Exception):
    """Redis answered with an error about this command's key (a value of another type there)."""


@dataclass
class StoredTerrain:
    """A terrain as kept in the store: its metadata, heights ``(ny, nx)`` and free mask ``(nx, ny, nz)``."""

    meta: dict
    heights_m: np.ndarray
    free: np.ndarray


def decode_terrain(terrain_id: str, data: bytes) -> StoredTerrain:
    """A terrain value read from the store; :class:`codec.CorruptValue` unless it is whole and its id's."""
    try:
        meta, (heights, free) = codec.decode(data, codec.KIND_TERRAIN)
    except ValueError as exc:
        raise codec.CorruptValue(str(exc)) from exc
    if meta.get("terrain_id") != terrain_id or heights.ndim != 2 or free.ndim != 3:
        raise codec.CorruptValue("terrain value does not match its key")
    if free.shape[:2] != heights.shape[::-1]:
        raise codec.CorruptValue("heights and voxel grid disagree in shape")
    return StoredTerrain(meta=meta, heights_m=heights, free=free)


def encode_terrain(terrain: StoredTerrain) -> bytes:
    """A terrain's store value."""
    return codec.encode(
        codec.KIND_TERRAIN,
        terrain.meta,
        [np.asarray(terrain.heights_m, np.float64), np.asarray(terrain.free, np.uint8)],
    )


@dataclass(frozen=True)
class StoredPlan:
    """A plan as kept in the store: its JSON body and the tenant it belongs to."""

    body: bytes
    tenant: str = PUBLIC


def encode_plan(plan_id: str, plan: StoredPlan) -> bytes:
    """A plan's store value: its JSON body, framed with its id and tenant."""
    meta = {"plan_id": plan_id, "tenant": plan.tenant}
    return codec.encode(codec.KIND_PLAN, meta, [np.frombuffer(plan.body, np.uint8)])


def decode_plan(plan_id: str, data: bytes) -> StoredPlan:
    """A plan from its store value; :class:`codec.CorruptValue` unless it is whole and this plan's:
    the frame's id and the body's own must both be ``plan_id`` (a value that passes the CRC but
    holds another plan, or no JSON at all, is not what was asked for).  A value without a tenant
    was stored before tenants were: :data:`~service.auth.PUBLIC`'s."""
    try:
        meta, (body,) = codec.decode(data, codec.KIND_PLAN)
        raw = body.tobytes()
        if meta.get("plan_id") != plan_id or _plan_id_of(raw) != plan_id:
            raise codec.CorruptValue("plan value does not match its key")
        tenant = meta.get("tenant", PUBLIC)
        if not isinstance(tenant, str):
            raise codec.CorruptValue("the plan's tenant is not a name")
    except ValueError as exc:  # CorruptValue is one
        raise codec.CorruptValue(str(exc)) from exc
    return StoredPlan(raw, tenant)


class Store(abc.ABC):
    """Async key-value store of raw bytes, plus typed terrain/plan helpers."""

    #: Called with ``(kind, outcome)``, outcome in ``hit``, ``miss``, ``corrupt``: feeds the metrics.
    on_lookup: Callable[[str, str], None] = staticmethod(lambda kind, outcome: None)

    name = "store"

    @abc.abstractmethod
    async def get(self, key: str) -> bytes | None:
        """The value at ``key``, or None."""

    @abc.abstractmethod
    async def set(self, key: str, value: bytes, ttl_s: int | None = None) -> None:
        """Store ``value``; it expires after ``ttl_s`` seconds if given."""

    @abc.abstractmethod
    async def delete(self, key: str) -> bool:
        """Remove ``key``; True if it existed."""

    @abc.abstractmethod
    async def exists(self, key: str) -> bool:
        """Whether ``key`` holds a value."""

    @abc.abstractmethod
    async def ping(self) -> None:
        """Raise :class:`StoreUnavailable` unless the store answers."""

    async def instance(self) -> str:
        """Which store answers: changes when the store restarts (empty, without persistence), so that a
        process knows to give it back what it holds.  :class:`StoreUnavailable` when it is down."""
        return self.name

    async def close(self) -> None:  # noqa: B027 - optional hook, a no-op for stores without connections
        """Release connections."""

    # Typed helpers ---------------------------------------------------------------------------

    async def get_terrain(self, terrain_id: str) -> StoredTerrain | None:
        """A stored terrain, or None on a miss (a value that does not parse is a miss)."""
        data = await self.get(terrain_key(terrain_id))
        if data is None:
            self.on_lookup("terrain", "miss")
            return None
        try:
            terrain = decode_terrain(terrain_id, data)
        except codec.CorruptValue as exc:
            log.warning("corrupt terrain value for %s: %s (treated as a miss)", terrain_id, exc)
            self.on_lookup("terrain", "corrupt")
            return None
        self.on_lookup("terrain", "hit")
        return terrain

    async def put_terrain(self, terrain: StoredTerrain, ttl_s: int | None = None) -> None:
        """Store a terrain under its id."""
        await self.set(terrain_key(terrain.meta["terrain_id"]), encode_terrain(terrain), ttl_s)

    async def get_plan(self, plan_id: str) -> StoredPlan | None:
        """A stored plan, or None on a miss."""
        data = await self.get(plan_key(plan_id))
        if data is None:
            self.on_lookup("plan", "miss")
            return None
        try:
            plan = decode_plan(plan_id, data)
        except codec.CorruptValue as exc:
            log.warning("corrupt plan value for %s: %s (treated as a miss)", plan_id, exc)
            self.on_lookup("plan", "corrupt")
            return None
        self.on_lookup("plan", "hit")
        return plan

    async def put_plan(self, plan_id: str, body: bytes, ttl_s: int, tenant: str = PUBLIC) -> None:
        """Store a plan's JSON body, ``tenant``'s, for ``ttl_s`` seconds."""
        await self.set(plan_key(plan_id), encode_plan(plan_id, StoredPlan(body, tenant)), ttl_s)


def _plan_id_of(body: bytes) -> object:
    """The ``plan_id`` of a plan body; ValueError unless it is a JSON object with what the service
    reads back from a stored plan (export, the viewer, the classic re-plan): a ``terrain_id`` (a
    string or null), a ``metrics`` object and ``waypoints``, each an object with a ``position_m`` of
    three numbers.  A value of the right id and another shape is no plan of this service's."""
    value = json.loads(body)
    if not isinstance(value, dict):
        raise ValueError("a plan body is a JSON object")
    waypoints = value.get("waypoints")
    if (
        not isinstance(value.get("terrain_id", 0), str | None)
        or not isinstance(value.get("metrics"), dict)
        or not isinstance(waypoints, list)
        or not all(_is_position(w.get("position_m") if isinstance(w, dict) else None) for w in waypoints)
    ):
        raise ValueError("the plan body lacks its terrain_id, metrics or waypoints")
    return value.get("plan_id")


def _is_position(value: object) -> bool:
    return (
        isinstance(value, list)
        and len(value) == 3
        and all(isinstance(x, int | float) and not isinstance(x, bool) for x in value)
    )


class MemoryStore(Store):
    """The embedded store: an in-process LRU bounded in bytes, with expiry (lost on restart)."""

    name = "memory"

    def __init__(self, max_bytes: int = 2 * 1024**3) -> None:
        # (value, expiry on the monotonic clock, 0 for none), by key
        self._data: LRU[str, tuple[bytes, float]] = LRU(max_bytes, getsizeof=lambda item: len(item[0]))

    def _live(self, key: str) -> bytes | None:
        item = self._data.get(key)
        if item is None:
            return None
        value, expires = item
        if expires and time.monotonic() >= expires:
            del self._data[key]
            return None
        return value

    async def get(self, key: str) -> bytes | None:
        return self._live(key)

    async def set(self, key: str, value: bytes, ttl_s: int | None = None) -> None:
        self._data[key] = (bytes(value), time.monotonic() + ttl_s if ttl_s else 0.0)

    async def delete(self, key: str) -> bool:
        return self._live(key) is not None and self._data.pop(key, None) is not None

    async def exists(self, key: str) -> bool:
        return self._live(key) is not None

    async def ping(self) -> None:
        return None


class RedisStore(Store):
    """Redis via redis.asyncio, with short timeouts.

    After a failure the store is considered down for ``retry_s`` seconds and
    calls fail at once, so that a dead Redis costs each request nothing
    instead of a socket timeout; :meth:`ping` always tries for real.
    """

    name = "redis"

    def __init__(self, url: str, timeout_s: float = 0.5, retry_s: float = 1.0) -> None:
        self._client = aioredis.Redis.from_url(
            url, socket_timeout=timeout_s, socket_connect_timeout=timeout_s, retry_on_timeout=False
        )
        self._retry_s = retry_s
        self._down_until = 0.0

    async def _call(self, method: str, *args, force: bool = False, probe: bool = False, **kwargs):
        """One Redis command.  After a failure the store counts as down for ``retry_s`` (calls fail at
        once), unless the call was a ``probe``: a background look that must not fail anyone else's."""
        if not force and time.monotonic() < self._down_until:
            raise StoreUnavailable("redis is down (retrying shortly)")
        try:
            result = await getattr(self._client, method)(*args, **kwargs)
        except ResponseError as exc:  # Redis answered: it is up, and this command's key is at fault
            self._down_until = 0.0
            log.warning("redis %s refused: %s", method, exc)
            raise WrongType(str(exc)) from exc
        except (TimeoutError, RedisError, OSError) as exc:
            if not probe:
                self._down_until = time.monotonic() + self._retry_s
            log.warning("redis %s failed: %s", method, exc)
            raise StoreUnavailable(f"redis: {exc}") from exc
        if not probe:
            self._down_until = 0.0
        return result

    async def get(self, key: str) -> bytes | None:
        try:
            return await self._call("get", key)
        except WrongType:
            # A value of another Redis type under this key (a hash, say) is that key's problem alone:
            # an undecodable value, so a miss, and the store stays up for every other key.
            return b""

    async def set(self, key: str, value: bytes, ttl_s: int | None = None) -> None:
        await self._call("set", key, value, ex=ttl_s)

    async def delete(self, key: str) -> bool:
        return bool(await self._call("delete", key))

    async def exists(self, key: str) -> bool:
        return bool(await self._call("exists", key))

    async def ping(self) -> None:
        await self._call("ping", force=True)

    async def instance(self) -> str:
        info = await self._call("info", "server", force=True, probe=True)
        return str(info.get("run_id", "")) if isinstance(info, dict) else ""

    async def close(self) -> None:
        # types-redis (4.x) predates aclose (redis 5); redis's own inline types have it.
        await self._client.aclose()  # type: ignore[attr-defined, unused-ignore]


class SyncStore:
    """The store as a job worker uses it: a blocking Redis client over the same keys and values as
    :class:`Store` (terrains read, plans written).  Redis errors raise: the job queue retries."""

    def __init__(self, url: str, timeout_s: float = 30.0) -> None:
        self.client = redis.Redis.from_url(url, socket_connect_timeout=5, socket_timeout=timeout_s)

    def get_terrain(self, terrain_id: str) -> StoredTerrain | None:
        """A stored terrain, or None on a miss or a value that does not decode (logged)."""
        data = self.client.get(terrain_key(terrain_id))
        if data is None:
            return None
        try:
            return decode_terrain(terrain_id, cast(bytes, data))  # a client without decode_responses
        except codec.CorruptValue as exc:
            log.warning("corrupt terrain value for %s: %s (treated as a miss)", terrain_id, exc)
            return None

    def deleted(self, terrain_id: str) -> bool:
        """Whether the terrain has been deleted (its tombstone is there)."""
        return bool(self.client.exists(tombstone_key(terrain_id)))

    def put_plan(self, plan_id: str, body: bytes, ttl_s: int, tenant: str = PUBLIC) -> None:
        """Store a plan's JSON body, ``tenant``'s, for ``ttl_s`` seconds."""
        self.client.set(plan_key(plan_id), encode_plan(plan_id, StoredPlan(body, tenant)), ex=ttl_s)

    def close(self) -> None:
        self.client.close()


def build_store(redis_url: str | None, timeout_s: float = 0.5, retry_s: float = 1.0) -> Store:
    """Redis when a URL is given, else the in-process store."""
    if redis_url:
        return RedisStore(redis_url, timeout_s, retry_s)
    return MemoryStore()
