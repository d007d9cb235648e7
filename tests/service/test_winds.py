"""POST /v1/winds and plans that name a field by ``wind_id`` (model.md "Wind", api.md "Wind fields"):
a JSON grid, a NetCDF and a GRIB file written here, and a plan in the field equal to the core's."""

from __future__ import annotations

import io
import os
import re
import tempfile
from datetime import UTC, datetime

import numpy as np
import pytest

from core import PlanOptions, VoxelParams, WindGrid, WindSeries, place_on_terrain_frame, plan, voxelise
from tests.service.test_api import problem

#: A flat 30 x 3 terrain of 10 m cells up to 60 m (clearance 10 m: levels 2..6 are free).
HEIGHTS = [[0.0] * 30 for _ in range(3)]
TERRAIN = {"heights_m": HEIGHTS, "cell_m": 10.0, "dz_m": 10.0, "z_max_m": 60.0, "clearance_m": 10.0}
#: A headwind growing with height: 1 m/s at 10 m above the ground, 4 m/s at 60 m.
FIELD = {
    "crs": "terrain",
    "x": [0.0, 290.0],
    "y": [0.0, 20.0],
    "levels_m": [10.0, 60.0],
    "times_s": [0.0],
    "u": [[[[-1.0, -1.0], [-1.0, -1.0]], [[-4.0, -4.0], [-4.0, -4.0]]]],
    "v": [[[[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]]],
}
START, GOAL = {"index": [0, 1, 5]}, {"index": [29, 1, 5]}


def _core_time(field: dict) -> float:
    terrain = voxelise(np.array(HEIGHTS), VoxelParams(cell_m=10.0, dz_m=10.0, z_max_m=60.0, clearance_m=10.0))
    uvw = np.stack([np.array(field["u"]), np.array(field["v"]), np.zeros(np.shape(field["u"]))], axis=-1)
    grid = WindGrid(
        np.array(field["times_s"]),
        np.array(field["levels_m"]),
        np.array(field["x"]),
        np.array(field["y"]),
        uvw,
    )
    wind = WindSeries.from_field(place_on_terrain_frame(grid, (30, 3), 10.0))
    return plan(terrain, (0, 1, 5), (29, 1, 5), wind, PlanOptions(objective="time")).metrics.flight_time_s


async def _terrain(app) -> str:
    r = await app.client.post("/v1/terrains", json=TERRAIN)
    assert r.status_code == 201, r.text
    return r.json()["terrain_id"]


async def test_a_json_field_is_stored_by_content_and_planned_in(app):
    r = await app.client.post("/v1/winds", json=FIELD)
    assert r.status_code == 201, r.text
    body = r.json()
    assert re.fullmatch(r"w_[0-9a-f]{24}", body["wind_id"]) and body["created"] is True
    assert body["shape"] == [1, 2, 2, 2] and body["levels_m"] == [10.0, 60.0]
    assert body["max_speed_mps"] == 4.0 and r.headers["location"] == f"/v1/winds/{body['wind_id']}"
    again = await app.client.post("/v1/winds", json=FIELD)
    assert again.json() == {**body, "created": False}
    got = await app.client.get(f"/v1/winds/{body['wind_id']}")
    assert got.status_code == 200 and got.json() == {**body, "created": False}

    terrain_id = await _terrain(app)
    request = {"terrain_id": terrain_id, "start": START, "goal": GOAL, "objective": "time"}
    r = await app.client.post("/v1/plans", json={**request, "wind": {"wind_id": body["wind_id"]}})
    assert r.status_code == 200, r.text
    in_field = r.json()
    assert in_field["metrics"]["flight_time_s"] == pytest.approx(_core_time(FIELD), rel=1e-12)
    # Into a headwind that grows with height the quickest path dips toward the ground.
    assert min(w["index"][2] for w in in_field["waypoints"]) < 5
    # A waypoint's wind is the field's at its voxel: at level 2 (20 m above the ground) u = -1.6.
    low = [w for w in in_field["waypoints"] if w["index"][2] == 2]
    assert low and low[0]["wind_mps"] == pytest.approx([-1.6, 0.0, 0.0], rel=1e-12)
    # The plan says which field it flew, as a request names it.
    assert in_field["wind"] == {"interpolation": "step", "wind_id": body["wind_id"], "depart_at": None}

    # A batch and a matrix take the wind_id too.
    batch = await app.client.post(
        "/v1/plans/batch",
        json={
            "terrain_id": terrain_id,
            "defaults": {"objective": "time", "wind": {"wind_id": body["wind_id"]}},
            "items": [{"id": "a", "start": START, "goal": GOAL}],
        },
    )
    assert batch.status_code == 200, batch.text
    item = batch.json()["results"][0]
    assert item["ok"] and item["metrics"]["flight_time_s"] == in_field["metrics"]["flight_time_s"]
    matrix = await app.client.post(
        "/v1/matrix",
        json={
            "terrain_id": terrain_id,
            "points": [START, GOAL],
            "objective": "time",
            "wind": {"wind_id": body["wind_id"]},
        },
    )
    assert matrix.status_code == 200, matrix.text
    assert matrix.json()["flight_time_s"][0][1] == pytest.approx(
        in_field["metrics"]["flight_time_s"], rel=1e-12
    )


async def test_unknown_and_malformed_fields_have_their_codes(app):
    problem(await app.client.get("/v1/winds/w_000000000000000000000000"), 404, "wind_not_found")
    terrain_id = await _terrain(app)
    plan_body = {"terrain_id": terrain_id, "start": START, "goal": GOAL, "objective": "time"}
    r = await app.client.post(
        "/v1/plans", json={**plan_body, "wind": {"wind_id": "w_000000000000000000000000"}}
    )
    problem(r, 404, "wind_not_found")
    ragged = {**FIELD, "u": [[[[-1.0], [-1.0, -1.0]], [[-4.0, -4.0], [-4.0, -4.0]]]]}
    problem(await app.client.post("/v1/winds", json=ragged), 422, "invalid_wind_field")
    unsorted = {**FIELD, "levels_m": [60.0, 10.0]}
    problem(await app.client.post("/v1/winds", json=unsorted), 422, "invalid_wind_field")
    files = {"file": ("wind.nc", b"not a wind file at all", "application/octet-stream")}
    problem(await app.client.post("/v1/winds", files=files), 422, "invalid_wind_field")
    both = {"wind_id": "w_000000000000000000000000", "samples": [{"t_s": 0, "vector_mps": [1, 0, 0]}]}
    problem(await app.client.post("/v1/plans", json={**plan_body, "wind": both}), 422, "invalid_request")


async def test_an_energy_plan_flies_a_field_and_a_shear(app):
    """model.md "The energy objective": each step's power in the wind of the voxel it leaves; in a
    constant wind its lattice path draws no more than the time plan's over the same lattice."""
    wind_id = (await app.client.post("/v1/winds", json=FIELD)).json()["wind_id"]
    terrain_id = await _terrain(app)
    base = {"terrain_id": terrain_id, "start": START, "goal": GOAL, "aircraft": {"profile": "zeng2019_quad"}}
    sheared = {
        "samples": [{"t_s": 0, "vector_mps": [-2.0, 0.0, 0.0]}],
        "shear": {"law": "power", "alpha": 0.3},
    }
    for wind in ({"wind_id": wind_id}, sheared):
        plans = {}
        for objective in ("energy", "time"):
            r = await app.client.post("/v1/plans", json={**base, "objective": objective, "wind": wind})
            assert r.status_code == 200, r.text
            plans[objective] = r.json()["metrics"]
        assert plans["energy"]["energy_wh"] <= plans["time"]["energy_wh"] * (1 + 1e-9)


async def test_depart_at_picks_the_window_of_a_field_with_absolute_times(app):
    # A calm first hour, then the headwind: departing in the second hour flies the headwind.
    calm = [[[[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]]]
    field = {**FIELD, "times_s": None, "times": ["2026-06-01T10:00:00Z", "2026-06-01T11:00:00Z"]}
    field["u"] = calm + FIELD["u"]
    field["v"] = calm + FIELD["v"]
    wind_id = (await app.client.post("/v1/winds", json=field)).json()["wind_id"]
    terrain_id = await _terrain(app)
    base = {"terrain_id": terrain_id, "start": START, "goal": GOAL, "objective": "time"}
    late = await app.client.post(
        "/v1/plans", json={**base, "wind": {"wind_id": wind_id, "depart_at": "2026-06-01T11:30:00Z"}}
    )
    assert late.status_code == 200, late.text
    assert late.json()["metrics"]["flight_time_s"] == pytest.approx(_core_time(FIELD), rel=1e-12)
    early = await app.client.post(
        "/v1/plans", json={**base, "wind": {"wind_id": wind_id, "depart_at": "2026-06-01T10:00:00Z"}}
    )
    assert early.json()["metrics"]["flight_time_s"] == pytest.approx(290.0 / 6.0, rel=1e-12)  # calm
    problem(
        await app.client.post("/v1/plans", json={**base, "wind": {"wind_id": wind_id}}),
        422,
        "invalid_request",
    )


async def test_a_plan_wind_may_carry_a_shear(app):
    terrain_id = await _terrain(app)
    base = {"terrain_id": terrain_id, "start": START, "goal": GOAL, "objective": "time"}
    samples = [{"t_s": 0, "vector_mps": [-2.0, 0.0, 0.0]}]
    flat = (await app.client.post("/v1/plans", json={**base, "wind": {"samples": samples}})).json()
    sheared = await app.client.post(
        "/v1/plans", json={**base, "wind": {"samples": samples, "shear": {"law": "power", "alpha": 0.3}}}
    )
    assert sheared.status_code == 200, sheared.text
    assert (
        sheared.json()["metrics"]["flight_time_s"] > flat["metrics"]["flight_time_s"]
    )  # 40 m AGL: more headwind
    # Each waypoint's wind, which the viewer and `downwind plot` draw, is the wind at its height
    # above the ground (flat, at 0 m): the sample's at the reference 10 m, scaled by (h / 10)^0.3.
    waypoints = (
        await app.client.post(
            "/v1/plans",
            json={
                **base,
                "path": "waypoints",
                "wind": {"samples": samples, "shear": {"law": "power", "alpha": 0.3}},
            },
        )
    ).json()["waypoints"]
    for wp in waypoints:
        height_m = wp["index"][2] * 10.0
        assert wp["wind_mps"] == pytest.approx([-2.0 * (height_m / 10.0) ** 0.3, 0.0, 0.0], rel=1e-12)
    r = await app.client.post(
        "/v1/plans", json={**base, "wind": {"samples": samples, "shear": {"law": "power", "z0_m": 0.1}}}
    )
    problem(r, 422, "invalid_request")


def _netcdf_bytes() -> bytes:
    xr = pytest.importorskip("xarray")
    pytest.importorskip("netCDF4")
    u = np.array(FIELD["u"], dtype=float)
    ds = xr.Dataset(
        {
            "u": (("time", "height", "y", "x"), u, {"standard_name": "eastward_wind", "units": "m s-1"}),
            "v": (("time", "height", "y", "x"), np.zeros_like(u), {"standard_name": "northward_wind"}),
        },
        coords={
            "time": np.array([np.datetime64("2026-06-01T10:00:00", "ns")]),
            "height": ("height", [10.0, 60.0], {"units": "m", "positive": "up"}),
            "y": [20.0, 0.0],  # stored north to south, as many products do: read back sorted
            "x": [0.0, 290.0],
        },
    )
    return _to_netcdf(ds)


def _to_netcdf(ds) -> bytes:
    handle, path = tempfile.mkstemp(suffix=".nc")
    os.close(handle)
    try:
        ds.to_netcdf(path, engine="netcdf4")
        with open(path, "rb") as f:
            return f.read()
    finally:
        os.unlink(path)


async def test_a_netcdf_file_reads_as_its_field(app):
    data = _netcdf_bytes()
    r = await app.client.post("/v1/winds", files={"file": ("wind.nc", data, "application/x-netcdf")})
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["times"] == ["2026-06-01T10:00:00Z"] and body["shape"] == [1, 2, 2, 2]
    assert body["crs"] == "terrain" and body["y_range"] == [0.0, 20.0]
    terrain_id = await _terrain(app)
    r = await app.client.post(
        "/v1/plans",
        json={
            "terrain_id": terrain_id,
            "start": START,
            "goal": GOAL,
            "objective": "time",
            "wind": {"wind_id": body["wind_id"], "depart_at": "2026-06-01T10:00:00Z"},
        },
    )
    assert r.status_code == 200, r.text
    assert r.json()["metrics"]["flight_time_s"] == pytest.approx(_core_time(FIELD), rel=1e-12)


def _grib_bytes() -> bytes:
    """Two GRIB 2 messages, u and v at 10 m above the ground on a 2 x 2 latitude/longitude grid."""
    eccodes = pytest.importorskip("eccodes")
    out = io.BytesIO()
    for short_name, values in (("u", [3.0, 4.0, 5.0, 6.0]), ("v", [1.0, 1.0, 1.0, 1.0])):
        gid = eccodes.codes_grib_new_from_samples("regular_ll_sfc_grib2")
        for key, value in (
            ("Ni", 2),
            ("Nj", 2),
            ("latitudeOfFirstGridPointInDegrees", 48.1),
            ("longitudeOfFirstGridPointInDegrees", 11.0),
            ("latitudeOfLastGridPointInDegrees", 48.0),
            ("longitudeOfLastGridPointInDegrees", 11.1),
            ("iDirectionIncrementInDegrees", 0.1),
            ("jDirectionIncrementInDegrees", 0.1),
            ("dataDate", 20260601),
            ("dataTime", 1000),
            ("typeOfFirstFixedSurface", 103),
            ("scaledValueOfFirstFixedSurface", 10),
            ("scaleFactorOfFirstFixedSurface", 0),
            ("shortName", short_name),
        ):
            eccodes.codes_set(gid, key, value)
        eccodes.codes_set_values(gid, values)
        out.write(eccodes.codes_get_message(gid))
        eccodes.codes_release(gid)
    return out.getvalue()


def test_a_grib_file_reads_as_its_field():
    pytest.importorskip("cfgrib")
    from core.windfile import read_wind_file

    grid = read_wind_file(_grib_bytes(), "grib")
    assert grid.crs == "EPSG:4326" and grid.absolute
    assert grid.times_s.tolist() == [datetime(2026, 6, 1, 10, tzinfo=UTC).timestamp()]
    assert grid.levels_m.tolist() == [10.0]
    assert grid.y_coords.tolist() == pytest.approx([48.0, 48.1]) and grid.x_coords.tolist() == pytest.approx(
        [11.0, 11.1]
    )
    # Scanned north to south in the file; read back south first: row 0 is latitude 48.0.
    np.testing.assert_allclose(grid.uvw[0, 0, :, :, 0], [[5.0, 6.0], [3.0, 4.0]], atol=1e-3)
    np.testing.assert_allclose(grid.uvw[0, 0, :, :, 1], [[1.0, 1.0], [1.0, 1.0]], atol=1e-3)
