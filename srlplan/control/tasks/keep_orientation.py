"""Keep-orientation task: a tool axis kept on a world axis, the rotation about it left
free (paper, Results "Control Policy Evaluation", Fig. 5: the cup kept level while the
wearer's torso pitches and rolls; the mount pose comes from the hardware or observer).

With z_w = R_w R_b b the tool axis b in the world and u the world axis, error
e = z_w x u, and P = I - z_w z_w^T the projection that frees the rotation about z_w:

    w || P (R_w J_w dtheta - (k e - w_mount)) ||^2

(w_mount: the mount's angular velocity in the world, cancelled). Weight ``weight`` for
``hold``, ``ee_pose`` and ``ee_velocity`` commands, 0 for joint commands. Residual
``keep_orientation`` = angle between z_w and u [rad]. Disabled: no rows, no residual.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from srlplan.control.units import Context, Params, Task, TaskTerm, Tick, cross, least_squares


class KeepOrientationTask(Task):
    name = "keep_orientation"

    def build(self, ctx: Context, params: Params) -> TaskTerm:
        keep = self.config.tasks.keep_orientation
        if not keep.enabled:
            return TaskTerm()
        weight = self._take(params, "weight", 1)
        u = np.asarray(keep.world_axis, float)
        u = u / np.linalg.norm(u)
        b_ax = np.asarray(keep.body_axis, float)
        b_ax = b_ax / np.linalg.norm(b_ax)
        z_w = ctx.R_w @ ctx.R_b @ ca.DM(b_ax)
        e_keep = cross(z_w, ca.DM(u))
        proj = ca.SX.eye(3) - z_w @ z_w.T
        h, g = least_squares(weight, proj @ ctx.R_w @ ctx.J_w,
                             proj @ (keep.stiffness * e_keep - ctx.w_w))
        return TaskTerm(h, g, ca.atan2(ca.norm_2(e_keep), ca.dot(z_w, ca.DM(u))))

    def fill(self, p: np.ndarray, tick: Tick) -> None:
        if "weight" in self.slots:
            on = tick.cmd.kind in ("hold", "ee_pose", "ee_velocity")
            p[self.slots["weight"]] = self.config.tasks.keep_orientation.weight if on else 0.0

    def active(self, p: np.ndarray) -> bool:
        return "weight" in self.slots and bool(p[self.slots["weight"]][0] > 0)
