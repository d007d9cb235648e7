"""Property-based checks of the app against its own OpenAPI schema, with every check schemathesis
has (no 5xx, responses, status codes, headers and content types as documented, invalid data and
invalid keys refused, ``Allow`` on 405) but one: ``positive_data_acceptance`` expects every
schema-valid request to succeed, and some cannot by rules JSON Schema does not express (a matrix
gives ``points`` or ``sources`` and ``destinations``; a plan without ``terrain_id`` needs a service
with a region; a wind estimate's bins are bounded in number) - they answer a documented 422."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.specs.openapi.checks import positive_data_acceptance
from starlette.testclient import TestClient

from core import VoxelParams
from core.scenarios import hilly_heights
from service.app import create_app
from service.execution.pool import PlannerPool
from service.schemas import PAPER_TERRAIN_ID
from service.settings import Settings
from service.terrains import terrain_id_for

# With a key, so that the checks of authentication have something to check; the tenant `public`
# keeps the open service's terrain ids, which the schema's examples name.
KEY = {"X-API-Key": "schema-key"}
# One pool for the module, started by the fixture: schemathesis runs the app's lifespan once per
# operation, and an app given a pool neither starts nor stops it (no operation meets a pool warming).
POOL = PlannerPool(1, 8)
app = create_app(
    Settings(
        workers=1,
        redis_url=None,
        max_body_bytes=256 * 1024,
        api_keys=["public:schema-key"],
        # No rate limits: the checks send hundreds of requests and wrong keys on purpose, and a 429 is
        # not what they check (tests/service/test_ratelimit.py checks the limits).
        rate_limit="",
        auth_fail_limit="",
    ),
    pool=POOL,
)
schema = schemathesis.openapi.from_asgi("/openapi.json", app)


@pytest.fixture(scope="module")
def running_app():
    """The app with its lifespan running (store and pool), and the paper terrain that the examples use."""
    asyncio.run(POOL.start())
    with TestClient(app) as client:
        r = client.post("/v1/terrains", json={"heights_m": hilly_heights().tolist()}, headers=KEY)
        assert r.status_code in (200, 201) and r.json()["terrain_id"] == PAPER_TERRAIN_ID
        yield client
    asyncio.run(POOL.close())


def test_example_terrain_id_is_the_paper_terrain():
    assert terrain_id_for(np.asarray(hilly_heights()), VoxelParams()) == PAPER_TERRAIN_ID


@schema.parametrize()
@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
def test_api_conforms(case, running_app):
    case.call_and_validate(headers=KEY, excluded_checks=[positive_data_acceptance])
