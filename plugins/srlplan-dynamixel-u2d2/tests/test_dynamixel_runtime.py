"""The plugin inside srlplan's runtime loop: QP -> safety filter -> dynamixel-u2d2 on an
emulated Protocol 2.0 bus, driven by the joystick-less keyboard interface through a pipe."""

from __future__ import annotations

import json
import os

import numpy as np

from srlplan.backends.interfaces.keyboard import KeyboardInterface
from srlplan.control.config import default_controller_config
from srlplan.control.qp import QPController
from srlplan.compose import JsonlLog, build_hardware
from srlplan.control.runtime import Runtime
from srlplan.control.safety import SafetyFilter
from srlplan.modules.arm import ArmModel
from srlplan_dynamixel import DynamixelU2D2
from srlplan_dynamixel import control_table as ct

ARM = ArmModel(placement="chest", modules=["strong", "strong"])


def test_runtime_drives_the_emulated_servos_within_limits(tmp_path):
    cfg = default_controller_config(ARM, "manual")
    dt = float(cfg.solver.dt)
    hw = build_hardware("dynamixel-u2d2", {}, dt=dt, realtime=True, port="emulated")
    assert isinstance(hw, DynamixelU2D2)
    rd, wr = os.pipe()
    try:
        os.write(wr, b"r")  # +z
        summary = Runtime(ARM, QPController(cfg), hw, KeyboardInterface(fd=rd),
                          SafetyFilter.from_config(cfg), dt=dt, duration=0.5, realtime=True,
                          log=JsonlLog(tmp_path / "run.jsonl"),
                          interface_options={"key_timeout_s": 1.0, "linear_speed": 0.05}).run()
    finally:
        os.close(rd)
        os.close(wr)
    assert summary.error is None and summary.stopped_by == "duration"
    ticks = [r for r in map(json.loads, (tmp_path / "run.jsonl").read_text().splitlines())
             if r["type"] == "tick"]
    sent = np.array([r["command"]["theta_d"] for r in ticks])
    measured = np.array([r["measured"]["theta"] for r in ticks])
    lo, hi = np.radians(5.0), np.radians(85.0)
    assert np.all(sent >= lo - 1e-9) and np.all(sent <= hi + 1e-9)
    assert np.abs(measured[-1] - measured[0]).max() > 0.01  # the servos did move
    bus = hw._port.bus
    goals = np.array([bus.servos[i].get(ct.GOAL_POSITION) for i in hw.ids], float)
    np.testing.assert_allclose(ct.ticks_to_rad(goals, hw.zero, hw.direction), measured[-1],
                               atol=0.05)  # deactivate held the last measured pose
