"""Mission exports: GeoJSON, QGroundControl .plan, QGC WPL 110 and KML.

Every function takes the plan's waypoints (``core.planner.Waypoint`` objects,
or dicts with the same keys as the API's waypoints: ``index``, ``position_m``,
``t_s``, ``ground_speed_mps``), the terrain's :class:`~core.geo.Georeference`
(or its ``to_dict()``; None for a terrain from a plain height field) and,
optionally, the terrain's ``(ny, nx)`` heights, used for altitudes above
ground and for the home position's ground altitude.

Altitudes are the voxel centres' heights above the DEM's datum, which we take
as AMSL (model.md), so the aircraft formats use absolute altitude frames:
MAVLink ``MAV_FRAME_GLOBAL`` (0) and KML ``altitudeMode`` ``absolute``.
Only GeoJSON works without a georeference, in the terrain's local CRS.
"""

from __future__ import annotations

import json
import math
from typing import Any
from xml.etree import ElementTree as ET

import numpy as np

from core.geo import Georeference, NotGeoreferenced

__all__ = ["EXPORT_FORMATS", "export_plan", "track", "to_geojson", "to_kml", "to_qgc_plan", "to_wpl"]

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_DO_CHANGE_SPEED = 178  # param1 speed type (0 airspeed), param2 m/s, param3 throttle (-1: no change)
MAV_FRAME_GLOBAL = 0  # lat, lon, altitude above mean sea level
MAV_FRAME_MISSION = 2  # a command with no position
MAV_AUTOPILOT_PX4 = 12
MAV_TYPE_QUADROTOR = 2
QGC_ALTITUDE_MODE_ABSOLUTE = (
    2  # QGroundControl's AltitudeMode: 1 relative, 2 absolute (AMSL), 3 above terrain
)

#: format -> (content type, file extension), for the export route.
EXPORT_FORMATS: dict[str, tuple[str, str]] = {
    "geojson": ("application/geo+json", "geojson"),
    "qgc-plan": ("application/json", "plan"),
    "wpl": ("text/plain", "waypoints"),
    "kml": ("application/vnd.google-earth.kml+xml", "kml"),
}


def _get(w: Any, name: str) -> Any:
    return w[name] if isinstance(w, dict) else getattr(w, name)


def _as_georef(georef: Georeference | dict | None) -> Georeference | None:
    if georef is None or isinstance(georef, Georeference):
        return georef
    return Georeference.from_dict(georef)


def track(
    waypoints: list[Any], georef: Georeference | dict | None = None, heights_m: np.ndarray | None = None
) -> list[dict[str, Any]]:
    """The waypoints with everything the formats need, one dict per waypoint.

    Parameters
    ----------
    waypoints:
        The plan's waypoints, start first.
    georef:
        The terrain's georeference, or None.
    heights_m:
        Optional ``(ny, nx)`` terrain heights in metres for ``alt_agl_m``
        and ``ground_m``.

    Returns
    -------
    list of dict
        Keys ``index``, ``position_m`` (local metres), ``xy_crs`` (CRS
        coordinates, or local metres without a CRS), ``lonlat`` (None unless
        the terrain has an Earth CRS), ``alt_amsl_m``, ``alt_agl_m`` and
        ``ground_m`` (None without heights), ``t_s``, ``ground_speed_mps``.
    """
    georef = _as_georef(georef)
    if not waypoints:
        raise ValueError("a plan has at least one waypoint")  # a bug upstream, not a user error
    pos = np.array([[float(v) for v in _get(w, "position_m")] for w in waypoints], dtype=np.float64)
    if georef is not None:
        cx, cy = georef.local_to_crs(pos[:, 0], pos[:, 1])
    else:
        cx, cy = pos[:, 0], pos[:, 1]
    if georef is not None and georef.has_lonlat:
        lon, lat = georef.to_lonlat(pos[:, 0], pos[:, 1])
        lon, lat = np.atleast_1d(lon), np.atleast_1d(lat)
    else:
        lon = lat = None
    out = []
    for n, w in enumerate(waypoints):
        i, j, k = (int(v) for v in _get(w, "index"))
        ground = None
        if heights_m is not None:
            g = float(heights_m[j, i])
            ground = None if math.isnan(g) else g
        z = float(pos[n, 2])
        speed = _get(w, "ground_speed_mps")
        out.append(
            {
                "index": [i, j, k],
                "position_m": [float(v) for v in pos[n]],
                "xy_crs": [float(cx[n]), float(cy[n])],
                "lonlat": None if lon is None else [float(lon[n]), float(lat[n])],
                "alt_amsl_m": z,
                "alt_agl_m": None if ground is None else z - ground,
                "ground_m": ground,
                "t_s": float(_get(w, "t_s")),
                "ground_speed_mps": None if speed is None else float(speed),
            }
        )
    return out


def _require(georef: Georeference | None, fmt: str) -> Georeference:
    if georef is None:
        raise NotGeoreferenced(
            f"the {fmt} export needs longitude/latitude, and the plan's terrain has no "
            "georeference (it came from a plain height field); GeoJSON in local metres "
            "works without one"
        )
    if not georef.has_lonlat:
        raise NotGeoreferenced(
            f"the {fmt} export needs longitude/latitude, and the plan's terrain has only a "
            "local CRS (LOCAL_CS) that is not tied to the Earth; GeoJSON in that CRS works"
        )
    return georef


def _r(v: float | None, nd: int) -> float | None:
    return None if v is None else round(float(v), nd)


def to_geojson(
    waypoints: list[Any],
    georef: Georeference | dict | None = None,
    heights_m: np.ndarray | None = None,
    *,
    properties: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The plan as a GeoJSON FeatureCollection with one 3D LineString.

    Parameters
    ----------
    waypoints, georef, heights_m:
        As :func:`track`.
    properties:
        Extra properties for the feature (plan id, metrics ...).

    Returns
    -------
    dict
        RFC 7946: positions ``[lon, lat, alt_amsl_m]`` and per-vertex lists
        ``t_s``, ``ground_speed_mps``, ``alt_agl_m``, ``index`` in the
        properties.  A single-waypoint plan is a Point.  Without an Earth CRS
        the positions are ``[x, y, z]`` in the terrain's local CRS (metres),
        which RFC 7946 does not cover: ``properties.crs`` and
        ``properties.coordinates_note`` say so.
    """
    georef = _as_georef(georef)
    pts = track(waypoints, georef, heights_m)
    geographic = georef is not None and georef.has_lonlat
    if geographic:
        # 1e-8 degree is about 1 mm: far below a cell, and RFC 7946 asks for no more.
        coords = [
            [round(p["lonlat"][0], 8), round(p["lonlat"][1], 8), round(p["alt_amsl_m"], 3)] for p in pts
        ]
    else:
        coords = [
            [round(p["xy_crs"][0], 3), round(p["xy_crs"][1], 3), round(p["alt_amsl_m"], 3)] for p in pts
        ]
    geometry = (
        {"type": "LineString", "coordinates": coords}
        if len(coords) >= 2
        else {"type": "Point", "coordinates": coords[0]}
    )
    props: dict[str, Any] = {
        "t_s": [_r(p["t_s"], 3) for p in pts],
        "ground_speed_mps": [_r(p["ground_speed_mps"], 3) for p in pts],
        "alt_agl_m": [_r(p["alt_agl_m"], 3) for p in pts],
        "index": [p["index"] for p in pts],
        "altitude_reference": "amsl",
    }
    if geographic:
        props["crs"] = "EPSG:4326"
    else:
        props["crs"] = "local" if georef is None or georef.crs is None else georef.crs
        props["coordinates_note"] = (
            "not WGS 84: the terrain has no Earth CRS, so positions are [x, y, z] in metres "
            + (
                "from the centre of the terrain's first cell"
                if georef is None or georef.crs is None
                else "in the terrain's local CRS (LOCAL_CS)"
            )
        )
    if properties:
        props.update(properties)
    feature = {"type": "Feature", "geometry": geometry, "properties": props}
    fc: dict[str, Any] = {"type": "FeatureCollection", "features": [feature]}
    if geographic:
        lons, lats = [c[0] for c in coords], [c[1] for c in coords]
        alts = [c[2] for c in coords]
        fc["bbox"] = [min(lons), min(lats), min(alts), max(lons), max(lats), max(alts)]
    return fc


def _home(pts: list[dict[str, Any]]) -> tuple[float, float, float]:
    """Home: the start's lat, lon and its ground altitude (the start's own
    altitude where the ground is unknown)."""
    s = pts[0]
    alt = s["ground_m"] if s["ground_m"] is not None else s["alt_amsl_m"]
    return s["lonlat"][1], s["lonlat"][0], alt


def _cruise_speed(pts: list[dict[str, Any]], given: float | None) -> float:
    if given is not None:
        return float(given)
    speeds = [p["ground_speed_mps"] for p in pts if p["ground_speed_mps"] is not None]
    return round(float(np.mean(speeds)), 2) if speeds else 5.0


def speed_change(airspeed_mps: float | None, default_airspeed_mps: float | None) -> float | None:
    """The airspeed (m/s) a mission must command with ``MAV_CMD_DO_CHANGE_SPEED``: the plan's, where
    it differs from the speed the autopilot flies by default; None where no command is needed."""
    if airspeed_mps is None or (
        default_airspeed_mps is not None and abs(airspeed_mps - default_airspeed_mps) < 1e-9
    ):
        return None
    return float(airspeed_mps)


def to_qgc_plan(
    waypoints: list[Any],
    georef: Georeference | dict | None,
    heights_m: np.ndarray | None = None,
    *,
    cruise_speed_mps: float | None = None,
    hover_speed_mps: float | None = None,
    firmware_type: int = MAV_AUTOPILOT_PX4,
    vehicle_type: int = MAV_TYPE_QUADROTOR,
    acceptance_radius_m: float = 0.0,
    hold_s: float = 0.0,
    airspeed_mps: float | None = None,
    default_airspeed_mps: float | None = None,
) -> dict[str, Any]:
    """The plan as a QGroundControl ``.plan`` file (a JSON object).

    Parameters
    ----------
    waypoints, georef, heights_m:
        As :func:`track`; the georeference must have an Earth CRS.
    cruise_speed_mps, hover_speed_mps:
        The mission's speeds in m/s; by default the mean planned ground speed.
    firmware_type, vehicle_type:
        MAVLink ``MAV_AUTOPILOT`` (12 PX4, 3 ArduPilot) and ``MAV_TYPE`` (2 quadrotor).
    acceptance_radius_m, hold_s:
        ``NAV_WAYPOINT`` param2 and param1 (0 = the autopilot's default, no hold).
    airspeed_mps, default_airspeed_mps:
        The plan's airspeed and the aircraft's default (m/s): where they differ, a
        ``DO_CHANGE_SPEED`` to the plan's airspeed follows the first waypoint.

    Returns
    -------
    dict
        ``{"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
        "mission": {...}, "geoFence": {...}, "rallyPoints": {...}}`` with one
        ``SimpleItem`` ``NAV_WAYPOINT`` per waypoint in ``MAV_FRAME_GLOBAL``
        (absolute, AMSL), and ``plannedHomePosition`` at the start, on the ground.

    Raises
    ------
    NotGeoreferenced
        The terrain has no Earth CRS.
    """
    georef = _require(_as_georef(georef), "qgc-plan")
    pts = track(waypoints, georef, heights_m)
    items = []
    for n, p in enumerate(pts, start=1):
        lon, lat = p["lonlat"]
        alt = round(p["alt_amsl_m"], 3)
        items.append(
            {
                "type": "SimpleItem",
                "command": MAV_CMD_NAV_WAYPOINT,
                "frame": MAV_FRAME_GLOBAL,
                # yaw NaN (JSON null) = keep the autopilot's heading behaviour
                "params": [
                    float(hold_s),
                    float(acceptance_radius_m),
                    0.0,
                    None,
                    round(lat, 8),
                    round(lon, 8),
                    alt,
                ],
                "autoContinue": True,
                "doJumpId": n,
                "AMSLAltAboveTerrain": None,
                "Altitude": alt,
                "AltitudeMode": QGC_ALTITUDE_MODE_ABSOLUTE,
            }
        )
    change = speed_change(airspeed_mps, default_airspeed_mps)
    if change is not None and items:
        items.insert(
            1,
            {
                "type": "SimpleItem",
                "command": MAV_CMD_DO_CHANGE_SPEED,
                "frame": MAV_FRAME_MISSION,
                "params": [0.0, round(change, 3), -1.0, 0.0, 0.0, 0.0, 0.0],
                "autoContinue": True,
                "doJumpId": 0,
            },
        )
        for n, item in enumerate(items, start=1):
            item["doJumpId"] = n
    cruise = _cruise_speed(pts, cruise_speed_mps)
    hlat, hlon, halt = _home(pts)
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "mission": {
            "version": 2,
            "firmwareType": int(firmware_type),
            "vehicleType": int(vehicle_type),
            "cruiseSpeed": cruise,
            "hoverSpeed": float(hover_speed_mps) if hover_speed_mps is not None else cruise,
            "globalPlanAltitudeMode": QGC_ALTITUDE_MODE_ABSOLUTE,
            "plannedHomePosition": [round(hlat, 8), round(hlon, 8), round(halt, 3)],
            "items": items,
        },
        "geoFence": {"version": 2, "circles": [], "polygons": []},
        "rallyPoints": {"version": 2, "points": []},
    }


def to_wpl(
    waypoints: list[Any],
    georef: Georeference | dict | None,
    heights_m: np.ndarray | None = None,
    *,
    acceptance_radius_m: float = 0.0,
    hold_s: float = 0.0,
    airspeed_mps: float | None = None,
    default_airspeed_mps: float | None = None,
) -> str:
    """The plan as ``QGC WPL 110`` text (Mission Planner, ArduPilot, MAVProxy).

    Parameters
    ----------
    waypoints, georef, heights_m:
        As :func:`track`; the georeference must have an Earth CRS.
    acceptance_radius_m, hold_s:
        ``NAV_WAYPOINT`` param2 and param1.
    airspeed_mps, default_airspeed_mps:
        As :func:`to_qgc_plan`: a ``DO_CHANGE_SPEED`` after the first waypoint where they differ.

    Returns
    -------
    str
        The header line, then tab-separated ``seq current frame command p1 p2
        p3 p4 lat lon alt autocontinue`` lines.  Seq 0 is home (the start, on
        the ground, ``current`` 1), seq 1.. are the waypoints, all
        ``NAV_WAYPOINT`` in ``MAV_FRAME_GLOBAL`` (absolute, AMSL).

    Raises
    ------
    NotGeoreferenced
        The terrain has no Earth CRS.
    """
    georef = _require(_as_georef(georef), "wpl")
    pts = track(waypoints, georef, heights_m)
    hlat, hlon, halt = _home(pts)

    def line(seq: int, current: int, p1: float, p2: float, lat: float, lon: float, alt: float) -> str:
        return "\t".join(
            [
                str(seq),
                str(current),
                str(MAV_FRAME_GLOBAL),
                str(MAV_CMD_NAV_WAYPOINT),
                f"{p1:g}",
                f"{p2:g}",
                "0",
                "0",
                f"{lat:.8f}",
                f"{lon:.8f}",
                f"{alt:.3f}",
                "1",
            ]
        )

    lines = ["QGC WPL 110", line(0, 1, 0.0, 0.0, hlat, hlon, halt)]
    change = speed_change(airspeed_mps, default_airspeed_mps)
    seq = 1
    for n, p in enumerate(pts):
        lines.append(
            line(seq, 0, hold_s, acceptance_radius_m, p["lonlat"][1], p["lonlat"][0], p["alt_amsl_m"])
        )
        seq += 1
        if n == 0 and change is not None:
            fields = [seq, 0, MAV_FRAME_MISSION, MAV_CMD_DO_CHANGE_SPEED, 0, f"{change:g}", -1, 0, 0, 0, 0, 1]
            lines.append("\t".join(str(f) for f in fields))
            seq += 1
    return "\n".join(lines) + "\n"


def to_kml(
    waypoints: list[Any],
    georef: Georeference | dict | None,
    heights_m: np.ndarray | None = None,
    *,
    name: str = "Downwind plan",
) -> str:
    """The plan as KML 2.2: a LineString with ``altitudeMode`` absolute, and
    the start and goal as Points.

    Raises
    ------
    NotGeoreferenced
        The terrain has no Earth CRS.
    """
    georef = _require(_as_georef(georef), "kml")
    pts = track(waypoints, georef, heights_m)
    ns = "http://www.opengis.net/kml/2.2"
    ET.register_namespace("", ns)
    q = lambda tag: f"{{{ns}}}{tag}"  # noqa: E731
    kml = ET.Element(q("kml"))
    doc = ET.SubElement(kml, q("Document"))
    ET.SubElement(doc, q("name")).text = name

    def coord(p: dict[str, Any]) -> str:
        return f"{p['lonlat'][0]:.8f},{p['lonlat'][1]:.8f},{p['alt_amsl_m']:.3f}"

    pm = ET.SubElement(doc, q("Placemark"))
    ET.SubElement(pm, q("name")).text = name
    ET.SubElement(
        pm, q("description")
    ).text = f"{len(pts)} waypoints, {pts[-1]['t_s']:.1f} s predicted flight time; altitudes AMSL"
    ls = ET.SubElement(pm, q("LineString"))
    ET.SubElement(ls, q("altitudeMode")).text = "absolute"
    ET.SubElement(ls, q("coordinates")).text = " ".join(coord(p) for p in pts)
    for label, p in (("start", pts[0]), ("goal", pts[-1])):
        ppm = ET.SubElement(doc, q("Placemark"))
        ET.SubElement(ppm, q("name")).text = label
        pt = ET.SubElement(ppm, q("Point"))
        ET.SubElement(pt, q("altitudeMode")).text = "absolute"
        ET.SubElement(pt, q("coordinates")).text = coord(p)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(kml, encoding="unicode") + "\n"


def export_plan(
    fmt: str,
    waypoints: list[Any],
    georef: Georeference | dict | None,
    heights_m: np.ndarray | None = None,
    *,
    name: str = "plan",
    properties: dict[str, Any] | None = None,
    airspeed_mps: float | None = None,
    default_airspeed_mps: float | None = None,
) -> tuple[bytes, str, str]:
    """One call for the export route: the body, its content type and a file name.

    Parameters
    ----------
    fmt:
        ``"geojson"``, ``"qgc-plan"``, ``"wpl"`` or ``"kml"``.
    waypoints, georef, heights_m:
        As :func:`track`.
    name:
        File name stem (the plan id, say).
    properties:
        Extra GeoJSON feature properties.
    airspeed_mps, default_airspeed_mps:
        The plan's airspeed and the aircraft's default (the body's ``aircraft``): the mission formats
        command the plan's where they differ.

    Returns
    -------
    tuple
        ``(body_bytes, content_type, filename)``.

    Raises
    ------
    InvalidRequest
        An unknown format.
    NotGeoreferenced
        A format other than GeoJSON on a terrain without an Earth CRS.
    """
    from core.errors import InvalidRequest

    if fmt not in EXPORT_FORMATS:
        raise InvalidRequest(f"format must be one of {tuple(EXPORT_FORMATS)}, got {fmt!r}", field="format")
    content_type, ext = EXPORT_FORMATS[fmt]
    if fmt == "geojson":
        body = json.dumps(to_geojson(waypoints, georef, heights_m, properties=properties), allow_nan=False)
    elif fmt == "qgc-plan":
        plan = to_qgc_plan(
            waypoints, georef, heights_m, airspeed_mps=airspeed_mps, default_airspeed_mps=default_airspeed_mps
        )
        body = json.dumps(plan, indent=4, allow_nan=False)
    elif fmt == "wpl":
        body = to_wpl(
            waypoints, georef, heights_m, airspeed_mps=airspeed_mps, default_airspeed_mps=default_airspeed_mps
        )
    else:
        body = to_kml(waypoints, georef, heights_m, name=name)
    return body.encode("utf-8"), content_type, f"{name}.{ext}"
