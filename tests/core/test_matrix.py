"""Matrix rows (core.matrix.plan_many): one-to-many searches give every destination the single plan's
path, on random terrains and winds, ties included; the figures agree with the independent oracle."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import core.matrix as matrix_module
from core import (
    GoalBlocked,
    InvalidRequest,
    NoPath,
    OutOfBounds,
    PlanningError,
    PlanOptions,
    SearchLimit,
    StartBlocked,
    VoxelParams,
    WindSeries,
    plan,
    voxelise,
)
from core.matrix import feasibility_is_fixed, one_to_many_exact, plan_many
from core.planner import Aircraft, prepare_search
from core.power import PROFILES
from core.scenarios import hilly_heights
from tests.core import oracle
from tests.core.test_optimality import winds

CELL, DZ = 10.0, 10.0


@st.composite
def terrains_with_points(draw):
    nx, ny, nz = draw(st.integers(2, 7)), draw(st.integers(2, 7)), draw(st.integers(3, 6))
    heights = draw(
        st.lists(
            st.lists(st.floats(0, (nz - 2) * DZ).map(lambda v: round(v, 1)), min_size=nx, max_size=nx),
            min_size=ny,
            max_size=ny,
        )
    )
    params = VoxelParams(cell_m=CELL, dz_m=DZ, z_max_m=(nz - 1) * DZ, clearance_m=0.0)
    try:
        terrain = voxelise(heights, params)
    except Exception:  # noqa: BLE001 - a grid with no free voxel: draw another
        assume(False)
    free = np.argwhere(terrain.free)
    assume(len(free) >= 2)
    picks = draw(st.lists(st.integers(0, len(free) - 1), min_size=2, max_size=6))
    points = [tuple(int(v) for v in free[p]) for p in picks]
    return terrain, points


exact_options = st.one_of(
    st.builds(
        PlanOptions,
        objective=st.sampled_from(["time", "distance"]),
        neighborhood=st.sampled_from(["forward17", "full26"]),
        flight_model=st.sampled_from(["wind_triangle", "paper"]),
    ),
    st.floats(0.0, 1.0).flatmap(
        lambda lam1: st.builds(
            PlanOptions,
            objective=st.just("weighted"),
            lambda1=st.just(lam1),
            lambda2=st.just(1.0 - lam1),
            heuristic=st.just("admissible"),
            wind_cost=st.sampled_from(["paper", "energy_scaled"]),
            neighborhood=st.sampled_from(["forward17", "full26"]),
        )
    ),
    st.builds(PlanOptions, neighborhood=st.sampled_from(["forward17", "full26"])),  # the classic A*
)


def _single(terrain, start, goal, wind, options):
    try:
        return plan(terrain, start, goal, wind, options).metrics, None
    except PlanningError as exc:
        return None, exc


def _assert_row_equals_single_plans(terrain, start, goals, wind, options, row):
    for goal, metrics, error in zip(goals, row.metrics, row.errors, strict=True):
        expected, expected_error = _single(terrain, start, goal, wind, options)
        assert metrics == expected, f"{start} -> {goal}: the matrix's path is not the single plan's"
        assert type(error) is type(expected_error), f"{start} -> {goal}: {error!r} vs {expected_error!r}"


@settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(case=terrains_with_points(), samples=winds(), options=exact_options)
def test_one_to_many_equals_the_single_plans(case, samples, options):
    """Every pair of a one-to-many row has exactly the metrics of `plan()` for that pair (the same path:
    length, time and energy to the last bit), including pairs with no path."""
    terrain, points = case
    wind = WindSeries.from_samples(samples)
    for start in points[:3]:
        row = plan_many(terrain, start, points, wind, options)
        if options.neighborhood == "full26":  # one search, unless the wind rules moves out for a while
            fixed = feasibility_is_fixed(
                prepare_search(terrain, start, start, wind, options).wind_tables.speed
            )
            assert row.method == ("one_to_many" if fixed else "pairwise")
        _assert_row_equals_single_plans(terrain, start, points, wind, options, row)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(case=terrains_with_points(), samples=winds(), neighborhood=st.sampled_from(["forward17", "full26"]))
def test_time_matrix_equals_time_dependent_dijkstra(case, samples, neighborhood):
    """The one-to-many time row against the independent oracle (its own physics, no core code)."""
    terrain, points = case
    wind = WindSeries.from_samples(samples)
    start = points[0]
    row = plan_many(terrain, start, points, wind, PlanOptions(objective="time", neighborhood=neighborhood))
    for goal, metrics in zip(points, row.metrics, strict=True):
        expected = oracle.dijkstra(
            terrain.free.astype(bool),
            start,
            goal,
            objective="time",
            samples=samples,
            model="wind_triangle",
            neighborhood=neighborhood,
        )
        if expected is None:
            assert metrics is None
        else:
            assert metrics is not None and metrics.flight_time_s == pytest.approx(
                expected, rel=1e-9, abs=1e-12
            )


@pytest.fixture(scope="module")
def paper_terrain():
    return voxelise(hilly_heights(), VoxelParams())


CHANGING = WindSeries.from_samples([(0.0, (1.0, 1.0, 1.0)), (20.0, (-1.0, 1.0, 0.0))])


def _free_points(terrain, count, seed):
    free = np.argwhere(terrain.free)
    rng = np.random.default_rng(seed)
    return [tuple(int(v) for v in free[i]) for i in rng.choice(len(free), count, replace=False)]


@pytest.mark.parametrize(
    "options",
    [
        PlanOptions(),
        PlanOptions(objective="time"),
        PlanOptions(objective="distance", neighborhood="full26"),
        PlanOptions(lambda1=0.4, lambda2=0.6, heuristic="admissible", wind_cost="energy_scaled"),
    ],
    ids=["classic", "time", "distance-full26", "admissible"],
)
def test_a_full_matrix_on_the_paper_terrain(paper_terrain, options):
    """The classic A* on the paper's terrain has thousands of equal-cost paths per pair, and under the
    changing wind they differ in flight time: the tie rule must pick the same one in both searches."""
    points = _free_points(paper_terrain, 12, seed=7)
    one_to_many_expanded = pairwise_expanded = 0
    for start in points:
        row = plan_many(paper_terrain, start, points, CHANGING, options)
        _assert_row_equals_single_plans(paper_terrain, start, points, CHANGING, options, row)
        one_to_many_expanded += row.expanded
        pairwise_expanded += plan_many(paper_terrain, start, points, CHANGING, options, "pairwise").expanded
    assert one_to_many_expanded < pairwise_expanded


#: Points of the paper terrain where a search order that decides ties by rounding gave a row another of
#: the equal-cost paths than the single plan (found by a random sweep; see docs/fleet.md).
TIE_TRAPS = [
    [(2, 20, 11), (10, 18, 7), (5, 6, 14), (0, 6, 20), (18, 4, 12), (1, 6, 3), (1, 9, 5), (18, 12, 17)],
    [(11, 12, 18), (19, 1, 12), (6, 13, 14), (1, 3, 13), (4, 8, 15), (10, 12, 20), (14, 2, 3), (19, 18, 16)],
]


@pytest.mark.parametrize("points", TIE_TRAPS)
@pytest.mark.parametrize(
    "options",
    [
        PlanOptions(),
        PlanOptions(objective="distance"),
        PlanOptions(
            neighborhood="full26", lambda1=0.3, lambda2=0.7, heuristic="admissible", wind_cost="energy_scaled"
        ),
    ],
    ids=["classic", "distance", "admissible-full26"],
)
def test_ties_do_not_depend_on_the_search_order(paper_terrain, points, options, monkeypatch):
    """Every goal resumes the same search here (no fresh restarts), the order that tests the tie rule
    hardest: without the keys rounded to a grid and the track as a tie key, some of these rows differ
    from the single plans."""
    monkeypatch.setattr(matrix_module, "RESUME_OPEN_PER_EXPANSION", float("inf"))
    for start in points:
        row = plan_many(paper_terrain, start, points, CHANGING, options)
        _assert_row_equals_single_plans(paper_terrain, start, points, CHANGING, options, row)


def test_forward17_runs_one_search_per_main_axis(paper_terrain):
    start = (10, 10, 18)
    # main axes +x, +x, -x, +y, -y, and none (straight above: all 26 moves)
    goals = [(18, 11, 18), (17, 9, 19), (2, 10, 18), (10, 19, 18), (9, 1, 18), (10, 10, 20)]
    row = plan_many(paper_terrain, start, goals, CHANGING, PlanOptions(objective="time"))
    assert row.method == "one_to_many"
    assert row.searches == 5
    _assert_row_equals_single_plans(paper_terrain, start, goals, CHANGING, PlanOptions(objective="time"), row)


def test_the_papers_inconsistent_heuristic_runs_pairwise(paper_terrain):
    options = PlanOptions(lambda1=0.6, lambda2=0.4)  # heuristic "paper": overestimates for λ1 < 1
    assert not one_to_many_exact(options)
    points = _free_points(paper_terrain, 5, seed=3)
    row = plan_many(paper_terrain, points[0], points, CHANGING, options)
    assert row.method == "pairwise" and row.searches == len(points)
    _assert_row_equals_single_plans(paper_terrain, points[0], points, CHANGING, options, row)


def test_bad_goals_fail_alone_and_a_bad_start_fails_the_row(paper_terrain):
    start = (4, 4, 7)
    blocked = tuple(int(v) for v in np.argwhere(~paper_terrain.free.astype(bool))[0])
    goals = [(19, 19, 14), blocked, (99, 0, 0), (19, 19, 14)]
    row = plan_many(paper_terrain, start, goals, CHANGING, PlanOptions(objective="time"))
    assert isinstance(row.errors[1], GoalBlocked) and isinstance(row.errors[2], OutOfBounds)
    assert row.metrics[0] is not None and row.metrics[0] == row.metrics[3]
    with pytest.raises(StartBlocked):
        plan_many(paper_terrain, blocked, goals, CHANGING, PlanOptions(objective="time"))


def test_an_exhausted_budget_leaves_the_rest_to_single_searches(paper_terrain):
    """With a budget too small for the farthest goals, the row still equals the single plans under the
    same budget: what one search could not settle is searched again pair by pair."""
    points = _free_points(paper_terrain, 8, seed=11)
    options = PlanOptions(objective="time", neighborhood="full26", max_expansions=40)
    row = plan_many(paper_terrain, points[0], points, CHANGING, options)
    _assert_row_equals_single_plans(paper_terrain, points[0], points, CHANGING, options, row)
    assert any(isinstance(e, SearchLimit) for e in row.errors), "the budget should stop some pairs"
    assert row.searches > 1


def test_unreachable_goals_are_no_path(paper_terrain):
    """A wind stronger than the airspeed from every direction but one: what the single plan cannot reach
    the row reports as no_path too."""
    storm = WindSeries.constant((0.0, 9.0, 0.0))
    points = _free_points(paper_terrain, 6, seed=5)
    options = PlanOptions(objective="time", neighborhood="full26")
    row = plan_many(paper_terrain, points[0], points, storm, options)
    _assert_row_equals_single_plans(paper_terrain, points[0], points, storm, options, row)
    assert any(isinstance(e, NoPath) for e in row.errors)


#: A wind as fast as the 6 m/s airspeed blows east until 5 s, so that no move with a westward part can
#: be flown before then, and then (0, 1, 2) m/s: a row from (0, 0, 1) that differed from the single
#: plans (found by the random cases above).
EAST_SPELL = [(0.0, (6.0, 0.0, 0.0)), (5.0, (0.0, 1.0, 2.0))]


def _east_spell_row():
    """The flat 3 x 2 terrain, levels 1 to 3 free; the source, its goals, the wind and the options."""
    params = VoxelParams(cell_m=CELL, dz_m=DZ, z_max_m=3 * DZ, clearance_m=0.0)
    terrain = voxelise([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], params)
    options = PlanOptions(objective="time", neighborhood="full26")
    return terrain, (0, 0, 1), [(0, 0, 1), (0, 0, 2), (2, 0, 1)], WindSeries.from_samples(EAST_SPELL), options


def test_a_wind_that_rules_moves_out_for_a_while_runs_pairwise():
    """One search aiming at (0, 0, 2), which no path reaches, closed (2, 0, 1) on its 3.33 s arrival
    over (1, 0, 2) before its 1.67 s arrival along the level, and the next destination, (2, 0, 1)
    itself, kept that label.  Where the wind rules moves out for a while only, the network is not
    FIFO and the row runs one search per pair."""
    terrain, start, goals, wind, options = _east_spell_row()
    row = plan_many(terrain, start, goals, wind, options)
    assert row.method == "pairwise" and row.searches == len(goals)
    assert isinstance(row.errors[1], NoPath)
    assert row.metrics[2] is not None and row.metrics[2].flight_time_s == pytest.approx(20.0 / 12.0)
    _assert_row_equals_single_plans(terrain, start, goals, wind, options, row)


def test_one_search_in_that_wind_closes_each_voxel_on_its_earliest_arrival(monkeypatch):
    """The same row as one search resumed goal after goal: the lattice time bound toward (0, 0, 2)
    once fell as a voxel was reached later (a negative rate in the spell, model.md "The lattice time
    bound"), so (2, 0, 1)'s later arrival had the smaller f and closed it."""
    monkeypatch.setattr(matrix_module, "feasibility_is_fixed", lambda ground_speed_mps: True)
    monkeypatch.setattr(matrix_module, "RESUME_OPEN_PER_EXPANSION", float("inf"))
    terrain, start, goals, wind, options = _east_spell_row()
    row = plan_many(terrain, start, goals, wind, options)
    assert row.method == "one_to_many" and row.searches == 1
    _assert_row_equals_single_plans(terrain, start, goals, wind, options, row)


@pytest.mark.parametrize(
    "samples, fixed",
    [
        ([(0.0, (0.0, 0.0, 0.0))], True),
        ([(0.0, (0.0, 9.0, 0.0))], True),
        (EAST_SPELL, False),
        ([(0.0, (1.0, 1.0, 1.0)), (20.0, (-1.0, 1.0, 0.0))], True),
    ],
    ids=["calm", "constant storm", "a spell as fast as the airspeed", "changing, slower than the airspeed"],
)
def test_feasibility_is_fixed(samples, fixed):
    terrain, start, goals, _, options = _east_spell_row()
    prep = prepare_search(terrain, start, goals[2], WindSeries.from_samples(samples), options)
    assert feasibility_is_fixed(prep.wind_tables.speed) is fixed


ZENG = PROFILES["zeng2019_quad"]
ENERGY_AIRCRAFT = Aircraft(airspeed_mps=ZENG.airspeed_mps, mass_kg=ZENG.mass_kg, power=ZENG.power)

legs_options = st.one_of(
    st.builds(
        PlanOptions,
        objective=st.sampled_from(["time", "distance"]),
        neighborhood=st.sampled_from(["forward17", "full26"]),
    ),
    st.builds(
        PlanOptions,
        objective=st.sampled_from(["time", "energy"]),
        neighborhood=st.just("full26"),
        aircraft=st.just(ENERGY_AIRCRAFT),
    ),
)


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(
    case=terrains_with_points(),
    samples=winds(),
    options=legs_options,
    method=st.sampled_from(["auto", "pairwise"]),
)
def test_legs_cells_are_the_single_plans_legs(case, samples, options, method):
    """With path legs every cell is `plan(...).legs.metrics` for that pair (time, length and, with an
    energy model, energy_wh, to the last bit), one-to-many rows included; the default stays the
    lattice path's figures."""
    terrain, points = case
    wind = WindSeries.from_samples(samples)
    start = points[0]
    row = plan_many(terrain, start, points, wind, options, method=method, path="legs")
    lattice = plan_many(terrain, start, points, wind, options, method=method)
    for goal, metrics, error, lattice_metrics in zip(
        points, row.metrics, row.errors, lattice.metrics, strict=True
    ):
        try:
            single = plan(terrain, start, goal, wind, options)
        except PlanningError as exc:
            assert type(error) is type(exc)
            continue
        assert single.legs is not None
        assert metrics == single.legs.metrics, f"{start} -> {goal}: the cell is not the single plan's legs"
        assert lattice_metrics == single.metrics
        if options.aircraft.has_energy_model:
            assert metrics is not None and metrics.energy_wh == single.legs.metrics.energy_wh is not None


def test_legs_refuse_the_bounded_accuracy_and_unknown_paths(paper_terrain):
    start, goal = _free_points(paper_terrain, 2, seed=3)
    time_options = PlanOptions(objective="time")
    with pytest.raises(InvalidRequest) as bounded:
        plan_many(paper_terrain, start, [goal], None, time_options, accuracy="bounded", path="legs")
    assert bounded.value.figures["field"] == "path"
    with pytest.raises(InvalidRequest) as unknown:
        plan_many(paper_terrain, start, [goal], None, time_options, path="voxels")
    assert unknown.value.figures["field"] == "path"


choice_aircraft = st.builds(
    lambda base, speeds, select: replace(
        base, airspeed_choices_mps=tuple(speeds), airspeed_select=select, airspeed_mps=speeds[0]
    ),
    base=st.sampled_from([ENERGY_AIRCRAFT, Aircraft()]),  # with and without an energy model
    speeds=st.lists(st.sampled_from([2.0, 4.0, 7.0, 10.0, 13.0]), min_size=2, max_size=4),
    select=st.sampled_from(["energy", "time"]),
)


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(
    case=terrains_with_points(),
    samples=winds(),
    aircraft=choice_aircraft,
    objective=st.sampled_from(["time", "distance", "energy"]),
    path=st.sampled_from(["waypoints", "legs"]),
    method=st.sampled_from(["auto", "pairwise"]),
)
def test_a_choice_of_airspeeds_gives_every_cell_the_single_plan_s_best(
    case, samples, aircraft, objective, path, method
):
    """With several airspeeds every cell is the single plan's with the same choice: its airspeed, and
    its legs' or lattice path's metrics as ``path`` says; a pair with no path at any airspeed has the
    error the single plan raises (its first airspeed's)."""
    assume(objective != "energy" or aircraft.has_energy_model)
    terrain, points = case
    wind = WindSeries.from_samples(samples)
    options = PlanOptions(objective=objective, aircraft=aircraft, neighborhood="full26")
    start = points[0]
    row = plan_many(terrain, start, points, wind, options, method=method, path=path)
    assert row.airspeed_mps is not None
    for goal, metrics, error, airspeed in zip(points, row.metrics, row.errors, row.airspeed_mps, strict=True):
        try:
            single = plan(terrain, start, goal, wind, options)
        except PlanningError as exc:
            assert type(error) is type(exc) and metrics is None and airspeed is None
            assert error.code == exc.code and str(error) == str(exc)
            continue
        assert error is None and airspeed == single.options.aircraft.airspeed_mps
        assert single.legs is not None
        assert metrics == (single.legs.metrics if path == "legs" else single.metrics), f"{start} -> {goal}"


def test_a_choice_of_airspeeds_needs_the_exact_accuracy(paper_terrain):
    start, goal = _free_points(paper_terrain, 2, seed=3)
    options = PlanOptions(objective="time", aircraft=Aircraft(airspeed_choices_mps=(6.0, 9.0)))
    with pytest.raises(InvalidRequest) as bounded:
        plan_many(paper_terrain, start, [goal], None, options, accuracy="bounded")
    assert bounded.value.figures["field"] == "airspeed_mps"
    assert (
        plan_many(paper_terrain, start, [goal], None, replace(options, aircraft=Aircraft())).airspeed_mps
        is None
    )


@pytest.mark.parametrize("method", ["auto", "pairwise"])
def test_a_pair_no_airspeed_of_the_choice_can_fly_has_the_first_airspeed_s_error(method):
    terrain = voxelise(np.zeros((6, 6)), VoxelParams(cell_m=CELL, dz_m=DZ, z_max_m=40.0))
    wind = WindSeries.constant((5.0, 0.0, 0.0))  # faster than both airspeeds: only downwind moves fly
    options = PlanOptions(objective="time", aircraft=Aircraft(airspeed_choices_mps=(4.0, 2.0)))
    start, downwind, upwind = (3, 3, 2), (5, 3, 2), (0, 3, 2)
    row = plan_many(terrain, start, [downwind, upwind], wind, options, method=method)
    with pytest.raises(NoPath) as single:
        plan(terrain, start, upwind, wind, options)
    assert "2 m/s airspeed" in str(single.value)  # the first airspeed planned: the lower
    assert row.metrics[1] is None and row.airspeed_mps == [4.0, None]
    assert str(row.errors[1]) == str(single.value) and row.errors[1].code == single.value.code
    assert row.metrics[0] == plan(terrain, start, downwind, wind, options).metrics
