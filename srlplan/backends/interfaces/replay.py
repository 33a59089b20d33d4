"""``replay``: replays a logged run as joint-position commands, with its timing.

Reads the JSON-lines run log of ``srlplan run --log`` (format: docs/runtime.md,
records ``header`` / ``tick`` / ``summary``) and, at loop time ``t``, commands
the logged joint positions at log time ``t0 + start_s + speed * (t - t_act - blend_s)``,
linearly interpolated between ticks (``joint_position`` with the matching
``joint_velocity``). By default the *sent* command (``command.theta_d``, after the
safety filter) is replayed; ``source: measured`` replays what the arm did.

Before the replay starts the command blends linearly, over ``blend_s``, from the
pose at activation to the first replayed pose, so a replay never asks for a jump.
After the end it commands the last pose once (``meta.replay_done``) and then ends the
run (``StopIteration``, docs/runtime.md) or, with ``at_end: hold``, keeps holding it;
with ``loop`` it wraps around instead.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from srlplan.backends.base import InterfaceCommand, JointState
from srlplan.backends.interfaces.mapping import parse_options
from srlplan.errors import SrlplanInputError
from srlplan.modules.arm import ArmModel


def _is_number(x) -> bool:
    """A JSON number (bool is an int in Python, a string is not a number)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _is_finite(x) -> bool:
    """A finite JSON number (an integer too large for a float is not)."""
    try:
        return _is_number(x) and math.isfinite(x)
    except OverflowError:
        return False


class ReplayOptions(BaseModel):
    """Options of the ``replay`` interface."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    log: Path = Field(description="JSON-lines run log (srlplan run --log).")
    source: Literal["command", "raw_command", "measured"] = Field(
        "command", description="Which logged joint positions to replay.")
    speed: float = Field(1.0, gt=0.0, le=10.0, description="Playback speed factor.")
    start_s: float = Field(0.0, ge=0.0, description="Skip this much of the log [s].")
    loop: bool = Field(False, description="Start over at the end.")
    blend_s: float = Field(1.0, ge=0.0, le=30.0,
                           description="Ramp from the current pose to the first replayed pose [s].")
    at_end: Literal["stop", "hold"] = Field(
        "stop", description="stop: end the run (StopIteration) after the last pose; hold: keep it.")


class ReplayTrajectory:
    """Times (K,) and joint positions (K, 3n) read from a run log."""

    def __init__(self, times: np.ndarray, theta: np.ndarray, header: dict):
        self.times, self.theta, self.header = times, theta, header

    @classmethod
    def from_log(cls, path: str | Path, source: str = "command",
                 arm: ArmModel | None = None) -> ReplayTrajectory:
        """Parse and check a run log.

        Raises:
            SrlplanInputError: missing/unreadable file, a line that is not JSON, no or
                a wrong header (``n_motors`` not a positive integer), an arm that does not
                match the header, a tick without the field, a time or joint value that is
                not a finite number, arrays of the wrong length, time not increasing,
                fewer than two ticks; each with the line it is on.
        """
        path = Path(path)
        src = str(path)
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except FileNotFoundError:
            raise SrlplanInputError(src, "", "run log not found") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise SrlplanInputError(src, "", f"cannot read run log: {exc}") from None
        key = "theta" if source == "measured" else "theta_d"
        field = f"{source}.{key}"
        header: dict | None = None
        n = 0
        times: list[float] = []
        rows: list[list[float]] = []
        for lineno, text in enumerate(lines, start=1):
            if not text.strip():
                continue
            try:
                rec = json.loads(text)
            except json.JSONDecodeError as exc:
                raise SrlplanInputError(src, "", f"not a JSON object: {exc.msg}", lineno) from None
            if not isinstance(rec, dict) or "type" not in rec:
                raise SrlplanInputError(src, "type", "expected an object with a 'type'", lineno)
            if header is None:
                if rec["type"] != "header" or rec.get("srlplan_log") != 1:
                    raise SrlplanInputError(src, "srlplan_log", "the first record must be a header "
                                            "with srlplan_log: 1 (docs/runtime.md)", lineno)
                header, n = rec, rec.get("n_motors")
                if not isinstance(n, int) or isinstance(n, bool) or n < 1:
                    raise SrlplanInputError(src, "n_motors", f"expected a positive whole number of "
                                            f"motors, got {n!r}", lineno)
                cls._check_arm(header, arm, src, lineno)
                continue
            if rec["type"] != "tick":
                continue
            block = rec.get(source)
            if not isinstance(block, dict) or key not in block or "t" not in rec:
                raise SrlplanInputError(src, field, "tick without this field", lineno)
            t, row = rec["t"], block[key]
            if not _is_finite(t):
                raise SrlplanInputError(src, "t", f"expected a finite time [s], got {t!r}", lineno)
            if times and not t > times[-1]:
                raise SrlplanInputError(src, "t", "tick times must increase", lineno)
            if not isinstance(row, list) or len(row) != n:
                raise SrlplanInputError(src, field, f"expected {n} joint values", lineno)
            if not all(_is_number(x) for x in row):
                raise SrlplanInputError(src, field, "joint values must be numbers", lineno)
            if not all(_is_finite(x) for x in row):
                raise SrlplanInputError(src, field, "non-finite value", lineno)
            times.append(t)
            rows.append(row)
        if header is None:
            raise SrlplanInputError(src, "", "empty run log")
        if len(rows) < 2:
            raise SrlplanInputError(src, "", f"need at least two tick records, found {len(rows)}")
        return cls(np.asarray(times, dtype=float), np.asarray(rows, dtype=float), header)

    @staticmethod
    def _check_arm(header: dict, arm: ArmModel | None, src: str, lineno: int) -> None:
        if arm is None:
            return
        if header.get("n_motors") != arm.n_motors:
            raise SrlplanInputError(src, "n_motors", f"log has {header.get('n_motors')} motors, "
                                    f"the arm has {arm.n_motors}", lineno)
        if list(header.get("modules", [])) != list(arm.modules):
            raise SrlplanInputError(src, "modules", f"log was recorded with modules "
                                    f"{header.get('modules')}, the arm has {arm.modules}", lineno)

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])

    def sample(self, tau: float) -> tuple[np.ndarray, np.ndarray]:
        """Position (3n,) and slope (3n,) [per log second] at log time ``tau`` (clamped)."""
        t = self.times
        tau = float(np.clip(tau, t[0], t[-1]))
        i = int(np.clip(np.searchsorted(t, tau, side="right") - 1, 0, len(t) - 2))
        w = (tau - t[i]) / (t[i + 1] - t[i])
        slope = (self.theta[i + 1] - self.theta[i]) / (t[i + 1] - t[i])
        return self.theta[i] + w * (self.theta[i + 1] - self.theta[i]), slope


class ReplayInterface:
    """InterfaceBackend replaying a run log."""

    name = "replay"
    capabilities: frozenset[str] = frozenset()

    def __init__(self) -> None:
        self.options: ReplayOptions | None = None
        self.trajectory: ReplayTrajectory | None = None
        self._start_pose: np.ndarray | None = None
        self._t_act: float | None = None

    def configure(self, arm: ArmModel, options: dict) -> None:
        self.options = parse_options(ReplayOptions, options, self.name)
        self.trajectory = ReplayTrajectory.from_log(self.options.log, self.options.source, arm)

    def activate(self, state: JointState) -> None:
        self._start_pose = np.array(state.theta, dtype=float)
        self._t_act = None
        self._done_sent = False

    def read(self, t: float, state: JointState) -> InterfaceCommand:
        if self.options is None or self.trajectory is None or self._start_pose is None:
            raise RuntimeError("replay interface used before configure/activate")
        o, traj = self.options, self.trajectory
        if self._t_act is None:
            self._t_act = t
        elapsed = t - self._t_act
        tau0 = traj.times[0] + min(o.start_s, traj.duration)
        first, _ = traj.sample(tau0)
        if elapsed < o.blend_s:
            w = elapsed / o.blend_s
            pos = self._start_pose + w * (first - self._start_pose)
            vel = (first - self._start_pose) / o.blend_s
            return InterfaceCommand(kind="joint_position", joint_position=pos, joint_velocity=vel,
                                    meta={"replay_phase": "blend"})
        tau = tau0 + o.speed * (elapsed - o.blend_s)
        span = traj.times[-1] - tau0
        if tau > traj.times[-1]:
            if o.loop and span > 0:
                tau = tau0 + (tau - tau0) % span
            elif o.at_end == "stop" and self._done_sent:
                raise StopIteration("replay finished")
            else:
                self._done_sent = True
                return InterfaceCommand(kind="joint_position", joint_position=traj.theta[-1].copy(),
                                        joint_velocity=np.zeros(traj.theta.shape[1]),
                                        meta={"replay_done": True, "log_t": float(traj.times[-1])})
        pos, slope = traj.sample(tau)
        return InterfaceCommand(kind="joint_position", joint_position=pos,
                                joint_velocity=o.speed * slope,
                                meta={"replay_phase": "replay", "log_t": tau})

    def deactivate(self) -> None:
        self._start_pose = None
        self._t_act = None
