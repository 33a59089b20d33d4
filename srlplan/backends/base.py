"""Typed protocols of the runtime's pluggable backends and their plugin checks.

Lifecycle in the manner of ros2_control, driven by the runtime loop
(:mod:`srlplan.control.lifecycle` keeps the state; a backend only implements the
transitions): a backend is created *unconfigured*; ``configure`` brings it to
*inactive* (link up, state readable); ``activate`` to *active* (powered,
accepting commands); every tick the runtime calls ``read`` -> (interface, QP)
-> ``write``; ``deactivate`` holds and powers down (*inactive*); ``on_error`` is
called after a fault and must leave the arm holding or stopped (*error*);
``cleanup`` releases the link (*unconfigured*), after a clean stop or a fault.

On ``activate`` a hardware backend sets its command to the measured state
before enabling torque, so nothing jumps (Fig. S5: the joint-level PID then
tracks (theta_d, dtheta_d)).

What a backend needs from the composition root beyond its options is declared in
``capabilities`` (:data:`HARDWARE_CAPABILITIES`, :data:`INTERFACE_CAPABILITIES`),
never probed. Hardware backends are registered in the ``srlplan.hardware``
entry-point group, interface backends in ``srlplan.interfaces``
(:mod:`srlplan.plugins`); :func:`check_hardware_plugin` and
:func:`check_interface_plugin` are their kinds' checks.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal, Protocol, runtime_checkable

import numpy as np
from pydantic import ValidationError

from srlplan import plugins
from srlplan.errors import SrlplanInputError
from srlplan.modules.arm import ArmModel

#: Capabilities a hardware backend may declare, and what the composition root then does.
HARDWARE_CAPABILITIES: dict[str, str] = {
    "simulated": "gets the loop's dt, a lockstep or wall clock and the plan's mount pose "
                 "(options dt, clock, mount_pose) unless the user set them; may run faster "
                 "than real time (--no-realtime)",
    "mount_imu": "reports the IMU on the arm's base plate: subscribe_imu(rate_hz) after "
                 "configure, imu_sample() -> (t on the JointState.t clock, MOUNT_IMU) | None "
                 "(the board-imu observer)",
}
#: Capabilities an interface backend may declare.
INTERFACE_CAPABILITIES: dict[str, str] = {
    "uses_plan": "gets the plan's task data as options (plan_keep_orientation, plan_tool_axis, "
                 "plan_tip_offset, plan_path, plan_region_centres)",
}


def validate_options(model, options: dict, source: str, *, unknown: str = "unknown option",
                     missing: str | None = None):
    """A backend's keyword options -> ``model``; the first error becomes an
    :class:`srlplan.errors.SrlplanInputError` at ``source`` naming the option (exit 2).

    ``unknown``/``missing``: the messages for an unknown and a missing option.
    """
    try:
        return model(**options)
    except ValidationError as exc:
        err = exc.errors()[0]
        fld = ".".join(str(p) for p in err["loc"])
        msg = {"extra_forbidden": unknown, "missing": missing}.get(err["type"]) or err["msg"]
        raise SrlplanInputError(source, fld, msg) from None


@dataclass(frozen=True)
class JointState:
    """Measured state of the arm.

    Attributes:
        t: time of the measurement [s] (backend clock, monotonic).
        theta: motor angles [rad], shape (3n,), module-major.
        dtheta: motor velocities [rad/s], shape (3n,).
        mount: pose of the arm base in the world frame (4x4), when known
            (simulated wearer, IMU, motion capture); ``None`` otherwise.
        joystick: latest relayed joystick angles [rad], shape (3,), or ``None``.
        fault: a fault code name when the backend is faulted, else ``None``.
    """

    t: float
    theta: np.ndarray
    dtheta: np.ndarray
    mount: np.ndarray | None = None
    joystick: np.ndarray | None = None
    fault: str | None = None


@dataclass(frozen=True)
class JointCommand:
    """Desired joint trajectory point (theta_d, dtheta_d) for every motor [rad, rad/s]."""

    theta_d: np.ndarray
    dtheta_d: np.ndarray


CommandKind = Literal["hold", "ee_pose", "ee_velocity", "joint_position", "joint_velocity"]


@dataclass(frozen=True)
class InterfaceCommand:
    """What an interface asks of the controller this tick (the paper's input u).

    Only the fields that belong to ``kind`` are read. Positions in metres,
    angles in radians, frames: ``"world"`` (gravity-aligned task frame) or
    ``"base"`` (the arm base / mount frame).
    """

    kind: CommandKind = "hold"
    frame: Literal["world", "base"] = "base"
    ee_position: np.ndarray | None = None
    ee_rotation: np.ndarray | None = None
    ee_linear_velocity: np.ndarray | None = None
    ee_angular_velocity: np.ndarray | None = None
    joint_position: np.ndarray | None = None
    joint_velocity: np.ndarray | None = None
    meta: dict = field(default_factory=dict)


@runtime_checkable
class HardwareBackend(Protocol):
    """An arm: simulated, or real over a link. Instantiated with its options as keywords."""

    name: ClassVar[str]
    capabilities: ClassVar[frozenset[str]]

    def configure(self, arm: ArmModel) -> None: ...
    def activate(self) -> JointState: ...
    def read(self) -> JointState: ...
    def write(self, command: JointCommand) -> None: ...
    def deactivate(self) -> None: ...
    def on_error(self) -> None: ...
    def cleanup(self) -> None: ...


@runtime_checkable
class InterfaceBackend(Protocol):
    """A source of commands: joystick, keyboard, autonomous planner, replay.
    Instantiated with no arguments; options arrive in ``configure``."""

    name: ClassVar[str]
    capabilities: ClassVar[frozenset[str]]

    def configure(self, arm: ArmModel, options: dict) -> None: ...
    def activate(self, state: JointState) -> None: ...
    def read(self, t: float, state: JointState) -> InterfaceCommand: ...
    def deactivate(self) -> None: ...


def _is_name(v: Any) -> bool:
    return isinstance(v, str)


def _is_capabilities(v: Any) -> bool:
    return isinstance(v, frozenset) and all(isinstance(c, str) for c in v)


_BACKEND_ATTRIBUTES = {"name": (_is_name, "name: str"),
                       "capabilities": (_is_capabilities, "capabilities: frozenset[str]")}


def check_hardware_plugin(obj: Any) -> str | None:
    """Why ``obj`` is not a hardware plugin: a class with ``name: str``,
    ``capabilities: frozenset[str]`` and every method of :class:`HardwareBackend`
    callable with the protocol's arity; ``None`` when it is one."""
    return plugins.check_class_implements(obj, HardwareBackend, _BACKEND_ATTRIBUTES)


def check_interface_plugin(obj: Any) -> str | None:
    """Why ``obj`` is not an interface plugin (see :class:`InterfaceBackend`)."""
    return plugins.check_class_implements(obj, InterfaceBackend, _BACKEND_ATTRIBUTES)


# ------------------------------------------------------------- what a plugin returns (run time)
def _array_problem(value: Any, shape: tuple[int, ...], name: str) -> str | None:
    """Why ``value`` is not a real numeric array of ``shape`` (``None`` when it is). Values
    may be non-finite: NaN is bad data the safety filter holds on, not a contract breach."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return f"{name} must be numbers of shape {shape}, got {type(value).__name__}"
    if a.shape != shape:
        return f"{name} must have shape {shape}, got {a.shape}"
    return None


#: The fields an InterfaceCommand of each kind must carry (others may be None).
REQUIRED_FIELDS: dict[str, tuple[str, ...]] = {
    "hold": (), "ee_pose": ("ee_position",), "ee_velocity": (),
    "joint_position": ("joint_position",), "joint_velocity": ("joint_velocity",)}


def interface_command_problem(cmd: Any, n_motors: int) -> str | None:
    """Why ``cmd`` breaks the :class:`InterfaceCommand` contract for an arm of ``n_motors``
    motors; ``None`` when it keeps it: an InterfaceCommand, a known ``kind`` and ``frame``,
    the kind's required fields present, every array field of its size (positions and
    velocities (3,), ``ee_rotation`` (3, 3), joint fields (n_motors,)), ``meta`` a dict."""
    if not isinstance(cmd, InterfaceCommand):
        return f"expected an InterfaceCommand, got {type(cmd).__name__}"
    if cmd.kind not in REQUIRED_FIELDS:
        return f"kind must be one of {', '.join(REQUIRED_FIELDS)}, got {cmd.kind!r}"
    if cmd.frame not in ("world", "base"):
        return f"frame must be 'world' or 'base', got {cmd.frame!r}"
    for name in REQUIRED_FIELDS[cmd.kind]:
        if getattr(cmd, name) is None:
            return f"a {cmd.kind} command needs {name}"
    shapes = {"ee_position": (3,), "ee_rotation": (3, 3), "ee_linear_velocity": (3,),
              "ee_angular_velocity": (3,), "joint_position": (n_motors,),
              "joint_velocity": (n_motors,)}
    for name, shape in shapes.items():
        value = getattr(cmd, name)
        if value is not None and (problem := _array_problem(value, shape, name)):
            return problem
    if not isinstance(cmd.meta, dict):
        return f"meta must be a dict, got {type(cmd.meta).__name__}"
    return None


def joint_state_problem(state: Any, n_motors: int) -> str | None:
    """Why ``state`` breaks the :class:`JointState` contract for ``n_motors`` motors; ``None``
    when it keeps it: a JointState, ``t`` a finite number, ``theta``/``dtheta`` (n_motors,),
    ``mount`` None or (4, 4), ``joystick`` None or (3,), ``fault`` None or a string."""
    if not isinstance(state, JointState):
        return f"expected a JointState, got {type(state).__name__}"
    if isinstance(state.t, bool) or not isinstance(state.t, (int, float, np.floating, np.integer)) \
            or not np.isfinite(state.t):
        return f"t must be a finite number [s], got {state.t!r}"
    for name, shape in (("theta", (n_motors,)), ("dtheta", (n_motors,))):
        if problem := _array_problem(getattr(state, name), shape, name):
            return problem
    for name, shape in (("mount", (4, 4)), ("joystick", (3,))):
        value = getattr(state, name)
        if value is not None and (problem := _array_problem(value, shape, name)):
            return problem
    if state.fault is not None and not isinstance(state.fault, str):
        return f"fault must be None or a string, got {type(state.fault).__name__}"
    return None
