"""The ``downwind`` console script and the curl scripts end to end against a
live ``python -m service`` on loopback: upload, plan, plot, batch."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import httpx
import pytest
from PIL import Image

from tests.clients.support import CURL_DIR, service_importable

pytestmark = pytest.mark.skipif(service_importable() is not None, reason=str(service_importable()))


def downwind(url: str, *args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    exe = shutil.which("downwind")
    assert exe, "the downwind console script is not installed (pip install -e ./clients/python)"
    env = {**os.environ, "DOWNWIND_URL": url, "COLUMNS": "120"}
    proc = subprocess.run([exe, *args], capture_output=True, text=True, env=env, timeout=120)
    if check:
        assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


#: The paper terrain's transit of these tests, as ``downwind plan`` takes it.
PAPER_TRANSIT = ("--start", "0,5,6", "--goal", "20,17,17")


def upload_paper_terrain(service_url: str) -> str:
    """``downwind terrain upload`` of the bundled paper terrain; its id."""
    proc = downwind(service_url, "terrain", "upload", str(CURL_DIR / "terrain-paper-21.json"))
    return json.loads(proc.stdout)["terrain_id"]


def test_upload_plan_plot(service_url: str, tmp_path: Path) -> None:
    up = downwind(service_url, "terrain", "upload", str(CURL_DIR / "terrain-paper-21.json"))
    terrain = json.loads(up.stdout)
    assert terrain["shape"] == {"nx": 21, "ny": 21, "nz": 21}
    tid = terrain["terrain_id"]
    assert json.loads(downwind(service_url, "terrain", "show", tid).stdout)["terrain_id"] == tid

    out = tmp_path / "plan.json"
    plan = downwind(
        service_url,
        "plan",
        "--terrain",
        tid,
        "--start",
        "4,4,7",
        "--goal",
        "19,19,14",
        "--wind",
        "0:1,1,1;20:-1,1,0",
        "--lambda",
        "0.6,0.4",
        "--airspeed-mps",
        "6",
        "--compare-classic",
        "--out",
        str(out),
    )
    for text in ("track length", "flight time", "distance energy", "classic A*", "saving %"):
        assert text in plan.stdout, plan.stdout
    saved = json.loads(out.read_text())
    assert saved["terrain_id"] == tid and saved["goal"]["index"] == [19, 19, 14]
    assert f"{saved['metrics']['length_m']:,.2f}" in plan.stdout

    png = tmp_path / "plan.png"
    downwind(
        service_url,
        "plot",
        str(out),
        "--terrain",
        tid,
        "--heights",
        str(CURL_DIR / "terrain-paper-21.json"),
        "-o",
        str(png),
        "--width-px",
        "1200",
        "--height-px",
        "520",
    )
    with Image.open(png) as img:
        assert img.format == "PNG" and img.size == (1200, 520)
        assert len(img.convert("RGB").getcolors(maxcolors=1 << 20) or []) > 500
    shutil.copy(png, _artifacts() / "cli-plan.png")


def test_plan_objective_time_json(service_url: str) -> None:
    tid = upload_paper_terrain(service_url)
    proc = downwind(
        service_url,
        "plan",
        "--terrain",
        tid,
        "--start",
        "0,5,6",
        "--goal",
        "20,17,17",
        "--wind",
        "1,1,1",
        "--objective",
        "time",
        "--neighborhood",
        "full26",
        "--json",
    )
    plan = json.loads(proc.stdout)
    assert plan["objective"] == "time" and plan["search"]["neighborhood"] == "full26"


def test_plan_at_the_best_airspeed_says_whether_it_fits_the_battery(service_url: str) -> None:
    tid = upload_paper_terrain(service_url)
    common = ("plan", "--terrain", tid, *PAPER_TRANSIT, "--wind", "0:4@270;20:6@225")
    asked = ("--profile", "spraying_hex_40kg", "--objective", "energy", "--battery-wh", "80")
    plan = json.loads(downwind(service_url, *common, *asked, "--airspeed-mps", "6:12:2", "--json").stdout)
    rows = plan["airspeeds"]
    assert [r["airspeed_mps"] for r in rows] == [6.0, 8.0, 10.0, 12.0]
    chosen = next(r for r in rows if r["chosen"])
    assert chosen["energy_wh"] == min(r["energy_wh"] for r in rows) == plan["metrics"]["energy_wh"]
    assert plan["battery"]["battery_wh"] == 80.0 and plan["battery"]["reserve_pct"] == 20.0
    # the table says the same, in words, below the metrics
    text = downwind(service_url, *common, *asked, "--airspeed-mps", "6:12:2").stdout
    battery = plan["battery"]
    said = "fits" if battery["feasible"] else "does NOT fit"
    assert f"battery: {said}, {abs(battery['margin_wh']):.1f} Wh" in text
    assert "airspeeds" in text and "chosen" in text and f"{plan['metrics']['energy_wh']:,.2f}" in text
    # a short battery, a reserve and the least time of two airspeeds
    short = (
        "--battery-wh",
        "20",
        "--reserve-pct",
        "30",
        "--airspeed-mps",
        "6,9",
        "--airspeed-select",
        "time",
    )
    plan = json.loads(downwind(service_url, *common, *asked[:2], *short, "--json").stdout)
    assert plan["battery"]["feasible"] is False and plan["battery"]["reserve_pct"] == 30.0
    chosen = next(r for r in plan["airspeeds"] if r["chosen"])
    assert chosen["flight_time_s"] == min(r["flight_time_s"] for r in plan["airspeeds"])
    bad = downwind(service_url, *common, "--airspeed-mps", "6:x", check=False)
    assert bad.returncode == 2 and "a range 'MIN:MAX[:STEP]'" in bad.stderr


def test_errors_exit_1(service_url: str) -> None:
    proc = downwind(
        service_url, "plan", "--terrain", "t_missing", "--start", "0,5,6", "--goal", "20,17,17", check=False
    )
    assert proc.returncode == 1 and "terrain_not_found" in proc.stderr
    proc = downwind(service_url, "plan", "--terrain", "t_x", "--start", "0,5", check=False)
    assert proc.returncode == 2


def test_batch(service_url: str, tmp_path: Path) -> None:
    tid = upload_paper_terrain(service_url)
    batch = tmp_path / "b.jsonl"
    batch.write_text(
        "\n".join(
            json.dumps(x)
            for x in [
                {"id": "down", "start": {"index": [0, 5, 6]}, "goal": {"index": [20, 17, 17]}},
                {
                    "id": "var",
                    "start": {"index": [4, 4, 7]},
                    "goal": {"index": [19, 19, 14]},
                    "wind": {
                        "samples": [
                            {"t_s": 0, "vector_mps": [1, 1, 1]},
                            {"t_s": 20, "vector_mps": [-1, 1, 0]},
                        ]
                    },
                },
                {"id": "bad", "start": {"index": [0, 5, 0]}, "goal": {"index": [20, 17, 17]}},
            ]
        )
        + "\n"
    )
    out = tmp_path / "r.jsonl"
    proc = downwind(
        service_url,
        "plan",
        "--terrain",
        tid,
        "--batch",
        str(batch),
        "--wind",
        "1,1,1",
        "--out",
        str(out),
        check=False,
    )
    assert proc.returncode == 1 and "2 planned, 1 failed" in proc.stderr
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["id"] for r in rows] == ["down", "var", "bad"]
    assert rows[0]["plan"]["waypoints"][0]["wind_mps"] == [1.0, 1.0, 1.0]  # --wind is the default
    assert rows[1]["plan"]["goal"]["index"] == [19, 19, 14]
    assert rows[2]["error"]["code"] == "start_blocked"


def _artifacts() -> Path:
    path = Path(__file__).resolve().parents[1] / "artifacts"
    path.mkdir(exist_ok=True)
    return path


def _sh(script: str, *args: str, url: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["bash", str(CURL_DIR / script), *args],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "DOWNWIND_URL": url},
    )


@pytest.mark.skipif(shutil.which("curl") is None, reason="curl is not installed")
def test_curl_scripts(service_url: str) -> None:
    up = _sh("upload.sh", url=service_url)
    assert up.returncode == 0, up.stderr
    tid = json.loads(up.stdout)["terrain_id"]
    plans = {}
    for args in (
        ("plan-fixed-wind.sh", tid, "downwind"),
        ("plan-fixed-wind.sh", tid, "upwind"),
        ("plan-variable-wind.sh", tid),
    ):
        proc = _sh(*args, url=service_url)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        plans[args[-1]] = json.loads(proc.stdout)
    assert plans["downwind"]["waypoints"][0]["wind_mps"] == [1.0, 1.0, 1.0]
    assert plans["upwind"]["waypoints"][0]["wind_mps"] == [-1.0, -1.0, -1.0]
    # Downwind is faster than upwind on the same track rules (the paper's Table 1).
    assert plans["downwind"]["metrics"]["flight_time_s"] < plans["upwind"]["metrics"]["flight_time_s"]
    assert plans[tid]["start"]["index"] == [4, 4, 7] and plans[tid]["classic"] is not None
    est = _sh("estimate-wind.sh", url=service_url)
    assert est.returncode == 0, est.stderr
    assert json.loads(est.stdout)["series"]["samples"][0]["vector_mps"] == pytest.approx([1.0, 0.5, 0.0])
    bad = _sh("plan-variable-wind.sh", "t_missing", url=service_url)
    assert bad.returncode != 0 and json.loads(bad.stdout)["code"] == "terrain_not_found"

    # The fleet scripts: every matrix cell and the async batch's results are the single plans'.
    matrix_body = json.loads((CURL_DIR / "matrix.json").read_text())
    proc = _sh("matrix.sh", tid, url=service_url)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    m = json.loads(proc.stdout)
    assert m["method"] == "one_to_many"
    points = matrix_body["points"]
    with httpx.Client(base_url=service_url, timeout=60) as c:
        for i, a in enumerate(points):
            for j, b in enumerate(points):
                single = c.post(
                    "/v1/plans",
                    json={
                        "terrain_id": tid,
                        "start": a,
                        "goal": b,
                        "wind": matrix_body["wind"],
                        "objective": "time",
                        "path": "waypoints",  # a matrix cell is the lattice path's (docs/fleet.md)
                    },
                ).json()
                assert m["flight_time_s"][i][j] == single["metrics"]["flight_time_s"], (i, j)
        proc = _sh("batch-job.sh", tid, url=service_url)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        job = json.loads(proc.stdout)
        assert job["state"] == "done" and job["progress"] == {"done": 3, "total": 3}
        results = job["result"]["results"]
        assert [r["id"] for r in results] == ["plot4->plot19", "plot0->plot20", "blocked"]
        assert results[2]["ok"] is False and results[2]["code"] == "start_blocked"
        batch_body = json.loads((CURL_DIR / "batch.json").read_text())
        first = batch_body["items"][0]
        single = c.post(
            "/v1/plans",
            json={
                "terrain_id": tid,
                "start": first["start"],
                "goal": first["goal"],
                **batch_body["defaults"],
            },
        ).json()
        assert results[0]["metrics"] == single["metrics"]


def test_geojson_out(service_url: str, tmp_path: Path) -> None:
    """--out FILE.geojson uses the service's export; without one, a clear error and no file."""
    tid = upload_paper_terrain(service_url)
    out = tmp_path / "plan.geojson"
    proc = downwind(
        service_url,
        "plan",
        "--terrain",
        tid,
        "--start",
        "0,5,6",
        "--goal",
        "20,17,17",
        "--out",
        str(out),
        check=False,
    )
    if proc.returncode == 0:
        feature = json.loads(out.read_text())
        assert "LineString" in json.dumps(feature)
    else:
        assert proc.returncode == 1 and "no GeoJSON export" in proc.stderr, proc.stderr
        assert not out.exists()
