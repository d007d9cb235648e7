"""Rotorcraft power and energy (model.md "Energy and battery").

A multirotor's power in level flight at airspeed V is either measured (a table
of airspeed -> watts, interpolated linearly) or the rotary-wing model of

    Zeng Y, Xu J, Zhang R.  *Energy minimization for wireless communication with rotary-wing UAV.*
    IEEE Trans. Wireless Commun., 2019; 18(4): 2329-2345 (their Eq. 12)

    P(V) = P0 (1 + 3 V^2 / U_tip^2) + Pi (sqrt(1 + V^4 / (4 v0^4)) - V^2 / (2 v0^2))^(1/2)
           + 1/2 d0 rho s A V^3

(blade profile, induced and parasite power).  A step's energy is P at the
airspeed flown times its duration, plus ``m g`` times its climb; nothing is
recovered on a descent.  The functions the search and the metrics share are
numba functions, like :mod:`core.flight`'s, so that the two agree to the bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

from core.errors import InvalidRequest
from core.flight import NO_STEP_VOXELS, WIND_TRIANGLE, limited_speed, segment_at, travel_time
from core.jit import jit
from core.windfield import NO_FIELD, FieldArrays, field_wind

#: Standard gravity, m/s^2.
G_MPS2 = 9.80665
#: Joules in a watt-hour.
J_PER_WH = 3600.0

ROTARY = 0
TABLE = 1


class CurveArrays(NamedTuple):
    """A power curve as the compiled functions read it (:meth:`PowerCurve.arrays`): ``kind``
    (``ROTARY`` or ``TABLE``), the rotary-wing parameters (:meth:`RotaryWing.as_array`), and the
    table's airspeeds (m/s) and powers (W); placeholders for the part the kind does not use."""

    kind: int
    rotary: np.ndarray
    table_v: np.ndarray
    table_w: np.ndarray


#: No power curve: the arrays of an objective that draws no power (the same types as a curve's).
NO_CURVE = CurveArrays(ROTARY, np.zeros(8), np.zeros(1), np.zeros(1))


@dataclass(frozen=True)
class RotaryWing:
    """Zeng, Xu and Zhang's (2019) parameters of the rotary-wing power model (their Table I names).

    ``blade_profile_w`` P0 and ``induced_w`` Pi in W (the two parts of the hover power),
    ``tip_speed_mps`` U_tip and ``induced_velocity_mps`` v0 (the mean rotor induced velocity in
    hover) in m/s, ``fuselage_drag_ratio`` d0 and ``rotor_solidity`` s (dimensionless),
    ``air_density_kg_m3`` rho and ``rotor_area_m2`` A (all rotors' disc area together).
    """

    blade_profile_w: float
    induced_w: float
    tip_speed_mps: float
    induced_velocity_mps: float
    fuselage_drag_ratio: float
    rotor_solidity: float
    air_density_kg_m3: float
    rotor_area_m2: float

    @classmethod
    def from_rotor(
        cls,
        mass_kg: float,
        rotor_area_m2: float,
        tip_speed_mps: float,
        rotor_solidity: float = 0.05,
        profile_drag_coefficient: float = 0.012,
        induced_correction: float = 0.1,
        fuselage_drag_ratio: float = 0.6,
        air_density_kg_m3: float = 1.225,
    ) -> RotaryWing:
        """The model's parameters from the aircraft's weight and rotors (Zeng et al., Eqs. 4 and 12).

        ``P0 = delta/8 rho s A U_tip^3`` (``delta`` the profile drag coefficient),
        ``Pi = (1 + k) W^(3/2) / sqrt(2 rho A)`` (``k`` the induced-power correction) and
        ``v0 = sqrt(W / (2 rho A))``, with ``W = m g`` the weight in N.
        """
        weight_n = mass_kg * G_MPS2
        return cls(
            blade_profile_w=profile_drag_coefficient
            / 8.0
            * air_density_kg_m3
            * rotor_solidity
            * rotor_area_m2
            * tip_speed_mps**3,
            induced_w=(1.0 + induced_correction)
            * weight_n**1.5
            / math.sqrt(2.0 * air_density_kg_m3 * rotor_area_m2),
            tip_speed_mps=tip_speed_mps,
            induced_velocity_mps=math.sqrt(weight_n / (2.0 * air_density_kg_m3 * rotor_area_m2)),
            fuselage_drag_ratio=fuselage_drag_ratio,
            rotor_solidity=rotor_solidity,
            air_density_kg_m3=air_density_kg_m3,
            rotor_area_m2=rotor_area_m2,
        )

    def as_array(self) -> np.ndarray:
        """The parameters in the order :func:`level_power_w` reads them."""
        return np.array(
            [
                self.blade_profile_w,
                self.induced_w,
                self.tip_speed_mps,
                self.induced_velocity_mps,
                self.fuselage_drag_ratio,
                self.rotor_solidity,
                self.air_density_kg_m3,
                self.rotor_area_m2,
            ]
        )


@dataclass(frozen=True)
class PowerCurve:
    """A level-flight power curve: the rotary-wing model, or a measured table.

    ``table`` is ``((airspeed_mps, power_w), ...)`` with strictly increasing airspeeds, interpolated
    linearly; an airspeed outside the table is refused rather than extrapolated.
    """

    rotary: RotaryWing | None = None
    table: tuple[tuple[float, float], ...] = ()

    def validate(self) -> None:
        """Raise :class:`InvalidRequest` for a curve that is neither model nor table, or bad values."""
        if (self.rotary is None) == (not self.table):
            raise InvalidRequest("a power curve is either the rotary-wing model or a table", field="power")
        if self.rotary is not None:
            values = self.rotary.as_array()
            if not (np.all(np.isfinite(values)) and np.all(values[[0, 1]] >= 0) and np.all(values[2:] > 0)):
                raise InvalidRequest(
                    "the rotary-wing parameters must be finite, P0 and Pi >= 0, the others > 0",
                    field="power",
                )
            return
        v = np.array([p[0] for p in self.table])
        w = np.array([p[1] for p in self.table])
        if len(v) < 2 or not (np.all(np.isfinite(v)) and np.all(np.isfinite(w))):
            raise InvalidRequest(
                "a power table needs at least two finite [airspeed, power] rows", field="power"
            )
        if np.any(np.diff(v) <= 0) or v[0] < 0 or np.any(w < 0):
            raise InvalidRequest(
                "a power table's airspeeds must increase strictly from >= 0, its powers be >= 0",
                field="power",
            )

    def arrays(self) -> CurveArrays:
        """``(kind, rotary parameters, table airspeeds, table powers)`` for the numba functions,
        made once per curve (a plan asks for them several times; shared arrays, not to be written)."""
        return self._arrays

    @cached_property
    def _arrays(self) -> CurveArrays:
        if self.rotary is not None:
            return CurveArrays(ROTARY, self.rotary.as_array(), np.zeros(1), np.zeros(1))
        v = np.array([p[0] for p in self.table], dtype=np.float64)
        w = np.array([p[1] for p in self.table], dtype=np.float64)
        return CurveArrays(TABLE, np.zeros(8), v, w)

    def covers(self, airspeed_mps: float) -> bool:
        """Whether the curve gives a power at this airspeed (m/s): always for the model, within the
        table's range for a table."""
        if self.rotary is not None:
            return True
        return self.table[0][0] <= airspeed_mps <= self.table[-1][0]

    def power_w(self, airspeed_mps: float) -> float:
        """Level-flight power in W at ``airspeed_mps``; ``P(0)`` is the hover power."""
        kind, rotary, tv, tw = self.arrays()
        return float(level_power_w(kind, rotary, tv, tw, float(airspeed_mps)))


@jit
def _interpolated(xs: np.ndarray, ys: np.ndarray, x: float) -> float:
    """``np.interp(x, xs, ys)`` for a scalar ``x`` and a short increasing table, by its arithmetic
    (held at the ends, the slope between the two neighbours otherwise).  numba's ``np.interp``
    serves arrays of any kind and took 0.6-0.9 s of every first compile of the kernel."""
    n = xs.shape[0]
    if x <= xs[0]:
        return ys[0]
    if x >= xs[n - 1]:
        return ys[n - 1]
    j = 0
    while xs[j + 1] <= x:
        j += 1
    if xs[j] == x:
        return ys[j]
    return (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j]) * (x - xs[j]) + ys[j]


@jit
def level_power_w(kind: int, rotary: np.ndarray, table_v: np.ndarray, table_w: np.ndarray, v: float) -> float:
    """Level-flight power in W at airspeed ``v`` (m/s): Zeng et al.'s Eq. 12, or the table interpolated."""
    if kind == TABLE:
        return _interpolated(table_v, table_w, v)
    p0, pi, u_tip, v0, d0, rho, s, area = (
        rotary[0],
        rotary[1],
        rotary[2],
        rotary[3],
        rotary[4],
        rotary[5],
        rotary[6],
        rotary[7],
    )
    v2 = v * v
    v02 = v0 * v0
    blade = p0 * (1.0 + 3.0 * v2 / (u_tip * u_tip))
    # sqrt(1 + V^4/(4 v0^4)) - V^2/(2 v0^2) in its cancellation-free form 1 / (sqrt(1 + x^2) + x).
    x = v2 / (2.0 * v02)
    induced = pi * math.sqrt(1.0 / (math.sqrt(1.0 + x * x) + x))
    parasite = 0.5 * d0 * rho * s * area * v2 * v
    return blade + induced + parasite


@jit
def flown_airspeed(
    wx: float,
    wy: float,
    wz: float,
    ux: float,
    uy: float,
    uz: float,
    ground_mps: float,
    airspeed: float,
    model: int,
) -> float:
    """The airspeed (m/s) of a UAV holding ground speed ``ground_mps`` along ``u`` in wind ``w``.

    Under the wind triangle it is ``|V_g u - w|``: ``airspeed`` itself unless a climb or descent
    limit slowed the step.  The paper's flight model heads along the track at ``airspeed``.
    """
    if model != WIND_TRIANGLE:
        return airspeed
    ax = ground_mps * ux - wx
    ay = ground_mps * uy - wy
    az = ground_mps * uz - wz
    return min(math.sqrt(ax * ax + ay * ay + az * az), airspeed)


@jit
def step_energy_j(
    seg_start_s: np.ndarray,
    speeds_mps: np.ndarray,
    powers_w: np.ndarray,
    segment: int,
    t0_s: float,
    length_m: float,
    climb_m: float,
    mass_kg: float,
) -> float:
    """Energy in J of a straight step of ``length_m`` leaving at ``t0_s``: ``P dt`` per wind segment
    flown plus ``m g`` times the climb (m, ``max(dz, 0)``: nothing recovered on a descent).

    ``speeds_mps[s]`` and ``powers_w[s]`` are the step's ground speed and power in wind segment
    ``s`` (as :func:`core.flight.travel_time` reads its speeds), ``segment`` the one holding at
    ``t0_s``.  Returns ``inf`` when any part of the step is infeasible.  This is the step cost of
    the energy objective (model.md "Energy and battery").
    """
    n = seg_start_s.shape[0]
    s = segment
    t = t0_s
    remaining = length_m
    energy = mass_kg * G_MPS2 * max(climb_m, 0.0)
    while True:
        v = speeds_mps[s]
        if v <= 0.0:
            return math.inf
        if s + 1 < n:
            reach = v * (seg_start_s[s + 1] - t)
            if reach < remaining:
                energy += powers_w[s] * (seg_start_s[s + 1] - t)
                remaining -= reach
                t = seg_start_s[s + 1]
                s += 1
                continue
        return energy + powers_w[s] * (remaining / v)


@jit
def _speed_power(
    seg_wind: np.ndarray,
    s: int,
    ux: float,
    uy: float,
    uz: float,
    airspeed: float,
    model: int,
    max_climb_mps: float,
    max_descent_mps: float,
    kind: int,
    rotary: np.ndarray,
    table_v: np.ndarray,
    table_w: np.ndarray,
    scale: float,
    field: FieldArrays,
    vi: int,
    vj: int,
    vk: int,
) -> tuple[float, float]:
    """The limited ground speed (m/s, 0 = infeasible) along ``u`` in wind segment ``s`` and the
    power (W) at the airspeed flown: the segment's wind times ``scale``, or a gridded ``field``'s
    at the centre of voxel ``(vi, vj, vk)`` (model.md "Wind"; an empty field for none)."""
    if field.uvw.shape[0] != 0:
        wx, wy, wz = field_wind(field, vi, vj, vk, s)
    else:
        wx, wy, wz = scale * seg_wind[s, 0], scale * seg_wind[s, 1], scale * seg_wind[s, 2]
    v = limited_speed(wx, wy, wz, ux, uy, uz, airspeed, model, max_climb_mps, max_descent_mps)
    if v <= 0.0:
        return v, 0.0
    flown = flown_airspeed(wx, wy, wz, ux, uy, uz, v, airspeed, model)
    return v, level_power_w(kind, rotary, table_v, table_w, flown)


@jit
def leg_energy_j(
    seg_start_s: np.ndarray,
    seg_wind: np.ndarray,
    speeds: np.ndarray,
    powers: np.ndarray,
    dx: float,
    dy: float,
    dz: float,
    t0_s: float,
    airspeed: float,
    model: int,
    max_climb_mps: float,
    max_descent_mps: float,
    kind: int,
    rotary: np.ndarray,
    table_v: np.ndarray,
    table_w: np.ndarray,
    mass_kg: float,
    scale: float,
    field: FieldArrays,
    vi: int,
    vj: int,
    vk: int,
) -> tuple[float, float]:
    """``(time s, energy J)`` of the straight leg ``(dx, dy, dz)`` (m) leaving at ``t0_s``: the time
    of :func:`core.flight.leg_time` (the same speeds, the same :func:`core.flight.travel_time`) and
    :func:`step_energy_j` over the speeds and powers at the airspeed flown of the wind segments the
    leg flies through; ``(inf, inf)`` where it is infeasible.  The wind is every segment's times
    ``scale`` (a height profile's, model.md "Wind"; 1 for none), or a gridded ``field``'s
    (:class:`core.windfield.FieldArrays`; :data:`core.windfield.NO_FIELD` for none) at the centre
    of voxel ``(vi, vj, vk)``, the voxel the leg leaves; every argument is required, as
    :func:`core.flight.leg_time`'s.  ``speeds`` and ``powers`` are scratch space of one float per
    wind segment.

    This is the energy objective's step cost in a wind that varies with height or place, and the
    step energy of every path and leg metric, so that the search predicts the measured
    ``energy_wh`` to the bit (model.md "Energy and battery").
    """
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    ux, uy, uz = dx / length, dy / length, dz / length
    segment = segment_at(seg_start_s, t0_s)
    n = seg_start_s.shape[0]
    # The segments the leg reaches, walked as leg_time walks them (a long linear wind has
    # thousands of segments, and a step flies through a few).
    t = t0_s
    remaining = length
    for s in range(segment, n):
        v, p = _speed_power(
            seg_wind,
            s,
            ux,
            uy,
            uz,
            airspeed,
            model,
            max_climb_mps,
            max_descent_mps,
            kind,
            rotary,
            table_v,
            table_w,
            scale,
            field,
            vi,
            vj,
            vk,
        )
        speeds[s] = v
        powers[s] = p
        if v <= 0.0 or s + 1 >= n:
            break
        reach = v * (seg_start_s[s + 1] - t)
        if reach >= remaining:
            break
        remaining -= reach
        t = seg_start_s[s + 1]
    dt = travel_time(seg_start_s, speeds, segment, t0_s, length)
    if dt == math.inf:
        return math.inf, math.inf
    return dt, step_energy_j(seg_start_s, speeds, powers, segment, t0_s, length, dz, mass_kg)


def path_energy_j(
    seg_start_s: np.ndarray,
    seg_wind: np.ndarray,
    deltas_m: np.ndarray,
    arrival_s: np.ndarray,
    airspeed: float,
    model: int,
    max_climb_mps: float,
    max_descent_mps: float,
    kind: int,
    rotary: np.ndarray,
    table_v: np.ndarray,
    table_w: np.ndarray,
    mass_kg: float,
) -> np.ndarray:
    """Energy in J of each straight step ``deltas_m`` (``(n, 3)`` m) of a path leaving step ``n`` at
    ``arrival_s[n]`` (s): :func:`step_energy_j` step by step."""
    return path_field_energy_j(
        seg_start_s,
        seg_wind,
        deltas_m,
        arrival_s,
        airspeed,
        model,
        max_climb_mps,
        max_descent_mps,
        kind,
        rotary,
        table_v,
        table_w,
        mass_kg,
        np.ones(len(deltas_m)),
        NO_FIELD,
        NO_STEP_VOXELS,
    )


@jit
def path_field_energy_j(
    seg_start_s: np.ndarray,
    seg_wind: np.ndarray,
    deltas_m: np.ndarray,
    arrival_s: np.ndarray,
    airspeed: float,
    model: int,
    max_climb_mps: float,
    max_descent_mps: float,
    kind: int,
    rotary: np.ndarray,
    table_v: np.ndarray,
    table_w: np.ndarray,
    mass_kg: float,
    step_scale: np.ndarray,
    field: FieldArrays,
    step_voxels: np.ndarray,
) -> np.ndarray:
    """:func:`path_energy_j` in a wind that step ``n`` feels times ``step_scale[n]`` (the height
    profile's scale at the voxel it leaves, model.md "Wind"), or given a gridded ``field``
    (:class:`core.windfield.FieldArrays`; :data:`core.windfield.NO_FIELD` and
    :data:`core.flight.NO_STEP_VOXELS` for none) the field's wind at the centre of voxel
    ``step_voxels[n]``."""
    n = deltas_m.shape[0]
    nseg = seg_start_s.shape[0]
    out = np.zeros(n)
    speeds = np.zeros(nseg)
    powers = np.zeros(nseg)
    fielded = field.uvw.shape[0] != 0
    for step in range(n):
        vi = vj = vk = 0
        if fielded:
            vi, vj, vk = step_voxels[step, 0], step_voxels[step, 1], step_voxels[step, 2]
        _, energy = leg_energy_j(
            seg_start_s,
            seg_wind,
            speeds,
            powers,
            deltas_m[step, 0],
            deltas_m[step, 1],
            deltas_m[step, 2],
            arrival_s[step],
            airspeed,
            model,
            max_climb_mps,
            max_descent_mps,
            kind,
            rotary,
            table_v,
            table_w,
            mass_kg,
            step_scale[step],
            field,
            vi,
            vj,
            vk,
        )
        out[step] = energy
    return out


@dataclass(frozen=True)
class Profile:
    """A named aircraft: its mass with payload (kg), power curve, cruise airspeed, climb and descent
    limits (m/s) and where the figures come from."""

    name: str
    mass_kg: float
    power: PowerCurve
    airspeed_mps: float
    max_climb_mps: float
    max_descent_mps: float
    source: str


#: ArduPilot Copter's default waypoint climb and descent speeds, WPNAV_SPEED_UP = 250 cm/s and
#: WPNAV_SPEED_DN = 150 cm/s (libraries/AC_WPNav/AC_WPNav.cpp): what a multirotor flying an
#: autopilot mission does unless its operator changes them.
AUTOPILOT_CLIMB_MPS = 2.5
AUTOPILOT_DESCENT_MPS = 1.5

PROFILES: dict[str, Profile] = {
    "zeng2019_quad": Profile(
        name="zeng2019_quad",
        mass_kg=20.0 / G_MPS2,  # their W = 20 N
        power=PowerCurve(
            rotary=RotaryWing(
                blade_profile_w=79.86,
                induced_w=88.63,
                tip_speed_mps=120.0,
                induced_velocity_mps=4.03,
                fuselage_drag_ratio=0.6,
                rotor_solidity=0.05,
                air_density_kg_m3=1.225,
                rotor_area_m2=0.503,
            )
        ),
        airspeed_mps=10.0,
        max_climb_mps=AUTOPILOT_CLIMB_MPS,
        max_descent_mps=AUTOPILOT_DESCENT_MPS,
        source="Zeng, Xu and Zhang, IEEE Trans. Wireless Commun. 18(4), 2019, Table I (W = 20 N, "
        "rotor radius 0.4 m, P0 = 79.86 W, Pi = 88.63 W, U_tip = 120 m/s, v0 = 4.03 m/s, d0 = 0.6, "
        "s = 0.05, A = 0.503 m^2, rho = 1.225 kg/m^3); climb and descent limits ArduPilot's defaults",
    ),
    "spraying_hex_40kg": Profile(
        name="spraying_hex_40kg",
        mass_kg=40.0,
        power=PowerCurve(
            rotary=RotaryWing.from_rotor(
                mass_kg=40.0,
                rotor_area_m2=6 * math.pi * 0.381**2,
                tip_speed_mps=120.0,
                # d0 = S_FP / (s A): an equivalent flat-plate area S_FP of 0.4 m^2 (tank, arms, legs)
                fuselage_drag_ratio=0.4 / (0.05 * 6 * math.pi * 0.381**2),
            )
        ),
        airspeed_mps=7.0,
        max_climb_mps=AUTOPILOT_CLIMB_MPS,
        max_descent_mps=AUTOPILOT_DESCENT_MPS,
        source="a 40 kg take-off spraying hexacopter (about 25 kg of airframe and battery with 15 kg of "
        "liquid, the DJI Agras T30 / T40 class), six 30-inch (0.762 m) rotors; its rotary-wing "
        "parameters derived by Zeng et al.'s Eqs. 4 and 12 with their blade figures (s = 0.05, "
        "delta = 0.012, k = 0.1, U_tip = 120 m/s) and an assumed 0.4 m^2 equivalent flat-plate area: "
        "hover about 3.7 kW, least power near 13 m/s; climb and descent limits ArduPilot's defaults",
    ),
}


@dataclass(frozen=True)
class BatteryCheck:
    """Whether a transit fits the battery (model.md "Energy and battery").

    ``usable_wh`` is the battery less its reserve, ``margin_wh`` what is left of it after the
    transit (negative: it does not fit), ``margin_hover_min`` that margin in minutes of hover.
    """

    feasible: bool
    usable_wh: float
    margin_wh: float
    margin_hover_min: float | None


def battery_check(energy_wh: float, battery_wh: float, reserve_pct: float, hover_w: float) -> BatteryCheck:
    """Check a transit's energy against a battery.

    Parameters
    ----------
    energy_wh:
        The transit's energy, Wh.
    battery_wh:
        The energy left in the battery at departure, Wh.
    reserve_pct:
        The share of ``battery_wh`` that must be left on arrival, percent.
    hover_w:
        The hover power ``P(0)``, W, to state the margin in minutes of hover.

    Returns
    -------
    BatteryCheck
        ``feasible`` when the margin is not negative.
    """
    usable = battery_wh * (1.0 - reserve_pct / 100.0)
    margin = usable - energy_wh
    minutes = None if hover_w <= 0 else margin * 60.0 / hover_w
    return BatteryCheck(feasible=margin >= 0.0, usable_wh=usable, margin_wh=margin, margin_hover_min=minutes)


def power_table(
    seg_wind: np.ndarray,
    unit_dirs: np.ndarray,
    speeds_mps: np.ndarray,
    airspeed: float,
    model: int,
    power: PowerCurve,
) -> np.ndarray:
    """Power (W) for every (direction, wind segment), ``(ndirs, nseg)``, beside the search's speed
    table ``speeds_mps`` (:func:`core.flight.speed_table`, climb limits included): the power at
    the airspeed flown, 0 where the step is infeasible.  With it, the energy objective's step cost
    is ``step_energy_j(seg_start, speeds[m], powers[m], segment, t0, length[m], climb[m], mass)``.
    """
    kind, rotary, table_v, table_w = power.arrays()
    out = np.zeros((len(unit_dirs), len(seg_wind)))
    for m, (ux, uy, uz) in enumerate(unit_dirs):
        for s, (wx, wy, wz) in enumerate(seg_wind):
            v = speeds_mps[m, s]
            if v > 0.0:
                flown = flown_airspeed(wx, wy, wz, ux, uy, uz, v, airspeed, model)
                out[m, s] = level_power_w(kind, rotary, table_v, table_w, flown)
    return out


#: The rotary model's least power is bracketed to this relative width (:func:`least_power_w`).
LEAST_POWER_RTOL = 1e-7


@jit
def _least_rotary_w(rotary: np.ndarray, lo: float, hi: float) -> float:
    """A lower bound (W) of Zeng et al.'s P(V) over ``[lo, hi]`` (m/s, ``0 <= lo <= hi``), within
    :data:`LEAST_POWER_RTOL` of the least value: branch and bound on sub-intervals ``[a, b]``,
    each bounded by ``rising(a) + falling(b)``.  The blade-profile and parasite terms rise with
    V >= 0 and the induced term falls (``1 / (sqrt(1 + x^2) + x)`` falls as ``x = V^2/(2 v0^2)``
    grows), so no V in ``[a, b]`` draws less; each part is :func:`level_power_w` with the other
    parts' coefficients set to 0, the same arithmetic as the search's powers."""
    rising = rotary.copy()
    rising[1] = 0.0  # no induced power
    falling = rotary.copy()
    falling[0] = 0.0  # no blade profile power
    falling[4] = 0.0  # no parasite power (d0)
    upper = min(
        level_power_w(ROTARY, rotary, rotary, rotary, lo), level_power_w(ROTARY, rotary, rotary, rotary, hi)
    )
    pieces = 64
    edges_a = np.empty(pieces)
    edges_b = np.empty(pieces)
    for q in range(pieces):
        edges_a[q] = lo + (hi - lo) * q / pieces
        edges_b[q] = hi if q == pieces - 1 else lo + (hi - lo) * (q + 1) / pieces
    count = pieces
    for _ in range(60):
        tol = LEAST_POWER_RTOL * upper
        kept_a = np.empty(2 * count)
        kept_b = np.empty(2 * count)
        kept = 0
        lower = math.inf  # the least bound of the intervals kept
        for q in range(count):
            a, b = edges_a[q], edges_b[q]
            bound = level_power_w(ROTARY, rising, rising, rising, a) + level_power_w(
                ROTARY, falling, falling, falling, b
            )
            middle = 0.5 * (a + b)
            upper = min(upper, level_power_w(ROTARY, rotary, rotary, rotary, middle))
            if bound >= upper - tol:
                continue  # no V in [a, b] draws less than upper - tol
            lower = min(lower, bound)
            kept_a[kept], kept_b[kept] = a, middle
            kept_a[kept + 1], kept_b[kept + 1] = middle, b
            kept += 2
        # Every interval dropped, now or before, bounds at least upper - tol of its time, and
        # upper only fell since.
        lower = min(lower, upper - LEAST_POWER_RTOL * upper)
        if kept == 0:
            break
        edges_a, edges_b, count = kept_a, kept_b, kept
    return lower


def least_power_w(power: PowerCurve, airspeed_mps: float, lowest_mps: float = 0.0) -> float:
    """A lower bound (W) of the level-flight power at every airspeed from ``lowest_mps`` to
    ``airspeed_mps`` (m/s): a UAV that flies no slower and no faster never draws less, so
    ``least_power_w`` times a time bound plus ``m g`` times the climb left bounds the energy to go
    from below (the energy objective's heuristic, model.md "The energy objective").

    A table's is exact (its interpolation is least at a row or at an end); the rotary model's is
    within :data:`LEAST_POWER_RTOL` of the least (:func:`_least_rotary_w`).  Both are lowered by
    1e-12 of themselves, more than the rounding of any power the search computes.
    """
    lo, hi = min(lowest_mps, airspeed_mps), airspeed_mps
    if power.table:
        inside = [w for v, w in power.table if lo < v < hi]
        least = min([power.power_w(lo), power.power_w(hi), *inside])
    else:
        assert power.rotary is not None
        least = float(_least_rotary_w(power.rotary.as_array(), float(lo), float(hi)))
    return least * (1.0 - 1e-12)
