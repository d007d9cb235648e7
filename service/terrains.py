"""Terrain creation, lookup and deletion: the service logic behind /v1/terrains.

The routes hand over a height array and :class:`~core.VoxelParams`; a later
GeoTIFF upload can call :meth:`TerrainService.create` the same way.  Each
terrain this process uses lives in a local LRU, copied once into a
shared-memory segment that the planner workers attach; that local copy is
also what keeps plans working while Redis is down.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import logging
from dataclasses import asdict, dataclass, replace
from multiprocessing import shared_memory
from typing import SupportsInt, cast

import numpy as np

from core import VoxelParams, VoxelTerrain, voxelise
from core.geo import Georeference, TooLarge, read_dem
from core.nofly import canonical_volumes, nofly_mask
from core.terrain import as_height_field
from service import formatter
from service.auth import ANYONE, PUBLIC, Caller
from service.errors import ApiError, too_large, unavailable
from service.execution.planners import TerrainPlanner
from service.execution.process import TerrainRef
from service.keys import terrain_key, tombstone_key
from service.lru import LRU
from service.metrics import Metrics
from service.schemas import TerrainCreate, TerrainUploadForm
from service.segments import SegmentOwner
from service.settings import Settings
from service.store import Store, StoredTerrain, StoreUnavailable

log = logging.getLogger("service.terrains")


#: How long a deletion is remembered, seconds: longer than any process keeps a local copy unused.
TOMBSTONE_TTL_S = 7 * 24 * 3600


def terrain_id_for(
    heights_m: np.ndarray,
    params: VoxelParams,
    georef: Georeference | None = None,
    volumes: list[dict] | None = None,
    tenant: str = PUBLIC,
) -> str:
    """Content id: ``t_`` + 24 hex digits of SHA-256 over the heights' bytes, the parameters,
    and, when there are any, the georeference, the no-fly volumes and the tenant.

    A plain height field without volumes keeps the id it had before either existed; the
    same heights in two CRSs, or with different volumes, are different terrains, and so are
    two tenants' uploads of one DEM: neither can delete what the other uploaded.
    """
    h = np.ascontiguousarray(heights_m, dtype="<f8").copy()
    h[np.isnan(h)] = np.nan  # one NaN bit pattern, whatever the source
    digest = hashlib.sha256(b"downwind-terrain-v1\0")
    digest.update(json.dumps({"shape": list(h.shape), **asdict(params)}, sort_keys=True).encode())
    digest.update(h.tobytes())
    if georef is not None:
        digest.update(b"\0georef-v1")
        digest.update(json.dumps(georef.to_dict(), sort_keys=True, separators=(",", ":")).encode())
    nofly = canonical_volumes(volumes)  # b"" for none; InvalidRequest for a malformed volume
    if nofly:
        digest.update(b"\0")
        digest.update(nofly)
    if tenant != PUBLIC:
        digest.update(b"\0tenant-v1\0" + tenant.encode())
    return "t_" + digest.hexdigest()[:24]


#: Stored-metadata keys that are for the service's processes, not for the response.
_INTERNAL_META = ("georeference", "tenant")


def public_meta(meta: dict) -> dict:
    """A terrain's stored metadata without the internal keys: the response body."""
    return {k: v for k, v in meta.items() if k not in _INTERNAL_META}


def georeference_of(meta: dict) -> Georeference | None:
    """The terrain's :class:`~core.geo.Georeference` from its stored metadata (None for a height field)."""
    data = meta.get("georeference")
    return None if data is None else Georeference.from_dict(data)


def shm_buffer(shm: shared_memory.SharedMemory) -> memoryview:
    """The segment's mapping, which the segment drops (``buf`` None) once it is closed."""
    buf = shm.buf
    if buf is None:
        raise ValueError(f"the shared-memory segment {shm.name} is closed")
    return buf


@dataclass
class LocalTerrain:
    """A terrain held by this process: metadata, and the shared memory the workers read."""

    meta: dict
    ref: TerrainRef
    shm: shared_memory.SharedMemory

    def heights(self) -> np.ndarray:
        """A copy of the ``(ny, nx)`` heights, metres (NaN = nodata)."""
        n_h = int(np.prod(self.ref.heights_shape)) * 8
        return np.frombuffer(shm_buffer(self.shm)[:n_h], np.float64).reshape(self.ref.heights_shape).copy()

    def release(self) -> None:
        """Unmap and unlink the segment (workers that still map it keep their mapping)."""
        try:
            self.shm.close()
            self.shm.unlink()
        except (FileNotFoundError, BufferError):  # already gone, or a view is alive: the OS cleans at exit
            pass


def planner_of(stored: StoredTerrain) -> TerrainPlanner:
    """A planner on a stored terrain, its arrays copied out of the value (a job worker's)."""
    meta = stored.meta
    terrain = VoxelTerrain(
        heights_m=np.array(stored.heights_m), params=params_of(meta), free=np.array(stored.free)
    )
    return TerrainPlanner(terrain, meta["terrain_id"], georeference_of(meta))


def params_of(meta: dict) -> VoxelParams:
    """The voxelisation parameters of a terrain's stored metadata."""
    return VoxelParams(
        cell_m=meta["cell_m"],
        dz_m=meta["dz_m"],
        z_max_m=meta["z_max_m"],
        clearance_m=meta["clearance_m"],
        side_rule=meta["side_rule"],
        max_agl_m=meta["max_agl_m"],
    )


class TerrainService:
    """Create, find and delete terrains; hand workers a :class:`TerrainRef`."""

    def __init__(self, store: Store, settings: Settings, metrics: Metrics) -> None:
        self._store = store
        self._settings = settings
        self._metrics = metrics
        self._local: LRU[str, LocalTerrain] = LRU(settings.local_terrains, on_evict=self._evicted)
        self._inflight: dict[str, asyncio.Future] = {}
        self._unstored: set[str] = set()  # held here, not yet in the store (it was down)
        # Segments are named for this owner, so that a restart after a crash finds what it left.
        self._segments = SegmentOwner()
        self._segments.sweep()

    # -------------------------------------------------------------------------------- local copies

    def _share(self, stored: StoredTerrain) -> LocalTerrain:
        heights = np.ascontiguousarray(stored.heights_m, dtype=np.float64)
        free = np.ascontiguousarray(stored.free, dtype=np.uint8)
        shm = self._segments.create(heights.nbytes + free.nbytes)
        # Slice assignment copies without leaving a numpy view on the buffer, so close() never fails.
        buf = shm_buffer(shm)
        buf[: heights.nbytes] = heights.tobytes()
        buf[heights.nbytes : heights.nbytes + free.nbytes] = free.tobytes()
        meta = stored.meta
        ref = TerrainRef(
            terrain_id=meta["terrain_id"],
            shm_name=shm.name,
            heights_shape=tuple(heights.shape),
            free_shape=tuple(free.shape),
            params=asdict(params_of(meta)),
            georef=meta.get("georeference"),
        )
        return LocalTerrain(meta=meta, ref=ref, shm=shm)

    def _keep(self, local: LocalTerrain) -> None:
        old = self._local.pop(local.meta["terrain_id"], None)
        if old is not None:
            old.release()
        self._local[local.meta["terrain_id"]] = local

    def _evicted(self, terrain_id: str, local: LocalTerrain) -> None:
        self._unstored.discard(terrain_id)
        local.release()

    def _drop(self, terrain_id: str) -> None:
        self._unstored.discard(terrain_id)
        local = self._local.pop(terrain_id, None)
        if local is not None:
            local.release()

    def held(self, terrain_id: str) -> bool:
        """Whether this process holds the terrain locally."""
        return terrain_id in self._local

    # -------------------------------------------------------------------------------- operations

    def check_limits(self, ny: int, nx: int, params: VoxelParams) -> None:
        """413 ``too_large`` for a height field or voxel grid over the configured limits."""
        s = self._settings
        if nx * ny > s.max_terrain_cells:
            raise too_large(
                f"this height field ({nx} x {ny}) has",
                nx * ny,
                "cells",
                s.max_terrain_cells,
                "DOWNWIND_MAX_TERRAIN_CELLS",
            )
        try:
            nz = params.nz
        except OverflowError:  # z_max_m / dz_m beyond any float: more levels than any limit
            nz = s.max_terrain_voxels + 1
        voxels = nx * ny * nz
        if voxels > s.max_terrain_voxels:
            raise too_large(
                f"this voxel grid ({nx} x {ny} x {nz}) needs",
                voxels,
                "voxels",
                s.max_terrain_voxels,
                "DOWNWIND_MAX_TERRAIN_VOXELS",
            )

    async def create(
        self,
        heights_m: object,
        params: VoxelParams,
        *,
        georef: Georeference | None = None,
        geo_meta: dict | None = None,
        volumes: list[dict] | None = None,
        caller: Caller = ANYONE,
    ) -> tuple[dict, bool]:
        """Voxelise and store a terrain, once per content and tenant (the caller's).

        ``heights_m`` is a ``(ny, nx)`` grid in metres (NaN = nodata).
        ``georef`` and ``geo_meta`` (:meth:`core.geo.GeoGrid.metadata`) come
        with a DEM; ``volumes`` are no-fly volumes (:mod:`core.nofly`).
        Returns the public metadata and whether this call created it.
        Concurrent identical uploads share one voxelisation.
        """
        params.validate()
        h = await asyncio.to_thread(as_height_field, heights_m)
        self.check_limits(h.shape[0], h.shape[1], params)
        terrain_id = await asyncio.to_thread(terrain_id_for, h, params, georef, volumes, caller.tenant)
        if terrain_id in self._local:
            await self.ensure_stored(self._local[terrain_id])
            return public_meta(self._local[terrain_id].meta), False
        pending = self._inflight.get(terrain_id)
        if pending is not None:
            return public_meta(await asyncio.shield(pending)), False
        future = asyncio.get_running_loop().create_future()
        self._inflight[terrain_id] = future
        try:
            meta, created = await self._create(
                terrain_id, h, params, georef, geo_meta, volumes, caller.tenant
            )
            future.set_result(meta)
            return public_meta(meta), created
        except BaseException as exc:
            future.set_exception(exc)
            future.exception()  # retrieved: nobody else may be waiting
            raise
        finally:
            del self._inflight[terrain_id]

    async def _create(
        self,
        terrain_id: str,
        h: np.ndarray,
        params: VoxelParams,
        georef: Georeference | None,
        geo_meta: dict | None,
        volumes: list[dict] | None,
        tenant: str,
    ) -> tuple[dict, bool]:
        try:
            stored = (
                await self._store.get_terrain(terrain_id)
                if await self._store.exists(terrain_key(terrain_id))
                else None
            )
            if stored is not None:  # another process made it
                await self._store.delete(tombstone_key(terrain_id))
                self._keep(self._share(stored))
                return stored.meta, False
            terrain = await asyncio.to_thread(self._voxelise, h, params, georef, volumes)
            meta = formatter.terrain_meta(terrain_id, terrain, geo=geo_meta, nofly_volumes=len(volumes or ()))
            if georef is not None:
                meta["georeference"] = georef.to_dict()  # for the workers and the other processes
            meta["tenant"] = tenant
            stored = StoredTerrain(meta=meta, heights_m=h, free=terrain.free)
            await self._store.put_terrain(stored, self._settings.terrain_ttl_s)
            await self._store.delete(tombstone_key(terrain_id))
        except StoreUnavailable as exc:
            self._metrics.store_errors.inc()
            raise unavailable(f"the terrain store is down ({exc})", self._settings.retry_after_s) from exc
        self._keep(self._share(stored))
        return stored.meta, True

    async def create_from_json(self, body: TerrainCreate, caller: Caller = ANYONE) -> tuple[dict, bool]:
        """Create the terrain of a JSON request: heights (null = nodata), voxel parameters, volumes."""
        params = VoxelParams(
            cell_m=body.cell_m,
            dz_m=body.dz_m,
            z_max_m=body.z_max_m,
            clearance_m=body.clearance_m,
            side_rule=body.side_rule,
            max_agl_m=body.max_agl_m,
        )
        heights = [[float("nan") if h is None else h for h in row] for row in body.heights_m]
        volumes = None if body.nofly is None else [v.model_dump() for v in body.nofly]
        return await self.create(heights, params, volumes=volumes, caller=caller)

    async def create_from_dem(
        self, data: bytes, form: TerrainUploadForm, caller: Caller = ANYONE
    ) -> tuple[dict, bool]:
        """Read an uploaded GeoTIFF or ESRI ASCII grid (:func:`core.geo.read_dem`) and create its terrain.

        The cell and voxel limits apply to the raster's declared size, before
        its pixels are read: with a ``z_max_m`` the voxel limit becomes a cell
        limit through the number of levels.  Without one the ceiling is the
        highest ground plus ``max_agl_m``, known once the heights are read, and
        the voxel limit is checked then.
        """
        s = self._settings
        params = VoxelParams(
            cell_m=form.cell_m or 1.0,  # replaced by the DEM's cell below; validates the other fields now
            dz_m=form.dz_m,
            z_max_m=form.z_max_m
            or form.max_agl_m,  # the real ceiling is set below once the heights are known
            clearance_m=form.clearance_m,
            side_rule=form.side_rule,
            max_agl_m=form.max_agl_m,
        )
        params.validate()
        max_cells, cells_setting = s.max_terrain_cells, "DOWNWIND_MAX_TERRAIN_CELLS"
        if form.z_max_m is not None:
            try:
                nz = params.nz
            except OverflowError:
                nz = s.max_terrain_voxels + 1
            if s.max_terrain_voxels // max(1, nz) < max_cells:
                max_cells = max(1, s.max_terrain_voxels // max(1, nz))
                cells_setting = f"DOWNWIND_MAX_TERRAIN_VOXELS / {nz} levels"
        try:
            grid = await asyncio.to_thread(
                read_dem,
                data,
                cell_m=form.cell_m,
                resampling=form.resampling,
                crs=form.crs,
                max_bytes=s.max_upload_bytes,
                max_cells=max_cells,
            )
        except TooLarge as exc:
            bytes_over = exc.figures.get("unit") == "bytes"
            raise too_large(
                "this DEM has" if bytes_over else "this DEM's grid has",
                # read_dem's TooLarge figures are counts of bytes or cells.
                int(cast(SupportsInt, exc.figures["actual"])),
                "bytes" if bytes_over else "cells",
                int(cast(SupportsInt, exc.figures["limit"])),
                "DOWNWIND_MAX_UPLOAD_BYTES" if bytes_over else cells_setting,
            ) from exc
        params = replace(params, cell_m=grid.cell_m)
        if form.z_max_m is None:
            params = replace(params, z_max_m=float(np.nanmax(grid.heights_m)) + form.max_agl_m)
        volumes = None if form.nofly is None else [v.model_dump() for v in form.nofly]
        grid_georef = grid.georeference
        georef: Georeference | None = grid_georef
        if grid_georef.crs is None and grid_georef.origin_xy == (0.0, 0.0):
            # No CRS and its first cell centred at (0, 0): the grid says nothing a plain height
            # field does not, so it is that terrain, with the same id as its JSON twin.
            georef = None
        return await self.create(
            grid.heights_m, params, georef=georef, geo_meta=grid.metadata(), volumes=volumes, caller=caller
        )

    @staticmethod
    def _voxelise(
        h: np.ndarray, params: VoxelParams, georef: Georeference | None, volumes: list[dict] | None
    ):
        mask = nofly_mask(h, params, volumes, georef) if volumes else None
        return voxelise(h, params, extra_blocked=mask)

    @property
    def pending(self) -> int:
        """Terrains held here that the store lacked at the last look and could not take."""
        return len(self._unstored)

    async def resync(self, restarted: bool) -> None:
        """After the store came back empty (``restarted``), or while some terrain is pending, give it the
        terrains this process holds and it lacks."""
        if not (restarted or self._unstored):
            return
        for local in list(self._local.values()):
            await self.ensure_stored(local)

    async def ensure_stored(self, local: LocalTerrain, verify: bool = False) -> None:
        """Re-store a terrain we hold but the store lost (evicted or flushed); deleted ones stay deleted.

        With ``verify`` the stored value is read and decoded too, and one that does not decode
        (corrupt) is replaced by this process's copy: what other processes (a job's workers) will
        read is then whole, not only present."""
        terrain_id = local.meta["terrain_id"]
        try:
            if verify:
                lost = await self._store.get_terrain(terrain_id) is None
            else:
                lost = not await self._store.exists(terrain_key(terrain_id))
            if lost:
                buf = shm_buffer(local.shm)
                n_h = int(np.prod(local.ref.heights_shape)) * 8
                heights = np.frombuffer(buf[:n_h], np.float64).reshape(local.ref.heights_shape).copy()
                free = (
                    np.frombuffer(buf[n_h : n_h + int(np.prod(local.ref.free_shape))], np.uint8)
                    .reshape(local.ref.free_shape)
                    .copy()
                )
                await self._store.put_terrain(
                    StoredTerrain(local.meta, heights, free), self._settings.terrain_ttl_s
                )
                await self._store.delete(tombstone_key(terrain_id))
            self._unstored.discard(terrain_id)
        except StoreUnavailable:
            self._metrics.store_errors.inc()  # we still hold it; the resync tries again
            self._unstored.add(terrain_id)

    async def acquire(self, terrain_id: str, caller: Caller = ANYONE) -> LocalTerrain:
        """The terrain held locally, loading it from the store if needed.

        Raises 404 ``terrain_not_found`` (also for another tenant's terrain: the
        caller learns nothing of it), or 503 ``unavailable`` when it is not held
        here and the store is down.
        """
        local = await self._acquire(terrain_id)
        if not caller.owns(local.meta.get("tenant")):
            raise self._not_found(terrain_id)
        return local

    async def _acquire(self, terrain_id: str) -> LocalTerrain:
        held = self._local.get(terrain_id)
        if held is not None:
            try:
                if await self._store.exists(tombstone_key(terrain_id)):
                    self._drop(terrain_id)
                    raise self._not_found(terrain_id)
            except StoreUnavailable:
                self._metrics.store_errors.inc()  # store down: the local copy is all we need
            self._metrics.local_cache.labels("hit").inc()
            return held
        self._metrics.local_cache.labels("miss").inc()
        pending = self._inflight.get(terrain_id)
        if pending is not None:
            await asyncio.shield(pending)
            return await self.acquire(terrain_id)
        future = asyncio.get_running_loop().create_future()
        self._inflight[terrain_id] = future
        try:
            try:
                stored = await self._store.get_terrain(terrain_id)
            except StoreUnavailable as exc:
                self._metrics.store_errors.inc()
                raise unavailable(
                    f"terrain {terrain_id} is not held by this process and the store is down ({exc})",
                    self._settings.retry_after_s,
                ) from exc
            if stored is None:
                raise self._not_found(terrain_id)
            local = await asyncio.to_thread(self._share, stored)
            self._keep(local)
            future.set_result(local.meta)
            return local
        except BaseException as exc:
            future.set_exception(exc)
            future.exception()
            raise
        finally:
            del self._inflight[terrain_id]

    @staticmethod
    def _not_found(terrain_id: str) -> ApiError:
        return ApiError(
            "terrain_not_found",
            f"no terrain {terrain_id}: upload it with POST /v1/terrains",
            terrain_id=terrain_id,
        )

    async def get(self, terrain_id: str, caller: Caller = ANYONE) -> dict:
        """A terrain's public metadata (404 if unknown, or another tenant's)."""
        return public_meta((await self.acquire(terrain_id, caller)).meta)

    async def heights(self, terrain_id: str, caller: Caller = ANYONE) -> np.ndarray:
        """A terrain's ``(ny, nx)`` heights, metres, NaN for nodata (404 if unknown, or another tenant's)."""
        return (await self.acquire(terrain_id, caller)).heights()

    async def delete(self, terrain_id: str, caller: Caller = ANYONE) -> None:
        """Remove a terrain here and from the store (404 if unknown anywhere, or another tenant's)."""
        if not caller.admin:  # whose it is: 404 unless it is there and the caller's
            await self.acquire(terrain_id, caller)
        held = terrain_id in self._local
        self._drop(terrain_id)
        try:
            existed = await self._store.delete(terrain_key(terrain_id))
            await self._store.set(tombstone_key(terrain_id), b"1", TOMBSTONE_TTL_S)
        except StoreUnavailable as exc:
            self._metrics.store_errors.inc()
            raise unavailable(f"the terrain store is down ({exc})", self._settings.retry_after_s) from exc
        if not (existed or held):
            raise self._not_found(terrain_id)

    def close(self) -> None:
        """Release every shared-memory segment, then the name they were made under."""
        self._local.clear()  # each one evicted, so released
        self._segments.close()
