"""/v1/wind: wind from telemetry (paper Eqs. 3-4)."""

from __future__ import annotations

import asyncio

import numpy as np
from fastapi import APIRouter, Depends, Response

from core import estimate_wind_ned, mean_wind_series, ned_to_planning
from service import formatter
from service.deps import SettingsDep, require_api_key
from service.errors import too_large
from service.responses import json_response, problems
from service.schemas import WindEstimateOut, WindEstimateRequest

router = APIRouter(
    prefix="/v1/wind", tags=["wind"], dependencies=[Depends(require_api_key)], responses=problems(401)
)


def estimate(body: WindEstimateRequest) -> Response:
    """Per-sample wind in NED and the planning frame, and the binned mean series if asked (m/s), as
    the response itself: built and serialised here, in a thread, without the response model's second
    validation of up to 100,000 samples (the formatter's output is the model's shape)."""
    t = np.array([s.t_s for s in body.samples])
    gps = np.array([s.gps_velocity_ned_mps for s in body.samples])
    air = np.array([s.body_velocity_mps for s in body.samples])
    att = np.array([s.attitude_rad for s in body.samples])
    ned = estimate_wind_ned(gps, air, att)
    planning = ned_to_planning(ned)
    series = mean_wind_series(t, planning, body.bin_s) if body.bin_s is not None else None
    return json_response(formatter.wind_estimate(t, ned, planning, series))


@router.post("/estimate", response_model=WindEstimateOut, responses=problems(400, 413, 422))
async def estimate_wind(body: WindEstimateRequest, settings: SettingsDep) -> Response:
    """Estimate the wind from GPS and air-relative velocities and attitude."""
    if len(body.samples) > settings.max_telemetry_samples:
        raise too_large(
            "this estimate has",
            len(body.samples),
            "telemetry samples",
            settings.max_telemetry_samples,
            "DOWNWIND_MAX_TELEMETRY_SAMPLES",
        )
    return await asyncio.to_thread(estimate, body)
