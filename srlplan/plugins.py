"""Discovery, protocol checks and registry of the four plugin kinds.

One entry-point group per kind; built-ins are registered in srlplan's own
``pyproject.toml`` exactly like third-party plugins (docs/plugins.md):

========================  =====================================================
group                     an entry point loads to (its typed protocol)
========================  =====================================================
``srlplan.bodies``        :class:`BodyPlugin`: a callable ``(**params) -> BodySpec``
``srlplan.modules``       :class:`ModulePlugin`: a ``ModuleSpec`` or a callable
                          ``() -> ModuleSpec``
``srlplan.interfaces``    a class implementing ``InterfaceBackend``
                          (srlplan/backends/base.py)
``srlplan.hardware``      a class implementing ``HardwareBackend``
``srlplan.observers``     a class implementing ``MountObserver``
                          (srlplan/observers/base.py)
========================  =====================================================

Listing never imports a plugin (:func:`names`); :func:`load` imports one
lazily and checks it against its kind's protocol (:func:`check`).
:func:`discover` returns one :class:`PluginRecord` per entry point with its
distribution, version, status and, for a plugin that fails to import or does
not satisfy its protocol, the reason: one broken plugin is a line in a listing,
never a crash of the host (the npe2 / stevedore pattern).

Two distributions registering the same name in one group: the first found on
``sys.path`` wins (it is what :func:`load` returns) and the others are listed
with status ``"error"`` naming the winner.
"""

from __future__ import annotations

import functools
import inspect
import sys
from dataclasses import dataclass, field
from importlib.metadata import EntryPoint, entry_points
from typing import TYPE_CHECKING, Any, Literal, Protocol, Union, runtime_checkable

from srlplan.errors import SrlplanInputError

if TYPE_CHECKING:  # pragma: no cover - typing only
    from srlplan.body import BodySpec
    from srlplan.modules.types import ModuleSpec

PluginKind = Literal["bodies", "modules", "interfaces", "hardware", "observers"]
KINDS: tuple[PluginKind, ...] = ("bodies", "modules", "interfaces", "hardware", "observers")
Status = Literal["ok", "error", "not-loaded"]


@runtime_checkable
class BodyPlugin(Protocol):
    """A body plugin: called with keyword parameters (all optional), returns a BodySpec."""

    def __call__(self, **params: Any) -> BodySpec: ...


class ModuleFactory(Protocol):
    """A module plugin given as a factory: ``() -> ModuleSpec``."""

    def __call__(self) -> ModuleSpec: ...


ModulePlugin = Union["ModuleSpec", ModuleFactory]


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


def _group(kind: str) -> str:
    if kind not in KINDS:
        raise ValueError(f"unknown plugin kind {kind!r}; expected one of {', '.join(KINDS)}")
    return f"srlplan.{kind}"


def _dist_of(ep: EntryPoint) -> tuple[str | None, str | None]:
    dist = getattr(ep, "dist", None)
    if dist is None:
        return None, None
    return dist.metadata["Name"], dist.version


@functools.lru_cache(maxsize=16)
def _scan(group: str, search_path: tuple[str, ...]) -> tuple[EntryPoint, ...]:
    """The installed entry points of ``group`` for one ``sys.path``.

    Scanning every distribution's metadata costs ~20 ms, and a solve resolves
    plugins a few times, so the scan is memoised per ``sys.path`` (a changed path,
    e.g. a test that adds a plugin folder, scans again). A package installed into
    an unchanged path while the process runs is seen by the next process.
    """
    return tuple(entry_points(group=group))


def _all_entry_points(kind: str) -> list[tuple[EntryPoint, str | None]]:
    """Entry points of ``kind`` in sys.path order, each with the winner's package
    when its name is shadowed (else ``None``); exact duplicates (the same
    distribution found twice on sys.path) are dropped."""
    seen: dict[str, tuple[str, str | None]] = {}
    out: list[tuple[EntryPoint, str | None]] = []
    for ep in _scan(_group(kind), tuple(sys.path)):
        package, _ = _dist_of(ep)
        if ep.name in seen:
            value, first_pkg = seen[ep.name]
            if value == ep.value and first_pkg == package:
                continue
            out.append((ep, first_pkg or "<unknown>"))
            continue
        seen[ep.name] = (ep.value, package)
        out.append((ep, None))
    return out


def _entry_points(kind: str) -> dict[str, EntryPoint]:
    return {ep.name: ep for ep, shadowed_by in _all_entry_points(kind) if shadowed_by is None}


def names(kind: str) -> list[str]:
    """Names of the plugins of ``kind``, sorted, without importing any."""
    return sorted(_entry_points(kind))


# --------------------------------------------------------------------------- protocol checks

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


def _check_backend_class(obj: Any, proto: type) -> str | None:
    label = proto.__name__
    if not isinstance(obj, type):
        return f"expected a class implementing {label}, got {type(obj).__name__} {obj!r}"
    problems = []
    if not isinstance(getattr(obj, "name", None), str):
        problems.append("class attribute 'name: str' missing")
    for meth, sig in _protocol_methods(proto).items():
        member = getattr(obj, meth, None)
        if member is None or not callable(member):
            problems.append(f"method {meth}{sig} missing")
        elif not _fits(sig, member):
            problems.append(f"method {meth} cannot be called as {meth}{sig}")
    if problems:
        return f"{obj.__qualname__} does not implement {label}: " + "; ".join(problems)
    return None


def _check_callable_no_required(obj: Any, what: str) -> str | None:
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


def check(kind: str, obj: Any) -> str | None:
    """Why ``obj`` does not satisfy the protocol of ``kind``; ``None`` when it does.

    bodies: a callable whose parameters all have defaults (``(**params) -> BodySpec``;
    the returned type is checked when called, see :func:`make_body`).
    modules: a ``ModuleSpec`` or a callable with no required arguments.
    interfaces / hardware: a class with a ``name: str`` attribute and every method
    of ``InterfaceBackend`` / ``HardwareBackend`` callable with the protocol's arity.
    """
    _group(kind)
    if kind == "bodies":
        return _check_callable_no_required(obj, "a callable (**params) -> BodySpec")
    if kind == "modules":
        from srlplan.modules.types import ModuleSpec

        if isinstance(obj, ModuleSpec):
            return None
        return _check_callable_no_required(obj, "a ModuleSpec or a callable () -> ModuleSpec")
    if kind == "observers":
        from srlplan.observers.base import MountObserver

        return _check_backend_class(obj, MountObserver)
    from srlplan.backends.base import HardwareBackend, InterfaceBackend

    return _check_backend_class(obj, InterfaceBackend if kind == "interfaces" else HardwareBackend)


def _load_checked(kind: str, ep: EntryPoint) -> tuple[Any, str | None]:
    """(object, None) or (None, reason): import errors and protocol misfits alike."""
    try:
        obj = ep.load()
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - a broken plugin is a record
        return None, f"import failed: {type(exc).__name__}: {exc}"
    reason = check(kind, obj)
    return (None, reason) if reason else (obj, None)


def discover(import_all: bool = True, kinds: tuple[str, ...] = KINDS) -> list[PluginRecord]:
    """Every plugin of every kind in ``kinds``, importing and checking each when ``import_all``.

    Never raises for a broken plugin: its record has ``status="error"`` and the reason.
    """
    records = []
    for kind in kinds:
        eps = sorted(_all_entry_points(kind), key=lambda e: e[0].name)
        for ep, shadowed_by in eps:
            package, version = _dist_of(ep)
            status: Status = "not-loaded"
            error, obj = None, None
            if shadowed_by is not None:
                status, error = "error", (f"name {ep.name!r} is already registered by "
                                          f"{shadowed_by}; this one is never loaded")
            elif import_all:
                obj, error = _load_checked(kind, ep)
                status = "error" if error else "ok"
            records.append(PluginRecord(kind, ep.name, package, version, ep.value,
                                        status, error, obj))
    return records


def _singular(kind: str) -> str:
    return {"bodies": "body", "modules": "module", "interfaces": "interface",
            "observers": "observer"}.get(kind, kind)


def load(kind: str, name: str, *, source: str = "<cli>", field: str = "") -> Any:
    """Import, check and return the object registered as ``name`` in ``kind``.

    Raises:
        SrlplanInputError: unknown name (the message lists the known names), or the
            plugin failed to import, or it does not satisfy its kind's protocol.
    """
    eps = _entry_points(kind)
    if name not in eps:
        known = ", ".join(sorted(eps)) or "none installed"
        raise SrlplanInputError(source, field or kind,
                                f"unknown {_singular(kind)} plugin {name!r}; expected one of: {known}")
    obj, reason = _load_checked(kind, eps[name])
    if reason:
        raise SrlplanInputError(source, field or kind, f"{_singular(kind)} plugin {name!r}: {reason}")
    return obj


def load_module_spec(kind: str, *, source: str = "<cli>", field: str = "modules") -> ModuleSpec:
    """Resolve a module kind name to a ``ModuleSpec`` through ``srlplan.modules``.

    Raises:
        SrlplanInputError: unknown or broken plugin, a factory that fails with a
            TypeError/ValueError (e.g. an invalid ``ModuleSpec``), or a result that is
            not a ``ModuleSpec`` (the same rules as :func:`make_body`).
    """
    from srlplan.modules.types import ModuleSpec

    obj = load("modules", kind, source=source, field=field)
    if isinstance(obj, ModuleSpec):
        return obj
    return _call_factory("modules", kind, obj, {}, ModuleSpec, "failed", source, field)


def _call_factory(kind: str, name: str, factory: Any, params: dict[str, Any], expected: type,
                  failed: str, source: str, field: str) -> Any:
    """``factory(**params)``, checked: the plugin's own SrlplanInputError passes through, a
    TypeError/ValueError (pydantic's ValidationError is one) or a result that is not an
    ``expected`` becomes an SrlplanInputError naming the plugin."""
    label = f"{_singular(kind)} plugin {name!r}"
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
    import yaml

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


def make_body(name: str, params: dict[str, Any] | None = None, *, source: str = "<cli>",
              field: str = "body") -> BodySpec:
    """Call the body plugin ``name`` with ``params`` and check it returns a ``BodySpec``.

    Raises:
        SrlplanInputError: unknown or broken plugin, parameters the plugin rejects
            (its own SrlplanInputError passes through; a TypeError/ValueError becomes
            one), or a result that is not a BodySpec.
    """
    from srlplan.body import BodySpec

    factory = load("bodies", name, source=source, field=field)
    return _call_factory("bodies", name, factory, params or {}, BodySpec, "rejected its parameters",
                         source, field)
