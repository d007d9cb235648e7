"""The paper reproduction (benchmarks/paper.py and its helpers).

The report must be current: it is regenerated here and compared with the committed page as printed.
The helpers are checked against what must hold by construction and against hand-derived figures.
"""

from __future__ import annotations

import importlib
import math
import os
import sys

import numpy as np
import pytest

from core import PlanOptions, VoxelParams, WindSeries, plan, voxelise
from core.scenarios import (
    CALIBRATION_TOLERANCE,
    PAPER_FIXED_GOAL,
    PAPER_FIXED_START,
    PAPER_SHORTEST_TRACK_M,
    PAPER_VARIABLE_GOAL,
    PAPER_VARIABLE_START,
    paper_ensemble,
)

_BENCH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks")


def _load(name):
    if _BENCH not in sys.path:
        sys.path.insert(0, _BENCH)
    return importlib.import_module(name)


paper = _load("paper")
oracles = _load("paper_oracles")
anchor = _load("paper_anchor")


@pytest.fixture(scope="module")
def ensemble():
    return paper_ensemble(3)


@pytest.mark.slow
def test_committed_report_is_current():
    """Regenerate docs/paper-reproduction.md (about a minute on one core) and compare it as printed."""
    text, _, _ = paper.build(log=lambda s: None)
    with open(os.path.join(paper.DOCS, paper.REPORT)) as fh:
        committed = fh.read()
    assert committed == text, "stale: run python benchmarks/paper.py --out docs"


def test_ensemble_is_calibrated_to_the_paper(ensemble):
    assert len(ensemble) == 3
    for pair in ensemble:
        for member, (start, goal) in zip(
            pair,
            ((PAPER_FIXED_START, PAPER_FIXED_GOAL), (PAPER_VARIABLE_START, PAPER_VARIABLE_GOAL)),
            strict=True,
        ):
            terrain = voxelise(member.heights_m, VoxelParams())
            assert member.heights_m.max() == pytest.approx(196.5)
            for index in (PAPER_FIXED_START, PAPER_FIXED_GOAL, PAPER_VARIABLE_START, PAPER_VARIABLE_GOAL):
                assert terrain.is_free(index)
            shortest = plan(terrain, start, goal, None, PlanOptions(objective="distance")).metrics.length_m
            assert shortest == member.shortest_track_m
            target = PAPER_SHORTEST_TRACK_M[member.experiment]
            assert abs(shortest / target - 1) <= CALIBRATION_TOLERANCE
    assert [p[0].seed for p in ensemble] == [p[0].seed for p in paper_ensemble(3)]  # seeded


WINDS = [None, (1.0, 1.0, 1.0), ((1.0, 1.0, 1.0), (-1.0, 1.0, 0.0)), ((1.0, -1.0, 0.0), (-1.0, -1.0, -1.0))]


@pytest.mark.parametrize("which", [0, 1], ids=["fixed-terrain", "variable-terrain"])
@pytest.mark.parametrize("wind", WINDS, ids=["calm", "down", "down-lateral", "lateral-up"])
def test_the_classic_is_the_shortest_of_the_least_energy_band(ensemble, which, wind):
    pair = ensemble[0]
    terrain = voxelise(pair[which].heights_m, VoxelParams())
    start, goal = [(PAPER_FIXED_START, PAPER_FIXED_GOAL), (PAPER_VARIABLE_START, PAPER_VARIABLE_GOAL)][which]
    series = paper.wind_series(wind) or WindSeries.constant()
    classic = plan(terrain, start, goal, series, PlanOptions(flight_model="paper")).metrics
    band = oracles.least_energy_band(terrain, start, goal, series)
    assert classic.distance_energy_j == pytest.approx(band["energy_j"], abs=1e-6)
    assert classic.length_m == pytest.approx(band["track_m"][0], abs=1e-9)
    assert band["track_m"][0] <= band["track_m"][1]
    lo, hi = band["time_s"]
    assert lo - 1e-9 <= classic.flight_time_s <= hi + 1e-9
    # the band's longest path is a real least-energy path of that length
    longest = band["paths"]["longest"]
    assert np.all(terrain.free[tuple(longest.T)])
    steps = np.diff(longest, axis=0) * 10.0
    assert float(np.sqrt((steps**2).sum(1)).sum()) == pytest.approx(band["track_m"][1])
    assert 106 * np.abs(steps[:, :2]).sum() + 340 * np.abs(steps[:, 2]).sum() == pytest.approx(
        band["energy_j"]
    )


def _cases(kind, n):
    return paper.exactness_cases(kind, n, seed=5)


@pytest.mark.parametrize("case", range(8))
def test_exhaustive_weighted_agrees_with_astar_when_the_wind_keeps_its_direction(case):
    """model.md "When the weighted search is exact": winds of one direction and changing strength
    give every move one wind cost at all times, so the node-labelled A* is exact."""
    terrain, start, goal, series, l1, wind_cost = _cases("strong", 8)[case]
    w = np.array(series.vectors_mps[0])
    same = WindSeries.from_samples([(0.0, tuple(w)), (float(series.times_s[1]), tuple(0.5 * w))], "step")
    options = PlanOptions(lambda1=l1, lambda2=round(1 - l1, 10), heuristic="admissible", wind_cost=wind_cost)
    p = plan(terrain, start, goal, same, options)
    g = paper.cost_g(p, same, l1, wind_cost, options)
    best = oracles.exhaustive_weighted(terrain.free.astype(bool), start, goal, same, l1, wind_cost=wind_cost)
    assert g == pytest.approx(best, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("case", range(8))
def test_exhaustive_weighted_is_never_above_astar(case):
    terrain, start, goal, series, l1, wind_cost = _cases("paper", 8)[case]
    options = PlanOptions(lambda1=l1, lambda2=round(1 - l1, 10), heuristic="admissible", wind_cost=wind_cost)
    p = plan(terrain, start, goal, series, options)
    g = paper.cost_g(p, series, l1, wind_cost, options)
    best = oracles.exhaustive_weighted(
        terrain.free.astype(bool), start, goal, series, l1, wind_cost=wind_cost
    )
    assert best <= g * (1 + 1e-9) + 1e-9


def test_track_lengths_decompose_as_derived_by_hand():
    # 10 * (15 + 12*sqrt(2) + 2*sqrt(3)) = 354.347 m: the paper's classic
    assert anchor.length_decompositions(354.35) == [(15, 12, 2)]
    assert 10 * (15 + 12 * math.sqrt(2) + 2 * math.sqrt(3)) == pytest.approx(354.347, abs=1e-3)


def test_the_paper_classic_rebuilt_flies_its_times_under_the_paper_model_only():
    winds = (None, (1.0, 1.0, 1.0), (-1.0, -1.0, -1.0))
    times = (59.058, 48.692, 72.617)
    r = anchor.rebuild(354.35, winds, times)
    assert r.matches
    # one step back along y costs 2 cells of 1060 J, along z 2 levels of 3400 J, above Eq. 7's least
    least = 106 * 10 * (20 + 12) + 340 * 10 * 11
    assert r.energies_j == [least + 2 * 1060, least + 2 * 3400]
    assert {anchor.backward_steps(ms) for ms, _ in r.matches} == {1}
    assert not anchor.rebuild(354.35, winds, times, flight_model="wind_triangle").matches


def test_the_paper_best_fixed_wind_path_rebuilt_is_energy_optimal():
    r = anchor.rebuild(319.74, ((1.0, 1.0, 1.0),), (43.126,))
    assert r.energies_j == [106 * 10 * (20 + 12) + 340 * 10 * 11]


def test_time_objective_never_slower_and_classic_never_beaten_on_energy(ensemble):
    result = paper.run_experiment(ensemble[0], lambdas=(1.0, 0.6, 0.0), band=False)
    for table, name in paper.CASES:
        rows = result[(table, name)]["rows"]
        fastest = next(r for r in rows if r["method"] == paper.TIME)["metrics"].flight_time_s
        for r in rows:
            if r["neighborhood"] == "forward17":
                assert fastest <= r["metrics"].flight_time_s * (1 + 1e-9), (table, name, r["method"])
                assert r["metrics"].distance_energy_j >= rows[0]["metrics"].distance_energy_j - 1e-6
