"""The compiled search's first call in a process: it loads (a fresh install: compiles) the kernel first."""

from __future__ import annotations

import time

import numpy as np
import pytest
from numba import njit

from core import PlanOptions, VoxelParams, WindSeries, kernel, plan, voxelise

WIND = WindSeries.from_samples([(0.0, (1.0, 0.5, 0.0))])


def test_loading_the_kernel_is_not_charged_to_the_deadline(monkeypatch: pytest.MonkeyPatch) -> None:
    """The time the first search in a process spends loading or compiling the kernel moves its
    deadline: a slow load does not end a search that fits its deadline."""
    terrain = voxelise(np.zeros((60, 120)), VoxelParams(z_max_m=40))
    options = PlanOptions(objective="distance", deadline_s=0.5)
    reference = plan(terrain, (0, 0, 3), (119, 30, 3), WIND, options, legs=False)
    assert reference.search.expanded > kernel.CLOCK_EVERY  # the search reads the clock

    fresh = njit(cache=True)(kernel.search.py_func)  # no signature loaded, as in a new process
    loads = fresh.compile

    def slow_load(signature: object) -> object:
        time.sleep(1.0)  # a compile, as on a fresh install
        return loads(signature)

    fresh.compile = slow_load
    monkeypatch.setattr(kernel, "search", fresh)
    again = plan(terrain, (0, 0, 3), (119, 30, 3), WIND, options, legs=False)
    assert fresh.signatures, "the plan did not run the fresh kernel"
    assert again.search.expanded == reference.search.expanded
    assert again.metrics.length_m == reference.metrics.length_m
