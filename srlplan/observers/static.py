"""``static``: the plan's mount pose for a standing wearer (no sensor).

What the simulator assumed before observers existed. It is a gravity reference
only while the wearer stands upright and still; it is never chosen silently
on real hardware (the runtime refuses a keep-orientation plan on a real arm
without a source given): ``--observer static`` says so explicitly.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from srlplan.backends.base import validate_options
from srlplan.errors import SrlplanInputError
from srlplan.geometry import matrix_quat
from srlplan.observers.base import MountReading, ObserverContext


class StaticOptions(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    mount_pose: list[list[float]] | None = Field(
        None, description="T_WB (4x4) instead of the plan's chosen.mount_pose.")


class StaticObserver:
    """The mount's orientation is the plan's (the wearer stands still)."""

    name = "static"

    def __init__(self):
        self._quat: np.ndarray | None = None

    def configure(self, context: ObserverContext, options: dict) -> None:
        o = validate_options(StaticOptions, options, "<observer-opt>",
                             unknown="unknown option (static takes mount_pose)")
        T = context.mount_pose if o.mount_pose is None else np.asarray(o.mount_pose, float)
        if T is None:
            raise SrlplanInputError(context.source, "observer", "static: the plan has no "
                                    "chosen.mount_pose; give --observer-opt mount_pose=[[...]]")
        T = np.asarray(T, dtype=float)
        R = T[:3, :3] if T.shape == (4, 4) else None
        if R is None or not np.all(np.isfinite(T)) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
            raise SrlplanInputError("<observer-opt>", "mount_pose", "expected a 4x4 rigid transform")
        self._quat = matrix_quat(R)

    def activate(self) -> None:
        return None

    def read(self, now: float) -> MountReading:
        return MountReading(float(now), self._quat.copy(), np.zeros(3), "ok")

    def deactivate(self) -> None:
        return None
