"""The terminal keyboard interface, driven through a real pty and through a pipe."""

from __future__ import annotations

import contextlib
import os
import pty
import termios

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from srlplan.backends.base import JointState
from srlplan.backends.interfaces.keyboard import KeyboardInterface, parse_keys
from srlplan.errors import SrlplanInputError
from srlplan.modules.arm import ArmModel

ARM = ArmModel(placement="chest", modules=["strong", "strong"])
STATE = JointState(t=0.0, theta=np.full(6, 0.7), dtheta=np.zeros(6))


@pytest.fixture
def tty_pair():
    master, slave = pty.openpty()
    yield master, slave
    for fd in (master, slave):
        with contextlib.suppress(OSError):
            os.close(fd)


def test_parse_keys_handles_escape_sequences_and_split_reads():
    keys, tail = parse_keys(b"w\x1b[A \x1b[5~x\x1b[")
    assert keys == ["w", "up", "space", "pageup", "x"] and tail == b"\x1b["
    keys, tail = parse_keys(tail + b"D")
    assert keys == ["left"] and tail == b""
    assert parse_keys(b"\x1bq") == (["escape", "q"], b"")


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=64), st.integers(0, 64))
def test_parse_keys_never_loses_or_invents_keys_across_split_reads(data, cut):
    """Any bytes, split anywhere: the keys are those of the unsplit stream."""
    whole, tail_w = parse_keys(data)
    k1, tail = parse_keys(data[:cut])
    k2, tail2 = parse_keys(tail + data[cut:])
    assert k1 + k2 == whole and tail2 == tail_w


def test_pty_cbreak_mode_keys_to_velocity_and_restore(tty_pair):
    master, slave = tty_pair
    before = termios.tcgetattr(slave)
    kb = KeyboardInterface(fd=slave)
    kb.configure(ARM, {"linear_speed": 0.02, "key_timeout_s": 0.2, "frame": "world"})
    kb.activate(STATE)
    attrs = termios.tcgetattr(slave)
    assert not attrs[3] & termios.ICANON and not attrs[3] & termios.ECHO
    assert attrs[3] & termios.ISIG  # Ctrl-C still interrupts

    assert kb.read(0.0, STATE).kind == "hold"  # nothing typed, and read did not block
    os.write(master, b"w")
    cmd = kb.read(0.01, STATE)
    assert cmd.kind == "ee_velocity" and cmd.frame == "world"
    np.testing.assert_allclose(cmd.ee_linear_velocity, [0.02, 0.0, 0.0])
    os.write(master, b"\x1b[D")  # left arrow: +y while +x is still alive -> diagonal
    v = kb.read(0.05, STATE).ee_linear_velocity
    np.testing.assert_allclose(v, 0.02 * np.array([1, 1, 0]) / np.sqrt(2))
    os.write(master, b"s")  # last key on an axis wins
    np.testing.assert_allclose(kb.read(0.06, STATE).ee_linear_velocity,
                               0.02 * np.array([-1, 1, 0]) / np.sqrt(2))
    assert kb.read(0.5, STATE).kind == "hold"  # keys time out
    os.write(master, b"r ")  # +z then stop in the same read
    assert kb.read(0.51, STATE).kind == "hold"
    os.write(master, b"q")  # quit ends the run
    with pytest.raises(StopIteration):
        kb.read(0.52, STATE)
    kb.deactivate()
    assert termios.tcgetattr(slave)[3] == before[3]


def test_pipe_input_and_custom_keymap():
    rd, wr = os.pipe()
    try:
        kb = KeyboardInterface(fd=rd)
        kb.configure(ARM, {"keymap": {"i": "+z", "w": "none"}})
        kb.activate(STATE)
        os.write(wr, b"wi")
        cmd = kb.read(0.0, STATE)
        np.testing.assert_allclose(cmd.ee_linear_velocity, [0.0, 0.0, 0.03])
        os.close(wr)
        wr = -1
        assert kb.read(1.0, STATE).kind == "hold"  # EOF: holds, does not spin or raise
        assert kb.read(1.1, STATE).kind == "hold"
        kb.deactivate()
    finally:
        os.close(rd)
        if wr >= 0:
            os.close(wr)


def test_closed_stdin_is_an_input_error(monkeypatch):
    monkeypatch.setattr("sys.stdin", None)  # what Python sets when fd 0 is closed
    kb = KeyboardInterface()
    kb.configure(ARM, {})
    with pytest.raises(SrlplanInputError, match="standard input"):
        kb.activate(STATE)


@pytest.mark.parametrize("options, field", [
    ({"linear_speed": 0}, "linear_speed"),
    ({"keymap": {"w": "+w"}}, "keymap.w"),
    ({"keymap": {"ctrl-q": "stop"}}, "keymap"),
    ({"keymap": {"\u00e9": "+z"}}, "keymap"),  # never arrives as one key (parse_keys reads bytes)
    ({"repeat": 2}, "repeat"),
])
def test_options_are_validated(options, field):
    with pytest.raises(SrlplanInputError) as info:
        KeyboardInterface(fd=0).configure(ARM, options)
    assert info.value.field == field


def test_a_flood_is_bounded_per_tick_in_process():
    """A pipe that never runs dry: each read takes at most 64 + 4096 bytes."""
    rd, wr = os.pipe()
    try:
        os.set_blocking(wr, False)
        with contextlib.suppress(BlockingIOError):
            while True:                      # fill the pipe (64 KiB on Linux) with 'w'
                os.write(wr, b"w" * 4096)
        kb = KeyboardInterface(fd=rd)
        kb.configure(ARM, {})
        kb.activate(STATE)
        cmd = kb.read(0.0, STATE)
        assert cmd.kind == "ee_velocity" and cmd.meta["keys"] == ["w"] * 16
        assert cmd.meta["keys_not_logged"] == 64 - 16 and cmd.meta["bytes_dropped"] == 4096
    finally:
        os.close(rd)
        os.close(wr)


def test_a_flood_on_stdin_neither_stalls_the_run_nor_fills_the_log(tmp_path):
    """`tr -d q </dev/urandom | srlplan run ... --interface keyboard` (issue 11 item 8): the
    run keeps its tick count and its log stays small."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    from srlplan.control.config import default_controller_config
    from srlplan.planner.plan import Plan, PlanChoice, plan_yaml
    from srlplan.planner.schema import Region

    root = Path(__file__).resolve().parents[1]
    chest = [[0.0, 0.0, 1.0, 0.19], [0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 1.3], [0, 0, 0, 1.0]]
    region = Region.model_validate({"name": "front", "kind": "non-collaborative", "frame": "wearer",
                                    "shape": {"type": "sphere", "center_m": [0.45, 0.0, 1.3],
                                              "radius_m": 0.05}})
    plan = tmp_path / "plan.yaml"
    plan.write_text(plan_yaml(Plan(
        srlplan=1, task="flood", body="average",
        chosen=PlanChoice(placement="chest", n=2, modules=ARM.modules, autonomy="manual",
                          rule="test", mount_pose=chest),
        regions=[region], controller=default_controller_config(ARM, "manual"))))
    log = tmp_path / "run.jsonl"
    cmd = (f"tr -d q </dev/urandom | {sys.executable} -m srlplan run {plan} --interface keyboard "
           f"--duration 1 --no-realtime --json --log {log}")
    proc = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=300,
                          cwd=root)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout[proc.stdout.index("{"):])
    assert summary["ticks"] == 200 and summary["stopped_by"] == "duration"
    ticks = [json.loads(x) for x in log.read_text().splitlines()]
    ticks = [r for r in ticks if r["type"] == "tick"]
    assert all(len(r["interface"]["meta"]["keys"]) <= 16 for r in ticks)
    assert any(r["interface"]["meta"].get("bytes_dropped") for r in ticks)   # it was a flood
    assert log.stat().st_size < 200 * 8000        # bounded per tick (was 90 MB for 70 ticks)
