"""Every endpoint, on the in-process store and on real Redis (the ``app`` fixture is parametrised)."""

from __future__ import annotations

import asyncio
import math
import re

import pytest

import service.terrains
from service.store import plan_key, terrain_key

FLAT_2x2 = {"heights_m": [[0.0, 0.0], [0.0, 0.0]], "z_max_m": 30}
PAPER_FIXED = {
    "start": {"index": [0, 5, 6]},
    "goal": {"index": [20, 17, 17]},
    "wind": {"samples": [{"t_s": 0, "vector_mps": [1, 1, 1]}]},
}


def problem(r, status: int, code: str) -> dict:
    """Assert an RFC 9457 problem with this status and code; return its body."""
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    body = r.json()
    assert body["code"] == code and body["status"] == status
    assert body["type"].endswith(code.replace("_", "-")) and body["title"] and body["detail"]
    return body


# ------------------------------------------------------------------------------------------- terrains


async def test_terrain_create_get_delete(app):
    r = await app.client.post("/v1/terrains", json=FLAT_2x2)
    assert r.status_code == 201, r.text
    body = r.json()
    # Hand-computed: levels 0, 10, 20, 30 m; 0 and 10 m are within the 10 m clearance of flat ground.
    assert body["shape"] == {"nx": 2, "ny": 2, "nz": 4}
    assert body["free_voxels"] == 8 and body["created"] is True
    assert body["height_range_m"] == [0.0, 0.0] and body["nodata_columns"] == 0
    assert re.fullmatch(r"t_[0-9a-f]{24}", body["terrain_id"])
    tid = body["terrain_id"]
    assert r.headers["location"] == f"/v1/terrains/{tid}"

    again = await app.client.post("/v1/terrains", json=FLAT_2x2)
    assert again.status_code == 201 and again.json() == {**body, "created": False}

    got = await app.client.get(f"/v1/terrains/{tid}")
    assert got.status_code == 200 and got.json() == {**body, "created": False}

    assert (await app.client.delete(f"/v1/terrains/{tid}")).status_code == 204
    problem(await app.client.get(f"/v1/terrains/{tid}"), 404, "terrain_not_found")
    problem(await app.client.delete(f"/v1/terrains/{tid}"), 404, "terrain_not_found")
    # Re-uploading a deleted terrain makes it anew.
    assert (await app.client.post("/v1/terrains", json=FLAT_2x2)).status_code == 201


async def test_terrain_id_depends_on_content_and_params(app):
    a = (await app.client.post("/v1/terrains", json=FLAT_2x2)).json()["terrain_id"]
    b = (await app.client.post("/v1/terrains", json={**FLAT_2x2, "clearance_m": 0})).json()["terrain_id"]
    c = (await app.client.post("/v1/terrains", json={**FLAT_2x2, "heights_m": [[0, 0], [0, 1]]})).json()
    assert len({a, b, c["terrain_id"]}) == 3


async def test_terrain_nodata_is_null(app):
    r = await app.client.post("/v1/terrains", json={"heights_m": [[0.0, None], [0.0, 0.0]], "z_max_m": 30})
    assert r.status_code == 201, r.text
    assert (
        r.json()["nodata_columns"] == 1 and r.json()["free_voxels"] == 6
    )  # one column blocked at all levels


@pytest.mark.parametrize(
    "body, loc",
    [
        ({"heights_m": [[0.0, 1.0], [2.0]]}, ["body"]),  # ragged
        ({"heights_m": []}, ["body", "heights_m"]),
        ({"heights_m": [[0.0]], "cell_m": -1}, ["body", "cell_m"]),
        ({"heights_m": [[0.0]], "side_rule": "nope"}, ["body", "side_rule"]),
        ({"heights_m": [[500.0]], "z_max_m": 100}, ["body"]),  # no voxel free
    ],
    ids=["ragged", "empty", "negative-cell", "bad-side-rule", "nothing-free"],
)
async def test_terrain_invalid(app, body, loc):
    err = problem(await app.client.post("/v1/terrains", json=body), 422, "invalid_request")
    assert err["errors"] and err["errors"][0]["loc"][: len(loc)] == loc


async def test_terrain_limits(make_app, store_kind):
    app = await make_app(store_kind, max_terrain_cells=10, max_terrain_voxels=12)
    err = problem(
        await app.client.post("/v1/terrains", json={"heights_m": [[0.0] * 4] * 4}), 413, "too_large"
    )
    assert err["limit"] == 10 and "10" in err["detail"]
    err = problem(await app.client.post("/v1/terrains", json=FLAT_2x2), 413, "too_large")  # 2x2x4 = 16 voxels
    assert err["limit"] == 12 and "16" in err["detail"]


async def test_concurrent_identical_uploads_voxelise_once(app, paper_heights, monkeypatch):
    calls = []
    real = service.terrains.voxelise

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(service.terrains, "voxelise", counting)
    body = {"heights_m": paper_heights, "clearance_m": 12.5}
    responses = await asyncio.gather(*(app.client.post("/v1/terrains", json=body) for _ in range(20)))
    assert len(calls) == 1
    assert {r.status_code for r in responses} == {201}
    assert sorted(r.json()["created"] for r in responses) == [False] * 19 + [True]
    assert len({r.json()["terrain_id"] for r in responses}) == 1


# ------------------------------------------------------------------------------------------------ plans


async def test_plan_and_get_again(app, paper_terrain):
    r = await app.client.post(
        "/v1/plans",
        json={
            "terrain_id": paper_terrain,
            **PAPER_FIXED,
            "compare_classic": True,
            "weights": {"lambda1": 0.6, "lambda2": 0.4},
        },
    )
    assert r.status_code == 200, r.text
    plan = r.json()
    assert plan["start"] == {"index": [0, 5, 6], "position_m": [0.0, 50.0, 60.0]}
    assert plan["goal"] == {"index": [20, 17, 17], "position_m": [200.0, 170.0, 170.0]}
    wps = plan["waypoints"]
    assert wps[0]["index"] == [0, 5, 6] and wps[-1]["index"] == [20, 17, 17]
    assert wps[0]["t_s"] == 0.0 and wps[-1]["ground_speed_mps"] is None
    assert math.isclose(wps[-1]["t_s"], plan["metrics"]["flight_time_s"])
    # Climb from 60 m to 170 m: at least 110 m up; every step climbs at most one level.
    assert plan["metrics"]["climb_m"] - plan["metrics"]["descent_m"] == pytest.approx(110.0)
    assert plan["classic"]["savings_pct"].keys() == {"length", "energy", "time"}
    again = await app.client.get(f"/v1/plans/{plan['plan_id']}")
    assert again.status_code == 200 and again.json() == plan
    problem(await app.client.get("/v1/plans/p_doesnotexist"), 404, "plan_not_found")


async def test_plan_position_snaps(app, paper_terrain):
    r = await app.client.post(
        "/v1/plans",
        json={
            "terrain_id": paper_terrain,
            "start": {"position_m": [3.0, 47.0, 63.0]},
            "goal": {"position_m": [198.0, 171.0, 174.9]},
        },
    )
    assert r.status_code == 200, r.text
    plan = r.json()
    assert plan["start"] == {
        "index": [0, 5, 6],
        "position_m": [0.0, 50.0, 60.0],
        "requested_position_m": [3.0, 47.0, 63.0],
    }
    assert plan["goal"]["index"] == [20, 17, 17]


async def test_plan_voxels_path_is_connected(app, paper_terrain):
    r = await app.client.post(
        "/v1/plans", json={"terrain_id": paper_terrain, **PAPER_FIXED, "path": "voxels"}
    )
    assert r.status_code == 200, r.text
    idx = [w["index"] for w in r.json()["waypoints"]]
    assert all(
        max(abs(a - b) for a, b in zip(p, q, strict=True)) == 1 for p, q in zip(idx, idx[1:], strict=False)
    )
    ts = [w["t_s"] for w in r.json()["waypoints"]]
    assert ts == sorted(ts)


@pytest.mark.parametrize(
    "start, goal, code, culprit",
    [
        ([0, 0, 0], [20, 17, 17], "start_blocked", "start"),
        ([0, 5, 6], [10, 10, 0], "goal_blocked", "goal"),
        ([99, 5, 6], [20, 17, 17], "out_of_bounds", "start"),
        ([0, 5, 6], [20, 17, 21], "out_of_bounds", "goal"),
    ],
    ids=["start-blocked", "goal-blocked", "start-out", "goal-out"],
)
async def test_plan_bad_points(app, paper_terrain, start, goal, code, culprit):
    err = problem(
        await app.client.post(
            "/v1/plans",
            json={"terrain_id": paper_terrain, "start": {"index": start}, "goal": {"index": goal}},
        ),
        422,
        code,
    )
    assert err["figures"]["index"] == (start if culprit == "start" else goal)


async def test_plan_position_out_of_bounds(app, paper_terrain):
    problem(
        await app.client.post(
            "/v1/plans",
            json={
                "terrain_id": paper_terrain,
                "start": {"position_m": [-100.0, 0.0, 60.0]},
                "goal": {"index": [20, 17, 17]},
            },
        ),
        422,
        "out_of_bounds",
    )


async def test_plan_no_path_terrain(app):
    # A 1000 m ridge along row j = 2 (and, by the side rule, rows 1 and 3) under a 50 m ceiling.
    heights = [[0.0] * 5, [0.0] * 5, [1000.0] * 5, [0.0] * 5, [0.0] * 5]
    tid = (await app.client.post("/v1/terrains", json={"heights_m": heights, "z_max_m": 50})).json()[
        "terrain_id"
    ]
    err = problem(
        await app.client.post(
            "/v1/plans", json={"terrain_id": tid, "start": {"index": [0, 0, 3]}, "goal": {"index": [4, 4, 3]}}
        ),
        422,
        "no_path",
    )
    assert err["figures"]["reason"] == "terrain"


async def test_plan_no_path_wind(app):
    tid = (await app.client.post("/v1/terrains", json={"heights_m": [[0.0] * 5] * 5, "z_max_m": 50})).json()[
        "terrain_id"
    ]
    # A 10 m/s wind towards +x against a 6 m/s airspeed: no step with a -x component can be flown.
    err = problem(
        await app.client.post(
            "/v1/plans",
            json={
                "terrain_id": tid,
                "start": {"index": [4, 2, 3]},
                "goal": {"index": [0, 2, 3]},
                "wind": {"samples": [{"t_s": 0, "vector_mps": [10, 0, 0]}]},
            },
        ),
        422,
        "no_path",
    )
    assert err["figures"]["reason"] == "wind"


async def test_plan_search_limit(app, paper_terrain):
    err = problem(
        await app.client.post(
            "/v1/plans", json={"terrain_id": paper_terrain, **PAPER_FIXED, "max_expansions": 3}
        ),
        422,
        "search_limit",
    )
    assert err["figures"]["limit"] == "expansions" and err["figures"]["max_expansions"] == 3


async def test_plan_expansions_capped_by_server(make_app, store_kind, paper_heights):
    app = await make_app(store_kind, max_expansions=3)
    tid = (await app.client.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
    err = problem(
        await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_FIXED, "max_expansions": 10**9}),
        422,
        "search_limit",
    )
    assert err["figures"]["max_expansions"] == 3


@pytest.mark.parametrize(
    "patch, loc",
    [
        ({"weights": {"lambda1": 0.5, "lambda2": 0.2}}, "weights"),
        ({"objective": "fastest"}, "objective"),
        ({"wind": {"samples": []}}, "wind"),
        (
            {"wind": {"samples": [{"t_s": 5, "vector_mps": [0, 0, 0]}, {"t_s": 1, "vector_mps": [0, 0, 0]}]}},
            "body",
        ),
        ({"aircraft": {"airspeed_mps": 0}}, "aircraft"),
        ({"start": {"index": [1, 2]}}, "start"),
        ({"colour": "red"}, "colour"),
    ],
    ids=[
        "weights-sum",
        "objective",
        "no-wind-samples",
        "wind-times-decrease",
        "airspeed",
        "index-len",
        "unknown",
    ],
)
async def test_plan_invalid(app, paper_terrain, patch, loc):
    body = {"terrain_id": paper_terrain, **PAPER_FIXED, **patch}
    err = problem(await app.client.post("/v1/plans", json=body), 422, "invalid_request")
    assert any(loc in [str(x) for x in e["loc"]] for e in err["errors"]), err


async def test_plan_unknown_terrain(app):
    problem(
        await app.client.post("/v1/plans", json={"terrain_id": "t_000000000000000000000000", **PAPER_FIXED}),
        404,
        "terrain_not_found",
    )


async def test_wind_samples_limit(make_app, store_kind, paper_heights):
    app = await make_app(store_kind, max_wind_samples=2)
    tid = (await app.client.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
    wind = {"samples": [{"t_s": t, "vector_mps": [1, 1, 0]} for t in (0, 10, 20)]}
    err = problem(
        await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_FIXED, "wind": wind}),
        413,
        "too_large",
    )
    assert err["limit"] == 2


# ---------------------------------------------------------------------------------- strict JSON, sizes


@pytest.mark.parametrize("raw", [b"NaN", b"Infinity", b"-Infinity", b"1e400"])
async def test_non_finite_numbers_are_422(app, paper_terrain, raw):
    body = b'{"terrain_id": "%s", "start": {"position_m": [%s, 50, 60]}, "goal": {"index": [20, 17, 17]}}' % (
        paper_terrain.encode(),
        raw,
    )
    r = await app.client.post("/v1/plans", content=body, headers={"content-type": "application/json"})
    err = problem(r, 422, "invalid_request")
    assert any("position_m" in e["loc"] for e in err["errors"])
    r = await app.client.post(
        "/v1/terrains",
        content=b'{"heights_m": [[0, %s]]}' % raw,
        headers={"content-type": "application/json"},
    )
    problem(r, 422, "invalid_request")


async def test_malformed_json_is_422(app):
    r = await app.client.post(
        "/v1/plans", content=b'{"terrain_id": ', headers={"content-type": "application/json"}
    )
    problem(r, 422, "invalid_request")


async def test_body_over_limit_413(make_app, store_kind):
    app = await make_app(store_kind, max_body_bytes=1000)
    big = {"heights_m": [[0.0] * 30] * 30}
    err = problem(await app.client.post("/v1/terrains", json=big), 413, "too_large")
    assert err["limit"] == 1000

    async def chunks():  # no Content-Length: the streamed size is counted
        for _ in range(10):
            yield b" " * 200

    r = await app.client.post("/v1/terrains", content=chunks(), headers={"content-type": "application/json"})
    problem(r, 413, "too_large")
    assert (await app.client.post("/v1/terrains", json=FLAT_2x2)).status_code == 201  # small bodies pass


# --------------------------------------------------------------------------------------------- wind


async def test_wind_estimate_hand_computed(app):
    samples = [
        # Level, nose north, 6 m/s through the air; GPS says 6 north and 1 east: the wind blows 1 m/s east.
        {
            "t_s": 0,
            "gps_velocity_ned_mps": [6, 1, 0],
            "body_velocity_mps": [6, 0, 0],
            "attitude_rad": [0, 0, 0],
        },
        # Nose east (yaw 90 deg): air velocity is 6 east; GPS 1 north, 6 east: wind 1 m/s north.
        {
            "t_s": 5,
            "gps_velocity_ned_mps": [1, 6, 0],
            "body_velocity_mps": [6, 0, 0],
            "attitude_rad": [0, 0, math.pi / 2],
        },
        {
            "t_s": 12,
            "gps_velocity_ned_mps": [6, 0, -2],
            "body_velocity_mps": [6, 0, 0],
            "attitude_rad": [0, 0, 0],
        },
    ]
    r = await app.client.post("/v1/wind/estimate", json={"samples": samples, "bin_s": 10})
    assert r.status_code == 200, r.text
    out = r.json()
    expected_ned = [[0, 1, 0], [1, 0, 0], [0, 0, -2]]
    expected_planning = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]  # east, north, up
    for got, ned, planning in zip(out["samples"], expected_ned, expected_planning, strict=True):
        assert got["wind_ned_mps"] == pytest.approx(ned, abs=1e-12)
        assert got["wind_mps"] == pytest.approx(planning, abs=1e-12)
    assert out["series"]["interpolation"] == "step"
    series = out["series"]["samples"]
    assert [s["t_s"] for s in series] == [0.0, 10.0]
    assert series[0]["vector_mps"] == pytest.approx([0.5, 0.5, 0.0], abs=1e-12)
    assert series[1]["vector_mps"] == pytest.approx([0.0, 0.0, 2.0], abs=1e-12)
    no_bins = (await app.client.post("/v1/wind/estimate", json={"samples": samples})).json()
    assert no_bins["series"] is None


async def test_wind_estimate_invalid(app):
    problem(await app.client.post("/v1/wind/estimate", json={"samples": []}), 422, "invalid_request")
    problem(
        await app.client.post(
            "/v1/wind/estimate",
            json={
                "samples": [
                    {
                        "t_s": 0,
                        "gps_velocity_ned_mps": [6, 1],
                        "body_velocity_mps": [6, 0, 0],
                        "attitude_rad": [0, 0, 0],
                    }
                ]
            },
        ),
        422,
        "invalid_request",
    )


# ------------------------------------------------------------------------------------------ operations


async def test_health_ready_metrics(app, paper_terrain):
    assert (await app.client.get("/healthz")).json() == {"status": "ok"}
    ready = await app.client.get("/readyz")
    assert ready.status_code == 200 and ready.json()["status"] == "ready"
    assert ready.json()["store_kind"] == ("redis" if app.state.settings.redis_url else "memory")
    await app.client.post("/v1/plans", json={"terrain_id": paper_terrain, **PAPER_FIXED})
    text = (await app.client.get("/metrics")).text
    assert 'downwind_plan_search_seconds_count{objective="time"} 1.0' in text
    assert 'downwind_http_requests_total{method="POST",route="/v1/plans",status="200"} 1.0' in text
    assert "downwind_http_request_duration_seconds_bucket" in text
    assert "downwind_plan_expansions_count 1.0" in text
    assert "downwind_pool_queue_depth 0.0" in text
    assert "downwind_cache_lookups_total" in text


async def test_request_id_echoed_or_made(app):
    r = await app.client.get("/healthz", headers={"X-Request-ID": "abc-123"})
    assert r.headers["x-request-id"] == "abc-123"
    r = await app.client.get("/healthz")
    assert re.fullmatch(r"[0-9a-f]{32}", r.headers["x-request-id"])
    r = await app.client.get("/healthz", headers={"X-Request-ID": "bad id\twith spaces"})
    assert re.fullmatch(r"[0-9a-f]{32}", r.headers["x-request-id"])


async def test_api_keys(make_app, store_kind):
    app = await make_app(store_kind, api_keys=["key-one", "key-two"])
    r = await app.client.post("/v1/terrains", json=FLAT_2x2)
    problem(r, 401, "unauthorized")
    assert r.headers["www-authenticate"].startswith("Bearer")
    problem(
        await app.client.post("/v1/terrains", json=FLAT_2x2, headers={"X-API-Key": "key-thre"}),
        401,
        "unauthorized",
    )
    problem(
        await app.client.get("/v1/plans/p_x", headers={"Authorization": "Bearer nope"}), 401, "unauthorized"
    )
    ok = await app.client.post("/v1/terrains", json=FLAT_2x2, headers={"X-API-Key": "key-two"})
    assert ok.status_code == 201
    ok = await app.client.get(ok.headers["location"], headers={"Authorization": "Bearer key-one"})
    assert ok.status_code == 200
    for path in ("/healthz", "/readyz", "/docs", "/openapi.json"):
        assert (await app.client.get(path)).status_code == 200, path
    # /metrics is for operators (test_ratelimit.py tests its own key).
    problem(await app.client.get("/metrics"), 401, "unauthorized")
    assert (await app.client.get("/metrics", headers={"X-API-Key": "key-one"})).status_code == 200


async def test_cors_closed_unless_configured(make_app):
    preflight = {"Origin": "https://farm.example", "Access-Control-Request-Method": "POST"}
    closed = await make_app("memory")
    r = await closed.client.options("/v1/plans", headers=preflight)
    assert "access-control-allow-origin" not in r.headers
    opened = await make_app("memory", cors_origins=["https://farm.example"])
    r = await opened.client.options("/v1/plans", headers=preflight)
    assert r.headers["access-control-allow-origin"] == "https://farm.example"


async def test_unknown_route_is_problem(app):
    problem(await app.client.get("/v1/nothing"), 404, "not_found")


# --------------------------------------------------------------------------------------- corrupt values


@pytest.mark.parametrize("damage", ["garbage", "flip", "truncate"])
async def test_corrupt_terrain_value_is_a_miss(make_app, store_kind, damage):
    app = await make_app(store_kind, local_terrains=1)
    a = (await app.client.post("/v1/terrains", json=FLAT_2x2)).json()["terrain_id"]
    await app.client.post("/v1/terrains", json={**FLAT_2x2, "clearance_m": 0})  # evicts a from the local LRU
    store = app.state.store
    raw = await store.get(terrain_key(a))
    bad = {
        "garbage": b"not a terrain",
        "flip": raw[:30] + bytes([raw[30] ^ 0xFF]) + raw[31:],
        "truncate": raw[:-7],
    }[damage]
    await store.set(terrain_key(a), bad)
    problem(await app.client.get(f"/v1/terrains/{a}"), 404, "terrain_not_found")
    assert (
        'downwind_cache_lookups_total{kind="terrain",outcome="corrupt"} 1.0'
        in (await app.client.get("/metrics")).text
    )
    again = await app.client.post("/v1/terrains", json=FLAT_2x2)
    assert again.status_code == 201 and again.json()["terrain_id"] == a


async def test_corrupt_plan_value_is_a_miss(make_app, store_kind, paper_heights):
    app = await make_app(store_kind, local_plans=0)
    tid = (await app.client.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
    pid = (await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_FIXED})).json()["plan_id"]
    assert (await app.client.get(f"/v1/plans/{pid}")).status_code == 200
    await app.state.store.set(plan_key(pid), b"DWND\x01\x00\x02\x00garbage")
    problem(await app.client.get(f"/v1/plans/{pid}"), 404, "plan_not_found")


async def test_a_value_that_is_not_the_plan_asked_for_is_a_miss(make_app, store_kind, paper_heights):
    """A frame that passes the CRC but holds another plan, or no JSON, is not served."""
    app = await make_app(store_kind, local_plans=0)
    tid = (await app.client.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
    first, second = [
        (await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_FIXED})).json()["plan_id"]
        for _ in range(2)
    ]
    other = await app.state.store.get(plan_key(second))
    await app.state.store.set(plan_key(first), other)  # another plan's value under this key
    problem(await app.client.get(f"/v1/plans/{first}"), 404, "plan_not_found")
    await app.state.store.put_plan(first, b"not json at all", 60)  # framed right, id right, no JSON
    problem(await app.client.get(f"/v1/plans/{first}"), 404, "plan_not_found")
    forged = (await app.client.get(f"/v1/plans/{second}")).content
    await app.state.store.put_plan(first, forged, 60)  # this key's frame, the other plan's body
    problem(await app.client.get(f"/v1/plans/{first}"), 404, "plan_not_found")
    assert (await app.client.get(f"/v1/plans/{second}")).status_code == 200


async def test_a_key_of_the_wrong_redis_type_is_that_keys_problem_alone(
    make_app, flushed_redis, paper_heights
):
    """A hash under a plan key is a miss for that plan; the store stays up, the next GET of a
    healthy plan answers, and plans made meanwhile are stored."""
    app = await make_app("redis", local_plans=0)
    tid = (await app.client.post("/v1/terrains", json={"heights_m": paper_heights})).json()["terrain_id"]
    good = (await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_FIXED})).json()["plan_id"]
    flushed_redis.hset(plan_key("p_bad"), "a", "b")
    problem(await app.client.get("/v1/plans/p_bad"), 404, "plan_not_found")
    assert (await app.client.get(f"/v1/plans/{good}")).status_code == 200
    made = (await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_FIXED})).json()["plan_id"]
    assert flushed_redis.exists(plan_key(made))
    ready = await app.client.get("/readyz")
    assert ready.status_code == 200 and ready.json()["store"] == "up"


async def test_wind_estimate_of_absurd_velocities_is_a_422_not_an_overflow(app):
    """schemathesis found this one: velocities near the float maximum overflowed to inf."""
    sample = {
        "t_s": 0.0,
        "attitude_rad": [0.0, 4.831159027827877e27, 0.0],
        "body_velocity_mps": [9.962945670965694e296, 0.0, 0.0],
        "gps_velocity_ned_mps": [0.0, 0.0, -1.7976931348528546e308],
    }
    r = await app.client.post("/v1/wind/estimate", json={"samples": [sample]})
    problem(r, 422, "invalid_request")


async def test_default_objective_is_time_and_forecast_wind_equals_its_vector(app, paper_terrain):
    """A plan with no options flies the exact least-time objective in the wind given, and a wind
    given as forecasts give it (speed, the direction it comes from) is the same wind as its vector."""
    base = {"terrain_id": paper_terrain, "start": {"index": [0, 5, 6]}, "goal": {"index": [20, 17, 17]}}
    by_vector = await app.client.post(
        "/v1/plans", json={**base, "wind": {"samples": [{"t_s": 0, "vector_mps": [3, 0, 0]}]}}
    )
    by_forecast = await app.client.post(
        "/v1/plans", json={**base, "wind": {"samples": [{"t_s": 0, "speed_mps": 3, "from_deg": 270}]}}
    )
    assert by_vector.status_code == 200 and by_forecast.status_code == 200, by_forecast.text
    assert by_vector.json()["objective"] == "time"
    assert by_forecast.json()["metrics"] == by_vector.json()["metrics"]
    assert by_forecast.json()["waypoints"] == by_vector.json()["waypoints"]
    classic = await app.client.post(
        "/v1/plans",
        json={**base, "objective": "weighted", "wind": {"samples": [{"t_s": 0, "vector_mps": [3, 0, 0]}]}},
    )
    assert by_vector.json()["metrics"]["flight_time_s"] <= classic.json()["metrics"]["flight_time_s"]


@pytest.mark.parametrize(
    "sample",
    [
        {"t_s": 0, "speed_mps": 3},
        {"t_s": 0, "from_deg": 270},
        {"t_s": 0, "vector_mps": [3, 0, 0], "speed_mps": 3, "from_deg": 270},
        {"t_s": 0, "speed_mps": -1, "from_deg": 270},
    ],
    ids=["no-direction", "no-speed", "both-forms", "negative-speed"],
)
async def test_bad_forecast_wind_is_invalid_request(app, paper_terrain, sample):
    r = await app.client.post(
        "/v1/plans",
        json={
            "terrain_id": paper_terrain,
            "start": {"index": [0, 5, 6]},
            "goal": {"index": [20, 17, 17]},
            "wind": {"samples": [sample]},
        },
    )
    problem(r, 422, "invalid_request")


async def test_too_large_names_its_setting(app):
    """Every 413 says which setting sets the limit, its value and the request's value."""
    s = app.state.settings
    n = int((s.max_terrain_voxels / 21) ** 0.5) + 2
    r = await app.client.post("/v1/terrains", json={"heights_m": [[0.0] * n] * n, "z_max_m": 200})
    body = problem(r, 413, "too_large")
    assert body["setting"] == "DOWNWIND_MAX_TERRAIN_VOXELS" and body["limit"] == s.max_terrain_voxels
    assert body["value"] == n * n * 21
    assert body["detail"].startswith(f"DOWNWIND_MAX_TERRAIN_VOXELS = {s.max_terrain_voxels}; ")
    assert f"{n * n * 21:,}" in body["detail"]


@pytest.mark.parametrize(
    "aircraft",
    [
        {"r1_j_per_m": 1e306},
        {"r1_j_per_m": 1e308},
        {"r2_j_per_m": 1e308},
        {"power_w": 1e308},
        {"airspeed_mps": 1e-300},
        {"airspeed_mps": 1e5},
    ],
    ids=["r1-1e306", "r1-1e308", "r2-1e308", "power-1e308", "airspeed-tiny", "airspeed-huge"],
)
async def test_absurd_aircraft_figures_are_422_not_500(app, paper_terrain, aircraft):
    """Physical parameters have physical bounds, so no computed figure can overflow to inf (a 500)."""
    body = {"terrain_id": paper_terrain, **PAPER_FIXED, "aircraft": aircraft, "compare_classic": True}
    problem(await app.client.post("/v1/plans", json=body), 422, "invalid_request")
    batch = await app.client.post(
        "/v1/plans/batch",
        json={"terrain_id": paper_terrain, "items": [{"id": "a", **PAPER_FIXED, "aircraft": aircraft}]},
    )
    assert batch.status_code == 200, batch.text
    assert batch.json()["results"][0]["code"] == "invalid_request"
    matrix = await app.client.post(
        "/v1/matrix",
        json={
            "terrain_id": paper_terrain,
            "points": [PAPER_FIXED["start"], PAPER_FIXED["goal"]],
            "aircraft": aircraft,
        },
    )
    problem(matrix, 422, "invalid_request")


async def test_largest_allowed_aircraft_figures_give_finite_plans(app, paper_terrain):
    aircraft = {"r1_j_per_m": 1e6, "r2_j_per_m": 1e6, "power_w": 1e6, "airspeed_mps": 1.0}
    body = {"terrain_id": paper_terrain, **PAPER_FIXED, "aircraft": aircraft, "compare_classic": True}
    del body["wind"]  # calm: the slowest aircraft flies into no wind
    r = await app.client.post("/v1/plans", json=body)
    assert r.status_code == 200, r.text
    assert math.isfinite(r.json()["metrics"]["energy_j"]) and math.isfinite(
        r.json()["metrics"]["flight_time_s"]
    )


@pytest.mark.parametrize(
    ("path", "body"),
    [
        ("/v1/terrains", {"heights_m": [[0.0, 0.0], [0.0, 0.0]], "cell_m": True}),
        ("/v1/terrains", {"heights_m": [[0.0, 0.0], [0.0, "1"]]}),
        ("/v1/plans", {**PAPER_FIXED, "compare_classic": 1}),
        ("/v1/plans", {**PAPER_FIXED, "aircraft": {"airspeed_mps": "6"}}),
        ("/v1/matrix", {"points": [PAPER_FIXED["start"], PAPER_FIXED["goal"]], "async": "yes"}),
    ],
    ids=["bool-as-number", "string-as-number", "int-as-bool", "string-airspeed", "string-async"],
)
async def test_schemas_are_strict(app, paper_terrain, path, body):
    """A boolean is not a number and a string is neither: the request is refused, not coerced."""
    if path != "/v1/terrains":
        body = {"terrain_id": paper_terrain, **body}
    problem(await app.client.post(path, json=body), 422, "invalid_request")


@pytest.mark.parametrize(
    ("path", "content"),
    [
        ("/v1/plans", b"{not json"),
        ("/v1/plans", b"[" * 5000),
        ("/v1/plans/batch", b'{"items": "no"}'),
        ("/v1/matrix", b'{"a": "\xff"}'),
        ("/v1/wind/estimate", b"{}"),
        ("/v1/terrains", b"{"),
    ],
    ids=["bad-json", "deep-nesting", "bad-batch", "bad-utf8", "wind", "terrain"],
)
async def test_without_a_key_nothing_is_parsed(make_app, path, content):
    """A stranger's request is refused with 401 before its body is read, whatever the body."""
    app = await make_app("memory", api_keys=["key-one"])
    r = await app.client.post(path, content=content, headers={"content-type": "application/json"})
    problem(r, 401, "unauthorized")
    ok = await app.client.post(
        path, content=content, headers={"content-type": "application/json", "X-API-Key": "key-one"}
    )
    assert ok.status_code in (400, 413, 422) and ok.headers["content-type"].startswith(
        "application/problem+json"
    )


async def test_405_allows_every_method_of_the_path(app):
    r = await app.client.put("/v1/jobs/j_000000000000000000000000")
    body = problem(r, 405, "method_not_allowed")
    assert set(r.headers["allow"].split(", ")) == {"GET", "DELETE"} and body["detail"]


async def test_no_redirect_is_built_from_the_host_header(app):
    r = await app.client.get("/v1/plans/", headers={"host": "evil.example"})
    assert r.status_code == 404 and "location" not in r.headers
