"""core.corridor: a plan on a corridor of tiles equals plan() on the whole region voxelised in one
piece (path, arrival times, every metric, expansions, errors), on random regions and pairs, for each
objective; corridors that must widen, pairs with no path, no-fly volumes across tile edges."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from core import (
    Aircraft,
    GoalBlocked,
    HeightProfile,
    InvalidRequest,
    InvalidTerrain,
    NoPath,
    OutOfBounds,
    PlanningError,
    PlanOptions,
    SearchLimit,
    StartBlocked,
    VoxelParams,
    WindGrid,
    WindSeries,
    place_on_terrain_frame,
    plan,
    voxelise,
)
from core.corridor import (
    KeptCorridors,
    RegionField,
    Tile,
    corridor_tiles,
    plan_corridor,
    plan_many_corridor,
)
from core.geo import TooLarge
from core.matrix import plan_many
from core.nofly import nofly_mask
from core.power import PROFILES
from core.scenarios import hilly_heights
from core.terrain import column_bands
from core.windfield import (
    WindEnvelope,
    field_envelope,
    field_extremes,
    free_voxels,
    profile_envelope,
    stored_scales,
)
from tests.core.test_bands import assert_same_error, assert_same_plan, options_any, volume
from tests.core.test_optimality import winds
from tests.core.test_windfield import fields, gentle_winds, profiles


class Region:
    """A region cut into tiles of ``size`` cells from its whole height field, as core/region.py will
    serve them; counts the tiles asked for."""

    def __init__(self, heights: np.ndarray, params: VoxelParams, size: int) -> None:
        self.heights, self.params, self.size = heights, params, size
        ny, nx = heights.shape
        self.cells = (nx, ny)
        lo, count = column_bands(heights, params)
        ntx, nty = -(-nx // size), -(-ny // size)
        shape = (nty * size + 2, ntx * size + 2)  # [j, i], a ring of one cell around the region
        self._h = np.full(shape, np.nan)
        self._lo, self._count = np.zeros(shape, np.int32), np.zeros(shape, np.int32)
        self._h[1 : ny + 1, 1 : nx + 1] = heights
        self._lo[1 : ny + 1, 1 : nx + 1], self._count[1 : ny + 1, 1 : nx + 1] = lo.T, count.T
        self.asked: list[tuple[int, int]] = []

    def tile(self, tx: int, ty: int) -> Tile:
        self.asked.append((tx, ty))
        t = self.size
        window = (slice(ty * t, ty * t + t + 2), slice(tx * t, tx * t + t + 2))
        return Tile(tx, ty, t, self._h[window].copy(), self._lo[window].copy(), self._count[window].copy())

    def plan(self, start, goal, wind, options, **kwargs):
        return plan_corridor(
            self.tile, self.cells, self.size, self.params, start, goal, wind, options, **kwargs
        )


def _both(region: Region, start, goal, wind, options, volumes=None, **kwargs):
    """(plan() on the whole region, the corridor's plan, its stats); an error in place of a plan."""
    extra = nofly_mask(region.heights, region.params, volumes) if volumes else None
    whole = voxelise(region.heights, region.params, extra_blocked=extra)
    classic = kwargs.get("compare_classic", False)
    try:
        expected = plan(
            whole,
            start,
            goal,
            wind,
            options,
            compare_classic=classic,
            keep_all_voxels=kwargs.get("keep_all_voxels", False),
        )
    except PlanningError as exc:
        expected = exc
    try:
        got, stats = region.plan(start, goal, wind, options, nofly=volumes, **kwargs)
    except PlanningError as exc:
        got, stats = exc, None
    return expected, got, stats


@st.composite
def regions(draw):
    nx, ny = draw(st.integers(6, 34)), draw(st.integers(6, 34))
    heights = hilly_heights(
        nx,
        ny,
        draw(st.sampled_from([60.0, 150.0, 300.0])),
        hills=draw(st.integers(1, 8)),
        seed=draw(st.integers(0, 10_000)),
    )
    heights = np.round(heights, 1)
    if draw(st.booleans()):
        heights[
            np.asarray(draw(st.lists(st.booleans(), min_size=nx * ny, max_size=nx * ny))).reshape(ny, nx)
            & (np.arange(nx * ny).reshape(ny, nx) % 7 == 0)
        ] = np.nan
    assume(not np.isnan(heights).all())
    agl = draw(st.sampled_from([30.0, 50.0, 80.0]))
    params = VoxelParams(
        z_max_m=10.0 * math.ceil((np.nanmax(heights) + agl + 10.0) / 10.0),
        clearance_m=draw(st.sampled_from([0.0, 10.0])),
        side_rule=draw(st.sampled_from(["paper", "max8"])),
        max_agl_m=agl,
    )
    region = Region(heights, params, draw(st.sampled_from([4, 5, 8])))
    try:
        free = np.argwhere(voxelise(heights, params).free)
    except InvalidTerrain:
        assume(False)
    assume(len(free) >= 2)
    a, b = draw(st.lists(st.integers(0, len(free) - 1), min_size=2, max_size=2, unique=True))
    return region, tuple(int(v) for v in free[a]), tuple(int(v) for v in free[b])


@settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(
    case=regions(),
    samples=winds(),
    options=options_any,
    margin=st.sampled_from([0, 1]),
    classic=st.booleans(),
)
def test_corridor_plans_are_the_whole_region_s(case, samples, options, margin, classic):
    region, start, goal = case
    expected, got, stats = _both(
        region,
        start,
        goal,
        WindSeries.from_samples(samples),
        options,
        margin_tiles=margin,
        compare_classic=classic,
    )
    assert_same_plan(expected, got)
    event("error" if stats is None else f"widenings: {min(stats.widenings, 2)}")
    if stats is not None:
        assert stats.band_voxels <= stats.box_voxels
        assert len(set(region.asked)) == len(region.asked), "a tile was read twice"


@st.composite
def rows(draw):
    """A region, a source and several goals among its free voxels, and sometimes a goal that is blocked
    or off the region."""
    region, a, b = draw(regions())
    whole = voxelise(region.heights, region.params)
    free = np.argwhere(whole.free)
    picks = draw(st.lists(st.integers(0, len(free) - 1), min_size=1, max_size=5))
    goals = [b] + [tuple(int(v) for v in free[p]) for p in picks]
    if draw(st.booleans()):
        blocked = np.argwhere(~whole.free.astype(bool))
        goals.append(tuple(int(v) for v in blocked[draw(st.integers(0, len(blocked) - 1))]))
        goals.append((region.cells[0], 0, 0))
    return region, a, goals


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(case=rows(), samples=winds(), options=options_any, method=st.sampled_from(["auto", "pairwise"]))
def test_corridor_rows_are_the_whole_region_s(case, samples, options, method):
    """plan_many on one corridor covering every goal: per goal the metrics and the error, the method,
    searches and expansions of plan_many on the whole region."""
    region, start, goals = case
    wind = WindSeries.from_samples(samples)
    expected = plan_many(voxelise(region.heights, region.params), start, goals, wind, options, method)
    got, stats = plan_many_corridor(
        region.tile, region.cells, region.size, region.params, start, goals, wind, options, method=method
    )
    assert (got.metrics, got.method, got.searches, got.expanded) == (
        expected.metrics,
        expected.method,
        expected.searches,
        expected.expanded,
    )
    for a, b in zip(expected.errors, got.errors, strict=True):
        assert (a is None) == (b is None)
        if a is not None:
            assert_same_error(a, b)
    event(f"widenings: {min(stats.widenings, 2)}")


def test_a_row_widens_for_the_goals_behind_the_wall():
    region = wall_region(gap_at=34)
    start = (4, 6, 5)
    goals = [(44, 6, 5), (30, 2, 8), (10, 12, 4), (40, 4, 6)]  # the gap (row 35) is off every line
    whole = voxelise(region.heights, region.params)
    for options in (PlanOptions(objective="time"), PlanOptions(neighborhood="full26")):
        expected = plan_many(whole, start, goals, None, options)
        got, stats = plan_many_corridor(
            region.tile, region.cells, region.size, region.params, start, goals, None, options
        )
        assert got.metrics == expected.metrics and all(m is not None for m in got.metrics)
        assert (got.searches, got.expanded) == (expected.searches, expected.expanded)
        assert stats.widenings > 0


def test_a_region_s_row_plans_at_one_airspeed():
    """A choice of airspeeds is made on each pair's legs, which a single region plan shortens on a
    corridor of its own: a region's row refuses one, naming the field."""
    region = wall_region(gap_at=34)
    options = PlanOptions(objective="time", aircraft=Aircraft(airspeed_choices_mps=(6.0, 9.0)))
    with pytest.raises(InvalidRequest) as refused:
        plan_many_corridor(
            region.tile, region.cells, region.size, region.params, (4, 6, 5), [(44, 6, 5)], None, options
        )
    assert refused.value.figures["field"] == "airspeed_mps"


def wall_region(gap_at: int | None, nx: int = 48, ny: int = 40) -> Region:
    """Flat land with a wall across x = 20 that no band clears, open (if ``gap_at``) over rows
    gap_at .. gap_at + 2 only."""
    heights = np.zeros((ny, nx))
    heights[:, 20:22] = 900.0
    if gap_at is not None:
        heights[gap_at : gap_at + 3, 20:22] = 0.0
    return Region(heights, VoxelParams(z_max_m=200.0, max_agl_m=120.0, clearance_m=10.0), 8)


@pytest.mark.parametrize(
    "options",
    [
        PlanOptions(),
        PlanOptions(objective="time"),
        PlanOptions(objective="distance", neighborhood="full26"),
        PlanOptions(lambda1=0.5, lambda2=0.5, heuristic="admissible", wind_cost="energy_scaled"),
    ],
    ids=["classic", "time", "distance-full26", "admissible"],
)
def test_a_detour_outside_the_first_corridor_widens_it(options):
    """The straight line meets a wall; the only gap is far to the north, outside the first corridor:
    the search must widen, and the plan is still plan()'s on the whole region."""
    region = wall_region(gap_at=34)
    start, goal = (4, 6, 5), (44, 6, 5)
    first = corridor_tiles(start, [goal], region.cells, region.size, 1)
    assert all(ty * 8 + 8 <= 34 for _, ty in first), "the gap must lie outside the first corridor"
    wind = WindSeries.from_samples([(0.0, (2.0, -1.0, 0.0)), (30.0, (-1.0, 2.0, 0.5))])
    expected, got, stats = _both(region, start, goal, wind, options, compare_classic=True)
    assert_same_plan(expected, got)
    assert stats.widenings > 0 and stats.tiles > len(first)
    assert got.voxels[:, 1].max() >= 34  # through the gap


def test_no_path_is_final_only_once_the_search_never_touched_the_edge():
    """A wall with no gap: the corridor widens until the start's whole side is searched, and then
    reports plan()'s no_path, with the same expansions."""
    region = wall_region(gap_at=None)
    expected, got, _ = _both(region, (4, 6, 5), (44, 30, 5), None, PlanOptions(objective="time"))
    assert isinstance(expected, NoPath) and isinstance(got, NoPath)
    assert_same_plan(expected, got)
    assert (5, 0) not in region.asked  # east of the wall and off the line: never needed


def test_no_fly_volumes_across_tile_edges():
    """Volumes spanning several tiles (AGL and AMSL, one up to the top) on hilly ground: the corridor's
    bands are blocked as nofly_mask() blocks the whole region's voxels."""
    heights = np.round(hilly_heights(40, 36, 250.0, hills=7, seed=12), 1)
    region = Region(heights, VoxelParams(z_max_m=400.0, max_agl_m=100.0), 8)
    volumes = [
        volume([(150, -50), (245, -50), (245, 400), (150, 400)], 0.0, 60.0, "agl"),  # across: fly over
        volume([(75, 180), (160, 215), (120, 320)], 120.0, None, "amsl"),
    ]
    lo, _ = column_bands(heights, region.params)
    start, goal = (2, 4, int(lo[2, 4]) + 2), (37, 30, int(lo[37, 30]) + 3)
    for options in (PlanOptions(), PlanOptions(objective="time", neighborhood="full26")):
        expected, got, stats = _both(
            region,
            start,
            goal,
            WindSeries.constant((1.0, 0.5, 0.0)),
            options,
            volumes=volumes,
            keep_all_voxels=True,
        )
        assert not isinstance(expected, PlanningError)
        assert_same_plan(expected, got)
        free_plan, _, _ = _both(region, start, goal, WindSeries.constant((1.0, 0.5, 0.0)), options)
        assert free_plan.metrics != got.metrics  # the volumes change the path


def test_the_corridor_workspace_is_sized_by_its_bands():
    """600 m of relief, a 120 m ceiling: the corridor's state is per band voxel, several times less
    than a dense box over the same cells would need."""
    heights = hilly_heights(96, 64, 600.0, hills=12, seed=4)
    params = VoxelParams(z_max_m=10.0 * math.ceil((heights.max() + 130.0) / 10.0), max_agl_m=120.0)
    region = Region(heights, params, 16)
    lo, _ = column_bands(heights, params)
    start, goal = (3, 3, int(lo[3, 3]) + 3), (90, 60, int(lo[90, 60]) + 3)
    expected, got, stats = _both(region, start, goal, None, PlanOptions(objective="time"))
    assert_same_plan(expected, got)
    assert stats.band_voxels * 4 < stats.box_voxels  # the box from the lowest to the highest free level
    # 28 bytes of labels and meta per band voxel, 16 per column of the rectangle, and the open list
    # (65,536 rows of 40 bytes to start with): not the 28 bytes per box voxel a dense grid would take.
    assert stats.workspace_bytes <= 28 * stats.band_voxels + 16 * 96 * 64 + 40 * 65536


def test_endpoint_errors_are_plan_s_with_region_indices():
    region = wall_region(gap_at=10)
    ok = (4, 6, 5)
    for start, goal, error in [
        ((4, 60, 5), ok, OutOfBounds),
        (ok, (4, 6, 40), OutOfBounds),
        ((20, 6, 5), ok, StartBlocked),
        (ok, (45, 30, 0), GoalBlocked),
        (ok, (45, 30, 19), GoalBlocked),
    ]:
        expected, got, _ = _both(region, start, goal, None, PlanOptions())
        assert isinstance(expected, error)
        assert_same_plan(expected, got)


def test_budgets_and_limits():
    region = wall_region(gap_at=34)
    start, goal = (4, 6, 5), (44, 6, 5)
    options = PlanOptions(objective="time", max_expansions=3000)
    expected, got, _ = _both(region, start, goal, None, options)
    assert isinstance(expected, SearchLimit)
    assert_same_plan(expected, got)
    with pytest.raises(TooLarge) as info:
        region.plan(start, goal, None, PlanOptions(), max_voxels=10_000)
    assert info.value.figures["limit"] == 10_000 and info.value.figures["actual"] > 10_000
    with pytest.raises(SearchLimit) as info:  # far more than 1024 expansions: the clock is read
        region.plan(start, goal, None, PlanOptions(objective="time", deadline_s=1e-9))
    assert info.value.limit == "deadline"


def test_the_first_corridor_is_the_tiles_along_the_line():
    tiles = corridor_tiles((0, 0, 0), [(39, 9, 0)], (40, 40), 8, margin_tiles=0)
    assert tiles == {(0, 0), (1, 0), (2, 0), (3, 0), (4, 0), (4, 1)}  # v = (j + 0.5)/8 is 0.97 at u = 4
    assert corridor_tiles((0, 0, 0), [(0, 0, 3)], (40, 40), 8, 1) == {(0, 0), (0, 1), (1, 0), (1, 1)}


@pytest.mark.parametrize("budget", [1 << 30, 0], ids=["kept", "nothing-kept"])
def test_kept_corridors_give_the_same_plans(budget):
    """A transit planned again with the corridors kept reuses the corridor it grew into (no widening,
    no assembly) and is still plan()'s on the whole region; a budget of 0 keeps nothing."""
    region = wall_region(gap_at=34)
    start, goal = (4, 6, 5), (44, 6, 5)
    wind = WindSeries.from_samples([(0.0, (2.0, -1.0, 0.0)), (30.0, (-1.0, 2.0, 0.5))])
    kept = KeptCorridors(budget)
    expected, first, stats = _both(region, start, goal, wind, PlanOptions(objective="time"), corridors=kept)
    assert_same_plan(expected, first)
    assert stats.widenings > 0
    asked = len(region.asked)
    _, again, stats_again = _both(region, start, goal, wind, PlanOptions(objective="time"), corridors=kept)
    assert_same_plan(expected, again)
    if budget:
        assert stats_again.widenings == 0 and len(region.asked) == asked  # no tile read again
        assert 0 < kept.bytes_held <= budget
    else:
        assert len(kept) == 0
    other = PlanOptions(objective="distance", neighborhood="full26")  # another search on kept corridors
    expected_other, got_other, _ = _both(region, start, goal, None, other, corridors=kept)
    assert_same_plan(expected_other, got_other)


# ------------------------------------------------------------------ winds that vary with height and place


def _region_wind(whole, samples, profile, field):
    """The wind on the whole region, and what plan_corridor takes for it: a sheared series (the same),
    or a gridded field in the region's frame (placed on the whole region; a RegionField)."""
    if field is None:
        law, parameter, ref = profile
        shape = {"alpha": parameter} if law == "power" else {"z0_m": parameter}
        wind = WindSeries.from_samples(samples).with_profile(HeightProfile(law, ref_height_m=ref, **shape))
        return wind, wind
    times, levels, xs, ys, uvw = field
    grid = WindGrid(*(np.array(a, dtype=float) for a in (times, levels, xs, ys, uvw)))
    nx, ny, _ = whole.shape
    return WindSeries.from_field(place_on_terrain_frame(grid, (nx, ny), whole.params.cell_m)), RegionField(
        grid, key="w"
    )


def _envelope(whole, wind):
    """The region's bounds on ``wind`` computed here from the public functions: a profile's scale from
    1 m to max_agl_m, a field's box over the grid points its placement on every column can blend."""
    agl = whole.params.max_agl_m
    if wind.field is None:
        return WindEnvelope(scale_range=profile_envelope(wind.profile_code, agl))
    low, high, top = field_envelope(wind.field.grid, wind.field.col_x, wind.field.col_y, agl)
    return WindEnvelope(field_low=low, field_high=high, field_top=top)


def _assert_holds(envelope, whole, wind):
    """The envelope holds every free voxel's scale, or every free voxel's wind at each field time."""
    free = whole.stored_free() != 0
    if wind.field is None:
        scales = stored_scales(whole, wind.profile_code)[free]
        low, high = envelope.scale_range
        assert low <= scales.min() and scales.max() <= high
        return
    arrays = wind.field_arrays(whole.heights_m, whole.params.dz_m)
    nt = arrays.uvw.shape[0]
    at_times = arrays._replace(seg_sample=np.arange(nt), seg_weight=np.zeros(nt))
    low, high, top = field_extremes(at_times, free_voxels(whole))
    assert (envelope.field_low <= low).all() and (high <= envelope.field_high).all()
    assert (top <= envelope.field_top * (1 + 1e-12)).all()


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(case=regions(), data=st.data(), full=st.booleans(), sheared=st.booleans())
def test_corridor_plans_in_a_shear_or_a_field_are_the_whole_region_s(case, data, full, sheared):
    """Under a height profile or a gridded field (model.md "Wind on a region"): the corridor's plan
    is plan()'s on the whole region given the region's envelope, to the last bit (expansions too),
    and has the path, times and metrics of plan() on the whole region with its own bounds; a
    matrix row alike."""
    region, start, goal = case
    whole = voxelise(region.heights, region.params)
    objectives = ["time", "distance", "energy"] + (
        ["weighted"] if sheared else []
    )  # weighted refuses a field
    quad = PROFILES["zeng2019_quad"]  # an energy model, for the energy objective
    options = PlanOptions(
        objective=data.draw(st.sampled_from(objectives)),
        neighborhood="full26" if full else "forward17",
        aircraft=Aircraft(airspeed_mps=quad.airspeed_mps, mass_kg=quad.mass_kg, power=quad.power),
    )
    samples = data.draw(gentle_winds())
    profile = data.draw(profiles) if sheared else None
    field = None if sheared else data.draw(fields(whole))
    wind, taken = _region_wind(whole, samples, profile, field)
    envelope = _envelope(whole, wind)
    _assert_holds(envelope, whole, wind)
    enveloped = wind.with_envelope(envelope)
    try:
        expected = plan(whole, start, goal, enveloped, options)
    except PlanningError as exc:
        expected = exc
    try:
        got, stats = region.plan(start, goal, taken, options)
    except PlanningError as exc:
        got = exc
    assert_same_plan(expected, got)
    if isinstance(expected, PlanningError):
        return
    own = plan(whole, start, goal, wind, options)  # the terrain's own bounds: another search order
    assert own.voxels.tobytes() == got.voxels.tobytes()
    assert own.arrival_s.tobytes() == got.arrival_s.tobytes()
    assert own.metrics == got.metrics and own.waypoints == got.waypoints
    if options.objective != "energy":  # an energy plan on a terrain also weighs the time plan's legs
        assert own.legs.metrics == got.legs.metrics
    event(f"widenings: {min(stats.widenings, 2)}")
    row, _ = plan_many_corridor(
        region.tile, region.cells, region.size, region.params, start, [goal], taken, options
    )
    expected_row = plan_many(whole, start, [goal], enveloped, options)
    assert (row.metrics, row.expanded) == (expected_row.metrics, expected_row.expanded)


def test_a_corridor_keeps_a_field_placed_on_its_columns():
    """A field named by a key is placed on a kept corridor's columns once: planned again, the corridor
    holds its placement (counted in the kept bytes), and the plan is the same."""
    region = wall_region(gap_at=34)
    whole = voxelise(region.heights, region.params)
    start, goal = (4, 6, 5), (44, 6, 5)
    nx, ny, _ = whole.shape
    xs, ys = [0.0, (nx - 1) * 10.0], [0.0, (ny - 1) * 10.0]
    uvw = [[[[(1.5, -0.5, 0.0), (-1.0, 1.0, 0.0)], [(0.5, 0.5, 0.0), (1.0, 0.0, 0.0)]]]]
    field = ([0.0], [0.0], xs, ys, uvw)
    wind, taken = _region_wind(whole, None, None, field)
    kept = KeptCorridors(1 << 30)
    options = PlanOptions(objective="time")
    first, _ = region.plan(start, goal, taken, options, corridors=kept)
    placed = [list(c.placed) for c in kept.values() if c.placed]  # the searched ones, not the endpoints'
    assert placed and all(keys == ["w"] for keys in placed)
    held = kept.bytes_held
    again, stats = region.plan(start, goal, taken, options, corridors=kept)
    assert stats.widenings == 0 and kept.bytes_held == held
    assert_same_plan(first, again)
    assert plan(whole, start, goal, wind, options).voxels.tobytes() == again.voxels.tobytes()
    with pytest.raises(InvalidRequest, match="RegionField"):  # a field placed on another frame
        region.plan(start, goal, wind, options)
