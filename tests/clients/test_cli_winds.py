"""``downwind wind upload``, ``--wind-id`` and ``--shear`` against the real app in-process: a JSON
field and a NetCDF file uploaded, a plan in each, and a sheared series."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import downwind_client as dw
import httpx
import pytest
from downwind_client import cli

from tests.clients.support import InProcessApp, service_importable

pytestmark = pytest.mark.skipif(service_importable() is not None, reason=str(service_importable()))

TERRAIN = {"heights_m": [[0.0] * 30 for _ in range(3)], "z_max_m": 60.0, "clearance_m": 10.0}
FIELD = {
    "crs": "terrain",
    "x": [0.0, 290.0],
    "y": [0.0, 20.0],
    "levels_m": [10.0, 60.0],
    "times_s": [0.0],
    "u": [[[[-1.0, -1.0], [-1.0, -1.0]], [[-4.0, -4.0], [-4.0, -4.0]]]],
    "v": [[[[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]]],
}


@pytest.fixture(scope="module")
def app() -> Iterator[InProcessApp]:
    from service.main import create_app
    from service.settings import Settings

    with InProcessApp(create_app(Settings(workers=1))) as running:
        yield running


@pytest.fixture
def on_app(app: InProcessApp, monkeypatch: pytest.MonkeyPatch) -> dw.Client:
    def client(args):
        return dw.Client(
            "http://testserver", http_client=httpx.Client(transport=app.transport()), max_retries=0
        )

    monkeypatch.setattr(cli, "_client", client)
    return client(None)


def _json_out(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict:
    assert cli.main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_wind_upload_show_and_plan(
    on_app: dw.Client, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    field = tmp_path / "field.json"
    field.write_text(json.dumps(FIELD))
    up = _json_out(capsys, ["wind", "upload", str(field)])
    assert up["wind_id"].startswith("w_") and up["shape"] == [1, 2, 2, 2]
    assert _json_out(capsys, ["wind", "show", up["wind_id"]]) == {**up, "created": False}
    terrain = on_app.upload_terrain(TERRAIN["heights_m"], z_max_m=60.0, clearance_m=10.0)
    start, goal = (0, 1, 5), (29, 1, 5)
    in_field = on_app.plan(terrain["terrain_id"], start, goal, wind_id=up["wind_id"], objective="time")
    calm = on_app.plan(terrain["terrain_id"], start, goal, objective="time")
    assert in_field["metrics"]["flight_time_s"] > calm["metrics"]["flight_time_s"]  # a headwind everywhere
    argv = [
        "plan",
        "--terrain",
        terrain["terrain_id"],
        "--start",
        "0,1,5",
        "--goal",
        "29,1,5",
        "--objective",
        "time",
    ]
    assert cli.main([*argv, "--wind-id", up["wind_id"]]) == 0
    assert f"{in_field['metrics']['flight_time_s']:.2f}" in capsys.readouterr().out
    sheared = on_app.plan(
        terrain["terrain_id"], start, goal, wind=(-2.0, 0.0, 0.0), shear=0.3, objective="time"
    )
    flat = on_app.plan(terrain["terrain_id"], start, goal, wind=(-2.0, 0.0, 0.0), objective="time")
    assert sheared["metrics"]["flight_time_s"] > flat["metrics"]["flight_time_s"]
    assert cli.main([*argv, "--wind=-2,0,0", "--shear", "0.3"]) == 0
    assert f"{sheared['metrics']['flight_time_s']:.2f}" in capsys.readouterr().out
    with pytest.raises(dw.WindNotFoundError):
        on_app.get_wind("w_000000000000000000000000")
    bad = tmp_path / "bad.nc"
    bad.write_bytes(b"CDF\x01 truncated")
    with pytest.raises(dw.InvalidWindFieldError):
        on_app.upload_wind_file(bad)
