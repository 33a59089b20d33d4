"""`srlplan emulate --link PATH` replaces nothing but a stale pty link of its own (issue 11
item 8): a regular file, a directory, a live pty link or a foreign symlink at PATH is
refused (exit 2) and left as it was; a dangling /dev/pts link is replaced and removed at
exit."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from srlplan.backends.emulator import DeviceEmulator
from srlplan.errors import SrlplanInputError


def _emulate(link: Path, duration: str = "20") -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "srlplan", "emulate", "--modules", "1",
                             "--link", str(link), "--joystick", "still", "--duration", duration],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("make", ["file", "dir", "foreign"])
def test_refuses_what_is_not_its_own_and_leaves_it(tmp_path, make):
    link = tmp_path / "robogami"
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me")
    if make == "file":
        link.write_text("keep me too")
    elif make == "dir":
        link.mkdir()
    else:
        link.symlink_to(precious)
    proc = _emulate(link, "1")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2, err
    assert "[--link]" in err and "Traceback" not in err
    if make == "file":
        assert link.read_text() == "keep me too" and not link.is_symlink()
    elif make == "dir":
        assert link.is_dir() and not link.is_symlink()
    else:
        assert os.readlink(link) == str(precious) and precious.read_text() == "keep me"
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_refuses_a_live_emulator_link_and_replaces_a_stale_one(tmp_path):
    link = tmp_path / "robogami"
    first = _emulate(link)
    try:
        live = first.stdout.readline().strip()
        assert os.readlink(link) == live
        second = _emulate(link, "1")
        _, err = second.communicate(timeout=60)
        assert second.returncode == 2 and "in use" in err
        assert os.readlink(link) == live             # still the first emulator's
    finally:
        first.send_signal(signal.SIGTERM)
        first.communicate(timeout=20)
    assert not os.path.lexists(link)                 # removed at exit
    # a dangling pty link (an emulator that was killed) is stale: replaced, then removed
    link.symlink_to("/dev/pts/987654")
    third = _emulate(link)
    try:
        path = third.stdout.readline().strip()
        assert os.readlink(link) == path != "/dev/pts/987654"
    finally:
        third.send_signal(signal.SIGTERM)
        _, err = third.communicate(timeout=20)
    assert third.returncode == 0, err
    assert not os.path.lexists(link)


def test_a_link_replaced_meanwhile_is_not_deleted(tmp_path):
    link = tmp_path / "robogami"
    emu = DeviceEmulator()
    emu.open(link)
    link.unlink()
    link.write_text("someone else's")                # replaced while the emulator ran
    emu.stop()
    assert link.read_text() == "someone else's"
    with pytest.raises(SrlplanInputError) as e:
        DeviceEmulator().open(link)
    assert e.value.field == "--link" and "is a file" in e.value.message
