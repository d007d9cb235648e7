"""CSV tables of the fleet commands: transits and points in, results and matrices out.

Reading checks every row before anything is sent: a missing or unreadable
value is a :class:`TableError` that names the file, the row and the column.
Pure functions over files and strings; no network.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from downwind_client import _bodies

__all__ = [
    "BATCH_COLUMNS",
    "csv_text",
    "MATRIX_COLUMNS",
    "OVERRIDE_COLUMNS",
    "TableError",
    "batch_columns",
    "batch_rows",
    "matrix_columns",
    "matrix_rows",
    "read_points",
    "read_transits",
    "write_csv",
]

#: The forms of a point: ``(columns, kind)``; a lon/lat point may add ``alt_ref``.
POINT_FORMS: tuple[tuple[tuple[str, str, str], str], ...] = (
    (("i", "j", "k"), "index"),
    (("x_m", "y_m", "z_m"), "position_m"),
    (("lon", "lat", "alt_m"), "lonlat"),
)
ALT_REFS = ("agl", "amsl")

BATCH_COLUMNS = ("id", "ok", "plan_id", "length_m", "flight_time_s", "distance_energy_j", "code", "detail")
MATRIX_COLUMNS = ("source", "destination", "flight_time_s", "distance_energy_j", "length_m", "code")

_CHOICES = {
    "objective": ("weighted", "time", "distance", "energy"),
    "heuristic": ("paper", "admissible"),
    "wind_cost": ("paper", "energy_scaled"),
    "neighborhood": ("forward17", "full26"),
    "flight_model": ("wind_triangle", "paper"),
    "path": ("legs", "waypoints", "voxels"),
    "interpolation": ("step", "linear"),
}
#: The aircraft's number columns; ``airspeed_mps`` may also be a choice or a range.
_AIRCRAFT_NUMBERS = ("r1_j_per_m", "r2_j_per_m", "power_w")
_TRUE, _FALSE = ("true", "1", "yes", "y"), ("false", "0", "no", "n")

#: Per-row override columns of ``downwind batch``, named like the plan fields (units as there).
OVERRIDE_COLUMNS = (
    *_CHOICES,
    "lambda1",
    "lambda2",
    "airspeed_mps",
    *_AIRCRAFT_NUMBERS,
    "wind",
    "compare_classic",
    "max_expansions",
    "deadline_s",
)


class TableError(ValueError):
    """A CSV that cannot become a request; the message names the file, row and column."""


class _Row:
    """One data row: its 1-based number among the data rows, its line in the file, its cells."""

    def __init__(self, path: Path, number: int, line: int, cells: dict[str, str]) -> None:
        self.path, self.number, self.line, self.cells = path, number, line, cells

    def where(self, column: str | None = None) -> str:
        at = f"{self.path}: row {self.number} (line {self.line})"
        return f"{at}, column {column!r}" if column else at

    def text(self, column: str) -> str:
        return self.cells.get(column, "")

    def number_of(self, column: str, kind: type = float) -> Any:
        text = self.text(column)
        if not text:
            raise TableError(f"{self.where(column)}: empty, a number is needed")
        try:
            value = float(text)
        except ValueError:
            raise TableError(f"{self.where(column)}: {text!r} is not a number") from None
        if not math.isfinite(value):
            raise TableError(f"{self.where(column)}: {text!r} is not a finite number")
        if kind is int:
            if not value.is_integer():
                raise TableError(f"{self.where(column)}: {text!r} is not an integer")
            return int(value)
        return value

    def choice(self, column: str, choices: Sequence[str]) -> str:
        text = self.text(column)
        if text not in choices:
            raise TableError(f"{self.where(column)}: {text!r} is not one of {', '.join(choices)}")
        return text


def _read(
    path: str | os.PathLike[str], known: Callable[[str], bool], what: str
) -> tuple[list[str], list[_Row]]:
    """The header and the non-blank rows of a CSV; unknown or repeated columns are errors."""
    p = Path(path)
    with p.open(newline="", encoding="utf-8-sig") as fh:  # -sig: spreadsheets write a BOM
        reader = csv.reader(fh)
        header: list[str] | None = None
        rows: list[_Row] = []
        for cells in reader:
            if not any(c.strip() for c in cells):
                continue
            if header is None:
                header = [c.strip().lower() for c in cells]
                repeated = sorted({c for c in header if header.count(c) > 1})
                if repeated:
                    raise TableError(f"{p}: column {repeated[0]!r} appears twice in the header")
                unknown = [c for c in header if not known(c)]
                if unknown:
                    raise TableError(f"{p}: unknown column {unknown[0]!r} ({what})")
                continue
            if len(cells) > len(header):
                raise TableError(
                    f"{p}: row {len(rows) + 1} (line {reader.line_num}) has {len(cells)} values, "
                    f"the header {len(header)} columns"
                )
            values = {name: cell.strip() for name, cell in zip(header, cells, strict=False)}
            rows.append(_Row(p, len(rows) + 1, reader.line_num, values))
    if header is None:
        raise TableError(f"{p}: empty file, a header row is needed")
    if not rows:
        raise TableError(f"{p}: a header but no rows")
    return header, rows


def _point_columns(prefix: str) -> set[str]:
    return {prefix + c for cols, _ in POINT_FORMS for c in cols} | {prefix + "alt_ref"}


def _forms_in(header: Sequence[str], prefix: str, p: Path) -> list[tuple[tuple[str, ...], str]]:
    """The point forms whose columns the header has all of (with ``prefix``)."""
    names = set(header)
    forms = [(tuple(prefix + c for c in cols), kind) for cols, kind in POINT_FORMS]
    present = [f for f in forms if all(c in names for c in f[0])]
    if present:
        return present
    partial = [f for f in forms if any(c in names for c in f[0])]
    if partial:
        missing = [c for c in partial[0][0] if c not in names]
        raise TableError(
            f"{p}: no column {missing[0]!r} (beside {', '.join(c for c in partial[0][0] if c in names)})"
        )
    ways = " or ".join(",".join(cols) for cols, _ in forms)
    name = prefix.rstrip("_") or "point"
    raise TableError(f"{p}: no {name} columns: give {ways}")


def _point(row: _Row, forms: Sequence[tuple[tuple[str, ...], str]], prefix: str) -> dict[str, Any]:
    """A row's point as api.md wants it, from the one form whose cells are filled."""
    filled = [f for f in forms if all(row.text(c) for c in f[0])]
    name = prefix.rstrip("_") or "point"
    if len(filled) > 1:
        given = " and ".join(",".join(cols) for cols, _ in filled)
        raise TableError(f"{row.where()}: the {name} is given twice ({given}); fill one")
    if not filled:
        for cols, _ in forms:
            if any(row.text(c) for c in cols):
                empty = next(c for c in cols if not row.text(c))
                raise TableError(f"{row.where(empty)}: empty, a number is needed")
        raise TableError(f"{row.where()}: no {name}; fill {' or '.join(','.join(c) for c, _ in forms)}")
    cols, kind = filled[0]
    if kind == "index":
        return {"index": [row.number_of(c, int) for c in cols]}
    if kind == "position_m":
        return {"position_m": [row.number_of(c) for c in cols]}
    lon, lat, alt = (row.number_of(c) for c in cols)
    point: dict[str, Any] = {"lonlat": [lon, lat], "alt_m": alt}
    if row.text(prefix + "alt_ref"):
        point["alt_ref"] = row.choice(prefix + "alt_ref", ALT_REFS)
    return point


def _ids(rows: Sequence[_Row]) -> list[str]:
    """Each row's ``id``, or its row number; ids are unique and 1-100 characters (docs/fleet.md)."""
    ids: list[str] = []
    seen: dict[str, _Row] = {}
    for row in rows:
        item_id = row.text("id") or str(row.number)
        if len(item_id) > 100:
            raise TableError(f"{row.where('id')}: longer than 100 characters")
        if item_id in seen:
            raise TableError(
                f"{row.where('id')}: {item_id!r} is already the id of row {seen[item_id].number}"
            )
        seen[item_id] = row
        ids.append(item_id)
    return ids


def _overrides(row: _Row, defaults: Mapping[str, Any]) -> dict[str, Any]:
    """A row's plan fields (API form) over ``defaults`` (API form).  An item's field replaces the
    default's whole on the service, so ``aircraft`` and ``wind`` are completed here from the
    defaults: a row's ``power_w`` keeps the default airspeed, its ``interpolation`` the default wind."""
    out: dict[str, Any] = {}
    for name, choices in _CHOICES.items():
        if name != "interpolation" and row.text(name):
            out[name] = row.choice(name, choices)
    l1 = row.number_of("lambda1") if row.text("lambda1") else None
    l2 = row.number_of("lambda2") if row.text("lambda2") else None
    if l1 is not None or l2 is not None:
        l1 = 1.0 - l2 if l1 is None else l1  # type: ignore[operator]
        l2 = 1.0 - l1 if l2 is None else l2
        out["weights"] = {"lambda1": l1, "lambda2": l2}
    aircraft = {name: row.number_of(name) for name in _AIRCRAFT_NUMBERS if row.text(name)}
    if row.text("airspeed_mps"):  # one airspeed, a choice "V1,V2,..." or a range "MIN:MAX[:STEP]"
        try:
            aircraft["airspeed_mps"] = _bodies.parse_airspeeds(row.text("airspeed_mps"))
        except ValueError as exc:
            raise TableError(f"{row.where('airspeed_mps')}: {exc}") from None
    if aircraft:
        out["aircraft"] = {**(defaults.get("aircraft") or {}), **aircraft}
    default_wind = defaults.get("wind") or {}
    interpolation = (
        row.choice("interpolation", _CHOICES["interpolation"])
        if row.text("interpolation")
        else default_wind.get("interpolation", "step")
    )
    if row.text("wind"):
        try:
            samples = _bodies.parse_wind(row.text("wind"))
        except ValueError as exc:
            raise TableError(
                f"{row.where('wind')}: {exc} (write 'T:WX,WY,WZ;T:...', 'T:SPEED@FROM_DEG;...' or 'WX,WY,WZ')"
            ) from None
        out["wind"] = _bodies.wind_body(samples, interpolation)
    elif row.text("interpolation") and default_wind:
        out["wind"] = {**default_wind, "interpolation": interpolation}
    if row.text("compare_classic"):
        flag = row.text("compare_classic").lower()
        if flag not in _TRUE + _FALSE:
            raise TableError(
                f"{row.where('compare_classic')}: {row.text('compare_classic')!r} is not true/false"
            )
        out["compare_classic"] = flag in _TRUE
    if row.text("max_expansions"):
        out["max_expansions"] = row.number_of("max_expansions", int)
    if row.text("deadline_s"):
        out["deadline_s"] = row.number_of("deadline_s")
    return out


def read_transits(
    path: str | os.PathLike[str], defaults: Mapping[str, Any] | None = None
) -> list[dict[str, Any]]:
    """A batch's items from a CSV, one transit per row: ``id`` (optional; default the row
    number), the start and the goal each as ``start_i,start_j,start_k`` (voxel index),
    ``start_x_m,start_y_m,start_z_m`` (metres) or ``start_lon,start_lat,start_alt_m``
    (degrees, metres; optional ``start_alt_ref`` agl|amsl), and optional override columns
    (:data:`OVERRIDE_COLUMNS`; an empty cell takes the default).  ``defaults`` are the
    batch's plan fields (API form), which the overrides complete (see :func:`_overrides`)."""
    point_cols = _point_columns("start_") | _point_columns("goal_")
    header, rows = _read(
        path,
        lambda c: c == "id" or c in point_cols or c in OVERRIDE_COLUMNS,
        "known: id, start_/goal_ point columns, " + ", ".join(OVERRIDE_COLUMNS),
    )
    p = Path(path)
    start_forms, goal_forms = _forms_in(header, "start_", p), _forms_in(header, "goal_", p)
    ids = _ids(rows)
    items = []
    for item_id, row in zip(ids, rows, strict=True):
        items.append(
            {
                "id": item_id,
                "start": _point(row, start_forms, "start_"),
                "goal": _point(row, goal_forms, "goal_"),
                **_overrides(row, defaults or {}),
            }
        )
    return items


def read_points(path: str | os.PathLike[str]) -> tuple[list[str], list[dict[str, Any]]]:
    """Ids and points from a CSV: ``id`` (optional; default the row number) and ``i,j,k``,
    ``x_m,y_m,z_m`` or ``lon,lat,alt_m[,alt_ref]`` (as :func:`read_transits`, without a prefix)."""
    cols = _point_columns("")
    header, rows = _read(
        path, lambda c: c == "id" or c in cols, "known: id, i,j,k, x_m,y_m,z_m, lon,lat,alt_m,alt_ref"
    )
    forms = _forms_in(header, "", Path(path))
    ids = _ids(rows)
    return ids, [_point(row, forms, "") for row in rows]


# -- output ------------------------------------------------------------------------------------------
def batch_columns(results: Mapping[str, Any]) -> tuple[str, ...]:
    """The columns of a batch's results: :data:`BATCH_COLUMNS`, with ``energy_wh`` (Wh) where a
    plan has an energy model and ``airspeed_mps`` (m/s, the one planned) where an item chose between
    several, before ``code``."""
    plans = [r for r in results.get("results") or [] if r.get("ok")]
    extra = tuple(
        name
        for name, present in (
            ("energy_wh", any((r.get("metrics") or {}).get("energy_wh") is not None for r in plans)),
            ("airspeed_mps", any(r.get("airspeeds") for r in plans)),
        )
        if present
    )
    at = BATCH_COLUMNS.index("code")
    return BATCH_COLUMNS[:at] + extra + BATCH_COLUMNS[at:]


def batch_rows(results: Mapping[str, Any]) -> list[dict[str, Any]]:
    """A batch's results as rows of :func:`batch_columns` (metrics in m, s, J, Wh)."""
    out = []
    for r in results.get("results") or []:
        metrics = r.get("metrics") or {}
        out.append(
            {
                "id": r.get("id"),
                "ok": bool(r.get("ok")),
                "plan_id": r.get("plan_id"),
                "length_m": metrics.get("length_m"),
                "flight_time_s": metrics.get("flight_time_s"),
                "distance_energy_j": metrics.get("distance_energy_j"),
                "energy_wh": metrics.get("energy_wh"),
                "airspeed_mps": (r.get("aircraft") or {}).get("airspeed_mps"),
                "code": None if r.get("ok") else r.get("code"),
                "detail": None if r.get("ok") else r.get("detail"),
            }
        )
    return out


#: The matrices a response has only for some requests, as the columns :func:`matrix_columns` adds:
#: ``energy_wh`` with an aircraft's energy model, ``airspeed_mps`` with several airspeeds.
_MATRIX_OPTIONAL = ("energy_wh", "airspeed_mps")


def matrix_columns(matrix: Mapping[str, Any]) -> tuple[str, ...]:
    """The long form's columns of ``matrix``: :data:`MATRIX_COLUMNS`, with ``energy_wh`` (Wh) and
    ``airspeed_mps`` (m/s) before ``code`` where the response has them."""
    extra = tuple(key for key in _MATRIX_OPTIONAL if key in matrix)
    return MATRIX_COLUMNS[:-1] + extra + MATRIX_COLUMNS[-1:]


def matrix_rows(
    matrix: Mapping[str, Any], source_ids: Sequence[str], destination_ids: Sequence[str]
) -> list[dict[str, Any]]:
    """A matrix in long form, one row per (source, destination) pair, as :func:`matrix_columns`;
    a pair without a result has empty figures and the code from ``unreachable``."""
    codes = {(u.get("source"), u.get("destination")): u.get("code") for u in matrix.get("unreachable") or []}
    figures = [c for c in matrix_columns(matrix) if c not in ("source", "destination", "code")]
    out = []
    for s, source in enumerate(source_ids):
        for d, destination in enumerate(destination_ids):
            row: dict[str, Any] = {"source": source, "destination": destination}
            for key in figures:
                row[key] = matrix[key][s][d]
            row["code"] = codes.get((s, d))
            out.append(row)
    return out


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)  # floats in full (repr) precision


def write_csv(
    out: IO[str] | str | os.PathLike[str], columns: Sequence[str], rows: Iterable[Mapping[str, Any]]
) -> None:
    """Rows as CSV with a header; ``None`` as an empty cell, booleans as true/false."""
    if isinstance(out, str | os.PathLike):
        with Path(out).open("w", newline="", encoding="utf-8") as fh:
            write_csv(fh, columns, rows)
        return
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row.get(c)) for c in columns])


def csv_text(columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> str:
    """:func:`write_csv` into a string."""
    buf = io.StringIO()
    write_csv(buf, columns, rows)
    return buf.getvalue()
