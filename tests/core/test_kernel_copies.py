"""The search's compiled copies (core.kernel.search_kernel): one per objective, heuristic, wind mode and
grid kind, each loaded or compiled by its mode's first search in a process."""

from __future__ import annotations

import time

import numpy as np
import pytest

from core import PlanOptions, VoxelParams, WindSeries, kernel, plan, voxelise

WIND = WindSeries.from_samples([(0.0, (1.0, 0.5, 0.0))])


def test_loading_a_copy_is_not_charged_to_the_deadline(monkeypatch: pytest.MonkeyPatch) -> None:
    """A mode's first search in a process loads (a fresh install: compiles) its copy first, and that
    time moves the deadline: a slow load does not end a search that fits its deadline."""
    terrain = voxelise(np.zeros((60, 120)), VoxelParams(z_max_m=40))
    options = PlanOptions(objective="distance", deadline_s=0.5)
    reference = plan(terrain, (0, 0, 3), (119, 30, 3), WIND, options, legs=False)
    assert reference.search.expanded > kernel.CLOCK_EVERY  # the search reads the clock

    made = []
    new_copy = kernel.search_kernel.__wrapped__

    def slow_copy(*mode: object) -> object:  # a new dispatcher, as in a new process
        compiled = new_copy(*mode)
        loads = compiled.compile

        def slow_load(signature: object) -> object:
            time.sleep(1.0)  # a compile, as on a fresh install
            return loads(signature)

        compiled.compile = slow_load
        made.append(compiled)
        return compiled

    monkeypatch.setattr(kernel, "search_kernel", slow_copy)
    again = plan(terrain, (0, 0, 3), (119, 30, 3), WIND, options, legs=False)
    assert made, "the plan did not load a new copy"
    assert again.search.expanded == reference.search.expanded
    assert again.metrics.length_m == reference.metrics.length_m
