"""Active joint limits on the motors: position, velocity, acceleration (paper, Methods
"Quadratic Programming-based Control Policy: Formulation", the second constraint of each
module; numbers from the module types through
:func:`srlplan.control.config.joint_limit_arrays`, shared with the safety filter).

Each is a box on dtheta; the QP intersects them in this order, the acceleration box last
and yielding (srlplan.control.units.LimitRows).

Position, as a braking-distance bound: a joint moving toward a limit at distance d can
always stop before it at the acceleration limit a (one step at v, then braking:
v dt + v^2 / 2a <= d):

    -brake(theta - lo) <= dtheta <= brake(hi - theta),
    brake(d) = -a dt + sqrt((a dt)^2 + 2 a max(d, 0))

Successive bounds differ by at most a dt, so they never conflict with the acceleration
box (Pink's gain * distance / dt bound does, near a limit). Outside the range (a measured
overshoot) the bound asks to move back in, a fraction ``recovery_gain`` of the way per
step, at up to the motor speed: dtheta >= min(gain (lo - theta) / dt, v_max).

Velocity: -v_max <= dtheta <= v_max (no-load speed times ``velocity_scale``).

Acceleration: dtheta_prev - a dt <= dtheta <= dtheta_prev + a dt. It gives way where it
conflicts with the others (the bounds then collapse onto the point of their window
nearest dtheta_prev), and is left out of the relaxed problem solved when the full one is
infeasible (the position, velocity, hinge and collision limits rank above it).
"""

from __future__ import annotations

import casadi as ca

from srlplan.control.config import joint_limit_arrays
from srlplan.control.units import Context, Limit, LimitRows, Params


class JointPositionLimit(Limit):
    name = "position_limit"

    def build(self, ctx: Context, params: Params) -> LimitRows:
        lo, hi, vmax, amax = joint_limit_arrays(self.config)
        gain = self.config.constraints.joint_limits.recovery_gain
        th, dt = ctx.theta, ctx.dt
        a_dm, lo_dm, hi_dm, v_dm = ca.DM(amax), ca.DM(lo), ca.DM(hi), ca.DM(vmax)

        def brake(dist):
            return -a_dm * dt + ca.sqrt((a_dm * dt) ** 2 + 2 * a_dm * ca.fmax(dist, 0))

        lower = ca.if_else(th < lo_dm, ca.fmin(gain * (lo_dm - th) / dt, v_dm),
                           -brake(th - lo_dm))
        upper = ca.if_else(th > hi_dm, ca.fmax(gain * (hi_dm - th) / dt, -v_dm),
                           brake(hi_dm - th))
        return LimitRows(self.name, lower, upper)


class JointVelocityLimit(Limit):
    name = "velocity_limit"

    def build(self, ctx: Context, params: Params) -> LimitRows:
        _, _, vmax, _ = joint_limit_arrays(self.config)
        return LimitRows(self.name, -ca.DM(vmax), ca.DM(vmax))


class JointAccelerationLimit(Limit):
    name = "acceleration_limit"

    def build(self, ctx: Context, params: Params) -> LimitRows:
        _, _, _, amax = joint_limit_arrays(self.config)
        step = ca.DM(amax) * ctx.dt
        return LimitRows(self.name, ctx.dtheta_prev - step, ctx.dtheta_prev + step,
                         yields=True, fallback=ctx.dtheta_prev)
