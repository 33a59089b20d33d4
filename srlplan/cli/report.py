"""``srlplan report run.jsonl``: a run log (``srlplan run --log``, docs/runtime.md) as one
self-contained HTML page: the summary, task errors, safety events and joint traces over
time (srlplan.view.report)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from srlplan.cli.main import app
from srlplan.errors import SrlplanInputError


@app.command("report")
def report_command(
    log: Path = typer.Argument(..., help="Run log written by `srlplan run` (JSON lines)."),
    out: Optional[Path] = typer.Option(None, "--out",
                                       help="Page to write (.html); default: LOG.report.html "
                                            "beside the log (run.jsonl -> run.report.html)."),
) -> None:
    """Write a self-contained HTML report of a run log."""
    # lazy: start-up time: every command module is imported at start; this one's loads when run
    from srlplan.io import atomic_write_text
    from srlplan.view.report import read_log, run_report

    if out is None:
        stem = log.name[:-len(".jsonl")] if log.name.endswith(".jsonl") else log.stem
        out = log.with_name(stem + ".report.html")
    if out.is_dir():
        raise SrlplanInputError("<cli>", "--out", f"{out} is a directory; expected a file path")
    if out.suffix.lower() not in (".html", ".htm"):
        raise SrlplanInputError("<cli>", "--out", f"{out}: expected an .html file")
    records = read_log(log)
    text = run_report(records, str(log))
    try:
        atomic_write_text(out, text)
    except OSError as exc:
        raise SrlplanInputError("<cli>", "--out", f"cannot write {out}: "
                                f"{exc.strerror or exc}") from None
    ticks = sum(r["type"] == "tick" for r in records)
    typer.echo(f"report written: {out} ({ticks} ticks)")
