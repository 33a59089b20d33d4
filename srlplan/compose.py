"""The composition root: a plan file wired to its parts and run (``srlplan run``).

Everything that knows both the plan and the backends lives here, and only here
(layer 8, docs/architecture.md): the plugins are looked up by name with their
kinds' checks, instantiated with their options plus what their declared
capabilities ask for (a ``simulated`` hardware backend gets the loop's ``dt``,
clock and the plan's mount pose; an interface that ``uses_plan`` gets the plan's
task data as ``plan_*`` options), the controller and safety filter are built
from the plan's controller section, and the JSON-lines log is opened before
anything moves. The parts are then handed to :class:`srlplan.control.runtime.Runtime`,
which owns their lifecycle.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from srlplan import plugins
from srlplan.backends.base import check_hardware_plugin, check_interface_plugin
from srlplan.backends.interfaces import default_interface
from srlplan.control.mount import MountFeed
from srlplan.control.qp import QPController
from srlplan.control.runtime import RunSummary, Runtime, StopRequest, jsonable
from srlplan.control.safety import SafetyFilter
from srlplan.errors import SrlplanInputError
from srlplan.modules.arm import ArmModel
from srlplan.observers.base import check_observer_plugin
from srlplan.observers.select import select_observer
from srlplan.planner import load_plan
from srlplan.planner.plan import Plan
from srlplan.planner.regions import region_centre


# ----------------------------------------------------------------------------- the log
class JsonlLog:
    """JSON-lines log streamed to a temporary file in the target's folder and renamed
    onto the target by :meth:`close` (fsync first), so the log is absent or complete.
    Records may hold numpy values and non-finite floats (:func:`jsonable`)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        # Checked before the run starts: a log that cannot be written is a user error
        # (exit 2), not a failure of the rename after the whole run.
        if self.path.is_dir():
            raise SrlplanInputError("<cli>", "--log", f"{self.path} is a directory")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, self._tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp",
                                             dir=self.path.parent)
        except OSError as exc:
            raise SrlplanInputError("<cli>", "--log", f"cannot write {self.path}: "
                                    f"{exc.strerror or exc}") from None
        self._fh = os.fdopen(fd, "w", encoding="utf-8")

    def write(self, record: dict) -> None:
        self._fh.write(json.dumps(jsonable(record), allow_nan=False, separators=(",", ":")))
        self._fh.write("\n")

    def close(self, keep: bool = True) -> None:
        if self._fh.closed:
            return
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._fh.close()
        if keep:
            os.replace(self._tmp, self.path)
        else:
            Path(self._tmp).unlink(missing_ok=True)


# ----------------------------------------------------------------------------- options
def parse_options(pairs: list[str], source: str = "<cli>", field: str = "--hw-opt") -> dict:
    """``key=value`` strings -> a nested dict; values parsed as YAML scalars/flow
    collections (``servo.latency=0.02``, ``mount_pose=[[1,0,0,0],...]``)."""
    out: dict = {}
    for item in pairs:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise SrlplanInputError(source, field, f"expected key=value, got {item!r}")
        try:
            parsed = yaml.safe_load(value) if value.strip() else ""
        except yaml.YAMLError as exc:
            raise SrlplanInputError(source, f"{field} {key}", f"cannot parse value: {exc}") from None
        node = out
        parts = key.strip().split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise SrlplanInputError(source, f"{field} {key}", "conflicts with another option")
        node[parts[-1]] = parsed
    return out


# ----------------------------------------------------------------------------- the parts
def hardware_class(name: str) -> type:
    """The hardware plugin class registered as ``name``, checked (exit 2 when unknown/broken)."""
    return plugins.load("hardware", name, check_hardware_plugin, field="--hardware")


def interface_class(name: str) -> type:
    """The interface plugin class registered as ``name``, checked."""
    return plugins.load("interfaces", name, check_interface_plugin, field="--interface")


def build_hardware(name: str, options: dict, *, dt: float, realtime: bool,
                   mount_pose: Any = None, port: str | None = None):
    """Instantiate a hardware plugin. A backend declaring ``simulated`` gets the loop's dt,
    a lockstep or wall clock and the plan's mount pose unless set by the user; ``port``
    becomes the ``port`` option."""
    cls = hardware_class(name)
    opts = dict(options)
    if port is not None:
        opts.setdefault("port", port)
    if "simulated" in cls.capabilities:
        opts.setdefault("dt", dt)
        opts.setdefault("clock", "wall" if realtime else "lockstep")
        if mount_pose is not None:
            opts.setdefault("mount_pose", np.asarray(mount_pose, float).tolist())
    try:
        return cls(**opts)
    except TypeError as exc:
        raise SrlplanInputError("<cli>", "--hw-opt", f"hardware {name!r}: {exc}") from None


def build_interface(name: str):
    """Instantiate an interface plugin by name."""
    return interface_class(name)()


def build_mount_feed(config, hardware_name: str, *, mount_pose: Any, dt: float,
                     observer: str | None = None, observer_options: dict | None = None,
                     source: str = "<plan>") -> MountFeed:
    """The run's mount feed: the observer chosen by :func:`select_observer` (the command
    line, else the plan's ``controller.observer``, else ``sim-wearer`` on a simulated
    backend; a plan that needs a gravity reference on real hardware without one is refused,
    exit 2), or a feed without a source."""
    simulated = "simulated" in hardware_class(hardware_name).capabilities
    chosen = select_observer(config, hardware_name, simulated, cli_name=observer,
                             cli_options=observer_options, source=source)
    if chosen is None:
        return MountFeed(None, mount_pose=mount_pose, dt=dt, source=source)
    name, options = chosen
    cls = plugins.load("observers", name, check_observer_plugin, field="--observer")
    return MountFeed(cls(), options, mount_pose=mount_pose, dt=dt, source=source)


def plan_interface_options(plan: Plan, plan_path: str | Path) -> dict:
    """The plan's task data for an interface that declares ``uses_plan``: whether the
    controller keeps the orientation, its body axis and tool tip, the trajectory path
    (when the trajectory task is enabled) and the centres of the plan's regions (wearer
    frame; region files relative to the task file the plan was solved from)."""
    tasks = plan.controller.tasks
    traj = tasks.trajectory
    base_dir = Path(plan.source).parent if plan.source else Path(plan_path).parent
    return {
        "plan_keep_orientation": bool(tasks.keep_orientation.enabled),
        "plan_tool_axis": list(tasks.keep_orientation.body_axis),
        "plan_tip_offset": list(tasks.end_effector.tip_offset),
        "plan_path": traj.path.model_dump() if traj.enabled and traj.path is not None else None,
        "plan_region_centres": [region_centre(r, base_dir).tolist() for r in plan.regions] or None,
    }


def run_plan(plan_path: str | Path, *, hardware: str = "sim", interface: str | None = None,
             duration: float | None = 10.0, log: str | Path | None = None,
             hw_options: dict | None = None, interface_options: dict | None = None,
             realtime: bool = True, port: str | None = None,
             on_tick: Callable[[dict, Any], None] | None = None,
             observer: str | None = None, observer_options: dict | None = None) -> RunSummary:
    """Run a plan file's controller on a hardware backend (``srlplan run``).

    The interface defaults to the plan's autonomy level
    (:func:`srlplan.backends.interfaces.default_interface`); an interface declaring
    ``uses_plan`` (the autonomous one) receives the plan's task data as options, so it
    can take its mode, circle or waypoints from the plan's controller and regions.

    SIGINT, SIGTERM and SIGHUP are caught from the start (:class:`StopRequest`): one that
    arrives while the plan loads or the QP compiles ends the run before anything is
    configured, one during the run takes the loop's stop path (hold, deactivate, log
    closed with its summary); the exit code is the CLI's (:data:`EXIT_CODES`).
    """
    stop = StopRequest()
    with stop.catching_signals():
        return _run_plan(plan_path, stop, hardware=hardware, interface=interface,
                         duration=duration, log=log, hw_options=hw_options,
                         interface_options=interface_options, realtime=realtime, port=port,
                         on_tick=on_tick, observer=observer, observer_options=observer_options)


def _run_plan(plan_path: str | Path, stop: StopRequest, *, hardware: str, interface: str | None,
              duration: float | None, log: str | Path | None, hw_options: dict | None,
              interface_options: dict | None, realtime: bool, port: str | None,
              on_tick: Callable[[dict, Any], None] | None, observer: str | None = None,
              observer_options: dict | None = None) -> RunSummary:
    plan = load_plan(plan_path)
    config = plan.controller
    arm = ArmModel(placement=plan.chosen.placement, modules=list(plan.chosen.modules))
    if config.arm.modules != arm.modules:
        raise SrlplanInputError(str(plan_path), "controller.arm.modules",
                                "differs from chosen.modules")
    iname = interface or default_interface(plan.chosen.autonomy)
    iopts = dict(interface_options or {})
    iface = build_interface(iname)
    if "uses_plan" in type(iface).capabilities:
        for key, value in plan_interface_options(plan, plan_path).items():
            iopts.setdefault(key, value)
    dt = float(config.solver.dt)
    mount = build_mount_feed(config, hardware, mount_pose=plan.chosen.mount_pose, dt=dt,
                             observer=observer, observer_options=observer_options,
                             source=str(plan_path))
    hw = build_hardware(hardware, hw_options or {}, dt=dt, realtime=realtime,
                        mount_pose=plan.chosen.mount_pose, port=port)
    controller, safety = QPController(config), SafetyFilter.from_config(config)
    run_log = JsonlLog(log) if log is not None else None
    try:
        runtime = Runtime(arm, controller, hw, iface, safety, dt=dt, duration=duration,
                          realtime=realtime, log=run_log, interface_options=iopts,
                          on_tick=on_tick, mount=mount, stop=stop,
                          header={"plan": str(plan_path), "hardware": hardware,
                                  "interface": iname, "observer": mount.name})
    except BaseException:
        if run_log is not None:
            run_log.close(keep=False)   # nothing ran: no log, no temporary file
        raise
    return runtime.run()
