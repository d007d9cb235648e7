"""Reproduce the experiments of Sun et al. 2020, Section 2.4, through Downwind's core.

    python benchmarks/paper.py --out docs     # the report, docs/paper-reproduction.md, and Figures 4-6
    python benchmarks/paper.py --check        # regenerate the report in memory, compare with docs/

Deterministic: every terrain is seeded and calibrated (``core.scenarios.paper_ensemble``), every
search's ties are fixed (model.md "Ties"), and the report holds no timings, so a run on another
machine prints the same page.  The staleness check compares the page as printed (rounded), so float
noise below the printed precision cannot fail it; a change of the kernel that picks another of
several equal paths changes the page, and then the page must be regenerated.

What runs:

* Tables 1-4 on the representative calibrated terrain (the ensemble member whose shortest free
  tracks are nearest the paper's), the paper's value beside ours in every cell the paper gives,
  planned with the paper's flight model (Eq. 11, sign corrected) and the wind triangle beside it;
* the same over a seeded ensemble of calibrated terrains, with the classic A*'s tie band (every
  least-energy path, benchmarks/paper_oracles.py) and sweeps over λ, wind speed, flight model and
  terrain roughness;
* the gap of the weighted search under a changing wind against an exhaustive search;
* the paper's claims, each with the figure that decides it.

The paper's own paths rebuilt from its track lengths are a separate, slower, kernel-independent
script: benchmarks/paper_anchor.py (``--out docs`` writes docs/paper-anchor.md).
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import statistics
import sys
import time

import numpy as np

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from core import PlanOptions, VoxelParams, WindSeries, path_metrics, plan, savings_pct, voxelise  # noqa: E402
from core.flight import wind_cost_term  # noqa: E402
from core.scenarios import (  # noqa: E402
    PAPER_FIXED_GOAL,
    PAPER_FIXED_START,
    PAPER_SHORTEST_TRACK_M,
    PAPER_VARIABLE_GOAL,
    PAPER_VARIABLE_START,
    paper_ensemble,
)

try:
    from benchmarks import paper_oracles  # noqa: E402
except ImportError:  # run as a script
    import paper_oracles  # type: ignore[no-redef]  # noqa: E402

DOCS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "docs")
REPORT = "paper-reproduction.md"

LAMBDAS = (1.0, 0.8, 0.6, 0.4, 0.2, 0.0)
FINE_LAMBDAS = tuple(round(1.0 - 0.05 * i, 2) for i in range(21))
WIND_SCALES = (0.5, 1.0, 1.5, 2.0, 3.0)
ROUGHNESS = (0.5, 1.0, 1.5, 2.0)
ENSEMBLE_SIZE = 16
CHANGE_AT_S = 20.0
MODEL = "paper"  # the reproduction's flight model: the paper's Eq. 11, sign corrected

DOWN, UP = (1.0, 1.0, 1.0), (-1.0, -1.0, -1.0)
#: The paper's lateral vectors, perpendicular to its variable-wind start-goal vector [15, 15, 7].
LAT_A, LAT_B = (1.0, -1.0, 0.0), (-1.0, 1.0, 0.0)

FIXED_WINDS = {"no wind": None, "downwind [1,1,1]": DOWN, "upwind [-1,-1,-1]": UP}
VARIABLE_WINDS = {
    "table3": {
        "upwind [-1,-1,-1] -> lateral [-1,1,0]": (UP, LAT_B),
        "lateral [1,-1,0] -> upwind [-1,-1,-1]": (LAT_A, UP),
    },
    "table4": {
        "downwind [1,1,1] -> lateral [-1,1,0]": (DOWN, LAT_B),
        "lateral [1,-1,0] -> downwind [1,1,1]": (LAT_A, DOWN),
    },
}
CASES = (
    [("table2", w) for w in ("downwind [1,1,1]", "upwind [-1,-1,-1]")]
    + [("table3", w) for w in VARIABLE_WINDS["table3"]]
    + [("table4", w) for w in VARIABLE_WINDS["table4"]]
)

#: The paper's headline savings (%), abstract and Section 3.
PAPER_HEADLINE = {
    "fixed": {"length": 9.76, "energy": 7.22, "time": 11.4},
    "variable": {"length": 27.6, "energy": 33.1, "time": 26.2},
}
#: The paper's Table 1 (track m, energy J, time s) and Table 2 ((λ1, wind) -> track, energy, time,
#: savings % of track, energy, time).
PAPER_T1 = {
    "no wind": (354.35, 5758.2, 59.058),
    "downwind [1,1,1]": (354.35, 5758.2, 48.692),
    "upwind [-1,-1,-1]": (354.35, 5758.2, 72.617),
}
PAPER_T2 = {
    (0.8, "downwind [1,1,1]"): (328.49, 5412.4, 44.457, 7.30, 6.01, 8.70),
    (0.8, "upwind [-1,-1,-1]"): (328.49, 5412.4, 68.456, 7.30, 6.01, 5.73),
    (0.6, "downwind [1,1,1]"): (320.71, 5342.2, 43.267, 9.49, 7.22, 11.1),
    (0.6, "upwind [-1,-1,-1]"): (327.53, 5444.2, 68.413, 7.57, 5.45, 5.79),
    (0.4, "downwind [1,1,1]"): (320.70, 5342.2, 43.267, 9.49, 7.22, 11.1),
    (0.4, "upwind [-1,-1,-1]"): (320.70, 5342.2, 67.534, 9.49, 7.22, 7.00),
    (0.2, "downwind [1,1,1]"): (319.74, 5374.0, 43.126, 9.76, 6.67, 11.4),
    (0.2, "upwind [-1,-1,-1]"): (336.31, 5543.6, 70.348, 5.09, 3.73, 3.12),
    (0.0, "downwind [1,1,1]"): (328.02, 5458.8, 44.481, 7.43, 5.20, 8.65),
    (0.0, "upwind [-1,-1,-1]"): (358.27, 6876.2, 74.252, -1.11, -19.4, -2.25),
}
#: Tables 3-4 are given in the paper's prose (Section 3.2): the classic A* (371.41 m, 6667.8 J and a
#: time per wind) and the best λ of each wind.
PAPER_T34_CLASSIC = {
    "upwind [-1,-1,-1] -> lateral [-1,1,0]": (371.41, 6667.8, 67.182),
    "lateral [1,-1,0] -> upwind [-1,-1,-1]": (371.41, 6667.8, 65.358),
    "downwind [1,1,1] -> lateral [-1,1,0]": (371.41, 6667.8, 54.904),
    "lateral [1,-1,0] -> downwind [1,1,1]": (371.41, 6667.8, 56.974),
}
PAPER_T34 = {
    (0.2, "upwind [-1,-1,-1] -> lateral [-1,1,0]"): (279.74, 4692.6, 52.672, 24.7, 29.6, 21.6),
    (0.0, "lateral [1,-1,0] -> upwind [-1,-1,-1]"): (309.02, 6141.8, 53.152, 16.8, 7.89, 18.7),
    (0.2, "downwind [1,1,1] -> lateral [-1,1,0]"): (268.99, 4463.4, 40.500, 27.6, 33.1, 26.2),
    (0.0, "lateral [1,-1,0] -> downwind [1,1,1]"): (309.02, 6141.8, 45.676, 16.8, 7.89, 19.8),
}

CLASSIC = "classic A*"
PAPER = "improved A* (paper)"
SCALED = "admissible + energy_scaled"
TIME = "time objective"
TIME26 = "time objective, full26"
CLASSIC26 = "classic A*, full26"


# ---------------------------------------------------------------- planning


def wind_series(wind, scale: float = 1.0) -> WindSeries | None:
    """``None`` (calm), a constant vector, or a pair (before, after t = 20 s), times ``scale``."""
    if wind is None:
        return None
    if isinstance(wind[0], (int, float)):
        return WindSeries.constant(tuple(scale * float(v) for v in wind))
    before, after = wind
    return WindSeries.from_samples(
        [(0.0, tuple(scale * v for v in before)), (CHANGE_AT_S, tuple(scale * v for v in after))], "step"
    )


def _options(method: str, l1: float | None, flight_model: str) -> PlanOptions:
    if method == CLASSIC:
        return PlanOptions(flight_model=flight_model)
    if method == CLASSIC26:
        return PlanOptions(flight_model=flight_model, neighborhood="full26")
    if method == PAPER:
        return PlanOptions(lambda1=l1, lambda2=round(1.0 - l1, 10), flight_model=flight_model)
    if method == SCALED:
        return PlanOptions(
            lambda1=l1,
            lambda2=round(1.0 - l1, 10),
            heuristic="admissible",
            wind_cost="energy_scaled",
            flight_model=flight_model,
        )
    if method == TIME:
        return PlanOptions(objective="time", flight_model=flight_model)
    return PlanOptions(objective="time", neighborhood="full26", flight_model=flight_model)


ALL_METHODS = (CLASSIC, PAPER, SCALED, TIME, TIME26, CLASSIC26)


def run_case(
    terrain, start, goal, wind, lambdas=LAMBDAS, flight_model=MODEL, scale=1.0, methods=ALL_METHODS
) -> list[dict]:
    """Plan one (terrain, endpoints, wind) case with every method; savings against this case's
    classic A* (the first row), as in the paper's tables.  Each row also carries the flight time of
    its path under the other flight model."""
    series = wind_series(wind, scale)
    other = "wind_triangle" if flight_model == "paper" else "paper"
    rows = []
    for method in methods:
        for l1 in lambdas if method in (PAPER, SCALED) else (None,):
            if l1 == 1.0:
                continue  # λ1 = 1 is the classic A*
            p = plan(terrain, start, goal, series, _options(method, l1, flight_model), legs=False)
            rows.append(
                {
                    "method": method,
                    "lambda1": l1,
                    "neighborhood": p.search.neighborhood,
                    "metrics": p.metrics,
                    "other_time_s": path_metrics(
                        terrain, p.voxels, series or WindSeries.constant(), PlanOptions().aircraft, other
                    )[0].flight_time_s,
                    "voxels": p.voxels,
                    "expanded": p.search.expanded,
                }
            )
    for row in rows:
        row["savings"] = savings_pct(rows[0]["metrics"], row["metrics"])
    return rows


def terrains_of(pair):
    """The voxel terrains of an ensemble pair: the fixed-wind one and the variable-wind one."""
    return tuple(voxelise(c.heights_m, VoxelParams()) for c in pair)


def run_experiment(pair, lambdas=LAMBDAS, flight_model=MODEL, scale=1.0, methods=ALL_METHODS, band=True):
    """Section 2.4 on one ensemble pair: ``{"table1": {wind: row}, (table, wind): {"rows", "band"}}``."""
    fixed_terrain, variable_terrain = terrains_of(pair)
    out: dict = {"table1": {}}
    for name, wind in FIXED_WINDS.items():
        rows = run_case(
            fixed_terrain, PAPER_FIXED_START, PAPER_FIXED_GOAL, wind, lambdas, flight_model, scale, methods
        )
        out["table1"][name] = rows[0]
        if wind is not None:
            out[("table2", name)] = {"rows": rows}
    for table, cases in VARIABLE_WINDS.items():
        for name, wind in cases.items():
            rows = run_case(
                variable_terrain,
                PAPER_VARIABLE_START,
                PAPER_VARIABLE_GOAL,
                wind,
                lambdas,
                flight_model,
                scale,
                methods,
            )
            out[(table, name)] = {"rows": rows}
    if band:
        for table, name in CASES:
            terrain, start, goal = (
                (fixed_terrain, PAPER_FIXED_START, PAPER_FIXED_GOAL)
                if table == "table2"
                else (variable_terrain, PAPER_VARIABLE_START, PAPER_VARIABLE_GOAL)
            )
            wind = FIXED_WINDS.get(name) or VARIABLE_WINDS.get(table, {}).get(name)
            out[(table, name)]["band"] = paper_oracles.least_energy_band(
                terrain, start, goal, wind_series(wind, scale), flight_model=flight_model
            )
    return out


def _rows(result, table, name, method=None):
    rows = result[(table, name)]["rows"]
    return rows if method is None else [r for r in rows if r["method"] == method]


def best_saving(result, table, name, method, metric="time"):
    """The largest saving (%) of ``metric`` over ``method``'s λ rows of one case."""
    return max(r["savings"][metric] for r in _rows(result, table, name, method))


def band_savings(result, table, name, method):
    """``method``'s best time and track savings against both ends of the classic's tie band: the
    classic that breaks ties toward the shortest track (ours) and the one toward the longest, and
    the least and greatest flight time among least-energy paths."""
    band = result[(table, name)]["band"]
    rows = _rows(result, table, name, method)
    t = min(r["metrics"].flight_time_s for r in rows)
    track = min(r["metrics"].length_m for r in rows)
    lo_t, hi_t = band["time_s"]
    lo_l, hi_l = band["track_m"]
    return {
        "time": (100 * (lo_t - t) / lo_t, 100 * (hi_t - t) / hi_t),
        "length": (100 * (lo_l - track) / lo_l, 100 * (hi_l - track) / hi_l),
    }


# ---------------------------------------------------------------- numbers as printed


def _f(v, nd=2, signed=False) -> str:
    if v is None or (isinstance(v, float) and math.isinf(v)):
        return "-"
    s = f"{v:+.{nd}f}" if signed else f"{v:.{nd}f}"
    zero = f"{0:.{nd}f}"
    return zero if s in (f"+{zero}", f"-{zero}") else s


def _spread(values, nd=1, signed=True) -> str:
    """``median (min to max)`` as printed."""
    v = sorted(values)
    return f"{_f(statistics.median(v), nd, signed)} ({_f(v[0], nd, signed)} to {_f(v[-1], nd, signed)})"


def _share(flags) -> str:
    flags = list(flags)
    return f"{sum(bool(f) for f in flags)} of {len(flags)}"


def _digest(voxels) -> str:
    """A short fingerprint of a voxel path: the report names every drawn path by it, so that a
    figure whose path changed makes the report differ even when the metrics agree."""
    return hashlib.sha1(np.ascontiguousarray(voxels, dtype=np.int64).tobytes()).hexdigest()[:8]


# ---------------------------------------------------------------- Tables 1-4 beside the paper's


def _beside(ours: str, paper) -> str:
    return ours if paper is None else f"{ours} ({paper:g})"


def table1_md(result, fixed_terrain) -> str:
    lines = [
        "| wind (m/s) | track m (paper) | Eq. 7 energy J (paper's energy) | flight time s (paper) "
        "| time, wind triangle s | time, Eq. 11 as printed s | expanded |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    aircraft = PlanOptions().aircraft
    for name, r in result["table1"].items():
        m = r["metrics"]
        wind = FIXED_WINDS[name]
        # Eq. 11 as printed is the corrected form with the wind reversed.
        reversed_wind = WindSeries.constant(tuple(-v for v in wind)) if wind else WindSeries.constant()
        printed = path_metrics(fixed_terrain, r["voxels"], reversed_wind, aircraft, "paper")[0].flight_time_s
        pt, pe, ptime = PAPER_T1[name]
        lines.append(
            f"| {name} | {_beside(_f(m.length_m), pt)} | {_beside(_f(m.distance_energy_j, 0), pe)} "
            f"| {_beside(_f(m.flight_time_s, 3), ptime)} | {_f(r['other_time_s'], 3)} | {_f(printed, 3)} "
            f"| {r['expanded']} |"
        )
    return "\n".join(lines)


def case_md(rows, paper_rows: dict, paper_classic=None) -> str:
    """One case's rows; ``paper_rows`` maps λ1 to the paper's (track, energy, time, savings x3)."""
    lines = [
        "| method | λ1 | track m (paper) | energy J (paper) | time s (paper) | time, wind triangle s "
        "| wind cost | track saved % (paper) | energy saved % (paper) | time saved % (paper) | expanded |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        m, s = r["metrics"], r["savings"]
        p = None
        if r["method"] == CLASSIC:
            p = paper_classic and (*paper_classic, 0.0, 0.0, 0.0)
        elif r["method"] == PAPER:
            p = paper_rows.get(r["lambda1"])
        p = p or (None,) * 6
        l1 = "-" if r["lambda1"] is None else f"{r['lambda1']:.1f}"
        if r["method"] == CLASSIC:
            l1 = "1.0"
        lines.append(
            f"| {r['method']} | {l1} | {_beside(_f(m.length_m), p[0])} "
            f"| {_beside(_f(m.distance_energy_j, 0), p[1])} "
            f"| {_beside(_f(m.flight_time_s, 3), p[2])} | {_f(r['other_time_s'], 3)} | {_f(m.wind_cost, 3)} "
            f"| {_beside(_f(s['length'], 2, True), p[3])} | {_beside(_f(s['energy'], 2, True), p[4])} "
            f"| {_beside(_f(s['time'], 2, True), p[5])} | {r['expanded']} |"
        )
    return "\n".join(lines)


def band_md(band) -> str:
    lo_l, hi_l = band["track_m"]
    lo_t, hi_t = band["time_s"]
    return (
        f"Every least-energy path ({_f(band['energy_j'], 0)} J): track {_f(lo_l)} to {_f(hi_l)} m, "
        f"flight time {_f(lo_t, 3)} to {_f(hi_t, 3)} s (benchmarks/paper_oracles.py)."
    )


def tables_md(result, fixed_terrain) -> str:
    parts = ["### Table 1: the classic A* (λ1 = 1, λ2 = 0)", "", table1_md(result, fixed_terrain), ""]
    titles = {
        "table2": "Table 2: fixed wind, savings against Table 1",
        "table3": "Table 3: upwind-lateral wind, changing at t = 20 s",
        "table4": "Table 4: downwind-lateral wind, changing at t = 20 s",
    }
    for table, title in titles.items():
        parts += [f"### {title}", ""]
        for t, name in CASES:
            if t != table:
                continue
            if table == "table2":
                paper_rows = {l1: v for (l1, w), v in PAPER_T2.items() if w == name}
                classic = PAPER_T1[name]
            else:
                paper_rows = {l1: v for (l1, w), v in PAPER_T34.items() if w == name}
                classic = PAPER_T34_CLASSIC[name]
            parts += [
                f"**{name}**",
                "",
                case_md(_rows(result, table, name), paper_rows, classic),
                "",
                band_md(result[(table, name)]["band"]),
                "",
            ]
    return "\n".join(parts)


# ---------------------------------------------------------------- the ensemble and the sweeps

VARIABLE_CASES = [c for c in CASES if c[0] != "table2"]
FIXED_CASES = [c for c in CASES if c[0] == "table2"]
SWEEP_METHODS = (CLASSIC, PAPER, TIME)


def ensemble_md(results) -> list[str]:
    L = [
        "| case | classic track m: ours | the longest tie | best paper-λ time saved %: vs ours | "
        "vs the slowest tie | best paper-λ track saved %: vs ours | vs the longest tie | "
        "time objective time saved % |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for table, name in CASES:
        bands = [band_savings(r, table, name, PAPER) for r in results]
        L.append(
            f"| {table}: {name} "
            f"| {_spread([_rows(r, table, name)[0]['metrics'].length_m for r in results], 1, False)} "
            f"| {_spread([r[(table, name)]['band']['track_m'][1] for r in results], 1, False)} "
            f"| {_spread([b['time'][0] for b in bands])} | {_spread([b['time'][1] for b in bands])} "
            f"| {_spread([b['length'][0] for b in bands])} | {_spread([b['length'][1] for b in bands])} "
            f"| {_spread([best_saving(r, table, name, TIME) for r in results])} |"
        )
    return L


def lambda_sweep_md(pairs) -> list[str]:
    """Median time saving (%) per λ1 over the ensemble's variable-wind cases."""
    per = {m: {l1: [] for l1 in FINE_LAMBDAS if l1 < 1.0} for m in (PAPER, SCALED)}
    for pair in pairs:
        _, variable_terrain = terrains_of(pair)
        for table, name in VARIABLE_CASES:
            rows = run_case(
                variable_terrain,
                PAPER_VARIABLE_START,
                PAPER_VARIABLE_GOAL,
                VARIABLE_WINDS[table][name],
                FINE_LAMBDAS,
                methods=(CLASSIC, PAPER, SCALED),
            )
            for r in rows[1:]:
                per[r["method"]][r["lambda1"]].append(r["savings"]["time"])
    L = [
        "| λ1 | " + " | ".join(f"{l1:.2f}" for l1 in per[PAPER]) + " |",
        "|---|" + "---:|" * len(per[PAPER]),
    ]
    for m in (PAPER, SCALED):
        L.append(f"| {m} | " + " | ".join(_f(statistics.median(v), 1, True) for v in per[m].values()) + " |")
    return L


def summary(results, cases) -> dict:
    """Medians over members and cases of the best paper-λ and the time objective's time savings."""
    paper = [best_saving(r, t, n, PAPER) for r in results for t, n in cases]
    tobj = [best_saving(r, t, n, TIME) for r in results for t, n in cases]
    return {"paper": paper, "time": tobj}


def sweep_row(label, results) -> str:
    f, v = summary(results, FIXED_CASES), summary(results, VARIABLE_CASES)
    cells = [_spread(f["paper"]), _spread(f["time"]), _spread(v["paper"]), _spread(v["time"])]
    return f"| {label} | " + " | ".join(cells) + " |"


SWEEP_HEAD = [
    "| setting | fixed wind: best paper-λ | fixed wind: time objective | variable wind: best paper-λ "
    "| variable wind: time objective |",
    "|---|---|---|---|---|",
]


# ---------------------------------------------------------------- exactness of the weighted search


def exactness_cases(kind: str, n: int = 39, seed: int = 17):
    """Small seeded cases: a 7 x 5 x 7 grid of random ground, start on the west edge and goal on the
    east, one wind change between 4 and 12 s, λ1 from {0, 0.2, 0.5, 0.8} and both wind costs.
    ``kind="paper"`` draws the two winds from the paper's four vectors, ``"strong"`` draws each
    component uniformly in [-3, 3] m/s."""
    rng = np.random.default_rng([seed, 0 if kind == "paper" else 1])
    vectors = (DOWN, UP, LAT_A, LAT_B)
    out = []
    while len(out) < n:
        terrain = voxelise(rng.uniform(0, 30, size=(5, 7)), VoxelParams(z_max_m=60.0))
        start, goal = (0, int(rng.integers(0, 5)), 5), (6, int(rng.integers(0, 5)), 5)
        if not (terrain.is_free(start) and terrain.is_free(goal)):
            continue
        if kind == "paper":
            a, b = rng.choice(4, size=2, replace=False)
            winds = (vectors[a], vectors[b])
        else:
            winds = (tuple(rng.uniform(-3, 3, 3)), tuple(rng.uniform(-3, 3, 3)))
        change = float(rng.uniform(4, 12))
        series = WindSeries.from_samples([(0.0, winds[0]), (change, winds[1])], "step")
        out.append(
            (
                terrain,
                start,
                goal,
                series,
                float(rng.choice([0.0, 0.2, 0.5, 0.8])),
                str(rng.choice(["paper", "energy_scaled"])),
            )
        )
    return out


def exactness_gaps(kind: str, n: int = 39) -> list[float]:
    """The gap (%) of the admissible weighted A* above the exhaustive optimum of G, per case."""
    gaps = []
    for terrain, start, goal, series, l1, wind_cost in exactness_cases(kind, n):
        options = PlanOptions(
            lambda1=l1, lambda2=round(1.0 - l1, 10), heuristic="admissible", wind_cost=wind_cost
        )
        p = plan(terrain, start, goal, series, options, legs=False)
        g = cost_g(p, series, l1, wind_cost, options)
        best = paper_oracles.exhaustive_weighted(
            terrain.free.astype(bool), start, goal, series, l1, wind_cost=wind_cost
        )
        gaps.append(100.0 * (g - best) / best if best > 0 else 0.0)
    return gaps


def cost_g(p, series: WindSeries, l1: float, wind_cost: str, options: PlanOptions) -> float:
    """G (Eq. 6) of a planned path, from its steps and the wind at each step's start time."""
    if wind_cost == "paper":
        return l1 * p.metrics.distance_energy_j + (1.0 - l1) * p.metrics.wind_cost
    total = 0.0  # energy_scaled: each step's wind term times r1 x its length (model.md)
    deltas = np.diff(p.voxels, axis=0) * np.array([10.0, 10.0, 10.0])
    for t0, d in zip(p.arrival_s[:-1], deltas, strict=True):
        length = float(np.sqrt((d**2).sum()))
        total += wind_cost_term(*series.at(float(t0)), *(d / length)) * options.aircraft.r1_j_per_m * length
    return l1 * p.metrics.distance_energy_j + (1.0 - l1) * total


# ---------------------------------------------------------------- Figures 4-6


def _pick(rows, method):
    """The row of ``method`` with the lowest flight time (the paper's "optimal parameters")."""
    cand = [r for r in rows if r["method"] == method]
    return min(cand, key=lambda r: (r["metrics"].flight_time_s, -(r["lambda1"] or 0)))


def _label(r) -> str:
    lam = "" if r["lambda1"] is None else f", λ1={r['lambda1']:.1f}"
    return f"{r['method']}{lam}: {r['metrics'].length_m:.1f} m, {r['metrics'].flight_time_s:.2f} s"


def figure_panels(result):
    """{file name: (title, [(subtitle, [(label, colour, voxels, linestyle)])], which terrain)}.

    The paper's colours: in Figure 4 red for the path planned without wind, purple for the optimal
    downwind path and yellow for the optimal upwind one; in Figures 5-6 red for the path that ignores
    the wind and yellow for the optimal parameters.  Our time objective is added in blue, dashed."""
    t1 = result["table1"]
    fixed = [(f"no wind: {_label(t1['no wind'])}", "red", t1["no wind"]["voxels"], "-")]
    for wind, colour in (("downwind [1,1,1]", "purple"), ("upwind [-1,-1,-1]", "gold")):
        r = _pick(_rows(result, "table2", wind), PAPER)
        fixed.append((f"{wind.split()[0]}: {_label(r)}", colour, r["voxels"], "-"))
        r = _pick(_rows(result, "table2", wind), TIME)
        fixed.append((f"{wind.split()[0]}: {_label(r)}", "blue", r["voxels"], "--"))
    out = {"fig4_fixed_wind.png": ("Figure 4: fixed wind", [("fixed wind", fixed)], 0)}
    for table, number, what in (("table3", 5, "upwind-lateral"), ("table4", 6, "downwind-lateral")):
        panels = []
        for t, name in CASES:
            if t != table:
                continue
            rows = _rows(result, table, name)
            paths = [(_label(rows[0]), "red", rows[0]["voxels"], "-")]
            r = _pick(rows, PAPER)
            paths.append((_label(r), "gold", r["voxels"], "-"))
            r = _pick(rows, TIME)
            paths.append((_label(r), "blue", r["voxels"], "--"))
            panels.append((name, paths))
        out[f"fig{number}_{what}.png"] = (f"Figure {number}: {what} wind, change at t = 20 s", panels, 1)
    return out


def render_figures(result, terrains, outdir) -> None:
    os.makedirs(outdir, exist_ok=True)
    for name, (title, panels, which) in figure_panels(result).items():
        render_figure(terrains[which], panels, title, os.path.join(outdir, name))


def render_figure(terrain, panels, title, path):
    """``panels``: [(subtitle, [(label, colour, voxels, linestyle)])]; each gives a 3D and an XY panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = terrain.params
    h = terrain.heights_m
    ny, nx = h.shape
    X, Y = np.meshgrid(np.arange(nx) * p.cell_m, np.arange(ny) * p.cell_m)
    fig = plt.figure(figsize=(13, 6.2 * len(panels)))
    widths = np.linspace(5.5, 1.8, max(len(paths) for _, paths in panels))  # coincident paths stay visible
    for n, (subtitle, paths) in enumerate(panels):
        ax = fig.add_subplot(len(panels), 2, 2 * n + 1, projection="3d")
        ax.plot_surface(
            X,
            Y,
            h,
            cmap="terrain",
            alpha=0.55,
            linewidth=0,
            antialiased=True,
            vmin=-0.25 * np.nanmax(h),
            vmax=1.1 * np.nanmax(h),
        )
        for (label, colour, vox, ls), lw in zip(paths, widths, strict=False):
            xyz = vox * np.array([p.cell_m, p.cell_m, p.dz_m])
            ax.plot(xyz[:, 0], xyz[:, 1], xyz[:, 2], color=colour, lw=lw, ls=ls, label=label)
        first = paths[0][2]
        for vox, mk in ((first[0], "o"), (first[-1], "*")):
            x, y, z = vox * np.array([p.cell_m, p.cell_m, p.dz_m])
            ax.scatter([x], [y], [z], color="black", marker=mk, s=60)
        ax.set_xlabel("x, east (m)")
        ax.set_ylabel("y, north (m)")
        ax.set_zlabel("z (m)")
        ax.set_zlim(0, p.z_max_m)
        ax.view_init(elev=32, azim=-120)
        ax.set_title(f"{subtitle}: 3D")
        ax2 = fig.add_subplot(len(panels), 2, 2 * n + 2)
        cs = ax2.contourf(
            X, Y, h, levels=14, cmap="terrain", vmin=-0.25 * np.nanmax(h), vmax=1.1 * np.nanmax(h)
        )
        fig.colorbar(cs, ax=ax2, label="terrain height (m)", shrink=0.85)
        for (label, colour, vox, ls), lw in zip(paths, widths, strict=False):
            ax2.plot(vox[:, 0] * p.cell_m, vox[:, 1] * p.cell_m, color=colour, lw=lw, ls=ls, label=label)
        ax2.plot(first[0, 0] * p.cell_m, first[0, 1] * p.cell_m, "ko", ms=7)
        ax2.plot(first[-1, 0] * p.cell_m, first[-1, 1] * p.cell_m, "k*", ms=12)
        ax2.set_aspect("equal")
        ax2.set_xlabel("x, east (m)")
        ax2.set_ylabel("y, north (m)")
        ax2.set_title(f"{subtitle}: XY projection")
        ax2.legend(loc="upper left", fontsize=7.5, framealpha=0.85)
    fig.suptitle(title, fontsize=13)
    fig.tight_layout()
    fig.savefig(path, dpi=90, metadata={"Software": None})
    plt.close(fig)


# ---------------------------------------------------------------- the paper's claims


def claims_md(results) -> list[str]:
    """Every claim of the paper, decided over the ensemble: how often it held, and the figure."""
    down, up = FIXED_CASES[0][1], FIXED_CASES[1][1]
    L = ["| the paper's claim (where) | held on | the figure that decides it |", "|---|---|---|"]

    def add(claim, flags, figure):
        L.append(f"| {claim} | {_share(flags)} | {figure} |")

    t1 = [r["table1"] for r in results]
    add(
        "the classic A* flies one path whatever the wind (Table 1)",
        [all(np.array_equal(t[w]["voxels"], t["no wind"]["voxels"]) for w in t) for t in t1],
        "terrains with one classic path under all three fixed winds",
    )
    times = [
        [t[w]["metrics"].flight_time_s for w in ("downwind [1,1,1]", "no wind", "upwind [-1,-1,-1]")]
        for t in t1
    ]
    add(
        "on it, downwind is faster and upwind slower than calm (Table 1)",
        [a < b < c for a, b, c in times],
        "downwind / calm / upwind time, s: "
        + f"{_spread([a for a, _, _ in times], 1, False)} / {_spread([b for _, b, _ in times], 1, False)} / "
        + f"{_spread([c for _, _, c in times], 1, False)}",
    )
    for label, name, lams in (
        ("some λ saves track, energy and time under downwind (Table 2)", down, (0.8, 0.6, 0.4, 0.2, 0.0)),
        ("λ1 = 0.8-0.2 save under upwind (Table 2)", up, (0.8, 0.6, 0.4, 0.2)),
    ):
        rows = [[x for x in _rows(r, "table2", name, PAPER) if x["lambda1"] in lams] for r in results]
        add(
            label + ": time",
            [any(x["savings"]["time"] > 1e-9 for x in rs) for rs in rows],
            f"best time saved %: {_spread([max(x['savings']['time'] for x in rs) for rs in rows])}",
        )
        add(
            label + ": track",
            [any(x["savings"]["length"] > 1e-9 for x in rs) for rs in rows],
            f"best track saved %: {_spread([max(x['savings']['length'] for x in rs) for rs in rows])}",
        )
    l0 = [next(x for x in _rows(r, "table2", up, PAPER) if x["lambda1"] == 0.0) for r in results]
    add(
        "λ1 = 0 under upwind is worse in track, energy and time (Table 2)",
        [all(x["savings"][k] < -1e-9 for k in ("length", "energy", "time")) for x in l0],
        "its track / energy / time saved %: "
        + " / ".join(_spread([x["savings"][k] for x in l0]) for k in ("length", "energy", "time")),
    )
    for regime, cases in (("fixed", FIXED_CASES), ("variable", VARIABLE_CASES)):
        h = PAPER_HEADLINE[regime]
        worst_tie = [band_savings(r, t, n, PAPER)["time"][1] for r in results for t, n in cases]
        per_member = {k: [max(best_saving(r, t, n, PAPER, k) for t, n in cases) for r in results] for k in h}
        add(
            f"at best {h['length']} % track, {h['energy']} % energy, {h['time']} % time saved, {regime} wind "
            "(abstract)",
            [per_member["time"][i] >= h["time"] for i in range(len(results))],
            "per terrain, best track / energy / time saved %: "
            + " / ".join(_spread(per_member[k]) for k in ("length", "energy", "time"))
            + f"; time saved against the slowest least-energy classic: {_spread(worst_tie)}",
        )
    var = [best_saving(r, t, n, PAPER) for r in results for t, n in VARIABLE_CASES]
    add(
        "variable wind: the improved A* saves time (Tables 3-4)",
        [v > 1e-9 for v in var],
        f"best paper-λ time saved %: {_spread(var)}",
    )
    energy = [
        x["savings"]["energy"]
        for r in results
        for t, n in CASES
        for x in _rows(r, t, n)
        if x["neighborhood"] == "forward17"
    ]
    add(
        "the improved A* saves distance energy (Tables 2-4)",
        [e > 1e-9 for e in energy],
        f"energy saved % of every forward17 row: at most {_f(max(energy), 2, True)} "
        "(the classic A* is energy-optimal)",
    )
    same = []
    for r in results:
        for t, n in CASES:
            paths = [x["voxels"] for x in _rows(r, t, n, PAPER)]
            same.append(any(np.array_equal(a, b) for i, a in enumerate(paths) for b in paths[i + 1 :]))
    add("different λ can give the same path (Table 4)", same, "cases where two λ give one path")
    ul = [
        next(x for x in _rows(r, "table3", VARIABLE_CASES[0][1], PAPER) if x["lambda1"] == l1)
        for r in results
        for l1 in (0.8, 0.6)
    ]
    add(
        "upwind -> lateral, λ1 = 0.8 and 0.6: track and time fall slightly, energy rises (Section 3.2)",
        [
            x["savings"]["length"] > 1e-9 and x["savings"]["time"] > 1e-9 and x["savings"]["energy"] < -1e-9
            for x in ul
        ],
        f"(terrain, λ) pairs; their time saved %: {_spread([x['savings']['time'] for x in ul])}",
    )
    ratio = [
        _rows(r, t, n, CLASSIC)[0]["expanded"] / _rows(r, t, n, CLASSIC26)[0]["expanded"]
        for r in results
        for t, n in CASES
    ]
    add(
        "17 nodes search faster than 26 (Conclusion 2)",
        [q < 1 for q in ratio],
        f"expanded, classic forward17 / full26: {_spread(ratio, 2, False)}",
    )
    plan_ratio = [
        min(x["expanded"] for x in _rows(r, t, n, PAPER)) / _rows(r, t, n)[0]["expanded"]
        for r in results
        for t, n in CASES
    ]
    add(
        "the improved A* plans faster (Conclusion 1)",
        [q < 1 for q in plan_ratio],
        f"fewest expanded of the paper-λ rows / classic: {_spread(plan_ratio, 2, False)} "
        "(its heuristic overestimates)",
    )
    w1 = [
        (min(x["metrics"].wind_cost for x in _rows(r, t, n, PAPER)), _rows(r, t, n)[0]["metrics"].wind_cost)
        for r in results
        for t, n in CASES
    ]
    add(
        "the wind cost turns the path downwind (Conclusion 3)",
        [a < b - 1e-9 for a, b in w1],
        f"least W1 of the paper-λ rows / classic's: {_spread([a / b for a, b in w1], 2, False)}",
    )
    return L


# ---------------------------------------------------------------- the report


def write_doc(ensemble, results, rep_index, result, terrains, sweeps, gaps) -> str:
    L: list[str] = []
    add = L.append
    rep_f, rep_v = ensemble[rep_index]
    add("# Reproducing Sun et al. 2020, Section 2.4")
    add("")
    add(
        "Generated by `python benchmarks/paper.py --out docs`; do not edit by hand "
        "(`python benchmarks/paper.py --check` tells whether it is current; CI runs it through "
        "`tests/test_paper_reproduction.py`). The paper is Sun et al. 2020, *Path planning of plant "
        "protection UAV based on improved A\\* algorithm under wind conditions*; the model is "
        "[`docs/model.md`](model.md). Its paths rebuilt from its printed track lengths are in "
        "[`paper-anchor.md`](paper-anchor.md). Every number on this page is computed by the script."
    )
    add("")
    add(
        "Settings are the paper's: 10 m cells and levels, 200 m ceiling, one-voxel clearance, the "
        "`paper` side rule, airspeed 6 m/s, r1 = 106 J/m, r2 = 340 J/m, `forward17`, and the paper's "
        'flight model (Eq. 11 with its sign corrected, `flight_model="paper"`, the model under which '
        "the rebuilt paper paths fly the paper's times) with the wind triangle's time beside it. The "
        "paper's 1-based endpoints [1,6,7] -> [21,18,18] and [5,5,8] -> [20,20,15] are our "
        f"{list(PAPER_FIXED_START)} -> {list(PAPER_FIXED_GOAL)} and "
        f"{list(PAPER_VARIABLE_START)} -> {list(PAPER_VARIABLE_GOAL)}. Methods: **classic A\\*** "
        '(λ1 = 1; ties toward the shorter track, model.md "Ties"); **improved A\\* (paper)** (λ1 < 1, '
        "the paper's heuristic and wind cost); **admissible + energy_scaled** (the same λ, λ1·H and the "
        "wind term in joules); **time objective** (least flight time, exact); the last two also with all "
        "26 moves. Savings are `100 * (classic - method) / classic` against the classic in the same wind."
    )
    add("")
    # ---- terrains
    add("## Terrains: a calibrated, seeded ensemble")
    add("")
    fixed_len = [f.shortest_track_m for f, _ in ensemble]
    var_len = [v.shortest_track_m for _, v in ensemble]
    add(
        "The paper's measured terrain is not published; its own paths show how much it constrained: "
        f"the shortest track it reports is {PAPER_SHORTEST_TRACK_M['fixed']} m for the fixed-wind transit "
        f"and {PAPER_SHORTEST_TRACK_M['variable']} m for the variable-wind one, against "
        f"{_f(results[0]['open_air']['fixed'])} m and "
        f"{_f(results[0]['open_air']['variable'])} m in open air. "
        "`core.scenarios.paper_ensemble` builds seeded landforms (a ridge across the start-goal lines "
        "and four smaller hills, peak 196.5 m, the endpoints kept free) and calibrates each one's relief "
        "(`h = 196.5 m * base^gamma`) so that the shortest free `forward17` track between the paper's "
        "endpoints is within 2 % of the paper's; each experiment gets its own exponent (one landform, "
        f"two calibrations). The first {len(ensemble)} seeds that calibrate to both are the ensemble "
        f"(seeds {', '.join(str(f.seed) for f, _ in ensemble)}). Their shortest free tracks: fixed "
        f"{_spread(fixed_len, 1, False)} m, variable {_spread(var_len, 1, False)} m (median, range). "
        f"Tables 1-4 and Figures 4-6 use seed {rep_f.seed}, the member nearest the paper's two tracks "
        f"({_f(rep_f.shortest_track_m)} m and {_f(rep_v.shortest_track_m)} m; gamma {rep_f.gamma:.3f} and "
        f"{rep_v.gamma:.3f})."
    )
    add("")
    # ---- anchor
    add("## The paper's own numbers")
    add("")
    add(
        "Flown with the paper's flight model, lattice paths built from the paper's printed track "
        "lengths reproduce its flight times; the wind triangle does not (details, and the command, in "
        "[`paper-anchor.md`](paper-anchor.md)). The paper's energies are not Eq. 7's (model.md), so its "
        "energy column is shown beside ours but cannot be compared."
    )
    add("")
    # ---- ensemble
    add("## Savings over the ensemble, with the classic's tie band")
    add("")
    add(
        "Eq. 7 counts horizontal motion as |Δx| + |Δy|, so many paths share the least energy and the "
        "classic A* returns one of them by its tie rule. `benchmarks/paper_oracles.py` finds all of "
        "them (Dijkstra from both ends, then the DAG of least-energy moves) and the extremes among "
        "them: ours breaks ties toward the shortest track; a classic that breaks them toward "
        "axis-aligned steps is just as energy-optimal and flies the longest. The savings are a band "
        "between the two. Figures are median (min to max) over the ensemble, each case's best λ."
    )
    add("")
    L.extend(ensemble_md(results))
    add("")
    # ---- claims
    add("## The paper's claims")
    add("")
    L.extend(claims_md(results))
    add("")
    # ---- sweeps
    add("## Sensitivity")
    add("")
    add(
        f"Time saved % (median and range over {len(ensemble)} terrains and the fixed or the variable "
        "cases) of the best paper-λ row and of the time objective."
    )
    add("")
    L.extend(SWEEP_HEAD)
    for label, res in sweeps["rows"]:
        add(sweep_row(label, res))
    add("")
    add(
        "Roughness divides every hill width of the landform and multiplies the number of small hills "
        "by its square; each roughness is calibrated again, so the constraint stays the paper's "
        "and only the grain changes ("
        + ", ".join(f"{k:g}: {v} terrains" for k, v in sweeps["roughness_sizes"].items())
        + ")."
    )
    add("")
    add("**λ, fine grid.** Median time saved % over the ensemble's variable-wind cases:")
    add("")
    L.extend(sweeps["lambda"])
    add("")
    # ---- exactness
    add("## The weighted search under a changing wind")
    add("")
    add(
        "Under a wind that changes over time the weighted objective is not FIFO and the node-labelled "
        'A\\* can miss the least G (model.md "When the weighted search is exact"). Measured against '
        "an exhaustive search that keeps every (voxel, arrival time) label "
        "(`paper_oracles.exhaustive_weighted`), with the admissible heuristic, on small seeded grids "
        "(7 x 5 x 7 voxels, one change between 4 and 12 s, λ1 in {0, 0.2, 0.5, 0.8}, both wind costs):"
    )
    add("")
    add("| winds | cases | above the optimum | largest gap % |")
    add("|---|---:|---:|---:|")
    for kind, label in (
        ("paper", "the paper's four vectors"),
        ("strong", "components uniform in [-3, 3] m/s"),
    ):
        g = gaps[kind]
        add(f"| {label} | {len(g)} | {sum(x > 1e-9 for x in g)} | {_f(max(g), 2)} |")
    add("")
    # ---- figures
    add("## Figures 4-6")
    add("")
    add(
        "Seed " + str(rep_f.seed) + ", both views (3D and the XY projection), in the paper's colours: "
        "red the path planned without the wind, purple and yellow the optimal downwind and upwind "
        "paths (Figure 4), yellow the optimal parameters (Figures 5-6); blue dashed our time objective. "
        "Each path drawn is listed with a fingerprint of its voxels, so a figure whose paths change "
        "changes this page."
    )
    add("")
    for name, (_, panels, _) in figure_panels(result).items():
        add(f"![{name}](figures/{name})")
        add("")
        for subtitle, paths in panels:
            for label, colour, vox, _ in paths:
                add(f"- {subtitle}, {colour}: {label} (`{_digest(vox)}`)")
        add("")
    # ---- tables
    add(f"## Tables 1-4 on seed {rep_f.seed}, the paper's values in brackets")
    add("")
    add(tables_md(result, terrains[0]))
    add("")
    add("## Regenerate")
    add("")
    add("```")
    add("python benchmarks/paper.py --out docs        # this page and Figures 4-6")
    add("python benchmarks/paper.py --check           # is this page current? (exit 1 if not)")
    add("python benchmarks/paper_anchor.py --out docs # paper-anchor.md: slow, independent of the search")
    add("```")
    add("")
    return "\n".join(L)


# ---------------------------------------------------------------- main


def representative(ensemble) -> int:
    """The member whose two shortest tracks are nearest the paper's (largest relative error)."""

    def err(pair):
        f, v = pair
        return max(
            abs(f.shortest_track_m / PAPER_SHORTEST_TRACK_M["fixed"] - 1),
            abs(v.shortest_track_m / PAPER_SHORTEST_TRACK_M["variable"] - 1),
        )

    return min(range(len(ensemble)), key=lambda i: (err(ensemble[i]), i))


def open_air() -> dict:
    flat = voxelise(np.zeros((21, 21)), VoxelParams())
    d = PlanOptions(objective="distance")
    return {
        "fixed": plan(flat, PAPER_FIXED_START, PAPER_FIXED_GOAL, None, d).metrics.length_m,
        "variable": plan(flat, PAPER_VARIABLE_START, PAPER_VARIABLE_GOAL, None, d).metrics.length_m,
    }


def build(size: int = ENSEMBLE_SIZE, log=print):
    """Everything the report needs: ``(text, result, terrains)``."""
    began = time.perf_counter()
    ensemble = paper_ensemble(size)
    air = open_air()
    results = []
    for pair in ensemble:
        r = run_experiment(pair)
        r["open_air"] = air
        results.append(r)
    log(f"[paper] ensemble of {len(ensemble)}: {time.perf_counter() - began:.0f} s")
    rows = [("as in the paper (wind x1, paper flight model, roughness 1)", results)]
    for scale in WIND_SCALES:
        if scale != 1.0:
            rows.append(
                (
                    f"wind x{scale:g}",
                    [run_experiment(p, scale=scale, methods=SWEEP_METHODS, band=False) for p in ensemble],
                )
            )
    rows.append(
        (
            "flight model: wind triangle",
            [
                run_experiment(p, flight_model="wind_triangle", methods=SWEEP_METHODS, band=False)
                for p in ensemble
            ],
        )
    )
    sizes = {}
    for rough in ROUGHNESS:
        if rough == 1.0:
            continue
        members = paper_ensemble(size, roughness=rough)
        sizes[rough] = len(members)
        rows.append(
            (f"roughness {rough:g}", [run_experiment(p, methods=SWEEP_METHODS, band=False) for p in members])
        )
    log(f"[paper] sweeps: {time.perf_counter() - began:.0f} s")
    sweeps = {"rows": rows, "roughness_sizes": sizes, "lambda": lambda_sweep_md(ensemble)}
    log(f"[paper] λ sweep: {time.perf_counter() - began:.0f} s")
    gaps = {kind: exactness_gaps(kind) for kind in ("paper", "strong")}
    log(f"[paper] exactness: {time.perf_counter() - began:.0f} s")
    i = representative(ensemble)
    terrains = terrains_of(ensemble[i])
    text = write_doc(ensemble, results, i, results[i], terrains, sweeps, gaps)
    return text, results[i], terrains


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=None, help="write paper-reproduction.md and figures/ under this folder")
    ap.add_argument(
        "--check", action="store_true", help="compare with the committed docs/paper-reproduction.md"
    )
    ap.add_argument("--no-figures", action="store_true")
    args = ap.parse_args(argv)
    text, result, terrains = build(log=lambda s: print(s, file=sys.stderr))
    if args.check:
        with open(os.path.join(DOCS, REPORT)) as fh:
            committed = fh.read()
        if committed != text:
            import difflib

            sys.stdout.writelines(
                difflib.unified_diff(
                    committed.splitlines(True), text.splitlines(True), REPORT, "regenerated", n=1
                )
            )
            print(
                "\nthe committed report is stale: run python benchmarks/paper.py --out docs", file=sys.stderr
            )
            return 1
        print("the committed report is current", file=sys.stderr)
        return 0
    if args.out:
        if not args.no_figures:
            render_figures(result, terrains, os.path.join(args.out, "figures"))
        with open(os.path.join(args.out, REPORT), "w") as fh:
            fh.write(text)
        print(f"wrote {os.path.join(args.out, REPORT)}", file=sys.stderr)
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
