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
import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import redis
from core.corridor import Tile
from core.region import RegionDEM, open_region, tile_from_bytes, tile_key, tile_to_bytes, voxelise_tile

from core.terrain import VoxelParams
from service.settings import Settings

log = logging.getLogger("service.region")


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
            max_corridor_voxels=s.max_corridor_voxels,
            redis_url=s.redis_url,
            redis_timeout_s=s.redis_timeout_s,
        )

    def open(self) -> RegionDEM:
        """Open the DEM (its header and content id; no pixels are read)."""
        return open_region(self.dem, crs=self.dem_crs, cell_m=self.cell_m)

    def params(self, region: RegionDEM) -> VoxelParams:
        """The voxel settings of the region's tiles (``z_max_m`` is unused: bands end at ``max_agl_m``)."""
        return VoxelParams(
            cell_m=region.cell_m,
            dz_m=self.dz_m,
            z_max_m=self.max_agl_m,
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


@dataclass
class TileCache:
    """A region's tiles in this process: a memory LRU bounded in bytes, over Redis, over the DEM."""

    config: RegionConfig
    region: RegionDEM
    params: VoxelParams
    redis_client: redis.Redis | None
    stats: TileStats = field(default_factory=TileStats)
    _lru: OrderedDict[tuple[int, int], tuple[Tile, int]] = field(default_factory=OrderedDict)
    _bytes: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def key(self, tx: int, ty: int) -> str:
        """The tile's Redis key (region content, voxel settings, tile size and index)."""
        return tile_key(self.region.content_id, tx, ty, self.config.tile_cells, self.params)

    def get(self, tx: int, ty: int) -> Tile:
        """Tile ``(tx, ty)``: from memory, else Redis, else voxelised from the DEM (and stored)."""
        with self._lock:
            hit = self._lru.get((tx, ty))
            if hit is not None:
                self._lru.move_to_end((tx, ty))
                self.stats.memory_hits += 1
                return hit[0]
        tile = self._from_redis(tx, ty)
        if tile is None:
            tile = self._voxelise(tx, ty)
        self._remember(tile)
        return tile

    def _expect(self, tx: int, ty: int) -> dict[str, Any]:
        return {
            "region_id": self.region.content_id,
            "tx": tx,
            "ty": ty,
            "size": self.config.tile_cells,
            "params": self.params,
        }

    def _from_redis(self, tx: int, ty: int) -> Tile | None:
        if self.redis_client is None:
            return None
        try:
            data = self.redis_client.get(self.key(tx, ty))
        except redis.RedisError as exc:
            self.stats.redis_errors += 1
            log.warning("tile (%d, %d) not read from Redis: %s", tx, ty, exc)
            return None
        if data is None:
            return None
        tile = tile_from_bytes(data, **self._expect(tx, ty))
        if tile is None:
            self.stats.corrupt += 1
            log.warning("tile (%d, %d) in Redis did not decode as this tile: voxelised again", tx, ty)
            return None
        self.stats.redis_hits += 1
        return tile

    def _voxelise(self, tx: int, ty: int) -> Tile:
        tile = voxelise_tile(self.region, tx, ty, self.config.tile_cells, self.params)
        self.stats.voxelised += 1
        if self.redis_client is not None:
            try:
                self.redis_client.set(self.key(tx, ty), tile_to_bytes(tile, **self._expect(tx, ty)))
            except redis.RedisError as exc:
                self.stats.redis_errors += 1
                log.warning("tile (%d, %d) not written to Redis: %s", tx, ty, exc)
        return tile

    def _remember(self, tile: Tile) -> None:
        size = tile.heights_m.nbytes + tile.band_lo.nbytes + tile.band_count.nbytes
        with self._lock:
            if (tile.tx, tile.ty) in self._lru:
                return
            self._lru[(tile.tx, tile.ty)] = (tile, size)
            self._bytes += size
            while self._bytes > self.config.tile_bytes and self._lru:
                _, (_, old) = self._lru.popitem(last=False)
                self._bytes -= old

    @property
    def bytes_held(self) -> int:
        """Bytes of tiles in this process's LRU."""
        return self._bytes
