"""MountFeed at the observer plugin boundary (srlplan.control.mount): a malformed reading from
a third-party source is a hardware fault (the arm holds), never an internal error."""

import numpy as np
import pytest

from srlplan.backends.base import JointState
from srlplan.control.mount import MountFeed
from srlplan.errors import HardwareFault
from srlplan.observers.base import MountReading


class _Source:
    name = "third-party"
    capabilities = frozenset()

    def __init__(self, reading):
        self.reading = reading

    def configure(self, context, options):
        pass

    def activate(self):
        pass

    def read(self, now):
        return self.reading

    def deactivate(self):
        pass


def _state():
    return JointState(t=0.0, theta=np.zeros(6), dtheta=np.zeros(6))


@pytest.mark.parametrize("quat, omega, t", [
    ((1.0, 0.0, 0.0), None, 0.0),               # wrong shape
    ((np.nan, 0.0, 0.0, 1.0), None, 0.0),       # NaN
    ((2.0, 0.0, 0.0, 0.0), None, 0.0),          # not unit
    ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0), 0.0),    # omega wrong shape
    ((1.0, 0.0, 0.0, 0.0), None, float("inf")), # time not finite
    ("abcd", None, 0.0),                         # not numbers
])
def test_malformed_reading_is_a_fault(quat, omega, t):
    feed = MountFeed(_Source(MountReading(t=t, quat_wxyz=quat, omega=omega, status="ok")),
                     mount_pose=np.eye(4), dt=0.005, source="<test>")
    with pytest.raises(HardwareFault, match="third-party"):
        feed.apply(_state())


def test_well_formed_reading_gives_the_mount():
    feed = MountFeed(_Source(MountReading(t=0.0, quat_wxyz=np.array([1.0, 0, 0, 0]),
                                          omega=None, status="ok")),
                     mount_pose=np.eye(4), dt=0.005, source="<test>")
    out = feed.apply(_state())
    assert np.allclose(np.asarray(out.mount)[:3, :3], np.eye(3))
