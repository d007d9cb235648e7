"""Validated request fields (a plan request's dump with the server's caps) into the core's inputs,
and core errors into picklable problems: shared by the planner workers, the region and the job units."""

from __future__ import annotations

from typing import Any

from core import Aircraft, PlanningError, PlanOptions, WindSeries
from core.geo import Georeference, NotGeoreferenced, crs_point_to_index, resolve_lonlat_point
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
        aircraft=Aircraft(**request["aircraft"]),
        max_expansions=request["max_expansions"],
        deadline_s=request["deadline_s"],
    )


def wind_of(request: dict[str, Any]) -> WindSeries | None:
    """The request's wind series, or None for calm air."""
    w = request.get("wind")
    if not w:
        return None
    return WindSeries.from_samples(
        [(s["t_s"], tuple(s["vector_mps"])) for s in w["samples"]], w.get("interpolation", "step")
    )
