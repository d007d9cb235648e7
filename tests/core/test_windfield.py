"""Wind that varies with height and place (model.md "Wind"): the profile's scale and a gridded field's
interpolation by hand, the time-optimal and the least-energy search and their heuristics against
independent Dijkstras (field_oracle.py, energy_oracle.py), the straight legs' rule, and what a
sheared wind does to the altitude of the time-optimal plan."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from core import (
    Aircraft,
    HeightProfile,
    InvalidRequest,
    InvalidWind,
    NoPath,
    PlanOptions,
    VoxelParams,
    WindGrid,
    WindSeries,
    kernel,
    place_on_terrain_frame,
    plan,
    voxelise,
)
from core.flight import FLIGHT_MODELS, RELAXED_SPEED_SLACK, relaxed_speed_table, speed_table
from core.planner import legs_objective, measure_legs, path_metrics, prepare_search
from core.power import PROFILES
from core.windfield import field_wind
from tests.core import energy_oracle, field_oracle, oracle
from tests.core.test_optimality import terrains

CELL, DZ = 10.0, 10.0
AIRSPEED = 6.0
RTOL = 1e-9

#: Components within 2 m/s: |W| <= 3.5 m/s, at most 1.7 times that at any height drawn here, so
#: every step stays feasible at every time (FIFO, model.md "When it is exact").
gentle = st.tuples(*[st.floats(-2.0, 2.0, allow_nan=False).map(lambda v: round(v, 3))] * 3)


@st.composite
def gentle_winds(draw):
    times = sorted(set(draw(st.lists(st.floats(0.5, 40.0).map(lambda v: round(v, 2)), max_size=2))))
    return [(0.0, draw(gentle))] + [(t, draw(gentle)) for t in times]


profiles = st.one_of(
    st.builds(
        lambda a, r: ("power", a, r),
        st.floats(0.0, 0.3).map(lambda v: round(v, 3)),
        st.sampled_from([5.0, 10.0, 20.0]),
    ),
    st.builds(
        lambda z, r: ("log", z, r),
        st.sampled_from([0.01, 0.03, 0.1, 0.3]),
        st.sampled_from([5.0, 10.0, 20.0]),
    ),
)


def _profile(law, parameter, ref):
    if law == "power":
        return HeightProfile("power", alpha=parameter, ref_height_m=ref)
    return HeightProfile("log", z0_m=parameter, ref_height_m=ref)


def test_profile_scale_is_the_law_held_at_one_metre():
    power = HeightProfile("power", alpha=0.2, ref_height_m=10.0)
    assert power.scale(10.0) == 1.0
    assert power.scale(40.0) == pytest.approx(4.0**0.2, rel=1e-15)
    assert power.scale(0.2) == power.scale(1.0) == pytest.approx(0.1**0.2, rel=1e-15)
    log = HeightProfile("log", z0_m=0.03, ref_height_m=10.0)
    assert log.scale(50.0) == pytest.approx(math.log(50.0 / 0.03) / math.log(10.0 / 0.03), rel=1e-15)
    assert log.scale(-5.0) == log.scale(1.0) > 0.0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"law": "cubic"},
        {"alpha": -0.1},
        {"alpha": 1.5},
        {"law": "log", "z0_m": 0.0},
        {"law": "log", "z0_m": 2.0},
    ],
)
def test_profile_out_of_range_is_refused(kwargs):
    with pytest.raises(InvalidWind):
        HeightProfile(**kwargs)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(case=terrains(), samples=gentle_winds(), profile=profiles, full=st.booleans())
def test_time_objective_equals_the_field_oracle(case, samples, profile, full):
    terrain, start, goal = case
    neighborhood = "full26" if full else "forward17"
    wind = WindSeries.from_samples(samples).with_profile(_profile(*profile))
    options = PlanOptions(objective="time", neighborhood=neighborhood)
    expected = field_oracle.dijkstra_time(
        terrain.free.astype(bool),
        terrain.heights_m,
        start,
        goal,
        samples,
        profile,
        moves=oracle.moves(neighborhood, start, goal),
    )
    try:
        result = plan(terrain, start, goal, wind, options)
    except NoPath:
        assert expected is None
        return
    assert expected is not None
    assert result.metrics.flight_time_s == pytest.approx(expected, rel=RTOL, abs=1e-9)
    # The metrics fly the returned path by the same rule as the oracle.
    own = field_oracle.path_time(result.voxels, terrain.heights_m, samples, profile)
    assert result.metrics.flight_time_s == pytest.approx(own, rel=RTOL, abs=1e-9)
    # The straight legs: never worse than the lattice, and measured as they were chosen.
    legs = result.legs
    assert legs.metrics.flight_time_s <= result.metrics.flight_time_s * (1 + 1e-12) + 1e-12
    chosen = legs_objective(terrain.params, legs.points, wind, options, terrain.heights_m)
    assert legs.metrics.flight_time_s == pytest.approx(chosen, rel=1e-12)


def _bound(terrain, start, goal, wind, options, bound="lattice"):
    prep = prepare_search(terrain, start, goal, wind, options, bound=bound)
    cost, tables = prep.cost, prep.wind_tables

    def h(node, t):
        e = np.subtract(goal, node)
        return kernel._heuristic(
            cost.heuristic,
            int(e[0]),
            int(e[1]),
            int(e[2]),
            float(t),
            cost.params,
            tables.seg_start_s,
            tables.heuristic_wind,
            cost.strong_wind,
            cost.free_kind,
            cost.lattice,
        )

    return h, prep


def _violations(terrain, start, goal, samples, profile, factor=1.0):
    """Steps between free voxels where ``factor*h(n, t) > step time + factor*h(n', t')``, and
    voxels where ``factor*h`` at t = 0 exceeds the oracle's least time to the goal."""
    wind = WindSeries.from_samples(samples).with_profile(_profile(*profile))
    options = PlanOptions(objective="time", neighborhood="full26")
    h, prep = _bound(terrain, start, goal, wind, options)
    free = terrain.free.astype(bool)
    nx, ny, nz = free.shape
    law, parameter, ref = profile
    inconsistent = inadmissible = 0
    for node in map(tuple, np.argwhere(free)):
        step_wind = field_oracle.scaled(
            samples, field_oracle.voxel_factor(terrain.heights_m, DZ, law, parameter, ref, node)
        )
        for t in (0.0, 5.0, 19.0):
            here = factor * h(node, t)
            for d in map(tuple, prep.moves.delta):
                nb = (node[0] + d[0], node[1] + d[1], node[2] + d[2])
                if not (0 <= nb[0] < nx and 0 <= nb[1] < ny and 0 <= nb[2] < nz) or not free[nb]:
                    continue
                dt = oracle.step_time(
                    step_wind, t, (d[0] * CELL, d[1] * CELL, d[2] * DZ), AIRSPEED, "wind_triangle"
                )
                if math.isinf(dt):
                    continue
                if here > dt + factor * h(nb, t + dt) + RTOL * max(1.0, here):
                    inconsistent += 1
        best = field_oracle.dijkstra_time(
            free, terrain.heights_m, node, goal, samples, profile, moves=oracle.moves("full26", node, goal)
        )
        if best is not None and factor * h(node, 0.0) > best * (1 + RTOL) + 1e-12:
            inadmissible += 1
    return inconsistent, inadmissible


@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(case=terrains(), samples=gentle_winds(), profile=profiles)
def test_heuristic_is_admissible_and_consistent_in_a_profile(case, samples, profile):
    terrain, start, goal = case
    assume(terrain.free.sum() <= 120)
    assert _violations(terrain, start, goal, samples, profile) == (0, 0)


def _open_terrain():
    heights = np.zeros((3, 12))
    heights[:, 6:] = 20.0  # a step in the ground: the same altitude is lower above the ridge
    return voxelise(heights, VoxelParams(cell_m=CELL, dz_m=DZ, z_max_m=60.0, clearance_m=0.0))


def test_heuristic_checks_catch_a_bound_five_per_cent_too_high():
    terrain = _open_terrain()
    samples = [(0.0, (0.3, 0.0, 0.0)), (10.0, (0.2, 0.1, 0.0))]
    profile = ("power", 0.1, 10.0)
    wind = WindSeries.from_samples(samples).with_profile(_profile(*profile))
    prep = prepare_search(terrain, (0, 1, 3), (11, 1, 4), wind, PlanOptions(objective="time"))
    assert prep.cost.heuristic == kernel.H_LATTICE_TIME  # the relaxed aircraft's lattice time bound
    assert _violations(terrain, (0, 1, 3), (11, 1, 4), samples, profile) == (0, 0)
    inconsistent, inadmissible = _violations(terrain, (0, 1, 3), (11, 1, 4), samples, profile, factor=1.05)
    assert inconsistent > 0 and inadmissible > 0


def _mean_level(wind, level):
    """The mean level of the time-optimal lattice path across a flat 60-cell field at ``level``."""
    terrain = voxelise(np.zeros((3, 60)), VoxelParams(cell_m=CELL, dz_m=DZ, z_max_m=100.0, clearance_m=10.0))
    result = plan(terrain, (0, 1, level), (59, 1, level), wind, PlanOptions(objective="time"))
    expected = field_oracle.path_time(
        result.voxels,
        terrain.heights_m,
        [(0.0, tuple(wind.vectors_mps[0]))],
        (("power", wind.profile.alpha, wind.profile.ref_height_m) if wind.profile else ("power", 0.0, 10.0)),
    )
    assert result.metrics.flight_time_s == pytest.approx(expected, rel=RTOL)
    return float(result.voxels[:, 2].mean()), result


@pytest.mark.parametrize("toward", [-1.0, 1.0], ids=["headwind", "tailwind"])
def test_a_sheared_wind_moves_the_time_optimal_plan_down_or_up(toward):
    uniform = WindSeries.constant((toward * 3.0, 0.0, 0.0))
    sheared = uniform.with_profile(HeightProfile("power", alpha=0.3))
    level = 5 if toward < 0 else 2  # room to go down, or up
    level_uniform, flat = _mean_level(uniform, level)
    level_sheared, _ = _mean_level(sheared, level)
    assert level_uniform == level  # a uniform wind: the straight line is quickest
    if toward < 0:
        assert level_sheared < level_uniform  # less headwind near the ground
    else:
        assert level_sheared > level_uniform  # more tailwind aloft
    assert flat.search.expanded > 0


def test_measured_legs_equal_the_lattice_run_they_stand_for():
    terrain = _open_terrain()
    wind = WindSeries.from_samples([(0.0, (2.0, 1.0, 0.0)), (7.0, (-1.0, 2.0, 0.0))]).with_profile(
        HeightProfile("log", z0_m=0.1)
    )
    voxels = np.array([[0, 1, 2], [1, 1, 3], [2, 1, 4], [3, 1, 5], [4, 1, 5], [5, 1, 5]])
    lattice, _ = path_metrics(terrain, voxels, wind, PlanOptions().aircraft, "wind_triangle")
    legs, arrival, _ = measure_legs(
        terrain.params, voxels[[0, 3, 5]], wind, PlanOptions().aircraft, "wind_triangle", terrain.heights_m
    )
    assert legs.flight_time_s == pytest.approx(lattice.flight_time_s, rel=1e-12)
    assert legs.wind_cost == pytest.approx(lattice.wind_cost, rel=1e-12)
    assert legs.length_m == pytest.approx(lattice.length_m, rel=1e-12)
    assert arrival[-1] == legs.flight_time_s


# ------------------------------------------------------------------------------------ gridded fields


def _grid_series(field, terrain):
    times, levels, xs, ys, uvw = field
    grid = WindGrid(
        np.array(times, dtype=float),
        np.array(levels, dtype=float),
        np.array(xs, dtype=float),
        np.array(ys, dtype=float),
        np.array(uvw, dtype=float),
    )
    nx, ny, _ = terrain.shape
    return WindSeries.from_field(place_on_terrain_frame(grid, (nx, ny), terrain.params.cell_m))


def test_field_wind_is_trilinear_in_space_by_hand():
    # Two grid points 20 m apart in x and y, levels 10 and 50 m above the ground; u = x + 10*y + h/10.
    xs, ys, levels = [0.0, 20.0], [0.0, 20.0], [10.0, 50.0]
    uvw = [[[[(x + 10 * y + h / 10, 1.0, 0.0) for x in xs] for y in ys] for h in levels]]
    heights = np.full((3, 3), 5.0)
    terrain = voxelise(heights, VoxelParams(cell_m=CELL, dz_m=DZ, z_max_m=60.0, clearance_m=0.0))
    wind = _grid_series(([0.0], levels, xs, ys, uvw), terrain)
    arrays = wind.field_arrays(terrain.heights_m, DZ)
    # Voxel (1, 1, 3): x = y = 10 m, h = 30 - 5 = 25 m: u = 10 + 100 + 2.5 (linear in each axis).
    assert field_wind(arrays, 1, 1, 3, 0) == pytest.approx((112.5, 1.0, 0.0), rel=1e-15)
    # Voxel (2, 0, 1): x = 20, y = 0, h = 5 m, below the lowest level: held at 10 m.
    assert field_wind(arrays, 2, 0, 1, 0) == pytest.approx((21.0, 1.0, 0.0), rel=1e-15)
    # Voxel (0, 2, 6): h = 55 m, above the highest: held at 50 m; x = 0, y = 20.
    assert field_wind(arrays, 0, 2, 6, 0) == pytest.approx((205.0, 1.0, 0.0), rel=1e-15)


def test_field_follows_its_times_linearly_between_samples():
    uvw = [[[[(2.0, 0.0, 0.0)]]], [[[(4.0, 0.0, 0.0)]]]]
    terrain = voxelise(np.zeros((2, 2)), VoxelParams(cell_m=CELL, dz_m=DZ, z_max_m=30.0, clearance_m=0.0))
    grid = WindGrid(np.array([0.0, 10.0]), np.array([10.0]), np.array([0.0]), np.array([0.0]), np.array(uvw))
    wind = WindSeries.from_field(place_on_terrain_frame(grid, (2, 2), CELL), "linear")
    arrays = wind.field_arrays(terrain.heights_m, DZ)
    start_s, _ = wind.segments()
    # The segment [2.5 s, 3 s) holds the wind at its midpoint, 2.75 s: 2 + 2*0.275.
    s = int(np.searchsorted(start_s, 2.5))
    assert start_s[s] == 2.5
    assert field_wind(arrays, 1, 1, 2, s)[0] == pytest.approx(2.55, rel=1e-15)


def test_a_field_refuses_what_it_is_not():
    with pytest.raises(InvalidWind):
        WindGrid(
            np.array([0.0]),
            np.array([10.0, 5.0]),
            np.array([0.0]),
            np.array([0.0]),
            np.zeros((1, 2, 1, 1, 3)),
        )
    with pytest.raises(InvalidWind):
        WindGrid(
            np.array([0.0]), np.array([10.0]), np.array([0.0]), np.array([0.0]), np.zeros((1, 1, 2, 1, 3))
        )


@st.composite
def fields(draw, terrain):
    """A field over the terrain on a coarse grid, two levels, one or two times; ``sign`` fields
    blow one way in the valleys (low levels) and the other way over the ridges (high levels)."""
    nx, ny, nz = terrain.shape
    xs = sorted({0.0, draw(st.sampled_from([10.0, 20.0, 30.0])), (nx - 1) * CELL + 5.0})
    ys = sorted({0.0, (ny - 1) * CELL + 5.0})
    levels = [draw(st.sampled_from([0.0, 5.0, 10.0])), draw(st.sampled_from([20.0, 40.0]))]
    times = [0.0] + ([draw(st.floats(1.0, 30.0).map(lambda v: round(v, 2)))] if draw(st.booleans()) else [])
    if draw(st.booleans()):
        speed = draw(st.floats(0.5, 2.5).map(lambda v: round(v, 3)))
        uvw = [
            [
                [[(speed * (1 if lz == 0 else -1), draw(gentle)[1] / 2, 0.0) for _ in xs] for _ in ys]
                for lz in range(2)
            ]
            for _ in times
        ]
    else:
        uvw = [[[[draw(gentle) for _ in xs] for _ in ys] for _ in levels] for _ in times]
    return times, levels, xs, ys, uvw


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(case=terrains(), data=st.data(), full=st.booleans())
def test_time_objective_in_a_field_equals_the_field_oracle(case, data, full):
    terrain, start, goal = case
    field = data.draw(fields(terrain))
    neighborhood = "full26" if full else "forward17"
    wind = _grid_series(field, terrain)
    options = PlanOptions(objective="time", neighborhood=neighborhood)
    expected = field_oracle.dijkstra_field_time(
        terrain.free.astype(bool),
        terrain.heights_m,
        start,
        goal,
        field,
        moves=oracle.moves(neighborhood, start, goal),
    )
    try:
        result = plan(terrain, start, goal, wind, options)
    except NoPath:
        assert expected is None
        return
    assert expected is not None
    assert result.metrics.flight_time_s == pytest.approx(expected, rel=RTOL, abs=1e-9)
    own = field_oracle.path_field_time(result.voxels, terrain.heights_m, field)
    assert result.metrics.flight_time_s == pytest.approx(own, rel=RTOL, abs=1e-9)
    legs = result.legs
    assert legs.metrics.flight_time_s <= result.metrics.flight_time_s * (1 + 1e-12) + 1e-12
    chosen = legs_objective(terrain.params, legs.points, wind, options, terrain.heights_m)
    assert legs.metrics.flight_time_s == pytest.approx(chosen, rel=1e-12)


#: Climb and descent limits (m/s) some field checks fly under: slower than the 6 m/s airspeed's
#: vertical moves, so that the lattice bound's capped speeds are tested.
CLIMB, DESCENT = 1.0, 1.5


def _field_violations(terrain, start, goal, field, factor=1.0, limited=False):
    """As :func:`_violations`, in a gridded field, under the climb and descent limits if ``limited``."""
    wind = _grid_series(field, terrain)
    climb, descent = (CLIMB, DESCENT) if limited else (math.inf, math.inf)
    aircraft = Aircraft(
        airspeed_mps=AIRSPEED,
        max_climb_mps=CLIMB if limited else None,
        max_descent_mps=DESCENT if limited else None,
    )
    options = PlanOptions(objective="time", neighborhood="full26", aircraft=aircraft)
    h, prep = _bound(terrain, start, goal, wind, options)
    free = terrain.free.astype(bool)
    nx, ny, nz = free.shape
    inconsistent = inadmissible = 0
    for node in map(tuple, np.argwhere(free)):
        step_wind = field_oracle.grid_samples(field, terrain.heights_m, node)
        for t in (0.0, 5.0, 19.0):
            here = factor * h(node, t)
            for d in map(tuple, prep.moves.delta):
                nb = (node[0] + d[0], node[1] + d[1], node[2] + d[2])
                if not (0 <= nb[0] < nx and 0 <= nb[1] < ny and 0 <= nb[2] < nz) or not free[nb]:
                    continue
                dt = field_oracle.step_time(
                    step_wind, t, (d[0] * CELL, d[1] * CELL, d[2] * DZ), AIRSPEED, climb, descent
                )
                if math.isinf(dt):
                    continue
                if here > dt + factor * h(nb, t + dt) + RTOL * max(1.0, here):
                    inconsistent += 1
        best = field_oracle.dijkstra_field_time(
            free,
            terrain.heights_m,
            node,
            goal,
            field,
            moves=oracle.moves("full26", node, goal),
            max_climb=climb,
            max_descent=descent,
        )
        if best is not None and factor * h(node, 0.0) > best * (1 + RTOL) + 1e-12:
            inadmissible += 1
    return inconsistent, inadmissible


@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(case=terrains(), data=st.data(), limited=st.booleans())
def test_heuristic_is_admissible_and_consistent_in_a_field(case, data, limited):
    terrain, start, goal = case
    assume(terrain.free.sum() <= 120)
    assert _field_violations(terrain, start, goal, data.draw(fields(terrain)), limited=limited) == (0, 0)


def _unit(d):
    """The unit direction of move ``d`` on a lattice of 10 m cells and 5 m levels."""
    delta = np.array([d[0] * CELL, d[1] * CELL, d[2] * DZ / 2.0])
    return delta / np.linalg.norm(delta)


MOVES_26 = [d for d in itertools.product((-1, 0, 1), repeat=3) if d != (0, 0, 0)]
unit_moves = st.sampled_from(MOVES_26).map(_unit)
limits = st.sampled_from([math.inf, 0.5, 1.0, 3.0])


@settings(max_examples=300, deadline=None)
@given(
    centre=st.tuples(*[st.floats(-8.0, 8.0)] * 3),
    radius=st.floats(0.0, 4.0),
    direction=st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    reach=st.one_of(st.just(1.0), st.floats(0.0, 1.0)),
    u=unit_moves,
    airspeed=st.floats(1.0, 12.0),
    model=st.sampled_from(["wind_triangle", "paper"]),
    climb=limits,
    descent=limits,
)
def test_no_wind_within_the_radius_flies_a_step_faster_than_the_relaxed_speed(
    centre, radius, direction, reach, u, airspeed, model, climb, descent
):
    """model.md "The lattice time bound in a wind that varies": the relaxed speed bounds the
    oracles' limited ground speed in every wind of the ball, on its surface too."""
    norm = float(np.linalg.norm(direction))
    assume(norm > 1e-6)
    wind = np.add(centre, np.multiply(direction, reach * radius / norm))
    if climb == descent == math.inf or model == "paper":
        true = oracle.ground_speed(wind, u, airspeed, model)
        if model == "paper" and true > 0.0 and u[2] != 0.0:
            cap = (climb if u[2] > 0 else descent) / abs(u[2])
            true = true if true <= cap else (cap if cap > 0.1 else 0.0)
    else:
        true = energy_oracle.limited_ground_speed(wind, u, airspeed, climb, descent)
    relaxed = relaxed_speed_table(
        np.array([centre]), np.array([radius]), u[None, :], airspeed, FLIGHT_MODELS[model], climb, descent
    )[0, 0]
    assert true <= relaxed
    if radius == 0.0:
        code = FLIGHT_MODELS[model]
        exact = speed_table(np.array([centre]), u[None, :], airspeed, code, climb, descent)[0, 0]
        assert relaxed == exact * (1.0 + RELAXED_SPEED_SLACK)


def _valley_ridge_field():
    """Over _open_terrain: a light tailwind at 10 m above the ground, a headwind from 30 m up."""
    xs, ys, levels = [0.0, 110.0], [0.0, 20.0], [10.0, 30.0]
    uvw = [[[[(0.4, 0.0, 0.0) if lz == 0 else (-0.3, 0.1, 0.0) for _ in xs] for _ in ys] for lz in range(2)]]
    return [0.0], levels, xs, ys, uvw


@pytest.mark.parametrize("limited", [False, True], ids=["free", "limited"])
def test_field_heuristic_checks_catch_a_bound_five_per_cent_too_high(limited):
    terrain = _open_terrain()
    field = _valley_ridge_field()
    # The bound checked is the relaxed aircraft's lattice time bound.
    prep = prepare_search(
        terrain, (0, 1, 3), (11, 1, 4), _grid_series(field, terrain), PlanOptions(objective="time")
    )
    assert prep.cost.heuristic == kernel.H_LATTICE_TIME
    assert _field_violations(terrain, (0, 1, 3), (11, 1, 4), field, limited=limited) == (0, 0)
    inconsistent, inadmissible = _field_violations(
        terrain, (0, 1, 3), (11, 1, 4), field, factor=1.05, limited=limited
    )
    assert inconsistent > 0 and inadmissible > 0


@pytest.mark.parametrize("varies", ["profile", "field"])
def test_the_lattice_bound_in_a_wind_that_varies_is_above_its_free_space_floor(varies):
    """Never below the relaxed aircraft's Zermelo bound, and above it where the lattice's detours
    show (model.md "The lattice time bound in a wind that varies")."""
    terrain = _open_terrain()
    start, goal = (0, 1, 3), (11, 1, 4)
    if varies == "profile":
        wind = WindSeries.constant((0.3, 0.2, 0.0)).with_profile(_profile("power", 0.1, 10.0))
    else:
        wind = _grid_series(_valley_ridge_field(), terrain)
    options = PlanOptions(objective="time", neighborhood="full26")
    lattice, _ = _bound(terrain, start, goal, wind, options)
    free, _ = _bound(terrain, start, goal, wind, options, bound="free_space")
    nodes = list(map(tuple, np.argwhere(terrain.free.astype(bool))))
    gaps = np.array([lattice(n, t) - free(n, t) for n in nodes for t in (0.0, 7.0)])
    assert (gaps >= 0.0).all() and (gaps > 1e-6).sum() > len(gaps) // 2


def test_the_weighted_objective_refuses_a_field():
    terrain = _open_terrain()
    field = _grid_series(_valley_ridge_field(), terrain)
    with pytest.raises(InvalidRequest):
        plan(terrain, (0, 1, 3), (11, 1, 4), field, PlanOptions())


# ------------------------------------------------------------------- the energy objective (model.md
# "The energy objective"): each step's power from the wind of the voxel it leaves

ZENG = PROFILES["zeng2019_quad"]
CLIMB, DESCENT = 1.0, 0.8


def _zeng_w(v):
    """Zeng et al.'s P(V) as printed (energy_oracle.py), with the quadcopter's Table I figures."""
    r = ZENG.power.rotary
    return energy_oracle.zeng_power_w(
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


def _energy_options(limited, neighborhood="full26", objective="energy"):
    aircraft = Aircraft(
        airspeed_mps=AIRSPEED,
        mass_kg=ZENG.mass_kg,
        power=ZENG.power,
        max_climb_mps=CLIMB if limited else None,
        max_descent_mps=DESCENT if limited else None,
    )
    return PlanOptions(objective=objective, neighborhood=neighborhood, aircraft=aircraft)


def _limits(limited):
    return {"max_climb": CLIMB, "max_descent": DESCENT} if limited else {}


def _profile_wind_of(terrain, samples, profile):
    law, parameter, ref = profile
    return lambda node: field_oracle.scaled(
        samples, field_oracle.voxel_factor(terrain.heights_m, DZ, law, parameter, ref, node)
    )


def _field_wind_of(terrain, field):
    return lambda node: field_oracle.grid_samples(field, terrain.heights_m, node)


def _check_energy_plan(terrain, start, goal, wind, wind_of, limited, neighborhood):
    """The energy plan against the oracle: the least energy, the oracle's energy along the plan's
    path, the plan's measured energy, and legs that draw no more than the lattice path."""
    options = _energy_options(limited, neighborhood)
    expected, _ = energy_oracle.least_energy(
        terrain.free.astype(bool),
        start,
        goal,
        wind_of,
        AIRSPEED,
        _zeng_w,
        ZENG.mass_kg,
        neighborhood=neighborhood,
        **_limits(limited),
    )
    try:
        result = plan(terrain, start, goal, wind, options)
    except NoPath:
        assert expected == math.inf, "the kernel found no path where the oracle did"
        return
    assert expected < math.inf, "the kernel found a path where the oracle did not"
    along, _ = energy_oracle.path_energy(
        result.voxels.tolist(), wind_of, AIRSPEED, _zeng_w, ZENG.mass_kg, **_limits(limited)
    )
    assert along == pytest.approx(expected, rel=RTOL)
    assert result.metrics.energy_wh * 3600.0 == pytest.approx(expected, rel=RTOL)
    # the goal's waypoint has used what the path draws, in the wind the metrics fly
    assert result.waypoints[-1].energy_wh == pytest.approx(result.metrics.energy_wh, rel=1e-12)
    legs = result.legs
    assert legs.metrics.energy_wh <= result.metrics.energy_wh * (1 + 1e-12)
    chosen = legs_objective(terrain.params, legs.points, wind, options, terrain.heights_m)
    assert legs.metrics.energy_wh * 3600.0 == pytest.approx(chosen, rel=1e-12)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(case=terrains(), samples=gentle_winds(), profile=profiles, limited=st.booleans(), full=st.booleans())
def test_energy_objective_in_a_profile_equals_the_oracle(case, samples, profile, limited, full):
    terrain, start, goal = case
    wind = WindSeries.from_samples(samples).with_profile(_profile(*profile))
    wind_of = _profile_wind_of(terrain, samples, profile)
    _check_energy_plan(terrain, start, goal, wind, wind_of, limited, "full26" if full else "forward17")


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(case=terrains(), data=st.data(), limited=st.booleans(), full=st.booleans())
def test_energy_objective_in_a_field_equals_the_oracle(case, data, limited, full):
    terrain, start, goal = case
    field = data.draw(fields(terrain))
    wind_of = _field_wind_of(terrain, field)
    neighborhood = "full26" if full else "forward17"
    _check_energy_plan(terrain, start, goal, _grid_series(field, terrain), wind_of, limited, neighborhood)


def _energy_bound(terrain, start, goal, wind, options):
    """The kernel's energy heuristic as ``h(node, t)`` (J)."""
    prep = prepare_search(terrain, start, goal, wind, options)
    cost, tables = prep.cost, prep.wind_tables

    def h(node, t):
        e = np.subtract(goal, node)
        return kernel._cost_to_go(
            cost.objective,
            cost.heuristic,
            int(e[0]),
            int(e[1]),
            int(e[2]),
            float(t),
            cost.params,
            tables.seg_start_s,
            tables.heuristic_wind,
            cost.strong_wind,
            cost.free_kind,
            cost.lattice,
        )

    return h, prep


def _energy_violations(terrain, start, goal, wind, wind_of, limited, factors=(1.0,), judged=None):
    """Per factor of ``factors``: (the steps between free voxels where ``factor*h(n, t) > step
    energy + factor*h(n', t')``, the oracle's step energy in the wind of the voxel left; the voxels
    where ``factor*h`` at t = 0 exceeds the oracle's least energy to the goal).  ``judged`` picks
    the voxels whose least energy the oracle finds (all free voxels by default): a search each."""
    h, prep = _energy_bound(terrain, start, goal, wind, _energy_options(limited))
    free = terrain.free.astype(bool)
    nx, ny, nz = free.shape
    inconsistent = [0] * len(factors)
    inadmissible = [0] * len(factors)
    for node in map(tuple, np.argwhere(free)):
        here_wind = wind_of(node)
        for t in (0.0, 5.0, 19.0):
            for d in map(tuple, prep.moves.delta):
                nb = (node[0] + d[0], node[1] + d[1], node[2] + d[2])
                if not (0 <= nb[0] < nx and 0 <= nb[1] < ny and 0 <= nb[2] < nz) or not free[nb]:
                    continue
                step, dt = energy_oracle.step_energy(
                    here_wind,
                    t,
                    (d[0] * CELL, d[1] * CELL, d[2] * DZ),
                    AIRSPEED,
                    _zeng_w,
                    ZENG.mass_kg,
                    **_limits(limited),
                )
                if math.isinf(step):
                    continue
                for n, factor in enumerate(factors):
                    here, there = factor * h(node, t), step + factor * h(nb, t + dt)
                    if here > there + RTOL * max(1.0, there):
                        inconsistent[n] += 1
        if judged is not None and node not in judged:
            continue
        best, _ = energy_oracle.least_energy(
            free, node, goal, wind_of, AIRSPEED, _zeng_w, ZENG.mass_kg, **_limits(limited)
        )
        for n, factor in enumerate(factors):
            if best < math.inf and factor * h(node, 0.0) > best * (1 + RTOL) + 1e-9:
                inadmissible[n] += 1
    return list(zip(inconsistent, inadmissible, strict=True))


@settings(
    max_examples=8, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(case=terrains(), samples=gentle_winds(), profile=profiles, limited=st.booleans())
def test_energy_heuristic_is_admissible_and_consistent_in_a_profile(case, samples, profile, limited):
    terrain, start, goal = case
    assume(terrain.free.sum() <= 120)
    wind = WindSeries.from_samples(samples).with_profile(_profile(*profile))
    wind_of = _profile_wind_of(terrain, samples, profile)
    assert _energy_violations(terrain, start, goal, wind, wind_of, limited) == [(0, 0)]


@settings(
    max_examples=8, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(case=terrains(), data=st.data(), limited=st.booleans())
def test_energy_heuristic_is_admissible_and_consistent_in_a_field(case, data, limited):
    terrain, start, goal = case
    assume(terrain.free.sum() <= 120)
    field = data.draw(fields(terrain))
    wind_of = _field_wind_of(terrain, field)
    assert _energy_violations(terrain, start, goal, _grid_series(field, terrain), wind_of, limited) == [
        (0, 0)
    ]


def _light_field():
    """Over _open_terrain: a light tailwind, a little weaker and turned from 30 m above the ground
    up.  Its winds spread little, so the relaxed aircraft's time bound is tight along level flight
    (the field bound's spread is 5.6 % of the airspeed in _valley_ridge_field, which a climb-limited
    search, whose fast climbs are gone, would leave untested at 1.05)."""
    xs, ys, levels = [0.0, 110.0], [0.0, 20.0], [10.0, 30.0]
    uvw = [[[[(0.4, 0.0, 0.0) if lz == 0 else (0.38, 0.02, 0.0) for _ in xs] for _ in ys] for lz in range(2)]]
    return [0.0], levels, xs, ys, uvw


@pytest.mark.parametrize("limited", [False, True], ids=["no limits", "climb limits"])
@pytest.mark.parametrize("kind", ["profile", "field"])
def test_energy_heuristic_checks_catch_a_bound_five_per_cent_too_high(kind, limited):
    """Mutation check: over the open step terrain the bound is tight along some path, so scaled by
    1.05 both checks must fail."""
    terrain = _open_terrain()
    if kind == "profile":
        samples = [(0.0, (0.3, 0.0, 0.0)), (10.0, (0.2, 0.1, 0.0))]
        profile = ("power", 0.1, 10.0)
        wind = WindSeries.from_samples(samples).with_profile(_profile(*profile))
        wind_of = _profile_wind_of(terrain, samples, profile)
    else:
        field = _light_field()
        wind, wind_of = _grid_series(field, terrain), _field_wind_of(terrain, field)
    start, goal = (0, 1, 3), (11, 1, 4)
    # The oracle judges the goal's row at its level, where the bound is tight: a search per voxel.
    judged = {(i, goal[1], goal[2]) for i in range(terrain.free.shape[0])}
    as_is, raised = _energy_violations(terrain, start, goal, wind, wind_of, limited, (1.0, 1.05), judged)
    assert as_is == (0, 0)
    assert raised[0] > 0 and raised[1] > 0
