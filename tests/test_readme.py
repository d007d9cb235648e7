"""The README is the front door: its settings table and commands must stay true."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from service.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_every_setting_is_documented():
    table = README[README.index("<!-- settings:start -->\n") + 24 : README.index("<!-- settings:end -->")]
    assert table.strip() == Settings.markdown_table(), "regenerate the table: Settings.markdown_table()"
    documented = set(re.findall(r"`(DOWNWIND_[A-Z_]+)`", README))
    declared = {f"DOWNWIND_{name.upper()}" for name in Settings.model_fields}
    assert declared - documented == set(), "settings missing from the README table"
    assert documented - declared - {"DOWNWIND_URL", "DOWNWIND_API_KEY", "DOWNWIND_PUBLISH_PORT"} == set()


def test_the_two_setup_commands_are_the_ci_command():
    ci = (ROOT / ".ci" / "run").read_text()
    assert 'pip install -e ".[test]" -e ./clients/python && python -m pytest -q' in README
    assert 'pip install -q -e ".[test]" -e ./clients/python && python -m pytest -q' in ci
    assert 'pip install -e . -e "./clients/python[plot]" && python -m service' in README


def test_readme_links_exist():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert pyproject["project"]["readme"] == "README.md"
    # Every link points into the repository: a clone anywhere has what the README cites.
    for target in re.findall(r"\]\(((?!http)[^)#]+)\)", README):
        assert not target.startswith("../"), f"README links outside the repository: {target}"
        assert (ROOT / target).exists(), f"README links to a missing {target}"
