"""Real terrain: reading DEMs (GeoTIFF, ESRI ASCII grid) and geographic points.

:func:`read_dem` turns the bytes of an uploaded raster into a :class:`GeoGrid`:
a south-up ``(ny, nx)`` height field with square metric cells, ready for
:func:`core.terrain.voxelise`, plus what is known of where it lies.  A
:class:`Georeference` is the small, serialisable part of that which the
service stores beside a terrain, to turn lon/lat points into voxels
(:func:`resolve_lonlat_point`) and waypoints back into lon/lat
(:func:`waypoint_geo`).

Frames (model.md): row ``j = 0`` is the southern edge and ``i`` runs east, so
a raster's rows (row 0 at the north) are flipped on import.  Local positions
are metres from the centre of the first (south-west) cell; heights and voxel
altitudes are metres above the DEM's vertical datum, which we take as AMSL.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Literal, get_args

import numpy as np

from core.errors import InvalidRequest, OutOfBounds, PlanningError
from core.terrain import Terrain
from core.windfield import PlacedField, WindGrid, place_on_columns

__all__ = [
    "BelowGround",
    "GeoGrid",
    "Georeference",
    "InvalidCRS",
    "InvalidRaster",
    "NodataPoint",
    "GDAL_READ_OPTIONS",
    "NotGeoreferenced",
    "PlanningGrid",
    "RESAMPLING_METHODS",
    "ResamplingMethod",
    "TooLarge",
    "gdal_errors",
    "planning_grid",
    "read_dem",
    "resolve_lonlat_point",
    "utm_epsg",
    "waypoint_geo",
]


# ---------------------------------------------------------------------------
# Errors.  Each has a stable ``code``; the service maps them:
# invalid_raster / invalid_crs -> 422, too_large -> 413,
# not_georeferenced -> 422, out_of_bounds -> 422, below_ground -> 422,
# nodata_point -> 422.
# ---------------------------------------------------------------------------


class InvalidRaster(InvalidRequest):
    """The upload is not a raster we can read: not a raster at all, truncated,
    rotated, with non-metric or unusable pixels, or without any valid height."""

    code = "invalid_raster"


class InvalidCRS(InvalidRequest):
    """A CRS string that pyproj cannot parse, or one that contradicts the file's."""

    code = "invalid_crs"


class TooLarge(PlanningError):
    """Over a configured size limit (bytes or cells).  ``figures`` carry
    ``limit`` and ``actual``; the service answers 413."""

    code = "too_large"


class NotGeoreferenced(PlanningError):
    """The operation needs longitude/latitude, and the terrain has no CRS
    (or only a local engineering CRS that cannot be tied to the Earth)."""

    code = "not_georeferenced"


class BelowGround(OutOfBounds):
    """A point's altitude is below the terrain surface at that spot."""

    code = "below_ground"


class NodataPoint(OutOfBounds):
    """A point lies over a nodata column, where no voxel is ever free."""

    code = "nodata_point"


#: Resampling methods a caller may name (rasterio.enums.Resampling members), as a type for
#: the service's schemas and as the tuple :data:`RESAMPLING_METHODS`.
ResamplingMethod = Literal[
    "nearest",
    "bilinear",
    "cubic",
    "cubic_spline",
    "lanczos",
    "average",
    "mode",
    "min",
    "max",
    "med",
    "q1",
    "q3",
]
RESAMPLING_METHODS: tuple[str, ...] = get_args(ResamplingMethod)

# Two pixel sizes closer than this (relative) count as one square cell.
_SQUARE_RTOL = 1e-6


# ---------------------------------------------------------------------------
# CRS helpers
# ---------------------------------------------------------------------------


@lru_cache(maxsize=64)
def _pyproj_crs(crs: str):
    """Parse a CRS string (EPSG code, WKT, PROJ string) once; cached."""
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    try:
        return CRS.from_user_input(crs)
    except CRSError as exc:
        raise InvalidCRS(f"not a CRS that pyproj understands: {crs[:200]!r} ({exc})", crs=crs[:200]) from exc


@lru_cache(maxsize=64)
def _transformer(src: str, dst: str):
    """A cached always_xy pyproj Transformer (building one costs milliseconds)."""
    from pyproj import Transformer

    return Transformer.from_crs(_pyproj_crs(src), _pyproj_crs(dst), always_xy=True)


def _is_engineering(crs) -> bool:
    """A LOCAL_CS / engineering CRS: metric maybe, but not tied to the Earth."""
    return crs.type_name.startswith("Engineering") or (not crs.is_geographic and not crs.is_projected)


def _linear_unit_factor(crs) -> float | None:
    """Metres per horizontal unit of a projected or local CRS (None if unknown)."""
    for axis in crs.axis_info:
        if axis.unit_name in ("unknown", "") or axis.unit_conversion_factor in (None, 0):
            return None
        return float(axis.unit_conversion_factor)
    return None


def utm_epsg(lon: float, lat: float) -> int:
    """EPSG code of the WGS 84 UTM zone containing ``(lon, lat)`` in degrees.

    Zones are 6 degrees wide from 180 W; 326xx north of the equator, 327xx
    south.  (Norway's and Svalbard's irregular zones are not special-cased:
    any nearby zone is a fine local metric frame for a field-sized DEM.)

    >>> utm_epsg(8.5, 47.4), utm_epsg(-58.4, -34.6)
    (32632, 32721)
    """
    zone = int(math.floor((lon + 180.0) / 6.0)) % 60 + 1
    return (32600 if lat >= 0 else 32700) + zone


def _datum_name(crs) -> str | None:
    try:
        return crs.datum.name if crs.datum is not None else None
    except Exception:  # pyproj raises on some engineering CRSs: no datum to report
        return None


# ---------------------------------------------------------------------------
# Georeference: what the service stores beside a terrain
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Georeference:
    """Ties a terrain's local metres to a CRS.

    Parameters
    ----------
    crs:
        The terrain's CRS as WKT (or any string pyproj reads); None for a grid
        without one.
    origin_xy:
        ``(x, y)`` of the centre of the first (south-west) cell, in CRS units
        (metres), or ``(0, 0)`` without a CRS.
    cell_m:
        Horizontal cell size in metres.
    local:
        True where the CRS is a local engineering one (LOCAL_CS) or absent: CRS
        coordinates work, longitude/latitude do not.
    """

    crs: str | None
    origin_xy: tuple[float, float]
    cell_m: float
    local: bool = False

    @property
    def has_lonlat(self) -> bool:
        """Whether :meth:`to_lonlat`/:meth:`from_lonlat` can work."""
        return self.crs is not None and not self.local

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict; :meth:`from_dict` reads it back."""
        return {
            "version": 1,
            "crs": self.crs,
            "origin_xy": [float(self.origin_xy[0]), float(self.origin_xy[1])],
            "cell_m": float(self.cell_m),
            "local": bool(self.local),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Georeference:
        """Inverse of :meth:`to_dict`; :class:`InvalidRequest` on a malformed dict."""
        try:
            ox, oy = (float(v) for v in data["origin_xy"])
            return cls(
                crs=data.get("crs"),
                origin_xy=(ox, oy),
                cell_m=float(data["cell_m"]),
                local=bool(data.get("local", False)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidRequest(f"malformed georeference: {exc}") from exc

    # Local metres <-> CRS units: a pure shift, since the grid is axis-aligned
    # in its CRS with square cells in metres.
    def crs_to_local(self, x: float | np.ndarray, y: float | np.ndarray):
        """CRS coordinates -> metres from the first cell's centre."""
        return np.subtract(x, self.origin_xy[0]), np.subtract(y, self.origin_xy[1])

    def local_to_crs(self, x_m: float | np.ndarray, y_m: float | np.ndarray):
        """Metres from the first cell's centre -> CRS coordinates."""
        return np.add(x_m, self.origin_xy[0]), np.add(y_m, self.origin_xy[1])

    def _require_lonlat(self, what: str) -> None:
        if not self.has_lonlat:
            why = (
                "it has no CRS"
                if self.crs is None
                else "its CRS is a local engineering CRS (LOCAL_CS) that is not tied to the Earth"
            )
            raise NotGeoreferenced(f"{what} needs a georeferenced terrain, and this one is not: {why}")

    def to_lonlat(self, x_m, y_m):
        """Local metres -> ``(lon, lat)`` in degrees (WGS 84 / EPSG:4326).

        Accepts scalars or arrays; raises :class:`NotGeoreferenced` without a CRS.
        """
        self._require_lonlat("longitude/latitude")
        x, y = self.local_to_crs(x_m, y_m)
        lon, lat = _transformer(self.crs, "EPSG:4326").transform(x, y)
        return (float(lon), float(lat)) if np.ndim(lon) == 0 else (np.asarray(lon), np.asarray(lat))

    def from_lonlat(self, lon, lat):
        """``(lon, lat)`` in degrees -> local metres from the first cell's centre.

        Raises :class:`InvalidRequest` for a longitude or latitude out of range
        and :class:`NotGeoreferenced` without a CRS.
        """
        self._require_lonlat("longitude/latitude")
        lon_a, lat_a = np.asarray(lon, dtype=np.float64), np.asarray(lat, dtype=np.float64)
        if not (
            np.all(np.isfinite(lon_a))
            and np.all(np.isfinite(lat_a))
            and np.all(np.abs(lon_a) <= 180)
            and np.all(np.abs(lat_a) <= 90)
        ):
            raise InvalidRequest("longitude must be within [-180, 180] and latitude within [-90, 90]")
        x, y = _transformer("EPSG:4326", self.crs).transform(lon_a, lat_a)
        xm, ym = self.crs_to_local(x, y)
        return (float(xm), float(ym)) if np.ndim(xm) == 0 else (xm, ym)


# ---------------------------------------------------------------------------
# GeoGrid and read_dem
# ---------------------------------------------------------------------------


@dataclass
class GeoGrid:
    """A DEM read into our frame.

    ``heights_m`` is ``(ny, nx)`` float64, row 0 at the south, NaN = nodata.
    ``origin`` is the centre of the south-west cell in CRS units; ``bounds``
    are ``(west, south, east, north)`` cell edges in the CRS and
    ``bounds_lonlat`` the same box in degrees (None when there is no Earth CRS).
    """

    heights_m: np.ndarray
    cell_m: float
    crs_wkt: str | None
    epsg: int | None
    is_geographic_source: bool
    origin: tuple[float, float]
    bounds: tuple[float, float, float, float]
    bounds_lonlat: tuple[float, float, float, float] | None
    datum: str | None
    resampling: str | None
    source_shape: tuple[int, int]
    source_crs_wkt: str | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)`` of the height field."""
        ny, nx = self.heights_m.shape
        return int(ny), int(nx)

    @property
    def nodata_columns(self) -> int:
        """How many cells are nodata (NaN)."""
        return int(np.count_nonzero(np.isnan(self.heights_m)))

    @property
    def is_local(self) -> bool:
        """True without a CRS or with a LOCAL_CS: no longitude/latitude."""
        return self.bounds_lonlat is None

    @property
    def georeference(self) -> Georeference:
        """The serialisable part the service stores with the terrain."""
        return Georeference(crs=self.crs_wkt, origin_xy=self.origin, cell_m=self.cell_m, local=self.is_local)

    def metadata(self) -> dict[str, Any]:
        """Plain JSON-able metadata for the terrain response (api.md)."""
        return {
            "crs": self.crs_wkt,
            "epsg": self.epsg,
            "datum": self.datum,
            "origin": [self.origin[0], self.origin[1]],
            "bounds": list(self.bounds),
            "bounds_lonlat": None if self.bounds_lonlat is None else list(self.bounds_lonlat),
            "cell_m": self.cell_m,
            "resampling": self.resampling,
            "source_shape": {"ny": self.source_shape[0], "nx": self.source_shape[1]},
            "is_geographic_source": self.is_geographic_source,
            "nodata_columns": self.nodata_columns,
            "notes": list(self.notes),
        }


def _check_positive(name: str, value: object) -> None:
    if not (
        isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value) and value > 0
    ):
        raise InvalidRequest(f"{name} must be a finite number > 0, got {value!r}", field=name)


def _check_cells(nx: int, ny: int, max_cells: int | None, what: str) -> None:
    if max_cells is not None and nx * ny > max_cells:
        raise TooLarge(
            f"{what} is {nx} x {ny} = {nx * ny} cells, over the limit of {max_cells}",
            limit=max_cells,
            actual=nx * ny,
            unit="cells",
        )


def _grid_size(extent: float, cell_m: float) -> int:
    # Whole cells that fit inside the source extent, so that no target cell
    # reaches past the data (which would make a NaN rim); at least one.
    return max(1, int(math.floor(extent / cell_m + 1e-6)))


def read_dem(
    data: bytes,
    *,
    cell_m: float | None = None,
    resampling: str = "bilinear",
    crs: str | None = None,
    max_bytes: int,
    max_cells: int,
) -> GeoGrid:
    """Read a GeoTIFF or ESRI ASCII grid into a south-up metric height field.

    Parameters
    ----------
    data:
        The file's bytes.
    cell_m:
        Target square cell size in metres; None keeps the native size (the
        smaller of the two pixel sizes where pixels are not square, and the
        UTM pixel size rasterio suggests for a geographic DEM).
    resampling:
        One of :data:`RESAMPLING_METHODS`, used whenever the grid is resampled
        or reprojected.
    crs:
        A CRS (``"EPSG:4326"``, WKT, PROJ string) for a file that has none, or
        only a LOCAL_CS.  It may not contradict a real CRS in the file.
    max_bytes:
        Largest accepted ``len(data)``, checked before anything is parsed.
    max_cells:
        Largest accepted number of cells, checked against the header's declared
        size and against the size after resampling, before pixels are read.

    Returns
    -------
    GeoGrid
        Heights in metres above the DEM's datum (NaN for nodata).  A geographic
        DEM, or one whose projected CRS is not in metres, is reprojected to its
        WGS 84 UTM zone; a projected metric CRS or a LOCAL_CS is kept; with no
        CRS the grid is local metres and ``notes`` says so.

    Raises
    ------
    TooLarge
        Over ``max_bytes`` or ``max_cells``.
    InvalidRaster
        Not a raster, a truncated file, a rotated grid, unusable pixel sizes,
        or no valid height.
    InvalidCRS
        A ``crs`` string that pyproj cannot read, or one that contradicts the file's.
    InvalidRequest
        A bad ``cell_m`` or ``resampling``.
    """
    import rasterio
    from rasterio.enums import Resampling
    from rasterio.errors import NotGeoreferencedWarning
    from rasterio.io import MemoryFile

    if not isinstance(data, bytes | bytearray | memoryview):
        raise InvalidRequest("the DEM must be given as bytes")
    if len(data) > max_bytes:
        raise TooLarge(
            f"the file is {len(data)} bytes, over the limit of {max_bytes}",
            limit=max_bytes,
            actual=len(data),
            unit="bytes",
        )
    if len(data) == 0:
        raise InvalidRaster("the file is empty")
    if cell_m is not None:
        _check_positive("cell_m", cell_m)
    if resampling not in RESAMPLING_METHODS:
        raise InvalidRequest(
            f"resampling must be one of {RESAMPLING_METHODS}, got {resampling!r}", field="resampling"
        )
    if crs is not None:
        _pyproj_crs(crs)  # an unreadable CRS fails before the file is opened
    method = Resampling[resampling]
    notes: list[str] = []

    try:
        with warnings.catch_warnings():
            # A file without a geotransform is legal for us (a local grid); the
            # warning would only be noise in the service's logs.
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with rasterio.Env(**GDAL_READ_OPTIONS), MemoryFile(bytes(data)) as mem, mem.open() as ds:
                return _read_open_dataset(ds, cell_m, method, resampling, crs, max_cells, notes)
    except gdal_errors() as exc:
        raise InvalidRaster(
            f"cannot read the file as a GeoTIFF or ESRI ASCII grid: {without_paths(str(exc))}"
        ) from exc


@dataclass(frozen=True)
class PlanningGrid:
    """Where a raster lands in the planning frame, decided from its header alone.

    ``transform`` is the north-up affine transform of the planning grid (row 0
    at the north, as rasterio reads), ``nx`` x ``ny`` square cells of
    ``cell_m`` metres in ``crs``.  ``resample`` says whether the source must be
    warped onto that grid (a geographic or non-metric source, non-square or
    flipped pixels, another cell size) or can be read as it is.
    """

    src_crs: Any
    src_transform: Any
    crs: Any
    crs_wkt: str | None
    epsg: int | None
    cell_m: float
    nx: int
    ny: int
    transform: Any
    resample: bool
    is_geographic_source: bool

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(west, south, east, north)`` cell edges in the grid's CRS."""
        west, north = self.transform.c, self.transform.f
        return (
            float(west),
            float(north - self.cell_m * self.ny),
            float(west + self.cell_m * self.nx),
            float(north),
        )

    @property
    def origin(self) -> tuple[float, float]:
        """Centre of the south-west cell, in CRS units."""
        west, south, _, _ = self.bounds
        return float(west + 0.5 * self.cell_m), float(south + 0.5 * self.cell_m)

    @property
    def is_local(self) -> bool:
        """True without a CRS or with a LOCAL_CS: no longitude/latitude."""
        return self.crs is None or _is_engineering(self.crs)

    @property
    def bounds_lonlat(self) -> tuple[float, float, float, float] | None:
        """The grid's box in degrees (WGS 84), None without an Earth CRS."""
        if self.is_local:
            return None
        from pyproj import Transformer

        tr = Transformer.from_crs(self.crs, "EPSG:4326", always_xy=True)
        # densify so the lon/lat box of a projected box is not cut at its corners
        west, south, east, north = tr.transform_bounds(*self.bounds, densify_pts=21)
        return float(west), float(south), float(east), float(north)

    @property
    def georeference(self) -> Georeference:
        """The grid's :class:`Georeference` (origin at the south-west cell's centre)."""
        return Georeference(crs=self.crs_wkt, origin_xy=self.origin, cell_m=self.cell_m, local=self.is_local)

    def warp_crs(self):
        """``(source, target)`` rasterio CRSs for GDAL's warper.

        The warper wants a CRS; where there is none (or a LOCAL_CS), any
        projected CRS serves as a stand-in, since source and target are the
        same and the warp reduces to a pure resampling.
        """
        from rasterio.crs import CRS as RioCRS

        if self.crs is None or _is_engineering(self.crs):
            stand_in = RioCRS.from_epsg(3857)
            return stand_in, stand_in
        return RioCRS.from_wkt(self.src_crs.to_wkt()), RioCRS.from_wkt(self.crs.to_wkt())


#: GDAL options for reading heights: GDAL reads an ESRI ASCII grid with decimals
#: as float32 unless told otherwise, which would round the heights the file
#: spells out (and change the terrain id).
GDAL_READ_OPTIONS: dict[str, str] = {"AAIGRID_DATATYPE": "Float64"}


#: A path in a GDAL message: a virtual file (``/vsimem/...``) or two or more segments (``/tmp/x.tif``).
_PATH = re.compile(r"/vsi[a-z]+/[^\s'\"]*|(?:/[\w.-]+){2,}")


def without_paths(message: str) -> str:
    """A GDAL message with the file paths it names (``/vsimem/...``, the server's folders) taken out:
    what failed, not where."""
    return _PATH.sub("the file", message)


@lru_cache(maxsize=1)
def gdal_errors() -> tuple[type[Exception], ...]:
    """The exception classes by which rasterio and GDAL report an unreadable file.

    GDAL's own errors (``CPLE_*``) are not RasterioErrors: a corrupt strip can
    surface as either, and both mean the file is unreadable.
    """
    from rasterio.errors import RasterioError

    try:
        from rasterio._err import CPLE_BaseError
    except ImportError:  # the private module moved: fall back to the public base
        return (RasterioError,)
    return (RasterioError, CPLE_BaseError)


def planning_grid(
    ds, *, cell_m: float | None, crs: str | None, notes: list[str], max_cells: int | None = None
) -> PlanningGrid:
    """Decide a raster's planning grid from its header, before any pixel is read.

    Parameters
    ----------
    ds:
        An open rasterio dataset.
    cell_m:
        Target square cell size in metres; None keeps the native size (the
        smaller of the two pixel sizes where pixels are not square, and the UTM
        pixel size rasterio suggests for a geographic raster).
    crs:
        A CRS string for a raster that has none, or only a LOCAL_CS; it may not
        contradict a real CRS in the file.
    notes:
        Sentences saying what was assumed are appended to this list.
    max_cells:
        Largest accepted number of cells, of the raster and of the planning
        grid; None for no limit.

    Returns
    -------
    PlanningGrid
        A geographic raster, or one whose projected CRS is not in metres, goes to
        its WGS 84 UTM zone; a projected metric CRS or a LOCAL_CS is kept; with no
        CRS the grid is local metres.

    Raises
    ------
    InvalidRaster
        No band, complex pixels, a rotated grid or unusable pixel sizes.
    InvalidCRS
        A ``crs`` that pyproj cannot read or that contradicts the file's.
    TooLarge
        Over ``max_cells``.
    """
    from pyproj import CRS
    from rasterio.crs import CRS as RioCRS
    from rasterio.transform import Affine
    from rasterio.warp import calculate_default_transform

    user_crs = _pyproj_crs(crs) if crs is not None else None
    if ds.count < 1:
        raise InvalidRaster("the raster has no band")
    # The header's declared size, before a single pixel is read.
    _check_cells(ds.width, ds.height, max_cells, "the raster")
    if ds.count > 1:
        notes.append(f"the raster has {ds.count} bands: band 1 is used")
    if np.dtype(ds.dtypes[0]).kind == "c":
        raise InvalidRaster(f"complex pixels ({ds.dtypes[0]}) are not heights")

    t = ds.transform
    file_crs = CRS.from_wkt(ds.crs.to_wkt()) if ds.crs is not None else None
    no_transform = t.is_identity and file_crs is None and not ds.gcps[0]
    if not no_transform and (t.b != 0 or t.d != 0):
        raise InvalidRaster("the raster's grid is rotated or sheared; only north-up grids are supported")

    # Which CRS holds, and what that means.
    src_crs = file_crs
    if user_crs is not None:
        if file_crs is None or _is_engineering(file_crs):
            src_crs = user_crs
            notes.append(
                "CRS taken from the request"
                if file_crs is None
                else "the file's local CRS (LOCAL_CS) was replaced by the CRS of the request"
            )
        elif not file_crs.equals(user_crs, ignore_axis_order=True):
            raise InvalidCRS(
                f"the file's CRS ({file_crs.name}) contradicts the requested one ({user_crs.name})"
            )

    if no_transform:
        # A bare image: no geotransform at all.  Its pixel size can only come
        # from the request, and its rows are read the image way, north first.
        if cell_m is None:
            raise InvalidRaster("the raster has no geotransform, so its cell size is unknown: give cell_m")
        t = Affine(cell_m, 0.0, 0.0, 0.0, -cell_m, ds.height * cell_m)
        notes.append(f"no geotransform: pixels taken as {cell_m:g} m squares, north up")

    xres, yres = abs(t.a), abs(t.e)
    if not (xres > 0 and yres > 0 and math.isfinite(xres) and math.isfinite(yres)):
        raise InvalidRaster(f"unusable pixel size {xres} x {yres}")
    west, north = t.c + (0 if t.a > 0 else t.a * ds.width), t.f + (0 if t.e < 0 else t.e * ds.height)
    east, south = west + xres * ds.width, north - yres * ds.height
    flip_x, flip_y = t.a < 0, t.e > 0  # a raster stored east-to-west or south-up

    is_geographic = src_crs is not None and src_crs.is_geographic
    non_metric = False
    if src_crs is None:
        notes.append("no CRS: treated as a local metric grid")
        if max(xres, yres) < 0.01 and -180 <= west < east <= 180 and -90 <= south < north <= 90:
            # Centimetre cells spanning a lon/lat-looking box: almost surely
            # degrees.  Say so rather than guess; the caller can pass crs=.
            notes.append(
                "the cells are under 1 cm and the bounds look like degrees: "
                "if this grid is in longitude/latitude, give crs='EPSG:4326'"
            )
    elif _is_engineering(src_crs):
        factor = _linear_unit_factor(src_crs)
        if factor is not None and abs(factor - 1.0) > 1e-9:
            raise InvalidRaster(
                f"the local CRS is in units of {factor:g} m, not metres; "
                "give a projected CRS with crs= so it can be reprojected"
            )
        notes.append(
            "local CRS (LOCAL_CS) without an Earth reference: treated as a local metric grid"
            + (" (its unit is unknown; taken as metres)" if factor is None else "")
        )
    elif not is_geographic:
        factor = _linear_unit_factor(src_crs)
        # A projected CRS in feet (say) would make cells and heights disagree
        # in unit; its UTM zone is a metric frame for it.
        non_metric = factor is None or abs(factor - 1.0) > 1e-9

    out_crs: CRS | None
    out_wkt: str | None
    epsg: int | None
    # Both flags imply a source CRS; the first test says so to the type checker.
    if src_crs is not None and (is_geographic or non_metric):
        from pyproj import Transformer

        cx, cy = 0.5 * (west + east), 0.5 * (south + north)
        lon_c, lat_c = Transformer.from_crs(src_crs, "EPSG:4326", always_xy=True).transform(cx, cy)
        if not (math.isfinite(lon_c) and math.isfinite(lat_c)):
            raise InvalidRaster("the raster's centre does not map to a longitude/latitude")
        epsg = utm_epsg(lon_c, lat_c)
        dst_crs = CRS.from_epsg(epsg)
        notes.append(
            ("geographic" if is_geographic else "non-metric projected")
            + f" CRS reprojected to WGS 84 / UTM (EPSG:{epsg})"
        )
        rio_src, rio_dst = RioCRS.from_wkt(src_crs.to_wkt()), RioCRS.from_epsg(epsg)
        default_t, w0, h0 = calculate_default_transform(
            rio_src, rio_dst, ds.width, ds.height, left=west, bottom=south, right=east, top=north
        )
        cell = float(cell_m) if cell_m is not None else float(min(abs(default_t.a), abs(default_t.e)))
        # The UTM box that the source covers, from rasterio's estimate.
        d_west, d_north = default_t.c, default_t.f
        d_east, d_south = d_west + abs(default_t.a) * w0, d_north - abs(default_t.e) * h0
        nx, ny = _grid_size(d_east - d_west, cell), _grid_size(d_north - d_south, cell)
        _check_cells(nx, ny, max_cells, "the reprojected grid")
        dst_t = Affine(cell, 0.0, d_west, 0.0, -cell, d_north)
        out_crs, out_wkt = dst_crs, dst_crs.to_wkt()
        resample = True
    else:
        square = abs(xres - yres) <= _SQUARE_RTOL * max(xres, yres)
        if cell_m is None:
            cell = float(min(xres, yres))
            if not square:
                notes.append(f"pixels are {xres:g} x {yres:g} m, not square: resampled to {cell:g} m cells")
        else:
            cell = float(cell_m)
        resample = not (square and abs(cell - xres) <= _SQUARE_RTOL * xres) or flip_x or flip_y
        nx, ny = (
            (ds.width, ds.height)
            if not resample
            else (_grid_size(east - west, cell), _grid_size(north - south, cell))
        )
        _check_cells(nx, ny, max_cells, "the resampled grid")
        dst_t = Affine(cell, 0.0, west, 0.0, -cell, north)
        out_crs = src_crs
        out_wkt = src_crs.to_wkt() if src_crs is not None else None
        epsg = src_crs.to_epsg() if src_crs is not None and not _is_engineering(src_crs) else None

    return PlanningGrid(
        src_crs=src_crs,
        src_transform=t,
        crs=out_crs,
        crs_wkt=out_wkt,
        epsg=epsg,
        cell_m=cell,
        nx=int(nx),
        ny=int(ny),
        transform=dst_t,
        resample=bool(resample),
        is_geographic_source=bool(is_geographic),
    )


def _read_open_dataset(ds, cell_m, method, resampling, crs, max_cells, notes) -> GeoGrid:
    from rasterio.warp import reproject

    grid = planning_grid(ds, cell_m=cell_m, crs=crs, notes=notes, max_cells=max_cells)

    # Only now are the pixels read.
    band = ds.read(1, masked=True)
    src = np.ma.filled(band.astype(np.float64), np.nan)
    src[~np.isfinite(src)] = np.nan
    if grid.resample:
        dst = np.full((grid.ny, grid.nx), np.nan, dtype=np.float64)
        rio_src, rio_dst = grid.warp_crs()
        reproject(
            src,
            dst,
            src_transform=grid.src_transform,
            src_crs=rio_src,
            dst_transform=grid.transform,
            dst_crs=rio_dst,
            resampling=method,
            src_nodata=np.nan,
            dst_nodata=np.nan,
        )
        heights_north_up = dst
        used_resampling: str | None = resampling
    else:
        heights_north_up = src
        used_resampling = None
    if np.isinf(heights_north_up).any():
        heights_north_up[np.isinf(heights_north_up)] = np.nan
    if np.isnan(heights_north_up).all():
        raise InvalidRaster("the raster has no valid height: every cell is nodata")

    heights = np.ascontiguousarray(heights_north_up[::-1, :])  # row 0 = south (model.md)
    return GeoGrid(
        heights_m=heights,
        cell_m=grid.cell_m,
        crs_wkt=grid.crs_wkt,
        epsg=grid.epsg,
        is_geographic_source=grid.is_geographic_source,
        origin=grid.origin,
        bounds=grid.bounds,
        bounds_lonlat=grid.bounds_lonlat,
        datum=_datum_name(grid.crs) if grid.crs is not None else None,
        resampling=used_resampling,
        source_shape=(int(ds.height), int(ds.width)),
        source_crs_wkt=grid.src_crs.to_wkt() if grid.src_crs is not None else None,
        notes=notes,
    )


# ---------------------------------------------------------------------------
# Points and waypoints
# ---------------------------------------------------------------------------


def local_point_to_index(
    terrain: Terrain,
    x_m: float,
    y_m: float,
    alt_m: float,
    alt_ref: Literal["agl", "amsl"] = "amsl",
    what: str = "point",
) -> tuple[int, int, int]:
    """Snap a local position (metres from the first cell's centre) to a voxel.

    Parameters
    ----------
    terrain:
        The voxel terrain.
    x_m, y_m:
        Horizontal position in metres from the first cell's centre.
    alt_m:
        Altitude in metres, above the datum (``"amsl"``) or above the ground of
        the column the point snaps to (``"agl"``).
    alt_ref:
        ``"agl"`` or ``"amsl"``.
    what:
        Name of the point in error messages (``"start"``, ``"goal"``).

    Returns
    -------
    tuple of int
        ``(i, j, k)``.  The voxel may still be blocked (clearance): the planner
        reports that as ``start_blocked``/``goal_blocked``.

    Raises
    ------
    OutOfBounds
        Off the terrain horizontally, or above its ceiling.
    NodataPoint
        Over a nodata column.
    BelowGround
        Below the terrain surface.
    InvalidRequest
        A non-finite number or an unknown ``alt_ref``.
    """
    if alt_ref not in ("agl", "amsl"):
        raise InvalidRequest(f"alt_ref must be 'agl' or 'amsl', got {alt_ref!r}", field="alt_ref")
    if not all(math.isfinite(float(v)) for v in (x_m, y_m, alt_m)):
        raise InvalidRequest(f"{what}: coordinates and altitude must be finite numbers")
    p = terrain.params
    nx, ny, nz = terrain.shape
    i, j = round(float(x_m) / p.cell_m), round(float(y_m) / p.cell_m)
    if not (0 <= i < nx and 0 <= j < ny):
        raise OutOfBounds(
            f"{what} at ({x_m:.1f} m, {y_m:.1f} m) from the first cell is off the terrain "
            f"({nx} x {ny} cells of {p.cell_m:g} m)",
            index=[i, j],
            shape=[nx, ny, nz],
        )
    ground = terrain.height_at(i, j)
    if math.isnan(ground):
        raise NodataPoint(
            f"{what} lies over a nodata column [{i},{j}]: no height is known there", index=[i, j]
        )
    z = float(alt_m) + ground if alt_ref == "agl" else float(alt_m)
    if z < ground:
        raise BelowGround(
            f"{what} at {z:.1f} m AMSL is {ground - z:.1f} m below the ground "
            f"({ground:.1f} m) of column [{i},{j}]",
            index=[i, j],
            ground_m=ground,
            alt_amsl_m=z,
        )
    k = round(z / p.dz_m)
    if not (0 <= k < nz):
        raise OutOfBounds(
            f"{what} at {z:.1f} m is above the terrain's ceiling of {(nz - 1) * p.dz_m:g} m",
            index=[i, j, k],
            shape=[nx, ny, nz],
        )
    return int(i), int(j), int(k)


def resolve_lonlat_point(
    terrain: Terrain,
    georef: Georeference | None,
    lon: float,
    lat: float,
    alt_m: float,
    alt_ref: Literal["agl", "amsl"] = "agl",
    what: str = "point",
) -> tuple[int, int, int]:
    """Turn ``{"lonlat": [lon, lat], "alt_m", "alt_ref"}`` into a voxel index.

    Parameters
    ----------
    terrain:
        The voxel terrain.
    georef:
        Its :class:`Georeference` (None for a terrain from a plain height field).
    lon, lat:
        Degrees, WGS 84.
    alt_m:
        Metres above ground (``"agl"``, of the column the point falls in) or
        above the DEM's datum (``"amsl"``).
    alt_ref:
        ``"agl"`` or ``"amsl"``.
    what:
        Name of the point in error messages.

    Returns
    -------
    tuple of int
        ``(i, j, k)``, nearest voxel centre.

    Raises
    ------
    NotGeoreferenced
        The terrain has no Earth CRS.
    OutOfBounds, NodataPoint, BelowGround, InvalidRequest
        As :func:`local_point_to_index`.
    """
    if georef is None:
        raise NotGeoreferenced(
            f"{what} is given in lon/lat, and the terrain has no georeference "
            "(it came from a plain height field)"
        )
    x_m, y_m = georef.from_lonlat(float(lon), float(lat))
    return local_point_to_index(terrain, x_m, y_m, alt_m, alt_ref, what)


def crs_point_to_index(
    terrain: Terrain,
    georef: Georeference,
    x: float,
    y: float,
    alt_m: float,
    alt_ref: Literal["agl", "amsl"] = "amsl",
    what: str = "point",
) -> tuple[int, int, int]:
    """Like :func:`resolve_lonlat_point`, for ``(x, y)`` in the terrain's own CRS
    (works for a LOCAL_CS too)."""
    x_m, y_m = georef.crs_to_local(float(x), float(y))
    return local_point_to_index(terrain, float(x_m), float(y_m), alt_m, alt_ref, what)


def waypoint_geo(terrain: Terrain, georef: Georeference, index: tuple[int, int, int]) -> dict[str, Any]:
    """The geographic fields a waypoint gains on a georeferenced terrain.

    Parameters
    ----------
    terrain:
        The voxel terrain.
    georef:
        Its georeference with an Earth CRS.
    index:
        The waypoint's voxel ``(i, j, k)``.

    Returns
    -------
    dict
        ``{"lonlat": [lon, lat], "alt_amsl_m": z, "alt_agl_m": z - ground}``;
        z is the voxel centre's height above the DEM's datum, taken as AMSL.

    Raises
    ------
    NotGeoreferenced
        Without an Earth CRS.
    """
    i, j, k = terrain.check_index(index, "waypoint")
    x, y, z = terrain.position_m((i, j, k))
    lon, lat = georef.to_lonlat(x, y)
    ground = terrain.height_at(i, j)
    return {
        "lonlat": [lon, lat],
        "alt_amsl_m": float(z),
        "alt_agl_m": None if math.isnan(ground) else float(z - ground),
    }


def place_wind_grid(
    grid: WindGrid,
    shape: tuple[int, int],
    cell_m: float,
    georef: Georeference | None,
    origin: tuple[int, int] = (0, 0),
) -> PlacedField:
    """Place a gridded wind field on a terrain of ``shape = (nx, ny)`` columns of ``cell_m`` metres
    (model.md "Wind"): each column centre's position in the field's grid, once per terrain and
    field.  A field in the ``terrain`` frame fits any terrain; one in a CRS needs a georeferenced
    terrain (:class:`NotGeoreferenced` otherwise), whose column centres are transformed to it.

    ``origin`` is the cell ``(i, j)`` of ``georef``'s grid that the terrain's column ``(0, 0)`` is
    (a region's corridor: the region cell of its first column), so that column ``(i, j)`` is placed
    at the centre of cell ``(origin[0] + i, origin[1] + j)``, exactly as on the whole grid."""
    nx, ny = shape
    # Integer cell indices times cell_m: the same floats whatever the box's origin.
    x_m = np.repeat((np.arange(nx, dtype=np.float64) + origin[0])[:, None] * cell_m, ny, axis=1)
    y_m = np.repeat((np.arange(ny, dtype=np.float64) + origin[1])[None, :] * cell_m, nx, axis=0)
    if grid.crs == "terrain":
        return place_on_columns(grid, x_m, y_m)
    if georef is None or georef.crs is None:
        raise NotGeoreferenced(
            f"a wind field in {grid.crs[:40]!r} needs a georeferenced terrain; give the field in the "
            "terrain's own frame (crs 'terrain') instead"
        )
    x, y = georef.local_to_crs(x_m, y_m)
    try:
        fx, fy = _transformer(georef.crs, grid.crs).transform(x, y)
    except Exception as exc:  # noqa: BLE001 - pyproj's errors for an unknown CRS vary by version
        raise InvalidCRS(f"the wind field's CRS does not transform from the terrain's ({exc})") from exc
    return place_on_columns(grid, np.asarray(fx).reshape(nx, ny), np.asarray(fy).reshape(nx, ny))
