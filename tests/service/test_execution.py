"""The execution layer in one process: typed tasks through the runner, the planner process's terrains
bounded in bytes and given back when the API unlinks them, units through JSON and back."""

from __future__ import annotations

from dataclasses import asdict
from multiprocessing import shared_memory

import numpy as np
import pytest

from core import VoxelParams, voxelise
from core.errors import StartBlocked
from service.execution import process
from service.execution.tasks import UNIT, BatchItemUnit, MatrixRowUnit, PlanTask
from service.schemas import IndexPoint, PlanRequest, SearchFields


def shared_terrain(name: str, heights: np.ndarray, params: VoxelParams):
    """A terrain in a shared-memory segment, as the API's TerrainService lays it out."""
    terrain = voxelise(heights, params)
    h = np.ascontiguousarray(terrain.heights_m, np.float64)
    free = np.ascontiguousarray(terrain.free, np.uint8)
    shm = shared_memory.SharedMemory(create=True, size=h.nbytes + free.nbytes)
    shm.buf[: h.nbytes] = h.tobytes()
    shm.buf[h.nbytes : h.nbytes + free.nbytes] = free.tobytes()
    ref = process.TerrainRef(name, shm.name, tuple(h.shape), tuple(free.shape), asdict(params))
    return ref, shm


@pytest.fixture
def attached(monkeypatch):
    """This process as a planner process, with room for about two 12x12x31 terrains."""
    size = process.held_bytes((12, 12), (12, 12, 31))
    monkeypatch.setattr(process, "_attached", process.LRU(2 * size + 1, lambda a: a.nbytes, process._detach))
    segments: list[shared_memory.SharedMemory] = []
    yield segments
    process._attached.clear()
    for shm in segments:
        shm.close()
        try:
            shm.unlink()
        except FileNotFoundError:
            pass


def plan_task(start: list[int], goal: list[int]) -> PlanTask:
    return PlanTask(
        plan_id="p_" + "a" * 24,
        request=PlanRequest.model_validate({"start": {"index": start}, "goal": {"index": goal}}),
    )


def test_terrains_are_bounded_in_bytes_and_given_back_when_unlinked(attached):
    params = VoxelParams(z_max_m=30, dz_m=1.0)
    refs = []
    for n in range(3):
        ref, shm = shared_terrain(f"t_{n}", np.full((12, 12), float(n)), params)
        attached.append(shm)
        refs.append(ref)
        outcome = process.run(ref, plan_task([0, 0, 15], [11, 11, 15]))
        assert outcome.expanded > 0 and b'"plan_id":"p_' in outcome.body
    # Two fit: the first one attached went when the third came.
    assert sorted(k[0] for k in process._attached) == ["t_1", "t_2"]
    assert process._attached.currsize <= process._attached.maxsize
    attached[1].unlink()  # the API deleted t_1: the next task detaches it
    process.run(refs[2], plan_task([0, 0, 15], [5, 5, 15]))
    assert [k[0] for k in process._attached] == ["t_2"]


def test_core_errors_cross_as_they_are(attached):
    ref, shm = shared_terrain("t_x", np.zeros((12, 12)), VoxelParams(z_max_m=30, dz_m=1.0))
    attached.append(shm)
    with pytest.raises(StartBlocked):  # level 0 is the ground: blocked
        process.run(ref, plan_task([0, 0, 0], [11, 11, 5]))


def test_units_travel_as_json_unchanged():
    search = SearchFields.model_validate(
        {"wind": {"samples": [{"t_s": 0, "speed_mps": 5, "from_deg": 270}]}, "objective": "distance"}
    )
    row = MatrixRowUnit(
        row=3,
        source=IndexPoint(index=[0, 0, 5]),
        destinations=[IndexPoint(index=[1, 2, 5])],
        search=search,
        method="pairwise",
    )
    item = BatchItemUnit(index=0, item_id="a", detail="summary", task=plan_task([0, 0, 5], [3, 3, 5]))
    failed = BatchItemUnit(index=1, item_id="b", detail="full", problem={"code": "invalid_request"})
    for unit in (row, item, failed):
        assert UNIT.validate_json(UNIT.dump_json(unit)) == unit
    assert row.search.wind is not None and row.search.wind.samples[0].vector_mps == pytest.approx([5, 0, 0])


async def test_readyz_says_warming_while_the_workers_load_the_kernel_and_plans_wait(make_app, paper_heights):
    from service.execution.pool import PlannerPool

    pool = PlannerPool(1, 4)
    warming = pool.launch()  # as the service does at start: requests are taken at once
    try:
        app = await make_app("memory", pool=pool)
        ready = await app.client.get("/readyz")
        assert ready.status_code == 503 and ready.json()["status"] == "warming"
        assert ready.json()["pool"] == "warming"
        tid = (await app.client.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
        body = {"terrain_id": tid, "start": {"index": [0, 5, 6]}, "goal": {"index": [20, 17, 17]}}
        plan = await app.client.post("/v1/plans", json=body)  # waits for its worker's kernel
        assert plan.status_code == 200, plan.text
        await warming
        ready = await app.client.get("/readyz")
        assert ready.status_code == 200 and ready.json()["status"] == "ready"
    finally:
        await pool.close()


async def test_a_corrupt_stored_terrain_is_mended_from_the_copy_a_process_holds(
    make_app, flushed_redis, paper_heights
):
    """What a job's workers will read is whole: submitting a job checks the stored value, not only
    that one exists, and replaces a corrupt one with the copy this process plans on."""
    from service.keys import terrain_key

    app = await make_app("redis")
    tid = (await app.client.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
    flushed_redis.set(terrain_key(tid), b"DWv1 not a terrain")
    terrains = app.state.terrains
    await terrains.ensure_stored(await terrains.acquire(tid))  # present: the cheap check passes it
    assert await app.state.store.get_terrain(tid) is None
    await terrains.ensure_stored(await terrains.acquire(tid), verify=True)
    mended = await app.state.store.get_terrain(tid)
    assert mended is not None and mended.meta["terrain_id"] == tid


async def test_with_the_kernel_compiled_the_first_worker_loads_it_alone_and_the_others_follow():
    from service.execution import process
    from service.execution.pool import PlannerPool, kernel_cached

    for part, _ in process.COMPILE_PARTS:  # compiled in this process, or loaded: on disk either way
        part()
    assert kernel_cached()
    pool = PlannerPool(3, 4)
    try:
        pool.spawn()
        assert len(pool.worker_pids()) == 1  # the others wait until it has loaded the kernel
        await pool.launch()
        assert len(set(pool.worker_pids())) == 3
        assert all(slot.ready.result() > 0 for slot in pool._slots)  # each has loaded it
    finally:
        await pool.close()


class _Clock:
    """``process.time`` stand-in: a monotonic clock that moves only when the code sleeps."""

    def __init__(self) -> None:
        self.now = 0.0
        self.sleeps = 0

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps += 1
        self.now += seconds


def _dispatcher_cached_at(path) -> object:
    """An object that :func:`process.compiled_on_disk` reads as a dispatcher indexed at ``path``."""
    from types import SimpleNamespace

    return SimpleNamespace(_cache=SimpleNamespace(_cache_file=SimpleNamespace(_index_path=str(path))))


def test_a_compile_part_waits_for_the_other_part_s_cache_until_it_is_there(monkeypatch, tmp_path):
    clock = _Clock()
    monkeypatch.setattr(process, "time", clock)
    index = tmp_path / "fly.nbi"
    index.write_bytes(b"")
    process._wait_until_on_disk((_dispatcher_cached_at(index),))
    assert clock.sleeps == 0  # cached already: no wait


def test_a_compile_part_gives_up_waiting_after_the_bound_and_compiles_itself(monkeypatch, tmp_path):
    clock = _Clock()
    monkeypatch.setattr(process, "time", clock)
    process._wait_until_on_disk((_dispatcher_cached_at(tmp_path / "never.nbi"),))
    assert process.COMPILE_WAIT_S <= clock.now <= process.COMPILE_WAIT_S + 0.2
