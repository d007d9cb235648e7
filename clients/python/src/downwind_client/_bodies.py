"""Building request bodies from Python values, and parsing the CLI's compact
forms (``"0:1,1,1;20:-1,1,0"``).  Pure functions, no I/O."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

Point = Sequence[int] | Mapping[str, Any]
WindLike = str | Mapping[str, Any] | Sequence[Any] | None


def point_body(point: Point) -> dict[str, Any]:
    """A start/goal as api.md wants it.

    A sequence of three ints is a grid index ``{"index": [i, j, k]}``; a
    mapping (``{"index": ...}``, ``{"position_m": [x, y, z]}`` in metres, or
    ``{"lonlat": ...}``) is sent as it is.
    """
    if isinstance(point, Mapping):
        return dict(point)
    values = list(point)
    if len(values) != 3:
        raise ValueError(f"a grid index has 3 integers i, j, k; got {values!r}")
    return {"index": [int(v) for v in values]}


def lonlat_point(lon: float, lat: float, alt_m: float = 30.0, alt_ref: str = "agl") -> dict[str, Any]:
    """A point in longitude and latitude (degrees, WGS 84) at ``alt_m`` metres above the ground
    (``alt_ref="agl"``) or above the datum (``"amsl"``)."""
    return {"lonlat": [float(lon), float(lat)], "alt_m": float(alt_m), "alt_ref": alt_ref}


def parse_lonlat(text: str) -> list[float]:
    """``"8.54,47.37"`` -> ``[8.54, 47.37]`` (longitude, latitude in degrees)."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or not all(parts):
        raise ValueError(f"expected LON,LAT in degrees, got {text!r}")
    lon, lat = float(parts[0]), float(parts[1])
    if not (math.isfinite(lon) and math.isfinite(lat) and abs(lon) <= 180 and abs(lat) <= 90):
        raise ValueError(f"longitude must be within [-180, 180] and latitude within [-90, 90], got {text!r}")
    return [lon, lat]


def parse_triple(text: str, kind: type = int) -> list[Any]:
    """``"0,5,6"`` -> ``[0, 5, 6]`` (``kind`` converts each item)."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"expected three comma-separated numbers, got {text!r}")
    return [kind(p) for p in parts]


def parse_airspeeds(text: str) -> float | list[float] | dict[str, float]:
    """One airspeed ``"V"``, a choice ``"V1,V2,..."`` or a range ``"MIN:MAX[:STEP]"`` (m/s) as the
    API's ``aircraft.airspeed_mps`` takes them: ``9.0``, ``[6.0, 9.0]`` or ``{"min_mps": 6.0,
    "max_mps": 12.0, "step_mps": 2.0}``."""
    try:
        if ":" in text:
            bounds = [float(p) for p in text.split(":")]
            if len(bounds) not in (2, 3):
                raise ValueError
            return dict(zip(("min_mps", "max_mps", "step_mps"), bounds, strict=False))
        values = [float(p) for p in text.split(",")]
    except ValueError:
        raise ValueError(
            f"expected an airspeed 'V', a choice 'V1,V2,...' or a range 'MIN:MAX[:STEP]' (m/s), got {text!r}"
        ) from None
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"airspeeds must be finite numbers (m/s), got {text!r}")
    return values[0] if len(values) == 1 else values


def parse_wind(text: str) -> list[dict[str, Any]]:
    """Parse the CLI's wind into api.md wind samples.

    Each ``;``-separated sample is ``T:WX,WY,WZ`` (seconds : the vector in m/s,
    east, north, up, the direction the air moves to) or ``T:SPEED@FROM`` (seconds :
    m/s @ the direction the wind comes from, degrees clockwise from north, as
    forecasts give it: ``0:5@270`` is 5 m/s from the west).  ``T:`` may be left
    out for a constant wind from t = 0 s.
    """
    samples: list[dict[str, Any]] = []
    for chunk in (c.strip() for c in text.split(";")):
        if not chunk:
            continue
        t_text, _, value = chunk.rpartition(":")
        t_s = float(t_text) if t_text else 0.0
        if "@" in value:
            speed_text, _, from_text = value.partition("@")
            speed, from_deg = float(speed_text), float(from_text)
            numbers = [t_s, speed, from_deg]
            sample: dict[str, Any] = {"t_s": t_s, "speed_mps": speed, "from_deg": from_deg}
        else:
            vec = parse_triple(value, float)
            numbers = [t_s, *vec]
            sample = {"t_s": t_s, "vector_mps": vec}
        if not all(math.isfinite(v) for v in numbers):
            raise ValueError(f"wind values must be finite: {chunk!r}")
        samples.append(sample)
    if not samples:
        raise ValueError("empty wind")
    return samples


def wind_body(wind: WindLike, interpolation: str = "step") -> dict[str, Any] | None:
    """A plan's ``wind`` object from any of:

    - ``None``: no wind field (the service's default, calm);
    - a mapping: sent as it is (for example an ``estimate_wind`` series);
    - a string in the CLI form, see :func:`parse_wind`;
    - one vector ``(wx, wy, wz)`` in m/s: constant from t = 0 s;
    - samples ``[(t_s, (wx, wy, wz)), ...]``, ``[{"t_s", "vector_mps"}, ...]`` or
      ``[{"t_s", "speed_mps", "from_deg"}, ...]`` (speed in m/s, the direction it comes from in
      degrees clockwise from north).
    """
    if wind is None:
        return None
    if isinstance(wind, Mapping):
        return dict(wind)
    if isinstance(wind, str):
        items: Iterable[Any] = parse_wind(wind)
    else:
        seq = list(wind)
        if len(seq) == 3 and all(isinstance(v, int | float) for v in seq):
            items = [(0.0, seq)]
        else:
            items = seq
    samples: list[dict[str, Any]] = []
    for item in items:
        if isinstance(item, Mapping) and "vector_mps" not in item:
            samples.append(
                {
                    "t_s": float(item["t_s"]),
                    "speed_mps": float(item["speed_mps"]),
                    "from_deg": float(item["from_deg"]),
                }
            )
        elif isinstance(item, Mapping):
            samples.append({"t_s": float(item["t_s"]), "vector_mps": [float(v) for v in item["vector_mps"]]})
        else:
            t_s, vec = item
            samples.append({"t_s": float(t_s), "vector_mps": [float(v) for v in vec]})
    return {"interpolation": interpolation, "samples": samples}


def shear_body(shear: float | str | Mapping[str, Any] | None) -> dict[str, Any] | None:
    """A wind's ``shear`` from a power-law exponent (``0.14``), a string ``"0.14"``, ``"power:0.14"``
    or ``"log:0.03"`` (the roughness length z0, m), or a mapping sent as it is."""
    if shear is None:
        return None
    if isinstance(shear, Mapping):
        return dict(shear)
    if isinstance(shear, str) and ":" in shear:
        law, _, value = shear.partition(":")
        if law not in ("power", "log"):
            raise ValueError(f"a shear is 'power:ALPHA' or 'log:Z0_M', got {shear!r}")
        return (
            {"law": "power", "alpha": float(value)}
            if law == "power"
            else {"law": "log", "z0_m": float(value)}
        )
    return {"law": "power", "alpha": float(shear)}


def plan_wind(
    wind: WindLike = None,
    interpolation: str = "step",
    *,
    shear: float | str | Mapping[str, Any] | None = None,
    wind_id: str | None = None,
    depart_at: str | None = None,
) -> dict[str, Any] | None:
    """A plan's ``wind``: :func:`wind_body` of ``wind`` with a ``shear`` (:func:`shear_body`), or a
    stored gridded field by ``wind_id`` (``POST /v1/winds``) departing at ``depart_at`` (ISO 8601)."""
    if wind_id is not None:
        if wind is not None or shear is not None:
            raise ValueError("a wind_id takes no wind samples and no shear")
        body: dict[str, Any] = {"interpolation": interpolation, "wind_id": wind_id}
        if depart_at is not None:
            body["depart_at"] = depart_at
        return body
    if depart_at is not None:
        raise ValueError("depart_at applies to a wind_id's field only")
    w = wind_body(wind, interpolation)
    s = shear_body(shear)
    if s is not None:
        if w is None:
            raise ValueError("a shear needs a wind series")
        w["shear"] = s
    return w


def plan_fields(
    *,
    wind: WindLike = None,
    interpolation: str = "step",
    shear: float | str | Mapping[str, Any] | None = None,
    wind_id: str | None = None,
    depart_at: str | None = None,
    objective: str | None = None,
    lambdas: Sequence[float] | None = None,
    heuristic: str | None = None,
    wind_cost: str | None = None,
    neighborhood: str | None = None,
    flight_model: str | None = None,
    airspeed_mps: float | Sequence[float] | Mapping[str, float] | None = None,
    r1_j_per_m: float | None = None,
    r2_j_per_m: float | None = None,
    power_w: float | None = None,
    aircraft: Mapping[str, Any] | None = None,
    compare_classic: bool | None = None,
    path: str | None = None,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The plan fields of a ``POST /v1/plans`` body (all but ``terrain_id``, ``start`` and
    ``goal``), from :meth:`Client.plan`'s keyword arguments.  ``None`` ones are omitted, so
    the service's defaults (the paper's) apply.  ``lambdas`` is (λ1, λ2).  ``aircraft`` adds
    aircraft fields as the API names them (``profile``, ``mass_kg``, ``battery_wh``,
    ``reserve_pct``, ``max_climb_mps``, ...; docs/api.md), beside the ones given as arguments."""
    body: dict[str, Any] = {}
    w = plan_wind(wind, interpolation, shear=shear, wind_id=wind_id, depart_at=depart_at)
    if w is not None:
        body["wind"] = w
    if lambdas is not None:
        l1, l2 = (float(v) for v in lambdas)
        body["weights"] = {"lambda1": l1, "lambda2": l2}
    for name, value in (
        ("objective", objective),
        ("heuristic", heuristic),
        ("wind_cost", wind_cost),
        ("neighborhood", neighborhood),
        ("flight_model", flight_model),
        ("compare_classic", compare_classic),
        ("path", path),
    ):
        if value is not None:
            body[name] = value
    plane = {
        k: v
        for k, v in (
            ("airspeed_mps", airspeed_mps),
            ("r1_j_per_m", r1_j_per_m),
            ("r2_j_per_m", r2_j_per_m),
            ("power_w", power_w),
        )
        if v is not None
    }
    twice = sorted(set(plane) & set(aircraft or {}))
    if twice:
        raise ValueError(f"{', '.join(twice)} given twice (as an argument and in aircraft)")
    plane.update(aircraft or {})
    if plane:
        body["aircraft"] = plane
    if extra:
        body.update(extra)
    return body


#: :meth:`Client.plan`'s keyword arguments that :func:`plan_fields` turns into API fields.
PLAN_KWARGS = frozenset(
    {
        "wind",
        "interpolation",
        "shear",
        "wind_id",
        "depart_at",
        "objective",
        "lambdas",
        "heuristic",
        "wind_cost",
        "neighborhood",
        "flight_model",
        "airspeed_mps",
        "r1_j_per_m",
        "r2_j_per_m",
        "power_w",
        "aircraft",
        "compare_classic",
        "path",
        "extra",
    }
)


def fields_of(values: Mapping[str, Any], where: str = "fields") -> dict[str, Any]:
    """Plan fields from a mapping that mixes :meth:`Client.plan`'s keyword arguments
    (``wind="1,1,1"``, ``lambdas=(0.6, 0.4)``, ``airspeed_mps=7``) and API fields as they
    are (``weights``, ``aircraft``, ``max_expansions``, ``deadline_s``, ...).  A field given
    both ways (``lambdas`` and ``weights``) is a ``ValueError``."""
    kwargs = {k: v for k, v in values.items() if k in PLAN_KWARGS}
    raw = {k: v for k, v in values.items() if k not in PLAN_KWARGS}
    built = plan_fields(**kwargs)
    twice = sorted(set(built) & set(raw))
    if twice:
        raise ValueError(f"{where}: {', '.join(twice)} given twice (as an API field and a plan() argument)")
    return {**raw, **built}


def plan_body(
    terrain_id: str | None,
    start: Point,
    goal: Point,
    *,
    wind: WindLike = None,
    interpolation: str = "step",
    shear: float | str | Mapping[str, Any] | None = None,
    wind_id: str | None = None,
    depart_at: str | None = None,
    objective: str | None = None,
    lambdas: Sequence[float] | None = None,
    heuristic: str | None = None,
    wind_cost: str | None = None,
    neighborhood: str | None = None,
    flight_model: str | None = None,
    airspeed_mps: float | Sequence[float] | Mapping[str, float] | None = None,
    r1_j_per_m: float | None = None,
    r2_j_per_m: float | None = None,
    power_w: float | None = None,
    aircraft: Mapping[str, Any] | None = None,
    compare_classic: bool | None = None,
    path: str | None = None,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The ``POST /v1/plans`` body.  Options left ``None`` are omitted, so
    the service's defaults apply.  ``lambdas`` is (λ1, λ2).  ``terrain_id``
    None plans on the service's region (points in lon/lat or its CRS)."""
    body: dict[str, Any] = {} if terrain_id is None else {"terrain_id": terrain_id}
    body.update({"start": point_body(start), "goal": point_body(goal)})
    body.update(
        plan_fields(
            wind=wind,
            interpolation=interpolation,
            shear=shear,
            wind_id=wind_id,
            depart_at=depart_at,
            objective=objective,
            lambdas=lambdas,
            heuristic=heuristic,
            wind_cost=wind_cost,
            neighborhood=neighborhood,
            flight_model=flight_model,
            airspeed_mps=airspeed_mps,
            r1_j_per_m=r1_j_per_m,
            r2_j_per_m=r2_j_per_m,
            power_w=power_w,
            aircraft=aircraft,
            compare_classic=compare_classic,
            path=path,
            extra=extra,
        )
    )
    return body


def batch_item(item: Mapping[str, Any], n: int = 0) -> dict[str, Any]:
    """One ``items`` entry of ``POST /v1/plans/batch``: ``id`` (default: ``str(n)``), ``start``
    and ``goal`` as :func:`point_body` takes them, and overrides as :func:`fields_of` takes them.
    An override replaces the default's field whole (an item's ``airspeed_mps`` gives it its own
    ``aircraft``, without the default's other aircraft fields)."""
    rest = dict(item)
    item_id = rest.pop("id", None)
    item_id = str(n) if item_id is None else str(item_id)
    missing = [k for k in ("start", "goal") if k not in rest]
    if missing:
        raise ValueError(f"batch item {item_id!r}: no {' and no '.join(missing)}")
    start, goal = point_body(rest.pop("start")), point_body(rest.pop("goal"))
    return {"id": item_id, "start": start, "goal": goal, **fields_of(rest, f"batch item {item_id!r}")}


def batch_body(
    terrain_id: str,
    items: Iterable[Mapping[str, Any]],
    *,
    defaults: Mapping[str, Any] | None = None,
    detail: str = "full",
    async_: bool = False,
) -> dict[str, Any]:
    """The ``POST /v1/plans/batch`` body (docs/fleet.md); see :func:`batch_item`.  ``defaults``
    are plan fields as :func:`fields_of` takes them."""
    body: dict[str, Any] = {
        "terrain_id": terrain_id,
        "items": [batch_item(item, n) for n, item in enumerate(items)],
        "detail": detail,
    }
    if not body["items"]:
        raise ValueError("a batch needs at least one item")
    if defaults:
        body["defaults"] = fields_of(defaults, "defaults")
    if async_:
        body["async"] = True
    return body


def matrix_body(
    terrain_id: str,
    points: Iterable[Point] | None = None,
    *,
    sources: Iterable[Point] | None = None,
    destinations: Iterable[Point] | None = None,
    method: str = "auto",
    async_: bool = False,
    accuracy: str = "exact",
    path: str = "waypoints",
    **fields: Any,
) -> dict[str, Any]:
    """The ``POST /v1/matrix`` body (docs/fleet.md): ``points`` (both sources and destinations),
    or ``sources`` and ``destinations``; points as :func:`point_body` takes them; ``fields`` the
    plan fields that apply, as :func:`fields_of` takes them (``wind``, ``objective``, ``lambdas``,
    ``neighborhood``, ``airspeed_mps``, ``max_expansions``, ``deadline_s``, ...)."""
    body: dict[str, Any] = {"terrain_id": terrain_id}
    if points is not None:
        if sources is not None or destinations is not None:
            raise ValueError("give points, or sources and destinations, not both")
        body["points"] = [point_body(p) for p in points]
    elif sources is not None and destinations is not None:
        body["sources"] = [point_body(p) for p in sources]
        body["destinations"] = [point_body(p) for p in destinations]
    else:
        raise ValueError("a matrix needs points, or both sources and destinations")
    body.update(fields_of(fields, "matrix"))
    body["method"] = method
    if accuracy != "exact":
        body["accuracy"] = accuracy
    if path != "waypoints":
        body["path"] = path
    if async_:
        body["async"] = True
    return body


def voxel_params(
    cell_m: float | None = None,
    dz_m: float | None = None,
    z_max_m: float | None = None,
    clearance_m: float | None = None,
    side_rule: str | None = None,
    max_agl_m: float | None = None,
) -> dict[str, Any]:
    """Voxelisation parameters (metres) that were given; the rest default on the service."""
    given = {
        "cell_m": cell_m,
        "dz_m": dz_m,
        "z_max_m": z_max_m,
        "clearance_m": clearance_m,
        "side_rule": side_rule,
        "max_agl_m": max_agl_m,
    }
    return {k: v for k, v in given.items() if v is not None}


def dem_params(
    resampling: str | None = None, crs: str | None = None, nofly: Sequence[Mapping[str, Any]] | None = None
) -> dict[str, Any]:
    """A DEM upload's extra fields that were given: resampling method, CRS, no-fly volumes."""
    given: dict[str, Any] = {"resampling": resampling, "crs": crs}
    out = {k: v for k, v in given.items() if v is not None}
    if nofly is not None:
        out["nofly"] = [dict(v) for v in nofly]
    return out


def heights_list(heights: Any) -> list[list[float]]:
    """A height field (numpy array or nested sequences, metres, ``[j][i]``)
    as a list of rows of floats.  NaN (nodata) becomes ``null``, since JSON
    has no NaN."""
    rows = heights.tolist() if hasattr(heights, "tolist") else heights
    out = []
    for row in rows:
        out.append(
            [None if (v is None or (isinstance(v, float) and math.isnan(v))) else float(v) for v in row]
        )
    return out  # type: ignore[return-value]
