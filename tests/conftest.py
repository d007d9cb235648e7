"""Shared fixtures: free ports, the suite's own Redis server and private ones for fault tests."""

from __future__ import annotations

import atexit
import os
import shutil
import socket
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings

# In CI (CI=true) the property tests draw the same examples every run, so that a
# submission's result does not depend on the luck of the draw; at a desk they
# keep exploring new ones.  A failure found either way becomes a plain test.
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


#: The real DEM the repository ships (data/README.md: WhiteboxTools' test DEM, MIT licence).
REAL_DEM = Path(__file__).resolve().parents[1] / "data" / "whitebox_DEM.tif"


def free_port() -> int:
    """A TCP port on loopback that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port: int, timeout_s: float = 10.0) -> None:
    """Block until something accepts connections on ``127.0.0.1:port``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listens on port {port} after {timeout_s} s")


class RedisProcess:
    """A redis-server started by a test on its own port, without persistence."""

    def __init__(self, port: int | None = None) -> None:
        self.port = port or free_port()
        self.proc = subprocess.Popen(
            [
                "redis-server",
                "--port",
                str(self.port),
                "--bind",
                "127.0.0.1",
                "--save",
                "",
                "--appendonly",
                "no",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        wait_for_port(self.port)

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def kill(self) -> None:
        """Stop it hard (SIGKILL), as a crash would."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=5)


_suite_redis: RedisProcess | None = None


def suite_redis() -> RedisProcess:
    """The Redis server of this test run: started on a free port the first time it is asked for
    and stopped when the run ends (the tests never touch the machine's own Redis)."""
    global _suite_redis
    if _suite_redis is None:
        if shutil.which("redis-server") is None:
            raise RuntimeError(
                "redis-server is not on PATH: the Redis tests need it (apt-get install redis-server)"
            )
        _suite_redis = RedisProcess()
        atexit.register(_suite_redis.kill)
    return _suite_redis


@pytest.fixture
def redis_process() -> Iterator[RedisProcess]:
    """A private Redis, killed at teardown whatever the test did to it."""
    if shutil.which("redis-server") is None:
        pytest.skip("redis-server is not on PATH")
    server = RedisProcess()
    try:
        yield server
    finally:
        server.kill()
