"""A batch or matrix file that cannot be read exits 2, as ``downwind batch --help`` promises for a
bad file, and sends nothing; ``downwind plot`` without the client's ``[plot]`` extra says how to
install it instead of a traceback."""

from __future__ import annotations

import sys
from pathlib import Path

import downwind_client as dw
import httpx
import pytest
from downwind_client import cli

from tests.clients.fleet_support import FleetFake


@pytest.fixture
def fake(monkeypatch: pytest.MonkeyPatch) -> FleetFake:
    service = FleetFake(step=2)
    http = httpx.Client(transport=service.transport())
    monkeypatch.setattr(cli, "_client", lambda args: dw.Client("http://dw.test", http_client=http))
    return service


def unreadable_files(tmp_path: Path) -> list[Path]:
    """A file that does not exist, a folder, and bytes that are not UTF-8."""
    latin1 = tmp_path / "latin1.csv"
    latin1.write_bytes("id,i,j,k\nB\xe9ziers,0,5,6\n".encode("latin-1"))
    folder = tmp_path / "folder.csv"
    folder.mkdir()
    return [tmp_path / "missing.csv", folder, latin1]


def test_the_help_promises_2_for_a_bad_file() -> None:
    assert "2 for a bad file" in cli.build_parser()._subparsers._group_actions[0].choices["batch"].description  # type: ignore[union-attr]


@pytest.mark.parametrize("which", [0, 1, 2])
def test_an_unreadable_batch_file_exits_2_and_sends_nothing(
    fake: FleetFake, tmp_path: Path, capsys: pytest.CaptureFixture[str], which: int
) -> None:
    path = unreadable_files(tmp_path)[which]
    assert cli.main(["batch", str(path), "--terrain", "t_x"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("downwind batch: cannot read ") and str(path) in err, err
    assert fake.requests == []


@pytest.mark.parametrize("which", [0, 1, 2])
def test_an_unreadable_matrix_file_exits_2_and_sends_nothing(
    fake: FleetFake, tmp_path: Path, capsys: pytest.CaptureFixture[str], which: int
) -> None:
    path = unreadable_files(tmp_path)[which]
    good = tmp_path / "good.csv"
    good.write_text("id,i,j,k\nA,0,5,6\nB,4,4,7\n")
    assert cli.main(["matrix", str(path), "--terrain", "t_x"]) == 2
    assert cli.main(["matrix", str(good), "--destinations", str(path), "--terrain", "t_x"]) == 2
    err = capsys.readouterr().err
    assert err.count("downwind matrix: cannot read ") == 2 and str(path) in err, err
    assert fake.requests == []


@pytest.mark.parametrize("absent", ["matplotlib", "numpy"])
def test_plot_without_the_plot_extra_names_it(
    fake: FleetFake,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    absent: str,
) -> None:
    plan = tmp_path / "plan.json"
    plan.write_text('{"terrain_id": "t_x", "waypoints": []}')
    monkeypatch.setitem(sys.modules, absent, None)  # an import of it now raises ImportError
    assert cli.main(["plot", str(plan), "-o", str(tmp_path / "plan.png")]) == 1
    err = capsys.readouterr().err
    assert f"needs {absent}" in err and "downwind-client[plot]" in err and "Traceback" not in err, err
    assert fake.requests == [] and not (tmp_path / "plan.png").exists()
