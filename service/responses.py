"""OpenAPI descriptions of the problem responses each route can give."""

from __future__ import annotations

import json
from typing import Any

from fastapi import Response

from service.errors import CODES, example_problem
from service.schemas import Problem


def _description(status: int) -> str:
    """The problem codes of one status, from the one table (:data:`service.errors.CODES`)."""
    return "; ".join(f"`{code}`: {c.meaning}" for code, c in CODES.items() if c.status == status)


def problem_examples(status: int) -> dict[str, dict[str, Any]]:
    """One OpenAPI example per problem code of ``status``, each the body the service sends."""
    return {
        code: {"summary": f"{code}: {c.title}", "value": example_problem(code)}
        for code, c in CODES.items()
        if c.status == status
    }


def problem_content(status: int) -> dict[str, Any]:
    """The ``content`` of a problem response of ``status``: the schema and an example per code."""
    ref = {"$ref": "#/components/schemas/Problem"}
    return {"application/problem+json": {"schema": ref, "examples": problem_examples(status)}}


def problems(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """``responses=`` entries for these statuses, as ``application/problem+json``."""
    return {
        s: {"model": Problem, "description": _description(s), "content": problem_content(s)} for s in statuses
    }


def json_response(
    body: dict[str, Any], status_code: int = 200, headers: dict[str, str] | None = None
) -> Response:
    """``body`` as compact JSON (no NaN), without a second validation by the response model."""
    data = json.dumps(body, separators=(",", ":"), allow_nan=False).encode()
    return Response(data, status_code=status_code, media_type="application/json", headers=headers)
