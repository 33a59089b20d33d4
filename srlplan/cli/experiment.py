"""``srlplan experiment``: the paper's control experiments in simulation, and the cup
experiment on the serial arm (srlplan.experiments).

    srlplan experiment cup-stabilization [--json] [--png FILE] [--log FILE]
        [--hardware sim|robogami-serial] [--port PORT]
    srlplan experiment fondue-stir [--json] [--png FILE] [--log FILE] [--turns N]
"""

from __future__ import annotations

import json
from enum import Enum
from pathlib import Path

import typer

from srlplan.cli.main import app
from srlplan.errors import SrlplanInputError


class ExperimentName(str, Enum):
    cup = "cup-stabilization"
    fondue = "fondue-stir"


def _fmt(stats: dict, unit: str) -> str:
    return f"{stats['mean']:.2f} ± {stats['std']:.2f} {unit}, max {stats['max']:.2f} {unit}"


@app.command()
def experiment(
    name: ExperimentName = typer.Argument(..., help="cup-stabilization or fondue-stir."),
    as_json: bool = typer.Option(False, "--json", help="Print the figures as JSON only."),
    png: Path = typer.Option(None, "--png", help="Write the figure (like Fig. 5B/C) here."),
    log: Path = typer.Option(None, "--log", help="JSON-lines log of the run."),
    body: str = typer.Option("average", "--body", help="Body (plugin name or YAML file)."),
    turns: float = typer.Option(3.0, "--turns", min=0.25, max=50.0,
                                help="fondue-stir: number of turns after the ramp."),
    realtime: bool = typer.Option(False, "--realtime/--no-realtime",
                                  help="Run at wall-clock rate (default: as fast as possible; "
                                       "the serial arm always runs in real time)."),
    hardware: str = typer.Option("sim", "--hardware",
                                 help="cup-stabilization: sim, or robogami-serial (through an "
                                      "emulated board on a pty started here, or --port)."),
    port: str = typer.Option(None, "--port",
                             help="With --hardware robogami-serial: a real board's serial port "
                                  "(no ground truth: measured on its encoders and IMU)."),
) -> None:
    """Run an experiment on the simulated arm and wearer and print its figures."""
    # lazy: start-up time: every command module is imported at start; this one's loads when run
    from srlplan import experiments as ex
    from srlplan.io import atomic_write_bytes

    # Found before the run, not after it: an output that is a directory is bad input.
    for opt, path in (("--png", png), ("--log", log)):
        if path is not None and path.is_dir():
            raise SrlplanInputError("<cli>", opt, f"{path} is a directory; expected a file path")
    if hardware != "sim" and name is not ExperimentName.cup:
        raise SrlplanInputError("<cli>", "--hardware", f"{name.value} runs on sim only")
    if port is not None and hardware == "sim":
        raise SrlplanInputError("<cli>", "--port", "needs --hardware robogami-serial")
    if name is ExperimentName.cup:
        result = ex.cup_stabilization(body=body, realtime=realtime, log=log,
                                      hardware=hardware, port=port)
        if result.run.stopped_by in ("fault", "error"):
            typer.echo(result.run.format(), err=True)
            raise typer.Exit(1)
        if as_json:
            typer.echo(json.dumps({**result.metrics, "paper": result.paper}))
        else:
            p = result.paper
            typer.echo("cup stabilization (chest, n = 2, keep level; simulated wearer pitches "
                       "then rolls +-40 deg)")
            label = "simulation" if hardware == "sim" else "serial arm (emulated board)" \
                if port is None else "serial arm (measured)"
            typer.echo(f"{'':7}{label:>34}   {'paper (hardware)':>30}")
            for axis in ("roll_deg", "pitch_deg"):
                typer.echo(f"{axis[:-4]:7}{_fmt(result.metrics[axis], 'deg'):>34}   "
                           f"{_fmt(p[axis], 'deg'):>30}")
            typer.echo(result.run.format())
        figure = ex.cup_figure
    else:
        result = ex.fondue_stir(body=body, turns=turns, realtime=realtime, log=log)
        if as_json:
            typer.echo(json.dumps({**result.metrics, "paper": result.paper}))
        else:
            m = result.metrics
            typer.echo("fondue stirring (back, n = 2, circle r = "
                       f"{m['radius_mm']['reference']:.0f} mm, "
                       f"{result.setup['circle']['period_s']:.1f} s per turn)")
            typer.echo(f"tracking error: {_fmt(m['tracking_error_mm'], 'mm')}, "
                       f"rms {m['tracking_error_mm']['rms']:.2f} mm")
            typer.echo(f"radius: {m['radius_mm']['mean']:.2f} ± {m['radius_mm']['std']:.2f} mm; "
                       f"out of plane: {_fmt(m['out_of_plane_mm'], 'mm')}")
            typer.echo("paper: no figure given for this scenario")
            typer.echo(result.run.format())
        figure = ex.fondue_figure
    if png is not None:
        data = figure(result)
        try:
            atomic_write_bytes(png, data)
        except OSError as exc:
            raise SrlplanInputError("<cli>", "--png", f"cannot write {png}: "
                                    f"{exc.strerror or exc}") from None
        if not as_json:
            typer.echo(f"figure: {png}")
