"""Resolve a body reference (YAML path or plugin name) to a :class:`BodySpec`; the
``srlplan.bodies`` plugin kind's check."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from srlplan import plugins
from srlplan.body.schema import BodySpec
from srlplan.io import load_model


def load_body_file(path: str | Path) -> BodySpec:
    """Read and validate a body YAML file (errors name file:line:[field])."""
    return load_model(BodySpec, path)


def _looks_like_path(ref: str) -> bool:
    return ref.endswith((".yaml", ".yml")) or "/" in ref or "\\" in ref


def check_body_plugin(obj: Any) -> str | None:
    """Why ``obj`` is not a body plugin: a callable ``(**params) -> BodySpec`` whose
    parameters all have defaults (the result is checked when called, :func:`make_body`)."""
    return plugins.check_callable_no_required(obj, "a callable (**params) -> BodySpec")


def make_body(name: str, params: dict[str, Any] | None = None, *, source: str = "<cli>",
              field: str = "body") -> BodySpec:
    """Call the body plugin ``name`` with ``params`` and check it returns a ``BodySpec``.

    Raises:
        SrlplanInputError: unknown or broken plugin, parameters the plugin rejects
            (its own SrlplanInputError passes through; a TypeError/ValueError becomes
            one), or a result that is not a BodySpec.
    """
    factory = plugins.load("bodies", name, check_body_plugin, source=source, field=field)
    body = plugins.call_factory("bodies", name, factory, params or {}, BodySpec,
                                "rejected its parameters", source, field)
    # validated again: a body made with model_construct (or changed after) skips the checks
    return plugins.call_factory("bodies", name, BodySpec.model_validate,
                                {"obj": body.model_dump()}, BodySpec,
                                "returned a BodySpec that fails its checks", source, field)


def load_body(ref: str | Path = "average", *, source: str = "<cli>", field: str = "body") -> BodySpec:
    """A body from a YAML path or a registered ``srlplan.bodies`` plugin name.

    ``ref`` is a path when it is a ``Path``, names an existing file, contains a
    path separator or ends in .yaml/.yml; otherwise it is a plugin name
    (built-ins: average, female-05, male-95). A plugin is a callable returning
    a BodySpec.

    Raises:
        SrlplanInputError: missing or invalid file; unknown plugin name (the
            message lists the known names); a plugin that returns no BodySpec.
    """
    if isinstance(ref, Path) or Path(ref).is_file() or _looks_like_path(str(ref)):
        return load_body_file(ref)
    # "name" or "name:key=value,..." (parameters for the plugin, e.g. parametric:stature_m=1.62)
    name, params = plugins.parse_plugin_ref(str(ref), source=source, field=field)
    return make_body(name, params, source=source, field=field)
