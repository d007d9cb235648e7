"""Contract tests: the client's own models and request bodies against the
service's published /openapi.json, and a client generated from that schema
by openapi-python-client (a generator no one here wrote) planning a transit."""

from __future__ import annotations

import importlib
import json
import shutil
import subprocess
import sys
import types
import typing
from pathlib import Path
from typing import Any

import downwind_client as dw
import pytest
from downwind_client import _models

from tests.clients.support import CURL_DIR, service_importable

pytestmark = pytest.mark.skipif(service_importable() is not None, reason=str(service_importable()))


def _resolve(spec: dict, schema: dict) -> dict:
    """Follow $ref, and take the non-null branch of ``X | None``."""
    while True:
        if "$ref" in schema:
            schema = spec["components"]["schemas"][schema["$ref"].rsplit("/", 1)[1]]
        elif "anyOf" in schema:
            branches = [s for s in schema["anyOf"] if s.get("type") != "null"]
            if len(branches) != 1:
                return schema
            schema = branches[0]
        elif schema.get("type") == "array" and "items" in schema:
            schema = schema["items"]
        else:
            return schema


def _typeddict_in(annotation: Any) -> type | None:
    """The TypedDict inside ``T``, ``list[T]`` or ``T | None``, if any."""
    if typing.is_typeddict(annotation):
        return annotation
    for arg in typing.get_args(annotation):
        found = _typeddict_in(arg)
        if found is not None:
            return found
    return None


def _compare(spec: dict, td: type, schema: dict, where: str, seen: list[str]) -> None:
    schema = _resolve(spec, schema)
    props = set(schema.get("properties", {}))
    hints = typing.get_type_hints(td)
    assert set(hints) == props, (
        f"{where} ({td.__name__}): client-only {sorted(set(hints) - props)}, "
        f"service-only {sorted(props - set(hints))}"
    )
    seen.append(td.__name__)
    for key, annotation in hints.items():
        nested = _typeddict_in(annotation)
        if nested is not None:
            _compare(spec, nested, schema["properties"][key], f"{where}.{key}", seen)


RESPONSES = [
    ("/v1/terrains", "post", "201", _models.TerrainInfo),
    ("/v1/terrains/{terrain_id}", "get", "200", _models.TerrainInfo),
    ("/v1/plans", "post", "200", _models.Plan),
    ("/v1/plans/{plan_id}", "get", "200", _models.Plan),
    ("/v1/wind/estimate", "post", "200", _models.WindEstimate),
    ("/v1/winds", "post", "201", _models.WindFieldInfo),
    ("/v1/winds/{wind_id}", "get", "200", _models.WindFieldInfo),
    ("/healthz", "get", "200", _models.Health),
]


@pytest.mark.parametrize(
    ("path", "method", "status", "td"), RESPONSES, ids=[f"{m.upper()} {p}" for p, m, _, _ in RESPONSES]
)
def test_response_models_match_schema(
    service_openapi: dict, path: str, method: str, status: str, td: type
) -> None:
    op = service_openapi["paths"][path][method]
    schema = op["responses"][status]["content"]["application/json"]["schema"]
    seen: list[str] = []
    _compare(service_openapi, td, schema, f"{method.upper()} {path} {status}", seen)
    assert seen[0] == td.__name__


def _request_schema(spec: dict, path: str) -> dict:
    return _resolve(spec, spec["paths"][path]["post"]["requestBody"]["content"]["application/json"]["schema"])


def test_plan_body_fields_exist(service_openapi: dict) -> None:
    body = dw.plan_body(
        "t_1",
        (0, 0, 0),
        (1, 1, 1),
        wind="0:1,1,1",
        shear="log:0.03",
        lambdas=(0.5, 0.5),
        objective="time",
        heuristic="admissible",
        wind_cost="energy_scaled",
        neighborhood="full26",
        flight_model="paper",
        airspeed_mps=6,
        r1_j_per_m=1,
        r2_j_per_m=2,
        power_w=3,
        aircraft={
            "profile": "zeng2019_quad",
            "airspeed_select": "time",
            "mass_kg": 4.0,
            "rotor": {"blade_profile_power_w": 80.0},
            "power_curve": [[5, 300], [10, 350]],
            "max_climb_mps": 2.5,
            "max_descent_mps": 1.5,
            "battery_wh": 100.0,
            "reserve_pct": 20.0,
        },
        compare_classic=True,
        path="voxels",
    )
    schema = _request_schema(service_openapi, "/v1/plans")
    assert set(body) <= set(schema["properties"]), set(body) - set(schema["properties"])
    aircraft = _resolve(service_openapi, schema["properties"]["aircraft"])
    assert set(body["aircraft"]) == set(aircraft["properties"])
    weights = _resolve(service_openapi, schema["properties"]["weights"])
    assert set(body["weights"]) == set(weights["properties"])
    wind = _resolve(service_openapi, schema["properties"]["wind"])
    field = dw.plan_body("t_1", (0, 0, 0), (1, 1, 1), wind_id="w_1", depart_at="2026-06-01T10:00:00Z")["wind"]
    assert set(body["wind"]) | set(field) == set(wind["properties"])
    shear = _resolve(service_openapi, wind["properties"]["shear"])
    assert set(body["wind"]["shear"]) <= set(shear["properties"]) and body["wind"]["shear"]["z0_m"] == 0.03
    sample = _resolve(service_openapi, wind["properties"]["samples"])
    assert set(body["wind"]["samples"][0]) | {"speed_mps", "from_deg"} == set(sample["properties"])
    forecast = dw.plan_body("t_1", (0, 0, 0), (1, 1, 1), wind="0:5@270;600:8@250")["wind"]["samples"]
    assert forecast[1] == {"t_s": 600.0, "speed_mps": 8.0, "from_deg": 250.0}
    assert set(forecast[0]) | {"vector_mps"} == set(sample["properties"])
    # Every choice the CLI offers is one the service accepts.
    from downwind_client.cli import build_parser

    plan_parser = build_parser()._subparsers._group_actions[0].choices["plan"]
    for action in plan_parser._actions:
        field = action.dest if action.dest in schema["properties"] else None
        if action.choices and field:
            allowed = _resolve(service_openapi, schema["properties"][field]).get("enum")
            assert set(action.choices) == set(allowed), (field, action.choices, allowed)


def test_terrain_and_telemetry_bodies(service_openapi: dict) -> None:
    terrain = _request_schema(service_openapi, "/v1/terrains")
    params = dw._bodies.voxel_params(1, 1, 1, 1, "paper", 1)
    assert {"heights_m", "nofly", *params} == set(terrain["properties"])  # nofly: upload_terrain_file(nofly=)
    est = _request_schema(service_openapi, "/v1/wind/estimate")
    assert set(est["properties"]) == {"samples", "bin_s"}
    sample = _resolve(service_openapi, est["properties"]["samples"])
    assert set(typing.get_type_hints(_models.TelemetrySample)) == set(sample["properties"])


def test_problem_codes_are_one_table(service_openapi: dict) -> None:
    """The service's table of codes, the client's classes, docs/api.md and the OpenAPI document agree."""
    from service.errors import CODES, codes_markdown

    assert set(dw.ERROR_CLASSES) == set(CODES), "a client class per code the service sends, and no other"
    for code, entry in CODES.items():
        assert dw.ERROR_CLASSES[code].status == entry.status, code
    api_md = (Path(__file__).resolve().parents[2] / "docs" / "api.md").read_text()
    assert codes_markdown() in api_md, (
        "docs/api.md's code table: regenerate it from service.errors.codes_markdown()"
    )
    declared = {
        int(status): resp["description"]
        for path in service_openapi["paths"].values()
        for op in path.values()
        for status, resp in op.get("responses", {}).items()
        if status.isdigit() and int(status) >= 400 and "problem+json" in str(resp.get("content"))
    }
    for status, description in declared.items():
        for code, entry in CODES.items():
            if entry.status == status:
                assert f"`{code}`" in description, (status, code)


# -- a generated client ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory, service_openapi: dict) -> types.ModuleType:
    exe = shutil.which("openapi-python-client")
    if exe is None:
        pytest.skip("openapi-python-client is not installed (it is in the root [test] extra)")
    root = tmp_path_factory.mktemp("gen")
    (root / "openapi.json").write_text(json.dumps(service_openapi))
    # Our own package is called downwind_client; the generated one must not shadow it.
    (root / "cfg.yaml").write_text(
        "project_name_override: generated-downwind\npackage_name_override: generated_downwind\n"
    )
    proc = subprocess.run(
        [
            exe,
            "generate",
            "--path",
            str(root / "openapi.json"),
            "--config",
            str(root / "cfg.yaml"),
            "--output-path",
            str(root / "generated_downwind"),
            "--meta",
            "none",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Warning" not in proc.stdout + proc.stderr, proc.stdout + proc.stderr
    sys.path.insert(0, str(root))
    try:
        yield importlib.import_module("generated_downwind")
    finally:
        sys.path.remove(str(root))
        for name in [
            m for m in sys.modules if m == "generated_downwind" or m.startswith("generated_downwind.")
        ]:
            del sys.modules[name]


def test_generated_client_plans(generated: types.ModuleType, service_url: str) -> None:
    api = importlib.import_module("generated_downwind.api")
    models = importlib.import_module("generated_downwind.models")

    def op(tag: str, prefix: str):
        pkg = Path(api.__file__).parent / tag
        (name,) = [p.stem for p in pkg.glob(f"{prefix}*.py")]
        return importlib.import_module(f"generated_downwind.api.{tag}.{name}")

    client = generated.Client(base_url=service_url, raise_on_unexpected_status=True)
    body = json.loads((CURL_DIR / "terrain-paper-21.json").read_text())
    terrain = op("terrains", "create_terrain").sync(client=client, body=models.TerrainCreate.from_dict(body))
    assert isinstance(terrain, models.TerrainOut), terrain
    assert terrain.shape.nx == 21 and terrain.height_range_m == [0.0, 196.5]

    request = json.loads((CURL_DIR / "plan-variable-wind.json").read_text())
    request["terrain_id"] = terrain.terrain_id
    plan = op("plans", "create_plan").sync(client=client, body=models.PlanRequest.from_dict(request))
    assert isinstance(plan, models.PlanOut), plan
    assert plan.start.index == [4, 4, 7] and plan.goal.index == [19, 19, 14]
    assert plan.waypoints[-1].index == [19, 19, 14] and plan.metrics.flight_time_s > 0
    assert plan.classic is not None and plan.classic.savings_pct.time is not None

    # The generated client and ours read the same stored plan identically.
    again = op("plans", "get_plan").sync(client=client, plan_id=plan.plan_id)
    with dw.Client(service_url) as ours:
        assert again.to_dict()["metrics"] == ours.get_plan(plan.plan_id)["metrics"]

    problem = op("plans", "create_plan").sync_detailed(
        client=client, body=models.PlanRequest.from_dict({**request, "start": {"index": [4, 4, 0]}})
    )
    assert problem.status_code == 422 and json.loads(problem.content)["code"] == "start_blocked"


def test_generated_client_uploads_a_dem_as_multipart(generated: types.ModuleType, service_url: str) -> None:
    """The multipart DEM upload is the second media type of POST /v1/terrains, and the generated
    client sends it: an ESRI ASCII grid (rows north first) comes back as the height field it holds."""
    import io

    api = importlib.import_module("generated_downwind.api")
    models = importlib.import_module("generated_downwind.models")
    gtypes = importlib.import_module("generated_downwind.types")
    (name,) = [p.stem for p in (Path(api.__file__).parent / "terrains").glob("create_terrain*.py")]
    create = importlib.import_module(f"generated_downwind.api.terrains.{name}")

    north_first = [[30, 30, 30, 30, 30], [0, 0, 0, 0, 0], [0, 10, 20, 10, 0], [0, 0, 0, 0, 0]]
    grid = "ncols 5\nnrows 4\nxllcenter 0\nyllcenter 0\ncellsize 10\nnodata_value -9999\n" + "\n".join(
        " ".join(str(v) for v in row) for row in north_first
    )
    upload = models.TerrainUpload(
        file=gtypes.File(payload=io.BytesIO(grid.encode()), file_name="dem.asc", mime_type="text/plain"),
        max_agl_m=60.0,
    )
    client = generated.Client(base_url=service_url, raise_on_unexpected_status=True)
    terrain = create.sync(client=client, body=upload)
    assert isinstance(terrain, models.TerrainOut), terrain
    assert (terrain.shape.nx, terrain.shape.ny) == (5, 4) and terrain.height_range_m == [0.0, 30.0]
    with dw.Client(service_url) as ours:
        assert ours.get_terrain_heights(terrain.terrain_id) == [
            list(map(float, r)) for r in north_first[::-1]
        ]

    plans = Path(api.__file__).parent / "plans"
    (plan_name,) = [p.stem for p in plans.glob("create_plan*.py")]
    create_plan = importlib.import_module(f"generated_downwind.api.plans.{plan_name}")
    request = {"terrain_id": terrain.terrain_id, "start": {"index": [0, 1, 3]}, "goal": {"index": [4, 1, 3]}}
    plan = create_plan.sync(client=client, body=models.PlanRequest.from_dict(request))
    assert isinstance(plan, models.PlanOut), plan
    assert plan.waypoints[0].index == [0, 1, 3] and plan.waypoints[-1].index == [4, 1, 3]
