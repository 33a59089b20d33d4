"""The Due firmware's protocol core (C++, g++) against srlplan.backends.protocol: same bytes.

Builds firmware/robogami_due with its Makefile, runs its host unit tests, then
cross-checks both ways: the C++ golden frames equal the Python encoding of the
same messages, and random Python frames decode in C++ to the same fields and
re-encode to the same bytes.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from srlplan.backends import protocol as P

FIRMWARE = Path(__file__).resolve().parents[1] / "firmware" / "robogami_due"


@pytest.fixture(scope="module")
def binary(tmp_path_factory) -> Path:
    build = tmp_path_factory.mktemp("fw_build")
    res = subprocess.run(["make", "-C", str(FIRMWARE), f"BUILD={build}", "test"],
                         capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout + res.stderr
    assert " 0 failures" in res.stdout
    return build / "test_protocol"


def test_firmware_unit_tests_pass(binary):
    res = subprocess.run([str(binary)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    checks = int(res.stdout.split()[0])
    assert checks > 200


def _golden() -> list[tuple[str, bytes]]:
    """The messages of golden_messages() in test/test_protocol.cpp."""
    f = np.float32
    th, dth = [0.5, 0.75, 1.0], [-0.25, 0.0, 0.125]
    return [
        ("hello", P.encode(P.Hello(1, 25, 200), 0)),
        ("config", P.encode(P.Config(1, 0x010000, 25, 200, np.full(3, 0.0625), np.full(3, 1.5),
                                     np.full(3, 4.75)), 1)),
        ("heartbeat", P.encode(P.Heartbeat(0xDEADBEEF), 2)),
        ("enable", P.encode(P.Enable(1), 3)),
        ("protective_stop", P.encode(P.ProtectiveStop(1), 4)),
        ("joint_command", P.encode(P.JointCommandMsg(np.array(th, f), np.array(dth, f)), 0xFFFF)),
        ("joint_state", P.encode(P.JointStateMsg(123456789, 77, 0x11, np.array([0.5, 0.625, 0.75]),
                                                 np.array([0.0, -1.5, 2.0])), 300)),
        ("joystick", P.encode(P.JoystickMsg(1000, 1, np.array([0.75, 0.5, 1.25])), 5)),
        ("fault", P.encode(P.FaultMsg(6, 2, 9, 3, -0.5), 6)),
        ("joint_command_36", P.encode(P.JointCommandMsg(np.zeros(36), 0.25 * np.arange(36)), 7)),
        ("config_36", P.encode(P.Config(1, 0x010203, 25, 200, 0.0625 * np.arange(36),
                                        np.full(36, 1.5), np.zeros(36)), 8)),
        ("imu_subscribe", P.encode(P.ImuSubscribe(100), 9)),
        ("mount_imu", P.encode(P.MountImuMsg(4000000, P.ImuStatus.OK,
                                             np.array([0.70710677, 0.0, 0.70710677, 0.0], f),
                                             np.array([0.25, -0.5, 0.0])), 10)),
    ]


def test_cpp_golden_frames_equal_python(binary, tmp_path):
    out = tmp_path / "golden_cpp.txt"
    subprocess.run([str(binary), "--golden-out", str(out)], check=True, timeout=60)
    cpp = [line.split() for line in out.read_text().splitlines()]
    py = _golden()
    assert [name for name, _ in cpp] == [name for name, _ in py]
    for (name, hexbytes), (_, wire) in zip(cpp, py):
        assert bytes.fromhex(hexbytes) == wire, name
        # and Python decodes the C++ bytes
        frame = P.decode_frame(bytes.fromhex(hexbytes)[:-1])
        P.decode_message(frame)
    # the 36-motor frames are longer than one COBS block and carry zeros
    assert len(dict(cpp)["config_36"]) // 2 > 254


def _bits(values) -> str:
    return ",".join(f"{b:08x}" for b in np.asarray(values, dtype="<f4").view("<u4"))


def _describe(msg, seq: int) -> str:
    """The canonical line that test_protocol.cpp's describe() prints."""
    head = f"v={P.PROTOCOL_VERSION} type={int(msg.TYPE)} seq={seq}"
    if isinstance(msg, P.Hello):
        body = (f" protocol_version={msg.protocol_version} watchdog_ms={msg.watchdog_ms} "
                f"command_rate_hz={msg.command_rate_hz}")
    elif isinstance(msg, P.Config):
        body = (f" protocol_version={msg.protocol_version} firmware_version={msg.firmware_version} "
                f"watchdog_ms={msg.watchdog_ms} state_rate_hz={msg.state_rate_hz} n={msg.n_motors}"
                f" theta_min={_bits(msg.theta_min)} theta_max={_bits(msg.theta_max)}"
                f" dtheta_max={_bits(msg.dtheta_max)}")
    elif isinstance(msg, P.Heartbeat):
        body = f" t_us={msg.t_us}"
    elif isinstance(msg, P.Enable):
        body = f" on={msg.on}"
    elif isinstance(msg, P.ProtectiveStop):
        body = f" reason={msg.reason}"
    elif isinstance(msg, P.JointCommandMsg):
        body = (f" n={msg.theta_d.size} theta_d={_bits(msg.theta_d)} "
                f"dtheta_d={_bits(msg.dtheta_d)}")
    elif isinstance(msg, P.JointStateMsg):
        body = (f" t_us={msg.t_us} command_seq={msg.command_seq} flags={msg.flags} "
                f"n={msg.theta.size} theta={_bits(msg.theta)} dtheta={_bits(msg.dtheta)}")
    elif isinstance(msg, P.JoystickMsg):
        body = f" t_us={msg.t_us} connected={msg.connected} angles={_bits(msg.angles)}"
    elif isinstance(msg, P.ImuSubscribe):
        body = f" rate_hz={msg.rate_hz}"
    elif isinstance(msg, P.MountImuMsg):
        body = (f" t_us={msg.t_us} status={msg.status} quat_wxyz={_bits(msg.quat_wxyz)}"
                f" omega={_bits(msg.omega)}")
    else:
        body = (f" code={msg.code} motor={msg.motor} ref_seq={msg.ref_seq} count={msg.count}"
                f" value={_bits([msg.value])}")
    return head + body


def _random_messages(rng: np.random.Generator, k: int):
    out = []
    for i in range(k):
        n = int(rng.integers(0, P.MAX_MOTORS + 1))
        v = lambda m=n: rng.normal(0.0, 2.0, m).astype(np.float32)  # noqa: E731
        kind = i % 11
        if kind == 0:
            msg = P.Hello(1, int(rng.integers(0, 65536)), int(rng.integers(0, 65536)))
        elif kind == 1:
            msg = P.Config(1, int(rng.integers(0, 2**32)), int(rng.integers(0, 65536)),
                           int(rng.integers(0, 65536)), v(), v(), v())
        elif kind == 2:
            msg = P.Heartbeat(int(rng.integers(0, 2**32)))
        elif kind == 3:
            msg = P.Enable(int(rng.integers(0, 2)))
        elif kind == 4:
            msg = P.ProtectiveStop(int(rng.integers(0, 3)))
        elif kind == 5:
            msg = P.JointCommandMsg(v(), v())
        elif kind == 6:
            msg = P.JointStateMsg(int(rng.integers(0, 2**32)), int(rng.integers(0, 65536)),
                                  int(rng.integers(0, 256)), v(), v())
        elif kind == 7:
            msg = P.JoystickMsg(int(rng.integers(0, 2**32)), int(rng.integers(0, 2)), v(3))
        elif kind == 9:
            msg = P.ImuSubscribe(int(rng.integers(0, 65536)))
        elif kind == 10:
            msg = P.MountImuMsg(int(rng.integers(0, 2**32)), int(rng.integers(0, 256)), v(4), v(3))
        else:
            msg = P.FaultMsg(int(rng.integers(1, 12)), int(rng.integers(0, 256)),
                             int(rng.integers(0, 65536)), int(rng.integers(0, 65536)),
                             float(v(1)[0]))
        out.append((msg, int(rng.integers(0, 65536))))
    return out


def test_python_frames_decode_identically_in_cpp(binary, tmp_path):
    msgs = _random_messages(np.random.default_rng(7), 220)
    wires = [P.encode(m, s) for m, s in msgs]
    src = tmp_path / "frames_py.txt"
    src.write_text("\n".join(w.hex() for w in wires) + "\n")
    res = subprocess.run([str(binary), "--decode", str(src)], capture_output=True, text=True,
                         timeout=60, check=True)
    lines = res.stdout.splitlines()
    assert len(lines) == len(msgs)
    for (msg, seq), wire, line in zip(msgs, wires, lines):
        assert "ERROR" not in line, line
        fields, reencoded = line.rsplit(" reencoded=", 1)
        assert fields == _describe(msg, seq)
        assert bytes.fromhex(reencoded) == wire


def test_cpp_rejects_what_python_rejects(binary, tmp_path):
    good = P.encode(P.JointCommandMsg(np.full(3, 0.5), np.zeros(3)), 11)
    raw = bytearray(P.cobs_decode(good[:-1]))
    raw[6] ^= 0x01
    flipped = P.cobs_encode(bytes(raw)) + b"\x00"
    short = P.cobs_encode(b"\x01\x11\x00") + b"\x00"
    src = tmp_path / "bad.txt"
    src.write_text("\n".join(x.hex() for x in (flipped, short)) + "\n")
    res = subprocess.run([str(binary), "--decode", str(src)], capture_output=True, text=True,
                         timeout=60, check=True)
    crc_err, short_err = res.stdout.splitlines()
    assert crc_err == "ERROR 4" and short_err == "ERROR 2"   # DecodeError::Crc, ::Short
    for wire, kind in ((flipped, "crc"), (short, "short")):
        with pytest.raises(P.ProtocolError) as e:
            P.decode_frame(wire[:-1])
        assert e.value.kind == kind


def test_sketch_type_checks_as_gnu11(tmp_path):
    """The sketch and the core compile as the Due's gcc sees them (gnu++11), against
    declarations-only stubs of the Arduino core and Dynamixel2Arduino."""
    res = subprocess.run(["make", "-C", str(FIRMWARE), f"BUILD={tmp_path}", "sketch-check"],
                         capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout + res.stderr


def _replay_script(rng: np.random.Generator, n_events: int = 800) -> list[tuple[int, bytes | None]]:
    """Timed host -> device traffic of every kind, good and bad. Times are multiples of 7 us,
    so no interval equals the 25 ms watchdog or the 50 ms report period exactly (the C++
    side compares integer us, the Python side float seconds)."""
    lo, hi = np.radians(5.0), np.radians(85.0)
    t, seq, out = 7 * 1000, 0, []
    for _ in range(n_events):
        t += 7 * int(rng.choice([rng.integers(100, 1800), rng.integers(3500, 12000)],
                                p=[0.9, 0.1]))
        r = rng.random()
        if r < 0.04:
            data = P.encode(P.Hello(1, 25, 200), seq)
        elif r < 0.10:
            data = P.encode(P.Enable(int(rng.random() < 0.8)), seq)
        elif r < 0.13:
            data = P.encode(P.ProtectiveStop(0), seq)
        elif r < 0.16:
            data = P.encode(P.Heartbeat(t), seq)
        elif r < 0.20:
            data = bytes(rng.integers(0, 256, int(rng.integers(1, 60)), dtype=np.uint8))
        elif r < 0.22:
            data = P.encode_frame(P.MsgType.HEARTBEAT, seq, b"\0\0\0\0", version=2)
        elif r < 0.24:
            data = P.encode_frame(int(rng.choice([0x20, 0x02, 0x55])), seq, b"\1\2\3")
        elif r < 0.26:
            data = P.encode_frame(P.MsgType.ENABLE, seq, b"\1\1")
        elif r < 0.28:
            data = P.encode(P.ImuSubscribe(int(rng.choice([0, 50, 100, 150, 200, 1000]))), seq)
        elif r < 0.285:
            data = P.encode_frame(P.MsgType.IMU_SUBSCRIBE, seq, b"\1\2\3")
        elif r < 0.30:
            data = None
        else:
            th = rng.uniform(lo + 0.01, hi - 0.01, 6)
            vel = rng.uniform(-4.0, 4.0, 6)
            k = rng.random()
            if k < 0.05:
                th[rng.integers(6)] = hi + 0.2
            elif k < 0.08:
                th[rng.integers(6)] = lo - 5e-4          # within the tolerance: clamped
            elif k < 0.10:
                vel[rng.integers(6)] = 7.0
            elif k < 0.12:
                vel[rng.integers(3)] = 5.0               # too fast for a strong motor only
            elif k < 0.14:
                th[rng.integers(6)] = np.nan
            wrong_n = rng.random() < 0.03               # a command for 3 motors, not 6
            msg = P.JointCommandMsg(th[:3], vel[:3]) if wrong_n else P.JointCommandMsg(th, vel)
            s = (seq - 2) & 0xFFFF if rng.random() < 0.05 else seq
            data = P.encode(msg, s)
        out.append((t, data))
        seq = (seq + 1) & 0xFFFF
    return out


def test_cpp_device_and_python_emulator_agree(binary, tmp_path):
    """The same timed traffic through DeviceCore (C++) and DeviceEmulator (Python): the same
    flags, targets and FAULT reports after every event."""
    from srlplan.backends.emulator import DeviceEmulator

    script = _replay_script(np.random.default_rng(11))
    src = tmp_path / "replay.txt"
    src.write_text("".join(f"{t} {'tick' if d is None else d.hex()}\n" for t, d in script))
    res = subprocess.run([str(binary), "--replay", str(src)], capture_output=True, text=True,
                         timeout=60, check=True)
    cpp = res.stdout.splitlines()
    assert len(cpp) == len(script)

    emu = DeviceEmulator(modules=["strong", "lightweight"])
    emu._measured = lambda: (np.full(6, 0.8), np.zeros(6))
    dec = P.StreamDecoder()
    kinds, flags_seen, enabled_once, imu_rates = set(), set(), False, set()
    for (t_us, data), line in zip(script, cpp):
        now = t_us * 1e-6
        if data is not None:
            emu._on_bytes(data, now)
        emu._watchdog(now)
        emu._flush_faults(now)
        frames, _ = dec.feed(bytes(emu._txbuf))
        emu._txbuf.clear()
        faults = [P.decode_message(f) for f in frames if f.type == P.MsgType.FAULT]
        fields = dict(kv.split("=", 1) for kv in line.split(" "))
        assert int(fields["flags"]) == emu._flags(), (t_us, line)
        assert int(fields["imu_hz"]) == emu.imu_rate_hz, (t_us, line)
        imu_rates.add(emu.imu_rate_hz)
        py_faults = ";".join(f"{f.code}:{f.count}:{f.motor}" for f in faults)
        assert fields["faults"] == py_faults, (t_us, line)
        kinds |= {f.code for f in faults}
        flags_seen.add(emu._flags())
        enabled_once = enabled_once or emu.enabled
        if not enabled_once:    # before the first ENABLE the target is never applied
            continue
        np.testing.assert_allclose([float(x) for x in fields["target"].split(",")], emu.target,
                                   atol=1e-6, err_msg=line)
        np.testing.assert_allclose([float(x) for x in fields["vel"].split(",")], emu.target_vel,
                                   atol=1e-6, err_msg=line)
    # the script exercised the device: every fault a host can cause was reported
    assert {1, 2, 3, 4, 5, 6, 7, 8} <= kinds
    F = P.StatusFlags
    assert int(F.ENABLED | F.SESSION) in flags_seen                   # tracking
    assert int(F.ENABLED | F.SESSION | F.HOLDING) in flags_seen       # watchdog hold
    assert any(f & F.STOPPED for f in flags_seen)                     # protective stop
    assert {0, 100, 150, 200} <= imu_rates                            # subscribe, clamp, HELLO
