"""What a plugin returns is checked at the boundary (issue 11 item 7), through the CLI with
small throw-away plugin distributions on PYTHONPATH: a breach is one line naming the
plugin, the method and what was expected, and the run stops safely (the arm holding,
the log complete), exit 1; module specs and bodies are checked for sense."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from srlplan.backends.base import InterfaceCommand, JointState, interface_command_problem, \
    joint_state_problem
from srlplan.control.config import default_controller_config
from srlplan.errors import SrlplanInputError
from srlplan.modules.arm import ArmModel
from srlplan.modules.types import ModuleSpec, load_module_spec
from srlplan.planner.plan import Plan, PlanChoice, plan_yaml
from srlplan.planner.schema import Region

ROOT = Path(__file__).resolve().parents[1]
CHEST = [[0.0, 0.0, 1.0, 0.19], [0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 1.3], [0.0, 0.0, 0.0, 1.0]]

PLUGINS = '''
import numpy as np
from dataclasses import replace

from srlplan.backends.base import InterfaceCommand, JointState
from srlplan.backends.hardware.sim import SimArm
from srlplan.modules.types import ModuleSpec


class _Base:
    capabilities = frozenset()

    def configure(self, arm, options):
        self.n = arm.n_motors

    def activate(self, state):
        self.k = 0

    def deactivate(self):
        pass


class DictInterface(_Base):
    """Returns a dict where an InterfaceCommand is due (from the third tick)."""
    name = "dictface"

    def read(self, t, state):
        self.k += 1
        return InterfaceCommand(kind="hold") if self.k < 3 else {"kind": "hold"}


class ShortJointInterface(_Base):
    """Streams joint positions one value short."""
    name = "shortjoint"

    def read(self, t, state):
        return InterfaceCommand(kind="joint_position", joint_position=np.asarray(state.theta)[:-1])


class ShortStateArm(SimArm):
    """The sim, whose state loses a motor after 20 reads."""
    name = "shortstate"

    def read(self):
        s = super().read()
        self.reads = getattr(self, "reads", 0) + 1
        return s if self.reads < 20 else replace(s, theta=s.theta[:-1])


def swapped():
    return ModuleSpec(kind="swapped", mass=0.2, motor_stall_torque=1.0, motor_mass=0.05,
                      theta_min_deg=85.0, theta_max_deg=5.0)


BYPASSED = ModuleSpec.model_construct(kind="bypassed", mass=0.2, motor_stall_torque=1.0,
                                      motor_mass=0.05, plate_side=0.065, link=0.059,
                                      plate_offset=0.01, theta_min_deg=85.0, theta_max_deg=5.0,
                                      motor_max_speed=5.0)
'''


@pytest.fixture(scope="module")
def dist(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("contract_dist")
    info = root / "contract_breakers-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: contract-breakers\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(textwrap.dedent("""
        [srlplan.interfaces]
        dictface = srlplan_test_breakers:DictInterface
        shortjoint = srlplan_test_breakers:ShortJointInterface
        [srlplan.hardware]
        shortstate = srlplan_test_breakers:ShortStateArm
        [srlplan.modules]
        swapped = srlplan_test_breakers:swapped
        bypassed = srlplan_test_breakers:BYPASSED
        """))
    (root / "srlplan_test_breakers.py").write_text(PLUGINS)
    return root


@pytest.fixture(scope="module")
def plan(tmp_path_factory) -> Path:
    arm = ArmModel(placement="chest", modules=["strong", "strong"])
    region = Region.model_validate({"name": "front", "kind": "non-collaborative", "frame": "wearer",
                                    "shape": {"type": "sphere", "center_m": [0.45, 0.0, 1.3],
                                              "radius_m": 0.05}})
    p = Plan(srlplan=1, task="contract", body="average",
             chosen=PlanChoice(placement="chest", n=2, modules=arm.modules, autonomy="autonomous",
                               rule="test", mount_pose=CHEST),
             regions=[region], controller=default_controller_config(arm, "autonomous", {}))
    path = tmp_path_factory.mktemp("contract_plan") / "plan.yaml"
    path.write_text(plan_yaml(p))
    return path


def _cli(dist: Path, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = f"{dist}{os.pathsep}{env.get('PYTHONPATH', '')}"
    return subprocess.run([sys.executable, "-m", "srlplan", *args], capture_output=True,
                          text=True, env=env, timeout=300, cwd=ROOT)


def _run(dist, plan, log, *args):
    return _cli(dist, "run", str(plan), "--duration", "1", "--no-realtime", "--json",
                "--log", str(log), *args)


@pytest.mark.parametrize("args, expect", [
    (("--interface", "dictface"),
     "interface plugin 'dictface': read() broke its contract: expected an InterfaceCommand, "
     "got dict"),
    (("--interface", "shortjoint"),
     "interface plugin 'shortjoint': read() broke its contract: joint_position must have "
     "shape (6,), got (5,)"),
])
def test_a_bad_interface_return_stops_the_run_holding(dist, plan, tmp_path, args, expect):
    log = tmp_path / "run.jsonl"
    proc = _run(dist, plan, log, *args)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    errors = [x for x in proc.stderr.splitlines() if x.startswith("error:")]
    assert errors == [f"error: {expect}"] and "Traceback" not in proc.stderr
    summary = json.loads(proc.stdout[proc.stdout.index("{"):])
    assert summary["stopped_by"] == "plugin" and summary["error"] == expect
    assert summary["solver_failures"] == 0        # stopped at once, not 200 silent holds
    recs = [json.loads(x) for x in log.read_text().splitlines()]
    stop = recs[-2]
    assert stop["type"] == "stop" and stop["reason"] == "plugin"
    assert stop["hold"]["dtheta_d"] == [0.0] * 6                 # the arm holds
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_a_bad_hardware_state_stops_the_run_through_its_fault_path(dist, plan, tmp_path):
    log = tmp_path / "run.jsonl"
    proc = _run(dist, plan, log, "--hardware", "shortstate")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    expect = ("hardware plugin 'shortstate': read() broke its contract: theta must have "
              "shape (6,), got (5,)")
    assert [x for x in proc.stderr.splitlines() if x.startswith("error:")] == [f"error: {expect}"]
    summary = json.loads(proc.stdout[proc.stdout.index("{"):])
    assert summary["stopped_by"] == "plugin" and summary["ticks"] == 19   # the 20th read broke it
    assert json.loads(log.read_text().splitlines()[-1])["type"] == "summary"


@pytest.mark.parametrize("kind, expect", [
    ("swapped", "module plugin 'swapped' failed: ValidationError"),
    ("bypassed", "module plugin 'bypassed' returned a ModuleSpec that fails its checks"),
])
def test_module_specs_are_checked_for_sense(dist, kind, expect):
    proc = _cli(dist, "emulate", "--kinds", f"strong,{kind}", "--duration", "0.1")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert expect in proc.stderr and "theta_min_deg (85) must be below theta_max_deg (5)" \
        in proc.stderr
    assert "Traceback" not in proc.stderr and "internal error" not in proc.stderr


def test_module_spec_sense_in_process():
    with pytest.raises(ValueError, match="must be below"):
        ModuleSpec(kind="x", mass=0.2, motor_stall_torque=1.0, motor_mass=0.05,
                   theta_min_deg=60.0, theta_max_deg=30.0)
    with pytest.raises(ValueError):
        ModuleSpec(kind="x", mass=float("inf"), motor_stall_torque=1.0, motor_mass=0.05)
    with pytest.raises(ValueError):
        ModuleSpec(kind="x", mass=0.2, motor_stall_torque=1.0, motor_mass=0.05, theta_max_deg=95)
    assert load_module_spec("strong").theta_min_deg < load_module_spec("strong").theta_max_deg
    with pytest.raises(SrlplanInputError, match="unknown module plugin"):
        load_module_spec("no-such-module")


def test_contract_checks_name_what_was_expected():
    n = 6
    ok = InterfaceCommand(kind="ee_pose", ee_position=np.zeros(3), ee_rotation=np.eye(3))
    assert interface_command_problem(ok, n) is None
    # NaN is bad data (the safety filter holds on it), not a contract breach
    assert interface_command_problem(InterfaceCommand(kind="joint_position",
                                                      joint_position=np.full(n, np.nan)), n) is None
    for cmd, words in [(InterfaceCommand(kind="dance"), "kind must be one of"),
                       (InterfaceCommand(frame="moon"), "frame must be"),
                       (InterfaceCommand(kind="ee_pose"), "needs ee_position"),
                       (InterfaceCommand(kind="ee_pose", ee_position=np.zeros(3),
                                         ee_rotation=np.zeros(4)), "ee_rotation must have shape"),
                       (InterfaceCommand(kind="joint_velocity", joint_velocity="fast"),
                        "joint_velocity must"),
                       (InterfaceCommand(meta=[]), "meta must be a dict")]:
        assert words in interface_command_problem(cmd, n)
    good = JointState(t=0.1, theta=np.zeros(n), dtheta=np.zeros(n))
    assert joint_state_problem(good, n) is None
    assert "t must be a finite" in joint_state_problem(JointState(float("nan"), good.theta,
                                                                  good.dtheta), n)
    assert "mount must have shape" in joint_state_problem(
        JointState(0.0, good.theta, good.dtheta, mount=np.eye(3)), n)
    assert "expected a JointState, got dict" == joint_state_problem({"t": 0}, n)


def test_the_minimal_examples_in_docs_plugins_keep_the_contract():
    """docs/plugins.md's minimal hardware and interface, run through the real loop."""
    import re

    from srlplan.backends.base import check_hardware_plugin, check_interface_plugin
    from srlplan.control.qp import QPController
    from srlplan.control.runtime import Runtime
    from srlplan.control.safety import SafetyFilter

    text = (ROOT / "docs" / "plugins.md").read_text()
    blocks = [b for b in re.findall(r"```python\n(.*?)```", text, re.S)
              if "class EchoArm" in b or "class StillInterface" in b]
    assert len(blocks) == 2
    ns: dict = {}
    for b in blocks:
        exec(b, ns)  # noqa: S102 - our own documentation
    assert check_hardware_plugin(ns["EchoArm"]) is None
    assert check_interface_plugin(ns["StillInterface"]) is None
    arm = ArmModel(placement="chest", modules=["strong", "strong"])
    cfg = default_controller_config(arm, "manual")
    rt = Runtime(arm, QPController(cfg), ns["EchoArm"](start_deg=40.0), ns["StillInterface"](),
                 SafetyFilter.from_config(cfg), dt=cfg.solver.dt, duration=0.05, realtime=False)
    summary = rt.run()
    assert summary.stopped_by == "duration" and summary.ticks == 10 and summary.error is None
    assert rt.hardware.history[-2:] == ["inactive", "unconfigured"]
