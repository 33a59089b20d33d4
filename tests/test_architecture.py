"""The import rule of docs/architecture.md ("Layers"), checked on the source with ``ast``.

The layer table is read from the doc itself (its single source): each row's modules (the
names in backticks, matched to srlplan's modules by longest dotted prefix) and which
layers they may import. Every import of an srlplan module counts, at module level and
inside functions alike (a function-level import hides a cycle, it does not remove it);
only ``if TYPE_CHECKING:`` blocks are left out, they never run.

* no cycle among srlplan's modules;
* no import of a layer a module may not import, except sideways inside one package;
* every srlplan module belongs to a layer of the table;
* every import inside a function says why on a ``# lazy: <reason>`` line (an optional
  dependency or start-up time), on the import, on the comment or import lines directly
  above it, or on its function's ``def`` line.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass
from pathlib import Path

import networkx as nx
import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "srlplan"
DOC = ROOT / "docs" / "architecture.md"
ROOTS = {"srlplan", "srlplan.__main__"}   # the package itself and `python -m srlplan`: no layer
LAZY = re.compile(r"#\s*lazy:\s*\S")


@dataclass(frozen=True)
class Layer:
    number: int
    prefixes: tuple[str, ...]
    may_import: frozenset[int]


@dataclass(frozen=True)
class Edge:
    src: str
    dst: str
    line: int
    in_function: bool
    lazy_reason: bool

    def where(self) -> str:
        return f"{module_path(self.src)}:{self.line}"


def parse_layers(text: str) -> list[Layer]:
    """The rows of the table under the "## Layers" heading."""
    section = text.split("## Layers", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if re.match(r"\|\s*\d+\s*\|", line)]
    numbers = [int(r.split("|")[1]) for r in rows]
    layers = []
    for row in rows:
        _, number, modules, may, *_ = (c.strip() for c in row.split("|"))
        may_set: set[int] = set()
        if "everything" in may:
            may_set = set(numbers)
        elif "nothing" not in may:
            for lo, hi in re.findall(r"(\d+)\s*-\s*(\d+)", may):
                may_set |= set(range(int(lo), int(hi) + 1))
            if not may_set:
                may_set = {int(x) for x in re.findall(r"layer (\d+)", may)}
        layers.append(Layer(int(number), tuple(re.findall(r"`([a-z_.]+)`", modules)),
                            frozenset(may_set)))
    return layers


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def module_path(name: str) -> str:
    p = ROOT / Path(*name.split("."))
    return str((p / "__init__.py" if p.is_dir() else p.with_suffix(".py")).relative_to(ROOT))


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or \
        (isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _resolve(src: str, is_pkg: bool, node: ast.ImportFrom | ast.Import,
             known: set[str]) -> list[str]:
    """srlplan modules an import statement loads (``from a import b`` -> a.b when it is a module)."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        base = node.module or ""
        if node.level:
            pkg = src.split(".") if is_pkg else src.split(".")[:-1]
            pkg = pkg[: len(pkg) - (node.level - 1)]
            base = ".".join(pkg + ([base] if base else []))
        names = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
    out = []
    for n in names:
        while n and n not in known:      # `import srlplan.x.y` of a name inside a module
            n = n.rpartition(".")[0]
        if n.startswith("srlplan") and n in known:
            out.append(n)
    return out


def edges() -> list[Edge]:
    mods = modules()
    known = set(mods)
    out: list[Edge] = []
    for name, path in mods.items():
        src = path.read_text(encoding="utf-8")
        lines = src.splitlines()
        tree = ast.parse(src, filename=str(path))
        is_pkg = path.name == "__init__.py"

        def visit(node: ast.AST, func: ast.AST | None) -> None:
            prev_end = 0            # last line of the previous statement that is no import
            for child in ast.iter_child_nodes(node):
                if isinstance(child, ast.If) and _type_checking(child):
                    for sub in child.orelse:
                        visit(sub, func)
                    prev_end = child.end_lineno
                    continue
                if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    visit(child, child)
                    prev_end = child.end_lineno
                    continue
                if isinstance(child, (ast.Import, ast.ImportFrom)):
                    lazy = func is not None and _has_reason(lines, prev_end, child, func)
                    found = _resolve(name, is_pkg, child, known)
                    for dst in found:
                        if dst != name:
                            out.append(Edge(name, dst, child.lineno, func is not None, lazy))
                    if func is not None and not found:
                        out.append(Edge(name, "", child.lineno, True, lazy))  # third-party
                    continue
                if isinstance(child, ast.stmt):
                    prev_end = child.end_lineno or child.lineno
                visit(child, func)

        visit(tree, None)
    return out


def _has_reason(lines: list[str], prev_end: int, node: ast.stmt, func: ast.AST) -> bool:
    """``# lazy: <reason>`` on the import, on the lines between it and the previous
    statement that is not an import (its comment, the imports of its group), or on the
    enclosing ``def`` line."""
    block = lines[max(prev_end, func.lineno):node.end_lineno]
    return any(LAZY.search(line) for line in block) or bool(LAZY.search(lines[func.lineno - 1]))


def layer_of(name: str, layers: list[Layer]) -> Layer | None:
    rel = name.removeprefix("srlplan.")
    best: tuple[int, Layer] | None = None
    for layer in layers:
        for p in layer.prefixes:
            if rel == p or rel.startswith(p + "."):
                if best is None or len(p) > best[0]:
                    best = (len(p), layer)
    return best[1] if best else None


def _package(name: str) -> str:
    """The package a module is in: ``srlplan.planner.solver`` -> planner; the top-level
    modules (``srlplan.io``, ``srlplan.cache``, ...) are in srlplan itself."""
    parts = name.split(".")
    return parts[1] if len(parts) > 2 or name in PACKAGES else ""


PACKAGES = {m for m, p in modules().items() if p.name == "__init__.py"}
LAYERS = parse_layers(DOC.read_text(encoding="utf-8"))
EDGES = edges()


def test_the_layer_table_is_read_from_the_doc():
    assert [la.number for la in LAYERS] == list(range(len(LAYERS))) and len(LAYERS) >= 10
    by = {la.number: la for la in LAYERS}
    top = len(LAYERS) - 1
    assert by[0].may_import == frozenset() and by[top].may_import == frozenset(range(top + 1))
    assert layer_of("srlplan.cli.main", LAYERS).number == top
    assert by[7].may_import == frozenset(range(6))          # the planner: never a backend
    assert layer_of("srlplan.control.config", LAYERS).number == 4
    assert layer_of("srlplan.control.qp", LAYERS).number == 5
    assert layer_of("srlplan.backends.base", LAYERS).number == 4
    assert layer_of("srlplan.backends.hardware.sim", LAYERS).number == 6


def test_the_import_graph_is_read():
    """Guards against a parser that finds nothing (which would pass everything below)."""
    pairs = {(e.src, e.dst) for e in EDGES}
    assert ("srlplan.workspace.volumetric", "srlplan.workspace.sets") in pairs
    assert ("srlplan.planner.solver", "srlplan.planner.evaluate") in pairs
    assert len(pairs) > 150


def test_every_module_has_a_layer():
    missing = sorted(m for m in modules() if m not in ROOTS and layer_of(m, LAYERS) is None
                     and any(e.src == m and e.dst for e in EDGES))
    assert not missing, ("modules with srlplan imports but no layer in docs/architecture.md: "
                         + ", ".join(missing))


def test_no_import_cycle():
    g = nx.DiGraph((e.src, e.dst) for e in EDGES if e.dst)
    sccs = [sorted(c) for c in nx.strongly_connected_components(g) if len(c) > 1]
    report = []
    for comp in sorted(sccs):
        cycle = nx.find_cycle(g.subgraph(comp))
        steps = []
        for a, b in cycle:
            e = next(x for x in EDGES if x.src == a and x.dst == b)
            steps.append(f"{a} -> {b} ({e.where()}{', in a function' if e.in_function else ''})")
        report.append(f"cycle among {len(comp)} modules {', '.join(comp)}:\n    "
                      + "\n    ".join(steps))
    assert not report, "import cycles:\n  " + "\n  ".join(report)


def test_no_import_from_a_layer_it_may_not_import():
    bad = set()
    for e in EDGES:
        if not e.dst or e.src in ROOTS:
            continue
        a, b = layer_of(e.src, LAYERS), layer_of(e.dst, LAYERS)
        if a is None or b is None:
            continue
        if b.number in a.may_import or (a.number == b.number and _package(e.src) == _package(e.dst)):
            continue
        bad.add(f"{e.where()}: {e.src} (layer {a.number}) imports {e.dst} (layer {b.number})")
    assert not bad, "imports against the layer table of docs/architecture.md:\n  " + "\n  ".join(
        sorted(bad))


def test_every_function_level_import_says_why():
    silent = sorted({f"{e.where()}: {e.dst or 'a third-party module'}" for e in EDGES
                     if e.in_function and not e.lazy_reason})
    assert not silent, ("imports inside functions without a '# lazy: <reason>' comment "
                        "(optional dependency or start-up time; else import at the top):\n  "
                        + "\n  ".join(silent))


@pytest.mark.parametrize("snippet, expected", [
    ("import srlplan.io\n", ["srlplan.io"]),
    ("from srlplan.workspace import cache\n", ["srlplan.workspace.cache"]),
    ("from srlplan.workspace import workspace_set\n", ["srlplan.workspace"]),
    ("from . import sets\n", ["srlplan.workspace.sets"]),
    ("import numpy\n", []),
])
def test_resolve(snippet, expected):
    node = ast.parse(snippet).body[0]
    assert _resolve("srlplan.workspace.analysis", False, node, set(modules())) == expected
