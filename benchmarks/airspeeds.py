"""The best airspeed in a matrix: what a choice of airspeeds costs and what it saves (model.md "The
best airspeed", docs/fleet.md).

On the 400x400x60 hills terrain (the fleet benchmark's, plots at 450 m, its wind turning after two
minutes, here at ``--wind-mps``) a matrix of ``--points`` x ``--points`` pairs is planned with the
spraying multirotor profile by ``core.matrix.plan_many``, once at the profile's cruise airspeed and
once with a choice of airspeeds, one after the other, ``--repeat`` times (medians printed: the ratio
holds on a shared machine whose speed moves).  It prints the wall times and their ratio, the
searches, how many pairs chose each airspeed, and what the pairs' own best saves against flying
every pair at the cruise airspeed and against the best single airspeed for the whole matrix (energy
in Wh with ``--select energy``, flight time with ``--select time``).  It checks every cell against
the matrices planned at each airspeed alone and exits non-zero where one differs.  A benchmark, not
a test: it asserts no timing.

    taskset -c 0 python benchmarks/airspeeds.py                       # 8 x 8, 6-21 m/s, energy
    taskset -c 0 python benchmarks/airspeeds.py --points 12 --select time --path waypoints
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import core
from core.matrix import plan_many
from core.planner import at_airspeed

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _terrains import TERRAINS  # noqa: E402
from fleet import plots  # noqa: E402


def turning_wind(speed_mps: float) -> core.WindSeries:
    """The fleet benchmark's wind at ``speed_mps`` (m/s): blowing toward the east-north-east, turning
    toward the north-north-west at 120 s."""
    k = speed_mps / 5**0.5
    return core.WindSeries.from_samples([(0.0, (2 * k, k, 0.0)), (120.0, (-k, 2 * k, 0.0))])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points", type=int, default=8, help="matrix points (default 8: an 8 x 8 matrix)")
    ap.add_argument("--airspeeds", default="6,9,12,15,18,21", help="the choice, m/s (default 6,9,...,21)")
    ap.add_argument("--select", choices=["energy", "time"], default="energy", help="what the best has least")
    ap.add_argument("--path", choices=["waypoints", "legs"], default="legs", help="what a cell measures")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each matrix; medians are printed")
    ap.add_argument("--wind-mps", type=float, default=5.0, help="the wind's speed, m/s (default 5)")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    wind = turning_wind(args.wind_mps)
    speeds = tuple(float(v) for v in args.airspeeds.split(","))

    spec = TERRAINS["400x400x60 hills"]
    terrain = spec.build()
    points = [tuple(p) for p in plots(terrain, args.points, args.seed)]
    cruise = core.Aircraft.of_profile("spraying_hex_40kg")
    one = core.PlanOptions(objective="time", aircraft=replace(cruise, airspeed_select=args.select))
    choice = replace(one, aircraft=replace(one.aircraft, airspeed_choices_mps=speeds))

    def matrix(options: core.PlanOptions) -> list:
        return [plan_many(terrain, p, points, wind, options, path=args.path) for p in points]

    matrix(one)  # compiled and loaded before timing
    walls: dict[str, list[float]] = {"one": [], "choice": []}
    last: dict[str, list] = {}
    for _ in range(args.repeat):
        for name, options in (("one", one), ("choice", choice)):
            began = time.perf_counter()
            last[name] = matrix(options)
            walls[name].append(time.perf_counter() - began)
    at_cruise, chosen = last["one"], last["choice"]

    def figure(m: core.PathMetrics) -> float:
        return m.energy_wh if args.select == "energy" else m.flight_time_s

    # every cell is the matrix's at its airspeed alone, and with legs the least of them (ties to the
    # lower airspeed; a lattice cell's airspeed is ranked on legs this does not measure)
    alone = {v: matrix(at_airspeed(one, v)) for v in speeds}
    cells = [(r, c) for r in range(len(points)) for c in range(len(points)) if r != c]
    consistent = True
    counts: dict[float | None, int] = {v: 0 for v in speeds}
    for r, c in cells:
        v = chosen[r].airspeed_mps[c]
        counts[v] = counts.get(v, 0) + 1
        flown = {s: alone[s][r].metrics[c] for s in sorted(speeds) if alone[s][r].metrics[c] is not None}
        if v is None:  # no airspeed reaches the pair
            consistent &= not flown and chosen[r].errors[c] is not None
            continue
        consistent &= chosen[r].metrics[c] == alone[v][r].metrics[c]
        if args.path == "legs":
            consistent &= v == min(flown, key=lambda s: (figure(flown[s]), s))

    def figures(rows: list) -> dict[tuple[int, int], float]:
        """Each pair's figure, where it has a path."""
        return {(r, c): figure(rows[r].metrics[c]) for r, c in cells if rows[r].metrics[c] is not None}

    best = figures(chosen)
    cruising = figures(at_cruise)
    # the common airspeeds: those that reach every pair the choice reaches
    common = {
        v: sum(f.values()) for v, f in ((v, figures(alone[v])) for v in speeds) if f.keys() == best.keys()
    }
    best_common = min(common, key=common.__getitem__) if common else None
    unit = "Wh" if args.select == "energy" else "s"
    best_on_cruising = sum(best[pair] for pair in cruising)

    one_s, choice_s = statistics.median(walls["one"]), statistics.median(walls["choice"])
    print(
        f"{args.points} x {args.points} matrix on {spec.name} ({len(cells)} pairs off the diagonal), "
        f"spraying_hex_40kg, objective time, path {args.path}, select {args.select}, "
        f"airspeeds {args.airspeeds}, wind {args.wind_mps:g} m/s turning at 120 s"
    )
    print()
    print("| matrix | wall s (median) | searches | pairs with a path | sum over them |")
    print("|---|---:|---:|---:|---:|")
    print(
        f"| at the cruise {cruise.airspeed_mps:g} m/s | {one_s:.2f} | {sum(r.searches for r in at_cruise)} "
        f"| {len(cruising)} | {sum(cruising.values()):.1f} {unit} |"
    )
    print(
        f"| the best of {len(speeds)} airspeeds per pair | {choice_s:.2f} "
        f"| {sum(r.searches for r in chosen)} | {len(best)} | {sum(best.values()):.1f} {unit} |"
    )
    if best_common is not None:
        print(
            f"| the best common airspeed, {best_common:g} m/s | | | {len(best)} "
            f"| {common[best_common]:.1f} {unit} |"
        )
    print()
    print(
        f"choice / one airspeed wall time: {choice_s / one_s:.2f} (runs: "
        + ", ".join(f"{c / o:.2f}" for o, c in zip(walls["one"], walls["choice"], strict=True))
        + ")"
    )
    print(
        "pairs per chosen airspeed: "
        + ", ".join(f"{v if v is None else f'{v:g} m/s'}: {n}" for v, n in counts.items())
    )
    if cruising:
        print(
            f"over the {len(cruising)} pairs the cruise airspeed flies, the pairs' own best saves "
            f"{100 * (1 - best_on_cruising / sum(cruising.values())):.1f} % against it"
        )
    if best_common is not None:
        print(
            f"the pairs' own best saves {100 * (1 - sum(best.values()) / common[best_common]):.1f} % against "
            f"the best common airspeed"
        )
    print(f"every cell the best of the single-airspeed matrices: {'yes' if consistent else 'NO'}")
    return 0 if consistent else 1


if __name__ == "__main__":
    raise SystemExit(main())
