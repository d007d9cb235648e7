"""Validated request fields (a plan request's dump with the server's caps) into the core's inputs,
and core errors into picklable problems: shared by the planner workers, the region and the job units."""

from __future__ import annotations

import math
from typing import Any

from core import Aircraft, PlanningError, PlanOptions, WindSeries
from core.geo import Georeference, NotGeoreferenced, crs_point_to_index, resolve_lonlat_point
from core.power import PROFILES, PowerCurve, RotaryWing
from core.terrain import Terrain
from service.errors import from_core


def snap(
    terrain: Terrain, georef: Georeference | None, spec: dict[str, Any], what: str
) -> tuple[tuple[int, int, int], list | None]:
    """A point of a request as a voxel index, and the position asked for (m) when it came as
    ``position_m`` (the response says where it snapped)."""
    if spec.get("index") is not None:
        return terrain.check_index(tuple(spec["index"]), what), None
    if spec.get("lonlat") is not None:
        lon, lat = spec["lonlat"]
        return resolve_lonlat_point(terrain, georef, lon, lat, spec["alt_m"], spec["alt_ref"], what), None
    if spec.get("crs_xy") is not None:
        if georef is None:
            raise NotGeoreferenced(
                f"{what} is given in CRS coordinates, and the terrain has no CRS (it came from a plain "
                "height field): give it as index or position_m"
            )
        x, y = spec["crs_xy"]
        return crs_point_to_index(terrain, georef, x, y, spec["alt_m"], spec["alt_ref"], what), None
    return terrain.snap(tuple(spec["position_m"]), what), list(spec["position_m"])


def problem_of(exc: PlanningError) -> dict[str, Any]:
    """A core exception as an ApiError's fields (code, detail, errors, extra): picklable."""
    err = from_core(exc)
    return {"code": err.code, "detail": err.detail, "errors": err.errors, "extra": err.extra}


def plan_options(request: dict[str, Any]) -> PlanOptions:
    """The core options of a validated plan request (a ``PlanRequest`` dump with the server's caps)."""
    weights = request.get("weights") or {}
    return PlanOptions(
        objective=request["objective"],
        lambda1=weights.get("lambda1", 1.0),
        lambda2=weights.get("lambda2", 0.0),
        heuristic=request["heuristic"],
        wind_cost=request["wind_cost"],
        neighborhood=request["neighborhood"],
        flight_model=request["flight_model"],
        aircraft=aircraft_of(request["aircraft"]),
        max_expansions=request["max_expansions"],
        deadline_s=request["deadline_s"],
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


def wind_of(request: dict[str, Any]) -> WindSeries | None:
    """The request's wind series, or None for calm air."""
    w = request.get("wind")
    if not w:
        return None
    return WindSeries.from_samples(
        [(s["t_s"], tuple(s["vector_mps"])) for s in w["samples"]], w.get("interpolation", "step")
    )
