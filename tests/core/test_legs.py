"""Straight legs: the exact traversal against a rational brute force, adversarial grazes, and the
shortened plans against the lattice's objective and free space on random terrains (model.md
"Straight legs")."""

from __future__ import annotations

import itertools
from dataclasses import replace
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from core import Aircraft, NoPath, PlanningError, PlanOptions, VoxelParams, WindSeries, plan, voxelise
from core.legs import segment_clear, segment_voxels
from core.nofly import nofly_mask
from core.planner import legs_objective
from core.power import PROFILES
from core.scenarios import PAPER_VARIABLE_GOAL, PAPER_VARIABLE_START, hilly_heights, paper_terrain
from tests.core.energy_oracle import step_energy
from tests.core.oracle import ground_speed, step_time, wind_at, wind_cost
from tests.core.test_corridor import regions


def touched_by_brute_force(a, b) -> set[tuple[int, int, int]]:
    """Every voxel whose closed box [c - 1/2, c + 1/2]^3 meets the segment a -> b, decided with
    fractions over a box around the segment: the definition, with no traversal."""
    out = set()
    ranges = [range(min(a[k], b[k]) - 1, max(a[k], b[k]) + 2) for k in range(3)]
    for c in itertools.product(*ranges):
        lo, hi, inside = Fraction(0), Fraction(1), True
        for k in range(3):
            d = b[k] - a[k]
            if d == 0:
                inside &= 2 * abs(a[k] - c[k]) <= 1
                continue
            t1, t2 = Fraction(2 * (c[k] - a[k]) - 1, 2 * d), Fraction(2 * (c[k] - a[k]) + 1, 2 * d)
            lo, hi = max(lo, min(t1, t2)), min(hi, max(t1, t2))
        if inside and lo <= hi:
            out.add(c)
    return out


def mask_columns(free: np.ndarray):
    nx, ny, nz = free.shape
    base = np.arange(nx * ny, dtype=np.int64) * nz
    return (
        base,
        np.zeros(nx * ny, np.int32),
        np.full(nx * ny, nz, np.int32),
        free.reshape(-1).astype(np.uint8),
    )


def clear(free: np.ndarray, a, b) -> bool:
    base, lo, count, flat = mask_columns(free)
    return bool(segment_clear(np.array(a), np.array(b), base, lo, count, flat, free.shape[1]))


ZENG = PROFILES["zeng2019_quad"]

point = st.tuples(st.integers(0, 7), st.integers(0, 7), st.integers(0, 5))


@settings(max_examples=300, deadline=None)
@given(point, point)
def test_traversal_is_every_touched_voxel(a, b):
    got = segment_voxels(a, b)
    assert len({tuple(v) for v in got.tolist()}) == len(got)  # each voxel once
    assert {tuple(v) for v in got.tolist()} == touched_by_brute_force(a, b)
    assert a in touched_by_brute_force(a, b) and b in touched_by_brute_force(a, b)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(point, st.integers(0, 7), st.integers(0, 7), st.integers(0, 2**32 - 1))
def test_a_level_segment_touches_and_needs_what_the_definition_says(a, bx, by, seed):
    """A level segment's walk takes its columns without cutting fractions: the same voxels, and the
    same verdict, as the closed boxes the segment meets."""
    b = (bx, by, a[2])
    touched = touched_by_brute_force(a, b)
    assert {tuple(v) for v in segment_voxels(a, b).tolist()} == touched
    assert all(c[2] == a[2] for c in touched)
    free = np.random.default_rng(seed).random((8, 8, 6)) > 0.1
    free[a] = free[b] = True
    assert clear(free, a, b) == all(free[c] for c in touched)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(point, point, st.integers(0, 2**32 - 1))
def test_clear_iff_no_touched_voxel_is_blocked(a, b, seed):
    free = np.random.default_rng(seed).random((8, 8, 6)) > 0.15
    free[a] = free[b] = True
    expected = all(free[c] for c in touched_by_brute_force(a, b))
    assert clear(free, a, b) == expected


@pytest.mark.parametrize(
    "blocked, a, b",
    [
        ((1, 0, 0), (0, 0, 0), (2, 2, 0)),  # the diagonal passes the corner (0.5, 0.5) of voxel (1, 0)
        ((0, 1, 0), (0, 0, 0), (2, 2, 0)),  # ... and of voxel (0, 1)
        ((1, 1, 0), (0, 0, 0), (2, 2, 2)),  # a body diagonal meets (1, 1, 0) at its corner (0.5, 0.5, 0.5)
        ((1, 0, 1), (0, 0, 0), (2, 2, 2)),
        ((1, 1, 0), (0, 0, 0), (3, 1, 0)),  # slope 1/3 touches (1, 1) only at its corner (1.5, 0.5)
        ((1, 1, 1), (0, 0, 0), (3, 1, 2)),  # the same corner, on an edge of a rising leg
    ],
    ids=["corner-x", "corner-y", "corner-3d-a", "corner-3d-b", "third-slope", "third-slope-rising"],
)
def test_grazing_a_blocked_voxel_is_not_clear(blocked, a, b):
    touched = touched_by_brute_force(a, b)
    assert blocked in touched
    free = np.ones((5, 5, 4), dtype=bool)
    free[blocked] = False
    assert not clear(free, a, b)
    free[blocked] = True
    assert clear(free, a, b)


def test_a_thin_ridge_between_two_free_voxels_blocks_the_leg():
    free = np.ones((7, 3, 3), dtype=bool)
    free[3, :, :] = False  # a ridge one voxel thick between x = 2 and x = 4
    assert not clear(free, (2, 1, 1), (4, 1, 1))
    assert not clear(free, (0, 0, 1), (6, 2, 1))
    free[3, 1, 1] = True  # a hole on the axis-aligned line: it touches only its own row of voxels
    assert clear(free, (0, 1, 1), (6, 1, 1))
    assert not clear(free, (0, 0, 1), (6, 1, 1))  # y = x/6 crosses y = 0.5 inside the ridge


def test_legs_never_cross_a_no_fly_volume_corner():
    # A volume over the cells 4-5 x 4-5 (local metres, 10 m cells), up to the top: the straight
    # diagonal from (0, 0) to (11, 11) would cross it, a leg cutting its corner would touch it.
    heights = np.zeros((12, 12))
    params = VoxelParams(z_max_m=60)
    volume = {
        "geometry": {
            "type": "Polygon",
            "coordinates": [[[40, 40], [50, 40], [50, 50], [40, 50], [40, 40]]],
        },
        "crs": "local",
        "floor_m": 0,
        "ref": "amsl",
    }
    terrain = voxelise(heights, params, extra_blocked=nofly_mask(heights, params, [volume]))
    assert not terrain.is_free((5, 5, 3))
    result = plan(
        terrain, (0, 0, 3), (11, 11, 3), None, PlanOptions(objective="distance", neighborhood="full26")
    )
    assert_legs_free(terrain, result)
    assert len(result.legs.points) >= 3  # not the straight diagonal through the volume
    assert result.legs.metrics.length_m < result.metrics.length_m


def assert_legs_free(terrain, result) -> None:
    """Every voxel a shortcut touches is free (by the brute force); a leg that is one of the
    lattice's own runs is what the search flies and is kept as it is (an energy plan's legs may
    be the time plan's, whose runs are of its own lattice path: a run of one move over free voxels)."""
    for a, b in itertools.pairwise(result.legs.points.tolist()):
        if _lattice_run(result, a, b) or _free_run(terrain, a, b):
            continue
        for c in touched_by_brute_force(tuple(a), tuple(b)):
            assert terrain.is_free(c), (a, b, c)


def _free_run(terrain, a, b) -> bool:
    """Whether ``a`` to ``b`` is ``k`` identical lattice moves whose voxels are all free."""
    delta = np.subtract(b, a)
    k = int(np.abs(delta).max())
    if k == 0 or np.any(delta % k != 0):
        return False
    move = delta // k
    return all(terrain.is_free(tuple(int(v) for v in np.add(a, q * move))) for q in range(k + 1))


def _lattice_run(result, a, b) -> bool:
    voxels = result.voxels.tolist()
    if a not in voxels or b not in voxels:
        return False  # a leg's end above the lattice path
    i, j = voxels.index(a), voxels.index(b)
    steps = np.diff(result.voxels[i : j + 1], axis=0)
    return j > i and bool(np.all(steps == steps[0]))


winds = st.lists(
    st.tuples(st.floats(0, 40), st.tuples(*[st.floats(-4, 4)] * 2), st.floats(-1, 1)), min_size=1, max_size=3
)


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    samples=winds,
    objective=st.sampled_from(["time", "distance", "weighted", "energy"]),
    neighborhood=st.sampled_from(["forward17", "full26"]),
    limits=st.sampled_from([(None, None), (2.5, 1.5)]),
)
def test_legs_are_free_and_never_worse_than_the_lattice(seed, samples, objective, neighborhood, limits):
    rng = np.random.default_rng(seed)
    heights = hilly_heights(10, 10, float(rng.uniform(20, 60)), hills=3, seed=seed)
    terrain = voxelise(heights, VoxelParams(z_max_m=90))
    free = np.argwhere(terrain.free)
    a, b = free[rng.integers(len(free))], free[rng.integers(len(free))]
    times = sorted({round(t, 3) for t, _, _ in samples})
    wind = WindSeries.from_samples(
        [(t, (w[0], w[1], wz)) for t, (_, w, wz) in zip(times, samples, strict=False)]
    )
    options = PlanOptions(
        objective=objective,
        lambda1=0.5 if objective == "weighted" else 1.0,
        lambda2=0.5 if objective == "weighted" else 0.0,
        heuristic="admissible",
        neighborhood=neighborhood,
        aircraft=Aircraft(
            mass_kg=ZENG.mass_kg, power=ZENG.power, max_climb_mps=limits[0], max_descent_mps=limits[1]
        ),
    )
    try:
        result = plan(terrain, tuple(a), tuple(b), wind, options)
    except NoPath:
        return
    legs = result.legs
    assert np.array_equal(legs.points[0], a) and np.array_equal(legs.points[-1], b)
    assert_legs_free(terrain, result)
    lattice = legs_objective(terrain.params, result.voxels, wind, options)
    assert legs_objective(terrain.params, legs.points, wind, options) <= lattice * (1 + 1e-12) + 1e-12
    if objective == "time":
        assert legs.metrics.flight_time_s <= result.metrics.flight_time_s * (1 + 1e-12)
    if objective == "distance":
        assert legs.metrics.length_m <= result.metrics.length_m * (1 + 1e-12)
    if objective == "energy":
        assert legs.metrics.energy_wh <= result.metrics.energy_wh * (1 + 1e-12)
        # The objective the legs were chosen by is the energy the plan reports.
        measured_j = legs.metrics.energy_wh * 3600.0
        assert legs_objective(terrain.params, legs.points, wind, options) == pytest.approx(
            measured_j, rel=1e-12
        )
    assert len(legs.points) <= len(result.waypoints)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000))
@example(seed=57)  # the energy lattice path's legs draw 25.5 Wh, the time plan's 23.3 Wh
@example(seed=56)
def test_an_energy_plan_s_legs_never_draw_more_than_the_time_plan_s(seed):
    rng = np.random.default_rng(seed)
    terrain = voxelise(
        hilly_heights(12, 12, float(rng.uniform(20, 60)), hills=3, seed=seed), VoxelParams(z_max_m=90)
    )
    free = np.argwhere(terrain.free)
    a, b = tuple(free[rng.integers(len(free))]), tuple(free[rng.integers(len(free))])
    w = rng.uniform(-5, 5, 2)
    wind = WindSeries.from_samples([(0.0, (w[0], w[1], 0.0)), (20.0, (-w[1], w[0], 0.0))])
    aircraft = Aircraft.of_profile("spraying_hex_40kg")
    options = PlanOptions(objective="energy", aircraft=aircraft, neighborhood="full26")
    try:
        energy = plan(terrain, a, b, wind, options)
        timed = plan(terrain, a, b, wind, replace(options, objective="time"))
    except NoPath:
        return
    assert energy.legs.metrics.energy_wh <= timed.legs.metrics.energy_wh
    # ... and never above its own lattice path, as measured on the points it reports
    assert energy.legs.metrics.energy_wh <= energy.metrics.energy_wh * (1 + 1e-12)
    assert legs_objective(terrain.params, energy.legs.points, wind, options) == pytest.approx(
        energy.legs.metrics.energy_wh * 3600.0, rel=1e-12
    )
    assert_legs_free(terrain, energy)


def test_a_leg_time_is_the_wind_triangle_across_wind_changes():
    terrain = voxelise(paper_terrain(), VoxelParams())
    samples = [(0.0, (1.0, 1.0, 1.0)), (20.0, (-1.0, 1.0, 0.0))]
    result = plan(terrain, PAPER_VARIABLE_START, PAPER_VARIABLE_GOAL, WindSeries.from_samples(samples))
    legs = result.legs
    t = 0.0
    for n, (a, b) in enumerate(itertools.pairwise(legs.points.tolist())):
        delta = [(b[0] - a[0]) * 10.0, (b[1] - a[1]) * 10.0, (b[2] - a[2]) * 10.0]
        t += step_time(samples, t, delta, 6.0, "wind_triangle")  # the oracle's own integration
        assert legs.arrival_s[n + 1] == pytest.approx(t, rel=1e-12)
    assert len(legs.points) < len(result.waypoints)
    assert legs.metrics.length_m < result.metrics.length_m


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), samples=winds, objective=st.sampled_from(["time", "weighted"]))
def test_a_plan_s_legs_measure_and_waypoints_are_the_oracle_s(seed, samples, objective):
    """Every figure of the legs in one wind everywhere, flown leg by leg by the oracle: arrival,
    Eq. 8's wind cost (a leg's steps each in the wind at its start), energy, track, and each
    waypoint's wind and the ground speed leaving it."""
    rng = np.random.default_rng(seed)
    terrain = voxelise(
        hilly_heights(12, 12, float(rng.uniform(20, 60)), hills=3, seed=seed),
        VoxelParams(dz_m=5.0, z_max_m=90),
    )
    free = np.argwhere(terrain.free)
    a, b = tuple(free[rng.integers(len(free))]), tuple(free[rng.integers(len(free))])
    times = sorted({round(t, 3) for t, _, _ in samples})
    flown = [(t, (w[0], w[1], wz)) for t, (_, w, wz) in zip(times, samples, strict=False)]
    zeng = PROFILES["zeng2019_quad"]
    aircraft = Aircraft(airspeed_mps=8.0, mass_kg=zeng.mass_kg, power=zeng.power)
    try:
        result = plan(
            terrain, a, b, WindSeries.from_samples(flown), PlanOptions(objective=objective, aircraft=aircraft)
        )
    except NoPath:
        return
    legs = result.legs
    t = energy_j = cost = length = climb = descent = 0.0
    for n, (p, q) in enumerate(itertools.pairwise(legs.points.tolist())):
        delta = np.subtract(q, p) * (10.0, 10.0, 5.0)
        at_start = wind_at(flown, t)
        # no sample time within rounding of a leg's start or end, where the oracle's lookup is ambiguous
        assume(all(abs(t - ts) > 1e-6 for ts, _ in flown[1:]))
        waypoint = legs.waypoints[n]
        assert waypoint.index == tuple(p) and waypoint.t_s == pytest.approx(t, rel=1e-12, abs=1e-12)
        assert waypoint.wind_mps == pytest.approx(at_start, abs=1e-12)
        u = delta / np.linalg.norm(delta)
        assert waypoint.ground_speed_mps == pytest.approx(
            ground_speed(at_start, u, 8.0, "wind_triangle"), rel=1e-12
        )
        assert waypoint.energy_wh == pytest.approx(energy_j / 3600.0, rel=1e-12, abs=1e-12)
        steps = int(np.abs(np.subtract(q, p)).max())
        for s in range(steps):
            start = t + step_time(flown, t, delta * s / steps, 8.0, "wind_triangle") if s else t
            assume(all(abs(start - ts) > 1e-6 for ts, _ in flown[1:]))
            cost += wind_cost(wind_at(flown, start), delta)
        e, dt = step_energy(flown, t, tuple(delta), 8.0, zeng.power.power_w(8.0), zeng.mass_kg)
        assert legs.leg_energy_wh[n] == pytest.approx(e / 3600.0, rel=1e-9)
        energy_j, t = energy_j + e, t + dt
        assert legs.arrival_s[n + 1] == pytest.approx(t, rel=1e-12)
        length += float(np.linalg.norm(delta))
        climb, descent = climb + max(delta[2], 0.0), descent + max(-delta[2], 0.0)
    assume(all(abs(t - ts) > 1e-6 for ts, _ in flown[1:]))
    goal = legs.waypoints[-1]
    assert (
        goal.index == b
        and goal.ground_speed_mps is None
        and goal.wind_mps == pytest.approx(wind_at(flown, t))
    )
    m = legs.metrics
    assert m.flight_time_s == pytest.approx(t, rel=1e-12)
    assert m.wind_cost == pytest.approx(cost, rel=1e-9, abs=1e-9)
    assert m.energy_wh == pytest.approx(energy_j / 3600.0, rel=1e-9)
    assert (m.length_m, m.climb_m, m.descent_m) == pytest.approx((length, climb, descent), rel=1e-12)


def test_climb_limits_slow_a_climb_and_forbid_what_cannot_be_flown():
    terrain = voxelise(np.zeros((6, 6)), VoxelParams(z_max_m=200))
    options = PlanOptions(objective="time", neighborhood="full26")
    free_climb = plan(terrain, (0, 0, 2), (0, 0, 12), None, options)
    assert free_climb.metrics.flight_time_s == pytest.approx(100.0 / 6.0)
    limited = replace(options, aircraft=Aircraft(max_climb_mps=2.5, max_descent_mps=1.5))
    assert plan(terrain, (0, 0, 2), (0, 0, 12), None, limited).metrics.flight_time_s == pytest.approx(40.0)
    assert plan(terrain, (0, 0, 12), (0, 0, 2), None, limited).metrics.flight_time_s == pytest.approx(
        100 / 1.5
    )
    # A 5 m/s downdraught carries the UAV down faster than 1.5 m/s whatever it does (airspeed 3 m/s:
    # the slowest descent it can hold is 2 m/s): no vertical descent can be flown.
    down = WindSeries.constant((0.0, 0.0, -5.0))
    slow = replace(limited, aircraft=Aircraft(airspeed_mps=3.0, max_climb_mps=2.5, max_descent_mps=1.5))
    with pytest.raises(NoPath):
        plan(terrain, (0, 0, 12), (0, 0, 2), down, replace(slow, neighborhood="full26"))


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(case=regions(), objective=st.sampled_from(["time", "distance"]))
def test_a_region_plan_s_legs_are_free_in_the_region_and_never_worse(case, objective):
    region, start, goal = case
    wind = WindSeries.constant((2.0, -1.0, 0.0))
    options = PlanOptions(objective=objective, neighborhood="full26")
    try:
        got, _ = region.plan(start, goal, wind, options)
    except PlanningError:
        return
    whole = voxelise(region.heights, region.params)
    assert np.array_equal(got.legs.points[0], start) and np.array_equal(got.legs.points[-1], goal)
    assert_legs_free(whole, got)
    lattice = legs_objective(whole.params, got.voxels, wind, options)
    assert legs_objective(whole.params, got.legs.points, wind, options) <= lattice * (1 + 1e-12)
    assert [w.index for w in got.legs.waypoints] == [tuple(p) for p in got.legs.points.tolist()]


@settings(max_examples=200, deadline=None)
@given(
    delta=st.tuples(st.integers(-2, 2), st.integers(-2, 2), st.integers(-3, 3)).filter(any),
    wind=st.tuples(*[st.floats(-5, 5)] * 3),
    airspeed=st.floats(3, 15),
)
def test_no_limited_step_beats_the_vertical_time_bound(delta, wind, airspeed):
    from core.flight import WIND_TRIANGLE, limited_speed, vertical_time_bound

    d = np.array(delta, dtype=float) * (10.0, 10.0, 10.0)
    length = float(np.linalg.norm(d))
    u = d / length
    v = limited_speed(*wind, *u, airspeed, WIND_TRIANGLE, 2.5, 1.5)
    if v > 0:
        assert length / v >= vertical_time_bound(d[2], 2.5, 1.5) * (1 - 1e-12)
        assert abs(v * u[2]) <= (2.5 if u[2] > 0 else 1.5) * (1 + 1e-12) or u[2] == 0


@settings(max_examples=200, deadline=None)
@given(
    steps=st.tuples(st.integers(-40, 40), st.integers(-40, 40), st.integers(-6, 6)).filter(any),
    changes=st.lists(st.floats(1.0, 400.0), min_size=0, max_size=4, unique=True),
    winds=st.lists(st.tuples(*[st.floats(-4, 4)] * 3), min_size=5, max_size=5),
    t0=st.floats(0.0, 300.0),
    scaled=st.booleans(),
)
def test_a_leg_s_wind_cost_is_its_steps_each_in_the_wind_at_its_start(steps, changes, winds, t0, scaled):
    from core.flight import WIND_TRIANGLE, leg_time
    from core.legs import leg_wind_cost
    from core.windfield import NO_FIELD

    samples = [(0.0, winds[0])] + [(t, w) for t, w in zip(sorted(changes), winds[1:], strict=False)]
    seg_start, seg_wind = WindSeries.from_samples(samples).segments()
    delta = np.array(steps, dtype=float) * (10.0, 10.0, 10.0)
    speeds = np.zeros(len(seg_start))
    flown = (8.0, WIND_TRIANGLE, np.inf, np.inf, 1.0, NO_FIELD, 0, 0, 0)  # no climb limits, no field
    duration = leg_time(seg_start, seg_wind, speeds, *delta, t0, *flown)
    assert duration < np.inf
    n = max(abs(v) for v in steps)
    per_metre_j = 106.0 if scaled else 0.0
    expected = 0.0
    for q in range(n):  # the oracle: each step's start time integrated anew, its wind looked up
        start = t0 + step_time(samples, t0, delta * q / n, 8.0, "wind_triangle") if q else t0
        assume(all(abs(start - t) > 1e-6 for t, _ in samples[1:]))  # not on a change, to rounding
        term = wind_cost(wind_at(samples, start), delta)
        expected += term * per_metre_j * np.linalg.norm(delta) / n if scaled else term
    got = leg_wind_cost(seg_start, seg_wind, speeds, *steps, 10.0, 10.0, t0, per_metre_j)
    assert got == pytest.approx(expected, rel=1e-9, abs=1e-9)


coordinate = st.tuples(st.integers(0, 30), st.integers(0, 30), st.integers(0, 12))


@settings(max_examples=400, deadline=None)
@given(
    start=coordinate,
    goal=coordinate,
    through=st.lists(coordinate, max_size=2),
    samples=winds,
    objective=st.sampled_from(["time", "distance", "weighted", "energy"]),
    flight_model=st.sampled_from(["wind_triangle", "paper"]),
    limits=st.sampled_from([(None, None), (2.5, 1.5)]),
)
# calm air, a level leg: the floor is the leg's own objective (a floor 5 % higher fails here)
@example((0, 0, 3), (20, 7, 3), [], [(0.0, (0.0, 0.0), 0.0)], "time", "wind_triangle", (None, None))
@example((0, 0, 3), (20, 7, 3), [], [(0.0, (0.0, 0.0), 0.0)], "weighted", "wind_triangle", (None, None))
@example((0, 0, 3), (20, 7, 9), [], [(0.0, (0.0, 0.0), 0.0)], "distance", "paper", (None, None))
def test_the_cost_to_go_floor_is_at_most_the_objective_of_any_legs(
    start, goal, through, samples, objective, flight_model, limits
):
    from core.legs import cost_to_go_floor, path_objective
    from core.planner import leg_model

    points = np.array([start, *through, goal], dtype=np.int64)
    assume(np.all(np.any(np.diff(points, axis=0) != 0, axis=1)))  # no leg of zero length
    times = sorted({round(t, 3) for t, _, _ in samples})
    wind = WindSeries.from_samples(
        [(t, (w[0], w[1], wz)) for t, (_, w, wz) in zip(times, samples, strict=False)]
    )
    options = PlanOptions(
        objective=objective,
        lambda1=0.5 if objective == "weighted" and len(through) == 1 else 1.0,
        lambda2=0.5 if objective == "weighted" and len(through) == 1 else 0.0,
        flight_model=flight_model,
        aircraft=Aircraft(
            mass_kg=ZENG.mass_kg, power=ZENG.power, max_climb_mps=limits[0], max_descent_mps=limits[1]
        ),
    )
    model = leg_model(VoxelParams(cell_m=10.0, dz_m=5.0), wind, options)
    floor = cost_to_go_floor(model, points[0], points[-1])
    assert floor <= path_objective(points, model) * (1 + 1e-12) + 1e-12


def _open_columns(nx=14, ny=14, nz=3):
    terrain = voxelise(np.full((ny, nx), -50.0), VoxelParams(cell_m=10.0, dz_m=10.0, z_max_m=(nz - 1) * 10.0))
    base, lo, count = terrain.stored_columns()
    return terrain, (base, lo, count, terrain.stored_free(), terrain.shape[1])


def test_two_turning_points_merge_on_a_leg_s_extension():
    from core.planner import _merged_corners as merged_corners
    from core.planner import leg_model

    terrain, columns = _open_columns()
    model = leg_model(
        terrain.params, WindSeries.from_samples([(0.0, (0.0, 0.0, 0.0))]), PlanOptions(objective="distance")
    )
    ends = np.array([[0, 0, 1], [0, 5, 1], [5, 9, 1], [9, 13, 1]], dtype=np.int64)
    # open air: the voxel of the ray beyond (0, 5) nearest to it sees the far end
    assert merged_corners(ends, columns, model, np.inf).tolist() == [[0, 0, 1], [0, 6, 1], [9, 13, 1]]
    # a bound below every merge keeps the legs
    assert merged_corners(ends, columns, model, 0.0).tolist() == ends.tolist()
    # a ray that reaches the far end: one leg for the three
    straight = np.array([[0, 0, 1], [2, 2, 1], [3, 6, 1], [8, 8, 1]], dtype=np.int64)
    assert merged_corners(straight, columns, model, np.inf).tolist() == [[0, 0, 1], [8, 8, 1]]


def test_a_merged_leg_never_crosses_a_blocked_voxel():
    """Behind a pillar the merge takes the first voxel of the rays, in the documented order, whose leg
    to the far end is clear (the rule replayed in plain Python), and every leg it leaves is clear."""
    from core.planner import _merged_corners as merged_corners
    from core.planner import leg_model

    heights = np.full((14, 14), -50.0)
    heights[8:10, 0:3] = 100.0  # a block across the first leg's ray and the far leg's sight line
    terrain = voxelise(heights, VoxelParams(cell_m=10.0, dz_m=10.0, z_max_m=20.0, clearance_m=0.0))
    base, lo, count = terrain.stored_columns()
    columns = (base, lo, count, terrain.stored_free(), terrain.shape[1])
    calm = WindSeries.from_samples([(0.0, (0.0, 0.0, 0.0))])
    model = leg_model(terrain.params, calm, PlanOptions(objective="distance"))
    a, w1, w2, b = (np.array(v) for v in ([0, 0, 1], [0, 5, 1], [6, 7, 1], [9, 13, 1]))
    expected = None
    for origin, through, target in ((a, w1, b), (b, w2, a)):
        step = (through - origin) // np.gcd.reduce(through - origin)
        x = through
        for _ in range(64):
            x = x + step
            if not (0 <= x[0] < 14 and 0 <= x[1] < 14) or not terrain.is_free(tuple(int(v) for v in x)):
                break
            if not segment_clear(origin, x, *columns):
                break
            if segment_clear(x, target, *columns):
                expected = x
                break
        if expected is not None:
            break
    got = merged_corners(np.array([a, w1, w2, b], dtype=np.int64), columns, model, np.inf)
    assert expected is not None and got.tolist() == [a.tolist(), expected.tolist(), b.tolist()]
    for p, q in itertools.pairwise(got):
        assert segment_clear(p, q, *columns)
