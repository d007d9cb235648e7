"""The planner's own exceptions.

Every failure that a caller can cause or must handle is one of these, so that
the service can map each class to one stable problem code (see api.md).  A bug
stays an ordinary exception and is never disguised as one of these.
"""

from __future__ import annotations


class PlanningError(Exception):
    """Base of all planning errors.  ``code`` is the stable machine name."""

    code = "planning_error"

    def __init__(self, message: str, **figures: object) -> None:
        super().__init__(message)
        self.message = message
        #: Numbers that explain the failure (a limit, a count, an index).
        self.figures = figures

    def __reduce__(self):
        # Subclasses take extra positional arguments (NoPath's reason, ...), so
        # the default Exception pickling, which replays ``args``, cannot rebuild
        # them; a worker process must be able to send one back.
        return _restore, (type(self), self.args, self.__dict__)


def _restore(cls: type[PlanningError], args: tuple, state: dict) -> PlanningError:
    error = cls.__new__(cls)
    Exception.__init__(error, *args)
    error.__dict__.update(state)
    return error


class InvalidTerrain(PlanningError):
    """The height field or the voxelisation parameters cannot make a terrain."""

    code = "invalid_terrain"


class InvalidWind(PlanningError):
    """The wind series or the telemetry is malformed."""

    code = "invalid_wind"


class InvalidWindField(InvalidWind):
    """A gridded wind field that does not read, or whose arrays do not fit its axes."""

    code = "invalid_wind_field"


class InvalidRequest(PlanningError):
    """Options that contradict each other or are out of their range."""

    code = "invalid_request"


class OutOfBounds(PlanningError):
    """A start or goal lies outside the voxel grid."""

    code = "out_of_bounds"


class StartBlocked(PlanningError):
    """The start voxel is inside the terrain or its clearance."""

    code = "start_blocked"


class GoalBlocked(PlanningError):
    """The goal voxel is inside the terrain or its clearance."""

    code = "goal_blocked"


class NoPath(PlanningError):
    """No feasible path joins start and goal.

    ``reason`` is ``"wind"`` when some steps were ruled out because the wind is
    stronger than the aircraft can fly against, and ``"terrain"`` when the free
    voxels alone do not connect the two points.
    """

    code = "no_path"

    def __init__(self, message: str, reason: str, **figures: object) -> None:
        super().__init__(message, reason=reason, **figures)
        self.reason = reason


class SearchLimit(PlanningError):
    """The search used up its budget of expansions or wall-clock time.

    ``limit`` is ``"expansions"`` or ``"deadline"``; the figures carry the budget
    and what had been used when the search stopped.
    """

    code = "search_limit"

    def __init__(self, message: str, limit: str, **figures: object) -> None:
        super().__init__(message, limit=limit, **figures)
        self.limit = limit
