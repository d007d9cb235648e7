"""Straight legs, energy, battery and the airspeed choice over HTTP (api.md "Plans")."""

from __future__ import annotations

import pytest

PAPER_VARIABLE = {
    "start": {"index": [4, 4, 7]},
    "goal": {"index": [19, 19, 14]},
    "wind": {"samples": [{"t_s": 0, "vector_mps": [1, 1, 1]}, {"t_s": 20, "vector_mps": [-1, 1, 0]}]},
}


@pytest.fixture
async def paper(make_app, paper_heights):
    app = await make_app("memory")
    r = await app.client.post("/v1/terrains", json={"heights_m": paper_heights})
    assert r.status_code == 201, r.text
    return app, r.json()["terrain_id"]


async def test_legs_are_the_default_and_shorten_the_lattice(paper):
    app, tid = paper
    legs = (await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_VARIABLE})).json()
    lattice = (
        await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_VARIABLE, "path": "waypoints"})
    ).json()
    assert legs["path"] == "legs" and lattice["path"] == "waypoints" and lattice["legs"] is None
    assert len(legs["waypoints"]) < len(lattice["waypoints"]) == legs["lattice"]["waypoints"]
    assert legs["lattice"]["metrics"] == lattice["metrics"]
    assert legs["metrics"]["flight_time_s"] <= lattice["metrics"]["flight_time_s"]
    assert len(legs["legs"]) == len(legs["waypoints"]) - 1
    assert sum(leg["flight_time_s"] for leg in legs["legs"]) == pytest.approx(
        legs["metrics"]["flight_time_s"]
    )
    assert sum(leg["length_m"] for leg in legs["legs"]) == pytest.approx(legs["metrics"]["length_m"])
    assert legs["metrics"]["energy_wh"] is None and legs["battery"] is None


async def test_a_profile_gives_energy_and_the_battery_check(paper):
    app, tid = paper
    aircraft = {"profile": "zeng2019_quad", "battery_wh": 10.0, "reserve_pct": 25}
    body = (
        await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_VARIABLE, "aircraft": aircraft})
    ).json()
    energy = body["metrics"]["energy_wh"]
    assert energy > 0 and sum(leg["energy_wh"] for leg in body["legs"]) == pytest.approx(energy)
    assert body["waypoints"][-1]["energy_wh"] == pytest.approx(energy)
    battery = body["battery"]
    assert battery["usable_wh"] == 7.5 and battery["feasible"] is (energy <= 7.5)
    assert battery["margin_wh"] == pytest.approx(7.5 - energy)
    assert battery["margin_hover_min"] == pytest.approx((7.5 - energy) * 60 / (79.86 + 88.63))
    assert body["aircraft"] == {"airspeed_mps": 10.0, "default_airspeed_mps": 10.0}
    tiny = {**aircraft, "battery_wh": energy / 2}
    again = (
        await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_VARIABLE, "aircraft": tiny})
    ).json()
    assert again["battery"]["feasible"] is False and again["battery"]["margin_wh"] < 0


async def test_an_airspeed_range_returns_the_best_with_the_table(paper):
    app, tid = paper
    aircraft = {"profile": "zeng2019_quad", "airspeed_mps": {"min_mps": 6, "max_mps": 12, "step_mps": 2}}
    body = (
        await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_VARIABLE, "aircraft": aircraft})
    ).json()
    table = body["airspeeds"]
    assert [row["airspeed_mps"] for row in table] == [6.0, 8.0, 10.0, 12.0]
    chosen = [row for row in table if row["chosen"]]
    assert len(chosen) == 1 and chosen[0]["energy_wh"] == min(row["energy_wh"] for row in table)
    assert chosen[0]["airspeed_mps"] == body["aircraft"]["airspeed_mps"]
    for v in (6.0, 8.0, 10.0, 12.0):  # each row is the single plan at that airspeed
        one = (
            await app.client.post(
                "/v1/plans",
                json={
                    "terrain_id": tid,
                    **PAPER_VARIABLE,
                    "aircraft": {"profile": "zeng2019_quad", "airspeed_mps": v},
                },
            )
        ).json()
        row = next(r for r in table if r["airspeed_mps"] == v)
        assert row["energy_wh"] == one["metrics"]["energy_wh"]
        assert row["saving_pct"] == pytest.approx(
            100 * (row["energy_wh"] - chosen[0]["energy_wh"]) / row["energy_wh"]
        )


@pytest.mark.parametrize(
    ("airspeed", "loc", "msg"),
    [
        ({"min_mps": 9, "max_mps": 6}, ["range"], "max_mps must be >= min_mps"),
        ({"min_mps": 6}, ["range", "max_mps"], "Field required"),
        ([6, "fast"], ["list", 1], "valid number"),
        ([], ["list"], "at least 1 item"),
        ("fast", ["number"], "valid number"),
    ],
)
async def test_a_bad_airspeed_is_told_what_is_wrong_in_the_form_it_has(paper, airspeed, loc, msg):
    """A range, a list or a number each get their own form's error, not the other forms' too."""
    app, tid = paper
    r = await app.client.post(
        "/v1/plans", json={"terrain_id": tid, **PAPER_VARIABLE, "aircraft": {"airspeed_mps": airspeed}}
    )
    assert r.status_code == 422 and r.json()["code"] == "invalid_request", r.text
    errors = r.json()["errors"]
    assert [e["loc"] for e in errors] == [["body", "aircraft", "airspeed_mps", *loc]], errors
    assert msg in errors[0]["msg"] and msg in r.json()["detail"]


async def test_a_custom_rotor_model_is_accepted_and_with_a_table_refused(paper):
    app, tid = paper
    rotor = {
        "blade_profile_w": 79.86,
        "induced_w": 88.63,
        "tip_speed_mps": 120,
        "induced_velocity_mps": 4.03,
        "fuselage_drag_ratio": 0.6,
        "rotor_solidity": 0.05,
        "rotor_area_m2": 0.503,
    }
    aircraft = {"mass_kg": 2.0, "rotor": rotor, "power_curve": [[0, 170], [10, 130]]}
    r = await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_VARIABLE, "aircraft": aircraft})
    assert r.status_code == 422 and r.json()["code"] == "invalid_request"
    custom = {"mass_kg": 20 / 9.80665, "rotor": rotor, "airspeed_mps": 10}  # the profile, spelt out
    same = {"profile": "zeng2019_quad", "max_climb_mps": None}
    a = (
        await app.client.post(
            "/v1/plans",
            json={
                "terrain_id": tid,
                **PAPER_VARIABLE,
                "aircraft": {**custom, "max_climb_mps": 2.5, "max_descent_mps": 1.5},
            },
        )
    ).json()
    b = (
        await app.client.post("/v1/plans", json={"terrain_id": tid, **PAPER_VARIABLE, "aircraft": same})
    ).json()
    assert a["metrics"]["energy_wh"] == pytest.approx(
        b["metrics"]["energy_wh"], rel=1e-3
    )  # 2.0 kg vs 20 N / g


CONSTANT_WIND = {
    "start": {"index": [4, 4, 7]},
    "goal": {"index": [19, 19, 14]},
    "wind": {"samples": [{"t_s": 0, "vector_mps": [2, -1, 0.5]}]},
}
#: Climb limits that slow the paper terrain's climbs, so that energy and time disagree.
LIMITED_QUAD = {"profile": "zeng2019_quad", "airspeed_mps": 6, "max_climb_mps": 1.0, "max_descent_mps": 0.8}


async def _plan(app, tid, **fields):
    r = await app.client.post("/v1/plans", json={"terrain_id": tid, **CONSTANT_WIND, **fields})
    assert r.status_code == 200, r.text
    return r.json()


async def test_the_energy_objective_draws_no_more_than_the_time_and_distance_plans(paper):
    """In a constant wind the energy objective is exact on the lattice (model.md "Energy and
    battery"): its lattice path draws no more than the time or the distance plan's, and its legs no
    more than its lattice path."""
    app, tid = paper
    energy = await _plan(app, tid, objective="energy", aircraft=LIMITED_QUAD, path="waypoints")
    assert energy["objective"] == "energy"
    for objective in ("time", "distance"):
        other = await _plan(app, tid, objective=objective, aircraft=LIMITED_QUAD, path="waypoints")
        assert energy["metrics"]["energy_wh"] <= other["metrics"]["energy_wh"] * (1 + 1e-12)
    legs = await _plan(app, tid, objective="energy", aircraft=LIMITED_QUAD)
    assert legs["lattice"]["metrics"] == energy["metrics"]
    assert legs["metrics"]["energy_wh"] <= energy["metrics"]["energy_wh"] * (1 + 1e-12)
    assert sum(leg["energy_wh"] for leg in legs["legs"]) == pytest.approx(legs["metrics"]["energy_wh"])


async def test_the_energy_objective_needs_an_energy_model(paper):
    app, tid = paper
    r = await app.client.post(
        "/v1/plans", json={"terrain_id": tid, **CONSTANT_WIND, "objective": "energy", "aircraft": {}}
    )
    assert r.status_code == 422 and r.json()["code"] == "invalid_request"
    assert "energy model" in r.json()["detail"]


async def test_a_matrix_cell_of_the_energy_objective_is_the_single_plan_s_lattice_path(paper):
    app, tid = paper
    points = [CONSTANT_WIND["start"], CONSTANT_WIND["goal"]]
    r = await app.client.post(
        "/v1/matrix",
        json={
            "terrain_id": tid,
            "points": points,
            "wind": CONSTANT_WIND["wind"],
            "objective": "energy",
            "aircraft": LIMITED_QUAD,
        },
    )
    assert r.status_code == 200, r.text
    single = await _plan(app, tid, objective="energy", aircraft=LIMITED_QUAD, path="waypoints")
    assert r.json()["flight_time_s"][0][1] == single["metrics"]["flight_time_s"]
    assert r.json()["length_m"][0][1] == single["metrics"]["length_m"]
