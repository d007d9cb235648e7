"""Core results -> the JSON bodies of api.md.  The one place responses are shaped."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from core import PathMetrics, Plan, VoxelTerrain, WindSeries
from core.geo import Georeference
from core.planner import Aircraft, airspeed_figure, savings_pct
from core.power import BatteryCheck
from core.terrain import Terrain

if TYPE_CHECKING:
    from service.schemas import WindIn

#: The DEM metadata (core.geo.GeoGrid.metadata) that a terrain's response carries.
_GEO_KEYS = (
    "crs",
    "epsg",
    "datum",
    "origin",
    "bounds",
    "bounds_lonlat",
    "resampling",
    "source_shape",
    "notes",
)


def _f(x: float) -> float:
    return float(x) + 0.0  # + 0.0 turns -0.0 into 0.0


def _vec(v) -> list[float]:
    return [_f(x) for x in v]


def terrain_meta(
    terrain_id: str, terrain: VoxelTerrain, *, geo: dict[str, Any] | None = None, nofly_volumes: int = 0
) -> dict[str, Any]:
    """Metadata of a voxelised terrain (``created`` is added by the caller).

    ``geo`` is a DEM's :meth:`core.geo.GeoGrid.metadata`; a plain height field has none.
    """
    nx, ny, nz = terrain.shape
    p = terrain.params
    lo, hi = terrain.height_range_m
    out: dict[str, Any] = {
        "terrain_id": terrain_id,
        "shape": {"nx": nx, "ny": ny, "nz": nz},
        "cell_m": _f(p.cell_m),
        "dz_m": _f(p.dz_m),
        "z_max_m": _f(p.z_max_m),
        "clearance_m": _f(p.clearance_m),
        "side_rule": p.side_rule,
        "max_agl_m": None if p.max_agl_m is None else _f(p.max_agl_m),
        "free_voxels": terrain.free_voxels,
        "nodata_columns": terrain.nodata_columns,
        "height_range_m": [_f(lo), _f(hi)],
        "georeferenced": bool(geo is not None and geo.get("bounds_lonlat") is not None),
        **{k: None for k in _GEO_KEYS},
        "notes": [],
        "nofly_volumes": int(nofly_volumes),
    }
    if geo is not None:
        out.update({k: geo.get(k) for k in _GEO_KEYS})
        out["notes"] = list(geo.get("notes") or [])
    return out


def metrics(m: PathMetrics) -> dict[str, Any]:
    """model.md's path metrics, SI units."""
    return {
        "length_m": _f(m.length_m),
        "flight_time_s": _f(m.flight_time_s),
        "distance_energy_j": _f(m.distance_energy_j),
        "wind_cost": _f(m.wind_cost),
        "energy_j": None if m.energy_j is None else _f(m.energy_j),
        "climb_m": _f(m.climb_m),
        "descent_m": _f(m.descent_m),
        "energy_wh": _opt(m.energy_wh),
    }


def _opt(x: float | None) -> float | None:
    return None if x is None else _f(x)


def battery(check: BatteryCheck | None, aircraft: Aircraft) -> dict[str, Any] | None:
    """Whether the transit fits the battery (api.md "Plans"), or None without a battery."""
    if check is None or aircraft.battery_wh is None:
        return None
    return {
        "battery_wh": _f(aircraft.battery_wh),
        "reserve_pct": _f(aircraft.reserve_pct),
        "usable_wh": _f(check.usable_wh),
        "feasible": bool(check.feasible),
        "margin_wh": _f(check.margin_wh),
        "margin_hover_min": _opt(check.margin_hover_min),
    }


def airspeed_table(result: Plan) -> list[dict[str, Any]] | None:
    """The table of a choice of airspeeds: each row's time and energy and what the chosen one saves
    against it, ``100 x (row - chosen) / row`` of the quantity chosen by (energy or time)."""
    if result.airspeeds is None:
        return None
    a = result.options.aircraft
    best = airspeed_figure(result.legs.metrics if result.legs is not None else result.metrics, a)
    rows = []
    for row in result.airspeeds:
        value = None if row.metrics is None else airspeed_figure(row.metrics, a)
        rows.append(
            {
                "airspeed_mps": _f(row.airspeed_mps),
                "flight_time_s": None if row.metrics is None else _f(row.metrics.flight_time_s),
                "energy_wh": None if row.metrics is None else _opt(row.metrics.energy_wh),
                "chosen": row.airspeed_mps == a.airspeed_mps,
                "saving_pct": None if value is None or value == 0 else _f(100.0 * (value - best) / value),
                "problem": row.problem,
            }
        )
    return rows


def geo_fields(
    terrain: Terrain, georef: Georeference | None, indices: list[tuple[int, int, int]]
) -> list[dict[str, Any]]:
    """Per voxel: ``alt_amsl_m`` and ``alt_agl_m`` always, ``lonlat`` on a georeferenced terrain.

    One vectorised transform for all points (a voxel path can have thousands).
    """
    if not indices:
        return []
    idx = np.asarray(indices, dtype=np.int64).reshape(-1, 3)
    p = terrain.params
    z = idx[:, 2] * p.dz_m
    ground = terrain.heights_m[idx[:, 1], idx[:, 0]]  # an array, or a region's tiles
    lon = lat = None
    if georef is not None and georef.has_lonlat:
        lon, lat = georef.to_lonlat(idx[:, 0] * p.cell_m, idx[:, 1] * p.cell_m)
        lon, lat = np.atleast_1d(lon), np.atleast_1d(lat)
    out = []
    for n in range(len(idx)):
        g = float(ground[n])
        item: dict[str, Any] = {
            "alt_amsl_m": _f(z[n]),
            "alt_agl_m": None if np.isnan(g) else _f(z[n] - g),
        }
        if lon is not None and lat is not None:
            item["lonlat"] = [_f(lon[n]), _f(lat[n])]
        out.append(item)
    return out


def point(
    terrain: Terrain,
    index: tuple[int, int, int],
    requested_position_m: list[float] | None = None,
    georef: Georeference | None = None,
) -> dict[str, Any]:
    """A start or goal: its voxel, the voxel's centre, and where it was asked for if it was snapped."""
    out: dict[str, Any] = {"index": [int(v) for v in index], "position_m": _vec(terrain.position_m(index))}
    if requested_position_m is not None:
        out["requested_position_m"] = _vec(requested_position_m)
    if georef is not None:  # a plain height field's start and goal stay as they were
        out.update(geo_fields(terrain, georef, [index])[0])
    return out


def planned_wind(request_wind: WindIn | None, series: object) -> dict[str, Any] | None:
    """A plan's ``wind`` (api.md "Plans"): the request's ``wind`` (a :class:`service.schemas.WindIn`,
    none for calm) as planned, a series by :func:`wind` with the shear as requested, or its gridded
    field; ``series`` is the :class:`~core.WindSeries` the samples gave."""
    if request_wind is None:
        return None
    if request_wind.wind_id is not None:
        return {
            "interpolation": request_wind.interpolation,
            "wind_id": request_wind.wind_id,
            "depart_at": None if request_wind.depart_at is None else request_wind.depart_at.isoformat(),
        }
    assert isinstance(series, WindSeries)  # samples give a series, on a terrain as on the region
    shear = request_wind.shear
    return {
        **wind(series),
        "shear": None if shear is None else shear.model_dump(mode="json", exclude_unset=True),
    }


def wind(series: WindSeries) -> dict[str, Any]:
    """A wind series shaped like a plan request's ``wind``."""
    return {
        "interpolation": series.interpolation,
        "samples": [
            {"t_s": _f(t), "vector_mps": _vec(v)}
            for t, v in zip(series.times_s, series.vectors_mps, strict=True)
        ],
    }


def plan(
    result: Plan,
    *,
    plan_id: str,
    terrain_id: str | None,
    terrain: Terrain,
    path: str,
    requested_start_m: list[float] | None = None,
    requested_goal_m: list[float] | None = None,
    georef: Georeference | None = None,
    region_id: str | None = None,
    corridor: dict[str, int] | None = None,
    wind_planned: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """A plan's response body (api.md "Plans"); on a georeferenced terrain each point
    and waypoint also carries ``lonlat``.  A plan on the region has no ``terrain_id`` but the
    ``region_id``, and its ``search.corridor`` says what it searched; ``wind_planned`` is its
    ``wind`` (:func:`planned_wind`)."""
    s = result.search
    legs = result.legs if path == "legs" else None  # a region plan has none: its turning points stand in
    waypoints = result.waypoints if legs is None else legs.waypoints
    flown = result.metrics if legs is None else legs.metrics
    geo = geo_fields(terrain, georef, [w.index for w in waypoints])
    out: dict[str, Any] = {
        "plan_id": plan_id,
        "terrain_id": terrain_id,
        **({} if region_id is None else {"region_id": region_id}),
        "objective": result.objective,
        "path": path,
        "start": point(terrain, result.start, requested_start_m, georef),
        "goal": point(terrain, result.goal, requested_goal_m, georef),
        "metrics": metrics(flown),
        "waypoints": [
            {
                "index": [int(v) for v in w.index],
                "position_m": _vec(w.position_m),
                "t_s": _f(w.t_s),
                "ground_speed_mps": None if w.ground_speed_mps is None else _f(w.ground_speed_mps),
                "wind_mps": _vec(w.wind_mps),
                **g,
                "energy_wh": _opt(w.energy_wh),
            }
            for w, g in zip(waypoints, geo, strict=True)
        ],
        "search": {
            "neighborhood": s.neighborhood,
            "main_axis": s.main_axis,
            "expanded": int(s.expanded),
            "elapsed_ms": _f(s.elapsed_ms),
            "heap_peak": int(s.heap_peak),
            **({} if corridor is None else {"corridor": corridor}),
            "legs_ms": None if result.legs is None else _f(result.legs.elapsed_ms),
        },
        "classic": None,
        "legs": None,
        "lattice": None,
        "battery": battery(result.battery if legs is None else legs.battery, result.options.aircraft),
        "airspeeds": airspeed_table(result),
        "aircraft": {
            "airspeed_mps": _f(result.options.aircraft.airspeed_mps),
            "default_airspeed_mps": _opt(result.options.aircraft.default_airspeed_mps),
        },
        "wind": wind_planned,
    }
    if legs is not None:
        lengths = np.sqrt(((np.diff(legs.points, axis=0) * _scale(terrain)) ** 2).sum(axis=1))
        times = np.diff(legs.arrival_s)
        energies = legs.leg_energy_wh
        out["legs"] = [
            {
                "length_m": _f(lengths[n]),
                "flight_time_s": _f(times[n]),
                "energy_wh": None if energies is None else _f(energies[n]),
            }
            for n in range(len(lengths))
        ]
        out["lattice"] = {"waypoints": int(legs.lattice_turning_points), "metrics": metrics(result.metrics)}
    if result.classic is not None:
        # against the metrics reported: the legs' with path legs (the lattice path's savings are the core's)
        saved = result.classic.savings_pct if legs is None else savings_pct(result.classic.metrics, flown)
        out["classic"] = {
            "metrics": metrics(result.classic.metrics),
            "savings_pct": {k: None if v is None else _f(v) for k, v in saved.items()},
        }
    return out


def _scale(terrain: Terrain) -> np.ndarray:
    p = terrain.params
    return np.array([p.cell_m, p.cell_m, p.dz_m])


def wind_estimate(
    times_s: np.ndarray, wind_ned: np.ndarray, wind_planning: np.ndarray, series: WindSeries | None
) -> dict[str, Any]:
    """The body of ``POST /v1/wind/estimate``.

    Up to ``DOWNWIND_MAX_TELEMETRY_SAMPLES`` (100,000) samples: converted a whole array at a time
    (``+ 0.0`` turns -0.0 into 0.0, as :func:`_f` does), which is some ten times faster than a
    float at a time and keeps the largest estimate well inside a client's patience.
    """
    ts, ned, planning = _floats(times_s), _floats(wind_ned), _floats(wind_planning)
    return {
        "samples": [
            {"t_s": t, "wind_ned_mps": n, "wind_mps": p} for t, n, p in zip(ts, ned, planning, strict=True)
        ],
        "series": None
        if series is None
        else {
            "interpolation": series.interpolation,
            "samples": [
                {"t_s": t, "vector_mps": v}
                for t, v in zip(_floats(series.times_s), _floats(series.vectors_mps), strict=True)
            ],
        },
    }


def _floats(values: np.ndarray) -> list:
    """An array as (nested) lists of Python floats, -0.0 as 0.0."""
    return (np.asarray(values, dtype=np.float64) + 0.0).tolist()
