"""``srlplan run``: run a plan's controller in the fixed-rate loop (srlplan.compose wires the
plan to its parts, srlplan.control.runtime runs them;
paper, Fig. S5: interface -> QP control policy -> joint PID, Methods "Quadratic
Programming-based Control Policy").

    srlplan run plan.yaml --hardware sim [--interface NAME] [--duration S]
        [--log run.jsonl | --no-log] [--port PTY] [--hw-opt key=value ...]
        [--interface-opt key=value ...] [--realtime/--no-realtime] [--json]

Prints a summary (ticks, deadline overruns, solve-time median/p99, max task
error, safety events). Every tick is logged, by default to PLAN.run.jsonl
beside the plan (``--log`` elsewhere, ``--no-log`` not at all). A bad plan file or option exits with code 2; a hardware
fault with code 1; Ctrl-C (SIGINT), SIGTERM and SIGHUP stop the loop cleanly, the arm
holding, the log complete: exit 130, 143 and 129 (128 + the signal number).
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from srlplan.cli.files import check_file_kind
from srlplan.cli.main import app
from srlplan.errors import SrlplanInputError


@app.command()
def run(
    plan: Path = typer.Argument(..., help="Plan file written by `srlplan solve --out`."),
    hardware: str = typer.Option("sim", "--hardware", help="Hardware plugin (srlplan.hardware)."),
    interface: str = typer.Option(None, "--interface",
                                  help="Interface plugin (srlplan.interfaces); default: joystick "
                                       "for a manual plan, autonomous for an autonomous one."),
    duration: float = typer.Option(10.0, "--duration", min=0.0,
                                   help="Loop time to run, seconds; 0 = until Ctrl-C."),
    log: Path = typer.Option(None, "--log",
                             help="JSON-lines log of every tick (docs/runtime.md); default: "
                                  "PLAN.run.jsonl beside the plan."),
    no_log: bool = typer.Option(False, "--no-log", help="Do not write a log."),
    port: str = typer.Option(None, "--port", help="Serial port / pty for a serial hardware plugin."),
    hw_opt: list[str] = typer.Option([], "--hw-opt",
                                     help="Hardware option key=value (dotted keys nest, values "
                                          "are YAML), repeatable."),
    observer: str = typer.Option(None, "--observer",
                                 help="Mount orientation source (srlplan.observers): board-imu, "
                                      "udp, static, sim-wearer; default: the plan's "
                                      "controller.observer, else the simulator's wearer on sim."),
    observer_opt: list[str] = typer.Option([], "--observer-opt",
                                           help="Observer option key=value, repeatable."),
    interface_opt: list[str] = typer.Option([], "--interface-opt", "--interface-option",
                                            help="Interface option key=value, repeatable."),
    realtime: bool = typer.Option(True, "--realtime/--no-realtime",
                                  help="Sleep to each deadline (default) or run as fast as "
                                       "possible (simulation only)."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Run a plan on a hardware backend and print a summary.

    Every tick is logged by default to PLAN.run.jsonl beside the plan file (for
    plan.yaml: plan.run.jsonl, about 0.3 MB per second of loop time); --log FILE
    writes it elsewhere, --no-log not at all. The summary's last line says where.
    """
    # lazy: start-up time: every command module is imported at start; this one's loads when run
    from srlplan.compose import hardware_class, parse_options, run_plan
    from srlplan.control.runtime import EXIT_CODES

    check_file_kind(plan, ("plan",), "run")

    if not realtime and hardware != "sim":
        if "simulated" not in hardware_class(hardware).capabilities:
            raise SrlplanInputError("<cli>", "--no-realtime",
                                    f"hardware {hardware!r} is not simulated; it runs in real time")
    if no_log:
        log = None
    elif log is None:
        log = plan.with_name(plan.stem + ".run.jsonl")
    summary = run_plan(plan, hardware=hardware, interface=interface,
                       duration=None if duration == 0 else duration, log=log,
                       hw_options=parse_options(hw_opt, field="--hw-opt"),
                       interface_options=parse_options(interface_opt, field="--interface-opt"),
                       observer=observer,
                       observer_options=parse_options(observer_opt, field="--observer-opt"),
                       realtime=realtime, port=port)
    if as_json:
        typer.echo(json.dumps(summary.as_dict(), indent=2))
    else:
        typer.echo(summary.format())
    if summary.stopped_by == "plugin":        # one line naming the plugin and the method
        typer.echo(f"error: {summary.error}", err=True)
    if summary.stopped_by in EXIT_CODES:
        raise typer.Exit(EXIT_CODES[summary.stopped_by])
