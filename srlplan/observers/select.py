"""Which mount observer a run uses (issue 11): the plan's, the command line's, or the rule.

1. ``--observer NAME`` (with ``--observer-opt k=v``) wins over the plan's
   ``controller.observer``; options given on the command line are merged over the
   plan's when the name is the same.
2. With neither: a simulated backend (``simulated = True``) uses its own wearer,
   ``sim-wearer``. A real backend runs without a mount source only when the plan needs
   no gravity reference; a plan that keeps an orientation, or follows a world-frame
   path, is refused (exit 2) with a one-line message naming the sources. ``static`` is
   never chosen silently on real hardware.
"""

from __future__ import annotations

from typing import Any

from srlplan.errors import SrlplanInputError


def needs_gravity_reference(config: Any) -> str | None:
    """The plan feature that needs the mount's orientation, or None."""
    tasks = config.tasks
    if tasks.keep_orientation.enabled:
        return "it keeps the cup's orientation (tasks.keep_orientation)"
    path = tasks.trajectory.path
    if tasks.trajectory.enabled and path is not None and path.frame == "world":
        return "it follows a world-frame path (tasks.trajectory.path.frame: world)"
    return None


def select_observer(config: Any, hardware_name: str, simulated: bool, *,
                    cli_name: str | None = None, cli_options: dict | None = None,
                    source: str = "<plan>") -> tuple[str, dict] | None:
    """(observer name, options) for this run, or None for no mount source.

    Raises:
        SrlplanInputError: a plan that needs a gravity reference on a real backend with
            no observer given.
    """
    plan_sel = getattr(config, "observer", None)
    if cli_name is not None:
        opts = dict(plan_sel.options) if plan_sel is not None and plan_sel.name == cli_name else {}
        opts.update(cli_options or {})
        return cli_name, opts
    if cli_options:
        if plan_sel is None:
            raise SrlplanInputError("<cli>", "--observer-opt", "given without --observer and "
                                    "the plan names no controller.observer")
        return plan_sel.name, {**plan_sel.options, **cli_options}
    if plan_sel is not None:
        return plan_sel.name, dict(plan_sel.options)
    if simulated:
        return "sim-wearer", {}
    why = needs_gravity_reference(config)
    if why is None:
        return None
    raise SrlplanInputError(
        source, "controller.observer",
        f"hardware {hardware_name!r} has no gravity reference and {why}: give a live mount "
        "source, --observer board-imu (the board's IMU), --observer udp (a tracker), or "
        "--observer static (the plan's pose for a standing, still wearer)")
