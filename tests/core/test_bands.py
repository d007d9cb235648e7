"""The kernel on column bands: a BandedTerrain plans bit-identically to the dense terrain it stores in
bands, and against the independent oracle; its workspace holds state for band voxels only."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from core import (
    BandedTerrain,
    InvalidTerrain,
    OutOfBounds,
    PlanningError,
    PlanOptions,
    VoxelParams,
    WindSeries,
    kernel,
    plan,
    voxelise,
    voxelise_banded,
)
from core.geo import Georeference, local_point_to_index, waypoint_geo
from core.matrix import plan_many
from core.nofly import local_volumes, nofly_band_free, nofly_mask
from core.planner import closed_voxels, path_metrics, workspace
from core.scenarios import hilly_heights
from core.terrain import column_bands
from tests.core import oracle
from tests.core.test_optimality import winds

CELL, DZ = 10.0, 10.0


def banded_from_dense(terrain, holes: bool = False) -> BandedTerrain:
    """The dense terrain's free voxels in bands: each column's band runs from its lowest to its highest
    free level.  Unless ``holes`` (a mask with blocked voxels inside bands) the free levels must be
    contiguous, and the band mask is all ones."""
    free = terrain.free.astype(bool)
    nx, ny, nz = free.shape
    any_free = free.any(axis=2)
    lo = np.where(any_free, free.argmax(axis=2), 0)
    hi = np.where(any_free, nz - free[:, :, ::-1].argmax(axis=2), 0)
    count = hi - lo
    band_free = np.concatenate(
        [free[i, j, lo[i, j] : hi[i, j]] for i in range(nx) for j in range(ny)] + [np.zeros(0, bool)]
    ).astype(np.uint8)
    if not holes:
        assert band_free.all(), "a column's free levels are not contiguous"
        band_free = None
    return BandedTerrain(
        terrain.heights_m, terrain.params, lo.astype(np.int32), count.astype(np.int32), nz, band_free
    )


@st.composite
def terrains(draw):
    """A small random terrain, sometimes with an AGL ceiling (bands with a top below the box's) and
    sometimes with voxels blocked inside the bands."""
    nx, ny, nz = draw(st.integers(2, 7)), draw(st.integers(2, 7)), draw(st.integers(3, 7))
    heights = draw(
        st.lists(
            st.lists(st.floats(0, (nz - 2) * DZ).map(lambda v: round(v, 1)), min_size=nx, max_size=nx),
            min_size=ny,
            max_size=ny,
        )
    )
    params = VoxelParams(
        cell_m=CELL,
        dz_m=DZ,
        z_max_m=(nz - 1) * DZ,
        clearance_m=draw(st.sampled_from([0.0, 5.0, 10.0])),
        side_rule=draw(st.sampled_from(["paper", "max8"])),
        max_agl_m=draw(st.sampled_from([None, 15.0, 25.0, 40.0])),
    )
    holes = draw(st.booleans())
    blocked = None
    if holes:
        blocked = np.array(draw(st.lists(st.booleans(), min_size=nx * ny * nz, max_size=nx * ny * nz)))
        blocked = blocked.reshape(nx, ny, nz) & (np.arange(nx * ny * nz).reshape(nx, ny, nz) % 3 == 0)
    try:
        dense = voxelise(heights, params, extra_blocked=blocked)
    except InvalidTerrain:
        assume(False)
    free = np.argwhere(dense.free)
    assume(len(free) >= 2)
    picks = draw(st.lists(st.integers(0, len(free) - 1), min_size=2, max_size=5, unique=True))
    return dense, banded_from_dense(dense, holes), [tuple(int(v) for v in free[p]) for p in picks]


options_any = st.one_of(
    st.builds(PlanOptions, neighborhood=st.sampled_from(["forward17", "full26"])),  # the classic A*
    st.floats(0.0, 1.0).flatmap(
        lambda lam1: st.builds(
            PlanOptions,
            lambda1=st.just(lam1),
            lambda2=st.just(1.0 - lam1),
            heuristic=st.sampled_from(["paper", "admissible"]),
            wind_cost=st.sampled_from(["paper", "energy_scaled"]),
            neighborhood=st.sampled_from(["forward17", "full26"]),
        )
    ),
    st.builds(
        PlanOptions,
        objective=st.sampled_from(["time", "distance"]),
        neighborhood=st.sampled_from(["forward17", "full26"]),
        flight_model=st.sampled_from(["wind_triangle", "paper"]),
    ),
)


def _outcome(terrain, start, goal, wind, options):
    try:
        return plan(terrain, start, goal, wind, options, compare_classic=True)
    except PlanningError as exc:
        return exc


def assert_same_error(a, b):
    """The same error, message and figures (but the time it took)."""
    assert type(a) is type(b) and str(a) == str(b)
    timeless = ({k: v for k, v in e.figures.items() if k != "elapsed_ms"} for e in (a, b))
    assert next(timeless) == next(timeless)


def assert_same_plan(a, b):
    """Two plans (or two errors) alike to the last bit, the search's own figures included."""
    if isinstance(a, PlanningError):
        assert_same_error(a, b)
        return
    assert a.voxels.tobytes() == b.voxels.tobytes()
    assert a.arrival_s.tobytes() == b.arrival_s.tobytes()
    assert a.metrics == b.metrics and a.waypoints == b.waypoints
    assert (a.start, a.goal, a.objective, a.options) == (b.start, b.goal, b.objective, b.options)
    assert a.classic == b.classic
    assert (a.search.expanded, a.search.heap_peak, a.search.neighborhood, a.search.main_axis) == (
        b.search.expanded,
        b.search.heap_peak,
        b.search.neighborhood,
        b.search.main_axis,
    )


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(case=terrains(), samples=winds(), options=options_any)
def test_banded_plans_are_the_dense_plans(case, samples, options):
    """Every objective and neighbourhood, changing winds: the same path, times, metrics, expansions and
    heap peak on the bands as on the dense mask, or the same error; the terrains answer alike too."""
    dense, banded, points = case
    wind = WindSeries.from_samples(samples)
    assert banded.shape == dense.shape and banded.free_voxels == dense.free_voxels
    assert all(banded.is_free(tuple(v)) == dense.is_free(tuple(v)) for v in np.ndindex(dense.shape))
    for start in points[:2]:
        for goal in points:
            assert_same_plan(
                _outcome(dense, start, goal, wind, options), _outcome(banded, start, goal, wind, options)
            )


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(case=terrains(), samples=winds(), options=options_any)
def test_banded_matrix_rows_are_the_dense_rows(case, samples, options):
    dense, banded, points = case
    wind = WindSeries.from_samples(samples)
    for method in ("auto", "pairwise"):
        a = plan_many(dense, points[0], points, wind, options, method)
        b = plan_many(banded, points[0], points, wind, options, method)
        assert (a.metrics, a.method, a.searches, a.expanded) == (b.metrics, b.method, b.searches, b.expanded)
        assert [type(e) for e in a.errors] == [type(e) for e in b.errors]


@settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow]
)
@given(
    case=terrains(),
    samples=winds(),
    neighborhood=st.sampled_from(["forward17", "full26"]),
    lam1=st.floats(0.0, 1.0),
)
def test_banded_plans_against_the_oracle(case, samples, neighborhood, lam1):
    """The time objective (changing wind) and the admissible weighted one (constant wind, where its
    optimum is unique) on bands, against the independent Dijkstra on the free voxels."""
    _, banded, points = case
    free = np.zeros(banded.shape, dtype=bool)
    for v in np.ndindex(banded.shape):
        free[v] = banded.is_free(v)
    start, goal = points[0], points[1]
    for objective, wind_samples in (("time", samples), ("weighted", samples[:1])):
        options = PlanOptions(
            objective=objective,
            neighborhood=neighborhood,
            lambda1=lam1,
            lambda2=1.0 - lam1,
            heuristic="admissible",
        )
        expected = oracle.dijkstra(
            free,
            start,
            goal,
            objective=objective,
            samples=wind_samples,
            neighborhood=neighborhood,
            lam1=lam1,
            lam2=1.0 - lam1,
        )
        got = _outcome(banded, start, goal, WindSeries.from_samples(wind_samples), options)
        if expected is None:
            assert isinstance(got, PlanningError)
            continue
        assert not isinstance(got, PlanningError), "no path on the bands where the oracle found one"
        assert all(free[tuple(v)] for v in got.voxels)
        cost = oracle.path_cost(
            got.voxels, objective=objective, samples=wind_samples, lam1=lam1, lam2=1.0 - lam1
        )
        assert cost == pytest.approx(expected, rel=1e-9, abs=1e-9)


# --------------------------------------------------------------------------- memory


def test_the_workspace_holds_band_voxels_only():
    """600 m of relief under a 120 m AGL ceiling: a box from the valley floor to the top of the
    highest peak's band is several times the bands, and the workspace is sized by the bands."""
    heights = hilly_heights(80, 60, 600.0, hills=10, seed=4)
    params = VoxelParams(z_max_m=10.0 * np.ceil((heights.max() + 130.0) / 10.0), max_agl_m=120.0)
    banded = voxelise_banded(heights, params)
    nx, ny, nz = banded.shape
    band_voxels = int(banded.band_count.sum())
    assert banded.stored_voxels == band_voxels and band_voxels * 4 < nx * ny * nz
    ws = workspace(banded)
    assert ws.voxels == band_voxels
    assert ws.meta.size == band_voxels and ws._labels.size == 3 * band_voxels  # 28 bytes per band voxel
    assert ws.grid.band.shape == (nx * ny, 2)  # and 16 per column
    assert ws.nbytes == 28 * band_voxels + 16 * nx * ny + ws.heap_bytes
    start = (3, 3, int(banded.band_lo[3, 3]) + 2)
    goal = (nx - 4, ny - 4, int(banded.band_lo[nx - 4, ny - 4]) + 2)
    dense = voxelise(heights, params)
    assert_same_plan(
        _outcome(dense, start, goal, None, PlanOptions(objective="time")),
        _outcome(banded, start, goal, None, PlanOptions(objective="time")),
    )


def test_a_dense_terrain_needs_no_band_table():
    dense = voxelise(hilly_heights(), VoxelParams())
    ws = workspace(dense)
    assert ws.grid.band.size == 0 and ws.heap.shape[1] == kernel.HEAP_COLUMNS_DENSE
    assert ws.nbytes == 28 * dense.free.size + ws.heap_bytes


# --------------------------------------------------------------------------- the terrain


def volume(corners, floor_m, ceiling_m, ref):
    """A no-fly volume over a polygon in local metres."""
    ring = [list(c) for c in corners] + [list(corners[0])]
    return {
        "geometry": {"type": "Polygon", "coordinates": [ring]},
        "crs": "local",
        "floor_m": floor_m,
        "ceiling_m": ceiling_m,
        "ref": ref,
    }


@pytest.fixture(scope="module")
def hills():
    heights = hilly_heights(30, 25, 300.0, hills=5, seed=1)
    heights[4, 7] = np.nan
    params = VoxelParams(z_max_m=420.0, max_agl_m=100.0, clearance_m=10.0)
    return heights, params


def test_voxelise_banded_stores_voxelise_s_free_voxels(hills):
    heights, params = hills
    dense, banded = voxelise(heights, params), voxelise_banded(heights, params)
    lo, count = column_bands(heights, params)
    assert np.array_equal(banded.band_lo, lo) and np.array_equal(banded.band_count, count)
    assert banded.shape == dense.shape and banded.free_voxels == dense.free_voxels
    assert banded.nodata_columns == dense.nodata_columns == 1
    assert banded.height_range_m == dense.height_range_m
    k = np.arange(dense.shape[2])
    assert np.array_equal(dense.free != 0, (k >= lo[..., None]) & (k < (lo + count)[..., None]))
    assert all(banded.is_free(v) == dense.is_free(v) for v in np.ndindex(dense.shape))


def test_no_fly_volumes_on_bands_block_what_the_dense_mask_blocks(hills):
    heights, params = hills
    volumes = [
        volume([(45, -5), (95, -5), (95, 300), (45, 300)], 0.0, 150.0, "agl"),
        volume([(150, 100), (210, 130), (160, 190)], 250.0, None, "amsl"),
    ]
    dense = voxelise(heights, params, extra_blocked=nofly_mask(heights, params, volumes))
    lo, count = column_bands(heights, params)
    band_free = nofly_band_free(heights, params, lo, count, local_volumes(volumes))
    banded = voxelise_banded(heights, params, band_free)
    assert banded.free_voxels == dense.free_voxels < voxelise(heights, params).free_voxels
    assert all(banded.is_free(v) == dense.is_free(v) for v in np.ndindex(dense.shape))
    blocked = next(
        v
        for v in np.ndindex(dense.shape)
        if not banded.is_free(v) and lo[v[:2]] <= v[2] < lo[v[:2]] + count[v[:2]]
    )
    assert "no-fly" in banded.blocking_reason(blocked)
    start, goal = (2, 12, int(lo[2, 12]) + 1), (27, 12, int(lo[27, 12]) + 1)
    for options in (PlanOptions(), PlanOptions(objective="time", neighborhood="full26")):
        assert_same_plan(
            _outcome(dense, start, goal, None, options), _outcome(banded, start, goal, None, options)
        )


def test_the_terrain_interface_on_bands(hills):
    """What the planner, core.geo and the service's formatter use of a terrain, on bands."""
    heights, params = hills
    dense, banded = voxelise(heights, params), voxelise_banded(heights, params)
    geo = Georeference(crs="EPSG:32632", origin_xy=(500005.0, 4999915.0), cell_m=params.cell_m)
    for x, y, alt, ref in ((41.0, 33.0, 60.0, "agl"), (210.0, 150.0, 390.0, "amsl")):
        index = local_point_to_index(banded, x, y, alt, ref)
        assert index == local_point_to_index(dense, x, y, alt, ref)
        assert waypoint_geo(banded, geo, index) == waypoint_geo(dense, geo, index)
        assert banded.position_m(index) == dense.position_m(index)
    assert banded.snap((41.0, 33.0, 152.0)) == dense.snap((41.0, 33.0, 152.0))
    with pytest.raises(OutOfBounds):
        banded.check_index((30, 0, 0))
    for index in ((7, 4, 30), (10, 10, 0), (10, 10, dense.shape[2] - 1)):
        assert not banded.is_free(index)
        assert banded.blocking_reason(index) == dense.blocking_reason(index)
    assert banded.blocking_reason((7, 4, 30), named=(107, 204, 30)).startswith("voxel [107,204,30]")
    p = plan(banded, (2, 2, int(banded.band_lo[2, 2])), (27, 20, int(banded.band_lo[27, 20])))
    assert (
        path_metrics(banded, p.voxels, WindSeries.constant(), PlanOptions().aircraft, "wind_triangle")[0]
        == p.metrics
    )


@pytest.mark.parametrize(
    "bad",
    [dict(nz=5), dict(band_lo=-1), dict(band_count=99), dict(band_free=np.ones(3, np.uint8))],
    ids=["nz-not-the-params", "band-below-0", "band-above-top", "mask-size"],
)
def test_malformed_bands_are_refused(hills, bad):
    heights, params = hills
    lo, count = column_bands(heights, params)
    args = dict(heights_m=heights, params=params, band_lo=lo, band_count=count, nz=params.nz)
    for name in ("band_lo", "band_count"):
        if name in bad:
            arr = args[name].copy()
            arr[3, 3] = bad.pop(name)
            args[name] = arr
    with pytest.raises(InvalidTerrain):
        BandedTerrain(**{**args, **bad})


# --------------------------------------------------------------------------- closed voxels


def test_closed_voxels_are_those_the_search_settled(hills):
    """An exhausted search settles every voxel it can reach from the start: the closed set is the
    component of the start (a breadth-first search over the free voxels, full26, calm air)."""
    heights, params = hills
    walled = heights.copy()
    walled[:, 15] = 5000.0  # a wall higher than any band: two components
    banded = voxelise_banded(walled, params)
    nx, ny, nz = banded.shape
    start, goal = (3, 3, int(banded.band_lo[3, 3])), (25, 20, int(banded.band_lo[25, 20]))
    assert closed_voxels(banded, [start]).tolist() == [False]  # never searched
    with pytest.raises(PlanningError):
        plan(banded, start, goal, None, PlanOptions(objective="distance", neighborhood="full26"))
    every = np.array(list(np.ndindex(banded.shape)))
    closed = closed_voxels(banded, every)
    seen, todo = {start}, [start]
    while todo:
        i, j, k = todo.pop()
        for d in np.ndindex(3, 3, 3):
            n = (i + d[0] - 1, j + d[1] - 1, k + d[2] - 1)
            if n not in seen and 0 <= n[0] < nx and 0 <= n[1] < ny and 0 <= n[2] < nz and banded.is_free(n):
                seen.add(n)
                todo.append(n)
    assert {tuple(int(c) for c in v) for v in every[closed]} == seen
    assert closed_voxels(banded, [(-1, 0, 0), (0, 0, nz), (nx, 0, 0)]).tolist() == [False] * 3
    p = plan(banded, start, (10, 20, int(banded.band_lo[10, 20]) + 1))
    assert closed_voxels(banded, p.voxels).all()  # expanded, and the goal closed when found


# --------------------------------------------------------------------------- the heap


@pytest.mark.parametrize("banded", [False, True], ids=["dense", "banded"])
def test_the_heap_pops_in_key_order(banded):
    """Rows (f, second, track, node[, stored index]) come out in the order of (f, second, track,
    node), each with its own stored index where the grid is banded; many keys tie."""
    rng = np.random.default_rng(0)
    n = 500
    nodes = rng.permutation(10_000)[:n].astype(np.int64)
    stored = rng.permutation(n).astype(np.int64) if banded else nodes
    f, second = rng.integers(0, 4, n).astype(float), rng.integers(0, 3, n).astype(float)
    track = rng.integers(0, 3, n).astype(float)
    heap = kernel.new_heap(n, banded)
    assert heap.shape[1] == (kernel.HEAP_COLUMNS_BANDED if banded else kernel.HEAP_COLUMNS_DENSE)
    size = 0
    for e in range(n):
        size = kernel._heap_push(heap, size, f[e], second[e], track[e], nodes[e], stored[e])
    popped = []
    while size:
        popped.append((int(heap[0, 3]), int(heap[0, 4]) if banded else int(heap[0, 3])))
        size = kernel._heap_pop(heap, size)
    expected = sorted(range(n), key=lambda e: (f[e], second[e], track[e], nodes[e]))
    assert popped == [(int(nodes[e]), int(stored[e])) for e in expected]


def test_the_heap_grows_keeping_its_entries():
    heap = kernel.new_heap(4, True)
    size = 0
    for e in range(4):
        size = kernel._heap_push(heap, size, float(4 - e), 0.0, 0.0, e, e)
    bigger = kernel.grown(heap, size)
    assert bigger.shape == (8, kernel.HEAP_COLUMNS_BANDED)
    size = kernel._heap_push(bigger, size, 0.5, 0.0, 0.0, 9, 9)
    popped = []
    while size:
        popped.append(int(bigger[0, 3]))
        size = kernel._heap_pop(bigger, size)
    assert popped == [9, 3, 2, 1, 0]


@pytest.mark.parametrize("capacity", [4, 5, 1000])
def test_the_heap_rows_pair_in_cache_lines(capacity):
    """Row 1 starts a 64-byte line, so that the children of a dense heap's row (32 bytes each)
    share one, also after the heap grows; the entries survive the growth."""
    heap = kernel.new_heap(capacity, False)
    assert heap.flags.c_contiguous and (heap.ctypes.data + heap.strides[0]) % 64 == 0
    size = 0
    for e in range(capacity):
        size = kernel._heap_push(heap, size, float(capacity - e), 0.0, 0.0, e, e)
    bigger = kernel.grown_heap(heap, size)
    assert bigger.shape == (2 * capacity, kernel.HEAP_COLUMNS_DENSE)
    assert (bigger.ctypes.data + bigger.strides[0]) % 64 == 0
    assert np.array_equal(bigger[:size], heap[:size])
