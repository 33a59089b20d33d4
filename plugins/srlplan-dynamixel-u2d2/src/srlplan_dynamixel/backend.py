"""``dynamixel-u2d2``: a ``HardwareBackend`` that drives the Dynamixel servos directly.

Paper, Methods "Robogami Third Arm: Design and Capacity" and Fig. S8: the PC sends
(theta_d, dtheta_d) to an Arduino Due that runs the joint loops over TTL. Here the
PC talks TTL itself through a ROBOTIS U2D2 and dynamixel-sdk (Protocol 2.0); each
servo runs in position mode and its own position PID tracks theta_d (dtheta_d is
not sent: the X-series position loop has no velocity feed-forward input).

Transitions (srlplan.backends.base, ros2_control manner; srlplan's runtime keeps the
lifecycle state and calls them in order):

* ``configure(arm)``: open the port, ping every servo (one per motor, module-major
  ids ``1..3n`` unless ``ids`` is given), torque off, position mode, status
  return delay (``return_delay_us``, default 0), and the
  servo's own Min/Max Position Limit set to the module's motor limits (5-85 deg,
  Methods "SRL Workspace Calculation", Eq. 6) so a servo refuses any goal outside them.
* ``activate()``: read the state, write goal = present position, then torque on
  (nothing jumps).
* ``read()``: one GroupSyncRead of present velocity + position (8 bytes per servo).
* ``write(cmd)``: clamp to the limits, one GroupSyncWrite of goal positions. A
  command of the wrong shape or with NaN is not sent (the servos keep the last
  goal, i.e. hold) and raises ``HardwareFault``.
* Communication errors are tolerated for ``comm_timeout_s``; after that the
  state carries ``fault="comm_timeout"``. A servo hardware alert (status error
  bit 7) gives ``fault="servo_alert:<id>"``.
* ``deactivate()`` / ``on_error()``: goal = last measured position (hold); torque
  stays on unless ``torque_off_on_deactivate`` (the worn arm would drop). A
  protective stop only: an emergency stop must cut servo power in hardware.
* ``cleanup()``: close the port.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np
from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, GroupSyncWrite, PacketHandler, PortHandler
from pydantic import BaseModel, ConfigDict, Field

from srlplan.backends.base import JointCommand, JointState
from srlplan.errors import HardwareFault, SrlplanInputError
from srlplan.io import validate
from srlplan.modules.arm import ArmModel
from srlplan.modules.types import motor_limits
from srlplan_dynamixel import control_table as ct
from srlplan_dynamixel.emulated_bus import EmulatedBus, EmulatedPortHandler


class DynamixelOptions(BaseModel):
    """Constructor options (``--hw-opt key=value``)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    port: str = Field("/dev/ttyUSB0", description="U2D2 serial device, or 'emulated'.")
    baudrate: int = Field(1_000_000, description="Bus baud rate (the servos' setting).")
    ids: list[int] | None = Field(None, description="Servo id per motor, module-major; default 1..3n.")
    zero_ticks: list[int] | float = Field(
        2048, description="Goal position [ticks] at motor angle 0, per motor or one for all.")
    direction: list[int] | int = Field(1, description="+1 / -1 per motor or one for all.")
    comm_timeout_s: float = Field(0.1, gt=0.0, le=2.0,
                                  description="Tolerated time without a good state read [s].")
    torque_off_on_deactivate: bool = Field(False, description="Release the servos on deactivate.")
    return_delay_us: int = Field(0, ge=0, le=508, multiple_of=2,
                                 description="Servo status-return delay [us]; the factory 500 us "
                                             "per servo would not fit 9 servos in a 5 ms tick.")


class DynamixelU2D2:
    """HardwareBackend over a U2D2 (or an in-memory emulated bus)."""

    name = "dynamixel-u2d2"
    capabilities: frozenset[str] = frozenset()

    def __init__(self, port_handler: PortHandler | None = None,
                 clock: Callable[[], float] = time.monotonic, **options: Any) -> None:
        self.options = validate(DynamixelOptions, options, "<hardware:dynamixel-u2d2 options>")
        self._port = port_handler
        self._clock = clock
        self._ph = PacketHandler(2.0)
        self._torque_on = False
        self._last_state: JointState | None = None
        self._last_good_read = -math.inf
        self._last_read_ok = False
        self.comm_errors = 0

    # ------------------------------------------------------------------ helpers
    def _per_motor(self, value, n: int, field: str) -> np.ndarray:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)) if np.ndim(value) == 0 \
            else np.asarray(value, dtype=float)
        if arr.shape != (n,):
            raise SrlplanInputError("<hardware:dynamixel-u2d2 options>", field,
                                    f"expected one value or {n} values (one per motor), got {len(arr)}")
        return arr.copy()

    def _check(self, result: int, error: int, what: str, dxl_id: int) -> None:
        if result != COMM_SUCCESS:
            raise HardwareFault(f"{what} id {dxl_id}: {self._ph.getTxRxResult(result)}")
        if error & 0x7F:
            raise HardwareFault(f"{what} id {dxl_id}: "
                                f"{ct.INSTRUCTION_ERRORS.get(error & 0x7F, 'error')} ({error})")

    def _write_each(self, reg: tuple[int, int], values) -> None:
        addr, n = reg
        write = {1: self._ph.write1ByteTxRx, 4: self._ph.write4ByteTxRx}[n]
        for dxl_id, v in zip(self.ids, values):
            result, error = write(self._port, dxl_id, addr, int(v) & (2 ** (8 * n) - 1))
            self._check(result, error, f"write {addr}", dxl_id)

    def _sync_goal(self, ticks: np.ndarray) -> None:
        self._goal_writer.clearParam()
        raw = ticks.astype(np.int64) & 0xFFFFFFFF
        for dxl_id, t in zip(self.ids, raw.tolist()):
            self._goal_writer.addParam(dxl_id, list(int(t).to_bytes(4, "little")))
        result = self._goal_writer.txPacket()
        if result != COMM_SUCCESS:
            self.comm_errors += 1
            raise HardwareFault(f"sync write of goal positions: {self._ph.getTxRxResult(result)}")

    # ------------------------------------------------------------------ lifecycle
    def configure(self, arm: ArmModel) -> None:
        o = self.options
        n = arm.n_motors
        self.ids = list(o.ids) if o.ids is not None else list(range(1, n + 1))
        if len(self.ids) != n or len(set(self.ids)) != n or not all(0 <= i < 253 for i in self.ids):
            raise SrlplanInputError("<hardware:dynamixel-u2d2 options>", "ids",
                                    f"need {n} distinct servo ids in 0..252 (one per motor), got {self.ids}")
        self.zero = self._per_motor(o.zero_ticks, n, "zero_ticks")
        self.direction = self._per_motor(o.direction, n, "direction")
        if not np.all(np.isin(self.direction, (-1.0, 1.0))):
            raise SrlplanInputError("<hardware:dynamixel-u2d2 options>", "direction", "each must be +1 or -1")
        specs = arm.specs()
        self.lo, self.hi, _ = motor_limits(specs)
        if self._port is None:
            if o.port == "emulated":  # servos powered up folded flat (motors at the lower limit)
                flat = ct.rad_to_ticks(self.lo, self.zero, self.direction)
                bus = EmulatedBus(self.ids, dict(zip(self.ids, flat.tolist())), clock=self._clock)
                self._port = EmulatedPortHandler(bus)
            else:
                self._port = PortHandler(o.port)
        try:
            opened = self._port.openPort() and self._port.setBaudRate(o.baudrate)
        except Exception as exc:  # pyserial: no such device, permission denied
            raise HardwareFault(f"cannot open {o.port}: {exc}") from exc
        if not opened:
            raise HardwareFault(f"cannot open {o.port} at {o.baudrate} baud")
        for dxl_id in self.ids:
            _, result, error = self._ph.ping(self._port, dxl_id)
            self._check(result, error, "ping", dxl_id)
        self._write_each(ct.TORQUE_ENABLE, [0] * n)
        self._write_each(ct.OPERATING_MODE, [ct.OPERATING_MODE_POSITION] * n)
        self._write_each(ct.RETURN_DELAY_TIME, [o.return_delay_us // 2] * n)
        t_lo = ct.rad_to_ticks(self.lo, self.zero, self.direction)
        t_hi = ct.rad_to_ticks(self.hi, self.zero, self.direction)
        self._tick_min, self._tick_max = np.minimum(t_lo, t_hi), np.maximum(t_lo, t_hi)
        self._write_each(ct.MIN_POSITION_LIMIT, self._tick_min)
        self._write_each(ct.MAX_POSITION_LIMIT, self._tick_max)
        self._state_reader = GroupSyncRead(self._port, self._ph, *ct.STATE_BLOCK)
        for dxl_id in self.ids:
            self._state_reader.addParam(dxl_id)
        self._goal_writer = GroupSyncWrite(self._port, self._ph, *ct.GOAL_POSITION)
        self._last_good_read = self._clock()
        self._fresh_state("configure")

    def _fresh_state(self, what: str, attempts: int = 3) -> JointState:
        """A state from a successful sync read (never a stale or NaN one), else HardwareFault."""
        for _ in range(attempts):
            state = self.read()
            if self._last_read_ok:
                if state.fault:
                    raise HardwareFault(f"cannot {what}: {state.fault}")
                return state
        raise HardwareFault(f"cannot {what}: no state from the servos ({attempts} sync reads failed)")

    def activate(self) -> JointState:
        state = self._fresh_state("activate")
        # command = measured state before torque on (nothing jumps)
        self._sync_goal(ct.rad_to_ticks(np.clip(state.theta, self.lo, self.hi), self.zero, self.direction))
        self._write_each(ct.TORQUE_ENABLE, [1] * len(self.ids))
        self._torque_on = True
        return state

    def _sync_read_state(self) -> tuple[np.ndarray, list[int]] | None:
        """One SYNC_READ of present velocity + position; ((n, 2) int32, error bytes) or None.

        The SDK's ``GroupSyncRead`` sends the instruction; its status packets are
        received one per servo with ``readRx`` (what ``GroupSyncRead.rxPacket`` does)
        so that each status packet's error byte (hardware alert bit) is kept.
        """
        if self._state_reader.txPacket() != COMM_SUCCESS:
            return None
        blocks, errors = [], []
        for dxl_id in self.ids:
            data, result, error = self._ph.readRx(self._port, dxl_id, ct.STATE_BLOCK[1])
            if result != COMM_SUCCESS or len(data) != ct.STATE_BLOCK[1]:
                return None
            blocks.append(bytes(data))
            errors.append(error)
        return np.frombuffer(b"".join(blocks), dtype="<i4").reshape(len(self.ids), 2), errors

    def read(self) -> JointState:
        now = self._clock()
        got = self._sync_read_state()
        if got is not None:
            raw, errors = got  # columns: present velocity (128), present position (132)
            theta = ct.ticks_to_rad(raw[:, 1], self.zero, self.direction)
            dtheta = raw[:, 0] * ct.VELOCITY_UNIT_RAD_S * self.direction
            alerts = [i for i, e in zip(self.ids, errors) if e & ct.ALERT_BIT]
            fault = f"servo_alert:{','.join(map(str, alerts))}" if alerts else None
            self._last_good_read, self._last_read_ok = now, True
            self._last_state = JointState(t=now, theta=theta, dtheta=dtheta, fault=fault)
            return self._last_state
        self._last_read_ok = False
        self.comm_errors += 1
        fault = "comm_timeout" if now - self._last_good_read > self.options.comm_timeout_s else None
        last = self._last_state
        if last is None:
            return JointState(t=now, theta=np.full(len(self.ids), np.nan),
                              dtheta=np.zeros(len(self.ids)), fault=fault)
        # the last measurement, with its own time: a stale state is not stamped as a new one
        return JointState(t=last.t, theta=last.theta, dtheta=np.zeros(len(self.ids)), fault=fault)

    def write(self, command: JointCommand) -> None:
        theta = np.asarray(command.theta_d, dtype=float)
        if theta.shape != (len(self.ids),) or not np.all(np.isfinite(theta)):
            raise HardwareFault(f"refused command: expected {len(self.ids)} finite angles, "
                                f"got shape {theta.shape}")
        ticks = ct.rad_to_ticks(np.clip(theta, self.lo, self.hi), self.zero, self.direction)
        self._sync_goal(np.clip(ticks, self._tick_min, self._tick_max))

    def _hold(self) -> None:
        last = self._last_state
        if last is not None and np.all(np.isfinite(last.theta)):
            try:
                self._sync_goal(np.clip(ct.rad_to_ticks(last.theta, self.zero, self.direction),
                                        self._tick_min, self._tick_max))
            except HardwareFault:
                pass  # link gone: the servos keep their last goal, which holds

    def deactivate(self) -> None:
        if self._torque_on:
            self._hold()
            if self.options.torque_off_on_deactivate:
                self._torque_on = False
                self._write_each(ct.TORQUE_ENABLE, [0] * len(self.ids))

    def on_error(self) -> None:
        self._hold()

    def cleanup(self) -> None:
        """Release the bus: close the port (also after a failed deactivate)."""
        if self._port is not None and self._port.is_open:
            self._port.closePort()
        self._torque_on = False
