"""A Redis outage loses no plan and no terrain: what a process made while the store was down, and what
it held when the store came back empty, goes back to the store, and another replica then serves it."""

from __future__ import annotations

import asyncio

from tests.conftest import RedisProcess
from tests.service.conftest import settings_for, start_app

PAPER = {"start": {"index": [0, 5, 6]}, "goal": {"index": [20, 17, 17]}}


async def _until(predicate, timeout_s: float = 15.0) -> None:
    for _ in range(int(timeout_s / 0.1)):
        if await predicate():
            return
        await asyncio.sleep(0.1)
    raise AssertionError("not reached in time")


async def test_plans_and_terrains_go_back_to_a_store_that_restarted_empty(shared_pool, paper_heights):
    server = RedisProcess()
    started = []
    try:
        for _ in range(2):  # two replicas on one store
            settings = settings_for("memory", redis_url=server.url, store_resync_s=0.2, store_retry_s=0.1)
            started.append(await start_app(settings, shared_pool))
        (a, _), (b, _) = started
        tid = (await a.client.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
        before = (await a.client.post("/v1/plans", json={"terrain_id": tid, **PAPER})).json()["plan_id"]

        await asyncio.sleep(0.5)  # the replicas have seen this store instance
        server.kill()  # down: plans are still made, returned and served by this process
        during = []
        for _ in range(3):
            r = await a.client.post("/v1/plans", json={"terrain_id": tid, **PAPER})
            assert r.status_code == 200, r.text
            during.append(r.json()["plan_id"])
        ready = await a.client.get("/readyz")
        assert ready.status_code == 503 and ready.json()["pending"]["plans"] == 3
        assert (await a.client.get(f"/v1/plans/{during[0]}")).status_code == 200

        server = RedisProcess(port=server.port)  # back, empty: no persistence

        async def all_back() -> bool:
            r = await a.client.get("/readyz")
            return r.status_code == 200 and r.json()["pending"] == {"plans": 0, "terrains": 0}

        await _until(all_back)

        async def replica_serves_everything() -> bool:
            codes = [(await b.client.get(f"/v1/plans/{p}")).status_code for p in [before, *during]]
            return codes == [200] * 4

        await _until(replica_serves_everything)
        terrain = await b.client.get(f"/v1/terrains/{tid}")
        assert terrain.status_code == 200, terrain.text
        again = await b.client.post("/v1/plans", json={"terrain_id": tid, **PAPER})
        assert again.status_code == 200 and again.json()["metrics"] is not None
    finally:
        for harness, ctx in reversed(started):
            await harness.client.aclose()
            await ctx.__aexit__(None, None, None)
        server.kill()
