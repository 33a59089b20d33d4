"""Console output shared by the commands: a stdout console sized to the terminal, and
tables that fit it (issue 9: readable at 80 columns; ``--json`` stays the complete form).

User strings (task, region, placement names) reach a table only as ``rich.text.Text``
built from :func:`srlplan.errors.printable`, never as markup.
"""

from __future__ import annotations

import os
import sys

FULL_WIDTH = 120
"""Width of the console when stdout is a pipe or a file and $COLUMNS is not set."""


def stdout_console():
    """Console on stdout. Width: $COLUMNS when set, else the terminal's; a pipe or a file
    without $COLUMNS gets FULL_WIDTH (the full tables)."""
    # lazy: start-up time: rich loads only when this command prints a table
    from rich.console import Console

    cols = os.environ.get("COLUMNS", "")
    width = None if cols.isdigit() or sys.stdout.isatty() else FULL_WIDTH
    return Console(width=width, highlight=False)


def fits(console, renderable) -> bool:
    """Whether ``renderable`` prints at its natural width within the console's width."""
    # lazy: start-up time: rich loads only when this command prints a table
    from rich.measure import Measurement

    # measured as if the console were unbounded (a table's measure is clamped to the width)
    unbounded = console.options.update_width(10_000)
    return Measurement.get(console, unbounded, renderable).maximum <= console.width


def fit_table(console, build, columns) -> tuple[object | None, list[str]]:
    """The table ``build(kept columns)`` with as many columns as fit the console's width.

    ``columns``: tuples (header, ..., drop order) with the drop order last: a narrower
    console drops the lowest first, ``None`` never. Returns (the table, or None when even
    the columns never dropped do not fit; the headers dropped)."""
    order = sorted((col[-1], i) for i, col in enumerate(columns) if col[-1] is not None)
    dropped: set[int] = set()
    while True:
        kept = [col for i, col in enumerate(columns) if i not in dropped]
        table = build(kept)
        if fits(console, table):
            return table, [columns[i][0] for i in sorted(dropped)]
        if len(dropped) == len(order):
            return None, [columns[i][0] for i in sorted(dropped)]
        dropped.add(order[len(dropped)][1])
