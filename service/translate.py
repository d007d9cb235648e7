"""Validated request fields into the core's inputs: shared by the planners of the terrains and the region."""

from __future__ import annotations

import math
from datetime import UTC, datetime
from typing import Any

import numpy as np

from core import Aircraft, HeightProfile, PlanOptions, WindGrid, WindSeries
from core.errors import InvalidRequest, InvalidWindField
from core.geo import (
    Georeference,
    NotGeoreferenced,
    crs_point_to_index,
    place_wind_grid,
    resolve_lonlat_point,
)
from core.power import PROFILES, PowerCurve, RotaryWing
from core.terrain import Terrain
from service.schemas import CrsPoint, IndexPoint, LonLatPoint, PointIn, SearchFields, WindFieldIn, WindIn


def snap(
    terrain: Terrain, georef: Georeference | None, spec: PointIn, what: str
) -> tuple[tuple[int, int, int], list | None]:
    """A point of a request as a voxel index, and the position asked for (m) when it came as
    ``position_m`` (the response says where it snapped)."""
    if isinstance(spec, IndexPoint):
        i, j, k = spec.index
        return terrain.check_index((i, j, k), what), None
    if isinstance(spec, LonLatPoint):
        lon, lat = spec.lonlat
        return resolve_lonlat_point(terrain, georef, lon, lat, spec.alt_m, spec.alt_ref, what), None
    if isinstance(spec, CrsPoint):
        if georef is None:
            raise NotGeoreferenced(
                f"{what} is given in CRS coordinates, and the terrain has no CRS (it came from a plain "
                "height field): give it as index or position_m"
            )
        x, y = spec.crs_xy
        return crs_point_to_index(terrain, georef, x, y, spec.alt_m, spec.alt_ref, what), None
    x, y, z = spec.position_m
    return terrain.snap((x, y, z), what), [x, y, z]


def plan_options(fields: SearchFields) -> PlanOptions:
    """The core options of validated search fields (with the server's caps applied)."""
    return PlanOptions(
        objective=fields.objective,
        lambda1=fields.weights.lambda1,
        lambda2=fields.weights.lambda2,
        heuristic=fields.heuristic,
        wind_cost=fields.wind_cost,
        neighborhood=fields.neighborhood,
        flight_model=fields.flight_model,
        aircraft=aircraft_of(fields.aircraft.model_dump()),
        max_expansions=fields.max_expansions,
        deadline_s=fields.deadline_s,
    )


#: The airspeed of an aircraft given neither an airspeed nor a profile, m/s (the paper's UAV).
DEFAULT_AIRSPEED_MPS = 6.0


def airspeeds_of(spec: float | list | dict | None) -> tuple[float, ...]:
    """An ``aircraft.airspeed_mps`` as the airspeeds it asks for (m/s): none, one, a list, or a range
    ``{min_mps, max_mps, step_mps}`` with both ends (the end when the step lands on it, to 1e-9)."""
    if spec is None:
        return ()
    if isinstance(spec, dict):
        low, high, step = spec["min_mps"], spec["max_mps"], spec["step_mps"]
        count = int(math.floor((high - low) / step + 1e-9)) + 1
        return tuple(round(low + n * step, 9) for n in range(count))
    if isinstance(spec, list):
        return tuple(float(v) for v in spec)
    return (float(spec),)


def aircraft_of(spec: dict[str, Any]) -> Aircraft:
    """The core's aircraft of a validated ``aircraft`` object: a named profile's figures, each
    replaced by the field given (model.md "Energy and battery")."""
    profile = PROFILES[spec["profile"]] if spec.get("profile") else None

    def given(name: str, fallback: Any) -> Any:
        return spec[name] if spec.get(name) is not None else fallback

    cruise = profile.airspeed_mps if profile else DEFAULT_AIRSPEED_MPS
    speeds = airspeeds_of(spec.get("airspeed_mps"))
    power = profile.power if profile else None
    if spec.get("rotor") is not None:
        power = PowerCurve(rotary=RotaryWing(**spec["rotor"]))
    elif spec.get("power_curve") is not None:
        power = PowerCurve(table=tuple((float(v), float(w)) for v, w in spec["power_curve"]))
    return Aircraft(
        airspeed_mps=speeds[0] if speeds else cruise,
        r1_j_per_m=spec["r1_j_per_m"],
        r2_j_per_m=spec["r2_j_per_m"],
        power_w=spec.get("power_w"),
        mass_kg=given("mass_kg", profile.mass_kg if profile else None),
        power=power,
        max_climb_mps=given("max_climb_mps", profile.max_climb_mps if profile else None),
        max_descent_mps=given("max_descent_mps", profile.max_descent_mps if profile else None),
        battery_wh=spec.get("battery_wh"),
        reserve_pct=spec.get("reserve_pct", 20.0),
        airspeed_choices_mps=speeds if len(speeds) > 1 else (),
        airspeed_select=spec.get("airspeed_select", "energy"),
        default_airspeed_mps=cruise,
    )


def grid_of(field: WindFieldIn) -> WindGrid:
    """The core's :class:`~core.windfield.WindGrid` of a stored or uploaded field (``InvalidWindField``
    for one whose arrays do not fit its axes)."""
    shape = (len(field.times or field.times_s or ()), len(field.levels_m), len(field.y), len(field.x))
    try:
        parts = [np.asarray(c, dtype=np.float64) for c in (field.u, field.v)]
        parts.append(np.zeros(shape) if field.w is None else np.asarray(field.w, dtype=np.float64))
        if any(p.shape != shape for p in parts):
            raise ValueError
    except ValueError as exc:  # ragged lists, or another shape
        raise InvalidWindField(
            f"a wind field's u, v and w must each be [time][level][y][x] of shape {list(shape)}"
        ) from exc
    if field.times is not None:
        times = np.array([_posix_s(t) for t in field.times])
    else:
        times = np.asarray(field.times_s, dtype=np.float64)
    return WindGrid(
        times,
        np.asarray(field.levels_m, dtype=np.float64),
        np.asarray(field.x, dtype=np.float64),
        np.asarray(field.y, dtype=np.float64),
        np.stack(parts, axis=-1),
        field.crs,
        absolute=field.times is not None,
    )


def _posix_s(moment: datetime) -> float:
    """POSIX seconds of a datetime; one without a zone is UTC (api.md: times are UTC)."""
    if moment.tzinfo is None:
        moment = moment.replace(tzinfo=UTC)
    return moment.timestamp()


def departing_grid(wind: WindIn) -> WindGrid:
    """The gridded field of a request's ``wind`` (resolved from its ``wind_id``), in seconds since
    its departure (:meth:`~core.windfield.WindGrid.departing`)."""
    if wind.field is None:
        raise InvalidRequest(f"wind {wind.wind_id} was not resolved to its field", field="wind")
    depart_s = None if wind.depart_at is None else _posix_s(wind.depart_at)
    return grid_of(wind.field).departing(depart_s, wind.interpolation)


def wind_of(
    wind: WindIn | None, terrain: Terrain | None = None, georef: Georeference | None = None
) -> WindSeries | None:
    """A request's wind series, or None for calm air.  A gridded field (``wind.field``, resolved
    from its ``wind_id`` by the service) is placed on ``terrain``'s columns (model.md "Wind")."""
    if wind is None:
        return None
    if wind.wind_id is not None:
        if wind.field is None:
            raise InvalidRequest(f"wind {wind.wind_id} was not resolved to its field", field="wind")
        if terrain is None:
            raise InvalidRequest(
                "a gridded wind field is placed on a terrain's columns: it needs the terrain", field="wind"
            )
        grid = departing_grid(wind)
        nx, ny, _ = terrain.shape
        placed = place_wind_grid(grid, (nx, ny), terrain.params.cell_m, georef)
        return WindSeries.from_field(placed, wind.interpolation)
    samples = []
    for s in wind.samples:
        east, north, up = s.vector_mps or (0.0, 0.0, 0.0)  # the schema has set it from any other form
        samples.append((s.t_s, (east, north, up)))
    series = WindSeries.from_samples(samples, wind.interpolation)
    if wind.shear is None:
        return series
    shear = wind.shear
    return series.with_profile(HeightProfile(shear.law, shear.alpha, shear.z0_m, shear.reference_height_m))
