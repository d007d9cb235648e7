"""core.geo: reading DEMs, georeference, lon/lat points."""

from __future__ import annotations

import struct

import numpy as np
import pytest
import rasterio
from rasterio.io import MemoryFile
from rasterio.transform import from_origin

from core import VoxelParams, plan, voxelise
from core.errors import InvalidRequest, OutOfBounds
from core.geo import (
    BelowGround,
    Georeference,
    InvalidCRS,
    InvalidRaster,
    NodataPoint,
    NotGeoreferenced,
    TooLarge,
    crs_point_to_index,
    read_dem,
    resolve_lonlat_point,
    utm_epsg,
    waypoint_geo,
)
from tests.conftest import REAL_DEM

DEM = REAL_DEM
BIG = dict(max_bytes=50_000_000, max_cells=5_000_000)


def geotiff_bytes(
    heights_north_up: np.ndarray,
    *,
    crs: str | None,
    transform,
    nodata: float | None = -9999.0,
    dtype: str = "float32",
) -> bytes:
    """A GeoTIFF in memory, rows north first as GeoTIFFs are."""
    ny, nx = heights_north_up.shape
    profile = dict(driver="GTiff", width=nx, height=ny, count=1, dtype=dtype, transform=transform)
    if crs is not None:
        profile["crs"] = crs
    if nodata is not None:
        profile["nodata"] = nodata
    with MemoryFile() as mf:
        with mf.open(**profile) as ds:
            ds.write(heights_north_up.astype(dtype), 1)
        return mf.read()


# --------------------------------------------------------------------------- the real DEM


@pytest.fixture(scope="module")
def whitebox_bytes() -> bytes:
    return DEM.read_bytes()


def test_whitebox_resampled_voxelised_and_planned_between_crs_points(whitebox_bytes):
    grid = read_dem(whitebox_bytes, cell_m=270.0, resampling="average", **BIG)
    # 21.3 km x 16.9 km at 270 m: whole cells that fit inside the source.
    assert grid.shape == (62, 78)
    assert grid.cell_m == 270.0 and grid.resampling == "average"
    assert grid.bounds_lonlat is None and grid.epsg is None
    assert any("local" in n for n in grid.notes)
    assert grid.nodata_columns == 0
    lo, hi = np.nanmin(grid.heights_m), np.nanmax(grid.heights_m)
    assert 212 <= lo < 400 and 900 < hi <= 1233  # averaging narrows the 212-1233 m range a little
    # Row 0 is south: compare with the file's own southern and northern rows.
    with rasterio.open(DEM) as ds:
        raw = ds.read(1).astype(float)
    assert abs(grid.heights_m[0].mean() - raw[-3:].mean()) < abs(grid.heights_m[0].mean() - raw[:3].mean())
    geo = grid.georeference
    assert geo.local and not geo.has_lonlat
    west, south, east, north = grid.bounds
    assert west == pytest.approx(664692.06, abs=0.01) and north == pytest.approx(4895827.60, abs=0.01)

    terrain = voxelise(grid.heights_m, VoxelParams(cell_m=270.0, dz_m=50.0, z_max_m=1600.0, clearance_m=50.0))
    # Two points given in the DEM's own CRS (metres), 150 m above ground.
    a = crs_point_to_index(terrain, geo, 667000.0, 4881000.0, 150.0, "agl", "start")
    b = crs_point_to_index(terrain, geo, 683000.0, 4893000.0, 150.0, "agl", "goal")
    assert terrain.position_m(a)[0] + grid.origin[0] == pytest.approx(667000.0, abs=135.0)
    result = plan(terrain, a, b)
    assert tuple(result.voxels[0]) == a and tuple(result.voxels[-1]) == b
    assert all(terrain.free[tuple(v)] for v in result.voxels)
    # lon/lat needs an Earth CRS, which a LOCAL_CS does not give
    with pytest.raises(NotGeoreferenced, match="LOCAL_CS"):
        resolve_lonlat_point(terrain, geo, -80.0, 44.0, 100.0, "agl")


def test_whitebox_native_nonsquare_pixels_become_square(whitebox_bytes):
    grid = read_dem(whitebox_bytes, cell_m=None, **BIG)
    assert grid.cell_m == pytest.approx(89.9835, abs=1e-3)
    assert grid.shape == (188, 237)
    assert any("not square" in n for n in grid.notes)


def test_whitebox_local_cs_replaced_by_given_crs(whitebox_bytes):
    # The DEM's coordinates look like UTM 17N (near Peterborough, Ontario); a caller who
    # knows that may say so, and then lon/lat work.
    grid = read_dem(whitebox_bytes, cell_m=900.0, crs="EPSG:26917", **BIG)
    assert grid.epsg == 26917 and grid.bounds_lonlat is not None
    lon_w, lat_s, lon_e, lat_n = grid.bounds_lonlat
    assert -79.0 < lon_w < lon_e < -78.5 and 44.0 < lat_s < lat_n < 44.3
    assert "North American Datum 1983" in grid.datum


# --------------------------------------------------------------------------- a synthetic EPSG:4326 DEM


def lonlat_dem(nodata_block: bool = False) -> tuple[bytes, dict]:
    """A 0.001-degree DEM near Zurich: 100 m plain, a unique 400 m peak cell and a
    second 250 m marker cell; optionally a nodata block."""
    h = np.full((60, 80), 100.0)
    peak_rc, marker_rc = (12, 55), (45, 10)  # (row from north, col from west)
    h[peak_rc] = 400.0
    h[marker_rc] = 250.0
    if nodata_block:
        h[25:35, 30:40] = -9999.0
    west, north, res = 8.50, 47.40, 0.001
    centre = lambda rc: (west + (rc[1] + 0.5) * res, north - (rc[0] + 0.5) * res)  # noqa: E731
    return geotiff_bytes(h, crs="EPSG:4326", transform=from_origin(west, north, res, res)), {
        "peak": centre(peak_rc),
        "marker": centre(marker_rc),
    }


def test_geographic_dem_reprojected_to_utm_and_peaks_land_within_a_cell():
    data, known = lonlat_dem()
    grid = read_dem(data, cell_m=50.0, resampling="nearest", **BIG)
    assert grid.epsg == utm_epsg(8.54, 47.37) == 32632
    assert grid.is_geographic_source and grid.cell_m == 50.0
    assert "World Geodetic System 1984" in grid.datum
    lon_w, lat_s, lon_e, lat_n = grid.bounds_lonlat
    assert (
        lon_w <= 8.5 + 0.001 and lon_e >= 8.58 - 0.001 and lat_s <= 47.34 + 0.001 and lat_n >= 47.40 - 0.001
    )
    geo = Georeference.from_dict(grid.georeference.to_dict())  # the round trip the service stores
    h = grid.heights_m
    for name, height in (("peak", 400.0), ("marker", 250.0)):
        js, is_ = np.nonzero(np.isclose(h, height))
        assert len(js) >= 1, name
        # where the known lon/lat lands in our grid, against where the peak's pixels went
        x_m, y_m = geo.from_lonlat(*known[name])
        d = np.hypot(is_ * grid.cell_m - x_m, js * grid.cell_m - y_m).min()
        # the source pixel is ~75 m x 111 m, so its centre is within one 111 m source cell
        assert d <= 111.0, (name, d)
        lon, lat = geo.to_lonlat(is_[0] * grid.cell_m, js[0] * grid.cell_m)
        assert abs(lon - known[name][0]) <= 0.001 and abs(lat - known[name][1]) <= 0.001
    # the peak is north-east of the marker: row 0 is south, i runs east
    jp, ip = np.argwhere(np.isclose(h, 400.0))[0]
    jm, im = np.argwhere(np.isclose(h, 250.0))[0]
    assert jp > jm and ip > im


def test_plan_in_lonlat_on_geographic_dem():
    data, known = lonlat_dem()
    grid = read_dem(data, cell_m=100.0, resampling="bilinear", **BIG)
    geo = grid.georeference
    terrain = voxelise(grid.heights_m, VoxelParams(cell_m=100.0, dz_m=20.0, z_max_m=600.0, clearance_m=20.0))
    start = resolve_lonlat_point(terrain, geo, 8.51, 47.345, 60.0, "agl", "start")
    goal = resolve_lonlat_point(terrain, geo, 8.57, 47.39, 200.0, "amsl", "goal")
    assert start[2] == round((terrain.height_at(*start[:2]) + 60.0) / 20.0)
    assert goal[2] == 10
    result = plan(terrain, start, goal)
    wp = [waypoint_geo(terrain, geo, w.index) for w in result.waypoints]
    assert wp[0]["lonlat"][0] == pytest.approx(8.51, abs=0.0015)
    assert wp[0]["lonlat"][1] == pytest.approx(47.345, abs=0.001)
    assert wp[-1]["lonlat"][0] == pytest.approx(8.57, abs=0.0015)
    assert wp[-1]["alt_amsl_m"] == 200.0
    for w, g in zip(result.waypoints, wp, strict=True):
        assert g["alt_agl_m"] == pytest.approx(g["alt_amsl_m"] - terrain.height_at(*w.index[:2]))
        assert g["alt_agl_m"] > 0


def test_lonlat_point_errors():
    data, _ = lonlat_dem(nodata_block=True)
    grid = read_dem(data, cell_m=100.0, resampling="nearest", **BIG)
    geo = grid.georeference
    terrain = voxelise(grid.heights_m, VoxelParams(cell_m=100.0, dz_m=20.0, z_max_m=600.0, clearance_m=20.0))
    with pytest.raises(OutOfBounds, match="off the terrain") as off:
        resolve_lonlat_point(terrain, geo, 9.5, 47.37, 50.0, "agl", "start")
    assert off.value.code == "out_of_bounds"
    with pytest.raises(BelowGround) as below:
        resolve_lonlat_point(terrain, geo, 8.52, 47.35, 50.0, "amsl", "goal")
    assert below.value.code == "below_ground"
    with pytest.raises(OutOfBounds, match="ceiling"):
        resolve_lonlat_point(terrain, geo, 8.52, 47.35, 5000.0, "amsl")
    with pytest.raises(NodataPoint) as nod:
        resolve_lonlat_point(terrain, geo, 8.535, 47.37, 50.0, "agl")
    assert nod.value.code == "nodata_point"
    with pytest.raises(InvalidRequest):
        resolve_lonlat_point(terrain, geo, 200.0, 47.37, 50.0, "agl")
    with pytest.raises(InvalidRequest):
        resolve_lonlat_point(terrain, geo, 8.52, 47.35, 50.0, "msl")
    with pytest.raises(NotGeoreferenced):
        resolve_lonlat_point(terrain, None, 8.52, 47.35, 50.0)


def test_nodata_columns_blocked_and_never_entered():
    data, _ = lonlat_dem(nodata_block=True)
    grid = read_dem(data, cell_m=100.0, resampling="nearest", **BIG)
    inner = np.isnan(grid.heights_m)
    assert grid.nodata_columns > 20
    geo = grid.georeference
    terrain = voxelise(grid.heights_m, VoxelParams(cell_m=100.0, dz_m=20.0, z_max_m=400.0, clearance_m=20.0))
    assert terrain.nodata_columns == grid.nodata_columns
    assert not terrain.free[inner.T].any()
    # straight across the nodata block, west to east through its middle
    start = resolve_lonlat_point(terrain, geo, 8.515, 47.37, 60.0, "agl")
    goal = resolve_lonlat_point(terrain, geo, 8.565, 47.37, 60.0, "agl")
    result = plan(terrain, start, goal)
    for i, j, _ in result.voxels:
        assert not np.isnan(grid.heights_m[j, i])
    js = {int(j) for _, j, _ in result.voxels}
    assert len(js) > 1  # it had to leave the straight row to go round


# --------------------------------------------------------------------------- ASCII grid

ASC = """ncols 5
nrows 4
xllcorner 8.5
yllcorner 47.3
cellsize 0.001
NODATA_value -9999
1 2 3 4 5
6 7 -9999 9 10
11 12 13 14 15
16 17 18 19 20
"""


def test_ascii_grid_in_metres_without_crs_is_local_and_south_up():
    asc = ASC.replace("cellsize 0.001", "cellsize 10").replace("8.5", "1000").replace("47.3", "2000")
    grid = read_dem(asc.encode(), cell_m=None, **BIG)
    assert grid.crs_wkt is None and grid.bounds_lonlat is None
    assert "no CRS: treated as a local metric grid" in grid.notes
    assert grid.resampling is None and grid.cell_m == 10.0
    assert grid.heights_m[0].tolist() == [16, 17, 18, 19, 20]  # the last line is the south row
    assert np.isnan(grid.heights_m[2, 2]) and grid.nodata_columns == 1
    assert grid.origin == (1005.0, 2005.0)
    assert grid.bounds == (1000.0, 2000.0, 1050.0, 2040.0)
    assert grid.georeference.to_dict()["local"] is True


def test_ascii_grid_in_degrees_without_crs_gets_a_warning_note():
    grid = read_dem(ASC.encode(), cell_m=None, **BIG)
    assert grid.crs_wkt is None and any("EPSG:4326" in n for n in grid.notes)


def test_ascii_grid_with_crs_given_is_reprojected():
    grid = read_dem(ASC.encode(), cell_m=20.0, resampling="nearest", crs="EPSG:4326", **BIG)
    assert grid.epsg == 32632 and grid.is_geographic_source
    assert any("taken from the request" in n for n in grid.notes)
    lon_w, lat_s, lon_e, lat_n = grid.bounds_lonlat
    assert lon_w == pytest.approx(8.5, abs=0.0005) and lat_n == pytest.approx(47.304, abs=0.0005)
    # The highest value (20) is the south-east cell: it lands in the south-east.
    j, i = np.unravel_index(np.nanargmax(grid.heights_m), grid.heights_m.shape)
    lon, lat = grid.georeference.to_lonlat(i * 20.0, j * 20.0)
    assert lon == pytest.approx(8.5045, abs=0.001) and lat == pytest.approx(47.3005, abs=0.001)


def test_upsampling_to_finer_cells():
    h = np.arange(12, dtype=float).reshape(3, 4)
    data = geotiff_bytes(h, crs="EPSG:32632", transform=from_origin(500000, 5000000, 30, 30))
    grid = read_dem(data, cell_m=10.0, resampling="nearest", **BIG)
    assert grid.shape == (9, 12) and grid.epsg == 32632
    assert grid.heights_m[0, 0] == 8.0 and grid.heights_m[-1, -1] == 3.0  # SW and NE source cells
    assert grid.origin == (500005.0, 4999915.0)


# --------------------------------------------------------------------------- bad inputs


def test_not_a_raster():
    with pytest.raises(InvalidRaster) as exc:
        read_dem(b"this is a shopping list, not a DEM\n" * 10, cell_m=None, **BIG)
    assert exc.value.code == "invalid_raster"
    with pytest.raises(InvalidRaster):
        read_dem(b"", cell_m=None, **BIG)


@pytest.mark.parametrize("keep", [0.3, 0.6, 0.95], ids=["30pct", "60pct", "95pct"])
def test_truncated_tiff(keep):
    h = np.random.default_rng(1).uniform(0, 100, (200, 200))
    data = geotiff_bytes(h, crs="EPSG:32632", transform=from_origin(500000, 5000000, 10, 10))
    with pytest.raises(InvalidRaster):
        read_dem(data[: int(len(data) * keep)], cell_m=None, **BIG)


def huge_tiff_header(width: int, height: int) -> bytes:
    """A tiny little-endian TIFF whose header declares ``width x height`` float32
    pixels in one strip that is not there."""
    entries = [  # (tag, type, count, value): SHORT=3, LONG=4
        (256, 4, 1, width),
        (257, 4, 1, height),
        (258, 3, 1, 32),
        (259, 3, 1, 1),
        (262, 3, 1, 1),
        (273, 4, 1, 8 + 2 + 12 * 11 + 4),
        (277, 3, 1, 1),
        (278, 4, 1, height),
        (279, 4, 1, min(width * height * 4, 2**32 - 1)),
        (284, 3, 1, 1),
        (339, 3, 1, 3),
    ]
    ifd = struct.pack("<H", len(entries))
    for tag, typ, count, value in entries:
        ifd += struct.pack("<HHI", tag, typ, count) + (
            struct.pack("<HH", value, 0) if typ == 3 else struct.pack("<I", value)
        )
    return b"II*\x00" + struct.pack("<I", 8) + ifd + struct.pack("<I", 0) + b"\x00" * 64


def test_huge_declared_size_rejected_before_reading():
    data = huge_tiff_header(200_000, 150_000)  # 3e10 cells in a file of ~200 bytes
    assert len(data) < 300
    with pytest.raises(TooLarge) as exc:
        read_dem(data, cell_m=None, **BIG)
    assert exc.value.code == "too_large" and exc.value.figures["actual"] == 200_000 * 150_000


def test_cell_limits():
    h = np.zeros((100, 100))
    data = geotiff_bytes(h, crs="EPSG:32632", transform=from_origin(500000, 5000000, 10, 10))
    with pytest.raises(TooLarge, match="the raster"):
        read_dem(data, cell_m=None, max_bytes=10**7, max_cells=9_999)
    # fine at native size, too many once resampled to 1 m
    assert read_dem(data, cell_m=None, max_bytes=10**7, max_cells=10_000).shape == (100, 100)
    with pytest.raises(TooLarge, match="resampled"):
        read_dem(data, cell_m=1.0, max_bytes=10**7, max_cells=10_000)
    with pytest.raises(TooLarge) as exc:
        read_dem(data, cell_m=None, max_bytes=1000, max_cells=10**6)
    assert exc.value.figures["limit"] == 1000


@pytest.mark.parametrize("crs", ["EPSG:999999", "not a crs", "+proj=nonsense"], ids=["code", "text", "proj"])
def test_wrong_crs_string(crs):
    with pytest.raises(InvalidCRS) as exc:
        read_dem(ASC.encode(), cell_m=None, crs=crs, **BIG)
    assert exc.value.code == "invalid_crs"


def test_crs_contradicting_the_file():
    data = geotiff_bytes(np.zeros((4, 4)), crs="EPSG:32632", transform=from_origin(500000, 5000000, 10, 10))
    with pytest.raises(InvalidCRS, match="contradicts"):
        read_dem(data, cell_m=None, crs="EPSG:32633", **BIG)
    assert read_dem(data, cell_m=None, crs="EPSG:32632", **BIG).epsg == 32632


def test_all_nodata_and_bad_parameters():
    data = geotiff_bytes(np.full((4, 4), -9999.0), crs="EPSG:32632", transform=from_origin(0, 40, 10, 10))
    with pytest.raises(InvalidRaster, match="no valid height"):
        read_dem(data, cell_m=None, **BIG)
    ok = geotiff_bytes(np.zeros((4, 4)), crs="EPSG:32632", transform=from_origin(0, 40, 10, 10))
    with pytest.raises(InvalidRequest, match="resampling"):
        read_dem(ok, cell_m=None, resampling="magic", **BIG)
    with pytest.raises(InvalidRequest, match="cell_m"):
        read_dem(ok, cell_m=-5.0, **BIG)


def test_projected_crs_in_feet_goes_to_utm():
    # NAD83 / Ohio North (ftUS): cells in feet would disagree with heights in metres
    data = geotiff_bytes(
        np.full((10, 10), 200.0), crs="EPSG:3734", transform=from_origin(2_200_000, 700_000, 100, 100)
    )
    grid = read_dem(data, cell_m=30.0, **BIG)
    assert grid.epsg == 32617 and any("non-metric" in n for n in grid.notes)
    assert np.nanmax(grid.heights_m) == pytest.approx(200.0)


def test_georeference_dict_round_trip_and_errors():
    g = Georeference(crs="EPSG:32632", origin_xy=(500005.0, 4999915.0), cell_m=10.0)
    assert Georeference.from_dict(g.to_dict()) == g
    lon, lat = g.to_lonlat(0.0, 0.0)
    x, y = g.from_lonlat(lon, lat)
    assert abs(x) < 1e-6 and abs(y) < 1e-6
    with pytest.raises(InvalidRequest):
        Georeference.from_dict({"crs": "EPSG:32632"})
    with pytest.raises(NotGeoreferenced, match="no CRS"):
        Georeference(crs=None, origin_xy=(0, 0), cell_m=10.0, local=True).to_lonlat(0, 0)
