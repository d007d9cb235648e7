"""Wind: a time series of ground-frame vectors (paper Eq. 2, model.md "Wind").

For flight-time purposes every wind is turned into *segments*: intervals of
time over which the wind is constant.  ``step`` wind (the paper) has one
segment per sample.  ``linear`` wind is cut into sub-intervals of at most
``LINEAR_SUBSTEP_S`` (model.md: "sub-steps of at most 0.5 s will do"), each
holding the interpolated wind at its midpoint.  A piecewise-constant wind keeps
step times exact and the network FIFO, and lets the search kernel tabulate
speeds per segment instead of computing them per relaxation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Literal

import numpy as np

from core.errors import InvalidWind
from core.windfield import NO_FIELD, NO_PROFILE, FieldArrays, HeightProfile, PlacedField, WindEnvelope

Interpolation = Literal["step", "linear"]
LINEAR_SUBSTEP_S = 0.5
#: Telemetry velocities beyond this (m/s) are rejected as corrupt.
MAX_TELEMETRY_SPEED_MPS = 1000.0
MAX_SEGMENTS = 200_000


def wind_vector_from(speed_mps: float, from_deg: float) -> tuple[float, float, float]:
    """The planning-frame wind vector (east, north, up; m/s) of a wind given as forecasts give it.

    ``from_deg`` is the direction the wind comes from, in degrees clockwise
    from north (meteorological convention), and ``speed_mps`` its horizontal
    speed: the air moves toward ``from_deg + 180``.  270 (from the west) gives
    ``(speed, 0, 0)``.  Components are rounded to 1e-12 m/s so that the
    cardinal directions give exact zeros instead of sin/cos rounding residue.
    """
    theta = math.radians(float(from_deg))
    east = round(-float(speed_mps) * math.sin(theta), 12) + 0.0  # + 0.0: no "-0.0"
    north = round(-float(speed_mps) * math.cos(theta), 12) + 0.0
    return east, north, 0.0


@dataclass(frozen=True)
class WindSeries:
    """Wind samples ``vectors_mps[n] = [wx, wy, wz]`` (east, north, up; m/s)
    from ``times_s[n]`` (seconds since departure) on.

    Before the first sample the first value holds, after the last the last.  With a ``profile``
    the samples are the wind at its reference height above the ground, and a voxel feels them
    times the profile's scale at its own height (model.md "Wind"); without one, at every height.
    An ``envelope`` bounds the wind of a frame wider than the terrain searched (a region's, for its
    corridors): the search's heuristic then takes it instead of the terrain's own free voxels.
    """

    times_s: np.ndarray
    vectors_mps: np.ndarray
    interpolation: Interpolation = "step"
    profile: HeightProfile | None = None
    field: PlacedField | None = None
    envelope: WindEnvelope | None = None

    @property
    def profile_code(self) -> tuple[int, float, float]:
        """``(law code, parameter, reference height m)`` of the profile for the compiled code
        (:func:`core.windfield.profile_scale`); ``LAW_NONE`` without one."""
        return NO_PROFILE if self.profile is None else self.profile.code

    def with_profile(self, profile: HeightProfile | None) -> WindSeries:
        """The same samples with ``profile``."""
        return replace(self, profile=profile)

    def with_envelope(self, envelope: WindEnvelope | None) -> WindSeries:
        """The same wind, its heuristic bounded by ``envelope`` (:class:`~core.windfield.WindEnvelope`)."""
        return replace(self, envelope=envelope)

    @classmethod
    def from_field(cls, field: PlacedField, interpolation: Interpolation = "step") -> WindSeries:
        """The wind of a gridded field placed on a terrain (model.md "Wind"): a voxel feels the
        field's wind at its centre; the series' own vectors are the field's mean over its grid
        points at each of its times."""
        grid = field.grid
        means = grid.uvw.reshape(len(grid.times_s), -1, 3).mean(axis=1)
        series = cls.from_samples(
            [
                (float(t), (float(m[0]), float(m[1]), float(m[2])))
                for t, m in zip(grid.times_s, means, strict=True)
            ],
            interpolation,
        )
        return WindSeries(series.times_s, series.vectors_mps, interpolation, None, field)

    def field_arrays(self, heights_m: np.ndarray | None, dz_m: float) -> FieldArrays:
        """The gridded field for the compiled code on a terrain of ground ``heights_m`` (``(ny,
        nx)`` m, the frame the field was placed in) and layers of ``dz_m`` m; empty without one."""
        if self.field is None:
            return NO_FIELD
        if heights_m is None:
            raise InvalidWind("a gridded wind field needs the terrain's heights")
        sample, weight = self.segment_samples()
        return FieldArrays(
            np.ascontiguousarray(self.field.grid.uvw, dtype=np.float64),
            np.ascontiguousarray(self.field.grid.levels_m, dtype=np.float64),
            self.field.col_x,
            self.field.col_y,
            np.ascontiguousarray(heights_m, dtype=np.float64),
            float(dz_m),
            sample,
            weight,
        )

    def segment_samples(self) -> tuple[np.ndarray, np.ndarray]:
        """Per segment (:meth:`segments`), the sample ``n`` its wind is taken at and the weight of
        sample ``n + 1`` (0 for ``step``; for ``linear`` the segment's midpoint, as the segments'
        own winds are).  The last segment holds the last sample."""
        start_s, _ = self.segments()
        times = self.times_s
        sample = np.zeros(len(start_s), dtype=np.int64)
        weight = np.zeros(len(start_s))
        for s in range(len(start_s)):
            t = float(start_s[s])
            if self.interpolation == "linear" and s + 1 < len(start_s):
                t = 0.5 * (t + float(start_s[s + 1]))
            n = max(int(np.searchsorted(times, t, side="right")) - 1, 0)
            sample[s] = n
            if (
                self.interpolation == "linear"
                and s + 1 < len(start_s)
                and n + 1 < len(times)
                and t > times[n]
            ):
                weight[s] = (t - times[n]) / (times[n + 1] - times[n])
        return sample, weight

    @classmethod
    def constant(cls, vector_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> WindSeries:
        """A wind that never changes."""
        return cls.from_samples([(0.0, vector_mps)])

    @classmethod
    def from_samples(
        cls, samples: list[tuple[float, tuple[float, float, float]]], interpolation: Interpolation = "step"
    ) -> WindSeries:
        """Build a series from ``[(t_s, (wx, wy, wz)), ...]`` in increasing time.

        Raises :class:`InvalidWind` for no samples, times that are not finite
        and strictly increasing, negative times, or non-finite vectors.
        """
        if interpolation not in ("step", "linear"):
            raise InvalidWind(f"interpolation must be 'step' or 'linear', got {interpolation!r}")
        if len(samples) == 0:
            raise InvalidWind("a wind series needs at least one sample")
        times = np.array([float(t) for t, _ in samples], dtype=np.float64)
        try:
            vectors = np.array([tuple(v) for _, v in samples], dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidWind(f"each wind vector must be [wx, wy, wz] ({exc})") from exc
        if vectors.shape != (len(samples), 3):
            raise InvalidWind("each wind vector must have three components [wx, wy, wz]")
        if not (np.isfinite(times).all() and np.isfinite(vectors).all()):
            raise InvalidWind("wind times and vectors must be finite numbers")
        if times[0] < 0:
            raise InvalidWind(f"wind times are seconds since departure and cannot be negative ({times[0]:g})")
        if np.any(np.diff(times) <= 0):
            raise InvalidWind("wind sample times must be strictly increasing")
        return cls(times_s=times, vectors_mps=vectors, interpolation=interpolation)

    @property
    def is_calm(self) -> bool:
        """True when every sample is the zero vector."""
        return not np.any(self.vectors_mps)

    @property
    def max_speed_mps(self) -> float:
        """Largest wind speed of any sample, in m/s."""
        return float(np.max(np.linalg.norm(self.vectors_mps, axis=1)))

    def at(self, t_s: float) -> np.ndarray:
        """The wind vector at ``t_s`` seconds, as the series defines it."""
        times, vectors = self.times_s, self.vectors_mps
        if t_s <= times[0]:
            return vectors[0].copy()
        if t_s >= times[-1]:
            return vectors[-1].copy()
        n = int(np.searchsorted(times, t_s, side="right")) - 1
        if self.interpolation == "step":
            return vectors[n].copy()
        f = (t_s - times[n]) / (times[n + 1] - times[n])
        return vectors[n] + f * (vectors[n + 1] - vectors[n])

    def segments(self) -> tuple[np.ndarray, np.ndarray]:
        """Piecewise-constant form: ``(start_s, wind_mps)``.

        ``start_s[0] == 0``; segment s holds ``wind_mps[s]`` on
        ``[start_s[s], start_s[s+1])`` and the last segment holds for ever.
        Computed once per series (a plan asks for it several times); the
        arrays are read-only.
        """
        return self._segments

    @cached_property
    def fastest_segment_mps(self) -> float:
        """The largest wind speed of any of :meth:`segments` (m/s), before any height profile or
        field: at most :attr:`max_speed_mps`, since a linear series' segments hold winds between
        its samples."""
        return float(np.linalg.norm(self._segments[1], axis=1).max())

    @cached_property
    def _segments(self) -> tuple[np.ndarray, np.ndarray]:
        times, vectors = self.times_s, self.vectors_mps
        starts: list[float] = [0.0]
        winds: list[np.ndarray] = [vectors[0]]
        if self.interpolation == "step":
            for t, v in zip(times[1:], vectors[1:], strict=True):
                starts.append(float(t))
                winds.append(v)
        else:

            def put(start: float, wind: np.ndarray) -> None:
                if start == starts[-1]:  # a sample at t = 0 replaces the lead-in
                    winds[-1] = wind
                else:
                    starts.append(start)
                    winds.append(wind)

            for n in range(len(times) - 1):
                t0, t1 = float(times[n]), float(times[n + 1])
                pieces = max(1, math.ceil((t1 - t0) / LINEAR_SUBSTEP_S - 1e-9))
                if len(starts) + pieces > MAX_SEGMENTS:
                    raise InvalidWind(
                        f"linear wind spans too long a time: over {MAX_SEGMENTS} "
                        f"sub-steps of {LINEAR_SUBSTEP_S} s",
                        limit=MAX_SEGMENTS,
                    )
                for p in range(pieces):
                    lo = t0 + (t1 - t0) * p / pieces
                    hi = t0 + (t1 - t0) * (p + 1) / pieces
                    put(lo, self.at(0.5 * (lo + hi)))
            put(float(times[-1]), vectors[-1])
        start_s = np.array(starts, dtype=np.float64)
        wind_mps = np.array(winds, dtype=np.float64).reshape(-1, 3)
        # Merge neighbours with the same wind: fewer segments, same physics (not under a
        # field, whose voxels may differ where its mean does not).
        keep = np.ones(len(start_s), dtype=bool)
        if self.field is None:
            keep[1:] = np.any(wind_mps[1:] != wind_mps[:-1], axis=1)
        start_s, wind_mps = np.ascontiguousarray(start_s[keep]), np.ascontiguousarray(wind_mps[keep])
        start_s.flags.writeable = wind_mps.flags.writeable = False
        return start_s, wind_mps


def direction_cosine_matrix(roll_rad, pitch_rad, yaw_rad) -> np.ndarray:
    """The paper's Eq. 4: the matrix T from the ground (NED) frame to the body
    frame, for Z-Y-X (yaw, pitch, roll) Euler angles in radians.

    Scalars give one ``(3, 3)`` matrix; arrays of ``n`` angles give ``(n, 3, 3)``
    (one numpy expression for a whole telemetry log, no Python loop).
    """
    cf, sf = np.cos(roll_rad), np.sin(roll_rad)
    ct, st = np.cos(pitch_rad), np.sin(pitch_rad)
    cp, sp = np.cos(yaw_rad), np.sin(yaw_rad)
    rows = [
        [ct * cp, ct * sp, -st],
        [sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct],
        [cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct],
    ]
    return np.moveaxis(np.array(rows, dtype=np.float64), (0, 1), (-2, -1))


def ned_to_planning(vector_ned: np.ndarray) -> np.ndarray:
    """NED (north, east, down) to the planning frame (east, north, up)."""
    v = np.asarray(vector_ned, dtype=np.float64)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def estimate_wind_ned(
    gps_velocity_ned_mps: np.ndarray, body_velocity_mps: np.ndarray, attitude_rad: np.ndarray
) -> np.ndarray:
    """Wind from telemetry, the paper's Eq. 3: ``w = v_gps - T^-1 [u, v, w]``.

    Arrays of shape ``(n, 3)``: GPS ground velocity in NED (m/s), air-relative
    velocity in the body frame forward-right-down (m/s) and ``[roll, pitch,
    yaw]`` in radians.  Returns the ``(n, 3)`` wind in NED, m/s.  ``T`` is
    orthonormal, so ``T^-1 = T^T``.
    """
    gps = np.asarray(gps_velocity_ned_mps, dtype=np.float64).reshape(-1, 3)
    body = np.asarray(body_velocity_mps, dtype=np.float64).reshape(-1, 3)
    att = np.asarray(attitude_rad, dtype=np.float64).reshape(-1, 3)
    if not (len(gps) == len(body) == len(att)):
        raise InvalidWind("telemetry arrays must have the same number of samples")
    if not (np.isfinite(gps).all() and np.isfinite(body).all() and np.isfinite(att).all()):
        raise InvalidWind("telemetry must be finite numbers")
    fastest = float(max(np.abs(gps).max(initial=0.0), np.abs(body).max(initial=0.0)))
    if fastest > MAX_TELEMETRY_SPEED_MPS:
        # Beyond any aircraft, and large enough to overflow the estimate.
        raise InvalidWind(
            f"a telemetry velocity component of {fastest:.3g} m/s is beyond {MAX_TELEMETRY_SPEED_MPS:g} m/s",
            limit=MAX_TELEMETRY_SPEED_MPS,
        )
    # Eq. 3: the air-relative velocity in NED is T^T times the body-frame one, for every sample at once.
    air_ned = np.einsum("nji,nj->ni", direction_cosine_matrix(att[:, 0], att[:, 1], att[:, 2]), body)
    return gps - air_ned


def mean_wind_series(times_s: np.ndarray, wind_mps: np.ndarray, bin_s: float) -> WindSeries:
    """Windowed mean of per-sample winds (planning frame) as a ``step`` series.

    Samples are grouped into bins ``[b*bin_s, (b+1)*bin_s)``; each non-empty
    bin gives one sample at its start time.  Times are rebased so that the first
    sample is at t = 0, since a plan's wind is in seconds since departure.
    """
    if not (math.isfinite(bin_s) and bin_s > 0):
        raise InvalidWind(f"bin_s must be finite and > 0, got {bin_s!r}")
    t = np.asarray(times_s, dtype=np.float64)
    w = np.asarray(wind_mps, dtype=np.float64).reshape(-1, 3)
    if len(t) == 0:
        raise InvalidWind("no telemetry samples")
    if not np.isfinite(t).all():
        raise InvalidWind("telemetry times must be finite numbers")
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is caught just below
        position = np.floor((t - t.min()) / bin_s)
    if not np.isfinite(position).all() or position.max() >= MAX_SEGMENTS:
        raise InvalidWind(
            f"the telemetry spans more than {MAX_SEGMENTS} bins of {bin_s:g} s", limit=MAX_SEGMENTS
        )
    # One pass over the samples (a bin's mean from per-bin sums), not one mask of all of them per bin.
    bins, slot = np.unique(position.astype(np.int64), return_inverse=True)
    count = np.bincount(slot, minlength=len(bins)).astype(np.float64)
    sums = np.stack([np.bincount(slot, weights=w[:, c], minlength=len(bins)) for c in range(3)], axis=1)
    means = sums / count[:, None]
    samples = [
        (float(b * bin_s), (float(m[0]), float(m[1]), float(m[2]))) for b, m in zip(bins, means, strict=True)
    ]
    return WindSeries.from_samples(samples, "step")
