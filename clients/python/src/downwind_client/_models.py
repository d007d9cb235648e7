"""Typed shapes of the API's JSON (api.md, v1).  Units are in the field names.

They are ``TypedDict``s: the client returns the service's JSON as plain
dicts, so a field the service adds later is kept, never dropped.  The
contract tests compare these keys with the service's ``/openapi.json``.
"""

from __future__ import annotations

from typing import Any, Literal, TypedDict

Vector3 = tuple[float, float, float]
Index3 = tuple[int, int, int]
SideRule = Literal["paper", "max8"]
Objective = Literal["weighted", "time", "distance", "energy"]
Neighborhood = Literal["forward17", "full26"]
Heuristic = Literal["paper", "admissible"]
WindCost = Literal["paper", "energy_scaled"]
FlightModel = Literal["wind_triangle", "paper"]
PathMode = Literal["legs", "waypoints", "voxels"]
Interpolation = Literal["step", "linear"]


class Shape(TypedDict):
    """Voxel grid size (cells)."""

    nx: int
    ny: int
    nz: int


class WindFieldInfo(TypedDict, total=False):
    """``POST/GET /v1/winds``: a stored gridded wind field (lengths in m, speeds in m/s)."""

    wind_id: str
    created: bool
    crs: str
    shape: list[int]
    times: list[str] | None
    times_s: list[float] | None
    levels_m: list[float]
    x_range: list[float]
    y_range: list[float]
    max_speed_mps: float


class TerrainInfo(TypedDict, total=False):
    """``POST/GET /v1/terrains``: a voxelised terrain's metadata (lengths in m)."""

    terrain_id: str
    shape: Shape
    cell_m: float
    dz_m: float
    z_max_m: float
    clearance_m: float
    side_rule: str
    max_agl_m: float | None
    free_voxels: int
    nodata_columns: int
    height_range_m: list[float]
    created: bool
    # DEM uploads (null / empty for a plain height field):
    georeferenced: bool
    crs: str | None
    epsg: int | None
    datum: str | None
    origin: list[float] | None
    bounds: list[float] | None
    bounds_lonlat: list[float] | None
    resampling: str | None
    source_shape: dict[str, int] | None
    notes: list[str]
    nofly_volumes: int


class TerrainHeights(TypedDict, total=False):
    """``GET /v1/terrains/{id}/heights``: ``heights_m[j][i]`` in metres, row 0 south, None for nodata."""

    terrain_id: str
    cell_m: float
    heights_m: list[list[float | None]]


class WindSample(TypedDict, total=False):
    """One wind sample, from ``t_s`` seconds after departure: ``vector_mps`` (east, north, up in m/s,
    the direction the air moves to), or ``speed_mps`` and ``from_deg`` (the direction it comes from,
    degrees clockwise from north)."""

    t_s: float
    vector_mps: list[float]
    speed_mps: float
    from_deg: float


class WindShear(TypedDict, total=False):
    """How a wind series grows with height above the ground: ``power`` (``alpha``) or ``log``
    (``z0_m``, m), the samples holding at ``reference_height_m`` (m)."""

    law: str
    alpha: float
    z0_m: float
    reference_height_m: float


class WindSeries(TypedDict, total=False):
    """A plan's wind: samples held (``step``) or interpolated (``linear``), with a ``shear``; or a
    stored gridded field by ``wind_id``, departing at ``depart_at`` (ISO 8601, UTC)."""

    interpolation: str
    samples: list[WindSample]
    shear: WindShear | None
    wind_id: str | None
    depart_at: str | None


class PointOut(TypedDict, total=False):
    """A start or goal as the service snapped it: grid index and metres."""

    index: list[int]
    position_m: list[float]
    requested_position_m: list[float] | None
    lonlat: list[float] | None
    alt_amsl_m: float | None
    alt_agl_m: float | None


class Metrics(TypedDict, total=False):
    """Path metrics (model.md): m, s, J."""

    length_m: float
    flight_time_s: float
    distance_energy_j: float
    wind_cost: float
    energy_j: float | None
    climb_m: float
    descent_m: float
    energy_wh: float | None


class Waypoint(TypedDict, total=False):
    """A path point: arrival ``t_s``; speed (m/s) and wind (m/s) on the leg leaving it."""

    index: list[int]
    position_m: list[float]
    t_s: float
    ground_speed_mps: float | None
    wind_mps: list[float]
    lonlat: list[float] | None
    alt_amsl_m: float | None
    alt_agl_m: float | None
    energy_wh: float | None


class Corridor(TypedDict, total=False):
    """A region plan's corridor: tiles searched, widenings, voxels of the band and of the box, and what
    the plan read (tiles voxelised, DEM bytes)."""

    tiles: int
    widenings: int
    band_voxels: int
    box_voxels: int
    tiles_voxelised: int
    dem_bytes_read: int


class SearchInfo(TypedDict, total=False):
    """How the search went: expansions and time (ms)."""

    neighborhood: str
    main_axis: str | None
    expanded: int
    elapsed_ms: float
    heap_peak: int
    corridor: Corridor
    legs_ms: float


class SavingsPct(TypedDict, total=False):
    """Savings against the classic A*, in percent."""

    length: float | None
    energy: float | None
    time: float | None


class Classic(TypedDict, total=False):
    """The classic A* on the same request, and the savings against it."""

    metrics: Metrics
    savings_pct: SavingsPct


class Plan(TypedDict, total=False):
    """``POST /v1/plans`` and ``GET /v1/plans/{id}``."""

    plan_id: str
    terrain_id: str | None
    region_id: str
    objective: str
    path: str
    start: PointOut
    goal: PointOut
    metrics: Metrics
    waypoints: list[Waypoint]
    search: SearchInfo
    classic: Classic | None
    legs: list[dict[str, Any]]
    lattice: dict[str, Any]
    battery: dict[str, Any] | None
    airspeeds: list[dict[str, Any]] | None
    aircraft: dict[str, Any]
    #: The wind planned in, as a request's ``wind`` (samples as ``vector_mps``); None for calm.
    wind: WindSeries | None


class TelemetrySample(TypedDict):
    """One telemetry sample for ``POST /v1/wind/estimate`` (m/s, rad, s)."""

    t_s: float
    gps_velocity_ned_mps: list[float]
    body_velocity_mps: list[float]
    attitude_rad: list[float]


class WindEstimateSample(TypedDict, total=False):
    """A sample's wind, in NED and in the planning frame (m/s)."""

    t_s: float
    wind_ned_mps: list[float]
    wind_mps: list[float]


class WindEstimate(TypedDict, total=False):
    """``POST /v1/wind/estimate``: per-sample wind and, with ``bin_s``, a series."""

    samples: list[WindEstimateSample]
    series: WindSeries | None


class Health(TypedDict, total=False):
    """``GET /healthz``: liveness, ``{"status": "ok"}``."""

    status: str


# -- many transits (docs/fleet.md) ------------------------------------------------------------------
JobState = Literal["queued", "running", "done", "failed", "cancelled"]
MatrixMethod = Literal["one_to_many", "pairwise"]


class BatchResult(Plan, total=False):
    """One slot of a batch's ``results``: ``id`` and ``ok``, then a plan (``ok: True``; with
    ``detail: "summary"`` only ``plan_id``, ``metrics``, ``search``) or a problem's fields
    (``ok: False``: ``type``, ``title``, ``status``, ``code``, ``detail``, maybe ``errors``)."""

    id: str
    ok: bool
    # a problem
    type: str
    title: str
    status: int
    code: str
    detail: str
    errors: list[dict[str, object]]


class BatchResults(TypedDict, total=False):
    """``POST /v1/plans/batch`` (200): the results in the items' order."""

    terrain_id: str
    count: int
    succeeded: int
    failed: int
    results: list[BatchResult]


class Unreachable(TypedDict, total=False):
    """A matrix pair without a result: indices into sources/destinations, and the plan's code."""

    source: int
    destination: int
    code: str
    detail: str


class Matrix(TypedDict, total=False):
    """``POST /v1/matrix`` (200): rows are sources, columns destinations; ``None`` where no result
    (s, J, m)."""

    terrain_id: str
    method: str
    accuracy: str
    searches: int
    sources: list[PointOut | None]
    destinations: list[PointOut | None]
    flight_time_s: list[list[float | None]]
    distance_energy_j: list[list[float | None]]
    length_m: list[list[float | None]]
    #: ``accuracy: bounded`` only: a proven lower bound of each pair's least flight time (s).
    flight_time_lower_s: list[list[float | None]]
    #: What the cells measure: ``waypoints`` (the lattice path) or ``legs`` (the straight legs).
    path: str
    #: With an aircraft's energy model only: each pair's energy (Wh).
    energy_wh: list[list[float | None]]
    #: With several airspeeds only: the airspeed each pair is planned at, its best (m/s).
    airspeed_mps: list[list[float | None]]
    unreachable: list[Unreachable]
    expanded: int
    elapsed_ms: float


class JobProgress(TypedDict):
    """Items of a batch, or pairs of a matrix, done so far of ``total``."""

    done: int
    total: int


class Job(TypedDict, total=False):
    """``202`` of an async batch or matrix, and ``GET``/``DELETE /v1/jobs/{id}``.  ``result`` is
    the synchronous call's body once ``state`` is ``done``; ``error`` a problem when ``failed``."""

    job_id: str
    kind: str
    state: str
    progress: JobProgress
    created_at: str
    updated_at: str
    result: BatchResults | Matrix | None
    error: dict[str, object] | None
