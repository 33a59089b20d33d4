"""Discovery and registry of srlplan's plugin kinds (layer 1: knows no domain type).

One entry-point group per kind, ``srlplan.<kind>``; built-ins are registered in
srlplan's own ``pyproject.toml`` exactly like third-party plugins (docs/plugins.md).
This module finds entry points, imports them on request and keeps the record of
every broken one; what a loaded object must be is checked by its kind, beside
the kind's types, and handed in as a :data:`Check`:

==================  ============================================================
kind                its check
==================  ============================================================
``bodies``          :func:`srlplan.body.load.check_body_plugin`
``modules``         :func:`srlplan.modules.types.check_module_plugin`
``interfaces``      :func:`srlplan.backends.base.check_interface_plugin`
``hardware``        :func:`srlplan.backends.base.check_hardware_plugin`
``observers``       :func:`srlplan.observers.base.check_observer_plugin`
==================  ============================================================

Listing never imports a plugin (:func:`names`); :func:`load` imports one
lazily and applies its check. :func:`discover` returns one :class:`PluginRecord`
per entry point with its distribution, version, status and, for a plugin that
fails to import or does not pass its check, the reason: one broken plugin is a
line in a listing, never a crash of the host (the npe2 / stevedore pattern).

Two distributions registering the same name in one group: srlplan's own entry
point wins (a third-party package cannot take over a built-in name), else the
first found on ``sys.path``; the winner is what :func:`load` returns, and the
others are listed with status ``"error"`` naming the winner.
"""

from __future__ import annotations

import functools
import inspect
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import EntryPoint, entry_points
from typing import Any, Literal

import yaml

from srlplan.errors import SrlplanInputError

#: The plugin kinds: entry-point group ``srlplan.<kind>`` -> the singular used in messages.
#: Adding a kind is one line here (and its check, beside its types).
KINDS: dict[str, str] = {
    "bodies": "body",
    "modules": "module",
    "interfaces": "interface",
    "hardware": "hardware",
    "observers": "observer",
}
Status = Literal["ok", "error", "not-loaded"]
#: The distribution whose entry points are the built-ins (they win every name clash).
BUILTIN_DISTRIBUTION = "srlplan"
#: What a kind's check is: the reason an object is not a plugin of that kind, or ``None``.
Check = Callable[[Any], "str | None"]


@dataclass(frozen=True)
class PluginRecord:
    """One discovered plugin: where it comes from and whether it loads.

    ``obj`` is the loaded object when ``status == "ok"`` (not part of equality).
    """

    kind: str
    name: str
    package: str | None
    version: str | None
    value: str
    status: Status
    error: str | None = None
    obj: Any = field(default=None, compare=False, repr=False)

    def as_dict(self) -> dict[str, Any]:
        """The ``srlplan plugins --json`` row."""
        return {"kind": self.kind, "name": self.name, "package": self.package,
                "version": self.version, "status": self.status, "error": self.error}


def group(kind: str) -> str:
    """The entry-point group of ``kind`` (``srlplan.<kind>``).

    Raises:
        ValueError: not one of :data:`KINDS`.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown plugin kind {kind!r}; expected one of {', '.join(KINDS)}")
    return f"srlplan.{kind}"


def _dist_of(ep: EntryPoint) -> tuple[str | None, str | None]:
    dist = getattr(ep, "dist", None)
    if dist is None:
        return None, None
    return dist.metadata["Name"], dist.version


@functools.lru_cache(maxsize=16)
def _scan(group_name: str, search_path: tuple[str, ...]) -> tuple[EntryPoint, ...]:
    """The installed entry points of ``group_name`` for one ``sys.path``.

    Scanning every distribution's metadata costs ~20 ms, and a solve resolves
    plugins a few times, so the scan is memoised per ``sys.path`` (a changed path,
    e.g. a test that adds a plugin folder, scans again). A package installed into
    an unchanged path while the process runs is seen by the next process.
    """
    return tuple(entry_points(group=group_name))


def _all_entry_points(kind: str) -> list[tuple[EntryPoint, str | None]]:
    """Entry points of ``kind`` in sys.path order, each with the winner's package when
    its name is taken by another distribution (else ``None``); exact duplicates (the same
    distribution found twice on sys.path) are dropped.

    The winner of a name: srlplan's own entry point (a built-in cannot be taken over by a
    third-party package), else the first found on ``sys.path``.
    """
    by_name: dict[str, list[EntryPoint]] = {}
    order: list[EntryPoint] = []
    for ep in _scan(group(kind), tuple(sys.path)):
        package, _ = _dist_of(ep)
        same = by_name.setdefault(ep.name, [])
        if any(o.value == ep.value and _dist_of(o)[0] == package for o in same):
            continue
        same.append(ep)
        order.append(ep)
    winners = {}
    for name, eps in by_name.items():
        builtin = [ep for ep in eps if _dist_of(ep)[0] == BUILTIN_DISTRIBUTION]
        winners[name] = builtin[0] if builtin else eps[0]
    out: list[tuple[EntryPoint, str | None]] = []
    for ep in order:
        win = winners[ep.name]
        out.append((ep, None if ep is win else (_dist_of(win)[0] or "<unknown>")))
    return out


def _entry_points(kind: str) -> dict[str, EntryPoint]:
    return {ep.name: ep for ep, shadowed_by in _all_entry_points(kind) if shadowed_by is None}


def names(kind: str) -> list[str]:
    """Names of the plugins of ``kind``, sorted, without importing any."""
    return sorted(_entry_points(kind))


# --------------------------------------------------------------- generic checks (used by the kinds)
def _protocol_methods(proto: type) -> dict[str, inspect.Signature]:
    """Public methods a Protocol class declares, with their signatures."""
    return {n: inspect.signature(v) for n, v in vars(proto).items()
            if not n.startswith("_") and inspect.isfunction(v)}


def _fits(sig_proto: inspect.Signature, member: Any) -> bool:
    """Can ``member`` (an unbound function of the plugin class) be called the way the
    protocol calls it (same number of positional arguments, including self)?"""
    try:
        sig = inspect.signature(member)
    except (TypeError, ValueError):
        return True  # builtins without a signature: cannot tell, trust them
    n = len([p for p in sig_proto.parameters.values()
             if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)])
    try:
        sig.bind(*([None] * n))
    except TypeError:
        return False
    return True


def check_class_implements(obj: Any, proto: type,
                           attributes: Mapping[str, tuple[Callable[[Any], bool], str]]) -> str | None:
    """Why the class ``obj`` does not implement the Protocol ``proto``; ``None`` when it does.

    ``attributes``: class attributes it must declare, name -> (test of the value, the
    declaration to name in the message), e.g. ``{"name": (is_str, "name: str")}``; every
    public method of ``proto`` must be callable with the protocol's positional arguments.
    """
    label = proto.__name__
    if not isinstance(obj, type):
        return f"expected a class implementing {label}, got {type(obj).__name__} {obj!r}"
    problems = []
    for attr, (ok, declaration) in attributes.items():
        if not ok(getattr(obj, attr, None)):
            problems.append(f"class attribute '{declaration}' missing")
    for meth, sig in _protocol_methods(proto).items():
        member = getattr(obj, meth, None)
        if member is None or not callable(member):
            problems.append(f"method {meth}{sig} missing")
        elif not _fits(sig, member):
            problems.append(f"method {meth} cannot be called as {meth}{sig}")
    if problems:
        return f"{obj.__qualname__} does not implement {label}: " + "; ".join(problems)
    return None


def check_callable_no_required(obj: Any, what: str) -> str | None:
    """Why ``obj`` is not a callable with no required arguments (``what`` names it)."""
    if not callable(obj):
        return f"expected {what}, got {type(obj).__name__} {obj!r}"
    try:
        inspect.signature(obj).bind()
    except TypeError:
        return f"{what} must be callable with no required arguments, got signature " \
               f"{inspect.signature(obj)}"
    except ValueError:  # no signature to inspect (some builtins): nothing to check
        return None
    return None


# ----------------------------------------------------------------------------- loading
def _load_checked(ep: EntryPoint, check: Check | None) -> tuple[Any, str | None]:
    """(object, None) or (None, reason): import errors and check failures alike."""
    try:
        obj = ep.load()
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - a broken plugin is a record
        return None, f"import failed: {type(exc).__name__}: {exc}"
    reason = check(obj) if check is not None else None
    return (None, reason) if reason else (obj, None)


def discover(import_all: bool = True, kinds: tuple[str, ...] = tuple(KINDS),
             checks: Mapping[str, Check] | None = None) -> list[PluginRecord]:
    """Every plugin of every kind in ``kinds``, importing each when ``import_all`` and
    applying ``checks[kind]`` (a kind without a check: importing is the check).

    Never raises for a broken plugin: its record has ``status="error"`` and the reason.
    """
    checks = checks or {}
    records = []
    for kind in kinds:
        eps = sorted(_all_entry_points(kind), key=lambda e: e[0].name)
        for ep, shadowed_by in eps:
            package, version = _dist_of(ep)
            status: Status = "not-loaded"
            error, obj = None, None
            if shadowed_by is not None:
                why = " (built-in names cannot be taken over)" \
                    if shadowed_by == BUILTIN_DISTRIBUTION else ""
                status, error = "error", (f"name {ep.name!r} is already registered by "
                                          f"{shadowed_by}{why}; this one is never loaded")
            elif import_all:
                obj, error = _load_checked(ep, checks.get(kind))
                status = "error" if error else "ok"
            records.append(PluginRecord(kind, ep.name, package, version, ep.value,
                                        status, error, obj))
    return records


def load(kind: str, name: str, check: Check | None = None, *, source: str = "<cli>",
         field: str = "") -> Any:
    """Import the object registered as ``name`` in ``kind``, apply ``check``, return it.

    Raises:
        SrlplanInputError: unknown name (the message lists the known names), or the
            plugin failed to import, or it does not pass ``check``.
    """
    eps = _entry_points(kind)
    if name not in eps:
        known = ", ".join(sorted(eps)) or "none installed"
        raise SrlplanInputError(source, field or kind,
                                f"unknown {KINDS[kind]} plugin {name!r}; expected one of: {known}")
    obj, reason = _load_checked(eps[name], check)
    if reason:
        raise SrlplanInputError(source, field or kind, f"{KINDS[kind]} plugin {name!r}: {reason}")
    return obj


def call_factory(kind: str, name: str, factory: Any, params: dict[str, Any], expected: type,
                 failed: str, source: str, field: str) -> Any:
    """``factory(**params)``, checked: the plugin's own SrlplanInputError passes through, a
    TypeError/ValueError (pydantic's ValidationError is one) or a result that is not an
    ``expected`` becomes an SrlplanInputError naming the plugin."""
    label = f"{KINDS[kind]} plugin {name!r}"
    try:
        out = factory(**params)
    except SrlplanInputError:
        raise
    except (TypeError, ValueError) as exc:
        raise SrlplanInputError(source, field, f"{label} {failed}: {type(exc).__name__}: "
                                               f"{exc}") from None
    if not isinstance(out, expected):
        raise SrlplanInputError(source, field, f"{label} returned {type(out).__name__}, "
                                               f"expected a {expected.__name__}")
    return out


def parse_plugin_ref(ref: str, *, source: str = "<cli>", field: str = "body") -> tuple[str, dict[str, Any]]:
    """Split ``"name"`` or ``"name:key=value,key=value"`` into (name, params).

    Values are YAML scalars (``1.62`` -> float, ``true`` -> bool, ``female`` -> str),
    e.g. ``--body parametric:stature_m=1.62,sex=female``.

    Raises:
        SrlplanInputError: empty name, an item without ``=``, an empty or repeated key,
            or a value that is not a scalar.
    """
    name, sep, rest = ref.partition(":")
    name = name.strip()
    if not name:
        raise SrlplanInputError(source, field, f"plugin reference {ref!r} has no name")
    params: dict[str, Any] = {}
    if not sep:
        return name, params
    for item in (i for i in rest.split(",") if i.strip()):
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise SrlplanInputError(source, field, f"expected key=value in {ref!r}, got {item!r}")
        if key in params:
            raise SrlplanInputError(source, field, f"parameter {key!r} given twice in {ref!r}")
        try:
            parsed = yaml.safe_load(value.strip()) if value.strip() else ""
        except yaml.YAMLError:
            parsed = None
        if isinstance(parsed, (dict, list)) or (parsed is None and value.strip() not in ("null", "~")):
            raise SrlplanInputError(source, field, f"parameter {key!r}: expected a number, "
                                                   f"true/false or a word, got {value!r}")
        params[key] = parsed
    return name, params
