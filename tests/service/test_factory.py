"""Building the app starts nothing: settings, store and pool come to life in create_app/lifespan."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from service.app import create_app
from service.settings import Settings


def test_import_builds_no_app():
    # In a fresh interpreter with settings that would not even validate: importing must not read them.
    code = "import service.main as m; assert m._app is None; print('ok')"
    out = subprocess.run(
        [sys.executable, "-c", code],
        env={**os.environ, "DOWNWIND_WORKERS": "0"},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_create_app_connects_to_nothing():
    # An unreachable Redis and a pool of 64 workers: neither is touched before the lifespan starts.
    app = create_app(Settings(redis_url="redis://127.0.0.1:1/0", workers=64))
    assert not hasattr(app.state, "store") and not hasattr(app.state, "pool")


def test_settings_from_environment(monkeypatch):
    monkeypatch.setenv("DOWNWIND_API_KEYS", " a, b ,,")
    monkeypatch.setenv("DOWNWIND_CORS_ORIGINS", "https://farm.example")
    monkeypatch.setenv("DOWNWIND_WORKERS", "3")
    monkeypatch.setenv("DOWNWIND_PORT", "9001")
    s = Settings()
    assert s.api_keys == ["a", "b"] and s.cors_origins == ["https://farm.example"]
    assert (s.workers, s.port, s.host, s.redis_url) == (3, 9001, "127.0.0.1", None)


def test_settings_reject_nonsense(monkeypatch):
    monkeypatch.setenv("DOWNWIND_WORKERS", "0")
    with pytest.raises(ValueError):
        Settings()
