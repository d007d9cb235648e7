"""The rotary-wing power model, step energies, the battery check and the choice of airspeed
(model.md "Energy and battery", "The best airspeed")."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core import Aircraft, PlanOptions, VoxelParams, WindSeries, plan, voxelise
from core.flight import WIND_TRIANGLE, segment_at
from core.planner import step_energies_j
from core.power import PROFILES, PowerCurve, RotaryWing, battery_check, path_energy_j
from core.scenarios import PAPER_VARIABLE_GOAL, PAPER_VARIABLE_START, hilly_heights, paper_terrain
from tests.core.energy_oracle import least_energy, step_energy, zeng_power_w

ZENG = PROFILES["zeng2019_quad"]


def test_rotor_formulas_give_zeng_et_al_s_published_parameters():
    # Their Table I: W = 20 N, rho = 1.225, A = 0.503 m^2, U_tip = 120 m/s, s = 0.05, delta = 0.012,
    # k = 0.1 give P0 = 79.86 W, Pi = 88.63 W and v0 = 4.03 m/s.
    derived = RotaryWing.from_rotor(20.0 / 9.80665, 0.503, 120.0)
    assert derived.blade_profile_w == pytest.approx(79.86, abs=0.01)
    assert derived.induced_w == pytest.approx(88.63, abs=0.01)
    assert derived.induced_velocity_mps == pytest.approx(4.03, abs=0.005)


@pytest.mark.parametrize("name", sorted(PROFILES))
@pytest.mark.parametrize("v", [0.0, 3.0, 10.0, 18.0, 30.0])
def test_level_power_is_the_printed_formula(name, v):
    r = PROFILES[name].power.rotary
    expected = zeng_power_w(
        v,
        r.blade_profile_w,
        r.induced_w,
        r.tip_speed_mps,
        r.induced_velocity_mps,
        r.fuselage_drag_ratio,
        r.air_density_kg_m3,
        r.rotor_solidity,
        r.rotor_area_m2,
    )
    assert PROFILES[name].power.power_w(v) == pytest.approx(expected, rel=1e-9)


def test_hover_power_is_p0_plus_pi():
    assert ZENG.power.power_w(0.0) == pytest.approx(79.86 + 88.63)


def test_a_measured_table_interpolates_and_refuses_airspeeds_outside_it():
    table = PowerCurve(table=((0.0, 200.0), (10.0, 150.0), (20.0, 250.0)))
    assert table.power_w(5.0) == pytest.approx(175.0) and table.power_w(15.0) == pytest.approx(200.0)
    from core import InvalidRequest

    aircraft = Aircraft(airspeed_mps=25.0, mass_kg=2.0, power=table)
    with pytest.raises(InvalidRequest):
        PlanOptions(aircraft=aircraft).validate()


@settings(max_examples=200, deadline=None)
@given(
    table=st.lists(
        st.tuples(st.floats(0, 40), st.floats(10, 3000)), min_size=2, max_size=10, unique_by=lambda r: r[0]
    ),
    at=st.lists(st.floats(-5, 45), min_size=1, max_size=10),
)
def test_a_measured_table_s_power_is_numpy_s_interpolation(table, at):
    rows = sorted(table)
    curve = PowerCurve(table=tuple(rows))
    xs, ys = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
    for v in at + list(xs):  # between the rows, outside them and on them
        assert curve.power_w(v) == np.interp(v, xs, ys)


winds = st.lists(st.tuples(st.floats(0.5, 30), st.tuples(*[st.floats(-3, 3)] * 3)), min_size=0, max_size=3)


@settings(max_examples=150, deadline=None)
@given(
    delta=st.tuples(st.integers(-3, 3), st.integers(-3, 3), st.integers(-3, 3)).filter(any),
    t0=st.floats(0, 40),
    first=st.tuples(*[st.floats(-3, 3)] * 3),
    later=winds,
)
def test_step_energy_matches_the_oracle_across_wind_changes(delta, t0, first, later):
    samples = [(0.0, first)] + sorted({round(t, 3): w for t, w in later}.items())
    wind = WindSeries.from_samples(samples)
    seg_start, seg_wind = wind.segments()
    d = np.array([[delta[0] * 10.0, delta[1] * 10.0, delta[2] * 10.0]])
    kind, rotary, tv, tw = ZENG.power.arrays()
    got = path_energy_j(
        seg_start,
        seg_wind,
        d,
        np.array([t0, 0.0]),
        6.0,
        WIND_TRIANGLE,
        math.inf,
        math.inf,
        kind,
        rotary,
        tv,
        tw,
        2.0,
    )[0]
    expected, _ = step_energy(samples, t0, tuple(d[0]), 6.0, ZENG.power.power_w(6.0), 2.0)
    assert segment_at(seg_start, t0) >= 0
    if expected == math.inf:
        assert got == math.inf
    else:
        assert got == pytest.approx(expected, rel=1e-9)


def test_energy_oracle_is_dijkstra_in_a_constant_wind():
    heights = hilly_heights(8, 8, 40.0, hills=3, seed=5)
    terrain = voxelise(heights, VoxelParams(z_max_m=80))
    free = terrain.free.astype(bool)
    samples = [(0.0, (2.0, -1.0, 0.5))]
    power = ZENG.power.power_w(6.0)
    graph = nx.DiGraph()
    for n in map(tuple, np.argwhere(free)):
        for d in [
            (a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1) if (a, b, c) != (0, 0, 0)
        ]:
            m = (n[0] + d[0], n[1] + d[1], n[2] + d[2])
            if all(0 <= m[k] < free.shape[k] for k in range(3)) and free[m]:
                e, _ = step_energy(samples, 0.0, (d[0] * 10.0, d[1] * 10.0, d[2] * 10.0), 6.0, power, 2.0)
                if e < math.inf:
                    graph.add_edge(n, m, weight=e)
    cells = [tuple(c) for c in np.argwhere(free)]
    rng = np.random.default_rng(1)
    for _ in range(5):
        a, b = cells[rng.integers(len(cells))], cells[rng.integers(len(cells))]
        expected = nx.dijkstra_path_length(graph, a, b)
        got, _ = least_energy(free, a, b, samples, 6.0, power, 2.0)
        assert got == pytest.approx(expected, rel=1e-12)


def test_the_plan_energy_is_the_oracle_s_along_its_path():
    terrain = voxelise(paper_terrain(), VoxelParams())
    samples = [(0.0, (1.0, 1.0, 1.0)), (20.0, (-1.0, 1.0, 0.0))]
    aircraft = Aircraft(airspeed_mps=8.0, mass_kg=ZENG.mass_kg, power=ZENG.power)
    result = plan(
        terrain,
        PAPER_VARIABLE_START,
        PAPER_VARIABLE_GOAL,
        WindSeries.from_samples(samples),
        PlanOptions(objective="time", aircraft=aircraft),
    )
    for points, metrics in ((result.voxels, result.metrics), (result.legs.points, result.legs.metrics)):
        t = total = 0.0
        for a, b in zip(points[:-1], points[1:], strict=True):
            e, dt = step_energy(samples, t, tuple((b - a) * 10.0), 8.0, ZENG.power.power_w(8.0), ZENG.mass_kg)
            total, t = total + e, t + dt
        assert metrics.energy_wh == pytest.approx(total / 3600.0, rel=1e-9)
    assert result.legs.leg_energy_wh.sum() == pytest.approx(result.legs.metrics.energy_wh, rel=1e-12)
    assert result.waypoints[-1].energy_wh == pytest.approx(result.metrics.energy_wh, rel=1e-12)
    assert (
        step_energies_j(np.zeros((0, 3)), np.zeros(1), WindSeries.constant(), Aircraft(), "wind_triangle")
        is None
    )


def test_battery_margin_in_wh_and_minutes_of_hover():
    check = battery_check(energy_wh=30.0, battery_wh=100.0, reserve_pct=20.0, hover_w=120.0)
    assert check.feasible and check.usable_wh == 80.0 and check.margin_wh == 50.0
    assert check.margin_hover_min == pytest.approx(25.0)  # 50 Wh at 120 W
    assert not battery_check(90.0, 100.0, 20.0, 120.0).feasible


@pytest.mark.parametrize("select", ["energy", "time"])
def test_the_airspeed_chosen_is_the_best_of_the_single_plans(select):
    terrain = voxelise(paper_terrain(), VoxelParams())
    wind = WindSeries.from_samples([(0.0, (-4.0, -3.0, 0.0)), (25.0, (-2.0, -4.0, 0.0))])
    speeds = (6.0, 8.0, 10.0, 12.0, 14.0)
    base = Aircraft(mass_kg=ZENG.mass_kg, power=ZENG.power, airspeed_select=select)
    singles = {}
    for v in speeds:
        one = plan(
            terrain,
            PAPER_VARIABLE_START,
            PAPER_VARIABLE_GOAL,
            wind,
            PlanOptions(
                objective="time", aircraft=Aircraft(airspeed_mps=v, mass_kg=ZENG.mass_kg, power=ZENG.power)
            ),
        )
        singles[v] = one.legs.metrics.energy_wh if select == "energy" else one.legs.metrics.flight_time_s
    chosen = plan(
        terrain,
        PAPER_VARIABLE_START,
        PAPER_VARIABLE_GOAL,
        wind,
        PlanOptions(objective="time", aircraft=Aircraft(**{**base.__dict__, "airspeed_choices_mps": speeds})),
    )
    assert chosen.options.aircraft.airspeed_mps == min(singles, key=singles.get)
    assert [r.airspeed_mps for r in chosen.airspeeds] == list(speeds)
    for row in chosen.airspeeds:
        value = row.metrics.energy_wh if select == "energy" else row.metrics.flight_time_s
        assert value == singles[row.airspeed_mps]


@settings(max_examples=60, deadline=None)
@given(first=st.tuples(*[st.floats(-4, 4)] * 3), later=winds, t0=st.floats(0, 30))
def test_the_kernel_s_step_energy_from_the_tables_is_the_path_energy(first, later, t0):
    from core.flight import speed_table
    from core.neighborhoods import build_moves
    from core.power import power_table, step_energy_j

    samples = [(0.0, first)] + sorted({round(t, 3): w for t, w in later}.items())
    seg_start, seg_wind = WindSeries.from_samples(samples).segments()
    moves = build_moves("full26", (0, 0, 0), (5, 5, 5), 10.0, 10.0, 106.0, 340.0)
    speeds = speed_table(seg_wind, moves.unit, 6.0, WIND_TRIANGLE, 2.5, 1.5)
    powers = power_table(seg_wind, moves.unit, speeds, 6.0, WIND_TRIANGLE, ZENG.power)
    kind, rotary, tv, tw = ZENG.power.arrays()
    segment = segment_at(seg_start, t0)
    for m in range(len(moves.delta)):
        climb = float(moves.delta[m, 2] * 10.0)
        got = step_energy_j(seg_start, speeds[m], powers[m], segment, t0, moves.length_m[m], climb, 2.0)
        step = (moves.delta[m] * 10.0).astype(float)[None, :]
        expected = path_energy_j(
            seg_start,
            seg_wind,
            step,
            np.array([t0, 0.0]),
            6.0,
            WIND_TRIANGLE,
            2.5,
            1.5,
            kind,
            rotary,
            tv,
            tw,
            2.0,
        )[0]
        assert got == expected  # the same arithmetic, to the bit


def test_least_power_bounds_the_curve_from_below():
    from core.power import least_power_w

    floor = least_power_w(ZENG.power, 12.0)
    assert all(ZENG.power.power_w(v) >= floor for v in np.linspace(0, 12, 241))
    assert floor == pytest.approx(min(ZENG.power.power_w(v) for v in np.linspace(0, 12, 12001)), rel=1e-6)
