"""Downwind's planning core: voxel terrain, wind and the wind-aware A* of
Sun et al. 2020, as a pure library (numpy and numba, no web, no storage)."""

from core.errors import (
    GoalBlocked,
    InvalidRequest,
    InvalidTerrain,
    InvalidWind,
    NoPath,
    OutOfBounds,
    PlanningError,
    SearchLimit,
    StartBlocked,
)
from core.planner import (
    Aircraft,
    ClassicComparison,
    PathMetrics,
    Plan,
    PlanOptions,
    SearchStats,
    Waypoint,
    path_metrics,
    plan,
    savings_pct,
    turning_points,
)
from core.terrain import BandedTerrain, Terrain, VoxelParams, VoxelTerrain, voxelise, voxelise_banded
from core.wind import (
    WindSeries,
    direction_cosine_matrix,
    estimate_wind_ned,
    mean_wind_series,
    ned_to_planning,
)
from core.windfield import HeightProfile

__all__ = [
    "Aircraft",
    "ClassicComparison",
    "GoalBlocked",
    "HeightProfile",
    "InvalidRequest",
    "InvalidTerrain",
    "InvalidWind",
    "NoPath",
    "OutOfBounds",
    "PathMetrics",
    "Plan",
    "PlanOptions",
    "PlanningError",
    "SearchLimit",
    "SearchStats",
    "StartBlocked",
    "BandedTerrain",
    "Terrain",
    "VoxelParams",
    "VoxelTerrain",
    "Waypoint",
    "direction_cosine_matrix",
    "estimate_wind_ned",
    "mean_wind_series",
    "ned_to_planning",
    "path_metrics",
    "plan",
    "savings_pct",
    "turning_points",
    "voxelise",
    "voxelise_banded",
    "WindSeries",
]
