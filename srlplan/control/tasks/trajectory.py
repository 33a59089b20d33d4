"""Trajectory tracking task (paper, Methods "Quadratic Programming-based Control Policy:
Formulation": "trajectory tracking tasks"; the fondue-stirring circle).

The end-effector position rows of :class:`~srlplan.control.tasks.end_effector.PositionTask`
with the trajectory's own weight and gain, used for ``ee_pose`` commands that carry a
feed-forward velocity when ``tasks.trajectory.enabled``:

    w_tr || sqrt(D) (R_t J_p dtheta - (v_ref + k_tr (p_ref - p_F) - v_t - w_t x R_t p_b)) ||^2

(the position task is off for those commands). Its residual is the tip's position error,
reported as ``ee_position``.
"""

from __future__ import annotations

import numpy as np

from srlplan.control.tasks.end_effector import PositionTask
from srlplan.control.units import Tick, vector

_ZERO3 = np.zeros(3)


class TrajectoryTask(PositionTask):
    name = "ee_position"

    def command(self, tick: Tick):
        tr = self.config.tasks.trajectory
        cmd = tick.cmd
        if tr.enabled and cmd.kind == "ee_pose" and cmd.ee_linear_velocity is not None:
            return tr.weight, tr.stiffness, {
                "p_ref": vector(cmd.ee_position, 3, "ee_position"),
                "v_ff": vector(cmd.ee_linear_velocity, 3, "ee_linear_velocity")}
        return 0.0, 0.0, {"p_ref": _ZERO3, "v_ff": _ZERO3}
