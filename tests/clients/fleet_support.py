"""A fake of docs/fleet.md for ``httpx.MockTransport``: ``POST /v1/plans/batch``,
``POST /v1/matrix`` and the async jobs, on top of :class:`FakeAPI`.

Its plans have metrics that follow from the request (straight-line length on a
10 m grid, flight time at the aircraft's airspeed, ``r1`` times the length), so
a test can recompute every figure; a start or goal with ``k == 0`` is blocked.
A job moves one step per ``GET``: ``queued``, then ``running`` with ``step``
more units done (each progress shown ``repeat`` times), then ``done``;
``fail_after`` polls makes it fail, ``cancel_after`` polls makes someone else
cancel it.
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Any

import httpx

from tests.clients.support import FakeAPI, problem

CELL_M = 10.0
DEFAULT_AIRSPEED_MPS = 6.0
DEFAULT_R1_J_PER_M = 106.0

PLAN_FIELDS = {
    "wind",
    "objective",
    "weights",
    "heuristic",
    "wind_cost",
    "neighborhood",
    "flight_model",
    "aircraft",
    "deadline_s",
    "max_expansions",
    "compare_classic",
    "path",
}
MATRIX_FIELDS = PLAN_FIELDS - {"compare_classic", "path"}
OBJECTIVES = {"weighted", "time", "distance", "energy"}


def position_of(point: dict[str, Any]) -> list[float]:
    """The fake's point in metres: an index times 10 m, a position as it is, lon/lat as degrees x 1000."""
    if "index" in point:
        return [CELL_M * v for v in point["index"]]
    if "position_m" in point:
        return [float(v) for v in point["position_m"]]
    lon, lat = point["lonlat"]
    return [lon * 1000.0, lat * 1000.0, float(point["alt_m"])]


def expected_metrics(start: dict[str, Any], goal: dict[str, Any], aircraft: dict[str, Any] | None = None):
    """What the fake answers for a transit: ``(length_m, flight_time_s, distance_energy_j)``."""
    aircraft = aircraft or {}
    length = math.dist(position_of(start), position_of(goal))
    airspeed = aircraft.get("airspeed_mps", DEFAULT_AIRSPEED_MPS)
    return length, length / airspeed, aircraft.get("r1_j_per_m", DEFAULT_R1_J_PER_M) * length


def _blocked(point: dict[str, Any]) -> bool:
    return "index" in point and point["index"][2] == 0


class FleetFake(FakeAPI):
    """:class:`FakeAPI` plus the fleet endpoints and jobs."""

    def __init__(
        self,
        *,
        step: int = 2,
        repeat: int = 1,
        fail_after: int | None = None,
        cancel_after: int | None = None,
        api_key: str | None = None,
    ) -> None:
        super().__init__(api_key=api_key)
        self.script = {"step": step, "repeat": repeat, "fail_after": fail_after, "cancel_after": cancel_after}
        self.jobs: dict[str, dict[str, Any]] = {}
        self.bodies: list[dict[str, Any]] = []  # the fleet requests' JSON bodies

    # -- routing ------------------------------------------------------------------------------------
    def handle(self, request: httpx.Request) -> httpx.Response:
        path, method = request.url.path, request.method
        if path not in ("/v1/plans/batch", "/v1/matrix") and not path.startswith("/v1/jobs/"):
            return super().handle(request)
        request.read()
        self.requests.append(request)
        if self.queue:
            return self.queue.pop(0)
        if path.startswith("/v1/jobs/"):
            return self._job(path.split("/")[3], method)
        if method != "POST":
            return problem(405, "method_not_allowed", f"{method} {path}")
        body = json.loads(request.content)
        self.bodies.append(body)
        if body.get("terrain_id") not in self.terrains:
            return problem(404, "terrain_not_found", f"no terrain {body.get('terrain_id')}")
        kind = "batch" if path.endswith("/batch") else "matrix"
        answer = self._batch(body) if kind == "batch" else self._matrix(body)
        if isinstance(answer, httpx.Response):
            return answer
        result, total = answer
        if not body.get("async"):
            return httpx.Response(200, json=result)
        job_id = f"j_{len(self.jobs) + 1:04d}"
        self.jobs[job_id] = {
            "job_id": job_id,
            "kind": kind,
            "state": "queued",
            "progress": {"done": 0, "total": total},
            "created_at": "2026-12-13T19:30:00Z",
            "updated_at": "2026-12-13T19:30:00Z",
            "result": None,
            "error": None,
            "_result": result,
            "_polls": 0,
        }
        return httpx.Response(202, json=self._public(job_id), headers={"location": f"/v1/jobs/{job_id}"})

    # -- plans --------------------------------------------------------------------------------------
    def plan_result(self, body: dict[str, Any]) -> tuple[int, dict[str, Any]]:
        """``(200, plan)`` or ``(status, problem body)`` for one plan request."""
        unknown = sorted(set(body) - PLAN_FIELDS - {"terrain_id", "start", "goal"})
        if unknown or "start" not in body or "goal" not in body:
            what = f"unknown fields {unknown}" if unknown else "start and goal are required"
            return 422, {**_problem_body(422, "invalid_request", what), "errors": [{"loc": unknown}]}
        if body.get("objective", "weighted") not in OBJECTIVES:
            return 422, _problem_body(422, "invalid_request", f"objective {body['objective']!r}")
        for name, code in (("start", "start_blocked"), ("goal", "goal_blocked")):
            if _blocked(body[name]):
                return 422, _problem_body(422, code, f"{name} {body[name]['index']} is in the terrain")
        length, time_s, energy = expected_metrics(body["start"], body["goal"], body.get("aircraft"))
        pid = "p_" + hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:12]
        plan = {
            "plan_id": pid,
            "terrain_id": body["terrain_id"],
            "objective": body.get("objective", "weighted"),
            "start": {"position_m": position_of(body["start"])},
            "goal": {"position_m": position_of(body["goal"])},
            "metrics": {
                "length_m": length,
                "flight_time_s": time_s,
                "distance_energy_j": energy,
                "wind_cost": 0.0,
                "energy_j": None,
                "climb_m": 0.0,
                "descent_m": 0.0,
            },
            "waypoints": [],
            "search": {
                "neighborhood": body.get("neighborhood", "forward17"),
                "expanded": 3,
                "elapsed_ms": 0.1,
            },
            "classic": None,
            "request": body,
        }
        self.plans[pid] = plan
        return 200, plan

    def _plan(self, body: dict[str, Any]) -> httpx.Response:
        if body.get("terrain_id") not in self.terrains:
            return problem(404, "terrain_not_found", f"no terrain {body.get('terrain_id')}")
        status, out = self.plan_result(body)
        if status != 200:
            return httpx.Response(status, json=out, headers={"content-type": "application/problem+json"})
        return httpx.Response(200, json=out)

    def _batch(self, body: dict[str, Any]) -> httpx.Response | tuple[dict[str, Any], int]:
        unknown = sorted(set(body) - {"terrain_id", "defaults", "items", "detail", "async"})
        items = body.get("items") or []
        if unknown or not items:
            return problem(422, "invalid_request", f"not a batch: unknown {unknown} or no items")
        ids = [item.get("id") for item in items]
        if len(set(ids)) != len(ids) or not all(isinstance(i, str) and 1 <= len(i) <= 100 for i in ids):
            return problem(422, "invalid_request", "item ids must be unique strings of 1-100 characters")
        defaults = body.get("defaults") or {}
        if set(defaults) - PLAN_FIELDS:
            return problem(422, "invalid_request", f"defaults: unknown {sorted(set(defaults) - PLAN_FIELDS)}")
        results = []
        for item in items:
            fields = {k: v for k, v in item.items() if k != "id"}
            status, out = self.plan_result({**defaults, **fields, "terrain_id": body["terrain_id"]})
            if status != 200:
                results.append({"id": item["id"], "ok": False, **out})
            elif body.get("detail", "full") == "summary":
                results.append(
                    {"id": item["id"], "ok": True, **{k: out[k] for k in ("plan_id", "metrics", "search")}}
                )
            else:
                results.append({"id": item["id"], "ok": True, **out})
        failed = sum(1 for r in results if not r["ok"])
        result = {
            "terrain_id": body["terrain_id"],
            "count": len(results),
            "succeeded": len(results) - failed,
            "failed": failed,
            "results": results,
        }
        return result, len(items)

    def _matrix(self, body: dict[str, Any]) -> httpx.Response | tuple[dict[str, Any], int]:
        keys = {"terrain_id", "points", "sources", "destinations", "method", "async", "path"}
        unknown = sorted(set(body) - keys - MATRIX_FIELDS)
        if unknown:
            return problem(422, "invalid_request", f"unknown fields {unknown}")
        if "points" in body:
            sources = destinations = body["points"]
        elif "sources" in body and "destinations" in body:
            sources, destinations = body["sources"], body["destinations"]
        else:
            return problem(422, "invalid_request", "a matrix needs points, or sources and destinations")
        fields = {k: v for k, v in body.items() if k in MATRIX_FIELDS}
        grids: dict[str, list[list[float | None]]] = {
            "flight_time_s": [],
            "distance_energy_j": [],
            "length_m": [],
        }
        unreachable = []
        for s, src in enumerate(sources):
            rows: dict[str, list[float | None]] = {k: [] for k in grids}
            for d, dst in enumerate(destinations):
                status, out = self.plan_result(
                    {**fields, "terrain_id": body["terrain_id"], "start": src, "goal": dst}
                )
                for key in grids:
                    rows[key].append(out["metrics"][key] if status == 200 else None)
                if status != 200:
                    unreachable.append(
                        {"source": s, "destination": d, "code": out["code"], "detail": out["detail"]}
                    )
            for key in grids:
                grids[key].append(rows[key])
        result = {
            "terrain_id": body["terrain_id"],
            "method": "pairwise" if body.get("method") == "pairwise" else "one_to_many",
            "searches": len(sources),
            "sources": [{"position_m": position_of(p)} for p in sources],
            "destinations": [{"position_m": position_of(p)} for p in destinations],
            **grids,
            "unreachable": unreachable,
            "expanded": 10 * len(sources),
            "elapsed_ms": 1.0,
        }
        return result, len(sources) * len(destinations)

    # -- jobs ---------------------------------------------------------------------------------------
    def _public(self, job_id: str) -> dict[str, Any]:
        job = self.jobs[job_id]
        return json.loads(json.dumps({k: v for k, v in job.items() if not k.startswith("_")}))

    def _job(self, job_id: str, method: str) -> httpx.Response:
        if job_id not in self.jobs:
            return problem(404, "job_not_found", f"no job {job_id}")
        job = self.jobs[job_id]
        if method == "DELETE":
            if job["state"] in ("queued", "running"):
                job["state"] = "cancelled"
            return httpx.Response(200, json=self._public(job_id))
        if method != "GET":
            return problem(405, "method_not_allowed", method)
        self._advance(job)
        return httpx.Response(200, json=self._public(job_id))

    def _advance(self, job: dict[str, Any]) -> None:
        if job["state"] not in ("queued", "running"):
            return
        job["_polls"] += 1
        n, s = job["_polls"], self.script
        if s["fail_after"] is not None and n > s["fail_after"]:
            job["state"] = "failed"
            job["error"] = _problem_body(503, "unavailable", "the store went away mid-job")
            return
        if s["cancel_after"] is not None and n > s["cancel_after"]:
            job["state"] = "cancelled"
            return
        if n == 1:
            return  # the first poll still finds it queued
        total = job["progress"]["total"]
        steps = (n - 2) // s["repeat"] + 1
        done = min(steps * s["step"], total)
        job["progress"]["done"] = done
        job["state"] = "running" if done < total else "done"
        if done == total:
            job["result"] = job["_result"]


def _problem_body(status: int, code: str, detail: str) -> dict[str, Any]:
    return {
        "type": f"https://downwind.test/errors/{code}",
        "title": code.replace("_", " "),
        "status": status,
        "code": code,
        "detail": detail,
    }
