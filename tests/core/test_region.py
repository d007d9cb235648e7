"""core.region: a region DEM read by windows, voxelised by tiles, tiles as bytes."""

from __future__ import annotations

import shutil
import threading
from pathlib import Path

import numpy as np
import pytest
import rasterio
from hypothesis import given, settings
from hypothesis import strategies as st
from rasterio.enums import Resampling

from core import InvalidTerrain, VoxelParams, voxelise
from core.errors import InvalidRequest, OutOfBounds
from core.geo import InvalidCRS, InvalidRaster, NotGeoreferenced, read_dem
from core.region import (
    REGION_MAX_AGL_M,
    TileKey,
    open_region,
    tile_from_bytes,
    tile_key,
    tile_to_bytes,
    voxelise_tile,
    window_bands,
)
from tests.conftest import REAL_DEM
from tests.geotiffs import UTM, write_geotiff, write_quads

DEM = REAL_DEM
BIG = dict(max_bytes=50_000_000, max_cells=5_000_000)

# The synthetic UTM region: NX x NY cells of 10 m, north-west corner (W0, N0).
NX, NY, CELL = 237, 203, 10.0
W0, N0 = 500_000.0, 5_200_000.0
# Where the four quadrant files meet, in file rows/columns (north-up).
SPLIT_ROW, SPLIT_COL = 97, 120
# Planning cells (i, j) that are nodata: on tile edges of size 8 (i or j = 8k - 1, 8k),
# at the region's edges and corners, and one block inside.
NODATA_CELLS = [
    (0, 0),
    (NX - 1, NY - 1),
    (0, 50),
    (NX - 1, 77),
    (31, 0),
    (100, NY - 1),
    (7, 7),
    (8, 8),
    (15, 40),
    (16, 41),
    (63, 64),
    (64, 63),
    (119, 105),
    (120, 106),
]
NODATA_BLOCK = (slice(140, 150), slice(40, 47))  # [j, i], planning frame


def hilly_heights() -> np.ndarray:
    """South-up float32-representable heights: hills 40-450 m, a cliff, flat
    terraces on multiples of 5 m (exact ties with dz = 10 m and clearance)."""
    j, i = np.mgrid[0:NY, 0:NX].astype(np.float64)
    h = (
        40.0
        + 260.0 * np.exp(-(((i - 60) / 35) ** 2 + ((j - 140) / 30) ** 2))
        + 150.0 * np.exp(-(((i - 170) / 25) ** 2 + ((j - 60) / 40) ** 2))
        + 25.0 * np.sin(i / 7.0) * np.cos(j / 9.0)
    )
    h[:, 200:] += 120.0  # a cliff facing west
    h[: NY // 2, : NX // 3] = np.round(h[: NY // 2, : NX // 3] / 5.0) * 5.0  # terraces
    h = h.astype(np.float32).astype(np.float64)
    for i_, j_ in NODATA_CELLS:
        h[j_, i_] = np.nan
    h[NODATA_BLOCK] = np.nan
    return h


@pytest.fixture(scope="module")
def ref() -> np.ndarray:
    return hilly_heights()


@pytest.fixture(scope="module")
def files(tmp_path_factory, ref) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("region")
    out = {"tif": write_geotiff(root / "region.tif", ref, W0, N0)}
    quads, vrt = write_quads(root, ref, W0, N0, (SPLIT_ROW, SPLIT_COL), untiled=("b_ne",))
    out["vrt"], out["folder"] = vrt, quads
    out["low"] = write_geotiff(root / "low.tif", ref - 160.0, W0, N0)  # partly below the datum
    return out


def padded(a: np.ndarray, i0: int, j0: int, width: int, height: int, fill=np.nan) -> np.ndarray:
    """The window [j0:j0+height, i0:i0+width] of a south-up array, ``fill`` off it."""
    out = np.full((height, width), fill, dtype=a.dtype)
    ny, nx = a.shape
    ia, ib, ja, jb = max(i0, 0), min(i0 + width, nx), max(j0, 0), min(j0 + height, ny)
    if ia < ib and ja < jb:
        out[ja - j0 : jb - j0, ia - i0 : ib - i0] = a[ja:jb, ia:ib]
    return out


# --------------------------------------------------------------------------- the frame


def test_utm_geotiff_opens_in_its_own_frame(files):
    with open_region(files["tif"]) as r:
        assert (r.nx, r.ny, r.cell_m, r.epsg) == (NX, NY, CELL, 32633)
        assert r.resampling is None and not r.is_geographic_source
        assert r.bounds == (W0, N0 - NY * CELL, W0 + NX * CELL, N0)
        assert r.georeference.origin_xy == (W0 + 5.0, N0 - NY * CELL + 5.0)
        assert r.georeference.has_lonlat and "UTM zone 33N" in r.crs_wkt
        lon_w, lat_s, lon_e, lat_n = r.bounds_lonlat
        assert 14.9 < lon_w < lon_e < 15.1 and 46.9 < lat_s < lat_n < 47.0
        assert (r.windows_read, r.bytes_read) == (0, 0)  # opening reads no height
        assert r.tiles_shape(8) == (30, 26) and r.tiles_shape(NX) == (1, 1) and r.tiles_shape(203) == (2, 1)
        # the same grid read_dem makes from the same bytes
        grid = read_dem(Path(files["tif"]).read_bytes(), **BIG)
        assert grid.origin == r.georeference.origin_xy and grid.bounds == r.bounds
        assert np.array_equal(grid.heights_m, r.read_window(0, 0, NX, NY), equal_nan=True)


WINDOWS = {
    "inside": (10, 20, 31, 17),
    "one-cell": (5, 6, 1, 1),
    "across-both-file-edges": (SPLIT_COL - 5, NY - SPLIT_ROW - 4, 11, 9),
    "across-the-column-edge": (SPLIT_COL - 1, 3, 2, 50),
    "past-west-and-south": (-4, -3, 12, 10),
    "past-east-and-north": (NX - 6, NY - 2, 13, 7),
    "larger-than-the-region": (-2, -3, NX + 5, NY + 7),
    "wholly-outside": (NX + 3, 0, 5, 5),
}


@pytest.mark.parametrize("kind", ["tif", "vrt", "folder"])
@pytest.mark.parametrize("window", list(WINDOWS.values()), ids=list(WINDOWS))
def test_windowed_reads_equal_the_full_array(files, ref, kind, window):
    with open_region(files[kind]) as r:
        assert (r.nx, r.ny, r.cell_m, r.bounds) == (NX, NY, CELL, (W0, N0 - NY * CELL, W0 + NX * CELL, N0))
        got = r.read_window(*window)
        assert got.dtype == np.float64 and got.shape == (window[3], window[2])
        assert np.array_equal(got, padded(ref, *window), equal_nan=True)


def test_vrt_and_folder_have_the_single_files_heights_and_own_ids(files):
    with open_region(files["tif"]) as a, open_region(files["vrt"]) as b, open_region(files["folder"]) as c:
        full = a.read_window(0, 0, NX, NY)
        assert np.array_equal(full, b.read_window(0, 0, NX, NY), equal_nan=True)
        assert np.array_equal(full, c.read_window(0, 0, NX, NY), equal_nan=True)
        assert c.crs_wkt == a.crs_wkt and c.georeference == a.georeference
        assert len({a.content_id, b.content_id, c.content_id}) == 3


def test_folder_with_a_gap_and_different_nodata(tmp_path, ref):
    west = ref[:, :50].copy()
    east = ref[:, 80:].copy()
    write_geotiff(tmp_path / "w.tif", west, W0, N0)
    write_geotiff(tmp_path / "e.tif", east, W0 + 80 * CELL, N0, nodata=-32768.0)
    (tmp_path / "readme.txt").write_text("not a tile")
    with open_region(tmp_path) as r:
        assert (r.nx, r.ny) == (NX, NY)
        full = r.read_window(0, 0, NX, NY)
    assert np.isnan(full[:, 50:80]).all()  # the gap between the files
    assert np.array_equal(full[:, :50], west, equal_nan=True)
    assert np.array_equal(full[:, 80:], east, equal_nan=True)


@pytest.mark.parametrize("problem", ["empty", "other-crs", "misaligned", "other-pixel-size"])
def test_folders_that_do_not_mosaic(tmp_path, ref, problem):
    if problem != "empty":
        write_geotiff(tmp_path / "a.tif", ref[:20, :20], W0, N0)
        west, crs, cell = W0 + 300.0, UTM, CELL
        if problem == "other-crs":
            crs = "EPSG:32632"
        elif problem == "misaligned":
            west += 3.0
        else:
            cell = 5.0
        write_geotiff(tmp_path / "b.tif", ref[:20, :20], west, N0, crs=crs, cell=cell)
    with pytest.raises(InvalidRaster):
        open_region(tmp_path)


def test_unreadable_sources(tmp_path):
    with pytest.raises(InvalidRaster, match="no such"):
        open_region(tmp_path / "absent.tif")
    junk = tmp_path / "junk.tif"
    junk.write_bytes(b"not a raster at all\n" * 50)
    with pytest.raises(InvalidRaster):
        open_region(junk)
    with pytest.raises(InvalidRequest, match="cell_m"):
        open_region(junk, cell_m=0.0)
    with pytest.raises(InvalidRequest, match="resampling"):
        open_region(junk, resampling="magic")


def test_crs_contradicting_the_file(files):
    with pytest.raises(InvalidCRS, match="contradicts"):
        open_region(files["tif"], crs="EPSG:32632")


def test_resampled_to_another_cell_size(files, ref):
    # 20 m cells over 10 m pixels: warped, on read_dem's grid, and windows agree with the whole.
    with open_region(files["tif"], cell_m=20.0) as r:
        assert (r.nx, r.ny, r.resampling) == (NX // 2, NY // 2, "bilinear")
        full = r.read_window(0, 0, r.nx, r.ny)
        grid = read_dem(Path(files["tif"]).read_bytes(), cell_m=20.0, **BIG)
        assert grid.origin == r.georeference.origin_xy and grid.shape == full.shape
        for w in [(3, 4, 17, 9), (50, 40, 30, 30), (r.nx - 5, r.ny - 5, 9, 9)]:
            assert np.array_equal(r.read_window(*w), padded(full, *w), equal_nan=True)


# --------------------------------------------------------------------------- a geographic ESRI ASCII grid


# Wider than GDAL's 512-pixel warp blocks, so that a whole-grid read and a window
# are warped in different chunks unless the reader forces blocks.
ASC_NX, ASC_NY, ASC_RES = 700, 90, 0.0005
ASC_W, ASC_S = 14.95, 46.95


def asc_values() -> np.ndarray:
    """North-up heights with six decimals (float32 would round them), some nodata."""
    r, c = np.mgrid[0:ASC_NY, 0:ASC_NX].astype(np.float64)
    h = np.round(300.0 + 80.0 * np.sin(c / 11.0) * np.cos(r / 7.0) + 0.123457 * c + 0.000001 * r, 6)
    h[40:44, 60:65] = -9999.0
    return h


@pytest.fixture(scope="module")
def asc_path(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("asc") / "lonlat.asc"
    rows = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in asc_values())
    path.write_text(
        f"ncols {ASC_NX}\nnrows {ASC_NY}\nxllcorner {ASC_W}\nyllcorner {ASC_S}\n"
        f"cellsize {ASC_RES}\nNODATA_value -9999\n{rows}\n"
    )
    return path


def test_lonlat_ascii_grid_goes_to_its_utm_zone_on_read_dems_grid(asc_path):
    with open_region(asc_path, crs="EPSG:4326") as r:
        assert r.epsg == 32633 and r.is_geographic_source and r.resampling == "bilinear"
        assert any("CRS taken from the request" in n for n in r.notes)
        grid = read_dem(asc_path.read_bytes(), crs="EPSG:4326", **BIG)
        assert (r.cell_m, (r.ny, r.nx), r.georeference.origin_xy) == (grid.cell_m, grid.shape, grid.origin)
        lon_w, lat_s, lon_e, lat_n = r.bounds_lonlat
        assert lon_w == pytest.approx(ASC_W, abs=0.001)
        assert lat_n == pytest.approx(ASC_S + ASC_NY * ASC_RES, abs=0.001)
        full = r.read_window(0, 0, r.nx, r.ny)
        # read_dem warps in one piece, with GDAL's approximate transformer fitted to other
        # chunks: the same surface, to under a metre on hills of +-80 m
        both = ~np.isnan(full) & ~np.isnan(grid.heights_m)
        assert both.mean() > 0.95
        assert np.abs(full[both] - grid.heights_m[both]).max() < 1.0
        rng = np.random.default_rng(7)
        for _ in range(40):
            i0, j0 = rng.integers(-5, r.nx), rng.integers(-5, r.ny)
            w, h = rng.integers(1, 40), rng.integers(1, 40)
            assert np.array_equal(r.read_window(i0, j0, w, h), padded(full, i0, j0, w, h), equal_nan=True)
        # a known corner, back to lon/lat: the SW cell's centre lies inside the file's SW corner
        lon, lat = r.georeference.to_lonlat(0.0, 0.0)
        assert ASC_W <= lon <= ASC_W + 0.01 and ASC_S <= lat <= ASC_S + 0.01
        fi, fj = r.cell_of_lonlat(lon, lat)
        assert fi == pytest.approx(0.0, abs=1e-6) and fj == pytest.approx(0.0, abs=1e-6)


def test_ascii_heights_keep_their_decimals(asc_path):
    # With nearest resampling every height is one the file spells out, to the last digit.
    values = asc_values()
    spelled = set(values[values != -9999.0].tolist())
    with open_region(asc_path, crs="EPSG:4326", resampling="nearest") as r:
        full = r.read_window(0, 0, r.nx, r.ny)
    got = full[~np.isnan(full)]
    assert len(got) > 0.9 * full.size and set(got.tolist()) <= spelled


def test_folder_of_lonlat_ascii_tiles(asc_path, tmp_path):
    values = asc_values()
    for name, cols in (("west", slice(0, 350)), ("east", slice(350, ASC_NX))):
        rows = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in values[:, cols])
        (tmp_path / f"{name}.asc").write_text(
            f"ncols {cols.stop - cols.start}\nnrows {ASC_NY}\nxllcorner {ASC_W + cols.start * ASC_RES}\n"
            f"yllcorner {ASC_S}\ncellsize {ASC_RES}\nNODATA_value -9999\n{rows}\n"
        )
    with open_region(tmp_path, crs="EPSG:4326") as folder, open_region(asc_path, crs="EPSG:4326") as one:
        assert (folder.nx, folder.ny, folder.georeference) == (one.nx, one.ny, one.georeference)
        a = folder.read_window(-3, -3, folder.nx + 6, folder.ny + 6)
        assert np.array_equal(a, one.read_window(-3, -3, one.nx + 6, one.ny + 6), equal_nan=True)
    # the tiles' heights keep their decimals through the mosaic too
    with open_region(tmp_path, crs="EPSG:4326", resampling="nearest") as folder:
        got = folder.read_window(0, 0, folder.nx, folder.ny)
    assert set(got[~np.isnan(got)].tolist()) <= set(values[values != -9999.0].tolist())


# --------------------------------------------------------------------------- the counters


def test_counters_count_every_read(files):
    with open_region(files["tif"]) as r:
        r.read_window(10, 10, 20, 5)
        assert (r.windows_read, r.bytes_read) == (1, 100 * 4)  # float32 source
        r.read_window(10, 10, 20, 5)  # the same window again is read again
        assert (r.windows_read, r.bytes_read) == (2, 200 * 4)
        r.read_window(-5, -5, 10, 10)  # only the 5 x 5 cells inside are read
        assert (r.windows_read, r.bytes_read) == (3, 225 * 4)
        r.read_window(NX, NY, 4, 4)  # nothing inside: nothing read
        assert (r.windows_read, r.bytes_read) == (3, 225 * 4)
        voxelise_tile(r, 2, 3, 8, VoxelParams())
        assert (r.windows_read, r.bytes_read) == (4, 225 * 4 + 12 * 12 * 4)


def test_reads_from_many_threads(files, ref):
    with open_region(files["tif"]) as r:
        rng = np.random.default_rng(3)
        windows = [
            (
                int(rng.integers(-5, NX)),
                int(rng.integers(-5, NY)),
                int(rng.integers(1, 40)),
                int(rng.integers(1, 40)),
            )
            for _ in range(200)
        ]
        bad: list[tuple] = []

        def work(part):
            for w in part:
                if not np.array_equal(r.read_window(*w), padded(ref, *w), equal_nan=True):
                    bad.append(w)

        threads = [threading.Thread(target=work, args=(windows[k::4],)) for k in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert bad == [] and r.windows_read == sum(
            1 for i0, j0, w, h in windows if i0 < NX and j0 < NY and i0 + w > 0 and j0 + h > 0
        )


def test_closed_region_refuses_reads(files):
    r = open_region(files["tif"])
    r.close()
    r.close()
    assert r.closed
    with pytest.raises(ValueError, match="closed"):
        r.read_window(0, 0, 2, 2)


def test_bad_windows(files):
    with open_region(files["tif"]) as r:
        with pytest.raises(InvalidRequest):
            r.read_window(0, 0, 0, 3)
        with pytest.raises(InvalidRequest):
            r.read_window(0.5, 0, 2, 3)


# --------------------------------------------------------------------------- identity and summaries


def test_content_id_is_the_bytes_and_the_grid(files, tmp_path):
    copy = tmp_path / "elsewhere.tif"
    shutil.copyfile(files["tif"], copy)
    with open_region(files["tif"]) as a, open_region(copy) as b, open_region(files["tif"], cell_m=20.0) as c:
        assert len(a.content_id) == 64 and int(a.content_id, 16) >= 0
        assert a.content_id == b.content_id  # where the file lies does not matter
        assert a.content_id != c.content_id  # another grid over the same bytes
        before = a.windows_read
        a.content_id  # noqa: B018  (hashing the file is not a height read)
        assert a.windows_read == before
    data = bytearray(copy.read_bytes())
    data[-1] ^= 0xFF
    copy.write_bytes(bytes(data))
    with open_region(copy) as b:
        assert b.content_id != a.content_id


def test_height_range_only_where_cheap(files, tmp_path, ref):
    with open_region(files["tif"]) as r:
        assert r.height_range_m is None  # no statistics, no overviews: not worth a full read
        assert r.windows_read == 0
    stats = write_geotiff(tmp_path / "stats.tif", ref, W0, N0)
    with rasterio.open(stats, "r+") as ds:
        ds.update_tags(1, STATISTICS_MINIMUM="12.5", STATISTICS_MAXIMUM="480.25")
    with open_region(stats) as r:
        assert r.height_range_m == (12.5, 480.25)
    ovr = write_geotiff(tmp_path / "cog-like.tif", ref, W0, N0)
    with rasterio.open(ovr, "r+") as ds:
        ds.build_overviews([2, 4, 8], Resampling.nearest)
    with open_region(ovr) as r:
        lo, hi = r.height_range_m
        assert np.nanmin(ref) <= lo < hi <= np.nanmax(ref)
        assert hi - lo > 0.8 * (np.nanmax(ref) - np.nanmin(ref))
        assert r.windows_read == 1 and r.bytes_read == 30 * 26 * 4  # the 1/8 overview, once
        assert r.height_range_m == (lo, hi) and r.windows_read == 1


def test_cells_of_crs_points(files):
    with open_region(files["tif"]) as r:
        x0, y0 = r.georeference.origin_xy
        assert r.cell_of_crs(x0, y0) == (0.0, 0.0)
        assert r.cell_of_crs(x0 + 125.0, y0 + 40.0) == (12.5, 4.0)
        fi, fj = r.cell_of_crs(np.array([x0, x0 + 10.0]), np.array([y0, y0 + 20.0]))
        assert fi.tolist() == [0.0, 1.0] and fj.tolist() == [0.0, 2.0]
        lon, lat = r.georeference.to_lonlat(10 * CELL, 20 * CELL)
        fi, fj = r.cell_of_lonlat(lon, lat)
        assert fi == pytest.approx(10.0, abs=1e-6) and fj == pytest.approx(20.0, abs=1e-6)
        with pytest.raises(InvalidRequest):
            r.cell_of_lonlat(200.0, 47.0)


# --------------------------------------------------------------------------- tiles against voxelise


def oracle_bands(heights: np.ndarray, params: VoxelParams) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, count)`` per column [j, i] from voxelise in one piece, after checking
    that every column's free set is one interval."""
    agl = REGION_MAX_AGL_M if params.max_agl_m is None else params.max_agl_m
    high = float(np.nanmax(heights)) + agl + 3 * params.dz_m
    full = VoxelParams(
        cell_m=params.cell_m,
        dz_m=params.dz_m,
        z_max_m=high,
        clearance_m=params.clearance_m,
        side_rule=params.side_rule,
        max_agl_m=agl,
    )
    free = voxelise(heights, full).free.astype(bool)  # (nx, ny, nz)
    count = free.sum(axis=2)
    lo = np.where(count > 0, free.argmax(axis=2), 0)
    k = np.arange(free.shape[2])
    interval = (k >= lo[..., None]) & (k < (lo + count)[..., None])
    assert np.array_equal(interval, free), "a column's free set is not one interval"
    assert not free[..., -1].any(), "the oracle's ceiling cut a band"
    return lo.T.astype(np.int32), count.T.astype(np.int32)


def check_tiles_against_oracle(region, size: int, params: VoxelParams) -> tuple[np.ndarray, np.ndarray]:
    """Every tile's three arrays, own cells and ring, equal the one-piece result, which
    is returned as ``(lo, count)``."""
    heights = region.read_window(0, 0, region.nx, region.ny)
    lo, count = oracle_bands(heights, params)
    ntx, nty = region.tiles_shape(size)
    tiles = {}
    for ty in range(nty):
        for tx in range(ntx):
            h, tlo, tcount = voxelise_tile(region, tx, ty, size, params)
            assert h.shape == tlo.shape == tcount.shape == (size + 2, size + 2)
            assert h.dtype == np.float64 and tlo.dtype == tcount.dtype == np.int32
            w = (tx * size - 1, ty * size - 1, size + 2, size + 2)
            assert np.array_equal(h, padded(heights, *w), equal_nan=True), (tx, ty)
            assert np.array_equal(tcount, padded(count, *w, fill=0)), (tx, ty)
            assert np.array_equal(tlo, padded(lo, *w, fill=0)), (tx, ty)
            tiles[tx, ty] = (tlo, tcount)
    # The ring is the neighbours' own cells: east, north and north-east neighbours.
    for (tx, ty), (tlo, tcount) in tiles.items():
        if (tx + 1, ty) in tiles:
            nlo, ncount = tiles[tx + 1, ty]
            assert np.array_equal(tcount[1:-1, -1], ncount[1:-1, 1])
            assert np.array_equal(tlo[1:-1, -1], nlo[1:-1, 1])
        if (tx, ty + 1) in tiles:
            nlo, ncount = tiles[tx, ty + 1]
            assert np.array_equal(tcount[-1, 1:-1], ncount[1, 1:-1])
            assert np.array_equal(tlo[-1, 1:-1], nlo[1, 1:-1])
        if (tx + 1, ty + 1) in tiles:
            assert tcount[-1, -1] == tiles[tx + 1, ty + 1][1][1, 1]
    return lo, count


TILE_CASES = {
    "paper-c10-dz10-s8": ("tif", 8, VoxelParams(clearance_m=10.0, side_rule="paper")),
    "max8-c10-dz10-s8": ("tif", 8, VoxelParams(clearance_m=10.0, side_rule="max8")),
    "paper-c0-dz7.3-s13": ("tif", 13, VoxelParams(dz_m=7.3, clearance_m=0.0, side_rule="paper")),
    "max8-c0-dz7.3-s13": ("tif", 13, VoxelParams(dz_m=7.3, clearance_m=0.0, side_rule="max8")),
    "paper-c25-dz2.5-agl40-s5": ("tif", 5, VoxelParams(dz_m=2.5, clearance_m=25.0, max_agl_m=40.0)),
    "max8-c15-agl30-s3": ("tif", 3, VoxelParams(clearance_m=15.0, side_rule="max8", max_agl_m=30.0)),
    "below-datum-paper-c0": ("low", 8, VoxelParams(clearance_m=0.0, side_rule="paper")),
    "below-datum-max8-c10": ("low", 11, VoxelParams(clearance_m=10.0, side_rule="max8")),
    "vrt-paper": ("vrt", 16, VoxelParams(clearance_m=10.0)),
    "folder-max8": ("folder", 9, VoxelParams(clearance_m=10.0, side_rule="max8")),
}


@pytest.mark.parametrize("kind, size, params", list(TILE_CASES.values()), ids=list(TILE_CASES))
def test_tiles_equal_the_one_piece_voxelisation(files, ref, kind, size, params):
    with open_region(files[kind]) as r:
        lo, count = check_tiles_against_oracle(r, size, params)
    assert np.count_nonzero(count) > 0.5 * NX * NY
    if kind == "low":  # bands clamped at k = 0, and columns whose ceiling is below the datum
        assert ((lo == 0) & (count > 0)).sum() > 100 and ((count == 0) & ~np.isnan(ref)).any()
    # the fixture puts nodata on tile edges of size 8 and on the region's edges
    assert np.isnan(ref[[0, 7, 8, 63, 64], [0, 7, 8, 64, 63]]).all()


@pytest.mark.parametrize("side_rule", ["paper", "max8"])
def test_tiles_of_a_warped_geographic_region(asc_path, side_rule):
    with open_region(asc_path, crs="EPSG:4326") as r:
        params = VoxelParams(cell_m=r.cell_m, dz_m=5.0, clearance_m=5.0, side_rule=side_rule)
        lo, count = check_tiles_against_oracle(r, 7, params)
        assert np.count_nonzero(count) > 0.5 * r.nx * r.ny


def test_the_tile_window_is_read_with_a_two_cell_halo(files):
    with open_region(files["tif"]) as r:
        voxelise_tile(r, 1, 1, 8, VoxelParams())
        assert r.bytes_read == 12 * 12 * 4  # (size + 4)^2 cells of float32
        voxelise_tile(r, 0, 0, 8, VoxelParams())  # the corner: only 10 x 10 of them lie inside
        assert r.bytes_read == (144 + 100) * 4


def test_bad_tiles(files):
    with open_region(files["tif"]) as r:
        with pytest.raises(OutOfBounds):
            voxelise_tile(r, 30, 0, 8, VoxelParams())
        with pytest.raises(OutOfBounds):
            voxelise_tile(r, 0, -1, 8, VoxelParams())
        with pytest.raises(InvalidRequest):
            voxelise_tile(r, 0, 0, 0, VoxelParams())
        with pytest.raises(InvalidTerrain, match="cell_m"):
            voxelise_tile(r, 0, 0, 8, VoxelParams(cell_m=20.0))
        with pytest.raises(InvalidTerrain):
            voxelise_tile(r, 0, 0, 8, VoxelParams(dz_m=0.0))


# The pure band function against voxelise on small random grids; NaN padding stands for
# the grid's edge, as the region's outside does.
@settings(max_examples=150, deadline=None)
@given(
    grid=st.integers(1, 6).flatmap(
        lambda nx: st.lists(
            st.lists(
                st.one_of(
                    st.sampled_from([0.0, 5.0, 10.0, 12.5, -20.0, 300.0, np.nan]), st.floats(-50.0, 400.0)
                ),
                min_size=nx,
                max_size=nx,
            ),
            min_size=1,
            max_size=6,
        )
    ),
    dz=st.sampled_from([10.0, 7.3, 2.5, 0.1 * 3]),
    clearance=st.sampled_from([0.0, 10.0, 2.5]),
    side_rule=st.sampled_from(["paper", "max8"]),
    agl=st.sampled_from([120.0, 15.0, 0.5]),
)
def test_window_bands_equal_voxelise(grid, dz, clearance, side_rule, agl):
    h = np.array(grid, dtype=np.float64)
    params = VoxelParams(dz_m=dz, clearance_m=clearance, side_rule=side_rule, max_agl_m=agl)
    heights, lo, count = window_bands(np.pad(h, 1, constant_values=np.nan), params)
    assert np.array_equal(heights, h, equal_nan=True)
    try:
        want_lo, want_count = oracle_bands(h, params)
    except InvalidTerrain:  # all nodata, or no voxel free anywhere
        assert not count.any()
        return
    assert np.array_equal(count, want_count) and np.array_equal(lo, want_lo)


# --------------------------------------------------------------------------- the codec and the key

RID = "ab" * 32


def a_tile(files, tx=3, ty=2, size=8):
    with open_region(files["tif"]) as r:
        return r.content_id, voxelise_tile(r, tx, ty, size, VoxelParams(clearance_m=10.0))


def test_codec_round_trip_is_exact(files):
    rid, (h, lo, count) = a_tile(files, 0, 0)  # a corner tile: NaN ring, nodata cells
    key = TileKey.of(rid, 0, 0, 8, VoxelParams(clearance_m=10.0))
    data = tile_to_bytes(key, h, lo, count)
    got = tile_from_bytes(data, expect=key)
    assert got is not None
    gh, glo, gcount = got
    assert np.isnan(h).any() and np.array_equal(gh, h, equal_nan=True)
    assert np.array_equal(glo, lo) and np.array_equal(gcount, count)
    assert (gh.dtype, glo.dtype, gcount.dtype) == (np.float64, np.int32, np.int32)
    assert np.array_equal(gh.view(np.uint64), h.view(np.uint64))  # bit for bit, NaNs too
    assert len(data) < 100 + 10 * 10 * 16 + len(rid)


def test_codec_rejects_damage(files):
    rid, arrays = a_tile(files)
    key = TileKey.of(rid, 3, 2, 8, VoxelParams(clearance_m=10.0))
    data = tile_to_bytes(key, *arrays)
    for pos in [0, 5, 9, 40, 60, len(data) // 2, len(data) - 5, len(data) - 1]:
        bad = bytearray(data)
        bad[pos] ^= 0x01
        assert tile_from_bytes(bytes(bad), expect=key) is None, pos
    for keep in [0, 3, 50, len(data) - 4, len(data) - 1]:
        assert tile_from_bytes(data[:keep], expect=key) is None, keep
    assert tile_from_bytes(data + b"\x00", expect=key) is None
    assert tile_from_bytes(b"DWTL" + b"\x00" * 2000, expect=key) is None
    assert tile_from_bytes("not bytes", expect=key) is None  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "other",
    [
        dict(tx=4),
        dict(ty=3),
        dict(region_id="cd" * 32),
        dict(dz_m=5.0),
        dict(clearance_m=0.0),
        dict(side_rule="max8"),
        dict(max_agl_m=100.0),
        dict(cell_m=20.0),
    ],
    ids=lambda d: next(iter(d)),
)
def test_codec_value_for_other_key_fields_is_a_miss(files, other):
    rid, arrays = a_tile(files)
    key = TileKey.of(rid, 3, 2, 8, VoxelParams(clearance_m=10.0))
    data = tile_to_bytes(key, *arrays)
    fields = {**key.__dict__, **other}
    assert tile_from_bytes(data, expect=TileKey(**fields)) is None


def test_codec_value_for_another_size_is_a_miss(files):
    rid, arrays = a_tile(files)
    data = tile_to_bytes(TileKey.of(rid, 3, 2, 8, VoxelParams()), *arrays)
    assert tile_from_bytes(data, expect=TileKey.of(rid, 3, 2, 9, VoxelParams())) is None
    with pytest.raises(ValueError, match="arrays"):
        tile_to_bytes(TileKey.of(rid, 3, 2, 9, VoxelParams()), *arrays)


def test_tile_key():
    p = VoxelParams(clearance_m=10.0)
    key = tile_key(RID, 3, 2, 128, p)
    prefix, version, kind, region, digest, tx, ty = key.split(":")
    assert (prefix, version, kind, region, tx, ty) == ("downwind", "v1", "tile", RID, "3", "2")
    assert len(digest) == 16 and int(digest, 16) >= 0
    # z_max_m is no setting of a tile
    assert key == tile_key(RID, 3, 2, 128, VoxelParams(clearance_m=10.0, z_max_m=999.0))
    # max_agl_m None is the region default: the same tiles, the same key
    assert key == tile_key(RID, 3, 2, 128, VoxelParams(clearance_m=10.0, max_agl_m=REGION_MAX_AGL_M))
    others = [
        tile_key(RID, 3, 2, 64, p),
        tile_key(RID, 2, 3, 128, p),
        tile_key("cd" * 32, 3, 2, 128, p),
        tile_key(RID, 3, 2, 128, VoxelParams(clearance_m=10.0, cell_m=5.0)),
        tile_key(RID, 3, 2, 128, VoxelParams(clearance_m=10.0, dz_m=5.0)),
        tile_key(RID, 3, 2, 128, VoxelParams(clearance_m=0.0)),
        tile_key(RID, 3, 2, 128, VoxelParams(clearance_m=10.0, side_rule="max8")),
        tile_key(RID, 3, 2, 128, VoxelParams(clearance_m=10.0, max_agl_m=60.0)),
    ]
    assert len({key, *others}) == len(others) + 1
    with pytest.raises(InvalidRequest):
        tile_key("not:hex", 0, 0, 8, p)


# --------------------------------------------------------------------------- the real DEM


@pytest.fixture(scope="module")
def whitebox() -> Path:
    return DEM


def test_whitebox_opens_as_a_local_region_and_a_tile_voxelises(whitebox):
    with open_region(whitebox) as r:
        grid = read_dem(whitebox.read_bytes(), **BIG)  # the 89.98 x 90.02 m pixels made square
        assert (r.ny, r.nx) == grid.shape == (188, 237)
        assert r.cell_m == grid.cell_m == pytest.approx(89.9835, abs=1e-3)
        assert r.epsg is None and r.bounds_lonlat is None and r.resampling == "bilinear"
        assert r.georeference.local and not r.georeference.has_lonlat
        assert r.georeference.origin_xy == grid.origin
        assert any("LOCAL_CS" in n for n in r.notes)
        with pytest.raises(NotGeoreferenced):
            r.cell_of_lonlat(-78.5, 44.1)
        assert r.cell_of_crs(*grid.origin) == (0.0, 0.0)
        full = r.read_window(0, 0, r.nx, r.ny)
        assert np.nanmin(full) >= 212 and np.nanmax(full) <= 1233
        # the same warp as read_dem's (an affine resampling, so no chunk-fitted transformer)
        assert np.nanmax(np.abs(full - grid.heights_m)) < 1e-6
        params = VoxelParams(cell_m=r.cell_m, dz_m=50.0, clearance_m=50.0, max_agl_m=300.0)
        h, lo, count = voxelise_tile(r, 1, 1, 64, params)
        assert h.shape == (66, 66) and (count > 0).all()
        want_lo, want_count = oracle_bands(full, params)
        w = (63, 63, 66, 66)
        assert np.array_equal(count, padded(want_count, *w, fill=0))
        assert np.array_equal(lo, padded(want_lo, *w, fill=0))
        # the band starts above the ground plus clearance and ends at 300 m above ground
        assert ((lo * 50.0) > h + 50.0).all() and (((lo + count - 1) * 50.0) <= h + 300.0).all()
