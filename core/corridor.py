"""Planning on a region cut into tiles: a corridor of tiles that cannot change the answer.

A region (a whole DEM) is cut into square tiles of ``T`` cells, and each tile
is voxelised into column bands (:class:`Tile`).  :func:`plan_corridor` plans on
a corridor of tiles around the straight line from start to goal and widens it
until the search provably made the very decisions a search on the whole
region would have made, so that its plan is :func:`core.planner.plan`'s on
the region voxelised in one piece, to the last bit.

Why a corridor can be exact.  The corridor is a :class:`~core.terrain.BandedTerrain`
over the bounding rectangle of its tiles, whose columns outside the tiles are
blocked.  A search on it and a search on the whole region pop the same voxels
in the same order for as long as every voxel the corridor search expands has
the same free neighbours in both: then both push the same entries with the
same keys, and the node ids of the two grids, flat indices of boxes that
differ by a shift of ``i, j`` and by ``ny``, are in the same (lexicographic)
order, so every tie goes the same way (:mod:`core.kernel`).  The only voxels
whose neighbours differ are those of the corridor's edge columns that have a
free neighbour, along one of the search's moves, in a column outside the
corridor: if the search closed none of them, it is the region's search
step by step, with its path, its expansions, its exhaustion ("no path") and
its stop at an expansion budget.  Otherwise the tiles of those neighbours, and
``margin_tiles`` around them (fewer rounds where a search spreads far), join
the corridor and the search runs again.  The neighbours' bands come from the
one-cell ring each tile carries, so no tile outside the corridor is read to
decide.  Whether a step is feasible in the wind plays no part in the test, so
even the count of steps the wind rules out (``NoPath`` "wind") is the
region's.
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterable
from dataclasses import dataclass, replace
from dataclasses import field as dataclass_field
from functools import partial
from typing import Any

import numpy as np

from core.errors import GoalBlocked, InvalidRequest, NoPath, PlanningError, SearchLimit, StartBlocked
from core.geo import Georeference, TooLarge, place_wind_grid
from core.matrix import ManyResult, plan_many
from core.neighborhoods import build_moves, move_deltas
from core.nofly import LocalVolume, local_volumes, nofly_band_free
from core.planner import (
    CLASSIC,
    Index,
    PathMetrics,
    Plan,
    PlanOptions,
    SearchStats,
    classic_of,
    closed_voxels,
    measured_plan,
    search_path,
    straight_legs,
    workspace,
)
from core.terrain import BandedTerrain, VoxelParams, check_index, voxel_centre_m
from core.wind import Interpolation, WindSeries
from core.windfield import (
    LAW_NONE,
    PlacedField,
    WindEnvelope,
    WindGrid,
    field_envelope,
    profile_envelope,
)

__all__ = [
    "CorridorStats",
    "RegionField",
    "Tile",
    "corridor_tiles",
    "plan_corridor",
    "plan_many_corridor",
]

TileIndex = tuple[int, int]
#: Gridded fields a kept corridor keeps placed on its columns (each two float64 per column).
PLACED_PER_CORRIDOR = 2


@dataclass(frozen=True)
class Tile:
    """One tile of a region's voxels, with a one-cell ring of its neighbours' columns."""

    # Tile index (x east, y north), cells per side.  The tile's own column at array position
    # [j, i] is the region's cell ix = tx*size + (i - 1), iy = ty*size + (j - 1).
    tx: int
    ty: int
    size: int
    # (size+2, size+2) float64, [j, i], south-up; NaN = nodata or outside the region;
    # [1:-1, 1:-1] are the tile's own cells, the outer ring the neighbouring columns.
    heights_m: np.ndarray
    # (size+2, size+2) int32, [j, i]: lowest free level k of each column.
    band_lo: np.ndarray
    # (size+2, size+2) int32, [j, i]: free levels of the column (0 = blocked).  A column's free
    # levels are the interval of paper Eq. 1 under z <= ground + max_agl_m (core.terrain.column_bands).
    band_count: np.ndarray


@dataclass(frozen=True)
class CorridorStats:
    """How a corridor plan went.

    ``tiles`` in the final corridor, ``widenings`` (searches run again on a
    wider corridor), ``band_voxels`` the final corridor's band voxels (its
    search state), ``box_voxels`` what a dense box over the same rectangle of
    cells, from the lowest free level to the highest, would have held,
    ``workspace_bytes`` the final workspace (labels, meta, band table and open
    list).
    """

    tiles: int
    widenings: int
    band_voxels: int
    box_voxels: int
    workspace_bytes: int


@dataclass(frozen=True)
class RegionField:
    """A gridded wind field over a tiled region, placed on each corridor's columns as it is searched
    (model.md "Wind on a region").

    ``grid`` is in seconds since departure (:meth:`~core.windfield.WindGrid.departing` applied),
    in the region's frame (``crs`` ``"terrain"``: metres from the centre of the region's first cell)
    or in a CRS reached through the region's georeference.  ``key``, if given, names the field
    across calls (the same grid axes and CRS whenever it recurs): a kept corridor keeps the field's
    placement on its columns under it.
    """

    grid: WindGrid
    interpolation: Interpolation = "step"
    key: Hashable | None = None
    #: The field's envelope over a region, by the region's frame (one region: one entry).
    _envelopes: dict[Hashable, WindEnvelope] = dataclass_field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    def envelope(
        self, region_cells: tuple[int, int], params: VoxelParams, georef: Georeference | None
    ) -> WindEnvelope:
        """The field's :class:`~core.windfield.WindEnvelope` over a region (computed once per region)."""
        placed_by = None if georef is None else (georef.crs, tuple(georef.origin_xy))
        frame = (region_cells, params.cell_m, params.max_agl_m, placed_by)
        envelope = self._envelopes.get(frame)
        if envelope is None:
            low, high, top = _region_field_envelope(self.grid, region_cells, params, georef)
            envelope = self._envelopes[frame] = WindEnvelope(field_low=low, field_high=high, field_top=top)
        return envelope


def _tiles_of_segment(a: Index, b: Index, tile_size: int) -> set[TileIndex]:
    """The tiles the straight segment between two cell centres crosses (or touches)."""
    # Tile t covers the cell centres t*T ... t*T + T - 1, so in the coordinate
    # u = (i + 0.5) / T it is the interval [t, t + 1).
    (u0, v0), (u1, v1) = (((p[0] + 0.5) / tile_size, (p[1] + 0.5) / tile_size) for p in (a, b))
    if u1 < u0:
        (u0, v0), (u1, v1) = (u1, v1), (u0, v0)
    tiles = set()
    for tx in range(math.floor(u0), math.floor(u1) + 1):
        ua, ub = max(u0, tx), min(u1, tx + 1)
        if u1 == u0:
            va, vb = v0, v1
        else:
            va = v0 + (ua - u0) * (v1 - v0) / (u1 - u0)
            vb = v0 + (ub - u0) * (v1 - v0) / (u1 - u0)
        for ty in range(math.floor(min(va, vb)), math.floor(max(va, vb)) + 1):
            tiles.add((tx, ty))
    return tiles


def corridor_tiles(
    start: Index, ends: Iterable[Index], region_cells: tuple[int, int], tile_size: int, margin_tiles: int = 1
) -> set[TileIndex]:
    """The first corridor: the tiles within ``margin_tiles`` (Chebyshev) of the
    tiles that the segments from ``start`` to each of ``ends`` cross, in the region.

    Indices are the region's voxels ``(i, j, k)``; tiles ``(tx, ty)``.
    """
    crossed: set[TileIndex] = set()
    for end in ends:
        crossed |= _tiles_of_segment(start, end, tile_size)
    return _around(crossed, region_cells, tile_size, margin_tiles)


def _around(
    tiles: set[TileIndex], region_cells: tuple[int, int], tile_size: int, margin_tiles: int
) -> set[TileIndex]:
    """The region's tiles within ``margin_tiles`` (Chebyshev) of ``tiles``."""
    ntx, nty = (-(-n // tile_size) for n in region_cells)
    out = set()
    for tx, ty in tiles:
        for dx in range(-margin_tiles, margin_tiles + 1):
            for dy in range(-margin_tiles, margin_tiles + 1):
                if 0 <= tx + dx < ntx and 0 <= ty + dy < nty:
                    out.add((tx + dx, ty + dy))
    return out


class _Corridor:
    """A corridor's terrain, and what its edge needs: the bands of the ring of columns around it.

    The arrays ``*_e`` cover the corridor's rectangle of cells with one more
    column on each side, indexed ``[i + 1, j + 1]`` by the terrain's ``(i, j)``:
    ``inside_e`` marks the corridor's own columns; bands (and the no-fly mask
    of their voxels) are known for them and for the columns next to them.
    """

    def __init__(
        self,
        tiles: dict[TileIndex, Tile],
        region_cells: tuple[int, int],
        tile_size: int,
        params: VoxelParams,
        volumes: list[LocalVolume],
    ) -> None:
        T = tile_size
        nx, ny = region_cells
        self.tile_size, self.region_cells = T, region_cells
        tx0, ty0 = min(t[0] for t in tiles), min(t[1] for t in tiles)
        tx1, ty1 = max(t[0] for t in tiles), max(t[1] for t in tiles)
        self.origin = (tx0 * T, ty0 * T)  # the region cell of the terrain's column (0, 0)
        w, h = min((tx1 + 1) * T, nx) - tx0 * T, min((ty1 + 1) * T, ny) - ty0 * T
        heights_e = np.full((h + 2, w + 2), np.nan)
        lo_e = np.zeros((w + 2, h + 2), dtype=np.int32)
        count_e = np.zeros((w + 2, h + 2), dtype=np.int32)
        inside_e = np.zeros((w + 2, h + 2), dtype=bool)
        # Each tile's array position p is window position tile*T - origin + p (the ring at p = 0
        # is one column before the tile's first).  Rings first, then every tile's own columns,
        # so that a column's own tile has the last word (the values agree anyway).
        for own in (False, True):
            for (tx, ty), tile in tiles.items():
                lo_p = 1 if own else 0
                hi_p = T + 1 if own else T + 2
                i0, j0 = tx * T - self.origin[0] + lo_p, ty * T - self.origin[1] + lo_p
                i1, j1 = min(i0 + hi_p - lo_p, w + 2), min(j0 + hi_p - lo_p, h + 2)
                pi, pj = slice(lo_p, lo_p + i1 - i0), slice(lo_p, lo_p + j1 - j0)
                heights_e[j0:j1, i0:i1] = tile.heights_m[pj, pi]
                lo_e[i0:i1, j0:j1] = tile.band_lo[pj, pi].T
                count_e[i0:i1, j0:j1] = tile.band_count[pj, pi].T
                if own:
                    inside_e[i0:i1, j0:j1] = True
        inside_e[:, [0, -1]] = inside_e[[0, -1], :] = False  # the window's ring is never inside
        self.inside_e, self.lo_e, self.count_e = inside_e, lo_e, count_e
        counts = count_e.reshape(-1).astype(np.int64)
        if volumes:
            self.free_e = nofly_band_free(
                heights_e, params, lo_e, count_e, volumes, (self.origin[0] - 1, self.origin[1] - 1)
            )
        else:
            self.free_e = np.ones(int(counts.sum()), dtype=np.uint8)
        own_voxel = np.repeat(inside_e.reshape(-1), counts)
        self.band_voxels = int(np.count_nonzero(own_voxel))
        self._terrain_args: tuple[np.ndarray, VoxelParams, np.ndarray, np.ndarray, int, np.ndarray] | None = (
            np.where(inside_e, heights_e.T, np.nan)[1:-1, 1:-1].T,
            params,
            lo_e[1:-1, 1:-1],
            np.where(inside_e, count_e, 0)[1:-1, 1:-1],
            params.nz,
            self.free_e[own_voxel],
        )
        # The box a dense grid would need: every column from the corridor's lowest free level to its
        # highest (the valley floor's band to the highest ground's ceiling).
        owned = inside_e & (count_e > 0)
        levels = int((lo_e + count_e)[owned].max() - lo_e[owned].min()) if owned.any() else 0
        self.box_voxels = w * h * levels
        self.cells = (w, h)  # the terrain's columns along x and y
        self._terrain: BandedTerrain | None = None
        #: Column placements ``(col_x, col_y)`` of gridded fields, by :attr:`RegionField.key`.
        self.placed: OrderedDict[Hashable, tuple[np.ndarray, np.ndarray]] = OrderedDict()

    def placed_field(
        self, field: RegionField, params: VoxelParams, georef: Georeference | None
    ) -> PlacedField:
        """``field`` placed on the corridor's columns, at their places in the region (kept under its
        key, the latest :data:`PLACED_PER_CORRIDOR`)."""
        kept = None if field.key is None else self.placed.get(field.key)
        if kept is not None:
            self.placed.move_to_end(field.key)
            return PlacedField(field.grid, *kept)
        placed = place_wind_grid(field.grid, self.cells, params.cell_m, georef, origin=self.origin)
        if field.key is not None:
            self.placed[field.key] = (placed.col_x, placed.col_y)
            while len(self.placed) > PLACED_PER_CORRIDOR:
                self.placed.popitem(last=False)
        return placed

    @property
    def terrain(self) -> BandedTerrain:
        """The corridor as a banded terrain (made on first use)."""
        if self._terrain is None:
            if self._terrain_args is None:
                raise RuntimeError(
                    "the corridor's terrain arguments were released before its terrain was made"
                )
            self._terrain = BandedTerrain(*self._terrain_args)
            self._terrain_args = None
        return self._terrain

    def local(self, index: Index) -> Index:
        """A region voxel's index in the corridor's terrain."""
        return index[0] - self.origin[0], index[1] - self.origin[1], index[2]

    def contact_tiles(self, deltas: np.ndarray) -> set[TileIndex]:
        """The tiles of free voxels outside the corridor that the last search could have stepped to.

        ``deltas`` are the search's moves ``(n, 3)``: the tiles of the columns
        outside the corridor holding a free voxel one move away from a voxel
        the search closed.
        """
        inside, lo_e, count_e = self.inside_e, self.lo_e, self.count_e
        w2, h2 = inside.shape
        steps = {(int(d[0]), int(d[1])) for d in deltas if d[0] or d[1]}
        edge = np.zeros_like(inside)
        for di, dj in steps:  # inside columns with an outside column one step away
            shifted = np.ones_like(inside)  # beyond the window: outside
            shifted[max(0, -di) : w2 - max(0, di), max(0, -dj) : h2 - max(0, dj)] = ~inside[
                max(0, di) : w2 - max(0, -di), max(0, dj) : h2 - max(0, -dj)
            ]
            edge |= inside & shifted
        ci, cj = np.nonzero(edge)
        counts = count_e[ci, cj]
        if counts.sum() == 0:
            return set()
        # Every band voxel of those columns: column by column, levels lo, lo + 1, ...
        first = np.cumsum(counts) - counts
        ck = np.repeat(lo_e[ci, cj] - first, counts) + np.arange(int(counts.sum()))
        ci, cj = np.repeat(ci, counts), np.repeat(cj, counts)
        closed = closed_voxels(self.terrain, np.stack([ci - 1, cj - 1, ck], axis=1))
        ci, cj, ck = ci[closed], cj[closed], ck[closed]
        counts_e = count_e.reshape(-1).astype(np.int64)
        base_e = np.cumsum(counts_e) - counts_e  # where each column's band starts in free_e
        found: set[TileIndex] = set()
        for di, dj, dk in deltas:
            if not (di or dj):
                continue
            ni, nj, nk = ci + di, cj + dj, ck + dk
            out = ~inside[ni, nj]
            lo, count = lo_e[ni, nj], count_e[ni, nj]
            in_band = out & (nk >= lo) & (nk < lo + count)
            at = base_e[ni * h2 + nj] + nk - lo
            free = in_band.copy()
            free[in_band] = self.free_e[at[in_band]] != 0
            gi = ni[free] - 1 + self.origin[0]
            gj = nj[free] - 1 + self.origin[1]
            found.update(zip((gi // self.tile_size).tolist(), (gj // self.tile_size).tolist(), strict=True))
        return found


class _Region:
    """The tiles of a region as one call of the planner reads them: each tile at most once."""

    def __init__(
        self,
        get_tile: Callable[[int, int], Tile],
        region_cells: tuple[int, int],
        tile_size: int,
        params: VoxelParams,
        volumes: list[LocalVolume],
        max_voxels: int | None,
        kept: KeptCorridors | None = None,
    ) -> None:
        params.validate()
        self.get_tile, self.cells, self.tile_size, self.params = get_tile, region_cells, tile_size, params
        self.volumes, self.max_voxels = volumes, max_voxels
        self.tiles: dict[TileIndex, Tile] = {}
        self.kept = kept
        self.taken: dict[Hashable, _Corridor] = {}

    def corridor(self, wanted: set[TileIndex]) -> _Corridor:
        """The corridor of the tiles ``wanted``; :class:`TooLarge` over ``max_voxels`` band voxels.

        A corridor kept from an earlier call (``kept``) is taken out of it for this call alone, so that
        its workspace serves one search at a time; it goes back when the call ends (:meth:`give_back`).
        """
        key = self._key(wanted)
        if key in self.taken:
            return self.taken[key]
        corridor = None if self.kept is None else self.kept.pop(key, None)
        if corridor is None:
            corridor = self._assemble(wanted)
        self.taken[key] = corridor
        return corridor

    def grown(self, first: set[TileIndex]) -> set[TileIndex]:
        """Where to start from the corridor ``first``: the corridor an earlier call grew it into.

        Any corridor gives the region's answer once its search touches no edge, so starting wider
        changes nothing but the searches a widening would have run again."""
        hint = None if self.kept is None else self.kept.grown.get(self._key(first))
        return set(first) if hint is None else set(hint)

    def remember_growth(self, first: set[TileIndex], final: set[TileIndex]) -> None:
        """Note that ``first`` had to grow into ``final`` (for :meth:`grown`)."""
        if self.kept is not None and final != first:
            self.kept.grown[self._key(first)] = frozenset(final)

    def _key(self, tiles: set[TileIndex]) -> Hashable:
        return (frozenset(tiles), self.tile_size, self.params, repr(self.volumes))

    def give_back(self) -> None:
        """Return the corridors this call used to ``kept``, for the next call through the same tiles."""
        if self.kept is not None:
            self.kept.update(self.taken)
        self.taken = {}

    def _assemble(self, wanted: set[TileIndex]) -> _Corridor:
        for t in sorted(wanted - self.tiles.keys()):
            self.tiles[t] = _checked_tile(self.get_tile(*t), t, self.tile_size)
        corridor = _Corridor(
            {t: self.tiles[t] for t in wanted}, self.cells, self.tile_size, self.params, self.volumes
        )
        if self.max_voxels is not None and corridor.band_voxels > self.max_voxels:
            raise TooLarge(
                f"the corridor holds {corridor.band_voxels} band voxels, over the limit of {self.max_voxels}",
                limit=self.max_voxels,
                actual=corridor.band_voxels,
            )
        return corridor

    def checked_endpoint(self, index: Index, what: str) -> Index:
        """As :func:`core.planner.checked_endpoint` on the whole region (region indices)."""
        index = check_index(index, (*self.cells, self.params.nz), what)
        own = self.corridor({(index[0] // self.tile_size, index[1] // self.tile_size)})
        if not own.terrain.is_free(own.local(index)):
            error = StartBlocked if what == "start" else GoalBlocked
            raise error(own.terrain.blocking_reason(own.local(index), named=index), index=list(index))
        return index

    def stats(self, tiles: set[TileIndex], widenings: int, corridor: _Corridor) -> CorridorStats:
        return CorridorStats(
            tiles=len(tiles),
            widenings=widenings,
            band_voxels=corridor.terrain.stored_voxels,
            box_voxels=corridor.box_voxels,
            workspace_bytes=workspace(corridor.terrain).nbytes,
        )


class _RegionWind:
    """A plan's wind on a region's corridors (model.md "Wind on a region").

    A height profile or a gridded field makes the heuristic's bounds depend on the winds of the
    free voxels; taken over a corridor's alone they would differ from corridor to corridor and
    need not hold outside it.  So every corridor gets one envelope that holds on the whole region
    (:class:`~core.windfield.WindEnvelope`), and a search on any corridor is the region's search
    step by step.  A gridded field is placed on each corridor's columns at their places in the
    region, the very floats its placement on the whole region gives those columns.
    """

    def __init__(
        self,
        wind: WindSeries | RegionField | None,
        region_cells: tuple[int, int],
        params: VoxelParams,
        georef: Georeference | None,
    ) -> None:
        self.params, self.georef = params, georef
        self.field = wind if isinstance(wind, RegionField) else None
        self._on: dict[int, WindSeries] = {}  # by corridor, for this call
        if isinstance(wind, RegionField):
            self.envelope = wind.envelope(region_cells, params, georef)
            self.series = None
            return
        series = wind or WindSeries.constant()
        if series.field is not None:
            raise InvalidRequest(
                "a region plan takes a gridded field as a RegionField, placed on each corridor's columns",
                field="wind",
            )
        if series.profile_code[0] != LAW_NONE:
            if params.max_agl_m is None:
                raise InvalidRequest(
                    "a wind with a height profile needs a region whose bands end max_agl_m above the ground",
                    field="wind",
                )
            series = series.with_envelope(
                WindEnvelope(scale_range=profile_envelope(series.profile_code, params.max_agl_m))
            )
        self.series = series

    def on(self, corridor: _Corridor) -> WindSeries:
        """The wind as a search on ``corridor`` takes it (in the corridor's frame)."""
        if self.series is not None:
            return self.series
        series = self._on.get(id(corridor))
        if series is None:
            assert self.field is not None
            placed = corridor.placed_field(self.field, self.params, self.georef)
            base = WindSeries.from_field(placed, self.field.interpolation)
            series = self._on[id(corridor)] = base.with_envelope(self.envelope)
        return series


def _region_field_envelope(
    grid: WindGrid, region_cells: tuple[int, int], params: VoxelParams, georef: Georeference | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`~core.windfield.field_envelope` of ``grid`` over the region: its placement on the
    region's edge columns bounds that of every column (a placement is continuous and one to one)."""
    nx, ny = region_cells
    edges = (((nx, 1), (0, 0)), ((nx, 1), (0, ny - 1)), ((1, ny), (0, 0)), ((1, ny), (nx - 1, 0)))
    placed = [place_wind_grid(grid, cells, params.cell_m, georef, origin=at) for cells, at in edges]
    top = math.inf if params.max_agl_m is None else params.max_agl_m
    return field_envelope(
        grid,
        np.concatenate([p.col_x.ravel() for p in placed]),
        np.concatenate([p.col_y.ravel() for p in placed]),
        top,
    )


def _in_region(plan: Plan, params: VoxelParams, origin: Index) -> Plan:
    """A plan measured in a corridor's frame, with its indices and positions the region's."""
    shift = np.asarray(origin, dtype=np.int64)

    def moved(index: Index) -> Index:
        return index[0] + origin[0], index[1] + origin[1], index[2] + origin[2]

    return replace(
        plan,
        start=moved(plan.start),
        goal=moved(plan.goal),
        voxels=plan.voxels + shift,
        waypoints=[
            replace(w, index=moved(w.index), position_m=voxel_centre_m(params, moved(w.index)))
            for w in plan.waypoints
        ],
    )


def _search_once(
    corridor: _Corridor,
    start: Index,
    goal: Index,
    wind: WindSeries,
    options: PlanOptions,
    deltas: np.ndarray,
    deadline_at: float,
) -> tuple[tuple[np.ndarray, SearchStats] | NoPath | SearchLimit, set[TileIndex]]:
    """One search on a corridor (corridor indices): its path and statistics, or the
    NoPath or SearchLimit it ended with, and the tiles to add if it touched the edge."""
    try:
        outcome: tuple[np.ndarray, SearchStats] | NoPath | SearchLimit = search_path(
            corridor.terrain, start, goal, wind, options, deadline_at
        )
    except SearchLimit as exc:
        if exc.limit == "deadline":
            raise  # the deadline holds for all the searches together: it is final
        outcome = exc
    except NoPath as exc:
        outcome = exc
    return outcome, corridor.contact_tiles(deltas)


def plan_corridor(
    get_tile: Callable[[int, int], Tile],
    region_cells: tuple[int, int],
    tile_size: int,
    params: VoxelParams,
    start: Index,
    goal: Index,
    wind: WindSeries | RegionField | None = None,
    options: PlanOptions = CLASSIC,
    *,
    margin_tiles: int = 1,
    max_voxels: int | None = None,
    compare_classic: bool = False,
    keep_all_voxels: bool = False,
    nofly: list[dict] | None = None,
    georef: Georeference | None = None,
    corridors: KeptCorridors | None = None,
) -> tuple[Plan, CorridorStats]:
    """Plan a transit across a tiled region on a corridor of tiles, exactly as on the whole region.

    Parameters
    ----------
    get_tile:
        ``get_tile(tx, ty)`` returns the region's :class:`Tile` ``(tx, ty)``;
        each tile is asked for at most once per call.
    region_cells:
        ``(nx, ny)``: the region's cells along x (east) and y (north).
    tile_size:
        Cells per tile side (``T``).
    params:
        The region's voxelisation parameters (``params.nz`` levels, level
        ``k`` at ``k*dz_m`` above the datum, cells of ``cell_m``).
    start, goal:
        The region's voxel indices ``[i, j, k]``.
    wind:
        As :func:`core.planner.plan`, or a gridded field over the region
        (:class:`RegionField`, placed on each corridor's columns).  With a
        height profile or a field the heuristic takes bounds that hold on the
        whole region (model.md "Wind on a region").
    options, compare_classic, keep_all_voxels:
        As :func:`core.planner.plan`.  ``options.max_expansions`` bounds each
        search alike on every corridor (``None``: no bound, since a search
        never expands more voxels than its corridor's bands hold, as
        :func:`~core.planner.plan`'s default never binds on the whole region
        either); ``options.deadline_s`` holds for all the searches together.
    margin_tiles:
        Tiles added on each side of those the start–goal segment crosses, for
        the first corridor, and of those a widening adds.
    max_voxels:
        The most band voxels a corridor may hold; a wider one raises
        :class:`~core.geo.TooLarge` (figures ``limit`` and ``actual``).
    nofly:
        No-fly volumes (:mod:`core.nofly`'s dicts; ``crs`` ``"local"`` means
        metres from the centre of the region's first cell).  They block the
        corridor's band voxels exactly as :func:`~core.nofly.nofly_mask`
        blocks the whole region's.
    georef:
        The region's georeference, for volumes in ``lonlat`` or ``terrain``
        coordinates.
    corridors:
        Optional store of assembled corridors (banded terrains with their
        workspaces) kept between calls, such as a small LRU: a call through
        the same tiles takes its corridor out of it (so that one search at a
        time uses a workspace) instead of assembling it again, and puts it
        back when it ends.

    Returns
    -------
    plan : Plan
        Equal to :func:`core.planner.plan` on the whole region voxelised in one
        piece (path, arrival times, metrics, expansions, heap peak; indices
        and positions the region's).  Only ``search.elapsed_ms`` is the last
        search's own.  Under a height profile or a field the search is that of
        :func:`~core.planner.plan` given the region's envelope
        (:attr:`~core.wind.WindSeries.envelope`): the same path and metrics as
        without it (the tie rule picks the path, not the search order), other
        expansions.
    stats : CorridorStats

    Raises
    ------
    OutOfBounds, StartBlocked, GoalBlocked, InvalidRequest, NoPath, SearchLimit
        As :func:`core.planner.plan` on the whole region.
    TooLarge
        A corridor would hold more than ``max_voxels`` band voxels.
    """
    options.validate()
    winds = _RegionWind(wind, region_cells, params, georef)
    began = time.perf_counter()
    deadline_at = math.inf if options.deadline_s is None else began + options.deadline_s
    region = _Region(
        get_tile, region_cells, tile_size, params, local_volumes(nofly, georef), max_voxels, corridors
    )
    try:
        start = region.checked_endpoint(start, "start")
        goal = region.checked_endpoint(goal, "goal")

        first = corridor_tiles(start, [goal], region_cells, tile_size, margin_tiles)
        tiles = region.grown(first)
        a = options.aircraft  # the moves of the search (and of the classic A*: the same neighbourhood)
        deltas = build_moves(
            options.neighborhood, start, goal, params.cell_m, params.dz_m, a.r1_j_per_m, a.r2_j_per_m
        ).delta
        # The plan's search, then (as plan() runs it) the classic A* it is compared with.
        kinds = [options] + ([classic_of(options)] if compare_classic else [])
        settled: list[tuple[np.ndarray, SearchStats]] = []
        widenings = 0
        while True:
            corridor = region.corridor(tiles)
            s, g = corridor.local(start), corridor.local(goal)
            wider: set[TileIndex] = set()
            wind_here = winds.on(corridor)
            for kind in kinds[len(settled) :]:  # a search settled on a corridor is settled on any wider one
                outcome, contact = _search_once(corridor, s, g, wind_here, kind, deltas, deadline_at)
                if contact:
                    wider |= contact
                    break
                if isinstance(outcome, NoPath | SearchLimit):
                    raise outcome  # the region's search ends so too
                voxels, stats = outcome
                settled.append((voxels + np.array([*corridor.origin, 0]), stats))
            if not wider:
                break
            tiles |= _around(wider, region_cells, tile_size, margin_tiles)
            widenings += 1
        # Measured in the final corridor's frame (its ground heights, the field placed on its
        # columns: the region's values there), reported in the region's.
        origin = (*corridor.origin, 0)
        (voxels, stats), classic = settled[0], (settled[1][0] if compare_classic else None)
        local = voxels - np.array(origin)
        plan = measured_plan(
            params,
            corridor.local(start),
            corridor.local(goal),
            wind_here,
            options,
            local,
            stats,
            None if classic is None else classic - np.array(origin),
            keep_all_voxels,
            heights_m=corridor.terrain.heights_m,
        )
        legs = straight_legs(corridor.terrain, local, wind_here, options, origin)
        plan = replace(_in_region(plan, params, origin), legs=legs)
        region.remember_growth(first, tiles)
        return plan, region.stats(tiles, widenings, corridor)
    finally:
        region.give_back()


class _Widen(Exception):
    """A search of :func:`plan_many_corridor` touched the corridor's edge: widen and start again."""


def _widen_if_touched(corridor: _Corridor, deltas: np.ndarray) -> None:
    """Raise :class:`_Widen` with the tiles to add if the search that just ended touched the edge."""
    contact = corridor.contact_tiles(deltas)
    if contact:
        raise _Widen(contact)


def plan_many_corridor(
    get_tile: Callable[[int, int], Tile],
    region_cells: tuple[int, int],
    tile_size: int,
    params: VoxelParams,
    start: Index,
    goals: list[Index],
    wind: WindSeries | RegionField | None = None,
    options: PlanOptions = CLASSIC,
    *,
    method: str = "auto",
    margin_tiles: int = 1,
    max_voxels: int | None = None,
    nofly: list[dict] | None = None,
    georef: Georeference | None = None,
    corridors: KeptCorridors | None = None,
) -> tuple[ManyResult, CorridorStats]:
    """:func:`core.matrix.plan_many` across a tiled region, on one corridor that covers every goal.

    The first corridor holds the tiles along the segments from ``start`` to
    each goal (and ``margin_tiles`` around them).  Every search of the row
    (a one-to-many tree, or a pairwise search) is checked as it ends, as in
    :func:`plan_corridor` but along all 26 moves (which covers both
    neighbourhoods and every main axis); the first that touched the edge
    widens the corridor, and the row starts again.  The result equals
    :func:`~core.matrix.plan_many` on the whole region: metrics and errors
    per goal, method, searches and expansions.  Deadlines hold per goal and
    corridor, as :func:`~core.matrix.plan_many`'s per goal.

    Parameters and errors as :func:`plan_corridor` and :func:`~core.matrix.plan_many`
    (a bad goal is that goal's error; region indices throughout).
    """
    if method not in ("auto", "pairwise"):
        raise InvalidRequest(f"method must be auto or pairwise, got {method!r}", field="method")
    if options.aircraft.airspeed_choices_mps:
        # The choice is made on each pair's legs, which a single plan shortens on a corridor of its own.
        raise InvalidRequest(
            "a region's matrix plans at one airspeed: give aircraft.airspeed_mps as a number",
            field="airspeed_mps",
        )
    options.validate()
    winds = _RegionWind(wind, region_cells, params, georef)
    region = _Region(
        get_tile, region_cells, tile_size, params, local_volumes(nofly, georef), max_voxels, corridors
    )
    try:
        start = region.checked_endpoint(start, "start")
        errors: list[PlanningError | None] = [None] * len(goals)
        valid: list[tuple[int, Index]] = []
        for n, goal in enumerate(goals):
            try:
                valid.append((n, region.checked_endpoint(goal, "goal")))
            except PlanningError as exc:
                errors[n] = exc
        first = corridor_tiles(start, [g for _, g in valid], region_cells, tile_size, margin_tiles)
        tiles = region.grown(first)
        every_move = move_deltas("full26", None)
        widenings = 0
        while True:
            corridor = region.corridor(tiles)
            try:
                goals_here = [corridor.local(g) for _, g in valid]
                row = plan_many(
                    corridor.terrain,
                    corridor.local(start),
                    goals_here,
                    winds.on(corridor),
                    options,
                    method,
                    partial(_widen_if_touched, corridor, every_move),
                )
            except _Widen as widen:
                tiles |= _around(widen.args[0], region_cells, tile_size, margin_tiles)
                widenings += 1
                continue
            break
        metrics: list[PathMetrics | None] = [None] * len(goals)
        for (n, _), m, e in zip(valid, row.metrics, row.errors, strict=True):
            metrics[n], errors[n] = m, e
        result = ManyResult(metrics, errors, row.method, row.searches, row.expanded)
        region.remember_growth(first, tiles)
        return result, region.stats(tiles, widenings, corridor)
    finally:
        region.give_back()


class KeptCorridors(OrderedDict):
    """An LRU of assembled corridors for :func:`plan_corridor`'s ``corridors``, bounded in bytes.

    A corridor costs its search state (:func:`core.planner.workspace`, about 28 bytes per band
    voxel, plus its open list) and its bands; once the total passes ``max_bytes`` the least recently
    used corridors go.  A call takes its corridor out while it searches, so threads sharing the LRU
    never search one workspace at once; the LRU's own operations hold a lock.
    """

    def __init__(self, max_bytes: int, max_hints: int = 4096) -> None:
        super().__init__()
        self.max_bytes = max_bytes
        self._lock = threading.RLock()
        #: first corridor -> the corridor it grew into (plan_corridor's starting hint), bounded.
        self.grown: _BoundedDict = _BoundedDict(max_hints)

    def pop(self, key: Hashable, default: Any = None) -> Any:
        with self._lock:
            return super().pop(key, default)

    def update(self, other: Any = (), /, **kwargs: Any) -> None:
        with self._lock:
            for key, corridor in dict(other, **kwargs).items():
                self[key] = corridor

    @staticmethod
    def size(corridor: Any) -> int:
        """Bytes a kept corridor holds (its workspace, its terrain's bands and masks)."""
        terrain = corridor.terrain
        held = terrain.heights_m.nbytes + terrain.band_lo.nbytes * 2 + terrain.base.nbytes
        held += terrain.band_free.nbytes
        held += sum(x.nbytes + y.nbytes for x, y in corridor.placed.values())
        ws = terrain._workspace
        return held + (ws.nbytes if ws is not None else 0)

    @property
    def bytes_held(self) -> int:
        """What the kept corridors hold, in bytes."""
        return sum(self.size(c) for c in self.values())

    def __setitem__(self, key: Hashable, corridor: Any) -> None:
        with self._lock:
            super().__setitem__(key, corridor)
            self.move_to_end(key)
            while self and self.bytes_held > self.max_bytes:
                self.popitem(last=False)


class _BoundedDict(OrderedDict):
    """A dict that forgets its oldest entries past ``size``."""

    def __init__(self, size: int) -> None:
        super().__init__()
        self.size = size

    def __setitem__(self, key: Hashable, value: Any) -> None:
        super().__setitem__(key, value)
        while len(self) > self.size:
            self.popitem(last=False)


def _checked_tile(tile: Tile, index: TileIndex, tile_size: int) -> Tile:
    """``tile`` if it is the tile asked for, with arrays of its shape; else ValueError (a bug)."""
    n = tile_size + 2
    if (tile.tx, tile.ty, tile.size) != (*index, tile_size):
        raise ValueError(
            f"asked for tile {index} of {tile_size} cells, got ({tile.tx}, {tile.ty}) of {tile.size}"
        )
    for name in ("heights_m", "band_lo", "band_count"):
        if np.shape(getattr(tile, name)) != (n, n):
            raise ValueError(f"tile {index}: {name} is {np.shape(getattr(tile, name))}, not ({n}, {n})")
    return tile
