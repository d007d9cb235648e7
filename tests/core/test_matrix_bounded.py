"""The bounded matrix (core.matrix.plan_many with accuracy="bounded"): every cell's least flight time,
from the exact single plan and from the independent oracle, lies within the cell's proven bounds, and
the bounds are within 1 % of each other (docs/fleet.md "Bounded accuracy")."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import core.matrix as matrix_module
from core import InvalidRequest, PlanOptions, VoxelParams, WindSeries, voxelise
from core.matrix import plan_many
from core.scenarios import hilly_heights
from tests.core import oracle
from tests.core.test_matrix import _single, terrains_with_points
from tests.core.test_optimality import winds

#: The exact plans are the least time within the kernel's tie tolerance (model.md "Ties"), so another
#: path of least time may be faster than the single plan's by rounding alone.
ROUNDING = 1e-12


def _assert_within_bounds(terrain, start, goals, wind, options, row):
    assert row.time_lower_s is not None
    for goal, metrics, lower, error in zip(goals, row.metrics, row.time_lower_s, row.errors, strict=True):
        exact, exact_error = _single(terrain, start, goal, wind, options)
        assert type(error) is type(exact_error), f"{start} -> {goal}: {error!r} vs {exact_error!r}"
        if exact is None:
            assert metrics is None and lower is None
            continue
        assert metrics is not None and lower is not None
        upper = metrics.flight_time_s
        assert lower <= exact.flight_time_s <= upper * (1.0 + ROUNDING) + 1e-12, f"{start} -> {goal}"
        assert upper <= 1.01 * lower + 1e-12, f"{start} -> {goal}: bounds wider than 1 %"


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(
    case=terrains_with_points(),
    samples=winds(),
    neighborhood=st.sampled_from(["forward17", "full26"]),
    flight_model=st.sampled_from(["wind_triangle", "paper"]),
)
def test_bounded_cells_hold_the_single_plans_time(case, samples, neighborhood, flight_model):
    """Random terrains and winds: the exact single plan's time lies within each bounded cell's bounds,
    and a pair without a path has the single plan's error."""
    terrain, points = case
    wind = WindSeries.from_samples(samples)
    options = PlanOptions(objective="time", neighborhood=neighborhood, flight_model=flight_model)
    for start in points[:3]:
        row = plan_many(terrain, start, points, wind, options, accuracy="bounded")
        _assert_within_bounds(terrain, start, points, wind, options, row)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(case=terrains_with_points(), samples=winds(), neighborhood=st.sampled_from(["forward17", "full26"]))
def test_bounded_cells_hold_the_oracles_time(case, samples, neighborhood):
    """The independent time-dependent Dijkstra (its own physics, no core code) lies within the bounds."""
    terrain, points = case
    wind = WindSeries.from_samples(samples)
    start = points[0]
    options = PlanOptions(objective="time", neighborhood=neighborhood)
    row = plan_many(terrain, start, points, wind, options, accuracy="bounded")
    assert row.time_lower_s is not None
    for goal, metrics, lower in zip(points, row.metrics, row.time_lower_s, strict=True):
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
            continue
        assert metrics is not None and lower is not None
        assert lower <= expected * (1.0 + 1e-9) and expected <= metrics.flight_time_s * (1.0 + 1e-9)


@pytest.fixture(scope="module")
def paper_terrain():
    return voxelise(hilly_heights(), VoxelParams())


CHANGING = WindSeries.from_samples([(0.0, (1.0, 1.0, 1.0)), (20.0, (-1.0, 1.0, 0.0))])


def _points(terrain, count, seed):
    free = np.argwhere(terrain.free)
    rng = np.random.default_rng(seed)
    return [tuple(int(v) for v in free[i]) for i in rng.choice(len(free), count, replace=False)]


def test_a_bound_raised_by_5_percent_fails(paper_terrain, monkeypatch):
    """Mutation check: lower bounds 5 % above the times found are caught by the same assertion."""
    points = _points(paper_terrain, 6, seed=3)
    options = PlanOptions(objective="time")
    monkeypatch.setattr(matrix_module, "BOUND_RTOL", -0.05)
    row = plan_many(paper_terrain, points[0], points, CHANGING, options, accuracy="bounded")
    with pytest.raises(AssertionError):
        _assert_within_bounds(paper_terrain, points[0], points, CHANGING, options, row)


def test_bounded_matrix_on_the_paper_terrain(paper_terrain):
    points = _points(paper_terrain, 10, seed=11)
    for neighborhood in ("forward17", "full26"):
        options = PlanOptions(objective="time", neighborhood=neighborhood)
        for start in points[:4]:
            row = plan_many(paper_terrain, start, points, CHANGING, options, accuracy="bounded")
            assert row.method == "pairwise" and row.searches == len(points)
            _assert_within_bounds(paper_terrain, start, points, CHANGING, options, row)


def test_bounded_skips_the_plateau_of_tied_paths():
    """In open air under a constant wind every interleaving of the two fastest moves ties: the exact
    search settles the whole parallelogram of them (the tie rule needs every tied parent), the
    bounded one flies one of them, expanding about the voxels on its path."""
    terrain = voxelise(np.zeros((40, 60)), VoxelParams(z_max_m=60.0))
    wind = WindSeries.constant((1.0, 0.5, 0.0))
    options = PlanOptions(objective="time", neighborhood="full26")
    start, goal = (2, 2, 3), (55, 30, 3)
    exact = plan_many(terrain, start, [goal], wind, options, method="pairwise")
    bounded = plan_many(terrain, start, [goal], wind, options, accuracy="bounded")
    assert exact.metrics[0] is not None and bounded.metrics[0] is not None
    assert bounded.metrics[0].flight_time_s == pytest.approx(exact.metrics[0].flight_time_s, rel=1e-12)
    assert bounded.expanded < exact.expanded / 5


def test_bounded_needs_the_time_objective(paper_terrain):
    points = _points(paper_terrain, 3, seed=1)
    with pytest.raises(InvalidRequest) as info:
        plan_many(paper_terrain, points[0], points, CHANGING, PlanOptions(), accuracy="bounded")
    assert info.value.figures.get("field") == "accuracy" or "accuracy" in str(info.value)
    with pytest.raises(InvalidRequest):
        plan_many(paper_terrain, points[0], points, CHANGING, PlanOptions(objective="time"), accuracy="rough")
