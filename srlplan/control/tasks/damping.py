"""Damping (regularisation) task: lambda ||dtheta||^2 (Pink's ``DampingTask``), which keeps
the Hessian positive definite when the other tasks leave directions free
(``tasks.regularisation``). No residual."""

from __future__ import annotations

import casadi as ca

from srlplan.control.units import Context, Params, Task, TaskTerm


class DampingTask(Task):
    name = "damping"

    def build(self, ctx: Context, params: Params) -> TaskTerm:
        return TaskTerm(self.config.tasks.regularisation * ca.SX.eye(ctx.n3))
