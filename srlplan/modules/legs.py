"""Leg-level model of the Robogami module: folding-hinge angles and an
independent loop-closure model (paper, Methods "Robogami Third Arm: Design and
Capacity", Fig. S1, S2; supplementary Fig. S5 "joint angle and velocity limits
... prevent damage to the origami-inspired folding legs").

Two things live here.

1. :func:`hinge_angles`: the angles of the folding hinges of every leg, written
   on scalar components with the same ``ops`` namespace as
   :mod:`srlplan.modules.kinematics`, so one definition is vectorised numpy and
   symbolic CasADi (for the QP's hinge constraints). :func:`hinge_limits` gives
   their safe ranges (reasoning in docs/modules.md, "Hinge limits").

2. :func:`solve_module_closure`: a second, independent forward model of one
   module built as a Pinocchio tree at leg level (motor hinge, lower link,
   spherical mid-joint as three revolute joints, upper link, upper hinge; the
   top plate hangs off leg 0) whose two loop closures (legs 1 and 2 onto the
   top plate) are solved numerically by Newton's method with Pinocchio's
   frame Jacobians, continued from the symmetric (equal-angle) state. It does
   not use the Canfield mirror property, so it tests the closed form.

Leg geometry (shared with kinematics.py): leg i (i = 0, 1, 2) is hinged at
b_i = a u_i + h z, u_i = (cos phi_i, sin phi_i, 0), phi_i = 2 pi i / 3, the hinge
axis is t_i = u_i x z (tangent to the plate edge), the lower link points along
cos(theta_i) u_i + sin(theta_i) z and ends at the mid-joint m_i.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from srlplan.modules.kinematics import (
    _PHI,
    CasadiOps,
    NumpyOps,
    module_mid_joints,
    module_transform,
)
from srlplan.modules.types import ModuleSpec

# ---------------------------------------------------------------------------
# 1. Folding-hinge angles (closed form)
# ---------------------------------------------------------------------------


def _atan2(ops: Any):
    """atan2 for the ops namespace (kinematics.py's ops only carry sin/cos/sqrt)."""
    if isinstance(ops, CasadiOps):
        # lazy: start-up time: casadi (~0.3 s) only for the symbolic path, never for numpy
        import casadi as ca

        return ca.atan2
    return np.arctan2


def _entry(T: Any, r: int, c: int):
    """Entry (r, c) of a numpy (N, 4, 4) stack or of a CasADi 4x4 matrix."""
    if isinstance(T, np.ndarray):
        return T[..., r, c]
    return T[r, c]


class HingeAngles(NamedTuple):
    """Folding-hinge angles of the three legs [rad]; each field is a 3-tuple
    (legs 0, 1, 2) of numpy (N,) arrays or CasADi scalars.

    Attributes:
        mid: fold angle psi_i of the mid-joint, the interior angle between the
            lower and the upper link (0 = the links lie on each other, module
            flat; pi = the leg is straight, overstretched). Equal motor angles
            give psi = 2 theta.
        base: angle between the lower link and the base plate at the motor
            hinge. By construction this is the motor angle theta_i.
        top: angle between the upper link and the top plate at the upper hinge,
            measured like the motor angle (computed from the closed-form top
            pose; the mirror property makes it equal to theta_i, which the
            independent leg model checks).
        twist: signed angle between the lower (base) and upper (top) hinge axes
            of the leg, 2 asin(t_i . n) with n the mid-joint plane normal. It is
            what the spherical mid-joint absorbs out of the fold plane: zero for
            equal motor angles.
    """

    mid: tuple
    base: tuple
    top: tuple
    twist: tuple


def hinge_angles(theta: Sequence[Any], spec: ModuleSpec, ops: Any = NumpyOps) -> HingeAngles:
    """Folding-hinge angles of one module for motor angles ``theta`` (3 items).

    Paper, Methods "Robogami Third Arm": three waterbomb legs, each a lower and
    an upper link joined at a mid-joint. The mid fold angle is
    psi_i = atan2(|l_i x w_i|, l_i . w_i) with l_i = b_i - m_i (to the motor
    hinge) and w_i = b'_i - m_i (to the upper hinge, b'_i = R (a u_i - h z) + p
    from the closed-form T = [R p] of ``module_transform``). The top-hinge angle
    is atan2(-v_z, v . u_i), v = R^T (m_i - b'_i). The twist uses
    n = (R e_z + e_z) / |R e_z + e_z| (the closed form's mid-plane normal, since
    R e_z = 2 n_z n - e_z).

    Args:
        theta: three motor angles [rad]: numpy (N,) arrays with ``NumpyOps`` or
            CasADi scalars with a ``CasadiOps()`` instance.
        spec: module geometry.
        ops: the maths namespace (as in kinematics.py).

    Returns:
        HingeAngles of 3-tuples of (N,) arrays / CasADi scalars.
    """
    atan2 = _atan2(ops)
    a, h = spec.apothem, spec.plate_offset
    T = module_transform(theta, spec, ops)
    R = [[_entry(T, r, c) for c in range(3)] for r in range(3)]
    p = [_entry(T, r, 3) for r in range(3)]
    mids = module_mid_joints(theta, spec, ops)
    inv_len_nz = 1.0 / ops.sqrt(2.0 + 2.0 * R[2][2])  # 1 / |R e_z + e_z|
    mid, top, twist = [], [], []
    for t, phi, m in zip(theta, _PHI, mids):
        c, s = math.cos(phi), math.sin(phi)
        b = (a * c, a * s, h)
        bl = (a * c, a * s, -h)  # upper hinge in the top frame
        bt = [R[r][0] * bl[0] + R[r][1] * bl[1] + R[r][2] * bl[2] + p[r] for r in range(3)]
        lv = [b[k] - m[k] for k in range(3)]
        wv = [bt[k] - m[k] for k in range(3)]
        cx = lv[1] * wv[2] - lv[2] * wv[1]
        cy = lv[2] * wv[0] - lv[0] * wv[2]
        cz = lv[0] * wv[1] - lv[1] * wv[0]
        dot = lv[0] * wv[0] + lv[1] * wv[1] + lv[2] * wv[2]
        mid.append(atan2(ops.sqrt(cx * cx + cy * cy + cz * cz), dot))
        # upper link from the upper hinge, in the top frame
        g = [m[k] - bt[k] for k in range(3)]
        v = [R[0][k] * g[0] + R[1][k] * g[1] + R[2][k] * g[2] for k in range(3)]
        top.append(atan2(-v[2], v[0] * c + v[1] * s))
        # hinge axis t_i = u_i x z = (s, -c, 0); t . n = (t . R e_z) / |R e_z + e_z|
        tn = (s * R[0][2] - c * R[1][2]) * inv_len_nz
        twist.append(2.0 * atan2(tn, ops.sqrt(1.0 - tn * tn)))
    return HingeAngles(mid=tuple(mid), base=tuple(theta), top=tuple(top), twist=tuple(twist))


_MARGIN = math.radians(0.5)
"""Tolerance added to every hinge limit so that in-box commands are admissible
despite rounding (the limits are otherwise exactly attained at box corners)."""


@functools.lru_cache(maxsize=32)
def _box_twist_max(spec: ModuleSpec, n: int = 21) -> float:
    """Largest |twist| over an n^3 grid of the motor box (extremes sit at corners)."""
    g = np.linspace(spec.theta_min, spec.theta_max, n)
    th = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    tw = np.stack(hinge_angles((th[:, 0], th[:, 1], th[:, 2]), spec).twist)
    return float(np.abs(tw).max())


class HingeLimits(NamedTuple):
    """Safe ranges [rad] of the folding-hinge angles (docs/modules.md, "Hinge limits").

    Attributes:
        mid: (lo, hi) of the mid-joint fold angle psi.
        base: (lo, hi) of the motor-hinge angle (the motor range).
        top: (lo, hi) of the upper-hinge angle (the motor range, by mirror symmetry).
        twist: largest allowed |twist|.
    """

    mid: tuple[float, float]
    base: tuple[float, float]
    top: tuple[float, float]
    twist: float


def hinge_limits(spec: ModuleSpec) -> HingeLimits:
    """Safe hinge ranges of a module.

    The motor box [theta_min, theta_max] is the paper's [5, 85] deg (Methods
    Eq. 6). The mid-joint must neither fold flat (psi -> 0: the links lie on each other
    and the folded panels collide) nor stretch straight (psi -> pi: the leg is a
    singular, straight bar, d(height)/d(theta) = 2 L cos(theta) -> 0, and the
    mid-joint can snap to the inverted branch). The range is the one the motor
    box [theta_min, theta_max] produces at equal angles, psi in
    [2 theta_min, 2 theta_max] = [10, 170] deg; unequal motor angles inside the
    box stay inside it (measured over the box, docs/modules.md), so every
    in-box command is admissible and the limit binds only outside the box (a
    spec with a wider motor range, an overshooting linearised step). The top
    hinge mirrors the motor hinge. The twist bound is the largest |twist| inside
    the motor box (41.7 deg for the default geometry, at corners such as
    (5, 85, 5) deg): the paper gives no range for the spherical mid-joint, so
    we admit what the box produces. Every limit carries a 0.5 deg tolerance.
    """
    lo, hi = spec.theta_min, spec.theta_max
    return HingeLimits(
        mid=(2.0 * lo - _MARGIN, 2.0 * hi + _MARGIN),
        base=(lo, hi),
        top=(lo, hi),
        twist=_box_twist_max(spec) + _MARGIN,
    )


def hinge_constraints(theta: Sequence[Any], spec: ModuleSpec, ops: Any = NumpyOps,
                      mid: tuple[float, float] | None = None) -> list:
    """Hinge constraints g(theta) >= 0 of one module (a list of 9 items:
    psi_i - lo, hi - psi_i, twist_max^2 - twist_i^2 for i = 0, 1, 2), for the QP
    (CasADi) and the safety filter (numpy). ``mid`` overrides the fold range
    (lo, hi) [rad] of :func:`hinge_limits` (a controller configuration's tighter
    limits)."""
    ang = hinge_angles(theta, spec, ops)
    lim = hinge_limits(spec)
    lo, hi = lim.mid if mid is None else mid
    out = []
    for psi, tw in zip(ang.mid, ang.twist):
        out += [psi - lo, hi - psi, lim.twist * lim.twist - tw * tw]
    return out


# ---------------------------------------------------------------------------
# 2. Independent leg-level model: Pinocchio tree + numerical loop closure
# ---------------------------------------------------------------------------

LEG_JOINTS = ("motor", "mid_fold", "mid_lateral", "mid_twist", "top_hinge")
"""Joints of each leg, base to top. The spherical mid-joint is three revolute
joints with one origin (as in the authors' ``robogami_description``): the fold
about the hinge direction first, so that the Euler-angle singularity (middle
joint at +-90 deg) sits on the small lateral bend, never on the fold."""


class LegModel(NamedTuple):
    """Pinocchio model of one module at leg level (see :func:`build_leg_model`).

    Attributes:
        model: the ``pinocchio.Model`` (nq = nv = 15, all revolute).
        spec: the module spec it was built from.
        motor_idx: q indices of the three motor hinges (legs 0, 1, 2).
        passive_idx: q indices of the 12 passive joints, leg by leg in
            ``LEG_JOINTS`` order without the motor.
        top_frame: frame id of the top face (hangs off leg 0's upper hinge).
        tip_frames: frame ids of the upper-hinge outputs of legs 1 and 2.
        seat_frames: frame ids of the top plate's hinge seats for legs 1 and 2.
        mid_frames: frame ids of the three mid-joints (after the spherical joint).
    """

    model: Any
    spec: ModuleSpec
    motor_idx: tuple[int, int, int]
    passive_idx: tuple[int, ...]
    top_frame: int
    tip_frames: tuple[int, int]
    seat_frames: tuple[int, int]
    mid_frames: tuple[int, int, int]


def _rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _top_from_hinge(pin: Any, spec: ModuleSpec, phi: float):
    """Placement of the top face in the upper-hinge frame of the leg at ``phi``.

    The upper-hinge joint frame has x along the upper link's outward
    continuation, y along the hinge axis t = u x z and z = x x y; at the
    reference state (upper-hinge angle equal to the motor angle, plates
    parallel) its axes are (-u, t, z), and the top face centre lies a back
    along -u and h up: translation (a, 0, h).
    """
    R_h = _rz(phi + math.pi)  # columns (-u, t, z)
    return pin.SE3(R_h.T, np.array([spec.apothem, 0.0, spec.plate_offset]))


def build_leg_model(spec: ModuleSpec) -> LegModel:
    """Build the leg-level Pinocchio model of one module in code (no URDF).

    Paper Fig. S1 / the authors' ``robogami_description``: the base plate is the
    universe; per leg i a revolute motor hinge at b_i = a u_i + h z (joint
    frame axes (u_i, t_i, -z), rotation about +y lifts the link toward +z), a
    lower link of length L along the joint x axis, the spherical mid-joint
    (RY fold, RZ lateral, RX twist, one origin), an upper link of length L and
    the upper hinge (RY). The top face is a frame on leg 0's upper hinge; the
    top plate's seats for legs 1 and 2 are frames there too, and the loop
    closures demand that leg k's upper-hinge output coincide with seat k.
    """
    # lazy: start-up time: pinocchio (~0.5 s) loads only for the leg-level model
    import pinocchio as pin

    model = pin.Model()
    model.name = f"robogami_{spec.kind}_legs"
    a, L, h = spec.apothem, spec.link, spec.plate_offset
    kinds = {"motor": pin.JointModelRY, "mid_fold": pin.JointModelRY,
             "mid_lateral": pin.JointModelRZ, "mid_twist": pin.JointModelRX,
             "top_hinge": pin.JointModelRY}
    hinge_joint: list[int] = []
    mid_frames: list[int] = []
    for i, phi in enumerate(_PHI):
        u = np.array([math.cos(phi), math.sin(phi), 0.0])
        t = np.cross(u, [0.0, 0.0, 1.0])
        R0 = np.column_stack([u, t, [0.0, 0.0, -1.0]])
        placements = {"motor": pin.SE3(R0, a * u + np.array([0.0, 0.0, h])),
                      "mid_fold": pin.SE3(np.eye(3), np.array([L, 0.0, 0.0])),
                      "mid_lateral": pin.SE3.Identity(),
                      "mid_twist": pin.SE3.Identity(),
                      "top_hinge": pin.SE3(np.eye(3), np.array([L, 0.0, 0.0]))}
        parent = 0
        for name in LEG_JOINTS:
            parent = model.addJoint(parent, kinds[name](), placements[name], f"leg{i}_{name}")
            if name == "mid_twist":
                mid_frames.append(model.addFrame(
                    pin.Frame(f"leg{i}_mid", parent, pin.SE3.Identity(), pin.FrameType.OP_FRAME)))
        hinge_joint.append(parent)
    M0 = _top_from_hinge(pin, spec, _PHI[0])
    top = model.addFrame(pin.Frame("top_face", hinge_joint[0], M0, pin.FrameType.OP_FRAME))
    tips, seats = [], []
    for k in (1, 2):
        tips.append(model.addFrame(pin.Frame(f"leg{k}_tip", hinge_joint[k], pin.SE3.Identity(),
                                             pin.FrameType.OP_FRAME)))
        seat = M0 * _top_from_hinge(pin, spec, _PHI[k]).inverse()
        seats.append(model.addFrame(pin.Frame(f"top_seat{k}", hinge_joint[0], seat,
                                              pin.FrameType.OP_FRAME)))
    nj = len(LEG_JOINTS)
    motor_idx = tuple(model.joints[model.getJointId(f"leg{i}_motor")].idx_q for i in range(3))
    passive_idx = tuple(model.joints[model.getJointId(f"leg{i}_{n}")].idx_q
                        for i in range(3) for n in LEG_JOINTS[1:])
    assert model.nq == 3 * nj and len(passive_idx) == 3 * (nj - 1)
    lo = np.full(model.nq, -math.pi)
    hi = np.full(model.nq, math.pi)
    lo[list(motor_idx)], hi[list(motor_idx)] = spec.theta_min, spec.theta_max
    model.lowerPositionLimit, model.upperPositionLimit = lo, hi
    return LegModel(model, spec, motor_idx, passive_idx, top, tuple(tips), tuple(seats),
                    tuple(mid_frames))


def _reference_configuration(lm: LegModel, theta: float) -> np.ndarray:
    """Joint vector of the symmetric state, all motors at ``theta``.

    With equal motor angles the three legs are identical by the module's
    threefold symmetry and the plates are parallel: each leg folds in its own
    vertical plane (lateral = twist = 0), the fold joint turns the upper link
    by pi - 2 theta and the upper hinge by theta. The closure residual at this
    state is checked by the solver, not assumed.
    """
    q = np.zeros(lm.model.nq)
    names = [lm.model.names[j] for j in range(1, lm.model.njoints)]
    for j, name in enumerate(names):
        idx = lm.model.joints[j + 1].idx_q
        if name.endswith("_motor") or name.endswith("_top_hinge"):
            q[idx] = theta
        elif name.endswith("_mid_fold"):
            q[idx] = math.pi - 2.0 * theta
    return q


def _closure_residual(lm: LegModel, data: Any, q: np.ndarray, with_jacobian: bool):
    """Loop-closure error: log6(seat_k^-1 tip_k) for k = 1, 2 (12,), and its
    Jacobian with respect to q, Jlog6(E) (J_tip - Ad(E^-1) J_seat) in LOCAL."""
    # lazy: start-up time: pinocchio (~0.5 s) loads only for the leg-level model
    import pinocchio as pin

    model = lm.model
    if with_jacobian:
        pin.computeJointJacobians(model, data, q)
    else:
        pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    res = np.empty(12)
    jac = np.empty((12, model.nv)) if with_jacobian else None
    for k, (tip, seat) in enumerate(zip(lm.tip_frames, lm.seat_frames)):
        E = data.oMf[seat].inverse() * data.oMf[tip]
        res[6 * k:6 * k + 6] = pin.log6(E).vector
        if with_jacobian:
            Jt = pin.getFrameJacobian(model, data, tip, pin.LOCAL)
            Js = pin.getFrameJacobian(model, data, seat, pin.LOCAL)
            jac[6 * k:6 * k + 6] = pin.Jlog6(E) @ (Jt - E.inverse().action @ Js)
    return res, jac


class ClosureSolution(NamedTuple):
    """Result of :func:`solve_module_closure` (unpacks as (T_top, passive, residual)).

    Attributes:
        T_top: (4, 4) top face in the module base frame.
        passive: (12,) passive joint values [rad], ordered as ``LegModel.passive_idx``.
        residual: norm of the 12-vector closure error (m and rad mixed, log6).
        q: (15,) full joint vector of the Pinocchio model.
    """

    T_top: np.ndarray
    passive: np.ndarray
    residual: float
    q: np.ndarray


def solve_module_closure(theta3: Sequence[float], spec: ModuleSpec, *,
                         leg_model: LegModel | None = None, q_start: np.ndarray | None = None,
                         max_step: float = math.radians(5.0), tol: float = 1e-12,
                         max_iter: int = 30) -> ClosureSolution:
    """Top-plate pose of one module from the leg-level model, by loop closure.

    Independent of the Canfield mirror property (kinematics.py): the motor
    angles are moved along a straight path in motor space from the start state
    (default: the flat symmetric state, all motors at theta_min) to ``theta3`` in
    steps of at most ``max_step``; at every step Newton's method on the 12
    passive joints drives the two 6-D closure errors (legs 1 and 2 onto the top
    plate) to zero, warm-started from the previous step, so the solution is the
    assembly branch the mechanism reaches continuously from the start.

    Args:
        theta3: the three motor angles [rad].
        spec: module geometry.
        leg_model: a prebuilt :func:`build_leg_model` (built on demand otherwise).
        q_start: a closed configuration to continue from (default: the flat state).
        max_step: largest motor-angle change per continuation step [rad].
        tol: Newton stops when the residual norm falls below this.
        max_iter: Newton iterations per step.

    Raises:
        RuntimeError: Newton failed to converge (a singular or unreachable state).
    """
    # lazy: start-up time: pinocchio (~0.5 s) loads only for the leg-level model
    import pinocchio as pin

    lm = leg_model if leg_model is not None else build_leg_model(spec)
    data = lm.model.createData()
    motors = list(lm.motor_idx)
    passive = list(lm.passive_idx)
    q = (_reference_configuration(lm, spec.theta_min) if q_start is None
         else np.array(q_start, dtype=float))
    target = np.asarray(theta3, dtype=float).reshape(3)
    start = q[motors].copy()
    n_steps = max(1, int(math.ceil(np.abs(target - start).max() / max_step)))
    res = np.zeros(12)
    dtheta = (target - start) / n_steps
    for s in range(1, n_steps + 1):
        # tangent predictor: d(passive) = -J_p^-1 J_m d(theta) keeps the error at first order
        _, jac = _closure_residual(lm, data, q, with_jacobian=True)
        q[passive] -= np.linalg.solve(jac[:, passive], jac[:, motors] @ dtheta)
        q[motors] = start + dtheta * s
        for _ in range(max_iter):
            res, jac = _closure_residual(lm, data, q, with_jacobian=True)
            if np.linalg.norm(res) < tol:
                break
            q[passive] -= np.linalg.solve(jac[:, passive], res)
        else:
            res, _ = _closure_residual(lm, data, q, with_jacobian=False)
            if np.linalg.norm(res) > 1e3 * tol:
                raise RuntimeError(f"leg-model closure did not converge at step {s}/{n_steps} "
                                   f"(theta = {np.degrees(q[motors])} deg, residual "
                                   f"{np.linalg.norm(res):.3e})")
    pin.updateFramePlacements(lm.model, data)
    T = data.oMf[lm.top_frame].homogeneous.copy()
    return ClosureSolution(T, q[passive].copy(), float(np.linalg.norm(res)), q.copy())
