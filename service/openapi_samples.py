"""Real response samples in the OpenAPI document: ``service/openapi_samples.json``, made once by a real
service (``python -m service.make_openapi_samples``), shown as the success responses' examples.

tests/service/test_openapi_samples.py validates each against its schema and checks that the file is
what the generator makes now (plan ids and timings aside).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from fastapi import FastAPI

from service.responses import problem_content

SAMPLES_FILE = Path(__file__).resolve().parent / "openapi_samples.json"


def load() -> dict[str, dict[str, Any]]:
    """The stored samples."""
    samples: dict[str, dict[str, Any]] = json.loads(SAMPLES_FILE.read_text())
    return samples


def install(app: FastAPI) -> None:
    """Make ``/openapi.json`` carry the stored samples as the success responses' examples, and give
    every 422 that FastAPI adds by itself (path and query checks) the service's problem+json."""
    original = app.openapi

    def openapi() -> dict[str, Any]:
        spec = original()
        for operation, sample in load().items():
            method, path = operation.split(" ", 1)
            op = spec["paths"].get(path, {}).get(method.lower())
            if op is None:
                continue
            content = op["responses"].get(str(sample["status"]), {}).get("content", {})
            if "application/json" in content:
                content["application/json"]["example"] = sample["body"]
        for path in spec["paths"].values():
            for op in path.values():
                invalid = op.get("responses", {}).get("422")
                if invalid is not None and "HTTPValidationError" in json.dumps(invalid):
                    invalid["content"] = problem_content(422)
                    invalid["description"] = "`invalid_request`: a path or query parameter is malformed"
        schemas = spec.get("components", {}).get("schemas", {})
        if "HTTPValidationError" not in json.dumps(spec["paths"]):
            schemas.pop("HTTPValidationError", None)
            schemas.pop("ValidationError", None)
        return spec

    app.openapi = openapi  # type: ignore[method-assign]
