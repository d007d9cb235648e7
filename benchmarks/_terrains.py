"""The benchmark terrains and the static graph the libraries search.

Each terrain is a seeded hilly height field (:func:`core.scenarios.hilly_heights`)
voxelised at 10 m x 10 m x 10 m.  Start and goal sit near opposite corners at
an altitude where the hills stand in the way of the straight line, so that
the search has to go round or over them (at the 400 terrain's level 45 the
straight line is free: hills reach 400 m, blocked up to 410 m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import core
from core.scenarios import hilly_heights


@dataclass(frozen=True)
class TerrainSpec:
    name: str
    nx: int
    ny: int
    max_height_m: float
    hills: int
    seed: int
    z_max_m: float
    start: tuple[int, int, int]
    goal: tuple[int, int, int]

    def build(self) -> core.VoxelTerrain:
        heights = hilly_heights(self.nx, self.ny, self.max_height_m, hills=self.hills, seed=self.seed)
        terrain = core.voxelise(heights, core.VoxelParams(z_max_m=self.z_max_m))
        for what, index in (("start", self.start), ("goal", self.goal)):
            if not terrain.is_free(index):
                raise SystemExit(f"{self.name}: {what} {index} is not free")
        return terrain

    def at_level(self, k: int) -> TerrainSpec:
        """The same terrain with start and goal moved to level ``k``."""
        return TerrainSpec(
            self.name,
            self.nx,
            self.ny,
            self.max_height_m,
            self.hills,
            self.seed,
            self.z_max_m,
            self.start[:2] + (k,),
            self.goal[:2] + (k,),
        )


# 20x20x21 is the paper's (0-196.5 m under a 200 m ceiling).
TERRAINS = {
    "20x20x21": TerrainSpec("20x20x21", 20, 20, 196.5, 6, 2020, 200.0, (1, 1, 7), (18, 18, 7)),
    "100x100x40": TerrainSpec("100x100x40", 100, 100, 300.0, 15, 3, 390.0, (2, 2, 12), (97, 96, 12)),
    # Two transits on the big terrain.  "open": at level 45 (450 m) the straight
    # line clears the hills, the case the speed targets describe (the
    # straight-line time heuristic expands over half the voxels there; the
    # Zermelo bound a few thousand).  "hills": at level 20 (200 m) half of the
    # straight line is blocked and every search must explore round the hills.
    "400x400x60 open": TerrainSpec(
        "400x400x60 open", 400, 400, 400.0, 40, 7, 590.0, (5, 5, 45), (394, 390, 45)
    ),
    "400x400x60 hills": TerrainSpec(
        "400x400x60 hills", 400, 400, 400.0, 40, 7, 590.0, (5, 5, 20), (394, 390, 20)
    ),
}
BIG = ("400x400x60 open", "400x400x60 hills")
SMALL = ("20x20x21", "100x100x40")

#: The 13 "forward" offsets of the 26-neighbourhood; each undirected edge once.
HALF26 = [
    (di, dj, dk) for di in (-1, 0, 1) for dj in (-1, 0, 1) for dk in (-1, 0, 1) if (di, dj, dk) > (0, 0, 0)
]


def edges26(free: np.ndarray, cell_m: float, dz_m: float):
    """Yield ``(u, v, w)`` arrays, per offset, of the undirected 26-connected
    edges between free voxels: flat indices (C order of ``free``) and the
    Euclidean step length in metres."""
    nx, ny, nz = free.shape
    flat = np.arange(free.size, dtype=np.int64).reshape(free.shape)
    for offset in HALF26:
        pairs = list(zip(offset, (nx, ny, nz), strict=True))
        src = tuple(slice(max(0, -d), n - max(0, d)) for d, n in pairs)
        dst = tuple(slice(max(0, d), n - max(0, -d)) for d, n in pairs)
        di, dj, dk = offset
        both = (free[src] != 0) & (free[dst] != 0)
        length = float(np.sqrt((di * cell_m) ** 2 + (dj * cell_m) ** 2 + (dk * dz_m) ** 2))
        u = flat[src][both]
        yield u, flat[dst][both], length


def path_length_m(voxels: np.ndarray, cell_m: float, dz_m: float) -> float:
    """Track length (m) of an ``(n, 3)`` voxel path."""
    d = np.diff(np.asarray(voxels, dtype=np.float64), axis=0) * np.array([cell_m, cell_m, dz_m])
    return float(np.sqrt((d**2).sum(axis=1)).sum())
