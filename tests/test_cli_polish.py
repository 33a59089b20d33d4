"""The first hour of a new user (issue 10, items 2-4), through the CLI: files of the wrong
kind are named with the command that takes them, help texts keep their units, flags
read plainly, there is a --version, commands say what they wrote, outputs respect the
umask, lockstep runs report no deadline overruns, the emulator takes its arm from a plan."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest

from srlplan.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
CUP = ROOT / "tasks" / "cup.yaml"
DAY = ROOT / "tasks" / "day_kitchen.yaml"
BODY = ROOT / "bodies" / "average.yaml"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    """A plan and a day plan made the user's way (`srlplan solve ... --out`)."""
    d = tmp_path_factory.mktemp("plans")
    for task, name in ((CUP, "plan.yaml"), (DAY, "day.yaml")):
        proc = subprocess.run([sys.executable, "-m", "srlplan", "solve", str(task), "--out",
                               str(d / name)], capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
    return d / "plan.yaml", d / "day.yaml"


@pytest.mark.parametrize("argv, kind, advice", [
    (["run", CUP], "task", "make a plan with `srlplan solve {f} --out plan.yaml`"),
    (["solve", BODY], "body", "analyse it with `srlplan analyze --body {f}`"),
    (["analyze", "--body", CUP], "task", "`srlplan solve {f} --out plan.yaml`"),
    (["emulate", "--plan", DAY], "day", "plan the day with `srlplan solve {f} --out"),
    (["solve", "--day", CUP], "task", "make a plan with"),
    (["run", DAY], "day", "plan the day with"),
    (["run", BODY], "body", "srlplan analyze --body"),
])
def test_a_file_of_the_wrong_kind_is_named_with_the_command_that_takes_it(capsys, argv, kind,
                                                                          advice):
    code, out, err = run(capsys, *argv)
    f = next(a for a in argv if isinstance(a, Path))
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1, err
    assert f"this is a {kind} file" in err and advice.format(f=f) in err, err
    assert "required field is missing" not in err


def test_plans_given_where_tasks_go_and_day_plans_given_to_run(capsys, plans):
    plan, day = plans
    code, _, err = run(capsys, "solve", plan)
    assert code == 2 and "this is a plan file" in err and f"srlplan run {plan}" in err
    code, _, err = run(capsys, "run", day, "--no-log")
    assert code == 2 and "this is a day plan file" in err
    code, _, err = run(capsys, "analyze", "--body", plan)
    assert code == 2 and "this is a plan file" in err


@pytest.mark.parametrize("command", ["analyze", "solve", "schema", "run", "experiment",
                                     "emulate", "plugins"])
def test_help_keeps_units_and_shows_flags_without_a_type(command, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "250")
    code, out, _ = run(capsys, command, "--help")
    assert code == 0 and "Usage: " in out
    assert "<bool>" not in out
    out = " ".join(out.split())  # help wraps lines
    if command == "emulate":
        assert "Command deadline [ms] (5-50)." in out
        assert "Initial motor angles [deg]." in out
        assert "waypoints [[t, a1, a2, a3] deg]" in out
    if command == "run":  # where the default log goes, stated before a 3 MB file appears
        assert "logged by default to PLAN.run.jsonl beside the plan file" in out


def test_version(capsys):
    code, out, _ = run(capsys, "--version")
    assert code == 0 and out.strip() == f"srlplan {version('srlplan')}"


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o027, 0o640), (0o077, 0o600)])
def test_plan_files_respect_the_umask(capsys, tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        code, out, _ = run(capsys, "solve", CUP, "--out", tmp_path / "plan.yaml")
    finally:
        os.umask(old)
    assert code == 0 and f"plan written to {tmp_path / 'plan.yaml'}" in " ".join(out.split())
    assert (tmp_path / "plan.yaml").stat().st_mode & 0o777 == mode
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]  # atomic: no leftovers


def test_analyze_says_where_it_wrote(capsys, tmp_path):
    code, out, err = run(capsys, "analyze", "--json", "--modules", "2", "--placements", "chest",
                         "--plot", tmp_path / "figs", "--view", tmp_path / "v.glb")
    assert code == 0 and out.lstrip().startswith("{")   # stdout stays one JSON object
    assert f"{tmp_path / 'figs' / 'fig2b.png'}, {tmp_path / 'figs' / 'fig2c.png'}" in err
    assert f"3-D view written: {tmp_path / 'v.glb'}" in err


def test_day_plan_says_where_and_explains_the_change_column(capsys, tmp_path, plans):
    out_file = tmp_path / "day.yaml"
    code, out, _ = run(capsys, "solve", DAY, "--out", out_file)
    flat = " ".join(out.split())
    assert code == 0 and out_file.is_file()
    assert f"day plan written to {out_file}" in flat
    assert "change: what to do before the task: 'set up' the first configuration; 'move'" in flat
    assert re.search(r"move \+1", out)  # the column it explains


def test_lockstep_runs_report_no_deadline_overruns(capsys, plans):
    plan, _ = plans
    code, out, _ = run(capsys, "run", plan, "--no-realtime", "--duration", "0.3", "--no-log")
    assert code == 0
    assert "deadline overruns: none possible (lockstep" in out
    code, out, _ = run(capsys, "run", plan, "--no-realtime", "--duration", "0.3", "--no-log",
                       "--json")
    import json

    summary = json.loads(out)
    assert summary["overruns"] == 0 and summary["realtime"] is False


def test_emulate_takes_the_arm_from_the_plan_and_prints_the_run_command(plans, tmp_path):
    plan, _ = plans
    link = tmp_path / "robogami"
    proc = subprocess.run([sys.executable, "-m", "srlplan", "emulate", "--plan", str(plan),
                           "--link", str(link), "--duration", "0"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[0].startswith("/dev/pts/")
    assert "emulating 2 modules (strong, strong), 6 motors" in proc.stderr
    assert (f"run the plan on it: srlplan run {plan} --hardware robogami-serial --port {link} "
            "--observer board-imu" in proc.stderr)
    both = subprocess.run([sys.executable, "-m", "srlplan", "emulate", "--plan", str(plan),
                           "--modules", "3", "--duration", "0"],
                          capture_output=True, text=True, timeout=120)
    assert both.returncode == 2 and "--plan" in both.stderr and "not both" in both.stderr


def test_qp_benchmark_without_the_bench_extra_names_it():
    code = ("import runpy, sys; sys.modules['pink'] = None; "
            "sys.argv = ['benchmarks/qp.py', '--n', '1', '--ticks', '10']; "
            "runpy.run_path('benchmarks/qp.py', run_name='__main__')")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert "pip install -e '.[bench]'" in proc.stderr and "pink" in proc.stderr


def test_gitignore_covers_what_the_readme_session_writes():
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    for name in ("plan.yaml", "plan.run.jsonl", "tasks/cup.run.jsonl"):
        proc = subprocess.run(["git", "check-ignore", "-q", "--no-index", name], cwd=ROOT)
        assert proc.returncode == 0, f"{name} is not ignored by .gitignore"
