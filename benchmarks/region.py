"""Plans on a 50 km x 50 km region: cold, warm and hot tiles, against the same search on a pre-built grid.

A seeded synthetic region (10 m cells, 600 m of relief; generated into a temporary folder, never
committed) is the service's region.  Each transit (1, 3 and 10 km, 30 m above the ground, time
objective, a wind turning after two minutes) is planned by :class:`service.region.RegionRuntime`, the
code a planner worker runs:

- cold: nothing cached (Redis flushed, a new process);
- warm: the tiles in Redis, not in the process (a new process);
- hot (tiles): the tiles in the process, the corridor assembled again;
- hot: the same plan again, with the corridor it grew into kept (``DOWNWIND_WORKER_CORRIDOR_BYTES``);
- grid: the same search with :func:`core.plan` on the corridor's rectangle voxelised beforehand
  (its workspace already allocated), the opponent of "hot".

Each process is new (so memory and caches start empty) and pinned to one CPU with ``taskset``; rows
alternate between modes, and the table gives p50 over the pairs of each length.  A benchmark, not a
test.

    python benchmarks/region.py                   # 50 km region, 3 pairs per length
    python benchmarks/region.py --km 10 --pairs 2 # a quick run
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT)]

CELL_M = 10.0
RELIEF_M = 600.0
UTM = "EPSG:32633"
WEST, NORTH = 400_000.0, 5_300_000.0
WIND = {
    "samples": [{"t_s": 0, "speed_mps": 5, "from_deg": 250}, {"t_s": 120, "speed_mps": 8, "from_deg": 300}]
}


def write_region(path: Path, km: float, seed: int = 11) -> None:
    """A tiled float32 GeoTIFF of ``km`` x ``km`` at 10 m: Gaussian hills of 0.3-4 km over rolling
    ground, scaled to 600 m of relief, written strip by strip (never the whole grid in memory twice)."""
    import rasterio
    from rasterio.transform import from_origin

    n = int(round(km * 1000 / CELL_M))
    rng = np.random.default_rng(seed)
    hills = [
        (rng.uniform(0, n), rng.uniform(0, n), rng.uniform(30, 400), rng.uniform(0.2, 1.0))
        for _ in range(int(6 * km))
    ]
    profile = dict(
        driver="GTiff",
        width=n,
        height=n,
        count=1,
        dtype="float32",
        crs=UTM,
        nodata=-9999.0,
        transform=from_origin(WEST, NORTH, CELL_M, CELL_M),
        tiled=True,
        blockxsize=256,
        blockysize=256,
    )
    strip = 256
    raw_max = 0.0
    with rasterio.open(path, "w", **profile) as dst:
        for pass_ in ("scale", "write"):
            for r0 in range(0, n, strip):
                rows = np.arange(r0, min(r0 + strip, n), dtype=np.float64)[:, None]
                cols = np.arange(n, dtype=np.float64)[None, :]
                h = 40.0 * np.sin(cols / 370.0) * np.cos(rows / 290.0) + 40.0
                for cx, cy, s, a in hills:
                    if abs(rows[0, 0] - cy) > 4 * s and abs(rows[-1, 0] - cy) > 4 * s:
                        continue
                    h = h + a * 300.0 * np.exp(-((cols - cx) ** 2 + (rows - cy) ** 2) / (2 * s * s))
                if pass_ == "scale":
                    raw_max = max(raw_max, float(h.max()))
                else:
                    window = rasterio.windows.Window(0, r0, n, h.shape[0])
                    dst.write((200.0 + h * (RELIEF_M / raw_max)).astype(np.float32), 1, window=window)


def pairs(km_region: float, length_km: float, count: int, seed: int) -> list[tuple[tuple[int, int], ...]]:
    """``count`` start/goal cells ``length_km`` apart, inside the region."""
    rng = np.random.default_rng(seed)
    n = int(round(km_region * 1000 / CELL_M))
    d = length_km * 1000 / CELL_M
    out = []
    while len(out) < count:
        a = rng.uniform(0, 2 * math.pi)
        x0, y0 = rng.uniform(0.05 * n, 0.95 * n, 2)
        x1, y1 = x0 + d * math.cos(a), y0 + d * math.sin(a)
        if 0.02 * n < x1 < 0.98 * n and 0.02 * n < y1 < 0.98 * n:
            out.append(((int(x0), int(y0)), (int(x1), int(y1))))
    return out


# ------------------------------------------------------------------------------------- one process


def child(args: argparse.Namespace) -> None:
    """One measurement in a fresh process: prints a JSON line."""
    from core import plan
    from core.errors import PlanningError
    from core.terrain import BandedTerrain
    from service.execution.process import warm
    from service.region import RegionConfig, RegionRuntime
    from service.schemas import PlanRequest
    from service.settings import Settings
    from service.translate import plan_options, wind_of

    settings = Settings(dem=args.dem, redis_url=args.redis, tile_cells=args.tile)
    runtime = RegionRuntime(RegionConfig.from_settings(settings))
    warm()  # as a planner worker does when it starts: the compiled kernels loaded before any plan
    runtime.warm()
    (i0, j0), (i1, j1) = json.loads(args.pair)
    georef = runtime.region.georeference

    def point(i: int, j: int) -> dict:
        return {"lonlat": list(georef.to_lonlat(i * CELL_M, j * CELL_M)), "alt_m": 30.0, "alt_ref": "agl"}

    request = PlanRequest.model_validate(
        {
            "start": point(i0, j0),
            "goal": point(i1, j1),
            "wind": WIND,
            "objective": "time",
            "aircraft": {"airspeed_mps": 10.0},
            "deadline_s": 600.0,
        }
    )
    out: dict = {}
    for mode in ("first", "tiles", "again"):
        if mode == "tiles":  # tiles in memory, the corridor assembled afresh
            runtime.corridors.clear()
            runtime.corridors.grown.clear()
            # What warm pays for Redis alone: the plan's tiles fetched (one MGET) and decoded again.
            keys = list(runtime.tiles._lru)
            runtime.tiles._lru.clear()
            began = time.perf_counter()
            runtime.tiles.prefetch(keys)
            out["redis_ms"] = (time.perf_counter() - began) * 1000
        began = time.perf_counter()
        try:
            body = runtime.plan_body(f"p_{mode}", request).body
        except PlanningError as exc:
            print(json.dumps({"error": str(exc)}))
            return
        elapsed = time.perf_counter() - began
        out[mode] = {
            "ms": elapsed * 1000,
            "search_ms": body["search"]["elapsed_ms"],
            "expanded": body["search"]["expanded"],
            "flight_time_s": body["metrics"]["flight_time_s"],
            **body["search"]["corridor"],
        }
    out["peak_rss"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    if args.grid:
        # The opponent: the corridor's tiles assembled beforehand into one banded grid (what a pre-built
        # terrain would be), the same search run twice, the second with its workspace allocated.
        t = args.tile
        tiles = dict(runtime.tiles._lru.items())  # this plan's tiles only
        tx0, ty0 = min(k[0] for k in tiles), min(k[1] for k in tiles)
        tx1, ty1 = max(k[0] for k in tiles), max(k[1] for k in tiles)
        w = min((tx1 + 1) * t, runtime.region.nx) - tx0 * t
        h = min((ty1 + 1) * t, runtime.region.ny) - ty0 * t
        heights = np.full((h, w), np.nan)
        lo, count = np.zeros((w, h), np.int32), np.zeros((w, h), np.int32)
        for (tx, ty), tile in tiles.items():
            i0, j0 = tx * t - tx0 * t, ty * t - ty0 * t
            iw, jh = min(t, w - i0), min(t, h - j0)
            heights[j0 : j0 + jh, i0 : i0 + iw] = tile.heights_m[1 : jh + 1, 1 : iw + 1]
            lo[i0 : i0 + iw, j0 : j0 + jh] = tile.band_lo[1 : jh + 1, 1 : iw + 1].T
            count[i0 : i0 + iw, j0 : j0 + jh] = tile.band_count[1 : jh + 1, 1 : iw + 1].T
        terrain = BandedTerrain(heights, runtime.params, lo, count, runtime.params.nz)
        start, goal = body["start"]["index"], body["goal"]["index"]
        s = (start[0] - tx0 * t, start[1] - ty0 * t, start[2])
        g = (goal[0] - tx0 * t, goal[1] - ty0 * t, goal[2])
        options = plan_options(request)
        plan(terrain, s, g, wind_of(request.wind), options)
        began = time.perf_counter()
        result = plan(terrain, s, g, wind_of(request.wind), options)
        out["grid"] = {
            "ms": (time.perf_counter() - began) * 1000,
            "expanded": result.search.expanded,
            "flight_time_s": result.metrics.flight_time_s,
        }
    print(json.dumps(out))


def run_child(args: argparse.Namespace, dem: str, redis_url: str, pair, grid: bool) -> dict:
    cmd = [
        "taskset",
        "-c",
        str(args.cpu),
        sys.executable,
        __file__,
        "--child",
        "--dem",
        dem,
        "--redis",
        redis_url,
        "--pair",
        json.dumps(pair),
        "--tile",
        str(args.tile),
    ]
    if grid:
        cmd.append("--grid")
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        raise RuntimeError(f"the measuring process failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--km", type=float, default=50.0, help="side of the square region, km")
    parser.add_argument("--pairs", type=int, default=3, help="transits per length")
    parser.add_argument("--lengths", default="1,3,10", help="transit lengths, km")
    parser.add_argument("--tile", type=int, default=128)
    parser.add_argument("--cpu", type=int, default=0)
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--dem", help=argparse.SUPPRESS)
    parser.add_argument("--redis", help=argparse.SUPPRESS)
    parser.add_argument("--pair", help=argparse.SUPPRESS)
    parser.add_argument("--grid", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args)
        return
    import redis

    from tests.conftest import RedisProcess

    folder = Path(tempfile.mkdtemp(prefix="downwind-region-"))
    server = RedisProcess()
    try:
        dem = folder / "region.tif"
        began = time.perf_counter()
        write_region(dem, args.km)
        print(
            f"region: {args.km:g} km x {args.km:g} km at {CELL_M:g} m, {RELIEF_M:g} m of relief, "
            f"{dem.stat().st_size / 1e6:.0f} MB, written in {time.perf_counter() - began:.0f} s"
        )
        client = redis.Redis.from_url(server.url)
        rows = []
        for length in (float(x) for x in args.lengths.split(",")):
            for n, pair in enumerate(pairs(args.km, length, args.pairs, seed=int(length * 100))):
                client.flushdb()
                cold = run_child(args, str(dem), server.url, pair, grid=False)
                warm = run_child(args, str(dem), server.url, pair, grid=True)
                if "error" in cold or "error" in warm:
                    print(f"  {length:g} km pair {n}: {cold.get('error') or warm.get('error')}")
                    continue
                rows.append((length, cold, warm))
                print(
                    f"  {length:g} km pair {n}: cold {cold['first']['ms']:.0f} ms, warm "
                    f"{warm['first']['ms']:.0f} ms, hot (tiles) {warm['tiles']['ms']:.0f} ms, hot "
                    f"{warm['again']['ms']:.0f} ms, grid "
                    f"{warm['grid']['ms']:.0f} ms, expanded {warm['again']['expanded']}",
                    flush=True,
                )
        print()
        print(
            "| transit | mode | p50 latency | DEM bytes read | tiles voxelised | peak worker memory |"
            " band voxels | box voxels | expanded |"
        )
        print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
        for length in sorted({r[0] for r in rows}):
            mine = [r for r in rows if r[0] == length]
            modes = [
                ("cold", [c["first"] for _, c, _ in mine], [c["peak_rss"] for _, c, _ in mine]),
                ("warm", [w["first"] for _, _, w in mine], [w["peak_rss"] for _, _, w in mine]),
                ("hot (tiles)", [w["tiles"] for _, _, w in mine], [w["peak_rss"] for _, _, w in mine]),
                ("hot", [w["again"] for _, _, w in mine], [w["peak_rss"] for _, _, w in mine]),
            ]
            for name, runs, rss in modes:
                p50 = statistics.median
                print(
                    f"| {length:g} km | {name} | {p50(r['ms'] for r in runs):,.0f} ms | "
                    f"{p50(r['dem_bytes_read'] for r in runs):,.0f} | "
                    f"{p50(r['tiles_voxelised'] for r in runs):.0f} | "
                    f"{p50(rss) / 2**20:,.0f} MiB | {p50(r['band_voxels'] for r in runs):,.0f} | "
                    f"{p50(r['box_voxels'] for r in runs):,.0f} | {p50(r['expanded'] for r in runs):,.0f} |"
                )
            grid = statistics.median(w["grid"]["ms"] for _, _, w in mine)
            hot = statistics.median(w["again"]["ms"] for _, _, w in mine)
            hot_tiles = statistics.median(w["tiles"]["ms"] for _, _, w in mine)
            warm_ms = statistics.median(w["first"]["ms"] for _, _, w in mine)
            same = all(w["grid"]["flight_time_s"] == w["again"]["flight_time_s"] for _, _, w in mine)
            redis_ms = statistics.median(w["redis_ms"] for _, _, w in mine)
            print(f"| {length:g} km | grid (pre-built) | {grid:,.0f} ms | | | | | | |")
            print(
                f"| {length:g} km | the tiles from Redis alone (MGET + decode) | {redis_ms:,.1f} ms "
                "| | | | | | |"
            )
            print(
                f"|  | hot / grid | {hot / grid:.2f}x (hot (tiles): {hot_tiles / grid:.2f}x) | warm - hot "
                f"(tiles) {warm_ms - hot_tiles:+,.0f} ms | same flight time: {same} | | | | |"
            )
    finally:
        server.kill()
        shutil.rmtree(folder, ignore_errors=True)
        os.environ.pop("DOWNWIND_DEM", None)


if __name__ == "__main__":
    main()
