"""The planner's process pool: A* never runs on the event loop.

A bounded number of plans may be in flight (workers + queue_size); past that
the caller gets :class:`Overloaded` at once instead of piling up work.  A
worker that dies (OOM killer, SIGKILL) breaks the executor: the plans in
flight get :class:`WorkerDied`, and the pool is rebuilt for the next request.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import overload

from core import kernel
from service.execution import process
from service.execution.process import TerrainRef
from service.execution.runner import PlanOutcome, UnitOutcome
from service.execution.tasks import BatchItemUnit, MatrixRowUnit, PlanTask
from service.region import RegionConfig

log = logging.getLogger("service.execution.pool")


def _log_warm_failure(task: asyncio.Task) -> None:
    if not task.cancelled() and task.exception() is not None:
        log.error("warming the rebuilt pool failed: %s", task.exception())


#: What a first compile of every kernel specialisation took on this project's shared 2-core machine, from
#: a fresh clone (s; README "Set up", measured with benchmarks/startup.py).
COMPILE_ESTIMATE_S = 35


def kernel_cached() -> bool:
    """Whether numba's on-disk cache of the search kernel exists (beside core/kernel.py)."""
    cache = Path(kernel.__file__).parent / "__pycache__"
    return any(cache.glob("kernel.search-*.nbi"))


def _run_in_process(
    ref: TerrainRef | None, task: PlanTask | BatchItemUnit | MatrixRowUnit
) -> PlanOutcome | UnitOutcome:
    """:func:`service.execution.process.run`, by one signature (an executor takes no overloads)."""
    return process.run(ref, task)


class Overloaded(Exception):
    """Every worker is busy and the queue is full."""


class WorkerDied(Exception):
    """The worker running this task died; the pool has been rebuilt."""


class PlannerPool:
    """A process pool of ``size`` workers with a bounded queue of ``queue_size`` tasks."""

    def __init__(
        self,
        size: int,
        queue_size: int,
        terrain_bytes: int = 2 * 1024**3,
        on_depth: Callable[[int], None] = lambda depth: None,
        region: RegionConfig | None = None,
    ) -> None:
        self.size = size
        self.queue_size = queue_size
        self._terrain_bytes = terrain_bytes
        self.region = region
        self.on_depth = on_depth
        # spawn, not fork: the parent runs an event loop and threads, which fork would copy mid-flight.
        self._context = multiprocessing.get_context("spawn")
        self._executor: ProcessPoolExecutor | None = None
        self._generation = 0
        self._pending = 0
        self._closed = False
        self._rewarm: asyncio.Task | None = None
        self._warming: asyncio.Task | None = None

    @property
    def pending(self) -> int:
        """Tasks submitted and not yet finished (running plus queued)."""
        return self._pending

    def _new_executor(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            max_workers=self.size,
            mp_context=self._context,
            initializer=process.init,
            initargs=(self._terrain_bytes, self.region),
        )

    async def start(self) -> None:
        """Start the workers and wait until each has loaded the kernel (:meth:`launch`, then wait)."""
        await self.launch()

    def launch(self) -> asyncio.Task:
        """Start the workers; returns the task that finishes once each has loaded the kernel, saying
        what it is doing: the first start of an install compiles the kernel (tens of seconds, once),
        later ones load it.  Plans may be submitted at once: they wait for the kernel in the workers,
        and :attr:`warming` says so meanwhile."""
        began = time.perf_counter()
        if kernel_cached():
            log.info("loading the compiled planner kernel into %d workers", self.size)
        else:
            log.info(
                "compiling the planner kernel, once for this install: about %d s on 2 cores (the compiled "
                "code is cached beside the sources; later starts load it in about a second)",
                COMPILE_ESTIMATE_S,
            )
        self._executor = self._new_executor()

        async def warm(executor: ProcessPoolExecutor) -> None:
            await self._warm(executor)
            elapsed_s = time.perf_counter() - began
            log.info("planner kernel ready in %d workers after %.1f s", self.size, elapsed_s)

        self._warming = asyncio.get_running_loop().create_task(warm(self._executor))
        return self._warming

    @property
    def warming(self) -> bool:
        """Whether the workers are still loading (or compiling) the kernel after :meth:`launch`."""
        return self._warming is not None and not self._warming.done()

    async def _warm(self, executor: ProcessPoolExecutor) -> None:
        loop = asyncio.get_running_loop()
        # With spawn, the first submit launches every worker, and each runs init() before any task.
        await asyncio.gather(*(loop.run_in_executor(executor, process.ping) for _ in range(self.size)))

    def _rebuild(self, generation: int) -> None:
        if generation != self._generation or self._closed:
            return  # someone else already rebuilt it
        log.error("a planner worker died; rebuilding the pool of %d", self.size)
        old = self._executor
        self._generation += 1
        self._executor = self._new_executor()
        if old is not None:
            old.shutdown(wait=False, cancel_futures=True)
        # Start the new workers now, so that the next request does not also wait for the spawn.
        self._rewarm = asyncio.get_running_loop().create_task(self._warm(self._executor))
        self._rewarm.add_done_callback(_log_warm_failure)

    def alive(self) -> bool:
        """Whether the pool can take work (started, not closed, no dead worker)."""
        ex = self._executor
        if ex is None or self._closed or getattr(ex, "_broken", False):
            return False
        procs = getattr(ex, "_processes", None) or {}
        return all(p.is_alive() for p in procs.values())

    def worker_pids(self) -> list[int]:
        """Process ids of the current workers (for tests and diagnostics)."""
        ex = self._executor
        return [p.pid for p in (getattr(ex, "_processes", None) or {}).values() if p.pid] if ex else []

    @overload
    async def run(self, ref: TerrainRef | None, task: PlanTask) -> PlanOutcome: ...
    @overload
    async def run(self, ref: TerrainRef | None, task: BatchItemUnit | MatrixRowUnit) -> UnitOutcome: ...
    async def run(
        self, ref: TerrainRef | None, task: PlanTask | BatchItemUnit | MatrixRowUnit
    ) -> PlanOutcome | UnitOutcome:
        """Run ``task`` in a planner process (:func:`service.execution.process.run`: on the shared
        terrain ``ref``, or on the region) and return its outcome; core errors are raised as they are.

        Raises :class:`Overloaded` when ``size + queue_size`` tasks are already
        pending, :class:`WorkerDied` when the worker died under this task.
        """
        if self._closed or self._executor is None:
            raise WorkerDied("the planner pool is not running")
        if self._pending >= self.size + self.queue_size:
            raise Overloaded(f"{self._pending} plans pending (workers {self.size}, queue {self.queue_size})")
        self._pending += 1
        self.on_depth(self._pending)
        try:
            for attempt in range(2):
                executor, generation = self._executor, self._generation
                try:
                    future = executor.submit(_run_in_process, ref, task)
                except (BrokenProcessPool, RuntimeError):
                    # Broken before this task was sent (an idle worker died): rebuild and resend once.
                    if attempt == 1:
                        raise WorkerDied("the planner pool could not be restarted") from None
                    self._rebuild(generation)
                    continue
                try:
                    return await asyncio.wrap_future(future)
                except BrokenProcessPool:
                    self._rebuild(generation)
                    raise WorkerDied("the planner worker died during this request") from None
            raise AssertionError("unreachable")
        finally:
            self._pending -= 1
            self.on_depth(self._pending)

    async def close(self) -> None:
        """Let running tasks finish, then stop the workers (no orphans)."""
        self._closed = True
        executor, self._executor = self._executor, None
        if executor is not None:
            await asyncio.to_thread(executor.shutdown, wait=True)
