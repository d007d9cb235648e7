"""/openapi.json: both bodies of POST /v1/terrains, a real example per problem code, real response samples
(each valid against its own schema), and the package's version."""

from __future__ import annotations

import json
from importlib.metadata import version
from typing import Any

import jsonschema
import pytest

from service import openapi_samples
from service.errors import CODES

#: Fields of a sample that differ from one run to the next.
VOLATILE = {"plan_id", "elapsed_ms", "legs_ms"}  # ids and timings


@pytest.fixture
async def spec(make_app) -> dict[str, Any]:
    app = await make_app("memory")
    return (await app.client.get("/openapi.json")).json()


def validator(spec: dict[str, Any], schema: dict[str, Any]) -> jsonschema.Draft202012Validator:
    """A validator for ``schema`` whose ``#/components/...`` references resolve in ``spec``."""
    return jsonschema.Draft202012Validator({**schema, "components": spec["components"]})


def operations(spec: dict[str, Any]):
    for path, item in spec["paths"].items():
        for method, op in item.items():
            yield f"{method.upper()} {path}", op


def test_terrain_upload_is_a_second_media_type(spec):
    body = spec["paths"]["/v1/terrains"]["post"]["requestBody"]["content"]
    assert body["application/json"]["schema"] == {"$ref": "#/components/schemas/TerrainCreate"}
    assert body["multipart/form-data"]["schema"] == {"$ref": "#/components/schemas/TerrainUpload"}
    upload = spec["components"]["schemas"]["TerrainUpload"]
    assert upload["required"] == ["file"] and upload["properties"]["file"]["format"] == "binary"


def test_one_example_per_problem_code_of_each_status(spec):
    seen = 0
    for name, op in operations(spec):
        for status, response in op["responses"].items():
            content = response.get("content", {}).get("application/problem+json")
            if content is None:
                continue
            examples = content["examples"]
            assert set(examples) == {c for c, p in CODES.items() if p.status == int(status)}, (name, status)
            check = validator(spec, content["schema"])
            for code, example in examples.items():
                value = example["value"]
                check.validate(value)
                assert value["code"] == code and value["status"] == int(status), (name, code)
                assert value["type"].endswith(code.replace("_", "-"))
                seen += 1
    assert seen > 50
    assert "HTTPValidationError" not in json.dumps(spec), "every 422 is the service's problem+json"


def test_response_samples_validate_against_their_schemas(spec):
    samples = openapi_samples.load()
    assert {"POST /v1/plans", "GET /v1/plans/{plan_id}", "POST /v1/terrains"} <= set(samples)
    for name, sample in samples.items():
        method, path = name.split(" ", 1)
        content = spec["paths"][path][method.lower()]["responses"][str(sample["status"])]["content"]
        media = content["application/json"]
        assert media["example"] == sample["body"], name
        validator(spec, media["schema"]).validate(sample["body"])
    plan = samples["POST /v1/plans"]["body"]
    assert plan["classic"] is not None and len(plan["waypoints"]) > 2  # a real plan, not placeholders


def _stable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _stable(v) for k, v in value.items() if k not in VOLATILE}
    if isinstance(value, list):
        return [_stable(v) for v in value]
    return value


@pytest.mark.slow
def test_stored_samples_are_what_the_service_answers_now():
    from service.make_openapi_samples import generate

    fresh = generate()
    assert _stable(fresh) == _stable(openapi_samples.load()), (
        "regenerate service/openapi_samples.json: python -m service.make_openapi_samples"
    )


def test_one_version_everywhere(spec):
    assert spec["info"]["version"] == version("downwind")
