"""robogami-serial backend and the device emulator over a real pty (lifecycle, checks, CLI)."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from srlplan.backends import protocol as P
from srlplan.backends.base import HardwareBackend, JointCommand
from srlplan.backends.emulator import DeviceEmulator, JoystickScript
from srlplan.backends.hardware.robogami_serial import RobogamiSerial
from srlplan.control.lifecycle import ManagedHardware
from srlplan.errors import HardwareFault, SrlplanInputError
from srlplan.modules.arm import ArmModel


@pytest.fixture(autouse=True)
def _quiet():
    logging.getLogger("srlplan.serial").setLevel(logging.ERROR)
    yield
    logging.getLogger("srlplan.serial").setLevel(logging.NOTSET)


@pytest.fixture
def emu():
    e = DeviceEmulator(modules=["strong", "lightweight"],
                       joystick=JoystickScript(kind="sine", period_s=2.0))
    e.open()
    e.start()
    yield e
    e.stop()


def _until(cond, timeout: float = 2.0) -> bool:
    """Poll ``cond`` until true or ``timeout`` [s]: the emulator thread gets to run when the
    scheduler lets it, so a fixed sleep before asserting its state is flaky on a loaded
    machine (what is asserted is the state, not how fast it is reached)."""
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.001)
    return True


def _active(emu, **options):
    """A robogami-serial backend configured for the fixture's arm and activated."""
    hw = RobogamiSerial(port=emu.slave_path, **options)
    hw.configure(ArmModel(placement="chest", modules=["strong", "lightweight"]))
    return hw, hw.activate()


def _loop(hw, seconds, command):
    """The runtime's loop in miniature: read, command(t, state), write, at 200 Hz."""
    start = time.monotonic()
    nxt = start
    state = None
    while time.monotonic() - start < seconds:
        state = hw.read()
        hw.write(command(time.monotonic() - start, state))
        nxt += 0.005
        time.sleep(max(0.0, nxt - time.monotonic()))
    return state


def test_entry_point_and_protocol():
    from srlplan.plugins import load

    cls = load("hardware", "robogami-serial")
    assert cls is RobogamiSerial
    assert isinstance(RobogamiSerial(port="/dev/null"), HardwareBackend)


@pytest.mark.parametrize("opts,field", [({"port": "x", "baud": 9600}, "baud"),
                                        ({}, "port"),
                                        ({"port": "x", "watchdog_ms": 500}, "watchdog_ms")])
def test_bad_options(opts, field):
    with pytest.raises(SrlplanInputError) as e:
        RobogamiSerial(**opts)
    assert e.value.field == field


def test_missing_port_is_input_error(tmp_path):
    hw = RobogamiSerial(port=str(tmp_path / "no-such-tty"))
    with pytest.raises(SrlplanInputError) as e:
        hw.configure(ArmModel(placement="chest", modules=["strong"]))
    assert e.value.field == "port"


def test_silent_device_times_out():
    master, slave = os.openpty()
    try:
        hw = RobogamiSerial(port=os.ttyname(slave), handshake_timeout=0.2)
        t = time.monotonic()
        with pytest.raises(HardwareFault, match="no CONFIG"):
            hw.configure(ArmModel(placement="chest", modules=["strong"]))
        assert time.monotonic() - t < 1.0
        hw.close()
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.parametrize("modules,field", [(["strong"], "modules"),
                                           (["strong", "strong"], "modules.1")])
def test_config_mismatch(emu, modules, field):
    hw = RobogamiSerial(port=emu.slave_path)
    with pytest.raises(SrlplanInputError) as e:
        hw.configure(ArmModel(placement="chest", modules=modules))
    assert e.value.field == field
    hw.close()


def test_lifecycle_tracking_and_joystick(emu):
    hw = ManagedHardware(RobogamiSerial(port=emu.slave_path))   # as the runtime drives it
    with pytest.raises(HardwareFault):
        hw.read()
    arm = ArmModel(placement="chest", modules=["strong", "lightweight"])
    hw.configure(arm)
    assert hw.part.config.n_motors == 6 and hw.part.config.protocol_version == P.PROTOCOL_VERSION
    with pytest.raises(HardwareFault):
        hw.write(JointCommand(np.zeros(6), np.zeros(6)))
    s0 = hw.activate()
    # activate: the device's target is the measured state, nothing jumps
    np.testing.assert_allclose(emu.target, s0.theta, atol=2e-3)
    assert emu.enabled and not emu.is_holding
    goal = s0.theta + np.radians([10, -10, 5, -5, 8, 0])
    state = _loop(hw, 0.8, lambda t, s: JointCommand(goal, np.zeros(6)))
    assert state.fault is None
    np.testing.assert_allclose(state.theta, goal, atol=np.radians(1.0))
    assert hw.read().t > s0.t
    # the joystick is relayed as three angles in the joystick's range
    assert state.joystick is not None and state.joystick.shape == (3,)
    expect = emu.options.joystick.angles(time.monotonic() - emu._t0)
    np.testing.assert_allclose(state.joystick, expect, atol=np.radians(3.0))
    assert hw.part.stats["errors"] == {} and hw.part.fault is None
    hw.deactivate()
    assert _until(lambda: not emu.enabled)
    hw.cleanup()
    assert hw.part._ser is None


def test_on_error_is_a_protective_stop(emu):
    hw, s = _active(emu)
    hw.on_error()
    assert _until(lambda: emu.stopped) and emu.first_event(("stop",), 0.0) is not None
    hw.write(JointCommand(s.theta + 0.1, np.zeros(6)))   # ignored: sends stop frames only
    time.sleep(0.02)
    assert emu.stats.commands <= 1
    # the runtime's stop sequence, then a re-activation clears the latched stop
    hw.deactivate()
    hw.activate()
    assert _until(lambda: not emu.stopped)
    hw.close()


def test_non_finite_command_never_sent(emu):
    hw, s = _active(emu)
    bad = s.theta.copy()
    bad[2] = np.nan
    hw.write(JointCommand(bad, np.zeros(6)))
    assert hw.fault == "BAD_COMMAND"
    assert _until(lambda: emu.stopped)         # the host's stop frame arrived
    assert np.all(np.isfinite(emu.target))
    assert hw.read().fault == "BAD_COMMAND"
    hw.close()


def test_watchdog_holds_and_fresh_command_resumes(emu):
    hw, s = _active(emu, max_comm_errors=50)
    for attempt in range(2):
        emu.stats.max_loop_gap_s = 0.0
        t_last = time.monotonic()
        hw.write(JointCommand(s.theta, np.zeros(6)))
        time.sleep(0.06)                       # the host stalls: no command for 60 ms
        ev = emu.first_event(("hold",), t_last)
        late = ev is None or ev.t - t_last > 0.03 + 0.005
        # once more only if the emulator thread itself was descheduled (> 20 ms): that is
        # the test machine, which a real Due's loop is not subject to
        if not (late and attempt == 0 and emu.stats.max_loop_gap_s > 0.020):
            break
        hw.write(JointCommand(s.theta, np.zeros(6)))     # resume before the second try
        assert _until(lambda: not emu.holding)
        hw.read()
    assert ev is not None and ev.t - t_last <= 0.03 + 0.005
    assert emu.holding
    state = hw.read()
    assert state.fault is None                 # a watchdog trip alone is a counted error
    assert "WATCHDOG" in hw.report_counts
    hw.write(JointCommand(s.theta + 0.01, np.zeros(6)))
    assert _until(lambda: not emu.holding) and emu.first_event(("resume",), ev.t) is not None
    hw.close()


def test_emulate_cli_link_and_handshake(tmp_path):
    link = tmp_path / "robogami"
    proc = subprocess.Popen([sys.executable, "-m", "srlplan", "emulate", "--modules", "2",
                             "--link", str(link), "--joystick", "still", "--duration", "20"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/")
        assert os.path.realpath(link) == path
        hw = RobogamiSerial(port=str(link))
        hw.configure(ArmModel(placement="chest", modules=["strong", "strong"]))
        s = hw.activate()
        np.testing.assert_allclose(s.joystick, np.radians([45.0] * 3), atol=1e-6)
        np.testing.assert_allclose(s.theta, np.radians(45.0), atol=np.radians(1.0))
        hw.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "frames in" in err
    assert not link.exists()                    # the symlink is removed at exit


def test_emulate_cli_bad_joystick(tmp_path):
    bad = tmp_path / "joy.yaml"
    bad.write_text("kind: waypoints\nwaypoints: [[0, 45, 45, 99]]\n")
    res = subprocess.run([sys.executable, "-m", "srlplan", "emulate", "--joystick", str(bad),
                          "--duration", "0"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert "joy.yaml" in res.stderr and "5-85" in res.stderr


def test_emulator_rejects_non_finite_options_and_unusable_links(tmp_path):
    with pytest.raises(SrlplanInputError) as e:
        DeviceEmulator(initial_theta_deg=float("nan"))    # measured NaN, then a NaN target
    assert e.value.field == "initial_theta_deg"
    with pytest.raises(ValueError):                       # pydantic: finite numbers only
        JoystickScript(kind="still", center_deg=float("inf"))
    emu = DeviceEmulator()
    for bad in (tmp_path / "missing" / "link", tmp_path):
        with pytest.raises(SrlplanInputError) as e:
            emu.open(bad)
        assert e.value.field == "--link" and emu.master is None


def test_activation_with_a_joint_just_outside_the_range_does_not_stop(emu):
    """A reading 0.6 deg below the range (an encoder offset): the first command is the
    device's own ENABLE target (clamped into the limits), not a rejected out-of-range one."""
    real = emu._measured

    def offset():
        theta, dtheta = real()
        theta = theta.copy()
        theta[0] = emu.theta_min[0] - 0.01
        return theta, dtheta

    emu._measured = offset
    hw = RobogamiSerial(port=emu.slave_path)
    hw.configure(ArmModel(placement="chest", modules=["strong", "lightweight"]))
    s = hw.activate()
    assert s.theta[0] < emu.theta_min[0]
    _loop(hw, 0.1, lambda t, st: JointCommand(np.clip(s.theta, emu.theta_min, emu.theta_max),
                                             np.zeros(6)))
    assert hw.fault is None and not emu.stopped
    assert "OUT_OF_RANGE" not in hw.report_counts
    hw.close()
