"""The joystick interface end to end: emulated Due + ESP32 joystick on a real pty ->
robogami-serial backend (JointState.joystick) -> joystick interface -> joint commands."""

from __future__ import annotations

import logging
import time

import numpy as np
import pytest

from srlplan.backends.base import JointCommand
from srlplan.backends.emulator import DeviceEmulator, JoystickScript
from srlplan.backends.hardware.robogami_serial import RobogamiSerial
from srlplan.backends.interfaces.joystick import JoystickInterface
from srlplan.modules.arm import ArmModel

ARM = ArmModel(placement="leg-front", modules=["strong", "lightweight"])


@pytest.fixture
def rig():
    logging.getLogger("srlplan.serial").setLevel(logging.ERROR)
    emu = DeviceEmulator(modules=list(ARM.modules),
                         joystick=JoystickScript(kind="still", center_deg=70.0))
    emu.open()
    emu.start()
    hw = RobogamiSerial(port=emu.slave_path)
    hw.configure(ARM)
    yield emu, hw
    hw.deactivate()
    hw.close()
    emu.stop()
    logging.getLogger("srlplan.serial").setLevel(logging.NOTSET)


def _drive(hw, joy, seconds: float = 1.0):
    state = hw.activate()
    joy.activate(state)
    start = time.monotonic()
    nxt = start
    while time.monotonic() - start < seconds:  # 200 Hz: read, interface, write
        state = hw.read()
        cmd = joy.read(time.monotonic() - start, state)
        if cmd.kind == "joint_position":
            hw.write(JointCommand(cmd.joint_position, np.zeros(ARM.n_motors)))
        nxt += 0.005
        time.sleep(max(0.0, nxt - time.monotonic()))
    return state, cmd


def test_relayed_joystick_drives_the_arm_joint_to_joint(rig):
    emu, hw = rig
    joy = JoystickInterface()
    joy.configure(ARM, {"mode": "joint", "modules": "all", "deadband_deg": 2.0})
    state, cmd = _drive(hw, joy)
    if state.fault == "STATE_STALE" and emu.stats.max_loop_gap_s > 0.020:
        # once more only when the emulator thread itself was descheduled > 20 ms (a loaded
        # machine: its states stop and the host's 25 ms stale check trips, as it must)
        hw.deactivate()
        emu.stats.max_loop_gap_s = 0.0
        state, cmd = _drive(hw, joy)
    assert state.fault is None
    np.testing.assert_allclose(state.joystick, np.radians([70.0] * 3), atol=1e-6)
    assert cmd.kind == "joint_position"
    # joystick range = motor range (5-85 deg): 70 deg on the miniature is 25 deg above rest,
    # (25 - 2) / (40 - 2) of full deflection after the 2 deg dead zone -> 45 + 40 * 23 / 38 deg
    expect = np.radians([45.0 + 40.0 * 23.0 / 38.0] * 6)
    np.testing.assert_allclose(cmd.joint_position, expect, atol=1e-9)
    np.testing.assert_allclose(state.theta, expect, atol=np.radians(1.0))

    vel = JoystickInterface()
    vel.configure(ARM, {"mode": "ee_velocity", "deadband_deg": 2.0, "max_linear_speed": 0.05})
    vel.activate(state)
    v = vel.read(0.0, hw.read()).ee_linear_velocity
    # all legs 25 deg above rest: straight up, (25 - 2) / (40 - 2) of full speed
    np.testing.assert_allclose(v, [0.0, 0.0, 0.05 * 23.0 / 38.0], atol=1e-9)
