"""/v1/plans/batch and /v1/matrix: many transits in one call (docs/fleet.md)."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from service.deps import require_api_key
from service.responses import problems

router = APIRouter(tags=["fleet"], dependencies=[Depends(require_api_key)], responses=problems(401))
