"""Two versions of the kernel, A/B: the dense searches of the 400x400x60 benchmark terrain.

Each round runs one child process per version, alternating A and B, so that
whatever else the machine does falls on both alike; each child builds the
terrain, warms the kernel up and reports the median search time of each
configuration.  The table gives, per configuration, the median over rounds of
those medians and B's change against A, and checks that both versions return
the same path (length and expansions).  A benchmark, not a test.

    git archive <commit> core benchmarks | tar -x -C /tmp/a   # the version to compare against
    taskset -c 0 python benchmarks/kernel_ab.py --a /tmp/a --b . --rounds 5

``--energy`` adds the energy objective (the 40 kg spraying hexacopter, its climb limits) to the
configurations, ``--profile`` gives the wind a height profile (the power law's defaults: each step
flies the wind of the voxel it leaves, model.md "Wind"), and ``--only`` keeps the configurations
whose label starts with one of its words.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
WIND_SAMPLES = [(0.0, (1.0, 1.0, 1.0)), (20.0, (-1.0, 1.0, 0.0))]
#: (label, objective, lambda1, lambda2, heuristic), as benchmarks/search.py.
CONFIGS = [
    ("weighted classic (1,0)", "weighted", 1.0, 0.0, "paper"),
    ("weighted (0.6,0.4) admissible", "weighted", 0.6, 0.4, "admissible"),
    ("time", "time", 1.0, 0.0, "paper"),
    ("distance (calm)", "distance", 1.0, 0.0, "paper"),
]
NEIGHBORHOODS = ("forward17", "full26")
TRANSITS = ("400x400x60 open", "400x400x60 hills")


ENERGY_CONFIG = ("energy (hexacopter)", "energy", 1.0, 0.0, "paper")


def worker(root: str, repeat: int, energy: bool, profile: bool, only: list[str]) -> None:
    sys.path[:0] = [str(Path(root).resolve()), str(HERE)]
    from _terrains import TERRAINS

    import core

    aircraft = core.Aircraft.of_profile("spraying_hex_40kg")
    configs = [
        c for c in CONFIGS + ([ENERGY_CONFIG] if energy else []) if not only or c[0].split()[0] in only
    ]

    wind = core.WindSeries.from_samples(WIND_SAMPLES)
    if profile:
        from core.windfield import HeightProfile

        wind = wind.with_profile(HeightProfile())
    rows = {}
    terrain = None
    for name in TRANSITS:
        spec = TERRAINS[name]
        terrain = terrain or spec.build()  # both transits fly over the same terrain
        for nb in NEIGHBORHOODS:
            for label, objective, l1, l2, heuristic in configs:
                extra = {"aircraft": aircraft} if objective == "energy" else {}
                options = core.PlanOptions(
                    objective=objective, lambda1=l1, lambda2=l2, heuristic=heuristic, neighborhood=nb, **extra
                )
                w = None if objective == "distance" else wind
                core.plan(terrain, spec.start, spec.goal, w, options)  # compile, page faults
                times = []
                for _ in range(repeat):
                    p = core.plan(terrain, spec.start, spec.goal, w, options)
                    times.append(p.search.elapsed_ms)
                rows[f"{name} | {label} | {nb}"] = {
                    "ms": statistics.median(times),
                    "expanded": p.search.expanded,
                    "length_m": p.metrics.length_m,
                }
    print("RESULT " + json.dumps(rows))


def run(root: str, repeat: int, energy: bool, profile: bool, only: list[str]) -> dict:
    flags = (
        (["--energy"] if energy else [])
        + (["--profile"] if profile else [])
        + [arg for word in only for arg in ("--only", word)]
    )
    proc = subprocess.run(
        [sys.executable, __file__, "--worker", root, "--repeat", str(repeat), *flags],
        capture_output=True,
        text=True,
        check=False,
    )
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[len("RESULT ") :])
    raise SystemExit(f"{root}: {proc.stderr.strip()[-2000:]}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--a", help="source root of version A (has core/)")
    parser.add_argument("--b", help="source root of version B")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--repeat", type=int, default=5, help="searches per configuration and child")
    parser.add_argument("--energy", action="store_true", help="also the energy objective")
    parser.add_argument("--profile", action="store_true", help="a wind with a height profile")
    parser.add_argument(
        "--only", action="append", default=[], help="only configurations whose label starts with this word"
    )
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.worker, args.repeat, args.energy, args.profile, args.only)
        return
    runs: dict[str, list[dict]] = {"a": [], "b": []}
    for r in range(args.rounds):
        for version in ("a", "b") if r % 2 == 0 else ("b", "a"):
            runs[version].append(
                run(getattr(args, version), args.repeat, args.energy, args.profile, args.only)
            )
            print(f"round {r + 1}/{args.rounds}: {version} done", file=sys.stderr)
    print(
        f"\nA = {args.a}, B = {args.b}; {args.rounds} rounds (ABBA...), median of {args.repeat} "
        "searches per child, then the median over rounds.\n"
    )
    print("| transit | configuration | neighbourhood | A ms | B ms | B / A | same path |")
    print("|---|---|---|---:|---:|---:|---|")
    ratios = []
    for key in runs["a"][0]:
        a = statistics.median(run_[key]["ms"] for run_ in runs["a"])
        b = statistics.median(run_[key]["ms"] for run_ in runs["b"])
        ra, rb = runs["a"][0][key], runs["b"][0][key]
        same = ra["expanded"] == rb["expanded"] and ra["length_m"] == rb["length_m"]
        transit, label, nb = key.split(" | ")
        ratios.append(b / a)
        print(f"| {transit} | {label} | {nb} | {a:,.2f} | {b:,.2f} | {b / a:.3f} | {same} |")
    geo = statistics.geometric_mean(ratios)
    print(f"\nGeometric mean of B / A over the {len(ratios)} configurations: {geo:.3f}")


if __name__ == "__main__":
    main()
