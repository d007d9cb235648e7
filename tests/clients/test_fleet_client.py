"""Client.plan_batch, matrix, get_job, cancel_job and wait_for_job (sync and async):
against the docs/fleet.md fake (httpx.MockTransport), then against the live service,
where every batch result and matrix cell is checked against a single plan()."""

from __future__ import annotations

import json
import math
import typing

import downwind_client as dw
import httpx
import pytest
from downwind_client import AsyncClient, Client

from tests.clients.fleet_support import FleetFake, expected_metrics
from tests.clients.support import CURL_DIR, problem

WIND = {"interpolation": "step", "samples": [{"t_s": 0.0, "vector_mps": [1.0, 1.0, 1.0]}]}


def make_client(fake: FleetFake, **kw) -> Client:
    c = Client("http://dw.test", http_client=httpx.Client(transport=fake.transport()), **kw)
    c._sleep = fake_sleeps(fake).append  # type: ignore[method-assign]
    return c


def make_async(fake: FleetFake, **kw) -> AsyncClient:
    c = AsyncClient("http://dw.test", http_client=httpx.AsyncClient(transport=fake.async_transport()), **kw)

    async def sleep(seconds: float) -> None:
        fake_sleeps(fake).append(seconds)

    c._sleep = sleep  # type: ignore[method-assign]
    return c


def fake_sleeps(fake: FleetFake) -> list[float]:
    if not hasattr(fake, "sleeps"):
        fake.sleeps = []  # type: ignore[attr-defined]
    return fake.sleeps  # type: ignore[attr-defined]


def terrain(c: Client, fake: FleetFake) -> str:
    return c.upload_terrain([[0.0, 0.0], [0.0, 0.0]])["terrain_id"]


ITEMS = [
    {"id": "a", "start": (0, 5, 6), "goal": (20, 17, 17)},
    {"id": "b", "start": {"position_m": [20, 20, 60]}, "goal": (9, 1, 6), "airspeed_mps": 7.5},
    {"id": "blocked", "start": (0, 5, 0), "goal": (1, 1, 6)},
    {"id": "c", "start": (2, 2, 6), "goal": (9, 1, 6), "objective": "distance", "max_expansions": 5000},
]


# -- bodies -----------------------------------------------------------------------------------------
def test_batch_body_points_overrides_and_defaults() -> None:
    body = dw.batch_body(
        "t_1",
        ITEMS,
        defaults={"wind": "1,1,1", "lambdas": (0.6, 0.4), "objective": "time", "deadline_s": 2},
        detail="summary",
    )
    assert body == {
        "terrain_id": "t_1",
        "items": [
            {"id": "a", "start": {"index": [0, 5, 6]}, "goal": {"index": [20, 17, 17]}},
            {
                "id": "b",
                "start": {"position_m": [20, 20, 60]},
                "goal": {"index": [9, 1, 6]},
                "aircraft": {"airspeed_mps": 7.5},
            },
            {"id": "blocked", "start": {"index": [0, 5, 0]}, "goal": {"index": [1, 1, 6]}},
            {
                "id": "c",
                "start": {"index": [2, 2, 6]},
                "goal": {"index": [9, 1, 6]},
                "objective": "distance",
                "max_expansions": 5000,
            },
        ],
        "detail": "summary",
        "defaults": {
            "wind": WIND,
            "weights": {"lambda1": 0.6, "lambda2": 0.4},
            "objective": "time",
            "deadline_s": 2,
        },
    }
    # The plan fields are the very ones plan() sends.
    single = dw.plan_body("t_1", (0, 5, 6), (20, 17, 17), wind="1,1,1", lambdas=(0.6, 0.4), objective="time")
    assert {k: v for k, v in single.items() if k not in ("terrain_id", "start", "goal")} == {
        k: v for k, v in body["defaults"].items() if k != "deadline_s"
    }
    assert (
        dw.batch_body("t", [{"start": (0, 0, 1), "goal": (1, 1, 1)}] * 2, async_=True)["items"][1]["id"]
        == "1"
    )
    assert dw.batch_body("t", [{"start": (0, 0, 1), "goal": (1, 1, 1)}], async_=True)["async"] is True


@pytest.mark.parametrize(
    ("items", "message"),
    [
        ([], "at least one item"),
        ([{"id": "x", "start": (0, 0, 1)}], "'x': no goal"),
        ([{"id": "x", "start": (0, 0), "goal": (1, 1, 1)}], "3 integers"),
        ([{"start": (0, 0, 1), "goal": (1, 1, 1), "lambdas": (1, 0), "weights": {}}], "weights given twice"),
    ],
)
def test_batch_body_refuses(items: list, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        dw.batch_body("t", items)


def test_matrix_body() -> None:
    body = dw.matrix_body(
        "t", [(0, 5, 6), {"position_m": [1, 2, 3]}], wind=(1, 1, 1), neighborhood="full26", max_expansions=9
    )
    assert body == {
        "terrain_id": "t",
        "points": [{"index": [0, 5, 6]}, {"position_m": [1, 2, 3]}],
        "wind": WIND,
        "neighborhood": "full26",
        "max_expansions": 9,
        "method": "auto",
    }
    body = dw.matrix_body("t", sources=[(0, 0, 1)], destinations=[(1, 1, 1), (2, 2, 2)], method="pairwise")
    assert body["sources"] == [{"index": [0, 0, 1]}] and len(body["destinations"]) == 2
    assert "points" not in body and body["method"] == "pairwise" and "path" not in body
    assert dw.matrix_body("t", [(0, 0, 1)], path="legs")["path"] == "legs"
    with pytest.raises(ValueError, match="not both"):
        dw.matrix_body("t", [(0, 0, 1)], sources=[(0, 0, 1)], destinations=[(0, 0, 1)])
    with pytest.raises(ValueError, match="needs points"):
        dw.matrix_body("t", sources=[(0, 0, 1)])


# -- synchronous calls against the fake -------------------------------------------------------------
def test_plan_batch_matches_single_plans() -> None:
    fake = FleetFake()
    with make_client(fake) as c:
        tid = terrain(c, fake)
        out = c.plan_batch(tid, ITEMS, defaults={"wind": (1, 1, 1), "airspeed_mps": 5.0})
        sent = fake.bodies[-1]
        assert sent["defaults"] == {"wind": WIND, "aircraft": {"airspeed_mps": 5.0}}
        assert (out["count"], out["succeeded"], out["failed"]) == (4, 3, 1)
        assert [r["id"] for r in out["results"]] == ["a", "b", "blocked", "c"]
        bad = out["results"][2]
        assert bad["ok"] is False and bad["code"] == "start_blocked" and bad["status"] == 422
        for item, result in zip(ITEMS, out["results"], strict=True):
            if not result["ok"]:
                with pytest.raises(dw.StartBlockedError):
                    c.plan(tid, item["start"], item["goal"], wind=(1, 1, 1), airspeed_mps=5.0)
                continue
            overrides = {k: v for k, v in item.items() if k not in ("id", "start", "goal", "max_expansions")}
            kwargs = {"wind": (1, 1, 1), "airspeed_mps": 5.0, **overrides}
            extra = {"max_expansions": item["max_expansions"]} if "max_expansions" in item else None
            single = c.plan(tid, item["start"], item["goal"], extra=extra, **kwargs)
            assert result["metrics"] == single["metrics"]
            assert result["plan_id"] == single["plan_id"]  # the fake's ids come from the request
            # ...and the figures are what the item's own fields give (the override replaced 5.0):
            airspeed = item.get("airspeed_mps", 5.0)
            start = dw.point_body(item["start"])
            length, time_s, _ = expected_metrics(
                start, dw.point_body(item["goal"]), {"airspeed_mps": airspeed}
            )
            assert result["metrics"]["flight_time_s"] == pytest.approx(time_s)
            assert result["metrics"]["length_m"] == pytest.approx(length)
        summary = c.plan_batch(tid, ITEMS[:1], detail="summary")["results"][0]
        assert set(summary) == {"id", "ok", "plan_id", "metrics", "search"}


def test_plan_batch_whole_request_errors() -> None:
    fake = FleetFake()
    with make_client(fake) as c:
        with pytest.raises(dw.TerrainNotFoundError):
            c.plan_batch("t_missing", ITEMS)
        tid = terrain(c, fake)
        with pytest.raises(dw.InvalidRequestError, match="unique"):
            c.plan_batch(tid, [ITEMS[0], ITEMS[0]])
        fake.queue.append(problem(413, "too_large", "the number of items is 501, over the limit of 500"))
        with pytest.raises(dw.TooLargeError, match="limit of 500"):
            c.plan_batch(tid, ITEMS)


def test_matrix_matches_single_plans() -> None:
    fake = FleetFake()
    points = [(0, 5, 6), (20, 17, 17), {"position_m": [50, 50, 60]}, (3, 3, 0)]
    with make_client(fake) as c:
        tid = terrain(c, fake)
        m = c.matrix(tid, points, wind="1,1,1", objective="time", airspeed_mps=8)
        assert fake.bodies[-1]["wind"] == WIND and fake.bodies[-1]["aircraft"] == {"airspeed_mps": 8}
        for s, src in enumerate(points):
            for d, dst in enumerate(points):
                if s == 3 or d == 3:
                    assert m["flight_time_s"][s][d] is None
                    continue
                single = c.plan(tid, src, dst, wind="1,1,1", objective="time", airspeed_mps=8)
                for key in ("flight_time_s", "distance_energy_j", "length_m"):
                    assert m[key][s][d] == pytest.approx(single["metrics"][key])
        assert m["flight_time_s"][0][1] == pytest.approx(
            math.dist([0, 50, 60], [200, 170, 170]) / 8
        )  # recomputed, not only compared with the fake's plan
        codes = {(u["source"], u["destination"]): u["code"] for u in m["unreachable"]}
        assert codes[(3, 0)] == "start_blocked" and codes[(0, 3)] == "goal_blocked" and len(codes) == 7
        rect = c.matrix(tid, sources=points[:1], destinations=points[:3], method="pairwise")
        assert len(rect["length_m"]) == 1 and len(rect["length_m"][0]) == 3 and rect["method"] == "pairwise"


# -- jobs -------------------------------------------------------------------------------------------
def test_async_batch_progress_and_result() -> None:
    fake = FleetFake(step=2)
    with make_client(fake) as c:
        tid = terrain(c, fake)
        expected = c.plan_batch(tid, ITEMS + [{"id": "d", "start": (1, 1, 1), "goal": (2, 2, 2)}])
        job = c.plan_batch(tid, ITEMS + [{"id": "d", "start": (1, 1, 1), "goal": (2, 2, 2)}], async_=True)
        assert job["state"] == "queued" and job["progress"] == {"done": 0, "total": 5}
        assert fake.requests[-1].url.path == "/v1/plans/batch"
        seen: list[tuple[int, int, str]] = []
        result = c.wait_for_job(job, poll_s=0.25, on_progress=lambda *a: seen.append(a))
        assert seen == [(0, 5, "queued"), (2, 5, "running"), (4, 5, "running"), (5, 5, "done")]
        assert result == expected
        assert fake.sleeps == [0.25, 0.25, 0.25]  # type: ignore[attr-defined]
        assert c.get_job(job["job_id"])["state"] == "done"


def test_progress_reported_only_when_it_changes() -> None:
    fake = FleetFake(step=3, repeat=3)
    with make_client(fake) as c:
        tid = terrain(c, fake)
        job = c.matrix(tid, [(0, 5, 6), (1, 1, 1), (2, 2, 2)], async_=True)
        assert job["kind"] == "matrix" and job["progress"]["total"] == 9
        seen: list[tuple[int, int, str]] = []
        m = c.wait_for_job(job["job_id"], poll_s=0, on_progress=lambda *a: seen.append(a))
        assert seen == [(0, 9, "queued"), (3, 9, "running"), (6, 9, "running"), (9, 9, "done")]
        polls = [r for r in fake.requests if r.url.path.startswith("/v1/jobs/")]
        assert len(polls) == 1 + 3 + 3 + 1  # each running figure was seen three times
        assert m["length_m"][0][0] == 0.0 and m["length_m"][1][2] == pytest.approx(10 * math.sqrt(3))


def test_failed_job_raises_with_the_problem() -> None:
    fake = FleetFake(step=1, fail_after=2)
    with make_client(fake) as c:
        tid = terrain(c, fake)
        job = c.plan_batch(tid, ITEMS, async_=True)
        seen: list[tuple[int, int, str]] = []
        with pytest.raises(dw.JobFailedError) as info:
            c.wait_for_job(job, poll_s=0, on_progress=lambda *a: seen.append(a))
    exc = info.value
    assert exc.problem_code == "unavailable" and exc.problem["detail"] == "the store went away mid-job"
    assert exc.job["state"] == "failed" and exc.job_id == job["job_id"] and exc.code == "job_failed"
    assert "failed: unavailable: the store went away" in str(exc)
    assert seen[-1] == (1, 4, "failed")
    assert isinstance(exc, dw.JobError) and isinstance(exc, dw.DownwindError)


def test_cancel_job_and_cancelled_elsewhere() -> None:
    fake = FleetFake(step=1)
    with make_client(fake) as c:
        tid = terrain(c, fake)
        job = c.plan_batch(tid, ITEMS, async_=True)
        c.get_job(job)
        running = c.get_job(job)
        assert running["state"] == "running" and running["progress"]["done"] == 1
        cancelled = c.cancel_job(job)
        assert cancelled["state"] == "cancelled" and fake.requests[-1].method == "DELETE"
        with pytest.raises(dw.JobCancelledError, match="cancelled after 1 of 4"):
            c.wait_for_job(job, poll_s=0)
        again = c.cancel_job(job["job_id"])  # a finished job: unchanged
        assert again["state"] == "cancelled"
        with pytest.raises(dw.JobNotFoundError):
            c.get_job("j_nope")
        with pytest.raises(dw.JobNotFoundError):
            c.wait_for_job("j_nope")
    other = FleetFake(step=1, cancel_after=2)
    with make_client(other) as c:
        tid = terrain(c, other)
        with pytest.raises(dw.JobCancelledError) as info:
            c.wait_for_job(c.plan_batch(tid, ITEMS, async_=True), poll_s=0)
        assert info.value.job["state"] == "cancelled"


def test_wait_for_job_timeout() -> None:
    fake = FleetFake(step=0)  # runs for ever
    now = [100.0]
    with make_client(fake) as c:
        tid = terrain(c, fake)
        c._clock = lambda: now[0]  # type: ignore[method-assign]

        def sleep(seconds: float) -> None:
            fake.sleeps.append(seconds)  # type: ignore[attr-defined]
            now[0] += seconds

        c._sleep = sleep  # type: ignore[method-assign]
        job = c.plan_batch(tid, ITEMS, async_=True)
        with pytest.raises(dw.DownwindTimeoutError, match=r"still running \(0 of 4 done\) after 1.2 s"):
            c.wait_for_job(job, poll_s=0.5, timeout_s=1.2)
    assert fake.sleeps == pytest.approx([0.5, 0.5, 0.2])  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="poll_s"):
        Client("http://x").wait_for_job("j_1", poll_s=-1)
    with pytest.raises(ValueError, match="not a job"):
        Client("http://x").wait_for_job({"state": "queued"})


def test_polling_retries_503_with_retry_after() -> None:
    fake = FleetFake(step=4)
    with make_client(fake) as c:
        tid = terrain(c, fake)
        job = c.plan_batch(tid, ITEMS, async_=True)
        fake.queue.append(problem(503, "overloaded", "busy", headers={"retry-after": "2"}))
        result = c.wait_for_job(job, poll_s=0.1)
        assert result["succeeded"] == 3
        assert fake.sleeps == [2.0, 0.1]  # type: ignore[attr-defined]
        fake.queue.extend([problem(503, "overloaded", "busy", headers={"retry-after": "1"})] * 3)
        with pytest.raises(dw.OverloadedError):
            c.get_job(job)


async def test_async_client_twins() -> None:
    fake = FleetFake(step=2)
    async with make_async(fake) as c:
        tid = (await c.upload_terrain([[0.0, 0.0], [0.0, 0.0]]))["terrain_id"]
        out = await c.plan_batch(tid, ITEMS, defaults={"objective": "time"}, detail="summary")
        assert [r["ok"] for r in out["results"]] == [True, True, False, True]
        assert fake.bodies[-1]["defaults"] == {"objective": "time"}
        m = await c.matrix(tid, sources=[(0, 5, 6)], destinations=[(1, 5, 6), (2, 5, 6)], wind=(1, 1, 1))
        assert m["length_m"] == [[pytest.approx(10.0), pytest.approx(20.0)]]
        job = await c.plan_batch(tid, ITEMS, async_=True)
        seen: list[tuple[int, int, str]] = []
        result = await c.wait_for_job(job, poll_s=0.05, on_progress=lambda *a: seen.append(a))
        assert seen == [(0, 4, "queued"), (2, 4, "running"), (4, 4, "done")] and result["count"] == 4
        job = await c.matrix(tid, [(0, 5, 6), (1, 1, 1)], async_=True)
        await c.get_job(job)
        assert (await c.cancel_job(job))["state"] == "cancelled"
        with pytest.raises(dw.JobCancelledError):
            await c.wait_for_job(job)
    failing = FleetFake(fail_after=1)
    async with make_async(failing) as c:
        tid = (await c.upload_terrain([[0.0, 0.0], [0.0, 0.0]]))["terrain_id"]
        with pytest.raises(dw.JobFailedError):
            await c.wait_for_job(await c.plan_batch(tid, ITEMS, async_=True), poll_s=0)


# -- against the live service -----------------------------------------------------------------------
def _fleet_served(url: str) -> None:
    """Skip (loudly, with the reason) while the service has no fleet routes."""
    probe = httpx.post(url + "/v1/plans/batch", json={}, timeout=30)
    if probe.status_code == 404 and probe.json().get("code") == "not_found":
        pytest.skip("the live service has no POST /v1/plans/batch yet (service/routes_fleet.py)")


@pytest.fixture(scope="module")
def live(service_url: str):
    _fleet_served(service_url)
    heights = json.loads((CURL_DIR / "terrain-paper-21.json").read_text())["heights_m"]
    with Client(service_url, timeout=120) as c:
        yield c, c.upload_terrain(heights)["terrain_id"]


LIVE_ITEMS = [
    {"id": "down", "start": (0, 5, 6), "goal": (20, 17, 17)},
    {"id": "var", "start": (4, 4, 7), "goal": (19, 19, 14), "wind": "0:1,1,1;20:-1,1,0", "objective": "time"},
    {"id": "lam", "start": (2, 2, 6), "goal": (15, 9, 13), "lambdas": (0.6, 0.4), "airspeed_mps": 8},
    {"id": "bad", "start": (0, 5, 0), "goal": (20, 17, 17)},
]
LIVE_DEFAULTS = {"wind": (1, 1, 1), "neighborhood": "full26"}


def _single(c: Client, tid: str, item: dict) -> dict:
    kwargs = {**LIVE_DEFAULTS, **{k: v for k, v in item.items() if k not in ("id", "start", "goal")}}
    return c.plan(tid, item["start"], item["goal"], **kwargs)


def test_live_batch_equals_single_plans(live) -> None:
    c, tid = live
    out = c.plan_batch(tid, LIVE_ITEMS, defaults=LIVE_DEFAULTS)
    assert (out["count"], out["succeeded"], out["failed"]) == (4, 3, 1)
    assert [r["id"] for r in out["results"]] == [i["id"] for i in LIVE_ITEMS]
    for item, result in zip(LIVE_ITEMS[:3], out["results"][:3], strict=True):
        single = _single(c, tid, item)
        assert result["ok"] is True and result["metrics"] == pytest.approx(single["metrics"])
        assert [w["index"] for w in result["waypoints"]] == [w["index"] for w in single["waypoints"]]
        assert c.get_plan(result["plan_id"])["metrics"] == result["metrics"]  # stored, as fleet.md says
    bad = out["results"][3]
    assert bad["ok"] is False and bad["code"] == "start_blocked" and bad["status"] == 422
    with pytest.raises(dw.StartBlockedError):
        _single(c, tid, LIVE_ITEMS[3])
    summary = c.plan_batch(tid, LIVE_ITEMS[:1], defaults=LIVE_DEFAULTS, detail="summary")["results"][0]
    assert "waypoints" not in summary and summary["metrics"] == pytest.approx(out["results"][0]["metrics"])
    with pytest.raises(dw.InvalidRequestError):
        c.plan_batch(tid, [LIVE_ITEMS[0], LIVE_ITEMS[0]])
    with pytest.raises(dw.TerrainNotFoundError):
        c.plan_batch("t_missing", LIVE_ITEMS)


def test_live_matrix_cells_equal_single_plans(live) -> None:
    c, tid = live
    points = [(0, 5, 6), (20, 17, 17), (4, 4, 7), (0, 5, 0)]
    fields = {"wind": "0:1,1,1;20:-1,1,0", "objective": "time", "neighborhood": "full26"}
    m = c.matrix(tid, points, **fields)
    assert m["method"] in ("one_to_many", "pairwise") and m["searches"] >= 1
    for s, src in enumerate(points):
        for d, dst in enumerate(points):
            if 3 in (s, d):
                assert m["flight_time_s"][s][d] is None
                continue
            single = c.plan(tid, src, dst, path="waypoints", **fields)["metrics"]  # the lattice's figures
            for key in ("flight_time_s", "distance_energy_j", "length_m"):
                assert m[key][s][d] == pytest.approx(single[key], rel=1e-9, abs=1e-9), (s, d, key)
    codes = {(u["source"], u["destination"]): u["code"] for u in m["unreachable"]}
    assert codes[(3, 0)] == "start_blocked" and codes[(0, 3)] == "goal_blocked"
    pairwise = c.matrix(tid, sources=points[:2], destinations=points[1:3], method="pairwise", **fields)
    assert pairwise["method"] == "pairwise"
    assert pairwise["flight_time_s"] == [
        [pytest.approx(m["flight_time_s"][s][d]) for d in (1, 2)] for s in (0, 1)
    ]


def test_live_async_job_gives_the_sync_result(live) -> None:
    c, tid = live
    sync = c.plan_batch(tid, LIVE_ITEMS, defaults=LIVE_DEFAULTS, detail="summary")
    job = c.plan_batch(tid, LIVE_ITEMS, defaults=LIVE_DEFAULTS, detail="summary", async_=True)
    assert job["state"] in ("queued", "running", "done") and job["progress"]["total"] == 4
    seen: list[tuple[int, int, str]] = []
    result = c.wait_for_job(job, poll_s=0.05, timeout_s=120, on_progress=lambda *a: seen.append(a))
    assert seen[-1] == (4, 4, "done") and [d for d, _, _ in seen] == sorted(d for d, _, _ in seen)
    assert [r["id"] for r in result["results"]] == [r["id"] for r in sync["results"]]
    for a, b in zip(result["results"], sync["results"], strict=True):
        assert a["ok"] == b["ok"] and (a.get("metrics") == pytest.approx(b["metrics"]) if a["ok"] else True)
    points = [(0, 5, 6), (20, 17, 17), (4, 4, 7)]
    mjob = c.matrix(tid, points, async_=True)
    assert mjob["kind"] == "matrix" and mjob["progress"]["total"] == 9
    m = c.wait_for_job(mjob, poll_s=0.05, timeout_s=120)
    assert m["length_m"] == c.matrix(tid, points)["length_m"]
    with pytest.raises(dw.JobNotFoundError):
        c.get_job("j_doesnotexist")


def test_live_cancel(live) -> None:
    c, tid = live
    points = [(i, j, 8) for i in (0, 5, 10, 15, 20) for j in (2, 10, 18)]
    job = c.matrix(tid, points, method="pairwise", async_=True)
    cancelled = c.cancel_job(job)
    assert cancelled["job_id"] == job["job_id"]
    if cancelled["state"] == "done":  # it finished before the DELETE came: nothing to cancel
        assert c.wait_for_job(job)["length_m"]
        return
    assert cancelled["state"] == "cancelled"
    with pytest.raises(dw.JobCancelledError):
        c.wait_for_job(job, timeout_s=60)
    assert c.cancel_job(job)["state"] == "cancelled"  # unchanged once finished


FLEET_RESPONSES = [
    ("/v1/plans/batch", "post", "200", dw.BatchResults, "BatchOut"),
    ("/v1/matrix", "post", "200", dw.Matrix, "MatrixOut"),
    ("/v1/jobs/{job_id}", "get", "200", dw.Job, "JobOut"),
    ("/v1/jobs/{job_id}", "delete", "200", dw.Job, "JobOut"),
]


@pytest.mark.parametrize(
    ("path", "method", "status", "td", "name"),
    FLEET_RESPONSES,
    ids=[f"{m} {p}" for p, m, *_ in FLEET_RESPONSES],
)
def test_live_fleet_models_match_schema(service_openapi: dict, path, method, status, td, name) -> None:
    """The typed models' keys are the published schema's (nested ones too, where they are typed)."""
    if path not in service_openapi["paths"]:
        pytest.skip(f"the live service does not publish {path} yet")
    ref = service_openapi["paths"][path][method]["responses"][status]["content"]["application/json"]["schema"]
    schemas = service_openapi["components"]["schemas"]
    assert ref == {"$ref": f"#/components/schemas/{name}"}
    assert set(typing.get_type_hints(td)) == set(schemas[name]["properties"])
    nested = {"MatrixOut": (dw.Unreachable, "UnreachableOut"), "JobOut": (dw.JobProgress, "JobProgress")}
    if name in nested:
        sub, sub_name = nested[name]
        assert set(typing.get_type_hints(sub)) == set(schemas[sub_name]["properties"]), sub_name
