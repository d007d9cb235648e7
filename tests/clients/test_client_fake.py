"""The client against an api.md-shaped fake (httpx.MockTransport): every
method, sync and async, every error class, the 503 retry, the headers."""

from __future__ import annotations

import json
from pathlib import Path

import downwind_client as dw
import httpx
import numpy as np
import pytest
from downwind_client import AsyncClient, Client

from tests.clients.support import FakeAPI, problem


def make_client(fake: FakeAPI, **kw) -> Client:
    return Client("http://dw.test", http_client=httpx.Client(transport=fake.transport()), **kw)


def make_async(fake: FakeAPI, **kw) -> AsyncClient:
    return AsyncClient(
        "http://dw.test", http_client=httpx.AsyncClient(transport=fake.async_transport()), **kw
    )


HEIGHTS = [[0.0, 5.0, 0.0], [2.5, 10.0, 1.0]]


def test_every_method_sync(fake: FakeAPI) -> None:
    with make_client(fake) as c:
        assert c.health() == {"status": "ok"}
        t = c.upload_terrain(np.array(HEIGHTS), cell_m=5, dz_m=2.5, clearance_m=0)
        assert t["created"] is True and t["shape"] == {"nx": 3, "ny": 2, "nz": 21}
        sent = json.loads(fake.requests[-1].content)
        assert sent == {"heights_m": HEIGHTS, "cell_m": 5, "dz_m": 2.5, "clearance_m": 0}
        assert c.upload_terrain(HEIGHTS, cell_m=5, dz_m=2.5, clearance_m=0)["created"] is False
        assert c.get_terrain(t["terrain_id"])["terrain_id"] == t["terrain_id"]
        p = c.plan(
            t["terrain_id"],
            (0, 0, 1),
            (2, 1, 1),
            wind="0:1,1,1;20:-1,1,0",
            lambdas=(0.6, 0.4),
            objective="time",
            neighborhood="full26",
            airspeed_mps=7.5,
            compare_classic=True,
        )
        sent = json.loads(fake.requests[-1].content)
        assert sent == {
            "terrain_id": t["terrain_id"],
            "start": {"index": [0, 0, 1]},
            "goal": {"index": [2, 1, 1]},
            "wind": {
                "interpolation": "step",
                "samples": [
                    {"t_s": 0.0, "vector_mps": [1.0, 1.0, 1.0]},
                    {"t_s": 20.0, "vector_mps": [-1.0, 1.0, 0.0]},
                ],
            },
            "weights": {"lambda1": 0.6, "lambda2": 0.4},
            "objective": "time",
            "neighborhood": "full26",
            "compare_classic": True,
            "aircraft": {"airspeed_mps": 7.5},
        }
        assert p["classic"]["savings_pct"]["length"] == pytest.approx(9.09)
        assert c.get_plan(p["plan_id"])["plan_id"] == p["plan_id"]
        assert json.loads(c.export_plan(p["plan_id"]))["geometry"]["type"] == "LineString"
        est = c.estimate_wind(
            [
                {
                    "t_s": 0,
                    "gps_velocity_ned_mps": [6.5, 1, 0],
                    "body_velocity_mps": [6, 0, 0],
                    "attitude_rad": [0, 0, 0],
                }
            ],
            bin_s=10,
        )
        assert est["series"]["samples"][0]["vector_mps"] == [1.0, 0.5, 0.0]
        assert json.loads(fake.requests[-1].content)["bin_s"] == 10
        assert c.delete_terrain(t["terrain_id"]) is None
        with pytest.raises(dw.TerrainNotFoundError):
            c.get_terrain(t["terrain_id"])


async def test_every_method_async(fake: FakeAPI) -> None:
    async with make_async(fake) as c:
        assert await c.health() == {"status": "ok"}
        t = await c.upload_terrain(HEIGHTS)
        assert (await c.get_terrain(t["terrain_id"]))["shape"]["nx"] == 3
        p = await c.plan(t["terrain_id"], (0, 0, 1), {"position_m": [20, 10, 10]}, wind=(1, 0, 0))
        sent = json.loads(fake.requests[-1].content)
        assert sent["goal"] == {"position_m": [20, 10, 10]}
        assert sent["wind"] == {"interpolation": "step", "samples": [{"t_s": 0.0, "vector_mps": [1.0, 0, 0]}]}
        assert (await c.get_plan(p["plan_id"]))["metrics"]["length_m"] == 200.0
        assert "LineString" in await c.export_plan(p["plan_id"])
        est = await c.estimate_wind(
            [
                {
                    "t_s": 0,
                    "gps_velocity_ned_mps": [6.5, 1, 0],
                    "body_velocity_mps": [6, 0, 0],
                    "attitude_rad": [0, 0, 0],
                }
            ]
        )
        assert est["series"] is None and len(est["samples"]) == 1
        await c.delete_terrain(t["terrain_id"])
        with pytest.raises(dw.TerrainNotFoundError):
            await c.delete_terrain(t["terrain_id"])


def test_upload_files_and_progress(fake: FakeAPI, tmp_path: Path) -> None:
    npy = tmp_path / "h.npy"
    np.save(npy, np.array(HEIGHTS))
    js = tmp_path / "h.json"
    js.write_text(json.dumps({"heights_m": HEIGHTS, "cell_m": 20}))
    asc = tmp_path / "h.asc"
    asc.write_text(
        "ncols 3\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 10\nNODATA_value -9999\n2.5 10 1\n0 5 0\n"
    )
    seen: list[tuple[int, int]] = []
    with make_client(fake) as c:
        c.upload_terrain_file(npy, dz_m=5, progress=lambda s, t: seen.append((s, t)))
        assert json.loads(fake.requests[-1].content) == {"heights_m": HEIGHTS, "dz_m": 5}
        assert seen[0][0] == 0 and seen[-1][0] == seen[-1][1] == len(fake.requests[-1].content)
        c.upload_terrain_file(js, cell_m=10)  # the flag wins over the file's own parameter
        assert json.loads(fake.requests[-1].content) == {"heights_m": HEIGHTS, "cell_m": 10}
        c.upload_terrain_file(asc, cell_m=10, side_rule="max8")
        req = fake.requests[-1]
        assert req.headers["content-type"].startswith("multipart/form-data; boundary=")
        raw = req.content.decode()
        assert 'name="file"; filename="h.asc"' in raw and "NODATA_value -9999" in raw
        assert 'name="cell_m"\r\n\r\n10\r' in raw and 'name="side_rule"\r\n\r\nmax8' in raw
        with pytest.raises(ValueError, match="unsupported"):
            c.upload_terrain_file(tmp_path / "h.png")


def test_big_upload_progress_is_chunked(fake: FakeAPI) -> None:
    heights = np.arange(300 * 300, dtype=float).reshape(300, 300)
    seen: list[int] = []
    with make_client(fake) as c:
        c.upload_terrain(heights, progress=lambda s, t: seen.append(s))
    size = len(fake.requests[-1].content)
    assert fake.requests[-1].headers["content-length"] == str(size)
    assert len(seen) > 3 and seen == sorted(seen) and seen[-1] == size


ERROR_CASES = [(code, cls.status, cls) for code, cls in sorted(dw.ERROR_CLASSES.items())]


@pytest.mark.parametrize(("code", "status", "cls"), ERROR_CASES, ids=[c[0] for c in ERROR_CASES])
def test_each_code_raises_its_class(fake: FakeAPI, code: str, status: int, cls: type) -> None:
    fake.queue.append(
        problem(status, code, f"detail of {code}", errors=[{"loc": ["body", "x"], "msg": "bad"}])
    )
    with make_client(fake, max_retries=0) as c, pytest.raises(cls) as info:
        c.get_plan("p_x")
    err = info.value
    assert type(err) is cls
    assert (err.code, err.status, err.detail) == (code, status, f"detail of {code}")
    assert err.errors == [{"loc": ["body", "x"], "msg": "bad"}]
    assert isinstance(err, dw.APIStatusError) and isinstance(err, dw.DownwindError)
    assert isinstance(err, dw.STATUS_CLASSES[status])


@pytest.mark.parametrize(
    ("status", "cls"),
    [
        (400, dw.BadRequestError),
        (404, dw.NotFoundError),
        (413, dw.PayloadTooLargeError),
        (422, dw.UnprocessableEntityError),
        (429, dw.RateLimitError),
        (500, dw.InternalServerError),
        (502, dw.InternalServerError),
        (418, dw.APIStatusError),
    ],
    ids=lambda v: str(v) if isinstance(v, int) else None,
)
def test_unknown_code_maps_by_status(fake: FakeAPI, status: int, cls: type) -> None:
    fake.queue.append(problem(status, "brand_new_code", "something new"))
    with make_client(fake) as c, pytest.raises(dw.APIStatusError) as info:
        c.health()
    assert type(info.value) is cls
    assert (info.value.code, info.value.status, info.value.detail) == (
        "brand_new_code",
        status,
        "something new",
    )


def test_non_json_error_body(fake: FakeAPI) -> None:
    fake.queue.append(httpx.Response(500, text="<html>boom</html>"))
    with make_client(fake) as c, pytest.raises(dw.InternalServerError) as info:
        c.health()
    assert info.value.status == 500 and info.value.problem == {}


def test_api_key_sent_both_ways(monkeypatch: pytest.MonkeyPatch) -> None:
    fake = FakeAPI(api_key="s3cret")
    with make_client(fake, api_key="s3cret") as c:
        c.upload_terrain(HEIGHTS)
    h = fake.requests[-1].headers
    assert h["authorization"] == "Bearer s3cret" and h["x-api-key"] == "s3cret"
    with make_client(fake, api_key="wrong") as c, pytest.raises(dw.UnauthorizedError) as info:
        c.upload_terrain(HEIGHTS)
    assert info.value.status == 401
    monkeypatch.setenv("DOWNWIND_API_KEY", "s3cret")
    with make_client(fake) as c:
        assert c.upload_terrain(HEIGHTS)["created"] is False


def test_base_url_from_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DOWNWIND_URL", raising=False)
    assert Client().base_url == "http://127.0.0.1:8000"
    monkeypatch.setenv("DOWNWIND_URL", "http://farm.example:9000/")
    assert Client().base_url == "http://farm.example:9000"
    assert Client("http://given:1").base_url == "http://given:1"


def _overloaded(retry_after: str | None) -> httpx.Response:
    return problem(
        503, "overloaded", "queue full", headers={"retry-after": retry_after} if retry_after else None
    )


def test_retry_503_honours_retry_after(fake: FakeAPI) -> None:
    fake.queue += [_overloaded("2"), _overloaded("1")]
    sleeps: list[float] = []
    with make_client(fake, max_retries=3) as c:
        c._sleep = sleeps.append  # type: ignore[method-assign]
        assert c.health() == {"status": "ok"}
    assert sleeps == [2.0, 1.0] and len(fake.requests) == 3


def test_retry_gives_up_after_max_retries(fake: FakeAPI) -> None:
    fake.queue += [_overloaded("1")] * 5
    sleeps: list[float] = []
    with make_client(fake, max_retries=2) as c:
        c._sleep = sleeps.append  # type: ignore[method-assign]
        with pytest.raises(dw.OverloadedError) as info:
            c.health()
    assert len(fake.requests) == 3 and sleeps == [1.0, 1.0]
    assert info.value.response is not None and info.value.response.headers["retry-after"] == "1"


def test_retry_wait_is_capped_and_other_errors_not_retried(fake: FakeAPI) -> None:
    fake.queue += [_overloaded("3600"), _overloaded(None), problem(503, "unavailable", "store down")]
    sleeps: list[float] = []
    with make_client(fake, max_retries=2, max_retry_wait_s=0.25) as c:
        c._sleep = sleeps.append  # type: ignore[method-assign]
        with pytest.raises(dw.UnavailableError):
            c.health()
    assert sleeps == [0.25, 0.25]  # capped; without Retry-After the back-off (1 s) is capped too
    auth_limit = problem(429, "rate_limited", "slow down", setting="DOWNWIND_AUTH_FAIL_LIMIT")
    fake.queue += [auth_limit, problem(422, "no_path", "wind too strong")]
    with make_client(fake, max_retries=5) as c:
        c._sleep = sleeps.append  # type: ignore[method-assign]
        with pytest.raises(dw.RateLimitedError):  # failed authentication: waiting does not help
            c.health()
        with pytest.raises(dw.NoPathError, match="wind too strong"):
            c.health()
    assert sleeps == [0.25, 0.25]


def test_retry_the_per_client_rate_limit_after_its_retry_after(fake: FakeAPI) -> None:
    limited = problem(
        429, "rate_limited", "used up", headers={"retry-after": "3"}, setting="DOWNWIND_RATE_LIMIT"
    )
    fake.queue += [limited]
    sleeps: list[float] = []
    with make_client(fake, max_retries=2) as c:
        c._sleep = sleeps.append  # type: ignore[method-assign]
        assert c.health() == {"status": "ok"}
    assert sleeps == [3.0] and len(fake.requests) == 2


def test_retry_never_when_max_retries_zero(fake: FakeAPI) -> None:
    fake.queue += [_overloaded("1")]
    with make_client(fake, max_retries=0) as c, pytest.raises(dw.OverloadedError):
        c.health()
    assert len(fake.requests) == 1


async def test_async_retry_503(fake: FakeAPI) -> None:
    fake.queue += [_overloaded("2")]
    sleeps: list[float] = []

    async def record(s: float) -> None:
        sleeps.append(s)

    async with make_async(fake, max_retries=1) as c:
        c._sleep = record  # type: ignore[method-assign]
        assert await c.health() == {"status": "ok"}
    assert sleeps == [2.0]


def test_retry_after_http_date(fake: FakeAPI) -> None:
    import email.utils
    import time

    fake.queue += [_overloaded(email.utils.formatdate(time.time() + 30, usegmt=True))]
    sleeps: list[float] = []
    with make_client(fake, max_retries=1) as c:
        c._sleep = sleeps.append  # type: ignore[method-assign]
        c.health()
    assert 25 < sleeps[0] <= 30


def test_injected_client_is_not_closed(fake: FakeAPI) -> None:
    http = httpx.Client(transport=fake.transport())
    with Client("http://dw.test", http_client=http) as c:
        c.health()
    assert not http.is_closed
    own = Client("http://dw.test")
    own.close()
    assert own._http.is_closed


def test_nan_is_refused_before_sending(fake: FakeAPI) -> None:
    with make_client(fake) as c, pytest.raises(ValueError):
        c.plan("t_x", (0, 0, 0), (1, 1, 1), airspeed_mps=float("nan"))
    assert fake.requests == []


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            "0:1,1,1;20:-1,1,0",
            [{"t_s": 0.0, "vector_mps": [1.0, 1.0, 1.0]}, {"t_s": 20.0, "vector_mps": [-1.0, 1.0, 0.0]}],
        ),
        ("1,2,3", [{"t_s": 0.0, "vector_mps": [1.0, 2.0, 3.0]}]),
        (" 5 : -1.5, 0, 0 ; ", [{"t_s": 5.0, "vector_mps": [-1.5, 0.0, 0.0]}]),
        ("5@270", [{"t_s": 0.0, "speed_mps": 5.0, "from_deg": 270.0}]),
        (
            "0:5@270;600:8@250",
            [
                {"t_s": 0.0, "speed_mps": 5.0, "from_deg": 270.0},
                {"t_s": 600.0, "speed_mps": 8.0, "from_deg": 250.0},
            ],
        ),
    ],
    ids=["two-samples", "constant", "spaces", "forecast-constant", "forecast-series"],
)
def test_parse_wind(text: str, expected: list) -> None:
    assert dw.parse_wind(text) == expected


@pytest.mark.parametrize(
    "text",
    ["", "0:1,1", "0:1,1,x", "0:1,1,nan", "0:5@", "0:nan@270"],
    ids=["empty", "short", "word", "nan", "no-direction", "nan-speed"],
)
def test_parse_wind_rejects(text: str) -> None:
    with pytest.raises(ValueError):
        dw.parse_wind(text)
