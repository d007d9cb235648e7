"""The runner: a task in, the core's answer out, as response bytes.  Every path that plans ends here
(the planner pool's processes, the in-process job runner, the job workers' actor), so a fix lands once.

A single plan gives its body's JSON bytes, serialised where it was planned
(off the API's event loop); a planning error is raised as the core's
exception.  A unit of a batch or matrix gives its result (JSON-ready) and the
plan bodies to store: planning errors are then part of the result, as the
synchronous call reports them (docs/fleet.md).  :func:`assemble` turns the
units' results, in order, into the body of the batch or matrix.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Any, overload

from core import PlanningError
from service import formatter
from service.execution.planners import Planner
from service.execution.tasks import BatchItemUnit, MatrixRowUnit, PlanTask
from service.problems import from_core
from service.translate import plan_options, snap


@dataclass(frozen=True)
class PlanOutcome:
    """A plan's response body as JSON bytes, and what its search took."""

    body: bytes
    elapsed_ms: float
    expanded: int


@dataclass(frozen=True)
class UnitOutcome:
    """A unit's result (JSON-ready) and the plan bodies it made, by plan id (``GET /v1/plans/{id}``
    serves a batch's plans like any other)."""

    result: dict[str, Any]
    plans: dict[str, bytes]


def _json(body: dict[str, Any]) -> bytes:
    return json.dumps(body, separators=(",", ":"), allow_nan=False).encode()


@overload
def run(task: PlanTask, planner: Planner) -> PlanOutcome: ...
@overload
def run(task: BatchItemUnit | MatrixRowUnit, planner: Planner) -> UnitOutcome: ...
def run(task: PlanTask | BatchItemUnit | MatrixRowUnit, planner: Planner) -> PlanOutcome | UnitOutcome:
    """Run ``task`` on ``planner`` (a terrain held in this process, or the region).

    Raises the core's :class:`~core.PlanningError` for a single plan that
    cannot be made; a unit never raises for a planning error.
    """
    if isinstance(task, PlanTask):
        made = planner.plan_body(task.plan_id, task.request)
        return PlanOutcome(_json(made.body), made.elapsed_ms, made.expanded)
    if isinstance(task, BatchItemUnit):
        return _run_item(task, planner)
    return UnitOutcome(_run_row(task, planner), {})


def _run_item(unit: BatchItemUnit, planner: Planner) -> UnitOutcome:
    head = {"id": unit.item_id}
    if unit.task is None:
        return UnitOutcome({**head, "ok": False, **(unit.problem or {})}, {})
    try:
        made = planner.plan_body(unit.task.plan_id, unit.task.request)
    except PlanningError as exc:
        return UnitOutcome({**head, "ok": False, **from_core(exc).body()}, {})
    plan = made.body
    out = {k: plan[k] for k in ("plan_id", "metrics", "search")} if unit.detail == "summary" else plan
    return UnitOutcome({**head, "ok": True, **out}, {unit.task.plan_id: _json(plan)})


def _reason(exc: PlanningError) -> dict[str, Any]:
    problem = from_core(exc)
    return {"code": problem.code, "detail": problem.detail}


def _run_row(unit: MatrixRowUnit, planner: Planner) -> dict[str, Any]:
    terrain, georef = planner.frame, planner.georef
    began = time.perf_counter()
    n = len(unit.destinations)
    row: dict[str, Any] = {
        "row": unit.row,
        "flight_time_s": [None] * n,
        "distance_energy_j": [None] * n,
        "length_m": [None] * n,
        "unreachable": [],
        "method": "pairwise",
        "accuracy": unit.accuracy,
        "path": unit.path,
        "searches": 0,
        "expanded": 0,
    }
    if unit.accuracy == "bounded":
        row["flight_time_lower_s"] = [None] * n
    goals: list[tuple[int, int, int]] = []
    columns: list[int] = []
    destinations_out: list[dict[str, Any] | None] = []
    for j, spec in enumerate(unit.destinations):
        try:
            index, asked = snap(terrain, georef, spec, "goal")  # blocked goals: plan_many tells
        except PlanningError as exc:
            row["unreachable"].append({"destination": j, **_reason(exc)})
            destinations_out.append(None)
            continue
        goals.append(index)
        columns.append(j)
        destinations_out.append(formatter.point(terrain, index, asked, georef))
    if unit.row == 0:
        row["destinations"] = destinations_out  # every row snaps them alike; the first tells
    row["source"] = None
    try:
        start, asked = snap(terrain, georef, unit.source, "start")
        row["source"] = formatter.point(terrain, start, asked, georef)
        options = plan_options(unit.search)
        if options.aircraft.has_energy_model:  # as a single plan's energy_wh (api.md "Plans")
            row["energy_wh"] = [None] * n
        if options.aircraft.airspeed_choices_mps:
            row["airspeed_mps"] = [None] * n
        wind = planner.wind_series(unit.search.wind)
        many = planner.plan_many(start, goals, wind, options, unit.method, unit.accuracy, unit.path)
    except PlanningError as exc:  # the source itself is bad (out of bounds, blocked): the whole row
        reason = _reason(exc)
        row["unreachable"] = [{"destination": j, **reason} for j in range(n)]
        row["elapsed_ms"] = (time.perf_counter() - began) * 1000.0
        return row
    for j, metrics, error in zip(columns, many.metrics, many.errors, strict=True):
        if error is not None:
            row["unreachable"].append({"destination": j, **_reason(error)})
            continue
        if metrics is None:  # ManyResult holds the metrics or the error of every destination
            raise RuntimeError(f"plan_many returned neither metrics nor an error for destination {j}")
        m = formatter.metrics(metrics)
        row["flight_time_s"][j] = m["flight_time_s"]
        row["distance_energy_j"][j] = m["distance_energy_j"]
        row["length_m"][j] = m["length_m"]
        if "energy_wh" in row:
            row["energy_wh"][j] = m["energy_wh"]
    if many.time_lower_s is not None:
        for j, lower in zip(columns, many.time_lower_s, strict=True):
            row["flight_time_lower_s"][j] = lower
    if many.airspeed_mps is not None:
        for j, airspeed in zip(columns, many.airspeed_mps, strict=True):
            row["airspeed_mps"][j] = airspeed
    row["unreachable"].sort(key=lambda u: u["destination"])
    row.update(method=many.method, searches=many.searches, expanded=many.expanded)
    row["elapsed_ms"] = (time.perf_counter() - began) * 1000.0
    return row


def assemble(kind: str, context: dict[str, Any], results: list[dict[str, Any]]) -> dict[str, Any]:
    """The response body of a batch or matrix from its units' results, in unit order.

    ``context`` carries what the request said that the units do not repeat
    (``terrain_id``; for a synchronous matrix its ``elapsed_ms``).
    """
    if kind == "batch":
        ok = sum(1 for r in results if r["ok"])
        return {
            "terrain_id": context["terrain_id"],
            "count": len(results),
            "succeeded": ok,
            "failed": len(results) - ok,
            "results": results,
        }
    if kind == "matrix":
        methods = {r["method"] for r in results if r["searches"]}
        # Every row has the same options, so the same method (api.md names two).
        method = "one_to_many" if "one_to_many" in methods else "pairwise"
        unreachable = [{"source": r["row"], **u} for r in results for u in r["unreachable"]]
        accuracy = results[0].get("accuracy", "exact") if results else "exact"
        bounds = {}
        if accuracy == "bounded":
            bounds["flight_time_lower_s"] = [r["flight_time_lower_s"] for r in results]
        n = len(results[0]["flight_time_s"]) if results else 0
        for per_aircraft in ("energy_wh", "airspeed_mps"):  # every row has the same aircraft
            if any(per_aircraft in r for r in results):
                bounds[per_aircraft] = [r.get(per_aircraft, [None] * n) for r in results]
        return {
            "terrain_id": context["terrain_id"],
            "method": method,
            "accuracy": accuracy,
            "path": results[0].get("path", "waypoints") if results else "waypoints",
            "searches": sum(r["searches"] for r in results),
            "sources": [r["source"] for r in results],
            "destinations": results[0]["destinations"] if results else [],
            "flight_time_s": [r["flight_time_s"] for r in results],
            "distance_energy_j": [r["distance_energy_j"] for r in results],
            "length_m": [r["length_m"] for r in results],
            **bounds,
            "unreachable": unreachable,
            "expanded": sum(r["expanded"] for r in results),
            "elapsed_ms": context.get("elapsed_ms", sum(r["elapsed_ms"] for r in results)),
        }
    raise ValueError(f"unknown kind {kind!r}")
