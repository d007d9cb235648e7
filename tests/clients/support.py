"""Test helpers for the client: an api.md-shaped fake service for
``httpx.MockTransport``, and servers on loopback (a uvicorn in a thread for
small ASGI apps, the real service as a subprocess)."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parents[2]
CURL_DIR = REPO / "clients" / "curl"


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def problem(
    status: int, code: str, detail: str, headers: dict[str, str] | None = None, **extra: Any
) -> httpx.Response:
    """An RFC 9457 problem answer as api.md shapes it."""
    body = {
        "type": f"https://downwind.test/errors/{code}",
        "title": code.replace("_", " "),
        "status": status,
        "code": code,
        "detail": detail,
        **extra,
    }
    return httpx.Response(
        status, json=body, headers={"content-type": "application/problem+json", **(headers or {})}
    )


class FakeAPI:
    """An in-memory stand-in of api.md v1 for ``httpx.MockTransport``.

    It records every request (``requests``) and can be told to answer the
    next calls with given responses (``queue``) before its normal behaviour.
    """

    def __init__(self, api_key: str | None = None) -> None:
        self.api_key = api_key
        self.terrains: dict[str, dict[str, Any]] = {}
        self.plans: dict[str, dict[str, Any]] = {}
        self.requests: list[httpx.Request] = []
        self.queue: list[httpx.Response] = []

    def transport(self) -> httpx.MockTransport:
        return httpx.MockTransport(self.handle)

    def async_transport(self) -> httpx.MockTransport:
        async def handle(request: httpx.Request) -> httpx.Response:
            await request.aread()
            return self.handle(request)

        return httpx.MockTransport(handle)

    def handle(self, request: httpx.Request) -> httpx.Response:
        request.read()
        self.requests.append(request)
        if self.queue:
            return self.queue.pop(0)
        if self.api_key is not None and request.url.path != "/healthz":
            if request.headers.get("x-api-key") != self.api_key:
                return problem(401, "unauthorized", "missing or wrong API key")
        path, method = request.url.path, request.method
        if path == "/healthz" and method == "GET":
            return httpx.Response(200, json={"status": "ok"})
        if path == "/v1/terrains" and method == "POST":
            return self._upload(request)
        if path.startswith("/v1/terrains/") and path.count("/") == 3:
            tid = path.split("/")[3]
            if tid not in self.terrains:
                return problem(404, "terrain_not_found", f"no terrain {tid}")
            if method == "GET":
                return httpx.Response(200, json={**self.terrains[tid]["meta"], "created": False})
            if method == "DELETE":
                del self.terrains[tid]
                return httpx.Response(204)
        if path == "/v1/plans" and method == "POST":
            return self._plan(json.loads(request.content))
        if path.startswith("/v1/plans/") and method == "GET":
            pid = path.split("/")[3]
            if pid not in self.plans:
                return problem(404, "plan_not_found", f"no plan {pid}")
            if path.endswith("/export"):
                fmt = request.url.params.get("format")
                if fmt != "geojson":
                    return problem(422, "not_georeferenced", "needs a georeferenced terrain")
                coords = [wp["position_m"] for wp in self.plans[pid]["waypoints"]]
                return httpx.Response(
                    200,
                    json={
                        "type": "Feature",
                        "properties": {"plan_id": pid},
                        "geometry": {"type": "LineString", "coordinates": coords},
                    },
                    headers={"content-type": "application/geo+json"},
                )
            return httpx.Response(200, json=self.plans[pid])
        if path == "/v1/wind/estimate" and method == "POST":
            body = json.loads(request.content)
            out = [
                {"t_s": s["t_s"], "wind_ned_mps": [0.5, 1.0, 0.0], "wind_mps": [1.0, 0.5, 0.0]}
                for s in body["samples"]
            ]
            series = (
                {"interpolation": "step", "samples": [{"t_s": 0, "vector_mps": [1.0, 0.5, 0.0]}]}
                if body.get("bin_s")
                else None
            )
            return httpx.Response(200, json={"samples": out, "series": series})
        return problem(404, "not_found", f"no route {method} {path}")

    def _upload(self, request: httpx.Request) -> httpx.Response:
        ctype = request.headers.get("content-type", "")
        if ctype.startswith("multipart/form-data"):
            # The fake does not parse rasters: it checks the field names api.md gives.
            raw = request.content
            if b'name="file"' not in raw:
                return problem(
                    422, "invalid_request", "no 'file' field", errors=[{"loc": ["file"], "msg": "required"}]
                )
            body: dict[str, Any] = {"heights_m": [[0.0, 0.0], [0.0, 0.0]], "raw": raw.decode("latin-1")}
        else:
            body = json.loads(request.content)
        heights = body["heights_m"]
        tid = "t_" + hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:12]
        flat = [v for row in heights for v in row if v is not None]
        meta = {
            "terrain_id": tid,
            "shape": {"nx": len(heights[0]), "ny": len(heights), "nz": 21},
            "cell_m": body.get("cell_m", 10),
            "dz_m": body.get("dz_m", 10),
            "clearance_m": body.get("clearance_m", 10),
            "side_rule": body.get("side_rule", "paper"),
            "max_agl_m": body.get("max_agl_m"),
            "free_voxels": 100,
            "height_range_m": [min(flat), max(flat)],
        }
        created = tid not in self.terrains
        self.terrains[tid] = {"meta": meta, "body": body}
        return httpx.Response(
            201 if created else 200,
            json={**meta, "created": created},
            headers={"location": f"/v1/terrains/{tid}"},
        )

    def _plan(self, body: dict[str, Any]) -> httpx.Response:
        if body.get("terrain_id") not in self.terrains:
            return problem(404, "terrain_not_found", f"no terrain {body.get('terrain_id')}")

        def index(point: dict[str, Any]) -> list[int]:
            if "index" in point:
                return point["index"]
            return [round(v / 10.0) for v in point["position_m"]]  # snap to the 10 m grid

        s, g = index(body["start"]), index(body["goal"])
        pid = "p_" + hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:12]
        wps = [
            {
                "index": s,
                "position_m": [10.0 * v for v in s],
                "t_s": 0.0,
                "ground_speed_mps": 6.5,
                "wind_mps": [0, 0, 0],
            },
            {
                "index": g,
                "position_m": [10.0 * v for v in g],
                "t_s": 30.0,
                "ground_speed_mps": None,
                "wind_mps": [0, 0, 0],
            },
        ]
        metrics = {
            "length_m": 200.0,
            "flight_time_s": 30.0,
            "distance_energy_j": 20000.0,
            "wind_cost": 0.0,
            "energy_j": None,
            "climb_m": 0.0,
            "descent_m": 0.0,
        }
        plan = {
            "plan_id": pid,
            "terrain_id": body["terrain_id"],
            "objective": body.get("objective", "weighted"),
            "start": {"index": s, "position_m": wps[0]["position_m"]},
            "goal": {"index": g, "position_m": wps[1]["position_m"]},
            "metrics": metrics,
            "waypoints": wps,
            "search": {"neighborhood": "forward17", "expanded": 10, "elapsed_ms": 0.1},
            "classic": (
                {
                    "metrics": {**metrics, "length_m": 220.0},
                    "savings_pct": {"length": 9.09, "energy": 0.0, "time": 0.0},
                }
                if body.get("compare_classic")
                else None
            ),
            "request": body,
        }
        self.plans[pid] = plan
        return httpx.Response(200, json=plan)


class ThreadedUvicorn:
    """Serve an ASGI app with uvicorn in a daemon thread on a free loopback port."""

    def __init__(self, app: Any) -> None:
        import uvicorn

        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        config = uvicorn.Config(app, host="127.0.0.1", port=self.port, log_level="warning", lifespan="auto")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> ThreadedUvicorn:
        self.thread.start()
        deadline = time.monotonic() + 20
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)


def service_importable() -> str | None:
    """None if ``service.main:create_app`` imports, else the reason it does not."""
    try:
        from service.main import create_app  # noqa: F401
    except Exception as exc:  # the service is being written concurrently
        return f"service.main.create_app is not importable yet ({type(exc).__name__}: {exc})"
    return None


@contextlib.contextmanager
def live_service(env: dict[str, str] | None = None, port: int | None = None) -> Iterator[str]:
    """Start ``python -m service`` on a free loopback port (or on ``port``, given as ``--port`` on
    its command line over a free ``DOWNWIND_PORT``); yield its URL.

    The embedded in-memory store is used (``DOWNWIND_REDIS_URL`` unset) and
    one worker, since the test machine has two cores shared with others.
    """
    args = [] if port is None else ["--port", str(port)]
    env_port = free_port()
    port = env_port if port is None else port
    full_env = {k: v for k, v in os.environ.items() if not k.startswith("DOWNWIND_")}
    full_env.update({"DOWNWIND_HOST": "127.0.0.1", "DOWNWIND_PORT": str(env_port), "DOWNWIND_WORKERS": "1"})
    full_env.update(env or {})
    full_env["PYTHONPATH"] = os.pathsep.join([str(REPO), full_env.get("PYTHONPATH", "")])
    proc = subprocess.Popen(
        [sys.executable, "-m", "service", *args],
        cwd=REPO,
        env=full_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            if proc.poll() is not None:
                out = proc.stdout.read().decode(errors="replace") if proc.stdout else ""
                raise RuntimeError(f"python -m service exited with {proc.returncode}:\n{out[-3000:]}")
            try:
                if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError("python -m service did not answer /healthz within 60 s")
            time.sleep(0.2)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if proc.stdout:
            proc.stdout.close()


@contextlib.asynccontextmanager
async def asgi_lifespan(app: Any):
    """Run an ASGI app's lifespan (startup before, shutdown after) in the
    current event loop, as a server would; httpx.ASGITransport does not."""
    import asyncio

    to_app: asyncio.Queue = asyncio.Queue()
    from_app: asyncio.Queue = asyncio.Queue()
    task = asyncio.create_task(
        app({"type": "lifespan", "asgi": {"version": "3.0"}, "state": {}}, to_app.get, from_app.put)
    )
    await to_app.put({"type": "lifespan.startup"})
    msg = await from_app.get()
    if msg["type"] != "lifespan.startup.complete":
        raise RuntimeError(f"lifespan startup failed: {msg}")
    try:
        yield app
    finally:
        await to_app.put({"type": "lifespan.shutdown"})
        await from_app.get()
        await task


class InProcessApp:
    """An ASGI app served in-process to a *sync* httpx client: the app and its
    lifespan run on an event loop in a background thread, and
    :meth:`transport` hands each request to it through httpx.ASGITransport."""

    def __init__(self, app: Any) -> None:
        import asyncio

        self.app = app
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self._asgi = httpx.ASGITransport(app=app)
        self._lifespan = asgi_lifespan(app)

    def _call(self, coro: Any) -> Any:
        import asyncio

        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout=120)

    def __enter__(self) -> InProcessApp:
        self.thread.start()
        self._call(self._lifespan.__aenter__())
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self._call(self._lifespan.__aexit__(None, None, None))
        finally:
            self.loop.call_soon_threadsafe(self.loop.stop)
            self.thread.join(timeout=10)
            self.loop.close()

    def transport(self) -> httpx.BaseTransport:
        outer = self

        class _Sync(httpx.BaseTransport):
            def handle_request(self, request: httpx.Request) -> httpx.Response:
                body = request.read()
                areq = httpx.Request(request.method, request.url, headers=request.headers, content=body)

                async def send() -> tuple[httpx.Response, bytes]:
                    resp = await outer._asgi.handle_async_request(areq)
                    return resp, await resp.aread()

                resp, content = outer._call(send())
                return httpx.Response(
                    resp.status_code, headers=resp.headers, content=content, request=request
                )

        return _Sync()
