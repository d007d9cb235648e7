"""The paper's own paths, rebuilt from the track lengths it prints.

Sun et al. 2020 do not publish their terrain or their paths, only each path's track length and
flight time (Tables 1-2).  A path on the 10 m lattice is a sequence of the ``forward17`` moves, and
its track length is ``10 * (a + b*sqrt(2) + c*sqrt(3))`` m for ``a`` unit, ``b`` face-diagonal and
``c`` body-diagonal moves.  Printed to 0.01 m, a length fixes ``(a, b, c)`` (the three square roots
are linearly independent over the rationals, and the search below finds every solution within the
rounding; lengths are matched within one unit of the last printed digit, since the paper prints
320.71 m and 320.70 m for two rows of one time and energy).  Under a constant wind a path's
flight time depends only on how many moves of each
direction it has, not on their order (model.md "Flight time and metrics"), so a printed time tests
a move multiset directly: this module enumerates every multiset of ``forward17`` moves that has the
paper's length and joins its endpoints, flies it with ``core.measure_path`` and keeps those whose
times round to the paper's.

    python benchmarks/paper_anchor.py

prints the decomposition, the matching multisets and their Eq. 7 energies for every row of the
paper's Tables 1-2.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from functools import cache

import numpy as np

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from core import Aircraft, VoxelParams, WindSeries  # noqa: E402
from core.planner import measure_path  # noqa: E402
from core.scenarios import PAPER_FIXED_GOAL, PAPER_FIXED_START  # noqa: E402

#: forward17 with +x as the main axis (model.md "Search"): x forward or stay, y and z free.
MOVES = tuple(
    (di, dj, dk) for di in (0, 1) for dj in (-1, 0, 1) for dk in (-1, 0, 1) if (di, dj, dk) != (0, 0, 0)
)
ROOT = {1: 1.0, 2: math.sqrt(2.0), 3: math.sqrt(3.0)}

DOWN, UP = (1.0, 1.0, 1.0), (-1.0, -1.0, -1.0)

#: The paper's Table 1 (classic A*) and Table 2 (improved A*): (row, λ1, wind, track m, energy J,
#: flight time s, savings % of track, energy, time).  Table 1's energies are not Eq. 7's (model.md).
PAPER_TABLE1 = (
    ("classic", 1.0, None, 354.35, 5758.2, 59.058),
    ("classic", 1.0, DOWN, 354.35, 5758.2, 48.692),
    ("classic", 1.0, UP, 354.35, 5758.2, 72.617),
)
PAPER_TABLE2 = (
    ("improved", 0.8, DOWN, 328.49, 5412.4, 44.457, 7.30, 6.01, 8.70),
    ("improved", 0.8, UP, 328.49, 5412.4, 68.456, 7.30, 6.01, 5.73),
    ("improved", 0.6, DOWN, 320.71, 5342.2, 43.267, 9.49, 7.22, 11.1),
    ("improved", 0.6, UP, 327.53, 5444.2, 68.413, 7.57, 5.45, 5.79),
    ("improved", 0.4, DOWN, 320.70, 5342.2, 43.267, 9.49, 7.22, 11.1),
    ("improved", 0.4, UP, 320.70, 5342.2, 67.534, 9.49, 7.22, 7.00),
    ("improved", 0.2, DOWN, 319.74, 5374.0, 43.126, 9.76, 6.67, 11.4),
    ("improved", 0.2, UP, 336.31, 5543.6, 70.348, 5.09, 3.73, 3.12),
    ("improved", 0.0, DOWN, 328.02, 5458.8, 44.481, 7.43, 5.20, 8.65),
    ("improved", 0.0, UP, 358.27, 6876.2, 74.252, -1.11, -19.4, -2.25),
)


def length_decompositions(
    track_m: float, cell_m: float = 10.0, tol_m: float = 0.0105
) -> list[tuple[int, int, int]]:
    """Every ``(a, b, c)`` of unit, face-diagonal and body-diagonal moves whose track
    ``cell_m * (a + b*sqrt(2) + c*sqrt(3))`` is within ``tol_m`` metres of ``track_m`` (the paper
    prints 0.01 m, so half of that plus float slack)."""
    n = track_m / cell_m
    out = []
    for c in range(int(n / ROOT[3]) + 1):
        for b in range(int((n - c * ROOT[3]) / ROOT[2]) + 1):
            a = round(n - c * ROOT[3] - b * ROOT[2])
            if a >= 0 and abs(cell_m * (a + b * ROOT[2] + c * ROOT[3]) - track_m) <= tol_m:
                out.append((a, b, c))
    return out


def _cls(move: tuple[int, int, int]) -> int:
    return sum(1 for d in move if d)


def _signatures(delta: tuple[int, int, int], composition: tuple[int, int, int], winds: tuple) -> dict:
    """Every distinct (flight time in each of ``winds``, Eq. 7 energy, backward steps) of the move
    multisets with ``composition = (a, b, c)`` that sum to ``delta``, each with one multiset
    ``{move: count}`` that has it.

    Under a constant wind a move's time, its energy and whether it steps back are all the path
    needs, so multisets that agree on them are merged as the enumeration goes (keys rounded to
    1e-9 s and J: sums of the same terms in another order).
    """
    per_move = []
    for m in MOVES:
        path = np.array([(0, 0, 0), m], dtype=np.int64)
        times = tuple(fly(path, w).flight_time_s for w in winds)
        per_move.append((times, fly(path, None).distance_energy_j, int(m[1] < 0 or m[2] < 0)))

    @cache
    def tail(index: int, rest: tuple[int, int, int], counts: tuple[int, int, int]) -> dict:
        if index == len(MOVES):
            return {((0.0,) * len(winds), 0.0, 0): ()} if rest == (0, 0, 0) and counts == (0, 0, 0) else {}
        if max(abs(r) for r in rest) > sum(counts):
            return {}  # each move changes each coordinate by at most one
        move = MOVES[index]
        k = _cls(move) - 1
        times, energy, back = per_move[index]
        out: dict = {}
        for n in range(counts[k] + 1):
            nxt = tuple(r - n * d for r, d in zip(rest, move, strict=True))
            if nxt[0] < 0:  # x never decreases (forward17's main axis)
                break
            left = list(counts)
            left[k] -= n
            for (ts, e, b), rep in tail(index + 1, nxt, tuple(left)).items():
                key = (
                    tuple(round(t + n * u, 9) for t, u in zip(ts, times, strict=True)),
                    round(e + n * energy, 9),
                    b + n * back,
                )
                out.setdefault(key, ((move, n),) + rep if n else rep)
        return out

    return {key: dict(rep) for key, rep in tail(0, tuple(delta), tuple(composition)).items()}


def lattice_path(start: tuple[int, int, int], multiset: dict) -> np.ndarray:
    """A voxel path from ``start`` that takes the moves of ``multiset`` in a fixed order (sorted by
    move); under a constant wind any order flies alike."""
    steps = [m for m in sorted(multiset) for _ in range(multiset[m])]
    return np.cumsum(np.array([start] + steps, dtype=np.int64), axis=0)


def fly(voxels: np.ndarray, wind, flight_model: str = "paper", params: VoxelParams | None = None):
    """``core.measure_path`` of ``voxels`` at the paper's settings (Va 6 m/s, r1 106, r2 340 J/m)."""
    series = WindSeries.constant(wind) if wind is not None else WindSeries.constant()
    return measure_path(params or VoxelParams(), voxels, series, Aircraft(), flight_model)[0]


def backward_steps(multiset: dict) -> int:
    """How many moves step back along y or z (x cannot: it is forward17's main axis)."""
    return sum(n for (_, dj, dk), n in multiset.items() if dj < 0 or dk < 0)


@dataclass(frozen=True)
class Rebuilt:
    """The paths that fit one printed row: its ``(a, b, c)``, and every move multiset of that
    composition whose flight times round to the printed ones (one representative per distinct Eq. 7
    energy and backward-step count)."""

    track_m: float
    winds: tuple
    times_s: tuple
    composition: tuple[int, int, int] | None
    candidates: int
    matches: tuple  # (multiset, metrics per wind)

    @property
    def energies_j(self) -> list[float]:
        return sorted({round(ms[1][0].distance_energy_j, 6) for ms in self.matches})


def rebuild(track_m: float, winds: tuple, times_s: tuple, flight_model: str = "paper") -> Rebuilt:
    """The fixed-wind transit's move multisets of length ``track_m`` whose times under ``winds``
    (constant vectors or None) round, at the paper's three decimals, to ``times_s``."""
    delta = tuple(g - s for g, s in zip(PAPER_FIXED_GOAL, PAPER_FIXED_START, strict=True))
    comps = length_decompositions(track_m)
    matches: list = []
    total = 0
    for comp in comps:
        signatures = _signatures(delta, comp, tuple(winds))
        total += len(signatures)
        for (times, _, _), ms in sorted(signatures.items()):
            if all(round(t, 3) == p for t, p in zip(times, times_s, strict=True)):
                path = lattice_path(PAPER_FIXED_START, ms)
                metrics = [fly(path, w, flight_model) for w in winds]
                if all(round(m.flight_time_s, 3) == p for m, p in zip(metrics, times_s, strict=True)):
                    matches.append((ms, metrics))
    comp = comps[0] if len(comps) == 1 else None
    return Rebuilt(track_m, winds, times_s, comp, total, tuple(matches))


def paper_rows() -> list[tuple]:
    """Every flight time of Tables 1-2 to be matched: ``(label, λ1, track, winds, times)``; the
    classic's three winds are matched together (one path under all three)."""
    rows = [
        (
            "classic A* (Table 1)",
            1.0,
            354.35,
            tuple(r[2] for r in PAPER_TABLE1),
            tuple(r[5] for r in PAPER_TABLE1),
        )
    ]
    for _, l1, wind, track, _, t, *_ in PAPER_TABLE2:
        rows.append((f"improved A*, λ1 = {l1:.1f}", l1, track, (wind,), (t,)))
    return rows


def _wind_name(w) -> str:
    return "no wind" if w is None else "[" + ",".join(f"{v:g}" for v in w) + "]"


def anchor_md() -> str:
    """docs/paper-anchor.md: every row of Tables 1-2 rebuilt, beside the paper's times."""
    L = [
        "# The paper's paths, rebuilt from its track lengths",
        "",
        "Generated by `python benchmarks/paper_anchor.py --out docs` (a few minutes; it uses only the "
        "flight physics of `core.measure_path`, never the search, so a change of the search kernel "
        "cannot make it stale). See the module's docstring for the method: each printed track length "
        "fixes the numbers (a, b, c) of unit, face-diagonal and body-diagonal moves; every multiset of "
        "`forward17` moves of that composition that joins [1,6,7] to [21,18,18] is flown at 6 m/s in "
        "the row's wind, and those whose time rounds to the paper's are kept.",
        "",
        "| paper row | track m | (a, b, c) | wind | paper time s | rebuilt, paper's flight model s "
        "| rebuilt, wind triangle s | Eq. 7 energy J of the matches | backward steps |",
        "|---|---:|---|---|---:|---:|---:|---|---|",
    ]
    matched = total = 0
    classic_energies: list = []
    for label, _, track, winds, times in paper_rows():
        r = rebuild(track, winds, times)
        comps = sorted({tuple(int(n) for n in _composition(ms)) for ms, _ in r.matches})
        for k, (w, t) in enumerate(zip(winds, times, strict=True)):
            total += 1
            if r.matches:
                matched += 1
                ms, metrics = r.matches[0]
                ours = f"{metrics[k].flight_time_s:.3f}"
                tri = f"{fly(lattice_path(PAPER_FIXED_START, ms), w, 'wind_triangle').flight_time_s:.3f}"
            else:
                ours = tri = "none matches"
            L.append(
                f"| {label} | {track:.2f} | {', '.join(str(c) for c in comps) or '-'} | {_wind_name(w)} | "
                f"{t:.3f} | {ours} | {tri} | {', '.join(f'{e:.0f}' for e in r.energies_j) or '-'} | "
                f"{', '.join(str(b) for b in sorted({backward_steps(ms) for ms, _ in r.matches})) or '-'} |"
            )
        if label.startswith("classic"):
            classic_energies = r.energies_j
    L += [
        "",
        f"{matched} of {total} printed flight times are flown, to the printed 0.001 s, by a lattice path "
        "of the printed length under the paper's flight model. The classic A*'s 354.35 m matches only "
        "multisets with one backward step, of Eq. 7 energy "
        f"{' or '.join(f'{e:.0f}' for e in classic_energies)} J, "
        f"above the {_least_energy_j():.0f} J (Eq. 7's least for these endpoints) that every matching "
        "improved path of λ1 = 0.8-0.2 has: the paper's classic "
        "path was not energy-optimal, so it was not one of the classic's ties.",
        "",
    ]
    return "\n".join(L)


def _least_energy_j() -> float:
    a = Aircraft()
    dx, dy, dz = (abs(g - s) * 10.0 for g, s in zip(PAPER_FIXED_GOAL, PAPER_FIXED_START, strict=True))
    return a.r1_j_per_m * (dx + dy) + a.r2_j_per_m * dz


def _composition(ms: dict) -> tuple[int, int, int]:
    counts = [0, 0, 0]
    for m, n in ms.items():
        counts[_cls(m) - 1] += n
    return (counts[0], counts[1], counts[2])


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=None, help="write paper-anchor.md under this folder")
    args = ap.parse_args(argv)
    text = anchor_md()
    if args.out:
        with open(os.path.join(args.out, "paper-anchor.md"), "w") as fh:
            fh.write(text)
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
