"""The core's tests see the lattice time bound's start row on every search, however short: their
grids are a few voxels wide, below the length from which a plan takes it (model.md "From the
start").  Module by module, so that it ends with the core's tests and no later one sees it."""

from __future__ import annotations

from collections.abc import Iterator

import pytest


@pytest.fixture(autouse=True, scope="module")
def start_row_on_every_search() -> Iterator[None]:
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr("core.planner.START_DUAL_MIN_STEPS", 0)
        yield
