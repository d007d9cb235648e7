"""The README's "Try it" runs as written: every ```bash and ```python block of the section, in order,
in one shell, against a live ``python -m service`` on a free port.

Nothing in the blocks is rewritten but the port of the second service that the region block starts
(8001 there): the blocks read the first service's address from ``DOWNWIND_URL``, which this test sets.
They run in a scratch folder that links the repository's ``clients``, ``data`` and ``examples``, so the
files they write (plan.json, plan.png, results.csv, ...) land there and not in the checkout.  The
second service gets ``DOWNWIND_WORKERS=1`` through the environment, to spare the shared cores.
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.clients.support import live_service, service_importable
from tests.conftest import free_port

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
REGION_PORT = "8001"  # the second service's port as the README writes it
PYTHON_END = "README_PYTHON_BLOCK_END"

pytestmark = pytest.mark.skipif(service_importable() is not None, reason=str(service_importable()))


def try_it_section() -> str:
    """The README from "## Try it" to the next second-level heading."""
    start = README.index("\n## Try it\n")
    end = README.index("\n## ", start + 1)
    return README[start:end]


def try_it_blocks() -> list[tuple[str, str]]:
    """Each ```bash or ```python block of "Try it" as (language, code), in the README's order."""
    return re.findall(r"^```(bash|python)\n(.*?)^```$", try_it_section(), re.M | re.S)


def shell_script(blocks: list[tuple[str, str]], region_port: int) -> str:
    """One bash script running the blocks in order: a python block through ``python -`` with a quoted
    here-document (so the shell expands nothing in it), each block announced on stderr."""
    parts = ["set -euo pipefail"]
    for n, (lang, code) in enumerate(blocks, start=1):
        assert PYTHON_END not in code
        parts.append(f"echo '--- README Try it, block {n} ({lang})' >&2")
        parts.append(code if lang == "bash" else f"python - <<'{PYTHON_END}'\n{code}{PYTHON_END}")
    script = "\n".join(parts) + "\n"
    assert len(re.findall(rf"\b{REGION_PORT}\b", script)) >= 2, "the region block no longer uses port 8001"
    return re.sub(rf"\b{REGION_PORT}\b", str(region_port), script)


def test_try_it_has_the_blocks_it_should() -> None:
    blocks = try_it_blocks()
    languages = [lang for lang, _ in blocks]
    assert "python" in languages and languages.count("bash") >= 6, languages
    text = "\n".join(code for _, code in blocks)
    # Nothing left for the reader to fill in: ids come from earlier commands' answers.
    assert "t_..." not in text and "p_..." not in text
    # The first service is addressed through $DOWNWIND_URL only (comments may name its default).
    code = "\n".join(line.split("  #")[0] for line in text.splitlines())
    code = code.replace('"${DOWNWIND_URL:-http://127.0.0.1:8000}"', "")
    assert "localhost:8000" not in code and "127.0.0.1:8000" not in code, "use $DOWNWIND_URL"


def test_try_it_runs_as_written(tmp_path: Path) -> None:
    assert shutil.which("downwind", path=str(Path(sys.executable).parent)) or shutil.which("downwind"), (
        "the downwind command is not installed: pip install -e ./clients/python"
    )
    for name in ("clients", "data", "examples"):
        (tmp_path / name).symlink_to(ROOT / name)
    script = tmp_path / "try_it.sh"
    script.write_text(shell_script(try_it_blocks(), free_port()))

    with live_service() as url:
        env = {k: v for k, v in os.environ.items() if not k.startswith("DOWNWIND_")}
        env.update({"DOWNWIND_URL": url, "DOWNWIND_WORKERS": "1"})
        env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
        env["PYTHONPATH"] = os.pathsep.join(
            [str(ROOT), str(ROOT / "clients" / "python" / "src"), env.get("PYTHONPATH", "")]
        )
        proc = subprocess.Popen(
            ["bash", str(script)],
            cwd=tmp_path,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,  # its own process group: the region's service goes with it
        )
        try:
            out, err = proc.communicate(timeout=170)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, err = proc.communicate()
            pytest.fail(f"the Try it blocks did not finish in 170 s:\n{err[-4000:]}")
        finally:
            try:
                os.killpg(proc.pid, signal.SIGTERM)  # whatever a failed block left running
            except ProcessLookupError:
                pass
    assert proc.returncode == 0, f"stdout:\n{out[-3000:]}\nstderr:\n{err[-5000:]}"

    # What the blocks made is what the README says they make.
    assert '"status":"ready"' in out.replace(" ", "")
    plan = json.loads((tmp_path / "plan.json").read_text())
    assert plan["objective"] == "time" and plan["classic"] is not None
    assert plan["start"]["index"] == [4, 4, 7] and plan["goal"]["index"] == [19, 19, 14]
    assert (tmp_path / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plan["plan_id"] in (tmp_path / "plan.html").read_text()
    with (tmp_path / "results.csv").open() as fh:
        results = list(csv.DictReader(fh))
    transits = (ROOT / "examples" / "transits.csv").read_text().splitlines()[1:]
    assert [r["id"] for r in results] == [line.split(",")[0] for line in transits]
    assert all(r["code"] == "" and r["plan_id"].startswith("p_") for r in results), results
    with (tmp_path / "matrix.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) == 4 * 4
    with (tmp_path / "matrix-airspeeds.csv").open() as fh:
        chosen = list(csv.DictReader(fh))
    assert len(chosen) == 4 * 4 and {r["airspeed_mps"] for r in chosen} <= {"", "6.0", "10.0", "14.0", "18.0"}
    assert all(float(r["energy_wh"]) > 0 for r in chosen if r["source"] != r["destination"]), chosen
    geojson = json.loads((tmp_path / "transit.geojson").read_text())
    assert geojson["type"] in ("Feature", "FeatureCollection")
    # The region's service answered its own requests, and was stopped by the block.
    assert '"region_id"' in out
