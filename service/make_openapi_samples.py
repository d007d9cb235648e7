"""Write ``service/openapi_samples.json``: real responses of a fresh in-process service.

``python -m service.make_openapi_samples`` starts the app (memory store, one worker), uploads the
paper's 21 x 21 terrain, plans the paper's variable-wind transit with the classic comparison,
estimates a wind from two telemetry samples, and stores each response body under its operation
(``"POST /v1/plans"``) with its status. :mod:`service.openapi_samples` puts them in /openapi.json.
"""

from __future__ import annotations

import argparse
import asyncio
import json
from typing import Any

import httpx

from core.scenarios import hilly_heights
from service.app import create_app
from service.openapi_samples import SAMPLES_FILE
from service.schemas import PAPER_VARIABLE, WIND_ESTIMATE_EXAMPLE
from service.settings import Settings


async def _collect() -> dict[str, dict[str, Any]]:
    app = create_app(Settings(workers=1, redis_url=None))
    samples: dict[str, dict[str, Any]] = {}

    def keep(operation: str, response: httpx.Response) -> Any:
        if response.status_code >= 400:
            raise RuntimeError(f"{operation}: {response.status_code} {response.text}")
        body = response.json()
        samples[operation] = {"status": response.status_code, "body": body}
        return body

    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://downwind", timeout=120) as c:
            terrain = keep(
                "POST /v1/terrains",
                await c.post("/v1/terrains", json={"heights_m": hilly_heights().tolist()}),
            )
            terrain_id = terrain["terrain_id"]
            keep("GET /v1/terrains/{terrain_id}", await c.get(f"/v1/terrains/{terrain_id}"))
            plan = keep("POST /v1/plans", await c.post("/v1/plans", json={**PAPER_VARIABLE}))
            keep("GET /v1/plans/{plan_id}", await c.get(f"/v1/plans/{plan['plan_id']}"))
            keep("POST /v1/wind/estimate", await c.post("/v1/wind/estimate", json=WIND_ESTIMATE_EXAMPLE))
            keep("GET /healthz", await c.get("/healthz"))
    return samples


def generate() -> dict[str, dict[str, Any]]:
    """Run the sampled requests against a fresh in-process service; ``{operation: {status, body}}``."""
    return asyncio.run(_collect())


def main(argv: list[str] | None = None) -> None:
    """Write :data:`service.openapi_samples.SAMPLES_FILE` (``--help``: say so, and write nothing)."""
    parser = argparse.ArgumentParser(prog="python -m service.make_openapi_samples", description=__doc__)
    parser.parse_args(argv)
    samples = generate()
    SAMPLES_FILE.write_text(json.dumps(samples, indent=1, ensure_ascii=False) + "\n")
    print(f"wrote {SAMPLES_FILE} ({', '.join(samples)})")


if __name__ == "__main__":
    main()
