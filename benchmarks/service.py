"""End-to-end speed of the service: real uvicorn + worker pool on loopback, a concurrent httpx client.

Uploads a 400 x 400 x 60 terrain, then drives plans on it for a bounded time
with 1 and then 2 workers, and prints the latency percentiles, throughput, errors
and the server-side search time beside the end-to-end time.  Latency is measured
with as many clients as workers (no queueing in it); throughput both there and at
saturation (two clients per worker).  Not a test: it prints a table.

    python benchmarks/service.py [--seconds 15] [--objective weighted]

Targets: e2e p50 <= 1.3 x search p50 + 15 ms; throughput(2) >= 1.7 x throughput(1); no errors.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import statistics
import subprocess
import time

import httpx
from _processes import start_service

from core.scenarios import hilly_heights

START, GOAL = [5, 5, 45], [394, 390, 45]


def pct(values: list[float], q: float) -> float:
    """The q-th percentile (nearest rank) of ``values``."""
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q / 100 * len(ordered)) - 1))]


async def drive(url: str, terrain_id: str, concurrency: int, seconds: float, body: dict) -> dict:
    """``concurrency`` clients planning back to back for ``seconds``."""
    e2e_ms: list[float] = []
    search_ms: list[float] = []
    errors: dict[int | str, int] = {}
    limits = httpx.Limits(max_connections=concurrency, max_keepalive_connections=concurrency)
    async with httpx.AsyncClient(base_url=url, timeout=60, limits=limits) as client:
        request = {"terrain_id": terrain_id, **body}
        end = time.perf_counter() + seconds

        async def one_client() -> None:
            while time.perf_counter() < end:
                began = time.perf_counter()
                try:
                    r = await client.post("/v1/plans", json=request)
                except httpx.HTTPError as exc:
                    errors[type(exc).__name__] = errors.get(type(exc).__name__, 0) + 1
                    continue
                elapsed = (time.perf_counter() - began) * 1000
                if r.status_code != 200:
                    errors[r.status_code] = errors.get(r.status_code, 0) + 1
                    continue
                e2e_ms.append(elapsed)
                search_ms.append(r.json()["search"]["elapsed_ms"])

        began = time.perf_counter()
        await asyncio.gather(*(one_client() for _ in range(concurrency)))
        wall = time.perf_counter() - began
    return {
        "n": len(e2e_ms),
        "errors": errors,
        "throughput": len(e2e_ms) / wall,
        "e2e": e2e_ms,
        "search": search_ms,
    }


def run(workers: int, seconds: float, mixes: dict[str, dict], heights: list) -> dict[str, dict]:
    """Start a service with ``workers`` workers and measure each request mix on it."""
    proc, url = start_service({"DOWNWIND_WORKERS": str(workers)}, drop=("DOWNWIND_REDIS_URL",))
    try:
        up = httpx.post(url + "/v1/terrains", json={"heights_m": heights, "z_max_m": 590}, timeout=120)
        up.raise_for_status()
        meta = up.json()
        results = {}
        for name, body in mixes.items():
            # Warm-up: every worker attaches the terrain and allocates its search workspace once.
            asyncio.run(drive(url, meta["terrain_id"], workers, 2.0, body))
            results[name] = asyncio.run(drive(url, meta["terrain_id"], workers, seconds, body))
            # Throughput at saturation: two clients per worker keep one plan queued behind each
            # running one, so no worker idles while its client turns the response around.
            saturated = asyncio.run(drive(url, meta["terrain_id"], 2 * workers, seconds, body))
            results[name]["saturated"] = saturated["throughput"]
            for code, n in saturated["errors"].items():
                results[name]["errors"][code] = results[name]["errors"].get(code, 0) + n
            results[name]["shape"] = meta["shape"]
        return results
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()


WIND = {"samples": [{"t_s": 0, "vector_mps": [1, 1, 1]}, {"t_s": 20, "vector_mps": [-1, 1, 0]}]}
MIXES = {
    # The paper's defaults (classic weights): a short search, so the row measures the service's overhead.
    "paper": {"start": {"index": START}, "goal": {"index": GOAL}, "wind": WIND},
    # λ = (0.6, 0.4) with the admissible heuristic: a search of ~10^5 expansions that dominates the time.
    "admissible": {
        "start": {"index": START},
        "goal": {"index": GOAL},
        "wind": WIND,
        "weights": {"lambda1": 0.6, "lambda2": 0.4},
        "heuristic": "admissible",
    },
    "time": {"start": {"index": START}, "goal": {"index": GOAL}, "wind": WIND, "objective": "time"},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="measured time per row, s")
    parser.add_argument(
        "--mix",
        action="append",
        choices=list(MIXES),
        help="request mix(es) to measure (default: paper and admissible)",
    )
    args = parser.parse_args()
    mixes = {m: MIXES[m] for m in (args.mix or ["paper", "admissible"])}
    heights = hilly_heights(400, 400, 400.0, hills=40, seed=7).tolist()
    # Other work on the machine skews a 2-core benchmark badly: say how busy it was.
    load_before = os.getloadavg()[0]
    by_workers = {w: run(w, args.seconds, mixes, heights) for w in (1, 2)}

    shape = by_workers[1][next(iter(mixes))]["shape"]
    print(
        f"\nservice benchmark: terrain {shape['nx']}x{shape['ny']}x{shape['nz']}, {args.seconds:g} s "
        "per row, "
        f"latency with clients = workers, in-process store, {os.cpu_count()} cores"
    )
    print(f"machine load average (1 min): {load_before:.2f} before, {os.getloadavg()[0]:.2f} after")
    head = (
        f"{'mix':>10} {'workers':>7} {'plans':>6} {'errors':>6} {'plans/s':>8} {'e2e p50':>8} {'p95':>8} "
        f"{'p99':>8} {'search p50':>10} {'overhead p50':>12} {'target p50':>10} {'saturated/s':>11}"
    )
    print(head)
    print("-" * len(head))
    for name in mixes:
        for w in (1, 2):
            r = by_workers[w][name]
            if not r["e2e"]:
                print(
                    f"{name:>10} {w:>7} {0:>6} {sum(r['errors'].values()):>6}"
                    f"  no successful plan: {r['errors']}"
                )
                continue
            e2e, search = r["e2e"], r["search"]
            overhead = statistics.median(a - b for a, b in zip(e2e, search, strict=True))
            target = 1.3 * statistics.median(search) + 15
            print(
                f"{name:>10} {w:>7} {r['n']:>6} {sum(r['errors'].values()):>6} {r['throughput']:>8.2f} "
                f"{pct(e2e, 50):>6.1f}ms {pct(e2e, 95):>6.1f}ms {pct(e2e, 99):>6.1f}ms "
                f"{statistics.median(search):>8.1f}ms {overhead:>10.1f}ms {target:>8.1f}ms"
                f" {r['saturated']:>11.2f}{'' if pct(e2e, 50) <= target else '  (p50 over target)'}"
            )
    print()
    for name in mixes:
        one, two = by_workers[1][name], by_workers[2][name]
        if one["throughput"] > 0:
            print(
                f"{name:>10}: throughput 2 workers / 1 worker = {two['throughput'] / one['throughput']:.2f} "
                f"(clients = workers), {two['saturated'] / one['saturated']:.2f} (saturated); target >= 1.7"
            )
        for w, r in ((1, one), (2, two)):
            if r["errors"]:
                print(f"{name:>10}: errors with {w} worker(s): {r['errors']}")


if __name__ == "__main__":
    main()
