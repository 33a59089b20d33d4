"""Plugin discovery, protocol checks and the `srlplan plugins` listing (issue 4 item 1)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from srlplan import plugins
from srlplan.backends.base import check_hardware_plugin, check_interface_plugin
from srlplan.body.load import check_body_plugin
from srlplan.cli.plugins import CHECKS
from srlplan.errors import SrlplanInputError
from srlplan.modules.types import STRONG, ModuleSpec, check_module_plugin, load_module_spec

BROKEN_MODULE = "srlplan_test_broken_plugin"
BAD_PROTOCOL_MODULE = "srlplan_test_bad_protocol"


def _fake_dist(root: Path, name: str, entry_points: str, modules: dict[str, str]) -> None:
    """A minimal installed distribution: <name>-0.3.dist-info with METADATA and entry points."""
    info = root / f"{name.replace('-', '_')}-0.3.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.3\n")
    (info / "entry_points.txt").write_text(textwrap.dedent(entry_points))
    for mod, src in modules.items():
        (root / f"{mod}.py").write_text(textwrap.dedent(src))


@pytest.fixture
def third_party(tmp_path, monkeypatch):
    """Three third-party plugins on sys.path: one raises on import, one is not an
    InterfaceBackend, one is a hardware class missing a method; plus a name clash."""
    _fake_dist(tmp_path, "broken-plugins", f"""
        [srlplan.interfaces]
        exploding = {BROKEN_MODULE}:Interface
        notaclass = {BAD_PROTOCOL_MODULE}:not_a_class
        bracketed = {BAD_PROTOCOL_MODULE}:bracketed
        [srlplan.hardware]
        halfarm = {BAD_PROTOCOL_MODULE}:HalfArm
        [srlplan.modules]
        strong = {BAD_PROTOCOL_MODULE}:FAKE_STRONG
        needsargs = {BAD_PROTOCOL_MODULE}:needs_args
        badspec = {BAD_PROTOCOL_MODULE}:bad_spec
        nospec = {BAD_PROTOCOL_MODULE}:no_spec
        """, {
        BROKEN_MODULE: "raise RuntimeError('plugin exploded at import')\n",
        BAD_PROTOCOL_MODULE: """
            def not_a_class(arm, options):
                return None

            class HalfArm:
                name = "halfarm"
                def configure(self, arm): ...
                def activate(self): ...
                def read(self): ...
                def write(self): ...          # wrong arity: the protocol passes a command
                def deactivate(self): ...
                # on_error missing

            FAKE_STRONG = None

            def __getattr__(name):
                if name == "bracketed":
                    raise RuntimeError("bad.yaml:3: [dimensions.x] [/bold] not markup")
                raise AttributeError(name)

            def needs_args(stall_torque):
                return None

            def no_spec():
                return None

            def bad_spec():
                from srlplan.modules.types import ModuleSpec
                return ModuleSpec(kind="bad", mass=-1.0, motor_stall_torque=1.0, motor_mass=0.01)
            """,
    })
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def _by_name(records, kind, name):
    found = [r for r in records if r.kind == kind and r.name == name]
    assert found, f"{kind}/{name} not discovered"
    return found


def test_builtins_are_entry_points_and_load():
    records = plugins.discover(checks=CHECKS)
    for kind, name in [("modules", "strong"), ("modules", "lightweight"),
                       ("interfaces", "joystick"), ("interfaces", "keyboard"),
                       ("interfaces", "replay")]:
        rec = _by_name(records, kind, name)[0]
        assert rec.package == "srlplan" and rec.version
        assert rec.status == "ok", rec.error
    assert plugins.load("modules", "strong") is STRONG
    assert load_module_spec("lightweight").kind == "lightweight"
    assert "joystick" in plugins.names("interfaces")


def test_listing_does_not_import(third_party):
    recs = plugins.discover(import_all=False)
    assert BROKEN_MODULE not in sys.modules
    assert {r.status for r in recs} <= {"not-loaded", "error"}  # error only for the shadowed name
    assert "exploding" in plugins.names("interfaces")


def test_broken_plugin_is_a_record_not_a_crash(third_party):
    recs = plugins.discover(checks=CHECKS)
    bad = _by_name(recs, "interfaces", "exploding")[0]
    assert bad.status == "error" and bad.package == "broken-plugins" and bad.version == "0.3"
    assert "RuntimeError: plugin exploded at import" in bad.error
    # the others still load
    assert _by_name(recs, "interfaces", "joystick")[0].status == "ok"
    with pytest.raises(SrlplanInputError, match="exploded"):
        plugins.load("interfaces", "exploding")


def test_protocol_misfits_are_errors_with_reasons(third_party):
    recs = plugins.discover(checks=CHECKS)
    notcls = _by_name(recs, "interfaces", "notaclass")[0]
    assert notcls.status == "error" and "expected a class implementing InterfaceBackend" in notcls.error
    half = _by_name(recs, "hardware", "halfarm")[0]
    assert half.status == "error"
    assert "on_error" in half.error and "write cannot be called" in half.error
    needs = _by_name(recs, "modules", "needsargs")[0]
    assert needs.status == "error" and "no required arguments" in needs.error


def test_name_clash_builtin_wins_and_shadow_is_listed(third_party):
    strong = _by_name(plugins.discover(checks=CHECKS), "modules", "strong")
    packages = {r.package: r for r in strong}
    assert set(packages) == {"srlplan", "broken-plugins"}
    # the third-party dist is first on sys.path (prepended), yet the built-in wins
    assert packages["srlplan"].status == "ok" and packages["srlplan"].error is None
    assert packages["broken-plugins"].status == "error"
    assert "already registered by srlplan (built-in names cannot be taken over)" in \
        packages["broken-plugins"].error
    assert load_module_spec("strong") is not None and plugins.load("modules", "strong") is STRONG


def test_name_clash_between_third_parties_is_first_on_sys_path(tmp_path, monkeypatch):
    for i, dist in enumerate(("first-dist", "second-dist")):
        root = tmp_path / dist
        _fake_dist(root, dist, f"""
            [srlplan.modules]
            tiny = srlplan_test_tiny_{i}:TINY
            """, {f"srlplan_test_tiny_{i}": f"""
            from srlplan.modules.types import ModuleSpec
            TINY = ModuleSpec(kind="tiny", mass=0.{i + 1}, motor_stall_torque=0.3, motor_mass=0.01)
            """})
    monkeypatch.syspath_prepend(str(tmp_path / "second-dist"))
    monkeypatch.syspath_prepend(str(tmp_path / "first-dist"))    # first on sys.path
    recs = {r.package: r for r in _by_name(plugins.discover(checks=CHECKS), "modules", "tiny")}
    assert recs["first-dist"].status == "ok"
    assert "already registered by first-dist; this one is never loaded" in recs["second-dist"].error
    assert load_module_spec("tiny").mass == 0.1


def test_cli_shows_the_clash_with_a_builtin(third_party, monkeypatch):
    monkeypatch.setenv("COLUMNS", "400")  # one line per row: the error is not folded
    proc = _run_cli("plugins", "--json", "--kind", "modules", extra_path=third_party)
    rows = [r for r in json.loads(proc.stdout)["plugins"] if r["name"] == "strong"]
    assert {(r["package"], r["status"]) for r in rows} == {("srlplan", "ok"),
                                                           ("broken-plugins", "error")}
    table = _run_cli("plugins", "--kind", "modules", extra_path=third_party)
    assert "already registered by srlplan (built-in names cannot be taken over)" in table.stdout


def test_failing_module_factory_is_an_input_error(third_party):
    with pytest.raises(SrlplanInputError) as info:
        load_module_spec("badspec", source="plan.yaml", field="chosen.modules")
    assert (info.value.file, info.value.field) == ("plan.yaml", "chosen.modules")
    assert "module plugin 'badspec' failed: ValidationError" in info.value.message
    with pytest.raises(SrlplanInputError, match="'nospec' returned NoneType, expected a ModuleSpec"):
        load_module_spec("nospec")


def test_unknown_plugin_lists_known_names():
    with pytest.raises(SrlplanInputError) as info:
        plugins.load("interfaces", "telepathy", source="plan.yaml", field="interface")
    assert info.value.file == "plan.yaml" and info.value.field == "interface"
    assert "joystick" in info.value.message and "keyboard" in info.value.message


def test_check_accepts_the_builtin_classes_and_module_factories():
    from srlplan.backends.interfaces.joystick import JoystickInterface

    assert check_interface_plugin(JoystickInterface) is None
    assert check_hardware_plugin(JoystickInterface) is not None
    assert check_module_plugin(STRONG) is None
    assert check_module_plugin(lambda: ModuleSpec(kind="x", mass=0.1, motor_stall_torque=1,
                                                  motor_mass=0.01)) is None
    assert check_body_plugin(lambda stature=1.7: None) is None
    assert "callable" in check_body_plugin(3.0)
    with pytest.raises(ValueError):
        plugins.group("sensors")


def test_the_registry_is_a_leaf_and_generic_over_kinds():
    """plugins.py imports nothing of srlplan's domain; the kinds are one table."""
    import ast

    tree = ast.parse(Path(plugins.__file__).read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} | \
        {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert {m for m in imported if m and m.startswith("srlplan")} == {"srlplan.errors"}
    assert [plugins.group(k) for k in plugins.KINDS] == [f"srlplan.{k}" for k in plugins.KINDS]


def _run_cli(*args, extra_path: Path | None = None):
    env = dict(os.environ)
    if extra_path is not None:
        env["PYTHONPATH"] = f"{extra_path}{os.pathsep}{env.get('PYTHONPATH', '')}"
    return subprocess.run([sys.executable, "-m", "srlplan", *args], capture_output=True,
                          text=True, env=env, timeout=120)


def test_cli_json_lists_broken_plugin_and_exits_zero(third_party):
    proc = _run_cli("plugins", "--json", extra_path=third_party)
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(proc.stdout)["plugins"]
    assert all(set(r) == {"kind", "name", "package", "version", "status", "error"} for r in rows)
    bad = next(r for r in rows if r["name"] == "exploding")
    assert bad["status"] == "error" and "exploded" in bad["error"]
    assert any(r["name"] == "joystick" and r["status"] == "ok" for r in rows)
    strict = _run_cli("plugins", "--strict", "--kind", "interfaces", extra_path=third_party)
    assert strict.returncode == 1
    assert "exploding" in strict.stdout and "Traceback" not in strict.stderr


def test_cli_table_prints_plugin_errors_verbatim(third_party, monkeypatch):
    """Error text is not rich markup: "[field]" stays, "[/bold]" does not crash the listing."""
    monkeypatch.setenv("COLUMNS", "400")  # one line per row: the error is not folded
    proc = _run_cli("plugins", "--kind", "interfaces", extra_path=third_party)
    assert proc.returncode == 0, proc.stderr
    assert "bracketed" in proc.stdout and "Traceback" not in proc.stderr
    assert "[dimensions.x]" in proc.stdout and "[/bold]" in proc.stdout


def test_cli_rejects_unknown_kind():
    proc = _run_cli("plugins", "--kind", "sensors")
    assert proc.returncode == 2 and "[--kind]" in proc.stderr
