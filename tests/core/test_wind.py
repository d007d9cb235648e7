"""Wind series and wind from telemetry (paper Eqs. 3-4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core import InvalidWind, WindSeries, direction_cosine_matrix, estimate_wind_ned, mean_wind_series
from core.wind import ned_to_planning


def test_step_and_linear_lookup():
    step = WindSeries.from_samples([(0, (1, 1, 1)), (20, (-1, 1, 0))])
    assert step.at(19.99).tolist() == [1, 1, 1] and step.at(20).tolist() == [-1, 1, 0]
    lin = WindSeries.from_samples([(10, (0, 0, 0)), (20, (2, 0, 0))], "linear")
    assert lin.at(0).tolist() == [0, 0, 0] and lin.at(15).tolist() == [1, 0, 0] and lin.at(99)[0] == 2


def test_linear_segments_hold_midpoint_values_on_half_second_pieces():
    starts, winds = WindSeries.from_samples([(0, (0, 0, 0)), (1.0, (1, 0, 0))], "linear").segments()
    assert starts.tolist() == [0.0, 0.5, 1.0]
    assert winds[:, 0].tolist() == [0.25, 0.75, 1.0]


def test_step_segments_merge_equal_neighbours():
    starts, winds = WindSeries.from_samples([(0, (1, 0, 0)), (5, (1, 0, 0)), (9, (0, 1, 0))]).segments()
    assert starts.tolist() == [0.0, 9.0]


@pytest.mark.parametrize(
    "samples",
    [[], [(5, (1, 1))], [(-1, (0, 0, 0))], [(0, (0, 0, 0)), (0, (1, 0, 0))], [(0, (math.nan, 0, 0))]],
    ids=["empty", "two-components", "negative-time", "not-increasing", "nan"],
)
def test_bad_series_are_rejected(samples):
    with pytest.raises(InvalidWind):
        WindSeries.from_samples(samples)


def test_dcm_is_eq4_and_orthonormal():
    t = direction_cosine_matrix(0.1, -0.2, 0.3)
    assert np.allclose(t @ t.T, np.eye(3))
    # Yaw alone rotates north-east: a body pointing east (yaw 90 deg) flies forward = east.
    t = direction_cosine_matrix(0.0, 0.0, math.pi / 2)
    assert np.allclose(t.T @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    # Pitch up 90 deg points the nose up: forward = -down.
    assert np.allclose(direction_cosine_matrix(0.0, math.pi / 2, 0.0).T @ [1, 0, 0], [0, 0, -1])


@settings(max_examples=100, deadline=None)
@given(
    wind=st.tuples(*[st.floats(-8, 8)] * 3),
    air=st.tuples(*[st.floats(-10, 10)] * 3),
    attitude=st.tuples(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(-math.pi, math.pi)),
)
def test_telemetry_round_trip_recovers_the_wind(wind, air, attitude):
    """Synthetic telemetry from a known wind and attitude: GPS = air velocity
    rotated to NED plus the wind; Eq. 3 must give the wind back."""
    t = direction_cosine_matrix(*attitude)
    body = t @ np.array(air)  # the air-relative velocity seen in the body frame
    gps = np.array(air) + np.array(wind)
    got = estimate_wind_ned([gps], [body], [attitude])[0]
    assert np.allclose(got, wind, atol=1e-9)


def test_ned_to_planning_and_mean_series():
    assert ned_to_planning([2.0, -1.0, 0.3]).tolist() == [-1.0, 2.0, -0.3]
    series = mean_wind_series([100, 101, 112, 113], [[1, 0, 0], [3, 0, 0], [0, 2, 0], [0, 4, 0]], 10)
    assert series.times_s.tolist() == [0.0, 10.0]
    assert series.vectors_mps.tolist() == [[2.0, 0.0, 0.0], [0.0, 3.0, 0.0]]


def test_mean_series_rejects_a_span_of_too_many_bins():
    with pytest.raises(InvalidWind, match="bins"):
        mean_wind_series([0.0, 1e300], [[1, 0, 0], [1, 0, 0]], 0.001)


def test_telemetry_beyond_any_aircraft_is_rejected_not_overflowed():
    with pytest.raises(InvalidWind, match="beyond"):
        estimate_wind_ned([[0.0, 0.0, -1.79e308]], [[9.96e296, 0.0, 0.0]], [[0.0, 4.8e27, 0.0]])


def test_telemetry_of_many_samples_is_linear_and_equals_the_per_sample_rule() -> None:
    """The whole log at once (Eq. 3 with Eq. 4's matrix per sample) equals the per-sample
    computation, and binned means equal each bin's plain mean."""
    rng = np.random.default_rng(7)
    n = 5000
    gps, body, att = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3)) * 0.4
    wind = estimate_wind_ned(gps, body, att)
    for i in range(0, n, 499):
        expected = gps[i] - direction_cosine_matrix(*att[i]).T @ body[i]
        assert np.allclose(wind[i], expected, rtol=0, atol=1e-12)
    t = np.sort(rng.uniform(0, 600, n))
    series = mean_wind_series(t, wind, 7.5)
    bins = np.floor((t - t.min()) / 7.5).astype(int)
    for start, vector in zip(series.times_s, series.vectors_mps, strict=True):
        b = int(round(start / 7.5))
        assert np.allclose(vector, wind[bins == b].mean(axis=0), rtol=0, atol=1e-12)
    assert len(series.times_s) == len(np.unique(bins))
