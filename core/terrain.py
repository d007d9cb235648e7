"""Voxel terrain: paper Eq. 1, plus the options real UAVs need (model.md).

Frames: ``heights_m[j][i]`` has i along x (east) and j along y (north), row 0
at the southern edge.  Voxel ``(i, j, k)`` is centred at
``(i*cell_m, j*cell_m, k*dz_m)`` above the datum, and its flat index is
``(i*ny + j)*nz + k``, the order of a C-ordered ``(nx, ny, nz)`` array: the
search kernel names voxels by it.

A column's free levels form one interval (Eq. 1 bounds them from below, the
ceiling and ``max_agl_m`` from above; :func:`column_bands`).  A
:class:`VoxelTerrain` keeps a dense ``(nx, ny, nz)`` mask; a
:class:`BandedTerrain` keeps only each column's band, which on real terrain
under an AGL ceiling is a fraction of the box from the lowest valley to the
highest peak's ceiling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from core.errors import InvalidTerrain, OutOfBounds

SideRule = Literal["paper", "max8"]
SIDE_RULES: tuple[str, ...] = ("paper", "max8")
#: The most vertical levels a terrain may have (far above any real airspace).
MAX_LEVELS = 100_000
#: No terrain on Earth is farther than this from sea level, in metres.
MAX_ABS_HEIGHT_M = 100_000.0


@dataclass(frozen=True)
class VoxelParams:
    """How a height field becomes voxels.  Lengths in metres."""

    cell_m: float = 10.0
    dz_m: float = 10.0
    z_max_m: float = 200.0
    clearance_m: float = 10.0
    side_rule: SideRule = "paper"
    max_agl_m: float | None = None

    def validate(self) -> None:
        """Raise :class:`InvalidTerrain` for a non-finite or non-positive size."""
        for name in ("cell_m", "dz_m", "z_max_m"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise InvalidTerrain(f"{name} must be a finite number > 0, got {value!r}", field=name)
        if not (math.isfinite(self.clearance_m) and self.clearance_m >= 0):
            raise InvalidTerrain(
                f"clearance_m must be finite and >= 0, got {self.clearance_m!r}", field="clearance_m"
            )
        if self.max_agl_m is not None and not (math.isfinite(self.max_agl_m) and self.max_agl_m > 0):
            raise InvalidTerrain(
                f"max_agl_m must be finite and > 0, got {self.max_agl_m!r}", field="max_agl_m"
            )
        levels = self.z_max_m / self.dz_m
        if not (math.isfinite(levels) and levels < MAX_LEVELS):
            raise InvalidTerrain(
                f"z_max_m / dz_m gives {levels:g} levels; at most {MAX_LEVELS} are allowed",
                field="dz_m",
                limit=MAX_LEVELS,
            )
        if self.side_rule not in SIDE_RULES:
            raise InvalidTerrain(
                f"side_rule must be one of {SIDE_RULES}, got {self.side_rule!r}", field="side_rule"
            )

    @property
    def nz(self) -> int:
        """Number of levels: ``floor(z_max_m / dz_m) + 1`` (the paper: 21)."""
        # The small epsilon keeps 200/10 from flooring to 19.999... -> 19.
        return int(math.floor(self.z_max_m / self.dz_m + 1e-9)) + 1


def check_index(
    index: tuple[int, int, int], shape: tuple[int, int, int], what: str = "point"
) -> tuple[int, int, int]:
    """Return ``index`` as ints, or raise :class:`OutOfBounds` if it is off a grid of ``shape`` voxels."""
    nx, ny, nz = shape
    i, j, k = (int(v) for v in index)
    if not (0 <= i < nx and 0 <= j < ny and 0 <= k < nz):
        raise OutOfBounds(
            f"{what} [{i},{j},{k}] is outside the grid of {nx}x{ny}x{nz} voxels",
            index=[i, j, k],
            shape=[nx, ny, nz],
        )
    return i, j, k


def voxel_centre_m(params: VoxelParams, index: tuple[int, int, int]) -> tuple[float, float, float]:
    """Centre of voxel ``(i, j, k)`` in metres from the first cell's centre (model.md "Frames")."""
    i, j, k = index
    return (i * params.cell_m, j * params.cell_m, k * params.dz_m)


class Terrain:
    """What the planner needs of a voxelised terrain, dense or banded.

    A subclass has ``heights_m`` (``(ny, nx)``, NaN = nodata) and ``params``,
    and says which voxels it stores and which of them are free
    (:meth:`stored_columns`, :meth:`stored_free`): column ``c = i*ny + j``
    stores the levels ``[lo[c], lo[c] + count[c])`` at the stored indices
    ``base[c] + (k - lo[c])``, and every voxel outside its column's band is
    blocked.
    """

    heights_m: np.ndarray
    params: VoxelParams
    _workspace: object | None

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(nx, ny, nz)``, in voxels."""
        raise NotImplementedError

    @property
    def stored_voxels(self) -> int:
        """How many voxels have search state (``nx*ny*nz`` for a dense terrain)."""
        raise NotImplementedError

    @property
    def free_voxels(self) -> int:
        """How many voxels are free."""
        raise NotImplementedError

    def stored_columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per column ``c = i*ny + j``: ``(base, lo, count)``, the stored index of
        its lowest stored level, that level and how many levels it stores."""
        raise NotImplementedError

    def stored_free(self) -> np.ndarray:
        """The uint8 free mask of the stored voxels, in stored order (1 = free)."""
        raise NotImplementedError

    def segment_columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
        """``(base, lo, count, free, ny)``: :meth:`stored_columns`, :meth:`stored_free` and the
        columns per row, as the straight legs' compiled walks of a segment take them (:mod:`core.legs`)."""
        return (*self.stored_columns(), self.stored_free(), self.shape[1])

    def is_free(self, index: tuple[int, int, int]) -> bool:
        """Whether the UAV may occupy voxel ``index``."""
        raise NotImplementedError

    def _in_nofly(self, index: tuple[int, int, int]) -> bool:
        """Whether a blocked voxel is blocked by a no-fly volume alone (where the terrain knows)."""
        return False

    @property
    def nodata_columns(self) -> int:
        """How many columns are nodata (NaN) and so blocked at every level."""
        return int(np.count_nonzero(np.isnan(self.heights_m)))

    @property
    def height_range_m(self) -> tuple[float, float]:
        """Lowest and highest valid terrain height, in metres."""
        return float(np.nanmin(self.heights_m)), float(np.nanmax(self.heights_m))

    def height_at(self, i: int, j: int) -> float:
        """Terrain height of column ``(i, j)`` in metres (NaN for nodata)."""
        return float(self.heights_m[j, i])

    def position_m(self, index: tuple[int, int, int]) -> tuple[float, float, float]:
        """Centre of voxel ``(i, j, k)`` in metres from the first cell's centre."""
        return voxel_centre_m(self.params, index)

    def check_index(self, index: tuple[int, int, int], what: str = "point") -> tuple[int, int, int]:
        """Return ``index`` as ints, or raise :class:`OutOfBounds`."""
        return check_index(index, self.shape, what)

    def snap(self, position_m: tuple[float, float, float], what: str = "point") -> tuple[int, int, int]:
        """Nearest voxel to a position in metres; :class:`OutOfBounds` if off the grid."""
        p = self.params
        x, y, z = position_m
        index = (round(x / p.cell_m), round(y / p.cell_m), round(z / p.dz_m))
        return self.check_index(index, what)

    def blocking_reason(self, index: tuple[int, int, int], named: tuple[int, int, int] | None = None) -> str:
        """A sentence saying why a voxel is blocked (for error messages).

        ``named`` is the index the sentence gives, if not ``index`` (a corridor
        names a voxel by its index in the whole region).
        """
        i, j, k = index
        si, sj, sk = index if named is None else named
        h = self.height_at(i, j)
        p = self.params
        z = k * p.dz_m
        if math.isnan(h):
            return f"voxel [{si},{sj},{sk}] lies over a nodata column"
        if self._in_nofly(index):
            return f"voxel [{si},{sj},{sk}] at {z:g} m lies in a no-fly volume"
        if p.max_agl_m is not None and z > h + p.max_agl_m:
            return f"voxel [{si},{sj},{sk}] at {z:g} m is above the {p.max_agl_m:g} m AGL ceiling"
        return (
            f"voxel [{si},{sj},{sk}] at {z:g} m lies within the {p.clearance_m:g} m clearance of the "
            f"terrain (ground {h:g} m, side rule {p.side_rule})"
        )


@dataclass(eq=False)
class VoxelTerrain(Terrain):
    """A voxelised terrain with a dense mask.

    ``free`` is a ``(nx, ny, nz)`` uint8 array, 1 where the UAV may fly.
    ``heights_m`` is the ``(ny, nx)`` height field it came from (NaN = nodata).
    Every column stores all its levels: ``lo = 0``, ``count = nz`` and
    ``base = c*nz``, so a stored index is the flat index.
    """

    heights_m: np.ndarray
    params: VoxelParams
    free: np.ndarray
    _workspace: object | None = field(default=None, repr=False)
    #: :meth:`stored_columns` of the shape it was made for, made once (it depends on the shape only).
    _columns: tuple[tuple[int, int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] | None = field(
        default=None, repr=False
    )

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(nx, ny, nz)``, in voxels."""
        nx, ny, nz = self.free.shape
        return int(nx), int(ny), int(nz)

    @property
    def stored_voxels(self) -> int:
        """``nx*ny*nz``: a dense terrain stores every voxel."""
        return int(self.free.size)

    @property
    def free_voxels(self) -> int:
        """How many voxels are free."""
        return int(np.count_nonzero(self.free))

    def stored_columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(c*nz, 0, nz)`` per column ``c`` (shared arrays: not to be written)."""
        shape = self.shape
        if self._columns is None or self._columns[0] != shape:
            nx, ny, nz = shape
            columns = nx * ny
            arrays = (
                np.arange(columns, dtype=np.int64) * nz,
                np.zeros(columns, dtype=np.int32),
                np.full(columns, nz, dtype=np.int32),
            )
            self._columns = (shape, arrays)
        return self._columns[1]

    def stored_free(self) -> np.ndarray:
        """The mask itself, flattened (a view)."""
        return self.free.reshape(-1)

    def is_free(self, index: tuple[int, int, int]) -> bool:
        """Whether the UAV may occupy voxel ``index``."""
        return bool(self.free[index])


@dataclass(eq=False)
class BandedTerrain(Terrain):
    """A voxelised terrain that stores only each column's band of free levels.

    Parameters
    ----------
    heights_m:
        ``(ny, nx)`` float64 heights in metres, row 0 at the south, NaN = nodata.
    params:
        The voxelisation parameters; ``params.nz`` must be ``nz``
        (``z_max_m = (nz - 1)*dz_m``).  Level ``k`` is at ``k*dz_m`` above the
        datum, as in :class:`VoxelTerrain`.
    band_lo, band_count:
        ``(nx, ny)`` int32: the lowest level of each column's band and how many
        levels it has (0: the column is blocked at every level).  A voxel
        outside its column's band is blocked, and costs no memory.
    nz:
        Levels of the box.
    band_free:
        Optional uint8 mask of the band voxels (``band_count.sum()`` entries,
        column by column ``c = i*ny + j``, levels upward), 0 where a no-fly
        volume blocks a voxel of a band; all free by default.

    Raises
    ------
    InvalidTerrain
        For arrays of the wrong shape, or a band outside ``[0, nz)``.
    """

    heights_m: np.ndarray
    params: VoxelParams
    band_lo: np.ndarray
    band_count: np.ndarray
    nz: int
    band_free: np.ndarray | None = None
    _workspace: object | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.heights_m = np.asarray(self.heights_m, dtype=np.float64)
        self.band_lo = np.ascontiguousarray(self.band_lo, dtype=np.int32)
        self.band_count = np.ascontiguousarray(self.band_count, dtype=np.int32)
        self.nz = int(self.nz)
        nx, ny = self.band_lo.shape if self.band_lo.ndim == 2 else (-1, -1)
        if self.band_count.shape != (nx, ny) or self.heights_m.shape != (ny, nx):
            raise InvalidTerrain(
                f"band_lo {self.band_lo.shape} and band_count {self.band_count.shape} must be (nx, ny), "
                f"heights_m {self.heights_m.shape} (ny, nx)"
            )
        if self.nz != self.params.nz:
            raise InvalidTerrain(
                f"nz = {self.nz} levels, and the parameters' ceiling z_max_m={self.params.z_max_m:g} m "
                f"gives {self.params.nz}",
                field="nz",
            )
        if np.any(self.band_count < 0) or np.any(
            (self.band_count > 0)
            & ((self.band_lo < 0) | (self.band_lo.astype(np.int64) + self.band_count > self.nz))
        ):
            raise InvalidTerrain(f"a column's band reaches outside the levels [0, {self.nz})")
        counts = self.band_count.reshape(-1).astype(np.int64)
        # base[c]: where column c's band starts among the stored voxels.
        self.base = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        stored = int(counts.sum())
        if self.band_free is None:
            self.band_free = np.ones(stored, dtype=np.uint8)
        else:
            self.band_free = np.ascontiguousarray(self.band_free, dtype=np.uint8).reshape(-1)
            if self.band_free.size != stored:
                raise InvalidTerrain(
                    f"band_free has {self.band_free.size} entries, the bands {stored} voxels"
                )

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(nx, ny, nz)``, in voxels: the box the bands lie in."""
        nx, ny = self.band_lo.shape
        return int(nx), int(ny), self.nz

    def _band_mask(self) -> np.ndarray:
        """``band_free``, which ``__post_init__`` always fills in (all free when not given)."""
        if self.band_free is None:
            raise InvalidTerrain("band_free is unset: a BandedTerrain's __post_init__ did not run")
        return self.band_free

    @property
    def stored_voxels(self) -> int:
        """How many voxels the bands hold."""
        return int(self._band_mask().size)

    @property
    def free_voxels(self) -> int:
        """How many voxels are free."""
        return int(np.count_nonzero(self._band_mask()))

    def stored_columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(base, lo, count)`` per column."""
        return self.base, self.band_lo.reshape(-1), self.band_count.reshape(-1)

    def stored_free(self) -> np.ndarray:
        """The band mask."""
        return self._band_mask()

    def _stored_at(self, index: tuple[int, int, int]) -> int:
        """The stored index of a voxel of the box, or -1 outside its column's band."""
        i, j, k = (int(v) for v in index)
        lo, count = int(self.band_lo[i, j]), int(self.band_count[i, j])
        if not lo <= k < lo + count:
            return -1
        return int(self.base[i * self.shape[1] + j]) + k - lo

    def is_free(self, index: tuple[int, int, int]) -> bool:
        """Whether the UAV may occupy voxel ``index``."""
        at = self._stored_at(index)
        return at >= 0 and bool(self._band_mask()[at])

    def _in_nofly(self, index: tuple[int, int, int]) -> bool:
        return self._stored_at(index) >= 0 and not self.is_free(index)


def _neighbour_or_self(h: np.ndarray, axis: int, shift: int) -> np.ndarray:
    """Height of the neighbour ``shift`` cells along ``axis``; the cell itself
    where that neighbour is off the grid or nodata (model.md, Eq. 1)."""
    shifted = np.roll(h, shift, axis=axis)
    edge: list[slice | int] = [slice(None)] * h.ndim
    edge[axis] = 0 if shift > 0 else -1
    shifted[tuple(edge)] = h[tuple(edge)]
    return np.where(np.isnan(shifted), h, shifted)


def blocking_height_m(heights_m: np.ndarray, clearance_m: float, side_rule: SideRule) -> np.ndarray:
    """Per column, the height at or below which every voxel is blocked (Eq. 1).

    Returns a ``(ny, nx)`` array in metres; NaN columns stay NaN (all blocked).
    ``paper``: the column itself, and the means of its x- and y-neighbours.
    ``max8``: the highest of the column and its eight neighbours.
    """
    h = heights_m
    if side_rule == "paper":
        x_side = 0.5 * (_neighbour_or_self(h, 1, 1) + _neighbour_or_self(h, 1, -1))  # rule 2
        y_side = 0.5 * (_neighbour_or_self(h, 0, 1) + _neighbour_or_self(h, 0, -1))  # rule 3
        top = np.maximum(h, np.maximum(x_side, y_side))
    else:
        # A missing neighbour stands in for the cell itself, which can never
        # raise the maximum, so it may simply be left out (-inf).
        ny, nx = h.shape
        padded = np.pad(np.where(np.isnan(h), -np.inf, h), 1, constant_values=-np.inf)
        top = np.max(
            [padded[1 + dj : 1 + dj + ny, 1 + di : 1 + di + nx] for dj in (-1, 0, 1) for di in (-1, 0, 1)],
            axis=0,
        )
        top[np.isnan(h)] = np.nan
    return top + clearance_m


def as_height_field(heights_m: object) -> np.ndarray:
    """Validate and convert a height field to a float64 ``(ny, nx)`` array.

    NaN (nodata) is allowed; infinities, an empty grid, a ragged grid and a grid
    with no valid height raise :class:`InvalidTerrain`.
    """
    try:
        h = np.array(heights_m, dtype=np.float64)
    except (ValueError, TypeError) as exc:
        raise InvalidTerrain(f"heights_m must be a rectangular grid of numbers ({exc})") from exc
    if h.ndim != 2:
        raise InvalidTerrain(f"heights_m must be a 2-D grid, got {h.ndim} dimension(s)", ndim=h.ndim)
    if h.shape[0] == 0 or h.shape[1] == 0:
        raise InvalidTerrain("heights_m is empty", shape=list(h.shape))
    if np.isinf(h).any():
        raise InvalidTerrain("heights_m contains an infinite height; use NaN for nodata")
    if np.isnan(h).all():
        raise InvalidTerrain("heights_m has no valid height: every cell is nodata")
    if np.nanmax(np.abs(h)) > MAX_ABS_HEIGHT_M:
        raise InvalidTerrain(
            f"heights_m has a height beyond +-{MAX_ABS_HEIGHT_M:g} m: not a terrain in metres",
            limit=MAX_ABS_HEIGHT_M,
        )
    return h


def _bands(h: np.ndarray, params: VoxelParams) -> tuple[np.ndarray, np.ndarray]:
    """:func:`column_bands` of a validated height field and parameters."""
    nz = params.nz
    z = np.arange(nz, dtype=np.float64) * params.dz_m
    top = blocking_height_m(h, params.clearance_m, params.side_rule).T  # -> (nx, ny)
    # searchsorted(side="right") counts the levels with z <= x, so it is the
    # first level with z > x: the very comparisons of Eq. 1, level by level.
    # A NaN (nodata) sorts above every level, so its band is empty.
    lo = np.searchsorted(z, top, side="right")
    if params.max_agl_m is None:
        hi = np.full(lo.shape, nz)
    else:
        hi = np.searchsorted(z, h.T + params.max_agl_m, side="right")  # z <= ground + max_agl_m
    count = np.maximum(hi - lo, 0)
    return lo.astype(np.int32), count.astype(np.int32)


def column_bands(heights_m: object, params: VoxelParams = VoxelParams()) -> tuple[np.ndarray, np.ndarray]:
    """Each column's free levels, an interval (paper Eq. 1 and the AGL ceiling).

    Level ``k`` of column ``(i, j)`` is free when ``k*dz_m`` is above the
    column's blocking height (:func:`blocking_height_m`), at most
    ``ground + max_agl_m`` (if set) and ``k < nz``: the levels
    ``[lo, lo + count)``.

    Parameters
    ----------
    heights_m:
        ``(ny, nx)`` heights in metres, row 0 at the south, NaN = nodata.
    params:
        The voxelisation parameters (metres).

    Returns
    -------
    lo, count : numpy.ndarray
        ``(nx, ny)`` int32: the lowest free level and the number of free
        levels (0 for a column blocked at every level; ``lo`` is then
        meaningless).

    Raises
    ------
    InvalidTerrain
        For a malformed grid or parameters.
    """
    params.validate()
    return _bands(as_height_field(heights_m), params)


def voxelise(
    heights_m: object, params: VoxelParams = VoxelParams(), extra_blocked: np.ndarray | None = None
) -> VoxelTerrain:
    """Voxelise a height field (paper Eq. 1 and model.md's options).

    Parameters
    ----------
    heights_m:
        ``(ny, nx)`` heights in metres above the datum, row 0 at the south.
        NaN marks nodata: such a column is blocked at every level.
    params:
        Cell size, voxel height, ceiling ``z_max_m``, ``clearance_m``, the side
        rule and the optional ``max_agl_m`` ceiling above ground, all in metres.
    extra_blocked:
        Optional ``(nx, ny, nz)`` boolean mask of further blocked voxels
        (no-fly volumes).

    Returns
    -------
    VoxelTerrain

    Raises
    ------
    InvalidTerrain
        For a malformed grid or parameters, or when no voxel is free (the
        ceiling is below the terrain plus clearance everywhere).

    Examples
    --------
    >>> t = voxelise([[0.0, 0.0], [0.0, 0.0]], VoxelParams(z_max_m=30))
    >>> t.shape, t.free_voxels   # levels 0, 10 m are within clearance
    ((2, 2, 4), 8)
    """
    params.validate()
    h = as_height_field(heights_m)
    lo, count = _bands(h, params)
    k = np.arange(params.nz, dtype=np.int32)
    free = (k[None, None, :] >= lo[:, :, None]) & (k[None, None, :] < (lo + count)[:, :, None])
    if extra_blocked is not None:
        if extra_blocked.shape != free.shape:
            raise InvalidTerrain(f"no-fly mask has shape {extra_blocked.shape}, expected {free.shape}")
        free &= ~extra_blocked
    free = np.ascontiguousarray(free, dtype=np.uint8)
    _require_free(bool(free.any()), h, params)
    return VoxelTerrain(heights_m=h, params=params, free=free)


def voxelise_banded(
    heights_m: object, params: VoxelParams = VoxelParams(), band_free: np.ndarray | None = None
) -> BandedTerrain:
    """Voxelise a height field into a :class:`BandedTerrain`: :func:`voxelise`'s
    free voxels, with memory for each column's band only.

    ``band_free`` is an optional mask of the band voxels (see
    :class:`BandedTerrain`; :func:`core.nofly.nofly_band_free` makes one).
    Raises :class:`InvalidTerrain` as :func:`voxelise` does.
    """
    params.validate()
    h = as_height_field(heights_m)
    lo, count = _bands(h, params)
    terrain = BandedTerrain(h, params, lo, count, params.nz, band_free)
    _require_free(terrain.free_voxels > 0, h, params)
    return terrain


def _require_free(any_free: bool, h: np.ndarray, params: VoxelParams) -> None:
    if not any_free:
        raise InvalidTerrain(
            f"no voxel is free: the ceiling z_max_m={params.z_max_m:g} m is below the terrain plus "
            f"clearance everywhere (highest ground {np.nanmax(h):g} m, clearance {params.clearance_m:g} m)",
            z_max_m=params.z_max_m,
        )
