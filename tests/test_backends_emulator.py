"""The emulated Due's device logic, driven directly (no pty): limits, watchdog, stops."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from srlplan.backends import protocol as P
from srlplan.backends.emulator import DeviceEmulator

LO, HI = math.radians(5.0), math.radians(85.0)


def _device(**kw) -> DeviceEmulator:
    emu = DeviceEmulator(modules=["strong", "lightweight"], **kw)
    emu.session = True
    return emu


def _step(emu: DeviceEmulator, now: float, dt: float = 0.001) -> None:
    emu._watchdog(now)
    emu._physics(dt)


angle = st.one_of(st.floats(-1.0, 3.0), st.sampled_from([math.nan, math.inf, -math.inf]))
message = st.one_of(
    st.tuples(st.just("cmd"), st.lists(angle, min_size=6, max_size=6),
              st.lists(st.floats(-8, 8), min_size=6, max_size=6), st.booleans()),
    st.tuples(st.just("enable"), st.integers(0, 1)),
    st.tuples(st.just("stop")),
    st.tuples(st.just("hello")),
    st.tuples(st.just("gap"), st.floats(0.0, 0.08)),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(message, min_size=1, max_size=60))
def test_targets_never_leave_the_limits(msgs):
    emu = _device()
    now, seq = 0.0, 0
    for m in msgs:
        now += 0.005
        if m[0] == "cmd":
            seq = (seq + (1 if m[3] else 0)) & 0xFFFF          # False: a repeated seq
            emu._handle(P.JointCommandMsg(np.asarray(m[1]), np.asarray(m[2])), seq, now)
        elif m[0] == "enable":
            emu._handle(P.Enable(m[1]), seq, now)
        elif m[0] == "stop":
            emu._handle(P.ProtectiveStop(0), seq, now)
        elif m[0] == "hello":
            emu._handle(P.Hello(1, 25, 200), seq, now)
        else:
            now += m[1]
        _step(emu, now)
        assert np.all(np.isfinite(emu.target))
        assert np.all(emu.target >= emu.theta_min) and np.all(emu.target <= emu.theta_max)
        assert np.all(np.abs(emu.target_vel) <= emu.dtheta_max)
    assert np.all(emu.target_lo >= emu.theta_min) and np.all(emu.target_hi <= emu.theta_max)


def test_clamp_within_tolerance_reject_beyond():
    emu = _device()
    emu._handle(P.Enable(1), 0, 0.0)
    th = np.full(6, 0.8)
    th[0] = HI + 5e-4                                          # inside the 1e-3 rad tolerance
    emu._handle(P.JointCommandMsg(th, np.zeros(6)), 1, 0.001)
    assert not emu.stopped and emu.target[0] == emu.theta_max[0]
    th[0] = HI + 0.01
    emu._handle(P.JointCommandMsg(th, np.zeros(6)), 2, 0.002)
    assert emu.stopped and emu.events[-1].kind == "reject"
    assert P.FaultCode.OUT_OF_RANGE in emu._fault_pending
    assert emu._fault_pending[P.FaultCode.OUT_OF_RANGE].motor == 0
    assert np.all(emu.target <= emu.theta_max)
    np.testing.assert_allclose(emu.target, emu.servo.theta, atol=5e-3)   # held where it is
    emu._handle(P.JointCommandMsg(np.full(6, 0.9), np.zeros(6)), 3, 0.003)
    assert not np.any(emu.target == 0.9)                       # stopped: ignored
    assert P.FaultCode.NOT_ENABLED in emu._fault_pending


def test_watchdog_hold_timing_and_resume():
    emu = _device(watchdog_ms=25)
    emu._handle(P.Enable(1), 0, 0.0)
    emu._handle(P.JointCommandMsg(np.full(6, 1.0), np.zeros(6)), 1, 0.010)
    _step(emu, 0.035)
    assert not emu.holding                                     # exactly at the deadline
    _step(emu, 0.0351)
    assert emu.holding and emu.events[-1].kind == "hold"
    assert np.all(emu.target_vel == 0)
    emu._handle(P.JointCommandMsg(np.full(6, 1.1), np.zeros(6)), 1, 0.04)   # not fresh
    assert emu.holding
    emu._handle(P.JointCommandMsg(np.full(6, 1.1), np.zeros(6)), 2, 0.041)
    assert not emu.holding and np.allclose(emu.target, 1.1)


def test_second_hold_reason_keeps_the_target():
    emu = _device()
    emu._handle(P.Enable(1), 0, 0.0)
    _step(emu, 0.05)
    assert emu.holding
    held = emu.target.copy()
    emu.servo.theta = emu.servo.theta + 0.2                    # the arm is pushed
    emu._handle(P.ProtectiveStop(0), 1, 0.06)
    assert emu.stopped and np.array_equal(emu.target, held)
    emu._handle(P.Enable(1), 2, 0.07)                          # ENABLE re-captures
    assert not emu.stopped and np.allclose(emu.target, emu.servo.theta, atol=5e-3)


def test_fault_reports_are_rate_limited():
    emu = _device()
    for k in range(100):
        emu._fault(P.FaultCode.BAD_FRAME, k * 0.001)
        emu._flush_faults(k * 0.001)
    frames = P.StreamDecoder().feed(bytes(emu._txbuf))[0]
    faults = [P.decode_message(f) for f in frames if f.type == P.MsgType.FAULT]
    assert 2 <= len(faults) <= 3                               # 100 ms at one per 50 ms
    assert sum(f.count for f in faults) + emu._fault_pending.get(
        P.FaultCode.BAD_FRAME, P.FaultMsg(1, count=0)).count == 100


def test_non_finite_measurement_keeps_an_in_range_target():
    """As device.cpp's capture_measured: a NaN/inf reading never becomes the PID's target."""
    emu = _device()
    emu._handle(P.Enable(1), 0, 0.0)
    before = emu.target.copy()
    bad = emu.servo.theta.copy()
    bad[1], bad[4] = math.nan, math.inf
    emu._measured = lambda: (bad, np.zeros(6))
    emu._handle(P.ProtectiveStop(0), 1, 0.001)
    assert emu.stopped and np.all(np.isfinite(emu.target))
    assert emu.target[1] == before[1] and emu.target[4] == before[4]
    assert np.all((emu.target >= LO) & (emu.target <= HI))
