"""File I/O shared by every schema: YAML -> pydantic with located errors, atomic writes.

Every user file (body, task, day plan, plan) is read through
:func:`load_model`, so every bad input gives one :class:`SrlplanInputError`
naming the file, the line where it can be known, the field and what was
expected. Every output file is written through :func:`atomic_write_text`, so a
failure never leaves a half-written file.
"""

from __future__ import annotations

import contextlib
import os
import reprlib
import tempfile
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from srlplan.errors import SrlplanInputError

M = TypeVar("M", bound=BaseModel)

# Bounds on every YAML input (docs/tasks.md, "Limits"). A hostile file is rejected before
# any work proportional to its expanded size: the byte limit bounds parsing, the node,
# depth and alias limits bound what the parsed node graph would expand to (a 700-byte
# alias bomb expands to billions of nodes; the parser itself keeps it as a small graph).
MAX_YAML_BYTES = 8 * 2**20
"""Largest YAML file read [bytes] (8 MiB: ~200k three-number points, ~6 s to parse)."""
MAX_YAML_NODES = 1_000_000
"""Most YAML nodes (scalars, sequences, mappings) of the document with every alias expanded."""
MAX_YAML_DEPTH = 64
"""Deepest nesting of sequences and mappings (with aliases expanded)."""
MAX_YAML_ALIASES = 1000
"""Most alias uses (``*name``) of sequences and mappings in one document."""


class _UniqueKeyLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # libyaml: ~10x faster
    """SafeLoader that rejects duplicate keys instead of keeping the last one."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _line_of(root: yaml.Node | None, loc: tuple[Any, ...]) -> int | None:
    """1-based line of the YAML node at ``loc`` (or of its deepest existing parent)."""
    node, line = root, (root.start_mark.line + 1) if root is not None else None
    for part in loc:
        nxt = None
        if isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                if isinstance(k, yaml.ScalarNode) and k.value == str(part):
                    nxt = v
                    line = k.start_mark.line + 1
                    break
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int) and part < len(node.value):
            nxt = node.value[part]
            line = nxt.start_mark.line + 1
        if nxt is None:
            break
        node = nxt
    return line


def check_bounds(root: yaml.Node, source: str) -> None:
    """Reject a node graph whose expansion exceeds MAX_YAML_NODES / _DEPTH / _ALIASES.

    An alias makes two places share one node, so the graph is a DAG (or, for a
    recursive anchor, has a cycle). One iterative post-order walk over the collection
    nodes sizes every shared node once: expanded size = 1 + the children's sizes, depth =
    1 + the deepest child's, in time linear in the graph, whatever the expansion
    (scalars are counted in their parent's step, never pushed).

    Raises:
        SrlplanInputError: naming the line of the node where a bound is first exceeded.
    """
    scalar = yaml.ScalarNode
    mapping = yaml.MappingNode
    size: dict[int, int] = {}
    depth: dict[int, int] = {}
    on_path: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    refs = 1   # references to collection nodes (the root's is the document)

    def fail(node: yaml.Node, what: str) -> None:
        raise SrlplanInputError(source, "", what, node.start_mark.line + 1)

    def kids_of(node):
        return [n for kv in node.value for n in kv] if node.__class__ is mapping else node.value

    if root.__class__ is scalar:
        return
    while stack:
        node, done = stack.pop()
        key = id(node)
        if done:
            on_path.discard(key)
            n, d = 1, 1
            for k in kids_of(node):
                if k.__class__ is scalar:
                    n += 1
                else:
                    n += size[id(k)]
                    d = max(d, depth[id(k)])
            size[key], depth[key] = n, d + 1
            if n > MAX_YAML_NODES:
                fail(node, f"the document expands to more than {MAX_YAML_NODES:,} YAML nodes "
                     "(aliases counted at every use); srlplan reads documents up to that size")
            if d + 1 > MAX_YAML_DEPTH:
                fail(node, f"nesting deeper than {MAX_YAML_DEPTH} levels (aliases expanded)")
            continue
        if key in size:
            continue
        on_path.add(key)
        stack.append((node, True))
        for k in kids_of(node):
            if k.__class__ is not scalar:
                refs += 1
                kk = id(k)
                if kk in on_path:
                    fail(k, "recursive alias (a node that contains itself)")
                if kk not in size:
                    stack.append((k, False))
    # alias uses of sequences and mappings: references beyond the first to each (an
    # alias of a scalar adds one node per use, which the size bound counts)
    aliases = refs - len(size)
    if aliases > MAX_YAML_ALIASES:
        fail(root, f"{aliases:,} alias uses of sequences or mappings; srlplan reads "
             f"documents with up to {MAX_YAML_ALIASES:,}")


def read_yaml(path: str | Path) -> tuple[Any, yaml.Node | None]:
    """Parse a YAML file once; return (data, node tree for line look-ups).

    The file is bounded before anything is built from it: at most MAX_YAML_BYTES, and
    the composed node graph within MAX_YAML_NODES / MAX_YAML_DEPTH / MAX_YAML_ALIASES
    (:func:`check_bounds`); only then are the Python objects constructed, from the same
    node graph (the text is parsed once).

    Raises:
        SrlplanInputError: missing file, a file over the limits, undecodable bytes or
            malformed YAML.
    """
    path = Path(path)
    try:
        nbytes = path.stat().st_size
    except FileNotFoundError:
        raise SrlplanInputError(str(path), "", "file not found") from None
    except OSError as exc:
        raise SrlplanInputError(str(path), "", f"cannot read: {exc.strerror}") from None
    if path.is_file() and nbytes > MAX_YAML_BYTES:
        raise SrlplanInputError(str(path), "", f"file is {nbytes / 2**20:.1f} MiB; srlplan "
                                f"reads YAML files up to {MAX_YAML_BYTES // 2**20} MiB "
                                "(docs/tasks.md, 'Limits'): subsample a large point set or "
                                "give the region as a mesh file")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SrlplanInputError(str(path), "", "file not found") from None
    except IsADirectoryError:
        raise SrlplanInputError(str(path), "", "expected a file, found a directory") from None
    except UnicodeDecodeError as exc:
        raise SrlplanInputError(str(path), "", f"not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise SrlplanInputError(str(path), "", f"cannot read: {exc.strerror}") from None
    loader = _UniqueKeyLoader(text)
    try:
        root = loader.get_single_node()
        if root is not None:
            check_bounds(root, str(path))
        data = None if root is None else loader.construct_document(root)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        line = mark.line + 1 if mark is not None else None
        problem = " ".join(str(getattr(exc, "problem", None) or exc).split())  # one line
        raise SrlplanInputError(str(path), "", f"malformed YAML: {problem}", line) from None
    finally:
        loader.dispose()
    return data, root


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxtuple, _REPR.maxdict = 2, 4, 4, 4
_REPR.maxstring, _REPR.maxother, _REPR.maxlong = 40, 40, 40


def short_repr(value: Any) -> str:
    """``repr`` of a user's value for an error message, bounded in length and in the
    work it takes (a shared, deeply aliased list is not walked whole)."""
    return _REPR.repr(value)


def validate(model: type[M], data: Any, source: str, root: yaml.Node | None = None,
             context: dict | None = None) -> M:
    """Validate ``data`` against ``model``; the first error becomes an SrlplanInputError."""
    try:
        return model.model_validate(data, context=context)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-")))
        field = ".".join(p if isinstance(p, str) and len(p) <= 40 else
                         (str(p) if not isinstance(p, str) else short_repr(p)) for p in loc)
        msg = err["msg"]
        if err["type"] == "value_error":   # our validators' own words, without pydantic's prefix
            msg = msg.removeprefix("Value error, ")
        elif err["type"] == "extra_forbidden":
            msg = "unknown key (not part of the schema)"
        elif err["type"] == "missing":
            msg = "required field is missing"
        elif "input" in err and err["type"] not in ("value_error", "assertion_error"):
            msg = f"{msg} (got {short_repr(err['input'])})"
        more = len(exc.errors()) - 1
        if more:
            msg += f" (+{more} more error{'s' if more > 1 else ''})"
        raise SrlplanInputError(source, field, msg, _line_of(root, loc)) from None


def load_model(model: type[M], path: str | Path, context: dict | None = None) -> M:
    """Read a YAML file into a pydantic model, with located errors."""
    data, root = read_yaml(path)
    if data is None:
        raise SrlplanInputError(str(path), "", "file is empty; expected a YAML mapping")
    return validate(model, data, str(path), root, context)


def _umask() -> int:
    """The process's umask, read without changing it (Linux: /proc/self/status), else by
    setting and restoring it."""
    with contextlib.suppress(OSError, ValueError), \
            open("/proc/self/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (see :func:`atomic_write_bytes`)."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, fsync, rename),
    so a failure never leaves a half-written file (plans, PNG, GLB, cache files)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; a new file respects the umask
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
