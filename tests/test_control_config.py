"""Controller-configuration schema (issue 5 item 1): defaults, hints, validation errors."""

import math

import numpy as np
import pytest
import yaml

from srlplan.control.config import (
    CirclePath,
    ControllerConfig,
    default_controller_config,
    joint_limit_arrays,
)
from srlplan.errors import SrlplanInputError
from srlplan.io import atomic_write_text, load_model
from srlplan.modules.arm import ArmModel
from srlplan.modules.types import LIGHTWEIGHT, STRONG

ARM = ArmModel(placement="chest", modules=["strong", "lightweight"])


def test_defaults_follow_autonomy_and_round_trip_through_yaml(tmp_path):
    auto = default_controller_config(ARM, "autonomous", {})
    manual = default_controller_config(ARM, "manual", {})
    jl_m, jl_a = manual.constraints.joint_limits, auto.constraints.joint_limits
    assert jl_m.velocity_scale < jl_a.velocity_scale
    assert manual.tasks.end_effector.position_stiffness < auto.tasks.end_effector.position_stiffness
    assert auto.solver.dt == pytest.approx(0.005) and auto.solver.rate_hz == pytest.approx(200.0)
    # the posture task is always there and far lighter on the passive hinges
    assert 0 < auto.tasks.posture.passive_weight < 0.1
    path = tmp_path / "controller.yaml"
    atomic_write_text(path, yaml.safe_dump(auto.model_dump(mode="json"), sort_keys=False))
    again = load_model(ControllerConfig, path)
    assert again == auto
    # plan files written before the fixed contacts became the stack itself say
    # `contacts: null`, which still loads (and means the stack)
    legacy = auto.model_dump(mode="json")
    legacy["constraints"]["contacts"] = None
    assert load_model(ControllerConfig, _write(tmp_path, legacy)) == auto


def test_task_hints_choose_tasks():
    cup = default_controller_config(ARM, "autonomous", {"object": "cup"})
    assert cup.tasks.keep_orientation.enabled
    assert cup.tasks.end_effector.orientation_weight == 0.0
    stir = default_controller_config(ARM, "autonomous", {"activity": "stirring"})
    assert stir.tasks.trajectory.enabled and stir.tasks.trajectory.path is not None
    assert not stir.tasks.keep_orientation.enabled
    heavy = default_controller_config(ARM, "autonomous", {"payload_kg": 0.3})
    assert heavy.constraints.joint_limits.velocity_scale == pytest.approx(0.6)
    custom = default_controller_config(ARM, "manual", {"trajectory": {
        "centre": [0.1, 0.0, 0.2], "radius": 0.05, "period_s": 2.0}})
    assert custom.tasks.trajectory.path.radius == 0.05


@pytest.mark.parametrize("hints, field", [
    ({"keep_levle": True}, "keep_levle"),
    ({"trajectory": 3}, "trajectory"),
    ({"payload_kg": -1}, "payload_kg"),
    ({"trajectory": {"centre": [0, 0, 0], "radius": -1}}, "tasks.trajectory.path.radius"),
])
def test_bad_hints_are_located_errors(hints, field):
    with pytest.raises(SrlplanInputError) as exc:
        default_controller_config(ARM, "autonomous", hints)
    assert exc.value.field == field


def test_bad_autonomy_is_an_input_error():
    with pytest.raises(SrlplanInputError, match="autonomy"):
        default_controller_config(ARM, "semi", {})


def _write(tmp_path, data):
    p = tmp_path / "c.yaml"
    atomic_write_text(p, yaml.safe_dump(data, sort_keys=False))
    return p


@pytest.mark.parametrize("edit, field, needle", [
    (lambda d: d["tasks"]["posture"].update(stifness=1.0), "tasks.posture.stifness", "unknown key"),
    (lambda d: d["tasks"]["posture"].update(joint_weights=[1.0] * 4), "", "needs 6 values"),
    (lambda d: d["solver"].update(plugin="gurobi"), "solver.plugin", "daqp"),
    (lambda d: d["solver"].update(dt=-0.01), "solver.dt", "greater than 0"),
    (lambda d: d["tasks"]["end_effector"].update(position_dim_weight=[1, -1, 1]),
     "tasks.end_effector.position_dim_weight", "dim weights"),
    (lambda d: d["constraints"]["self_collision"].update(pairs=[
        {"body_a": "plate0", "body_b": "plate9"}]), "", "unknown body 'plate9'"),
    (lambda d: d["constraints"]["self_collision"].update(pairs=[
        {"body_a": "plate0", "body_b": "plate2", "interaction_distance": 0.01,
         "safety_distance": 0.02}]), "constraints.self_collision.pairs.0", "below"),
    (lambda d: d["constraints"].update(contacts=[{"between": [0, 2]}]),
     "constraints", "no longer a setting"),
    (lambda d: d["constraints"]["hinge_limits"].update(min_deg=100, max_deg=20), "", "below"),
    (lambda d: d["constraints"].update(contacts=[]), "constraints", "no longer a setting"),
])
def test_yaml_errors_name_file_line_and_field(tmp_path, edit, field, needle):
    data = default_controller_config(ARM, "autonomous", {}).model_dump(mode="json")
    edit(data)
    path = _write(tmp_path, data)
    with pytest.raises(SrlplanInputError) as exc:
        load_model(ControllerConfig, path)
    err = exc.value
    assert err.file == str(path)
    assert err.field == field
    assert needle in err.message
    assert err.line is not None and err.line >= 1


def test_joint_limit_arrays_come_from_module_types():
    cfg = default_controller_config(ARM, "autonomous", {})
    lo, hi, v, a = joint_limit_arrays(cfg)
    m = math.radians(cfg.constraints.joint_limits.margin_deg)
    assert lo.shape == hi.shape == v.shape == a.shape == (6,)
    assert np.allclose(lo, math.radians(5.0) + m) and np.allclose(hi, math.radians(85.0) - m)
    scale = cfg.constraints.joint_limits.velocity_scale
    assert np.allclose(v[:3], STRONG.motor_max_speed * scale)
    assert np.allclose(v[3:], LIGHTWEIGHT.motor_max_speed * scale)


def test_circle_path_samples_radius_and_speed():
    path = CirclePath(centre=(0.1, 0.2, 0.3), radius=0.04, period_s=2.0, normal=(0, 1, 1))
    t = np.linspace(0, 2.0, 50)
    p, v = path.sample(t)
    r = p - np.array([0.1, 0.2, 0.3])
    n = np.array([0, 1, 1]) / math.sqrt(2)
    assert np.allclose(np.linalg.norm(r, axis=1), 0.04)
    assert np.allclose(r @ n, 0.0, atol=1e-12)
    assert np.allclose(np.linalg.norm(v, axis=1), 0.04 * math.pi)
    # velocity is the derivative of position
    dp = np.gradient(p, t, axis=0)
    assert np.allclose(dp[2:-2], v[2:-2], atol=2e-3)


def test_every_schema_field_is_documented():
    schema = ControllerConfig.model_json_schema()
    models = [("ControllerConfig", schema)] + list(schema.get("$defs", {}).items())
    missing = [f"{name}.{field}" for name, d in models
               for field, prop in d.get("properties", {}).items() if "description" not in prop]
    assert missing == []


def test_motor_box_implies_the_default_hinge_limits():
    """Why the QP may leave the default hinge rows out: every motor triple inside the box
    the joint bounds allow keeps legs.hinge_constraints >= 0 (corners and random)."""
    import itertools

    from srlplan.modules.legs import hinge_constraints

    cfg = default_controller_config(ARM, "autonomous", {})
    lo, hi, _, _ = joint_limit_arrays(cfg)
    rng = np.random.default_rng(11)
    for i, spec in enumerate(cfg.arm.specs()):
        a, b = lo[3 * i], hi[3 * i]
        corners = np.array(list(itertools.product([a, b], repeat=3)))
        th = np.vstack([corners, rng.uniform(a, b, (20000, 3))])
        g = np.stack(hinge_constraints((th[:, 0], th[:, 1], th[:, 2]), spec))
        assert g.min() > 0
