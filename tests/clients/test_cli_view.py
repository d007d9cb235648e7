"""`downwind view` and the PNG plot's classic path, against a live service; the plot's helpers."""

from __future__ import annotations

import html
import json
import re
from pathlib import Path

import numpy as np
import pytest
from downwind_client import plot

from tests.clients.support import CURL_DIR, service_importable
from tests.clients.test_cli_live import downwind, upload_paper_terrain

DATA = re.compile(r'<script type="application/json" id="viewer-data">(.*?)</script>', re.S)


def paper_plan(service_url: str, out: Path) -> dict:
    tid = upload_paper_terrain(service_url)
    downwind(
        service_url,
        *("plan", "--terrain", tid, "--start", "4,4,7", "--goal", "19,19,14"),
        *("--wind", "0:1,1,1;20:-1,1,0", "--lambda", "0.4,0.6", "--compare-classic", "--out", str(out)),
    )
    return json.loads(out.read_text())


@pytest.mark.skipif(service_importable() is not None, reason=str(service_importable()))
def test_view_writes_a_standalone_page(service_url: str, tmp_path: Path) -> None:
    plan = paper_plan(service_url, tmp_path / "plan.json")
    page = tmp_path / "view.html"
    proc = downwind(service_url, "view", plan["plan_id"], "--compare-classic", "-o", str(page), "--no-open")
    assert f"wrote {page}" in proc.stderr
    text = page.read_text()
    assert "<script src=" not in text and "plotly.js v" in text  # opens from disk, offline
    data = json.loads(html.unescape(DATA.search(text).group(1)))
    assert data["plan"]["plan_id"] == plan["plan_id"]
    assert data["classic"]["metrics"]["length_m"] == pytest.approx(plan["classic"]["metrics"]["length_m"])


@pytest.mark.skipif(service_importable() is not None, reason=str(service_importable()))
def test_plot_draws_the_classic_path(service_url: str, tmp_path: Path) -> None:
    from PIL import Image, ImageChops

    plan_file = tmp_path / "plan.json"
    paper_plan(service_url, plan_file)
    heights = str(CURL_DIR / "terrain-paper-21.json")
    pngs = {}
    for name, extra in (("with", []), ("without", ["--no-classic"])):
        pngs[name] = tmp_path / f"{name}.png"
        downwind(service_url, "plot", str(plan_file), "--heights", heights, "-o", str(pngs[name]), *extra)
    with Image.open(pngs["with"]) as a, Image.open(pngs["without"]) as b:
        diff = ImageChops.difference(a.convert("RGB"), b.convert("RGB"))
        # The classic path's dashes (and the legend's entry) are what differs.
        changed = diff.convert("L").point(lambda v: 255 if v > 20 else 0).histogram()[255]
    assert changed > 200


def test_speed_range_is_whole_metres_per_second():
    assert plot.speed_range(np.array([8.65, 8.92, np.nan])) == (8.0, 9.0)
    assert plot.speed_range(np.array([4.2, 7.9])) == (4.0, 8.0)
    assert plot.speed_range(np.array([6.0, 6.0])) == (6.0, 7.0)
    assert plot.speed_range(np.array([np.nan])) == (0.0, 1.0)


def test_lonlat_fit_recovers_an_affine_georeference():
    truth = np.array([[8.5, 1.3e-5, 2e-7], [47.2, -1e-7, 9e-6]])
    xy = [(0.0, 0.0), (100.0, 0.0), (100.0, 250.0), (40.0, 90.0)]
    wps = [{"position_m": [x, y, 30.0], "lonlat": list(truth @ [1.0, x, y])} for x, y in xy]
    np.testing.assert_allclose(plot.lonlat_fit({"waypoints": wps}), truth, rtol=1e-9, atol=1e-12)
    assert plot.lonlat_fit({"waypoints": wps[:2]}) is None
    assert plot.lonlat_fit({"waypoints": [{"position_m": [0.0, 0.0, 0.0]}] * 3}) is None
