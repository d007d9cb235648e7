"""Validated request fields into the core's inputs: shared by the planners of the terrains and the region."""

from __future__ import annotations

import math
from typing import Any

from core import Aircraft, HeightProfile, PlanOptions, WindSeries
from core.geo import Georeference, NotGeoreferenced, crs_point_to_index, resolve_lonlat_point
from core.power import PROFILES, PowerCurve, RotaryWing
from core.terrain import Terrain
from service.schemas import CrsPoint, IndexPoint, LonLatPoint, PointIn, SearchFields, WindIn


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


def wind_of(wind: WindIn | None) -> WindSeries | None:
    """A request's wind series, or None for calm air."""
    if wind is None:
        return None
    samples = []
    for s in wind.samples:
        east, north, up = s.vector_mps or (0.0, 0.0, 0.0)  # the schema has set it from any other form
        samples.append((s.t_s, (east, north, up)))
    series = WindSeries.from_samples(samples, wind.interpolation)
    if wind.shear is None:
        return series
    shear = wind.shear
    return series.with_profile(HeightProfile(shear.law, shear.alpha, shear.z0_m, shear.reference_height_m))
