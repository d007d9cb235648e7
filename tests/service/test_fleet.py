"""POST /v1/plans/batch and POST /v1/matrix, synchronous, on both stores: each result equals the single plan
for the same pair, and a bad item fails only itself."""

from __future__ import annotations

import numpy as np
import pytest

from core import VoxelParams, voxelise
from core.scenarios import hilly_heights
from tests.service.test_api import problem

WIND = {"samples": [{"t_s": 0, "vector_mps": [1, 1, 1]}, {"t_s": 20, "vector_mps": [-1, 1, 0]}]}
VOLATILE = ("plan_id", "search")  # the id is new and the search time differs from call to call


def _free_points(count: int, seed: int) -> list[list[int]]:
    terrain = voxelise(hilly_heights(), VoxelParams())
    free = np.argwhere(terrain.free)
    rng = np.random.default_rng(seed)
    return [[int(v) for v in free[i]] for i in rng.choice(len(free), count, replace=False)]


def _blocked_point() -> list[int]:
    terrain = voxelise(hilly_heights(), VoxelParams())
    return [int(v) for v in np.argwhere(~terrain.free.astype(bool))[0]]


def _stable(plan: dict) -> dict:
    return {k: v for k, v in plan.items() if k not in VOLATILE and k not in ("id", "ok")}


async def _single(app, terrain_id: str, **fields) -> tuple[int, dict]:
    r = await app.client.post("/v1/plans", json={"terrain_id": terrain_id, **fields})
    return r.status_code, r.json()


async def test_batch_results_equal_single_plans_and_bad_items_fail_alone(app, paper_terrain):
    points = _free_points(8, seed=1)
    items = [
        {"id": f"p{n}", "start": {"index": a}, "goal": {"index": b}}
        for n, (a, b) in enumerate(zip(points[::2], points[1::2], strict=True))
    ]
    items[1]["objective"] = "distance"  # an override
    # a choice of airspeeds: the item is the single plan at the best, with its table of airspeeds
    items[2]["aircraft"] = {
        "profile": "zeng2019_quad",
        "airspeed_mps": {"min_mps": 6, "max_mps": 14, "step_mps": 4},
    }
    items.insert(2, {"id": "blocked", "start": {"index": points[0]}, "goal": {"index": _blocked_point()}})
    items.insert(3, {"id": "invalid", "start": {"index": points[0]}, "goal": {"index": [1, 2]}})
    items.append(
        {
            "id": "nan-free but wrong",
            "start": {"index": points[0]},
            "goal": {"index": points[1]},
            "weights": {"lambda1": 0.9, "lambda2": 0.9},
        }
    )
    defaults = {"wind": WIND, "objective": "time", "compare_classic": True}
    r = await app.client.post(
        "/v1/plans/batch", json={"terrain_id": paper_terrain, "defaults": defaults, "items": items}
    )
    assert r.status_code == 200, r.text
    body = r.json()
    assert [res["id"] for res in body["results"]] == [item["id"] for item in items]
    assert body["count"] == len(items) and body["succeeded"] + body["failed"] == len(items)
    for item, result in zip(items, body["results"], strict=True):
        fields = {**defaults, **{k: v for k, v in item.items() if k != "id"}}
        status, single = await _single(app, paper_terrain, **fields)
        if status == 200:
            assert result["ok"] is True
            assert _stable(result) == _stable(single), item["id"]
            # Each batch plan is stored like a single one.
            stored = await app.client.get(f"/v1/plans/{result['plan_id']}")
            assert stored.status_code == 200 and _stable(stored.json()) == _stable(single)
        else:
            assert result["ok"] is False
            assert result["code"] == single["code"] and result["status"] == status, item["id"]
    codes = {res["id"]: res.get("code") for res in body["results"]}
    assert codes["blocked"] == "goal_blocked"
    assert codes["invalid"] == "invalid_request"
    assert body["results"][3]["errors"][0]["loc"][:3] == ["body", "items", 3]
    assert codes["nan-free but wrong"] == "invalid_request"
    assert body["failed"] == 3
    chosen = next(res for res in body["results"] if res["id"] == "p2")
    assert [row["airspeed_mps"] for row in chosen["airspeeds"]] == [6.0, 10.0, 14.0]


async def test_batch_summary(app, paper_terrain):
    a, b = _free_points(2, seed=2)
    r = await app.client.post(
        "/v1/plans/batch",
        json={
            "terrain_id": paper_terrain,
            "detail": "summary",
            "items": [{"id": "x", "start": {"index": a}, "goal": {"index": b}}],
        },
    )
    assert r.status_code == 200, r.text
    (result,) = r.json()["results"]
    assert set(result) == {"id", "ok", "plan_id", "metrics", "search"}
    status, single = await _single(app, paper_terrain, start={"index": a}, goal={"index": b})
    assert status == 200 and result["metrics"] == single["metrics"]


async def test_batch_request_errors(app, paper_terrain, make_app):
    item = {"id": "a", "start": {"index": [4, 4, 7]}, "goal": {"index": [19, 19, 14]}}
    r = await app.client.post("/v1/plans/batch", json={"terrain_id": paper_terrain, "items": [item, item]})
    problem(r, 422, "invalid_request")
    r = await app.client.post("/v1/plans/batch", json={"terrain_id": paper_terrain, "items": []})
    problem(r, 422, "invalid_request")
    r = await app.client.post("/v1/plans/batch", json={"terrain_id": "t_unknown", "items": [item]})
    problem(r, 404, "terrain_not_found")
    r = await app.client.post(
        "/v1/plans/batch", json={"terrain_id": paper_terrain, "items": [item], "defaults": {"objective": "x"}}
    )
    problem(r, 422, "invalid_request")
    small = await make_app("memory", batch_max_items=2)
    await small.client.post("/v1/terrains", json={"heights_m": hilly_heights().tolist()})
    items = [{**item, "id": str(n)} for n in range(3)]
    body = problem(
        await small.client.post("/v1/plans/batch", json={"terrain_id": paper_terrain, "items": items}),
        413,
        "too_large",
    )
    assert body["limit"] == 2 and body["value"] == 3


@pytest.mark.parametrize(
    "fields",
    [
        {"objective": "time", "neighborhood": "full26"},
        {"objective": "weighted"},  # the classic A*: thousands of equal-cost paths per pair
        {"objective": "weighted", "weights": {"lambda1": 0.6, "lambda2": 0.4}},  # paper's heuristic: pairwise
    ],
    ids=["time-full26", "classic-forward17", "paper-lambda"],
)
async def test_matrix_equals_single_plans(app, paper_terrain, fields):
    points = _free_points(5, seed=3)
    blocked = _blocked_point()
    specs = [{"index": p} for p in points] + [{"index": blocked}]
    r = await app.client.post(
        "/v1/matrix", json={"terrain_id": paper_terrain, "points": specs, "wind": WIND, **fields}
    )
    assert r.status_code == 200, r.text
    m = r.json()
    expected_method = "pairwise" if "weights" in fields else "one_to_many"
    assert m["method"] == expected_method
    n = len(specs)
    assert len(m["flight_time_s"]) == n and all(len(row) == n for row in m["flight_time_s"])
    unreachable = {(u["source"], u["destination"]): u["code"] for u in m["unreachable"]}
    for i, a in enumerate(specs):
        for j, b in enumerate(specs):
            status, single = await _single(
                app, paper_terrain, start=a, goal=b, wind=WIND, path="waypoints", **fields
            )
            if status == 200:
                for key in ("flight_time_s", "distance_energy_j", "length_m"):
                    assert m[key][i][j] == single["metrics"][key], (i, j, key)
            else:
                assert m["flight_time_s"][i][j] is None
                assert unreachable[(i, j)] == single["code"], (i, j)
    # A blocked point is still placed on the grid (only its pairs are null).
    assert m["sources"][-1]["index"] == m["destinations"][-1]["index"] == blocked
    assert m["sources"][0]["index"] == points[0]


async def test_matrix_sources_and_destinations(app, paper_terrain):
    points = _free_points(5, seed=4)
    body = {
        "terrain_id": paper_terrain,
        "sources": [{"index": p} for p in points[:2]],
        "destinations": [{"index": p} for p in points[2:]],
        "objective": "distance",
    }
    auto = (await app.client.post("/v1/matrix", json=body)).json()
    pairwise = (await app.client.post("/v1/matrix", json={**body, "method": "pairwise"})).json()
    assert len(auto["length_m"]) == 2 and len(auto["length_m"][0]) == 3
    assert auto["length_m"] == pairwise["length_m"] and auto["flight_time_s"] == pairwise["flight_time_s"]
    assert (auto["method"], pairwise["method"]) == ("one_to_many", "pairwise")
    assert pairwise["searches"] == 6


async def test_matrix_request_errors(app, paper_terrain, make_app):
    p = [{"index": [4, 4, 7]}]
    problem(await app.client.post("/v1/matrix", json={"terrain_id": paper_terrain}), 422, "invalid_request")
    problem(
        await app.client.post("/v1/matrix", json={"terrain_id": paper_terrain, "points": p, "sources": p}),
        422,
        "invalid_request",
    )
    problem(
        await app.client.post("/v1/matrix", json={"terrain_id": "t_no", "points": p}),
        404,
        "terrain_not_found",
    )
    small = await make_app("memory", matrix_max_pairs=3)
    await small.client.post("/v1/terrains", json={"heights_m": hilly_heights().tolist()})
    body = problem(
        await small.client.post("/v1/matrix", json={"terrain_id": paper_terrain, "points": p * 2}),
        413,
        "too_large",
    )
    assert body["limit"] == 3 and body["value"] == 4


@pytest.mark.parametrize(
    "fields",
    [
        {"objective": "time", "neighborhood": "full26", "aircraft": {"profile": "zeng2019_quad"}},
        {"objective": "energy", "aircraft": {"profile": "zeng2019_quad"}},
        {"objective": "distance"},
    ],
    ids=["time-energy-aircraft", "energy", "distance-no-energy-model"],
)
async def test_matrix_legs_equal_single_plans_legs(app, paper_terrain, fields):
    """With path legs each cell is what POST /v1/plans with path legs returns for the pair; energy_wh
    is there for an aircraft with an energy model (for both paths) and absent otherwise."""
    specs = [{"index": p} for p in _free_points(3, seed=5)]
    body = {"terrain_id": paper_terrain, "points": specs, "wind": WIND, **fields}
    r = await app.client.post("/v1/matrix", json={**body, "path": "legs"})
    assert r.status_code == 200, r.text
    m = r.json()
    lattice = (await app.client.post("/v1/matrix", json=body)).json()
    assert (m["path"], lattice["path"]) == ("legs", "waypoints")
    energy = "aircraft" in fields
    assert ("energy_wh" in m) is energy and ("energy_wh" in lattice) is energy
    for i, a in enumerate(specs):
        for j, b in enumerate(specs):
            for cells, path in ((m, "legs"), (lattice, "waypoints")):
                status, single = await _single(
                    app, paper_terrain, start=a, goal=b, wind=WIND, path=path, **fields
                )
                assert status == 200, single
                keys = ("flight_time_s", "distance_energy_j", "length_m") + (("energy_wh",) if energy else ())
                for key in keys:
                    assert cells[key][i][j] == single["metrics"][key], (i, j, path, key)
                if energy:
                    assert cells["energy_wh"][i][j] is not None


async def test_matrix_legs_refuse_bounded_accuracy(app, paper_terrain):
    p = [{"index": q} for q in _free_points(2, seed=6)]
    body = {
        "terrain_id": paper_terrain,
        "points": p,
        "objective": "time",
        "accuracy": "bounded",
        "path": "legs",
    }
    refused = problem(await app.client.post("/v1/matrix", json=body), 422, "invalid_request")
    assert "path legs" in refused["detail"], refused


@pytest.mark.parametrize("path", ["waypoints", "legs"])
@pytest.mark.parametrize("select", ["energy", "time"])
async def test_matrix_at_several_airspeeds_gives_each_pair_the_single_plan_s_best(
    app, paper_terrain, path, select
):
    """With a range of airspeeds each cell is what POST /v1/plans with the same fields returns for the
    pair: the airspeed it chose (`airspeed_mps`) and that plan's figures, for either path."""
    specs = [{"index": p} for p in _free_points(3, seed=8)]
    aircraft = {
        "profile": "zeng2019_quad",
        "airspeed_mps": {"min_mps": 4, "max_mps": 16, "step_mps": 4},
        "airspeed_select": select,
    }
    fields = {"wind": WIND, "objective": "time", "aircraft": aircraft, "path": path}
    r = await app.client.post("/v1/matrix", json={"terrain_id": paper_terrain, "points": specs, **fields})
    assert r.status_code == 200, r.text
    m = r.json()
    chosen = set()
    for i, a in enumerate(specs):
        for j, b in enumerate(specs):
            status, single = await _single(app, paper_terrain, start=a, goal=b, **fields)
            assert status == 200, single
            assert m["airspeed_mps"][i][j] == single["aircraft"]["airspeed_mps"], (i, j)
            for key in ("flight_time_s", "distance_energy_j", "length_m", "energy_wh"):
                assert m[key][i][j] == single["metrics"][key], (i, j, key)
            if i != j:
                chosen.add(m["airspeed_mps"][i][j])
    assert len(chosen) > 1, chosen  # the pairs choose differently: each cell's choice is its own


async def test_matrix_airspeed_choice_limits_and_refusals(app, paper_terrain, make_app):
    p = [{"index": q} for q in _free_points(2, seed=6)]
    several = {"profile": "zeng2019_quad", "airspeed_mps": [6, 8, 10]}
    one = (await app.client.post("/v1/matrix", json={"terrain_id": paper_terrain, "points": p})).json()
    assert "airspeed_mps" not in one
    bounded = {"terrain_id": paper_terrain, "points": p, "objective": "time", "accuracy": "bounded"}
    refused = problem(
        await app.client.post("/v1/matrix", json={**bounded, "aircraft": several}), 422, "invalid_request"
    )
    assert "several airspeeds" in refused["detail"], refused
    # every airspeed plans every pair: 2 x 2 pairs at 3 airspeeds are 12 against the limit
    small = await make_app("memory", matrix_max_pairs=11)
    tid = (await small.client.post("/v1/terrains", json={"heights_m": hilly_heights().tolist()})).json()
    body = {"terrain_id": tid["terrain_id"], "points": p, "aircraft": several}
    over = problem(await small.client.post("/v1/matrix", json=body), 413, "too_large")
    assert (over["limit"], over["value"], over["setting"]) == (11, 12, "DOWNWIND_MATRIX_MAX_PAIRS")
    assert "at 3 airspeeds" in over["detail"]
    body["aircraft"] = {**several, "airspeed_mps": 6}
    assert (await small.client.post("/v1/matrix", json=body)).status_code == 200
