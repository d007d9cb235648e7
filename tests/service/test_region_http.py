"""Plans on the service's region: lon/lat in, the same plan as on the whole region in one piece out,
with tiles shared through Redis between service processes."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest
import redis

from core import HeightProfile, PlanOptions, WindGrid, plan
from core.geo import place_wind_grid
from core.region import open_region
from core.terrain import voxelise_banded
from core.wind import WindSeries, wind_vector_from
from service.execution.pool import PlannerPool
from service.region import RegionConfig
from tests.geotiffs import write_geotiff, write_quads
from tests.service.conftest import TEST_REDIS_URL, settings_for, start_app

CELL = 10.0
NX, NY = 150, 110
WEST, NORTH = 500_000.0, 5_200_000.0
TILE = 32


def _heights() -> np.ndarray:
    """South-up hills 300 m high over a 200 m plain, a ridge across the middle."""
    j, i = np.mgrid[0:NY, 0:NX].astype(np.float64)
    h = (
        200.0
        + 300.0 * np.exp(-(((i - 40) / 20) ** 2 + ((j - 70) / 18) ** 2))
        + 180.0 * np.exp(-(((i - 110) / 15) ** 2 + ((j - 30) / 25) ** 2))
        + 20.0 * np.sin(i / 6.0) * np.cos(j / 8.0)
    )
    return h.astype(np.float32).astype(np.float64)


@pytest.fixture(scope="module")
def region_tif(tmp_path_factory) -> Path:
    return write_geotiff(tmp_path_factory.mktemp("region") / "region.tif", _heights(), WEST, NORTH, cell=CELL)


def _settings(region_tif: Path, store: str, **overrides):
    return settings_for(store, **{"dem": str(region_tif), "tile_cells": TILE, "workers": 1, **overrides})


@pytest.fixture
async def region_app(region_tif):
    """A factory of running apps on the region, each with its own worker process (a service process)."""
    started = []

    async def factory(store: str = "redis", **overrides):
        settings = _settings(region_tif, store, **overrides)
        pool = PlannerPool(1, 4, region=RegionConfig.from_settings(settings))
        await pool.start()
        harness, ctx = await start_app(settings, pool)
        started.append((harness, ctx, pool))
        return harness

    yield factory
    for harness, ctx, pool in reversed(started):
        await harness.client.aclose()
        await ctx.__aexit__(None, None, None)
        await pool.close()


def _lonlat(region, i: int, j: int) -> list[float]:
    return list(region.georeference.to_lonlat(i * CELL, j * CELL))


WIND = {
    "samples": [{"t_s": 0, "speed_mps": 4, "from_deg": 250}, {"t_s": 40, "speed_mps": 6, "from_deg": 280}]
}


@pytest.fixture
def flushed(region_tif):
    client = redis.Redis.from_url(TEST_REDIS_URL)
    client.flushdb()
    yield client
    client.flushdb()
    client.close()


async def test_region_is_described(region_app, region_tif, flushed):
    app = await region_app()
    body = (await app.client.get("/v1/region")).json()
    with open_region(str(region_tif)) as region:
        assert body["region_id"] == region.content_id
    assert body["epsg"] == 32633 and body["cell_m"] == CELL
    assert body["shape"] == {"nx": NX, "ny": NY}
    assert body["tiles"] == {"cells": TILE, "nx": 5, "ny": 4}
    assert body["voxels"]["max_agl_m"] == 120
    w, s, e, n = body["bounds_lonlat"]
    assert w < 15 < e and s < 46.95 < n  # EPSG:32633 around 15 E, 47 N


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"objective": "distance", "neighborhood": "full26"},
        {"objective": "weighted", "compare_classic": True},
    ],
    ids=["time-default", "distance", "weighted-classic"],
)
async def test_lonlat_plan_equals_the_whole_region_in_one_piece(region_app, region_tif, flushed, options):
    app = await region_app()
    with open_region(str(region_tif)) as region:
        start, goal = _lonlat(region, 5, 8), _lonlat(region, 140, 100)
        params = RegionConfig.from_settings(_settings(region_tif, "redis")).params(region)
        heights = region.read_window(0, 0, NX, NY)
    body = {
        "start": {"lonlat": start, "alt_m": 30, "alt_ref": "agl"},
        "goal": {"lonlat": goal, "alt_m": 30, "alt_ref": "agl"},
        "wind": WIND,
        "path": "voxels",
        **options,
    }
    r = await app.client.post("/v1/plans", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["terrain_id"] is None and out["region_id"]
    corridor = out["search"]["corridor"]
    assert 0 < corridor["tiles"] <= 20 and corridor["band_voxels"] < corridor["box_voxels"]

    whole = voxelise_banded(heights, params)
    wind = WindSeries.from_samples(
        [(s["t_s"], wind_vector_from(s["speed_mps"], s["from_deg"])) for s in WIND["samples"]]
    )
    fields = {"objective": "time", **{k: v for k, v in options.items() if k != "compare_classic"}}
    expected = plan(
        whole,
        tuple(out["start"]["index"]),
        tuple(out["goal"]["index"]),
        wind,
        PlanOptions(**fields),
        compare_classic=options.get("compare_classic", False),
        keep_all_voxels=True,
    )
    assert [w["index"] for w in out["waypoints"]] == expected.voxels.tolist()
    assert out["metrics"]["flight_time_s"] == expected.metrics.flight_time_s
    assert out["metrics"]["length_m"] == expected.metrics.length_m
    assert out["search"]["expanded"] == expected.search.expanded
    if options.get("compare_classic"):
        assert out["classic"]["metrics"]["flight_time_s"] == expected.classic.metrics.flight_time_s
    for w in out["waypoints"]:
        i, j, k = w["index"]
        assert w["alt_agl_m"] == pytest.approx(k * 10.0 - heights[j, i])
        assert 10 < w["alt_agl_m"] <= 120 + 1e-9
    assert out["start"]["alt_agl_m"] == pytest.approx(30, abs=5)


async def test_tiles_are_read_once_and_shared_through_redis(region_app, region_tif, flushed):
    body = {
        "start": {"lonlat": None, "alt_m": 30},
        "goal": {"lonlat": None, "alt_m": 30},
        "wind": WIND,
    }
    with open_region(str(region_tif)) as region:
        body["start"]["lonlat"], body["goal"]["lonlat"] = _lonlat(region, 10, 10), _lonlat(region, 130, 90)
    first_app = await region_app()
    warmed = set(flushed.keys("downwind:v1:tile:*"))  # the tiles the worker's warm-up plan made
    cold = (await first_app.client.post("/v1/plans", json=body)).json()["search"]["corridor"]
    assert cold["tiles_voxelised"] > 0 and cold["dem_bytes_read"] > 0
    hot = (await first_app.client.post("/v1/plans", json=body)).json()["search"]["corridor"]
    assert hot["tiles_voxelised"] == 0 and hot["dem_bytes_read"] == 0  # this worker's memory
    tile_keys = sorted(set(flushed.keys("downwind:v1:tile:*")) - warmed)
    assert len(tile_keys) == cold["tiles_voxelised"]  # each tile the plan voxelised went to Redis

    second_app = await region_app()  # another service process, its worker's memory empty
    warm = (await second_app.client.post("/v1/plans", json=body)).json()
    assert (
        warm["search"]["corridor"]["tiles_voxelised"] == 0
        and warm["search"]["corridor"]["dem_bytes_read"] == 0
    )
    assert (
        warm["waypoints"] == (await first_app.client.get(f"/v1/plans/{warm['plan_id']}")).json()["waypoints"]
    )

    flushed.set(tile_keys[0], b"DWTL garbage")  # a corrupt tile is a miss: voxelised again
    other = tile_keys[1]
    flushed.set(other, flushed.get(tile_keys[2]))  # another tile's bytes under this key: a miss too
    third_app = await region_app()
    again = (await third_app.client.post("/v1/plans", json=body)).json()
    assert again["search"]["corridor"]["tiles_voxelised"] == 2
    assert again["metrics"] == warm["metrics"]


async def test_region_plan_exports(region_app, region_tif, flushed):
    app = await region_app()
    with open_region(str(region_tif)) as region:
        body = {
            "start": {"lonlat": _lonlat(region, 20, 20), "alt_m": 40},
            "goal": {"lonlat": _lonlat(region, 120, 80), "alt_m": 40},
        }
    plan_id = (await app.client.post("/v1/plans", json=body)).json()["plan_id"]
    for fmt in ("geojson", "qgc-plan", "wpl", "kml"):
        r = await app.client.get(f"/v1/plans/{plan_id}/export?format={fmt}")
        assert r.status_code == 200, (fmt, r.text)
    geo = (await app.client.get(f"/v1/plans/{plan_id}/export?format=geojson")).json()
    coords = geo["features"][0]["geometry"]["coordinates"]
    assert coords[0][:2] == pytest.approx(body["start"]["lonlat"], abs=1e-4)


async def test_without_a_region_a_plan_needs_a_terrain(make_app):
    app = await make_app("memory")
    r = await app.client.post(
        "/v1/plans", json={"start": {"lonlat": [8, 47], "alt_m": 30}, "goal": {"index": [1, 1, 1]}}
    )
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "terrain_id"]
    r = await app.client.get("/v1/region")
    assert r.status_code == 404 and r.json()["code"] == "region_not_configured"


async def test_batch_and_matrix_on_the_region_equal_single_plans(region_app, region_tif, flushed):
    app = await region_app()
    with open_region(str(region_tif)) as region:
        cells = [(8, 8), (140, 100), (75, 20), (30, 95)]
        points = [{"lonlat": _lonlat(region, i, j), "alt_m": 30} for i, j in cells]
    singles = {}
    for a, src in enumerate(points):
        for b, dst in enumerate(points):
            r = await app.client.post(  # a matrix cell is the lattice path's (model.md "Straight legs")
                "/v1/plans", json={"start": src, "goal": dst, "wind": WIND, "path": "waypoints"}
            )
            singles[a, b] = r.json()["metrics"]["flight_time_s"] if r.status_code == 200 else None
    matrix = await app.client.post("/v1/matrix", json={"points": points, "wind": WIND})
    assert matrix.status_code == 200, matrix.text
    m = matrix.json()
    assert m["terrain_id"] is None
    for (a, b), t in singles.items():
        assert m["flight_time_s"][a][b] == t, (a, b)
    batch = await app.client.post(
        "/v1/plans/batch",
        json={
            "defaults": {"wind": WIND, "path": "waypoints"},
            "items": [{"id": "x", "start": points[0], "goal": points[1]}],
        },
    )
    assert batch.status_code == 200, batch.text
    assert batch.json()["results"][0]["ok"], batch.json()
    assert batch.json()["results"][0]["metrics"]["flight_time_s"] == singles[0, 1]
    job = await app.client.post("/v1/matrix", json={"points": points, "wind": WIND, "async": True})
    assert job.status_code == 202, job.text
    for _ in range(600):
        state = (await app.client.get(f"/v1/jobs/{job.json()['job_id']}")).json()
        if state["state"] in ("done", "failed"):
            break
        await asyncio.sleep(0.1)
    assert state["state"] == "done", state
    assert state["result"]["flight_time_s"] == m["flight_time_s"]
    legs = await app.client.post("/v1/matrix", json={"points": points, "wind": WIND, "path": "legs"})
    assert legs.status_code == 422 and legs.json()["code"] == "invalid_request", legs.text
    assert "path" in legs.json()["detail"]
    # a choice of airspeeds is made on each pair's legs, which a region's matrix does not measure
    several = {"points": points, "wind": WIND, "aircraft": {"airspeed_mps": [6, 9]}}
    choice = await app.client.post("/v1/matrix", json=several)
    assert choice.status_code == 422 and choice.json()["code"] == "invalid_request", choice.text
    assert choice.json()["errors"][0]["loc"] == ["body", "aircraft", "airspeed_mps"]


async def test_a_corridor_over_the_limit_says_how_long_a_transit_fits(region_app, region_tif, flushed):
    app = await region_app(max_corridor_voxels=20_000)
    with open_region(str(region_tif)) as region:
        body = {
            "start": {"lonlat": _lonlat(region, 5, 5), "alt_m": 30},
            "goal": {"lonlat": _lonlat(region, 145, 105), "alt_m": 30},
        }
    r = await app.client.post("/v1/plans", json=body)
    assert r.status_code == 413, r.text
    problem = r.json()
    assert problem["setting"] == "DOWNWIND_MAX_CORRIDOR_VOXELS" and problem["limit"] == 20_000
    assert "km" in problem["detail"] and problem["figures"]["allowed_transit_km"] > 0


def _quads(region_tif: Path) -> tuple[Path, Path]:
    """The region as four GeoTIFFs in a folder, and a VRT over them (made once per module)."""
    root = region_tif.parent
    if (root / "mosaic.vrt").exists():
        return root / "quads", root / "mosaic.vrt"
    return write_quads(root, _heights(), WEST, NORTH, (47, 61), cell=CELL)


@pytest.mark.parametrize("form", ["vrt", "folder"])
async def test_a_vrt_and_a_folder_of_tiles_plan_as_the_single_file(region_app, region_tif, flushed, form):
    folder, vrt = _quads(region_tif)
    with open_region(str(region_tif)) as region:
        body = {
            "start": {"lonlat": _lonlat(region, 10, 100), "alt_m": 30},
            "goal": {"lonlat": _lonlat(region, 140, 5), "alt_m": 30},
            "wind": WIND,
            "path": "voxels",
        }
    single = (await (await region_app()).client.post("/v1/plans", json=body)).json()
    mosaic_app = await region_app(dem=str(vrt if form == "vrt" else folder))
    mosaic = (await mosaic_app.client.post("/v1/plans", json=body)).json()
    assert mosaic["waypoints"] == single["waypoints"] and mosaic["metrics"] == single["metrics"]
    assert mosaic["region_id"] != single["region_id"]  # other files, another content id


async def test_a_lonlat_ascii_grid_with_its_crs_setting(region_app, tmp_path, flushed):
    """An ESRI ASCII grid in degrees has no CRS of its own: DOWNWIND_DEM_CRS gives it, and the region is
    its UTM zone."""
    n_rows, n_cols, res = 60, 80, 0.0005  # about 55 m x 38 m cells at 47 N
    r, c = np.mgrid[0:n_rows, 0:n_cols].astype(np.float64)
    h = 400.0 + 150.0 * np.exp(-(((c - 40) / 12) ** 2 + ((r - 30) / 10) ** 2))
    asc = tmp_path / "lonlat.asc"
    asc.write_text(
        f"ncols {n_cols}\nnrows {n_rows}\nxllcorner 8.5\nyllcorner 47.3\ncellsize {res}\nNODATA_value -9999\n"
        + "\n".join(" ".join(f"{v:.3f}" for v in row) for row in h)
        + "\n"
    )
    app = await region_app(dem=str(asc), dem_crs="EPSG:4326", tile_cells=16)
    region = (await app.client.get("/v1/region")).json()
    assert region["epsg"] == 32632  # 8.5 E: UTM zone 32 N
    r = await app.client.post(
        "/v1/plans",
        json={
            "start": {"lonlat": [8.505, 47.305], "alt_m": 30},
            "goal": {"lonlat": [8.535, 47.327], "alt_m": 30},
        },
    )
    assert r.status_code == 200, r.text
    plan = r.json()
    assert plan["start"]["lonlat"] == pytest.approx([8.505, 47.305], abs=5e-4)
    assert plan["goal"]["lonlat"] == pytest.approx([8.535, 47.327], abs=5e-4)
    assert plan["metrics"]["climb_m"] >= 0 and all(w["alt_agl_m"] > 10 for w in plan["waypoints"])


async def test_the_python_client_plans_on_the_region(region_app, region_tif, flushed):
    from downwind_client import AsyncClient, lonlat_point

    app = await region_app()
    with open_region(str(region_tif)) as region:
        start, goal = _lonlat(region, 10, 10), _lonlat(region, 120, 90)
    async with AsyncClient("http://downwind.test", http_client=app.client) as dw:
        assert (await dw.region())["shape"] == {"nx": NX, "ny": NY}
        plan = await dw.plan(None, lonlat_point(*start, 30), lonlat_point(*goal, 30), wind="0:4@250;40:6@280")
    assert plan["terrain_id"] is None and plan["search"]["corridor"]["tiles"] > 0


def _lonlat_field(bounds_lonlat) -> dict:
    """A field in longitude and latitude over the region: a westerly at 10 m above the ground that
    turns and grows with height and changes from west to east."""
    w, s, e, n = bounds_lonlat
    xs, ys, levels = [w - 0.01, (w + e) / 2, e + 0.01], [s - 0.01, n + 0.01], [0.0, 60.0, 150.0]
    u = [[[[1.0 + 0.5 * x + 0.5 * lz for x in range(3)] for _ in ys] for lz in range(3)]]
    v = [[[[0.4 * (lz - 1) - 0.3 * y for _ in xs] for y in range(2)] for lz in range(3)]]
    return {"crs": "EPSG:4326", "x": xs, "y": ys, "levels_m": levels, "times_s": [0.0], "u": u, "v": v}


async def test_region_plans_in_a_shear_and_in_a_field_equal_the_whole_region_s(
    region_app, region_tif, flushed
):
    """A region plan takes a shear and a wind_id (model.md "Wind on a region"): each answers the plan
    on the whole region voxelised in one piece, as an uploaded terrain of the region's heights and
    georeference plans it (the field placed on every column through the CRS); a sheared headwind
    keeps the plan lower than the same wind at every height."""
    app = await region_app()
    with open_region(str(region_tif)) as region:
        start, goal = _lonlat(region, 10, 20), _lonlat(region, 100, 40)
        params = RegionConfig.from_settings(_settings(region_tif, "redis")).params(region)
        heights = region.read_window(0, 0, NX, NY)
        georef, bounds = region.georeference, region.bounds_lonlat
    field = _lonlat_field(bounds)
    stored = await app.client.post("/v1/winds", json=field)
    assert stored.status_code in (200, 201), stored.text
    headwind = [{"t_s": 0, "vector_mps": [-2.5, 0.0, 0.0]}]
    shear = {"law": "power", "alpha": 0.3}
    body = {
        "start": {"lonlat": start, "alt_m": 60, "alt_ref": "agl"},
        "goal": {"lonlat": goal, "alt_m": 60, "alt_ref": "agl"},
        "objective": "time",
        "path": "voxels",
    }
    uvw = np.stack([np.array(field["u"]), np.array(field["v"]), np.zeros(np.shape(field["u"]))], axis=-1)
    grid = WindGrid(*(np.array(field[k]) for k in ("times_s", "levels_m", "x", "y")), uvw, "EPSG:4326")
    uniform = WindSeries.from_samples([(0.0, (-2.5, 0.0, 0.0))])
    cases = {
        "shear": ({"samples": headwind, "shear": shear}, uniform.with_profile(HeightProfile("power", 0.3))),
        "uniform": ({"samples": headwind}, uniform),
        "field": (
            {"wind_id": stored.json()["wind_id"]},
            WindSeries.from_field(place_wind_grid(grid, (NX, NY), CELL, georef)),
        ),
    }
    whole = voxelise_banded(heights, params)
    agl = {}
    for name, (wind_in, wind) in cases.items():
        r = await app.client.post("/v1/plans", json={**body, "wind": wind_in})
        assert r.status_code == 200, (name, r.text)
        out = r.json()
        expected = plan(
            whole,
            tuple(out["start"]["index"]),
            tuple(out["goal"]["index"]),
            wind,
            PlanOptions(objective="time"),
            keep_all_voxels=True,
        )
        assert [w["index"] for w in out["waypoints"]] == expected.voxels.tolist(), name
        assert out["metrics"]["flight_time_s"] == expected.metrics.flight_time_s, name
        assert [w["wind_mps"] for w in out["waypoints"]] == [list(w.wind_mps) for w in expected.waypoints]
        agl[name] = np.mean([w["alt_agl_m"] for w in out["waypoints"]])
    assert agl["shear"] < agl["uniform"] - 10.0, agl
    # A matrix on the region takes the wind_id too: its cell is the lattice path's time.
    points = [body["start"], body["goal"]]
    matrix = await app.client.post(
        "/v1/matrix", json={"points": points, "wind": cases["field"][0], "objective": "time"}
    )
    assert matrix.status_code == 200, matrix.text
    assert matrix.json()["flight_time_s"][0][1] == expected.metrics.flight_time_s
