"""Gridded wind fields: the service logic behind /v1/winds, and the lookup that gives a plan its field.

A field is stored once per content and tenant, like a terrain: its id (``w_`` + 24 hex digits of
SHA-256) comes from its arrays, its value is :mod:`service.codec` bytes under
:func:`service.keys.wind_key` in the store (Redis, or the in-process store), and this process keeps
the fields it uses in a local LRU, which also keeps plans working while Redis is down.  A plan
that names a ``wind_id`` gets the stored field put into its request (``wind.field``) before it
runs: the task then carries it to the planner process or the job worker as it is.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
from datetime import UTC, datetime
from typing import TypeVar

import numpy as np

from core.windfield import WindGrid
from service import codec
from service.auth import ANYONE, PUBLIC, Caller
from service.errors import ApiError, too_large, unavailable
from service.keys import wind_key
from service.lru import LRU
from service.metrics import Metrics
from service.schemas import SearchFields, WindFieldIn
from service.settings import Settings
from service.store import Store, StoreUnavailable

FieldsT = TypeVar("FieldsT", bound=SearchFields)

#: Fields this process keeps in memory.
LOCAL_WINDS = 16


def wind_id_for(grid: WindGrid, tenant: str = PUBLIC) -> str:
    """Content id: ``w_`` + 24 hex digits of SHA-256 over the field's axes, vectors, CRS and clock,
    and the tenant when there is one."""
    digest = hashlib.sha256(b"downwind-wind-v1\0")
    digest.update(
        json.dumps({"crs": grid.crs, "absolute": grid.absolute, "shape": list(grid.uvw.shape)}).encode()
    )
    for a in (grid.times_s, grid.levels_m, grid.x_coords, grid.y_coords, grid.uvw):
        digest.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
    if tenant != PUBLIC:
        digest.update(b"\0tenant-v1\0" + tenant.encode())
    return "w_" + digest.hexdigest()[:24]


def encode_wind(wind_id: str, tenant: str, grid: WindGrid) -> bytes:
    """A field's store value: its axes and vectors as raw arrays, the rest as metadata."""
    meta = {
        "wind_id": wind_id,
        "tenant": tenant,
        "crs": grid.crs,
        "absolute": grid.absolute,
        "shape": list(grid.uvw.shape),
    }
    arrays = [grid.times_s, grid.levels_m, grid.x_coords, grid.y_coords, grid.uvw.reshape(-1)]
    return codec.encode(codec.KIND_WIND, meta, [np.asarray(a, np.float64) for a in arrays])


def decode_wind(wind_id: str, data: bytes) -> tuple[str, WindGrid]:
    """``(tenant, field)`` of a store value; :class:`codec.CorruptValue` unless it is whole and this id's."""
    try:
        meta, (times, levels, x, y, flat) = codec.decode(data, codec.KIND_WIND)
        if meta.get("wind_id") != wind_id:
            raise codec.CorruptValue("wind value does not match its key")
        grid = WindGrid(
            times.copy(),
            levels.copy(),
            x.copy(),
            y.copy(),
            flat.reshape(meta["shape"]).copy(),
            str(meta["crs"]),
            absolute=bool(meta["absolute"]),
        )
    except (ValueError, KeyError, TypeError) as exc:  # CorruptValue and InvalidWindField among them
        raise codec.CorruptValue(str(exc)) from exc
    return str(meta.get("tenant", PUBLIC)), grid


def field_in(grid: WindGrid) -> WindFieldIn:
    """The request form of a field (``wind.field`` of a plan's request)."""
    uvw = grid.uvw
    times = [datetime.fromtimestamp(float(t), UTC) for t in grid.times_s] if grid.absolute else None
    return WindFieldIn(
        crs=grid.crs,
        x=grid.x_coords.tolist(),
        y=grid.y_coords.tolist(),
        levels_m=grid.levels_m.tolist(),
        times=times,
        times_s=None if grid.absolute else grid.times_s.tolist(),
        u=uvw[..., 0].tolist(),
        v=uvw[..., 1].tolist(),
        w=uvw[..., 2].tolist() if np.any(uvw[..., 2]) else None,
    )


def describe(wind_id: str, grid: WindGrid, created: bool) -> dict:
    """The response body of a stored field."""
    return {
        "wind_id": wind_id,
        "created": created,
        "crs": grid.crs,
        "shape": list(grid.uvw.shape[:4]),
        "times": [
            datetime.fromtimestamp(float(t), UTC).isoformat().replace("+00:00", "Z") for t in grid.times_s
        ]
        if grid.absolute
        else None,
        "times_s": None if grid.absolute else grid.times_s.tolist(),
        "levels_m": grid.levels_m.tolist(),
        "x_range": [float(grid.x_coords[0]), float(grid.x_coords[-1])],
        "y_range": [float(grid.y_coords[0]), float(grid.y_coords[-1])],
        "max_speed_mps": float(grid.speed_mps().max()),
    }


class WindService:
    """Create and find gridded wind fields; put a plan's field into its request."""

    def __init__(self, store: Store, settings: Settings, metrics: Metrics) -> None:
        self._store, self._settings, self._metrics = store, settings, metrics
        self._local: LRU[str, tuple[str, WindGrid]] = LRU(LOCAL_WINDS)

    def check_limits(self, grid: WindGrid) -> None:
        """413 ``too_large`` for a field with more values than ``DOWNWIND_MAX_WIND_FIELD_VALUES``."""
        values = int(grid.uvw.size)
        limit = self._settings.max_wind_field_values
        if values > limit:
            raise too_large("this wind field has", values, "values", limit, "DOWNWIND_MAX_WIND_FIELD_VALUES")

    async def create(self, grid: WindGrid, caller: Caller = ANYONE) -> dict:
        """Store ``grid`` once per content and tenant; its response body."""
        self.check_limits(grid)
        wind_id = await asyncio.to_thread(wind_id_for, grid, caller.tenant)
        created = wind_id not in self._local
        try:
            if created and await self._store.exists(wind_key(wind_id)):
                created = False
            await self._store.set(
                wind_key(wind_id), encode_wind(wind_id, caller.tenant, grid), self._settings.terrain_ttl_s
            )
        except StoreUnavailable as exc:
            self._metrics.store_errors.inc()
            raise unavailable(f"the wind store is down ({exc})", self._settings.retry_after_s) from exc
        self._local[wind_id] = (caller.tenant, grid)
        return describe(wind_id, grid, created)

    async def grid(self, wind_id: str, caller: Caller = ANYONE) -> WindGrid:
        """A stored field (404 ``wind_not_found``, also for another tenant's)."""
        held = self._local.get(wind_id)
        if held is None:
            try:
                data = await self._store.get(wind_key(wind_id))
            except StoreUnavailable as exc:
                self._metrics.store_errors.inc()
                raise unavailable(
                    f"wind {wind_id} is not held by this process and the store is down ({exc})",
                    self._settings.retry_after_s,
                ) from exc
            if data is not None:
                try:
                    held = decode_wind(wind_id, data)
                except codec.CorruptValue:
                    held = None  # a value that does not decode is a miss
            if held is not None:
                self._local[wind_id] = held
        if held is None or not caller.owns(held[0]):
            raise ApiError(
                "wind_not_found", f"no wind field {wind_id}: upload it with POST /v1/winds", wind_id=wind_id
            )
        return held[1]

    async def resolve(self, fields: FieldsT, caller: Caller = ANYONE) -> FieldsT:
        """``fields`` with the field of its ``wind.wind_id`` put into ``wind.field`` (none: as they are)."""
        wind = fields.wind
        if wind is None or wind.wind_id is None:
            return fields
        grid = await self.grid(wind.wind_id, caller)
        field = await asyncio.to_thread(field_in, grid)
        return fields.model_copy(update={"wind": wind.model_copy(update={"field": field})})
