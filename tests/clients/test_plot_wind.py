"""The plot's wind timeline: the wind changes when the plan's wind says, not at the next waypoint."""

from __future__ import annotations

import numpy as np
import pytest

plot = pytest.importorskip("downwind_client.plot")


def _plan(wind: dict | None) -> dict:
    """Three legs' ends reached at 0, 24 and 45 s, in a wind that turns at 20 s."""
    winds = [[1, 1, 1], [-1, 1, 0], [-1, 1, 0]]
    plan = {
        "start": {"index": [0, 0, 3]},
        "goal": {"index": [9, 9, 3]},
        "search": {"neighborhood": "forward17"},
        "waypoints": [
            {"index": [n, n, 3], "position_m": [10.0 * n, 10.0 * n, 30.0], "t_s": t, "wind_mps": w}
            for n, (t, w) in enumerate(zip([0.0, 24.0, 45.0], winds, strict=True))
        ],
    }
    return plan if wind is None else {**plan, "wind": wind}


TURNING = {
    "interpolation": "step",
    "samples": [{"t_s": 0.0, "vector_mps": [1.0, 1.0, 1.0]}, {"t_s": 20.0, "vector_mps": [-1.0, 1.0, 0.0]}],
    "shear": None,
}


def test_a_step_wind_changes_at_its_sample_time():
    t, wind, how, changes = plot.wind_timeline(_plan(TURNING))
    assert how == "step" and t.tolist() == [0.0, 20.0, 45.0] and changes.tolist() == [20.0]
    assert wind.tolist() == [[1, 1, 1], [-1, 1, 0], [-1, 1, 0]]


def test_a_linear_wind_is_interpolated_and_samples_past_arrival_are_not_drawn():
    samples = [*TURNING["samples"], {"t_s": 60.0, "vector_mps": [5.0, 0.0, 0.0]}]
    t, wind, how, changes = plot.wind_timeline(
        _plan({**TURNING, "interpolation": "linear", "samples": samples})
    )
    assert how == "linear" and t.tolist() == [0.0, 20.0, 45.0] and changes.tolist() == [20.0]
    # at 45 s, 25 of the 40 s from [-1, 1, 0] to [5, 0, 0]
    np.testing.assert_allclose(wind[-1], [-1 + 6 * 25 / 40, 1 - 25 / 40, 0.0])


def test_without_the_plan_s_wind_the_waypoints_wind_stands():
    t, wind, how, changes = plot.wind_timeline(_plan(None))
    assert how == "step" and t.tolist() == [0.0, 24.0, 45.0] and changes.tolist() == [24.0]


def test_the_classic_re_plan_flies_the_plan_s_wind():
    assert plot.classic_request(_plan(TURNING))["wind"] == TURNING
    rebuilt = plot.classic_request(_plan(None))["wind"]["samples"]
    assert [s["t_s"] for s in rebuilt] == [0.0, 24.0]
