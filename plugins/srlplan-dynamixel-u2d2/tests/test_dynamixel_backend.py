"""The dynamixel-u2d2 hardware plugin: dynamixel-sdk's real packet handler against an
independent Protocol 2.0 servo-bus emulator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from dynamixel_sdk import COMM_SUCCESS, PacketHandler
from hypothesis import given, settings
from hypothesis import strategies as st

from srlplan import plugins
from srlplan.backends.base import JointCommand, check_hardware_plugin
from srlplan.control.lifecycle import ManagedHardware
from srlplan.errors import HardwareFault, SrlplanInputError
from srlplan.modules.arm import ArmModel
from srlplan_dynamixel import DynamixelU2D2, EmulatedBus, EmulatedPortHandler
from srlplan_dynamixel import control_table as ct
from srlplan_dynamixel.emulated_bus import crc16, make_packet, stuff, unstuff

ARM = ArmModel(placement="chest", modules=["strong", "lightweight"])
LO, HI = math.radians(5.0), math.radians(85.0)


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


@pytest.fixture
def rig():
    clock = FakeClock()
    ids = [11, 12, 13, 21, 22, 23]
    zero = [2048, 2048, 2048, 1000, 1000, 3000]
    direction = [1, 1, 1, 1, 1, -1]
    flat = ct.rad_to_ticks(np.full(6, 0.3), np.array(zero, float), np.array(direction, float))
    bus = EmulatedBus(ids, dict(zip(ids, flat.tolist())), clock=clock)
    hw = DynamixelU2D2(port_handler=EmulatedPortHandler(bus), clock=clock, ids=ids,
                       zero_ticks=zero, direction=direction, comm_timeout_s=0.05)
    hw.configure(ARM)
    return hw, bus, clock


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=1, max_size=64))
def test_crc_matches_the_sdk(data):
    assert crc16(data) == PacketHandler(2.0).updateCRC(0, list(data), len(data))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.sampled_from([0x00, 0xFD, 0xFF, 0x12]), min_size=1, max_size=40))
def test_byte_stuffing_round_trip_and_matches_sdk(payload):
    payload = bytes(payload)
    assert unstuff(stuff(payload)) == payload
    # the SDK stuffs a whole packet (header + id + length precede the payload)
    pkt = [0xFF, 0xFF, 0xFD, 0x00, 0x01, (len(payload) + 2) & 0xFF, 0] + list(payload) + [0, 0]
    sdk = PacketHandler(2.0).addStuffing(pkt)
    assert bytes(sdk[7:-2]) == stuff(payload)
    assert make_packet(1, payload)[7:-2] == stuff(payload)


def test_configure_sets_position_mode_and_servo_side_limits(rig):
    hw, bus, _ = rig
    for dxl_id, servo in bus.servos.items():
        assert servo.get(ct.OPERATING_MODE) == ct.OPERATING_MODE_POSITION
        assert servo.get(ct.TORQUE_ENABLE) == 0
        assert servo.get(ct.RETURN_DELAY_TIME) == 0
    s = bus.servos[11]
    assert s.get(ct.MIN_POSITION_LIMIT) == round(2048 + LO * 4096 / (2 * math.pi))
    assert s.get(ct.MAX_POSITION_LIMIT) == round(2048 + HI * 4096 / (2 * math.pi))
    inv = bus.servos[23]  # reversed motor: limits swap
    assert inv.get(ct.MIN_POSITION_LIMIT) == round(3000 - HI * 4096 / (2 * math.pi))
    assert hw._port.is_open and all(s.get(ct.TORQUE_ENABLE) == 0 for s in bus.servos.values())


def test_activate_holds_measured_pose_then_tracks(rig):
    hw, bus, clock = rig
    state = hw.activate()
    np.testing.assert_allclose(state.theta, 0.3, atol=2 * math.pi / 4096)
    for dxl_id, servo in bus.servos.items():
        assert servo.get(ct.TORQUE_ENABLE) == 1
        assert servo.get(ct.GOAL_POSITION) == servo.get(ct.PRESENT_POSITION)  # nothing jumps
    target = np.linspace(0.4, 1.2, 6)
    hw.write(JointCommand(theta_d=target, dtheta_d=np.zeros(6)))
    clock.t += 0.05
    mid = hw.read()
    assert np.all(mid.theta > 0.3) and np.all(mid.theta < target + 1e-3)
    assert np.all(mid.dtheta > 0)  # reversed motor reports its velocity in the arm's sense
    clock.t += 1.0
    hw.read()
    clock.t += 0.01
    done = hw.read()
    np.testing.assert_allclose(done.theta, target, atol=2 * math.pi / 4096)
    assert done.fault is None
    hw.deactivate()
    assert all(s.get(ct.TORQUE_ENABLE) == 1 for s in bus.servos.values())  # holds, not dropped


def test_commands_never_leave_the_limits_and_nan_is_refused(rig):
    hw, bus, clock = rig
    hw.activate()
    hw.write(JointCommand(theta_d=np.array([-1.0, 0.0, 3.0, 2.0, 0.5, -0.2]), dtheta_d=np.zeros(6)))
    goals = np.array([bus.servos[i].get(ct.GOAL_POSITION) for i in hw.ids], float)
    angles = ct.ticks_to_rad(goals, hw.zero, hw.direction)
    assert np.all(angles >= LO - 1e-3) and np.all(angles <= HI + 1e-3)
    before = goals.copy()
    with pytest.raises(HardwareFault, match="refused"):
        hw.write(JointCommand(theta_d=np.array([0.5, np.nan, 0.5, 0.5, 0.5, 0.5]), dtheta_d=np.zeros(6)))
    with pytest.raises(HardwareFault, match="refused"):
        hw.write(JointCommand(theta_d=np.zeros(5), dtheta_d=np.zeros(5)))
    after = np.array([bus.servos[i].get(ct.GOAL_POSITION) for i in hw.ids], float)
    np.testing.assert_array_equal(before, after)


def test_the_servo_itself_rejects_goals_outside_its_limits_and_locks_eeprom(rig):
    hw, bus, _ = rig
    hw.activate()
    ph, port = PacketHandler(2.0), hw._port
    result, error = ph.write4ByteTxRx(port, 11, ct.GOAL_POSITION[0], 0)
    assert result == COMM_SUCCESS and error == 6  # data limit error
    result, error = ph.write1ByteTxRx(port, 11, ct.OPERATING_MODE[0], 1)
    assert result == COMM_SUCCESS and error == 7  # access error: torque is on


def test_unplugged_bus_faults_after_the_tolerance(rig):
    hw, bus, clock = rig
    good = hw.activate()
    bus.unplugged = True
    clock.t += 0.02
    first = hw.read()
    assert first.fault is None and hw.comm_errors == 1  # tolerated
    assert first.t == good.t  # the last measurement, with its time: not a fresh one
    clock.t += 0.1
    late = hw.read()
    assert late.fault == "comm_timeout"
    np.testing.assert_allclose(late.theta, first.theta)
    hw.on_error()  # must not raise with the link gone
    bus.unplugged = False
    clock.t += 0.01
    assert hw.read().fault is None


def test_failed_torque_off_still_closes_the_port():
    bus = EmulatedBus([1, 2, 3])
    port = EmulatedPortHandler(bus)
    hw = ManagedHardware(DynamixelU2D2(port_handler=port, torque_off_on_deactivate=True))
    hw.configure(ArmModel(placement="x", modules=["strong"]))   # as srlplan's runtime drives it
    hw.activate()
    bus.unplugged = True
    with pytest.raises(HardwareFault):
        hw.deactivate()
    assert hw.state == "error"
    hw.cleanup()                     # the runtime's stop sequence releases the bus after it
    assert not port.is_open and hw.state == "unconfigured"


def test_corrupted_status_packet_is_tolerated(rig):
    hw, bus, clock = rig
    hw.activate()
    bus.corrupt_replies = 1
    assert hw.read().fault is None and hw.comm_errors == 1
    ok = hw.read()
    assert ok.fault is None and np.all(np.isfinite(ok.theta)) and hw.comm_errors == 1


def test_hardware_alert_bit_is_a_fault(rig):
    hw, bus, _ = rig
    hw.activate()
    bus.set_hardware_error(22, 0x20)  # overload
    assert hw.read().fault == "servo_alert:22"


def test_emulated_port_and_registry():
    cls = plugins.load("hardware", "dynamixel-u2d2")
    assert cls is DynamixelU2D2 and check_hardware_plugin(cls) is None
    hw = cls(port="emulated")
    hw.configure(ArmModel(placement="back", modules=["strong", "strong"]))
    np.testing.assert_allclose(hw.activate().theta, LO, atol=2 * math.pi / 4096)
    hw.deactivate()


@pytest.mark.parametrize("options, field", [
    ({"baud": 57600}, "baud"),
    ({"comm_timeout_s": 0}, "comm_timeout_s"),
    ({"zero_ticks": float("nan")}, "zero_ticks"),  # NaN gave garbage servo limits and NaN states
])
def test_bad_options(options, field):
    with pytest.raises(SrlplanInputError) as info:
        DynamixelU2D2(**options)
    assert info.value.field.split(".")[0] == field  # a union field adds the member tried


def test_bad_ids_and_missing_servo():
    with pytest.raises(SrlplanInputError, match="distinct"):
        DynamixelU2D2(port="emulated", ids=[1, 1, 2]).configure(ArmModel(placement="x", modules=["strong"]))
    bus = EmulatedBus([1, 2])  # the third servo does not answer
    hw = DynamixelU2D2(port_handler=EmulatedPortHandler(bus))
    with pytest.raises(HardwareFault, match="ping id 3"):
        hw.configure(ArmModel(placement="x", modules=["strong"]))


def test_activate_needs_a_fresh_state_never_a_stale_one(rig):
    hw, bus, clock = rig
    bus.unplugged = True
    with pytest.raises(HardwareFault, match="no state"):
        hw.activate()
    assert all(s.get(ct.TORQUE_ENABLE) == 0 for s in bus.servos.values())  # torque never enabled
    bus.unplugged = False
    assert hw.activate().fault is None
