"""The packages import each other without cycles, counting imports inside functions too (an import
moved into a function to dodge a cycle is the cycle still there)."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("core", "service")


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports anywhere in its source (``from core import kernel``
    imports ``core.kernel``, not the package)."""
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                submodules = {f"{node.module}.{a.name}" for a in node.names} & modules.keys()
                deps |= submodules or ({node.module} & modules.keys())
                if submodules != {f"{node.module}.{a.name}" for a in node.names}:
                    deps |= {node.module} & modules.keys()
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names} & modules.keys()
        graph[name] = deps - {name}
    return graph


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's algorithm: the components with more than one module are the cycles."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_checker_finds_a_cycle() -> None:
    assert strongly_connected({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles() -> None:
    graph = import_graph()
    assert "service.execution.process" in graph and "core.kernel" in graph["core.planner"]
    assert strongly_connected(graph) == []


def test_the_core_imports_no_web_store_or_schema_library() -> None:
    """core/ is a pure library: no FastAPI, no Redis, no pydantic."""
    for path in sorted((ROOT / "core").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert name.split(".")[0] not in ("fastapi", "redis", "pydantic", "starlette", "service"), (
                    path.name,
                    name,
                )


#: What a planner process must not load to serve plans on uploaded terrains: the web framework, the
#: settings, Redis and the GeoTIFF stack are the API's (or a region's) and cost a second of start-up.
PLANNER_FORBIDDEN = (
    "fastapi",
    "starlette",
    "uvicorn",
    "pydantic_settings",
    "redis",
    "rasterio",
    "pyproj",
    "boto3",
)


def _top_packages_loaded_by(statement: str) -> list[str]:
    """The top-level packages a fresh interpreter has loaded after running ``statement``."""
    code = f"import sys; {statement}; print(' '.join(sorted({{m.split('.')[0] for m in sys.modules}})))"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *sys.path])
    return subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, check=True
    ).stdout.split()


def test_a_planner_process_imports_only_the_core_and_the_task_types() -> None:
    """``service.execution.process`` (what a spawned planner imports: its initializer, its probe, its
    runner) loads the core, numpy, numba and the task types, not the API's libraries."""
    loaded = _top_packages_loaded_by("import service.execution.process")
    assert "numba" in loaded and "core" in loaded
    assert sorted(set(loaded) & set(PLANNER_FORBIDDEN)) == []


def test_the_pool_spawns_its_first_planner_before_the_core_is_imported() -> None:
    """``python -m service`` (whose top level a spawned planner runs too) and the pool load neither the
    core nor numba, so the first planner process starts before the API imports them."""
    loaded = _top_packages_loaded_by("import service.__main__, service.execution.pool")
    assert "service" in loaded
    assert sorted(set(loaded) & {"core", "numba", "numpy", "uvicorn", "fastapi"}) == []
