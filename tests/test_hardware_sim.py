"""The simulated servo model, wearer and SimArm backend (srlplan.backends.hardware.sim)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from srlplan.backends.base import HardwareBackend, JointCommand
from srlplan.backends.hardware.sim import (
    JointServoModel,
    ServoParams,
    SimArm,
    Wearer,
    WearerProfile,
    gravity_function,
)
from srlplan.control.lifecycle import ManagedHardware
from srlplan.errors import HardwareFault, SrlplanInputError
from srlplan.modules.arm import ArmModel
from srlplan.modules.types import LIGHTWEIGHT, STRONG
from srlplan.plugins import load

ARM = ArmModel(placement="chest", modules=["strong", "strong"])
EYE = np.eye(4).tolist()


def _quiet(**kw) -> ServoParams:
    """Servo parameters without noise or quantisation, for exact checks."""
    return ServoParams.for_modules([STRONG], noise_std=0.0, velocity_noise_std=0.0,
                                   resolution=0.0, **kw)


def test_step_response_converges_and_respects_velocity_and_torque():
    p = _quiet(latency=0.0)
    m = JointServoModel(3, p)
    m.reset(np.full(3, 0.3))
    vmax, taus = 0.0, []
    for _ in range(300):  # 1.5 s
        m.step(0.005, np.full(3, 1.2), np.zeros(3))
        vmax = max(vmax, float(np.abs(m.dtheta).max()))
        taus.append(np.abs(m.tau).max())
    assert np.allclose(m.theta, 1.2, atol=2e-3)
    assert vmax <= STRONG.motor_max_speed + 1e-9  # torque-speed envelope bounds the speed
    assert vmax > 0.5 * STRONG.motor_max_speed  # a 0.9 rad step does run fast
    assert max(taus) <= STRONG.motor_stall_torque + 1e-12


def test_velocity_limit_clips_the_reference():
    p = _quiet(latency=0.0, velocity_limit=1.0)
    m = JointServoModel(3, p)
    m.reset(np.zeros(3))
    speeds = []
    for _ in range(200):
        m.step(0.005, np.full(3, 1.0), np.zeros(3))
        speeds.append(np.abs(m.dtheta).max())
    assert max(speeds) < 1.1  # small overshoot of the velocity loop at most
    assert max(speeds) > 0.9


def test_latency_delays_the_command():
    p = _quiet(latency=0.02)
    m = JointServoModel(3, p)
    m.reset(np.zeros(3))
    m.step(0.015, np.ones(3), np.zeros(3))
    assert np.all(m.theta == 0.0)  # nothing arrived yet
    m.step(0.015, np.ones(3), np.zeros(3))
    assert np.all(m.theta > 0.0)


def test_hold_after_reset_does_not_move():
    m = JointServoModel(6, _quiet(torque_limit=1.4, no_load_speed=4.8, velocity_limit=4.8))
    theta = np.linspace(0.2, 1.3, 6)
    m.reset(theta)
    for _ in range(100):
        m.step(0.005, theta, np.zeros(6))
    assert np.allclose(m.theta, theta, atol=1e-12)


def test_integral_action_rejects_a_constant_load():
    m = JointServoModel(3, _quiet(latency=0.0))
    m.reset(np.full(3, 0.8))
    for _ in range(600):  # 3 s against 0.3 N m
        m.step(0.005, np.full(3, 0.8), np.zeros(3), tau_ext=np.full(3, -0.3))
    assert np.allclose(m.theta, 0.8, atol=2e-3)


def test_per_motor_limits_from_module_types():
    p = ServoParams.for_modules([STRONG, LIGHTWEIGHT], noise_std=0.0, velocity_noise_std=0.0,
                                resolution=0.0, latency=0.0, velocity_limit=100.0)
    m = JointServoModel(6, p)
    m.reset(np.zeros(6))
    peak = np.zeros(6)
    for _ in range(100):
        m.step(0.005, np.full(6, 1.4), np.zeros(6))
        peak = np.maximum(peak, np.abs(m.tau))
    assert np.all(peak[:3] <= STRONG.motor_stall_torque + 1e-12)
    assert np.all(peak[3:] <= LIGHTWEIGHT.motor_stall_torque + 1e-12)
    assert peak[3:].max() < peak[:3].max()  # the weaker motor saturates lower


def test_hard_stops_hold_the_motor():
    m = JointServoModel(3, _quiet(latency=0.0), lower=np.zeros(3), upper=np.full(3, 0.5))
    m.reset(np.full(3, 0.4))
    for _ in range(200):
        m.step(0.005, np.full(3, 2.0), np.zeros(3))
    assert np.all(m.theta <= 0.5) and np.all(m.dtheta <= 0.0 + 1e-12)


def test_measurement_noise_and_quantisation_are_seeded():
    p = ServoParams.for_modules([STRONG], noise_std=1e-3, seed=7)
    a, b = JointServoModel(3, p), JointServoModel(3, p)
    a.reset(np.full(3, 0.7))
    b.reset(np.full(3, 0.7))
    ra = np.array([a.measure()[0] for _ in range(400)])
    rb = np.array([b.measure()[0] for _ in range(400)])
    assert np.array_equal(ra, rb)
    q = p.resolution
    assert np.allclose(np.round(ra / q) * q, ra)
    assert 0.5e-3 < np.std(ra) < 2e-3


def test_bad_servo_params_are_rejected():
    with pytest.raises(ValueError):
        ServoParams(rotor_inertia=-1.0)
    with pytest.raises(ValueError):
        ServoParams(unknown=1)
    with pytest.raises(ValueError):
        JointServoModel(3, ServoParams(torque_limit=[1.0, 2.0]))


def test_wearer_profile_is_fig5b_like():
    assert WearerProfile().kind == "static"
    prof = WearerProfile(kind="fig5b")
    w = Wearer(prof, np.eye(4))
    t = np.linspace(0.0, prof.duration, 4001)
    a = np.degrees(w.angles(t))
    pitch, roll = a[:, 0], a[:, 1]
    assert pitch.max() == pytest.approx(40.0) and pitch.min() == pytest.approx(-40.0)
    assert roll.max() == pytest.approx(40.0) and roll.min() == pytest.approx(-40.0)
    # pitch first, then roll, never both at once
    assert np.argmax(np.abs(pitch) > 1) < np.argmax(np.abs(roll) > 1)
    assert np.all((np.abs(pitch) < 1e-9) | (np.abs(roll) < 1e-9))
    # smooth: bounded rate, continuous rate (minimum-jerk blends)
    rate = np.gradient(a, t, axis=0)
    assert np.abs(rate).max() < 1.875 * 40.0 / prof.move_s + 1.0
    assert np.abs(np.diff(rate, axis=0)).max() < 1.0
    assert np.allclose(w.angles(prof.duration + 5.0), 0.0)


def test_wearer_moves_the_mount_about_the_pivot():
    T_wb = np.eye(4)
    T_wb[:3, 3] = (0.15, 0.0, 1.35)
    prof = WearerProfile(kind="fig5b", pivot=(0.0, 0.0, 1.0))
    w = Wearer(prof, T_wb)
    assert np.allclose(w.base_pose(0.0), T_wb)
    times = np.linspace(0, prof.duration, 50)
    T = w.base_pose(times)
    R = T[:, :3, :3]
    assert np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-12)
    # the distance from the pivot is preserved (rigid torso)
    d = np.linalg.norm(T[:, :3, 3] - np.array([0, 0, 1.0]), axis=1)
    assert np.allclose(d, np.linalg.norm(T_wb[:3, 3] - [0, 0, 1.0]))
    # at peak forward pitch the chest mount moves forward and down
    kt, ka = prof.keyframes()
    tp = kt[np.argmax(ka[:, 0])]
    Tp = w.base_pose(tp)
    assert Tp[0, 3] > T_wb[0, 3] and Tp[2, 3] < T_wb[2, 3]
    assert math.degrees(math.acos(Tp[2, 2])) == pytest.approx(40.0, abs=1e-6)
    assert np.allclose(Wearer(WearerProfile(kind="static"), T_wb).base_pose(times), T_wb)


def test_simarm_is_a_hardware_plugin_with_lifecycle():
    cls = load("hardware", "sim")
    assert cls is SimArm and "simulated" in cls.capabilities
    sim = cls(mount_pose=EYE, servo={"noise_std": 0.0, "resolution": 0.0}, gravity=False)
    assert isinstance(sim, HardwareBackend)
    arm = ManagedHardware(sim)           # the lifecycle as the runtime drives it
    with pytest.raises(HardwareFault):
        arm.activate()  # not configured
    arm.configure(ARM)
    assert arm.state == "inactive"
    with pytest.raises(HardwareFault):
        arm.write(JointCommand(np.zeros(6), np.zeros(6)))
    s0 = arm.activate()
    assert arm.state == "active"
    assert s0.theta.shape == (6,) and s0.mount.shape == (4, 4)
    # the command after activate is the measured state: reading without writing holds
    for _ in range(50):
        s = arm.read()
    assert np.allclose(sim.true_state[0], s0.theta, atol=1e-3)
    assert s.t == pytest.approx(50 * 0.005)
    with pytest.raises(HardwareFault):
        arm.write(JointCommand(np.full(6, np.nan), np.zeros(6)))
    with pytest.raises(HardwareFault):
        arm.write(JointCommand(np.zeros(5), np.zeros(5)))
    arm.write(JointCommand(s0.theta + 0.1, np.zeros(6)))
    for _ in range(100):
        arm.read()
    assert np.allclose(sim.true_state[0], s0.theta + 0.1, atol=2e-3)
    arm.deactivate()
    assert arm.state == "inactive"
    t_held = arm.read().t
    assert arm.read().t == t_held        # powered down: the simulation no longer advances
    arm.cleanup()
    assert arm.state == "unconfigured"


def test_gravity_torque_is_the_gradient_of_the_potential():
    specs, payload = [STRONG, LIGHTWEIGHT], 0.3
    G = gravity_function(specs, payload)
    rng = np.random.default_rng(3)
    g = np.array([0.3, -0.5, -9.7])
    from srlplan.modules.kinematics import arm_transforms

    def potential(th):  # -(sum m g.c): torque = -dV/dtheta
        T = arm_transforms(th.reshape(-1, 3), specs)
        faces = np.concatenate([np.eye(4)[None], T])[:, :3, 3]
        c = 0.5 * (faces[:-1] + faces[1:])
        return -(np.array([s.mass for s in specs]) @ (c @ g) + payload * faces[-1] @ g)

    for _ in range(3):
        th = rng.uniform(0.2, 1.4, 6)
        tau = np.asarray(G(th)) @ g
        eye = np.eye(6) * 1e-6
        fd = np.array([-(potential(th + e) - potential(th - e)) / 2e-6 for e in eye])
        assert np.allclose(tau, fd, atol=1e-6)


def test_gravity_sags_then_integral_action_recovers():
    mount = np.array([[0, 0, 1, 0.19], [0, -1, 0, 0], [1, 0, 0, 1.3], [0, 0, 0, 1.0]])
    arm = SimArm(mount_pose=mount.tolist(), payload_kg=0.35, wearer={"kind": "static"},
                 servo={"noise_std": 0.0, "velocity_noise_std": 0.0, "resolution": 0.0})
    arm.configure(ARM)
    s0 = arm.activate()
    sag = []
    for _ in range(300):
        arm.read()
        sag.append(np.abs(arm.true_state[0] - s0.theta).max())
    assert 0.2 < math.degrees(max(sag)) < 5.0  # a horizontal arm with a mug does sag at first
    assert math.degrees(sag[-1]) < 0.01


def test_simarm_mount_follows_the_wearer_and_faults_on_request():
    sim = SimArm(mount_pose=EYE, wearer={"kind": "fig5b", "rest_s": 0.0, "move_s": 0.5},
                 fault_at=0.2)
    arm = ManagedHardware(sim)
    arm.configure(ARM)
    arm.activate()
    states = [arm.read() for _ in range(60)]
    tilt = [math.degrees(math.acos(np.clip(s.mount[2, 2], -1, 1))) for s in states]
    assert max(tilt) > 20.0
    assert states[10].fault is None and states[-1].fault == "injected"
    arm.on_error()
    assert arm.state == "error"
    held = sim._command                  # holds where the arm is
    assert not np.any(held.dtheta_d) and np.allclose(held.theta_d, sim.true_state[0])


@pytest.mark.parametrize("opts, field", [
    ({"colour": "red"}, "colour"),
    ({"dt": -1.0}, "dt"),
    ({"servo": {"kp_pos": -2.0}}, "servo.kp_pos"),
    ({"wearer": {"kind": "dance"}}, "wearer.kind"),
])
def test_simarm_rejects_bad_options(opts, field):
    with pytest.raises(SrlplanInputError) as exc:
        SimArm(**opts)
    assert exc.value.field == field


def test_simarm_rejects_bad_mount_pose():
    arm = SimArm(mount_pose=[[1.0, 0.0], [0.0, 1.0]])
    with pytest.raises(SrlplanInputError):
        arm.configure(ARM)
