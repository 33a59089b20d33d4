"""``sim-wearer``: the ``sim`` backend's simulated wearer as a mount orientation source.

The simulator moves the arm's base with its wearer (:class:`srlplan.backends.hardware.sim.Wearer`,
the Fig. 5B pitch/roll profile or a standing wearer). This source reads that wearer at the
tick's joint-state time, so the controller gets its gravity reference on the same path as
on the real arm (from an observer), not from the backend.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict

from srlplan.backends.base import validate_options
from srlplan.errors import SrlplanInputError
from srlplan.geometry import matrix_quat
from srlplan.observers.base import MountGuard, MountReading, ObserverContext


class SimWearerOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")


class SimWearerObserver:
    """R_world_base(t) of the simulated wearer, with the gyro rate (base frame)."""

    name = "sim-wearer"

    def __init__(self):
        self._hw = None
        self._guard: MountGuard | None = None

    def configure(self, context: ObserverContext, options: dict) -> None:
        validate_options(SimWearerOptions, options, "<observer-opt>",
                         unknown="unknown option (sim-wearer takes none)")
        wearer = getattr(context.hardware, "wearer", None)
        if wearer is None or not callable(getattr(wearer, "base_pose", None)):
            name = getattr(context.hardware, "name", type(context.hardware).__name__)
            raise SrlplanInputError(context.source, "observer",
                                    f"sim-wearer needs the sim backend's wearer; hardware "
                                    f"{name!r} has none (use board-imu, udp or static)")
        self._hw = context.hardware
        self._guard = MountGuard(self.name, max_age_s=max(5 * context.dt, 1e-3))

    def activate(self) -> None:
        self._guard.reset()

    def read(self, now: float) -> MountReading:
        wearer, h = self._hw.wearer, 1e-3
        R = wearer.base_pose(now)[:3, :3]
        W = R.T @ (wearer.base_pose(now + h)[:3, :3] - R) / h     # [omega]_x, base frame
        omega = 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])
        return self._guard.check(float(now), matrix_quat(R), omega, float(now))

    def deactivate(self) -> None:
        return None
