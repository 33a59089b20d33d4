"""`srlplan emulate` as a child process, shared by the serial end-to-end tests."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path


class Emulator:
    """`srlplan emulate` in its own process; the pty path is its first line of stdout.

    ``link`` is the symlink the emulator creates; ``args`` are the other options of
    ``srlplan emulate`` (the arm: ``--modules N`` or ``--kinds a,b``, faults ...)."""

    def __init__(self, link: Path, *args: str, duration: float = 60, stop_timeout: float = 20):
        self.link = link
        self.stop_timeout = stop_timeout
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "srlplan", "emulate", "--link", str(link),
             "--duration", str(duration), *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.path = self.proc.stdout.readline().strip()
        assert self.path.startswith("/dev/"), self.proc.stderr.read()

    def stop(self) -> str:
        """SIGTERM (if still running); its stderr."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        _, err = self.proc.communicate(timeout=self.stop_timeout)
        return err
