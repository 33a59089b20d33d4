"""Record a run with the real runtime (sim arm, keyboard fed through a pipe), replay its
log with the replay interface through the same runtime, and compare (docs/runtime.md)."""

from __future__ import annotations

import json
import os

import numpy as np

from srlplan.backends.hardware.sim import SimArm
from srlplan.backends.interfaces.keyboard import KeyboardInterface
from srlplan.backends.interfaces.replay import ReplayInterface
from srlplan.compose import JsonlLog
from srlplan.control.config import default_controller_config
from srlplan.control.qp import QPController
from srlplan.control.runtime import Runtime
from srlplan.control.safety import SafetyFilter
from srlplan.modules.arm import ArmModel

ARM = ArmModel(placement="chest", modules=["strong", "strong"])


def _run(interface, options, log, duration):
    cfg = default_controller_config(ARM, "manual")
    dt = float(cfg.solver.dt)
    hw = SimArm(dt=dt, mount_pose=np.eye(4).tolist())
    return Runtime(ARM, QPController(cfg), hw, interface, SafetyFilter.from_config(cfg), dt=dt,
                   duration=duration, realtime=False, log=JsonlLog(log),
                   interface_options=options).run()


def _ticks(path):
    return [r for r in map(json.loads, path.read_text().splitlines()) if r["type"] == "tick"]


def test_replay_of_a_recorded_run_reproduces_it(tmp_path):
    rd, wr = os.pipe()
    try:
        os.write(wr, b"ww")  # +x for key_timeout_s, then hold
        first = _run(KeyboardInterface(fd=rd), {"key_timeout_s": 0.4, "linear_speed": 0.05},
                     tmp_path / "run1.jsonl", duration=0.6)
    finally:
        os.close(rd)
        os.close(wr)
    assert first.error is None and first.stopped_by == "duration"
    second = _run(ReplayInterface(), {"log": str(tmp_path / "run1.jsonl"), "blend_s": 0.0},
                  tmp_path / "run2.jsonl", duration=5.0)
    assert second.error is None and second.stopped_by == "interface"  # ended with the log
    a, b = _ticks(tmp_path / "run1.jsonl"), _ticks(tmp_path / "run2.jsonl")
    assert b[0]["interface"]["kind"] == "joint_position"
    cmd_a = np.array([r["command"]["theta_d"] for r in a])
    cmd_b = np.array([r["command"]["theta_d"] for r in b])[:len(a)]
    meas_a = np.array([r["measured"]["theta"] for r in a])
    meas_b = np.array([r["measured"]["theta"] for r in b])[:len(a)]
    assert np.abs(cmd_a[-1] - cmd_a[0]).max() > 0.1  # the recorded run did move
    assert np.abs(cmd_a - cmd_b).max() < 0.02  # rad: the replay follows it through the QP
    assert np.abs(meas_a - meas_b).max() < 0.02
