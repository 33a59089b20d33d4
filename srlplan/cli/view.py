"""``srlplan view plan.yaml``: the plan's 3-D page (srlplan.view): the wearer, the arm in the
chosen configuration drawn as its modules reaching for the first task region, the
workspace classes C / E_V / E_NV of Eq. 2 with their volumes, and every task region
coloured by its coverage (a collaborative region needs C, a non-collaborative one R).
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from srlplan.cli.files import check_file_kind
from srlplan.cli.main import app
from srlplan.errors import SrlplanInputError


@app.command("view")
def view_command(
    plan: Path = typer.Argument(..., help="Plan file written by `srlplan solve --out`."),
    out: Optional[Path] = typer.Option(None, "--out",
                                       help="Page to write (.html); default: PLAN.view.html "
                                            "beside the plan."),
) -> None:
    """Write a self-contained 3-D page of a plan (no network needed to open it)."""
    # lazy: start-up time: every command module is imported at start; this one's loads when run
    from srlplan.body import load_body
    from srlplan.planner.plan import load_plan
    from srlplan.view.page import write_page
    from srlplan.view.scene import plan_scene
    from srlplan.workspace import workspace_set

    if out is None:
        out = plan.with_name(plan.stem + ".view.html")
    if out.is_dir():
        raise SrlplanInputError("<cli>", "--out", f"{out} is a directory; expected a file path")
    if out.suffix.lower() not in (".html", ".htm"):
        raise SrlplanInputError("<cli>", "--out", f"{out}: expected an .html file")
    check_file_kind(plan, ("plan",), "view")
    p = load_plan(plan)
    body = load_body(p.body, source=str(plan), field="body")
    ws = workspace_set(body, p.chosen.placement, tuple(p.chosen.modules), "volumetric")
    scene = plan_scene(p, body, ws, plan.parent)
    try:
        write_page(out, scene)
    except OSError as exc:
        raise SrlplanInputError("<cli>", "--out", f"cannot write {out}: "
                                f"{exc.strerror or exc}") from None
    cover = ", ".join(f"{r['name']} {100 * r['share']:.1f} % in {r['needs']}"
                      for r in scene["regions"])
    typer.echo(f"3-D view written: {out} ({p.chosen.placement}, n = {p.chosen.n}; {cover})")
