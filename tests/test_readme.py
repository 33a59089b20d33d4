"""The README's set-up commands, as `.ci/run` reads them, install what the tests need."""

from __future__ import annotations

import shlex
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RULE = r'/^## /{inside = ($0 ~ /^## Set-up/)} inside && /^    [^ ]/{sub(/^    /, ""); print}'


def _setup_commands() -> list[str]:
    """The same rule as .ci/run: the first two indented lines of README's '## Set-up'."""
    out = subprocess.run(["awk", RULE, str(ROOT / "README.md")],
                         capture_output=True, text=True, check=True).stdout
    return out.splitlines()[:2]


def test_ci_runs_the_readme_commands_and_they_install_every_example_plugin():
    install, test = _setup_commands()
    assert test == "python -m pytest"
    words = shlex.split(install.split("&&")[0])
    assert words[:2] == ["pip", "install"]
    editable = {words[i + 1] for i, w in enumerate(words) if w == "-e"}
    plugins = {f"plugins/{p.name}" for p in (ROOT / "plugins").iterdir() if (p / "pyproject.toml").is_file()}
    assert plugins and plugins <= editable, f"the README's install command misses {plugins - editable}"
    assert ".[dev]" in editable
    ci = (ROOT / ".ci" / "run").read_text()
    assert "python -m venv" in ci and RULE in ci
