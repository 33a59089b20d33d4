"""The runtime loop with the real QP and the sim arm: safety properties, lifecycle,
log format, Ctrl-C, faults, real-time pacing."""

from __future__ import annotations

import json
import os
import signal
import time
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from srlplan.backends.base import InterfaceCommand, JointState, interface_command_problem
from srlplan.control.config import default_controller_config, joint_limit_arrays
from srlplan.control.qp import QPController
from srlplan.compose import JsonlLog, build_hardware, parse_options
from srlplan.control.runtime import Runtime
from srlplan.control.safety import SafetyFilter
from srlplan.errors import SrlplanInputError
from srlplan.modules.arm import ArmModel
from srlplan.modules.legs import hinge_constraints

ARM = ArmModel(placement="chest", modules=["strong", "strong"])
CONFIG = default_controller_config(ARM, "autonomous", {})
DT = CONFIG.solver.dt
LO, HI, VMAX, AMAX = joint_limit_arrays(CONFIG)
MOUNT = [[0.0, 0.0, 1.0, 0.19], [0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 1.3], [0.0, 0.0, 0.0, 1.0]]


class Scripted:
    """Test interface: plays a list of InterfaceCommands (then holds), optional side effect."""

    name = "scripted"

    def __init__(self, commands, at_tick=None, action=None, stop_after=None):
        self.commands, self.at_tick, self.action, self.stop_after = commands, at_tick, action, stop_after
        self.calls = []

    def configure(self, arm, options):
        self.calls.append("configure")

    def activate(self, state):
        self.calls.append("activate")
        self.k = 0

    def read(self, t, state):
        k, self.k = self.k, self.k + 1
        if self.stop_after is not None and k >= self.stop_after:
            raise StopIteration
        if k == self.at_tick and self.action is not None:
            self.action()
        return self.commands[k] if k < len(self.commands) else InterfaceCommand(kind="hold")

    def deactivate(self):
        self.calls.append("deactivate")


@pytest.fixture(scope="module")
def qp():
    return QPController(CONFIG)


def _sim(**opts):
    return build_hardware("sim", {"mount_pose": MOUNT, **opts}, dt=DT, realtime=False)


def _run(qp, iface, duration=0.2, log=None, realtime=False, controller=None, **hw):
    records = []
    hw_ = _sim(**hw) if not realtime else build_hardware(
        "sim", {"mount_pose": MOUNT, **hw}, dt=DT, realtime=True)
    rt = Runtime(ARM, controller or qp, hw_, iface, SafetyFilter.from_config(CONFIG), dt=DT,
                 duration=duration, realtime=realtime, log=None if log is None else JsonlLog(log),
                 on_tick=lambda rec, _hw: records.append(rec))
    return rt.run(), records, hw_, rt


def _assert_safe(records, start_theta):
    # The first command is measured from the activation state (the first tick's
    # `measured`): that is what the backend commanded at activation and what the safety
    # filter starts from; it differs from the nominal start by the encoder's noise and
    # quantisation (~1 mrad), which is not a jump.
    start = np.asarray(records[0]["measured"]["theta"], float) if records else start_theta
    assert np.allclose(start, start_theta, atol=5e-3)
    prev = np.clip(start, LO, HI)
    for r in records:
        th = np.asarray(r["command"]["theta_d"], float)
        dth = np.asarray(r["command"]["dtheta_d"], float)
        assert np.all(np.isfinite(th)) and np.all(np.isfinite(dth))
        assert np.all(th >= LO - 1e-9) and np.all(th <= HI + 1e-9)
        assert np.all(np.abs(dth) <= VMAX + 1e-9)
        assert np.all(np.abs(th - prev) <= VMAX * DT + 1e-9), r["k"]
        for spec, m in zip(ARM.specs(), th.reshape(-1, 3)):
            assert np.all(np.array(hinge_constraints((m[:1], m[1:2], m[2:]), spec)) >= -1e-9)
        prev = th


# ---- random interface input --------------------------------------------------------------
wild = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e9, 1e9),
                 st.floats(-2.0, 2.0))


def _arr(size):
    return st.lists(wild, min_size=size, max_size=size).map(np.array)


def _maybe(strategy):
    return st.one_of(st.none(), strategy)


sizes = st.sampled_from([3, 6, 9, 2])
rot = st.one_of(_arr(9).map(lambda a: a.reshape(3, 3)), _arr(4), st.just(np.eye(3)))
interface_commands = st.builds(
    InterfaceCommand,
    kind=st.sampled_from(["hold", "ee_pose", "ee_velocity", "joint_position", "joint_velocity",
                          "dance"]),
    frame=st.sampled_from(["world", "base", "moon"]),
    ee_position=_maybe(sizes.flatmap(_arr)),
    ee_rotation=_maybe(rot),
    ee_linear_velocity=_maybe(sizes.flatmap(_arr)),
    ee_angular_velocity=_maybe(_arr(3)),
    joint_position=_maybe(sizes.flatmap(_arr)),
    joint_velocity=_maybe(sizes.flatmap(_arr)),
)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(cmds=st.lists(interface_commands, min_size=5, max_size=30), seed=st.integers(0, 50))
def test_random_interface_input_never_leaves_the_limits(qp, cmds, seed):
    iface = Scripted(cmds)
    summary, records, hw, rt = _run(qp, iface, duration=len(cmds) * DT,
                                servo={"seed": seed}, initial_theta_deg=float(6 + seed * 1.5))
    # a command that breaks the InterfaceCommand contract (unknown kind or frame, a
    # missing or wrong-size field) stops the run at once; NaN and huge values do not
    breach = next((k for k, c in enumerate(cmds) if interface_command_problem(c, 6)), None)
    if breach is None:
        assert summary.ticks == len(cmds) and summary.stopped_by == "duration"
    else:
        assert summary.ticks == breach and summary.stopped_by == "plugin"
        assert "interface plugin 'scripted': read() broke its contract" in summary.error
    _assert_safe(records, np.full(6, np.radians(6 + seed * 1.5)))
    assert iface.calls == ["configure", "activate", "deactivate"]
    # the loop drove the hardware's lifecycle: deactivated (holding), then cleaned up
    assert rt.hardware.history == ["unconfigured", "inactive", "active", "inactive", "unconfigured"]


def test_large_steps_toward_the_limits_are_rate_limited_and_clamped(qp):
    far = [InterfaceCommand(kind="joint_position", joint_position=np.full(6, 5.0 * (-1) ** k))
           for k in range(60)]
    summary, records, _, _ = _run(qp, Scripted(far), duration=0.3)
    _assert_safe(records, np.full(6, np.radians(45.0)))
    assert summary.safety_events.get("rate_limit", 0) + summary.safety_events.get("brake", 0) > 0


class FailingController:
    """Test double: the real QP, except that chosen ticks fail or raise."""

    def __init__(self, qp, fail_ticks, raise_ticks=()):
        self.qp, self.fail, self.raise_, self.k = qp, set(fail_ticks), set(raise_ticks), 0

    def reset(self, state):
        self.qp.reset(state)
        self.k = 0

    def step(self, state, cmd):
        k, self.k = self.k, self.k + 1
        out, info = self.qp.step(state, cmd)
        if k in self.raise_:
            raise RuntimeError("solver crashed")
        if k in self.fail:
            return replace(out, theta_d=out.theta_d + 10.0), replace(info, status="failed")
        return out, info


def test_solver_failure_holds_the_last_safe_command(qp):
    moving = [InterfaceCommand(kind="joint_velocity", joint_velocity=np.full(6, 0.5))] * 40
    ctrl = FailingController(qp, fail_ticks={20, 21}, raise_ticks={30})
    summary, records, _, _ = _run(qp, Scripted(moving), duration=0.2, controller=ctrl)
    for k in (20, 21, 30):
        r = records[k]
        assert np.array_equal(r["command"]["theta_d"], records[k - 1]["command"]["theta_d"]), k
        assert not np.any(r["command"]["dtheta_d"])
        assert "solver_failure" in [e["kind"] for e in r["safety"]]
    assert records[30]["safety"][0]["kind"] == "controller_exception"
    assert "solver crashed" in records[30]["safety"][0]["detail"]
    assert summary.solver_failures == 3 and summary.safety_events["solver_failure"] == 3
    assert records[25]["status"] == "ok" and records[25]["command"]["dtheta_d"][0] > 0
    _assert_safe(records, np.full(6, np.radians(45.0)))


def test_log_is_json_lines_with_header_ticks_summary(qp, tmp_path):
    log = tmp_path / "run.jsonl"
    cmds = [InterfaceCommand(kind="ee_velocity", frame="world",
                             ee_linear_velocity=np.array([0.0, 0.0, 0.02]))] * 10
    cmds[4] = InterfaceCommand(kind="joint_position", joint_position=np.full(6, np.nan))
    summary, _, _, _ = _run(qp, Scripted(cmds), duration=0.05, log=log)
    lines = log.read_text().splitlines()
    recs = [json.loads(x) for x in lines]
    assert [r["type"] for r in recs] == ["header"] + ["tick"] * 10 + ["stop", "summary"]
    # every tick carries the hold/fault state: tick 4's NaN command was held by the filter
    assert [r["hold"] for r in recs[1:11]] == [k == 4 for k in range(10)]
    assert all(r["fault"] is None for r in recs[1:11])
    stop = recs[11]
    assert stop["reason"] == "duration" and stop["hold"]["dtheta_d"] == [0.0] * 6
    assert stop["hold_sent_s"] <= stop["deactivated_s"]
    assert recs[0]["n_motors"] == 6 and recs[0]["dt"] == DT
    t = recs[1]
    for key in ("k", "t", "hw_t", "interface", "raw_command", "command", "measured",
                "task_errors", "solve_time_s", "status", "active_constraints", "safety",
                "tick_time_s", "overrun"):
        assert key in t
    assert t["interface"]["ee_linear_velocity"] == [0.0, 0.0, 0.02]
    assert len(t["measured"]["mount"]) == 4 and len(t["command"]["theta_d"]) == 6
    assert recs[5]["interface"]["joint_position"] == ["NaN"] * 6
    assert recs[-1]["ticks"] == 10 == summary.ticks
    assert [p.name for p in tmp_path.iterdir()] == ["run.jsonl"]  # no temp file left


@pytest.mark.parametrize("sig, name", [(signal.SIGINT, "sigint"), (signal.SIGTERM, "sigterm"),
                                       (signal.SIGHUP, "sighup")])
def test_stop_signals_stop_cleanly_with_the_arm_holding(qp, tmp_path, sig, name):
    """SIGINT, SIGTERM and SIGHUP take the same path (issue 11 item 3)."""
    log = tmp_path / "run.jsonl"
    iface = Scripted([InterfaceCommand(kind="joint_velocity", joint_velocity=np.full(6, 0.4))] * 500,
                     at_tick=25, action=lambda: os.kill(os.getpid(), sig))
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    summary, records, hw, rt = _run(qp, iface, duration=None, log=log)
    assert summary.stopped_by == name and summary.ticks == 26
    assert {s: signal.getsignal(s) for s in before} == before
    assert rt.hardware.history[-2:] == ["inactive", "unconfigured"] and iface.calls[-1] == "deactivate"
    # holding: the sim's command is a zero-velocity hold where the arm is, next to the
    # last safe command (the servo lags it by a few milliradians)
    assert not np.any(hw._command.dtheta_d)
    assert np.allclose(hw._command.theta_d, records[-1]["command"]["theta_d"], atol=0.02)
    assert np.allclose(hw._command.theta_d, hw.true_state[0])
    recs = [json.loads(x) for x in log.read_text().splitlines()]
    stop, last = recs[-2], recs[-1]
    assert last["type"] == "summary" and last["stopped_by"] == name
    assert stop["type"] == "stop" and stop["reason"] == name
    assert stop["requested_s"] <= stop["hold_sent_s"] <= stop["deactivated_s"]
    assert np.allclose(stop["hold"]["theta_d"], hw._command.theta_d, atol=0.02)
    assert [p.name for p in tmp_path.iterdir()] == ["run.jsonl"]   # no temporary file left


def test_a_stop_requested_before_start_moves_nothing(qp, tmp_path):
    hw = _sim()
    rt = Runtime(ARM, qp, hw, Scripted([]), SafetyFilter.from_config(CONFIG), dt=DT,
                 duration=1.0, realtime=False, log=JsonlLog(tmp_path / "run.jsonl"))
    rt.request_stop("sigterm")          # e.g. SIGTERM while the plan loaded
    summary = rt.run()
    assert summary.stopped_by == "sigterm" and summary.ticks == 0
    assert rt.hardware.history == ["unconfigured"] and hw.servo is None
    recs = [json.loads(x) for x in (tmp_path / "run.jsonl").read_text().splitlines()]
    assert [r["type"] for r in recs] == ["summary"]


def test_hardware_fault_stops_and_calls_on_error(qp, tmp_path):
    log = tmp_path / "run.jsonl"
    summary, records, hw, rt = _run(qp, Scripted([]), duration=1.0, fault_at=0.05, log=log)
    assert summary.stopped_by == "fault" and "injected" in summary.error
    assert rt.hardware.history[-3:] == ["active", "error", "unconfigured"]   # on_error, cleanup
    assert 9 <= summary.ticks <= 11
    recs = [json.loads(x) for x in log.read_text().splitlines()]
    ticks = [r for r in recs if r["type"] == "tick"]
    # the tick whose read brought the fault says so; the ones before do not
    assert ticks[-1]["fault"] == "injected" and all(r["fault"] is None for r in ticks[:-1])
    fault = next(r for r in recs if r["type"] == "fault")
    assert "injected" in fault["cause"] and fault["ticks"] == summary.ticks
    assert fault["onset_s"] <= fault["detected_s"] <= fault["hold_sent_s"]
    assert 0 <= fault["detection_latency_s"] <= fault["hold_latency_s"] < 0.5
    assert fault["last_ok_hw_t"] < fault["hw_t"] == ticks[-1]["hw_t"]
    assert [r["type"] for r in recs][-2:] == ["fault", "summary"]   # on_error held: no stop sequence


def test_a_fault_on_the_last_tick_is_still_a_fault(qp):
    summary, _, _, _ = _run(qp, Scripted([]), duration=1.0, fault_at=0.05)
    n = summary.ticks                      # the fault was read at the end of tick n - 1
    summary, records, hw, rt = _run(qp, Scripted([]), duration=n * DT, fault_at=0.05)
    assert summary.ticks == n and records[-1]["k"] == n - 1
    assert summary.stopped_by == "fault" and rt.hardware.history[-2] == "error"


def test_interface_can_end_the_run(qp):
    summary, _, _, _ = _run(qp, Scripted([], stop_after=7), duration=None)
    assert summary.stopped_by == "interface" and summary.ticks == 7


def test_realtime_paces_the_loop(qp):
    t0 = time.perf_counter()
    summary, records, _, _ = _run(qp, Scripted([]), duration=0.25, realtime=True)
    wall = time.perf_counter() - t0
    assert summary.ticks == 50 and wall >= 0.25
    # with clock "wall" the simulation advanced by the real elapsed time of the loop: at
    # least the 49 paced periods after the first read, at most the run's wall time (a
    # loaded machine makes the loop late, which must show in hw_t, not fail the test)
    assert 0.25 - 0.05 <= records[-1]["hw_t"] <= summary.wall_time_s
    assert summary.overruns == sum(r["overrun"] for r in records)


def test_parse_options_nests_and_types_values():
    opts = parse_options(["servo.latency=0.02", "wearer.kind=static", "gravity=false",
                          "initial_theta_deg=[10, 20, 30, 40, 50, 60]"])
    assert opts == {"servo": {"latency": 0.02}, "wearer": {"kind": "static"}, "gravity": False,
                    "initial_theta_deg": [10, 20, 30, 40, 50, 60]}
    with pytest.raises(SrlplanInputError):
        parse_options(["latency"])


def test_activation_state_starts_the_filter(qp):
    state = JointState(t=0.0, theta=np.full(6, 0.01), dtheta=np.zeros(6))
    f = SafetyFilter.from_config(CONFIG)
    assert np.all(f.reset(state).theta_d == LO)


def test_a_crashing_interface_still_leaves_the_arm_holding(qp, tmp_path):
    def boom():
        raise KeyError("broken plugin")

    log = tmp_path / "run.jsonl"
    iface = Scripted([], at_tick=5, action=boom)
    hw = _sim()
    rt = Runtime(ARM, qp, hw, iface, SafetyFilter.from_config(CONFIG), dt=DT, duration=1.0,
                 realtime=False, log=JsonlLog(log))
    with pytest.raises(KeyError):
        rt.run()
    assert rt.hardware.history[-2:] == ["inactive", "unconfigured"]
    assert not np.any(hw._command.dtheta_d)
    last = json.loads(log.read_text().splitlines()[-1])
    assert last["type"] == "summary" and last["stopped_by"] == "error" and last["ticks"] == 5


class _NanActivation:
    """Hardware wrapper whose activate() reports a non-finite joint state."""

    def __init__(self, hw):
        self._hw, self.name, self.calls = hw, "nan-activation", []

    def configure(self, arm):
        self._hw.configure(arm)

    def activate(self):
        s = self._hw.activate()
        return replace(s, theta=np.full_like(s.theta, np.nan))

    def read(self):
        return self._hw.read()

    def write(self, cmd):
        self.calls.append("write")
        self._hw.write(cmd)

    def deactivate(self):
        self.calls.append("deactivate")
        self._hw.deactivate()

    def on_error(self):
        self.calls.append("on_error")
        self._hw.on_error()

    def cleanup(self):
        self._hw.cleanup()


def test_a_non_finite_state_at_activation_is_a_fault_not_a_crash(qp, tmp_path):
    hw = _NanActivation(_sim())
    rt = Runtime(ARM, qp, hw, Scripted([]), SafetyFilter.from_config(CONFIG), dt=DT,
                 duration=0.1, realtime=False, log=JsonlLog(tmp_path / "run.jsonl"))
    summary = rt.run()
    assert summary.stopped_by == "fault" and "non-finite" in summary.error
    assert hw.calls == ["on_error"]          # nothing commanded, the backend holds/stops
    last = json.loads((tmp_path / "run.jsonl").read_text().splitlines()[-1])
    assert last["type"] == "summary" and last["stopped_by"] == "fault"


def test_a_crashing_interface_deactivate_still_holds_and_powers_down(qp, tmp_path):
    iface = Scripted([])
    iface.deactivate = lambda: (_ for _ in ()).throw(RuntimeError("broken deactivate"))
    hw = _sim()
    log = tmp_path / "run.jsonl"
    rt = Runtime(ARM, qp, hw, iface, SafetyFilter.from_config(CONFIG), dt=DT, duration=0.05,
                 realtime=False, log=JsonlLog(log))
    with pytest.raises(RuntimeError):
        rt.run()
    assert rt.hardware.history[-2:] == ["inactive", "unconfigured"]
    assert not np.any(hw._command.dtheta_d)
    assert json.loads(log.read_text().splitlines()[-1])["type"] == "summary"


def test_an_unwritable_log_is_an_input_error_before_anything_moves(qp, tmp_path):
    # the composition root opens the log before it builds the loop: nothing is configured
    hw = _sim()
    with pytest.raises(SrlplanInputError) as exc:
        Runtime(ARM, qp, hw, Scripted([]), SafetyFilter.from_config(CONFIG), dt=DT,
                duration=0.05, realtime=False, log=JsonlLog(tmp_path)).run()
    assert exc.value.field == "--log" and hw.servo is None    # never configured
    before = signal.getsignal(signal.SIGINT)
    (tmp_path / "file").write_text("")
    with pytest.raises(SrlplanInputError):
        Runtime(ARM, qp, _sim(), Scripted([]), SafetyFilter.from_config(CONFIG), dt=DT,
                duration=0.05, realtime=False, log=JsonlLog(tmp_path / "file" / "run.jsonl")).run()
    assert signal.getsignal(signal.SIGINT) is before
