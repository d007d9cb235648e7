"""/v1/jobs: follow and cancel the async batches and matrices (docs/fleet.md)."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path, Response

from service.deps import CallerDep, JobsDep, require_api_key
from service.jobs import JobOut
from service.responses import json_response, problems

router = APIRouter(
    prefix="/v1/jobs", tags=["jobs"], dependencies=[Depends(require_api_key)], responses=problems(401)
)

_JOB_ID = Path(min_length=1, max_length=100, description="A job id (`j_` + 24 hex digits).")


@router.get("/{job_id}", response_model=JobOut, responses=problems(404, 503))
async def get_job(jobs: JobsDep, caller: CallerDep, job_id: str = _JOB_ID) -> Response:
    """A job's state and progress; its result once `done` (404 `job_not_found` after its time-to-live)."""
    return json_response(await jobs.get(job_id, caller))


@router.delete("/{job_id}", response_model=JobOut, responses=problems(404, 503))
async def cancel_job(jobs: JobsDep, caller: CallerDep, job_id: str = _JOB_ID) -> Response:
    """Cancel a queued or running job: units already running finish, the rest are skipped.
    A finished job is answered as it is."""
    return json_response(await jobs.cancel(job_id, caller))
