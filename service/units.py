"""Work units of batches and matrices: what a planner process runs, and how the results are put together.

A batch item is one unit (``{"type": "plan", ...}``); a matrix row is one unit
(``{"type": "matrix_row", ...}``).  A unit is plain JSON, so it can go through
a process pool or a message broker alike, and running it twice gives the same
result (plan ids are fixed when the unit is made): a redelivered unit is
harmless.  :func:`execute_unit` runs in a worker process (the service's pool
or a ``downwind-worker``); :func:`assemble` turns the units' results, in order,
into the body that the synchronous call returns (docs/fleet.md).
"""

from __future__ import annotations

import json
import time
from typing import Any

from core import PlanningError
from service import formatter
from service.errors import ApiError
from service.planners import Planner
from service.translate import plan_options, problem_of, snap, wind_of


def problem_body(problem: dict[str, Any]) -> dict[str, Any]:
    """The problem object (RFC 9457) of a worker's error fields (code, detail, errors, extra)."""
    return ApiError(
        problem["code"], problem["detail"], errors=problem.get("errors"), **problem.get("extra", {})
    ).body()


def plan_unit(
    index: int,
    item_id: str,
    plan_id: str,
    request: dict[str, Any] | None,
    detail: str,
    problem: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """A batch item as a unit.  ``request`` is the validated plan request with the server's caps;
    an item that failed validation comes with ``problem`` (its problem object) instead."""
    return {
        "type": "plan",
        "index": index,
        "id": item_id,
        "plan_id": plan_id,
        "request": request,
        "detail": detail,
        "problem": problem,
    }


def matrix_row_unit(
    row: int,
    source: dict[str, Any],
    destinations: list[dict[str, Any]],
    request: dict[str, Any],
    method: str,
) -> dict[str, Any]:
    """A matrix row as a unit: one source, every destination, the plan fields (with the caps)."""
    return {
        "type": "matrix_row",
        "row": row,
        "source": source,
        "destinations": destinations,
        "request": request,
        "method": method,
    }


def unit_weight(unit: dict[str, Any]) -> int:
    """How much of a job's progress a unit is: 1 per batch item, one per pair of a matrix row."""
    return len(unit["destinations"]) if unit["type"] == "matrix_row" else 1


def execute_unit(unit: dict[str, Any], planner: Planner) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Run one unit on a terrain loaded in this process, or on the region (``planner``).

    Returns the unit's result (JSON-ready) and the plan bodies to store, by plan
    id (``GET /v1/plans/{plan_id}`` serves a batch's plans like any other).
    Planning errors never raise: they are the result.
    """
    if unit["type"] == "plan":
        return _execute_plan(unit, planner)
    if unit["type"] == "matrix_row":
        return _execute_row(unit, planner), {}
    raise ValueError(f"unknown unit type {unit['type']!r}")


def _execute_plan(unit: dict[str, Any], planner: Planner) -> tuple[dict[str, Any], dict[str, bytes]]:
    head = {"id": unit["id"]}
    if unit["problem"] is not None:
        return {**head, "ok": False, **unit["problem"]}, {}
    status, result = planner.plan_body(unit["plan_id"], unit["request"])
    if status == "error":
        return {**head, "ok": False, **problem_body(result)}, {}
    plan, _elapsed_ms, _expanded = result
    body = json.dumps(plan, separators=(",", ":"), allow_nan=False).encode()
    if unit["detail"] == "summary":
        out = {k: plan[k] for k in ("plan_id", "metrics", "search")}
    else:
        out = plan
    return {**head, "ok": True, **out}, {unit["plan_id"]: body}


def _execute_row(unit: dict[str, Any], planner: Planner) -> dict[str, Any]:
    terrain, georef = planner.frame, planner.georef
    began = time.perf_counter()
    request = unit["request"]
    n = len(unit["destinations"])
    row: dict[str, Any] = {
        "row": unit["row"],
        "flight_time_s": [None] * n,
        "distance_energy_j": [None] * n,
        "length_m": [None] * n,
        "unreachable": [],
        "method": "pairwise",
        "searches": 0,
        "expanded": 0,
    }
    goals: list[tuple[int, int, int]] = []
    columns: list[int] = []
    destinations_out: list[dict[str, Any] | None] = []
    for j, spec in enumerate(unit["destinations"]):
        try:
            index, asked = snap(terrain, georef, spec, "goal")  # blocked goals: plan_many tells
        except PlanningError as exc:
            row["unreachable"].append({"destination": j, **_reason(exc)})
            destinations_out.append(None)
            continue
        goals.append(index)
        columns.append(j)
        destinations_out.append(formatter.point(terrain, index, asked, georef))
    if unit["row"] == 0:
        row["destinations"] = destinations_out  # every row snaps them alike; the first tells
    row["source"] = None
    try:
        start, asked = snap(terrain, georef, unit["source"], "start")
        row["source"] = formatter.point(terrain, start, asked, georef)
        options = plan_options(request)
        many = planner.plan_many(start, goals, wind_of(request), options, unit["method"])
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
    row["unreachable"].sort(key=lambda u: u["destination"])
    row.update(method=many.method, searches=many.searches, expanded=many.expanded)
    row["elapsed_ms"] = (time.perf_counter() - began) * 1000.0
    return row


def _reason(exc: PlanningError) -> dict[str, Any]:
    problem = problem_of(exc)
    return {"code": problem["code"], "detail": problem["detail"]}


def assemble(kind: str, context: dict[str, Any], results: list[dict[str, Any]]) -> dict[str, Any]:
    """The response body of a batch or matrix from its units' results, in unit order.

    ``context`` carries what the request said that the units do not repeat
    (``terrain_id``; for a matrix the number of destinations).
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
        return {
            "terrain_id": context["terrain_id"],
            "method": method,
            "searches": sum(r["searches"] for r in results),
            "sources": [r["source"] for r in results],
            "destinations": results[0]["destinations"] if results else [],
            "flight_time_s": [r["flight_time_s"] for r in results],
            "distance_energy_j": [r["distance_energy_j"] for r in results],
            "length_m": [r["length_m"] for r in results],
            "unreachable": unreachable,
            "expanded": sum(r["expanded"] for r in results),
            "elapsed_ms": context.get("elapsed_ms", sum(r["elapsed_ms"] for r in results)),
        }
    raise ValueError(f"unknown kind {kind!r}")
