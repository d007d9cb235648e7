"""Hostile input against a real ``python -m service``: a slice of benchmarks/attack.py's corpus, a
category per test (no 5xx, no hang, no crash, every 4xx a problem+json with a stable code, and each
category's own check), and the regressions that the whole corpus found."""

from __future__ import annotations

import json
import shutil

import httpx
import pytest
import redis

from benchmarks import attack
from tests.conftest import RedisProcess

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("redis-server") is None, reason="redis-server is not on PATH"),
]

#: Every n-th attack of each category: a slice of some 150 inputs.
EVERY = 30
#: The many-sample wind estimates take seconds to build and to answer; the benchmark runs them.
SLICED = [c for c in attack.CATEGORIES if c is not attack.wind_estimates]


@pytest.fixture(scope="module")
def target():
    redis = RedisProcess()
    service = attack.Service(attack.service_env(redis.url))
    try:
        yield service, attack.setup(service.url, redis.url)
    finally:
        service.stop()
        redis.kill()


@pytest.mark.parametrize("category", SLICED, ids=[c.__name__ for c in SLICED])
def test_a_slice_of_the_corpus_gets_no_5xx_hang_or_crash(target, category):
    service, ctx = target
    attacks = list(category(ctx))[::EVERY]
    findings: list[str] = []
    tally = attack.run(ctx, service, attacks, lambda a, out: findings.append(f"{a.name}: {out.finding}"))
    t = tally[attacks[0].category]
    assert t.inputs == len(attacks) > 0
    assert (t.server, t.hangs, t.dropped, t.crashes) == (0, 0, 0, 0), findings
    assert t.problems == t.client, findings
    assert findings == []


def test_the_corpus_is_over_1200_inputs(target):
    _, ctx = target
    assert len(attack.corpus(ctx, categories=SLICED)) >= 1200


def post(url: str, path: str, body: dict) -> httpx.Response:
    return httpx.post(url + path, json=body, headers=attack.HEADERS, timeout=30)


@pytest.mark.parametrize(
    "rotor_field", [("induced_velocity_mps", 5e-324), ("tip_speed_mps", 5e-324)], ids=["v0", "u_tip"]
)
def test_a_rotor_whose_squares_underflow_is_422_not_500(target, rotor_field):
    """v0 = 5e-324 squared is 0, which Eq. P(V) divides by (a ZeroDivisionError, a 500)."""
    service, ctx = target
    name, value = rotor_field
    aircraft = {"mass_kg": 2.0, "rotor": {**attack.ROTOR, name: value}}
    r = post(service.url, "/v1/plans", {**attack.plan_body(ctx.terrain_id), "aircraft": aircraft})
    assert r.status_code == 422 and r.json()["code"] == "invalid_request", r.text
    r = post(service.url, "/v1/matrix", {**attack.matrix_body(ctx.terrain_id), "aircraft": aircraft})
    assert r.status_code == 422 and r.json()["code"] == "invalid_request", r.text


@pytest.mark.parametrize("component", [0, 2], ids=["east", "up"])
def test_a_wind_of_1e306_mps_is_422_not_500(target, component):
    """A wind vector's components are bounded as its speed is (±200 m/s): 1e306 m/s gave ground speeds
    and times of inf, which no JSON can hold (a 500)."""
    service, ctx = target
    vector = [1.0, 1.0, 1.0]
    vector[component] = 1e306
    wind = {"samples": [{"t_s": 0, "vector_mps": vector}]}
    r = post(service.url, "/v1/plans", {**attack.plan_body(ctx.terrain_id), "wind": wind})
    assert r.status_code == 422 and r.json()["code"] == "invalid_request", r.text
    vector[component] = 200.0  # the bound itself plans (or finds no path), and stays finite
    r = post(service.url, "/v1/plans", {**attack.plan_body(ctx.terrain_id), "wind": wind})
    assert r.status_code in (200, 422), r.text
    assert attack.finite_answer(r) is None


@pytest.mark.parametrize(
    "length", [b"-1", b"99999999999999999999", b"0x10"], ids=["negative", "huge", "hexadecimal"]
)
def test_a_request_that_is_not_http_is_a_problem(target, length):
    """uvicorn's parser refuses it; the 400 is api.md's problem+json, not uvicorn's plain text."""
    service, _ = target
    raw = (
        b"POST /v1/plans HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: "
        + length
        + b"\r\n\r\n{}"
    )
    r = attack.send_raw(service.url, raw)
    assert r.status_code == 400
    assert attack.problem_ok(r) and r.json()["code"] == "malformed_body", r.text
    assert r.headers["connection"] == "close"


@pytest.mark.parametrize("view", ["", "/export", "/view"], ids=["get", "export", "view"])
def test_a_stored_value_of_the_right_id_and_another_shape_is_a_miss(target, view):
    """A frame that passes the CRC and names this plan, but holds no plan (no waypoints), is a miss:
    the viewer read its waypoints and answered 500."""
    service, ctx = target
    plan_id = "p_" + "5" * 24
    value = attack.encode_value(
        attack.codec.KIND_PLAN,
        {"plan_id": plan_id, "tenant": "tenant_a"},
        json.dumps({"plan_id": plan_id, "terrain_id": ctx.terrain_id}).encode(),
    )
    client = redis.Redis.from_url(ctx.redis_url)
    try:
        client.set(attack.keys.plan_key(plan_id), value)
    finally:
        client.close()
    r = httpx.get(service.url + f"/v1/plans/{plan_id}{view}", headers=attack.HEADERS, timeout=30)
    assert r.status_code == 404 and r.json()["code"] == "plan_not_found", r.text


def test_the_service_still_answers(target):
    service, ctx = target
    r = httpx.get(service.url + f"/v1/plans/{ctx.plan_id}", headers=attack.HEADERS, timeout=30)
    assert r.status_code == 200
