"""A region DEM read by windows and voxelised by tiles.

An operator points the service at one DEM for a whole region (say 50 km x 50 km
at 10 m, 25 M cells).  A plan never reads, let alone voxelises, all of it:
:func:`open_region` opens the source once and :meth:`RegionDEM.read_window`
reads the few windows a corridor needs, in the planning frame of
:mod:`core.geo` (square metric cells, row ``j = 0`` at the south, ``i``
running east; a geographic source goes to its UTM zone).

The region is cut into square tiles of ``size`` cells.  :func:`voxelise_tile`
turns one tile into a free band per column, ``[band_lo, band_lo + band_count)``
in levels ``k`` (``z = k * dz_m`` above the datum), which is voxel for voxel
what :func:`core.terrain.voxelise` gives on the whole region in one piece
(paper Eq. 1, with the ``max_agl_m`` ceiling that a region always has).
:func:`tile_to_bytes` / :func:`tile_from_bytes` store a tile without pickle,
under the key :func:`tile_key`.

Tile layout: three ``(size + 2, size + 2)`` arrays indexed ``[j, i]``
south-up, the tile's own cells at ``[1:-1, 1:-1]`` and a one-cell ring of its
neighbours' columns around them; array cell ``(i, j)`` of tile ``(tx, ty)`` is
global cell ``(tx*size + i - 1, ty*size + j - 1)``.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import struct
import threading
import warnings
import zlib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any
from xml.sax.saxutils import escape

import numpy as np

from core.errors import InvalidRequest, InvalidTerrain, OutOfBounds
from core.geo import (
    GDAL_READ_OPTIONS,
    RESAMPLING_METHODS,
    Georeference,
    InvalidRaster,
    PlanningGrid,
    gdal_errors,
    planning_grid,
    without_paths,
)
from core.terrain import MAX_ABS_HEIGHT_M, MAX_LEVELS, SIDE_RULES, VoxelParams, column_bands

if TYPE_CHECKING:
    from rasterio.io import DatasetReader, MemoryFile
    from rasterio.vrt import WarpedVRT

# rasterio (GDAL, 0.1 s) is imported by the functions that open or read a DEM, as core.geo does: a
# process that plans on uploaded terrains never loads it.

__all__ = [
    "REGION_MAX_AGL_M",
    "RegionDEM",
    "TileKey",
    "window_bands",
    "open_region",
    "region_max_agl_m",
    "tile_from_bytes",
    "tile_key",
    "tile_to_bytes",
    "voxelise_tile",
]

#: The ceiling above ground of a region's voxels where VoxelParams gives none,
#: in metres (light-UAV rules commonly cap flight at 120 m above ground).
REGION_MAX_AGL_M = 120.0

#: File names a region folder mosaics, matched case-insensitively.
TILE_SUFFIXES: tuple[str, ...] = (".tif", ".tiff", ".asc")

# Bumped whenever the meaning of a region's heights changes for the same
# bytes (the reader, the warp options), so that old cached tiles miss.
_REGION_FORMAT = b"downwind-region-v1"

# Read by GDAL's warper block by block, a warped pixel is always computed in
# the same chunk, whatever window asked for it; GDAL's faster whole-window
# path would compute it in a chunk of that window instead, and two reads of one
# cell could then differ in the last bits (the approximate transformer and the
# resampling scale are per chunk).  Tiles must agree with the one-piece grid to
# the last bit, so every read goes through blocks.
_READ_OPTIONS: dict[str, str] = {**GDAL_READ_OPTIONS, "GDAL_VRT_WARP_USE_DATASET_RASTERIO": "NO"}

_HASH_CHUNK = 1 << 20


# ---------------------------------------------------------------------------
# Opening: a file, a VRT or a folder of tiles
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _TileFile:
    path: str
    files: tuple[str, ...]
    width: int
    height: int
    transform: Any
    crs_wkt: str | None
    nodata: float | None


def _inspect_tile(path: str) -> _TileFile:
    import rasterio

    with rasterio.open(path) as ds:
        if ds.count < 1:
            raise InvalidRaster(f"{os.path.basename(path)} has no band")
        return _TileFile(
            path=path,
            files=tuple(ds.files),
            width=ds.width,
            height=ds.height,
            transform=ds.transform,
            crs_wkt=ds.crs.to_wkt() if ds.crs is not None else None,
            nodata=ds.nodata,
        )


def _mosaic_vrt(folder: Path) -> tuple[str, list[str]]:
    """A VRT document over the GeoTIFF/ASC tiles of ``folder``, and the files it reads.

    A VRT rather than a window read per file: GDAL then clips every window to
    each tile, converts their types and nodata, caches blocks and fills gaps
    between tiles with nodata, and a folder is read by the same code as a
    single file or an operator's own VRT.  Tiles must share one CRS and lie on
    one north-up grid of one pixel size; where they overlap, the later name
    wins (VRT sources paint in order).
    """
    from pyproj import CRS

    names = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in TILE_SUFFIXES)
    if not names:
        raise InvalidRaster(f"the folder {folder} holds no {'/'.join(TILE_SUFFIXES)} file")
    tiles = [_inspect_tile(str(p.resolve())) for p in names]
    first = tiles[0]
    xres, yres = first.transform.a, first.transform.e
    crs_wkts = {t.crs_wkt for t in tiles}
    if len(crs_wkts) > 1:
        known = [(t, t.crs_wkt) for t in tiles if t.crs_wkt is not None]
        if len(known) < len(tiles):
            raise InvalidRaster("some tiles of the folder have a CRS and others none")
        # Every tile has a CRS here, so known[0] is the first tile.
        ref = CRS.from_wkt(known[0][1])
        for t, wkt in known[1:]:
            if not ref.equals(CRS.from_wkt(wkt), ignore_axis_order=True):
                raise InvalidRaster(
                    f"tiles {os.path.basename(first.path)} and {os.path.basename(t.path)} have different CRSs"
                )
    for t in tiles:
        tr = t.transform
        name = os.path.basename(t.path)
        if tr.b != 0 or tr.d != 0 or tr.a <= 0 or tr.e >= 0:
            raise InvalidRaster(f"tile {name} is not a north-up grid; only north-up tiles can be mosaicked")
        if abs(tr.a - xres) > 1e-9 * abs(xres) or abs(tr.e - yres) > 1e-9 * abs(yres):
            raise InvalidRaster(f"tile {name} has {tr.a:g} x {-tr.e:g} pixels, not {xres:g} x {-yres:g}")
    west = min(t.transform.c for t in tiles)
    north = max(t.transform.f for t in tiles)
    east = max(t.transform.c + xres * t.width for t in tiles)
    south = min(t.transform.f + yres * t.height for t in tiles)
    width, height = round((east - west) / xres), round((south - north) / yres)

    sources = []
    for t in tiles:
        col, row = (t.transform.c - west) / xres, (t.transform.f - north) / yres
        if abs(col - round(col)) > 1e-6 or abs(row - round(row)) > 1e-6:
            raise InvalidRaster(f"tile {os.path.basename(t.path)} is not aligned with the others' pixels")
        nodata = "" if t.nodata is None else f"<NODATA>{t.nodata!r}</NODATA>"
        sources.append(
            "<ComplexSource>"
            f'<SourceFilename relativeToVRT="0">{escape(t.path)}</SourceFilename>'
            "<SourceBand>1</SourceBand>"
            f'<SrcRect xOff="0" yOff="0" xSize="{t.width}" ySize="{t.height}"/>'
            f'<DstRect xOff="{round(col)}" yOff="{round(row)}" xSize="{t.width}" ySize="{t.height}"/>'
            f"{nodata}</ComplexSource>"
        )
    srs = f"<SRS>{escape(first.crs_wkt)}</SRS>" if first.crs_wkt else ""
    gt = ", ".join(repr(float(v)) for v in (west, xres, 0.0, north, 0.0, yres))
    xml = (
        f'<VRTDataset rasterXSize="{width}" rasterYSize="{height}">{srs}'
        f"<GeoTransform>{gt}</GeoTransform>"
        '<VRTRasterBand dataType="Float64" band="1"><NoDataValue>nan</NoDataValue>'
        + "".join(sources)
        + "</VRTRasterBand></VRTDataset>"
    )
    files = [f for t in tiles for f in t.files]
    return xml, files


# ---------------------------------------------------------------------------
# RegionDEM
# ---------------------------------------------------------------------------


class RegionDEM:
    """A region's DEM, opened once and read by windows in the planning frame.

    Build it with :func:`open_region`.  The grid is ``nx`` x ``ny`` square cells
    of ``cell_m`` metres; cell ``(i, j)`` has its centre ``(i*cell_m, j*cell_m)``
    metres east and north of the south-west cell's centre, which is
    ``georeference.origin_xy`` in the CRS.  Heights are metres above the DEM's
    vertical datum, NaN for nodata.

    One rasterio dataset is not thread-safe: every read holds a lock, so one
    region may serve many threads (one at a time).  A dataset does not survive
    a fork either: open the region in the process that reads it.

    Attributes
    ----------
    crs_wkt, epsg:
        The planning grid's CRS (None without one; ``epsg`` None for a local CRS).
    cell_m, nx, ny:
        Cell size in metres and the grid's size in cells.
    georeference:
        A :class:`core.geo.Georeference`, origin at the south-west cell's centre.
    bounds:
        ``(west, south, east, north)`` cell edges in the CRS.
    bounds_lonlat:
        The same box in degrees, None without an Earth CRS.
    resampling:
        The resampling method when the source is warped onto the grid, else None.
    notes:
        What was assumed about the source, in sentences.
    windows_read, bytes_read:
        How many reads reached the source, and the bytes of heights they
        delivered (cells times the sample size of the dataset read: the
        source's own type, or 8 for a warped source).
    """

    def __init__(
        self, path: str | os.PathLike, *, crs: str | None, cell_m: float | None, resampling: str
    ) -> None:
        self._lock = threading.Lock()
        self._hash_lock = threading.Lock()
        self._content_id: str | None = None
        self._height_range: tuple[float, float] | None = None
        self._height_range_known = False
        self.windows_read = 0
        self.bytes_read = 0
        self.notes: list[str] = []
        self._memfile: MemoryFile | None = None
        self._src: DatasetReader | None = None
        self._ds: DatasetReader | WarpedVRT | None = None
        self._closed = False
        root = Path(path)
        if not root.exists():
            raise InvalidRaster(f"no such file or folder: {root}")
        import rasterio
        from rasterio.errors import NotGeoreferencedWarning
        from rasterio.io import MemoryFile

        try:
            with warnings.catch_warnings(), rasterio.Env(**_READ_OPTIONS):
                # A raster without a geotransform is a legal local grid (given cell_m).
                warnings.simplefilter("ignore", NotGeoreferencedWarning)
                if root.is_dir():
                    xml, self._files = _mosaic_vrt(root)
                    self._memfile = MemoryFile(xml.encode(), ext=".vrt")
                    self._src = self._memfile.open()
                    self.notes.append(f"a mosaic of {len(self._files)} file(s) in a folder, as a VRT")
                else:
                    self._src = rasterio.open(root)
                    self._files = list(self._src.files)
                grid = planning_grid(self._src, cell_m=cell_m, crs=crs, notes=self.notes)
                if grid.resample:
                    self._ds = self._warp(grid, resampling)
                    self.resampling: str | None = resampling
                else:
                    self._ds = self._src
                    self.resampling = None
        except gdal_errors() as exc:
            self.close()
            raise InvalidRaster(f"cannot read {root} as a region DEM: {without_paths(str(exc))}") from exc
        except BaseException:
            self.close()
            raise
        self._grid: PlanningGrid = grid
        self.path = str(root)
        self.crs_wkt = grid.crs_wkt
        self.epsg = grid.epsg
        self.cell_m = grid.cell_m
        self.nx, self.ny = grid.nx, grid.ny
        self.georeference: Georeference = grid.georeference
        self.bounds = grid.bounds
        self.bounds_lonlat = grid.bounds_lonlat
        self.is_geographic_source = grid.is_geographic_source
        src = self._source()
        self.source_shape = (int(src.height), int(src.width))
        self._sample_bytes = np.dtype(self._dataset().dtypes[0]).itemsize

    def _source(self) -> DatasetReader:
        """The opened source (the file, or the folder's VRT); ``__init__`` opens it or raises."""
        if self._src is None:
            raise ValueError("the region's source dataset is not open")
        return self._src

    def _dataset(self) -> DatasetReader | WarpedVRT:
        """What windows are read from: the source, or its warp onto the planning grid."""
        if self._ds is None:
            raise ValueError("the region's dataset is not open")
        return self._ds

    def _warp(self, grid: PlanningGrid, resampling: str) -> WarpedVRT:
        from rasterio.enums import Resampling
        from rasterio.vrt import WarpedVRT

        src_crs, dst_crs = grid.warp_crs()
        src = self._source()
        return WarpedVRT(
            src,
            src_crs=src_crs,
            src_transform=grid.src_transform,
            crs=dst_crs,
            transform=grid.transform,
            width=grid.nx,
            height=grid.ny,
            resampling=Resampling[resampling],
            dtype="float64",
            nodata=np.nan,
            # One resampling scale (target pixels per source pixel) for the
            # whole grid, rather than one per warped chunk: the kernel of a
            # downsampling method is then the same in every block.
            XSCALE=repr(grid.nx / src.width),
            YSCALE=repr(grid.ny / src.height),
        )

    # ------------------------------------------------------------------ reading

    def read_window(self, i0: int, j0: int, width: int, height: int) -> np.ndarray:
        """Heights of a window of the planning grid, south-up.

        Parameters
        ----------
        i0, j0:
            Global cell of the window's south-west corner (may lie outside).
        width, height:
            Window size in cells along i (east) and j (north), at least 1.

        Returns
        -------
        numpy.ndarray
            ``(height, width)`` float64 heights in metres, ``[j - j0, i - i0]``;
            NaN for nodata and for cells outside the region, and for heights
            beyond +-100 km (an undeclared nodata such as float32's lowest
            value, which :func:`core.terrain.voxelise` would refuse).  Only
            the part inside the region is read from the source.

        Raises
        ------
        InvalidRequest
            A size below 1 or an index that is not an integer.
        """
        i0, j0, width, height = (
            _as_int(v, n) for v, n in ((i0, "i0"), (j0, "j0"), (width, "width"), (height, "height"))
        )
        if width < 1 or height < 1:
            raise InvalidRequest(f"a window is at least 1 x 1 cells, got {width} x {height}")
        # Clipped to the region and padded here rather than read "boundless":
        # a WarpedVRT refuses boundless reads, and the counters then count
        # only cells that exist.
        out = np.full((height, width), np.nan, dtype=np.float64)
        ia, ib = max(i0, 0), min(i0 + width, self.nx)
        ja, jb = max(j0, 0), min(j0 + height, self.ny)
        if ia >= ib or ja >= jb:
            return out  # wholly outside: nothing to read
        # Rows of the dataset run north to south: planning row j is row ny-1-j.
        import rasterio
        from rasterio.windows import Window

        window = Window(ia, self.ny - jb, ib - ia, jb - ja)
        with self._lock:
            if self._closed:
                raise ValueError("the region is closed")
            with rasterio.Env(**_READ_OPTIONS):
                band = self._dataset().read(1, window=window, masked=True)
            self.windows_read += 1
            self.bytes_read += band.size * self._sample_bytes
        heights = np.ma.filled(band.astype(np.float64), np.nan)[::-1, :]
        # An undeclared nodata (float32's lowest, say) is no terrain in metres.
        with np.errstate(invalid="ignore"):
            heights[~(np.abs(heights) <= MAX_ABS_HEIGHT_M)] = np.nan
        out[ja - j0 : jb - j0, ia - i0 : ib - i0] = heights
        return out

    # ------------------------------------------------------------------ identity and summaries

    @property
    def content_id(self) -> str:
        """A stable hex SHA-256 of the source's content and the planning grid.

        It streams every file the source reads (a GeoTIFF and its sidecars, a
        VRT and its sources, a folder's tiles, in order) through hashlib, then
        the grid's definition (CRS, cell, size, transform, resampling).  The
        same bytes opened the same way give the same id wherever they lie (a
        VRT's own text names its sources, so relative source paths keep it
        movable).  Computed on first use and kept, so a file changed under an
        open region is not noticed: reopen it.  The cost is one read of the
        files: 25 M float32 cells are a 100 MB file, about 0.1 s from the page
        cache (SHA-256 runs at about 1.4 GB/s), else the time to read 100 MB.
        """
        with self._hash_lock:
            if self._content_id is None:
                digest = hashlib.sha256(_REGION_FORMAT)
                for name in self._files:
                    size = os.path.getsize(name)
                    digest.update(struct.pack("<Q", size))  # so two files never read as one
                    with open(name, "rb") as f:
                        while chunk := f.read(_HASH_CHUNK):
                            digest.update(chunk)
                g = self._grid
                t = g.transform
                definition = "|".join(
                    [
                        g.src_crs.to_wkt() if g.src_crs is not None else "",
                        g.crs_wkt or "",
                        float(g.cell_m).hex(),
                        str(g.nx),
                        str(g.ny),
                        ",".join(float(v).hex() for v in (t.a, t.b, t.c, t.d, t.e, t.f)),
                        self.resampling or "",
                    ]
                )
                digest.update(definition.encode())
                self._content_id = digest.hexdigest()
            return self._content_id

    @property
    def height_range_m(self) -> tuple[float, float] | None:
        """Lowest and highest height in metres, where that is cheap; else None.

        From the band's statistics in the file where it has them (exact, unless
        GDAL computed them approximately), or from the source's coarsest
        overview (then a little narrower than the true range).  Never by
        reading every cell.
        """
        with self._lock:
            if not self._height_range_known:
                if self._closed:
                    raise ValueError("the region is closed")
                self._height_range = self._cheap_height_range()
                self._height_range_known = True
            return self._height_range

    def _cheap_height_range(self) -> tuple[float, float] | None:
        src = self._source()
        tags = src.tags(1)
        try:
            lo, hi = float(tags["STATISTICS_MINIMUM"]), float(tags["STATISTICS_MAXIMUM"])
            if math.isfinite(lo) and math.isfinite(hi) and lo <= hi:
                return lo, hi
        except (KeyError, ValueError):
            pass
        factors = src.overviews(1)
        if not factors:
            return None
        f = max(factors)
        shape = (math.ceil(src.height / f), math.ceil(src.width / f))
        import rasterio

        with rasterio.Env(**_READ_OPTIONS):
            band = src.read(1, out_shape=shape, masked=True)  # GDAL serves it from the overview
        self.windows_read += 1
        self.bytes_read += band.size * np.dtype(src.dtypes[0]).itemsize
        heights = np.ma.filled(band.astype(np.float64), np.nan)
        with np.errstate(invalid="ignore"):
            heights[~(np.abs(heights) <= MAX_ABS_HEIGHT_M)] = np.nan
        if np.isnan(heights).all():
            return None
        return float(np.nanmin(heights)), float(np.nanmax(heights))

    # ------------------------------------------------------------------ geometry

    def cell_of_crs(self, x, y):
        """``(x, y)`` in the region's CRS -> fractional cell ``(i, j)``.

        Integers are cell centres; scalars or arrays.  Works for a local CRS too.
        """
        x_m, y_m = self.georeference.crs_to_local(x, y)
        fi, fj = np.divide(x_m, self.cell_m), np.divide(y_m, self.cell_m)
        return (float(fi), float(fj)) if np.ndim(fi) == 0 else (fi, fj)

    def cell_of_lonlat(self, lon, lat):
        """``(lon, lat)`` in degrees (WGS 84) -> fractional cell ``(i, j)``.

        Raises :class:`core.geo.NotGeoreferenced` without an Earth CRS and
        :class:`InvalidRequest` for an out-of-range longitude or latitude.
        """
        x_m, y_m = self.georeference.from_lonlat(lon, lat)
        fi, fj = np.divide(x_m, self.cell_m), np.divide(y_m, self.cell_m)
        return (float(fi), float(fj)) if np.ndim(fi) == 0 else (fi, fj)

    def tiles_shape(self, size: int) -> tuple[int, int]:
        """``(ntx, nty)``: how many tiles of ``size`` cells cover the region."""
        size = _tile_size(size)
        return -(-self.nx // size), -(-self.ny // size)

    # ------------------------------------------------------------------ lifetime

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    def close(self) -> None:
        """Close the datasets; reads then raise ValueError.  Safe to call twice."""
        with self._lock:
            self._closed = True
            for ds in (self._ds, self._src, self._memfile):
                if ds is not None and not ds.closed:
                    ds.close()

    def __enter__(self) -> RegionDEM:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return (
            f"RegionDEM({self.path!r}, {self.nx} x {self.ny} cells of {self.cell_m:g} m, "
            f"epsg={self.epsg}{', closed' if self._closed else ''})"
        )


def open_region(
    path: str | os.PathLike,
    crs: str | None = None,
    cell_m: float | None = None,
    *,
    resampling: str = "bilinear",
) -> RegionDEM:
    """Open a region DEM for windowed reads in the planning frame.

    Parameters
    ----------
    path:
        A GeoTIFF (tiled or Cloud-Optimized), a GDAL VRT, an ESRI ASCII grid, or
        a folder of GeoTIFF/ASC tiles on one grid (mosaicked through a VRT held
        in memory).
    crs:
        A CRS (``"EPSG:4326"``, WKT, PROJ string) for a source without one, or
        with only a LOCAL_CS; it may not contradict a real CRS in the file.
    cell_m:
        Square cell size in metres; None keeps the native size (the smaller
        pixel side for non-square pixels, the UTM equivalent for degrees).
    resampling:
        One of :data:`core.geo.RESAMPLING_METHODS`, used where the source is
        warped onto the grid (a geographic or non-metric CRS, non-square or
        flipped pixels, another cell size).

    Returns
    -------
    RegionDEM
        Nothing but the header has been read.  A geographic source is warped on
        the fly to its WGS 84 UTM zone on a fixed grid (the one
        :func:`core.geo.read_dem` would make); a LOCAL_CS in metres is a local
        grid.

    Raises
    ------
    InvalidRaster
        No such path, not a raster, tiles that do not mosaic, a rotated grid.
    InvalidCRS
        A ``crs`` that pyproj cannot read or that contradicts the file's.
    InvalidRequest
        A bad ``cell_m`` or ``resampling``.
    """
    if cell_m is not None and not (
        isinstance(cell_m, int | float)
        and not isinstance(cell_m, bool)
        and math.isfinite(cell_m)
        and cell_m > 0
    ):
        raise InvalidRequest(f"cell_m must be a finite number > 0, got {cell_m!r}", field="cell_m")
    if resampling not in RESAMPLING_METHODS:
        raise InvalidRequest(
            f"resampling must be one of {RESAMPLING_METHODS}, got {resampling!r}", field="resampling"
        )
    return RegionDEM(path, crs=crs, cell_m=cell_m, resampling=resampling)


def _as_int(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise InvalidRequest(f"{name} must be an integer, got {value!r}", field=name)
    return int(value)


def _tile_size(size: object) -> int:
    size = _as_int(size, "size")
    if size < 1:
        raise InvalidRequest(f"a tile is at least 1 cell wide, got size={size}", field="size")
    return size


# ---------------------------------------------------------------------------
# Tile voxelisation
# ---------------------------------------------------------------------------


def region_max_agl_m(params: VoxelParams) -> float:
    """The ceiling above ground a region's voxels have: ``params.max_agl_m``,
    or :data:`REGION_MAX_AGL_M` where it is None."""
    return REGION_MAX_AGL_M if params.max_agl_m is None else float(params.max_agl_m)


def window_bands(heights_m: np.ndarray, params: VoxelParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The free band of every inner column of a height window (paper Eq. 1).

    Parameters
    ----------
    heights_m:
        ``(H, W)`` heights in metres, south-up, NaN for nodata and for cells
        off the region; ``H, W >= 3``.  The outer one-cell ring is read only as
        the neighbours of the inner columns.
    params:
        ``dz_m``, ``clearance_m``, ``side_rule`` and ``max_agl_m`` (None means
        :data:`REGION_MAX_AGL_M`).  ``z_max_m`` is not used: a region's
        ceiling is ``max_agl_m`` above the ground.

    Returns
    -------
    heights, band_lo, band_count:
        ``(H - 2, W - 2)`` arrays, ``[j, i]``: the inner heights (float64), and
        for each column the lowest free level ``band_lo`` and the number of
        free levels ``band_count`` (int32; 0 = blocked, and then ``band_lo`` is
        0).

    Notes
    -----
    The bands are :func:`core.terrain.column_bands` of the window, so a
    column's result is exactly what :func:`core.terrain.voxelise` gives it on
    any grid that contains the window, NaN in the window standing for both
    nodata and the grid's edge (``voxelise`` replaces a missing neighbour by
    the cell itself in both cases).
    """
    h = np.asarray(heights_m, dtype=np.float64)
    if h.ndim != 2 or h.shape[0] < 3 or h.shape[1] < 3:
        raise InvalidTerrain(f"a height window must be at least 3 x 3 cells, got shape {h.shape}")
    inner = h[1:-1, 1:-1].copy()
    if np.isnan(h).all():  # off the region, or nodata throughout: every column blocked
        blocked = np.zeros(inner.shape, dtype=np.int32)
        return inner, blocked, blocked.copy()
    # As many levels as a terrain may have: every band ends at its own AGL ceiling below them.
    unbounded = replace(params, z_max_m=(MAX_LEVELS - 2) * params.dz_m, max_agl_m=region_max_agl_m(params))
    lo, count = column_bands(h, unbounded)
    lo, count = lo.T[1:-1, 1:-1], count.T[1:-1, 1:-1]
    return inner, np.where(count > 0, lo, 0).astype(np.int32), np.ascontiguousarray(count)


def _check_tile(
    region: RegionDEM, tx: object, ty: object, size: object, params: VoxelParams
) -> tuple[int, int, int]:
    size = _tile_size(size)
    tx, ty = _as_int(tx, "tx"), _as_int(ty, "ty")
    ntx, nty = region.tiles_shape(size)
    if not (0 <= tx < ntx and 0 <= ty < nty):
        raise OutOfBounds(
            f"tile [{tx},{ty}] is outside the region's {ntx} x {nty} tiles of {size} cells",
            index=[tx, ty],
            shape=[ntx, nty],
        )
    params.validate()
    if abs(params.cell_m - region.cell_m) > 1e-9 * region.cell_m:
        raise InvalidTerrain(
            f"cell_m={params.cell_m:g} m does not match the region's {region.cell_m:g} m cells",
            field="cell_m",
        )
    return tx, ty, size


def voxelise_tile(
    region: RegionDEM, tx: int, ty: int, size: int, params: VoxelParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Voxelise one tile of a region as free bands per column (paper Eq. 1).

    Parameters
    ----------
    region:
        The region.
    tx, ty:
        Tile index, ``0 <= tx < ntx``, ``0 <= ty < nty`` (:meth:`RegionDEM.tiles_shape`).
    size:
        Tile side in cells.
    params:
        ``cell_m`` (must be the region's), ``dz_m``, ``clearance_m``,
        ``side_rule`` and ``max_agl_m`` in metres (None: :data:`REGION_MAX_AGL_M`);
        ``z_max_m`` is not used.

    Returns
    -------
    heights_m, band_lo, band_count:
        ``(size + 2, size + 2)`` arrays ``[j, i]`` south-up: the tile's own
        cells at ``[1:-1, 1:-1]`` and a ring of its neighbours' columns; array
        cell ``(i, j)`` is global cell ``(tx*size + i - 1, ty*size + j - 1)``.
        Heights are float64 metres (NaN: nodata or off the region); the free
        levels of a column are ``band_lo <= k < band_lo + band_count`` (int32),
        voxel for voxel those of :func:`core.terrain.voxelise` on the whole
        region in one piece (see :func:`window_bands`).

    Raises
    ------
    OutOfBounds
        A tile index off the region.
    InvalidTerrain
        Bad voxel settings, or a ``cell_m`` other than the region's.
    InvalidRequest
        A size below 1.

    Notes
    -----
    One window of ``(size + 4)^2`` cells is read: the ring's own side rule
    needs its neighbours, so the halo is two cells.
    """
    tx, ty, size = _check_tile(region, tx, ty, size, params)
    window = region.read_window(tx * size - 2, ty * size - 2, size + 4, size + 4)
    return window_bands(window, params)


# ---------------------------------------------------------------------------
# Keys and the byte codec
# ---------------------------------------------------------------------------

_KEY_VERSION = 1
_SIDE_CODES = {rule: code for code, rule in enumerate(SIDE_RULES, start=1)}
_HEX_ID = re.compile(r"[0-9a-f]{1,128}")


@dataclass(frozen=True)
class TileKey:
    """What a cached tile was made for: the region, the tile and the voxel settings."""

    region_id: str
    tx: int
    ty: int
    size: int
    cell_m: float
    dz_m: float
    clearance_m: float
    side_rule: str
    max_agl_m: float

    @classmethod
    def of(cls, region_content_id: str, tx: int, ty: int, size: int, params: VoxelParams) -> TileKey:
        """The key of tile ``(tx, ty)`` of ``size`` cells under ``params``."""
        if not isinstance(region_content_id, str) or not _HEX_ID.fullmatch(region_content_id):
            raise InvalidRequest("a region content id is a lowercase hex digest")
        if params.side_rule not in _SIDE_CODES:
            raise InvalidTerrain(f"side_rule must be one of {SIDE_RULES}, got {params.side_rule!r}")
        return cls(
            region_id=region_content_id,
            tx=_as_int(tx, "tx"),
            ty=_as_int(ty, "ty"),
            size=_tile_size(size),
            cell_m=float(params.cell_m),
            dz_m=float(params.dz_m),
            clearance_m=float(params.clearance_m),
            side_rule=params.side_rule,
            max_agl_m=region_max_agl_m(params),
        )

    @property
    def settings_digest(self) -> str:
        """16 hex digits over cell_m, dz_m, clearance_m, side_rule, max_agl_m and size."""
        text = (
            f"cell_m={self.cell_m.hex()}|dz_m={self.dz_m.hex()}|clearance_m={self.clearance_m.hex()}|"
            f"side_rule={self.side_rule}|max_agl_m={self.max_agl_m.hex()}|size={self.size}"
        )
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def key(self) -> str:
        """``downwind:v1:tile:<region>:<settings digest>:<tx>:<ty>``."""
        return f"downwind:v{_KEY_VERSION}:tile:{self.region_id}:{self.settings_digest}:{self.tx}:{self.ty}"


def tile_key(region_content_id: str, tx: int, ty: int, size: int, params: VoxelParams) -> str:
    """The store key of a tile: ``downwind:v1:tile:<region>:<settings digest>:<tx>:<ty>``.

    The settings digest covers ``cell_m``, ``dz_m``, ``clearance_m``,
    ``side_rule``, ``max_agl_m`` (after its region default) and ``size``;
    ``z_max_m`` does not change a tile and is left out.
    """
    return TileKey.of(region_content_id, tx, ty, size, params).key


# Layout (little-endian):
#   magic b"DWTL" | u16 format version | u16 side rule code | i32 tx | i32 ty | u32 size
#   | f64 cell_m | f64 dz_m | f64 clearance_m | f64 max_agl_m | u16 region id length
#   then the region id (ASCII), then heights f64, band_lo i32, band_count i32,
#   each (size+2)^2 in C order [j, i], and last a u32 CRC-32 of all before it.
_MAGIC = b"DWTL"
_FORMAT_VERSION = 1
_HEAD = struct.Struct("<4sHHiiIddddH")
_CRC = struct.Struct("<I")


def tile_to_bytes(key: TileKey, heights_m: np.ndarray, band_lo: np.ndarray, band_count: np.ndarray) -> bytes:
    """Encode a tile for the store (no pickle).

    Parameters
    ----------
    key:
        What the tile was made for (:meth:`TileKey.of`).
    heights_m, band_lo, band_count:
        The ``(size + 2, size + 2)`` arrays of :func:`voxelise_tile`.

    Returns
    -------
    bytes
        A versioned header with the key's fields, the raw little-endian
        arrays, and a CRC-32 over all of it.
    """
    n = key.size + 2
    arrays = (
        np.ascontiguousarray(heights_m, dtype="<f8"),
        np.ascontiguousarray(band_lo, dtype="<i4"),
        np.ascontiguousarray(band_count, dtype="<i4"),
    )
    for a in arrays:
        if a.shape != (n, n):
            raise ValueError(f"a tile of size {key.size} has ({n}, {n}) arrays, got {a.shape}")
    region = key.region_id.encode("ascii")
    head = _HEAD.pack(
        _MAGIC,
        _FORMAT_VERSION,
        _SIDE_CODES[key.side_rule],
        key.tx,
        key.ty,
        key.size,
        key.cell_m,
        key.dz_m,
        key.clearance_m,
        key.max_agl_m,
        len(region),
    )
    body = b"".join([head, region, *(a.tobytes() for a in arrays)])
    return body + _CRC.pack(zlib.crc32(body))


def tile_from_bytes(data: bytes, expect: TileKey) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Decode a stored tile, or None (a cache miss).

    Parameters
    ----------
    data:
        Bytes from the store.
    expect:
        The key the caller looked up: the region, tile index, size and voxel
        settings the value must have been made for.

    Returns
    -------
    tuple or None
        ``(heights_m, band_lo, band_count)`` as :func:`voxelise_tile` returns
        them, or None for anything that does not parse, fails its CRC, has
        another format version, or was made for other key fields.
    """
    try:
        view = memoryview(data)
    except TypeError:
        return None
    n = expect.size + 2
    region = expect.region_id.encode("ascii")
    expected_len = _HEAD.size + len(region) + n * n * (8 + 4 + 4) + _CRC.size
    if len(view) != expected_len:
        return None
    body = view[: -_CRC.size]
    (crc,) = _CRC.unpack_from(view, len(body))
    if zlib.crc32(body) != crc:
        return None
    head = _HEAD.unpack_from(body, 0)
    want = (
        _MAGIC,
        _FORMAT_VERSION,
        _SIDE_CODES[expect.side_rule],
        expect.tx,
        expect.ty,
        expect.size,
        expect.cell_m,
        expect.dz_m,
        expect.clearance_m,
        expect.max_agl_m,
        len(region),
    )
    # Floats compare bit for bit (struct gives back the very doubles packed).
    if head != want or bytes(body[_HEAD.size : _HEAD.size + len(region)]) != region:
        return None
    pos = _HEAD.size + len(region)
    out = []
    for dtype in ("<f8", "<i4", "<i4"):
        nbytes = n * n * np.dtype(dtype).itemsize
        out.append(np.frombuffer(body[pos : pos + nbytes], dtype=dtype).reshape(n, n).astype(dtype[1:]))
        pos += nbytes
    heights, lo, count = out
    if (lo < 0).any() or (count < 0).any():
        return None
    return heights, lo, count
