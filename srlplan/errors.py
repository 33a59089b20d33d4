"""Exceptions of srlplan.

Every error a user can cause by bad input is a :class:`SrlplanInputError` that
names the file, the field (a dotted path) and what was expected; the CLI prints
it on stderr as ``file:line: [field] message`` and exits with code 2.
"""

from __future__ import annotations

MAX_MESSAGE_CHARS = 600
"""Longest message (and field) an error prints; a user's value echoed in it is cut."""


def printable(text: str, limit: int = MAX_MESSAGE_CHARS) -> str:
    """``text`` on one line for a terminal: control characters (newlines, ANSI escapes)
    shown as escapes, and cut to ``limit`` characters with a note of how many were left
    out (a name or value from a hostile file must not flood or drive the terminal)."""
    out = "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                  for c in text[: limit + 1])
    if len(text) > limit or len(out) > limit:
        out = out[:limit] + f"... ({len(text):,} characters)"
    return out


class SrlplanError(Exception):
    """Base class of every srlplan exception."""


class SrlplanInputError(SrlplanError):
    """Bad user input: a file, a field in it, and what was expected.

    Attributes:
        file: path of the offending file (or ``"<cli>"`` for a command-line option).
        field: dotted location of the field, e.g. ``"regions.0.shape.radius"``;
            empty when the whole file is wrong (e.g. malformed YAML).
        message: what was expected.
        line: 1-based line in ``file`` where it can be known, else ``None``.
    """

    def __init__(self, file: str, field: str, message: str, line: int | None = None):
        self.file = str(file)
        self.field = field
        self.message = message
        self.line = line
        super().__init__(self.format())

    def format(self) -> str:
        """``file:line: [field] message`` on one line, each part bounded (:func:`printable`)."""
        file = printable(self.file, 300)
        where = file if self.line is None else f"{file}:{self.line}"
        loc = f" [{printable(self.field, 200)}]" if self.field else ""
        return f"{where}:{loc} {printable(self.message)}"


class HardwareFault(SrlplanError):
    """A hardware backend reported a fault; the arm holds or stops."""


class PluginContractError(SrlplanError):
    """A plugin returned something its protocol does not allow (docs/plugins.md): the
    message names the plugin, the method and what was expected; the run stops safely.
    ``role``: which part broke it (``"hardware"``, ``"interface"``, ...)."""

    def __init__(self, role: str, message: str):
        super().__init__(message)
        self.role = role
