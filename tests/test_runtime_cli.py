"""The autonomous interface, `srlplan run` on plan files, `srlplan experiment`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from srlplan.backends.base import InterfaceBackend, JointState
from srlplan.backends.interfaces.autonomous import AutonomousInterface
from srlplan.cli.main import main
from srlplan.compose import plan_interface_options
from srlplan.control.config import default_controller_config
from srlplan.errors import SrlplanInputError
from srlplan.modules.arm import ArmModel
from srlplan.modules.kinematics import arm_transforms
from srlplan.planner import load_plan
from srlplan.planner.plan import Plan, PlanChoice, plan_yaml
from srlplan.planner.schema import Region
from srlplan.plugins import load

BACK = [[0.0, 0.0, -1.0, -0.06], [0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 1.27], [0.0, 0.0, 0.0, 1.0]]


def _plan(tmp_path, autonomy="autonomous", hints=None, name="plan.yaml"):
    arm = ArmModel(placement="back", modules=["strong", "strong"])
    controller = default_controller_config(arm, autonomy, hints or {})
    region = Region.model_validate({
        "name": "pot", "kind": "non-collaborative", "frame": "wearer",
        "shape": {"type": "sphere", "center_m": [-0.26, 0.0, 1.24], "radius_m": 0.03}})
    plan = Plan(srlplan=1, task="test", body="average",
                chosen=PlanChoice(placement="back", n=2, modules=arm.modules, autonomy=autonomy,
                                  rule="test", mount_pose=BACK),
                regions=[region], controller=controller)
    path = tmp_path / name
    path.write_text(plan_yaml(plan))
    return path


def _state(theta=45.0, mount=None):
    return JointState(t=0.0, theta=np.full(6, math.radians(theta)), dtheta=np.zeros(6),
                      mount=np.asarray(BACK if mount is None else mount, float))


ARM = ArmModel(placement="back", modules=["strong", "strong"])


# ---- autonomous interface ------------------------------------------------------------------
def test_autonomous_is_an_interface_plugin():
    cls = load("interfaces", "autonomous")
    assert cls is AutonomousInterface and isinstance(cls(), InterfaceBackend)


def test_hold_and_keep_level_commands():
    a = AutonomousInterface()
    a.configure(ARM, {"mode": "hold"})
    a.activate(_state())
    assert a.read(0.0, _state()).kind == "hold"
    a = AutonomousInterface()
    a.configure(ARM, {"mode": "keep-level", "target": "initial"})
    s0 = _state()
    a.activate(s0)
    T0 = np.asarray(BACK) @ arm_transforms(np.full((2, 3), math.radians(45.0)), ARM.specs())[-1]
    tilted = np.array(BACK)
    c, s = math.cos(0.3), math.sin(0.3)
    tilted = np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]]) @ tilted
    cmd = a.read(1.0, _state(mount=tilted))
    assert cmd.kind == "ee_pose" and cmd.frame == "world"
    assert np.allclose(cmd.ee_rotation, T0[:3, :3])  # world orientation kept
    p_base = T0[:3, 3] - np.asarray(BACK)[:3, 3]
    assert np.allclose(cmd.ee_position, tilted[:3, :3] @ (np.asarray(BACK)[:3, :3].T @ p_base)
                       + tilted[:3, 3])  # the position is carried along by the mount
    a.configure(ARM, {"mode": "keep-level", "target": "level", "tool_axis": [1, 0, 0]})
    a.activate(s0)
    R = a.read(0.0, s0).ee_rotation
    assert np.allclose(R @ [1, 0, 0], [0, 0, 1])


def test_circle_and_waypoint_references_are_smooth_and_continuous():
    for opts in ({"mode": "circle", "radius": 0.04, "period_s": 2.0},
                 {"mode": "circle", "centre": [-0.3, 0.05, 1.2], "ramp_s": 0.5},
                 {"mode": "waypoints", "waypoints": [[-0.3, 0, 1.2], [-0.3, 0.05, 1.25]],
                  "segment_s": 0.8, "dwell_s": 0.2}):
        a = AutonomousInterface()
        a.configure(ARM, opts)
        s0 = _state()
        a.activate(s0)
        t = np.linspace(0.0, 6.0, 60001)
        p, v, frame = a.reference(t)
        assert frame == "world"
        T0 = np.asarray(BACK) @ arm_transforms(np.full((2, 3), math.radians(45.0)), ARM.specs())[-1]
        assert np.allclose(p[0], T0[:3, 3]) and np.allclose(v[0], 0.0)  # starts where the EE is
        assert np.abs(np.gradient(p, t, axis=0) - v).max() < 1e-3  # v is dp/dt
        assert np.abs(np.diff(v, axis=0)).max() < 1e-3  # no velocity jump
        cmd = a.read(3.0, s0)
        assert cmd.kind == "ee_pose" and np.allclose(cmd.ee_position, a.reference([3.0])[0][0])
    # after the ramp the circle has its radius about its centre
    a = AutonomousInterface()
    a.configure(ARM, {"mode": "circle", "centre": [-0.3, 0.05, 1.2], "radius": 0.02,
                      "ramp_s": 0.5})
    a.activate(_state())
    p, _, _ = a.reference(np.linspace(1.0, 5.0, 200))
    assert np.allclose(np.linalg.norm(p - [-0.3, 0.05, 1.2], axis=1), 0.02)


def _from_plan(path):
    """The options `srlplan run` gives an interface that declares uses_plan."""
    return plan_interface_options(load_plan(path), path)


def test_modes_and_paths_from_the_plan(tmp_path):
    path = _plan(tmp_path, hints={"trajectory": {"centre": (-0.26, 0.0, 1.24), "radius": 0.03,
                                                 "period_s": 4.0, "frame": "world"}})
    assert "uses_plan" in AutonomousInterface.capabilities
    a = AutonomousInterface()
    a.configure(ARM, _from_plan(path))
    assert a.mode == "circle" and a._circle["radius"] == 0.03
    a.activate(_state())
    p, _, _ = a.reference(np.linspace(2.0, 6.0, 50))
    assert np.allclose(np.linalg.norm(p - [-0.26, 0.0, 1.24], axis=1), 0.03)
    b = AutonomousInterface()
    b.configure(ARM, {**_from_plan(path), "mode": "waypoints", "waypoints": "regions"})
    assert np.allclose(b._points, [[-0.26, 0.0, 1.24]])
    c = AutonomousInterface()
    c.configure(ARM, _from_plan(_plan(tmp_path, hints={"keep_level": True}, name="p2.yaml")))
    assert c.mode == "keep-level"


@pytest.mark.parametrize("opts, field", [
    ({"mode": "spin"}, "mode"),
    ({"mode": "circle", "radius": -1.0}, "radius"),
    ({"mode": "waypoints"}, "waypoints"),
    ({"speed": 3}, "speed"),
    ({"mode": "circle", "normal": [0, 0, 0]}, "normal"),
])
def test_autonomous_rejects_bad_options(opts, field):
    with pytest.raises(SrlplanInputError) as exc:
        AutonomousInterface().configure(ARM, opts)
    assert exc.value.field == field


# ---- srlplan run ---------------------------------------------------------------------------
def test_run_plan_on_the_sim_logs_and_summarises(tmp_path, capsys):
    plan = _plan(tmp_path, hints={"trajectory": "circle"})
    log = tmp_path / "run.jsonl"
    code = main(["run", str(plan), "--hardware", "sim", "--duration", "0.5", "--log", str(log),
                 "--no-realtime", "--hw-opt", "servo.latency=0.01", "--json"])
    out = capsys.readouterr().out
    assert code == 0
    summary = json.loads(out)
    assert summary["ticks"] == 100 and summary["stopped_by"] == "duration"
    assert summary["solve_time_median_s"] > 0 and summary["solve_time_p99_s"] >= summary[
        "solve_time_median_s"]
    recs = [json.loads(x) for x in log.read_text().splitlines()]
    assert recs[0]["interface"] == "autonomous" and recs[0]["hardware"] == "sim"
    assert sum(r["type"] == "tick" for r in recs) == 100
    assert recs[1]["interface"]["kind"] == "ee_pose"
    # text summary; the log goes beside the plan by default
    assert main(["run", str(plan), "--duration", "0.1", "--no-realtime"]) == 0
    text = capsys.readouterr().out
    default_log = tmp_path / "plan.run.jsonl"
    assert f"log: {default_log}" in text
    assert sum(json.loads(x)["type"] == "tick" for x in default_log.read_text().splitlines()) == 20
    assert main(["run", str(plan), "--duration", "0.05", "--no-realtime", "--no-log"]) == 0
    assert "log:" not in capsys.readouterr().out
    for word in ("ticks: 20", "deadline overruns", "solve time: median", "max task error",
                 "safety events"):
        assert word in text


def test_run_rejects_bad_plans_and_options(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("srlplan: 1\ntask: x\n")
    assert main(["run", str(bad), "--no-realtime"]) == 2
    assert "bad.yaml" in capsys.readouterr().err
    plan = _plan(tmp_path)
    assert main(["run", str(plan), "--no-realtime", "--hw-opt", "colour=red"]) == 2
    assert "colour" in capsys.readouterr().err
    assert main(["run", str(plan), "--no-realtime", "--hardware", "warp-drive"]) == 2
    assert main(["run", str(plan), "--no-realtime", "--interface-opt", "mode=spin"]) == 2
    assert main(["run", str(tmp_path / "missing.yaml")]) == 2
    capsys.readouterr()
    for bad in ("inf", "nan"):
        assert main(["run", str(plan), "--no-realtime", "--duration", bad]) == 2
        assert "duration" in capsys.readouterr().err
    assert main(["run", str(plan), "--no-realtime", "--log", str(tmp_path)]) == 2
    assert "--log" in capsys.readouterr().err


# ---- experiments ---------------------------------------------------------------------------
def test_cup_stabilization_json_and_png(tmp_path, capsys):
    png = tmp_path / "cup.png"
    assert main(["experiment", "cup-stabilization", "--json", "--png", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"roll_deg", "pitch_deg", "paper"}
    for axis in ("roll_deg", "pitch_deg"):
        assert set(out[axis]) == {"mean", "std", "max"}
        assert 0 <= out[axis]["mean"] <= out[axis]["max"] < 40.0  # compensates part of 40 deg
    assert out["paper"] == {"roll_deg": {"mean": 4.2, "std": 4.5, "max": 27.0},
                            "pitch_deg": {"mean": 3.0, "std": 3.4, "max": 18.0}}
    assert out["pitch_deg"]["max"] < 20.0  # pitch is compensated (torso pitches 40 deg)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_fondue_stir_tracks_the_circle(tmp_path, capsys):
    from srlplan.experiments import fondue_stir

    r = fondue_stir(turns=0.5, ramp_s=1.0)
    e = r.metrics["tracking_error_mm"]
    assert 0 < e["mean"] <= e["max"] < 3.0  # mm, on a 30 mm circle
    assert abs(r.metrics["radius_mm"]["mean"] - 30.0) < 1.0
    assert r.run.solver_failures == 0
    png = tmp_path / "f.png"
    assert main(["experiment", "fondue-stir", "--turns", "0.25", "--png", str(png)]) == 0
    assert "tracking error" in capsys.readouterr().out and png.stat().st_size > 1000


def test_experiment_outputs_that_are_directories_are_input_errors(tmp_path, capsys):
    for opt in ("--png", "--log"):
        assert main(["experiment", "fondue-stir", "--turns", "0.25", opt, str(tmp_path)]) == 2
        assert opt in capsys.readouterr().err


@pytest.mark.parametrize("tolerance_deg, beyond", [(180.0, False), (0.01, True)])
def test_run_counts_ticks_beyond_the_orientation_tolerance(tmp_path, capsys, tolerance_deg, beyond):
    """A task's orientation tolerance reaches the controller configuration and the run
    summary counts the ticks whose tilt exceeds it (not dropped on the way)."""
    plan = _plan(tmp_path, hints={"keep_level": True})
    data = Plan.model_validate(__import__("yaml").safe_load(plan.read_text())).model_dump(mode="json")
    data["controller"]["tasks"]["keep_orientation"]["tolerance_deg"] = tolerance_deg
    plan.write_text(plan_yaml(Plan.model_validate(data)))
    code = main(["run", str(plan), "--hardware", "sim", "--duration", "0.5", "--no-realtime",
                 "--no-log", "--json", "--hw-opt", "wearer.kind=fig5b"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0
    assert summary["orientation_tolerance_deg"] == tolerance_deg
    assert (summary["orientation_ticks_beyond"] > 0) is beyond
