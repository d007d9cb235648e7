"""The lattice bounds (model.md "The lattice distance", "The lattice time bound", "The lattice weighted
bound"): admissible against the independent oracle (plain Dijkstra in oracle.py) and consistent step
by step, on random terrains and winds; each check is shown to catch a bound 5 % too high."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from core import PlanOptions, VoxelParams, WindSeries, kernel, voxelise
from core.flight import zermelo_time
from core.planner import lattice_duals, prepare_search
from tests.core import oracle
from tests.core.test_optimality import terrains, vectors, winds

CELL, DZ = 10.0, 10.0
AIRSPEED = 6.0
#: Relative slack for rounding: a bound is sums of products of the step times, a path sums them.
RTOL = 1e-9
#: The default aircraft's Eq. 7 coefficients (J/m horizontal, vertical), as the oracle's defaults.
R1_R2 = (106.0, 340.0)
CALM = [(0.0, (0.0, 0.0, 0.0))]


def _bound(terrain, start, goal, samples, options):
    """The kernel's heuristic of a plan from ``start`` to ``goal``, as ``h(node, t)``, and its prep."""
    prep = prepare_search(terrain, start, goal, WindSeries.from_samples(samples), options)
    cost, wind = prep.cost, prep.wind_tables

    def h(node, t):
        e = np.subtract(goal, node)
        return kernel._heuristic(
            cost.heuristic,
            int(e[0]),
            int(e[1]),
            int(e[2]),
            float(t),
            cost.params,
            wind.seg_start_s,
            wind.seg_wind,
            cost.strong_wind,
            cost.free_kind,
            cost.lattice,
        )

    return h, prep


def _shifted(samples, t):
    """The wind seen by a flight leaving at ``t``, as samples from 0."""
    out = [(0.0, oracle.wind_at(samples, t))]
    out += [(ts - t, w) for ts, w in samples if ts > t]
    return out


def _times(samples):
    """Departure times around each wind change."""
    times = {0.0}
    for ts, _ in samples[1:]:
        times.update({max(ts - 3.0, 0.0), max(ts - 0.01, 0.0), ts, ts + 2.0})
    return sorted(times)


def consistency_violations(terrain, start, goal, samples, options, scale=1.0):
    """Steps ``n -> n'`` between free voxels, leaving at the times of :func:`_times`, where
    ``scale*h(n, t) > step time + scale*h(n', t')`` beyond rounding."""
    h, prep = _bound(terrain, start, goal, samples, options)
    free = terrain.free.astype(bool)
    nx, ny, nz = free.shape
    bad = 0
    for node in map(tuple, np.argwhere(free)):
        for t in _times(samples):
            here = scale * h(node, t)
            for d in map(tuple, prep.moves.delta):
                nb = (node[0] + d[0], node[1] + d[1], node[2] + d[2])
                if not (0 <= nb[0] < nx and 0 <= nb[1] < ny and 0 <= nb[2] < nz) or not free[nb]:
                    continue
                delta_m = (d[0] * CELL, d[1] * CELL, d[2] * DZ)
                if options.objective == "distance":
                    step, arrive = math.sqrt(sum(v * v for v in delta_m)), t
                else:
                    step = oracle.step_time(samples, t, delta_m, AIRSPEED, options.flight_model)
                    arrive = t + step
                if math.isinf(step):
                    continue  # the kernel never takes an infeasible step, whatever its objective
                if options.objective == "weighted":
                    step = oracle.weighted_step_cost(
                        d,
                        t,
                        samples,
                        options.lambda1,
                        options.lambda2,
                        CELL,
                        DZ,
                        *R1_R2,
                        scaled=options.wind_cost == "energy_scaled",
                    )
                there = step + scale * h(nb, arrive)
                if here > there + RTOL * max(1.0, there):
                    bad += 1
    return bad


def admissibility_violations(terrain, start, goal, samples, options, scale=1.0, sample=6):
    """Free voxels ``n`` and departure times ``t`` where ``scale*h(n, t)`` of a search from ``start``
    exceeds the oracle's least cost from ``n`` leaving at ``t`` (full26, whose moves do not depend
    on the start; the lattice time bound's start row does); about ``sample`` voxels, evenly spread."""
    h, _ = _bound(terrain, start, goal, samples, options)
    free = terrain.free.astype(bool)
    nodes = np.argwhere(free)
    bad = 0
    for node in map(tuple, nodes[:: max(1, len(nodes) // sample)]):
        for t in _times(samples) if options.objective == "time" else [0.0]:
            wind = {"time": _shifted(samples, t), "weighted": samples}.get(options.objective, CALM)
            best = oracle.dijkstra(
                free,
                node,
                goal,
                objective="weighted" if options.objective == "weighted" else "time",
                samples=wind,
                neighborhood="full26",
                model=options.flight_model,
                lam1=options.lambda1,
                lam2=options.lambda2,
                scaled=options.wind_cost == "energy_scaled",
            )
            if best is None:
                continue
            if options.objective == "distance":
                best *= AIRSPEED  # calm air: track = time x airspeed
            if scale * h(node, t) > best * (1.0 + RTOL) + 1e-12:
                bad += 1
    return bad


def later_arrival_violations(terrain, start, goal, samples, options, times):
    """Free voxels ``n`` and arrival times ``t < t'`` of ``times`` where ``t' + h(n, t')`` is below
    ``t + h(n, t)`` beyond rounding.  A* closes a voxel on its entry of least f: where a later arrival
    has the smaller f it closes the voxel on that arrival, and a search resumed toward another goal
    keeps the later label (model.md "The lattice time bound")."""
    h, _ = _bound(terrain, start, goal, samples, options)
    bad = 0
    for node in map(tuple, np.argwhere(terrain.free.astype(bool))):
        arrivals = [t + h(node, t) for t in times]
        for earlier, later in itertools.pairwise(arrivals):
            if later < earlier - RTOL * max(1.0, earlier):
                bad += 1
    return bad


#: Each example checks every voxel, or runs the oracle from a dozen: fewer examples than elsewhere.
slow = settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)


@slow
@given(
    case=terrains(),
    samples=winds(),
    neighborhood=st.sampled_from(["forward17", "full26"]),
    model=st.sampled_from(["wind_triangle", "paper"]),
)
def test_the_lattice_time_bound_is_consistent(case, samples, neighborhood, model):
    terrain, start, goal = case
    options = PlanOptions(objective="time", neighborhood=neighborhood, flight_model=model)
    assert consistency_violations(terrain, start, goal, samples, options) == 0


@slow
@given(case=terrains(), samples=winds(), model=st.sampled_from(["wind_triangle", "paper"]))
def test_the_lattice_time_bound_is_admissible(case, samples, model):
    terrain, start, goal = case
    options = PlanOptions(objective="time", neighborhood="full26", flight_model=model)
    assert admissibility_violations(terrain, start, goal, samples, options) == 0


@slow
@given(case=terrains(), neighborhood=st.sampled_from(["forward17", "full26"]))
def test_the_lattice_distance_is_consistent_and_admissible(case, neighborhood):
    terrain, start, goal = case
    options = PlanOptions(objective="distance", neighborhood=neighborhood)
    calm = [(0.0, (0.0, 0.0, 0.0))]
    assert consistency_violations(terrain, start, goal, calm, options) == 0
    assert admissibility_violations(terrain, goal, goal, calm, PlanOptions(objective="distance")) == 0


@slow
@given(
    case=terrains(),
    samples=winds(),
    neighborhood=st.sampled_from(["forward17", "full26"]),
    lambda2=st.sampled_from([0.2, 0.5, 0.9]),
)
def test_the_lattice_weighted_bound_is_consistent_and_admissible(case, samples, neighborhood, lambda2):
    terrain, start, goal = case
    weighted = {
        "objective": "weighted",
        "heuristic": "admissible",
        "lambda1": 1 - lambda2,
        "lambda2": lambda2,
        "wind_cost": "energy_scaled",  # where the search takes it
    }
    options = PlanOptions(**weighted, neighborhood=neighborhood)
    assert consistency_violations(terrain, start, goal, samples, options) == 0
    assert (
        admissibility_violations(
            terrain, start, goal, samples, PlanOptions(**weighted, neighborhood="full26")
        )
        == 0
    )


def test_the_aircraft_s_eq_7_coefficients_are_the_oracle_s():
    from core import Aircraft

    assert (Aircraft().r1_j_per_m, Aircraft().r2_j_per_m) == R1_R2


def _open_box(nx=6, ny=5, nz=4, dz=DZ):
    params = VoxelParams(cell_m=CELL, dz_m=dz, z_max_m=(nz - 1) * dz, clearance_m=0.0)
    return voxelise(np.full((ny, nx), -50.0), params)


TURNING = [(0.0, (2.0, 1.0, 0.5)), (4.0, (-1.5, 2.0, 0.0))]


@pytest.mark.parametrize(
    "objective, samples",
    [
        ("distance", CALM),
        ("time", [(0.0, (2.0, -1.0, 0.3))]),
        ("time", TURNING),
        ("weighted", [(0.0, (2.0, -1.0, 0.3))]),
        ("weighted", TURNING),
    ],
    ids=["distance", "time, constant wind", "time, turning wind", "weighted, constant", "weighted, turning"],
)
def test_the_checks_catch_a_bound_five_per_cent_high(objective, samples):
    """Mutation check: the lattice bounds are tight in open air, so scaled by 1.05 they overestimate
    and step over a step's cost, and both checks above must say so."""
    terrain = _open_box()
    start, goal = (0, 0, 0), (5, 4, 3)
    weighted = (
        {"heuristic": "admissible", "lambda1": 0.6, "lambda2": 0.4, "wind_cost": "energy_scaled"}
        if objective == "weighted"
        else {}
    )
    options = PlanOptions(objective=objective, neighborhood="full26", **weighted)
    assert options.objective != "weighted" or _bound(terrain, start, goal, samples, options)[
        1
    ].cost.heuristic == (kernel.H_LATTICE_WEIGHTED)
    assert consistency_violations(terrain, start, goal, samples, options) == 0
    assert admissibility_violations(terrain, start, goal, samples, options, sample=25) == 0
    assert consistency_violations(terrain, start, goal, samples, options, scale=1.05) > 0
    assert admissibility_violations(terrain, start, goal, samples, options, scale=1.05, sample=25) > 0


@pytest.mark.parametrize(
    "wind_cost, heuristic", [("energy_scaled", kernel.H_LATTICE_WEIGHTED), ("paper", kernel.H_WEIGHTED)]
)
def test_the_lattice_weighted_bound_serves_the_energy_scaled_wind_cost(wind_cost, heuristic):
    """With the paper's wind cost the lattice weighted bound is within a few % of lambda1 x Eq. 9
    (model.md "The lattice weighted bound"): the search takes lambda1 x Eq. 9 alone there."""
    options = PlanOptions(heuristic="admissible", lambda1=0.6, lambda2=0.4, wind_cost=wind_cost)
    _, prep = _bound(_open_box(), (0, 0, 0), (5, 4, 3), TURNING, options)
    assert prep.cost.heuristic == heuristic


@pytest.mark.parametrize("dz", [10.0, 4.0, 25.0], ids=["cubic", "flat levels", "tall levels"])
def test_the_lattice_distance_is_the_free_space_shortest_track(dz):
    """In open air the lattice distance is exact: the oracle's shortest track from every voxel."""
    terrain = _open_box(dz=dz)
    goal = (5, 4, 3)
    h, _ = _bound(terrain, (0, 0, 0), goal, [(0.0, (0.0, 0.0, 0.0))], PlanOptions(objective="distance"))
    free = terrain.free.astype(bool)
    for node in map(tuple, np.argwhere(free)):
        best = oracle.dijkstra(
            free,
            node,
            goal,
            objective="time",
            samples=[(0.0, (0.0, 0.0, 0.0))],
            neighborhood="full26",
            dz=dz,
        )
        assert h(node, 0.0) == pytest.approx(best * AIRSPEED, rel=1e-12)


@settings(max_examples=200, deadline=None)
@given(wind=vectors)
def test_the_duals_are_feasible_and_tighter_than_zermelo(wind):
    """Every dual vertex keeps each move within its step time (so the bound never overestimates a
    step, in floating point), and the bound is never below the free-space Zermelo bound."""
    terrain = _open_box()
    goal = (5, 4, 3)
    samples = [(0.0, wind)]
    h, prep = _bound(terrain, (0, 0, 0), goal, samples, PlanOptions(objective="time", neighborhood="full26"))
    delta_m = prep.moves.delta * np.array([CELL, CELL, DZ])
    speeds = prep.wind_tables.speed[:, 0]
    step = np.where(speeds > 0, prep.moves.length_m / np.where(speeds > 0, speeds, 1.0), np.inf)
    duals = lattice_duals(delta_m, step)
    assume(len(duals) > 0)
    assert np.all(duals @ delta_m[np.isfinite(step)].T <= step[np.isfinite(step)])
    if math.sqrt(sum(w * w for w in wind)) < AIRSPEED:
        for node in [(0, 0, 0), (2, 3, 1), (5, 0, 3), (0, 4, 2)]:
            e = np.subtract(goal, node) * np.array([CELL, CELL, DZ])
            free_space = zermelo_time(
                *e, 0.0, prep.wind_tables.seg_start_s, prep.wind_tables.seg_wind, AIRSPEED
            )
            assert h(node, 0.0) >= free_space * (1.0 - 1e-12)


def test_the_lattice_bound_expands_fewer_voxels_for_the_same_plan():
    """Same path as the free-space bounds, with fewer expansions, on a hilly terrain."""
    from core.planner import search_path
    from core.scenarios import hilly_heights

    terrain = voxelise(hilly_heights(40, 30, 150.0, hills=6, seed=1), VoxelParams(z_max_m=200.0))
    start, goal = (1, 1, 8), (38, 27, 10)
    wind = WindSeries.from_samples(TURNING)
    weighted = PlanOptions(
        objective="weighted", heuristic="admissible", lambda1=0.6, lambda2=0.4, wind_cost="energy_scaled"
    )
    for options in (PlanOptions(objective="time"), PlanOptions(objective="distance"), weighted):
        options = replace(options, neighborhood="full26")
        lattice, lattice_stats = search_path(terrain, start, goal, wind, options, bound="lattice")
        free, free_stats = search_path(terrain, start, goal, wind, options, bound="free_space")
        assert np.array_equal(lattice, free)
        assert lattice_stats.expanded < free_stats.expanded


#: A wind as fast as the 6 m/s airspeed blows east until 5 s, then (0, 1, 2) m/s: in the spell every
#: move that can be flown loses ground toward the west, a negative rate for the duals that point there.
EAST_SPELL = [(0.0, (6.0, 0.0, 0.0)), (5.0, (0.0, 1.0, 2.0))]


@pytest.mark.parametrize(
    "goal, neighborhood",
    [((0, 0, 2), "full26"), ((0, 1, 3), "full26"), ((2, 1, 1), "full26"), ((0, 0, 2), "forward17")],
    ids=["above", "north, up", "east", "above, forward17"],
)
def test_a_later_arrival_never_lowers_the_lattice_time_bounds_f(goal, neighborhood):
    """The lattice time bound counts each earlier wind segment's gain along a dual at its best rate,
    never below 0.  A rate below 0 (where every feasible move loses ground) made the bound the larger
    the earlier a voxel was reached: over this spell t + h fell by up to 2.6 s as the arrival came
    later, at hundreds of (voxel, time) pairs for each of these goals."""
    params = VoxelParams(cell_m=CELL, dz_m=DZ, z_max_m=3 * DZ, clearance_m=0.0)
    terrain = voxelise(np.zeros((2, 3)), params)
    options = PlanOptions(objective="time", neighborhood=neighborhood)
    times = list(np.linspace(0.0, 7.0, 57))
    assert later_arrival_violations(terrain, (0, 0, 1), goal, EAST_SPELL, options, times) == 0


def _least_by_bases(a, b, c):
    """The oracle of ``min c.x, a x = b, x >= 0`` for ``c >= 0``: every basic solution (columns
    linearly independent, the rest 0) solved, the least feasible kept (``inf`` for none); for the
    small programmes of the tests."""
    m, n = a.shape
    best = math.inf
    for k in range(min(m, n) + 1):
        for cols in itertools.combinations(range(n), k):
            support = a[:, cols]
            if k and np.linalg.matrix_rank(support) < k:
                continue
            x = np.linalg.lstsq(support, b, rcond=None)[0] if k else np.zeros(0)
            if np.allclose(support @ x, b, atol=1e-9) and (x >= -1e-9).all():
                best = min(best, float(c[list(cols)] @ x))
    return best


@settings(max_examples=150, deadline=None)
@given(
    m=st.integers(1, 4),
    n=st.integers(1, 9),
    seed=st.integers(0, 2**32 - 1),
    reachable=st.booleans(),
)
def test_the_simplex_finds_the_least_cost_and_a_feasible_dual(m, n, seed, reachable):
    from core.movecount import least_cost_dual

    rng = np.random.default_rng(seed)
    a = rng.integers(-3, 4, size=(m, n)).astype(float)
    b = a @ rng.integers(0, 3, size=n) if reachable else rng.integers(-4, 5, size=m).astype(float)
    c = rng.integers(0, 5, size=n).astype(float)
    best = _least_by_bases(a, b, c)
    solved = least_cost_dual(a, b, c)
    if best == math.inf:
        assert solved is None
        return
    assert solved is not None
    value, y = solved
    assert value == pytest.approx(best, rel=1e-9, abs=1e-9)
    assert (y @ a <= c + 1e-9).all()  # dual feasible ...
    assert y @ b == pytest.approx(value, rel=1e-9, abs=1e-9)  # ... and as good: optimal


def test_the_start_row_is_exact_at_the_start_in_open_air():
    """From the start, before the wind turns, the bound is the least time of a lattice path in free
    space across the change (model.md "From the start"): the programme's value, which the vertices
    alone stay below, checked against every basis of it, and never above the oracle's flight."""
    from core.movecount import start_dual

    terrain = _open_box(nx=9, ny=7, nz=4)
    start, goal = (0, 0, 0), (8, 6, 3)
    samples = [(0.0, (3.0, 1.0, 0.0)), (4.0, (-2.0, 3.0, 0.0))]
    options = PlanOptions(objective="time", neighborhood="full26")
    h, prep = _bound(terrain, start, goal, samples, options)
    seg_start, seg_wind = WindSeries.from_samples(samples).segments()
    delta_m = prep.moves.delta * np.array([CELL, CELL, DZ])
    step = np.array(
        [[oracle.step_time([(0.0, w)], 0.0, d, AIRSPEED, "wind_triangle") for w in seg_wind] for d in delta_m]
    )
    offset = np.subtract(goal, start) * np.array([CELL, CELL, DZ])
    # the programme: last-segment moves, the first segment's moves within its 4 s, and idle time
    columns = [np.r_[d, 0.0] for d in delta_m] + [
        np.r_[d, s] for d, s in zip(delta_m, step[:, 0], strict=True)
    ]
    a = np.array([*columns, [0.0, 0.0, 0.0, 1.0]]).T
    c = np.r_[step[:, 1], np.zeros(len(delta_m) + 1)]
    least = 4.0 + _least_by_bases(a, np.r_[offset, 4.0], c)
    assert h(start, 0.0) == pytest.approx(least, rel=1e-9)
    assert start_dual(delta_m, step, seg_start, offset) is not None
    vertices_only = (4.0 - 0.0) + max(
        0.0, float((prep.cost.lattice.duals[:-1] @ offset - 4.0 * prep.cost.lattice.rate[:-1, 0]).max())
    )
    assert vertices_only < least - 1e-6  # the case the row is for
    flown = oracle.dijkstra(terrain.free.astype(bool), start, goal, objective="time", samples=samples)
    assert h(start, 0.0) <= flown * (1 + RTOL)


def test_the_checks_catch_a_start_row_five_per_cent_high(monkeypatch):
    """Mutation check: the start row pushed 5 % out of its polyhedron overestimates, and the checks
    above must say so."""
    from core import planner

    terrain = _open_box(nx=9, ny=7, nz=4)
    start, goal = (0, 0, 0), (8, 6, 3)
    samples = [(0.0, (3.0, 1.0, 0.0)), (4.0, (-2.0, 3.0, 0.0))]
    options = PlanOptions(objective="time", neighborhood="full26")
    assert consistency_violations(terrain, start, goal, samples, options) == 0
    onto = planner._onto_polyhedron
    # the start row is the one row projected alone; the vertices are computed (and cached) in a batch
    monkeypatch.setattr(
        planner, "_onto_polyhedron", lambda y, d, tau: 1.05 * y if len(y) == 1 else onto(y, d, tau)
    )
    planner._cached_duals.cache_clear()
    violations = consistency_violations(terrain, start, goal, samples, options)
    violations += admissibility_violations(terrain, start, goal, samples, options, sample=60)
    planner._cached_duals.cache_clear()
    assert violations > 0
