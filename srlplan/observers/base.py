"""The mount-observer protocol (layer 4): timestamped orientation of the arm's base.

A source of the mount's orientation R_world_base (the arm base frame B in the
gravity-aligned world frame; docs/architecture.md, "Frames") implements::

    configure(context: ObserverContext, options: dict) -> None
    activate() -> None
    read(now: float) -> MountReading
    deactivate() -> None

``now`` is the time of the tick's joint state (``JointState.t``, the hardware
backend's clock). A reading whose ``status`` is not ``"ok"`` is a fault: the
runtime holds the arm and ends the run (as for a stale joint state). Sources
share one set of checks, :class:`MountGuard`: a non-finite or non-unit
quaternion, an implausible rate, time going backwards, or a sample older than
the source's ``max_age_s`` is a fault, latched.

The runtime turns a reading into ``JointState.mount`` with :func:`mount_matrix`:
the rotation from the reading, the translation from the plan's mount pose (an
orientation source does not know where the base is; on a moving wearer the
base's translation is taken as the standing one's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from srlplan import plugins
from srlplan.geometry import quat_matrix

#: Reading statuses; every one but ``ok`` holds the arm.
Status = Literal["ok", "stale", "implausible", "sensor", "no-data"]


@dataclass(frozen=True)
class MountReading:
    """One orientation sample of the mount.

    Attributes:
        t: sample time [s] on the clock of ``read``'s ``now``.
        quat_wxyz: unit quaternion of R_world_base, shape (4,), w first.
        omega: angular velocity of the base [rad/s] in the base frame (a gyro), or None.
        status: ``ok``, or why the reading must not be used.
        detail: one line for the log and the fault message.
    """

    t: float
    quat_wxyz: np.ndarray
    omega: np.ndarray | None
    status: Status
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.status == "ok"


@dataclass(frozen=True)
class ObserverContext:
    """What a source may use: the plan's mount pose (4x4 T_WB for a standing wearer,
    or None), the configured hardware backend, the control period, the plan's path."""

    mount_pose: np.ndarray | None
    hardware: Any
    dt: float
    source: str = "<cli>"
    extra: dict = field(default_factory=dict)


@runtime_checkable
class MountObserver(Protocol):
    """A source of the mount's orientation (entry-point group ``srlplan.observers``)."""

    name: str

    def configure(self, context: ObserverContext, options: dict) -> None: ...
    def activate(self) -> None: ...
    def read(self, now: float) -> MountReading: ...
    def deactivate(self) -> None: ...


def check_observer_plugin(obj: Any) -> str | None:
    """Why ``obj`` is not an observer plugin: a class with ``name: str`` and every method
    of :class:`MountObserver` callable with the protocol's arity; ``None`` when it is one."""
    return plugins.check_class_implements(
        obj, MountObserver, {"name": (lambda v: isinstance(v, str), "name: str")})


def mount_matrix(reading: MountReading, mount_pose: np.ndarray | None) -> np.ndarray:
    """``JointState.mount`` from a reading: R from the quaternion, translation from the
    plan's mount pose (zero when the plan has none)."""
    T = np.eye(4)
    T[:3, :3] = quat_matrix(reading.quat_wxyz)
    if mount_pose is not None:
        T[:3, 3] = np.asarray(mount_pose, float)[:3, 3]
    return T


def _angle_between(q1: np.ndarray, q2: np.ndarray) -> float:
    """Rotation angle [rad] between two unit quaternions (sign-free)."""
    return 2.0 * math.acos(min(1.0, abs(float(np.dot(q1, q2)))))


class MountGuard:
    """The checks every source applies, like the joint state's (docs/protocol.md).

    Args:
        source: name for the messages.
        max_age_s: a sample older than this at ``now`` is ``stale``.
        norm_tolerance: | |q| - 1 | beyond this is ``implausible``.
        max_rate: angular speed [rad/s] beyond which a gyro rate, or the rotation
            between two samples over their time difference, is ``implausible``
            (35 rad/s: the full range of a BNO055 / ICM-20948 gyro, 2000 deg/s).
        jump_allowance: rotation [rad] allowed on top of ``max_rate`` between samples.

    Once a fault is found it is latched: every later reading repeats it.
    """

    def __init__(self, source: str, max_age_s: float, *, norm_tolerance: float = 0.02,
                 max_rate: float = 35.0, jump_allowance: float = 0.05):
        self.source, self.max_age_s = source, float(max_age_s)
        self.norm_tolerance, self.max_rate = float(norm_tolerance), float(max_rate)
        self.jump_allowance = float(jump_allowance)
        self._last: tuple[float, np.ndarray] | None = None
        self.fault: MountReading | None = None

    def reset(self) -> None:
        self._last, self.fault = None, None

    def _bad(self, t: float, status: Status, detail: str) -> MountReading:
        self.fault = MountReading(t, np.array([1.0, 0.0, 0.0, 0.0]), None, status,
                                  f"{self.source}: {detail}")
        return self.fault

    def check(self, t: float, quat_wxyz, omega, now: float, status: Status = "ok",
              detail: str = "") -> MountReading:
        """A checked reading of the sample (t, quat, omega) at time ``now``."""
        if self.fault is not None:
            return self.fault
        if status != "ok":
            return self._bad(t, status, detail or status)
        q = np.asarray(quat_wxyz, dtype=float).reshape(-1)
        w = None if omega is None else np.asarray(omega, dtype=float).reshape(-1)
        if not math.isfinite(t):
            return self._bad(now, "implausible", f"sample time {t}")
        if q.shape != (4,) or not np.all(np.isfinite(q)):
            return self._bad(t, "implausible", f"quaternion {q.tolist()} is not 4 finite numbers")
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > self.norm_tolerance:
            return self._bad(t, "implausible", f"quaternion norm {norm:.4f} (expected 1 within "
                                               f"{self.norm_tolerance:g})")
        q = q / norm
        if w is not None:
            if w.shape != (3,) or not np.all(np.isfinite(w)):
                return self._bad(t, "implausible", f"angular velocity {w.tolist()} is not 3 "
                                                   "finite numbers")
            if float(np.linalg.norm(w)) > self.max_rate:
                return self._bad(t, "implausible", f"angular speed {np.linalg.norm(w):.1f} rad/s "
                                                   f"beyond {self.max_rate:g} rad/s")
        if self._last is not None:
            t0, q0 = self._last
            if t < t0:
                return self._bad(t, "implausible", f"sample time went backwards by "
                                                   f"{1e3 * (t0 - t):.1f} ms")
            turn = _angle_between(q0, q)
            if turn > self.max_rate * (t - t0) + self.jump_allowance:
                return self._bad(t, "implausible", f"orientation jumped {math.degrees(turn):.1f} "
                                                   f"deg in {1e3 * (t - t0):.1f} ms")
        age = now - t
        if age > self.max_age_s:
            return self._bad(t, "stale", f"newest sample is {1e3 * age:.0f} ms old (limit "
                                         f"{1e3 * self.max_age_s:.0f} ms)")
        self._last = (t, q)
        return MountReading(t, q, w, "ok", detail)
