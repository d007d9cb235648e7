"""Typed tasks: what a planner process or a job worker is asked to run.

A task is built once, in the API, from the validated request with the
server's caps applied (:func:`plan_task`), and travels as it is: pickled to
the pool's processes, or as JSON to the job store for ``downwind-worker``
(:data:`UNIT`).  Plan ids are fixed when a task is made, so running a unit
twice gives the same result: a redelivered unit is harmless.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter

from service.schemas import PlanRequest, PointIn, SearchFields


class _Task(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid", frozen=True)


class PlanTask(_Task):
    """One plan: the request with the server's caps, and the plan id its body will carry."""

    plan_id: str
    request: PlanRequest


class BatchItemUnit(_Task):
    """A batch item.  ``task`` is None for an item that failed validation: ``problem`` (its
    problem object) is then its result."""

    type: Literal["plan"] = "plan"
    index: int
    item_id: str
    detail: Literal["full", "summary"]
    task: PlanTask | None = None
    problem: dict[str, Any] | None = None


class MatrixRowUnit(_Task):
    """A matrix row: one source, every destination, and the search fields (with the caps)."""

    type: Literal["matrix_row"] = "matrix_row"
    row: int
    source: PointIn
    destinations: list[PointIn]
    search: SearchFields
    method: Literal["auto", "pairwise"]
    accuracy: Literal["exact", "bounded"] = "exact"
    path: Literal["waypoints", "legs"] = "waypoints"


#: A unit of a batch or matrix job.
Unit = Annotated[BatchItemUnit | MatrixRowUnit, Field(discriminator="type")]
#: Units to and from JSON (the job store keeps them as JSON for the job workers).
UNIT: TypeAdapter[BatchItemUnit | MatrixRowUnit] = TypeAdapter(Unit)


def unit_weight(unit: BatchItemUnit | MatrixRowUnit) -> int:
    """How much of a job's progress a unit is: 1 per batch item, one per pair of a matrix row."""
    return len(unit.destinations) if isinstance(unit, MatrixRowUnit) else 1
