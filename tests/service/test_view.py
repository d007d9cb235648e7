"""GET /v1/plans/{plan_id}/view in-process, and the viewer's helpers against independent oracles.

The page itself is drawn in Chromium by test_view_browser.py; here the tests check what the route
embeds for it: the plan as stored, the terrain as the heights endpoint serves it, the ground under
the track, and the classic path as the classic A* plans it in the plan's real wind.
"""

from __future__ import annotations

import html
import json
import re

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from service import viewer

DATA = re.compile(r'<script type="application/json" id="viewer-data">(.*?)</script>', re.S)

PAPER_VARIABLE = {
    "start": {"index": [4, 4, 7]},
    "goal": {"index": [19, 19, 14]},
    "wind": {
        "interpolation": "step",
        "samples": [{"t_s": 0, "vector_mps": [1, 1, 1]}, {"t_s": 20, "vector_mps": [-1, 1, 0]}],
    },
    "objective": "weighted",
    "weights": {"lambda1": 0.4, "lambda2": 0.6},
    "compare_classic": True,
}


def embedded(page: str) -> dict:
    match = DATA.search(page)
    assert match, page[:500]
    return json.loads(html.unescape(match.group(1)))


async def planned(app, terrain_id: str, **fields) -> dict:
    r = await app.client.post("/v1/plans", json={"terrain_id": terrain_id, **PAPER_VARIABLE, **fields})
    assert r.status_code == 200, r.text
    return r.json()


async def test_view_embeds_the_stored_plan_and_its_terrain(app, paper_terrain, paper_heights):
    plan = await planned(app, paper_terrain)
    r = await app.client.get(f"/v1/plans/{plan['plan_id']}/view")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    data = embedded(r.text)
    assert data["plan"] == (await app.client.get(f"/v1/plans/{plan['plan_id']}")).json()
    heights = (await app.client.get(f"/v1/terrains/{paper_terrain}/heights")).json()["heights_m"]
    assert data["terrain"]["stride"] == 1
    np.testing.assert_allclose(data["terrain"]["heights_m"], heights, atol=0.005)  # to the centimetre
    assert data["terrain"]["x_m"] == [10.0 * i for i in range(21)]
    assert data["classic"] is None
    # The scripts come from the service, never from elsewhere.
    sources = re.findall(r'(?:src|href)="([^"]+)"', r.text)
    assert sources and all(s.startswith("/viewer/assets/") for s in sources), sources
    for src in sources:
        asset = await app.client.get(src)
        assert asset.status_code == 200 and len(asset.content) > 500, src


async def test_standalone_page_inlines_everything(app, paper_terrain):
    plan = await planned(app, paper_terrain)
    r = await app.client.get(f"/v1/plans/{plan['plan_id']}/view", params={"standalone": "true"})
    assert r.status_code == 200
    assert not re.findall(r"<(?:script|link)\b[^>]*(?:src|href)=", r.text)
    assert viewer.PLOTLY_JS.read_text()[:2000] in r.text
    assert f"plotly.js v{viewer.PLOTLY_VERSION}" in r.text


async def test_classic_path_is_the_classic_plan_in_the_real_wind(app, paper_terrain):
    plan = await planned(app, paper_terrain)
    r = await app.client.get(f"/v1/plans/{plan['plan_id']}/view", params={"compare": "classic"})
    assert r.status_code == 200, r.text
    data = embedded(r.text)
    # Oracle: the classic A* asked for directly, in the wind the plan was really made in.
    direct = await planned(  # the classic comparison is its lattice path
        app,
        paper_terrain,
        objective="weighted",
        weights={"lambda1": 1, "lambda2": 0},
        compare_classic=False,
        path="waypoints",
    )
    drawn = [w["position_m"] for w in data["classic"]["waypoints"]]
    assert drawn == [w["position_m"] for w in direct["waypoints"]]
    assert data["classic"]["metrics"]["length_m"] == pytest.approx(plan["classic"]["metrics"]["length_m"])
    assert data["classic"]["note"] is None
    assert drawn != [w["position_m"] for w in plan["waypoints"]]


async def test_view_of_unknown_plan_is_a_problem(app):
    r = await app.client.get("/v1/plans/p_000000000000000000000000/view")
    assert r.status_code == 404 and r.headers["content-type"] == "application/problem+json"
    assert r.json()["code"] == "plan_not_found"
    r = await app.client.get("/v1/plans/p_000000000000000000000000/view", params={"compare": "nope"})
    assert r.status_code == 422 and r.json()["code"] == "invalid_request"


async def test_view_needs_the_api_key(make_app, paper_heights):
    app = await make_app("memory", api_keys=["k1"])
    r = await app.client.get("/v1/plans/p_000000000000000000000000/view")
    assert r.status_code == 401 and r.json()["code"] == "unauthorized"
    # The assets hold no data and stay open, like /docs/assets.
    assert (await app.client.get("/viewer/assets/viewer.js")).status_code == 200


# -- helpers -------------------------------------------------------------------------------------


def test_hillshade_matches_matplotlib():
    from matplotlib.colors import LightSource

    y, x = np.mgrid[0:30, 0:40] * 10.0
    heights = 40 * np.sin(x / 90.0) + 25 * np.cos(y / 70.0) + 0.05 * x
    ours = viewer.hillshade(heights, 10.0)
    assert 0 < ours.min()  # no shadow here, so matplotlib's clip does not bite
    # matplotlib's image row 0 is north, and it stretches the result to [0, 1].
    theirs = LightSource(azdeg=315, altdeg=45).hillshade(heights[::-1], dx=10.0, dy=10.0)[::-1]
    stretched = (ours - ours.min()) / (ours.max() - ours.min())
    np.testing.assert_allclose(stretched, theirs, atol=1e-12)


def test_hillshade_of_a_plane_facing_the_light_is_one():
    # A plane rising to the south-east at 45 degrees faces the light from the north-west, 45 up.
    slope = np.tan(np.radians(45)) / np.sqrt(2)
    y, x = np.mgrid[0:5, 0:5] * 10.0
    plane = slope * x - slope * y
    np.testing.assert_allclose(viewer.hillshade(plane, 10.0), 1.0, atol=1e-12)
    assert np.isnan(viewer.hillshade(np.where(x > 20, np.nan, plane), 10.0)[0, 4])


@given(ny=st.integers(1, 3000), nx=st.integers(1, 3000))
@example(ny=813, nx=1229)  # the square root's stride 2 keeps 407 x 615 cells, 305 too many
@settings(max_examples=200, deadline=None)
def test_map_stride_keeps_within_the_cell_budget(ny, nx):
    stride = viewer.map_stride(ny, nx)
    assert len(range(0, ny, stride)) * len(range(0, nx, stride)) <= max(viewer.MAX_MAP_CELLS, 1)
    if stride > 1:  # the smallest stride that does
        assert len(range(0, ny, stride - 1)) * len(range(0, nx, stride - 1)) > viewer.MAX_MAP_CELLS


def test_profile_samples_the_ground_at_the_waypoints():
    heights = np.arange(20.0).reshape(4, 5) * 3  # h[j, i] = 15 j + 3 i: bilinear is exact
    positions = np.array([[0.0, 0.0, 50.0], [40.0, 0.0, 50.0], [40.0, 30.0, 60.0]])
    prof = viewer.profile(heights, 10.0, positions)
    s = np.array(prof["s_m"])
    assert s[0] == 0 and s[-1] == 70.0 and 40.0 in s
    x = np.interp(s, [0, 40, 70], [0, 40, 40])
    y = np.interp(s, [0, 40, 70], [0, 0, 30])
    np.testing.assert_allclose(prof["ground_m"], 1.5 * y + 0.3 * x)


def test_wind_series_of_waypoints():
    wps = [
        {"t_s": 0.0, "wind_mps": [1, 1, 1]},
        {"t_s": 5.0, "wind_mps": [1, 1, 1]},
        {"t_s": 22.0, "wind_mps": [-1, 1, 0]},
        {"t_s": 30.0, "wind_mps": [-1, 1, 0]},
    ]
    assert viewer.wind_series_of(wps, 1000)["samples"] == [
        {"t_s": 0.0, "vector_mps": [1.0, 1.0, 1.0]},
        {"t_s": 22.0, "vector_mps": [-1.0, 1.0, 0.0]},
    ]
    many = [{"t_s": float(n), "wind_mps": [n, 0, 0]} for n in range(50)]
    capped = viewer.wind_series_of(many, 10)["samples"]
    assert len(capped) == 10 and capped[0]["t_s"] == 0 and capped[-1]["t_s"] == 49


def test_the_classic_re_plan_flies_the_plan_s_own_wind():
    wps = [{"t_s": 0.0, "wind_mps": [1, 1, 1]}, {"t_s": 24.0, "wind_mps": [-1, 1, 0]}]
    stored = {"start": {"index": [0, 0, 3]}, "goal": {"index": [9, 9, 3]}, "path": "legs", "waypoints": wps}
    stored["search"] = {"neighborhood": "forward17"}
    turning = {"interpolation": "step", "samples": [{"t_s": 0.0, "vector_mps": [1, 1, 1]}]}
    turning["samples"].append({"t_s": 20.0, "vector_mps": [-1, 1, 0]})
    assert viewer.classic_request({**stored, "wind": turning}, 1000)["wind"] == turning
    # a plan stored without its wind: the wind its waypoints met
    assert viewer.classic_request(stored, 1000)["wind"] == viewer.wind_series_of(wps, 1000)
