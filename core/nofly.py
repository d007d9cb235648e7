"""No-fly volumes: GeoJSON polygons with a floor and a ceiling, as blocked voxels.

A volume is a plain dict::

    {"geometry": {"type": "Polygon", "coordinates": [[[lon, lat], ...]]},
     "crs": "lonlat",          # or "terrain" (the terrain's CRS) or "local"
     "floor_m": 0, "ceiling_m": 120, "ref": "agl"}   # or "amsl"

``crs`` says what the coordinates are: ``"lonlat"`` (WGS 84 degrees, RFC 7946
order), ``"terrain"`` (the terrain's own CRS, LOCAL_CS included) or ``"local"``
(metres from the centre of the terrain's first cell, which needs no
georeference).  A GeoJSON Feature is accepted too, with these fields in its
``properties``.  ``ceiling_m`` may be None for "up to the top".

Blocking is conservative on purpose: a column is blocked when the polygon
touches any part of its cell's square (not only its centre), and a level when
the voxel's vertical extent overlaps ``[floor, ceiling]``.  Every straight step
between two free voxel centres lies inside the union of the two voxels (and,
for diagonal steps, of cells that share the corner they pass), so a plan on
the blocked grid never crosses a volume.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from core.errors import InvalidRequest
from core.geo import Georeference, NotGeoreferenced
from core.terrain import VoxelParams, as_height_field

__all__ = [
    "LocalVolume",
    "canonical_volumes",
    "local_volumes",
    "nofly_band_free",
    "nofly_mask",
    "normalise_volume",
    "volume_cover",
]

_CRS_CHOICES = ("lonlat", "terrain", "local")
_REFS = ("agl", "amsl")


def _finite(name: str, value: object, i: int) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InvalidRequest(
            f"volume {i}: {name} must be a finite number, got {value!r}", field=f"volumes[{i}].{name}"
        )
    return float(value)


def normalise_volume(volume: dict[str, Any], i: int = 0) -> dict[str, Any]:
    """Validate one volume and return it in canonical form.

    Parameters
    ----------
    volume:
        A volume dict (see the module docstring) or a GeoJSON Feature carrying
        those fields in ``properties``.
    i:
        Its position in the request, for error messages.

    Returns
    -------
    dict
        ``{"geometry", "crs", "floor_m", "ceiling_m", "ref"}`` with the polygon
        rings closed and oriented by the right-hand rule (RFC 7946), floats.

    Raises
    ------
    InvalidRequest
        For a missing or malformed field, an invalid polygon, or floor >= ceiling.
    """
    import shapely
    from shapely.geometry import mapping, shape

    if not isinstance(volume, dict):
        raise InvalidRequest(f"volume {i} must be an object", field=f"volumes[{i}]")
    if volume.get("type") == "Feature":
        props = dict(volume.get("properties") or {})
        volume = {**props, "geometry": volume.get("geometry")}
    geom = volume.get("geometry")
    if not isinstance(geom, dict) or geom.get("type") not in ("Polygon", "MultiPolygon"):
        raise InvalidRequest(
            f"volume {i}: geometry must be a GeoJSON Polygon or MultiPolygon", field=f"volumes[{i}].geometry"
        )
    try:
        poly = shape(geom)
    except Exception as exc:  # shapely raises assorted errors on malformed coordinates
        raise InvalidRequest(
            f"volume {i}: malformed polygon coordinates ({exc})", field=f"volumes[{i}].geometry"
        ) from exc
    coords = shapely.get_coordinates(poly)
    if poly.is_empty or not np.all(np.isfinite(coords)):
        raise InvalidRequest(
            f"volume {i}: the polygon is empty or has non-finite coordinates", field=f"volumes[{i}].geometry"
        )
    if not poly.is_valid:
        raise InvalidRequest(
            f"volume {i}: invalid polygon ({shapely.is_valid_reason(poly)})", field=f"volumes[{i}].geometry"
        )
    crs = volume.get("crs", "lonlat")
    if crs not in _CRS_CHOICES:
        raise InvalidRequest(
            f"volume {i}: crs must be one of {_CRS_CHOICES}, got {crs!r}", field=f"volumes[{i}].crs"
        )
    if crs == "lonlat" and (np.any(np.abs(coords[:, 0]) > 180) or np.any(np.abs(coords[:, 1]) > 90)):
        raise InvalidRequest(
            f"volume {i}: lon/lat out of range (is it in the terrain's CRS? say crs='terrain')",
            field=f"volumes[{i}].geometry",
        )
    ref = volume.get("ref", "agl")
    if ref not in _REFS:
        raise InvalidRequest(
            f"volume {i}: ref must be 'agl' or 'amsl', got {ref!r}", field=f"volumes[{i}].ref"
        )
    floor = _finite("floor_m", volume.get("floor_m", 0.0), i)
    ceiling = volume.get("ceiling_m")
    ceiling = None if ceiling is None else _finite("ceiling_m", ceiling, i)
    if ceiling is not None and not ceiling > floor:
        raise InvalidRequest(
            f"volume {i}: ceiling_m ({ceiling:g}) must be above floor_m ({floor:g})",
            field=f"volumes[{i}].ceiling_m",
        )
    oriented = (
        shapely.geometry.polygon.orient(poly, 1.0)
        if poly.geom_type == "Polygon"
        else shapely.MultiPolygon([shapely.geometry.polygon.orient(p, 1.0) for p in poly.geoms])
    )
    return {
        "geometry": json.loads(json.dumps(mapping(oriented))),
        "crs": crs,
        "floor_m": floor,
        "ceiling_m": ceiling,
        "ref": ref,
    }


def canonical_volumes(volumes: list[dict[str, Any]] | None) -> bytes:
    """Canonical bytes of a list of volumes, to fold into the terrain id.

    The same volumes in any order, with any key order, ring orientation or
    int/float spelling, give the same bytes; no volumes give ``b""`` so that a
    terrain without volumes keeps the id it had before volumes existed.

    Raises
    ------
    InvalidRequest
        As :func:`normalise_volume`.
    """
    if not volumes:
        return b""
    parts = sorted(
        json.dumps(normalise_volume(v, i), sort_keys=True, separators=(",", ":"), allow_nan=False)
        for i, v in enumerate(volumes)
    )
    return ("nofly-v1[" + ",".join(parts) + "]").encode()


#: Densification step of lon/lat boundaries, in degrees (about 10 m), and the
#: most pieces one volume's boundary may become.
LONLAT_PIECE_DEG = 1e-4
MAX_LONLAT_PIECES = 1_000_000


def _to_local(geom, crs: str, georef: Georeference | None, i: int):
    """The polygon in local metres (from the first cell's centre)."""
    import shapely

    if crs == "local":
        return geom
    if georef is None:
        raise NotGeoreferenced(
            f"volume {i} is given in {'lon/lat' if crs == 'lonlat' else 'the terrain CRS'}, "
            "and the terrain has no georeference: give it with crs='local'"
        )
    if crs == "terrain":
        ox, oy = georef.origin_xy
        return shapely.transform(geom, lambda xy: xy - np.array([ox, oy]))

    def project(xy: np.ndarray) -> np.ndarray:
        x, y = georef.from_lonlat(xy[:, 0], xy[:, 1])
        return np.column_stack([x, y])

    # Straight lon/lat edges are not straight in the terrain's projection;
    # densify so each edge bends like the real boundary (about 10 m pieces
    # at mid latitudes).  A boundary thousands of kilometres long would make
    # millions of pieces: refuse it rather than stall the upload.
    pieces = geom.length / LONLAT_PIECE_DEG
    if pieces > MAX_LONLAT_PIECES:
        raise InvalidRequest(
            f"volume {i}'s boundary is {geom.length:.3g} degrees long; at most "
            f"{MAX_LONLAT_PIECES * LONLAT_PIECE_DEG:g} degrees are allowed (clip it to the terrain)",
            field="nofly",
            limit=MAX_LONLAT_PIECES,
        )
    return shapely.transform(shapely.segmentize(geom, LONLAT_PIECE_DEG), project)


@dataclass(frozen=True)
class LocalVolume:
    """A normalised volume with its polygon in local metres (from the first cell's centre)."""

    geometry: Any  # a prepared shapely (Multi)Polygon
    floor_m: float
    ceiling_m: float | None
    ref: str


def local_volumes(
    volumes: list[dict[str, Any]] | None, georef: Georeference | None = None
) -> list[LocalVolume]:
    """Validate volumes (:func:`normalise_volume`) and bring their polygons to local metres.

    Raises
    ------
    InvalidRequest
        A malformed volume.
    NotGeoreferenced
        A ``lonlat`` or ``terrain`` volume without a georeference (or ``lonlat``
        on a LOCAL_CS terrain).
    """
    import shapely

    out = []
    for n, raw in enumerate(volumes or []):
        vol = normalise_volume(raw, n)
        geom = _to_local(shapely.geometry.shape(vol["geometry"]), vol["crs"], georef, n)
        shapely.prepare(geom)
        out.append(LocalVolume(geom, vol["floor_m"], vol["ceiling_m"], vol["ref"]))
    return out


def volume_cover(
    volumes: list[LocalVolume], heights_m: np.ndarray, params: VoxelParams, origin: tuple[int, int] = (0, 0)
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The voxels that volumes block in a window of columns: per column hit, an interval of levels.

    Parameters
    ----------
    volumes:
        From :func:`local_volumes`.
    heights_m:
        ``(ny, nx)`` heights in metres of the window's columns (row 0 south;
        NaN = nodata or unknown; an AGL volume covers no level of such a column).
    params:
        The voxelisation parameters.
    origin:
        The grid cell ``(i, j)`` of the window's first column: the window's
        column ``(i, j)`` is centred at ``((origin_i + i)*cell_m, (origin_j + j)*cell_m)``.

    Returns
    -------
    ci, cj, k_from, k_to : numpy.ndarray
        int64, one entry per (volume, column) hit, in window columns: the
        volume blocks levels ``k_from <= k < k_to`` of column ``(ci, cj)``.
        The same tests for a column as on the whole grid, wherever the
        window lies, so covers of windows agree with :func:`nofly_mask`.
    """
    import shapely

    ny, nx = heights_m.shape
    nz = params.nz
    c, dz = float(params.cell_m), float(params.dz_m)
    z = np.arange(nz) * dz
    oi, oj = origin
    parts: list[tuple[np.ndarray, ...]] = []
    for vol in volumes:
        xmin, ymin, xmax, ymax = vol.geometry.bounds
        # Candidate columns: those whose square [x - c/2, x + c/2] can touch the bbox.
        i0, i1 = max(oi, math.floor(xmin / c + 0.5)), min(oi + nx - 1, math.ceil(xmax / c - 0.5))
        j0, j1 = max(oj, math.floor(ymin / c + 0.5)), min(oj + ny - 1, math.ceil(ymax / c - 0.5))
        if i0 > i1 or j0 > j1:
            continue
        ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
        xc, yc = ii.ravel() * c, jj.ravel() * c
        # A closed cell square, so a polygon that only touches an edge blocks
        # both cells: conservative, and it costs at most one cell of margin.
        boxes = shapely.box(xc - c / 2, yc - c / 2, xc + c / 2, yc + c / 2)
        hit = shapely.intersects(vol.geometry, boxes)
        if not hit.any():
            continue
        ci, cj = ii.ravel()[hit] - oi, jj.ravel()[hit] - oj
        ground = heights_m[cj, ci]  # NaN over nodata: an AGL volume covers no level there
        base = ground if vol.ref == "agl" else np.zeros_like(ground)
        lo = base + vol.floor_m
        hi = base + (vol.ceiling_m if vol.ceiling_m is not None else math.inf)
        # A voxel spans [z - dz/2, z + dz/2]; it is blocked when that meets [lo, hi]:
        # z + dz/2 >= lo from k_from on, z - dz/2 <= hi below k_to (both monotone in k;
        # a NaN bound sorts above every level, so it covers none).
        k_from = np.searchsorted(z + dz / 2, lo, side="left")
        k_to = np.searchsorted(z - dz / 2, hi, side="right")
        parts.append((ci, cj, k_from, k_to))
    if not parts:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, empty, empty
    ci, cj, k_from, k_to = (np.concatenate(a).astype(np.int64) for a in zip(*parts, strict=True))
    return ci, cj, k_from, k_to


def nofly_mask(
    heights_m: object,
    params: VoxelParams,
    volumes: list[dict[str, Any]] | None,
    georef: Georeference | None = None,
) -> np.ndarray:
    """Voxels that no-fly volumes block, for :func:`core.terrain.voxelise`'s ``extra_blocked``.

    Parameters
    ----------
    heights_m:
        ``(ny, nx)`` terrain heights in metres (row 0 south; NaN = nodata),
        needed for AGL floors and ceilings.
    params:
        The voxelisation parameters (cell size, level height, ceiling).
    volumes:
        Volume dicts (module docstring).  None or empty blocks nothing.
    georef:
        The terrain's georeference; needed for ``crs`` ``"lonlat"`` and
        ``"terrain"``.

    Returns
    -------
    numpy.ndarray
        Boolean ``(nx, ny, nz)``, True where a volume blocks the voxel.

    Raises
    ------
    InvalidRequest
        A malformed volume.
    NotGeoreferenced
        A ``lonlat`` or ``terrain`` volume on a terrain without georeference
        (or ``lonlat`` on a LOCAL_CS terrain).
    """
    h = as_height_field(heights_m)
    ny, nx = h.shape
    nz = params.nz
    mask = np.zeros((nx, ny, nz), dtype=bool)
    if not volumes:
        return mask
    ci, cj, k_from, k_to = volume_cover(local_volumes(volumes, georef), h, params)
    k = np.arange(nz)
    mask_levels = (k[None, :] >= k_from[:, None]) & (k[None, :] < k_to[:, None])
    np.logical_or.at(mask, (ci, cj), mask_levels)
    return mask


def nofly_band_free(
    heights_m: np.ndarray,
    params: VoxelParams,
    band_lo: np.ndarray,
    band_count: np.ndarray,
    volumes: list[LocalVolume],
    origin: tuple[int, int] = (0, 0),
) -> np.ndarray:
    """The band mask of a :class:`~core.terrain.BandedTerrain` with no-fly volumes blocked.

    ``heights_m`` ``(ny, nx)`` and the bands ``(nx, ny)`` are those of a window
    of columns whose first column is the grid cell ``origin``; ``volumes``
    come from :func:`local_volumes`.  A band voxel is blocked exactly where
    :func:`nofly_mask` on the whole grid blocks it (:func:`volume_cover`),
    and no dense box is made.

    Returns
    -------
    numpy.ndarray
        uint8, ``band_count.sum()`` entries, column by column: 0 where a volume blocks.
    """
    counts = np.asarray(band_count, dtype=np.int64).reshape(-1)
    free = np.ones(int(counts.sum()), dtype=np.uint8)
    ci, cj, k_from, k_to = volume_cover(volumes, np.asarray(heights_m, dtype=np.float64), params, origin)
    if ci.size == 0:
        return free
    ny = band_count.shape[1]
    base = np.concatenate([[0], np.cumsum(counts)[:-1]])
    column = ci * ny + cj
    lo = np.asarray(band_lo, dtype=np.int64).reshape(-1)[column]
    start = np.maximum(k_from, lo)
    stop = np.minimum(k_to, lo + counts[column])
    length = np.maximum(stop - start, 0)
    # Every blocked band voxel: the runs base + (start - lo) ... of each hit, end to end.
    first = np.repeat(base[column] + start - lo - np.cumsum(length) + length, length)
    free[first + np.arange(int(length.sum()))] = 0
    return free
