"""The contract: metrics recomputed from the returned waypoints per model.md, and the
paper's scenarios through HTTP giving exactly what ``core.plan`` gives."""

from __future__ import annotations

import math

import pytest

from core import Aircraft, PlanOptions, VoxelParams, WindSeries, plan, voxelise
from core.scenarios import hilly_heights

CELL_M = DZ_M = 10.0

FIXED_START, FIXED_GOAL = [0, 5, 6], [20, 17, 17]
VAR_START, VAR_GOAL = [4, 4, 7], [19, 19, 14]


def wind_body(samples, interpolation="step"):
    return {
        "interpolation": interpolation,
        "samples": [{"t_s": t, "vector_mps": list(v)} for t, v in samples],
    }


SCENARIOS = {
    # id: (start, goal, wind samples, request extras)
    "fixed-down-classic": (FIXED_START, FIXED_GOAL, [(0, (1, 1, 1))], {}),
    "fixed-down-l0.6": (
        FIXED_START,
        FIXED_GOAL,
        [(0, (1, 1, 1))],
        {"weights": {"lambda1": 0.6, "lambda2": 0.4}},
    ),
    "fixed-down-l0.2": (
        FIXED_START,
        FIXED_GOAL,
        [(0, (1, 1, 1))],
        {"weights": {"lambda1": 0.2, "lambda2": 0.8}},
    ),
    "fixed-up-l0.4": (
        FIXED_START,
        FIXED_GOAL,
        [(0, (-1, -1, -1))],
        {"weights": {"lambda1": 0.4, "lambda2": 0.6}},
    ),
    "variable-lateral-l0.4": (
        VAR_START,
        VAR_GOAL,
        [(0, (1, 1, 1)), (20, (-1, 1, 0))],
        {"weights": {"lambda1": 0.4, "lambda2": 0.6}},
    ),
    "variable-time": (VAR_START, VAR_GOAL, [(0, (1, 1, 1)), (20, (-1, -1, -1))], {"objective": "time"}),
    "variable-distance-full26": (
        VAR_START,
        VAR_GOAL,
        [(0, (1, -1, 0)), (20, (1, 1, 0))],
        {"objective": "distance", "neighborhood": "full26"},
    ),
    "energy-scaled-admissible": (
        FIXED_START,
        FIXED_GOAL,
        [(0, (2, 1, 0)), (15, (-2, 1, 0.5))],
        {
            "weights": {"lambda1": 0.5, "lambda2": 0.5},
            "heuristic": "admissible",
            "wind_cost": "energy_scaled",
            "aircraft": {"airspeed_mps": 5.0, "power_w": 400},
        },
    ),
}


# ------------------------------------------------------------------ independent model.md arithmetic


def wind_at(samples, t):
    """Step interpolation: the last sample at or before t; before the first, the first."""
    current = samples[0][1]
    for ts, v in samples:
        if ts <= t:
            current = v
    return current


def ground_speed(w, unit, va):
    """The wind triangle: V_g = w_par + sqrt(Va^2 - w_perp^2)."""
    w_par = sum(a * b for a, b in zip(w, unit, strict=True))
    w_perp2 = max(0.0, sum(a * a for a in w) - w_par * w_par)
    return w_par + math.sqrt(va * va - w_perp2)


def step_time(samples, t0, delta_m, va):
    """Exact time of one straight step across step-wind changes."""
    length = math.sqrt(sum(d * d for d in delta_m))
    unit = [d / length for d in delta_m]
    t, left = t0, length
    changes = [ts for ts, _ in samples]
    while True:
        vg = ground_speed(wind_at(samples, t), unit, va)
        nxt = min((c for c in changes if c > t), default=math.inf)
        if t + left / vg <= nxt:
            return t + left / vg
        left -= vg * (nxt - t)
        t = nxt


def recompute(waypoints, samples, va, r1, r2):
    """model.md's metrics from the turning points alone: each leg is a run of identical unit steps."""
    t = 0.0
    length = energy = wind_cost = climb = descent = 0.0
    arrivals = [0.0]
    for a, b in zip(waypoints, waypoints[1:], strict=False):
        d = [q - p for p, q in zip(a["index"], b["index"], strict=True)]
        n = max(abs(x) for x in d)
        step = [x // n for x in d]
        assert [s * n for s in step] == d, "a leg between turning points must be straight"
        delta_m = [step[0] * CELL_M, step[1] * CELL_M, step[2] * DZ_M]
        step_len = math.sqrt(sum(x * x for x in delta_m))
        for _ in range(n):
            w = wind_at(samples, t)
            speed = math.sqrt(sum(x * x for x in w))
            if speed > 0:
                cos = sum(x * y for x, y in zip(w, delta_m, strict=True)) / (speed * step_len)
                wind_cost += abs(cos - 1.0)
            length += step_len
            energy += r1 * (abs(delta_m[0]) + abs(delta_m[1])) + r2 * abs(delta_m[2])
            climb += max(0.0, delta_m[2])
            descent += max(0.0, -delta_m[2])
            t = step_time(samples, t, delta_m, va)
        arrivals.append(t)
    return {
        "length_m": length,
        "flight_time_s": t,
        "distance_energy_j": energy,
        "wind_cost": wind_cost,
        "climb_m": climb,
        "descent_m": descent,
    }, arrivals


# --------------------------------------------------------------------------------------- tests


@pytest.fixture(scope="module")
def core_terrain():
    return voxelise(hilly_heights(), VoxelParams())


def request_for(tid, sid, **extra):
    start, goal, samples, extras = SCENARIOS[sid]
    return {
        "terrain_id": tid,
        "start": {"index": start},
        "goal": {"index": goal},
        "wind": wind_body(samples),
        "objective": "weighted",  # the scenarios are the paper's; the service's default is "time"
        **extras,
        **extra,
    }


@pytest.mark.parametrize("sid", list(SCENARIOS))
async def test_metrics_recomputed_from_waypoints(app, paper_terrain, sid):
    body = request_for(paper_terrain, sid, path="waypoints")  # the lattice's turning points
    r = await app.client.post("/v1/plans", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    aircraft = {
        "airspeed_mps": 6.0,
        "r1_j_per_m": 106.0,
        "r2_j_per_m": 340.0,
        "power_w": None,
        **body.get("aircraft", {}),
    }
    samples = SCENARIOS[sid][2]
    metrics, arrivals = recompute(
        out["waypoints"], samples, aircraft["airspeed_mps"], aircraft["r1_j_per_m"], aircraft["r2_j_per_m"]
    )
    for name, value in metrics.items():
        assert out["metrics"][name] == pytest.approx(value, rel=1e-9, abs=1e-9), name
    if aircraft["power_w"] is None:
        assert out["metrics"]["energy_j"] is None
    else:
        assert out["metrics"]["energy_j"] == pytest.approx(aircraft["power_w"] * metrics["flight_time_s"])
    for wp, t in zip(out["waypoints"], arrivals, strict=True):
        assert wp["t_s"] == pytest.approx(t, rel=1e-9, abs=1e-9)
        assert wp["position_m"] == [wp["index"][0] * CELL_M, wp["index"][1] * CELL_M, wp["index"][2] * DZ_M]
        assert wp["wind_mps"] == pytest.approx(list(wind_at(samples, wp["t_s"])))
    # ground_speed_mps holds on the leg leaving each waypoint, at the wind of its departure time.
    for a, b in zip(out["waypoints"], out["waypoints"][1:], strict=False):
        d = [(q - p) * s for p, q, s in zip(a["index"], b["index"], (CELL_M, CELL_M, DZ_M), strict=True)]
        norm = math.sqrt(sum(x * x for x in d))
        expected = ground_speed(wind_at(samples, a["t_s"]), [x / norm for x in d], aircraft["airspeed_mps"])
        assert a["ground_speed_mps"] == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("sid", list(SCENARIOS))
async def test_http_equals_core(app, paper_terrain, core_terrain, sid):
    body = request_for(paper_terrain, sid, path="voxels", compare_classic=True)
    r = await app.client.post("/v1/plans", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    start, goal, samples, extras = SCENARIOS[sid]
    weights = extras.get("weights", {})
    options = PlanOptions(
        objective=extras.get("objective", "weighted"),
        lambda1=weights.get("lambda1", 1.0),
        lambda2=weights.get("lambda2", 0.0),
        heuristic=extras.get("heuristic", "paper"),
        wind_cost=extras.get("wind_cost", "paper"),
        neighborhood=extras.get("neighborhood", "forward17"),
        aircraft=Aircraft(**extras.get("aircraft", {})),
    )
    expected = plan(
        core_terrain,
        tuple(start),
        tuple(goal),
        WindSeries.from_samples(samples),
        options,
        compare_classic=True,
        keep_all_voxels=True,
    )
    assert [w["index"] for w in out["waypoints"]] == expected.voxels.tolist()
    assert [w["t_s"] for w in out["waypoints"]] == expected.arrival_s.tolist()
    m = expected.metrics
    assert out["metrics"] == {
        "length_m": m.length_m,
        "flight_time_s": m.flight_time_s,
        "distance_energy_j": m.distance_energy_j,
        "wind_cost": m.wind_cost,
        "energy_j": m.energy_j,
        "climb_m": m.climb_m,
        "descent_m": m.descent_m,
        "energy_wh": m.energy_wh,
    }
    assert out["search"]["expanded"] == expected.search.expanded
    assert out["classic"]["savings_pct"] == expected.classic.savings_pct


@pytest.mark.parametrize("path", ["legs", "waypoints"])
async def test_savings_against_the_classic_are_those_of_the_metrics_reported(app, paper_terrain, path):
    """api.md "Plans": ``savings_pct`` is ``100 x (classic - plan) / classic`` of the plan's own
    ``metrics``, the legs' with ``path: legs``, whose time the classic lattice path differs from."""
    body = request_for(paper_terrain, "variable-lateral-l0.4", path=path, compare_classic=True)
    body["objective"] = "time"
    r = await app.client.post("/v1/plans", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    flown, classic = out["metrics"], out["classic"]["metrics"]
    for saving, field in (("length", "length_m"), ("time", "flight_time_s"), ("energy", "distance_energy_j")):
        expected = 100.0 * (classic[field] - flown[field]) / classic[field]
        assert out["classic"]["savings_pct"][saving] == pytest.approx(expected, rel=1e-9, abs=1e-9), saving
    if path == "legs":  # the case this is about: the legs fly faster than the lattice path
        assert flown["flight_time_s"] < out["lattice"]["metrics"]["flight_time_s"]


async def test_a_plan_says_the_wind_it_planned_in_and_flies_the_same_in_it_again(app, paper_terrain):
    """api.md "Plans": ``wind`` is the request's wind as planned, its samples as vectors (a forecast's
    speed and direction converted), its shear as requested; a plan request with it is the same plan."""
    shear = {"law": "power", "alpha": 0.14, "reference_height_m": 10.0}
    body = {
        "terrain_id": paper_terrain,
        "start": {"index": [4, 4, 7]},
        "goal": {"index": [19, 19, 14]},
        "objective": "time",
        "wind": {
            "interpolation": "linear",
            "samples": [{"t_s": 0, "speed_mps": 3, "from_deg": 270}, {"t_s": 20, "vector_mps": [-1, 1, 0]}],
            "shear": shear,
        },
    }
    r = await app.client.post("/v1/plans", json=body)
    assert r.status_code == 200, r.text
    first = r.json()
    assert first["wind"]["interpolation"] == "linear" and first["wind"]["shear"] == shear
    (t0, from_west), (t1, turned) = [(s["t_s"], s["vector_mps"]) for s in first["wind"]["samples"]]
    assert (t0, t1) == (0.0, 20.0) and turned == [-1.0, 1.0, 0.0]
    assert from_west == pytest.approx([3.0, 0.0, 0.0], abs=1e-12)  # from 270°: blowing east
    assert (await app.client.get(f"/v1/plans/{first['plan_id']}")).json()["wind"] == first["wind"]
    again = await app.client.post("/v1/plans", json={**body, "wind": first["wind"]})
    assert again.status_code == 200, again.text
    for field in ("metrics", "waypoints", "legs", "wind"):
        assert again.json()[field] == first[field], field
    calm = await app.client.post("/v1/plans", json={k: v for k, v in body.items() if k != "wind"})
    assert calm.status_code == 200 and calm.json()["wind"] is None


async def test_same_request_same_bytes(app, paper_terrain):
    """model.md: the same request always gives the same path (plan ids differ, nothing else but timing)."""
    body = request_for(paper_terrain, "variable-lateral-l0.4")
    a, b = [(await app.client.post("/v1/plans", json=body)).json() for _ in range(2)]
    for out in (a, b):
        out.pop("plan_id"), out["search"].pop("elapsed_ms"), out["search"].pop("legs_ms")
    assert a == b
