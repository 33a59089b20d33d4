"""The lifecycle of the runtime's parts, kept by the loop (ros2_control's managed
components: a hardware component implements ``on_configure``, ``on_activate``, ...;
the resource manager keeps its state and calls them in order).

States and transitions (one table for every part; a backend implements the
transitions and keeps no lifecycle state of its own)::

    unconfigured --configure--> inactive --activate--> active
    active --deactivate--> inactive --cleanup--> unconfigured
    any configured state --on_error--> error --cleanup--> unconfigured

``read`` is allowed while *inactive* or *active* (state is readable once the link
is up), ``write`` only while *active*. A call out of order is a
:class:`srlplan.errors.HardwareFault` naming the part and both states. A
``configure`` that raises leaves the part *unconfigured* (it releases what it
opened); any other transition that raises leaves it in *error*, from where the
runtime's fault path calls ``on_error`` and ``cleanup`` (ros2_control: a
transition returning ERROR goes to error processing). Every state the part
entered is kept in :attr:`Managed.history`.

What a part returns is checked here, at the boundary (issue 11 item 7): the
hardware's ``activate``/``read`` must give a :class:`JointState` of the arm's size,
the interface's ``read`` an :class:`InterfaceCommand` of its kind's shape
(:func:`srlplan.backends.base.joint_state_problem`, ``interface_command_problem``).
A breach is a :class:`srlplan.errors.PluginContractError` naming the plugin, the
method and what was expected; the runtime stops safely on it.
"""

from __future__ import annotations

from typing import Any, Literal

from srlplan.backends.base import (
    HardwareBackend,
    InterfaceBackend,
    InterfaceCommand,
    JointCommand,
    JointState,
    interface_command_problem,
    joint_state_problem,
)
from srlplan.errors import HardwareFault, PluginContractError, printable
from srlplan.modules.arm import ArmModel

LifecycleState = Literal["unconfigured", "inactive", "active", "error"]

#: transition -> (states it may start from, state it ends in)
TRANSITIONS: dict[str, tuple[tuple[str, ...], str]] = {
    "configure": (("unconfigured",), "inactive"),
    "activate": (("inactive",), "active"),
    "deactivate": (("active",), "inactive"),
    "on_error": (("inactive", "active", "error"), "error"),
    "cleanup": (("inactive", "error"), "unconfigured"),
}


class Managed:
    """One part (hardware or interface) and its lifecycle state."""

    def __init__(self, part: Any, role: str):
        self.part, self.role = part, role
        self.state: LifecycleState = "unconfigured"
        self.history: list[str] = ["unconfigured"]
        self.n_motors: int | None = None     # the arm's, from configure

    def _checked(self, method: str, value: Any, problem: str | None) -> Any:
        if problem is not None:
            raise PluginContractError(self.role, f"{self.role} plugin {self.part.name!r}: "
                                                 f"{method}() broke its contract: "
                                                 f"{printable(problem, 300)}")
        return value

    @property
    def label(self) -> str:
        return f"{self.role} {self.part.name!r}"

    def _require(self, what: str, allowed: tuple[str, ...]) -> None:
        if self.state not in allowed:
            raise HardwareFault(f"{self.label}: {what}() in state {self.state!r}, needs "
                                f"{' or '.join(repr(s) for s in allowed)}")

    def _enter(self, state: LifecycleState) -> None:
        self.state = state
        self.history.append(state)

    def transition(self, name: str, call) -> Any:
        """Check that ``name`` may start from the current state, run ``call()``, enter the
        transition's end state (see the module docstring for a transition that raises)."""
        allowed, end = TRANSITIONS[name]
        self._require(name, allowed)
        try:
            out = call()
        except BaseException:
            if name != "configure":
                self._enter("error")
            raise
        self._enter(end)  # type: ignore[arg-type]
        return out


class ManagedHardware(Managed):
    """A :class:`HardwareBackend` driven through its lifecycle."""

    part: HardwareBackend

    def __init__(self, hardware: HardwareBackend):
        super().__init__(hardware, "hardware")

    @property
    def capabilities(self) -> frozenset[str]:
        return self.part.capabilities

    def configure(self, arm: ArmModel) -> None:
        self.transition("configure", lambda: self.part.configure(arm))
        self.n_motors = arm.n_motors

    def activate(self) -> JointState:
        state = self.transition("activate", self.part.activate)
        return self._checked("activate", state, joint_state_problem(state, self.n_motors))

    def read(self) -> JointState:
        self._require("read", ("inactive", "active"))
        state = self.part.read()
        return self._checked("read", state, joint_state_problem(state, self.n_motors))

    def write(self, command: JointCommand) -> None:
        self._require("write", ("active",))
        self.part.write(command)

    def deactivate(self) -> None:
        self.transition("deactivate", self.part.deactivate)

    def on_error(self) -> None:
        self.transition("on_error", self.part.on_error)

    def cleanup(self) -> None:
        self.transition("cleanup", self.part.cleanup)


class ManagedInterface(Managed):
    """An :class:`InterfaceBackend` driven through its lifecycle (configure, activate,
    read, deactivate; an interface holds no link to clean up)."""

    part: InterfaceBackend

    def __init__(self, interface: InterfaceBackend):
        super().__init__(interface, "interface")

    def configure(self, arm: ArmModel, options: dict) -> None:
        self.transition("configure", lambda: self.part.configure(arm, options))
        self.n_motors = arm.n_motors

    def activate(self, state: JointState) -> None:
        self.transition("activate", lambda: self.part.activate(state))

    def read(self, t: float, state: JointState) -> InterfaceCommand:
        self._require("read", ("active",))
        cmd = self.part.read(t, state)
        return self._checked("read", cmd, interface_command_problem(cmd, self.n_motors))

    def deactivate(self) -> None:
        self.transition("deactivate", self.part.deactivate)
