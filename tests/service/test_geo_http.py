"""Real terrain over HTTP: DEM uploads (GeoTIFF, ESRI ASCII), lon/lat and CRS points, no-fly
volumes and mission exports, on both stores.

The exports are read back by readers nobody here wrote: pymavlink's ``MAVWPLoader`` for
``wpl``, the ``geojson`` package for GeoJSON, ``xml.etree`` for KML; ``qgc-plan`` is checked
against the structure of QGroundControl's plan-file documentation.
"""

from __future__ import annotations

import io
import json
import math
import xml.etree.ElementTree as ET

import geojson
import numpy as np
import pytest
import rasterio
import shapely
from affine import Affine
from pymavlink import mavwp
from pyproj import Geod

from tests.conftest import REAL_DEM

WHITEBOX = REAL_DEM

# The synthetic geographic DEM: 0.0005 degree pixels (about 38 m east x 56 m north at 47 N).
WEST, NORTH, RES = 8.0, 47.06, 0.0005
W_PX, H_PX = 120, 100
PEAK_PX = (80, 30)  # (col, row) of the one peak, row 0 at the north
PEAK_LONLAT = (WEST + (PEAK_PX[0] + 0.5) * RES, NORTH - (PEAK_PX[1] + 0.5) * RES)
BASE_M, PEAK_M = 400.0, 300.0
GEOD = Geod(ellps="WGS84")


def geotiff(heights_north_up: np.ndarray, transform, crs: str | None, nodata: float | None = None) -> bytes:
    """A single-band float32 GeoTIFF in memory."""
    buf = io.BytesIO()
    h, w = heights_north_up.shape
    profile = {"driver": "GTiff", "width": w, "height": h, "count": 1, "dtype": "float32"}
    with rasterio.MemoryFile() as mem:
        with mem.open(**profile, transform=transform, crs=crs, nodata=nodata) as ds:
            ds.write(heights_north_up.astype(np.float32), 1)
        buf.write(mem.read())
    return buf.getvalue()


def peak_heights() -> np.ndarray:
    """Flat 400 m with one Gaussian peak of +300 m at PEAK_PX, north-up rows."""
    rows, cols = np.mgrid[0:H_PX, 0:W_PX]
    # sigma in metres-ish: 5 px east (~190 m), 3.5 px north (~195 m), so the peak is round on the ground
    r2 = ((cols - PEAK_PX[0]) / 5.0) ** 2 + ((rows - PEAK_PX[1]) / 3.5) ** 2
    return BASE_M + PEAK_M * np.exp(-r2)


@pytest.fixture(scope="module")
def lonlat_tif() -> bytes:
    return geotiff(peak_heights(), Affine(RES, 0, WEST, 0, -RES, NORTH), "EPSG:4326")


def problem(r, status: int, code: str) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json"), r.headers
    body = r.json()
    assert body["code"] == code and body["status"] == status, body
    return body


async def upload(app, data: bytes, filename: str, **fields) -> object:
    form = {k: (v if isinstance(v, str) else json.dumps(v)) for k, v in fields.items()}
    return await app.client.post(
        "/v1/terrains", files={"file": (filename, data, "application/octet-stream")}, data=form
    )


async def uploaded(app, data: bytes, filename: str, **fields) -> dict:
    r = await upload(app, data, filename, **fields)
    assert r.status_code in (200, 201), r.text
    return r.json()


async def plan_ok(app, body: dict) -> dict:
    r = await app.client.post("/v1/plans", json=body)
    assert r.status_code == 200, r.text
    return r.json()


# ------------------------------------------------------------------------------------------ real DEM


async def test_real_dem_resampled_and_planned_between_crs_points(app):
    meta = await uploaded(app, WHITEBOX.read_bytes(), "dem.tif", cell_m="270", dz_m="25", z_max_m="1500")
    # 237 x 188 cells of ~90 m resampled to 270 m: a third of each side.
    assert meta["cell_m"] == 270.0 and meta["resampling"] == "bilinear"
    assert meta["shape"]["nx"] == 78 and meta["shape"]["ny"] == 62
    assert meta["source_shape"] == {"ny": 188, "nx": 237}
    assert meta["nodata_columns"] == 0 and meta["georeferenced"] is False  # a LOCAL_CS: no lon/lat
    assert meta["crs"] and meta["bounds_lonlat"] is None and any("LOCAL_CS" in n for n in meta["notes"])
    west, south, east, north = meta["bounds"]
    assert west == pytest.approx(664692.06, abs=0.01) and north == pytest.approx(4895827.60, abs=0.01)
    lo, hi = meta["height_range_m"]
    assert 200 < lo < 300 and 1100 < hi < 1240

    again = await upload(app, WHITEBOX.read_bytes(), "dem.tif", cell_m="270", dz_m="25", z_max_m="1500")
    assert again.status_code == 201 and again.json()["terrain_id"] == meta["terrain_id"]
    assert (await app.client.get(f"/v1/terrains/{meta['terrain_id']}")).json() == {**meta, "created": False}

    ox, oy = meta["origin"]
    start_xy, goal_xy = [ox + 2 * 270, oy + 3 * 270], [ox + 70 * 270, oy + 55 * 270]
    plan = await plan_ok(
        app,
        {
            "terrain_id": meta["terrain_id"],
            "start": {"crs_xy": start_xy, "alt_m": 60, "alt_ref": "agl"},
            "goal": {"crs_xy": goal_xy, "alt_m": 60, "alt_ref": "agl"},
            "objective": "distance",
        },
    )
    assert plan["start"]["index"][:2] == [2, 3] and plan["goal"]["index"][:2] == [70, 55]
    # 60 m above ground snaps to the nearest 25 m level: within half a level of 60 m AGL
    assert abs(plan["start"]["alt_agl_m"] - 60) <= 12.5 + 1e-9
    heights = np.array(
        (await app.client.get(f"/v1/terrains/{meta['terrain_id']}/heights")).json()["heights_m"], float
    )
    for w in plan["waypoints"]:
        i, j, _ = w["index"]
        assert w["alt_amsl_m"] == pytest.approx(w["position_m"][2])
        assert w["alt_agl_m"] == pytest.approx(w["alt_amsl_m"] - heights[j, i])
        assert "lonlat" not in w  # no Earth CRS
    # GeoJSON works in the terrain's own CRS; the others need lon/lat
    g = await app.client.get(f"/v1/plans/{plan['plan_id']}/export", params={"format": "geojson"})
    assert g.status_code == 200 and g.headers["content-type"].startswith("application/geo+json")
    first = g.json()["features"][0]["geometry"]["coordinates"][0]
    assert first[:2] == pytest.approx([ox + 2 * 270, oy + 3 * 270], abs=0.01)
    err = problem(
        await app.client.get(f"/v1/plans/{plan['plan_id']}/export", params={"format": "wpl"}),
        422,
        "not_georeferenced",
    )
    assert "LOCAL_CS" in err["detail"]
    problem(
        await app.client.post(
            "/v1/plans",
            json={
                "terrain_id": meta["terrain_id"],
                "start": {"lonlat": [8, 47], "alt_m": 30},
                "goal": {"index": [1, 1, 50]},
            },
        ),
        422,
        "not_georeferenced",
    )


# ------------------------------------------------------------------------------ geographic DEM


async def test_geographic_dem_is_reprojected_to_utm_and_points_land_where_they_belong(app, lonlat_tif):
    meta = await uploaded(app, lonlat_tif, "peak.tif", cell_m="100", z_max_m="1000")
    assert meta["georeferenced"] is True and meta["epsg"] == 32632  # 8 E, 47 N: UTM zone 32 N
    assert "1984" in meta["datum"] and meta["cell_m"] == 100.0
    w, s, e, n = meta["bounds_lonlat"]
    assert w <= PEAK_LONLAT[0] <= e and s <= PEAK_LONLAT[1] <= n
    assert w == pytest.approx(WEST, abs=0.002) and n == pytest.approx(NORTH, abs=0.002)
    tid = meta["terrain_id"]

    heights = np.array((await app.client.get(f"/v1/terrains/{tid}/heights")).json()["heights_m"], float)
    pj, pi = np.unravel_index(np.nanargmax(heights), heights.shape)
    assert heights[pj, pi] > BASE_M + 0.8 * PEAK_M  # the peak survived resampling

    # A start over the peak by lon/lat lands on the peak's column, within one cell.
    plan = await plan_ok(
        app,
        {
            "terrain_id": tid,
            "start": {"lonlat": list(PEAK_LONLAT), "alt_m": 30, "alt_ref": "agl"},
            "goal": {"lonlat": [WEST + 0.01, NORTH - 0.04], "alt_m": 100, "alt_ref": "agl"},
        },
    )
    si, sj, _ = plan["start"]["index"]
    assert abs(si - pi) <= 1 and abs(sj - pj) <= 1, (plan["start"], (pi, pj))
    lon, lat = plan["start"]["lonlat"]
    _, _, dist_m = GEOD.inv(lon, lat, *PEAK_LONLAT)
    assert dist_m <= math.hypot(100, 100) / 2 + 1  # snapped to the centre of the peak's cell
    assert abs(plan["start"]["alt_agl_m"] - 30) <= 5 + 1e-9  # dz 10 m
    # The lon/lat of every waypoint is where its local position is, and AGL is over its own column.
    for wp in plan["waypoints"]:
        i, j, k = wp["index"]
        assert wp["alt_agl_m"] == pytest.approx(wp["alt_amsl_m"] - heights[j, i])
        assert -180 <= wp["lonlat"][0] <= 180 and s <= wp["lonlat"][1] <= n
    # The goal's lon/lat is close to what was asked (within a cell's half diagonal).
    _, _, gdist = GEOD.inv(*plan["goal"]["lonlat"], WEST + 0.01, NORTH - 0.04)
    assert gdist <= math.hypot(100, 100) / 2 + 1

    # The same heights in a different CRS are a different terrain.
    other = await uploaded(app, lonlat_tif, "peak.tif", cell_m="100", z_max_m="1000", resampling="nearest")
    assert other["terrain_id"] != tid and other["resampling"] == "nearest"


@pytest.mark.parametrize(
    ("point", "code"),
    [
        ({"lonlat": [9.5, 47.03], "alt_m": 30}, "out_of_bounds"),
        ({"lonlat": [PEAK_LONLAT[0], PEAK_LONLAT[1]], "alt_m": 450, "alt_ref": "amsl"}, "below_ground"),
        ({"lonlat": [200.0, 47.0], "alt_m": 30}, "invalid_request"),
    ],
    ids=["off-the-terrain", "below-ground", "longitude-out-of-range"],
)
async def test_bad_geographic_points_are_named_errors(make_app, lonlat_tif, point, code):
    app = await make_app("memory")
    tid = (await uploaded(app, lonlat_tif, "peak.tif", cell_m="100", z_max_m="1000"))["terrain_id"]
    r = await app.client.post(
        "/v1/plans", json={"terrain_id": tid, "start": point, "goal": {"index": [1, 1, 60]}}
    )
    problem(r, 422, code)


# ---------------------------------------------------------------------------------------- exports


async def test_exports_read_back_by_other_tools(app, lonlat_tif, tmp_path):
    tid = (await uploaded(app, lonlat_tif, "peak.tif", cell_m="100", z_max_m="1000"))["terrain_id"]
    plan = await plan_ok(
        app,
        {
            "terrain_id": tid,
            "start": {"lonlat": [WEST + 0.005, NORTH - 0.045], "alt_m": 40},
            "goal": {"lonlat": [WEST + 0.055, NORTH - 0.005], "alt_m": 40},
            "wind": {"samples": [{"t_s": 0, "vector_mps": [1, 0.5, 0]}]},
        },
    )
    wps = plan["waypoints"]
    assert len(wps) >= 2
    url = f"/v1/plans/{plan['plan_id']}/export"

    # wpl: pymavlink's loader gives home, then the same points in the same order
    r = await app.client.get(url, params={"format": "wpl"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
    assert f'filename="{plan["plan_id"]}.waypoints"' in r.headers["content-disposition"]
    path = tmp_path / "plan.waypoints"
    path.write_bytes(r.content)
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == len(wps) + 1
    home = loader.wp(0)
    assert (home.y, home.x) == pytest.approx(tuple(wps[0]["lonlat"]), abs=1e-7)
    for n, wp in enumerate(wps, start=1):
        item = loader.wp(n)
        assert item.command == 16 and item.frame == 0  # NAV_WAYPOINT, MAV_FRAME_GLOBAL (AMSL)
        assert item.x == pytest.approx(wp["lonlat"][1], abs=1e-7)
        assert item.y == pytest.approx(wp["lonlat"][0], abs=1e-7)
        assert item.z == pytest.approx(wp["alt_amsl_m"], abs=1e-3)

    # qgc-plan: QGroundControl's plan-file structure
    r = await app.client.get(url, params={"format": "qgc-plan"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("application/json")
    assert r.headers["content-disposition"].endswith('.plan"')
    qgc = r.json()
    assert qgc["fileType"] == "Plan" and qgc["groundStation"] == "QGroundControl" and qgc["version"] == 1
    assert set(qgc) >= {"mission", "geoFence", "rallyPoints"}
    mission = qgc["mission"]
    assert mission["version"] == 2 and isinstance(mission["firmwareType"], int)
    home_lat, home_lon, _ = mission["plannedHomePosition"]
    assert (home_lon, home_lat) == pytest.approx(tuple(wps[0]["lonlat"]), abs=1e-7)
    assert len(mission["items"]) == len(wps)
    for item, wp in zip(mission["items"], wps, strict=True):
        assert item["type"] == "SimpleItem" and item["command"] == 16 and item["frame"] == 0
        assert len(item["params"]) == 7 and item["autoContinue"] is True
        assert item["params"][4:6] == pytest.approx([wp["lonlat"][1], wp["lonlat"][0]], abs=1e-7)
        assert item["params"][6] == pytest.approx(wp["alt_amsl_m"], abs=1e-3)
        assert item["AltitudeMode"] == 2  # absolute

    # GeoJSON: valid RFC 7946 by the geojson package; a LineString with z and per-vertex times
    r = await app.client.get(url, params={"format": "geojson"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("application/geo+json")
    obj = geojson.loads(r.text)
    assert obj.is_valid, obj.errors()
    line = next(f for f in obj["features"] if f["geometry"]["type"] == "LineString")
    coords = line["geometry"]["coordinates"]
    assert len(coords) == len(wps) and all(len(c) == 3 for c in coords)
    assert coords[0][:2] == pytest.approx(wps[0]["lonlat"], abs=1e-6)

    # KML parses, with one coordinate triple per waypoint in the track
    r = await app.client.get(url, params={"format": "kml"})
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("application/vnd.google-earth.kml+xml")
    root = ET.fromstring(r.content)
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    track = root.find(".//k:LineString/k:coordinates", ns)
    assert track is not None and len(track.text.split()) == len(wps)

    problem(await app.client.get(url, params={"format": "gpx"}), 422, "invalid_request")
    problem(await app.client.get("/v1/plans/p_nope/export", params={"format": "wpl"}), 404, "plan_not_found")


@pytest.mark.parametrize("fmt", ["qgc-plan", "wpl", "kml"])
async def test_non_geojson_exports_need_a_georeference(app, fmt):
    tid = (await app.client.post("/v1/terrains", json={"heights_m": [[0.0] * 6] * 6, "z_max_m": 60})).json()[
        "terrain_id"
    ]
    plan = await plan_ok(
        app, {"terrain_id": tid, "start": {"index": [0, 0, 2]}, "goal": {"index": [5, 5, 2]}}
    )
    url = f"/v1/plans/{plan['plan_id']}/export"
    err = problem(await app.client.get(url, params={"format": fmt}), 422, "not_georeferenced")
    assert "georeference" in err["detail"] and "GeoJSON" in err["detail"]
    g = await app.client.get(url, params={"format": "geojson"})
    assert g.status_code == 200 and geojson.loads(g.text).is_valid


# --------------------------------------------------------------------------------- nodata, no-fly


async def test_nodata_columns_are_counted_returned_as_null_and_never_entered(app):
    # An ESRI ASCII grid without CRS: 30 x 20 cells of 10 m, a nodata wall across the direct line
    # with a way round at the north.  Row 0 of the file is its northern edge.
    ncols, nrows = 30, 20
    grid = np.zeros((nrows, ncols))
    grid[5:, 12:18] = -9999  # the wall leaves rows 0-4 (north) open
    text = f"ncols {ncols}\nnrows {nrows}\nxllcorner 0\nyllcorner 0\ncellsize 10\nNODATA_value -9999\n"
    text += "\n".join(" ".join(f"{v:g}" for v in row) for row in grid) + "\n"
    meta = await uploaded(app, text.encode(), "wall.asc", z_max_m="100", clearance_m="0")
    assert meta["nodata_columns"] == 15 * 6 and meta["georeferenced"] is False and meta["crs"] is None
    assert any("no CRS" in n for n in meta["notes"])
    heights = (await app.client.get(f"/v1/terrains/{meta['terrain_id']}/heights")).json()["heights_m"]
    assert sum(v is None for row in heights for v in row) == 90
    assert heights[0][12] is None and heights[19][12] == 0.0  # south-up: row 0 south

    plan = await plan_ok(
        app,
        {
            "terrain_id": meta["terrain_id"],
            "start": {"index": [2, 5, 3]},
            "goal": {"index": [27, 5, 3]},
            "path": "voxels",
        },
    )
    for w in plan["waypoints"]:
        i, j, _ = w["index"]
        assert heights[j][i] is not None, w
    assert any(w["index"][1] >= 15 for w in plan["waypoints"])  # it went round at the north
    problem(
        await app.client.post(
            "/v1/plans",
            json={
                "terrain_id": meta["terrain_id"],
                "start": {"crs_xy": [145, 25], "alt_m": 20},
                "goal": {"index": [27, 5, 3]},
            },
        ),
        422,
        "nodata_point",
    )


BOX = [[120.0, -50.0], [180.0, -50.0], [180.0, 250.0], [120.0, 250.0], [120.0, -50.0]]
NARROW = [[120.0, 60.0], [180.0, 60.0], [180.0, 140.0], [120.0, 140.0], [120.0, 60.0]]


def crossing(waypoints: list[dict], poly, floor: float, ceiling: float) -> list:
    """Pieces of the track that lie inside the volume (polygon x [floor, ceiling])."""
    bad = []
    pts = [w["position_m"] for w in waypoints]
    for p, q in zip(pts, pts[1:], strict=False):
        (x0, y0, z0), (x1, y1, z1) = p, q
        # the part of the leg within [floor, ceiling] in height, as a range of t in [0, 1]
        if z0 == z1:
            lo, hi = (0.0, 1.0) if floor <= z0 <= ceiling else (1.0, 0.0)
        else:
            ta, tb = sorted(((floor - z0) / (z1 - z0), (ceiling - z0) / (z1 - z0)))
            lo, hi = max(0.0, ta), min(1.0, tb)
        if lo > hi:
            continue
        a = (x0 + lo * (x1 - x0), y0 + lo * (y1 - y0))
        b = (x0 + hi * (x1 - x0), y0 + hi * (y1 - y0))
        piece = shapely.Point(a) if a == b else shapely.LineString([a, b])
        if piece.intersects(poly) and not piece.touches(poly):
            bad.append((p, q))
    return bad


@pytest.mark.parametrize(
    ("ring", "ceiling_m", "way"),
    [(BOX, 80.0, "over"), (NARROW, None, "around")],
    ids=["wall-fly-over", "tower-fly-around"],
)
async def test_nofly_box_across_the_direct_line_is_never_crossed(app, ring, ceiling_m, way):
    flat = {"heights_m": [[0.0] * 30] * 20, "z_max_m": 150, "clearance_m": 0}
    volume = {
        "geometry": {"type": "Polygon", "coordinates": [ring]},
        "crs": "local",
        "floor_m": 0,
        "ceiling_m": ceiling_m,
        "ref": "amsl",
    }
    route = {"start": {"position_m": [0, 100, 30]}, "goal": {"position_m": [290, 100, 30]}, "path": "voxels"}
    poly = shapely.Polygon(ring)
    top = math.inf if ceiling_m is None else ceiling_m

    free = (await app.client.post("/v1/terrains", json=flat)).json()
    direct = await plan_ok(app, {"terrain_id": free["terrain_id"], **route})
    assert crossing(direct["waypoints"], poly, 0, top)  # without the volume the line goes through it

    r = await app.client.post("/v1/terrains", json={**flat, "nofly": [volume]})
    assert r.status_code == 201, r.text
    blocked = r.json()
    assert blocked["terrain_id"] != free["terrain_id"] and blocked["nofly_volumes"] == 1
    assert blocked["free_voxels"] < free["free_voxels"]
    plan = await plan_ok(app, {"terrain_id": blocked["terrain_id"], **route})
    assert crossing(plan["waypoints"], poly, 0, top) == []
    zs = [w["position_m"][2] for w in plan["waypoints"]]
    ys = [w["position_m"][1] for w in plan["waypoints"]]
    if way == "over":
        assert max(zs) > ceiling_m
    else:
        assert min(ys) < 60 or max(ys) > 140

    # lon/lat volumes need a georeference
    lonlat = {
        **volume,
        "crs": "lonlat",
        "geometry": {"type": "Polygon", "coordinates": [[[8, 47], [8.1, 47], [8.1, 47.1], [8, 47]]]},
    }
    problem(await app.client.post("/v1/terrains", json={**flat, "nofly": [lonlat]}), 422, "not_georeferenced")


async def test_lonlat_nofly_volume_in_a_multipart_upload(make_app, lonlat_tif):
    app = await make_app("memory")
    # a band of airspace across the middle of the DEM, up to 1000 m AMSL (above every path)
    band = [
        [WEST - 0.01, 47.03],
        [WEST + 0.07, 47.03],
        [WEST + 0.07, 47.033],
        [WEST - 0.01, 47.033],
        [WEST - 0.01, 47.03],
    ]
    volume = {
        "geometry": {"type": "Polygon", "coordinates": [band]},
        "floor_m": 0,
        "ceiling_m": 2000,
        "ref": "amsl",
    }
    meta = await uploaded(app, lonlat_tif, "peak.tif", cell_m="100", z_max_m="1000", nofly=[volume])
    assert meta["nofly_volumes"] == 1
    start = {"lonlat": [WEST + 0.02, NORTH - 0.05], "alt_m": 40}
    goal = {"lonlat": [WEST + 0.02, NORTH - 0.005], "alt_m": 40}
    r = await app.client.post(
        "/v1/plans", json={"terrain_id": meta["terrain_id"], "start": start, "goal": goal}
    )
    problem(r, 422, "no_path")  # the band spans the whole DEM: no way round, none over


# ------------------------------------------------------------------------------------------ bad files


def sparse_huge_tif() -> bytes:
    """A 60000 x 60000 GeoTIFF whose tiles are never written: a few KB declaring 3.6e9 cells."""
    with rasterio.MemoryFile() as mem:
        with mem.open(
            driver="GTiff",
            width=60000,
            height=60000,
            count=1,
            dtype="float32",
            tiled=True,
            sparse_ok=True,
            compress="deflate",
            crs="EPSG:32632",
            transform=Affine(1, 0, 500000, 0, -1, 5200000),
        ):
            pass
        return mem.read()


@pytest.mark.parametrize(
    ("make_file", "fields", "status", "code"),
    [
        (lambda tif: b"this is not a raster at all\n" * 10, {}, 422, "invalid_raster"),
        (lambda tif: tif[: len(tif) // 2], {}, 422, "invalid_raster"),
        (lambda tif: sparse_huge_tif(), {}, 413, "too_large"),
        (lambda tif: tif, {"crs": "EPSG:not-a-code"}, 422, "invalid_crs"),
        (lambda tif: tif, {"crs": "EPSG:32633"}, 422, "invalid_crs"),  # contradicts the file's EPSG:4326
        (lambda tif: tif, {"resampling": "sideways"}, 422, "invalid_request"),
        (lambda tif: tif, {"nofly": "[{not json"}, 422, "invalid_request"),
        (lambda tif: tif, {"cell_m": "-5"}, 422, "invalid_request"),
        (lambda tif: b"", {}, 422, "invalid_raster"),
    ],
    ids=[
        "not-a-raster",
        "truncated-tiff",
        "huge-declared-size",
        "unparsable-crs",
        "contradicting-crs",
        "unknown-resampling",
        "nofly-not-json",
        "negative-cell",
        "empty-file",
    ],
)
async def test_bad_uploads_are_clear_4xx(app, lonlat_tif, make_file, fields, status, code):
    r = await upload(app, make_file(lonlat_tif), "bad.tif", **fields)
    body = problem(r, status, code)
    assert body["detail"]


async def test_upload_over_the_byte_limit_is_413(make_app, store_kind, lonlat_tif):
    app = await make_app(store_kind, max_upload_bytes=len(lonlat_tif) - 1)
    body = problem(await upload(app, lonlat_tif, "peak.tif"), 413, "too_large")
    assert body["limit"] == len(lonlat_tif) - 1
    # far over it: the middleware stops the body before the route reads it
    problem(await upload(app, lonlat_tif * 40, "peak.tif"), 413, "too_large")


async def test_upload_needs_a_file_and_a_known_body_type(make_app):
    app = await make_app("memory")
    r = await app.client.post("/v1/terrains", data={"cell_m": "10"}, files={"other": ("x", b"1")})
    err = problem(r, 422, "invalid_request")
    assert ["body", "file"] in [e["loc"] for e in err["errors"]]
    r = await app.client.post("/v1/terrains", content=b"1 2 3", headers={"content-type": "text/csv"})
    problem(r, 415, "unsupported_media_type")


async def test_voxel_limit_applies_before_the_pixels_are_read(make_app, lonlat_tif):
    app = await make_app("memory", max_terrain_voxels=50_000)
    # native ~38 m cells over ~4.5 x 5.5 km with 101 levels: far over 50 000 voxels
    problem(await upload(app, lonlat_tif, "peak.tif", z_max_m="1000"), 413, "too_large")


async def test_heights_of_an_unknown_terrain_is_404(make_app):
    app = await make_app("memory")
    problem(await app.client.get("/v1/terrains/t_nope/heights"), 404, "terrain_not_found")


@pytest.mark.parametrize("depth", [2000, 100_000])
async def test_deeply_nested_nofly_field_is_422_not_500(app, lonlat_tif, depth):
    r = await upload(app, lonlat_tif, "peak.tif", cell_m="100", nofly="[" * depth)
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["code"] == "invalid_request" and body["errors"][0]["loc"] == ["body", "nofly"]


@pytest.mark.parametrize(
    ("geometry", "loc"),
    [
        # a MultiPolygon holding a Polygon's coordinates: one level too shallow
        ({"type": "MultiPolygon", "coordinates": [[[0, 0], [50, 0], [50, 50], [0, 0]]]}, ["MultiPolygon"]),
        # a Polygon holding a MultiPolygon's: one level too deep
        ({"type": "Polygon", "coordinates": [[[[0, 0], [50, 0], [50, 50], [0, 0]]]]}, ["Polygon"]),
        ({"type": "Point", "coordinates": [0, 0]}, []),
    ],
)
async def test_a_nofly_outline_is_read_by_its_type(make_app, geometry, loc):
    """The geometry's ``type`` says how deep its coordinates nest: a mismatch is a 422 naming the type,
    not the other type's errors too, nor a Python message from deeper down."""
    app = await make_app("memory")
    volume = {"geometry": geometry, "crs": "local", "floor_m": 0, "ceiling_m": 100}
    body = {"heights_m": [[0, 0, 0], [0, 0, 0], [0, 0, 0]], "cell_m": 10, "z_max_m": 100, "nofly": [volume]}
    r = await app.client.post("/v1/terrains", json=body)
    problem(r, 422, "invalid_request")
    errors = r.json()["errors"]
    assert all(e["loc"][: 4 + len(loc)] == ["body", "nofly", 0, "geometry", *loc] for e in errors), errors
    assert "iterable" not in r.text and "float()" not in r.text
