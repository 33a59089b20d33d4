"""Mount orientation sources (srlplan.observers): the shared checks, static, udp over
loopback, and board-imu through the robogami-serial backend and the emulator on a real pty."""

from __future__ import annotations

import json
import logging
import math
import socket
import threading
import time

import numpy as np
import pytest

from srlplan.backends import protocol as P
from srlplan.backends.emulator import DeviceEmulator
from srlplan.backends.hardware.robogami_serial import RobogamiSerial
from srlplan.errors import SrlplanInputError
from srlplan.geometry import matrix_quat, quat_matrix, rpy_matrix
from srlplan.modules.arm import ArmModel
from srlplan.observers.base import MountGuard, MountObserver, ObserverContext, mount_matrix
from srlplan.observers.board_imu import BoardImuObserver
from srlplan.observers.static import StaticObserver
from srlplan.observers.udp import UdpObserver, parse_datagram
from srlplan.cli.plugins import CHECKS
from srlplan.plugins import discover, load

CHEST = np.eye(4)
CHEST[:3, :3] = rpy_matrix((0.0, 90.0, 0.0))      # base z forward, as the chest mount
CHEST[:3, 3] = (0.15, 0.0, 1.35)
Q_CHEST = matrix_quat(CHEST[:3, :3])


@pytest.fixture(autouse=True)
def _quiet():
    logging.getLogger("srlplan.serial").setLevel(logging.ERROR)
    yield
    logging.getLogger("srlplan.serial").setLevel(logging.NOTSET)


def _ctx(hardware=None, mount=CHEST):
    return ObserverContext(mount_pose=mount, hardware=hardware, dt=0.005)


# ------------------------------------------------------------------------------ guard
def test_guard_accepts_a_good_stream_and_faults_each_implausible_sample():
    q = Q_CHEST
    good = MountGuard("test", max_age_s=0.025)
    assert good.check(0.0, q, np.zeros(3), 0.001).ok
    assert good.check(0.005, q, np.zeros(3), 0.006).ok
    for bad_q, word in (([1.0, 0, 0, np.nan], "finite"), ((0.9, 0, 0, 0), "norm"),
                        ((1.0, 0, 0), "4 finite")):
        g = MountGuard("test", 0.025)
        r = g.check(0.0, bad_q, None, 0.0)
        assert r.status == "implausible" and word in r.detail
    g = MountGuard("test", 0.025)
    assert g.check(0.0, q, (0.0, 40.0, 0.0), 0.0).status == "implausible"   # beyond the gyro
    g = MountGuard("test", 0.025)
    g.check(1.0, q, None, 1.0)
    r = g.check(0.99, q, None, 1.0)
    assert r.status == "implausible" and "backwards" in r.detail
    g = MountGuard("test", 0.025)
    g.check(1.0, q, None, 1.0)
    r = g.check(1.005, matrix_quat(rpy_matrix((90.0, 0, 0))), None, 1.005)
    assert r.status == "implausible" and "jumped" in r.detail
    g = MountGuard("test", 0.025)
    assert g.check(1.0, q, None, 1.02).ok
    r = g.check(1.0, q, None, 1.03)
    assert r.status == "stale" and "30 ms" in r.detail
    assert not g.check(1.03, q, None, 1.031).ok          # latched
    g.reset()
    assert g.check(1.03, q, None, 1.031).ok


def test_mount_matrix_takes_the_rotation_from_the_reading_and_the_translation_from_the_plan():
    r = StaticObserver()
    r.configure(_ctx(), {})
    T = mount_matrix(r.read(3.0), CHEST)
    np.testing.assert_allclose(T, CHEST, atol=1e-12)
    np.testing.assert_allclose(quat_matrix(matrix_quat(CHEST[:3, :3])), CHEST[:3, :3], atol=1e-12)


def test_static_needs_a_mount_pose_and_rejects_unknown_options():
    s = StaticObserver()
    with pytest.raises(SrlplanInputError, match="mount_pose"):
        s.configure(_ctx(mount=None), {})
    with pytest.raises(SrlplanInputError, match="unknown option"):
        s.configure(_ctx(), {"bogus": 1})
    with pytest.raises(SrlplanInputError, match="rigid"):
        s.configure(_ctx(), {"mount_pose": (2 * np.eye(4)).tolist()})
    s.configure(_ctx(mount=None), {"mount_pose": CHEST.tolist()})
    r = s.read(1.5)
    assert r.ok and r.t == 1.5
    np.testing.assert_allclose(r.quat_wxyz, Q_CHEST)


def test_observers_are_plugins_listed_and_checked():
    recs = {r.name: r for r in discover(kinds=("observers",), checks=CHECKS)}
    assert {"static", "sim-wearer", "board-imu", "udp"} <= set(recs)
    assert all(recs[n].status == "ok" for n in ("static", "sim-wearer", "board-imu", "udp"))
    for name in ("static", "udp"):
        assert isinstance(load("observers", name)(), MountObserver)
    with pytest.raises(SrlplanInputError, match="unknown observer plugin 'nope'"):
        load("observers", "nope", field="--observer")


# ------------------------------------------------------------------------------ udp
def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Tracker:
    """A tracker streaming JSON datagrams to 127.0.0.1:port from a thread (bounded)."""

    def __init__(self, port: int, rate_hz: float = 200.0, max_s: float = 20.0):
        self.port, self.period, self.max_s = port, 1.0 / rate_hz, max_s
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.payload = lambda t: {"t": t, "quat_wxyz": list(Q_CHEST), "omega": [0.0, 0.0, 0.0]}
        self.running = True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        t0 = time.monotonic()
        while self.running and time.monotonic() - t0 < self.max_s:
            msg = self.payload(time.monotonic() - t0)
            if msg is not None:
                data = msg if isinstance(msg, bytes) else json.dumps(msg).encode()
                self.sock.sendto(data, ("127.0.0.1", self.port))
            time.sleep(self.period)

    def stop(self):
        self.running = False
        self.thread.join(2.0)
        self.sock.close()


def _until(cond, timeout=3.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        r = cond()
        if r:
            return r
        time.sleep(0.002)
    return None


def test_udp_over_loopback_good_then_stale():
    port = _free_port()
    tr = Tracker(port)
    obs = UdpObserver()
    try:
        obs.configure(_ctx(), {"port": port, "max_age_s": 0.05})
        obs.activate()
        readings = []
        for _ in range(40):
            readings.append(obs.read(0.0))
            time.sleep(0.005)
        assert all(r.ok for r in readings), [r.detail for r in readings if not r.ok][:1]
        np.testing.assert_allclose(readings[-1].quat_wxyz, Q_CHEST, atol=1e-12)
        assert obs.datagrams > 10
        tr.payload = lambda t: None                 # the tracker stops sending
        r = _until(lambda: (lambda x: x if not x.ok else None)(obs.read(0.0)))
        assert r is not None and r.status == "stale"
    finally:
        tr.stop()
        obs.deactivate()


@pytest.mark.parametrize("bad, word", [
    ('{{"t": {t}, "quat_wxyz": [NaN, 0, 0, 1]}}', "not a number"),
    ('{{"t": {t}, "quat_wxyz": [0.5, 0, 0, 0]}}', "norm"),
    ("not json", "not a JSON"),
    ('{{"t": {t}, "quat_wxyz": [1, 0, 0]}}', "4 numbers"),
    ('{{"t": {t}, "quat_wxyz": [1, 0, 0, 0], "status": "lost"}}', "lost"),
    ('{{"t": {t}, "quat_wxyz": [1, 0, 0, 0], "extra": 1}}', "unknown keys"),
    ("{{" + " " * 2000 + "}}", "bytes"),
    # an integer too large for a float: a refused sample, not an OverflowError out of the loop
    ('{{"t": {t}, "quat_wxyz": [1, 0, 0, ' + "9" * 400 + ']}}', "finite"),
])
def test_udp_implausible_datagrams_are_faults(bad, word):
    port = _free_port()
    tr = Tracker(port)
    obs = UdpObserver()
    try:
        obs.configure(_ctx(), {"port": port})
        assert obs.read(0.0).ok
        state = {"n": 0}

        def payload(t):     # every other datagram bad, stamped with the stream's own time
            state["n"] += 1
            return bad.format(t=t).encode() if state["n"] % 2 else {"t": t,
                                                                     "quat_wxyz": list(Q_CHEST)}

        tr.payload = payload
        r = _until(lambda: (lambda x: x if not x.ok else None)(obs.read(0.0)))
        assert r is not None and r.status in ("implausible", "sensor") and word in r.detail, r
    finally:
        tr.stop()
        obs.deactivate()


def test_udp_time_going_backwards_is_a_fault_and_no_stream_is_refused():
    port = _free_port()
    tr = Tracker(port)
    obs = UdpObserver()
    try:
        obs.configure(_ctx(), {"port": port})
        tr.payload = lambda t: {"t": t - 5.0, "quat_wxyz": list(Q_CHEST)}
        r = _until(lambda: (lambda x: x if not x.ok else None)(obs.read(0.0)))
        assert r is not None and "backwards" in r.detail
    finally:
        tr.stop()
        obs.deactivate()
    with pytest.raises(SrlplanInputError, match="no sample from the tracker"):
        UdpObserver().configure(_ctx(), {"port": _free_port(), "wait_s": 0.2})


def test_parse_datagram_accepts_null_omega():
    t, q, w, status = parse_datagram(b'{"t": 2, "quat_wxyz": [1, 0, 0, 0], "omega": null}')
    assert t == 2.0 and w is None and status == "ok" and q.shape == (4,)


# ------------------------------------------------------------------------------ board-imu
def _emulator(**imu):
    emu = DeviceEmulator(modules=["strong", "strong"], imu={"mount_pose": CHEST.tolist(), **imu})
    emu.open()
    emu.start()
    return emu


def _board(emu):
    hw = RobogamiSerial(port=emu.slave_path)
    hw.configure(ArmModel(placement="chest", modules=["strong", "strong"]))
    return hw


def _ticks(hw, obs, seconds):
    """The runtime's use in miniature: activate, then read state and mount at 200 Hz."""
    state = hw.activate()
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        from srlplan.backends.base import JointCommand

        hw.write(JointCommand(state.theta, np.zeros_like(state.theta)))
        state = hw.read()
        out.append((state, obs.read(state.t)))
        time.sleep(0.005)
    return out


def test_board_imu_reads_the_emulated_wearer_over_the_pty():
    emu = _emulator()
    hw = _board(emu)
    obs = BoardImuObserver()
    try:
        obs.configure(_ctx(hw), {})
        assert emu.imu_rate_hz == 200
        obs.activate()
        out = _ticks(hw, obs, 0.5)
        ok = [r for _, r in out if r.ok]
        assert len(ok) >= 0.9 * len(out), [r.detail for _, r in out if not r.ok][:3]
        np.testing.assert_allclose(quat_matrix(ok[-1].quat_wxyz), CHEST[:3, :3], atol=1e-6)
        ages = [s.t - r.t for s, r in out if r.ok]
        assert max(ages) < 0.025 and min(ages) > -0.01
    finally:
        hw.deactivate()
        hw.close()
        emu.stop()


def test_board_imu_follows_the_fig5b_wearer():
    emu = _emulator(wearer={"kind": "fig5b", "rest_s": 0.0, "move_s": 0.5, "hold_s": 0.2})
    hw = _board(emu)
    obs = BoardImuObserver()
    try:
        obs.configure(_ctx(hw), {})
        obs.activate()
        out = _ticks(hw, obs, 0.6)
        r = [x for _, x in out if x.ok][-1]
        # the torso pitched forward: the base's z axis (forward on the chest) tips down
        z = quat_matrix(r.quat_wxyz)[:, 2]
        assert z[2] < -0.3, z
        R_true = emu.mount_rotation(time.monotonic())
        assert np.degrees(np.arccos(np.clip((np.trace(R_true.T @ quat_matrix(r.quat_wxyz)) - 1) / 2,
                                            -1, 1))) < 5.0
    finally:
        hw.deactivate()
        hw.close()
        emu.stop()


@pytest.mark.parametrize("fault, status, word", [
    ("imu_silent", "stale", "old"),
    ("imu_frozen", "stale", "old"),
    ("imu_corrupt", "implausible", "norm"),
    ("imu_backwards", "implausible", "backwards"),
])
def test_board_imu_faults(fault, status, word):
    emu = _emulator()
    hw = _board(emu)
    obs = BoardImuObserver()
    try:
        obs.configure(_ctx(hw), {})
        obs.activate()
        first = _ticks(hw, obs, 0.1)
        assert first[-1][1].ok
        emu.inject(fault)
        seen = None
        end = time.monotonic() + 2.0
        from srlplan.backends.base import JointCommand

        state = first[-1][0]
        while seen is None and time.monotonic() < end:
            hw.write(JointCommand(state.theta, np.zeros_like(state.theta)))
            state = hw.read()
            r = obs.read(state.t)
            if not r.ok:
                seen = r
            time.sleep(0.005)
        assert seen is not None and seen.status == status and word in seen.detail, seen
    finally:
        hw.deactivate()
        hw.close()
        emu.stop()


def test_board_without_imu_or_with_old_firmware_is_refused():
    emu = _emulator(present=False)
    hw = _board(emu)
    try:
        with pytest.raises(SrlplanInputError, match="no IMU on its bus"):
            BoardImuObserver().configure(_ctx(hw), {})
    finally:
        hw.close()
        emu.stop()
    emu = _emulator()
    emu.HANDLED = emu.HANDLED - {P.MsgType.IMU_SUBSCRIBE}      # a firmware 1.0 board
    hw = _board(emu)
    try:
        with pytest.raises(SrlplanInputError, match="firmware >= 1.1"):
            BoardImuObserver().configure(_ctx(hw), {})
    finally:
        hw.close()
        emu.stop()


def test_board_imu_needs_a_board_that_reports_it():
    from srlplan.backends.hardware.sim import SimArm

    with pytest.raises(SrlplanInputError, match="board-imu needs a board"):
        BoardImuObserver().configure(_ctx(SimArm()), {})
    assert math.isfinite(P.IMU_RATE_MAX_HZ)
