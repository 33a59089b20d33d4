"""End-effector position and orientation tasks on the tip of the outermost module
(paper, Methods "Quadratic Programming-based Control Policy: Formulation": the second
task; mc_rtc's ``EndEffectorTask`` with ``stiffness``, ``weight`` and ``dimWeight``).

Both are written in the command frame F: the arm base B (``frame: base``) or the world
through the mount (``frame: world``); R_t, t_t map B into F and (w_t, v_t) is the mount's
motion in F, fed forward so that a world-frame target holds while the wearer moves.

Position, tip p_F = R_t p_b + t_t, error e = p_ref - p_F:

    w || sqrt(D) (R_t J_p dtheta - v) ||^2,   v = v_ff + k e - v_t - w_t x (R_t p_b)

Orientation, tip rotation R_F = R_t R_b, error e = vee_antisym(R_ref R_F^T) (sin(angle)
times the axis):

    w || sqrt(D) (R_t J_w dtheta - (w_ff + k e - w_t)) ||^2

Weights and gains per command kind: ``hold`` keeps the pose at the start of the hold
(orientation only without keep-orientation), ``ee_pose`` tracks the command (orientation
only when it gives a rotation), ``ee_velocity`` is pure feed-forward (gain 0), joint
commands switch both off. Residuals ``ee_position`` [m] (masked by D) and
``ee_orientation`` [rad].
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from srlplan.control.units import (
    Context,
    Params,
    TaskTerm,
    Tick,
    WeightedTask,
    cross,
    least_squares,
    vector,
    vee_antisym,
)

_ZERO3 = np.zeros(3)
_EYE9 = np.eye(3).reshape(9)


class PositionTask(WeightedTask):
    name = "ee_position"

    def build(self, ctx: Context, params: Params) -> TaskTerm:
        ee = self.config.tasks.end_effector
        weight, gain = self._weight_gain(params)
        p_ref, v_ff = self._take(params, "p_ref", 3), self._take(params, "v_ff", 3)
        p_t = ctx.R_t @ ctx.p_b + ctx.t_t
        e_pos = p_ref - p_t
        v_need = v_ff + gain * e_pos - ctx.v_t - cross(ctx.w_t, ctx.R_t @ ctx.p_b)
        h, g = least_squares(weight, ctx.R_t @ ctx.J_p, v_need, ee.position_dim_weight)
        return TaskTerm(h, g, ca.norm_2(ca.DM(ee.position_dim_weight) * e_pos))

    def command(self, tick: Tick):
        ee, tr = self.config.tasks.end_effector, self.config.tasks.trajectory
        cmd = tick.cmd
        if cmd.kind == "hold":
            return (ee.position_weight, ee.position_stiffness,
                    {"p_ref": tick.hold_p, "v_ff": _ZERO3})
        if cmd.kind == "ee_pose":
            p_ref = vector(cmd.ee_position, 3, "ee_position")
            if cmd.ee_linear_velocity is None:
                return ee.position_weight, ee.position_stiffness, {"p_ref": p_ref,
                                                                   "v_ff": _ZERO3}
            v_ff = vector(cmd.ee_linear_velocity, 3, "ee_linear_velocity")
            w, k = (0.0, 0.0) if tr.enabled else (ee.position_weight, ee.position_stiffness)
            return w, k, {"p_ref": p_ref, "v_ff": v_ff}
        if cmd.kind == "ee_velocity":
            v_ff = (_ZERO3 if cmd.ee_linear_velocity is None
                    else vector(cmd.ee_linear_velocity, 3, "ee_linear_velocity"))
            return ee.position_weight, 0.0, {"p_ref": _ZERO3, "v_ff": v_ff}
        return 0.0, 0.0, {"p_ref": _ZERO3, "v_ff": _ZERO3}


class OrientationTask(WeightedTask):
    name = "ee_orientation"

    def build(self, ctx: Context, params: Params) -> TaskTerm:
        ee = self.config.tasks.end_effector
        weight, gain = self._weight_gain(params)
        r_ref, w_ff = self._take(params, "r_ref", 9), self._take(params, "w_ff", 3)
        R_ft = ctx.R_t @ ctx.R_b
        e_ori = vee_antisym(r_ref.reshape((3, 3)).T @ R_ft.T)
        h, g = least_squares(weight, ctx.R_t @ ctx.J_w, w_ff + gain * e_ori - ctx.w_t,
                             ee.orientation_dim_weight)
        err = ca.asin(ca.fmin(ca.norm_2(ca.DM(ee.orientation_dim_weight) * e_ori), 1.0))
        return TaskTerm(h, g, err)

    def command(self, tick: Tick):
        ee, keep = self.config.tasks.end_effector, self.config.tasks.keep_orientation
        cmd = tick.cmd
        off = (0.0, 0.0)
        if cmd.kind == "hold":
            w, k = off if keep.enabled else (ee.orientation_weight, ee.orientation_stiffness)
            return w, k, {"r_ref": tick.hold_R.reshape(9), "w_ff": _ZERO3}
        if cmd.kind == "ee_pose" and cmd.ee_rotation is not None:
            R_ref = np.asarray(cmd.ee_rotation, float).reshape(3, 3)
            if not np.all(np.isfinite(R_ref)):
                raise ValueError("ee_rotation is not finite")
            w_ff = (_ZERO3 if cmd.ee_angular_velocity is None
                    else vector(cmd.ee_angular_velocity, 3, "ee_angular_velocity"))
            return (ee.orientation_weight, ee.orientation_stiffness,
                    {"r_ref": R_ref.reshape(9), "w_ff": w_ff})
        if cmd.kind == "ee_velocity" and cmd.ee_angular_velocity is not None:
            w_ff = vector(cmd.ee_angular_velocity, 3, "ee_angular_velocity")
            return ee.orientation_weight, 0.0, {"r_ref": _EYE9, "w_ff": w_ff}
        return 0.0, 0.0, {"r_ref": _EYE9, "w_ff": _ZERO3}
