"""The client against the real service: in-process (the app and its lifespan
behind an injected transport) and live (``python -m service`` on loopback).
Every method, the api.md error codes the service can be made to answer,
the 503 retry with Retry-After, and the API key headers."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import downwind_client as dw
import httpx
import numpy as np
import pytest

from tests.clients.support import CURL_DIR, InProcessApp, asgi_lifespan, live_service, service_importable

pytestmark = pytest.mark.skipif(service_importable() is not None, reason=str(service_importable()))


def _app(**settings):
    from service.main import create_app
    from service.settings import Settings

    return create_app(Settings(workers=1, **settings))


class Counter:
    """An httpx event hook that counts the requests sent (retries included)."""

    def __init__(self) -> None:
        self.n = 0

    def __call__(self, request: httpx.Request) -> None:
        self.n += 1


@pytest.fixture(scope="module")
def inproc() -> Iterator[InProcessApp]:
    with InProcessApp(_app()) as app:
        yield app


@pytest.fixture(params=["in-process", "live"])
def client(request: pytest.FixtureRequest, inproc: InProcessApp) -> Iterator[dw.Client]:
    """A sync Client on the real app, in-process or over loopback TCP."""
    if request.param == "in-process":
        http = httpx.Client(transport=inproc.transport())
        base = "http://testserver"
    else:
        base = request.getfixturevalue("service_url")
        http = httpx.Client()
    with dw.Client(base, http_client=http, max_retries=0) as c:
        yield c
    http.close()


def _paper_terrain(c: dw.Client, **params) -> dict:
    heights = json.loads((CURL_DIR / "terrain-paper-21.json").read_text())["heights_m"]
    return c.upload_terrain(heights, **params)


FIXED = dict(wind=[(0, (1, 1, 1))], lambdas=(0.6, 0.4), airspeed_mps=6.0, compare_classic=True)


def test_every_method(client: dw.Client, tmp_path: Path) -> None:
    assert client.health() == {"status": "ok"}
    t = _paper_terrain(client)
    assert t["shape"] == {"nx": 21, "ny": 21, "nz": 21} and t["height_range_m"] == [0.0, 196.5]
    again = _paper_terrain(client)
    assert again["terrain_id"] == t["terrain_id"] and again["created"] is False
    assert client.get_terrain(t["terrain_id"])["free_voxels"] == t["free_voxels"]

    # The same heights from a .npy file and the committed JSON body: the same content id.
    heights = np.array(json.loads((CURL_DIR / "terrain-paper-21.json").read_text())["heights_m"])
    np.save(tmp_path / "h.npy", heights)
    assert client.upload_terrain_file(tmp_path / "h.npy")["terrain_id"] == t["terrain_id"]
    assert client.upload_terrain_file(CURL_DIR / "terrain-paper-21.json")["terrain_id"] == t["terrain_id"]

    p = client.plan(t["terrain_id"], (0, 5, 6), (20, 17, 17), **FIXED)
    assert p["start"]["index"] == [0, 5, 6] and p["goal"]["index"] == [20, 17, 17]
    assert p["waypoints"][0]["index"] == [0, 5, 6] and p["waypoints"][-1]["index"] == [20, 17, 17]
    assert p["metrics"]["length_m"] > 0 and p["metrics"]["flight_time_s"] > 0
    assert set(p["classic"]["savings_pct"]) == {"length", "energy", "time"}
    assert p["waypoints"][0]["wind_mps"] == [1.0, 1.0, 1.0]
    got = client.get_plan(p["plan_id"])
    assert got["plan_id"] == p["plan_id"] and got["metrics"] == p["metrics"]

    var = client.plan(t["terrain_id"], (4, 4, 7), (19, 19, 14), wind="0:1,1,1;20:-1,1,0", objective="time")
    late = [wp for wp in var["waypoints"] if wp["t_s"] >= 20 and wp["ground_speed_mps"] is not None]
    assert all(wp["wind_mps"] == [-1.0, 1.0, 0.0] for wp in late)

    body = json.loads((CURL_DIR / "estimate-wind.json").read_text())
    est = client.estimate_wind(body["samples"], bin_s=body["bin_s"])
    assert est["samples"][0]["wind_mps"] == pytest.approx([1.0, 0.5, 0.0], abs=1e-9)
    assert est["series"]["samples"][0]["vector_mps"] == pytest.approx([1.0, 0.5, 0.0], abs=1e-9)

    # estimate_wind's series goes straight into a plan's wind.
    assert client.plan(t["terrain_id"], (0, 5, 6), (20, 17, 17), wind=est["series"])["plan_id"]

    doomed = _paper_terrain(client, clearance_m=12.5)
    assert doomed["terrain_id"] != t["terrain_id"]
    assert client.delete_terrain(doomed["terrain_id"]) is None
    with pytest.raises(dw.TerrainNotFoundError):
        client.get_terrain(doomed["terrain_id"])
    with pytest.raises(dw.TerrainNotFoundError):
        client.plan(doomed["terrain_id"], (0, 5, 6), (20, 17, 17))


def test_asc_upload(client: dw.Client, tmp_path: Path) -> None:
    """An ESRI grid (north row first) gives the same terrain as its JSON twin (a DEM's ceiling is
    120 m above the ground unless the upload says otherwise)."""
    heights = json.loads((CURL_DIR / "terrain-paper-21.json").read_text())["heights_m"]
    asc = tmp_path / "paper.asc"
    lines = ["ncols 21", "nrows 21", "xllcenter 0", "yllcenter 0", "cellsize 10", "NODATA_value -9999"]
    lines += [" ".join(repr(v) for v in row) for row in reversed(heights)]
    asc.write_text("\n".join(lines) + "\n")
    from_file = client.upload_terrain_file(asc, z_max_m=200)
    assert from_file["max_agl_m"] == 120
    assert from_file["terrain_id"] == _paper_terrain(client, z_max_m=200, max_agl_m=120)["terrain_id"]


ERRORS = [
    ("start_blocked", dw.StartBlockedError, dict(start=(0, 5, 0))),
    ("goal_blocked", dw.GoalBlockedError, dict(goal=(20, 17, 0))),
    ("out_of_bounds", dw.OutOfBoundsError, dict(start=(21, 5, 6))),
    ("invalid_request", dw.InvalidRequestError, dict(lambdas=(0.9, 0.9))),
    ("no_path", dw.NoPathError, dict(wind=(0, 12, 0), airspeed_mps=6.0)),
    ("search_limit", dw.SearchLimitError, dict(extra={"max_expansions": 1})),
]


@pytest.mark.parametrize(("code", "cls", "change"), ERRORS, ids=[e[0] for e in ERRORS])
def test_plan_errors(client: dw.Client, code: str, cls: type, change: dict) -> None:
    t = _paper_terrain(client)
    kw = {"start": (0, 5, 6), "goal": (20, 17, 17), **change}
    start, goal = kw.pop("start"), kw.pop("goal")
    with pytest.raises(cls) as info:
        client.plan(t["terrain_id"], start, goal, **kw)
    assert (info.value.code, info.value.status) == (code, cls.status)
    assert info.value.detail and info.value.problem["code"] == code


def test_not_found_errors(client: dw.Client) -> None:
    with pytest.raises(dw.TerrainNotFoundError) as info:
        client.get_terrain("t_does_not_exist")
    assert info.value.status == 404
    with pytest.raises(dw.PlanNotFoundError):
        client.get_plan("p_does_not_exist")
    with pytest.raises(dw.TerrainNotFoundError):
        client.delete_terrain("t_does_not_exist")


def test_validation_errors_list_fields(client: dw.Client) -> None:
    with pytest.raises(dw.InvalidRequestError) as info:
        client.upload_terrain([[0.0, 1.0]], cell_m=-1)
    assert any("cell_m" in [str(p) for p in e["loc"]] for e in info.value.errors)


# -- settings that need their own service ----------------------------------------------------------


@pytest.fixture(scope="module", params=["in-process", "live"])
def strict_url(request: pytest.FixtureRequest) -> Iterator[tuple[str, httpx.Client]]:
    """A service with an API key and a 100-cell terrain limit."""
    if request.param == "in-process":
        with InProcessApp(_app(api_keys=["k1", "k2"], max_terrain_cells=100)) as app:
            yield "http://testserver", httpx.Client(transport=app.transport())
    else:
        if service_importable():
            pytest.skip(service_importable())
        with live_service({"DOWNWIND_API_KEYS": "k1,k2", "DOWNWIND_MAX_TERRAIN_CELLS": "100"}) as url:
            yield url, httpx.Client()


def test_api_key(strict_url: tuple[str, httpx.Client]) -> None:
    url, http = strict_url
    small = [[0.0] * 5] * 5
    with dw.Client(url, http_client=http) as anon, pytest.raises(dw.UnauthorizedError) as info:
        anon.upload_terrain(small)
    assert info.value.status == 401
    with dw.Client(url, api_key="wrong", http_client=http) as bad, pytest.raises(dw.UnauthorizedError):
        bad.upload_terrain(small)
    with dw.Client(url, api_key="k2", http_client=http) as good:
        assert good.upload_terrain(small)["shape"]["nx"] == 5
        with pytest.raises(dw.TooLargeError) as info:
            good.upload_terrain([[0.0] * 11] * 10)
        assert info.value.status == 413 and "100" in info.value.detail


@pytest.fixture(scope="module", params=["in-process", "live"])
def store_down_url(request: pytest.FixtureRequest) -> Iterator[str | InProcessApp]:
    """A service whose Redis is unreachable (port 1), so terrain calls answer 503."""
    dead = "redis://127.0.0.1:1/0"
    if request.param == "in-process":
        with InProcessApp(_app(redis_url=dead, retry_after_s=2)) as app:
            yield app
    else:
        with live_service({"DOWNWIND_REDIS_URL": dead, "DOWNWIND_RETRY_AFTER_S": "2"}) as url:
            yield url


def test_retry_on_real_503(store_down_url) -> None:
    counter = Counter()
    if isinstance(store_down_url, InProcessApp):
        base, http = (
            "http://testserver",
            httpx.Client(transport=store_down_url.transport(), event_hooks={"request": [counter]}),
        )
    else:
        base, http = store_down_url, httpx.Client(event_hooks={"request": [counter]})
    sleeps: list[float] = []
    with dw.Client(base, http_client=http, max_retries=3) as c:
        c._sleep = sleeps.append  # type: ignore[method-assign]
        assert c.health() == {"status": "ok"}  # liveness does not need the store
        counter.n = 0
        with pytest.raises(dw.UnavailableError) as info:
            c.upload_terrain([[0.0] * 3] * 3)
    assert counter.n == 4 and sleeps == [2.0, 2.0, 2.0]  # 1 + max_retries tries, Retry-After: 2
    assert info.value.status == 503 and info.value.response.headers["retry-after"] == "2"
    http.close()


# -- async ------------------------------------------------------------------------------------------


async def test_async_in_process() -> None:
    app = _app()
    async with asgi_lifespan(app):
        http = httpx.AsyncClient(transport=httpx.ASGITransport(app=app))
        async with dw.AsyncClient("http://testserver", http_client=http) as c:
            await _async_every_method(c)
        await http.aclose()


async def test_async_live(service_url: str) -> None:
    async with dw.AsyncClient(service_url) as c:
        await _async_every_method(c)


async def _async_every_method(c: dw.AsyncClient) -> None:
    assert (await c.health())["status"] == "ok"
    heights = json.loads((CURL_DIR / "terrain-paper-21.json").read_text())["heights_m"]
    t = await c.upload_terrain(heights)
    assert (await c.upload_terrain_file(CURL_DIR / "terrain-paper-21.json"))["terrain_id"] == t["terrain_id"]
    assert (await c.get_terrain(t["terrain_id"]))["shape"]["nx"] == 21
    p = await c.plan(t["terrain_id"], (0, 5, 6), (20, 17, 17), **FIXED)
    assert (await c.get_plan(p["plan_id"]))["metrics"] == p["metrics"]
    with pytest.raises(dw.StartBlockedError):
        await c.plan(t["terrain_id"], (0, 5, 0), (20, 17, 17))
    est = await c.estimate_wind(json.loads((CURL_DIR / "estimate-wind.json").read_text())["samples"])
    assert est["samples"][0]["wind_mps"] == pytest.approx([1.0, 0.5, 0.0], abs=1e-9)
    doomed = await c.upload_terrain(heights, clearance_m=15)
    await c.delete_terrain(doomed["terrain_id"])
    with pytest.raises(dw.TerrainNotFoundError):
        await c.get_terrain(doomed["terrain_id"])


def test_geotiff_upload(client: dw.Client, tmp_path: Path) -> None:
    """A GeoTIFF goes as multipart ``file``; a service that does not take it
    yet gets a clear error, one that does gives the 21x21 terrain."""
    rasterio = pytest.importorskip("rasterio", reason="rasterio writes the test GeoTIFF")
    from rasterio.transform import Affine

    heights = np.array(json.loads((CURL_DIR / "terrain-paper-21.json").read_text())["heights_m"])
    tif = tmp_path / "paper.tif"
    profile = dict(
        driver="GTiff",
        width=21,
        height=21,
        count=1,
        dtype="float64",
        crs="EPSG:32633",
        transform=Affine(10.0, 0.0, 500000 - 5, 0.0, -10.0, 4500000 + 205),
    )
    with rasterio.open(tif, "w", **profile) as dst:
        dst.write(heights[::-1], 1)  # raster row 0 is north
    try:
        t = client.upload_terrain_file(tif)
    except dw.DownwindError as exc:
        assert "does not take GeoTIFF uploads" in exc.detail, exc
        assert exc.status == 422 or exc.status == 415
    else:
        assert t["shape"]["nx"] == 21 and t["shape"]["ny"] == 21
        assert t["height_range_m"] == pytest.approx([0.0, 196.5], abs=0.01)


def test_overloaded_then_retry_succeeds() -> None:
    """One worker, no queue: while a slow plan runs, another plan gets 503
    ``overloaded`` with Retry-After; a client with retries waits and gets it."""
    import threading

    from core.scenarios import hilly_heights

    with InProcessApp(_app(queue_size=0, retry_after_s=1)) as app:

        def client(**kw) -> dw.Client:
            return dw.Client("http://testserver", http_client=httpx.Client(transport=app.transport()), **kw)

        heights = hilly_heights(150, 150)
        with client(max_retries=0) as c:
            tid = c.upload_terrain(heights, z_max_m=400)["terrain_id"]
            c.plan(tid, (0, 0, 30), (3, 3, 30))  # attaches the terrain to the worker, compiles the kernel
        # lambda = (0, 1) with the admissible heuristic, in a wind that blows along each horizontal axis
        # in turn (a move along it costs nothing then, which leaves the heuristic at 0, model.md "The
        # lattice weighted bound"), is a Dijkstra over the whole grid: ~0.5 s.
        slow = dict(
            wind=[(0.0, (1, 0, 0)), (1.0, (-1, 0, 0)), (2.0, (0, 1, 0)), (3.0, (0, -1, 0))],
            objective="weighted",
            lambdas=(0, 1),
            heuristic="admissible",
            neighborhood="full26",
        )
        result: dict = {}

        def run_slow() -> None:
            with client(max_retries=0, timeout=60) as c:
                result["plan"] = c.plan(tid, (0, 0, 30), (149, 149, 30), **slow)

        thread = threading.Thread(target=run_slow)
        thread.start()
        try:
            import time

            time.sleep(0.15)
            with client(max_retries=0) as c, pytest.raises(dw.OverloadedError) as info:
                c.plan(tid, (0, 0, 30), (149, 148, 30), **slow)
            assert info.value.status == 503 and info.value.response.headers["retry-after"] == "1"
            sleeps: list[float] = []
            with client(max_retries=50, max_retry_wait_s=0.2) as c:  # up to ~10 s on a busy machine
                real_sleep = c._sleep
                c._sleep = lambda s: (sleeps.append(s), real_sleep(s))  # type: ignore[method-assign]
                plan = c.plan(tid, (0, 0, 30), (148, 149, 30), **slow)
            assert plan["goal"]["index"] == [148, 149, 30]
            assert sleeps and all(s == 0.2 for s in sleeps)  # Retry-After 1 s, capped at 0.2 s
        finally:
            thread.join(timeout=60)
        assert result["plan"]["search"]["expanded"] > 100_000
