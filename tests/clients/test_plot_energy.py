"""The plot draws the energy used along the track when the plan has an energy model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

plot = pytest.importorskip("downwind_client.plot")
Image = pytest.importorskip("PIL.Image")

ENERGY_GREEN = (0x27, 0xAE, 0x60)


def _plan(energy: bool) -> dict:
    wps = [[0, 5, 6], [12, 12, 15], [20, 17, 17]]
    return {
        "metrics": {"length_m": 260.0, "flight_time_s": 40.0},
        "waypoints": [
            {
                "index": w,
                "position_m": [10.0 * v for v in w],
                "t_s": 20.0 * n,
                "ground_speed_mps": None if n == 2 else 6.0,
                "wind_mps": [1, 1, 1],
                **({"energy_wh": [0.0, 1.5, 2.4][n]} if energy else {}),
            }
            for n, w in enumerate(wps)
        ],
    }


def _pixels(path: Path, colour: tuple[int, ...] = ENERGY_GREEN) -> int:
    """How many pixels of the image at ``path`` are ``colour``, to a few levels."""
    with Image.open(path) as img:
        rgb = np.asarray(img.convert("RGB")).astype(int)
    return int((np.abs(rgb - np.array(colour)).sum(axis=2) < 12).sum())


def test_energy_along_the_track_is_drawn_only_with_an_energy_model(tmp_path: Path) -> None:
    heights = np.zeros((21, 21))
    with_energy = plot.plot_plan(_plan(True), heights, out=tmp_path / "e.png")
    without = plot.plot_plan(_plan(False), heights, out=tmp_path / "n.png")
    assert _pixels(with_energy) > 200
    assert _pixels(without) < 20


def test_the_usable_battery_is_drawn_over_the_energy_used(tmp_path: Path) -> None:
    """With a battery check the energy panel draws the usable energy as a line the energy used stays
    under, on a scale that holds both."""
    heights = np.zeros((21, 21))
    fits = {**_plan(True), "battery": {"usable_wh": 8.0, "feasible": True, "margin_wh": 5.6}}
    drawn = plot.plot_plan(fits, heights, out=tmp_path / "b.png")
    plain = plot.plot_plan(_plan(True), heights, out=tmp_path / "p.png")
    purple = tuple(int(plot.BATTERY_COLOUR[k : k + 2], 16) for k in (1, 3, 5))
    counts = [_pixels(drawn, purple), _pixels(plain, purple)]
    assert counts[0] > 200 and counts[1] < 20, counts
