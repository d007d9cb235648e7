"""The energy objective (model.md "Energy and battery"): the kernel's least energy against the
independent time-dependent Dijkstra of energy_oracle.py on small random terrains and winds, with and
without climb limits, and its heuristic admissible and consistent against that oracle (each check
shown to catch a bound 5 % too high)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core import InvalidRequest, NoPath, PlanOptions, VoxelParams, WindSeries, kernel, plan, voxelise
from core.planner import Aircraft, prepare_search, search_path
from core.power import PROFILES, least_power_w
from tests.core import energy_oracle, oracle
from tests.core.test_optimality import terrains, winds

CELL, DZ = 10.0, 10.0
AIRSPEED = 6.0
ZENG = PROFILES["zeng2019_quad"]
#: Slower than the autopilot's defaults, so that the small terrains' climbs are limited.
CLIMB, DESCENT = 1.0, 0.8
#: Relative slack for rounding: the kernel and the oracle sum the same steps' energies differently.
RTOL = 1e-9


def _aircraft(limited: bool) -> Aircraft:
    return Aircraft(
        airspeed_mps=AIRSPEED,
        mass_kg=ZENG.mass_kg,
        power=ZENG.power,
        max_climb_mps=CLIMB if limited else None,
        max_descent_mps=DESCENT if limited else None,
    )


def _limits(limited: bool) -> dict[str, float]:
    return {"max_climb": CLIMB, "max_descent": DESCENT} if limited else {}


def _oracle_optimum(terrain, start, goal, samples, limited, neighborhood):
    energy, _ = energy_oracle.least_energy(
        terrain.free.astype(bool),
        start,
        goal,
        samples,
        AIRSPEED,
        ZENG.power.power_w,
        ZENG.mass_kg,
        neighborhood=neighborhood,
        **_limits(limited),
    )
    return energy


def _time_free(cost):
    """``cost`` with its time bound replaced by 0: the heuristic is then ``m g x max(z_goal - z, 0)``
    alone, consistent and independent of the time, so the A* keeps the Dijkstra's labels under any
    wind (model.md "The energy objective", "When it is exact")."""
    params = cost.params.copy()
    params[kernel.P_H_WEIGHT] = 0.0
    return cost._replace(heuristic=kernel.H_WEIGHTED, params=params)


def _check_against_the_oracle(terrain, start, goal, samples, limited, neighborhood):
    """The plan's path is legal and draws, by the oracle's measure, the energy the plan reports; in a
    wind constant in time that is the oracle's least.  Under any wind the search with the time-free
    heuristic (:func:`_time_free`) keeps the oracle's label at every voxel and so ends at its energy."""
    options = PlanOptions(objective="energy", neighborhood=neighborhood, aircraft=_aircraft(limited))
    wind = WindSeries.from_samples(samples)
    expected = _oracle_optimum(terrain, start, goal, samples, limited, neighborhood)
    try:
        got = plan(terrain, start, goal, wind, options)
    except NoPath:
        assert expected == math.inf, "the kernel found no path where the oracle did"
        return
    assert expected < math.inf, "the kernel found a path where the oracle did not"
    assert tuple(got.voxels[0]) == start and tuple(got.voxels[-1]) == goal
    assert all(terrain.free[tuple(v)] for v in got.voxels)
    allowed = set(oracle.moves(neighborhood, start, goal))
    assert all(tuple(int(c) for c in s) in allowed for s in np.diff(got.voxels, axis=0))

    def along(voxels):
        energy, _ = energy_oracle.path_energy(
            voxels.tolist(), samples, AIRSPEED, ZENG.power.power_w, ZENG.mass_kg, **_limits(limited)
        )
        return energy

    assert got.metrics.energy_wh * 3600.0 == pytest.approx(along(got.voxels), rel=RTOL)
    if len(samples) == 1:
        assert along(got.voxels) == pytest.approx(expected, rel=RTOL)
    prep = prepare_search(terrain, start, goal, wind, options)
    _, labelled = _expansions(terrain, prep, _time_free(prep.cost), start, goal)
    assert along(labelled) == pytest.approx(expected, rel=RTOL)


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(
    case=terrains(),
    samples=winds(),
    limited=st.booleans(),
    neighborhood=st.sampled_from(["forward17", "full26"]),
)
def test_the_energy_objective_equals_the_oracle(case, samples, limited, neighborhood):
    """Least energy as the oracle finds it in a wind constant in time; under a changing wind (strong
    ones included) the plan's measured energy is the oracle's along its path, and with a heuristic
    that does not depend on the time the search keeps the oracle's one label per voxel."""
    terrain, start, goal = case
    _check_against_the_oracle(terrain, start, goal, samples, limited, neighborhood)


def test_a_later_arrival_in_a_changing_wind_can_draw_less():
    """Energy is not FIFO, and the time bound depends on the time: here the kernel closes (0, 2, 1)
    with the label that arrives after the vertical gust (more energy so far, less to go) where the
    Dijkstra keeps the one that arrives in it (model.md "When it is exact").  The two searches then
    differ, and each path's energy is what its search reports."""
    terrain = voxelise(np.zeros((7, 5)), VoxelParams(cell_m=CELL, dz_m=DZ, z_max_m=2 * DZ, clearance_m=0.0))
    samples = [(0.0, (0.0, 0.0, 0.0)), (3.0, (0.0, -3.0, -5.0)), (8.0, (0.0, 0.0, 0.0))]
    start, goal = (0, 0, 1), (0, 3, 1)
    _check_against_the_oracle(terrain, start, goal, samples, False, "forward17")
    got = plan(
        terrain,
        start,
        goal,
        WindSeries.from_samples(samples),
        PlanOptions(objective="energy", neighborhood="forward17", aircraft=_aircraft(False)),
    )
    expected = _oracle_optimum(terrain, start, goal, samples, False, "forward17")
    assert got.metrics.energy_wh * 3600.0 < expected * (1.0 - 1e-3)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(case=terrains(), samples=winds(changing=False), limited=st.booleans())
def test_no_other_objective_draws_less(case, samples, limited):
    """In a constant wind (a static graph, where label-setting is exact) the time objective's path,
    measured, never draws less than the energy objective's."""
    terrain, start, goal = case
    wind = WindSeries.from_samples(samples)
    aircraft = _aircraft(limited)
    try:
        energy = plan(terrain, start, goal, wind, PlanOptions(objective="energy", aircraft=aircraft))
    except NoPath:
        return
    for objective in ("time", "distance"):
        other = plan(terrain, start, goal, wind, PlanOptions(objective=objective, aircraft=aircraft))
        assert energy.metrics.energy_wh <= other.metrics.energy_wh * (1.0 + RTOL)


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(case=terrains(), samples=winds(), neighborhood=st.sampled_from(["forward17", "full26"]))
def test_the_time_objective_under_climb_limits_equals_the_oracle(case, samples, neighborhood):
    """model.md "Climb and descent limits": the search's steps are slowed as the metrics' are, and
    its time bound with the vertical floor keeps it exact.  The oracle at 1 W and no mass counts
    seconds."""
    terrain, start, goal = case
    options = PlanOptions(objective="time", neighborhood=neighborhood, aircraft=_aircraft(True))
    expected, _ = energy_oracle.least_energy(
        terrain.free.astype(bool),
        start,
        goal,
        samples,
        AIRSPEED,
        1.0,
        0.0,
        neighborhood=neighborhood,
        **_limits(True),
    )
    try:
        got = plan(terrain, start, goal, WindSeries.from_samples(samples), options)
    except NoPath:
        assert expected == math.inf, "the kernel found no path where the oracle did"
        return
    assert got.metrics.flight_time_s == pytest.approx(expected, rel=RTOL)


def test_an_aircraft_without_an_energy_model_is_refused():
    terrain = voxelise(np.zeros((4, 4)), VoxelParams(z_max_m=30.0))
    with pytest.raises(InvalidRequest) as caught:
        plan(terrain, (0, 0, 1), (3, 3, 1), None, PlanOptions(objective="energy"))
    assert caught.value.figures["field"] == "objective"


# ------------------------------------------------------------------------------------------ the heuristic


def _bound(terrain, start, goal, samples, options):
    """The kernel's energy heuristic of a plan from ``start`` to ``goal`` as ``h(node, t)`` (J)."""
    prep = prepare_search(terrain, start, goal, WindSeries.from_samples(samples), options)
    cost, wind = prep.cost, prep.wind_tables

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
            wind.seg_start_s,
            wind.seg_wind,
            cost.strong_wind,
            cost.free_kind,
            cost.lattice,
        )

    return h, prep


def _times(samples):
    times = {0.0}
    for ts, _ in samples[1:]:
        times.update({max(ts - 3.0, 0.0), max(ts - 0.01, 0.0), ts, ts + 2.0})
    return sorted(times)


def _shifted(samples, t):
    out = [(0.0, oracle.wind_at(samples, t))]
    out += [(ts - t, w) for ts, w in samples if ts > t]
    return out


def _oracle_cost(options):
    """The oracle's (power W or curve, mass kg) whose energy is the objective's cost: the aircraft's
    for the energy objective; 1 W and no mass for the time objective, whose cost is then seconds."""
    a = options.aircraft
    if options.objective == "time":
        return 1.0, 0.0
    return a.power.power_w, a.mass_kg


def consistency_violations(terrain, start, goal, samples, options, scale=1.0):
    """Steps ``n -> n'`` leaving at the times of :func:`_times` where
    ``scale*h(n, t) > step energy + scale*h(n', t')`` beyond rounding (the oracle's step energy)."""
    h, prep = _bound(terrain, start, goal, samples, options)
    a = options.aircraft
    limits = {"max_climb": a.limits_mps[0], "max_descent": a.limits_mps[1]}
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
                step, dt = energy_oracle.step_energy(
                    samples,
                    t,
                    (d[0] * CELL, d[1] * CELL, d[2] * DZ),
                    AIRSPEED,
                    *_oracle_cost(options),
                    **limits,
                )
                if math.isinf(step):
                    continue
                there = step + scale * h(nb, t + dt)
                if here > there + RTOL * max(1.0, there):
                    bad += 1
    return bad


def admissibility_violations(terrain, start, goal, samples, options, scale=1.0, sample=6):
    """Free voxels ``n`` and departure times ``t`` where ``scale*h(n, t)`` of a search from ``start``
    exceeds the oracle's least energy from ``n`` leaving at ``t`` (full26); about ``sample`` voxels,
    evenly spread, the goal's column and its row at its level (where the bounds are tight: a straight
    climb, a level flight)."""
    h, _ = _bound(terrain, start, goal, samples, options)
    a = options.aircraft
    limits = {"max_climb": a.limits_mps[0], "max_descent": a.limits_mps[1]}
    free = terrain.free.astype(bool)
    nodes = np.argwhere(free)
    column = nodes[(nodes[:, 0] == goal[0]) & (nodes[:, 1] == goal[1])]
    row = nodes[(nodes[:, 1] == goal[1]) & (nodes[:, 2] == goal[2])]
    bad = 0
    for node in map(tuple, np.concatenate([nodes[:: max(1, len(nodes) // sample)], column, row])):
        for t in _times(samples):
            best, _ = energy_oracle.least_energy(
                free, node, goal, _shifted(samples, t), AIRSPEED, *_oracle_cost(options), **limits
            )
            if best == math.inf:
                continue
            if scale * h(node, t) > best * (1.0 + RTOL) + 1e-9:
                bad += 1
    return bad


slow = settings(
    max_examples=20, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)


@slow
@given(
    case=terrains(),
    samples=winds(),
    limited=st.booleans(),
    neighborhood=st.sampled_from(["forward17", "full26"]),
    objective=st.sampled_from(["energy", "time"]),
)
def test_the_heuristic_is_consistent(case, samples, limited, neighborhood, objective):
    """The energy bound, and the time bound with its vertical floor under climb limits."""
    terrain, start, goal = case
    options = PlanOptions(objective=objective, neighborhood=neighborhood, aircraft=_aircraft(limited))
    assert consistency_violations(terrain, start, goal, samples, options) == 0


@slow
@given(case=terrains(), samples=winds(), limited=st.booleans(), objective=st.sampled_from(["energy", "time"]))
def test_the_heuristic_is_admissible(case, samples, limited, objective):
    terrain, start, goal = case
    options = PlanOptions(objective=objective, neighborhood="full26", aircraft=_aircraft(limited))
    assert admissibility_violations(terrain, start, goal, samples, options) == 0


def _open_box(nx=6, ny=5, nz=4):
    params = VoxelParams(cell_m=CELL, dz_m=DZ, z_max_m=(nz - 1) * DZ, clearance_m=0.0)
    return voxelise(np.full((ny, nx), -50.0), params)


TURNING = [(0.0, (2.0, 1.0, 0.5)), (4.0, (-1.5, 2.0, 0.0))]


@pytest.mark.parametrize("objective", ["energy", "time"])
@pytest.mark.parametrize("limited", [False, True], ids=["no limits", "climb limits"])
@pytest.mark.parametrize(
    "samples",
    [[(0.0, (0.0, 0.0, 0.0))], [(0.0, (2.0, -1.0, 0.3))], TURNING],
    ids=["calm", "constant", "turning"],
)
def test_the_checks_catch_a_bound_five_per_cent_high(samples, limited, objective):
    """Mutation check: in open air the bound is tight along some path (the lattice time bound at the
    least power, or the vertical bound where the climb limit holds the UAV back), so scaled by 1.05
    it overestimates and steps over a step's energy, and both checks must say so."""
    terrain = _open_box()
    start, goal = (0, 0, 0), (5, 4, 3)
    options = PlanOptions(objective=objective, neighborhood="full26", aircraft=_aircraft(limited))
    assert consistency_violations(terrain, start, goal, samples, options) == 0
    assert admissibility_violations(terrain, start, goal, samples, options, sample=25) == 0
    assert consistency_violations(terrain, start, goal, samples, options, scale=1.05) > 0
    assert admissibility_violations(terrain, start, goal, samples, options, scale=1.05, sample=25) > 0


def test_the_least_power_is_what_the_slowest_steps_draw():
    """Under climb limits the steps that climb are flown below Va; the heuristic's P_min is the least
    entry of the power table, never above any step's power, and never below the curve's least power
    over [0, Va] (every airspeed flown is at most Va)."""
    terrain = _open_box()
    options = PlanOptions(objective="energy", neighborhood="full26", aircraft=_aircraft(True))
    prep = prepare_search(terrain, (0, 0, 0), (5, 4, 3), WindSeries.from_samples(TURNING), options)
    speeds, powers = prep.wind_tables.speed, prep.wind_tables.power
    least = prep.cost.params[kernel.P_LEAST_POWER]
    assert least == powers[speeds > 0].min()
    assert least >= least_power_w(ZENG.power, AIRSPEED) * (1.0 - 1e-6)
    level = prep.moves.delta[:, 2] == 0
    assert np.any(powers[~level] > powers[level].max())  # the limited climbs draw more than cruise


@pytest.mark.parametrize("objective", ["time", "energy"])
def test_the_vertical_bound_saves_expansions_under_climb_limits(objective):
    """Before the wind's last change only the free-space bound holds, and it ignores the limits; the
    vertical bound tightens it: the same path with fewer expansions than the same search with the
    vertical bound switched off (``P_VERTICAL``)."""
    from core.scenarios import hilly_heights

    terrain = voxelise(hilly_heights(30, 24, 150.0, hills=5, seed=3), VoxelParams(z_max_m=250.0))
    start, goal = (1, 1, 4), (28, 22, 20)
    wind = WindSeries.from_samples([(0.0, (2.0, 1.0, 0.5)), (400.0, (-1.5, 2.0, 0.0))])
    options = PlanOptions(objective=objective, neighborhood="full26", aircraft=_aircraft(True))
    voxels, stats = search_path(terrain, start, goal, wind, options)
    prep = prepare_search(terrain, start, goal, wind, options)
    params = prep.cost.params.copy()
    params[kernel.P_VERTICAL] = 0.0
    loose = prep.cost._replace(params=params)
    with_vertical, path = _expansions(terrain, prep, prep.cost, start, goal)
    without, loose_path = _expansions(terrain, prep, loose, start, goal)
    assert with_vertical == stats.expanded
    assert np.array_equal(path, voxels) and np.array_equal(loose_path, voxels)
    assert with_vertical < without


def _expansions(terrain, prep, cost, start, goal):
    from core.planner import searching

    with searching(terrain) as ws:
        status, expanded, _, ws.heap, _ = kernel.astar(
            ws.grid,
            prep.flat(start),
            prep.flat(goal),
            prep.kernel_moves,
            prep.wind_tables,
            cost,
            prep.labels(ws, ws.next_generation()),
            ws.heap,
            prep.max_expansions,
            math.inf,
        )
        assert status == kernel.FOUND
        return expanded, prep.path(ws, prep.flat(goal))
