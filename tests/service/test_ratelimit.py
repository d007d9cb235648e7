"""Rate limits (api.md "Rate limits"): requests per API key or address, failed authentications per
address, 429 with Retry-After, shared through Redis, open to nothing when Redis fails; /metrics's key."""

from __future__ import annotations

import asyncio
import time

import httpx
import pydantic
import pytest

from service.settings import Settings
from tests.conftest import RedisProcess

#: A /v1 request that needs neither the store nor the pool: 404 region_not_configured.
CHEAP = "/v1/region"


def client_at(harness, address: str, **headers: str) -> httpx.AsyncClient:
    """A client of ``harness``'s app whose requests come from ``address``."""
    transport = httpx.ASGITransport(app=harness.app, client=(address, 40000))
    return httpx.AsyncClient(transport=transport, base_url="http://downwind.test", headers=headers)


async def statuses(client: httpx.AsyncClient, n: int, path: str = CHEAP, **headers: str) -> list[int]:
    return [(await client.get(path, headers=headers)).status_code for _ in range(n)]


def assert_rate_limited(r: httpx.Response, setting: str, limit: str, window_s: int) -> None:
    assert r.status_code == 429, r.text
    assert r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["code"] == "rate_limited" and body["setting"] == setting and body["limit"] == limit
    assert setting in body["detail"]
    assert 1 <= int(r.headers["retry-after"]) <= window_s


async def test_per_key_limit_counts_each_key_apart(make_app, store_kind):
    app = await make_app(store_kind, api_keys=["k1", "k2"], rate_limit="5/minute")
    async with client_at(app, "10.0.0.1") as c:
        assert await statuses(c, 5, **{"X-API-Key": "k1"}) == [404] * 5
        assert_rate_limited(
            await c.get(CHEAP, headers={"X-API-Key": "k1"}), "DOWNWIND_RATE_LIMIT", "5/minute", 60
        )
        # The same key from another address is the same client; another key is another client.
    async with client_at(app, "10.0.0.2") as c:
        assert (await c.get(CHEAP, headers={"Authorization": "Bearer k1"})).status_code == 429
        assert await statuses(c, 5, **{"X-API-Key": "k2"}) == [404] * 5
        assert (await c.get(CHEAP, headers={"X-API-Key": "k2"})).status_code == 429
    metrics = (await app.client.get("/metrics", headers={"X-API-Key": "k1"})).text
    assert 'downwind_rate_limited_total{limit="requests"} 3.0' in metrics


async def test_without_keys_each_address_is_a_client(make_app):
    app = await make_app("memory", rate_limit="3/minute")
    async with client_at(app, "10.0.0.1") as a, client_at(app, "10.0.0.2") as b:
        assert await statuses(a, 4) == [404, 404, 404, 429]
        # A key that the service does not take identifies nobody: it does not buy a new budget.
        assert await statuses(a, 1, **{"X-API-Key": "made-up"}) == [429]
        assert await statuses(b, 4) == [404, 404, 404, 429]


async def test_operational_endpoints_and_docs_are_not_counted(make_app):
    app = await make_app("memory", rate_limit="2/minute")
    async with client_at(app, "10.0.0.1") as c:
        assert await statuses(c, 3) == [404, 404, 429]
        for path in ("/healthz", "/readyz", "/metrics", "/openapi.json"):
            assert await statuses(c, 3, path) == [200] * 3, path


class FrozenClock:
    """Stands in for the ``time`` module where limits and the limiter read the wall clock, so that a
    window passes only when the test moves the clock: a loaded machine cannot slide the window
    between two requests."""

    monotonic = staticmethod(time.monotonic)

    def __init__(self, now_s: float) -> None:
        self.now_s = now_s

    def time(self) -> float:
        return self.now_s


@pytest.fixture(autouse=True)
def clock(monkeypatch) -> FrozenClock:
    """Every test here counts against a frozen wall clock: a window boundary never falls between two
    requests of a test by chance."""
    frozen = FrozenClock(1_000_000.25)
    for module in ("limits.aio.storage.memory", "limits.aio.strategies", "service.ratelimit"):
        monkeypatch.setattr(f"{module}.time", frozen)
    return frozen


async def test_retry_after_is_when_the_limit_lets_one_through(make_app, clock):
    app = await make_app("memory", rate_limit="2/second")
    async with client_at(app, "10.0.0.1") as c:
        assert await statuses(c, 2) == [404, 404]
        refused = await c.get(CHEAP)
        assert_rate_limited(refused, "DOWNWIND_RATE_LIMIT", "2/second", 1)
        assert (await c.get(CHEAP)).status_code == 429
        clock.now_s += int(refused.headers["retry-after"])
        assert (await c.get(CHEAP)).status_code == 404


async def test_empty_setting_disables_the_limit(make_app):
    app = await make_app("memory", rate_limit="", auth_fail_limit="")
    async with client_at(app, "10.0.0.1") as c:
        assert set(await statuses(c, 50)) == {404}


def test_a_limit_outside_the_notation_is_refused_at_start():
    with pytest.raises(pydantic.ValidationError, match="DOWNWIND|notation"):
        Settings(rate_limit="lots")
    assert Settings(rate_limit=" 10/second;1000/hour ").rate_limit == "10/second;1000/hour"


async def test_several_windows_each_hold(make_app):
    app = await make_app("memory", rate_limit="100/second;4/minute")
    async with client_at(app, "10.0.0.1") as c:
        assert await statuses(c, 5) == [404] * 4 + [429]
        assert (await c.get(CHEAP)).json()["limit"] == "100/second;4/minute"


# ----------------------------------------------------------------------------- failed authentication


@pytest.mark.parametrize(
    "credential",
    [{"X-API-Key": "wrong"}, {"Authorization": "Bearer wrong"}, {}],
    ids=["wrong-key", "wrong-bearer", "no-key"],
)
async def test_failed_authentications_per_address(make_app, credential):
    app = await make_app("memory", api_keys=["right"], auth_fail_limit="3/minute", rate_limit="")
    async with client_at(app, "10.0.0.9") as guesser, client_at(app, "10.0.0.10") as other:
        assert await statuses(guesser, 3, **credential) == [401] * 3
        r = await guesser.post("/v1/plans", json={"not": "parsed"}, headers=credential)
        assert_rate_limited(r, "DOWNWIND_AUTH_FAIL_LIMIT", "3/minute", 60)
        # Once used up, the right key from that address is refused too: a 429 tells no guess apart.
        assert await statuses(guesser, 1, **{"X-API-Key": "right"}) == [429]
        # Another address is not concerned, and its right key counts no failure.
        assert await statuses(other, 5, **{"X-API-Key": "right"}) == [404] * 5
        assert await statuses(other, 1, **{"X-API-Key": "wrong"}) == [401]
        # Liveness stays open to everyone.
        assert (await guesser.get("/healthz")).status_code == 200
    text = (await app.client.get("/metrics", headers={"X-API-Key": "right"})).text
    assert 'downwind_rate_limited_total{limit="failed_auth"} 2.0' in text


async def test_a_burst_of_guesses_gets_no_more_answers_than_the_limit(make_app):
    app = await make_app("memory", api_keys=["right"], auth_fail_limit="20/minute", rate_limit="")
    async with client_at(app, "10.0.0.9") as c:
        answers = await asyncio.gather(
            *(c.get(CHEAP, headers={"X-API-Key": f"guess-{i}"}) for i in range(300))
        )
    codes = [r.status_code for r in answers]
    assert codes.count(401) == 20 and codes.count(429) == 280


# ----------------------------------------------------------------------------- shared through Redis


async def test_replicas_share_one_budget_through_redis(make_app, flushed_redis):
    a = await make_app("redis", api_keys=["k1"], rate_limit="6/minute")
    b = await make_app("redis", api_keys=["k1"], rate_limit="6/minute")
    async with client_at(a, "10.0.0.1") as ca, client_at(b, "10.0.0.2") as cb:
        assert await statuses(ca, 3, **{"X-API-Key": "k1"}) == [404] * 3
        assert await statuses(cb, 3, **{"X-API-Key": "k1"}) == [404] * 3
        assert await statuses(ca, 1, **{"X-API-Key": "k1"}) == [429]
        assert await statuses(cb, 1, **{"X-API-Key": "k1"}) == [429]
    stored = [k.decode() for k in flushed_redis.keys("downwind:v1:ratelimit:*")]
    assert stored and not any("k1" in k for k in stored), stored  # the key's digest, never the key


async def test_redis_down_fails_open_and_counts_here(make_app, redis_process):
    app = await make_app("memory", redis_url=redis_process.url, rate_limit="4/minute", store_retry_s=0.2)
    async with client_at(app, "10.0.0.1") as c:
        assert await statuses(c, 2) == [404, 404]
        redis_process.kill()
        # Nothing refused for Redis's sake, and no 5xx: the rest of the budget is counted in this process.
        after = await statuses(c, 6)
        assert 500 not in after and 503 not in after
        assert after[:4] == [404] * 4 and after[-1] == 429, after
        metrics = (await app.client.get("/metrics")).text
        errors = [
            line for line in metrics.splitlines() if line.startswith("downwind_rate_limit_store_errors")
        ]
        assert errors and float(errors[0].split()[-1]) >= 1
        revived = RedisProcess(port=redis_process.port)  # back, and empty
        try:
            await asyncio.sleep(0.3)  # past store_retry_s
            assert await statuses(c, 5) == [404] * 4 + [429]  # counted in Redis again, from zero
        finally:
            revived.kill()


# ----------------------------------------------------------------------------- /metrics


@pytest.mark.parametrize(
    ("settings", "opens", "stays_closed"),
    [
        ({"metrics_key": "m"}, ["m"], [None, "wrong", "k1"]),
        ({"metrics_key": "m", "api_keys": ["k1"]}, ["m"], [None, "wrong", "k1"]),
        ({"api_keys": ["k1", "k2"]}, ["k1", "k2"], [None, "wrong"]),
        ({}, [None, "anything"], []),
    ],
    ids=["metrics-key", "metrics-key-and-api-keys", "api-keys", "no-keys"],
)
async def test_metrics_key(make_app, settings, opens, stays_closed):
    app = await make_app("memory", **settings)
    for key in opens:
        r = await app.client.get(
            "/metrics", headers={} if key is None else {"Authorization": f"Bearer {key}"}
        )
        assert r.status_code == 200 and "downwind_http_requests_total" in r.text, key
    for key in stays_closed:
        r = await app.client.get("/metrics", headers={} if key is None else {"X-API-Key": key})
        assert r.status_code == 401 and r.json()["code"] == "unauthorized", key
        assert "downwind_" not in r.text
    # Liveness and readiness never need a key.
    assert (await app.client.get("/healthz")).status_code == 200
    assert (await app.client.get("/readyz")).status_code == 200


async def test_guessing_the_metrics_key_is_rate_limited(make_app):
    app = await make_app("memory", metrics_key="m", auth_fail_limit="3/minute")
    async with client_at(app, "10.0.0.9") as c:
        assert await statuses(c, 4, "/metrics", **{"X-API-Key": "guess"}) == [401, 401, 401, 429]
        assert await statuses(c, 1, "/metrics", **{"X-API-Key": "m"}) == [429]
    async with client_at(app, "10.0.0.10") as c:
        assert await statuses(c, 1, "/metrics", **{"X-API-Key": "m"}) == [200]


async def test_openapi_documents_429_and_408_on_v1_and_the_metrics_key(make_app):
    spec = (await (await make_app("memory")).client.get("/openapi.json")).json()
    for path, ops in spec["paths"].items():
        for op in ops.values():
            if path.startswith("/v1/"):
                assert {"408", "429"} <= set(op["responses"]), path
    metrics = spec["paths"]["/metrics"]["get"]
    assert {"401", "429"} <= set(metrics["responses"]) and metrics["security"]
    assert "429" not in spec["paths"]["/healthz"]["get"]["responses"]
