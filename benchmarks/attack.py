"""The service under hostile input: a scripted corpus of bad requests and corrupt store values against a
real ``python -m service`` (a Redis store, API keys on, rate limits off so that every input reaches
the code it aims at, a body timeout of 5 s), and a second one on a job broker for the corrupt job
records, with a table per category of what came back.  Not a test: it prints a table
(tests/service/test_attack.py runs a slice of the same corpus and asserts it).

    PYTHONPATH=. taskset -c 0 python -m benchmarks.attack [--every N] [--only CATEGORY]

Columns: *inputs* sent; *2xx*, *4xx*, *5xx* the statuses they got (the worst of a request and, for
an async job, of its polls until it ends); *hangs*: no answer within 30 s; *dropped*: the connection
closed without an answer; *crashes*: the service process died (it is then started again);
*problem+json*: of the 4xx, those that are ``application/problem+json`` with a code of
docs/api.md's table and that code's status.  The findings (every 5xx, hang, drop, crash, a 4xx that is
no problem, and what a category's own check refuses) are listed below the table.

Targets: no 5xx, no hang, no crash, every 4xx a problem with a stable code.
"""

from __future__ import annotations

import argparse
import copy
import io
import json
import math
import os
import socket
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import httpx
import numpy as np

from benchmarks._processes import free_port, start_service
from core.scenarios import hilly_heights
from service import codec, keys
from service.errors import CODES

API_KEY = "attack-key"
HEADERS = {"X-API-Key": API_KEY}
#: How long an answer may take before it counts as a hang, s.
HANG_S = 30.0
FINISHED = ("done", "failed", "cancelled")

#: Large finite floats (and the smallest subnormals): JSON numbers that parse, and that overflow what
#: is computed from them.
HUGE = [1e306, 1e308, -1e308, 1.7976931348623157e308, 5e-324, -5e-324]
#: JSON's non-standard literals, which Python's json module reads as floats unless refused.
NON_FINITE = ["NaN", "Infinity", "-Infinity", "-NaN", "1e999", "-1e999"]


@dataclass
class Attack:
    """One hostile request: either ``body`` (bytes) with ``content_type`` through httpx, or ``raw`` bytes
    written to a socket as the whole request.  ``check`` returns a finding about an answer, or None."""

    category: str
    name: str
    method: str = "POST"
    path: str = "/v1/plans"
    body: bytes | None = None
    content_type: str | None = "application/json"
    headers: dict[str, str] = field(default_factory=dict)
    with_key: bool = True
    raw: bytes | None = None
    follow_job: bool = False
    check: Callable[[httpx.Response], str | None] | None = None
    before: Callable[[Context], None] | None = None


@dataclass
class Context:
    """What the corpus refers to: the running service, its Redis and the ids it made at the start."""

    url: str
    redis_url: str
    terrain_id: str
    plan_id: str
    job_id: str
    broker_url: str | None = None  # a second service's, whose jobs are in Redis
    broker_job_id: str = ""
    broker_job_record: dict = field(default_factory=dict)  # its record as the service wrote it


@dataclass
class Outcome:
    status: int | None  # None: no answer
    hang: bool = False
    dropped: bool = False
    crash: bool = False
    problem_ok: bool = True
    finding: str | None = None


# ---------------------------------------------------------------------------------------------------
# Bodies the corpus starts from and breaks.


def plan_body(tid: str) -> dict:
    return {
        "terrain_id": tid,
        "start": {"index": [0, 5, 6]},
        "goal": {"index": [20, 17, 17]},
        "wind": {"samples": [{"t_s": 0, "vector_mps": [1, 1, 1]}]},
    }


def matrix_body(tid: str) -> dict:
    return {
        "terrain_id": tid,
        "points": [{"index": [0, 5, 6]}, {"index": [20, 17, 17]}, {"index": [10, 10, 12]}],
        "wind": {"samples": [{"t_s": 0, "vector_mps": [1, 1, 1]}]},
    }


def batch_body(tid: str) -> dict:
    item = {"id": "a", "start": {"index": [0, 5, 6]}, "goal": {"index": [20, 17, 17]}}
    return {
        "terrain_id": tid,
        "defaults": {"wind": {"samples": [{"t_s": 0, "vector_mps": [1, 1, 1]}]}},
        "items": [item, {**item, "id": "b", "goal": {"index": [20, 10, 17]}}],
        "detail": "summary",
    }


ROTOR = {
    "blade_profile_w": 80.0,
    "induced_w": 90.0,
    "tip_speed_mps": 120.0,
    "induced_velocity_mps": 4.0,
    "fuselage_drag_ratio": 0.6,
    "rotor_solidity": 0.05,
    "rotor_area_m2": 0.5,
}

#: Every numeric field a plan's options carry, as a path from the options' root and the options that
#: must be there for the path to exist (merged in first).
NUMERIC_FIELDS: list[tuple[tuple[Any, ...], dict]] = [
    *[(("aircraft", name), {}) for name in ("r1_j_per_m", "r2_j_per_m", "power_w", "mass_kg")],
    *[(("aircraft", name), {}) for name in ("max_climb_mps", "max_descent_mps", "battery_wh", "reserve_pct")],
    (("aircraft", "airspeed_mps"), {}),
    (("aircraft", "airspeed_mps", 1), {"aircraft": {"airspeed_mps": [5.0, 7.0]}}),
    *[
        (
            ("aircraft", "airspeed_mps", name),
            {"aircraft": {"airspeed_mps": {"min_mps": 4, "max_mps": 8, "step_mps": 2}}},
        )
        for name in ("min_mps", "max_mps", "step_mps")
    ],
    *[(("aircraft", "rotor", name), {"aircraft": {"mass_kg": 2.0, "rotor": ROTOR}}) for name in ROTOR],
    (("aircraft", "rotor", "air_density_kg_m3"), {"aircraft": {"mass_kg": 2.0, "rotor": ROTOR}}),
    *[
        (
            ("aircraft", "power_curve", row, col),
            {"aircraft": {"power_curve": [[2.0, 300.0], [6.0, 250.0], [10.0, 330.0]]}},
        )
        for row, col in ((0, 0), (1, 1), (2, 1))
    ],
    (("deadline_s",), {}),
    (("max_expansions",), {}),
    (("weights", "lambda1"), {"objective": "weighted", "weights": {"lambda1": 0.5, "lambda2": 0.5}}),
    (("weights", "lambda2"), {"objective": "weighted", "weights": {"lambda1": 0.5, "lambda2": 0.5}}),
    (("wind", "samples", 0, "t_s"), {}),
    (("wind", "samples", 0, "vector_mps", 0), {}),
    (("wind", "samples", 0, "vector_mps", 2), {}),
    (
        ("wind", "samples", 0, "speed_mps"),
        {"wind": {"samples": [{"t_s": 0, "speed_mps": 3, "from_deg": 90}]}},
    ),
    (("wind", "samples", 0, "from_deg"), {"wind": {"samples": [{"t_s": 0, "speed_mps": 3, "from_deg": 90}]}}),
    (
        ("wind", "samples", 1, "t_s"),
        {"wind": {"samples": [{"t_s": 0, "vector_mps": [1, 0, 0]}, {"t_s": 60, "vector_mps": [0, 1, 0]}]}},
    ),
]
#: Numeric fields of a point (start, goal, a matrix point).
POINT_FIELDS: list[tuple[tuple[Any, ...], dict]] = [
    (("index", 0), {"index": [0, 5, 6]}),
    (("index", 2), {"index": [0, 5, 6]}),
    (("position_m", 0), {"position_m": [5.0, 55.0, 65.0]}),
    (("position_m", 2), {"position_m": [5.0, 55.0, 65.0]}),
]


def deep_merge(base: dict, extra: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in extra.items():
        out[k] = (
            deep_merge(out[k], v)
            if isinstance(v, dict) and isinstance(out.get(k), dict)
            else copy.deepcopy(v)
        )
    return out


def set_at(doc: Any, path: tuple[Any, ...], value: Any) -> Any:
    """``doc`` with the value at ``path`` replaced (dicts made on the way)."""
    doc = copy.deepcopy(doc)
    node = doc
    for step in path[:-1]:
        if isinstance(node, dict):
            node = node.setdefault(step, {})
        else:
            node = node[step]
    node[path[-1]] = value
    return doc


def dumps(doc: Any) -> bytes:
    return json.dumps(doc, allow_nan=True).encode()


#: Where the plan options sit in each request kind: (name, path, the request body, options root).
def targets(ctx: Context) -> list[tuple[str, str, dict, tuple[Any, ...], bool]]:
    """(name, path, body, where the plan options sit in it, async) for each kind of planning request."""
    return [
        ("plan", "/v1/plans", plan_body(ctx.terrain_id), (), False),
        ("matrix", "/v1/matrix", matrix_body(ctx.terrain_id), (), False),
        ("batch item", "/v1/plans/batch", batch_body(ctx.terrain_id), ("items", 0), False),
        ("batch defaults", "/v1/plans/batch", batch_body(ctx.terrain_id), ("defaults",), False),
        ("async batch", "/v1/plans/batch", {**batch_body(ctx.terrain_id), "async": True}, ("items", 1), True),
        ("async matrix", "/v1/matrix", {**matrix_body(ctx.terrain_id), "async": True}, (), True),
    ]


def with_option(body: dict, root: tuple[Any, ...], path: tuple[Any, ...], needs: dict, value: Any) -> dict:
    node = body
    for step in root:
        node = node[step]
    merged = deep_merge(node, needs)
    merged = set_at(merged, path, value)
    if not root:
        return merged
    return set_at(body, root, merged)


def finite_answer(r: httpx.Response) -> str | None:
    """A 2xx must be JSON without a non-finite number (JSON has none; Python's parser would take one)."""
    if r.status_code >= 300 or not r.headers.get("content-type", "").startswith("application/json"):
        return None
    try:
        json.loads(r.content, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))
    except ValueError as exc:
        return f"a 2xx with a non-finite number or no JSON: {exc}"
    return None


def refused(r: httpx.Response) -> str | None:
    """Refused with a 4xx, or, in a batch (or a batch job's result), the item refused as
    ``invalid_request`` while the rest of the batch goes on."""
    if r.status_code >= 400:
        return None
    try:
        doc = r.json()
    except ValueError:
        doc = {}
    results = (
        doc.get("results") or (doc.get("result") or {}).get("results") if isinstance(doc, dict) else None
    )
    if isinstance(results, list) and any(
        isinstance(x, dict) and not x.get("ok") and x.get("code") == "invalid_request" for x in results
    ):
        return None
    return f"accepted ({r.status_code}) what should be refused"


# ---------------------------------------------------------------------------------------------------
# The corpus, by category.


def huge_floats(ctx: Context) -> Iterator[Attack]:
    for name, path, body, root, is_async in targets(ctx):
        for fpath, needs in NUMERIC_FIELDS:
            for value in HUGE:
                doc = with_option(body, root, fpath, needs, value)
                yield Attack(
                    "huge finite floats",
                    f"{name} {'.'.join(map(str, fpath))}={value!r}",
                    path=path,
                    body=dumps(doc),
                    follow_job=is_async,
                    check=finite_answer,
                )
    for value in HUGE:
        for fpath, needs in POINT_FIELDS:
            doc = plan_body(ctx.terrain_id)
            doc["start"] = set_at(needs, fpath, value)
            yield Attack(
                "huge finite floats", f"plan start.{fpath}={value!r}", body=dumps(doc), check=finite_answer
            )
        for fld in ("cell_m", "dz_m", "z_max_m", "clearance_m", "max_agl_m"):
            doc = {"heights_m": [[0.0, 1.0], [2.0, 3.0]], fld: value}
            yield Attack(
                "huge finite floats", f"terrain {fld}={value!r}", path="/v1/terrains", body=dumps(doc)
            )
        doc = {"heights_m": [[0.0, value], [2.0, 3.0]]}
        yield Attack("huge finite floats", f"terrain height {value!r}", path="/v1/terrains", body=dumps(doc))
        for fld in ("t_s", "gps_velocity_ned_mps", "body_velocity_mps", "attitude_rad"):
            sample = {
                "t_s": 0,
                "gps_velocity_ned_mps": [6, 1, 0],
                "body_velocity_mps": [6, 0, 0],
                "attitude_rad": [0, 0, 0.1],
            }
            sample[fld] = value if fld == "t_s" else [value, 0, 0]
            doc = {"samples": [sample, {**sample, "t_s": 5 if fld != "t_s" else -value}], "bin_s": 10}
            yield Attack(
                "huge finite floats",
                f"wind estimate {fld}={value!r}",
                path="/v1/wind/estimate",
                body=dumps(doc),
                check=finite_answer,
            )
        yield Attack(
            "huge finite floats",
            f"wind estimate bin_s={value!r}",
            path="/v1/wind/estimate",
            body=dumps(
                {
                    "samples": [
                        {
                            "t_s": 0,
                            "gps_velocity_ned_mps": [6, 1, 0],
                            "body_velocity_mps": [6, 0, 0],
                            "attitude_rad": [0, 0, 0],
                        }
                    ],
                    "bin_s": value,
                }
            ),
            check=finite_answer,
        )


def non_finite(ctx: Context) -> Iterator[Attack]:
    """NaN and Infinity literals in place of a number, as raw JSON text."""
    marker = 123456.789
    for name, path, body, root, is_async in targets(ctx)[:4]:
        for fpath, needs in NUMERIC_FIELDS[::2]:
            text = dumps(with_option(body, root, fpath, needs, marker)).decode()
            for literal in NON_FINITE:
                yield Attack(
                    "NaN/Inf literals",
                    f"{name} {'.'.join(map(str, fpath))}={literal}",
                    path=path,
                    body=text.replace(repr(marker), literal).encode(),
                    follow_job=is_async,
                    check=refused,
                )
    for literal in NON_FINITE:
        yield Attack(
            "NaN/Inf literals",
            f"terrain height {literal}",
            path="/v1/terrains",
            body=f'{{"heights_m": [[0, {literal}], [1, 2]]}}'.encode(),
            check=refused,
        )
        yield Attack(
            "NaN/Inf literals",
            f"terrain cell_m {literal}",
            path="/v1/terrains",
            body=f'{{"heights_m": [[0, 1], [1, 2]], "cell_m": {literal}}}'.encode(),
            check=refused,
        )
        sample = (
            f'{{"t_s": {literal}, "gps_velocity_ned_mps": [6, 1, 0], "body_velocity_mps": [6, 0, 0], '
            '"attitude_rad": [0, 0, 0]}'
        )
        yield Attack(
            "NaN/Inf literals",
            f"wind estimate t_s {literal}",
            path="/v1/wind/estimate",
            body=f'{{"samples": [{sample}]}}'.encode(),
            check=refused,
        )
        for fld in ("cell_m", "z_max_m", "dz_m"):
            yield multipart_attack(
                "NaN/Inf literals", f"upload {fld}={literal}", fields={fld: literal.lower()}, check=refused
            )


def type_swaps(ctx: Context, category: str, values: list[Any], check=None) -> Iterator[Attack]:
    for name, path, body, root, is_async in targets(ctx):
        for fpath, needs in NUMERIC_FIELDS:
            for value in values:
                doc = with_option(body, root, fpath, needs, value)
                yield Attack(
                    category,
                    f"{name} {'.'.join(map(str, fpath))}={value!r}",
                    path=path,
                    body=dumps(doc),
                    follow_job=is_async,
                    check=check,
                )


def booleans(ctx: Context) -> Iterator[Attack]:
    yield from type_swaps(ctx, "booleans for numbers", [True, False], check=refused)
    for fld in ("cell_m", "dz_m", "z_max_m", "clearance_m"):
        yield Attack(
            "booleans for numbers",
            f"terrain {fld}=true",
            path="/v1/terrains",
            body=dumps({"heights_m": [[0, 1], [1, 2]], fld: True}),
            check=refused,
        )
    yield Attack(
        "booleans for numbers",
        "terrain heights true",
        path="/v1/terrains",
        body=dumps({"heights_m": [[True, 1], [1, 2]]}),
        check=refused,
    )
    for flag in ("yes", 1, "true", 0, "1"):
        yield Attack(
            "booleans for numbers",
            f"batch async={flag!r}",
            path="/v1/plans/batch",
            body=dumps({**batch_body(ctx.terrain_id), "async": flag}),
            check=refused,
        )
        yield Attack(
            "booleans for numbers",
            f"plan compare_classic={flag!r}",
            body=dumps({**plan_body(ctx.terrain_id), "compare_classic": flag}),
            check=refused,
        )


def wrong_types(ctx: Context) -> Iterator[Attack]:
    yield from type_swaps(ctx, "wrong types", ["12", [], {}, None])
    base = plan_body(ctx.terrain_id)
    for fld in (
        "terrain_id",
        "start",
        "goal",
        "wind",
        "objective",
        "weights",
        "heuristic",
        "wind_cost",
        "neighborhood",
        "flight_model",
        "aircraft",
        "path",
    ):
        for value in (1, 1.5, True, [], {}, None, "x", [[[]]], {"index": "abc"}):
            yield Attack("wrong types", f"plan {fld}={value!r}", body=dumps({**base, fld: value}))
    for doc in ([], "plan", 1, None, [plan_body(ctx.terrain_id)], {"": ""}, {"a" * 5000: 1}):
        for path in ("/v1/plans", "/v1/plans/batch", "/v1/matrix", "/v1/wind/estimate", "/v1/terrains"):
            yield Attack("wrong types", f"{path} body {str(doc)[:30]}", path=path, body=dumps(doc))
    for items in (
        [],
        [1],
        [None],
        [{"id": ""}],
        [{"id": "a"}] * 2,
        [{"id": 1}],
        [{"id": "a" * 1000}],
        {"id": "a"},
    ):
        yield Attack(
            "wrong types",
            f"batch items={str(items)[:30]}",
            path="/v1/plans/batch",
            body=dumps({**batch_body(ctx.terrain_id), "items": items}),
        )
    for heights in ([[]], [[1, 2], [3]], [["a"]], [[None, None]], [1, 2], [[[1]]], "x", [[{}]]):
        yield Attack(
            "wrong types",
            f"terrain heights={str(heights)[:30]}",
            path="/v1/terrains",
            body=dumps({"heights_m": heights}),
        )
    for ctype in (
        "text/plain",
        "application/xml",
        "application/x-www-form-urlencoded",
        "",
        "application/json; charset=latin-1",
        "multipart/mixed",
    ):
        yield Attack(
            "wrong types",
            f"content-type {ctype!r}",
            path="/v1/terrains",
            body=b'{"heights_m": [[1, 2], [3, 4]]}',
            content_type=ctype,
        )
        yield Attack("wrong types", f"plan content-type {ctype!r}", body=dumps(base), content_type=ctype)


def no_key(ctx: Context) -> Iterator[Attack]:
    """Without a key, whatever the body: 401 before any parsing."""

    def unauthorized(r: httpx.Response) -> str | None:
        return None if r.status_code == 401 else f"{r.status_code} without a key, not 401"

    bad = [b"{", b"[" * 5000, b"\xff\xfe", b'{"a": NaN}', b"", b"null"]
    for path in ("/v1/plans", "/v1/plans/batch", "/v1/matrix", "/v1/wind/estimate", "/v1/terrains"):
        for body in bad:
            yield Attack(
                "no key, bad body",
                f"{path} {body[:8]!r}",
                path=path,
                body=body,
                with_key=False,
                check=unauthorized,
            )
        yield Attack(
            "no key, bad body",
            f"{path} wrong key",
            path=path,
            body=b"{",
            headers={"X-API-Key": "guess"},
            with_key=False,
            check=unauthorized,
        )
    for path in (
        f"/v1/plans/{ctx.plan_id}",
        f"/v1/terrains/{ctx.terrain_id}",
        f"/v1/jobs/{ctx.job_id}",
        "/v1/region",
        "/readyz",
    ):
        yield Attack(
            "no key, bad body",
            f"GET {path}",
            method="GET",
            path=path,
            body=None,
            content_type=None,
            with_key=False,
        )


def deep_nesting(ctx: Context) -> Iterator[Attack]:
    for depth in (100, 999, 1000, 1001, 5000, 100_000):
        for path in ("/v1/plans", "/v1/plans/batch", "/v1/matrix", "/v1/wind/estimate", "/v1/terrains"):
            yield Attack("deep nesting", f"{path} [ x {depth}", path=path, body=b"[" * depth + b"]" * depth)
            yield Attack(
                "deep nesting", f"{path} {{ x {depth}", path=path, body=b'{"a":' * depth + b"1" + b"}" * depth
            )
        yield Attack(
            "deep nesting",
            f"heights [ x {depth}",
            path="/v1/terrains",
            body=b'{"heights_m": ' + b"[" * depth + b"1" + b"]" * depth + b"}",
        )
        yield Attack(
            "deep nesting",
            f"aircraft [ x {depth}",
            body=dumps(plan_body(ctx.terrain_id))[:-1]
            + b', "aircraft": '
            + b"[" * depth
            + b"]" * depth
            + b"}",
        )
        yield multipart_attack("deep nesting", f"nofly [ x {depth}", fields={"nofly": "[" * depth})
        yield multipart_attack(
            "deep nesting", f"nofly {{ x {depth}", fields={"nofly": '{"a":' * depth + "1" + "}" * depth}
        )
        yield multipart_attack(
            "deep nesting", f"nofly closed [ x {depth}", fields={"nofly": "[" * depth + "]" * depth}
        )


def invalid_utf8(ctx: Context) -> Iterator[Attack]:
    garbage = [b"\xff", b"\xc3\x28", b"\xed\xa0\x80", b"\xf8\x88\x80\x80\x80", b"\xc0\xaf", b"\x00"]
    for g in garbage:
        for path in ("/v1/plans", "/v1/plans/batch", "/v1/matrix", "/v1/wind/estimate", "/v1/terrains"):
            yield Attack(
                "invalid UTF-8", f"{path} string {g!r}", path=path, body=b'{"terrain_id": "' + g + b'"}'
            )
            yield Attack("invalid UTF-8", f"{path} key {g!r}", path=path, body=b'{"' + g + b'": 1}')
        yield Attack(
            "invalid UTF-8",
            f"item id {g!r}",
            path="/v1/plans/batch",
            body=dumps(batch_body(ctx.terrain_id)).replace(b'"id": "a"', b'"id": "' + g + b'"'),
        )
        yield multipart_attack("invalid UTF-8", f"form field {g!r}", fields={"crs": g})
        yield multipart_attack(
            "invalid UTF-8", f"form nofly {g!r}", fields={"nofly": b'[{"ref": "' + g + b'"}]'}
        )
        yield multipart_attack("invalid UTF-8", f"form field name {g!r}", fields={b"x" + g: "1"})
        yield multipart_attack("invalid UTF-8", f"file name {g!r}", filename=b"dem" + g + b".tif")
        yield Attack(
            "invalid UTF-8",
            f"header {g!r}",
            method="GET",
            path="/v1/region",
            body=None,
            content_type=None,
            raw=raw_request("GET", "/v1/region", extra=b"X-Request-ID: " + g + b"\r\n"),
        )
        yield Attack(
            "invalid UTF-8",
            f"path {g!r}",
            method="GET",
            path="",
            raw=raw_request("GET", "/v1/plans/p_" + g.decode("latin-1")),
        )
        yield Attack(
            "invalid UTF-8",
            f"key header {g!r}",
            method="GET",
            path="",
            raw=raw_request("GET", "/v1/region", key=b"attack" + g),
        )


def boundary_of(fields: dict, file: bytes | None, filename: bytes = b"dem.tif") -> tuple[bytes, bytes]:
    boundary = b"----downwindattack"
    out = io.BytesIO()
    for name, value in fields.items():
        name_b = name if isinstance(name, bytes) else name.encode()
        value_b = value if isinstance(value, bytes) else str(value).encode()
        out.write(
            b"--"
            + boundary
            + b'\r\nContent-Disposition: form-data; name="'
            + name_b
            + b'"\r\n\r\n'
            + value_b
            + b"\r\n"
        )
    if file is not None:
        out.write(
            b"--"
            + boundary
            + b'\r\nContent-Disposition: form-data; name="file"; filename="'
            + filename
            + b'"\r\n'
        )
        out.write(b"Content-Type: image/tiff\r\n\r\n" + file + b"\r\n")
    out.write(b"--" + boundary + b"--\r\n")
    return boundary, out.getvalue()


def multipart_attack(
    category: str,
    name: str,
    fields: dict | None = None,
    file: bytes | None = None,
    filename: bytes = b"dem.tif",
    check=None,
) -> Attack:
    boundary, body = boundary_of(fields or {}, small_geotiff() if file is None else file, filename)
    return Attack(
        category,
        name,
        path="/v1/terrains",
        body=body,
        content_type="multipart/form-data; boundary=" + boundary.decode(),
        check=check,
    )


_GEOTIFF: list[bytes] = []
#: A GDAL virtual raster whose one source is SOURCE: a file or a URL on the service's side.
VRT = (
    b'<VRTDataset rasterXSize="1" rasterYSize="1"><VRTRasterBand dataType="Float32" band="1">'
    b"<SimpleSource><SourceFilename>SOURCE</SourceFilename></SimpleSource></VRTRasterBand></VRTDataset>"
)


def small_geotiff() -> bytes:
    """A 30 x 30 GeoTIFF of hills, UTM 32N, 10 m cells (made once)."""
    if not _GEOTIFF:
        import rasterio
        from rasterio.io import MemoryFile
        from rasterio.transform import from_origin

        heights = np.asarray(hilly_heights(30, 30, 80.0, hills=3, seed=1), np.float32)[::-1]
        profile = dict(
            driver="GTiff",
            width=30,
            height=30,
            count=1,
            dtype="float32",
            crs="EPSG:32632",
            transform=from_origin(500000, 5200300, 10, 10),
        )
        with MemoryFile() as mem:
            with mem.open(**profile) as dst:
                dst.write(heights, 1)
            _GEOTIFF.append(mem.read())
        del rasterio
    return _GEOTIFF[0]


def multipart_garbage(ctx: Context) -> Iterator[Attack]:
    tif = small_geotiff()
    _, good = boundary_of({}, tif)
    ctype = "multipart/form-data; boundary=----downwindattack"
    cases: list[tuple[str, bytes, str]] = [
        ("no boundary parameter", good, "multipart/form-data"),
        ("empty boundary", good, "multipart/form-data; boundary="),
        ("wrong boundary", good, "multipart/form-data; boundary=other"),
        ("boundary of 200 characters", good, "multipart/form-data; boundary=" + "b" * 200),
        ("no closing boundary", good.rsplit(b"--", 2)[0], ctype),
        ("truncated in the file", good[: len(good) // 2], ctype),
        ("truncated in a part header", good[:40], ctype),
        ("empty body", b"", ctype),
        ("only the closing boundary", b"------downwindattack--\r\n", ctype),
        ("no part headers", b"------downwindattack\r\n\r\n" + tif + b"\r\n------downwindattack--\r\n", ctype),
        (
            "no name",
            b'------downwindattack\r\nContent-Disposition: form-data; filename="a.tif"\r\n\r\n'
            + tif
            + b"\r\n------downwindattack--\r\n",
            ctype,
        ),
        (
            "not form-data",
            b"------downwindattack\r\nContent-Disposition: attachment\r\n\r\nx\r\n------downwindattack--\r\n",
            ctype,
        ),
        ("LF line ends", good.replace(b"\r\n", b"\n"), ctype),
        (
            "a part header of 100 kB",
            b"------downwindattack\r\nX-Pad: "
            + b"a" * 100_000
            + b'\r\nContent-Disposition: form-data; name="file"; filename="a"\r\n\r\n'
            + tif
            + b"\r\n------downwindattack--\r\n",
            ctype,
        ),
        (
            "1000 parts",
            b"".join(
                b'------downwindattack\r\nContent-Disposition: form-data; name="f%d"\r\n\r\n1\r\n' % i
                for i in range(1000)
            )
            + b"------downwindattack--\r\n",
            ctype,
        ),
        (
            "two files",
            boundary_of({}, tif)[1].replace(b"------downwindattack--\r\n", b"") + boundary_of({}, tif)[1],
            ctype,
        ),
        ("garbage bytes", os.urandom(5000), ctype),
        ("boundary in quotes", good, 'multipart/form-data; boundary="----downwindattack"'),
        ("charset garbage", good, "multipart/form-data; boundary=----downwindattack; charset=\u00ff"),
    ]
    for name, body, content_type in cases:
        yield Attack("multipart framing", name, path="/v1/terrains", body=body, content_type=content_type)
    for fld, values in {
        "cell_m": ["abc", "", "-1", "0", "1e308", "true", "[1]"],
        "dz_m": ["abc", "-5", "0", "1e308"],
        "z_max_m": ["-1", "1e308", "x"],
        "max_agl_m": ["0", "-1", "1e308"],
        "resampling": ["bogus", "", "../../etc"],
        "crs": ["EPSG:99999", "+proj=bogus", "x" * 10_000, "EPSG:4326"],
        "nofly": ["", "{}", "[1]", '[{"geometry": 1}]', "null", "x"],
        "side_rule": ["", "max9"],
    }.items():
        for value in values:
            yield multipart_attack("multipart framing", f"field {fld}={value[:20]!r}", fields={fld: value})
    yield multipart_attack("multipart framing", "field repeated", fields={"cell_m": "10", b"cell_m": "20"})


def not_rasters(ctx: Context) -> Iterator[Attack]:
    tif = small_geotiff()
    rng = np.random.default_rng(13)
    files: list[tuple[str, bytes]] = [
        ("empty", b""),
        ("text", b"hello, this is not a raster\n" * 20),
        ("PNG header", b"\x89PNG\r\n\x1a\n" + bytes(100)),
        ("JSON", json.dumps({"heights_m": [[1, 2], [3, 4]]}).encode()),
        ("gzip", b"\x1f\x8b\x08\x00" + bytes(50)),
        ("TIFF magic only", b"II*\x00"),
        ("TIFF magic, bad offset", b"II*\x00\xff\xff\xff\xff"),
        ("big-endian TIFF magic only", b"MM\x00*\x00\x00\x00\x08"),
        ("BigTIFF magic only", b"II+\x00\x08\x00\x00\x00"),
        ("ZIP", b"PK\x03\x04" + bytes(60)),
        ("ASCII grid header only", b"ncols 10\nnrows 10\nxllcorner 0\nyllcorner 0\ncellsize 10\n"),
        (
            "ASCII grid, huge",
            b"ncols 100000000\nnrows 100000000\nxllcorner 0\nyllcorner 0\ncellsize 1\n1 2 3\n",
        ),
        (
            "VRT pointing at a local file",
            VRT.replace(b"SOURCE", b"/etc/passwd"),
        ),
        (
            "VRT pointing at a URL",
            VRT.replace(b"SOURCE", b"/vsicurl/http://169.254.169.254/"),
        ),
    ]
    for cut in (8, 16, 64, 200, len(tif) // 3, len(tif) // 2, len(tif) - 10):
        files.append((f"GeoTIFF cut at {cut} bytes", tif[:cut]))
    for i in range(12):
        flipped = bytearray(tif)
        for at in rng.integers(8, min(len(tif), 400), size=4):
            flipped[int(at)] ^= 0xFF
        files.append((f"GeoTIFF with header bytes flipped #{i}", bytes(flipped)))
    for i in range(6):
        flipped = bytearray(tif)
        for at in rng.integers(400, len(tif), size=50):
            flipped[int(at)] = int(rng.integers(0, 256))
        files.append((f"GeoTIFF with data bytes changed #{i}", bytes(flipped)))
    for i in range(6):
        files.append((f"random bytes #{i}", rng.bytes(int(rng.integers(10, 20_000)))))
    files.append(("TIFF header, random rest", tif[:8] + rng.bytes(4000)))
    for name, data in files:
        yield multipart_attack("rasters that are not rasters", name, file=data)
    for name, data in files[:6]:
        yield Attack(
            "rasters that are not rasters", f"{name} as the JSON body", path="/v1/terrains", body=data
        )


def path_garbage(ctx: Context) -> Iterator[Attack]:
    ids = [
        "x",
        "",
        " ",
        "%00",
        "%2e%2e%2f%2e%2e",
        "..",
        "t_" + "0" * 24,
        "p_" + "f" * 24,
        "j_" + "0" * 24,
        "a" * 5000,
        "%ff%fe",
        "%F0%9F%92%A9",
        "<script>",
        "'; DROP TABLE",
        "%0d%0aX-Injected:%201",
        "*",
        "downwind:v1:plan:*",
        "null",
        "-1",
        "1e308",
        "t_" + "0" * 23 + "g",
        "%25",
        "%u0000",
    ]
    for garbage in ids:
        for tmpl in (
            "/v1/terrains/{}",
            "/v1/terrains/{}/heights",
            "/v1/plans/{}",
            "/v1/plans/{}/export",
            "/v1/plans/{}/view",
            "/v1/jobs/{}",
        ):
            yield Attack(
                "path-parameter garbage",
                f"GET {tmpl.format(garbage[:20])}",
                method="GET",
                path=tmpl.format(garbage),
                body=None,
                content_type=None,
            )
        yield Attack(
            "path-parameter garbage",
            f"DELETE terrain {garbage[:20]}",
            method="DELETE",
            path=f"/v1/terrains/{garbage}",
            body=None,
            content_type=None,
        )
        yield Attack(
            "path-parameter garbage",
            f"DELETE job {garbage[:20]}",
            method="DELETE",
            path=f"/v1/jobs/{garbage}",
            body=None,
            content_type=None,
        )
    for fmt in ("geojson", "kml", "csv", "gpx", "x", "", "%00", "a" * 3000, "GEOJSON", "../../etc/passwd"):
        yield Attack(
            "path-parameter garbage",
            f"export format={fmt[:20]}",
            method="GET",
            path=f"/v1/plans/{ctx.plan_id}/export?format={fmt}",
            body=None,
            content_type=None,
        )
    for q in (
        "compare=x",
        "compare=",
        "standalone=2",
        "standalone=yes&standalone=no",
        "compare=" + "a" * 3000,
    ):
        yield Attack(
            "path-parameter garbage",
            f"view {q[:30]}",
            method="GET",
            path=f"/v1/plans/{ctx.plan_id}/view?{q}",
            body=None,
            content_type=None,
        )
    for method in ("PUT", "PATCH", "OPTIONS", "TRACE", "PROPFIND", "DELETE"):
        for path in (
            "/v1/plans",
            f"/v1/plans/{ctx.plan_id}",
            f"/v1/jobs/{ctx.job_id}",
            "/v1/terrains",
            "/v1/matrix",
        ):
            yield Attack(
                "path-parameter garbage", f"{method} {path[:20]}", method=method, path=path, body=b"{}"
            )
    for path in (
        "/v1//plans",
        "/v1/plans/",
        "//v1/plans",
        "/v1/./plans",
        "/v1/plans/../terrains",
        "/V1/PLANS",
        "/v1/plans;x=1",
        "/" + "a/" * 2000,
    ):
        yield Attack(
            "path-parameter garbage",
            f"odd path {path[:30]}",
            method="GET",
            path=path,
            body=None,
            content_type=None,
        )


def host_header(ctx: Context) -> Iterator[Attack]:
    """Redirects and links must not be built from what the client says its host is."""

    def no_evil(r: httpx.Response) -> str | None:
        for name in ("location", "content-location", "link"):
            if "evil" in r.headers.get(name, ""):
                return f"{name}: {r.headers[name]}"
        if "evil.example" in r.text:
            return "the body names the client's host"
        return None

    paths = [
        "/v1/plans/",
        "/v1/terrains/",
        "/v1/region/",
        "/docs/",
        "/v1/plans",
        f"/v1/plans/{ctx.plan_id}/",
        "/healthz/",
        "/v1/matrix/",
        "/v1/jobs/",
    ]
    hosts = [
        {"Host": "evil.example"},
        {"Host": "evil.example:8080"},
        {"X-Forwarded-Host": "evil.example"},
        {"X-Forwarded-Host": "evil.example", "X-Forwarded-Proto": "https"},
        {"Forwarded": "host=evil.example;proto=https"},
        {"X-Original-URL": "//evil.example/"},
    ]
    for path in paths:
        for h in hosts:
            for method in ("GET", "POST"):
                yield Attack(
                    "Host-header redirect",
                    f"{method} {path} {h}",
                    method=method,
                    path=path,
                    body=b"{}" if method == "POST" else None,
                    headers=h,
                    check=no_evil,
                )
    yield Attack(
        "Host-header redirect",
        "POST /v1/plans/batch async Host evil",
        path="/v1/plans/batch",
        body=dumps({**batch_body(ctx.terrain_id), "async": True}),
        headers={"Host": "evil.example"},
        check=no_evil,
    )
    yield Attack(
        "Host-header redirect",
        "double Host",
        method="GET",
        path="",
        raw=raw_request("GET", "/v1/plans/", extra=b"Host: evil.example\r\n"),
        check=no_evil,
    )


def sizes(ctx: Context) -> Iterator[Attack]:
    for length in (b"-1", b"99999999999999999999", b"1e3", b"0x10", b" 5", b"5, 6", b"1" * 400):
        req = (
            b"POST /v1/plans HTTP/1.1\r\nHost: x\r\nX-API-Key: "
            + API_KEY.encode()
            + b"\r\nContent-Type: application/json\r\nContent-Length: "
            + length
            + b"\r\nConnection: close\r\n\r\n{}"
        )
        yield Attack("huge/negative sizes", f"Content-Length {length[:20]!r}", raw=req)
    req = (
        b"POST /v1/plans HTTP/1.1\r\nHost: x\r\nX-API-Key: "
        + API_KEY.encode()
        + b"\r\nContent-Type: application/json\r\nTransfer-Encoding: chunked\r\nConnection: close\r\n\r\n"
        + b"fffffffffffffffff\r\n{}\r\n0\r\n\r\n"
    )
    yield Attack("huge/negative sizes", "a chunk of 2^68 bytes", raw=req)
    req = (
        b"POST /v1/plans HTTP/1.1\r\nHost: x\r\nX-API-Key: "
        + API_KEY.encode()
        + b"\r\nContent-Length: 2\r\nTransfer-Encoding: chunked\r\nConnection: close\r\n\r\n0\r\n\r\n"
    )
    yield Attack("huge/negative sizes", "Content-Length and chunked", raw=req)
    yield Attack(
        "huge/negative sizes",
        "body over the limit",
        path="/v1/plans",
        body=b'{"x": "' + b"a" * (17 * 1024 * 1024) + b'"}',
    )
    yield Attack(
        "huge/negative sizes",
        "100 kB header",
        method="GET",
        path="",
        raw=raw_request("GET", "/v1/region", extra=b"X-Pad: " + b"a" * 100_000 + b"\r\n"),
    )
    yield Attack(
        "huge/negative sizes",
        "1000 headers",
        method="GET",
        path="",
        raw=raw_request("GET", "/v1/region", extra=b"".join(b"X-H%d: 1\r\n" % i for i in range(1000))),
    )
    for nx, ny in ((2000, 2000), (1, 1_000_001), (1_000_001, 1), (1, 1)):
        body = (
            b'{"heights_m": [' + b",".join([b"[" + b",".join([b"1"] * nx) + b"]"] * ny) + b"]}"
            if nx * ny <= 4_000_001
            else b"{}"
        )
        yield Attack("huge/negative sizes", f"terrain {nx} x {ny}", path="/v1/terrains", body=body)
    for fields_ in (
        {"z_max_m": 99_999, "dz_m": 0.01},
        {"cell_m": 0.01},
        {"z_max_m": 1e5, "dz_m": 1},
        {"clearance_m": 1e5},
    ):
        yield Attack(
            "huge/negative sizes",
            f"terrain {fields_}",
            path="/v1/terrains",
            body=dumps({"heights_m": hilly_heights().tolist(), **fields_}),
        )
    for n in (0, 1, 501, 10_001):
        items = [
            {"id": f"i{i}", "start": {"index": [0, 5, 6]}, "goal": {"index": [20, 17, 17]}} for i in range(n)
        ]
        yield Attack(
            "huge/negative sizes",
            f"batch of {n}",
            path="/v1/plans/batch",
            body=dumps({**batch_body(ctx.terrain_id), "items": items}),
        )
    for n in (0, 1, 200, 1000):
        pts = [{"index": [i % 21, (i * 7) % 21, 15]} for i in range(n)]
        yield Attack(
            "huge/negative sizes",
            f"matrix of {n} points",
            path="/v1/matrix",
            body=dumps({**matrix_body(ctx.terrain_id), "points": pts}),
        )
        yield Attack(
            "huge/negative sizes",
            f"async matrix of {n} points",
            path="/v1/matrix",
            body=dumps({**matrix_body(ctx.terrain_id), "points": pts, "async": True}),
            follow_job=True,
        )
    for value in (-1, 0, 2**63, -(2**63), 10**30, 2**53 + 1):
        yield Attack(
            "huge/negative sizes",
            f"max_expansions={value}",
            body=dumps({**plan_body(ctx.terrain_id), "max_expansions": value}),
        )
        yield Attack(
            "huge/negative sizes",
            f"deadline_s={value}",
            body=dumps({**plan_body(ctx.terrain_id), "deadline_s": value}),
        )
        yield Attack(
            "huge/negative sizes",
            f"index={value}",
            body=dumps({**plan_body(ctx.terrain_id), "start": {"index": [value, 5, 6]}}),
        )
    for n in (1001, 5000):
        samples = [{"t_s": i, "vector_mps": [1, 0, 0]} for i in range(n)]
        yield Attack(
            "huge/negative sizes",
            f"wind of {n} samples",
            body=dumps({**plan_body(ctx.terrain_id), "wind": {"samples": samples}}),
        )
    yield Attack(
        "huge/negative sizes",
        "wind samples at one time",
        body=dumps(
            {**plan_body(ctx.terrain_id), "wind": {"samples": [{"t_s": 5, "vector_mps": [1, 0, 0]}] * 3}}
        ),
    )
    yield Attack(
        "huge/negative sizes",
        "wind samples out of order",
        body=dumps(
            {
                **plan_body(ctx.terrain_id),
                "wind": {
                    "samples": [{"t_s": 5, "vector_mps": [1, 0, 0]}, {"t_s": 1, "vector_mps": [1, 0, 0]}]
                },
            }
        ),
    )
    yield Attack(
        "huge/negative sizes",
        "nofly of 101 volumes",
        path="/v1/terrains",
        body=dumps(
            {
                "heights_m": hilly_heights().tolist(),
                "nofly": [
                    {
                        "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [10, 0], [10, 10], [0, 0]]]},
                        "crs": "local",
                    }
                ]
                * 101,
            }
        ),
    )
    yield Attack(
        "huge/negative sizes",
        "nofly polygon of 100000 vertices",
        path="/v1/terrains",
        body=dumps(
            {
                "heights_m": hilly_heights().tolist(),
                "nofly": [
                    {
                        "geometry": {
                            "type": "Polygon",
                            "coordinates": [
                                [
                                    [math.cos(t) * 50 + 100, math.sin(t) * 50 + 100]
                                    for t in np.linspace(0, 2 * math.pi, 100_000)
                                ]
                            ],
                        },
                        "crs": "local",
                    }
                ],
            }
        ),
    )


def wind_estimates(ctx: Context) -> Iterator[Attack]:
    """Many samples: the estimate must be linear and bounded, so that none of these is slow."""
    rng = np.random.default_rng(5)

    def samples(n: int, spread_s: float = 1.0, shuffle: bool = False) -> list[dict]:
        t = np.arange(n) * spread_s
        if shuffle:
            rng.shuffle(t)
        v = rng.normal(0, 3, (n, 3)).round(3)
        return [
            {
                "t_s": float(t[i]),
                "gps_velocity_ned_mps": v[i].tolist(),
                "body_velocity_mps": [6, 0, 0],
                "attitude_rad": [0, 0, float(v[i, 0]) / 10],
            }
            for i in range(n)
        ]

    big = samples(100_000)
    for n, bin_s in (
        (10_000, 1.0),
        (40_000, 1.0),
        (100_000, 1.0),
        (100_000, None),
        (100_000, 0.001),
        (100_000, 1e-300),
        (100_001, 1.0),
        (100_000, 1e9),
    ):
        doc = {"samples": big[:n] if n <= len(big) else big + big[: n - len(big)], "bin_s": bin_s}
        yield Attack(
            "wind estimate, many samples",
            f"{n} samples, bin_s={bin_s}",
            path="/v1/wind/estimate",
            body=dumps(doc),
        )
    doc = {"samples": samples(50_000, shuffle=True), "bin_s": 2}
    yield Attack(
        "wind estimate, many samples", "50000 samples shuffled", path="/v1/wind/estimate", body=dumps(doc)
    )
    same = [{**s, "t_s": 0.0} for s in big[:50_000]]
    yield Attack(
        "wind estimate, many samples",
        "50000 samples at one time",
        path="/v1/wind/estimate",
        body=dumps({"samples": same, "bin_s": 1}),
    )
    spread = [{**s, "t_s": i * 1e300} for i, s in enumerate(big[:2000])]
    yield Attack(
        "wind estimate, many samples",
        "times 1e300 apart",
        path="/v1/wind/estimate",
        body=dumps({"samples": spread, "bin_s": 1}),
        check=finite_answer,
    )
    for angle in (1e5, -1e5, 1e300):
        s = [{**x, "attitude_rad": [angle, angle, angle]} for x in big[:100]]
        yield Attack(
            "wind estimate, many samples",
            f"attitude {angle}",
            path="/v1/wind/estimate",
            body=dumps({"samples": s, "bin_s": 10}),
            check=finite_answer,
        )


# ---------------------------------------------------------------------------------------------------
# Corrupt store values, written straight into Redis before the request that reads them.


def redis_client(url: str):
    import redis

    return redis.Redis.from_url(url)


def corrupt_store(ctx: Context) -> Iterator[Attack]:
    def healthy_after(r: httpx.Response) -> str | None:
        ok = httpx.get(ctx.url + f"/v1/plans/{ctx.plan_id}", headers=HEADERS, timeout=HANG_S)
        if ok.status_code != 200:
            return f"a healthy plan answered {ok.status_code} after this one"
        return None

    def serves(r: httpx.Response) -> str | None:
        if r.status_code == 200:
            return "a corrupt value was served"
        return healthy_after(r)

    def writer(key: str, op: str, *args: Any) -> Callable[[Context], None]:
        def write(_: Context) -> None:
            client = redis_client(ctx.redis_url)
            try:
                client.delete(key)
                getattr(client, op)(key, *args)
            finally:
                client.close()

        return write

    def other_plan(c: Context) -> bytes:
        return encode_value(
            codec.KIND_PLAN,
            {"plan_id": c.plan_id, "tenant": "tenant_a"},
            json.dumps({"plan_id": "p_" + "1" * 24}).encode(),
        )

    fake_plans = [f"p_{i:024x}" for i in range(1, 40)]
    values: list[tuple[str, str, tuple]] = [
        ("a hash", "hset", ("a", "b")),
        ("a list", "rpush", ("a", "b")),
        ("a set", "sadd", ("a",)),
        ("a sorted set", "zadd", ({"a": 1},)),
        ("a stream", "xadd", ({"a": "b"},)),
        ("an empty string", "set", (b"",)),
        ("plain JSON", "set", (b'{"plan_id": "x"}',)),
        ("random bytes", "set", (os.urandom(300),)),
        ("a frame's magic, then garbage", "set", (codec.MAGIC + os.urandom(40),)),
    ]
    n = 0
    for what, op, args in values:
        for kind in ("plan", "export", "view"):
            pid = fake_plans[n % len(fake_plans)]
            n += 1
            suffix = {"plan": "", "export": "/export", "view": "/view"}[kind]
            yield Attack(
                "corrupt store values",
                f"{kind} key holds {what}",
                method="GET",
                path=f"/v1/plans/{pid}{suffix}",
                body=None,
                content_type=None,
                before=writer(keys.plan_key(pid), op, *args),
                check=serves,
            )
        tid = "t_" + f"{n:024x}"
        n += 1
        for suffix in ("", "/heights"):
            yield Attack(
                "corrupt store values",
                f"terrain key holds {what} ({suffix or 'GET'})",
                method="GET",
                path=f"/v1/terrains/{tid}{suffix}",
                body=None,
                content_type=None,
                before=writer(keys.terrain_key(tid), op, *args),
                check=serves,
            )
        yield Attack(
            "corrupt store values",
            f"plan on a terrain key holding {what}",
            body=dumps(plan_body(tid)),
            before=writer(keys.terrain_key(tid), op, *args),
            check=healthy_after,
        )
        yield Attack(
            "corrupt store values",
            f"DELETE a terrain key holding {what}",
            method="DELETE",
            path=f"/v1/terrains/{tid}",
            body=None,
            content_type=None,
            before=writer(keys.terrain_key(tid), op, *args),
            check=healthy_after,
        )
        yield Attack(
            "corrupt store values",
            f"tombstone key holds {what}",
            method="GET",
            path=f"/v1/terrains/{ctx.terrain_id}",
            body=None,
            content_type=None,
            before=writer(keys.tombstone_key("t_" + "e" * 24), op, *args),
        )
    # Framed values that pass the CRC and are not what was asked for.
    for what, make in (
        (
            "a frame of no JSON",
            lambda c, pid: encode_value(codec.KIND_PLAN, {"plan_id": pid, "tenant": "tenant_a"}, b"not json"),
        ),
        (
            "another plan's JSON",
            lambda c, pid: encode_value(
                codec.KIND_PLAN,
                {"plan_id": pid, "tenant": "tenant_a"},
                json.dumps({"plan_id": c.plan_id}).encode(),
            ),
        ),
        ("a frame naming another plan", lambda c, pid: other_plan(c)),
        ("a terrain's frame", lambda c, pid: encode_value(codec.KIND_TERRAIN, {"plan_id": pid}, b"\x00" * 8)),
        (
            "a frame with a tenant of a number",
            lambda c, pid: encode_value(
                codec.KIND_PLAN, {"plan_id": pid, "tenant": 5}, json.dumps({"plan_id": pid}).encode()
            ),
        ),
        (
            "a frame of JSON that is a list",
            lambda c, pid: encode_value(codec.KIND_PLAN, {"plan_id": pid, "tenant": "tenant_a"}, b"[1, 2]"),
        ),
        (
            "a frame of this plan's id only",
            lambda c, pid: encode_value(
                codec.KIND_PLAN, {"plan_id": pid, "tenant": "tenant_a"}, json.dumps({"plan_id": pid}).encode()
            ),
        ),
    ):
        for suffix in ("", "/export", "/view"):
            pid = fake_plans[n % len(fake_plans)]
            n += 1

            def write(c: Context, pid: str = pid, make=make) -> None:
                client = redis_client(c.redis_url)
                try:
                    client.set(keys.plan_key(pid), make(c, pid))
                finally:
                    client.close()

            yield Attack(
                "corrupt store values",
                f"plan{suffix} key holds {what}",
                method="GET",
                path=f"/v1/plans/{pid}{suffix}",
                body=None,
                content_type=None,
                before=write,
                check=healthy_after,
            )
    yield from corrupt_jobs(ctx)


def encode_value(kind: int, meta: dict, payload: bytes) -> bytes:
    return codec.encode(kind, meta, [np.frombuffer(payload, np.uint8)])


def corrupt_jobs(ctx: Context) -> Iterator[Attack]:
    """A job's record on the broker, field by field, and its units and results keys."""
    if not ctx.broker_url:
        return
    jid = ctx.broker_job_id

    def fresh(client: Any) -> None:
        """The job as the service made it, before each corruption."""
        client.delete(keys.job_key(jid), keys.units_key(jid), keys.results_key(jid))
        client.hset(keys.job_key(jid), mapping=ctx.broker_job_record)

    def fields_set(**values: Any) -> Callable[[Context], None]:
        def write(c: Context) -> None:
            client = redis_client(c.redis_url)
            try:
                fresh(client)
                client.hset(keys.job_key(jid), mapping=values)
            finally:
                client.close()

        return write

    def replace(key: str, op: str, *args: Any) -> Callable[[Context], None]:
        def write(c: Context) -> None:
            client = redis_client(c.redis_url)
            try:
                fresh(client)
                client.delete(key)
                getattr(client, op)(key, *args)
            finally:
                client.close()

        return write

    def readable(r: httpx.Response) -> str | None:
        if r.status_code == 200:
            state = r.json().get("state")
            if state not in ("queued", "running", "done", "failed", "cancelled"):
                return f"state {state!r} outside the documented enum"
        return None

    state_ok = {
        "state": "queued",
        "done": "0",
        "total": "2",
        "count": "1",
        "kind": "batch",
        "context": '{"terrain_id": null}',
        "error": "",
    }
    cases: list[tuple[str, Callable[[Context], None]]] = [
        ("done='abc'", fields_set(done="abc")),
        ("done=-1", fields_set(**{**state_ok, "done": "-1"})),
        ("done > total", fields_set(**{**state_ok, "done": "99"})),
        ("total='1e308'", fields_set(**{**state_ok, "total": "1e308"})),
        ("context not JSON", fields_set(**{**state_ok, "context": "{"})),
        ("context a list", fields_set(**{**state_ok, "context": "[1]"})),
        ("error not JSON", fields_set(**{**state_ok, "state": "failed", "error": "{"})),
        ("error a string", fields_set(**{**state_ok, "state": "failed", "error": '"boom"'})),
        ("state 'exploded'", fields_set(**{**state_ok, "state": "exploded"})),
        ("state empty", fields_set(**{**state_ok, "state": ""})),
        ("kind 'pizza'", fields_set(**{**state_ok, "kind": "pizza"})),
        ("count='x'", fields_set(**{**state_ok, "count": "x"})),
        ("created_at binary", fields_set(**{**state_ok, "created_at": b"\xff\xfe"})),
        ("done with results of the wrong shape", fields_set(**{**state_ok, "state": "done", "done": "2"})),
        ("the record a string", replace(keys.job_key(jid), "set", "x")),
        ("the record a list", replace(keys.job_key(jid), "rpush", "x")),
        ("results a string", replace(keys.results_key(jid), "set", "x")),
        ("results of no JSON", replace(keys.results_key(jid), "hset", "0", "{")),
        ("results a list", replace(keys.results_key(jid), "hset", "0", "[1,2]")),
        ("results at index -5", replace(keys.results_key(jid), "hset", "-5", "{}")),
        ("results at index 10^30", replace(keys.results_key(jid), "hset", str(10**30), "{}")),
        ("units a string", replace(keys.units_key(jid), "set", "x")),
    ]
    for name, write in cases:
        for method in ("GET", "DELETE"):
            yield Attack(
                "corrupt store values",
                f"{method} job whose {name}",
                method=method,
                path=f"/v1/jobs/{jid}",
                body=None,
                content_type=None,
                before=write,
                check=readable,
            )


# ---------------------------------------------------------------------------------------------------
# Running it.

CATEGORIES: list[Callable[[Context], Iterator[Attack]]] = [
    huge_floats,
    non_finite,
    booleans,
    wrong_types,
    no_key,
    deep_nesting,
    invalid_utf8,
    multipart_garbage,
    not_rasters,
    path_garbage,
    host_header,
    sizes,
    wind_estimates,
    corrupt_store,
]


def corpus(ctx: Context, every: int = 1, categories: list | None = None) -> list[Attack]:
    """The whole corpus, or every ``every``-th attack of each category (a slice for a quick run), of
    ``categories`` (default: :data:`CATEGORIES`)."""
    out: list[Attack] = []
    for category in CATEGORIES if categories is None else categories:
        out.extend(list(category(ctx))[::every])
    return out


def raw_request(method: str, target: str, extra: bytes = b"", key: bytes | None = None) -> bytes:
    key_b = API_KEY.encode() if key is None else key
    return (
        method.encode()
        + b" "
        + target.encode("latin-1")
        + b" HTTP/1.1\r\nHost: attack\r\nX-API-Key: "
        + key_b
        + b"\r\n"
        + extra
        + b"Connection: close\r\n\r\n"
    )


def send_raw(url: str, data: bytes) -> httpx.Response:
    """Write ``data`` to the service's socket as the whole request; the answer parsed (Connection:
    close, so the body is what comes before the close)."""
    host, port = url.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=HANG_S) as s:
        s.sendall(data)
        chunks = []
        deadline = time.monotonic() + HANG_S
        while time.monotonic() < deadline:
            try:
                chunk = s.recv(65536)
            except ConnectionResetError:
                break
            if not chunk:
                break
            chunks.append(chunk)
        else:
            raise httpx.ReadTimeout("no end of the answer")
    answer = b"".join(chunks)
    if not answer:
        raise httpx.RemoteProtocolError("closed without an answer")
    head, _, body = answer.partition(b"\r\n\r\n")
    lines = head.split(b"\r\n")
    status = int(lines[0].split()[1])
    headers = [tuple(line.split(b":", 1)) for line in lines[1:] if b":" in line]
    return httpx.Response(status, headers=[(k.strip(), v.strip()) for k, v in headers], content=body)


def problem_ok(r: httpx.Response) -> bool:
    if not r.headers.get("content-type", "").startswith("application/problem+json"):
        return False
    try:
        code = r.json().get("code")
    except ValueError:
        return False
    return code in CODES and CODES[code].status == r.status_code


class Service:
    """The service under attack, started again if it dies."""

    def __init__(self, env: dict[str, str]) -> None:
        self.env = env
        self.start()

    def start(self) -> None:
        self.proc, self.url = start_service(self.env, timeout_s=300)

    @property
    def dead(self) -> bool:
        return self.proc.poll() is not None

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def attack(client: httpx.Client, service: Service, ctx: Context, a: Attack) -> Outcome:
    """Send one attack and judge what came back."""
    if a.before is not None:
        a.before(ctx)
    url = service.url
    if a.category == "corrupt store values" and "/v1/jobs/" in a.path and ctx.broker_url:
        url = ctx.broker_url
    headers = dict(HEADERS) if a.with_key else {}
    if a.content_type is not None:
        headers["Content-Type"] = a.content_type
    headers.update(a.headers)
    try:
        if a.raw is not None:
            r = send_raw(url, a.raw)
        else:
            r = client.request(a.method, url + a.path, content=a.body, headers=headers)
        statuses = [r.status_code]
        final = r  # for an async job, its record once it has ended
        if a.follow_job and r.status_code == 202:
            location = url + r.headers["location"]
            deadline = time.monotonic() + HANG_S
            while True:
                final = client.get(location, headers=HEADERS)
                statuses.append(final.status_code)
                if final.status_code != 200 or final.json()["state"] in FINISHED:
                    break
                if time.monotonic() > deadline:
                    return Outcome(None, hang=True, finding="the job never finished")
                time.sleep(0.05)
            if final.status_code >= 400:
                r = final
        status = max(statuses)
    except httpx.TimeoutException:
        return Outcome(None, hang=True, crash=service.dead, finding="no answer in 30 s")
    except (httpx.TransportError, OSError) as exc:
        time.sleep(0.5)
        return Outcome(None, dropped=True, crash=service.dead, finding=f"no answer: {type(exc).__name__}")
    out = Outcome(status)
    if 400 <= r.status_code < 500:
        out.problem_ok = problem_ok(r)
        if not out.problem_ok:
            out.finding = (
                f"a {r.status_code} that is no problem+json with a stable code: "
                f"{r.headers.get('content-type')} {r.text[:120]!r}"
            )
    if status >= 500:
        out.finding = f"{status}: {r.text[:200]!r}"
    if out.finding is None and a.check is not None:
        out.finding = a.check(final)
    out.crash = service.dead
    return out


@dataclass
class Tally:
    inputs: int = 0
    ok: int = 0
    client: int = 0
    server: int = 0
    hangs: int = 0
    dropped: int = 0
    crashes: int = 0
    problems: int = 0
    statuses: Counter = field(default_factory=Counter)


def setup(url: str, redis_url: str, broker_url: str | None = None) -> Context:
    """The terrain, a plan and a finished job that the corpus refers to."""
    with httpx.Client(timeout=60, headers=HEADERS) as c:
        tid = c.post(url + "/v1/terrains", json={"heights_m": hilly_heights().tolist()}).json()["terrain_id"]
        pid = c.post(url + "/v1/plans", json=plan_body(tid)).json()["plan_id"]
        job = c.post(url + "/v1/plans/batch", json={**batch_body(tid), "async": True}).json()["job_id"]
        ctx = Context(url, redis_url, tid, pid, job)
        if broker_url:
            assert c.post(
                broker_url + "/v1/terrains", json={"heights_m": hilly_heights().tolist()}
            ).status_code in (200, 201)
            ctx.broker_url = broker_url
            ctx.broker_job_id = c.post(
                broker_url + "/v1/plans/batch", json={**batch_body(tid), "async": True}
            ).json()["job_id"]
            client = redis_client(redis_url)
            try:
                ctx.broker_job_record = client.hgetall(keys.job_key(ctx.broker_job_id))
            finally:
                client.close()
    return ctx


def service_env(redis_url: str, broker: bool = False) -> dict[str, str]:
    env = {
        "DOWNWIND_REDIS_URL": redis_url,
        "DOWNWIND_API_KEYS": f"tenant_a:{API_KEY}",
        "DOWNWIND_RATE_LIMIT": "",
        "DOWNWIND_AUTH_FAIL_LIMIT": "",
        "DOWNWIND_WORKERS": "1",
        # A body that stops short of its Content-Length is answered 408 after this, inside HANG_S.
        "DOWNWIND_BODY_TIMEOUT_S": "5",
    }
    if broker:
        env["DOWNWIND_BROKER_URL"] = redis_url
    return env


def run(ctx: Context, service: Service, attacks: list[Attack], on_finding=None) -> dict[str, Tally]:
    tallies: dict[str, Tally] = {}
    with httpx.Client(timeout=HANG_S) as client:
        for a in attacks:
            t = tallies.setdefault(a.category, Tally())
            out = attack(client, service, ctx, a)
            t.inputs += 1
            if out.status is not None:
                t.statuses[out.status] += 1
                t.ok += out.status < 300
                t.client += 400 <= out.status < 500
                t.server += out.status >= 500
                t.problems += 400 <= out.status < 500 and out.problem_ok
            t.hangs += out.hang
            t.dropped += out.dropped
            if out.crash:
                t.crashes += 1
                service.start()
                ctx.url = service.url
            if out.finding and on_finding:
                on_finding(a, out)
    return tallies


class Redis:
    def __init__(self) -> None:
        self.port = free_port()
        args = [
            "redis-server",
            "--port",
            str(self.port),
            "--bind",
            "127.0.0.1",
            "--save",
            "",
            "--appendonly",
            "no",
        ]
        self.proc = subprocess.Popen(args, stdout=subprocess.DEVNULL)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                    return
            except OSError:
                time.sleep(0.05)
        raise RuntimeError("redis-server did not start")

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--every", type=int, default=1, help="every n-th attack of each category (default: all)"
    )
    parser.add_argument("--only", default=None, help="only the categories whose name contains this")
    args = parser.parse_args()
    redis = Redis()
    service = Service(service_env(redis.url))
    broker = Service(service_env(redis.url, broker=True))
    findings: list[str] = []
    try:
        ctx = setup(service.url, redis.url, broker.url)
        attacks = [a for a in corpus(ctx, args.every) if args.only is None or args.only in a.category]
        began = time.perf_counter()

        def note(a: Attack, out: Outcome) -> None:
            findings.append(f"- {a.category}: {a.name}: {out.finding}")
            print(findings[-1], file=sys.stderr, flush=True)

        tallies = run(ctx, service, attacks, note)
        took = time.perf_counter() - began
    finally:
        service.stop()
        broker.stop()
        redis.kill()
    cols = ["category", "inputs", "2xx", "4xx", "5xx", "hangs", "dropped", "crashes", "problem+json"]
    print("| " + " | ".join(cols) + " |")
    print("|---|" + "---:|" * (len(cols) - 1))
    total = Tally()

    def row(name: str, t: Tally) -> str:
        cells = [
            t.inputs,
            t.ok,
            t.client,
            t.server,
            t.hangs,
            t.dropped,
            t.crashes,
            f"{t.problems}/{t.client}",
        ]
        return "| " + " | ".join([name, *map(str, cells)]) + " |"

    for name, t in tallies.items():
        print(row(name, t))
        for f in ("inputs", "ok", "client", "server", "hangs", "dropped", "crashes", "problems"):
            setattr(total, f, getattr(total, f) + getattr(t, f))
    print(row("**all**", total))
    t = total
    print(f"\n{t.inputs} inputs in {took:.0f} s; {len(findings)} findings" + (":" if findings else "."))
    for f in findings:
        print(f)


if __name__ == "__main__":
    main()
