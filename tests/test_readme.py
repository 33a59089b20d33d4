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


def _session_lines() -> list[str]:
    """The indented lines of the README's 'A session from task to arm' block."""
    lines = (ROOT / "README.md").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("A session from task to arm"))
    block = []
    for line in lines[start + 2:]:
        if not line.startswith("    "):
            break
        block.append(line[4:])
    return block


def test_readme_session_runs_as_printed(tmp_path):
    """The README's session, line for line in bash, in a copy of tasks/; only the link path
    (so parallel runs do not collide) and the run durations (10 s -> 1 s) are changed."""
    import re
    import shutil

    lines = _session_lines()
    assert any("emulate --plan plan.yaml" in line for line in lines)
    for attempt in range(2):
        work = tmp_path / f"attempt{attempt}"
        shutil.copytree(ROOT / "tasks", work / "tasks")
        link = work / "robogami"
        # set -e stops at the first failing line; the trap ends the emulator then too
        script = "\n".join(["set -e", "trap 'kill $(jobs -p) 2>/dev/null || true' EXIT"] + [line.replace("/tmp/robogami", str(link))
                                         .replace("--duration 10", "--duration 1") for line in lines])
        proc = subprocess.run(["bash", "-c", script], cwd=work, capture_output=True, text=True,
                              timeout=600, stdin=subprocess.DEVNULL)
        # Once more only if it failed while the emulator process itself was descheduled
        # > 20 ms (a loaded machine; as in tests/test_serial_e2e.py): the host's stale-state
        # check trips then, as it must.
        gap = re.search(r"max loop gap ([0-9.]+) ms", proc.stderr)
        if proc.returncode == 0 or attempt or gap is None or float(gap.group(1)) <= 20.0:
            break
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "Wear the arm on the chest with n = 2" in proc.stdout
    assert proc.stdout.count("stopped by duration") == 2, proc.stdout[-3000:]
    assert f"--port {link}" in proc.stderr   # emulate --plan printed the matching run command
    assert "emulating 2 modules (strong, strong)" in proc.stderr
    assert (work / "plan.run.jsonl").is_file()
