"""``board-imu``: the IMU on the arm's base plate, read by the controller board and sent
over the serial link (MOUNT_IMU, docs/protocol.md; e.g. a BNO055 or an ICM-20948).

Needs a hardware backend that declares the ``mount_imu`` capability
(``robogami-serial``: ``subscribe_imu``, ``imu_sample``). Sample times are on the joint
state's device clock, so the age of the newest sample at the tick's ``JointState.t`` is
measured without the host's scheduling in it. A sample the board does not mark OK, a stale, non-unit or
backwards one is a fault that holds the arm.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from srlplan.backends.base import validate_options
from srlplan.errors import SrlplanInputError
from srlplan.observers.base import MountGuard, MountReading, ObserverContext

_STATUS = {1: "calibrating (fusion not converged)", 2: "sensor error", 3: "no IMU on the bus"}


class BoardImuOptions(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    rate_hz: int = Field(200, ge=100, le=200, description="MOUNT_IMU rate asked of the board [Hz].")
    max_age_s: float = Field(0.025, gt=0, le=1.0,
                             description="Older newest sample -> stale (5 periods at 200 Hz) [s].")
    norm_tolerance: float = Field(0.02, gt=0, le=0.5, description="Allowed | |q| - 1 |.")


class BoardImuObserver:
    """The newest MOUNT_IMU of the robogami-serial backend, checked."""

    name = "board-imu"

    def __init__(self):
        self._hw = None
        self._guard: MountGuard | None = None

    def configure(self, context: ObserverContext, options: dict) -> None:
        o = validate_options(BoardImuOptions, options, "<observer-opt>",
                             unknown="unknown option (board-imu takes rate_hz, max_age_s, "
                                     "norm_tolerance)")
        hw = context.hardware
        if "mount_imu" not in getattr(hw, "capabilities", frozenset()):   # declared, not probed
            name = getattr(hw, "name", type(hw).__name__)
            raise SrlplanInputError(context.source, "observer",
                                    f"board-imu needs a board that reports its IMU "
                                    f"(robogami-serial); hardware {name!r} does not (use udp "
                                    "or static)")
        hw.subscribe_imu(o.rate_hz)
        self._hw = hw
        self._guard = MountGuard(self.name, o.max_age_s, norm_tolerance=o.norm_tolerance)

    def activate(self) -> None:
        self._guard.reset()

    def read(self, now: float) -> MountReading:
        sample = self._hw.imu_sample()
        if sample is None:
            return self._guard.check(now, (1.0, 0, 0, 0), None, now, "no-data",
                                     "no MOUNT_IMU received")
        t, msg = sample
        if msg.status != 0:
            return self._guard.check(t, msg.quat_wxyz, None, now, "sensor",
                                     f"the board reports {_STATUS.get(msg.status, msg.status)}")
        return self._guard.check(t, msg.quat_wxyz, msg.omega, now)

    def deactivate(self) -> None:
        return None
