"""Framing and messages of the serial protocol (srlplan.backends.protocol)."""

from __future__ import annotations

import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from srlplan.backends import protocol as P


def test_crc_is_ccitt_false():
    # Catalogue check value of CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF).
    assert P.crc16(b"123456789") == 0x29B1
    # Leading zeros change it (an init-0 CRC such as Dynamixel's 0x8005 would not see them).
    assert P.crc16(b"\x00\x00abc") != P.crc16(b"abc")


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=700))
def test_cobs_roundtrip_and_no_zero(data):
    enc = P.cobs_encode(data)
    assert 0 not in enc
    assert len(enc) <= len(data) + len(data) // 254 + 1
    assert P.cobs_decode(enc) == data


def test_cobs_known_vectors():
    # Vectors from Cheshire and Baker's paper / the Wikipedia table.
    assert P.cobs_encode(b"\x00") == b"\x01\x01"
    assert P.cobs_encode(b"\x00\x00") == b"\x01\x01\x01"
    assert P.cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert P.cobs_encode(b"\x11\x00\x00\x00") == b"\x02\x11\x01\x01\x01"
    run = bytes(range(1, 255))  # 254 non-zero bytes
    assert P.cobs_encode(run) == b"\xff" + run + b"\x01"
    with pytest.raises(P.ProtocolError):
        P.cobs_decode(b"\x05\x11\x22")  # block overruns


def _messages(n=9):
    rng = np.random.default_rng(3)
    th = rng.uniform(0.09, 1.48, n)
    return [
        P.Hello(1, 25, 200),
        P.Config(1, 0x010000, 25, 200, np.full(n, 0.0872665), np.full(n, 1.48353), np.full(n, 4.8)),
        P.Heartbeat(123456),
        P.Enable(1),
        P.ProtectiveStop(P.StopReason.HOST_FAULT),
        P.JointCommandMsg(th, rng.normal(0, 0.5, n)),
        P.JointStateMsg(987654321, 41, int(P.StatusFlags.ENABLED | P.StatusFlags.SESSION), th,
                        rng.normal(0, 0.5, n)),
        P.JoystickMsg(5000, 1, np.array([0.5, 0.7, 0.9])),
        P.FaultMsg(P.FaultCode.OUT_OF_RANGE, 4, 17, 2, 1.7),
    ]


@pytest.mark.parametrize("msg", _messages(), ids=lambda m: type(m).__name__)
def test_message_roundtrip(msg):
    wire = P.encode(msg, seq=513)
    assert wire.endswith(b"\x00") and wire.count(0) == 1
    frame = P.decode_frame(wire[:-1])
    assert (frame.version, frame.type, frame.seq) == (P.PROTOCOL_VERSION, msg.TYPE, 513)
    back = P.decode_message(frame)
    assert type(back) is type(msg)
    for k, v in vars(msg).items():
        got = getattr(back, k)
        if isinstance(v, np.ndarray):
            np.testing.assert_array_equal(got, v.astype(np.float32))
        elif isinstance(v, float):
            assert got == pytest.approx(v, rel=1e-7)
        else:
            assert got == v


def test_decode_rejects_bad_frames():
    wire = P.encode(P.Heartbeat(7), 1)[:-1]
    raw = bytearray(P.cobs_decode(wire))
    raw[5] ^= 0x10
    with pytest.raises(P.ProtocolError) as e:
        P.decode_frame(P.cobs_encode(bytes(raw)))
    assert e.value.kind == "crc"
    with pytest.raises(P.ProtocolError) as e:
        P.decode_frame(P.cobs_encode(b"\x01\x03"))
    assert e.value.kind == "short"
    other = P.decode_frame(P.encode_frame(P.MsgType.HEARTBEAT, 1, b"\0\0\0\0", version=2)[:-1])
    with pytest.raises(P.ProtocolError) as e:
        P.decode_message(other)
    assert e.value.kind == "version"
    with pytest.raises(P.ProtocolError) as e:
        P.decode_message(P.decode_frame(P.encode_frame(0x7E, 1, b"")[:-1]))
    assert e.value.kind == "type"
    with pytest.raises(P.ProtocolError) as e:
        P.decode_message(P.decode_frame(P.encode_frame(P.MsgType.HEARTBEAT, 1, b"\1")[:-1]))
    assert e.value.kind == "payload"
    # A command whose motor count disagrees with its length.
    bad = P.encode_frame(P.MsgType.JOINT_COMMAND, 1, b"\x03" + b"\0" * 20)
    with pytest.raises(P.ProtocolError):
        P.decode_message(P.decode_frame(bad[:-1]))


def test_stream_decoder_split_arbitrarily():
    msgs = _messages()
    stream = b"".join(P.encode(m, i) for i, m in enumerate(msgs))
    dec = P.StreamDecoder()
    rng = random.Random(0)
    frames, i = [], 0
    while i < len(stream):
        k = rng.randint(1, 40)
        f, errs = dec.feed(stream[i:i + k])
        assert not errs
        frames += f
        i += k
    assert [f.seq for f in frames] == list(range(len(msgs)))
    assert dec.stats.frames == len(msgs) and dec.stats.total_errors == 0


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_stream_decoder_resynchronises(data):
    """Corruption (flips, drops, garbage) loses only the frames it touches; the rest decode."""
    n = 20
    frames = [P.encode(P.JointCommandMsg(np.full(6, 0.1 * i), np.zeros(6)), i) for i in range(n)]
    damaged = set(data.draw(st.sets(st.integers(0, n - 1), max_size=8)))
    wire = bytearray()
    for i, f in enumerate(frames):
        f = bytearray(f)
        if i in damaged:
            how = data.draw(st.sampled_from(["flip", "drop", "garbage"]))
            # inside the frame: garbage before its first byte would be mere filler
            pos = data.draw(st.integers(0 if how != "garbage" else 1, len(f) - 2))
            if how == "flip":
                f[pos] ^= 1 << data.draw(st.integers(0, 7))
            elif how == "drop":
                del f[pos]
            else:
                f[pos:pos] = data.draw(st.binary(min_size=1, max_size=300))
        wire += f
    dec = P.StreamDecoder()
    got, _ = dec.feed(bytes(wire))
    ok = [f.seq for f in got if P.decode_message(f) is not None]
    intact = [i for i in range(n) if i not in damaged]
    # The delimiters survive, so every undamaged frame decodes and no damaged one does
    # (a CRC-16 lets a random corruption through with probability 2**-16).
    assert sorted(ok) == intact
    assert dec.stats.total_errors >= len(damaged)
    # What decodes is what was sent.
    for f in got:
        msg = P.decode_message(f)
        np.testing.assert_allclose(msg.theta_d, np.float32(0.1 * f.seq), rtol=1e-6)


def test_stream_decoder_discards_long_garbage():
    dec = P.StreamDecoder()
    junk = bytes(range(1, 256)) * 8   # 2 kB with no delimiter
    f1, e1 = dec.feed(junk)
    f2, e2 = dec.feed(b"\x00" + P.encode(P.Heartbeat(1), 9))
    assert not f1 and [e.kind for e in e1] == ["long"]
    assert [f.seq for f in f2] == [9] and not e2
    assert dec.stats.bytes_discarded >= len(junk)
