"""Debian's headless Chromium driven over the DevTools protocol (a pipe, no extra package):
load a page as a person would, read what it reports, change its selectors, take a
screenshot, and collect console errors, exceptions and every network request.

    with Browser() as b:
        page = b.open(path)            # waits for #status[data-ready=1]
        page.evaluate("document.title")
        png = page.screenshot()

Chromium is found as ``chromium`` on PATH (.ci/run installs Debian's package when missing).
Without it the browser tests are skipped with the install command, except under CI
(``CI`` set), where they fail.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import pytest

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--hide-scrollbars", "--mute-audio", "--window-size=1400,900"]


def chromium_or_skip() -> str:
    exe = shutil.which("chromium")
    if exe is None:
        msg = ("the browser tests need Debian's chromium on PATH: apt-get install -y chromium "
               "(.ci/run installs it)")
        if os.environ.get("CI"):
            pytest.fail(msg, pytrace=False)
        pytest.skip(msg)
    return exe


class Browser:
    """One headless Chromium with a fresh profile; ``--remote-debugging-pipe`` on fds 3/4."""

    def __init__(self, timeout: float = 60.0):
        self.exe = chromium_or_skip()
        self.timeout = timeout
        self._profile = tempfile.mkdtemp(prefix="srlplan-chromium-")
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()

        def _fds():  # the child's fd 3 reads our commands, fd 4 carries its answers
            os.dup2(to_child_r, 3)
            os.dup2(from_child_w, 4)

        self.proc = subprocess.Popen(
            [self.exe, *FLAGS, f"--user-data-dir={self._profile}", "--remote-debugging-pipe",
             "about:blank"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            preexec_fn=_fds, close_fds=False)
        os.close(to_child_r)
        os.close(from_child_w)
        self._buf = b""
        self._id = 0
        self.events: list[dict] = []

    # -- protocol
    def send(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._to_child, json.dumps(msg).encode() + b"\0")
        want = self._id
        deadline = time.monotonic() + self.timeout
        while True:
            for m in self._read(deadline):
                if m.get("id") == want:
                    if "error" in m:
                        raise RuntimeError(f"{method}: {m['error']}")
                    return m.get("result", {})
                self.events.append(m)

    def _read(self, deadline: float) -> list[dict]:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError("chromium did not answer in time")
        ready, _, _ = select.select([self._from_child], [], [], left)
        if not ready:
            raise TimeoutError("chromium did not answer in time")
        chunk = os.read(self._from_child, 1 << 20)
        if not chunk:
            raise RuntimeError("chromium closed the DevTools pipe: "
                               + self.proc.stderr.read().decode(errors="replace")[-2000:])
        self._buf += chunk
        *msgs, self._buf = self._buf.split(b"\0")
        return [json.loads(m) for m in msgs if m]

    def wait_event(self, method: str, session: str, timeout: float = 30.0) -> dict:
        deadline = time.monotonic() + timeout
        seen = 0
        while True:
            for m in self.events[seen:]:
                if m.get("method") == method and m.get("sessionId") == session:
                    return m
            seen = len(self.events)
            self.events += self._read(deadline)

    def open(self, path: Path, ready_timeout: float = 60.0,
             ready: str = "document.getElementById('status').dataset.ready === '1'") -> "Page":
        target = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.send(f"{domain}.enable", session=session)
        self.send("Emulation.setDeviceMetricsOverride",
                  {"width": 1400, "height": 900, "deviceScaleFactor": 1, "mobile": False},
                  session=session)
        page = Page(self, session)
        self.send("Page.navigate", {"url": Path(path).resolve().as_uri()}, session=session)
        self.wait_event("Page.loadEventFired", session, timeout=ready_timeout)
        page.wait_for(ready, ready_timeout)
        return page

    def close(self) -> None:
        try:
            if self.proc.poll() is None:
                with_timeout = time.monotonic() + 5
                with contextlib.suppress(RuntimeError, TimeoutError, OSError):
                    self.send("Browser.close")
                while self.proc.poll() is None and time.monotonic() < with_timeout:
                    time.sleep(0.05)
                if self.proc.poll() is None:
                    self.proc.kill()
                self.proc.wait(timeout=10)
        finally:
            for fd in (self._to_child, self._from_child):
                with contextlib.suppress(OSError):
                    os.close(fd)
            shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> "Browser":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Page:
    def __init__(self, browser: Browser, session: str):
        self.browser, self.session = browser, session

    def evaluate(self, expr: str):
        res = self.browser.send("Runtime.evaluate", {"expression": expr, "returnByValue": True,
                                                     "awaitPromise": True}, session=self.session)
        if "exceptionDetails" in res:
            raise RuntimeError(f"{expr}: {res['exceptionDetails']}")
        return res["result"].get("value")

    def wait_for(self, expr: str, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while not self.evaluate(expr):
            if time.monotonic() > deadline:
                raise TimeoutError(f"page never satisfied {expr}")
            time.sleep(0.05)

    def screenshot(self) -> bytes:
        data = self.browser.send("Page.captureScreenshot", {"format": "png"},
                                 session=self.session)["data"]
        return base64.b64decode(data)

    def _mine(self) -> list[dict]:
        return [e for e in self.browser.events if e.get("sessionId") == self.session]

    def console_errors(self) -> list[str]:
        """Exceptions, console.error calls and error log entries seen so far."""
        out = []
        for e in self._mine():
            m, p = e.get("method"), e.get("params", {})
            if m == "Runtime.exceptionThrown":
                out.append(json.dumps(p.get("exceptionDetails", {}))[:500])
            elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(" ".join(str(a.get("value", a.get("description"))) for a in p.get("args", [])))
            elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                out.append(p["entry"].get("text", ""))
        return out

    def requests(self) -> list[str]:
        """Every URL the page asked for (the page itself included)."""
        return [e["params"]["request"]["url"] for e in self._mine()
                if e.get("method") == "Network.requestWillBeSent"]


def png_stats(png: bytes) -> dict:
    """Size, share of pixels unlike the top-left (background) colour, distinct colours, and
    a pixel count near each of a few colours, for asserting a screenshot is not blank."""
    import io

    import numpy as np
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    bg = img[-1, -1]
    differs = np.abs(img - bg).sum(axis=2) > 30
    return {"shape": img.shape, "non_background": float(differs.mean()),
            "colours": int(len(np.unique(img.reshape(-1, 3)[:: 7], axis=0))), "image": img}


def pixels_near(img, hex_colour: str, tol: int = 40) -> int:
    import numpy as np

    rgb = np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])
    return int((np.abs(img - rgb).sum(axis=2) < tol).sum())


def keep_screenshot(png: bytes, tmp_path: Path, name: str) -> Path:
    path = tmp_path / name
    path.write_bytes(png)
    keep = os.environ.get("SRLPLAN_SCREENSHOTS")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        shutil.copy(path, Path(keep) / name)
    return path
