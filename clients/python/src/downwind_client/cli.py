"""The ``downwind`` command line: upload terrains, plan, and draw plans.

Every flag's help names its unit.  The server comes from ``--url`` or
``$DOWNWIND_URL`` (default http://127.0.0.1:8000).
"""

from __future__ import annotations

import argparse
import csv
import importlib
import json
import sys
from collections.abc import Callable, Mapping, Sequence
from importlib.metadata import version
from pathlib import Path
from typing import Any, TypeVar

from downwind_client import _bodies, _tables
from downwind_client._client import DEFAULT_BASE_URL, Client
from downwind_client._errors import DownwindError, NotFoundError

EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

_T = TypeVar("_T")


def _triple(text: str) -> list[int]:
    try:
        return _bodies.parse_triple(text, int)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def _wind(text: str) -> list[dict[str, Any]]:
    try:
        return _bodies.parse_wind(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def _lonlat(text: str) -> list[float]:
    try:
        return _bodies.parse_lonlat(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def _airspeeds(text: str) -> float | list[float] | dict[str, float]:
    """``--airspeed-mps``: :func:`downwind_client._bodies.parse_airspeeds`."""
    try:
        return _bodies.parse_airspeeds(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def _lambdas(text: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected 'L1,L2', got {text!r}") from exc
    if len(values) == 1:
        values.append(1.0 - values[0])
    if len(values) != 2:
        raise argparse.ArgumentTypeError(f"expected 'L1,L2', got {text!r}")
    return values[0], values[1]


def _add_voxel_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cell-m", type=float, help="horizontal cell size, metres (service default 10)")
    p.add_argument("--dz-m", type=float, help="voxel height, metres (service default 10)")
    p.add_argument("--z-max-m", type=float, help="ceiling of the voxel grid, metres (service default 200)")
    p.add_argument("--clearance-m", type=float, help="clearance kept above the terrain, metres (default 10)")
    p.add_argument("--side-rule", choices=["paper", "max8"], help="how neighbouring cells block a voxel")
    p.add_argument("--max-agl-m", type=float, help="ceiling above ground level, metres (default none)")


def _add_plan_flags(p: argparse.ArgumentParser, *, transit: bool = True) -> None:
    """The plan options of ``downwind plan`` (the defaults of ``batch`` and ``matrix``); ``transit``
    adds those that only a plan has (``--path``, ``--compare-classic``)."""
    p.add_argument(
        "--wind",
        type=_wind,
        help="wind series 'T:WX,WY,WZ;T:...' (T in seconds after departure; W in m/s east, north, up: "
        "the direction the air moves TO) or 'T:SPEED@FROM;...' as forecasts give it (m/s @ the "
        "direction it comes FROM, degrees clockwise from north: '0:5@270;600:8@250' is 5 m/s from the "
        "west, then 8 m/s from the west-south-west at 10 min); one constant 'WX,WY,WZ' or 'SPEED@FROM'; "
        "default calm",
    )
    p.add_argument(
        "--interpolation",
        choices=["step", "linear"],
        default="step",
        help="wind between samples: held (step) or linear",
    )
    p.add_argument(
        "--shear",
        help="the --wind samples hold at 10 m above the ground and grow with height: a power-law "
        "exponent ('0.14', open farmland 1/7), 'power:ALPHA' or 'log:Z0_M' (roughness length, m)",
    )
    p.add_argument(
        "--wind-id", help="plan in a gridded wind field stored with 'downwind wind upload' (w_...)"
    )
    p.add_argument(
        "--depart-at",
        help="departure time (ISO 8601, UTC, e.g. 2026-06-01T10:30:00Z) of a --wind-id field with "
        "absolute times",
    )
    p.add_argument(
        "--lambda",
        dest="lambdas",
        type=_lambdas,
        help="weights 'L1,L2' (dimensionless, summing to 1) of distance energy and wind cost",
    )
    p.add_argument(
        "--objective",
        choices=["weighted", "time", "distance", "energy"],
        help="time (min flight time, s; the service's default), energy (min energy, Wh: needs an "
        "energy model, e.g. --profile), weighted (the paper's G+H with --lambda) or distance (min "
        "track, m)",
    )
    p.add_argument("--heuristic", choices=["paper", "admissible"], help="weighted objective's heuristic")
    p.add_argument("--wind-cost", choices=["paper", "energy_scaled"], help="scale of the wind term")
    p.add_argument(
        "--neighborhood", choices=["forward17", "full26"], help="search moves (count of neighbours)"
    )
    p.add_argument("--flight-model", choices=["wind_triangle", "paper"], help="ground-speed model")
    p.add_argument(
        "--airspeed-mps",
        type=_airspeeds,
        help="UAV airspeed, m/s (service default 6); a choice 'V1,V2,...' or a range 'MIN:MAX[:STEP]' "
        "plans at each and keeps the best (--airspeed-select)",
    )
    p.add_argument(
        "--airspeed-select",
        choices=["energy", "time"],
        help="with several airspeeds, keep the least energy (the default, with an energy model) or time",
    )
    p.add_argument("--r1-j-per-m", type=float, help="horizontal distance energy, J/m (default 106)")
    p.add_argument("--r2-j-per-m", type=float, help="vertical distance energy, J/m (default 340)")
    p.add_argument("--power-w", type=float, help="UAV power draw, W; gives energy_j = power * time")
    p.add_argument(
        "--profile",
        choices=["zeng2019_quad", "spraying_hex_40kg"],
        help="a named aircraft (mass, power curve, cruise airspeed, climb limits); its energy model "
        "gives energy_wh and the energy objective",
    )
    p.add_argument(
        "--battery-wh",
        type=float,
        help="the battery's energy left for the transit, Wh: the plan says whether it fits (with an "
        "energy model, e.g. --profile)",
    )
    p.add_argument(
        "--reserve-pct", type=float, help="share of --battery-wh to keep on arrival, %% (default 20)"
    )
    if not transit:
        return
    p.add_argument(
        "--path",
        choices=["legs", "waypoints", "voxels"],
        help="straight legs (the default), the lattice path's turning points, or every voxel",
    )
    p.add_argument(
        "--compare-classic",
        action="store_true",
        help="also run the classic A* and print the savings against it, %%",
    )


def _add_fleet_flags(p: argparse.ArgumentParser, what: str) -> None:
    """Options shared by ``batch`` and ``matrix``."""
    p.add_argument("--max-expansions", type=int, help="budget of each search, expansions (service default)")
    p.add_argument("--deadline-s", type=float, help="time budget of each search, seconds (service default)")
    p.add_argument(
        "--sync",
        action="store_true",
        help="one synchronous call (no progress bar) instead of an async job polled for its progress",
    )
    p.add_argument(
        "--poll-s", type=float, default=0.5, help="seconds between polls of the async job (default 0.5)"
    )
    p.add_argument(
        "--out",
        type=Path,
        help=f"write the {what}: FILE.csv (a table) or FILE.json (the API's JSON body); "
        "default: a table on a terminal, else CSV on standard output",
    )
    p.add_argument("--json", action="store_true", help="print the API's JSON body instead of the table")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``downwind`` (exposed for tests and docs)."""
    parser = argparse.ArgumentParser(
        prog="downwind", description="Client of the Downwind wind-aware UAV transit planner (API v1)."
    )
    parser.add_argument("--url", help=f"service root URL (default $DOWNWIND_URL, else {DEFAULT_BASE_URL})")
    parser.add_argument("--api-key", help="API key (default $DOWNWIND_API_KEY)")
    parser.add_argument(
        "--timeout", type=float, default=60.0, help="per-request timeout, seconds (default 60)"
    )
    parser.add_argument(
        "--max-retries", type=int, default=2, help="retries of a 503 answer, count (default 2)"
    )
    parser.add_argument(
        "--progress",
        dest="progress",
        action="store_true",
        default=None,
        help="always show progress bars on stderr (default: only on a terminal)",
    )
    parser.add_argument("--version", action="version", version=f"downwind {version('downwind-client')}")
    parser.add_argument(
        "--no-progress", dest="progress", action="store_false", help="never show progress bars"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sub.add_parser("health", help="check that the service is alive (GET /healthz)")
    sub.add_parser(
        "region",
        help="the service's region (GET /v1/region): CRS, bounds in lon/lat, resolution, voxel settings",
    )

    terrain = sub.add_parser("terrain", help="upload, show or delete terrains")
    tsub = terrain.add_subparsers(dest="terrain_command", required=True, metavar="ACTION")
    up = tsub.add_parser("upload", help="voxelise a height field: .npy, .json, .asc or .tif (metres)")
    up.add_argument("file", type=Path, help="height field file; heights in metres, rows south to north")
    _add_voxel_flags(up)
    up.add_argument(
        "--resampling",
        help="DEM only: resampling method when --cell-m changes the cell or the DEM is reprojected "
        "(bilinear, nearest, cubic, average, ...; service default bilinear)",
    )
    up.add_argument("--crs", help="DEM only: CRS of a file without one, e.g. EPSG:4326")
    up.add_argument(
        "--nofly",
        type=Path,
        help="JSON file with a list of no-fly volumes (polygon, crs lonlat|terrain|local, floor_m, "
        "ceiling_m in metres, ref agl|amsl)",
    )
    show = tsub.add_parser("show", help="a terrain's metadata")
    show.add_argument("terrain_id", help="terrain id (t_...)")
    delete = tsub.add_parser("delete", help="delete a terrain")
    delete.add_argument("terrain_id", help="terrain id (t_...)")

    wind = sub.add_parser("wind", help="upload or show gridded wind fields")
    wsub = wind.add_subparsers(dest="wind_command", required=True, metavar="ACTION")
    wup = wsub.add_parser("upload", help="store a wind field: .json, NetCDF (.nc) or GRIB (.grib2)")
    wup.add_argument("file", type=Path, help="wind field file (u, v in m/s at heights above the ground)")
    wshow = wsub.add_parser("show", help="a wind field's description")
    wshow.add_argument("wind_id", help="wind id (w_...)")

    pl = sub.add_parser("plan", help="plan a transit and print its metrics")
    pl.add_argument(
        "--terrain",
        help="terrain id (t_...) from `downwind terrain upload`; without it the plan is on the "
        "service's region (`downwind region`), with --from and --to",
    )
    pl.add_argument("--start", type=_triple, help="start voxel index i,j,k (0-based cells, x,y,z order)")
    pl.add_argument("--goal", type=_triple, help="goal voxel index i,j,k (0-based cells, x,y,z order)")
    pl.add_argument("--from", dest="from_lonlat", type=_lonlat, help="start as LON,LAT (degrees, WGS 84)")
    pl.add_argument("--to", dest="to_lonlat", type=_lonlat, help="goal as LON,LAT (degrees, WGS 84)")
    pl.add_argument(
        "--alt", type=float, default=30.0, help="altitude of --from and --to, metres (default 30)"
    )
    pl.add_argument(
        "--alt-ref",
        choices=["agl", "amsl"],
        default="agl",
        help="--alt above the ground (agl, default) or above the datum (amsl)",
    )
    _add_plan_flags(pl)
    pl.add_argument(
        "--out", type=Path, help="write the plan: FILE.json (the API's JSON) or FILE.geojson (GeoJSON export)"
    )
    pl.add_argument(
        "--batch",
        type=Path,
        help="JSON Lines file, one plan body per line (start, goal and any plan field; "
        "terrain_id defaults to --terrain); writes JSON Lines results to --out or stdout",
    )
    pl.add_argument("--json", action="store_true", help="print the plan JSON instead of the table")

    ba = sub.add_parser(
        "batch",
        help="plan many transits from a CSV, one per row (POST /v1/plans/batch); results as CSV or JSON",
        description="Plan one transit per CSV row. Columns: id (optional; default the row number); "
        "the start as start_i,start_j,start_k (voxel index), start_x_m,start_y_m,start_z_m (metres) or "
        "start_lon,start_lat,start_alt_m[,start_alt_ref] (degrees, metres, agl|amsl); the goal likewise "
        "with goal_; and optional per-row overrides named like the plan fields: "
        + ", ".join(_tables.OVERRIDE_COLUMNS)
        + ' (an empty cell takes the flag\'s default; airspeed_mps a number, a quoted choice "V1,V2,..." '
        "or a range MIN:MAX[:STEP], as --airspeed-mps). The CSV output has "
        + ",".join(_tables.BATCH_COLUMNS)
        + ", with energy_wh (Wh) and airspeed_mps (the one planned, where an item chose between several) "
        "before code where the results have them. Exit 0 when every item planned, 1 when some failed, "
        "2 for a bad file (nothing is sent).",
    )
    ba.add_argument("file", type=Path, help="CSV file, one transit per row (see above)")
    ba.add_argument("--terrain", required=True, help="terrain id (t_...) from `downwind terrain upload`")
    _add_plan_flags(ba)
    ba.add_argument(
        "--detail",
        choices=["full", "summary"],
        default="full",
        help="full plans (waypoints too, for --out FILE.json) or their id, metrics and search only",
    )
    _add_fleet_flags(ba, "results")

    mx = sub.add_parser(
        "matrix",
        help="flight time, distance energy and length between points from a CSV (POST /v1/matrix)",
        description="Every pair of the points in POINTS.csv (or POINTS.csv to --destinations OTHER.csv). "
        "Columns: id (optional; default the row number) and i,j,k (voxel index), x_m,y_m,z_m (metres) or "
        "lon,lat,alt_m[,alt_ref] (degrees, metres, agl|amsl). The CSV output has one row per pair: "
        + ",".join(_tables.MATRIX_COLUMNS)
        + " (s, J, m; empty figures and a code where a pair has no path), with energy_wh (Wh) "
        "before code for an aircraft with an energy model and airspeed_mps (the one each pair chose) "
        "for several airspeeds.",
    )
    mx.add_argument("file", type=Path, help="CSV of points: the sources (and the destinations)")
    mx.add_argument("--terrain", required=True, help="terrain id (t_...) from `downwind terrain upload`")
    mx.add_argument("--destinations", type=Path, help="CSV of destination points (default: FILE's points)")
    _add_plan_flags(mx, transit=False)
    mx.add_argument(
        "--method",
        choices=["auto", "pairwise"],
        default="auto",
        help="auto: one-to-many searches where exact; pairwise: one search per pair (for comparison)",
    )
    mx.add_argument(
        "--path",
        choices=["waypoints", "legs"],
        help="what each pair measures: the lattice path (the default) or the straight legs flown",
    )
    _add_fleet_flags(mx, "matrix")

    ex = sub.add_parser("export", help="write a plan in another tool's format (GET /v1/plans/{id}/export)")
    ex.add_argument("plan_id", help="plan id (p_...) from `downwind plan`")
    ex.add_argument(
        "--format",
        choices=["geojson", "qgc-plan", "wpl", "kml"],
        default="geojson",
        help="geojson (any terrain), qgc-plan (QGroundControl .plan), wpl (QGC WPL 110 for Mission "
        "Planner/ArduPilot) or kml; all but geojson need a georeferenced terrain",
    )
    ex.add_argument("-o", "--out", type=Path, help="file to write (default: standard output)")

    vw = sub.add_parser(
        "view",
        help="open a plan in the browser (GET /v1/plans/{id}/view): terrain, track, wind, profile, figures",
    )
    vw.add_argument("plan_id", help="plan id (p_...) from `downwind plan`")
    vw.add_argument(
        "--compare-classic", action="store_true", help="draw the paper's classic A* path beside it"
    )
    vw.add_argument(
        "-o", "--out", type=Path, help="HTML file to write (default: PLAN_ID.html); it opens offline"
    )
    vw.add_argument("--no-open", action="store_true", help="only write the file, do not open a browser")

    pt = sub.add_parser(
        "plot", help="draw a plan: hillshaded map coloured by ground speed, and altitude profile"
    )
    pt.add_argument("plan_file", type=Path, help="plan JSON written by `downwind plan --out FILE.json`")
    pt.add_argument("--terrain", help="terrain id; its metadata gives cell_m, dz_m and clearance_m (metres)")
    pt.add_argument(
        "--heights",
        type=Path,
        help="the terrain's height field (.npy, .json, .asc; metres); needed until the "
        "service serves heights",
    )
    pt.add_argument("--cell-m", type=float, help="horizontal cell size, metres (default: terrain's, else 10)")
    pt.add_argument(
        "--clearance-m",
        type=float,
        help="clearance line height above terrain, metres (default: terrain's, else 10)",
    )
    pt.add_argument(
        "--no-classic",
        action="store_true",
        help="for a plan made with --compare-classic, do not re-plan and draw the classic A* path",
    )
    pt.add_argument("-o", "--output", type=Path, default=Path("plan.png"), help="PNG file to write")
    pt.add_argument("--width-px", type=int, default=1400, help="image width, pixels (default 1400)")
    pt.add_argument("--height-px", type=int, default=600, help="image height, pixels (default 600)")
    return parser


def _progress(wanted: bool | None, description: str, unit: str = "bytes") -> Any:  # -> rich Progress or None
    """A progress bar on stderr (``unit`` "bytes" or "items"); ``wanted`` None means
    "if stderr is a terminal".  None when disabled."""
    if wanted is None:
        wanted = sys.stderr.isatty()
    if not wanted:
        return None
    from rich.progress import (
        BarColumn,
        DownloadColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    count = DownloadColumn() if unit == "bytes" else MofNCompleteColumn()
    from rich.console import Console

    return Progress(
        TextColumn(description),
        BarColumn(),
        count,
        TimeRemainingColumn(),
        console=Console(stderr=True, force_terminal=True, highlight=False),
    )


def _console(stderr: bool = False) -> Any:
    from rich.console import Console

    return Console(stderr=stderr, highlight=False)


def _fmt(value: Any, digits: int = 2) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:,.{digits}f}"
    return str(value)


METRIC_ROWS = [
    ("length_m", "track length", "m"),
    ("flight_time_s", "flight time", "s"),
    ("distance_energy_j", "distance energy", "J"),
    ("energy_j", "energy", "J"),
    ("energy_wh", "energy", "Wh"),
    ("wind_cost", "wind cost", "-"),
    ("climb_m", "climb", "m"),
    ("descent_m", "descent", "m"),
]
SAVINGS_KEYS = {"length_m": "length", "distance_energy_j": "energy", "flight_time_s": "time"}


def metrics_table(plan: Mapping[str, Any]) -> Any:
    """A rich Table of the plan's metrics, with classic A* and savings (%) columns if present."""
    from rich.table import Table

    classic = plan.get("classic") or None
    table = Table(title=f"plan {plan.get('plan_id', '?')}  ({plan.get('objective', '?')})")
    table.add_column("metric")
    table.add_column("unit")
    table.add_column("planned", justify="right")
    if classic:
        table.add_column("classic A*", justify="right")
        table.add_column("saving %", justify="right")
    search = plan.get("search") or {}
    if search:
        table.caption = (
            f"{len(plan.get('waypoints') or [])} waypoints; search: {search.get('expanded', '?')} expansions "
            f"in {_fmt(search.get('elapsed_ms'), 1)} ms ({search.get('neighborhood', '?')})"
        )
    metrics = plan.get("metrics") or {}
    for key, label, unit in METRIC_ROWS:
        row = [label, unit, _fmt(metrics.get(key))]
        if classic:
            row.append(_fmt((classic.get("metrics") or {}).get(key)))
            saving = (classic.get("savings_pct") or {}).get(SAVINGS_KEYS.get(key, ""))
            row.append(_fmt(saving) if key in SAVINGS_KEYS else "")
        table.add_row(*row)
    return table


def plan_notes(plan: Mapping[str, Any]) -> list[Any]:
    """What a plan adds below its metrics: whether it fits the battery, and the table of airspeeds."""
    out: list[Any] = []
    battery = plan.get("battery")
    if battery:
        hover = battery.get("margin_hover_min")
        minutes = "" if hover is None else f", {abs(hover):.1f} min of hover"
        if battery["feasible"]:
            out.append(
                f"battery: fits, {battery['margin_wh']:.1f} Wh{minutes} to spare above the "
                f"{battery['reserve_pct']:g} % reserve "
                f"({battery['usable_wh']:.1f} of {battery['battery_wh']:.1f} Wh usable)"
            )
        else:
            out.append(
                f"battery: does NOT fit, {-battery['margin_wh']:.1f} Wh{minutes} short of the "
                f"{battery['usable_wh']:.1f} Wh usable above the {battery['reserve_pct']:g} % reserve"
            )
    rows = plan.get("airspeeds")
    if rows:
        from rich.table import Table

        table = Table(title="airspeeds")
        for column in ("airspeed m/s", "flight time s", "energy Wh", "chosen saves %", ""):
            table.add_column(column, justify="right")
        for row in rows:
            table.add_row(
                _fmt(row["airspeed_mps"], 1),
                _fmt(row.get("flight_time_s"), 1),
                _fmt(row.get("energy_wh"), 2),
                _fmt(row.get("saving_pct"), 1),
                "chosen" if row.get("chosen") else (row.get("problem") or ""),
            )
        out.append(table)
    return out


def _client(args: argparse.Namespace) -> Client:
    return Client(args.url, api_key=args.api_key, timeout=args.timeout, max_retries=args.max_retries)


def _cmd_health(args: argparse.Namespace) -> int:
    with _client(args) as dw:
        print(json.dumps(dw.health()))
    return 0


def _cmd_region(args: argparse.Namespace) -> int:
    with _client(args) as dw:
        print(json.dumps(dw.region(), indent=2))
    return 0


def _cmd_terrain(args: argparse.Namespace) -> int:
    with _client(args) as dw:
        if args.terrain_command == "upload":
            params = dict(
                cell_m=args.cell_m,
                dz_m=args.dz_m,
                z_max_m=args.z_max_m,
                clearance_m=args.clearance_m,
                side_rule=args.side_rule,
                max_agl_m=args.max_agl_m,
                resampling=args.resampling,
                crs=args.crs,
                nofly=json.loads(args.nofly.read_text()) if args.nofly is not None else None,
            )
            bar = _progress(args.progress, f"uploading {args.file.name}")
            if bar is None:
                info = dw.upload_terrain_file(args.file, **params)
            else:
                with bar:
                    task = bar.add_task("upload", total=None)
                    info = dw.upload_terrain_file(
                        args.file,
                        **params,
                        progress=lambda sent, total: bar.update(task, completed=sent, total=total),
                    )
        elif args.terrain_command == "show":
            info = dw.get_terrain(args.terrain_id)
        else:
            dw.delete_terrain(args.terrain_id)
            print(f"deleted {args.terrain_id}", file=sys.stderr)
            return 0
    print(json.dumps(info, indent=2))
    return 0


def _cmd_wind(args: argparse.Namespace) -> int:
    with _client(args) as dw:
        if args.wind_command == "upload":
            info = dw.upload_wind_file(args.file)
        else:
            info = dw.get_wind(args.wind_id)
    print(json.dumps(info, indent=2))
    return 0


def _plan_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    return dict(
        wind=args.wind,
        interpolation=args.interpolation,
        shear=args.shear,
        wind_id=args.wind_id,
        depart_at=args.depart_at,
        objective=args.objective,
        lambdas=args.lambdas,
        heuristic=args.heuristic,
        wind_cost=args.wind_cost,
        neighborhood=args.neighborhood,
        flight_model=args.flight_model,
        airspeed_mps=args.airspeed_mps,
        r1_j_per_m=args.r1_j_per_m,
        r2_j_per_m=args.r2_j_per_m,
        power_w=args.power_w,
        aircraft=_aircraft_fields(args),
        compare_classic=True if getattr(args, "compare_classic", False) else None,
        path=getattr(args, "path", None),
    )


def _aircraft_fields(args: argparse.Namespace) -> dict[str, Any] | None:
    """The ``aircraft`` fields the options give beside the airspeed and the distance energy's."""
    fields = {
        name: value
        for name, value in (
            ("profile", args.profile),
            ("airspeed_select", args.airspeed_select),
            ("battery_wh", args.battery_wh),
            ("reserve_pct", args.reserve_pct),
        )
        if value is not None
    }
    return fields or None


def _lonlat_point(lonlat: list[float], args: argparse.Namespace) -> dict[str, Any]:
    """``--from``/``--to`` (``[lon, lat]``, as :func:`_bodies.parse_lonlat` returns it) at ``--alt``."""
    lon, lat = lonlat
    return _bodies.lonlat_point(lon, lat, args.alt, args.alt_ref)


def _cmd_plan(args: argparse.Namespace) -> int:
    if args.batch is not None:
        return _cmd_plan_batch(args)
    start = args.start if args.from_lonlat is None else _lonlat_point(args.from_lonlat, args)
    goal = args.goal if args.to_lonlat is None else _lonlat_point(args.to_lonlat, args)
    if start is None or goal is None:
        print(
            "downwind plan: give the start (--start I,J,K or --from LON,LAT) and the goal (--goal I,J,K or "
            "--to LON,LAT), or --batch FILE",
            file=sys.stderr,
        )
        return EXIT_USAGE
    if args.terrain is None and (args.start is not None or args.goal is not None):
        print("downwind plan: --start/--goal are voxel indices of a terrain: give --terrain", file=sys.stderr)
        return EXIT_USAGE
    with _client(args) as dw:
        result = dw.plan(args.terrain, start, goal, **_plan_kwargs(args))
        if args.out is not None:
            if args.out.suffix.lower() == ".geojson":
                try:
                    geojson = dw.export_plan(result["plan_id"], "geojson")
                except NotFoundError as exc:
                    if exc.code != "not_found":
                        raise
                    raise DownwindError(
                        f"planned {result['plan_id']}, but this service has no GeoJSON export "
                        "(GET /v1/plans/{id}/export); use --out FILE.json",
                        code=exc.code,
                        status=exc.status,
                    ) from exc
                args.out.write_text(geojson)
            else:
                args.out.write_text(json.dumps(result, indent=2))
            print(f"wrote {args.out}", file=sys.stderr)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        console = _console()
        console.print(metrics_table(result))
        for line in plan_notes(result):
            console.print(line)
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    with _client(args) as dw:
        text = dw.export_plan(args.plan_id, args.format)
    if args.out is None:
        sys.stdout.write(text if text.endswith("\n") else text + "\n")
    else:
        args.out.write_text(text)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


def _cmd_view(args: argparse.Namespace) -> int:
    with _client(args) as dw:
        page = dw.view(args.plan_id, compare_classic=args.compare_classic, standalone=True)
    out = args.out or Path(f"{args.plan_id}.html")
    out.write_text(page, encoding="utf-8")
    print(f"wrote {out}", file=sys.stderr)
    if not args.no_open:
        import webbrowser

        webbrowser.open(out.resolve().as_uri())
    return 0


def _cmd_plan_batch(args: argparse.Namespace) -> int:
    lines = [ln for ln in args.batch.read_text().splitlines() if ln.strip()]
    defaults = {
        k: v
        for k, v in _bodies.plan_body(args.terrain, (0, 0, 0), (0, 0, 0), **_plan_kwargs(args)).items()
        if k not in ("start", "goal")
    }
    out = args.out.open("w") if args.out is not None else sys.stdout
    failures = 0
    bar = _progress(args.progress, "planning", unit="items")
    try:
        with _client(args) as dw:
            if bar is not None:
                bar.start()
                task = bar.add_task("plans", total=len(lines))
            for n, line in enumerate(lines):
                body = {**defaults, **json.loads(line)}
                item_id = body.pop("id", n)
                try:
                    record: dict[str, Any] = {"id": item_id, "plan": dw.plan_request(body)}
                except DownwindError as exc:
                    if exc.status is None:
                        raise  # the service is gone: stop, do not mark every item failed
                    failures += 1
                    record = {
                        "id": item_id,
                        "error": {"code": exc.code, "status": exc.status, "detail": exc.detail},
                    }
                out.write(json.dumps(record) + "\n")
                if bar is not None:
                    bar.update(task, completed=n + 1)
    finally:
        if bar is not None:
            bar.stop()
        if out is not sys.stdout:
            out.close()
    print(f"{len(lines) - failures} planned, {failures} failed", file=sys.stderr)
    return 0 if failures == 0 else EXIT_ERROR


def _fleet_fields(args: argparse.Namespace) -> dict[str, Any]:
    """The flags' plan fields in API form (the batch's defaults, or the matrix's fields)."""
    fields = _bodies.plan_fields(**_plan_kwargs(args))
    if args.max_expansions is not None:
        fields["max_expansions"] = args.max_expansions
    if args.deadline_s is not None:
        fields["deadline_s"] = args.deadline_s
    return fields


def _out_kind(args: argparse.Namespace) -> str | None:
    """``csv``/``json`` for --out, None without; a usage error for another suffix."""
    if args.out is None:
        return None
    kind = args.out.suffix.lower().lstrip(".")
    if kind not in ("csv", "json"):
        raise _Usage(f"--out {args.out}: write FILE.csv or FILE.json")
    return kind


class _Usage(Exception):
    """A bad command line or input file: exit 2, nothing sent."""


def _read_input(read: Callable[..., _T], path: Path, *extra: Any) -> _T:
    """``read(path, *extra)``, with a file that is missing, unreadable or not UTF-8 text as a usage
    error: exit 2, as the batch and matrix help promise for a bad file, and nothing sent."""
    try:
        return read(path, *extra)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise _Usage(f"cannot read {path}: {reason}") from exc


def _plot_extra_missing() -> str | None:
    """Why ``downwind plot`` cannot draw here (numpy or matplotlib absent), or None when it can."""
    missing = []
    for name in ("numpy", "matplotlib"):
        try:
            importlib.import_module(name)
        except ImportError:
            missing.append(name)
    if not missing:
        return None
    return (
        f"downwind plot needs {' and '.join(missing)}, which the client installs only with its plot "
        "extra: pip install 'downwind-client[plot]' "
        "(from a checkout: pip install -e './clients/python[plot]')"
    )


def _wait(dw: Client, job: Mapping[str, Any], args: argparse.Namespace, label: str) -> Any:
    """Poll an async job to its end, with a progress bar fed by ``wait_for_job``; Ctrl-C cancels it."""
    if "job_id" not in job:  # a service that answered at once
        return job
    print(f"job {job['job_id']} {job.get('state', 'queued')}", file=sys.stderr)
    bar = _progress(args.progress, label, unit="items")
    task = None
    if bar is not None:
        bar.start()
        task = bar.add_task(label, total=(job.get("progress") or {}).get("total"))

    def on_progress(done: int, total: int, state: str) -> None:
        if bar is not None:
            bar.update(task, completed=done, total=total)

    try:
        return dw.wait_for_job(job, poll_s=args.poll_s, on_progress=on_progress)
    except KeyboardInterrupt:
        if bar is not None:
            bar.stop()
            bar = None
        try:
            dw.cancel_job(job)
            print(f"downwind: interrupted; cancelled job {job['job_id']}", file=sys.stderr)
        except DownwindError as exc:
            print(
                f"downwind: interrupted; job {job['job_id']} could not be cancelled: {exc}", file=sys.stderr
            )
        raise
    finally:
        if bar is not None:
            bar.stop()


def _emit(
    args: argparse.Namespace, body: Any, columns: Sequence[str], rows: list[dict[str, Any]], title: str
) -> None:
    """Write the result to --out (CSV or JSON by suffix), else print it: JSON with --json, a table
    on a terminal, CSV otherwise."""
    kind = _out_kind(args)
    if kind == "json":
        args.out.write_text(json.dumps(body, indent=2))
    elif kind == "csv":
        _tables.write_csv(args.out, columns, rows)
    if kind is not None:
        print(f"wrote {args.out}", file=sys.stderr)
    elif args.json:
        print(json.dumps(body, indent=2))
    elif sys.stdout.isatty():
        _console().print(_rows_table(title, columns, rows))
    else:
        _tables.write_csv(sys.stdout, columns, rows)


def _rows_table(title: str, columns: Sequence[str], rows: list[dict[str, Any]]) -> Any:
    from rich.table import Table

    table = Table(title=title)
    for c in columns:
        table.add_column(c, justify="right" if c.endswith(("_m", "_s", "_j")) else "left")
    for row in rows:
        table.add_row(*(_fmt(row.get(c)) if row.get(c) is not None else "" for c in columns))
    return table


def _cmd_batch(args: argparse.Namespace) -> int:
    _out_kind(args)
    defaults = _fleet_fields(args)
    items = _read_input(_tables.read_transits, args.file, defaults)
    with _client(args) as dw:
        if args.sync:
            result: Any = dw.plan_batch(args.terrain, items, defaults=defaults, detail=args.detail)
        else:
            job = dw.plan_batch(args.terrain, items, defaults=defaults, detail=args.detail, async_=True)
            result = _wait(dw, job, args, "planning")
    rows = _tables.batch_rows(result)
    _emit(args, result, _tables.batch_columns(result), rows, f"batch on {args.terrain}")
    failed = [r for r in rows if not r["ok"]]
    print(f"{len(rows) - len(failed)} planned, {len(failed)} failed", file=sys.stderr)
    if not failed:
        return 0
    print(f"downwind: {len(failed)} of {len(rows)} items failed:", file=sys.stderr)
    for r in failed[:10]:
        print(f"  {r['id']}: {r['code']}: {r['detail']}", file=sys.stderr)
    if len(failed) > 10:
        print(f"  ... and {len(failed) - 10} more (see code and detail in the results)", file=sys.stderr)
    return EXIT_ERROR


def _cmd_matrix(args: argparse.Namespace) -> int:
    _out_kind(args)
    fields = _fleet_fields(args)
    source_ids, sources = _read_input(_tables.read_points, args.file)
    if args.destinations is not None:
        destination_ids, destinations = _read_input(_tables.read_points, args.destinations)
        where: dict[str, Any] = {"sources": sources, "destinations": destinations}
    else:
        destination_ids = source_ids
        where = {"points": sources}
    with _client(args) as dw:
        if args.sync:
            result: Any = dw.matrix(args.terrain, method=args.method, extra=fields, **where)
        else:
            job = dw.matrix(args.terrain, method=args.method, async_=True, extra=fields, **where)
            result = _wait(dw, job, args, "matrix")
    rows = _tables.matrix_rows(result, source_ids, destination_ids)
    _emit(args, result, _tables.matrix_columns(result), rows, f"matrix on {args.terrain}")
    missing = len(result.get("unreachable") or [])
    print(
        f"{len(source_ids)} x {len(destination_ids)} pairs, {missing} without a result; "
        f"method {result.get('method')}, {result.get('searches')} searches, "
        f"{_fmt(result.get('elapsed_ms'), 0)} ms",
        file=sys.stderr,
    )
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    missing = _plot_extra_missing()
    if missing is not None:
        print(f"downwind: {missing}", file=sys.stderr)
        return EXIT_ERROR
    from downwind_client import plot

    plan = json.loads(args.plan_file.read_text())
    meta: dict[str, Any] = {}
    heights: Any = None
    if args.terrain or args.heights is None:
        terrain_id = args.terrain or plan.get("terrain_id")
        with _client(args) as dw:
            meta = dict(dw.get_terrain(terrain_id))
            if args.heights is None:
                try:
                    heights = dw.get_terrain_heights(terrain_id)
                except NotFoundError as exc:
                    if exc.code != "not_found":
                        raise
                    # The route itself is missing: api.md v1 serves terrain metadata only.
                    raise DownwindError(
                        "this service does not serve terrain heights "
                        "(GET /v1/terrains/{id}/heights); pass --heights FILE",
                        code=exc.code,
                        status=exc.status,
                    ) from exc
    if args.heights is not None:
        heights = plot.load_heights(args.heights)
    classic = None
    if plan.get("classic") is not None and not args.no_classic:
        # The plan holds the classic A*'s figures, not its path: plan that path again to draw it.
        with _client(args) as dw:
            classic = dict(dw.plan_request(plot.classic_request(plan)))
    cell_m = args.cell_m or meta.get("cell_m") or 10.0
    clearance_m = args.clearance_m if args.clearance_m is not None else meta.get("clearance_m", 10.0)
    plot.plot_plan(
        plan,
        heights,
        cell_m=float(cell_m),
        clearance_m=float(clearance_m),
        out=args.output,
        width_px=args.width_px,
        height_px=args.height_px,
        classic=classic,
    )
    print(f"wrote {args.output}", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``downwind``; returns the exit status (0 ok, 1 API error or failed items, 2 usage or a bad
    input file, 130 interrupted)."""
    args = build_parser().parse_args(argv)
    handlers = {
        "health": _cmd_health,
        "region": _cmd_region,
        "terrain": _cmd_terrain,
        "wind": _cmd_wind,
        "plan": _cmd_plan,
        "batch": _cmd_batch,
        "matrix": _cmd_matrix,
        "plot": _cmd_plot,
        "export": _cmd_export,
        "view": _cmd_view,
    }
    try:
        return handlers[args.command](args)
    except (_Usage, _tables.TableError) as exc:
        print(f"downwind {args.command}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except DownwindError as exc:
        print(f"downwind: {exc}", file=sys.stderr)
        for err in getattr(exc, "errors", []) or []:
            print(f"  {err.get('loc')}: {err.get('msg')}", file=sys.stderr)
        return EXIT_ERROR
    except (OSError, ValueError) as exc:
        print(f"downwind: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
