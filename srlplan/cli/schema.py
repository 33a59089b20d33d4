"""``srlplan schema task|plan|day``: JSON Schema of a file format on stdout (for editors)."""

from __future__ import annotations

import json

import typer

from srlplan.cli.main import app
from srlplan.errors import SrlplanInputError

_KINDS = ("task", "plan", "day")


@app.command("schema")
def schema_command(
    kind: str = typer.Argument(..., help="task | plan | day"),
) -> None:
    """Print the JSON Schema of a task, plan or day file."""
    if kind == "task":
        # lazy: start-up time: every command module is imported at start; this one's loads when run
        from srlplan.planner.schema import task_json_schema as fn
    elif kind == "day":
        from srlplan.planner.schema import day_json_schema as fn
    elif kind == "plan":
        from srlplan.planner.plan import plan_json_schema as fn
    else:
        raise SrlplanInputError("<cli>", "kind", f"unknown schema {kind!r}; expected one of: "
                                f"{', '.join(_KINDS)}")
    typer.echo(json.dumps(fn(), indent=2))
