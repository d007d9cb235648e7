"""Validated request fields into the core's inputs: shared by the planners of the terrains and the region."""

from __future__ import annotations

from core import Aircraft, PlanOptions, WindSeries
from core.geo import Georeference, NotGeoreferenced, crs_point_to_index, resolve_lonlat_point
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
        aircraft=Aircraft(**fields.aircraft.model_dump()),
        max_expansions=fields.max_expansions,
        deadline_s=fields.deadline_s,
    )


def wind_of(wind: WindIn | None) -> WindSeries | None:
    """A request's wind series, or None for calm air."""
    if wind is None:
        return None
    samples = []
    for s in wind.samples:
        east, north, up = s.vector_mps or (0.0, 0.0, 0.0)  # the schema has set it from any other form
        samples.append((s.t_s, (east, north, up)))
    return WindSeries.from_samples(samples, wind.interpolation)
