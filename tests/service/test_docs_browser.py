"""/docs and /redoc render in a real headless Chromium with the network cut off.

One ``sh`` runs inside a new network namespace (``unshare --net``) holding only loopback: it
starts ``python -m service`` there, waits for /healthz, proves that nothing outside loopback
is reachable, and runs Debian's ``chromium`` against the page. That namespace has no route
anywhere, so a page that still loads a script from a CDN comes out blank.

Where ``unshare --net`` is not permitted (no root, no user namespaces), the run falls back to
the host network and Chromium flags that send everything but loopback to a dead proxy and
make every other host name fail to resolve (see ``FALLBACK_FLAGS``); the test output says
which of the two was used.

Screenshots are kept in ``tests/artifacts/`` (git-ignored): docs-offline.png, redoc-offline.png.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import pytest

from tests.conftest import free_port

CHROMIUM = shutil.which("chromium")
ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"
ROOT = Path(__file__).resolve().parents[2]
WINDOW = (1280, 2000)
#: The whole browser session: service start, three Chromium runs (about 2 s each here).
SESSION_TIMEOUT_S = 150
#: Used only without a network namespace: no request but loopback's leaves Chromium.
FALLBACK_FLAGS = [
    "--proxy-server=http://127.0.0.1:9",
    "--proxy-bypass-list=127.0.0.1",
    "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1",
]
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
    "--virtual-time-budget=15000",
    f"--window-size={WINDOW[0]},{WINDOW[1]}",
]
OPBLOCK = re.compile(r'class="opblock opblock-(get|post|put|delete|patch)\b')
#: Swagger UI before 5.0 cannot read OpenAPI 3.1, which FastAPI publishes: the page then says
#: "Unable to render this definition" instead of listing operations.

pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="Debian's chromium is not installed (apt-get install chromium)"
)


def netns_available() -> bool:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    try:
        probe = subprocess.run(
            ["unshare", "--net", "--", "ip", "link", "set", "lo", "up"], capture_output=True, timeout=10
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return probe.returncode == 0


def session_script(port: int, work: Path, isolated: bool) -> str:
    """The sh program: service in the background, cut-off check, then Chromium on each page."""
    url = f"http://127.0.0.1:{port}"
    py = shlex.quote(sys.executable)
    flags = " ".join(shlex.quote(f) for f in CHROMIUM_FLAGS + ([] if isolated else FALLBACK_FLAGS))

    def chromium(out_flag: str, page: str, redirect: str = "") -> str:
        profile = shlex.quote(str(work / f"profile-{len(page)}-{out_flag[2:6]}"))
        return (
            f"timeout 60 {shlex.quote(CHROMIUM)} {flags} --user-data-dir={profile} {out_flag} "
            f"{url}{page} {redirect} 2>>{shlex.quote(str(work / 'chromium.log'))}"
        )

    w = lambda name: shlex.quote(str(work / name))  # noqa: E731
    wait_healthy = (
        "import sys, time, urllib.request\n"
        "for _ in range(300):\n"
        "    try:\n"
        f"        urllib.request.urlopen('{url}/healthz', timeout=1); sys.exit(0)\n"
        "    except Exception: time.sleep(0.1)\n"
        "sys.exit(1)\n"
    )
    # In the namespace nothing but 127.0.0.0/8 is routable: connecting to a public address fails
    # at once (ENETUNREACH); the file records it for the test to check.
    probe_offline = (
        "import socket\n"
        "s = socket.socket(); s.settimeout(3)\n"
        "try:\n"
        "    s.connect(('192.0.2.1', 80)); print('reachable')\n"
        "except OSError as e: print('unreachable', e)\n"
    )
    return textwrap.dedent(f"""\
        set -u
        {"ip link set lo up || exit 90" if isolated else ""}
        {"ip -o link > " + w("links.txt") if isolated else ": > " + w("links.txt")}
        {py} -m service > {w("service.log")} 2>&1 &
        svc=$!
        trap 'kill -TERM $svc 2>/dev/null; wait $svc 2>/dev/null' EXIT
        trap 'exit 143' TERM INT
        {py} -c {shlex.quote(wait_healthy)} || exit 91
        {py} -c {shlex.quote(probe_offline)} > {w("probe.txt") if isolated else "/dev/null"}
        {chromium("--screenshot=" + str(work / "docs.png"), "/docs")}
        {chromium("--dump-dom", "/docs", "> " + w("docs.html"))}
        {chromium("--screenshot=" + str(work / "redoc.png"), "/redoc")}
        {chromium("--dump-dom", "/redoc", "> " + w("redoc.html"))}
        exit 0
    """)


def stop_group(proc: subprocess.Popen) -> None:
    """SIGTERM the browser run's process group (service, its pool, Chromium), then SIGKILL what is left."""
    for sig, grace in ((signal.SIGTERM, 10), (signal.SIGKILL, 5)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            continue


@pytest.fixture(scope="module")
def browser_session():
    isolated = netns_available()
    with tempfile.TemporaryDirectory(prefix="downwind-browser-") as tmp:
        work = Path(tmp)
        port = free_port()
        env = {k: v for k, v in os.environ.items() if not k.startswith("DOWNWIND_")}
        env.update(DOWNWIND_PORT=str(port), DOWNWIND_WORKERS="1", DOWNWIND_HOST="127.0.0.1")
        script = session_script(port, work, isolated)
        argv = (["unshare", "--net", "--"] if isolated else []) + ["sh", "-c", script]
        proc = subprocess.Popen(
            argv, cwd=ROOT, env=env, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
        )
        try:
            out, _ = proc.communicate(timeout=SESSION_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            stop_group(proc)
            pytest.fail(f"browser session exceeded {SESSION_TIMEOUT_S} s")
        finally:
            stop_group(proc)

        def read(name: str) -> str:
            path = work / name
            return path.read_text(errors="replace") if path.exists() else ""

        assert proc.returncode == 0, (
            f"session exit {proc.returncode}\n{out.decode(errors='replace')}\n"
            f"service log:\n{read('service.log')[-3000:]}\nchromium log:\n{read('chromium.log')[-3000:]}"
        )
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        shots = {}
        for page in ("docs", "redoc"):
            if (work / f"{page}.png").exists():
                shots[page] = ARTIFACTS / f"{page}-offline.png"
                shutil.copyfile(work / f"{page}.png", shots[page])
        method = "unshare --net (loopback only)" if isolated else "Chromium proxy/resolver flags"
        print(f"network cut-off: {method}")
        yield {
            "isolated": isolated,
            "links": read("links.txt"),
            "probe": read("probe.txt"),
            "docs_dom": read("docs.html"),
            "redoc_dom": read("redoc.html"),
            "shots": shots,
            "service_log": read("service.log"),
        }


def assert_window_image(path: Path) -> object:
    from PIL import Image

    with Image.open(path) as image:
        image.verify()
    image = Image.open(path).convert("RGB")
    assert image.size == WINDOW, image.size
    return image


def colour_pixels(image, rgb: tuple[int, int, int], tolerance: int = 6) -> int:
    """How many pixels are within ``tolerance`` of ``rgb`` on each channel."""
    from PIL import ImageChops

    bands = image.split()
    masks = [
        band.point(lambda v, c=c: 255 if abs(v - c) <= tolerance else 0)
        for band, c in zip(bands, rgb, strict=True)
    ]
    both = ImageChops.multiply(ImageChops.multiply(masks[0], masks[1]), masks[2])
    return both.histogram()[255]


def test_network_really_cut_off(browser_session):
    if not browser_session["isolated"]:
        pytest.skip("unshare --net not permitted here: Chromium ran with proxy/resolver flags instead")
    links = [line for line in browser_session["links"].splitlines() if line.strip()]
    assert len(links) == 1 and ": lo:" in links[0], links
    assert browser_session["probe"].startswith("unreachable"), browser_session["probe"]


def test_swagger_ui_shows_operations_offline(browser_session):
    dom = browser_session["docs_dom"]
    assert 'id="swagger-ui"' in dom
    assert "Unable to render this definition" not in dom
    methods = OPBLOCK.findall(dom)
    assert len(methods) >= 8 and {"get", "post", "delete"} <= set(methods), methods
    for path in ("/v1/plans", "/v1/terrains", "/v1/terrains/{terrain_id}", "/v1/wind/estimate"):
        assert f'data-path="{path}"' in dom, path
    # Every asset came from the service itself (the namespace could reach nothing else).
    log = browser_session["service_log"]
    assert "GET /docs/assets/swagger/swagger-ui-bundle.js 200" in log and "GET /openapi.json 200" in log
    # The picture shows them too: Swagger UI's green POST and blue GET operation bars.
    image = assert_window_image(browser_session["shots"]["docs"])
    assert colour_pixels(image, (0x49, 0xCC, 0x90)) > 500, "no POST operation bar in the screenshot"
    assert colour_pixels(image, (0x61, 0xAF, 0xFE)) > 500, "no GET operation bar in the screenshot"


def test_swagger_screenshot_kept(browser_session):
    assert_window_image(browser_session["shots"]["docs"])
    assert (ARTIFACTS / "docs-offline.png").stat().st_size > 5_000


def test_redoc_shows_operations_offline(browser_session):
    dom = browser_session["redoc_dom"]
    for name in ("Create Terrain", "Create Plan", "Get Plan", "Estimate Wind"):
        assert name in dom, name
    assert "/v1/plans" in dom and "/v1/terrains" in dom
    assert "GET /docs/assets/redoc/redoc.standalone.js 200" in browser_session["service_log"]
    assert_window_image(browser_session["shots"]["redoc"])
