"""Units of a batch or matrix on the API's own planner pool: a synchronous call's, or a job's when
there is no broker."""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable, Sequence
from typing import Any

from service.errors import overloaded, unavailable
from service.execution.pool import Overloaded, PlannerPool, WorkerDied
from service.execution.runner import UnitOutcome
from service.execution.tasks import BatchItemUnit, MatrixRowUnit
from service.terrains import TerrainService


async def run_units(
    pool: PlannerPool,
    terrains: TerrainService,
    keep_plan: Callable[[str, bytes], Awaitable[None]],
    terrain_id: str | None,
    units: Sequence[BatchItemUnit | MatrixRowUnit],
    *,
    on_result: Callable[[int, dict[str, Any]], Awaitable[None]] | None = None,
    is_cancelled: Callable[[], bool] = lambda: False,
    concurrency: int | None = None,
    wait_when_busy: bool = False,
    retry_after_s: int = 1,
) -> list[dict[str, Any] | None]:
    """Run ``units`` on the pool, at most ``concurrency`` (default: the pool's size) at once.

    The terrain is acquired once (404 ``terrain_not_found``, 503 when the store
    is down); ``terrain_id`` None runs them on the region.  Plan bodies the units
    return go to ``keep_plan``; ``on_result`` is awaited with each unit's index
    and result as it comes.  Once ``is_cancelled()`` is true the units not yet
    started are skipped (their slot stays None).  A unit whose planner process
    dies is run once more, then the call fails with 503 ``unavailable``.  When
    every process is busy and the pool's queue is full, the call fails with 503
    ``overloaded``, or with ``wait_when_busy`` waits for room (what a job does).
    """
    ref = None if terrain_id is None else (await terrains.acquire(terrain_id)).ref
    results: list[dict[str, Any] | None] = [None] * len(units)
    indices = iter(range(len(units)))

    async def run_one(unit: BatchItemUnit | MatrixRowUnit) -> UnitOutcome:
        died = 0
        while True:
            try:
                return await pool.run(ref, unit)
            except Overloaded as exc:
                if not wait_when_busy:
                    raise overloaded(str(exc), retry_after_s) from exc
                await asyncio.sleep(0.05)
            except WorkerDied as exc:
                died += 1
                if died > 1:
                    raise unavailable(f"{exc}, twice for the same item; retry", retry_after_s) from exc

    async def runner() -> None:
        for i in indices:  # a shared iterator: each index goes to one runner
            if is_cancelled():
                return
            outcome = await run_one(units[i])
            for plan_id, body in outcome.plans.items():
                await keep_plan(plan_id, body)
            results[i] = outcome.result
            if on_result is not None:
                await on_result(i, outcome.result)

    n = max(1, min(concurrency or pool.size, len(units)))
    tasks = [asyncio.ensure_future(runner()) for _ in range(n)]
    try:
        await asyncio.gather(*tasks)
    except BaseException:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        raise
    return results
