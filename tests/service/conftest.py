"""Service fixtures: one planner pool for the session, a fresh app per test, over both stores."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Iterator

import httpx
import pytest
import redis

from core.scenarios import hilly_heights
from service.app import create_app
from service.execution.pool import PlannerPool
from service.settings import Settings
from tests.conftest import suite_redis

#: The suite's own Redis (a redis-server on a free port, started on first use, stopped at exit), so
#: that two runs on one machine, or anything else on the machine's Redis, cannot disturb each other.
TEST_REDIS_URL = suite_redis().url


@pytest.fixture(scope="session")
def shared_pool() -> Iterator[PlannerPool]:
    """Two spawned workers with the kernel loaded, shared by every app of the session."""
    pool = PlannerPool(size=2, queue_size=16)
    asyncio.run(pool.start())
    yield pool
    asyncio.run(pool.close())


def settings_for(store: str, **overrides) -> Settings:
    """Settings for a test app on the ``memory`` or ``redis`` store."""
    base = {"workers": 2, "redis_url": TEST_REDIS_URL if store == "redis" else None}
    base.update(overrides)
    return Settings(**base)


@pytest.fixture
def flushed_redis() -> Iterator[redis.Redis]:
    """The suite's Redis, empty before and after the test."""
    client = redis.Redis.from_url(TEST_REDIS_URL)
    client.flushdb()
    yield client
    client.flushdb()
    client.close()


@pytest.fixture(params=["memory", "redis"])
def store_kind(request) -> str:
    """Each test using it runs on the in-process store and on real Redis."""
    if request.param == "redis":
        request.getfixturevalue("flushed_redis")
    return request.param


class AppHarness:
    """An app in its lifespan with an in-process client."""

    def __init__(self, app, client: httpx.AsyncClient) -> None:
        self.app, self.client = app, client

    @property
    def state(self):
        return self.app.state


async def start_app(settings: Settings, pool: PlannerPool | None) -> tuple[AppHarness, object]:
    app = create_app(settings, pool=pool)
    ctx = app.router.lifespan_context(app)
    await ctx.__aenter__()
    client = httpx.AsyncClient(
        transport=httpx.ASGITransport(app=app), base_url="http://downwind.test", timeout=60
    )
    return AppHarness(app, client), ctx


@pytest.fixture
async def make_app(shared_pool) -> AsyncIterator:
    """Factory: ``await make_app(store, pool=None, **settings)`` -> a running app (shared pool by default)."""
    started: list[tuple[AppHarness, object]] = []

    async def factory(store: str = "memory", pool: PlannerPool | None = None, **overrides) -> AppHarness:
        harness, ctx = await start_app(settings_for(store, **overrides), pool or shared_pool)
        started.append((harness, ctx))
        return harness

    yield factory
    for harness, ctx in reversed(started):
        await harness.client.aclose()
        await ctx.__aexit__(None, None, None)


@pytest.fixture
async def app(store_kind, make_app) -> AppHarness:
    """A running app on ``store_kind`` (parametrised: memory and redis)."""
    return await make_app(store_kind)


@pytest.fixture(scope="session")
def paper_heights() -> list[list[float]]:
    """The paper-like 21 x 21 terrain (0-196.5 m)."""
    return hilly_heights().tolist()


@pytest.fixture
async def paper_terrain(app, paper_heights) -> str:
    """The paper-like terrain uploaded to ``app``; its id."""
    r = await app.client.post("/v1/terrains", json={"heights_m": paper_heights})
    assert r.status_code in (200, 201), r.text
    return r.json()["terrain_id"]
