"""The PC <-> Arduino Due serial protocol, version 1 (paper, Fig. S8; docs/protocol.md).

Pure encoding and decoding, no I/O. A frame on the wire is::

    COBS( version:u8 | type:u8 | seq:u16 | payload | crc:u16 ) 0x00

little-endian, the CRC being CRC-16/CCITT-FALSE (polynomial 0x1021, initial
value 0xFFFF, no reflection, no final xor; check value 0x29B1 over
``b"123456789"``) over version..payload. COBS (Cheshire and Baker 1999) removes
every 0x00 from the frame, so 0x00 is an unambiguous delimiter and a receiver
resynchronises at the next one after any corruption, at one byte of overhead
per 254. Angles are float32 radians, velocities float32 rad/s, in the motor
order of :class:`srlplan.backends.base.JointState` (module-major, 3 per module).

The same layout is implemented in C++ in ``firmware/robogami_due/src/protocol.*``;
``tests/test_firmware_protocol.py`` checks that both give the same bytes.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag
from typing import ClassVar, Union

import numpy as np

PROTOCOL_VERSION = 1
MAX_MOTORS = 36                      # 12 modules
MAX_PAYLOAD = 16 + 12 * MAX_MOTORS   # the largest message is CONFIG
HEADER_LEN = 4                       # version, type, seq (u16)
CRC_LEN = 2
MAX_RAW_FRAME = HEADER_LEN + MAX_PAYLOAD + CRC_LEN
MAX_ENCODED_FRAME = MAX_RAW_FRAME + MAX_RAW_FRAME // 254 + 1   # COBS worst case
DELIMITER = b"\x00"
NO_MOTOR = 0xFF

_F32 = np.dtype("<f4")


class MsgType(IntEnum):
    """Frame types; 0x0_ session, 0x1_ host -> device, 0x2_ device -> host."""

    HELLO = 0x01            # host -> device: open a session, request a watchdog deadline
    CONFIG = 0x02           # device -> host: protocol version, motors, limits (reply to HELLO)
    HEARTBEAT = 0x03        # host -> device while not streaming commands (link alive)
    ENABLE = 0x10           # host -> device: torque on (target := measured) or off
    JOINT_COMMAND = 0x11    # host -> device: theta_d, dtheta_d for every motor
    PROTECTIVE_STOP = 0x12  # host -> device: hold and latch until ENABLE(on)
    IMU_SUBSCRIBE = 0x13    # host -> device: stream MOUNT_IMU at rate_hz (0: stop)
    JOINT_STATE = 0x20      # device -> host: measured theta, dtheta, status flags
    JOYSTICK = 0x21         # device -> host: three joystick angles relayed from the ESP32
    FAULT = 0x22            # device -> host: a fault code (rate-limited, with a count)
    MOUNT_IMU = 0x23        # device -> host: the mount's orientation (quaternion) and rate


class StatusFlags(IntFlag):
    """Bits of ``JointStateMsg.flags``."""

    ENABLED = 0x01   # torque on, the PID tracks the target
    HOLDING = 0x02   # watchdog hold: no fresh command within the deadline
    STOPPED = 0x04   # protective stop latched (cleared by ENABLE on)
    FAULTED = 0x08   # a servo fault latched (cleared by ENABLE on)
    SESSION = 0x10   # a HELLO was received and the link is alive


class ImuStatus(IntEnum):
    """``MountImuMsg.status``: only OK samples may be used as the mount's orientation."""

    OK = 0            # fused orientation valid
    CALIBRATING = 1   # the sensor runs but its fusion has not converged (not usable yet)
    SENSOR_ERROR = 2  # the sensor answered with an error or an implausible sample
    ABSENT = 3        # no IMU answers on the board's bus


#: MOUNT_IMU stream rates the device accepts [Hz]; IMU_SUBSCRIBE outside is clamped.
IMU_RATE_MIN_HZ, IMU_RATE_MAX_HZ = 100, 200


class FaultCode(IntEnum):
    """Fault codes sent by the device in FAULT frames."""

    BAD_FRAME = 1         # COBS, CRC or length error in a received frame
    VERSION_MISMATCH = 2  # a frame of another protocol version
    UNKNOWN_TYPE = 3      # a frame type the device does not handle
    BAD_PAYLOAD = 4       # payload length does not fit the type
    WATCHDOG = 5          # no fresh command within the deadline: holding
    OUT_OF_RANGE = 6      # a command beyond the limits: rejected, holding, stop latched
    BAD_COMMAND = 7       # non-finite values or wrong motor count: rejected, holding
    NOT_ENABLED = 8       # a command while disabled or stopped: ignored
    MOTOR_ERROR = 9       # a servo reported a hardware error (value: its error byte)
    MOTOR_TIMEOUT = 10    # a servo did not answer on the TTL bus
    JOYSTICK_LOST = 11    # no joystick reading from the ESP32 within its timeout


#: Faults that count as communication errors on the host (bounded tolerance);
#: every other device fault latches a fault on the host.
LINK_FAULTS = frozenset({FaultCode.BAD_FRAME, FaultCode.VERSION_MISMATCH,
                         FaultCode.UNKNOWN_TYPE, FaultCode.BAD_PAYLOAD, FaultCode.NOT_ENABLED,
                         FaultCode.JOYSTICK_LOST})


class ProtocolError(ValueError):
    """A frame that cannot be decoded; ``kind`` names the counter it goes to."""

    def __init__(self, kind: str, message: str):
        self.kind = kind
        super().__init__(f"{kind}: {message}")


# --------------------------------------------------------------------------- CRC and COBS
def crc16(data: bytes, init: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF); ``binascii.crc_hqx`` is this CRC."""
    return binascii.crc_hqx(data, init)


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: the result has no 0x00 byte (delimiter not added)."""
    out = bytearray()
    for chunk in bytes(data).split(b"\x00"):
        # A run longer than 254 non-zero bytes is split by 0xFF codes (no implied zero).
        while len(chunk) >= 254:
            out.append(0xFF)
            out += chunk[:254]
            chunk = chunk[254:]
        out.append(len(chunk) + 1)
        out += chunk
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises ProtocolError("cobs") on a malformed block."""
    data = bytes(data)
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise ProtocolError("cobs", f"zero byte at {i}")
        end = i + code
        if end > n:
            raise ProtocolError("cobs", f"block of {code - 1} bytes overruns the frame at {i}")
        block = data[i + 1:end]
        if b"\x00" in block:
            raise ProtocolError("cobs", "zero byte inside a block")
        out += block
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


# --------------------------------------------------------------------------- frames
@dataclass(frozen=True)
class Frame:
    """A decoded frame: header fields and the raw payload."""

    version: int
    type: int
    seq: int
    payload: bytes


def encode_frame(msg_type: int, seq: int, payload: bytes = b"",
                 version: int = PROTOCOL_VERSION) -> bytes:
    """Header + payload + CRC, COBS-encoded and terminated by the 0x00 delimiter."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    raw = struct.pack("<BBH", version & 0xFF, int(msg_type) & 0xFF, seq & 0xFFFF) + payload
    raw += struct.pack("<H", crc16(raw))
    return cobs_encode(raw) + DELIMITER


def decode_frame(encoded: bytes) -> Frame:
    """Decode one frame given without its delimiter.

    Raises:
        ProtocolError: kind ``cobs``, ``short``, ``long`` or ``crc``. The version
            is returned, not checked: the caller answers a mismatch.
    """
    if len(encoded) > MAX_ENCODED_FRAME:
        raise ProtocolError("long", f"{len(encoded)} bytes")
    raw = cobs_decode(encoded)
    if len(raw) < HEADER_LEN + CRC_LEN:
        raise ProtocolError("short", f"{len(raw)} bytes")
    body, (crc,) = raw[:-CRC_LEN], struct.unpack("<H", raw[-CRC_LEN:])
    if crc16(body) != crc:
        raise ProtocolError("crc", f"got {crc:#06x}, computed {crc16(body):#06x}")
    version, msg_type, seq = struct.unpack("<BBH", body[:HEADER_LEN])
    return Frame(version, msg_type, seq, bytes(body[HEADER_LEN:]))


# --------------------------------------------------------------------------- messages
def _f32(values, n: int, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=_F32).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"{name}: {arr.size} values for {n} motors")
    return arr


@dataclass(frozen=True)
class Hello:
    """HELLO: open a session. ``watchdog_ms`` 0 asks for the device default."""

    TYPE: ClassVar[MsgType] = MsgType.HELLO
    protocol_version: int = PROTOCOL_VERSION
    watchdog_ms: int = 0
    command_rate_hz: int = 200

    def pack(self) -> bytes:
        return struct.pack("<BHH", self.protocol_version, self.watchdog_ms, self.command_rate_hz)

    @classmethod
    def unpack(cls, p: bytes) -> Hello:
        _expect(p, 5, cls)
        return cls(*struct.unpack("<BHH", p))


@dataclass(frozen=True)
class Config:
    """CONFIG: the device's answer to HELLO; limits per motor [rad, rad/s]."""

    TYPE: ClassVar[MsgType] = MsgType.CONFIG
    protocol_version: int
    firmware_version: int          # major << 16 | minor << 8 | patch
    watchdog_ms: int               # the deadline in force
    state_rate_hz: int
    theta_min: np.ndarray
    theta_max: np.ndarray
    dtheta_max: np.ndarray

    @property
    def n_motors(self) -> int:
        return int(np.asarray(self.theta_min).size)

    def pack(self) -> bytes:
        n = self.n_motors
        lim = np.stack([_f32(self.theta_min, n, "theta_min"), _f32(self.theta_max, n, "theta_max"),
                        _f32(self.dtheta_max, n, "dtheta_max")], axis=1)   # (n, 3) per motor
        return struct.pack("<BIHHB", self.protocol_version, self.firmware_version,
                           self.watchdog_ms, self.state_rate_hz, n) + lim.astype(_F32).tobytes()

    @classmethod
    def unpack(cls, p: bytes) -> Config:
        if len(p) < 10:
            raise ProtocolError("payload", f"CONFIG of {len(p)} bytes")
        ver, fw, wd, rate, n = struct.unpack("<BIHHB", p[:10])
        _expect(p, 10 + 12 * n, cls)
        lim = np.frombuffer(p[10:], dtype=_F32).reshape(n, 3).astype(float)
        return cls(ver, fw, wd, rate, lim[:, 0].copy(), lim[:, 1].copy(), lim[:, 2].copy())


@dataclass(frozen=True)
class Heartbeat:
    """HEARTBEAT: host time [us], modulo 2**32."""

    TYPE: ClassVar[MsgType] = MsgType.HEARTBEAT
    t_us: int = 0

    def pack(self) -> bytes:
        return struct.pack("<I", self.t_us & 0xFFFFFFFF)

    @classmethod
    def unpack(cls, p: bytes) -> Heartbeat:
        _expect(p, 4, cls)
        return cls(*struct.unpack("<I", p))


@dataclass(frozen=True)
class Enable:
    """ENABLE: ``on`` 1 clears a stop, sets the target to the measured state, torque on; 0 off."""

    TYPE: ClassVar[MsgType] = MsgType.ENABLE
    on: int = 1

    def pack(self) -> bytes:
        return struct.pack("<B", self.on)

    @classmethod
    def unpack(cls, p: bytes) -> Enable:
        _expect(p, 1, cls)
        return cls(*struct.unpack("<B", p))


class StopReason(IntEnum):
    HOST_REQUEST = 0
    HOST_FAULT = 1
    OPERATOR = 2


@dataclass(frozen=True)
class ProtectiveStop:
    """PROTECTIVE_STOP: hold the measured position (power kept; IEC 60204-1 category 2)."""

    TYPE: ClassVar[MsgType] = MsgType.PROTECTIVE_STOP
    reason: int = StopReason.HOST_REQUEST

    def pack(self) -> bytes:
        return struct.pack("<B", self.reason)

    @classmethod
    def unpack(cls, p: bytes) -> ProtectiveStop:
        _expect(p, 1, cls)
        return cls(*struct.unpack("<B", p))


@dataclass(frozen=True)
class JointCommandMsg:
    """JOINT_COMMAND: theta_d [rad] and dtheta_d [rad/s] for every motor, float32."""

    TYPE: ClassVar[MsgType] = MsgType.JOINT_COMMAND
    theta_d: np.ndarray
    dtheta_d: np.ndarray

    def pack(self) -> bytes:
        n = int(np.asarray(self.theta_d).size)
        return (struct.pack("<B", n) + _f32(self.theta_d, n, "theta_d").tobytes()
                + _f32(self.dtheta_d, n, "dtheta_d").tobytes())

    @classmethod
    def unpack(cls, p: bytes) -> JointCommandMsg:
        if len(p) < 1:
            raise ProtocolError("payload", "empty JOINT_COMMAND")
        n = p[0]
        _expect(p, 1 + 8 * n, cls)
        v = np.frombuffer(p[1:], dtype=_F32).astype(float)
        return cls(v[:n].copy(), v[n:].copy())


@dataclass(frozen=True)
class JointStateMsg:
    """JOINT_STATE: device time [us], last applied command seq, flags, theta, dtheta."""

    TYPE: ClassVar[MsgType] = MsgType.JOINT_STATE
    t_us: int
    command_seq: int
    flags: int
    theta: np.ndarray
    dtheta: np.ndarray

    def pack(self) -> bytes:
        n = int(np.asarray(self.theta).size)
        return (struct.pack("<IHBB", self.t_us & 0xFFFFFFFF, self.command_seq & 0xFFFF,
                            int(self.flags) & 0xFF, n)
                + _f32(self.theta, n, "theta").tobytes() + _f32(self.dtheta, n, "dtheta").tobytes())

    @classmethod
    def unpack(cls, p: bytes) -> JointStateMsg:
        if len(p) < 8:
            raise ProtocolError("payload", f"JOINT_STATE of {len(p)} bytes")
        t_us, seq, flags, n = struct.unpack("<IHBB", p[:8])
        _expect(p, 8 + 8 * n, cls)
        v = np.frombuffer(p[8:], dtype=_F32).astype(float)
        return cls(t_us, seq, flags, v[:n].copy(), v[n:].copy())


@dataclass(frozen=True)
class JoystickMsg:
    """JOYSTICK: the miniature joystick's three potentiometer angles [rad] (Fig. S4)."""

    TYPE: ClassVar[MsgType] = MsgType.JOYSTICK
    t_us: int
    connected: int
    angles: np.ndarray

    def pack(self) -> bytes:
        return (struct.pack("<IB", self.t_us & 0xFFFFFFFF, self.connected)
                + _f32(self.angles, 3, "angles").tobytes())

    @classmethod
    def unpack(cls, p: bytes) -> JoystickMsg:
        _expect(p, 17, cls)
        t_us, connected = struct.unpack("<IB", p[:5])
        return cls(t_us, connected, np.frombuffer(p[5:], dtype=_F32).astype(float))


@dataclass(frozen=True)
class FaultMsg:
    """FAULT: code, motor index (0xFF none), seq of the causing frame, count since last, value."""

    TYPE: ClassVar[MsgType] = MsgType.FAULT
    code: int
    motor: int = NO_MOTOR
    ref_seq: int = 0
    count: int = 1
    value: float = 0.0

    def pack(self) -> bytes:
        return struct.pack("<BBHHf", self.code, self.motor, self.ref_seq & 0xFFFF,
                           min(self.count, 0xFFFF), self.value)

    @classmethod
    def unpack(cls, p: bytes) -> FaultMsg:
        _expect(p, 10, cls)
        return cls(*struct.unpack("<BBHHf", p))

    @property
    def name(self) -> str:
        try:
            return FaultCode(self.code).name
        except ValueError:
            return f"FAULT_{self.code}"


@dataclass(frozen=True)
class ImuSubscribe:
    """IMU_SUBSCRIBE: stream MOUNT_IMU at ``rate_hz`` (clamped to 100-200 Hz; 0 stops it).

    Sent by a host that wants the mount's orientation after CONFIG. A device without
    this message (firmware < 1.1) answers FAULT UNKNOWN_TYPE with ``ref_seq`` of this
    frame, which tells the host that the board reports no IMU. A new HELLO ends the
    subscription (the new host subscribes again).
    """

    TYPE: ClassVar[MsgType] = MsgType.IMU_SUBSCRIBE
    rate_hz: int = 100

    def pack(self) -> bytes:
        return struct.pack("<H", self.rate_hz & 0xFFFF)

    @classmethod
    def unpack(cls, p: bytes) -> ImuSubscribe:
        _expect(p, 2, cls)
        return cls(*struct.unpack("<H", p))


@dataclass(frozen=True)
class MountImuMsg:
    """MOUNT_IMU: orientation of the arm's base plate in the gravity-aligned world frame.

    ``t_us``: device clock at the sample (the JOINT_STATE clock); ``status``:
    :class:`ImuStatus`; ``quat_wxyz``: unit quaternion of R_world_base (w first);
    ``omega``: angular velocity of the base [rad/s] in the base frame (gyro).
    """

    TYPE: ClassVar[MsgType] = MsgType.MOUNT_IMU
    t_us: int
    status: int
    quat_wxyz: np.ndarray
    omega: np.ndarray

    def pack(self) -> bytes:
        return (struct.pack("<IB", self.t_us & 0xFFFFFFFF, int(self.status) & 0xFF)
                + _f32(self.quat_wxyz, 4, "quat_wxyz").tobytes()
                + _f32(self.omega, 3, "omega").tobytes())

    @classmethod
    def unpack(cls, p: bytes) -> MountImuMsg:
        _expect(p, 33, cls)
        t_us, status = struct.unpack("<IB", p[:5])
        v = np.frombuffer(p[5:], dtype=_F32).astype(float)
        return cls(t_us, status, v[:4].copy(), v[4:].copy())


Message = Union[Hello, Config, Heartbeat, Enable, ProtectiveStop, ImuSubscribe, JointCommandMsg,
                JointStateMsg, JoystickMsg, FaultMsg, MountImuMsg]
MESSAGES: dict[int, type] = {m.TYPE: m for m in (Hello, Config, Heartbeat, Enable, ProtectiveStop,
                                                  ImuSubscribe, JointCommandMsg, JointStateMsg,
                                                  JoystickMsg, FaultMsg, MountImuMsg)}


def _expect(p: bytes, n: int, cls) -> None:
    if len(p) != n:
        raise ProtocolError("payload", f"{cls.TYPE.name} of {len(p)} bytes, expected {n}")


def encode(msg: Message, seq: int) -> bytes:
    """A message as one delimited frame on the wire."""
    return encode_frame(msg.TYPE, seq, msg.pack())


def decode_message(frame: Frame) -> Message:
    """The message in ``frame``; ProtocolError ``version``, ``type`` or ``payload`` otherwise."""
    if frame.version != PROTOCOL_VERSION:
        raise ProtocolError("version", f"frame of version {frame.version}, "
                                       f"expected {PROTOCOL_VERSION}")
    cls = MESSAGES.get(frame.type)
    if cls is None:
        raise ProtocolError("type", f"unknown frame type {frame.type:#04x}")
    return cls.unpack(frame.payload)


# --------------------------------------------------------------------------- streaming
@dataclass
class DecoderStats:
    """Counters of a :class:`StreamDecoder`; ``errors`` by kind."""

    frames: int = 0
    bytes_in: int = 0
    bytes_discarded: int = 0
    errors: dict[str, int] = field(default_factory=dict)

    @property
    def total_errors(self) -> int:
        return sum(self.errors.values())


class StreamDecoder:
    """Split a byte stream at 0x00 delimiters and decode frames, never raising.

    Any corruption (flipped bits, dropped bytes, garbage) costs at most the
    frames it touches: the decoder discards up to the next delimiter and goes
    on. An over-long run without a delimiter is discarded as ``long``.
    ``feed`` returns ``(frames, errors)``; errors are ProtocolError instances
    (also counted in ``stats``). Messages are decoded by :func:`decode_message`.
    """

    def __init__(self, max_frame: int = MAX_ENCODED_FRAME):
        self.max_frame = max_frame
        self._buf = bytearray()
        self._skipping = False
        self.stats = DecoderStats()

    def _error(self, exc: ProtocolError, errors: list) -> None:
        self.stats.errors[exc.kind] = self.stats.errors.get(exc.kind, 0) + 1
        errors.append(exc)

    def feed(self, data: bytes) -> tuple[list[Frame], list[ProtocolError]]:
        frames: list[Frame] = []
        errors: list[ProtocolError] = []
        self.stats.bytes_in += len(data)
        self._buf += data
        while True:
            end = self._buf.find(0)
            if end < 0:
                if len(self._buf) > self.max_frame:
                    if not self._skipping:
                        self._error(ProtocolError("long", "no delimiter"), errors)
                    self.stats.bytes_discarded += len(self._buf)
                    self._buf.clear()
                    self._skipping = True
                break
            chunk = bytes(self._buf[:end])
            del self._buf[:end + 1]
            if self._skipping:           # tail of an over-long run
                self.stats.bytes_discarded += len(chunk) + 1
                self._skipping = False
                continue
            if not chunk:                # back-to-back delimiters: idle filler
                continue
            try:
                frames.append(decode_frame(chunk))
                self.stats.frames += 1
            except ProtocolError as exc:
                self.stats.bytes_discarded += len(chunk) + 1
                self._error(exc, errors)
        return frames, errors

    def count(self, kind: str) -> None:
        """Count an error found after framing (``version``, ``type``, ``payload``)."""
        self.stats.errors[kind] = self.stats.errors.get(kind, 0) + 1
