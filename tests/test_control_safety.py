"""SafetyFilter: whatever comes in, what goes out is inside the limits and never jumps."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from srlplan.backends.base import JointCommand, JointState
from srlplan.control.config import default_controller_config, joint_limit_arrays
from srlplan.control.safety import SafetyFilter
from srlplan.modules.arm import ArmModel
from srlplan.modules.legs import hinge_constraints
from srlplan.modules.types import LIGHTWEIGHT, STRONG

ARM = ArmModel(placement="back", modules=["strong", "lightweight", "strong"])
CONFIG = default_controller_config(ARM, "autonomous", {})
N = ARM.n_motors
EPS = 1e-9

wild = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                 st.floats(-1e6, 1e6), st.floats(-3.0, 3.0))
vectors = st.lists(wild, min_size=N, max_size=N).map(np.array)
commands = st.tuples(vectors, vectors, st.booleans(), st.integers(0, 9))


def _state(theta) -> JointState:
    return JointState(t=0.0, theta=np.asarray(theta, float), dtheta=np.zeros(N))


def _check_sent(f: SafetyFilter, prev: JointCommand, sent: JointCommand, hold: bool) -> None:
    th, dth = sent.theta_d, sent.dtheta_d
    assert th.shape == (N,) and dth.shape == (N,)
    assert np.all(np.isfinite(th)) and np.all(np.isfinite(dth))
    assert np.all(th >= f.lower - EPS) and np.all(th <= f.upper + EPS)
    assert np.all(np.abs(dth) <= f.velocity + EPS)
    assert np.all(np.abs(th - prev.theta_d) <= f.velocity * f.dt + EPS)
    # the feed-forward never points out of the range within a tick
    assert np.all(th + dth * f.dt >= f.lower - 1e-7) and np.all(th + dth * f.dt <= f.upper + 1e-7)
    if not hold:
        # velocity changes: within a dt, or a reduction toward zero (a stop)
        jump = np.abs(dth - prev.dtheta_d) <= f.acceleration * f.dt + EPS
        assert np.all(jump | (np.abs(dth) <= np.abs(prev.dtheta_d) + EPS))
    t = th.reshape(-1, 3)
    for spec, m in zip(ARM.specs(), t):
        g = np.array(hinge_constraints((m[:1], m[1:2], m[2:]), spec))
        assert np.all(g >= -1e-9)


def test_limits_come_from_the_controller_config():
    f = SafetyFilter.from_config(CONFIG)
    lo, hi, v, a = joint_limit_arrays(CONFIG)
    assert np.array_equal(f.lower, lo) and np.array_equal(f.upper, hi)
    assert np.array_equal(f.velocity, v) and np.array_equal(f.acceleration, a)
    assert f.dt == CONFIG.solver.dt


@settings(max_examples=30, deadline=None)
@given(start=st.lists(st.floats(-1.0, 3.0), min_size=N, max_size=N),
       seq=st.lists(commands, min_size=1, max_size=25))
def test_any_command_sequence_is_made_safe(start, seq):
    f = SafetyFilter.from_config(CONFIG)
    prev = f.reset(_state(start))
    assert np.all(prev.theta_d >= f.lower) and np.all(prev.theta_d <= f.upper)
    for th, dth, ok, cut in seq:
        if cut == 0:
            th = th[:-1]  # wrong shape
        sent, events = f.filter(JointCommand(th, dth), solver_ok=ok)
        bad_input = (not ok) or cut == 0 or not (np.all(np.isfinite(th)) and np.all(np.isfinite(dth)))
        kinds = {e.kind for e in events}
        if bad_input:
            assert np.array_equal(sent.theta_d, prev.theta_d) and not np.any(sent.dtheta_d)
            assert kinds & {"solver_failure", "shape", "non_finite"}
        _check_sent(f, prev, sent, hold=bad_input)
        prev = sent


def test_failure_holds_and_is_reported():
    f = SafetyFilter.for_modules([STRONG, STRONG], 0.005, acceleration=60.0)
    f.reset(_state(np.full(6, 0.8)))
    moving, _ = f.filter(JointCommand(np.full(6, 0.81), np.full(6, 0.2)))
    held, ev = f.filter(None, solver_ok=False)
    assert np.array_equal(held.theta_d, moving.theta_d) and not held.dtheta_d.any()
    assert [e.kind for e in ev] == ["solver_failure"]
    held2, ev2 = f.filter(JointCommand(np.full(6, np.nan), np.zeros(6)))
    assert np.array_equal(held2.theta_d, moving.theta_d)
    assert ev2[0].kind == "non_finite" and ev2[0].joints == tuple(range(6))


def test_clean_commands_pass_unchanged():
    f = SafetyFilter.from_config(CONFIG)
    f.reset(_state(np.full(N, 0.8)))
    cmd = JointCommand(np.full(N, 0.8) + 0.005, np.full(N, 0.1))
    sent, events = f.filter(cmd)
    assert events == []
    assert np.array_equal(sent.theta_d, cmd.theta_d) and np.array_equal(sent.dtheta_d, cmd.dtheta_d)


def test_rate_limit_and_braking_near_a_limit():
    f = SafetyFilter.for_modules([STRONG], 0.005, acceleration=600.0)
    hi = f.upper[0]
    f.reset(_state(np.full(3, hi - 0.002)))
    sent, events = f.filter(JointCommand(np.full(3, hi + 1.0), np.full(3, 4.0)))
    kinds = [e.kind for e in events]
    assert "brake" in kinds and "clamp_position" in kinds
    v_brake = np.sqrt(2 * 600.0 * 0.002)
    assert np.all(sent.dtheta_d <= v_brake + 1e-12)
    assert np.all(sent.theta_d <= hi)
    # far from the limits a step is capped at v dt
    f.reset(_state(np.full(3, 0.8)))
    sent, events = f.filter(JointCommand(np.full(3, 1.5), np.zeros(3)))
    assert np.allclose(sent.theta_d, 0.8 + f.velocity * f.dt)
    assert "rate_limit" in [e.kind for e in events]


def test_hinge_limits_step_back_toward_the_last_safe_command():
    # no box limits (the hinge range is wider than the motor box): only the hinge check binds
    f = SafetyFilter(specs=[LIGHTWEIGHT], dt=0.005, lower=np.full(3, -1.0),
                     upper=np.full(3, 2.5), velocity=np.full(3, 1e4))
    start = np.radians([45.0, 45.0, 45.0])
    f.reset(_state(start))
    bad = np.radians([1.0, 1.0, 89.0])
    assert not f.hinge_ok(bad)[0]
    sent, events = f.filter(JointCommand(bad, np.ones(3)))
    assert [e.kind for e in events] == ["clamp_hinge"]
    assert f.hinge_ok(sent.theta_d).all() and not sent.dtheta_d.any()
    # the result lies on the segment from the last command toward the request
    d = (sent.theta_d - start) / (bad - start)
    assert np.allclose(d, d[0]) and 0.0 <= d[0] < 1.0


def test_filter_needs_a_reset():
    f = SafetyFilter.for_modules([STRONG], 0.005)
    with pytest.raises(RuntimeError):
        f.filter(JointCommand(np.zeros(3), np.zeros(3)))


def test_configured_fold_limits_bind_in_the_safety_filter():
    """A configuration's tighter fold range (constraints.hinge_limits.min_deg) is enforced
    by the safety filter too, not only by the QP rows (paper Methods: hinge limits)."""
    import math

    from srlplan.backends.base import JointCommand, JointState
    from srlplan.control.config import default_controller_config
    from srlplan.control.safety import SafetyFilter
    from srlplan.modules.arm import ArmModel
    from srlplan.modules.legs import hinge_angles

    arm = ArmModel(placement="chest", modules=["strong", "strong"])
    cfg = default_controller_config(arm, "autonomous", {})
    data = cfg.model_dump()
    data["constraints"]["hinge_limits"]["min_deg"] = 60.0
    tight = type(cfg).model_validate(data)
    start = np.full(6, math.radians(45.0))           # fold 90 deg: inside both ranges
    target = np.full(6, math.radians(20.0))          # fold 40 deg: inside the default only
    for cfg_, allowed in ((cfg, True), (tight, False)):
        filt = SafetyFilter.from_config(cfg_)
        filt.reset(JointState(t=0.0, theta=start, dtheta=np.zeros(6)))
        sent = None
        for _ in range(400):                          # many ticks: rate limits let it move
            sent, _events = filt.filter(JointCommand(theta_d=target, dtheta_d=np.zeros(6)), True)
        fold = np.concatenate([np.asarray(hinge_angles(tuple(sent.theta_d[3 * m:3 * m + 3, None]),
                                                       s).mid)[:, 0]
                               for m, s in enumerate(arm.specs())])
        if allowed:
            assert np.allclose(sent.theta_d, target)
        else:
            assert np.all(fold >= math.radians(60.0) - 1e-9), np.degrees(fold)
            assert not np.allclose(sent.theta_d, target)
