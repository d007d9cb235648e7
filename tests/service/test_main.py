"""``python -m service``'s command line: ``--help`` and bad input answer without serving."""

from __future__ import annotations

import os
import subprocess
import sys

import httpx

from service.settings import Settings
from tests.clients.support import REPO, free_port, live_service


def _run(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    full_env = {k: v for k, v in os.environ.items() if not k.startswith("DOWNWIND_")}
    full_env.update(env or {})
    return subprocess.run(
        [sys.executable, "-m", "service", *args],
        cwd=REPO,
        env=full_env,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_help_lists_every_setting_and_serves_nothing():
    done = _run("--help")
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: python -m service")
    for name in Settings.model_fields:
        assert f"DOWNWIND_{name.upper()}:" in done.stdout, name


def test_an_unknown_argument_is_refused():
    done = _run("--prot", "8001")
    assert done.returncode == 2
    assert "unrecognized arguments: --prot" in done.stderr


def test_an_invalid_setting_names_itself_without_a_traceback():
    done = _run(env={"DOWNWIND_PORT": "99999"})
    assert done.returncode != 0
    assert "invalid settings" in done.stderr and "port" in done.stderr
    assert "Traceback" not in done.stderr


def test_port_on_the_command_line_wins_over_the_environment():
    port = free_port()
    with live_service(port=port) as url:
        assert url.endswith(f":{port}")
        assert httpx.get(url + "/healthz", timeout=5).status_code == 200
