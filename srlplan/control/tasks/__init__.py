"""The QP's tasks, one unit each (srlplan.control.units.Task). ``TASK_UNITS`` is the list
the QP is assembled from, in this order (the order of the objective's sum and of
``StepInfo.task_errors``); adding a task is writing a unit and listing it here."""

from srlplan.control.tasks.damping import DampingTask
from srlplan.control.tasks.end_effector import OrientationTask, PositionTask
from srlplan.control.tasks.joint import JointTask
from srlplan.control.tasks.keep_orientation import KeepOrientationTask
from srlplan.control.tasks.posture import PostureTask
from srlplan.control.tasks.trajectory import TrajectoryTask

TASK_UNITS = (PostureTask, PositionTask, TrajectoryTask, OrientationTask, KeepOrientationTask,
              JointTask, DampingTask)

__all__ = ["TASK_UNITS", "DampingTask", "JointTask", "KeepOrientationTask", "OrientationTask",
           "PositionTask", "PostureTask", "TrajectoryTask"]
