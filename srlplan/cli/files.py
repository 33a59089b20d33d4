"""Which kind of srlplan file a YAML file is, and what to do with it.

A user who gives a task file to ``srlplan run`` (or a body file to ``srlplan solve``)
should hear which kind of file it is and the command that takes it, not a schema
error about a missing field. The kind is read from the top-level keys that only
that kind has (the schemas: ``srlplan schema task|plan|day``, docs/bodies.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from srlplan.errors import SrlplanInputError

KINDS = ("task", "day", "plan", "day plan", "body")

_WHAT_TO_DO = {
    "task": "this is a task file; make a plan with `srlplan solve {f} --out plan.yaml`",
    "day": "this is a day file (a list of task files); plan the day with "
           "`srlplan solve {f} --out day-plan.yaml`",
    "plan": "this is a plan file (written by `srlplan solve --out`); run it with "
            "`srlplan run {f} --hardware sim`",
    "day plan": "this is a day plan file (one plan per task of the day); to run one task, "
                "make its plan with `srlplan solve TASK.yaml --out plan.yaml`",
    "body": "this is a body file; analyse it with `srlplan analyze --body {f}` or name it "
            "in a task file (`body:` followed by its path relative to the task file)",
}


def file_kind(data: Any) -> str | None:
    """The kind of a parsed srlplan YAML file, from the keys only it has; None if unknown.

    plan: ``chosen`` + ``controller``; day plan: ``day`` + ``plans``; task: ``regions``
    (a plan has regions too, so plans are told first); day: ``tasks``; body:
    ``dimensions`` or ``joint_limits_deg``.
    """
    if not isinstance(data, dict):
        return None
    keys = {k for k in data if isinstance(k, str)}
    if {"chosen", "controller"} <= keys:
        return "plan"
    if {"day", "plans"} <= keys:
        return "day plan"
    if "regions" in keys:
        return "task"
    if "tasks" in keys:
        return "day"
    if keys & {"dimensions", "joint_limits_deg"}:
        return "body"
    return None


def what_to_do(kind: str, path: str | Path) -> str:
    """One sentence: which kind of file ``path`` is and the command that takes it."""
    return _WHAT_TO_DO[kind].format(f=path)


def expect_kind(path: str | Path, data: Any, expected: tuple[str, ...], command: str) -> None:
    """Raise a located error when ``data`` is recognisably another kind of srlplan file.

    An unrecognised file passes: its own schema then names the wrong field.
    """
    kind = file_kind(data)
    if kind is None or kind in expected:
        return
    wanted = " or ".join(f"a {k} file" for k in expected)
    raise SrlplanInputError(str(path), "", f"`srlplan {command}` expects {wanted}, but "
                            + what_to_do(kind, path))


def check_file_kind(path: str | Path, expected: tuple[str, ...], command: str) -> None:
    """Read ``path`` (YAML) and :func:`expect_kind` it; read errors are located errors."""
    # lazy: start-up time: every command module is imported at start; this one's loads when run
    from srlplan.io import read_yaml

    data, _ = read_yaml(path)
    expect_kind(path, data, expected, command)
