"""Service configuration: every setting is a ``DOWNWIND_*`` environment variable."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Literal

import limits
from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict


def _split_csv(value: object) -> object:
    if isinstance(value, str):
        return [part.strip() for part in value.split(",") if part.strip()]
    return value


class Settings(BaseSettings):
    """All service settings.  Sizes in bytes, times in seconds.

    Built by :func:`service.app.create_app` (never at import), so importing the
    service needs no environment variable.
    """

    model_config = SettingsConfigDict(env_prefix="DOWNWIND_", extra="ignore")

    host: str = Field("127.0.0.1", description="Address that `python -m service` binds.")
    port: int = Field(8000, ge=0, le=65535, description="Port that `python -m service` binds.")
    workers: int = Field(
        default_factory=lambda: os.cpu_count() or 1,
        ge=1,
        description="Planner worker processes (default: the core count).",
    )
    redis_url: str | None = Field(None, description="Redis URL; unset means the in-process store.")
    redis_timeout_s: float = Field(0.5, gt=0, description="Redis connect and socket timeout.")
    store_retry_s: float = Field(1.0, ge=0, description="After a Redis failure, how long to skip Redis.")
    store_resync_s: float = Field(
        1.0,
        gt=0,
        description="How often a process gives the store what it lacks: plans and terrains made while it "
        "was down, and everything held here when it came back empty.",
    )
    api_keys: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description="Comma-separated `tenant:key` pairs (a key alone belongs to the tenant `default`); "
        "a tenant sees only its own terrains, plans and jobs. Empty (and no key file) means no "
        "authentication.",
    )
    api_keys_file: Path | None = Field(
        None,
        description="A file of `tenant:key` lines (`#` comments), read at start-up, as DOWNWIND_API_KEYS.",
    )
    admin_keys: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="Comma-separated keys that see and delete every tenant's resources."
    )
    rate_limit: str = Field(
        "600/minute",
        description="Requests per API key (per client address when no keys are set) to `/v1`, in the "
        "`limits` notation (`600/minute`, `10/second;1000/hour`); over it `429 rate_limited`. Shared by "
        "every replica through `DOWNWIND_REDIS_URL`. Empty: no limit.",
    )
    auth_fail_limit: str = Field(
        "20/minute",
        description="Requests with a missing or wrong API key per client address, same notation; over "
        "it every request from the address that needs a key answers `429 rate_limited`. Empty: no limit.",
    )
    forwarded_allow_ips: str = Field(
        "127.0.0.1",
        description="Comma-separated addresses (or `*`) of proxies whose `X-Forwarded-For` names the "
        "client, whose address the rate limits count: the gateway's, behind one.",
    )
    metrics_key: str | None = Field(
        None,
        description="The key `GET /metrics` needs (`Authorization: Bearer` or `X-API-Key`); unset: one "
        "of `DOWNWIND_API_KEYS`, or none when those are empty.",
    )
    body_timeout_s: float = Field(
        30.0,
        gt=0,
        description="Longest wait for the next part of a request body; then `408 request_timeout`.",
    )
    body_deadline_s: float = Field(
        300.0, gt=0, description="Longest time to receive a whole request body; then `408 request_timeout`."
    )
    header_timeout_s: float = Field(
        10.0,
        ge=0,
        description="Longest time for a request's headers to arrive (on a kept-alive connection from the "
        "request's first byte); then the connection is closed. 0: no limit.",
    )
    keep_alive_s: int = Field(5, ge=1, description="How long an idle keep-alive connection is kept open.")
    cors_origins: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="Comma-separated allowed CORS origins; empty means CORS closed."
    )
    max_body_bytes: int = Field(16 * 1024 * 1024, gt=0, description="Largest request body.")
    max_upload_bytes: int = Field(
        64 * 1024 * 1024,
        gt=0,
        description="Largest DEM file (GeoTIFF or ESRI ASCII) in a multipart terrain upload, bytes.",
    )
    max_terrain_cells: int = Field(1_000_000, gt=0, description="Largest height field (nx * ny cells).")
    max_terrain_voxels: int = Field(20_000_000, gt=0, description="Largest voxel grid (nx * ny * nz).")
    max_wind_samples: int = Field(1000, gt=0, description="Most samples in a plan's wind series.")
    max_wind_field_values: int = Field(
        2_000_000,
        gt=0,
        description="Most values (times x levels x grid points x 3) in an uploaded wind field.",
    )
    max_telemetry_samples: int = Field(100_000, gt=0, description="Most samples in a wind estimate.")
    plan_ttl_s: int = Field(24 * 3600, gt=0, description="How long a finished plan can be fetched again.")
    terrain_ttl_s: int | None = Field(
        None, gt=0, description="Terrain time-to-live in the store; unset = none."
    )
    local_terrains: int = Field(8, ge=1, description="Terrains this process keeps in memory (LRU).")
    local_plans: int = Field(1000, ge=0, description="Plans this process keeps in memory (LRU).")
    worker_terrain_bytes: int = Field(
        2 * 1024**3,
        ge=0,
        description="Memory each worker process (a planner process or a job worker) keeps for the "
        "uploaded terrains it planned on, bytes: their heights and voxels plus the search state the "
        "kernel keeps per voxel (LRU; a deleted terrain's memory is given back at the worker's next task).",
    )
    default_deadline_s: float = Field(10.0, gt=0, description="Search deadline when a request gives none.")
    max_deadline_s: float = Field(30.0, gt=0, description="Largest search deadline a request may ask.")
    max_expansions: int = Field(50_000_000, gt=0, description="Largest expansion budget of a search.")
    queue_size: int = Field(64, ge=0, description="Plans that may wait for a worker before 503 overloaded.")
    retry_after_s: int = Field(1, ge=1, description="Retry-After of a 503 overloaded.")
    log_level: str = Field("info", description="Log level of the service's loggers.")
    batch_max_items: int = Field(500, gt=0, description="Most items in a synchronous `POST /v1/plans/batch`.")
    matrix_max_pairs: int = Field(
        2500,
        gt=0,
        description="Most source x destination pairs in a synchronous `POST /v1/matrix` (times the "
        "airspeeds, with several).",
    )
    job_max_items: int = Field(10_000, gt=0, description="Most items in an async batch job.")
    job_max_pairs: int = Field(
        40_000, gt=0, description="Most pairs in an async matrix job (times the airspeeds, with several)."
    )
    broker_url: str | None = Field(
        None,
        description="Redis URL of the job broker (dramatiq); unset means async jobs run on the in-process "
        "pool. Set, it needs `DOWNWIND_REDIS_URL` too, and `downwind-worker` processes run the jobs.",
    )
    job_ttl_s: int = Field(24 * 3600, gt=0, description="How long a finished job and its result stay.")
    job_max_age_s: int = Field(
        7 * 24 * 3600, gt=0, description="How long an unfinished job is kept at most (a safety TTL)."
    )
    job_heartbeat_timeout_s: float = Field(
        30.0,
        gt=0,
        description="Silence after which a `downwind-worker` process counts as dead and its items go "
        "to another worker.",
    )

    dem: str | None = Field(
        None,
        description="The region's DEM: a GeoTIFF (tiled or Cloud-Optimized), a GDAL VRT, an ESRI ASCII grid "
        "or a folder of GeoTIFF/ASC tiles. Set, plans without a `terrain_id` are planned on it "
        "(`GET /v1/region`); it is read by windows only.",
    )
    dem_crs: str | None = Field(
        None,
        description="CRS of a region DEM that has none (EPSG code, WKT or PROJ string), e.g. `EPSG:4326`.",
    )
    dem_cell_m: float | None = Field(
        None, gt=0, description="Cell size of the region's planning grid, metres; default the DEM's own."
    )
    region_dz_m: float = Field(10.0, gt=0, description="Height of a region voxel, metres.")
    region_clearance_m: float = Field(10.0, ge=0, description="Clearance above the region's terrain, metres.")
    region_side_rule: Literal["paper", "max8"] = Field(
        "paper", description="Side rule of the region's voxels."
    )
    region_max_agl_m: float = Field(
        120.0, gt=0, description="Ceiling above ground of the region's voxels, metres (a common legal limit)."
    )
    tile_cells: int = Field(
        128, ge=8, le=4096, description="Cells per side of a region tile (voxelised and cached as one)."
    )
    worker_tile_bytes: int = Field(
        256 * 1024 * 1024,
        ge=0,
        description="Memory each worker process keeps for region tiles (LRU), bytes.",
    )
    worker_corridor_bytes: int = Field(
        256 * 1024 * 1024,
        ge=0,
        description="Memory each worker process keeps for assembled region corridors and their search "
        "state (LRU), bytes: a transit planned again through the same tiles skips assembling them.",
    )
    max_corridor_voxels: int = Field(
        60_000_000,
        gt=0,
        description="Most free-band voxels a region plan's corridor may hold (about 32 bytes each while "
        "it is searched).",
    )

    @classmethod
    def markdown_table(cls) -> str:
        """The README's settings table (``python -c "from service.settings import Settings;
        print(Settings.markdown_table())"``), so the table and the code cannot drift apart."""
        rows = ["| variable | default | meaning |", "|---|---|---|"]
        for name, info in cls.model_fields.items():
            if info.default_factory is not None:
                default = "the core count" if name == "workers" else "empty"
            elif info.default is None:
                default = "unset"
            else:
                default = f"`{info.default}`"
            rows.append(f"| `DOWNWIND_{name.upper()}` | {default} | {info.description} |")
        return "\n".join(rows)

    @field_validator("rate_limit", "auth_fail_limit")
    @classmethod
    def _limit(cls, value: str) -> str:
        try:
            limits.parse_many(value) if value.strip() else None
        except ValueError as exc:
            raise ValueError(f"not a rate limit in the `limits` notation (600/minute): {value!r}") from exc
        return value.strip()

    @field_validator("api_keys", "admin_keys", "cors_origins", mode="before")
    @classmethod
    def _csv(cls, value: object) -> object:
        return _split_csv(value)
