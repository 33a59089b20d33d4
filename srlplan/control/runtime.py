"""Fixed-rate control loop: interface -> QP -> safety -> hardware (paper, Fig. S5;
Methods "Quadratic Programming-based Control Policy").

One tick (period ``dt``, the controller's control period):

1. the measured state (from ``hardware.activate()`` on the first tick, then
   from the previous tick's ``hardware.read()``),
2. ``interface.read(t, state)`` -> :class:`InterfaceCommand` (the paper's input u),
3. ``controller.step(state, command)`` -> (JointCommand, StepInfo),
4. :class:`srlplan.control.safety.SafetyFilter` -> the command actually sent,
5. ``hardware.write(command)``, then ``hardware.read()`` -> the next state,
6. one record (docs/runtime.md, "Log format") to the run's log, if any.

The loop receives its parts, already built (:mod:`srlplan.compose` wires a plan
file to them), and reaches them through their protocols only
(:mod:`srlplan.backends.base`). It owns their lifecycle, ros2_control style
(:mod:`srlplan.control.lifecycle`): configure -> activate (command = measured
state) -> ticks -> deactivate (hold) -> cleanup; a fault calls ``on_error``, then
``cleanup``. SIGINT, SIGTERM and SIGHUP (Ctrl-C, systemd / ``docker stop`` /
``timeout``, a closed terminal) all take one path (:class:`StopRequest`): the
loop ends after the current tick, sends the hold, deactivates, writes the stop
and summary records and closes the log; the CLI then exits 128 + the signal
number (:data:`EXIT_CODES`).
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from srlplan.backends.base import HardwareBackend, InterfaceBackend, InterfaceCommand, JointCommand, JointState
from srlplan.control.lifecycle import ManagedHardware, ManagedInterface
from srlplan.control.mount import MountFeed
from srlplan.control.safety import SafetyFilter
from srlplan.errors import HardwareFault, PluginContractError, SrlplanInputError
from srlplan.modules.arm import ArmModel

#: The signals that stop a run, all the same way, and the name each gives ``stopped_by``.
STOP_SIGNALS: dict[int, str] = {signal.SIGINT: "sigint", signal.SIGTERM: "sigterm",
                                signal.SIGHUP: "sighup"}
#: Exit code of `srlplan run` per ``stopped_by`` (128 + signal number; 1 for a fault).
EXIT_CODES: dict[str, int] = {"fault": 1, "plugin": 1, "sigint": 130, "sigterm": 143,
                              "sighup": 129}
#: Safety events whose command is the hold (the last safe position, zero velocity).
HOLD_EVENTS = frozenset({"solver_failure", "shape", "non_finite"})

#: StepInfo.status values that mean the QP produced a usable solution (StepInfo.status is
#: one of ok / failed / nan, srlplan.control.qp).
SOLVER_OK = frozenset({"ok"})


# ----------------------------------------------------------------------------- logging
def jsonable(x: Any) -> Any:
    """numpy/dataclass values -> JSON-ready Python; non-finite floats as strings."""
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (float, np.floating)):
        f = float(x)
        if math.isfinite(f):
            return f
        return "NaN" if math.isnan(f) else ("Infinity" if f > 0 else "-Infinity")
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if x is None or isinstance(x, (str, int, bool)):
        return x
    return str(x)


def interface_command_record(cmd: InterfaceCommand) -> dict:
    """Every field of an InterfaceCommand, JSON-ready (a replay rebuilds it from this)."""
    return {"kind": cmd.kind, "frame": cmd.frame,
            "ee_position": jsonable(cmd.ee_position), "ee_rotation": jsonable(cmd.ee_rotation),
            "ee_linear_velocity": jsonable(cmd.ee_linear_velocity),
            "ee_angular_velocity": jsonable(cmd.ee_angular_velocity),
            "joint_position": jsonable(cmd.joint_position),
            "joint_velocity": jsonable(cmd.joint_velocity), "meta": jsonable(cmd.meta)}


class RunLog(Protocol):
    """Where the loop's records go (:class:`srlplan.compose.JsonlLog` writes JSON lines):
    ``write`` takes one record (numpy values allowed), ``close(keep)`` ends the log;
    ``path`` is named in the run summary."""

    path: Path

    def write(self, record: dict) -> None: ...
    def close(self, keep: bool = True) -> None: ...


# ----------------------------------------------------------------------------- summary
@dataclass
class RunSummary:
    """What a run did; printed by ``srlplan run`` and written as the log's last record."""

    ticks: int = 0
    overruns: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    solve_time_median_s: float = float("nan")
    solve_time_p99_s: float = float("nan")
    tick_time_median_s: float = float("nan")
    max_task_error: dict[str, float] = field(default_factory=dict)
    orientation_tolerance_deg: float | None = None
    orientation_ticks_beyond: int = 0
    safety_events: dict[str, int] = field(default_factory=dict)
    solver_failures: int = 0
    stopped_by: str = "duration"
    error: str | None = None
    log: str | None = None
    realtime: bool = True  # False: lockstep (as fast as possible), no deadlines to overrun

    def as_dict(self) -> dict:
        return jsonable({k: getattr(self, k) for k in self.__dataclass_fields__})

    def format(self) -> str:
        """Human-readable summary (a few lines)."""
        ms = lambda s: f"{1e3 * s:.3f} ms"  # noqa: E731
        lines = [
            f"ticks: {self.ticks} ({self.sim_time_s:.2f} s loop time, {self.wall_time_s:.2f} s "
            f"wall), stopped by {self.stopped_by}" + (f": {self.error}" if self.error else ""),
            (f"deadline overruns: {self.overruns}" if self.realtime else
             "deadline overruns: none possible (lockstep: the loop does not run against the clock)"),
            f"solve time: median {ms(self.solve_time_median_s)}, p99 {ms(self.solve_time_p99_s)}; "
            f"tick median {ms(self.tick_time_median_s)}",
            "max task error: " + (", ".join(f"{k} {v:.4g}" for k, v in
                                            sorted(self.max_task_error.items())) or "none"),
            "safety events: " + (", ".join(f"{k} {v}" for k, v in
                                           sorted(self.safety_events.items())) or "none"),
        ]
        if self.orientation_tolerance_deg is not None:
            share = self.orientation_ticks_beyond / max(self.ticks, 1)
            lines.insert(4, f"keep orientation: {self.orientation_ticks_beyond} ticks "
                            f"({100 * share:.1f} %) beyond the {self.orientation_tolerance_deg:g} deg "
                            "tolerance")
        if self.log:
            lines.append(f"log: {self.log}")
        return "\n".join(lines)


# ----------------------------------------------------------------------------- stopping
class StopRequest:
    """Why the run should stop and when that was asked (monotonic clock), set from a
    signal handler, another thread or the loop itself; the first reason wins.

    :meth:`catching_signals` routes :data:`STOP_SIGNALS` here while it is open (main
    thread only; the previous handlers are restored on exit). The composition root
    opens it before it opens the log, so a signal during start-up also ends the run
    through the stop path instead of killing the process mid-write.
    """

    def __init__(self) -> None:
        self.reason: str | None = None
        self.t: float | None = None

    def request(self, reason: str) -> None:
        if self.reason is None:
            self.t = time.monotonic()
            self.reason = reason

    def _on_signal(self, signum, frame) -> None:  # noqa: ARG002
        self.request(STOP_SIGNALS.get(signum, f"signal {signum}"))

    @contextlib.contextmanager
    def catching_signals(self):
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = {}
        try:
            for sig in STOP_SIGNALS:
                previous[sig] = signal.signal(sig, self._on_signal)
            yield self
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)


# ----------------------------------------------------------------------------- runtime
def solver_ok(info: Any) -> bool:
    """Did the controller's StepInfo report a usable solution?"""
    status = str(getattr(info, "status", "")).lower()
    return status in SOLVER_OK


class Runtime:
    """The fixed-rate loop over one hardware backend, one interface and one controller.

    Args:
        arm: the arm as built.
        controller: a ``QPController`` (``reset(state)``, ``step(state, cmd)``).
        hardware: an unconfigured ``HardwareBackend``; the loop drives its lifecycle
            (``self.hardware`` is the managed part, ``self.hardware.part`` the backend).
        interface: an unconfigured ``InterfaceBackend`` (``self.interface``, managed).
        safety: the safety filter (limits consistent with the controller's).
        dt: control period [s].
        duration: stop after this much loop time [s]; ``None``: until SIGINT or the
            interface ends (an interface ends by raising ``StopIteration`` from ``read``).
        realtime: sleep to each deadline; else run as fast as the computer allows.
        log: where the header, tick and summary records go (:class:`RunLog`), or
            ``None``; the loop closes it after the summary record.
        interface_options: passed to ``interface.configure``.
        header: extra fields of the log's header record.
        on_tick: called with (record, hardware backend) after every tick (experiments).
        stop: the run's :class:`StopRequest` (the composition root's, already catching
            signals); default: a new one, catching signals while :meth:`run` runs.
        mount: the mount feed (:class:`srlplan.control.mount.MountFeed`): every tick's
            ``JointState.mount`` from the run's mount observer; configured after the
            hardware, a reading that is not ok is a fault. ``None`` (test doubles only):
            the backend's state is used as it is. :mod:`srlplan.compose` always gives one.
    """

    def __init__(self, arm: ArmModel, controller, hardware: HardwareBackend,
                 interface: InterfaceBackend, safety: SafetyFilter, *,
                 dt: float, duration: float | None = 10.0, realtime: bool = True,
                 log: RunLog | None = None, interface_options: dict | None = None,
                 header: dict | None = None,
                 on_tick: Callable[[dict, Any], None] | None = None,
                 stop: StopRequest | None = None, mount: MountFeed | None = None):
        if not dt > 0:
            raise ValueError("dt must be > 0")
        if duration is not None and not (duration >= 0 and math.isfinite(duration)):
            raise SrlplanInputError("<cli>", "duration", f"expected a finite duration >= 0 s "
                                    f"(0: until Ctrl-C), got {duration}")
        self.arm, self.controller = arm, controller
        self.hardware, self.interface = ManagedHardware(hardware), ManagedInterface(interface)
        self.safety = safety
        self.dt, self.duration, self.realtime = float(dt), duration, bool(realtime)
        self.log = log
        self.interface_options = dict(interface_options or {})
        self.header = dict(header or {})
        self.on_tick = on_tick
        self.mount = mount
        self.stop = stop if stop is not None else StopRequest()
        self._t0 = time.monotonic()

    @property
    def _stop_reason(self) -> str | None:
        return self.stop.reason

    def request_stop(self, reason: str = "request") -> None:
        """Ask the loop to stop after the current tick (thread- and signal-safe)."""
        self.stop.request(reason)

    def _fault(self, what: str) -> HardwareFault:
        return HardwareFault(f"{self.hardware.part.name}: {what}")

    def _mounted(self, state: JointState) -> JointState:
        """The state with this tick's mount from the observer (a faulted backend's state
        is left as it is: its own fault is the one reported)."""
        if self.mount is None or state.fault:
            return state
        return self.mount.apply(state)

    def run(self) -> RunSummary:
        """Run the loop; always leaves the arm holding, the parts cleaned up, the log closed."""
        with self.stop.catching_signals():
            return self._run()

    def _now(self) -> float:
        """Seconds since the loop object was made (the run's clock for fault/stop times)."""
        return time.monotonic() - self._t0

    def _run(self) -> RunSummary:
        hw, iface, log = self.hardware, self.interface, self.log
        summary = RunSummary(log=str(log.path) if log else None, realtime=self.realtime)
        solve_times: list[float] = []
        tick_times: list[float] = []
        events = Counter()
        max_err: dict[str, float] = {}
        config = getattr(self.controller, "config", None)   # test doubles may have none
        keep = config.tasks.keep_orientation if config is not None else None
        tol_deg = keep.tolerance_deg if keep is not None and keep.enabled else None
        summary.orientation_tolerance_deg = tol_deg
        tol_rad = None if tol_deg is None else math.radians(tol_deg)
        filter_ready = False
        wall0 = time.perf_counter()
        # fault bookkeeping (docs/runtime.md, "fault" record): the first read that carried
        # the fault, the hardware time of the last state without one, the cause
        self._fault_onset: float | None = None
        self._fault_hw_t: float | None = None
        self._last_ok_hw_t: float | None = None
        fault_record: dict | None = None
        state: JointState | None = None
        try:
            if self._stop_reason is None:          # a signal during start-up: nothing moves
                hw.configure(self.arm)
                if self.mount is not None:         # a source may need the link (board-imu)
                    self.mount.configure(hw.part)
            if self._stop_reason is None:
                state = hw.activate()
                self._note_state(state)
                if state.fault or not np.all(np.isfinite(np.asarray(state.theta, float))):
                    # Nothing safe to start from: the backend's fault path holds or stops the arm.
                    raise self._fault(f"fault {state.fault}" if state.fault
                                      else "non-finite joint state at activation")
                if self.mount is not None:
                    self.mount.activate()
                state = self._mounted(state)
                self.safety.reset(state)
                filter_ready = True
                self.controller.reset(state)
                iface.configure(self.arm, self.interface_options)
                iface.activate(state)
                if log:
                    log.write({"type": "header", "srlplan_log": 1, "dt": self.dt,
                               "modules": list(self.arm.modules), "placement": self.arm.placement,
                               "n_motors": self.arm.n_motors, "realtime": self.realtime,
                               "started_utc": datetime.now(timezone.utc).isoformat(),
                               **self.header})
            n_ticks = None if self.duration is None else int(round(self.duration / self.dt))
            k = 0
            deadline = time.perf_counter()
            while state is not None and self._stop_reason is None \
                    and (n_ticks is None or k < n_ticks):
                t_start = time.perf_counter()
                if state.fault:
                    raise self._fault(f"fault {state.fault}")
                t = k * self.dt
                tick_events: list[dict] = []
                try:
                    icmd = iface.read(t, state)
                except StopIteration:
                    self.request_stop("interface")
                    break
                raw, info, ok = self._solve(state, icmd, tick_events)
                sent, sev = self.safety.filter(raw, ok)
                tick_events += [e.as_dict() for e in sev]
                hw.write(sent)
                measured = state
                state = hw.read()
                self._note_state(state)
                state = self._mounted(state)
                tick_time = time.perf_counter() - t_start
                overrun = self.realtime and tick_time > self.dt  # lockstep has no deadlines
                if self.realtime and not state.fault:   # a fault is handled at once, not slept on
                    deadline += self.dt
                    delay = deadline - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
                    else:
                        overrun = True
                        deadline = time.perf_counter()  # no catch-up burst after a late tick
                summary.overruns += int(overrun)
                solve_time = float(getattr(info, "solve_time_s", float("nan"))) if info else float("nan")
                solve_times.append(solve_time)
                tick_times.append(tick_time)
                errs = {str(name): float(v) for name, v in
                        (getattr(info, "task_errors", None) or {}).items()} if info else {}
                for name, v in errs.items():
                    if math.isfinite(v):
                        max_err[name] = max(max_err.get(name, 0.0), abs(v))
                if tol_rad is not None and "keep_orientation" in errs:
                    v = errs["keep_orientation"]
                    summary.orientation_ticks_beyond += int(not (abs(v) <= tol_rad))
                for e in tick_events:
                    events[e["kind"]] += 1
                summary.solver_failures += int(not ok)
                record = {
                    "type": "tick", "k": k, "t": t, "hw_t": state.t,
                    "interface": interface_command_record(icmd),
                    "raw_command": _command_record(raw),
                    "command": _command_record(sent),
                    "measured": {"theta": measured.theta, "dtheta": measured.dtheta,
                                 "mount": measured.mount, "fault": measured.fault},
                    "mount_source": None if self.mount is None else self.mount.record(),
                    "task_errors": errs, "solve_time_s": solve_time,
                    "status": str(getattr(info, "status", "exception")) if info else "exception",
                    "message": str(getattr(info, "message", "")) if info else "",
                    "active_constraints": [str(c) for c in
                                           (getattr(info, "active_constraints", None) or [])],
                    "safety": tick_events, "tick_time_s": tick_time, "overrun": overrun,
                    "hold": any(e["kind"] in HOLD_EVENTS for e in tick_events),
                    "fault": state.fault,
                }
                if log:
                    log.write(record)
                if self.on_tick is not None:
                    self.on_tick(record, hw.part)
                k += 1
            if state is not None and state.fault:   # latched on the last tick's read: a fault
                raise self._fault(f"fault {state.fault}")
            summary.stopped_by = self._stop_reason or ("duration" if n_ticks is not None else "end")
        except PluginContractError as exc:
            # a plugin returned what its protocol forbids: stop safely. The interface's
            # breach: the normal stop sequence holds the arm; the hardware's: its state
            # cannot be trusted, so its fault path holds or stops it (on_error).
            summary.stopped_by, summary.error = "plugin", str(exc)
            if exc.role == "hardware" and hw.state != "unconfigured":
                with contextlib.suppress(Exception):  # noqa: BLE001 - must not mask the breach
                    hw.on_error()
        except (HardwareFault, OSError) as exc:
            detected = self._now()
            summary.stopped_by, summary.error = "fault", f"{type(exc).__name__}: {exc}"
            if hw.state != "unconfigured":
                with contextlib.suppress(Exception):  # noqa: BLE001 - on_error must not mask the fault
                    hw.on_error()
            onset = self._fault_onset if self._fault_onset is not None else detected
            hold_sent = self._now()
            fault_record = {"type": "fault", "cause": summary.error,
                            "onset_s": onset, "detected_s": detected, "hold_sent_s": hold_sent,
                            "detection_latency_s": detected - onset,
                            "hold_latency_s": hold_sent - onset,
                            "hw_t": self._fault_hw_t, "last_ok_hw_t": self._last_ok_hw_t,
                            "ticks": len(tick_times)}
        except BaseException as exc:  # a bug in a plugin: the arm still holds, then re-raise
            summary.stopped_by, summary.error = "error", f"{type(exc).__name__}: {exc}"
            raise
        finally:
            summary.ticks = len(tick_times)
            summary.sim_time_s = summary.ticks * self.dt
            try:
                if log and fault_record is not None:
                    log.write(fault_record)
                self._shut_down(filter_ready, summary)
            finally:
                self._finish(summary, wall0, solve_times, tick_times, max_err, events)
        return summary

    def _note_state(self, state: JointState) -> None:
        """Keep the time of the first faulted read and the last good hardware time."""
        if state.fault is None:
            self._last_ok_hw_t = state.t
        elif self._fault_onset is None:
            self._fault_onset, self._fault_hw_t = self._now(), state.t

    def _shut_down(self, filter_ready: bool, summary: RunSummary) -> None:
        """The stop sequence; the hardware is held, powered down and cleaned up even when
        the interface's ``deactivate`` or the hold itself raises. Writes the ``stop``
        record (when the arm was active): why, and when the hold and the power-down went out."""
        hw, log = self.hardware, self.log
        stop = {"type": "stop", "reason": summary.stopped_by,
                "requested_s": self._since_start(self.stop.t), "hold_sent_s": None,
                "deactivated_s": None, "hold": None}
        was_active = hw.state == "active"
        try:
            try:
                if self.interface.state == "active":
                    self.interface.deactivate()
            finally:
                if self.mount is not None:
                    self.mount.deactivate()
        finally:
            try:
                if hw.state == "active":
                    # Hold where the last safe command put the arm, then power down holding
                    # (no safe command yet, e.g. a non-finite first state: the backend's
                    # deactivate holds the measured position).
                    try:
                        if filter_ready:
                            held = self.safety.hold()
                            hw.write(held)
                            stop["hold_sent_s"] = self._now()
                            stop["hold"] = _command_record(held)
                            hw.read()
                    finally:
                        hw.deactivate()
                        stop["deactivated_s"] = self._now()
            finally:
                if hw.state in ("inactive", "error"):
                    hw.cleanup()          # release the link
                if log and was_active:
                    log.write(stop)

    def _since_start(self, t_monotonic: float | None) -> float | None:
        return None if t_monotonic is None else t_monotonic - self._t0

    def _finish(self, summary: RunSummary, wall0: float, solve_times: list[float],
                tick_times: list[float], max_err: dict[str, float], events: Counter) -> None:
        """Fill in the summary's statistics; write it as the log's last record, close the log."""
        summary.wall_time_s = time.perf_counter() - wall0
        finite = [s for s in solve_times if math.isfinite(s)]
        if finite:
            summary.solve_time_median_s = float(np.median(finite))
            summary.solve_time_p99_s = float(np.percentile(finite, 99))
        if tick_times:
            summary.tick_time_median_s = float(np.median(tick_times))
        summary.max_task_error = max_err
        summary.safety_events = dict(events)
        if self.log:
            self.log.write({"type": "summary", **summary.as_dict()})
            self.log.close(keep=True)

    def _solve(self, state: JointState, icmd: InterfaceCommand, tick_events: list[dict]):
        """Run the controller; an exception or a status other than ok is a solver failure
        (the safety filter then holds the last safe command; the message is logged)."""
        try:
            raw, info = self.controller.step(state, icmd)
        except Exception as exc:  # noqa: BLE001 - any controller error holds the arm, reported
            tick_events.append({"kind": "controller_exception", "joints": [],
                                "detail": f"{type(exc).__name__}: {exc}"[:200]})
            return None, None, False
        ok = solver_ok(info)
        return raw, info, ok


def _command_record(cmd: JointCommand | None) -> dict | None:
    if cmd is None:
        return None
    return {"theta_d": jsonable(np.asarray(cmd.theta_d, float)),
            "dtheta_d": jsonable(np.asarray(cmd.dtheta_d, float))}
