"""The plan viewer renders in a real headless Chromium with the network cut off.

As in test_docs_browser.py, one ``sh`` runs in a network namespace holding only loopback (or, where
that is not permitted, with Chromium's proxy and resolver flags): it starts the service, uploads two
terrains (the paper's 21 x 21 height field as JSON, and the same heights as a UTM GeoTIFF) and plans
on each, then loads each plan's page in Chromium, dumping the DOM and taking a screenshot.

The page writes what plotly.js drew (its full data, by trace role) and every console problem into
``#viewer-state``; the tests check those against the plan JSON, which the page never computed:
the drawn track's length against ``metrics.length_m``, the classic path's against the plan's own
classic comparison. Screenshots are kept in ``tests/artifacts/`` (git-ignored): viewer-classic.png
and viewer-geotiff.png.
"""

from __future__ import annotations

import html
import json
import math
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import pytest

from tests.conftest import free_port
from tests.service.test_docs_browser import CHROMIUM_FLAGS, FALLBACK_FLAGS, netns_available, stop_group

CHROMIUM = shutil.which("chromium")
ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "tests" / "artifacts"
WINDOW = (1400, 1300)
SESSION_TIMEOUT_S = 180
PAGES = {"classic": "?compare=classic", "geotiff": ""}
STATE = re.compile(r'<script type="application/json" id="viewer-state">(.*?)</script>', re.S)

pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="Debian's chromium is not installed (apt-get install chromium)"
)

#: Run inside the namespace once the service answers: two terrains, two plans, their JSON to files.
SETUP = """
import json, sys, httpx
import numpy as np
from core.scenarios import hilly_heights
from tests.geotiffs import write_geotiff

url, work = sys.argv[1], sys.argv[2]
with httpx.Client(base_url=url, timeout=120) as c:
    heights = hilly_heights()
    terrain = c.post("/v1/terrains", json={"heights_m": heights.tolist()}).raise_for_status().json()
    body = {"terrain_id": terrain["terrain_id"], "start": {"index": [4, 4, 7]},
            "goal": {"index": [19, 19, 14]}, "objective": "weighted",
            "weights": {"lambda1": 0.4, "lambda2": 0.6}, "compare_classic": True,
            "wind": {"interpolation": "step", "samples": [{"t_s": 0, "vector_mps": [1, 1, 1]},
                                                          {"t_s": 20, "vector_mps": [-1, 1, 0]}]}}
    classic = c.post("/v1/plans", json=body).raise_for_status().json()
    tif = write_geotiff(__import__("pathlib").Path(work) / "dem.tif", heights, 500000.0, 5200210.0)
    with open(tif, "rb") as f:
        dem = c.post("/v1/terrains", files={"file": ("dem.tif", f, "image/tiff")},
                     data={"max_agl_m": "150"}).raise_for_status().json()
    w, s, e, n = dem["bounds_lonlat"]
    at = lambda f, g, alt: {"lonlat": [w + f * (e - w), s + g * (n - s)], "alt_m": alt}
    geo = c.post("/v1/plans", json={"terrain_id": dem["terrain_id"], "start": at(0.2, 0.15, 60),
                                    "goal": at(0.9, 0.85, 40),
                                    "wind": {"samples": [{"t_s": 0, "speed_mps": 3, "from_deg": 250}]},
                                    "aircraft": {"profile": "zeng2019_quad", "battery_wh": 10,
                                                 "airspeed_mps": [6, 10, 14]}})
    geo = geo.raise_for_status().json()
json.dump({"classic": classic, "geotiff": geo}, open(f"{work}/plans.json", "w"))
"""


def session_script(port: int, work: Path, isolated: bool) -> str:
    url = f"http://127.0.0.1:{port}"
    py = shlex.quote(sys.executable)
    flags = " ".join(
        shlex.quote(f)
        for f in [*CHROMIUM_FLAGS, "--enable-logging=stderr", "--v=0"] + ([] if isolated else FALLBACK_FLAGS)
        if not f.startswith("--window-size")
    )
    flags += f" --window-size={WINDOW[0]},{WINDOW[1]}"
    w = lambda name: shlex.quote(str(work / name))  # noqa: E731
    wait_healthy = (
        "import sys, time, urllib.request\n"
        "for _ in range(600):\n"
        "    try:\n"
        f"        urllib.request.urlopen('{url}/healthz', timeout=1); sys.exit(0)\n"
        "    except Exception: time.sleep(0.1)\n"
        "sys.exit(1)\n"
    )
    pages = []
    for name, query in PAGES.items():
        plan_id = f"$(cat {w(name + '.id')})"
        page = f'"{url}/v1/plans/{plan_id}/view{query}"'
        for mode, out in (("--dump-dom", f"> {w(name + '.html')}"), (f"--screenshot={work / name}.png", "")):
            profile = w(f"profile-{name}-{mode[2:6]}")
            pages.append(
                f"timeout 60 {shlex.quote(CHROMIUM or 'chromium')} {flags} --user-data-dir={profile} "
                f"{mode} {page} {out} 2>>{w(name + '-chromium.log')}"
            )
    read_ids = "".join(
        f'{py} -c \'import json,sys; print(json.load(open(sys.argv[1]))["{name}"]["plan_id"])\' '
        f"{w('plans.json')} > {w(name + '.id')} || exit 93\n"
        for name in PAGES
    )
    return (
        textwrap.dedent(f"""\
        set -u
        {"ip link set lo up || exit 90" if isolated else ""}
        {py} -m service > {w("service.log")} 2>&1 &
        svc=$!
        trap 'kill -TERM $svc 2>/dev/null; wait $svc 2>/dev/null' EXIT
        trap 'exit 143' TERM INT
        {py} -c {shlex.quote(wait_healthy)} || exit 91
        {py} -c {shlex.quote(SETUP)} {url} {shlex.quote(str(work))} > {w("setup.log")} 2>&1 || exit 92
    """)
        + read_ids
        + "\n".join(pages)
        + "\nexit 0\n"
    )


@pytest.fixture(scope="module")
def viewer_session():
    isolated = netns_available()
    with tempfile.TemporaryDirectory(prefix="downwind-viewer-") as tmp:
        work = Path(tmp)
        port = free_port()
        env = {k: v for k, v in os.environ.items() if not k.startswith("DOWNWIND_")}
        env.update(DOWNWIND_PORT=str(port), DOWNWIND_WORKERS="1", DOWNWIND_HOST="127.0.0.1")
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
        argv = (["unshare", "--net", "--"] if isolated else []) + [
            "sh",
            "-c",
            session_script(port, work, isolated),
        ]
        proc = subprocess.Popen(
            argv, cwd=ROOT, env=env, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
        )
        try:
            out, _ = proc.communicate(timeout=SESSION_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            stop_group(proc)
            pytest.fail(f"viewer session exceeded {SESSION_TIMEOUT_S} s")
        finally:
            stop_group(proc)

        def read(name: str) -> str:
            path = work / name
            return path.read_text(errors="replace") if path.exists() else ""

        assert proc.returncode == 0, (
            f"session exit {proc.returncode}\n{out.decode(errors='replace')}\nsetup:\n{read('setup.log')}\n"
            f"service log:\n{read('service.log')[-3000:]}"
        )
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        plans = json.loads(read("plans.json"))
        pages = {}
        for name in PAGES:
            shot = ARTIFACTS / f"viewer-{name}.png"
            if (work / f"{name}.png").exists():
                shutil.copyfile(work / f"{name}.png", shot)
                print(f"screenshot: {shot}")
            match = STATE.search(read(f"{name}.html"))
            pages[name] = {
                "plan": plans[name],
                "state": json.loads(html.unescape(match.group(1))) if match else {},
                "dom": read(f"{name}.html"),
                "chromium_log": read(f"{name}-chromium.log"),
                "shot": shot,
            }
        yield {"pages": pages, "service_log": read("service.log"), "isolated": isolated}


def traces(state: dict, plot: str, role: str) -> list[dict]:
    return [t for t in state["plots"][plot] if t.get("role") == role]


def polyline_m(xs: list, ys: list) -> float:
    """Length of a drawn polyline, metres; ``None`` separates pieces (plotly.js's gaps)."""
    total = 0.0
    for n in range(1, len(xs)):
        if None in (xs[n - 1], xs[n], ys[n - 1], ys[n]):
            continue
        total += math.hypot(xs[n] - xs[n - 1], ys[n] - ys[n - 1])
    return total


@pytest.mark.parametrize("name", list(PAGES))
def test_page_renders_without_console_problems(viewer_session, name):
    page = viewer_session["pages"][name]
    state = page["state"]
    assert state.get("rendered") is True, page["dom"][-2000:]
    assert state["problems"] == []
    # Chromium's own pages (chrome://...) log too; only the lines whose source is the service count.
    console = [
        line
        for line in page["chromium_log"].splitlines()
        if ":CONSOLE" in line and "source: http://127.0.0.1" in line
    ]
    assert console == [], console
    assert state["plots"]["map_svg_paths"] > 0 and state["plots"]["profile_svg_paths"] > 0


@pytest.mark.parametrize("name", list(PAGES))
def test_drawn_track_is_the_plans(viewer_session, name):
    page = viewer_session["pages"][name]
    plan, state = page["plan"], page["state"]
    (track,) = traces(state, "map", "path")
    assert track["x"] == [w["position_m"][0] for w in plan["waypoints"]]
    assert track["y"] == [w["position_m"][1] for w in plan["waypoints"]]
    horizontal = polyline_m(track["x"], track["y"])
    # The coloured legs cover the track exactly once.
    legs = traces(state, "map", "leg")
    assert sum(polyline_m(t["x"], t["y"]) for t in legs) == pytest.approx(horizontal, rel=1e-12)
    # The profile plots altitude (m) over horizontal distance (m): its drawn length is the 3-D track.
    (profile,) = traces(state, "profile", "profile")
    assert profile["x"][-1] == pytest.approx(horizontal, rel=1e-12)
    assert polyline_m(profile["x"], profile["y"]) == pytest.approx(plan["metrics"]["length_m"], rel=1e-9)


def test_classic_path_drawn_beside_it(viewer_session):
    page = viewer_session["pages"]["classic"]
    plan, state = page["plan"], page["state"]
    (classic_map,) = traces(state, "map", "classic")
    (classic_profile,) = traces(state, "profile", "classic-profile")
    assert classic_profile["x"][-1] == pytest.approx(
        polyline_m(classic_map["x"], classic_map["y"]), rel=1e-12
    )
    drawn = polyline_m(classic_profile["x"], classic_profile["y"])
    assert drawn == pytest.approx(plan["classic"]["metrics"]["length_m"], rel=1e-9)
    assert drawn != pytest.approx(plan["metrics"]["length_m"], rel=1e-6), "the two paths differ here"
    assert not traces(viewer_session["pages"]["geotiff"]["state"], "map", "classic")


def test_terrain_and_wind_drawn(viewer_session):
    for name, page in viewer_session["pages"].items():
        state, dom = page["state"], page["dom"]
        assert traces(state, "profile", "ground") and traces(state, "profile", "clearance"), name
        assert len(traces(state, "wind", "wind")) == 5, name
        assert 'class="hm' in dom or "heatmaplayer" in dom, name  # the hillshade
        assert "contour" in dom, name
        assert "annotation-arrow" in dom or 'class="annotation' in dom, name  # the wind arrows
    geo = viewer_session["pages"]["geotiff"]
    assert "lon " in geo["dom"] or "lat" in geo["dom"]
    # The classic page's wind turns at 20 s, between two waypoints: it is drawn turning then, from
    # the plan's own wind, and the wind east goes from 1 to -1 m/s there.
    classic = viewer_session["pages"]["classic"]["state"]
    east = next(t for t in traces(classic, "wind", "wind") if t["name"] == "wind east")
    assert 20.0 in east["x"] and east["y"][east["x"].index(20.0)] == -1.0 and east["y"][0] == 1.0
    assert all(w["t_s"] != 20.0 for w in viewer_session["pages"]["classic"]["plan"]["waypoints"])


def figures(dom: str) -> dict[str, str]:
    """The text of each box of the page's figures, by its ``data-metric``."""
    boxes = re.findall(r'<div class="figure" data-metric="([^"]+)">(.*?)</div></div>', dom, re.S)
    return {metric: html.unescape(re.sub(r"<[^>]+>", " | ", body)) for metric, body in boxes}


def test_figures_give_the_energy_the_battery_and_the_airspeed(viewer_session):
    """An operator reads the battery's energy, whether the transit fits and at what airspeed it is
    planned, with the table of a choice, from the plan's own figures (the page computes none)."""
    geo = viewer_session["pages"]["geotiff"]
    plan, shown = geo["plan"], figures(geo["dom"])
    assert f"{plan['metrics']['energy_wh']:.1f} Wh" in shown["energy_wh"], shown
    battery = plan["battery"]
    margin = battery["margin_wh"] if battery["feasible"] else -battery["margin_wh"]
    assert ("fits," if battery["feasible"] else "does not fit,") in shown["battery"]
    assert (
        f"{margin:.1f} Wh" in shown["battery"] and f"{battery['usable_wh']:.1f} Wh usable" in shown["battery"]
    )
    chosen = plan["aircraft"]["airspeed_mps"]
    assert f"{chosen:.1f} m/s" in shown["airspeed"] and "the best of 3" in shown["airspeed"], shown
    for row in plan["airspeeds"]:
        assert (
            f"{row['airspeed_mps']:.1f} m/s: {row['flight_time_s']:.1f} s, {row['energy_wh']:.1f} Wh"
            in shown["airspeed"]
        )
    # No energy model, no battery: the classic page shows neither, and its one airspeed plainly.
    classic = figures(viewer_session["pages"]["classic"]["dom"])
    assert "energy_wh" not in classic and "battery" not in classic
    assert "6.0 m/s" in classic["airspeed"] and "best of" not in classic["airspeed"]
    assert "classic A*" in classic["flight_time_s"]


def test_assets_served_by_the_service(viewer_session):
    log = viewer_session["service_log"]
    assert "GET /viewer/assets/vendor/plotly/plotly.min.js 200" in log, log[-2000:]
    assert "GET /viewer/assets/viewer.js 200" in log


@pytest.mark.parametrize("name", list(PAGES))
def test_screenshot_kept(viewer_session, name):
    from PIL import Image

    shot = viewer_session["pages"][name]["shot"]
    with Image.open(shot) as image:
        assert image.size == WINDOW
        colours = image.convert("RGB").getcolors(maxcolors=1 << 20)
    assert colours is not None and len(colours) > 500, "a blank or near-blank page"
