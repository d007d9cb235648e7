"""Wind that varies with height above the ground: a height profile of the wind (model.md "Wind").

A plan's wind samples are the wind at a reference height ``ref_height_m`` above the ground.  At a
height ``h`` above the ground of its column a voxel feels that wind times the profile's scale:

- ``power``: ``(h / h_ref) ** alpha`` (the power law of the wind profile),
- ``log``: ``ln(h / z0) / ln(h_ref / z0)`` (the neutral logarithmic profile over roughness ``z0``).

``h`` is held at or above ``MIN_HEIGHT_M``, so every scale is finite and positive: the wind keeps
its direction and only its speed changes with height.  The scale is a numba function so that the
search kernel, the straight legs and the path metrics compute the very same float for a voxel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numba import njit

from core.errors import InvalidWind

ProfileLaw = Literal["power", "log"]
#: Law codes of :func:`profile_scale` (``LAW_NONE``: the wind is the same at every height).
LAW_NONE = 0
LAW_POWER = 1
LAW_LOG = 2
LAWS = {"power": LAW_POWER, "log": LAW_LOG}

#: Open farmland: the power law's exponent 1/7 and the roughness length 0.03 m of the
#: Davenport-Wieringa roughness classification adopted by the WMO (model.md "Wind").
DEFAULT_ALPHA = 1.0 / 7.0
DEFAULT_Z0_M = 0.03
DEFAULT_REF_HEIGHT_M = 10.0
#: Heights above the ground are held at or above this (m): a voxel centre at or below the ground
#: of its column (a cell beside a cliff) still feels a small, positive wind.
MIN_HEIGHT_M = 1.0
#: Bounds of the parameters (beyond them the profile is no wind profile).
ALPHA_RANGE = (0.0, 1.0)
MAX_Z0_M = 0.5  # below MIN_HEIGHT_M, so that ln(h / z0) > 0 for every h
REF_HEIGHT_RANGE_M = (MIN_HEIGHT_M, 1000.0)


@dataclass(frozen=True)
class HeightProfile:
    """How the wind grows with height above the ground (model.md "Wind").

    ``law`` is ``power`` (exponent ``alpha``) or ``log`` (roughness length ``z0_m``, metres);
    ``ref_height_m`` (m above the ground) is the height the wind samples are given at.
    """

    law: ProfileLaw = "power"
    alpha: float = DEFAULT_ALPHA
    z0_m: float = DEFAULT_Z0_M
    ref_height_m: float = DEFAULT_REF_HEIGHT_M

    def __post_init__(self) -> None:
        if self.law not in LAWS:
            raise InvalidWind(f"profile law must be 'power' or 'log', got {self.law!r}")
        low, high = ALPHA_RANGE
        if not (math.isfinite(self.alpha) and low <= self.alpha <= high):
            raise InvalidWind(f"profile alpha must be within [{low:g}, {high:g}], got {self.alpha!r}")
        if not (math.isfinite(self.z0_m) and 0.0 < self.z0_m <= MAX_Z0_M):
            raise InvalidWind(f"profile z0_m must be within (0, {MAX_Z0_M:g}] m, got {self.z0_m!r}")
        low, high = REF_HEIGHT_RANGE_M
        if not (math.isfinite(self.ref_height_m) and low <= self.ref_height_m <= high):
            raise InvalidWind(
                f"profile ref_height_m must be within [{low:g}, {high:g}] m, got {self.ref_height_m!r}"
            )

    @property
    def code(self) -> tuple[int, float, float]:
        """``(law code, parameter, reference height m)`` for :func:`profile_scale`."""
        parameter = self.alpha if self.law == "power" else self.z0_m
        return LAWS[self.law], float(parameter), float(self.ref_height_m)

    def scale(self, height_m: float) -> float:
        """The wind's scale at ``height_m`` metres above the ground (1 at the reference height)."""
        law, parameter, ref = self.code
        return float(profile_scale(law, parameter, ref, float(height_m)))


#: The profile of a wind that is the same at every height.
NO_PROFILE = (LAW_NONE, 0.0, DEFAULT_REF_HEIGHT_M)


@njit(cache=True)
def profile_scale(law: int, parameter: float, ref_m: float, height_m: float) -> float:
    """The wind's scale (dimensionless) at ``height_m`` metres above the ground, for a profile's
    law code, parameter (``alpha``, or ``z0`` in m) and reference height (m); 1 for ``LAW_NONE``."""
    if law == LAW_NONE:
        return 1.0
    h = max(height_m, MIN_HEIGHT_M)
    if law == LAW_POWER:
        return math.pow(h / ref_m, parameter)
    return math.log(h / parameter) / math.log(ref_m / parameter)


@njit(cache=True)
def voxel_scale(
    law: int, parameter: float, ref_m: float, heights_m: np.ndarray, dz_m: float, i: int, j: int, k: int
) -> float:
    """The scale of voxel ``(i, j, k)``: its centre's altitude ``k*dz_m`` minus the ground height
    ``heights_m[j, i]`` of its column (nodata counts as height 0), through :func:`profile_scale`."""
    ground = heights_m[j, i]
    if ground != ground:  # NaN: a nodata column (all blocked; its scale is never flown)
        ground = 0.0
    return profile_scale(law, parameter, ref_m, k * dz_m - ground)


@njit(cache=True)
def _stored_scales(
    law: int,
    parameter: float,
    ref_m: float,
    heights_m: np.ndarray,
    dz_m: float,
    ny: int,
    base: np.ndarray,
    lo: np.ndarray,
    count: np.ndarray,
    total: int,
) -> np.ndarray:
    out = np.ones(total)
    for c in range(base.shape[0]):
        i = c // ny
        j = c - i * ny
        for level in range(count[c]):
            out[base[c] + level] = voxel_scale(law, parameter, ref_m, heights_m, dz_m, i, j, lo[c] + level)
    return out


def stored_scales(terrain, profile: tuple[int, float, float]) -> np.ndarray:
    """The scale of every stored voxel of ``terrain`` (a :class:`core.terrain.Terrain`), in stored
    order, for a profile's :attr:`HeightProfile.code`."""
    base, lo, count = terrain.stored_columns()
    law, parameter, ref = profile
    return _stored_scales(
        law,
        parameter,
        ref,
        np.ascontiguousarray(terrain.heights_m, dtype=np.float64),
        float(terrain.params.dz_m),
        terrain.shape[1],
        np.asarray(base, dtype=np.int64),
        np.asarray(lo, dtype=np.int64),
        np.asarray(count, dtype=np.int64),
        int(terrain.stored_voxels),
    )


@njit(cache=True)
def path_scales(
    law: int, parameter: float, ref_m: float, heights_m: np.ndarray, dz_m: float, voxels: np.ndarray
) -> np.ndarray:
    """The scale of each voxel of ``voxels`` (``(n, 3)`` indices in the frame of ``heights_m``)."""
    out = np.empty(voxels.shape[0])
    for n in range(voxels.shape[0]):
        out[n] = voxel_scale(law, parameter, ref_m, heights_m, dz_m, voxels[n, 0], voxels[n, 1], voxels[n, 2])
    return out
