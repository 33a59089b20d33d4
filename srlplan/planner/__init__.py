"""Task specs and the reconfiguration solver (paper Eq. 4 and the autonomy rules).

Public API::

    load_task(path) -> LoadedTask            # srlplan.planner.load
    solve(task) -> Solution                  # .chosen, .candidates, .suggestions
    build_plan(solution) -> Plan; write_plan(plan, path); load_plan(path) -> Plan
    load_day(path); plan_day(day, solutions) -> DayPlan
"""

from srlplan.planner.load import LoadedTask, load_day, load_task
from srlplan.planner.schema import DaySpec, Region, TaskSpec

__all__ = ["LoadedTask", "load_task", "load_day", "TaskSpec", "DaySpec", "Region",
           "solve", "Solution", "Candidate", "build_plan", "write_plan", "load_plan", "Plan",
           "plan_day", "DayPlan"]


def __getattr__(name):  # lazy: keep `import srlplan.planner` light
    if name in ("solve", "Solution"):
        from srlplan.planner import solver

        return getattr(solver, name)
    if name == "Candidate":
        from srlplan.planner import evaluate

        return evaluate.Candidate
    if name in ("build_plan", "write_plan", "load_plan", "Plan"):
        from srlplan.planner import plan

        return getattr(plan, name)
    if name in ("plan_day", "DayPlan"):
        from srlplan.planner import day

        return getattr(day, name)
    raise AttributeError(name)
