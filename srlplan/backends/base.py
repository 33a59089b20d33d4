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

from srlplan import plugins
from srlplan.modules.arm import ArmModel

#: Capabilities a hardware backend may declare, and what the composition root then does.
HARDWARE_CAPABILITIES: dict[str, str] = {
    "simulated": "gets the loop's dt, a lockstep or wall clock and the plan's mount pose "
                 "(options dt, clock, mount_pose) unless the user set them; may run faster "
                 "than real time (--no-realtime)",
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
    from pydantic import ValidationError

    from srlplan.errors import SrlplanInputError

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
