"""Reading task and day files: YAML -> validated spec + body, located errors.

The ``body`` field is read first (a structural validation pass names it when it
is not a string), then the task is validated once with the body's placement
names and the installed module kinds in the context, so an unknown placement or
an unknown module type is an error at its own line; then every mesh region's file
is read and checked (:func:`check_mesh_regions`), an error at the region's line.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from srlplan.body import load_body
from srlplan.errors import SrlplanInputError
from srlplan.io import _line_of, read_yaml, validate
from srlplan.planner.regions import check_mesh_file, check_mesh_size
from srlplan.planner.schema import DaySpec, MeshShape, PointsShape, Region, TaskSpec
from srlplan.plugins import names


@dataclass(frozen=True)
class LoadedTask:
    """A validated task with what it refers to."""

    spec: TaskSpec
    source: str
    base_dir: Path
    body: Any  # srlplan.body.schema.BodySpec


def _body_ref(ref: str, base_dir: Path) -> str | Path:
    cand = base_dir / ref
    if ref.endswith((".yaml", ".yml")) or "/" in ref or "\\" in ref or cand.is_file():
        return cand
    return ref


def _line(root, *keys) -> int | None:
    return _line_of(root, tuple(keys))


def _mapping(data: Any, source: str, root) -> dict:
    if data is None:
        raise SrlplanInputError(source, "", "file is empty; expected a YAML mapping")
    if not isinstance(data, dict):
        raise SrlplanInputError(source, "", f"expected a YAML mapping at the top, got "
                                f"{type(data).__name__}", _line(root))
    return data


def is_day_file(data: Any) -> bool:
    """A day file is a mapping with ``tasks`` and no ``regions``."""
    return isinstance(data, dict) and "tasks" in data and "regions" not in data


def is_plan_file(data: Any) -> bool:
    """A plan file (``srlplan solve --out``) has ``chosen`` and neither regions nor tasks."""
    return isinstance(data, dict) and "chosen" in data and "regions" not in data \
        and "tasks" not in data


MAX_POINTS = 100_000
"""Most points in one points region (docs/tasks.md, "Limits"): parsing YAML costs ~30 us
a point, so this bounds a task file to seconds; a larger cloud belongs in a mesh."""


def _check_sizes(spec: TaskSpec, source: str, root) -> None:
    for i, r in enumerate(spec.regions):
        if isinstance(r.shape, PointsShape) and len(r.shape.points_m) > MAX_POINTS:
            raise SrlplanInputError(source, f"regions.{i}.shape.points_m",
                                    f"{len(r.shape.points_m):,} points; a points region holds "
                                    f"up to {MAX_POINTS:,} (docs/tasks.md, 'Limits'): subsample "
                                    "it or give the region as a mesh file",
                                    _line(root, "regions", i, "shape", "points_m"))


def check_mesh_regions(regions: list[Region], base_dir: Path, source: str, root) -> None:
    """Every mesh region's file (relative to ``base_dir``) exists, loads, is a closed surface
    of positive volume and, scaled, at least MIN_MESH_EXTENT_M across (srlplan.planner.regions;
    trimesh is imported only when a mesh is read). The error names the region's field as
    validation would (``regions.<i>.shape.mesh.file`` / ``regions.<i>.shape.mesh``)."""
    for i, r in enumerate(regions):
        if not isinstance(r.shape, MeshShape):
            continue
        where = ("regions", i, "shape", "mesh")
        try:
            check_mesh_file(base_dir / r.shape.file)
        except ValueError as exc:
            raise _located(source, root, (*where, "file"), exc) from None
        try:
            check_mesh_size(r.shape, base_dir)
        except ValueError as exc:
            raise _located(source, root, where, exc) from None


def _located(source: str, root, loc: tuple, exc: ValueError) -> SrlplanInputError:
    return SrlplanInputError(source, ".".join(map(str, loc)), str(exc), _line(root, *loc))


def load_task_data(data: Any, root, source: str, base_dir: Path) -> LoadedTask:
    """Validate parsed YAML ``data`` as a task (see :func:`load_task`)."""
    data = _mapping(data, source, root)
    kinds = names("modules")
    body_ref = data.get("body", "average")
    if not (isinstance(body_ref, str) and body_ref):
        # the structural pass names the bad ``body`` field (a large file is validated once)
        body_ref = validate(TaskSpec, data, source, root, context={"module_kinds": kinds}).body
    ref = _body_ref(body_ref, base_dir)
    if isinstance(ref, Path) and not ref.is_file():
        # the task's field is what is wrong (errors inside a body file name that file)
        found = "is a directory" if ref.is_dir() else "not found"
        raise SrlplanInputError(source, "body", f"body file {ref} {found}; expected a body "
                                "YAML file (relative to the task file) or a body plugin name",
                                _line(root, "body"))
    try:
        body = load_body(ref, source=source, field="body")
    except SrlplanInputError as exc:
        if exc.file == source or exc.file == "<cli>":
            raise SrlplanInputError(source, "body", exc.message, _line(root, "body")) from None
        if exc.file.startswith("<"):   # a plugin's parameters ("<body plugin parametric>")
            param = f", parameter {exc.field}" if exc.field else ""
            raise SrlplanInputError(source, "body", f"{exc.file.strip('<>')}{param}: "
                                    f"{exc.message}", _line(root, "body")) from None
        raise   # an error inside a body file names that file
    spec = validate(TaskSpec, data, source, root,
                    context={"module_kinds": kinds, "placements": list(body.placements)})
    check_mesh_regions(spec.regions, base_dir, source, root)
    _check_sizes(spec, source, root)
    return LoadedTask(spec=spec, source=source, base_dir=base_dir, body=body)


def load_task(path: str | Path) -> LoadedTask:
    """Read a task file; every error is an SrlplanInputError (file:line:[field])."""
    path = Path(path)
    data, root = read_yaml(path)
    return load_task_data(data, root, str(path), path.parent)


def load_day(path: str | Path, parsed: tuple[Any, Any] | None = None
             ) -> tuple[DaySpec, list[LoadedTask]]:
    """Read a day file and every task it names (paths relative to the day file).

    ``parsed``: the day file's (data, root) when the caller has read it already (it is
    parsed once). A listed file that is itself a day file (or a plan file) is an error at
    its line of the day file: day files do not nest.
    """
    path = Path(path)
    data, root = parsed if parsed is not None else read_yaml(path)
    data = _mapping(data, str(path), root)
    day = validate(DaySpec, data, str(path), root)
    tasks = []
    for i, rel in enumerate(day.tasks):
        tpath = path.parent / rel
        where = (str(path), f"tasks.{i}")
        if not tpath.is_file():
            raise SrlplanInputError(*where, f"task file not found: {tpath}",
                                    _line(root, "tasks", i))
        tdata, troot = read_yaml(tpath)
        if is_day_file(tdata):
            raise SrlplanInputError(*where, f"{tpath} is a day file; day files cannot nest "
                                    "(list task files only)", _line(root, "tasks", i))
        if is_plan_file(tdata):
            raise SrlplanInputError(*where, f"{tpath} is a plan file; a day file lists task "
                                    "files", _line(root, "tasks", i))
        tasks.append(load_task_data(tdata, troot, str(tpath), tpath.parent))
    return day, tasks
