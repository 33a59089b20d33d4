"""End to end over a real pty: `srlplan emulate` + `srlplan run --hardware robogami-serial --port`.

The plan is made the user's way (`srlplan solve tasks/floor_pick.yaml`: a manual plan, so the
run uses the joystick interface, fed by the emulator's scripted joystick through the serial
link). Each command runs as its own process, like a user at two terminals.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from emulator_proc import Emulator as EmulatorProcess

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def plan(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("serial_e2e") / "plan.yaml"
    proc = subprocess.run([sys.executable, "-m", "srlplan", "solve",
                           str(ROOT / "tasks" / "floor_pick.yaml"), "--out", str(out)],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0 and out.is_file(), proc.stderr[-2000:]
    return out


def _modules(plan: Path) -> list[str]:
    return list(yaml.safe_load(plan.read_text())["chosen"]["modules"])


def Emulator(tmp: Path, kinds: list[str], *extra: str) -> EmulatorProcess:
    """An emulated arm of the module ``kinds`` for up to 60 s."""
    return EmulatorProcess(tmp / "robogami", "--kinds", ",".join(kinds), *extra)


def _run(plan: Path, port: Path, *args: str, timeout: float = 300):
    return subprocess.run([sys.executable, "-m", "srlplan", "run", str(plan), "--hardware",
                           "robogami-serial", "--port", str(port), "--json", *args],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _summary(stdout: str) -> dict:
    return json.loads(stdout[stdout.index("{"):])


def _emulator_stalled(err: str, limit_s: float = 0.020) -> bool:
    """Did the emulator process report a loop gap above ``limit_s`` (it was descheduled)?"""
    m = re.search(r"max loop gap ([0-9.]+) ms", err)
    return m is not None and float(m.group(1)) > 1e3 * limit_s


def test_run_plan_over_the_pty(plan, tmp_path):
    log = tmp_path / "run.jsonl"
    for attempt in range(2):
        emu = Emulator(tmp_path, _modules(plan), "--joystick", "sine")
        try:
            proc = _run(plan, emu.link, "--duration", "1.5", "--log", str(log))
        finally:
            err = emu.stop()
        # Once more only if the run faulted while the emulator process itself was
        # descheduled > 20 ms (a loaded machine: its states stop, the host's 25 ms stale
        # check trips, as it must); the re-run has to pass with the same checks.
        if proc.returncode == 0 or attempt or not _emulator_stalled(err):
            break
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    s = _summary(proc.stdout)
    assert s["error"] is None and s["stopped_by"] == "duration", s
    assert s["ticks"] >= 290
    recs = [json.loads(x) for x in log.read_text().splitlines()]
    assert recs[0]["hardware"] == "robogami-serial" and recs[0]["interface"] == "joystick"
    ticks = [r for r in recs if r["type"] == "tick"]
    lo, hi = math.radians(5.0), math.radians(85.0)
    for r in ticks:
        assert r["measured"]["fault"] is None
        assert all(lo - 1e-9 <= v <= hi + 1e-9 for v in r["command"]["theta_d"])
    # the scripted joystick moved the arm through the serial link
    first, last = ticks[0]["measured"]["theta"], ticks[-1]["measured"]["theta"]
    assert max(abs(a - b) for a, b in zip(first, last)) > math.radians(1.0)
    assert "commands" in err and " 0 commands" not in err


def test_unplugging_mid_run_faults_and_holds(plan, tmp_path):
    emu = Emulator(tmp_path, _modules(plan), "--joystick", "still")
    log = tmp_path / "unplug.jsonl"
    proc = subprocess.Popen([sys.executable, "-m", "srlplan", "run", str(plan), "--hardware",
                             "robogami-serial", "--port", str(emu.link), "--json",
                             "--duration", "20", "--log", str(log)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:   # wait until the run ticks
            if any(p.name.startswith((".unplug", "unplug")) for p in tmp_path.iterdir()):
                break
            time.sleep(0.05)
        time.sleep(1.0)
        emu.stop()                            # the emulator closes the pty: the cable is out
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    s = _summary(out)
    assert s["stopped_by"] == "fault", s
    assert "LINK_LOST" in (s["error"] or ""), s
    assert json.loads(log.read_text().splitlines()[-1])["type"] == "summary"   # log complete


def test_stale_state_mid_run_stops_the_run(plan, tmp_path):
    """`srlplan emulate --fault stale_state --fault-at 0.5`: the device stops reporting; the
    host faults STATE_STALE and the run ends holding (the device applies the stop)."""
    emu = Emulator(tmp_path, _modules(plan), "--joystick", "still", "--fault", "stale_state",
                   "--fault-at", "0.5")
    try:
        proc = _run(plan, emu.link, "--duration", "10")
    finally:
        err = emu.stop()
    s = _summary(proc.stdout)
    assert s["stopped_by"] == "fault" and "STATE_STALE" in (s["error"] or ""), s
    assert s["sim_time_s"] < 2.0
    assert "stale_state 0.5 s after enable" in err


def test_emulate_rejects_an_unknown_fault(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "srlplan", "emulate", "--fault", "meteor",
                           "--duration", "0"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "[fault]" in proc.stderr


def test_wrong_arm_is_a_user_error(plan, tmp_path):
    emu = Emulator(tmp_path, ["strong"] * (len(_modules(plan)) - 1))
    try:
        proc = _run(plan, emu.link, "--duration", "0.5")
    finally:
        emu.stop()
    assert proc.returncode == 2, proc.stderr
    assert "[modules]" in proc.stderr and "motors" in proc.stderr
