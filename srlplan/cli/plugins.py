"""``srlplan plugins``: every installed plugin with its kind, package, version and status.

Each plugin is imported and checked by its kind's check (:data:`CHECKS`, through
:func:`srlplan.plugins.discover`); a plugin that fails is a row with its error,
never a crash. ``--json`` prints
``{"plugins": [{"kind", "name", "package", "version", "status", "error"}]}``.
"""

from __future__ import annotations

import json
from typing import Optional

import typer

from srlplan.backends.base import check_hardware_plugin, check_interface_plugin
from srlplan.body.load import check_body_plugin
from srlplan.cli.main import app
from srlplan.errors import SrlplanInputError
from srlplan.modules.types import check_module_plugin
from srlplan.observers.base import check_observer_plugin
from srlplan.plugins import KINDS, Check, discover

#: Each kind's check, from the package that owns the kind's types (one line per kind).
CHECKS: dict[str, Check] = {
    "bodies": check_body_plugin,
    "modules": check_module_plugin,
    "interfaces": check_interface_plugin,
    "hardware": check_hardware_plugin,
    "observers": check_observer_plugin,
}


@app.command("plugins")
def plugins_command(
    as_json: bool = typer.Option(False, "--json", help="Print the listing as JSON."),
    kind: Optional[str] = typer.Option(None, "--kind", help=f"Only one kind: {', '.join(KINDS)}."),
    strict: bool = typer.Option(False, "--strict", help="Exit 1 when any plugin is broken."),
) -> None:
    """List built-in and installed plugins (bodies, modules, interfaces, hardware)."""
    if kind is not None and kind not in KINDS:
        raise SrlplanInputError("<cli>", "--kind", f"unknown kind {kind!r}; expected one of: "
                                                   f"{', '.join(KINDS)}")
    records = discover(import_all=True, kinds=(kind,) if kind else tuple(KINDS), checks=CHECKS)
    if as_json:
        typer.echo(json.dumps({"plugins": [r.as_dict() for r in records]}, indent=2))
    else:
        # lazy: start-up time: rich loads only when this command prints a table
        from rich.console import Console
        from rich.markup import escape
        from rich.table import Table

        table = Table(title="srlplan plugins")
        for col in ("kind", "name", "package", "version", "status", "error"):
            table.add_column(col, overflow="fold")
        for r in records:
            status = "[green]ok[/green]" if r.status == "ok" else f"[red]{r.status}[/red]"
            # plugin-supplied text is not markup: "[field]" in an error would vanish, "[/x]" crash
            cells = (escape(c) for c in (r.kind, r.name, r.package or "?", r.version or "?"))
            table.add_row(*cells, status, escape(r.error or ""))
        Console(soft_wrap=False).print(table)
    if strict and any(r.status == "error" for r in records):
        # SystemExit, not typer.Exit: main() runs the app with standalone_mode=False,
        # where click returns an Exit's code instead of raising it
        raise SystemExit(1)
