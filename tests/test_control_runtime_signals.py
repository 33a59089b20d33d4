"""SIGTERM and SIGHUP stop `srlplan run` like Ctrl-C (issue 11 item 3), through the CLI:
on `--hardware sim` and on `robogami-serial` through `srlplan emulate` on a real pty, each
command its own process. The signal arrives while the loop ticks; the run must send the
hold before it exits, leave a complete log (stop and summary records) and no temporary
file, and exit 128 + the signal number."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from srlplan.control.config import default_controller_config
from srlplan.modules.arm import ArmModel
from srlplan.planner.plan import Plan, PlanChoice, plan_yaml
from srlplan.planner.schema import Region

ROOT = Path(__file__).resolve().parents[1]
CHEST = [[0.0, 0.0, 1.0, 0.19], [0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 1.3], [0.0, 0.0, 0.0, 1.0]]
MODULES = ["strong", "strong"]


@pytest.fixture(scope="module")
def plan(tmp_path_factory) -> Path:
    """An autonomous plan that holds its posture (no keep-orientation task)."""
    arm = ArmModel(placement="chest", modules=MODULES)
    p = Plan(srlplan=1, task="signals", body="average",
             chosen=PlanChoice(placement="chest", n=2, modules=MODULES, autonomy="autonomous",
                               rule="test", mount_pose=CHEST),
             regions=[Region.model_validate({
                 "name": "front", "kind": "non-collaborative", "frame": "wearer",
                 "shape": {"type": "sphere", "center_m": [0.45, 0.0, 1.3], "radius_m": 0.05}})],
             controller=default_controller_config(arm, "autonomous", {}))
    path = tmp_path_factory.mktemp("signals") / "plan.yaml"
    path.write_text(plan_yaml(p))
    return path


def _start_run(plan: Path, log: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "srlplan", "run", str(plan), "--duration", "0",
                             "--log", str(log), "--json", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)


def _wait_ticking(proc: subprocess.Popen, folder: Path, timeout: float = 120.0) -> None:
    """Until the run's temporary log has records on disk (the loop is ticking)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            return                               # ended on its own; the caller checks why
        tmp = [p for p in folder.iterdir() if p.suffix == ".tmp"]
        if tmp and tmp[0].stat().st_size > 0:
            time.sleep(0.3)
            return
        time.sleep(0.02)
    pytest.fail("the run never started ticking")


def _stop_and_check(proc: subprocess.Popen, log: Path, sig: int, name: str) -> tuple[float, dict]:
    t_kill = time.monotonic()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, out + err
    summary = json.loads(out[out.index("{"):])
    assert summary["stopped_by"] == name and summary["error"] is None, summary
    recs = [json.loads(x) for x in log.read_text().splitlines()]
    assert recs[0]["type"] == "header" and recs[-1]["type"] == "summary"
    assert recs[-1]["stopped_by"] == name and recs[-1]["ticks"] == summary["ticks"] > 0
    stop = recs[-2]
    assert stop["type"] == "stop" and stop["reason"] == name
    assert stop["requested_s"] <= stop["hold_sent_s"] <= stop["deactivated_s"]
    # the hold: the last safe position, zero velocity
    last_tick = [r for r in recs if r["type"] == "tick"][-1]
    assert stop["hold"]["dtheta_d"] == [0.0] * 6
    assert stop["hold"]["theta_d"] == last_tick["command"]["theta_d"]
    assert not [p for p in log.parent.iterdir() if p.name.endswith(".tmp")]
    return t_kill, stop


@pytest.mark.parametrize("sig, name", [(signal.SIGTERM, "sigterm"), (signal.SIGHUP, "sighup")])
def test_signal_stops_a_sim_run_holding(plan, tmp_path, sig, name):
    log = tmp_path / "run.jsonl"
    proc = _start_run(plan, log, "--hardware", "sim")
    try:
        _wait_ticking(proc, tmp_path)
        _, stop = _stop_and_check(proc, log, sig, name)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert stop["hold_sent_s"] - stop["requested_s"] < 0.5


class Emulator:
    """`srlplan emulate` in its own process (as tests/test_serial_e2e.py)."""

    def __init__(self, tmp: Path):
        self.link = tmp / "robogami"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "srlplan", "emulate", "--kinds", ",".join(MODULES),
             "--link", str(self.link), "--duration", "120", "--joystick", "still"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.path = self.proc.stdout.readline().strip()
        assert self.path.startswith("/dev/"), self.proc.stderr.read()

    def stop(self) -> list[tuple[str, float]]:
        """End the emulator; its last device events (kind, monotonic time)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        _, err = self.proc.communicate(timeout=20)
        line = next(x for x in err.splitlines() if x.startswith("emulator events:"))
        return [(m.group(1), float(m.group(2))) for m in re.finditer(r"(\w+)@([0-9.]+)", line)]


def test_sigterm_stops_a_serial_run_and_the_board_holds(plan, tmp_path):
    for attempt in range(2):
        folder = tmp_path / f"attempt{attempt}"
        folder.mkdir()
        emu = Emulator(folder)
        runs = folder / "runs"
        runs.mkdir()
        log = runs / "run.jsonl"
        proc = _start_run(plan, log, "--hardware", "robogami-serial", "--port", str(emu.link))
        try:
            _wait_ticking(proc, runs)
            if proc.poll() is not None and proc.returncode == 1 and attempt == 0:
                # the run faulted before the signal (a loaded machine: the emulator process
                # was descheduled, its states stopped, the host's 25 ms stale check tripped,
                # as it must): once more, with the same checks
                continue
            t_kill, _ = _stop_and_check(proc, log, signal.SIGTERM, "sigterm")
            t_exit = time.monotonic()
            break
        finally:
            if proc.poll() is None:
                proc.kill()
            events = emu.stop()
    # the board was told to hold (ENABLE off: it holds the measured position) after the
    # signal and before the run's process had exited; it was enabled before
    kinds = [k for k, _ in events]
    assert "enable" in kinds
    disable = [t for k, t in events if k == "disable" and t >= t_kill]
    assert disable and disable[0] <= t_exit, events
