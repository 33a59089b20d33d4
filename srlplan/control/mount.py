"""The runtime's mount feed: every tick's ``JointState.mount`` from a mount observer (issue 11).

One code path for every backend: the simulator's wearer (``sim-wearer``), the board's
IMU (``board-imu``), a tracker (``udp``) or the plan's pose (``static``) all reach the
controller the same way. :class:`MountFeed` wraps the chosen
:class:`srlplan.observers.base.MountObserver` in the runtime's lifecycle:

* ``configure(hardware)`` after the hardware's ``configure`` (a source may need the link,
  e.g. ``board-imu`` subscribes to the board's IMU), before anything moves;
* ``activate()`` after the hardware's ``activate``;
* ``apply(state)`` on the state of every tick: the mount from the reading
  (:func:`srlplan.observers.base.mount_matrix`: rotation from the source, translation
  from the plan); a reading that is not ``ok`` raises :class:`HardwareFault`, so the
  runtime holds the arm as for a stale joint state;
* ``deactivate()`` in the stop sequence (also after a failed activation).

Without an observer (a real arm and a plan that needs no gravity reference, see
:func:`srlplan.observers.select.select_observer`) the mount is ``None``: the controller's
world frame is the arm's base frame.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from srlplan.backends.base import JointState
from srlplan.errors import HardwareFault
from srlplan.observers.base import MountObserver, MountReading, ObserverContext, mount_matrix


class MountFeed:
    """``JointState.mount`` from ``observer`` (or None without one)."""

    def __init__(self, observer: MountObserver | None, options: dict | None = None, *,
                 mount_pose: Any = None, dt: float = 0.005, source: str = "<plan>"):
        self.observer = observer
        self.options = dict(options or {})
        self.mount_pose = None if mount_pose is None else np.asarray(mount_pose, dtype=float)
        self.dt, self.source = float(dt), source
        self.last: MountReading | None = None
        self._configured = False

    @property
    def name(self) -> str | None:
        return None if self.observer is None else str(getattr(self.observer, "name", "?"))

    def configure(self, hardware) -> None:
        if self.observer is not None:
            self.observer.configure(ObserverContext(self.mount_pose, hardware, self.dt,
                                                    self.source), dict(self.options))
            self._configured = True

    def activate(self) -> None:
        if self.observer is not None:
            self.observer.activate()

    def apply(self, state: JointState) -> JointState:
        """The state with this tick's mount; HardwareFault when the source is not ok."""
        if self.observer is None:
            return dataclasses.replace(state, mount=None)
        reading = self.observer.read(float(state.t))
        if not isinstance(reading, MountReading):
            raise HardwareFault(f"observer {self.name!r}: read() returned "
                                f"{type(reading).__name__}, expected a MountReading")
        bad = _malformed(reading)
        if bad:
            raise HardwareFault(f"observer {self.name!r}: read() returned a MountReading with "
                                f"{bad}")
        self.last = reading
        if not reading.ok:
            raise HardwareFault(f"observer {self.name}: {reading.status}: {reading.detail}")
        return dataclasses.replace(state, mount=mount_matrix(reading, self.mount_pose))

    def record(self) -> dict | None:
        """The last reading for the tick's log record."""
        r = self.last
        if r is None:
            return None
        return {"source": self.name, "t": r.t, "status": r.status,
                "quat_wxyz": r.quat_wxyz, "omega": r.omega}

    def deactivate(self) -> None:
        if self.observer is not None and self._configured:   # also releases a socket
            self._configured = False
            self.observer.deactivate()


def _malformed(r: MountReading) -> str:
    """What makes a plugin's reading unusable ('' when it is well formed): the plugin boundary
    check of docs/plugins.md, so a third-party source can only hold the arm, never crash the loop."""
    try:
        t = float(r.t)
        q = np.asarray(r.quat_wxyz, dtype=float)
        w = None if r.omega is None else np.asarray(r.omega, dtype=float)
    except (TypeError, ValueError):
        return "fields that are not numbers (expected t: float, quat_wxyz: (4,), omega: (3,) | None)"
    if not np.isfinite(t):
        return f"t = {t} (expected a finite time)"
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        return f"quat_wxyz of shape {q.shape} (expected 4 finite numbers, w first)"
    if r.ok and abs(float(np.linalg.norm(q)) - 1.0) > 1e-3:
        return f"a quaternion of norm {float(np.linalg.norm(q)):.4g} (expected a unit quaternion)"
    if w is not None and (w.shape != (3,) or not np.all(np.isfinite(w))):
        return f"omega of shape {w.shape} (expected 3 finite numbers or None)"
    return ""
