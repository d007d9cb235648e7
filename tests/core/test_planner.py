"""Planning end to end: the paper's scenarios, results, typed errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core import (
    Aircraft,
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
from core.flight import track_sums
from core.planner import turning_points
from core.scenarios import hilly_heights
from tests.core import oracle

START, GOAL = (0, 5, 6), (20, 17, 17)
CALM = WindSeries.constant()
DOWN = WindSeries.constant((1, 1, 1))
UP = WindSeries.constant((-1, -1, -1))
LAMBDAS = [1.0, 0.8, 0.6, 0.4, 0.2, 0.0]


@pytest.fixture(scope="module")
def paper_terrain():
    terrain = voxelise(hilly_heights(), VoxelParams())
    assert terrain.height_range_m == pytest.approx((0.0, 196.5))
    assert terrain.shape == (21, 21, 21)
    return terrain


def test_classic_astar_is_blind_to_the_wind(paper_terrain):
    plans = {
        name: plan(paper_terrain, START, GOAL, wind)
        for name, wind in [("calm", CALM), ("down", DOWN), ("up", UP)]
    }
    paths = {name: p.voxels.tolist() for name, p in plans.items()}
    assert paths["calm"] == paths["down"] == paths["up"]
    times = {name: p.metrics.flight_time_s for name, p in plans.items()}
    assert times["down"] < times["calm"] < times["up"]
    assert len({p.metrics.distance_energy_j for p in plans.values()}) == 1


@pytest.mark.parametrize(
    "wind",
    [DOWN, UP, WindSeries.from_samples([(0, (1, 1, 1)), (20, (1, -1, 0))])],
    ids=["down", "up", "changing"],
)
@pytest.mark.parametrize("neighborhood", ["forward17", "full26"])
def test_time_objective_never_slower_than_any_weighted_setting(paper_terrain, wind, neighborhood):
    fastest = plan(paper_terrain, START, GOAL, wind, PlanOptions(objective="time", neighborhood=neighborhood))
    for lam in LAMBDAS:
        for heuristic in ("paper", "admissible"):
            options = PlanOptions(
                lambda1=lam, lambda2=1 - lam, heuristic=heuristic, neighborhood=neighborhood
            )
            weighted = plan(paper_terrain, START, GOAL, wind, options)
            assert fastest.metrics.flight_time_s <= weighted.metrics.flight_time_s + 1e-9


def test_same_request_same_path_byte_for_byte(paper_terrain):
    options = PlanOptions(lambda1=0.6, lambda2=0.4)
    a = plan(paper_terrain, START, GOAL, DOWN, options)
    plan(paper_terrain, (2, 2, 8), (18, 19, 12), UP, PlanOptions(objective="time"))  # dirty the state
    b = plan(paper_terrain, START, GOAL, DOWN, options)
    assert a.voxels.tobytes() == b.voxels.tobytes()
    assert a.metrics == b.metrics


def test_classic_ties_prefer_the_shorter_track(paper_terrain):
    """Among the many paths of equal Eq. 7 energy, the classic A* returns the
    shortest track (model.md "Ties"): the distance objective restricted to
    minimal-energy paths can be no shorter."""
    classic = plan(paper_terrain, START, GOAL, CALM)
    shortest = plan(paper_terrain, START, GOAL, CALM, PlanOptions(objective="distance"))
    if shortest.metrics.distance_energy_j == classic.metrics.distance_energy_j:
        assert classic.metrics.length_m == pytest.approx(shortest.metrics.length_m)
    assert classic.metrics.length_m <= classic.metrics.distance_energy_j / 106.0


def test_metrics_match_the_path(paper_terrain):
    wind = WindSeries.from_samples([(0, (1, 1, 1)), (20, (-1, 1, 0))])
    p = plan(
        paper_terrain,
        START,
        GOAL,
        wind,
        PlanOptions(lambda1=0.4, lambda2=0.6, aircraft=Aircraft(power_w=250.0)),
    )
    steps = np.diff(p.voxels, axis=0) * 10.0
    assert p.metrics.length_m == pytest.approx(np.linalg.norm(steps, axis=1).sum())
    assert p.metrics.distance_energy_j == pytest.approx(
        106 * np.abs(steps[:, :2]).sum() + 340 * np.abs(steps[:, 2]).sum()
    )
    assert p.metrics.climb_m == pytest.approx(steps[:, 2][steps[:, 2] > 0].sum())
    assert p.metrics.descent_m == pytest.approx(-steps[:, 2][steps[:, 2] < 0].sum())
    samples = [(0.0, (1, 1, 1)), (20.0, (-1, 1, 0))]
    assert p.metrics.flight_time_s == pytest.approx(
        oracle.path_cost(p.voxels, objective="time", samples=samples), rel=1e-12
    )
    assert p.metrics.wind_cost == pytest.approx(
        oracle.path_cost(p.voxels, objective="weighted", samples=samples, lam1=0.0, lam2=1.0)
    )
    assert p.metrics.energy_j == pytest.approx(250.0 * p.metrics.flight_time_s)


def test_waypoints_are_turning_points(paper_terrain):
    p = plan(paper_terrain, START, GOAL, DOWN)
    keep = turning_points(p.voxels)
    assert [w.index for w in p.waypoints] == [tuple(v) for v in p.voxels[keep]]
    assert p.waypoints[0].t_s == 0.0 and p.waypoints[-1].t_s == pytest.approx(p.metrics.flight_time_s)
    assert p.waypoints[-1].ground_speed_mps is None
    # Between two kept points every step has the same direction.
    for a, b in zip(keep[:-1], keep[1:], strict=True):
        assert len({tuple(s) for s in np.diff(p.voxels[a : b + 1], axis=0)}) == 1
    everything = plan(paper_terrain, START, GOAL, DOWN, keep_all_voxels=True)
    assert len(everything.waypoints) == len(everything.voxels)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(-1, 1), st.integers(-1, 1), st.integers(-1, 1)), max_size=12))
def test_turning_points_are_where_the_step_changes(steps):
    """The compiled turning points against their definition: the ends, and every voxel whose step in
    differs from its step out."""
    voxels = np.cumsum(np.array([(0, 0, 0), *steps], dtype=np.int64).reshape(-1, 3), axis=0)
    n = len(voxels)
    expected = [
        q
        for q in range(n)
        if q in (0, n - 1) or tuple(voxels[q] - voxels[q - 1]) != tuple(voxels[q + 1] - voxels[q])
    ]
    assert turning_points(voxels).tolist() == expected


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(*[st.floats(-500.0, 500.0, allow_nan=False)] * 3), max_size=12))
def test_a_path_s_track_sums_are_numpy_s(steps):
    deltas = np.array(steps, dtype=np.float64).reshape(-1, 3)
    horizontal, vertical, climb, descent = track_sums(deltas)
    assert horizontal == pytest.approx(float(np.abs(deltas[:, :2]).sum()), rel=1e-12, abs=1e-9)
    assert vertical == pytest.approx(float(np.abs(deltas[:, 2]).sum()), rel=1e-12, abs=1e-9)
    assert climb == pytest.approx(float(deltas[:, 2][deltas[:, 2] > 0].sum()), rel=1e-12, abs=1e-9)
    assert descent == pytest.approx(float(-deltas[:, 2][deltas[:, 2] < 0].sum()), rel=1e-12, abs=1e-9)
    assert climb >= 0.0 and descent >= 0.0


def test_turning_points_by_hand():
    voxels = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 1, 0], [4, 2, 1]])
    assert turning_points(voxels).tolist() == [0, 2, 3, 4]


def test_compare_classic_savings(paper_terrain):
    p = plan(paper_terrain, START, GOAL, UP, PlanOptions(lambda1=0.0, lambda2=1.0), compare_classic=True)
    c = p.classic.metrics
    assert p.classic.savings_pct["time"] == pytest.approx(
        100 * (c.flight_time_s - p.metrics.flight_time_s) / c.flight_time_s
    )
    classic = plan(paper_terrain, START, GOAL, UP)
    assert classic.metrics == c


def test_search_statistics(paper_terrain):
    p = plan(paper_terrain, START, GOAL, DOWN)
    assert p.search.neighborhood == "forward17" and p.search.main_axis == "+x"
    assert p.search.expanded > 0 and p.search.elapsed_ms > 0


# ---- typed errors -------------------------------------------------------------------------


def test_start_and_goal_in_terrain(paper_terrain):
    with pytest.raises(StartBlocked, match="clearance"):
        plan(paper_terrain, (10, 10, 0), GOAL)
    with pytest.raises(GoalBlocked):
        plan(paper_terrain, START, (10, 10, 0))


@pytest.mark.parametrize("point", [(21, 0, 10), (0, -1, 10), (0, 0, 21)], ids=["x", "y", "z"])
def test_out_of_bounds(paper_terrain, point):
    with pytest.raises(OutOfBounds) as err:
        plan(paper_terrain, point, GOAL)
    assert err.value.figures["shape"] == [21, 21, 21]


def test_no_path_when_the_headwind_beats_the_airspeed():
    terrain = voxelise(np.zeros((3, 10)), VoxelParams(z_max_m=60))
    with pytest.raises(NoPath) as err:
        plan(terrain, (0, 1, 3), (9, 1, 3), WindSeries.constant((-7.0, 0.0, 0.0)))
    assert err.value.reason == "wind" and err.value.code == "no_path"


def test_no_path_when_terrain_closes_the_way():
    h = np.zeros((5, 5))
    h[:, 2] = 500.0  # a wall across the whole terrain, above the ceiling
    terrain = voxelise(h, VoxelParams(z_max_m=100))
    with pytest.raises(NoPath) as err:
        plan(terrain, (0, 2, 5), (4, 2, 5))
    assert err.value.reason == "terrain"


def test_expansion_budget(paper_terrain):
    with pytest.raises(SearchLimit) as err:
        plan(paper_terrain, START, GOAL, options=PlanOptions(max_expansions=10))
    assert err.value.limit == "expansions"
    assert err.value.figures["max_expansions"] == 10 and err.value.figures["expanded"] == 10


def test_deadline_is_checked_inside_the_search():
    terrain = voxelise(np.zeros((300, 300)), VoxelParams(z_max_m=400))
    wind = WindSeries.from_samples([(0, (1, 1, 1)), (20, (-1, 1, 0))])
    # The time objective under the paper flight model uses the weak straight-line
    # heuristic: this search needs far more than 5 ms.
    options = PlanOptions(objective="time", neighborhood="full26", flight_model="paper", deadline_s=0.005)
    with pytest.raises(SearchLimit) as err:
        plan(terrain, (0, 0, 2), (299, 299, 38), wind, options)
    assert err.value.limit == "deadline"
    assert 0 < err.value.figures["expanded"] < terrain.free_voxels
    assert err.value.figures["elapsed_ms"] < 1000


@pytest.mark.parametrize(
    "options",
    [
        PlanOptions(lambda1=0.5, lambda2=0.2),
        PlanOptions(lambda1=1.5, lambda2=-0.5),
        PlanOptions(objective="fastest"),
        PlanOptions(neighborhood="six"),
    ],
    ids=["sum", "range", "objective", "neighborhood"],
)
def test_invalid_options(paper_terrain, options):
    with pytest.raises(InvalidRequest):
        plan(paper_terrain, START, GOAL, options=options)


@pytest.mark.parametrize(
    "error",
    [
        NoPath("no way", "wind", expanded=3),
        SearchLimit("budget", "deadline", deadline_s=1.0),
        StartBlocked("in terrain", index=[1, 2, 3]),
        OutOfBounds("off", shape=[2, 2, 2]),
    ],
    ids=["no-path", "search-limit", "start-blocked", "out-of-bounds"],
)
def test_errors_survive_pickling_from_a_worker_process(error):
    import pickle

    back = pickle.loads(pickle.dumps(error))
    assert type(back) is type(error) and str(back) == str(error)
    assert back.figures == error.figures and back.code == error.code
    assert getattr(back, "reason", None) == getattr(error, "reason", None)
    assert getattr(back, "limit", None) == getattr(error, "limit", None)


def test_two_threads_planning_on_one_terrain_get_the_plans_of_one_thread():
    """The terrain's workspace serves one search at a time: threads take turns, so neither reads a path
    out of labels the other's search has just overwritten."""
    import sys
    import threading

    from core.scenarios import hilly_heights

    terrain = voxelise(hilly_heights(40, 40, 150.0), VoxelParams(z_max_m=250))
    rng = np.random.default_rng(5)
    free = np.argwhere(terrain.free != 0)
    pairs = [tuple(map(tuple, free[rng.choice(len(free), 2, replace=False)])) for _ in range(16)]
    wind = WindSeries.from_samples([(0.0, (2.0, 1.0, 0.0)), (15.0, (-1.0, 2.0, 0.0))])
    options = PlanOptions(objective="time")

    def solve(a, b):
        try:
            return plan(terrain, a, b, wind, options).voxels.tolist()
        except PlanningError as exc:
            return type(exc).__name__

    expected = [solve(a, b) for a, b in pairs]
    got: dict[int, object] = {}

    def run(part: int) -> None:
        for n in range(part, len(pairs), 2):
            got[n] = solve(*pairs[n])

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads between every few bytecodes
    try:
        threads = [threading.Thread(target=run, args=(part,)) for part in (0, 1)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(interval)
    assert [got[n] for n in range(len(pairs))] == expected


def test_the_search_stamps_wrap_around_without_changing_a_plan():
    """Each search takes a new generation of stamps; when they run out, the stamps are cleared and the
    count starts again: the searches either side of the wrap give the same plan, and blocked voxels
    stay blocked."""
    from core import kernel
    from core.planner import workspace

    terrain = voxelise(hilly_heights(24, 24, 120.0), VoxelParams(z_max_m=200))
    free = np.argwhere(terrain.free != 0)
    a, b = tuple(int(v) for v in free[0]), tuple(int(v) for v in free[-1])
    wind = WindSeries.from_samples([(0.0, (1.0, 1.0, 0.0)), (10.0, (-1.0, 1.0, 0.0))])
    expected = plan(terrain, a, b, wind, PlanOptions(objective="time"))
    ws = workspace(terrain)
    last = (1 << (31 - kernel.MOVE_BITS)) // 2 - 1  # the last generation a stamp can carry
    ws.generation = last - 2
    generations = []
    for _ in range(4):
        again = plan(terrain, a, b, wind, PlanOptions(objective="time"))
        generations.append(ws.generation)
        assert again.voxels.tolist() == expected.voxels.tolist()
        assert again.metrics == expected.metrics and again.search.expanded == expected.search.expanded
    assert generations == [last - 1, last, 1, 2]  # wrapped after the last one
    assert (ws.meta[terrain.free.reshape(-1) == 0] < 0).all()
