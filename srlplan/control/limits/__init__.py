"""The QP's limits, one unit each (srlplan.control.units.Limit). ``LIMIT_UNITS`` is the
list the QP is assembled from, in this order (boxes intersected in order, the yielding
one last; rows stacked in order); adding a limit is writing a unit and listing it here."""

from srlplan.control.limits.closed_chain import ClosedChainLimit
from srlplan.control.limits.hinge import HingeLimit
from srlplan.control.limits.joint import (
    JointAccelerationLimit,
    JointPositionLimit,
    JointVelocityLimit,
)
from srlplan.control.limits.self_collision import SelfCollisionLimit

LIMIT_UNITS = (JointPositionLimit, JointVelocityLimit, JointAccelerationLimit, HingeLimit,
               SelfCollisionLimit, ClosedChainLimit)

__all__ = ["LIMIT_UNITS", "ClosedChainLimit", "HingeLimit", "JointAccelerationLimit",
           "JointPositionLimit", "JointVelocityLimit", "SelfCollisionLimit"]
