"""Module kinds -> module specs: the one place a stack's names become ``ModuleSpec``s.

Paper, Methods "Robogami Third Arm: Design and Capacity": an arm is a serial stack
of modules; srlplan names each by its kind (built-in or a ``srlplan.modules``
plugin, docs/plugins.md). The workspace engine, the planner, the arm model and
the emulator all resolve stacks through :func:`resolve_modules`.
"""

from __future__ import annotations

from collections.abc import Sequence

from srlplan.errors import SrlplanInputError
from srlplan.modules.types import ModuleSpec, load_module_spec


def resolve_modules(modules: Sequence[str | ModuleSpec], *, source: str = "<cli>",
                    field: str = "modules") -> list[ModuleSpec]:
    """Module kinds (built-in or plugin names) or specs, base first -> specs.

    Raises:
        SrlplanInputError: an empty stack, or a kind that is unknown or whose plugin
            is broken (``source`` and ``field`` name where the stack was given).
    """
    if len(modules) == 0:
        raise SrlplanInputError(source, field, "an arm needs at least one module")
    return [m if isinstance(m, ModuleSpec) else load_module_spec(m, source=source, field=field)
            for m in modules]
