"""``keyboard``: end-effector velocity from a terminal (a manual interface, Fig. S5 input u).

Reads key bytes without blocking: when the input is a tty it is put in cbreak
mode (no line buffering, no echo; Ctrl-C still interrupts) with ``termios`` /
``tty`` and restored on ``deactivate``; any other file descriptor (a pipe, a
pty master's other end in tests) is read as it is. Each tick reads the pending
bytes with ``select`` (timeout 0) and ``os.read``, bounded: at most
``MAX_KEY_BYTES_PER_TICK`` (64) bytes become keys, up to 4 KiB more are thrown away
(``meta.bytes_dropped``), and at most 16 key names are logged per tick
(``meta.keys_not_logged`` counts the rest), so a flood on the input cannot stall
the loop or fill the disk.

A key press drives its axis for ``key_timeout_s`` (a held key keeps it alive
through the terminal's auto-repeat); on one axis the last key pressed wins;
the resulting direction is normalised and scaled to ``linear_speed``. No
active key -> ``hold``. ``stop`` (space by default) releases every axis at once.

Default key map (``keymap`` overrides or adds keys; ``none`` unbinds one):

====================  ===========
w / s, Up / Down      +x / -x
a / d, Left / Right   +y / -y
r / f, PgUp / PgDn    +z / -z
space                 stop
q                     quit (ends the run: ``StopIteration``, docs/runtime.md)
====================  ===========
"""

from __future__ import annotations

import os
import select
import sys
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from srlplan.backends.base import InterfaceCommand, JointState
from srlplan.backends.interfaces.mapping import parse_options
from srlplan.errors import SrlplanInputError
from srlplan.modules.arm import ArmModel

Action = Literal["+x", "-x", "+y", "-y", "+z", "-z", "stop", "quit", "none"]

#: escape sequences of the keys we bind, as terminals send them (ANSI / xterm).
KEY_SEQUENCES: dict[bytes, str] = {
    b"\x1b[A": "up", b"\x1b[B": "down", b"\x1b[C": "right", b"\x1b[D": "left",
    b"\x1bOA": "up", b"\x1bOB": "down", b"\x1bOC": "right", b"\x1bOD": "left",
    b"\x1b[5~": "pageup", b"\x1b[6~": "pagedown",
}

#: Bytes read as keys per tick: far above typing (a held key repeats ~30 times a second,
#: at most 4 bytes a key) and small enough that a flood cannot stall the 200 Hz loop.
MAX_KEY_BYTES_PER_TICK = 64
#: Bytes beyond those read and thrown away per tick (so a flood does not queue up keys that
#: would act long after they were sent); the rest waits in the pipe or terminal.
MAX_DISCARD_BYTES_PER_TICK = 4096
#: Key names logged per tick (``meta.keys``); more are counted in ``meta.keys_not_logged``.
MAX_LOGGED_KEYS = 16

DEFAULT_KEYMAP: dict[str, Action] = {
    "w": "+x", "s": "-x", "a": "+y", "d": "-y", "r": "+z", "f": "-z",
    "up": "+x", "down": "-x", "left": "+y", "right": "-y", "pageup": "+z", "pagedown": "-z",
    "space": "stop", "q": "quit",
}


class KeyboardOptions(BaseModel):
    """Options of the ``keyboard`` interface."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    linear_speed: float = Field(0.03, gt=0.0, le=0.5, description="Tip speed while a key is held [m/s].")
    key_timeout_s: float = Field(0.25, gt=0.0, le=5.0,
                                 description="How long one key press drives its axis [s].")
    frame: Literal["base", "world"] = Field("base", description="Velocity frame.")
    keymap: dict[str, Action] = Field(default_factory=dict,
                                      description="Key name -> action; merged over the defaults.")

    @field_validator("keymap")
    @classmethod
    def _key_names(cls, v: dict[str, Action]) -> dict[str, Action]:
        named = set(KEY_SEQUENCES.values()) | {"space"}
        for key in v:
            # parse_keys reads bytes: a non-ASCII character never arrives as one key
            if not (len(key) == 1 and key.isascii() and key.isprintable() and key != " ") \
                    and key not in named:
                raise ValueError(f"unknown key {key!r}: use one printable ASCII character or one of "
                                 f"{', '.join(sorted(named))}")
        return v


def parse_keys(data: bytes) -> tuple[list[str], bytes]:
    """Split raw terminal bytes into key names; return (keys, incomplete escape tail)."""
    keys: list[str] = []
    i = 0
    while i < len(data):
        if data[i] == 0x1B:
            for seq, name in KEY_SEQUENCES.items():
                if data.startswith(seq, i):
                    keys.append(name)
                    i += len(seq)
                    break
            else:
                rest = data[i:]
                if any(seq.startswith(rest) for seq in KEY_SEQUENCES):
                    return keys, rest  # wait for the rest of the sequence
                keys.append("escape")
                i += 1
            continue
        ch = chr(data[i]) if data[i] < 0x80 else ""
        keys.append("space" if ch == " " else ch)
        i += 1
    return keys, b""


class KeyboardInterface:
    """InterfaceBackend driving the end-effector velocity from key presses.

    Args:
        fd: file descriptor to read (default: standard input).
    """

    name = "keyboard"
    capabilities: frozenset[str] = frozenset()

    def __init__(self, fd: int | None = None) -> None:
        self._fd = fd
        self._saved_tty = None
        self._tail = b""
        self._pressed: dict[int, tuple[float, float]] = {}  # axis -> (sign, time)
        self.options: KeyboardOptions | None = None
        self._keymap: dict[str, Action] = {}
        self._eof = False

    def configure(self, arm: ArmModel, options: dict) -> None:
        self.options = parse_options(KeyboardOptions, options, self.name)
        self._keymap = {**DEFAULT_KEYMAP, **self.options.keymap}

    def activate(self, state: JointState) -> None:
        if self._fd is None:
            try:
                self._fd = sys.stdin.fileno()
            except (AttributeError, OSError, ValueError):  # closed (None) or not a file
                raise SrlplanInputError("<stdin>", "interface", "the keyboard interface reads "
                                        "standard input, which is closed or not a file; run "
                                        "from a terminal or pipe keys in") from None
        if os.isatty(self._fd):
            # lazy: optional dependency: termios and tty exist on POSIX only
            import termios
            import tty

            self._saved_tty = termios.tcgetattr(self._fd)
            tty.setcbreak(self._fd, termios.TCSANOW)
        self._pressed.clear()
        self._tail, self._eof = b"", False

    def _drain(self) -> tuple[bytes, int]:
        """The bytes waiting on the input, bounded per tick: at most
        MAX_KEY_BYTES_PER_TICK to read as keys, then up to MAX_DISCARD_BYTES_PER_TICK more
        thrown away (their count is returned). A flood (``tr -d q </dev/urandom | ...``)
        costs each tick two bounded reads, not a read until the pipe runs dry."""
        data, dropped = b"", 0
        if not self._eof and select.select([self._fd], [], [], 0)[0]:
            data = self._read(MAX_KEY_BYTES_PER_TICK)
            if len(data) == MAX_KEY_BYTES_PER_TICK and select.select([self._fd], [], [], 0)[0]:
                dropped = len(self._read(MAX_DISCARD_BYTES_PER_TICK))
        return data, dropped

    def _read(self, n: int) -> bytes:
        try:
            chunk = os.read(self._fd, n)
        except OSError:  # the pty/terminal went away: stop reading, hold
            chunk = b""
        if not chunk:
            self._eof = True
        return chunk

    def read(self, t: float, state: JointState) -> InterfaceCommand:
        if self.options is None or self._fd is None:
            raise RuntimeError("keyboard interface used before configure/activate")
        data, dropped = self._drain()
        keys, self._tail = parse_keys(self._tail + data)
        for key in keys:
            action = self._keymap.get(key, "none")
            if action == "quit":
                self._pressed.clear()
                raise StopIteration("quit key pressed")
            if action == "stop":
                self._pressed.clear()
            elif action != "none":
                self._pressed["xyz".index(action[1])] = (1.0 if action[0] == "+" else -1.0, t)
        direction = np.zeros(3)
        for axis, (sign, t_press) in list(self._pressed.items()):
            if t - t_press <= self.options.key_timeout_s:
                direction[axis] = sign
            else:
                del self._pressed[axis]
        meta: dict = {"keys": keys[:MAX_LOGGED_KEYS]}
        if len(keys) > MAX_LOGGED_KEYS:
            meta["keys_not_logged"] = len(keys) - MAX_LOGGED_KEYS
        if dropped:
            meta["bytes_dropped"] = dropped
        if not direction.any():
            return InterfaceCommand(kind="hold", meta=meta)
        v = self.options.linear_speed * direction / np.linalg.norm(direction)
        return InterfaceCommand(kind="ee_velocity", frame=self.options.frame,
                                ee_linear_velocity=v, ee_angular_velocity=np.zeros(3), meta=meta)

    def deactivate(self) -> None:
        if self._saved_tty is not None and self._fd is not None:
            # lazy: optional dependency: termios and tty exist on POSIX only
            import termios

            try:
                termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved_tty)
            except termios.error:
                pass  # the terminal is gone; nothing to restore
            self._saved_tty = None
        self._pressed.clear()
