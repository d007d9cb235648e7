"""Gridded wind fields from NetCDF and GRIB files (model.md "Wind"), read with xarray.

xarray, with netCDF4 (NetCDF) or cfgrib and eccodes (GRIB), is the optional extra ``windfiles``:
without it the readers raise :class:`core.errors.InvalidWind` saying so.  A file holds the wind's
eastward and northward components (and, in NetCDF, the upward one) over time, height above the
ground, and a latitude/longitude or projected grid; the readers return it as a
:class:`core.windfield.WindGrid`.
"""

from __future__ import annotations

import math
import os
import tempfile
from typing import Any, Literal

import numpy as np

from core.errors import InvalidWind, InvalidWindField
from core.windfield import WindGrid

WindFileFormat = Literal["netcdf", "grib"]

#: Names a component goes by: CF standard names and the usual short names (ECMWF's ``u``, ``u10``).
_COMPONENTS = {
    "u": ("eastward_wind", ("u", "U", "u10", "u100", "ua", "uas")),
    "v": ("northward_wind", ("v", "V", "v10", "v100", "va", "vas")),
    "w": ("upward_air_velocity", ("w", "W", "wa")),
}
_TIME_DIMS = ("valid_time", "time", "t", "step")
_LEVEL_DIMS = ("height", "heightAboveGround", "level", "z", "height_above_ground")
_Y_DIMS = ("latitude", "lat", "y", "northing")
_X_DIMS = ("longitude", "lon", "x", "easting")
#: GRIB's single-height winds name their height in the variable (u10 at 10 m, u100 at 100 m).
_NAMED_HEIGHTS = {"u10": 10.0, "v10": 10.0, "u100": 100.0, "v100": 100.0, "uas": 10.0, "vas": 10.0}


def _xarray() -> Any:
    try:
        import xarray  # the optional extra: the service runs without it, and says what is missing
    except ImportError as exc:
        raise InvalidWind(
            "reading NetCDF or GRIB wind fields needs the optional extra 'windfiles' "
            "(xarray, netCDF4, cfgrib)"
        ) from exc
    return xarray


def _variable(ds: Any, component: str) -> Any | None:
    standard, names = _COMPONENTS[component]
    for var in ds.data_vars.values():
        if var.attrs.get("standard_name") == standard:
            return var
    for name in names:
        if name in ds.data_vars:
            return ds[name]
    return None


def _dim(var: Any, candidates: tuple[str, ...]) -> str | None:
    for name in candidates:
        if name in var.dims:
            return name
    return None


def _seconds(values: np.ndarray) -> tuple[np.ndarray, bool]:
    """``(seconds, absolute)`` of a time coordinate: POSIX seconds for datetimes, else seconds."""
    if np.issubdtype(values.dtype, np.datetime64):
        return values.astype("datetime64[ns]").astype(np.int64) / 1e9, True
    if np.issubdtype(values.dtype, np.timedelta64):
        return values.astype("timedelta64[ns]").astype(np.int64) / 1e9, False
    return values.astype(np.float64), False


def _grid_of(ds: Any) -> WindGrid:
    u, v = _variable(ds, "u"), _variable(ds, "v")
    if u is None or v is None:
        raise InvalidWindField(
            "a wind file needs eastward and northward wind variables (u and v, or CF standard names "
            f"eastward_wind and northward_wind); it has {sorted(ds.data_vars)}"
        )
    w = _variable(ds, "w")
    y_dim, x_dim = _dim(u, _Y_DIMS), _dim(u, _X_DIMS)
    if y_dim is None or x_dim is None:
        raise InvalidWindField(
            f"a wind field's variables need y and x (or latitude and longitude) dims, got {u.dims}"
        )
    time_dim, level_dim = _dim(u, _TIME_DIMS), _dim(u, _LEVEL_DIMS)
    arrays: list[Any] = []
    for var in (u, v, w):
        if var is None:
            arrays.append(None)
            continue
        for dim, size_of in ((time_dim, "time"), (level_dim, "level")):
            if dim is None:
                var = var.expand_dims({f"_{size_of}": 1})
        order = [time_dim or "_time", level_dim or "_level", y_dim, x_dim]
        extra = [d for d in var.dims if d not in order]
        if any(var.sizes[d] != 1 for d in extra):
            raise InvalidWindField(f"a wind variable has dimensions beyond time, height, y and x: {extra}")
        var = var.isel({d: 0 for d in extra}).transpose(*order)
        for dim in order:
            if dim in var.coords:
                var = var.sortby(dim)
        arrays.append(var)
    u, v, w = arrays
    if time_dim is not None and time_dim in u.coords:
        times, absolute = _seconds(np.asarray(u[time_dim].values).reshape(-1))
    elif "valid_time" in u.coords and np.asarray(u["valid_time"].values).size == 1:
        times, absolute = _seconds(np.asarray(u["valid_time"].values).reshape(-1))
    else:
        times, absolute = np.zeros(1), False
    if level_dim is not None:
        levels = np.asarray(u[level_dim].values, dtype=np.float64).reshape(-1)
    elif "heightAboveGround" in u.coords:
        levels = np.asarray(u["heightAboveGround"].values, dtype=np.float64).reshape(-1)
    else:
        levels = np.array([_NAMED_HEIGHTS.get(str(u.name), 10.0)])
    lonlat = y_dim in ("latitude", "lat") and x_dim in ("longitude", "lon")
    crs = "EPSG:4326" if lonlat else _crs_of(ds, u)
    uvw = np.stack(
        [
            np.asarray(u.values, dtype=np.float64),
            np.asarray(v.values, dtype=np.float64),
            np.zeros(u.shape) if w is None else np.asarray(w.values, dtype=np.float64),
        ],
        axis=-1,
    )
    return WindGrid(
        np.asarray(times, dtype=np.float64),
        levels,
        np.asarray(u[x_dim].values, dtype=np.float64),
        np.asarray(u[y_dim].values, dtype=np.float64),
        uvw,
        crs,
        absolute=absolute,
    )


def _crs_of(ds: Any, var: Any) -> str:
    """The CRS of a projected grid: the grid mapping's ``crs_wkt`` or ``spatial_ref``, or the
    dataset's ``crs`` attribute; ``terrain`` (metres from the terrain's first cell) without one."""
    mapping = var.attrs.get("grid_mapping") or var.encoding.get("grid_mapping")
    if mapping and mapping in ds.variables:
        attrs = ds[mapping].attrs
        for key in ("crs_wkt", "spatial_ref"):
            if key in attrs:
                return str(attrs[key])
    if "crs" in ds.attrs:
        return str(ds.attrs["crs"])
    return "terrain"


def read_wind_file(data: bytes, fmt: WindFileFormat) -> WindGrid:
    """The wind field of a NetCDF or GRIB file's bytes; :class:`InvalidWind` for one that does not
    read or holds no wind field.  Times in the file's datetimes are absolute (POSIX seconds, UTC:
    :meth:`WindGrid.departing` picks a plan's window), numeric or timedelta times are seconds since
    departure; heights are metres above the ground."""
    xr = _xarray()
    suffix = ".nc" if fmt == "netcdf" else ".grib2"
    handle, path = tempfile.mkstemp(suffix=suffix)
    try:
        with os.fdopen(handle, "wb") as f:
            f.write(data)
        kwargs: dict[str, Any] = {}
        if fmt == "grib":
            kwargs = {"engine": "cfgrib", "backend_kwargs": {"indexpath": ""}, "decode_timedelta": True}
        try:
            with xr.open_dataset(path, **kwargs) as ds:
                ds.load()
                grid = _grid_of(ds)
        except InvalidWindField:
            raise
        except Exception as exc:  # noqa: BLE001 - any reader's failure is the file's: say so
            raise InvalidWindField(
                f"the {fmt} file does not read as a wind field ({type(exc).__name__}: {exc})"
            ) from exc
    finally:
        os.unlink(path)
    if not math.isfinite(float(np.max(np.abs(grid.uvw)))):
        raise InvalidWindField("a wind field's vectors must be finite numbers")
    return grid
