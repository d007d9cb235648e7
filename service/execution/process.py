"""A planner process: the state it keeps and the functions the pool calls in it.

A planner process attaches each terrain's shared-memory segment once and
keeps the rebuilt :class:`~core.VoxelTerrain` (and so the kernel's workspace
cached on it) in an :class:`~service.lru.LRU` by terrain id, so a repeated
plan sends only its task across the process boundary.  The region, when the
service has one, is opened once per process.
"""

from __future__ import annotations

import ctypes
import logging
import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing import shared_memory
from typing import TYPE_CHECKING, Any, overload

import numpy as np

from core import PlanOptions, VoxelParams, VoxelTerrain, WindSeries, flight, kernel, legs, plan, voxelise
from core.geo import Georeference
from core.matrix import plan_many
from core.planner import SearchStats, measured_plan, search_path, straight_legs
from core.terrain import Terrain, voxelise_banded
from service.execution import runner
from service.execution.planners import Planner, TerrainPlanner
from service.execution.runner import PlanOutcome, UnitOutcome
from service.execution.tasks import BatchItemUnit, MatrixRowUnit, PlanTask
from service.lru import LRU

if TYPE_CHECKING:
    # Only a process of a service with a region opens one: the region's modules (rasterio, Redis)
    # are imported then, by unpickling its RegionConfig, and are no start-up cost of the others.
    from service.region import RegionConfig, RegionRuntime

log = logging.getLogger("service.execution.process")


@dataclass(frozen=True)
class TerrainRef:
    """Where a planner process finds a terrain: a shared-memory segment holding the heights
    (float64, ``heights_shape``) followed by the free mask (uint8, ``free_shape``)."""

    terrain_id: str
    shm_name: str
    heights_shape: tuple[int, int]
    free_shape: tuple[int, int, int]
    params: dict[str, Any]
    georef: dict[str, Any] | None = None  # core.geo.Georeference.to_dict(); None for a plain height field


@dataclass
class _Attached:
    planner: TerrainPlanner
    shm: shared_memory.SharedMemory
    nbytes: int


def _detach(_key: object, attached: _Attached) -> None:
    try:
        attached.shm.close()
    except BufferError:  # a view is still alive somewhere; the mapping goes with the process
        pass


def held_bytes(heights_shape: tuple[int, ...], free_shape: tuple[int, ...]) -> int:
    """What a terrain costs a worker that plans on it, bytes: its heights (float64) and voxels (uint8),
    and the search state the kernel keeps for each voxel once it has searched it."""
    voxels = int(np.prod(free_shape))
    return 8 * int(np.prod(heights_shape)) + voxels * (1 + WORKSPACE_BYTES_PER_VOXEL)


#: The kernel's search state per voxel, bytes (:class:`core.kernel.Workspace`: three float64 labels
#: and an int32 stamp).
WORKSPACE_BYTES_PER_VOXEL = 28

_attached: LRU[tuple[str, str], _Attached] = LRU(0, on_evict=_detach)
#: This process's view of the service's region (its DEM and tile cache), if the service has one.
_region: RegionRuntime | None = None


#: prctl(2) option: the signal the kernel sends this process when its parent dies (linux/prctl.h).
PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """Have the kernel SIGKILL this process when the API process that spawned it dies, by SIGKILL too.

    On Linux only (prctl ``PR_SET_PDEATHSIG``); elsewhere a planner process
    outlives a killed API until its next read of the task queue fails.  The
    kernel delivers the signal even while the search runs in compiled code
    holding the GIL, which a watcher thread in this process could not.  The
    signal follows the death of the parent's spawning thread, so the pool
    spawns from the event loop's thread (:mod:`service.execution.pool`).
    """
    if not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
        errno = ctypes.get_errno()
        raise OSError(errno, f"prctl(PR_SET_PDEATHSIG) failed: {os.strerror(errno)}")
    parent = multiprocessing.parent_process()
    if parent is not None and os.getppid() != parent.pid:
        os._exit(1)  # the parent died before the signal was armed: nobody is left to serve


def init(terrain_bytes: int, region: RegionConfig | None = None, compile_part: int | None = None) -> None:
    """Process initializer: die with the API, the memory for attached terrains (bytes), the region,
    and the compiled kernel.

    The first search in a process JIT-loads numba's cache (0.5-5 s); doing it
    here keeps that off the first request.  On an install whose kernel is not
    compiled yet, the pool gives each of its first processes a ``compile_part``
    (an index into :data:`COMPILE_PARTS`): each compiles its part, waits for the
    others' to reach the cache, and then loads the whole, so that the parts
    compile side by side instead of every process compiling everything.
    """
    global _attached, _region
    die_with_parent()
    _attached = LRU(terrain_bytes, getsizeof=lambda a: a.nbytes, on_evict=_detach)
    if region is not None:
        from service.region import RegionRuntime  # rasterio and Redis: a region's process only

        _region = RegionRuntime(region)
    else:
        _region = None
    if compile_part is not None:
        compile_share(compile_part)
    warm()
    if _region is not None:
        _region.warm()


#: How long a process waits for the other processes' parts of a first compile before it compiles
#: them itself (s): a bound for a process that died or a machine far slower than this project's.
COMPILE_WAIT_S = 300.0

_WARM_PARAMS = VoxelParams(z_max_m=40)
_WARM_WIND = WindSeries.from_samples([(0.0, (1.0, 0.5, 0.0)), (1.0, (0.0, 1.0, 0.0))])
_WARM_PATH = np.array([[0, 0, 3], [1, 1, 3], [2, 2, 4], [2, 2, 3]], dtype=np.int64)


def _compile_search(beside_others: bool = False) -> None:
    """The flight along a path, the search kernel, its trace-back and the corners' merge.

    This part waits for nothing, whether or not another compiles beside it (``beside_others``)."""
    terrain = voxelise(np.zeros((3, 3)), _WARM_PARAMS)
    options = PlanOptions(objective="time")
    # The flight first: the other part's straight legs call its leg time (:func:`_compile_legs`).
    stats = SearchStats(neighborhood="forward17", main_axis=None, expanded=0, elapsed_ms=0.0, heap_peak=0)
    measured_plan(terrain.params, (0, 0, 3), (2, 2, 3), _WARM_WIND, options, _WARM_PATH, stats)
    search_path(terrain, (0, 0, 3), (2, 2, 3), _WARM_WIND, options)
    # Last: by then the other part has cached the segments' traversal that the merge calls.
    _load_ray_merge(terrain)


def _compile_legs(beside_others: bool = False) -> None:
    """The straight legs: the segments' traversal, then their shortening and their flight (no search).

    ``beside_others``: another process compiles :func:`_compile_search` at the same time.  This part
    then waits, after the traversal, until that one has cached the flight along a path: the legs'
    time and energy call its functions, and loading them rather than compiling them a second time
    takes about 3 s off this part (a sixth)."""
    terrain = voxelise(np.zeros((3, 3)), _WARM_PARAMS)
    legs.segment_clear(_WARM_PATH[0], _WARM_PATH[3], *terrain.segment_columns())
    if beside_others:
        _wait_until_on_disk((flight.fly_field_path,))
    straight_legs(terrain, _WARM_PATH, _WARM_WIND, PlanOptions(objective="time"))


def _load_ray_merge(terrain: Terrain) -> None:
    """The corners' merge of straight legs, which a path of three legs or fewer never reaches."""
    legs.ray_merge(_WARM_PATH[0], _WARM_PATH[1], _WARM_PATH[3], *terrain.segment_columns())


#: The parts of a first compile, each with the compiled functions whose cache says it is done.  Each
#: is called with ``beside_others=True`` where the parts compile side by side (:func:`compile_share`).
COMPILE_PARTS: tuple[tuple[Callable[..., None], tuple[Any, ...]], ...] = (
    (_compile_search, (kernel.search, kernel.trace_back, flight.fly_field_path, legs.ray_merge)),
    (_compile_legs, (legs.shorten, legs.fly_legs)),
)


def compiled_on_disk(dispatcher: Any) -> bool:
    """Whether numba's on-disk cache has an index for ``dispatcher`` (a function compiled with
    ``cache=True``), wherever numba's cache locator puts it."""
    return os.path.exists(dispatcher._cache._cache_file._index_path)


def compile_share(part: int) -> None:
    """Compile part ``part`` of :data:`COMPILE_PARTS` (a process past the last part compiles none),
    then wait (at most :data:`COMPILE_WAIT_S`) until every part is in numba's cache, so that the
    warm-up after it loads them rather than compiling them a second time."""
    if part < len(COMPILE_PARTS):
        COMPILE_PARTS[part][0](beside_others=True)
    _wait_until_on_disk(tuple(d for _, marks in COMPILE_PARTS for d in marks))


def _wait_until_on_disk(dispatchers: tuple[Any, ...]) -> None:
    """Wait (at most :data:`COMPILE_WAIT_S`) until another process has put ``dispatchers`` in numba's
    cache; past that this process compiles what it needs itself."""
    waited_until = time.monotonic() + COMPILE_WAIT_S
    while not all(compiled_on_disk(d) for d in dispatchers):
        if time.monotonic() > waited_until:
            return
        time.sleep(0.1)


def warm() -> None:
    """Run tiny plans with each objective, on a dense and on a banded terrain (a region's corridor),
    so every kernel specialisation is loaded before the first request."""
    # The search reads the clock (an object-mode block, compiled on its first call) every
    # CLOCK_EVERY expansions, which no tiny plan reaches: without this the first real plan compiles it.
    kernel.monotonic_s()
    for terrain in (
        voxelise(np.zeros((3, 3)), _WARM_PARAMS),
        voxelise_banded(np.zeros((3, 3)), _WARM_PARAMS),
    ):
        for objective in ("weighted", "time", "distance"):
            plan(
                terrain,
                (0, 0, 3),
                (2, 2, 3),
                _WARM_WIND,
                PlanOptions(objective=objective),
                compare_classic=True,
            )
        plan_many(terrain, (0, 0, 3), [(2, 2, 3), (2, 0, 3)], _WARM_WIND, PlanOptions(objective="time"))
        _load_ray_merge(terrain)


def ping() -> int:
    """Liveness probe: the process id."""
    return os.getpid()


def _release_deleted() -> None:
    """Detach the terrains whose segment the API has unlinked (deleted or evicted there): their memory
    goes back to the system now rather than when the LRU would reach them."""
    if not os.path.isdir(SHM_DIR):
        return  # not Linux: the LRU alone bounds them
    for key in [k for k in _attached if not os.path.exists(os.path.join(SHM_DIR, k[1]))]:
        _detach(key, _attached.pop(key))


#: Where POSIX shared memory lives on Linux: a segment's file is there until it is unlinked.
SHM_DIR = "/dev/shm"


def _terrain(ref: TerrainRef) -> TerrainPlanner:
    _release_deleted()
    key = (ref.terrain_id, ref.shm_name)
    hit = _attached.get(key)
    if hit is not None:
        return hit.planner
    shm = shared_memory.SharedMemory(name=ref.shm_name)
    n_heights = int(np.prod(ref.heights_shape))
    heights = np.ndarray(ref.heights_shape, dtype=np.float64, buffer=shm.buf, offset=0)
    free = np.ndarray(ref.free_shape, dtype=np.uint8, buffer=shm.buf, offset=8 * n_heights)
    terrain = VoxelTerrain(heights_m=heights, params=VoxelParams(**ref.params), free=free)
    georef = None if ref.georef is None else Georeference.from_dict(ref.georef)
    planner = TerrainPlanner(terrain, ref.terrain_id, georef)
    _attached[key] = _Attached(planner, shm, held_bytes(ref.heights_shape, ref.free_shape))
    return planner


def _planner(ref: TerrainRef | None) -> Planner:
    if ref is not None:
        return _terrain(ref)
    if _region is None:  # the pool was built without the region: a bug in the caller
        raise RuntimeError("this planner process has no region")
    return _region


def run_any(
    ref: TerrainRef | None, task: PlanTask | BatchItemUnit | MatrixRowUnit
) -> PlanOutcome | UnitOutcome:
    """:func:`run`, by one signature (an executor takes no overloads)."""
    return run(ref, task)


@overload
def run(ref: TerrainRef | None, task: PlanTask) -> PlanOutcome: ...
@overload
def run(ref: TerrainRef | None, task: BatchItemUnit | MatrixRowUnit) -> UnitOutcome: ...
def run(ref: TerrainRef | None, task: PlanTask | BatchItemUnit | MatrixRowUnit) -> PlanOutcome | UnitOutcome:
    """Run a task (:func:`service.execution.runner.run`) on a shared terrain, or on the region
    (``ref`` None).  Core errors are raised as they are: they pickle back to the API."""
    return runner.run(task, _planner(ref))
