"""Joint-space task for ``joint_position`` and ``joint_velocity`` commands (mc_rtc's
posture-like joint task; the replay and keyboard interfaces use it).

    w || dtheta - (dq_ff + k (q_ref - theta)) ||^2

``joint_position``: q_ref and an optional dq_ff, gain ``stiffness``; ``joint_velocity``:
dq_ff only (gain 0); other commands: weight 0. Residual ``joint`` = ||q_ref - theta||.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from srlplan.control.units import Context, Params, TaskTerm, Tick, WeightedTask, least_squares, \
    vector


class JointTask(WeightedTask):
    name = "joint"

    def build(self, ctx: Context, params: Params) -> TaskTerm:
        weight, gain = self._weight_gain(params)
        q_ref, dq_ff = self._take(params, "q_ref", ctx.n3), self._take(params, "dq_ff", ctx.n3)
        e_q = q_ref - ctx.theta
        h, g = least_squares(weight, ca.SX.eye(ctx.n3), dq_ff + gain * e_q)
        return TaskTerm(h, g, ca.norm_2(e_q))

    def command(self, tick: Tick):
        jt = self.config.tasks.joint
        cmd, n3 = tick.cmd, tick.theta.size
        if cmd.kind == "joint_position":
            dq_ff = (np.zeros(n3) if cmd.joint_velocity is None
                     else vector(cmd.joint_velocity, n3, "joint_velocity"))
            return jt.weight, jt.stiffness, {
                "q_ref": vector(cmd.joint_position, n3, "joint_position"), "dq_ff": dq_ff}
        if cmd.kind == "joint_velocity":
            return jt.weight, 0.0, {"q_ref": tick.theta,
                                    "dq_ff": vector(cmd.joint_velocity, n3, "joint_velocity")}
        return 0.0, 0.0, {"q_ref": tick.theta, "dq_ff": np.zeros(n3)}
