"""The planner's process pool: A* never runs on the event loop.

The pool is ``size`` planner processes, each in a one-process executor of its
own, and the dispatch is ours: a task is sent only to an idle process, and
waits in the pool's queue (in the API, not in any executor) until one is idle.
So a process that dies (OOM killer, SIGKILL) was running exactly one task: that
task gets :class:`WorkerDied`, the others finish, and only that process is
replaced.  One shared ``ProcessPoolExecutor`` would instead fail every task in
flight with ``BrokenProcessPool`` and respawn all of its workers.

A bounded number of plans may be in flight (workers + queue_size); past that
the caller gets :class:`Overloaded` at once instead of piling up work.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import TYPE_CHECKING, Any, overload

from service.segments import SegmentOwner

if TYPE_CHECKING:
    # The planner process's module imports the core, numpy and numba (0.3 s): the pool imports it
    # after spawning its first process (spawn), so that process starts that much sooner.
    from service.execution.process import TerrainRef
    from service.execution.runner import PlanOutcome, UnitOutcome
    from service.execution.tasks import BatchItemUnit, MatrixRowUnit, PlanTask
    from service.region import RegionConfig  # the region's modules (rasterio, Redis): a region's service

log = logging.getLogger("service.execution.pool")


def _log_warm_failure(ready: Future) -> None:
    if not ready.cancelled() and ready.exception() is not None:
        log.error("warming a replacement planner process failed: %s", ready.exception())


#: About what a first compile takes on this project's shared 2-core machine, the two parts side by side
#: (s; README "Set up", measured with benchmarks/startup.py: 11-12 s quiet, 15-17 s under load).
COMPILE_ESTIMATE_S = 15


def kernel_cached() -> bool:
    """Whether numba's on-disk cache holds the whole first compile (:data:`process.COMPILE_PARTS`)."""
    from service.execution import process

    return all(process.compiled_on_disk(d) for _, marks in process.COMPILE_PARTS for d in marks)


class _InProcess:
    """A function of :mod:`service.execution.process`, by name: pickled without importing that module
    (and the core) here, called where it is unpickled, in a planner process."""

    def __init__(self, name: str) -> None:
        self.name = name

    def __call__(self, *args: Any) -> Any:
        from service.execution import process

        return getattr(process, self.name)(*args)


#: How often the API looks at numba's cache for the parts of a first compile (s).
COMPILE_POLL_S = 0.5


def _summary(part: Callable[[], None]) -> str:
    """The first sentence of a compile part's docstring, lower-cased: what it compiles."""
    doc = (part.__doc__ or part.__name__).strip().split(" (")[0].rstrip(".")
    return doc[:1].lower() + doc[1:]


class Overloaded(Exception):
    """Every worker is busy and the queue is full."""


class WorkerDied(Exception):
    """The worker running this task died; it has been replaced."""


class _Slot:
    """One planner process in an executor of its own; ``busy`` while a task of the pool holds it."""

    def __init__(
        self,
        new_executor: Callable[[int | None], ProcessPoolExecutor],
        compile_part: int | None = None,
        deferred: bool = False,
    ) -> None:
        self._new_executor = new_executor
        self.busy = False
        self.start(compile_part, deferred)

    def start(self, compile_part: int | None = None, deferred: bool = False) -> None:
        """Put a new process in the slot; :attr:`ready` is done once it has loaded the kernel (after
        compiling its ``compile_part`` of a first compile, if given: :func:`process.init`).  A
        ``deferred`` slot's process starts at :meth:`spawn_now`, or with the first task sent to it."""
        self.executor = self._new_executor(compile_part)
        self.deferred = deferred
        self.ready: Future[int] = Future()  # replaced by the probe's at spawn_now
        if not deferred:
            self.spawn_now()

    def spawn_now(self) -> None:
        """Start the process, if no task has, and have :attr:`ready` follow it (once per start)."""
        self.deferred = False
        # The first submit spawns the process, which runs process.init before this probe.
        self.ready = self.executor.submit(_InProcess("ping"))

    def dead(self) -> bool:
        """Whether the process has died (the executor is broken, or its process has exited)."""
        if getattr(self.executor, "_broken", False):
            return True
        procs = getattr(self.executor, "_processes", None) or {}
        return any(not p.is_alive() for p in procs.values())

    def pid(self) -> int | None:
        procs = getattr(self.executor, "_processes", None) or {}
        return next((p.pid for p in procs.values() if p.pid), None)


class PlannerPool:
    """``size`` planner processes with a bounded queue of ``queue_size`` tasks."""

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
        # Under spawn each executor's queues hold named semaphores in /dev/shm until they are collected;
        # named under a tag of the pool's own, those of a pool killed with its resource tracker are the
        # next start's sweep to unlink (service.segments).
        self._semaphores = SegmentOwner()
        self._slots: list[_Slot] = []
        # Tasks waiting for an idle process, first come first served; each gets the slot it is handed.
        self._waiters: deque[asyncio.Future[_Slot]] = deque()
        self._pending = 0
        self._closed = False
        self._warming: asyncio.Task | None = None
        self._loaded = 0  # workers of the launch that have loaded the kernel
        self._began = 0.0
        self._compiling = False

    @property
    def pending(self) -> int:
        """Tasks submitted and not yet finished (running plus queued)."""
        return self._pending

    def _new_executor(self, compile_part: int | None) -> ProcessPoolExecutor:
        # Its process is spawned by the first submit, from the event loop's thread, which lives as long
        # as the service: the parent-death signal (process.init) follows the spawning thread's end.
        with self._semaphores.naming_semaphores():  # the executor makes its queues, and their locks, here
            return ProcessPoolExecutor(
                max_workers=1,
                mp_context=self._context,
                initializer=_InProcess("init"),
                initargs=(self._terrain_bytes, self.region, compile_part),
            )

    async def start(self) -> None:
        """Start the workers and wait until each has loaded the kernel (:meth:`launch`, then wait)."""
        await self.launch()

    def spawn(self) -> None:
        """Start the planner processes now, without an event loop: each imports the core and loads
        (or, on a fresh install, compiles its part of) the kernel while the caller goes on, which is
        how ``python -m service`` has them start while the API imports the web framework.  Where the
        kernel is compiled already only the first starts now, and :meth:`launch` starts the others
        once it has loaded the kernel.  Call it from the thread that runs the event loop afterwards
        (:func:`process.die_with_parent`); :meth:`launch` calls it if nobody has."""
        if self._slots:
            return
        self._began = time.perf_counter()
        # The first process starts before this one imports the core (kernel_cached): on a fresh install
        # it compiles the first part, and with the kernel compiled that part only loads it.
        self._slots = [_Slot(self._new_executor, 0 if self.size > 1 else None)]
        self._compiling = not kernel_cached()
        # A first compile's parts go side by side, a process each.  Loading a compiled kernel, the
        # first process loads it alone and the others start once it has (launch): every process
        # loading at once beside the API's imports, on 2 cores, made the first plan wait for all.
        self._slots += [
            _Slot(self._new_executor, n if self._compiling else None, deferred=not self._compiling)
            for n in range(1, self.size)
        ]

    def launch(self) -> asyncio.Task:
        """Start the workers (:meth:`spawn`, unless done); returns the task that finishes once each
        has loaded the kernel, saying what it is doing: the first start of an install compiles the
        kernel (tens of seconds, once), later ones load it.  Plans may be submitted at once: they go to
        a worker that has loaded the kernel, or wait for one, and :attr:`warming` says so until the
        first has."""
        self.spawn()
        if self._compiling:
            log.info(
                "compiling the planner kernel, once for this install: about %d s on 2 cores (the compiled "
                "code is cached beside the sources; later starts load it in about a second)",
                COMPILE_ESTIMATE_S,
            )
        else:
            log.info("loading the compiled planner kernel into %d workers", self.size)
        began = self._began

        async def report_parts() -> None:
            """Log each part of a first compile as it reaches numba's cache (a few lines in tens of s)."""
            from service.execution import process

            pending = dict(enumerate(process.COMPILE_PARTS, start=1))
            for i, (part, _) in pending.items():
                log.info("compiling part %d of %d: %s", i, len(pending), _summary(part))
            while pending:
                await asyncio.sleep(COMPILE_POLL_S)
                for i, (part, marks) in list(pending.items()):
                    if all(process.compiled_on_disk(d) for d in marks):
                        log.info(
                            "compiled part %d (%s) after %.1f s",
                            i,
                            _summary(part),
                            time.perf_counter() - began,
                        )
                        del pending[i]

        async def warm(slots: list[_Slot]) -> None:
            reporting = asyncio.get_running_loop().create_task(report_parts()) if self._compiling else None
            try:
                await _loaded_in_turn(slots)
            finally:
                if reporting is not None:
                    reporting.cancel()

        async def _loaded_in_turn(slots: list[_Slot]) -> None:
            loading = {asyncio.wrap_future(slot.ready) for slot in slots if not slot.deferred}
            while loading:
                done, loading = await asyncio.wait(loading, return_when=asyncio.FIRST_COMPLETED)
                for ready in done:
                    ready.result()
                    self._loaded += 1
                    # One worker plans: ready; the others join as they finish.
                    if self._loaded == 1 < self.size:
                        log.info(
                            "planner kernel loaded in a first worker after %.1f s",
                            time.perf_counter() - began,
                        )
                for slot in slots:
                    if slot.deferred and not self._closed:  # a first worker has loaded: the others start
                        slot.spawn_now()
                        loading.add(asyncio.wrap_future(slot.ready))
            log.info(
                "planner kernel ready in %d workers after %.1f s", self.size, time.perf_counter() - began
            )

        self._warming = asyncio.get_running_loop().create_task(warm(list(self._slots)))
        return self._warming

    @property
    def warming(self) -> bool:
        """Whether no worker has loaded (or compiled) the kernel yet after :meth:`launch`."""
        return self._warming is not None and not self._warming.done() and self._loaded == 0

    def _replace(self, slot: _Slot) -> None:
        """Put a new process in the slot of one that died; the others go on as they are."""
        old = slot.executor
        log.error("a planner worker died; replacing it (the other %d go on)", self.size - 1)
        slot.start()
        slot.ready.add_done_callback(_log_warm_failure)
        old.shutdown(wait=False, cancel_futures=True)

    def _replace_dead_idle(self) -> None:
        """Replace each idle process found dead: it died between tasks, so no task is lost with it."""
        if self._closed:
            return
        for slot in self._slots:
            if not slot.busy and slot.dead():
                self._replace(slot)

    def alive(self) -> bool:
        """Whether the pool can take work: started, not closed, each process alive or being replaced.

        A process found dead while idle is replaced here (it loses no task), so that a pool whose
        readiness is polled heals without waiting for a request."""
        if self._closed or not self._slots:
            return False
        self._replace_dead_idle()
        return not any(slot.dead() for slot in self._slots)

    def worker_pids(self) -> list[int]:
        """Process ids of the current workers (for tests and diagnostics)."""
        return [pid for pid in (slot.pid() for slot in self._slots) if pid]

    async def _acquire(self) -> _Slot:
        """An idle slot, marked busy; waits in turn when every process is busy."""
        if not any(not waiter.done() for waiter in self._waiters):  # nobody is before this task
            # A process that has loaded the kernel first: one still loading it would hold the task
            # until it has.
            for slot in sorted(self._slots, key=lambda s: not s.ready.done()):
                if not slot.busy:
                    slot.busy = True
                    return slot
        waiter: asyncio.Future[_Slot] = asyncio.get_running_loop().create_future()
        self._waiters.append(waiter)
        try:
            return await waiter
        except asyncio.CancelledError:
            if waiter.done() and not waiter.cancelled():
                self._release(waiter.result())  # handed a slot just as it was cancelled: pass it on
            raise
        finally:
            if waiter in self._waiters:
                self._waiters.remove(waiter)

    def _release(self, slot: _Slot) -> None:
        """Hand the slot to the first task waiting, or mark it idle."""
        while self._waiters:
            waiter = self._waiters.popleft()
            if not waiter.done():
                waiter.set_result(slot)
                return
        slot.busy = False

    def _release_when_done(self, slot: _Slot, future: Future) -> None:
        """Release the slot once its process has finished the task of a caller that stopped waiting, so
        that no second task is queued behind it in that process."""
        loop = asyncio.get_running_loop()

        def done(_: Future) -> None:
            try:
                loop.call_soon_threadsafe(self._release, slot)
            except RuntimeError:  # that event loop is closed, and with it every task waiting on it
                slot.busy = False

        future.add_done_callback(done)

    async def _run_on(
        self, slot: _Slot, ref: TerrainRef | None, task: PlanTask | BatchItemUnit | MatrixRowUnit
    ) -> PlanOutcome | UnitOutcome:
        """Run the task in the slot's process, then release the slot."""
        from service.execution import process

        released_later = False
        try:
            if slot.dead():  # died while idle: no task was lost with it, and this one goes to its successor
                self._replace(slot)
            try:
                future = slot.executor.submit(process.run_any, ref, task)
            except (BrokenProcessPool, RuntimeError):
                # Died between the look above and the submit: still before this task was sent.
                self._replace(slot)
                try:
                    future = slot.executor.submit(process.run_any, ref, task)
                except (BrokenProcessPool, RuntimeError):
                    raise WorkerDied("the planner process could not be restarted") from None
            try:
                return await asyncio.wrap_future(future)
            except BrokenProcessPool:
                self._replace(slot)
                raise WorkerDied("the planner worker died during this request") from None
            except asyncio.CancelledError:
                if not future.done():  # the process goes on with it: the slot is not idle yet
                    self._release_when_done(slot, future)
                    released_later = True
                raise
        finally:
            if not released_later:
                self._release(slot)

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
        if self._closed or not self._slots:
            raise WorkerDied("the planner pool is not running")
        if self._pending >= self.size + self.queue_size:
            raise Overloaded(f"{self._pending} plans pending (workers {self.size}, queue {self.queue_size})")
        self._pending += 1
        self.on_depth(self._pending)
        try:
            self._replace_dead_idle()
            return await self._run_on(await self._acquire(), ref, task)
        finally:
            self._pending -= 1
            self.on_depth(self._pending)

    async def close(self) -> None:
        """Let running and queued tasks finish, then stop the workers (no orphans)."""
        self._closed = True
        while self._pending:  # the tasks already taken run; new ones are refused
            await asyncio.sleep(0.02)
        slots, self._slots = self._slots, []
        await asyncio.gather(*(asyncio.to_thread(slot.executor.shutdown, wait=True) for slot in slots))
        del slots  # the executors, and with them their queues' semaphores, before the tag is given up
        self._semaphores.close()
