"""Planning: the paper's improved A*, a time-optimal, a least-energy and a shortest-track A*.

:func:`plan` validates a request against the terrain, builds the move and
wind tables, runs the compiled kernel and measures the path it returns.  The
metrics are recomputed from the final path (:func:`path_metrics`), never taken
from the search's own sums.
"""

from __future__ import annotations

import functools
import itertools
import math
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from core import kernel
from core.errors import GoalBlocked, InvalidRequest, NoPath, PlanningError, SearchLimit, StartBlocked
from core.flight import (
    FLIGHT_MODELS,
    NO_STEP_VOXELS,
    WIND_TRIANGLE,
    departure_winds,
    fly_field_path,
    relaxed_speed_table,
    speed_table,
    track_sums,
    wind_cost_table,
)
from core.legs import (
    LEG_DISTANCE,
    LEG_ENERGY,
    LEG_TIME,
    LEG_WEIGHTED,
    LegModel,
    fly_legs,
    leg_substeps,
    path_objective,
    path_turns,
    ray_merge,
    shorten,
    visibility_table,
)
from core.movecount import START_DUAL_MIN_STEPS, start_dual
from core.neighborhoods import NEIGHBORHOODS, Moves, build_moves
from core.power import (
    NO_CURVE,
    PROFILES,
    BatteryCheck,
    PowerCurve,
    battery_check,
    least_power_w,
    path_field_energy_j,
    power_table,
)
from core.terrain import Terrain, VoxelParams, voxel_centre_m
from core.wind import WindSeries
from core.windfield import (
    LAW_NONE,
    NO_FIELD,
    FieldArrays,
    field_bounds,
    free_voxels,
    path_scales,
    stored_scales,
)

Objective = Literal["weighted", "time", "distance", "energy"]
OBJECTIVES = ("weighted", "time", "distance", "energy")
HEURISTICS = ("paper", "admissible")
WIND_COSTS = ("paper", "energy_scaled")

Index = tuple[int, int, int]
#: The heuristic family of the time and distance objectives (:func:`prepare_search`).
Bound = Literal["lattice", "free_space"]


#: Physical bounds of an aircraft's figures.  Far beyond any spraying UAV, and small enough that no
#: product of them with a terrain's lengths and times can overflow a float: a plan's figures stay finite.
AIRSPEED_RANGE_MPS = (1.0, 100.0)  # below 1 m/s, steps near MIN_GROUND_SPEED_MPS are infeasible
MAX_ENERGY_PER_M_J = 1e6
MAX_POWER_W = 1e6
MAX_MASS_KG = 1e4
MAX_VERTICAL_MPS = 100.0
MAX_BATTERY_WH = 1e7
#: At most this many airspeeds in one request's choice (each is a plan).
MAX_AIRSPEED_CHOICES = 32


@dataclass(frozen=True)
class Aircraft:
    """The UAV.

    ``airspeed_mps`` in m/s; Eq. 7's ``r1``/``r2`` in J/m; ``power_w`` (W) turns flight time into
    energy (Eq. 16), if given.  ``mass_kg`` (with payload) and the level-flight ``power`` curve give
    the energy in Wh (model.md "Energy and battery"); ``max_climb_mps`` and ``max_descent_mps``
    slow steps that would climb or sink faster (m/s; none: no limit); ``battery_wh`` and
    ``reserve_pct`` say whether the transit fits.  ``airspeed_choices_mps``, if not empty, are
    airspeeds to plan at, the best by ``airspeed_select`` returned; ``default_airspeed_mps`` is the
    speed the autopilot flies unless told (the exports add a speed change where the plan's differs).
    """

    airspeed_mps: float = 6.0
    r1_j_per_m: float = 106.0
    r2_j_per_m: float = 340.0
    power_w: float | None = None
    mass_kg: float | None = None
    power: PowerCurve | None = None
    max_climb_mps: float | None = None
    max_descent_mps: float | None = None
    battery_wh: float | None = None
    reserve_pct: float = 20.0
    airspeed_choices_mps: tuple[float, ...] = ()
    airspeed_select: Literal["energy", "time"] = "energy"
    default_airspeed_mps: float | None = None

    @property
    def limits_mps(self) -> tuple[float, float]:
        """``(max climb, max descent)`` in m/s, ``inf`` where there is no limit."""
        climb = math.inf if self.max_climb_mps is None else self.max_climb_mps
        descent = math.inf if self.max_descent_mps is None else self.max_descent_mps
        return climb, descent

    @property
    def has_energy_model(self) -> bool:
        """Whether the energy in Wh can be computed: a mass and a power curve are given."""
        return self.mass_kg is not None and self.power is not None

    @classmethod
    def of_profile(cls, name: str) -> Aircraft:
        """The named aircraft of :data:`core.power.PROFILES` at its cruise airspeed: its mass with
        payload (kg), power curve and climb and descent limits (m/s); the rest the defaults."""
        profile = PROFILES[name]
        return cls(
            airspeed_mps=profile.airspeed_mps,
            mass_kg=profile.mass_kg,
            power=profile.power,
            max_climb_mps=profile.max_climb_mps,
            max_descent_mps=profile.max_descent_mps,
        )


@dataclass(frozen=True)
class PlanOptions:
    """How to plan.  The defaults are the paper's classic A* (model.md)."""

    objective: Objective = "weighted"
    lambda1: float = 1.0
    lambda2: float = 0.0
    heuristic: Literal["paper", "admissible"] = "paper"
    wind_cost: Literal["paper", "energy_scaled"] = "paper"
    neighborhood: Literal["forward17", "full26"] = "forward17"
    flight_model: Literal["wind_triangle", "paper"] = "wind_triangle"
    aircraft: Aircraft = field(default_factory=Aircraft)
    #: Expansion budget; ``None`` means the number of voxels (a search can never need more).
    max_expansions: int | None = None
    #: Wall-clock budget of the search in seconds; ``None`` means none.
    deadline_s: float | None = None

    def validate(self) -> None:
        """Raise :class:`InvalidRequest` for options out of their range."""
        choices = {
            "objective": OBJECTIVES,
            "heuristic": HEURISTICS,
            "wind_cost": WIND_COSTS,
            "neighborhood": NEIGHBORHOODS,
            "flight_model": tuple(FLIGHT_MODELS),
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise InvalidRequest(
                    f"{name} must be one of {allowed}, got {getattr(self, name)!r}", field=name
                )
        for name in ("lambda1", "lambda2"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise InvalidRequest(f"{name} must be within [0, 1], got {v!r}", field=name)
        if abs(self.lambda1 + self.lambda2 - 1.0) > 1e-6:
            raise InvalidRequest(
                f"lambda1 + lambda2 must be 1 (got {self.lambda1} + {self.lambda2})", field="weights"
            )
        a = self.aircraft
        low, high = AIRSPEED_RANGE_MPS
        if not (math.isfinite(a.airspeed_mps) and low <= a.airspeed_mps <= high):
            raise InvalidRequest(
                f"airspeed_mps must be within [{low:g}, {high:g}] m/s, got {a.airspeed_mps!r}",
                field="airspeed_mps",
            )
        for name in ("r1_j_per_m", "r2_j_per_m"):
            if not (math.isfinite(getattr(a, name)) and 0 <= getattr(a, name) <= MAX_ENERGY_PER_M_J):
                raise InvalidRequest(f"{name} must be within [0, {MAX_ENERGY_PER_M_J:g}] J/m", field=name)
        if a.power_w is not None and not (math.isfinite(a.power_w) and 0 <= a.power_w <= MAX_POWER_W):
            raise InvalidRequest(f"power_w must be within [0, {MAX_POWER_W:g}] W", field="power_w")
        _validate_flight_figures(a)
        if self.objective == "energy" and not a.has_energy_model:
            raise InvalidRequest(
                "objective energy needs the aircraft's energy model: a mass_kg and a power curve "
                "(rotor, power_curve or a profile)",
                field="objective",
            )
        if self.max_expansions is not None and self.max_expansions < 0:
            raise InvalidRequest("max_expansions must be >= 0", field="max_expansions")
        if self.deadline_s is not None and not (self.deadline_s > 0):
            raise InvalidRequest("deadline_s must be > 0", field="deadline_s")


CLASSIC = PlanOptions()


def _validate_flight_figures(a: Aircraft) -> None:
    """Raise :class:`InvalidRequest` for an aircraft's mass, power curve, limits, battery or airspeed
    choices out of range."""
    bounds = {
        "mass_kg": (a.mass_kg, 0.0, MAX_MASS_KG),
        "max_climb_mps": (a.max_climb_mps, 0.0, MAX_VERTICAL_MPS),
        "max_descent_mps": (a.max_descent_mps, 0.0, MAX_VERTICAL_MPS),
        "battery_wh": (a.battery_wh, -1.0, MAX_BATTERY_WH),
    }
    for name, (value, low, high) in bounds.items():
        if value is not None and not (math.isfinite(value) and low < value <= high):
            raise InvalidRequest(
                f"{name} must be within ({max(low, 0):g}, {high:g}], got {value!r}", field=name
            )
    if not (math.isfinite(a.reserve_pct) and 0.0 <= a.reserve_pct < 100.0):
        raise InvalidRequest(
            f"reserve_pct must be within [0, 100), got {a.reserve_pct!r}", field="reserve_pct"
        )
    if a.airspeed_select not in ("energy", "time"):
        raise InvalidRequest("airspeed_select must be energy or time", field="airspeed_select")
    if len(a.airspeed_choices_mps) > MAX_AIRSPEED_CHOICES:
        raise InvalidRequest(
            f"at most {MAX_AIRSPEED_CHOICES} airspeeds to choose from, got {len(a.airspeed_choices_mps)}",
            field="airspeed_mps",
        )
    low, high = AIRSPEED_RANGE_MPS
    for v in a.airspeed_choices_mps:
        if not (math.isfinite(v) and low <= v <= high):
            raise InvalidRequest(
                f"airspeed_mps must be within [{low:g}, {high:g}] m/s, got {v!r}", field="airspeed_mps"
            )
    if a.power is not None:
        a.power.validate()
        for v in a.airspeed_choices_mps or (a.airspeed_mps,):
            if not a.power.covers(v):
                raise InvalidRequest(
                    f"the power table covers {a.power.table[0][0]:g}-{a.power.table[-1][0]:g} m/s, "
                    f"not the airspeed {v:g} m/s",
                    field="power",
                )


@dataclass(frozen=True)
class PathMetrics:
    """model.md's path metrics, all from the final path."""

    length_m: float
    flight_time_s: float
    distance_energy_j: float
    wind_cost: float
    energy_j: float | None
    climb_m: float
    descent_m: float
    #: P(Va) x time plus m g x climb, Wh (model.md "Energy and battery"); none without a mass and power curve.
    energy_wh: float | None = None


@dataclass(frozen=True)
class Waypoint:
    """A point of the path.  ``t_s`` is the predicted arrival time;
    ``ground_speed_mps`` and ``wind_mps`` hold at departure on the leg that
    leaves it (``ground_speed_mps`` is None at the goal)."""

    index: Index
    position_m: tuple[float, float, float]
    t_s: float
    ground_speed_mps: float | None
    wind_mps: tuple[float, float, float]
    #: Energy used on arrival, Wh (none without an energy model).
    energy_wh: float | None = None


@dataclass(frozen=True)
class SearchStats:
    """How the search went: its neighbourhood, main axis, expansions and time."""

    neighborhood: str
    main_axis: str | None
    expanded: int
    elapsed_ms: float
    heap_peak: int


@dataclass(frozen=True)
class ClassicComparison:
    """The classic A* on the same request, and the savings against it in %
    (``100 * (classic - improved) / classic``, the paper's Tables 2-4)."""

    metrics: PathMetrics
    savings_pct: dict[str, float | None]


@dataclass(frozen=True)
class Plan:
    """A planned transit."""

    objective: str
    options: PlanOptions
    start: Index
    goal: Index
    voxels: np.ndarray  # (n, 3) int64 voxel indices, start to goal
    arrival_s: np.ndarray  # (n,) arrival time at each voxel
    waypoints: list[Waypoint]
    metrics: PathMetrics
    search: SearchStats
    classic: ClassicComparison | None = None
    #: The straight legs flown instead of the lattice path (model.md "Straight legs").
    legs: Legs | None = None
    #: Whether the lattice path fits the battery (with ``aircraft.battery_wh`` and an energy model).
    battery: BatteryCheck | None = None
    #: The plans at each airspeed of ``aircraft.airspeed_choices_mps``, this one among them.
    airspeeds: list[AirspeedRow] | None = None


@dataclass(frozen=True)
class Legs:
    """A plan's straight legs (model.md "Straight legs").

    ``points`` are the legs' ends (``(m, 3)`` voxel indices, start to goal) and ``arrival_s`` the
    predicted arrival at each; ``leg_energy_wh`` each leg's energy (none without an energy model).
    ``metrics`` are measured on the legs; ``lattice_turning_points`` counts the lattice path's
    waypoints, ``elapsed_ms`` the time the legs took, of which ``searched_ms`` the time objective's
    search whose legs an energy plan's compete with (:func:`least_energy_legs`).
    """

    points: np.ndarray
    arrival_s: np.ndarray
    waypoints: list[Waypoint]
    metrics: PathMetrics
    leg_energy_wh: np.ndarray | None
    battery: BatteryCheck | None
    lattice_turning_points: int
    elapsed_ms: float
    searched_ms: float = 0.0


@dataclass(frozen=True)
class AirspeedRow:
    """One airspeed of a choice: its plan's metrics (of the legs when there are legs), or the
    problem code that ruled it out (``no_path``, ``search_limit``)."""

    airspeed_mps: float
    metrics: PathMetrics | None
    problem: str | None = None


def checked_endpoint(terrain: Terrain, index: Index, what: str) -> Index:
    """``index`` if it is a free voxel of ``terrain``; else OutOfBounds, or StartBlocked /
    GoalBlocked (``what`` is "start" or "goal") with the reason."""
    index = terrain.check_index(index, what)
    if not terrain.is_free(index):
        error = StartBlocked if what == "start" else GoalBlocked
        raise error(terrain.blocking_reason(index), index=list(index))
    return index


def path_metrics(
    terrain: Terrain, voxels: np.ndarray, wind: WindSeries, aircraft: Aircraft, flight_model: str
) -> tuple[PathMetrics, np.ndarray]:
    """Measure a voxel path of ``terrain`` (model.md "Flight time and metrics"); see :func:`measure_path`."""
    return measure_path(terrain.params, voxels, wind, aircraft, flight_model, heights_m=terrain.heights_m)


def point_scales(
    params: VoxelParams, voxels: np.ndarray, wind: WindSeries, heights_m: np.ndarray | None
) -> np.ndarray:
    """The factor a step leaving each of ``voxels`` (``(n, 3)``) feels its wind with: the height
    profile's scale at that voxel (model.md "Wind"; ``heights_m`` the terrain's ``(ny, nx)``
    ground heights in m, in the frame of ``voxels``), or 1 for a wind without a profile."""
    law, parameter, ref = wind.profile_code
    if law == LAW_NONE:
        return np.ones(len(voxels))
    if heights_m is None:
        raise InvalidRequest("a wind with a height profile needs the terrain's heights", field="wind")
    return path_scales(
        law,
        parameter,
        ref,
        np.ascontiguousarray(heights_m, dtype=np.float64),
        params.dz_m,
        np.ascontiguousarray(np.asarray(voxels, dtype=np.int64).reshape(-1, 3)),
    )


def measure_path(
    params: VoxelParams,
    voxels: np.ndarray,
    wind: WindSeries,
    aircraft: Aircraft,
    flight_model: str,
    *,
    heights_m: np.ndarray | None = None,
) -> tuple[PathMetrics, np.ndarray]:
    """Measure a voxel path (model.md "Flight time and metrics").

    Returns the metrics and the arrival time (s) at every voxel.  Eq. 7's
    energy, Eq. 8's wind cost (wind at each step's start time) and the step
    times integrated exactly across wind changes (Eqs. 13, 15), each step in
    the wind of the voxel it leaves.  A wind without a height profile needs no
    ``heights_m`` (the terrain's ground, m), and a path then measures alike in
    any frame of voxel indices.
    """
    metrics, arrival, _ = _measured(params, voxels, wind, aircraft, flight_model, heights_m)
    return metrics, arrival


def _measured(
    params: VoxelParams,
    voxels: np.ndarray,
    wind: WindSeries,
    aircraft: Aircraft,
    flight_model: str,
    heights_m: np.ndarray | None,
) -> tuple[PathMetrics, np.ndarray, np.ndarray | None]:
    """:func:`measure_path`, and each step's energy (J; none without an energy model)."""
    p = params
    deltas_m = np.diff(voxels, axis=0) * np.array([p.cell_m, p.cell_m, p.dz_m])
    return _measure_steps(
        np.ascontiguousarray(deltas_m, dtype=np.float64),
        np.ascontiguousarray(point_scales(p, voxels, wind, heights_m)[:-1]),
        wind,
        aircraft,
        flight_model,
        wind.field_arrays(heights_m, p.dz_m),
        np.ascontiguousarray(np.asarray(voxels, dtype=np.int64).reshape(-1, 3)[:-1]),
    )


def _measure_steps(
    deltas_m: np.ndarray,
    scales: np.ndarray,
    wind: WindSeries,
    aircraft: Aircraft,
    flight_model: str,
    field_arrays: FieldArrays = NO_FIELD,
    step_voxels: np.ndarray = NO_STEP_VOXELS,
) -> tuple[PathMetrics, np.ndarray, np.ndarray | None]:
    """:func:`_measured` of straight steps ``deltas_m`` (``(n, 3)`` m), step ``n`` feeling the
    wind times ``scales[n]``, or in a gridded field the field's wind at ``step_voxels[n]``."""
    seg_start, seg_wind = wind.segments()
    arrival, wind_cost = fly_field_path(
        seg_start,
        seg_wind,
        deltas_m,
        scales,
        aircraft.airspeed_mps,
        FLIGHT_MODELS[flight_model],
        *aircraft.limits_mps,
        field_arrays,
        step_voxels,
    )
    step_j = step_energies_j(
        deltas_m, arrival, wind, aircraft, flight_model, scales, field_arrays, step_voxels
    )
    metrics = _path_metrics(deltas_m, track_sums(deltas_m), arrival, wind_cost, step_j, aircraft)
    return metrics, arrival, step_j


def _path_metrics(
    deltas_m: np.ndarray,
    sums: tuple[float, float, float, float],
    arrival: np.ndarray,
    wind_cost: float,
    step_j: np.ndarray | None,
    aircraft: Aircraft,
) -> PathMetrics:
    """The :class:`PathMetrics` of the steps ``deltas_m`` (``(n, 3)`` m) and their
    :func:`core.flight.track_sums` ``sums`` (m), flown with the arrival times ``arrival`` (s) at
    the Eq. 8 wind cost ``wind_cost``, each step drawing ``step_j`` (J; none without an energy
    model)."""
    flight_time = float(arrival[-1])
    return PathMetrics(
        flight_time_s=flight_time,
        wind_cost=float(wind_cost),
        energy_j=None if aircraft.power_w is None else aircraft.power_w * flight_time,
        energy_wh=_energy_wh(step_j),
        **_track(deltas_m, sums, aircraft),
    )


def _track(
    deltas_m: np.ndarray, sums: tuple[float, float, float, float], aircraft: Aircraft
) -> dict[str, float]:
    """The :class:`PathMetrics` fields of the steps ``deltas_m`` (``(n, 3)`` m) that their geometry
    alone gives, from their :func:`core.flight.track_sums` ``sums`` (m): track length, Eq. 7's
    distance energy, climb and descent."""
    horizontal, vertical, climb, descent = sums
    return {
        # summed as numpy sums (pairwise), not in path order: the paper's terrains are calibrated
        # by comparing tracks that tie to the last bit (core.scenarios.calibrate_terrain)
        "length_m": float(np.sqrt((deltas_m**2).sum(axis=1)).sum()),
        "distance_energy_j": aircraft.r1_j_per_m * horizontal + aircraft.r2_j_per_m * vertical,
        "climb_m": climb,
        "descent_m": descent,
    }


def step_energies_j(
    deltas_m: np.ndarray,
    arrival_s: np.ndarray,
    wind: WindSeries,
    aircraft: Aircraft,
    flight_model: str,
    scales: np.ndarray | None = None,
    field_arrays: FieldArrays = NO_FIELD,
    step_voxels: np.ndarray = NO_STEP_VOXELS,
) -> np.ndarray | None:
    """Each straight step's energy in J (model.md "Energy and battery"): the power at the airspeed
    flown times the step's time, plus ``m g`` times its climb; none without an energy model.

    ``deltas_m`` are the steps (``(n, 3)`` m) and ``arrival_s`` the arrival times at the path's
    points (s), from :func:`measure_path`; ``scales`` the factor each step feels the wind with
    (:func:`point_scales`; none: 1), or in a gridded field the voxel each step leaves.
    """
    if aircraft.mass_kg is None or aircraft.power is None:
        return None
    seg_start, seg_wind = wind.segments()
    kind, rotary, table_v, table_w = aircraft.power.arrays()
    return path_field_energy_j(
        seg_start,
        seg_wind,
        np.ascontiguousarray(deltas_m, dtype=np.float64),
        np.ascontiguousarray(arrival_s, dtype=np.float64),
        aircraft.airspeed_mps,
        FLIGHT_MODELS[flight_model],
        *aircraft.limits_mps,
        kind,
        rotary,
        table_v,
        table_w,
        aircraft.mass_kg,
        np.ones(len(deltas_m)) if scales is None else np.ascontiguousarray(scales, dtype=np.float64),
        field_arrays,
        step_voxels,
    )


def _energy_wh(step_j: np.ndarray | None) -> float | None:
    return None if step_j is None else float(step_j.sum()) / 3600.0


def turning_points(voxels: np.ndarray) -> np.ndarray:
    """Indices into ``voxels`` of the start, the goal, and every voxel where the
    step direction changes."""
    return path_turns(np.ascontiguousarray(np.asarray(voxels, dtype=np.int64).reshape(-1, 3)))


def _waypoints(
    params: VoxelParams,
    voxels: np.ndarray,
    arrival: np.ndarray,
    keep: np.ndarray,
    wind: WindSeries,
    aircraft: Aircraft,
    flight_model: str,
    energy_used_j: np.ndarray | None = None,
    heights_m: np.ndarray | None = None,
) -> list[Waypoint]:
    """The waypoints at ``voxels[keep]``; ``energy_used_j``, if given, is the energy used on arrival
    at every voxel (J).  A waypoint's wind is the one its voxel feels (``heights_m``: the terrain's
    ground, for a wind with a height profile)."""
    seg_start, seg_wind = wind.segments()
    points = np.ascontiguousarray(np.asarray(voxels, dtype=np.int64).reshape(-1, 3))
    keep = np.ascontiguousarray(keep, dtype=np.int64)
    winds, speeds = departure_winds(
        seg_start,
        seg_wind,
        points,
        keep,
        np.ascontiguousarray(arrival, dtype=np.float64),
        np.ascontiguousarray(point_scales(params, points, wind, heights_m), dtype=np.float64),
        wind.field_arrays(heights_m, params.dz_m),
        params.cell_m,
        params.dz_m,
        aircraft.airspeed_mps,
        FLIGHT_MODELS[flight_model],
        *aircraft.limits_mps,
    )
    return _waypoint_list(
        params,
        points[keep],
        arrival[keep],
        speeds,
        winds,
        None if energy_used_j is None else energy_used_j[keep],
    )


def _waypoint_list(
    params: VoxelParams,
    points: np.ndarray,
    arrival: np.ndarray,
    speeds: np.ndarray,
    winds: np.ndarray,
    energy_used_j: np.ndarray | None,
) -> list[Waypoint]:
    """The waypoints at the voxels ``points`` (``(n, 3)``), reached at ``arrival`` (s), left at the
    ground ``speeds`` (m/s; NaN at the goal) in the ``winds`` (``(n, 3)`` m/s), with the energy
    used on arrival ``energy_used_j`` (J; none without an energy model)."""
    used_wh = None if energy_used_j is None else (energy_used_j / 3600.0).tolist()
    out = []
    for n, ((i, j, k), t, speed, (wx, wy, wz)) in enumerate(
        zip(points.tolist(), arrival.tolist(), speeds.tolist(), winds.tolist(), strict=True)
    ):
        index = (i, j, k)
        out.append(
            Waypoint(
                index=index,
                position_m=voxel_centre_m(params, index),
                t_s=t,
                ground_speed_mps=None if speed != speed else speed,  # NaN: the goal
                wind_mps=(wx, wy, wz),
                energy_wh=None if used_wh is None else used_wh[n],
            )
        )
    return out


def _heuristic_setup(
    options: PlanOptions,
    fastest_segment_mps: float,
    bound: Bound,
    scale_range: tuple[float, float] = (1.0, 1.0),
    bounds: tuple[np.ndarray, float, float] | None = None,
) -> tuple[int, int, float, float, float, bool]:
    """(kind, free-space floor, weighted scale, straight-line speed, Zermelo airspeed, strong wind)
    for the kernel; a lattice time bound still needs its tables (:func:`lattice_time_tables`).

    ``fastest_segment_mps`` is the largest speed of the wind's segments (m/s,
    :attr:`core.wind.WindSeries.fastest_segment_mps`);
    ``scale_range`` is the least and the largest factor any free voxel feels the wind with (a
    height profile's, model.md "The time heuristic in a wind that varies with height"); the
    Zermelo bound is then that of the wind times the range's middle, flown at the airspeed plus
    the most the wind can differ from it (the kernel's ``heuristic_wind``).  ``bounds``, for a
    gridded field, are :func:`core.windfield.field_bounds`: the heuristic's wind per segment, the
    most any voxel's wind differs from it and the field's largest speed (m/s).  In either, the
    lattice time bound takes the same relaxation, per move and segment (:func:`_lattice_speeds`),
    with that Zermelo bound as its free-space floor.
    """
    va = options.aircraft.airspeed_mps
    low, high = scale_range
    max_wind = fastest_segment_mps * high
    if bounds is not None:
        max_wind = bounds[2]
    straight_speed = va + max_wind  # no step is ever faster (either flight model)
    if options.objective == "weighted":
        if options.heuristic == "paper":  # Eq. 9 as printed
            return kernel.H_WEIGHTED, kernel.H_WEIGHTED, 1.0, straight_speed, va, False
        # model.md "The lattice weighted bound": with the paper's wind cost it is within a few % of
        # lambda1 x Eq. 9 and saves fewer expansions than its dual vertices cost a push.
        tight = bound == "lattice" and options.wind_cost == "energy_scaled"
        kind = kernel.H_LATTICE_WEIGHTED if tight else kernel.H_WEIGHTED
        return kind, kernel.H_WEIGHTED, options.lambda1, straight_speed, va, False
    if options.objective == "distance":
        kind = kernel.H_LATTICE if bound == "lattice" else kernel.H_EUCLIDEAN
        return kind, kind, 1.0, straight_speed, va, False
    # The time objective's bounds, and the energy objective's, which scales them (kernel._cost_to_go).
    # In a wind that varies the lattice bound's speeds are the relaxed aircraft's (_lattice_speeds).
    lattice = kernel.H_LATTICE_TIME if bound == "lattice" else None
    if options.flight_model != "wind_triangle":
        return lattice or kernel.H_EUCLIDEAN_TIME, kernel.H_EUCLIDEAN_TIME, 1.0, straight_speed, va, False
    # A voxel's wind c*W with c in [low, high] is the middle wind plus at most half the range's spread.
    relaxed_va = va + fastest_segment_mps * (high - low) / 2.0
    middle_wind = fastest_segment_mps * (low + high) / 2.0
    if bounds is not None:  # each voxel's wind lies within bounds[1] of the heuristic's wind
        relaxed_va = va + bounds[1]
        middle_wind = float(np.max(np.linalg.norm(bounds[0], axis=1)))
    # model.md: where some |W| >= Va the UAV cannot hold station and t + h may
    # fall as t grows; a slightly faster notional aircraft restores consistency.
    strong = middle_wind >= relaxed_va
    zermelo_va = 1.000001 * middle_wind if strong else relaxed_va
    return lattice or kernel.H_ZERMELO, kernel.H_ZERMELO, 1.0, straight_speed, zermelo_va, strong


def _lattice_speeds(
    options: PlanOptions,
    moves: Moves,
    speeds: np.ndarray,
    seg_wind: np.ndarray,
    h_wind: np.ndarray,
    scale_range: tuple[float, float],
    bounds: tuple[np.ndarray, float, float] | None,
) -> np.ndarray:
    """The ground speeds (m/s) per (move, wind segment) the lattice time bound takes: the search's
    own ``speeds`` in one wind everywhere, and in a wind that varies, speeds no voxel's step beats
    (model.md "The lattice time bound in a wind that varies").

    Every voxel's wind in segment ``s`` lies within ``r_s`` of the heuristic's wind ``h_wind[s]``:
    ``r_s = |W_s| (c_hi - c_lo) / 2`` under a height profile of scales ``scale_range``, ``bounds[1]``
    (the boxes' largest half-diagonal, :func:`core.windfield.field_bounds`) in a gridded field.
    """
    if bounds is None and scale_range[0] == scale_range[1] == 1.0:
        return speeds
    if bounds is not None:
        radius = np.full(len(h_wind), bounds[1])
    else:
        radius = np.linalg.norm(seg_wind, axis=1) * (scale_range[1] - scale_range[0]) / 2.0
    a = options.aircraft
    return relaxed_speed_table(
        h_wind, radius, moves.unit, a.airspeed_mps, FLIGHT_MODELS[options.flight_model], *a.limits_mps
    )


def lattice_duals(delta_m: np.ndarray, step_s: np.ndarray) -> np.ndarray:
    """The vertices of the dual of the move-count LP in one constant wind (model.md "The lattice
    time bound").

    The least time of a lattice path in free space over an offset ``R`` (m), with ``n_q >= 0`` moves
    of each kind, is ``min sum n_q step_s[q]`` subject to ``sum n_q delta_m[q] = R``; by LP duality it
    is ``max y.R`` over the ``y`` with ``y.delta_m[q] <= step_s[q]`` for every move, attained at a
    vertex of that polyhedron.  Each vertex solves three of the constraints with equality; all triples
    are tried and the feasible solutions kept.

    Parameters
    ----------
    delta_m:
        ``(nmoves, 3)`` the moves' offsets in metres.
    step_s:
        ``(nmoves,)`` each move's step time in seconds (``inf``: infeasible, left out).

    Returns
    -------
    numpy.ndarray
        ``(V, 3)`` vertices in s/m, each scaled, where rounding put it outside, back onto the
        polyhedron (so that ``y.delta_m[q] <= step_s[q]`` holds in floating point too); ``(0, 3)``
        when the feasible moves do not span space.
    """
    feasible = np.isfinite(step_s)
    d = np.asarray(delta_m, dtype=np.float64)[feasible]
    tau = np.asarray(step_s, dtype=np.float64)[feasible]
    if len(d) < 3 or np.linalg.matrix_rank(d) < 3:
        return np.zeros((0, 3))
    triples = np.array(list(itertools.combinations(range(len(d)), 3)))
    a = d[triples]
    det = np.linalg.det(a)
    regular = np.abs(det) > 1e-9 * np.abs(a).max() ** 3
    y = np.linalg.solve(a[regular], tau[triples[regular]][..., None])[..., 0]
    ratio = (y @ d.T) / tau  # per vertex and move: the share of the move's time its gain takes
    worst = ratio.max(axis=1)
    y = _onto_polyhedron(y[worst <= 1.0 + 1e-9], d, tau)
    if len(y) == 0:
        return np.zeros((0, 3))
    _, first = np.unique(np.round(y / np.abs(y).max(), 9), axis=0, return_index=True)
    return np.ascontiguousarray(y[np.sort(first)])


def _onto_polyhedron(y: np.ndarray, d: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """The rows of ``y`` (``(V, 3)`` s/m, each within rounding of ``{y: y·d_q <= τ_q}``), scaled
    onto that polyhedron in floating point; a row rounding still leaves out is dropped."""
    worst = ((y @ d.T) / tau).max(axis=1)
    y = y / np.maximum(worst, 1.0)[:, None]
    # Rounding may leave a constraint over by a few ulps: scaling y down lowers every positive
    # y.d (the only ones that can exceed a step time).  A row still over after that is dropped:
    # fewer rows give a lower bound, never a wrong one.
    for _ in range(8):
        over = ((y @ d.T) > tau).any(axis=1)
        if not over.any():
            break
        y[over] *= 1.0 - 1e-15
    return y[~((y @ d.T) > tau).any(axis=1)]


def lattice_time_tables(
    delta_m: np.ndarray,
    length_m: np.ndarray,
    seg_start: np.ndarray,
    speeds: np.ndarray,
    offset_m: np.ndarray | None = None,
) -> kernel.LatticeBound | None:
    """The kernel's tables of the lattice time bound (model.md "The lattice time bound"), or None
    where it does not apply: the last segment's feasible moves do not span space, or some earlier
    segment has no feasible move.

    ``delta_m`` ``(nmoves, 3)`` m and ``length_m`` are the moves, ``seg_start`` the wind segments'
    start times (s) and ``speeds`` ``(nmoves, nseg)`` the ground speeds (m/s, 0 = infeasible).
    Given the search's ``offset_m`` (goal minus start, m), the rows are the last segment's dual
    vertices and the dual of the least time from the start across the changes
    (:func:`core.movecount.start_dual`, model.md "From the start").
    """
    with np.errstate(divide="ignore"):
        step_s = np.where(speeds > 0.0, length_m[:, None] / np.where(speeds > 0.0, speeds, 1.0), np.inf)
    duals = _cached_duals(np.ascontiguousarray(delta_m).tobytes(), step_s[:, -1].tobytes())
    if len(duals) == 0:
        return None
    if offset_m is not None and len(seg_start) > 1 and np.isfinite(step_s[:, :-1]).any(axis=0).all():
        start = start_dual(delta_m, step_s, seg_start, offset_m)
        if start is not None:
            last = np.isfinite(step_s[:, -1])
            inside = _onto_polyhedron(start[None, :], delta_m[last], step_s[last, -1])
            duals = np.ascontiguousarray(np.vstack([duals, inside]))
    nseg = len(seg_start)
    gain = duals @ np.asarray(delta_m, dtype=np.float64).T  # (V, nmoves) m gained along each dual
    rate = np.zeros((len(duals), nseg))
    for s in range(nseg - 1):
        fly = speeds[:, s] > 0.0
        if not fly.any():
            return None
        # Per second of flight, and never below 0: where every feasible move loses ground along a dual
        # (a wind as strong as the airspeed) a negative rate would make the bound the larger the
        # earlier a voxel is reached, so that t + h fell with the arrival time and A* closed a voxel
        # on a later arrival before the earlier one (model.md "The lattice time bound").
        rate[:, s] = np.maximum((gain[:, fly] / step_s[fly, s]).max(axis=1), 0.0)
    ahead = np.zeros((len(duals), nseg + 1))
    for s in range(nseg - 2, -1, -1):
        ahead[:, s] = ahead[:, s + 1] + (seg_start[s + 1] - seg_start[s]) * rate[:, s]
    return kernel.LatticeBound(duals, rate, ahead)


def lattice_weighted_tables(delta_m: np.ndarray, least_step_cost: np.ndarray) -> kernel.LatticeBound | None:
    """The kernel's table of the lattice weighted bound (model.md "The lattice weighted bound"), or
    None where it does not apply: some move costs (next to) nothing, or the moves do not span space.

    ``delta_m`` ``(nmoves, 3)`` m are the moves and ``least_step_cost`` each move's least Eq. 6 cost,
    ``lambda1 D + lambda2 W1`` in the wind segment where it is cheapest (J, or the objective's unit).
    """
    # A move that costs (next to) nothing, lambda1 = 0 and a move along the wind, leaves no useful
    # bound in its direction, and its LP solves badly conditioned.
    if not (least_step_cost > 1e-9 * least_step_cost.max()).all():
        return None
    duals = _cached_duals(np.ascontiguousarray(delta_m).tobytes(), least_step_cost.tobytes())
    if len(duals) == 0:
        return None
    return kernel.LatticeBound(duals, np.zeros((len(duals), 1)), np.zeros((len(duals), 2)))


@functools.lru_cache(maxsize=256)
def _cached_duals(delta_bytes: bytes, step_bytes: bytes) -> np.ndarray:
    """:func:`lattice_duals`, remembered: a fleet's searches share their moves and wind."""
    delta = np.frombuffer(delta_bytes, dtype=np.float64).reshape(-1, 3)
    return lattice_duals(delta, np.frombuffer(step_bytes, dtype=np.float64))


@dataclass(frozen=True)
class PreparedSearch:
    """A search's tables, ready for the kernel: moves, wind tables, heuristic and budget.

    Built by :func:`prepare_search`; the moves depend on the goal only through
    forward17's main axis, so one prepared search serves every goal on that axis.
    """

    terrain: Terrain
    options: PlanOptions
    moves: Moves
    kernel_moves: kernel.Moves
    wind_tables: kernel.WindTables
    cost: kernel.Cost
    max_expansions: int

    @property
    def objective(self) -> int:
        """The kernel's ``OBJ_*`` of the search."""
        return self.cost.objective

    def labels(self, ws: kernel.Workspace, generation: int) -> kernel.Labels:
        """The workspace's label arrays for this search's objective, with its generation."""
        label, columns = ws.labels(self.objective)
        return kernel.Labels(label, columns, ws.meta, generation)

    def flat(self, index: Index) -> int:
        """The flat voxel index of ``[i, j, k]``."""
        return int(np.ravel_multi_index(index, self.terrain.shape))

    def deadline(self, began: float) -> float:
        """The kernel's deadline (``time.perf_counter`` seconds) for a search begun at ``began``."""
        return math.inf if self.options.deadline_s is None else began + self.options.deadline_s

    def path(self, ws: kernel.Workspace, flat_goal: int) -> np.ndarray:
        """The voxel path ``(n, 3)`` to a goal the last search closed."""
        nx, ny, nz = self.terrain.shape
        d = self.moves.delta
        offsets = d[:, 0] * ny * nz + d[:, 1] * nz + d[:, 2]
        flat_path = kernel.trace_back(ws.grid, ws.meta, offsets, flat_goal)
        return np.stack(np.unravel_index(flat_path, (nx, ny, nz)), axis=1).astype(np.int64)

    def raise_for(self, status: int, expanded: int, infeasible: int, elapsed_ms: float) -> None:
        """Raise the :class:`SearchLimit` or :class:`NoPath` of a kernel status other than FOUND."""
        if status == kernel.EXPANSION_LIMIT:
            raise SearchLimit(
                f"the search used its budget of {self.max_expansions} expansions without reaching the goal",
                "expansions",
                max_expansions=self.max_expansions,
                expanded=int(expanded),
                elapsed_ms=elapsed_ms,
            )
        if status == kernel.DEADLINE:
            raise SearchLimit(
                f"the search ran past its deadline of {self.options.deadline_s:g} s after {expanded} "
                "expansions",
                "deadline",
                deadline_s=self.options.deadline_s,
                expanded=int(expanded),
                elapsed_ms=elapsed_ms,
            )
        if infeasible:
            raise NoPath(
                f"no feasible path: the wind rules out {infeasible} steps it is stronger than "
                f"the {self.options.aircraft.airspeed_mps:g} m/s airspeed can fly against, and the rest do "
                f"not reach the goal",
                "wind",
                expanded=int(expanded),
                infeasible_steps=int(infeasible),
            )
        raise NoPath(
            f"no path: the free voxels do not connect start and goal (neighbourhood {self.moves.name})",
            "terrain",
            expanded=int(expanded),
        )


KERNEL_OBJECTIVES = {
    "weighted": kernel.OBJ_WEIGHTED,
    "time": kernel.OBJ_TIME,
    "distance": kernel.OBJ_DISTANCE,
    "energy": kernel.OBJ_ENERGY,
}


def _power_tables(
    options: PlanOptions, seg_wind: np.ndarray, moves: Moves, speeds: np.ndarray, varies: bool
) -> tuple[np.ndarray, float]:
    """The energy objective's power per (move, wind segment) (W, :func:`core.power.power_table`)
    and the ``P_min`` of its heuristic (W); zeros for the other objectives.

    In a wind that is the same everywhere ``P_min`` is the table's least feasible entry: a step
    that a climb or descent limit slows is flown below ``Va`` and may draw more or less than at
    ``Va``, and the table holds exactly what it draws.  In a wind that ``varies`` with height or
    place the search computes each step's power from its voxel's wind (model.md "The energy
    objective") and the table is not read; ``P_min`` is then :func:`least_flown_power_w`.
    """
    if options.objective != "energy":
        return np.zeros((len(moves.unit), len(seg_wind))), 0.0
    a = options.aircraft
    assert a.power is not None  # PlanOptions.validate
    model = FLIGHT_MODELS[options.flight_model]
    if varies:
        return np.zeros((len(moves.unit), len(seg_wind))), least_flown_power_w(options)
    powers = power_table(seg_wind, moves.unit, speeds, a.airspeed_mps, model, a.power)
    feasible = powers[speeds > 0.0]
    return powers, float(feasible.min()) if feasible.size else 0.0


def least_flown_power_w(options: PlanOptions) -> float:
    """The least power (W) the curve of ``options.aircraft`` draws at any airspeed a step or leg
    can fly in any wind (:func:`core.power.least_power_w`): ``Va`` itself under the paper's flight
    model, ``|V_g u - W| = Va`` to rounding under the wind triangle, and anything in ``[0, Va]``
    where a climb or descent limit slows it."""
    a = options.aircraft
    assert a.power is not None
    if FLIGHT_MODELS[options.flight_model] != WIND_TRIANGLE:
        lowest = a.airspeed_mps  # flown_airspeed: the airspeed itself
    elif math.isinf(a.limits_mps[0]) and math.isinf(a.limits_mps[1]):
        lowest = a.airspeed_mps * (1.0 - 1e-9)  # |V_g u - W| is Va but for rounding
    else:
        lowest = 0.0
    return least_power_w(a.power, a.airspeed_mps, lowest)


def prepare_search(
    terrain: Terrain,
    start: Index,
    goal: Index,
    wind: WindSeries,
    options: PlanOptions,
    *,
    bound: Bound = "lattice",
    any_tie: bool = False,
) -> PreparedSearch:
    """The kernel's tables for a search from ``start`` toward ``goal`` (Eqs. 7-8, 11-15 tabulated).

    ``bound`` chooses the time and distance objectives' heuristic (model.md "The heuristic decides
    the speed"): ``lattice``, the least cost of a lattice path in free space, or ``free_space``, the
    straight line and the Zermelo bound, which ignore the lattice.  Both are admissible and consistent
    and give the same paths; the lattice bound expands fewer voxels.  ``any_tie`` lets the search
    return any path of least cost instead of the tie rule's (model.md "Any tie"): the same cost, far
    fewer expansions in open air.
    """
    p, a = terrain.params, options.aircraft
    moves = build_moves(options.neighborhood, start, goal, p.cell_m, p.dz_m, a.r1_j_per_m, a.r2_j_per_m)
    seg_start, seg_wind = wind.segments()
    speeds = speed_table(
        seg_wind, moves.unit, a.airspeed_mps, FLIGHT_MODELS[options.flight_model], *a.limits_mps
    )
    wcost = wind_cost_table(seg_wind, moves.unit)
    if options.wind_cost == "energy_scaled":
        wcost = wcost * (a.r1_j_per_m * moves.length_m)[:, None]
    varies = wind.profile_code[0] != LAW_NONE or wind.field is not None
    scales = np.zeros(0)
    scale_range = (1.0, 1.0)
    envelope = wind.envelope  # a region's bounds, the same on each of its corridors
    if wind.profile_code[0] != LAW_NONE:
        scales = stored_scales(terrain, wind.profile_code)
        if envelope is not None and envelope.scale_range is not None:
            scale_range = envelope.scale_range
        else:
            flown = scales[terrain.stored_free() != 0]
            scale_range = (float(flown.min()), float(flown.max())) if flown.size else (1.0, 1.0)
    h_wind = np.ascontiguousarray(seg_wind * (scale_range[0] + scale_range[1]) / 2.0)
    field_arrays = wind.field_arrays(terrain.heights_m, p.dz_m)
    bounds = None
    if wind.field is not None:
        if options.objective == "weighted":
            # Eq. 8's wind cost is tabulated per move and segment, for one wind everywhere.
            raise InvalidRequest("the weighted objective needs a wind without a gridded field", field="wind")
        if envelope is not None and envelope.field_low is not None:
            bounds = envelope.field_bounds(field_arrays)
        else:
            bounds = field_bounds(field_arrays, free_voxels(terrain))
        h_wind = bounds[0]
    h_kind, free_kind, h_weight, h_speed, zermelo_va, strong_wind = _heuristic_setup(
        options, wind.fastest_segment_mps, bound, scale_range, bounds
    )
    lattice = kernel.NO_LATTICE
    if h_kind == kernel.H_LATTICE_TIME:
        delta_m = moves.delta * np.array([p.cell_m, p.cell_m, p.dz_m])
        bound_speeds = _lattice_speeds(options, moves, speeds, seg_wind, h_wind, scale_range, bounds)
        steps = np.subtract(goal, start)
        offset_m = steps * np.array([p.cell_m, p.cell_m, p.dz_m])
        if np.abs(steps).max() < START_DUAL_MIN_STEPS:
            offset_m = None  # a short search: the start row would cost more than it saves
        tables = lattice_time_tables(delta_m, moves.length_m, seg_start, bound_speeds, offset_m)
        if tables is None:
            h_kind = free_kind
        else:
            lattice = tables
    if h_kind == kernel.H_LATTICE_WEIGHTED:
        tables = lattice_weighted_tables(
            moves.delta * np.array([p.cell_m, p.cell_m, p.dz_m]),
            options.lambda1 * moves.energy_j + options.lambda2 * wcost.min(axis=1),
        )
        if tables is None:
            h_kind = free_kind
        else:
            lattice = tables
    objective = KERNEL_OBJECTIVES[options.objective]
    powers, least_power = _power_tables(options, seg_wind, moves, speeds, varies)
    params = kernel.pack_params(
        cell_m=p.cell_m,
        dz_m=p.dz_m,
        lambda1=options.lambda1,
        lambda2=options.lambda2,
        h_weight=h_weight,
        r1_j_per_m=a.r1_j_per_m,
        r2_j_per_m=a.r2_j_per_m,
        h_speed_mps=h_speed,
        zermelo_airspeed_mps=zermelo_va,
        mass_kg=a.mass_kg or 0.0,
        least_power_w=least_power,
        max_climb_mps=a.limits_mps[0],
        max_descent_mps=a.limits_mps[1],
        any_tie=any_tie,
    )
    kernel_moves = kernel.Moves(
        np.ascontiguousarray(moves.delta[:, 0]),
        np.ascontiguousarray(moves.delta[:, 1]),
        np.ascontiguousarray(moves.delta[:, 2]),
        moves.length_m,
        moves.energy_j,
    )
    return PreparedSearch(
        terrain=terrain,
        options=options,
        moves=moves,
        kernel_moves=kernel_moves,
        wind_tables=kernel.WindTables(
            seg_start,
            seg_wind,
            speeds,
            wcost,
            powers,
            scales,
            np.ascontiguousarray(moves.delta * np.array([p.cell_m, p.cell_m, p.dz_m])),
            np.array([a.airspeed_mps, FLIGHT_MODELS[options.flight_model], *a.limits_mps], dtype=np.float64),
            h_wind,
            field_arrays,
            a.power.arrays() if options.objective == "energy" and a.power is not None else NO_CURVE,
        ),
        cost=kernel.Cost(objective, h_kind, strong_wind, params, free_kind, lattice),
        max_expansions=terrain.stored_voxels if options.max_expansions is None else options.max_expansions,
    )


def workspace(terrain: Terrain) -> kernel.Workspace:
    """The kernel's state for ``terrain``, made once and kept on it.

    Per voxel it holds state for the stored voxels only: all of a
    :class:`~core.terrain.VoxelTerrain`'s, a :class:`~core.terrain.BandedTerrain`'s bands.
    """
    ws = terrain._workspace
    if not isinstance(ws, kernel.Workspace) or ws.voxels != terrain.stored_voxels:
        nx, ny, nz = terrain.shape
        grid = kernel.Grid(nx, ny, nz, kernel.band_table(*terrain.stored_columns(), nz))
        ws = kernel.Workspace(grid, terrain.stored_free())
        terrain._workspace = ws
    return ws


_SEARCH_LOCKS = threading.Lock()


@contextmanager
def searching(terrain: Terrain) -> Iterator[kernel.Workspace]:
    """The terrain's workspace, held by one search at a time.

    The workspace (labels, stamps, open list) is kept on the terrain and reused by every search on it,
    so two threads planning on one terrain take turns (a reentrant lock: a search may run another in
    the same thread, as a matrix row's fallback does).  Terrains of their own search in parallel.
    """
    lock = terrain.__dict__.get("_search_lock")
    if lock is None:
        with _SEARCH_LOCKS:
            lock = terrain.__dict__.setdefault("_search_lock", threading.RLock())
    with lock:
        yield workspace(terrain)


def closed_voxels(terrain: Terrain, voxels: np.ndarray) -> np.ndarray:
    """Which of ``voxels`` (``(n, 3)`` indices ``[i, j, k]``) the last search on ``terrain`` closed.

    A voxel is closed once the search has settled its label: every expanded
    voxel, and the goal it found.  Indices off the grid, and voxels of a
    terrain never searched, read as not closed.

    Returns
    -------
    numpy.ndarray
        ``(n,)`` bool.
    """
    voxels = np.ascontiguousarray(np.asarray(voxels, dtype=np.int64).reshape(-1, 3))
    ws = terrain._workspace
    if not isinstance(ws, kernel.Workspace) or ws.generation == 0:
        return np.zeros(len(voxels), dtype=bool)
    return kernel.closed_in(ws.grid, ws.meta, ws.generation, voxels)


def search_path(
    terrain: Terrain,
    start: Index,
    goal: Index,
    wind: WindSeries,
    options: PlanOptions,
    deadline_at: float | None = None,
    *,
    bound: Bound = "lattice",
) -> tuple[np.ndarray, SearchStats]:
    """Run the kernel and return the voxel path ``(n, 3)`` and search statistics.

    ``deadline_at`` (``time.perf_counter()`` seconds), if given, stands for
    the options' ``deadline_s`` from now (a budget shared by several searches).
    Raises :class:`NoPath` or :class:`SearchLimit`; the endpoints must already
    be checked.
    """
    prep = prepare_search(terrain, start, goal, wind, options, bound=bound)
    with searching(terrain) as ws:
        flat_goal = prep.flat(goal)
        began = time.perf_counter()
        deadline = prep.deadline(began) if deadline_at is None else deadline_at
        status, expanded, infeasible, ws.heap, peak = kernel.astar(
            ws.grid,
            prep.flat(start),
            flat_goal,
            prep.kernel_moves,
            prep.wind_tables,
            prep.cost,
            prep.labels(ws, ws.next_generation()),
            ws.heap,
            prep.max_expansions,
            deadline,
        )
        elapsed_ms = (time.perf_counter() - began) * 1000.0
        if status != kernel.FOUND:
            prep.raise_for(status, expanded, infeasible, elapsed_ms)
        stats = SearchStats(
            neighborhood=prep.moves.name,
            main_axis=prep.moves.main_axis,
            expanded=int(expanded),
            elapsed_ms=elapsed_ms,
            heap_peak=int(peak),
        )
        return prep.path(ws, flat_goal), stats


def savings_pct(classic: PathMetrics, improved: PathMetrics) -> dict[str, float | None]:
    """``100 * (classic - improved) / classic`` for track, energy and time.

    Energy is ``energy_j`` where a power is given, else the distance energy
    (the paper's "energy" column is Eq. 7's).
    """

    def pct(c: float | None, i: float | None) -> float | None:
        if c is None or i is None or c == 0:
            return None
        if abs(c - i) <= 1e-12 * abs(c):
            return 0.0  # the same figure summed in another order
        return 100.0 * (c - i) / c

    c_energy = classic.energy_j if classic.energy_j is not None else classic.distance_energy_j
    i_energy = improved.energy_j if improved.energy_j is not None else improved.distance_energy_j
    return {
        "length": pct(classic.length_m, improved.length_m),
        "energy": pct(c_energy, i_energy),
        "time": pct(classic.flight_time_s, improved.flight_time_s),
    }


def plan(
    terrain: Terrain,
    start: Index,
    goal: Index,
    wind: WindSeries | None = None,
    options: PlanOptions = CLASSIC,
    compare_classic: bool = False,
    keep_all_voxels: bool = False,
    legs: bool = True,
) -> Plan:
    """Plan a transit from ``start`` to ``goal`` (voxel indices ``[i, j, k]``).

    Parameters
    ----------
    terrain:
        A :class:`~core.terrain.VoxelTerrain` from :func:`~core.terrain.voxelise`, or a
        :class:`~core.terrain.BandedTerrain`.
    start, goal:
        0-based voxel indices in ``[x, y, z]`` order.
    wind:
        The wind over time (m/s, planning frame); calm when ``None``.
    options:
        Objective, weights, heuristic, neighbourhood, flight model, aircraft
        and search budget.  The default is the paper's classic A*.
    compare_classic:
        Also plan with the classic A* and report the savings against it.
    keep_all_voxels:
        Return every voxel of the path as waypoints, not only turning points.
    legs:
        Also replace the path by straight legs (``Plan.legs``, model.md "Straight legs"); a caller
        that reads the lattice path's figures only (the paper's reproduction) saves their time.

    Returns
    -------
    Plan

    Raises
    ------
    OutOfBounds, StartBlocked, GoalBlocked, InvalidRequest
        For a bad request.
    NoPath
        When no feasible path exists, with ``reason`` ``"wind"`` or ``"terrain"``.
    SearchLimit
        When the expansion or time budget runs out.
    """
    options.validate()
    wind = wind or WindSeries.constant()
    if options.aircraft.airspeed_choices_mps:
        return plan_best_airspeed(terrain, start, goal, wind, options, compare_classic, keep_all_voxels)
    start = checked_endpoint(terrain, start, "start")
    goal = checked_endpoint(terrain, goal, "goal")
    voxels, stats = search_path(terrain, start, goal, wind, options)
    classic_voxels = None
    if compare_classic:
        classic_voxels, _ = search_path(terrain, start, goal, wind, classic_of(options))
    result = measured_plan(
        terrain.params,
        start,
        goal,
        wind,
        options,
        voxels,
        stats,
        classic_voxels,
        keep_all_voxels,
        heights_m=terrain.heights_m,
    )
    if not legs:
        return result
    return replace(result, legs=plan_legs(terrain, start, goal, result.voxels, wind, options))


def plan_legs(
    terrain: Terrain, start: Index, goal: Index, voxels: np.ndarray, wind: WindSeries, options: PlanOptions
) -> Legs:
    """The straight legs :func:`plan` flies instead of the lattice path ``voxels`` from ``start`` to
    ``goal`` (model.md "Straight legs"): the path shortened and, for the energy objective, the least
    energy of those and the time plan's (:func:`least_energy_legs`, which runs a search of its own:
    never call it while a search holds the terrain's workspace).  A matrix's ``path: legs`` cells
    are these legs' metrics (docs/fleet.md)."""
    shortened = straight_legs(terrain, voxels, wind, options)
    if options.objective == "energy":
        shortened = least_energy_legs(terrain, start, goal, wind, options, shortened)
    return shortened


def classic_of(options: PlanOptions) -> PlanOptions:
    """The classic A* (model.md: λ1 = 1, the paper's heuristic and wind cost) with the other options
    of ``options``: what ``compare_classic`` compares against."""
    return replace(
        options, objective="weighted", lambda1=1.0, lambda2=0.0, heuristic="paper", wind_cost="paper"
    )


def measured_plan(
    params: VoxelParams,
    start: Index,
    goal: Index,
    wind: WindSeries,
    options: PlanOptions,
    voxels: np.ndarray,
    stats: SearchStats,
    classic_voxels: np.ndarray | None = None,
    keep_all_voxels: bool = False,
    *,
    heights_m: np.ndarray | None = None,
) -> Plan:
    """The :class:`Plan` of a searched path: its metrics, waypoints and, given the classic A*'s path,
    the comparison with it.  Indices and positions are in the frame of ``voxels``, as are the
    ground heights ``heights_m`` (m) a wind with a height profile needs."""
    metrics, arrival, step_j = _measured(
        params, voxels, wind, options.aircraft, options.flight_model, heights_m
    )
    keep = np.arange(len(voxels)) if keep_all_voxels else turning_points(voxels)
    used_j = _energy_used_j(step_j)
    waypoints = _waypoints(
        params, voxels, arrival, keep, wind, options.aircraft, options.flight_model, used_j, heights_m
    )
    classic = None
    if classic_voxels is not None:
        classic_metrics, _ = measure_path(
            params, classic_voxels, wind, options.aircraft, options.flight_model, heights_m=heights_m
        )
        classic = ClassicComparison(
            metrics=classic_metrics, savings_pct=savings_pct(classic_metrics, metrics)
        )
    return Plan(
        objective=options.objective,
        options=options,
        start=start,
        goal=goal,
        voxels=voxels,
        arrival_s=arrival,
        waypoints=waypoints,
        metrics=metrics,
        search=stats,
        classic=classic,
        battery=_battery(metrics, options.aircraft),
    )


# ------------------------------------------------------------------------------ straight legs and energy


def _energy_used_j(step_j: np.ndarray | None) -> np.ndarray | None:
    """The energy used on arrival at every point of a path (J), from its steps' energies."""
    return None if step_j is None else np.concatenate([[0.0], np.cumsum(step_j)])


def _battery(metrics: PathMetrics, aircraft: Aircraft) -> BatteryCheck | None:
    """Whether a path measured as ``metrics`` fits the aircraft's battery (none without one)."""
    if aircraft.battery_wh is None or metrics.energy_wh is None or aircraft.power is None:
        return None
    return battery_check(
        metrics.energy_wh, aircraft.battery_wh, aircraft.reserve_pct, aircraft.power.power_w(0.0)
    )


_LEG_OBJECTIVES = {"weighted": LEG_WEIGHTED, "time": LEG_TIME, "distance": LEG_DISTANCE, "energy": LEG_ENERGY}
#: How many free levels above each turning point a leg may also end at (model.md "Straight legs").
LEG_LIFT = 4
#: ... above the turning points within this many of a waypoint that the turning points alone leave.
LEG_LIFT_WINDOW = 2
#: A leg saved is worth this much of the objective, relative (model.md "Straight legs").
LEG_SLACK = 0.01


def leg_model(
    params: VoxelParams, wind: WindSeries, options: PlanOptions, heights_m: np.ndarray | None = None
) -> LegModel:
    """What a leg's time and cost depend on under ``options`` (:class:`core.legs.LegModel`);
    ``heights_m``, the terrain's ground (m), for a wind with a height profile."""
    a = options.aircraft
    seg_start, seg_wind = wind.segments()
    law, parameter, ref = wind.profile_code
    if law != LAW_NONE and heights_m is None:
        raise InvalidRequest("a wind with a height profile needs the terrain's heights", field="wind")
    ground = np.zeros((1, 1)) if heights_m is None else np.ascontiguousarray(heights_m, dtype=np.float64)
    field_arrays = wind.field_arrays(heights_m, params.dz_m)
    # The power curve serves the energy objective only; the others carry placeholders.
    kind, rotary, table_v, table_w = a.power.arrays() if a.power is not None else NO_CURVE
    # What bounds the objective to go (core.legs.cost_to_go_floor), known for one wind everywhere.
    uniform = law == LAW_NONE and wind.field is None
    fastest = a.airspeed_mps + wind.fastest_segment_mps if uniform else math.inf
    least_power = least_flown_power_w(options) if uniform and options.objective == "energy" else 0.0
    return LegModel(
        params.cell_m,
        params.dz_m,
        seg_start,
        seg_wind,
        a.airspeed_mps,
        FLIGHT_MODELS[options.flight_model],
        *a.limits_mps,
        _LEG_OBJECTIVES[options.objective],
        options.lambda1,
        options.lambda2,
        a.r1_j_per_m,
        a.r2_j_per_m,
        a.r1_j_per_m if options.wind_cost == "energy_scaled" else 0.0,
        a.mass_kg or 0.0,
        kind,
        rotary,
        table_v,
        table_w,
        law,
        parameter,
        ref,
        ground,
        field_arrays,
        fastest,
        least_power,
    )


def legs_objective(
    params: VoxelParams,
    points: np.ndarray,
    wind: WindSeries,
    options: PlanOptions,
    heights_m: np.ndarray | None = None,
) -> float:
    """The plan's objective over straight legs between the voxel centres ``points`` (``(m, 3)``):
    the flight time (s), the track (m), Eq. 6's ``l1 D + l2 W1``, each leg's wind cost counted
    as :func:`core.legs.leg_wind_cost` does, or the energy (J, as :func:`step_energies_j` measures
    it).  A lattice path given voxel by voxel measures as the search measures it; ``inf`` where a
    leg is infeasible."""
    return float(
        path_objective(
            np.ascontiguousarray(points, dtype=np.int64), leg_model(params, wind, options, heights_m)
        )
    )


def measure_legs(
    params: VoxelParams,
    points: np.ndarray,
    wind: WindSeries,
    aircraft: Aircraft,
    flight_model: str,
    heights_m: np.ndarray | None = None,
) -> tuple[PathMetrics, np.ndarray, np.ndarray | None]:
    """Measure straight legs between the voxel centres ``points`` (``(m, 3)``), as
    :func:`measure_path` measures a lattice path (model.md "Straight legs").

    Returns the metrics, the arrival time (s) at every point and each leg's energy (J; none without
    an energy model).  Each leg's time is the wind triangle along it integrated across wind changes;
    its Eq. 8 wind cost counts ``max(|di|, |dj|, |dk|)`` steps, each with the wind at its start.
    In a wind with a height profile (``heights_m``: the terrain's ground, m) a leg is flown as
    those steps, each in the wind of the voxel nearest its start (:func:`core.legs.leg_substeps`).
    """
    metrics, arrival, leg_j, _ = _flown_legs(params, points, wind, aircraft, flight_model, heights_m)
    return metrics, arrival, leg_j


def _flown_legs(
    params: VoxelParams,
    points: np.ndarray,
    wind: WindSeries,
    aircraft: Aircraft,
    flight_model: str,
    heights_m: np.ndarray | None,
) -> tuple[PathMetrics, np.ndarray, np.ndarray | None, tuple[np.ndarray, np.ndarray] | None]:
    """:func:`measure_legs`, with, in one wind everywhere, the ground speed leaving each point (m/s,
    NaN at the last) and the wind on arrival there (m/s) that its waypoints report (none in a wind
    that varies with height or place, whose waypoints :func:`_waypoints` finds)."""
    if wind.profile_code[0] != LAW_NONE or wind.field is not None:
        return *_measure_field_legs(params, points, wind, aircraft, flight_model, heights_m), None
    seg_start, seg_wind = wind.segments()
    # One compiled pass for the legs' flight and their waypoints' winds: a plan's legs are few, and
    # calls from Python were most of their measure's time.
    deltas_m, arrival, wind_cost, sums, winds, speeds = fly_legs(
        np.ascontiguousarray(points, dtype=np.int64),
        params.cell_m,
        params.dz_m,
        seg_start,
        seg_wind,
        aircraft.airspeed_mps,
        FLIGHT_MODELS[flight_model],
        *aircraft.limits_mps,
        NO_FIELD,
    )
    leg_j = step_energies_j(deltas_m, arrival, wind, aircraft, flight_model)
    metrics = _path_metrics(deltas_m, sums, arrival, wind_cost, leg_j, aircraft)
    return metrics, arrival, leg_j, (speeds, winds)


def _measure_field_legs(
    params: VoxelParams,
    points: np.ndarray,
    wind: WindSeries,
    aircraft: Aircraft,
    flight_model: str,
    heights_m: np.ndarray | None,
) -> tuple[PathMetrics, np.ndarray, np.ndarray | None]:
    """:func:`measure_legs` in a wind with a height profile: the legs' sub-steps measured as a path."""
    points = np.ascontiguousarray(points, dtype=np.int64)
    sub_deltas, sub_voxels, ends = leg_substeps(points, params.cell_m, params.dz_m)
    scales = point_scales(params, sub_voxels, wind, heights_m)
    field_arrays = wind.field_arrays(heights_m, params.dz_m)
    metrics, sub_arrival, sub_j = _measure_steps(
        sub_deltas, scales, wind, aircraft, flight_model, field_arrays, sub_voxels
    )
    leg_j = (
        None
        if sub_j is None
        else np.array([sub_j[a:b].sum() for a, b in zip(ends[:-1], ends[1:], strict=True)])
    )
    scale = np.array([params.cell_m, params.cell_m, params.dz_m])
    deltas_m = np.ascontiguousarray(np.diff(points, axis=0) * scale, dtype=np.float64)
    metrics = replace(metrics, **_track(deltas_m, track_sums(deltas_m), aircraft))
    return metrics, sub_arrival[ends], leg_j


def straight_legs(
    terrain: Terrain,
    voxels: np.ndarray,
    wind: WindSeries,
    options: PlanOptions,
    origin: tuple[int, int, int] = (0, 0, 0),
) -> Legs:
    """The straight legs that replace a lattice path of ``terrain`` (model.md "Straight legs").

    Parameters
    ----------
    terrain:
        The terrain searched; the legs stay in its free voxels.
    voxels:
        The lattice path, ``(n, 3)`` voxel indices, start to goal.
    wind, options:
        As planned: the legs' times, energies and objective use the same wind, aircraft and
        flight model.
    origin:
        Where ``terrain``'s voxel (0, 0, 0) lies in the frame the legs are reported in (a
        region's corridor: its first voxel in the region's grid).

    Returns
    -------
    Legs
        Legs between some of the path's turning points and free voxels above them, each in free
        space (an exact traversal): the fewest whose objective is within ``LEG_SLACK`` of the least
        found and never above the lattice path's (:func:`core.legs.shorten`).
    """
    began = time.perf_counter()
    turns = turning_points(voxels)
    points = _shortened(terrain, voxels, turns, leg_model(terrain.params, wind, options, terrain.heights_m))
    return _legs_along(terrain, points, wind, options, origin, len(turns), began)


def _shortened(
    terrain: Terrain,
    voxels: np.ndarray,
    turns: np.ndarray,
    model: LegModel,
    seen: np.ndarray | None = None,
) -> np.ndarray:
    """The ends of the straight legs that replace the lattice path ``voxels`` (its turning points
    ``turns``, indices into it) under ``model``'s objective (:func:`core.legs.shorten`), with their
    corners merged (:func:`_merged_corners`).  ``seen``, a :func:`core.legs.visibility_table` of the
    path that an earlier shortening of it filled (none: a new one)."""
    turn_points = np.ascontiguousarray(voxels[turns], dtype=np.int64)
    columns = terrain.segment_columns()
    points, within = shorten(
        turn_points,
        *columns,
        model,
        LEG_LIFT,
        LEG_LIFT_WINDOW,
        LEG_SLACK,
        visibility_table(len(turns), LEG_LIFT) if seen is None else seen,
    )
    return _merged_corners(points, columns, model, within)


def _merged_corners(
    points: np.ndarray,
    columns: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int],
    model: LegModel,
    within: float,
) -> np.ndarray:
    """``points`` (the legs' ends) with two consecutive turning points at a time replaced by one on
    a neighbouring leg's extension (:func:`core.legs.ray_merge`: for legs ``a -> w1 -> w2 -> b`` the
    ray from ``a`` through ``w1``, then the one from ``b`` through ``w2``) where the legs' objective
    stays at or below ``within``, until no pair merges (model.md "Straight legs", "Merging corners").
    A loop here rather than in the compiled code: a compiled caller of the legs' objective costs
    seconds of a first compile, and a plan has a few merges to try."""
    q = 1  # the pair points[q], points[q + 1]
    while len(points) > 3 and q < len(points) - 2:
        merged = False
        for origin, through, target in (
            (points[q - 1], points[q], points[q + 2]),
            (points[q + 2], points[q + 1], points[q - 1]),
        ):
            x, onto = ray_merge(origin, through, target, *columns)
            if x[0] < 0:
                continue
            middle = points[:0] if onto else x[None, :]
            trial = np.ascontiguousarray(np.concatenate([points[:q], middle, points[q + 2 :]]))
            if path_objective(trial, model) <= within:
                points, merged = trial, True
                break
        # After a merge only the pairs whose legs it changed are tried again: those before them
        # have the same ends and rays as when they did not merge.
        q = max(1, q - 2) if merged else q + 1
    return points


def _legs_along(
    terrain: Terrain,
    points: np.ndarray,
    wind: WindSeries,
    options: PlanOptions,
    origin: tuple[int, int, int],
    lattice_turning_points: int,
    began: float,
) -> Legs:
    """The :class:`Legs` between ``points`` (voxel indices of ``terrain``), measured in its frame
    (its ground heights) and reported in the caller's, ``origin`` away; ``began`` is when the
    work on them began (``time.perf_counter``, s)."""
    p, a = terrain.params, options.aircraft
    metrics, arrival, leg_j, departures = _flown_legs(
        p, points, wind, a, options.flight_model, terrain.heights_m
    )
    if departures is None:
        waypoints = _waypoints(
            p,
            points,
            arrival,
            np.arange(len(points)),
            wind,
            a,
            options.flight_model,
            _energy_used_j(leg_j),
            terrain.heights_m,
        )
    else:
        waypoints = _waypoint_list(p, points, arrival, *departures, _energy_used_j(leg_j))
    if any(origin):
        points = points + np.asarray(origin, dtype=np.int64)
        waypoints = [
            replace(w, index=voxel, position_m=voxel_centre_m(p, voxel))
            for w, voxel in zip(waypoints, ((int(i), int(j), int(k)) for i, j, k in points), strict=True)
        ]
    return Legs(
        points=points,
        arrival_s=arrival,
        waypoints=waypoints,
        metrics=metrics,
        leg_energy_wh=None if leg_j is None else leg_j / 3600.0,
        battery=_battery(metrics, a),
        lattice_turning_points=lattice_turning_points,
        elapsed_ms=(time.perf_counter() - began) * 1000.0,
    )


def least_energy_legs(
    terrain: Terrain, start: Index, goal: Index, wind: WindSeries, options: PlanOptions, legs: Legs
) -> Legs:
    """The legs of least energy among an energy plan's own ``legs``, the time objective's plan's
    legs and its lattice path shortened under the energy objective (model.md "Straight legs").

    The lattice energy optimum is exact on the lattice, but its legs may draw more than the
    time plan's (a path that straightens better): so an operator asking for the least energy
    never gets more than the time plan gives, and never more than the energy lattice path
    (``legs`` are never above it).  The time search runs with the same options but the
    objective; where it finds no path the plan's own legs stand.  The three are compared on the
    energy their legs predict (:func:`core.legs.path_objective`), and only the one kept is
    measured.  The legs' ``elapsed_ms`` then counts the time search (its part in
    ``searched_ms``) and its two shortenings.
    """
    began = time.perf_counter()
    timed = replace(options, objective="time")
    try:
        voxels, _ = search_path(terrain, start, goal, wind, timed)
    except (NoPath, SearchLimit):
        return legs
    searched_ms = (time.perf_counter() - began) * 1000.0
    p, heights = terrain.params, terrain.heights_m
    turns = turning_points(voxels)
    energy = leg_model(p, wind, options, heights)
    seen = visibility_table(len(turns), LEG_LIFT)  # one path twice: its legs' walks are walked once
    candidates = (
        np.ascontiguousarray(legs.points, dtype=np.int64),
        _shortened(terrain, voxels, turns, leg_model(p, wind, timed, heights), seen),
        _shortened(terrain, voxels, turns, energy, seen),
    )
    drawn = [float(path_objective(points, energy)) for points in candidates]
    best = drawn.index(min(drawn))  # the first of equals: the plan's own legs win a tie
    kept = legs if best == 0 else _legs_along(terrain, candidates[best], wind, options, (0, 0, 0), 0, began)
    return replace(
        kept,
        lattice_turning_points=legs.lattice_turning_points,
        elapsed_ms=legs.elapsed_ms + (time.perf_counter() - began) * 1000.0,
        searched_ms=searched_ms,
    )


def plan_best_airspeed(
    terrain: Terrain,
    start: Index,
    goal: Index,
    wind: WindSeries,
    options: PlanOptions,
    compare_classic: bool = False,
    keep_all_voxels: bool = False,
) -> Plan:
    """Plan at each airspeed of ``options.aircraft.airspeed_choices_mps`` and return the best
    (model.md "The best airspeed"), with the table of all of them in ``Plan.airspeeds``.

    Each airspeed is one :func:`plan` (the same search a single airspeed gets).  The best has the
    least energy in Wh (``airspeed_select: energy``, with an energy model) or the least flight
    time, measured on the legs; ties go to the lower airspeed.  An airspeed at which no path is
    found is listed with its problem; if none finds one, the first airspeed's error is raised.
    """
    rows: list[AirspeedRow] = []
    best: Plan | None = None
    best_rank = (math.inf, math.inf)
    first_error: PlanningError | None = None
    for v in airspeed_choices(options.aircraft):
        single = at_airspeed(options, v)
        try:
            result = plan(terrain, start, goal, wind, single, compare_classic, keep_all_voxels)
        except (NoPath, SearchLimit) as exc:
            first_error = first_error or exc
            rows.append(AirspeedRow(airspeed_mps=v, metrics=None, problem=exc.code))
            continue
        flown = result.legs.metrics if result.legs is not None else result.metrics
        rows.append(AirspeedRow(airspeed_mps=v, metrics=flown))
        rank = (airspeed_figure(flown, options.aircraft), v)  # ties to the lower airspeed
        if rank < best_rank:
            best, best_rank = result, rank
    if best is None:
        assert first_error is not None
        raise first_error
    return replace(best, airspeeds=rows)


def airspeed_choices(aircraft: Aircraft) -> list[float]:
    """The airspeeds of ``aircraft.airspeed_choices_mps`` (m/s) in the order they are planned:
    ascending, each once."""
    return sorted(set(aircraft.airspeed_choices_mps))


def at_airspeed(options: PlanOptions, airspeed_mps: float) -> PlanOptions:
    """``options`` with the aircraft at ``airspeed_mps`` (m/s) alone: one plan of a choice."""
    return replace(
        options, aircraft=replace(options.aircraft, airspeed_mps=airspeed_mps, airspeed_choices_mps=())
    )


def airspeed_figure(flown: PathMetrics, aircraft: Aircraft) -> float:
    """What the best airspeed of a choice has least (model.md "The best airspeed"), of the path flown
    ``flown``: its energy in Wh (``airspeed_select: energy``, with an energy model) or its flight time
    in s.  Of two airspeeds with the same figure the lower is the best."""
    by_energy = aircraft.airspeed_select == "energy" and aircraft.has_energy_model
    return flown.energy_wh if by_energy and flown.energy_wh is not None else flown.flight_time_s
