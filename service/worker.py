"""Code that runs inside the planner's worker processes.

A worker attaches each terrain's shared-memory segment once and keeps the
rebuilt :class:`~core.VoxelTerrain` (and so the kernel's workspace cached on
it) in a small LRU keyed by terrain id, so a repeated plan sends only the
request itself across the process boundary.
"""

from __future__ import annotations

import json
import logging
import os
from collections import OrderedDict
from dataclasses import dataclass
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from core import PlanningError, PlanOptions, VoxelParams, VoxelTerrain, WindSeries, kernel, plan, voxelise
from core.geo import Georeference
from core.matrix import plan_many
from core.terrain import voxelise_banded
from service import units
from service.planners import TerrainPlanner
from service.region import RegionConfig, RegionRuntime
from service.translate import problem_of

log = logging.getLogger("service.worker")


@dataclass(frozen=True)
class TerrainRef:
    """Where a worker finds a terrain: a shared-memory segment holding the
    heights (float64, ``heights_shape``) followed by the free mask (uint8, ``free_shape``)."""

    terrain_id: str
    shm_name: str
    heights_shape: tuple[int, int]
    free_shape: tuple[int, int, int]
    params: dict[str, Any]
    georef: dict[str, Any] | None = None  # core.geo.Georeference.to_dict(); None for a plain height field


_cache: OrderedDict[tuple[str, str], tuple[VoxelTerrain, shared_memory.SharedMemory]] = OrderedDict()
_cache_size = 2
#: This process's view of the service's region (its DEM and tile cache), if the service has one.
_region: RegionRuntime | None = None


def init(cache_size: int, region: RegionConfig | None = None) -> None:
    """Worker initializer: size the terrain cache, open the region, and load the compiled kernel.

    The first search in a process JIT-loads numba's cache (0.5-5 s); doing it
    here keeps that off the first request.
    """
    global _cache_size, _region
    _cache_size = cache_size
    _region = None if region is None else RegionRuntime(region)
    warm()
    if _region is not None:
        _region.warm()


def run_region_plan(plan_id: str, request: dict[str, Any]) -> tuple[str, Any]:
    """Plan one request on the service's region; returns as :func:`run_plan`."""
    return _encoded(*_region_runtime().plan_body(plan_id, request))


def _region_runtime() -> RegionRuntime:
    if _region is None:  # the pool was built without the region: a bug in the caller
        raise RuntimeError("this worker has no region")
    return _region


def _encoded(status: str, result: Any) -> tuple[str, Any]:
    """A :func:`plan_body` result with the body serialised here, off the event loop."""
    if status == "error":
        return status, result
    body, elapsed_ms, expanded = result
    return "ok", (json.dumps(body, separators=(",", ":"), allow_nan=False).encode(), elapsed_ms, expanded)


def warm() -> None:
    """Run tiny plans with each objective, on a dense and on a banded terrain (a region's corridor),
    so every kernel specialisation is loaded before the first request."""
    # The search reads the clock (an object-mode block, compiled on its first call) every
    # CLOCK_EVERY expansions, which no tiny plan reaches: without this the first real plan compiles it.
    kernel.monotonic_s()
    params = VoxelParams(z_max_m=40)
    wind = WindSeries.from_samples([(0.0, (1.0, 0.5, 0.0)), (1.0, (0.0, 1.0, 0.0))])
    for terrain in (voxelise(np.zeros((3, 3)), params), voxelise_banded(np.zeros((3, 3)), params)):
        for objective in ("weighted", "time", "distance"):
            plan(terrain, (0, 0, 3), (2, 2, 3), wind, PlanOptions(objective=objective), compare_classic=True)
        plan_many(terrain, (0, 0, 3), [(2, 2, 3), (2, 0, 3)], wind, PlanOptions(objective="time"))  # resuming


def ping() -> int:
    """Liveness probe: the worker's pid."""
    return os.getpid()


def _terrain(ref: TerrainRef) -> VoxelTerrain:
    key = (ref.terrain_id, ref.shm_name)
    hit = _cache.get(key)
    if hit is not None:
        _cache.move_to_end(key)
        return hit[0]
    shm = shared_memory.SharedMemory(name=ref.shm_name)
    n_heights = int(np.prod(ref.heights_shape))
    heights = np.ndarray(ref.heights_shape, dtype=np.float64, buffer=shm.buf, offset=0)
    free = np.ndarray(ref.free_shape, dtype=np.uint8, buffer=shm.buf, offset=8 * n_heights)
    terrain = VoxelTerrain(heights_m=heights, params=VoxelParams(**ref.params), free=free)
    _cache[key] = (terrain, shm)
    while len(_cache) > _cache_size:
        _, (old, old_shm) = _cache.popitem(last=False)
        del old
        try:
            old_shm.close()
        except BufferError:  # a view is still alive somewhere; the mapping goes with the process
            pass
    return terrain


def run_plan(ref: TerrainRef, plan_id: str, request: dict[str, Any]) -> tuple[str, Any]:
    """Plan one request on a shared terrain.

    Returns ``("ok", (body_bytes, elapsed_ms, expanded))`` with the response's
    JSON bytes (serialised here, off the event loop), or ``("error", problem)``
    where problem is an ApiError's fields: core exceptions do not pickle, and
    the mapping to api.md codes stays in :mod:`service.errors`.
    """
    try:
        terrain = _terrain(ref)
    except PlanningError as exc:
        return "error", problem_of(exc)
    georef = None if ref.georef is None else Georeference.from_dict(ref.georef)
    return plan_on(terrain, ref.terrain_id, georef, plan_id, request)


def plan_on(
    terrain: VoxelTerrain, terrain_id: str, georef: Georeference | None, plan_id: str, request: dict[str, Any]
) -> tuple[str, Any]:
    """Plan one request on a terrain already in this process; returns as :func:`run_plan`."""
    return _encoded(*TerrainPlanner(terrain, terrain_id, georef).plan_body(plan_id, request))


def run_unit(ref: TerrainRef, unit: dict[str, Any]) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Run one work unit of a batch or matrix (:func:`service.units.execute_unit`) on a shared terrain.

    Returns the unit's result and the plan bodies to store, by plan id.
    """
    try:
        terrain = _terrain(ref)
    except PlanningError as exc:  # core exceptions do not pickle
        raise RuntimeError(f"terrain {ref.terrain_id} could not be attached: {exc}") from None
    georef = None if ref.georef is None else Georeference.from_dict(ref.georef)
    return units.execute_unit(unit, TerrainPlanner(terrain, ref.terrain_id, georef))


def run_region_unit(unit: dict[str, Any]) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Run one work unit of a batch or matrix on the service's region; returns as :func:`run_unit`."""
    return units.execute_unit(unit, _region_runtime())
