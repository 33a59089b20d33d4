"""``udp``: an external tracker (motion capture, a phone) as a stream of JSON datagrams.

Each datagram (at most 1024 bytes, UTF-8) is one sample::

    {"t": 12.345, "quat_wxyz": [w, x, y, z], "omega": [wx, wy, wz] | null, "status": "ok"}

``t``: the tracker's own clock [s] (must not go backwards); ``quat_wxyz``: R_world_base;
``omega``: the base's angular velocity in the base frame [rad/s] (optional); ``status``:
``ok`` or anything else (the tracker lost the body: a fault). The age of a sample is
measured on this host's clock from its arrival (``max_age_s``), since the tracker's
clock is not ours. A datagram that is not such an object (bad JSON, NaN, wrong sizes,
too long) is a fault like an implausible sample: it holds the arm.
"""

from __future__ import annotations

import json
import math
import socket
import time

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from srlplan.backends.base import validate_options
from srlplan.errors import SrlplanInputError
from srlplan.observers.base import MountGuard, MountReading, ObserverContext

MAX_DATAGRAM = 1024
MAX_PER_READ = 256          # datagrams drained per tick (a flood cannot stall the loop)


class UdpOptions(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    host: str = Field("127.0.0.1", description="Address to listen on.")
    port: int = Field(47800, ge=1, le=65535, description="UDP port to listen on.")
    max_age_s: float = Field(0.05, gt=0, le=2.0, description="Older newest sample -> stale [s].")
    wait_s: float = Field(2.0, gt=0, le=60.0, description="Wait this long for the first sample "
                                                          "at configure [s].")
    norm_tolerance: float = Field(0.02, gt=0, le=0.5, description="Allowed | |q| - 1 |.")


def _no_constants(name: str):
    raise ValueError(f"{name} is not a number")


def parse_datagram(data: bytes) -> tuple[float, np.ndarray, np.ndarray | None, str]:
    """(t, quat, omega, status) of one datagram; ValueError naming what is wrong."""
    if len(data) > MAX_DATAGRAM:
        raise ValueError(f"datagram of {len(data)} bytes (at most {MAX_DATAGRAM})")
    try:
        # parse_int=float: an integer too large for a float becomes inf (refused below as
        # not finite) instead of an OverflowError out of the loop
        obj = json.loads(data.decode("utf-8"), parse_constant=_no_constants, parse_int=float)
    except (UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"not a JSON object: {exc}") from None
    if not isinstance(obj, dict):
        raise ValueError("not a JSON object")
    extra = set(obj) - {"t", "quat_wxyz", "omega", "status"}
    if extra:
        raise ValueError(f"unknown keys {sorted(extra)}")
    t, q, w, status = obj.get("t"), obj.get("quat_wxyz"), obj.get("omega"), obj.get("status", "ok")
    if not isinstance(t, (int, float)) or isinstance(t, bool) or not math.isfinite(t):
        raise ValueError(f"t: expected a finite number, got {t!r}")
    if not (isinstance(q, list) and len(q) == 4 and all(isinstance(v, (int, float))
                                                        and not isinstance(v, bool) for v in q)):
        raise ValueError(f"quat_wxyz: expected 4 numbers, got {q!r}"[:120])
    if w is not None and not (isinstance(w, list) and len(w) == 3 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in w)):
        raise ValueError(f"omega: expected 3 numbers or null, got {w!r}"[:120])
    if not isinstance(status, str):
        raise ValueError("status: expected a string")
    return float(t), np.asarray(q, float), None if w is None else np.asarray(w, float), status[:60]


class UdpObserver:
    """Newest sample of a UDP JSON stream on ``host:port``, checked."""

    name = "udp"

    def __init__(self):
        self._sock: socket.socket | None = None
        self._guard: MountGuard | None = None
        self._sample: tuple[float, float, np.ndarray, np.ndarray | None] | None = None
        self._src_t: float | None = None
        self._error: str | None = None
        self.datagrams = 0

    def configure(self, context: ObserverContext, options: dict) -> None:
        o = validate_options(UdpOptions, options, "<observer-opt>",
                             unknown="unknown option (udp takes host, port, max_age_s, wait_s, "
                                     "norm_tolerance)")
        self.close()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((o.host, o.port))
        except OSError as exc:
            sock.close()
            raise SrlplanInputError("<observer-opt>", "port", f"cannot listen on udp "
                                    f"{o.host}:{o.port}: {exc.strerror or exc}") from None
        sock.setblocking(False)
        self._sock, self.options = sock, o
        self._guard = MountGuard(self.name, o.max_age_s, norm_tolerance=o.norm_tolerance)
        self._sample, self._src_t, self._error = None, None, None
        deadline = time.monotonic() + o.wait_s
        while self._sample is None and self._error is None:
            if time.monotonic() > deadline:
                self.close()
                raise SrlplanInputError(context.source, "observer",
                                        f"udp: no sample from the tracker on {o.host}:{o.port} "
                                        f"within {o.wait_s:g} s (is it streaming?)")
            self._drain()
            time.sleep(0.002)

    @property
    def port(self) -> int:
        return self._sock.getsockname()[1]

    def _drain(self) -> None:
        for _ in range(MAX_PER_READ):
            try:
                data = self._sock.recv(MAX_DATAGRAM + 1)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self._error = self._error or f"socket error: {exc}"
                return
            now = time.monotonic()
            self.datagrams += 1
            try:
                t, q, w, status = parse_datagram(data)
            except ValueError as exc:
                self._error = self._error or f"bad datagram: {exc}"
                continue
            if status != "ok":
                self._error = self._error or f"the tracker reports {status!r}"
                continue
            if self._src_t is not None and t < self._src_t:
                self._error = self._error or (f"tracker time went backwards by "
                                              f"{1e3 * (self._src_t - t):.1f} ms")
                continue
            self._src_t = t
            self._sample = (now, t, q, w)

    def activate(self) -> None:
        return None

    def read(self, now: float) -> MountReading:   # noqa: ARG002 - ages on this host's clock
        self._drain()
        host_now = time.monotonic()
        if self._error is not None:
            status = "sensor" if self._error.startswith("the tracker") else "implausible"
            return self._guard.check(host_now, (1.0, 0, 0, 0), None, host_now, status, self._error)
        t_rx, _, q, w = self._sample
        return self._guard.check(t_rx, q, w, host_now)

    def deactivate(self) -> None:
        self.close()

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
        self._sock = None
