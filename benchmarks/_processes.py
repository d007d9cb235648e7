"""A service process for the benchmarks that drive one over HTTP: a free port, and ``python -m
service`` started and waited for until ``/readyz`` answers 200."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

import httpx


def free_port() -> int:
    """A TCP port on loopback that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_service(
    env: dict[str, str], drop: tuple[str, ...] = (), timeout_s: float = 120.0
) -> tuple[subprocess.Popen, str]:
    """``python -m service`` on a free port with this environment, ``env`` over it and the variables
    ``drop`` removed (one worker and warning logs unless ``env`` says otherwise); returns the process
    and its base URL once it is ready (``timeout_s`` covers a first start that compiles the kernel)."""
    port = free_port()
    full = {**os.environ, "DOWNWIND_WORKERS": "1", "DOWNWIND_LOG_LEVEL": "warning", **env}
    full["DOWNWIND_PORT"] = str(port)
    for name in drop:
        full.pop(name, None)
    proc = subprocess.Popen([sys.executable, "-m", "service"], env=full)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + timeout_s
    while proc.poll() is None and time.monotonic() < deadline:
        try:
            if httpx.get(url + "/readyz", timeout=1).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    proc.kill()
    raise RuntimeError("the service did not become ready")
