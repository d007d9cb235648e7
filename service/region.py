"""The region: an operator's DEM, voxelised tile by tile on demand and cached (docs/api.md "Regions").

:class:`RegionConfig` is what every process needs to open the same region: the
API process reads only its description (``GET /v1/region``), and each planner
or job worker opens a :class:`RegionRuntime`, which keeps tiles in a memory LRU
bounded in bytes, over Redis (shared by every process, raw bytes under a
versioned key, :func:`core.region.tile_key`), over the DEM itself (windowed
reads, :func:`core.region.voxelise_tile`).  A tile that does not decode, or
decodes to another key's tile, is a miss: it is voxelised again and rewritten.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, SupportsInt, cast

import numpy as np
import redis

from core.corridor import (
    CorridorStats,
    KeptCorridors,
    RegionField,
    Tile,
    corridor_tiles,
    plan_corridor,
    plan_many_corridor,
)
from core.errors import InvalidRequest, PlanningError
from core.geo import TooLarge
from core.matrix import ManyResult
from core.planner import Plan, PlanOptions
from core.region import RegionDEM, TileKey, open_region, tile_from_bytes, tile_to_bytes, voxelise_tile
from core.terrain import MAX_LEVELS, Terrain, VoxelParams
from service.execution.planners import PLACED_FIELDS, Index, PlanBody, Planner, PlanWind, field_key
from service.lru import LRU
from service.schemas import PlanRequest, WindIn
from service.settings import Settings
from service.translate import departing_grid, wind_of

log = logging.getLogger("service.region")

#: The setting that bounds a region plan's corridor (named in its 413).
CORRIDOR_SETTING = "DOWNWIND_MAX_CORRIDOR_VOXELS"


@dataclass(frozen=True)
class RegionConfig:
    """How to open the service's region, in any process (picklable, sent to the workers)."""

    dem: str
    dem_crs: str | None
    cell_m: float | None
    dz_m: float
    clearance_m: float
    side_rule: str
    max_agl_m: float
    tile_cells: int
    tile_bytes: int
    corridor_bytes: int
    max_corridor_voxels: int
    redis_url: str | None
    redis_timeout_s: float

    @classmethod
    def from_settings(cls, s: Settings) -> RegionConfig | None:
        """The region of these settings, or None without ``DOWNWIND_DEM``."""
        if not s.dem:
            return None
        return cls(
            dem=s.dem,
            dem_crs=s.dem_crs,
            cell_m=s.dem_cell_m,
            dz_m=s.region_dz_m,
            clearance_m=s.region_clearance_m,
            side_rule=s.region_side_rule,
            max_agl_m=s.region_max_agl_m,
            tile_cells=s.tile_cells,
            tile_bytes=s.worker_tile_bytes,
            corridor_bytes=s.worker_corridor_bytes,
            max_corridor_voxels=s.max_corridor_voxels,
            redis_url=s.redis_url,
            redis_timeout_s=s.redis_timeout_s,
        )

    def open(self) -> RegionDEM:
        """Open the DEM (its header and content id; no pixels are read)."""
        return open_region(self.dem, crs=self.dem_crs, cell_m=self.cell_m)

    def params(self, region: RegionDEM) -> VoxelParams:
        """The voxel settings of the region's tiles.

        Each column's band ends ``max_agl_m`` above its ground, so the levels need no ceiling of their
        own: ``z_max_m`` allows as many as a terrain may have.  Only the bands take memory, and a
        plan's ties do not depend on the number of levels (docs/model.md "Ties").
        """
        return VoxelParams(
            cell_m=region.cell_m,
            dz_m=self.dz_m,
            z_max_m=(MAX_LEVELS - 2) * self.dz_m,
            clearance_m=self.clearance_m,
            side_rule=self.side_rule,  # type: ignore[arg-type]
            max_agl_m=self.max_agl_m,
        )


def describe(config: RegionConfig, region: RegionDEM) -> dict[str, Any]:
    """The body of ``GET /v1/region``."""
    params = config.params(region)
    ntx, nty = region.tiles_shape(config.tile_cells)
    return {
        "region_id": region.content_id,
        "crs": region.crs_wkt,
        "epsg": region.epsg,
        "bounds": list(region.bounds),
        "bounds_lonlat": None if region.bounds_lonlat is None else list(region.bounds_lonlat),
        "cell_m": float(region.cell_m),
        "shape": {"nx": region.nx, "ny": region.ny},
        "tiles": {"cells": config.tile_cells, "nx": ntx, "ny": nty},
        "voxels": {
            "dz_m": params.dz_m,
            "clearance_m": params.clearance_m,
            "side_rule": params.side_rule,
            "max_agl_m": params.max_agl_m,
        },
        "max_corridor_voxels": config.max_corridor_voxels,
    }


@dataclass
class TileStats:
    """Where this process's tiles came from."""

    memory_hits: int = 0
    redis_hits: int = 0
    voxelised: int = 0
    redis_errors: int = 0
    corrupt: int = 0


def _tile_bytes(tile: Tile) -> int:
    return tile.heights_m.nbytes + tile.band_lo.nbytes + tile.band_count.nbytes


@dataclass
class TileCache:
    """A region's tiles in this process: a memory LRU bounded in bytes, over Redis, over the DEM."""

    config: RegionConfig
    region: RegionDEM
    params: VoxelParams
    redis_client: redis.Redis | None
    stats: TileStats = field(default_factory=TileStats)
    _lru: LRU[tuple[int, int], Tile] = field(init=False)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self) -> None:
        self._lru = LRU(self.config.tile_bytes, getsizeof=_tile_bytes)

    def key(self, tx: int, ty: int) -> TileKey:
        """What tile ``(tx, ty)`` is made for; its ``.key`` is the Redis key (region content, voxel
        settings, tile size and index)."""
        return TileKey.of(self.region.content_id, tx, ty, self.config.tile_cells, self.params)

    def get(self, tx: int, ty: int) -> Tile:
        """Tile ``(tx, ty)``: from memory, else Redis, else voxelised from the DEM (and stored)."""
        with self._lock:
            hit = self._lru.get((tx, ty))
            if hit is not None:
                self.stats.memory_hits += 1
                return hit
        tile = self._from_redis(tx, ty)
        if tile is None:
            tile = self._voxelise(tx, ty)
        self._remember(tile)
        return tile

    def prefetch(self, tiles: Iterable[tuple[int, int]]) -> None:
        """Bring the tiles a plan will read from Redis in one round trip (MGET), where this process
        lacks them; the rest are voxelised when asked for."""
        if self.redis_client is None:
            return
        with self._lock:
            wanted = sorted(t for t in set(tiles) if t not in self._lru)
        if not wanted:
            return
        keys = [self.key(tx, ty) for tx, ty in wanted]
        try:
            values = self.redis_client.mget([k.key for k in keys])
        except redis.RedisError as exc:
            self.stats.redis_errors += 1
            log.warning("tiles not read from Redis: %s", exc)
            return
        for (tx, ty), key, data in zip(wanted, keys, values, strict=True):
            tile = None if data is None else self._decoded(tx, ty, key, cast(bytes, data))
            if tile is not None:
                self._remember(tile)

    def _decoded(self, tx: int, ty: int, key: TileKey, data: bytes) -> Tile | None:
        arrays = tile_from_bytes(data, expect=key)
        if arrays is None:
            self.stats.corrupt += 1
            log.warning("tile (%d, %d) in Redis did not decode as this tile: voxelised again", tx, ty)
            return None
        self.stats.redis_hits += 1
        return Tile(tx, ty, self.config.tile_cells, *arrays)

    def _from_redis(self, tx: int, ty: int) -> Tile | None:
        if self.redis_client is None:
            return None
        key = self.key(tx, ty)
        try:
            data = self.redis_client.get(key.key)
        except redis.RedisError as exc:
            self.stats.redis_errors += 1
            log.warning("tile (%d, %d) not read from Redis: %s", tx, ty, exc)
            return None
        if data is None:
            return None
        return self._decoded(tx, ty, key, cast(bytes, data))  # a client without decode_responses

    def _voxelise(self, tx: int, ty: int) -> Tile:
        arrays = voxelise_tile(self.region, tx, ty, self.config.tile_cells, self.params)
        tile = Tile(tx, ty, self.config.tile_cells, *arrays)
        self.stats.voxelised += 1
        if self.redis_client is not None:
            key = self.key(tx, ty)
            try:
                self.redis_client.set(key.key, tile_to_bytes(key, *arrays))
            except redis.RedisError as exc:
                self.stats.redis_errors += 1
                log.warning("tile (%d, %d) not written to Redis: %s", tx, ty, exc)
        return tile

    def _remember(self, tile: Tile) -> None:
        with self._lock:
            if (tile.tx, tile.ty) not in self._lru:
                self._lru[(tile.tx, tile.ty)] = tile

    @property
    def bytes_held(self) -> int:
        """Bytes of tiles in this process's LRU."""
        return int(self._lru.currsize)


class RegionFrame(Terrain):
    """The whole region as a terrain for snapping points, checking endpoints and formatting a plan:
    each column's height and band come from its tile (:class:`TileCache`), so nothing is voxelised
    but the tiles asked for."""

    # A _TileHeights: indexed [j, i] (ints or index arrays) as Terrain's array is, never read whole.
    heights_m: Any

    def __init__(self, cache: TileCache) -> None:
        self.cache = cache
        self.params = cache.params
        self._workspace = None
        self._size = cache.config.tile_cells
        self._shape = (cache.region.nx, cache.region.ny, cache.params.nz)
        self.heights_m = _TileHeights(self)

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(nx, ny, nz)`` of the region's planning grid (nz: up to the highest ceiling)."""
        return self._shape

    def column(self, i: int, j: int) -> tuple[float, int, int]:
        """Ground height (m, NaN for nodata) and band ``(lo, count)`` of column ``(i, j)``."""
        tile = self.cache.get(i // self._size, j // self._size)
        a, b = j % self._size + 1, i % self._size + 1
        return float(tile.heights_m[a, b]), int(tile.band_lo[a, b]), int(tile.band_count[a, b])

    def height_at(self, i: int, j: int) -> float:
        """Terrain height of column ``(i, j)`` in metres (NaN for nodata)."""
        return self.column(int(i), int(j))[0]

    def is_free(self, index: tuple[int, int, int]) -> bool:
        """Whether voxel ``index`` lies in its column's band (no-fly volumes are the corridor's)."""
        i, j, k = (int(v) for v in index)
        _, lo, count = self.column(i, j)
        return lo <= k < lo + count


class _TileHeights:
    """``heights_m[j, i]`` of a :class:`RegionFrame` (ints or equal-length index arrays)."""

    def __init__(self, frame: RegionFrame) -> None:
        self._frame = frame

    def __getitem__(self, key: tuple[Any, Any]) -> Any:
        j, i = key
        if np.ndim(j) == 0:
            return self._frame.height_at(int(i), int(j))
        return np.array([self._frame.height_at(int(a), int(b)) for b, a in zip(j, i, strict=True)])


class RegionRuntime(Planner):
    """The region in one worker process: the DEM opened once, its tile cache, and plans on it."""

    def __init__(self, config: RegionConfig) -> None:
        self.config = config
        self.region = config.open()
        self.params = config.params(self.region)
        client = None
        if config.redis_url:
            client = redis.Redis.from_url(
                config.redis_url,
                socket_timeout=config.redis_timeout_s,
                socket_connect_timeout=config.redis_timeout_s,
            )
        self.tiles = TileCache(config, self.region, self.params, client)
        self.corridors = KeptCorridors(config.corridor_bytes)  # a repeated transit reuses its corridor
        self.frame: RegionFrame = RegionFrame(self.tiles)
        self.georef = self.region.georeference
        self._plan_began = threading.local()  # the reads when this thread's plan began
        #: Gridded fields decoded for the region, by (wind id, departure, interpolation); each
        #: corridor keeps the placement on its columns (core.corridor.PLACED_PER_CORRIDOR).
        self._fields: LRU[tuple[str, str | None, str], RegionField] = LRU(PLACED_FIELDS)
        self._fields_lock = threading.Lock()

    def wind_series(self, wind: WindIn | None) -> PlanWind | None:
        """A request's wind for the region's corridors: a series (with its shear), or a gridded field
        over the region that each corridor places on its own columns (model.md "Wind on a region")."""
        if wind is None or wind.wind_id is None:
            return wind_of(wind)
        key = field_key(wind)
        with self._fields_lock:
            field = self._fields.get(key)
        if field is None:
            field = RegionField(departing_grid(wind), wind.interpolation, key)
            with self._fields_lock:
                self._fields[key] = field
        return field

    def warm(self) -> None:
        """One short plan in the middle of the region, so that what a first plan would load once (the
        banded kernel on tiles as Redis gives them, the CRS transforms) is loaded before requests."""
        size = self.config.tile_cells
        i, j = self.region.nx // 2, self.region.ny // 2
        goal = (min(i + size // 2, self.region.nx - 1), j)
        points: dict[str, Any] = {}
        for name, (a, b) in (("start", (i, j)), ("goal", goal)):  # the middle of each column's band
            _, lo, count = self.frame.column(a, b)
            points[name] = {"index": [a, b, lo + count // 2 if count else 0]}
        georef = self.region.georeference
        if georef.has_lonlat:  # and the lon/lat transforms, which cost tens of ms to set up
            lonlat = georef.to_lonlat(i * self.params.cell_m, j * self.params.cell_m)
            points["start"] = {"lonlat": list(lonlat), "alt_m": 30.0, "alt_ref": "agl"}
        request = PlanRequest.model_validate(
            {
                **points,
                "wind": {"samples": [{"t_s": 0.0, "vector_mps": [1.0, 0.5, 0.0]}]},
                "objective": "time",
                "deadline_s": 5.0,
                "max_expansions": 1_000_000,
            }
        )
        try:
            self.plan_body("p_warm", request)
        except PlanningError:  # whatever it answers (a blocked middle, say): loaded now
            pass

    def plan_body(self, plan_id: str, request: PlanRequest) -> PlanBody:
        """As :meth:`Planner.plan_body`; the corridor's figures count what snapping the points read too."""
        self._plan_began.reads = self._reads()
        return super().plan_body(plan_id, request)

    def _reads(self) -> tuple[int, int]:
        return self.region.bytes_read, self.tiles.stats.voxelised

    def _corridor(self, stats: CorridorStats, before: tuple[int, int]) -> dict[str, int]:
        return {
            "tiles": int(stats.tiles),
            "widenings": int(stats.widenings),
            "band_voxels": int(stats.band_voxels),
            "box_voxels": int(stats.box_voxels),
            "tiles_voxelised": self.tiles.stats.voxelised - before[1],
            "dem_bytes_read": self.region.bytes_read - before[0],
        }

    def _too_long(self, exc: TooLarge, start: Index, goals: list[Index]) -> TooLarge:
        """The corridor limit's error, saying how long a transit the region allows: a corridor's band
        voxels grow about linearly with the transit's length."""
        length_m = max(math.dist(start[:2], g[:2]) for g in goals) * self.params.cell_m
        # TooLarge's limit and actual are counts of voxels (core.corridor).
        limit = int(cast(SupportsInt, exc.figures["limit"]))
        actual = int(cast(SupportsInt, exc.figures["actual"]))
        tile_m = self.config.tile_cells * self.params.cell_m
        allowed_km = max(length_m * limit / max(actual, 1), tile_m) / 1000
        return TooLarge(
            f"{CORRIDOR_SETTING} = {limit}; the corridor of this {length_m / 1000:.1f} km transit needs "
            f"{actual:,} band voxels. Here the region allows transits of up to about {allowed_km:.1f} km "
            "(split a longer one, or raise the setting)",
            limit=limit,
            actual=actual,
            setting=CORRIDOR_SETTING,
            transit_m=length_m,
            allowed_transit_km=round(allowed_km, 1),
        )

    def search(
        self,
        start: Index,
        goal: Index,
        wind: PlanWind | None,
        options: PlanOptions,
        request: PlanRequest,
    ) -> tuple[Plan, dict[str, Any]]:
        before = getattr(self._plan_began, "reads", None) or self._reads()
        size = self.config.tile_cells
        self.tiles.prefetch(corridor_tiles(start, [goal], (self.region.nx, self.region.ny), size, 1))
        try:
            result, stats = plan_corridor(
                self.tiles.get,
                (self.region.nx, self.region.ny),
                self.config.tile_cells,
                self.params,
                start,
                goal,
                wind,
                options,
                max_voxels=self.config.max_corridor_voxels,
                corridors=self.corridors,
                georef=self.georef,
                compare_classic=request.compare_classic,
                keep_all_voxels=request.path == "voxels",
            )
        except TooLarge as exc:
            raise self._too_long(exc, start, [goal]) from None
        return result, {"region_id": self.region.content_id, "corridor": self._corridor(stats, before)}

    def plan_many(
        self,
        start: Index,
        goals: list[Index],
        wind: PlanWind | None,
        options: PlanOptions,
        method: str,
        accuracy: str = "exact",
        path: str = "waypoints",
    ) -> ManyResult:
        if path != "waypoints":
            # The corridors' searches run in frames of their own; the legs would need the same frame.
            raise InvalidRequest(
                "path legs is for uploaded terrains; a region's matrix measures the waypoints", field="path"
            )
        if accuracy != "exact":
            # A region's rows run on corridors that grow where a search fails; they run exact only.
            raise InvalidRequest(
                "accuracy bounded is for uploaded terrains; a region's matrix is exact", field="accuracy"
            )
        try:
            many, _ = plan_many_corridor(
                self.tiles.get,
                (self.region.nx, self.region.ny),
                self.config.tile_cells,
                self.params,
                start,
                goals,
                wind,
                options,
                method=method,
                max_voxels=self.config.max_corridor_voxels,
                corridors=self.corridors,
                georef=self.georef,
            )
        except TooLarge as exc:
            raise self._too_long(exc, start, goals) from None
        return many
