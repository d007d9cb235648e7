"""The CLI without a service: every flag documented, argument parsing, the
metrics table, and the plot (PNG of the asked size)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
from downwind_client import _bodies, cli, plot
from PIL import Image

from tests.clients.support import CURL_DIR


def _subparsers(parser: argparse.ArgumentParser):
    yield parser.prog, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _subparsers(sub)


UNIT_WORDS = ("metres", "m/s", "seconds", "J/m", ", W", "pixels", "count", "%", "dimensionless", "cells")


def test_every_flag_has_help() -> None:
    for prog, parser in _subparsers(cli.build_parser()):
        for action in parser._actions:
            if isinstance(action, argparse._HelpAction | argparse._SubParsersAction):
                continue
            assert action.help, f"{prog} {action.option_strings or action.dest} has no help"


@pytest.mark.parametrize(
    "flag",
    [
        "--cell-m",
        "--dz-m",
        "--z-max-m",
        "--clearance-m",
        "--max-agl-m",
        "--start",
        "--goal",
        "--wind",
        "--lambda",
        "--airspeed-mps",
        "--r1-j-per-m",
        "--r2-j-per-m",
        "--power-w",
        "--timeout",
        "--width-px",
        "--height-px",
    ],
)
def test_numeric_flags_name_their_unit(flag: str) -> None:
    helps = [
        a.help for _, p in _subparsers(cli.build_parser()) for a in p._actions if flag in a.option_strings
    ]
    assert helps, flag
    assert all(any(w in h for w in UNIT_WORDS) for h in helps), (flag, helps)


def test_plan_arguments_parse() -> None:
    args = cli.build_parser().parse_args(
        [
            "plan",
            "--terrain",
            "t_1",
            "--start",
            "0,5,6",
            "--goal",
            "20,17,17",
            "--wind",
            "0:1,1,1;20:-1,1,0",
            "--lambda",
            "0.6,0.4",
            "--objective",
            "time",
            "--airspeed-mps",
            "6",
            "--compare-classic",
        ]
    )
    assert args.start == [0, 5, 6] and args.goal == [20, 17, 17]
    assert args.wind == [
        {"t_s": 0.0, "vector_mps": [1.0, 1.0, 1.0]},
        {"t_s": 20.0, "vector_mps": [-1.0, 1.0, 0.0]},
    ]
    assert args.lambdas == (0.6, 0.4) and args.compare_classic


def test_the_energy_objective_with_a_profile_parses_into_the_plan_fields() -> None:
    args = cli.build_parser().parse_args(
        ["plan", "--terrain", "t_1", "--objective", "energy", "--profile", "zeng2019_quad"]
    )
    fields = _bodies.plan_fields(**cli._plan_kwargs(args))
    assert fields["objective"] == "energy" and fields["aircraft"] == {"profile": "zeng2019_quad"}


def test_region_plan_arguments_parse() -> None:
    """A plan on the region: lon/lat points at an altitude above the ground, a forecast-style wind."""
    args = cli.build_parser().parse_args(
        ["plan", "--from", "8.54,47.37", "--to", "8.6,47.4", "--alt", "40", "--wind", "0:5@270;600:8@250"]
    )
    assert args.terrain is None and args.from_lonlat == [8.54, 47.37] and args.to_lonlat == [8.6, 47.4]
    assert args.alt == 40 and args.alt_ref == "agl"
    assert args.wind == [
        {"t_s": 0.0, "speed_mps": 5.0, "from_deg": 270.0},
        {"t_s": 600.0, "speed_mps": 8.0, "from_deg": 250.0},
    ]
    for bad in (["--from", "200,47", "--to", "8,47"], ["--from", "8", "--to", "8,47"]):
        with pytest.raises(SystemExit):
            cli.build_parser().parse_args(["plan", *bad])


@pytest.mark.parametrize(
    "argv",
    [
        ["plan", "--terrain", "t", "--start", "1,2"],
        ["plan", "--terrain", "t", "--wind", "0:1"],
        ["plan", "--terrain", "t", "--lambda", "a,b"],
    ],
    ids=["start", "wind", "lambda"],
)
def test_bad_arguments_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        cli.build_parser().parse_args(argv)
    assert info.value.code == 2


def test_metrics_table_shows_savings() -> None:
    from rich.console import Console

    plan = {
        "plan_id": "p_1",
        "objective": "weighted",
        "search": {"expanded": 812, "elapsed_ms": 1.94, "neighborhood": "forward17"},
        "waypoints": [{}, {}, {}],
        "metrics": {
            "length_m": 300.0,
            "flight_time_s": 40.0,
            "distance_energy_j": 50000.0,
            "wind_cost": 1.5,
            "energy_j": None,
            "climb_m": 100.0,
            "descent_m": 0.0,
        },
        "classic": {
            "metrics": {"length_m": 330.0, "flight_time_s": 44.0, "distance_energy_j": 52000.0},
            "savings_pct": {"length": 9.09, "energy": 3.85, "time": 9.09},
        },
    }
    console = Console(width=120, record=True)
    console.print(cli.metrics_table(plan))
    text = console.export_text()
    assert "classic A*" in text and "saving %" in text
    assert "3 waypoints; search: 812 expansions in 1.9 ms (forward17)" in text
    assert "track length" in text and "330.00" in text and "9.09" in text and "3.85" in text


def _paper_like_plan() -> dict:
    wps = [[0, 5, 6], [5, 8, 10], [12, 12, 15], [20, 17, 17]]
    return {
        "plan_id": "p_t",
        "metrics": {"length_m": 290.0, "flight_time_s": 48.0},
        "waypoints": [
            {
                "index": w,
                "position_m": [10.0 * v for v in w],
                "t_s": 10.0 * n,
                "ground_speed_mps": None if n == 3 else 6.0 + n,
                "wind_mps": [1, 1, 1],
            }
            for n, w in enumerate(wps)
        ],
    }


@pytest.mark.parametrize(("width", "height"), [(1400, 600), (900, 400)], ids=["default", "small"])
def test_plot_png_size(tmp_path: Path, width: int, height: int) -> None:
    heights = plot.load_heights(CURL_DIR / "terrain-paper-21.json")
    assert heights.shape == (21, 21)
    out = plot.plot_plan(
        _paper_like_plan(),
        heights,
        cell_m=10,
        clearance_m=10,
        out=tmp_path / "p.png",
        width_px=width,
        height_px=height,
    )
    with Image.open(out) as img:
        assert img.format == "PNG" and img.size == (width, height)
        # A real picture: many colours (hillshade + colour map), not a blank canvas.
        assert len(img.convert("RGB").getcolors(maxcolors=1 << 20) or []) > 500


def test_plot_cli_with_local_heights(tmp_path: Path) -> None:
    plan_file = tmp_path / "plan.json"
    plan_file.write_text(json.dumps(_paper_like_plan()))
    npy = tmp_path / "h.npy"
    np.save(npy, plot.load_heights(CURL_DIR / "terrain-paper-21.json"))
    out = tmp_path / "plan.png"
    assert (
        cli.main(
            [
                "plot",
                str(plan_file),
                "--heights",
                str(npy),
                "-o",
                str(out),
                "--width-px",
                "800",
                "--height-px",
                "500",
            ]
        )
        == 0
    )
    with Image.open(out) as img:
        assert img.size == (800, 500)


def test_load_heights_asc_flips_rows(tmp_path: Path) -> None:
    asc = tmp_path / "g.asc"
    asc.write_text(
        "ncols 2\nnrows 2\nxllcenter 0\nyllcenter 0\ncellsize 10\nnodata_value -9999\n3 4\n1 -9999\n"
    )
    h = plot.load_heights(asc)
    assert h[1].tolist() == [3.0, 4.0] and h[0, 0] == 1.0 and np.isnan(h[0, 1])


def test_terrain_under_is_bilinear() -> None:
    h = np.array([[0.0, 10.0], [20.0, 30.0]])
    got = plot.terrain_under(h, 10.0, np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 5.0], [10.0, 10.0]]))
    assert got.tolist() == [0.0, 5.0, 15.0, 30.0]


def test_one_version_in_openapi_client_and_cli(capsys) -> None:
    """The service's OpenAPI document, the client and the CLI all say the version of the package metadata."""
    from importlib.metadata import version

    import downwind_client

    from service.app import create_app

    assert create_app().openapi()["info"]["version"] == version("downwind")
    assert downwind_client.__version__ == version("downwind-client")
    with pytest.raises(SystemExit):
        cli.main(["--version"])
    assert capsys.readouterr().out.strip() == f"downwind {version('downwind-client')}"
