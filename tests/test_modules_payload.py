"""Payload model (srlplan.modules.payload) against Tab. S1 / Fig. S7, and the planner's use
of it through `srlplan solve` on generated files (issue 9 item 1)."""

import json
import textwrap

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from srlplan.cli.main import main
from srlplan.modules.payload import (DEFAULT_SAFETY_FACTOR, K_LEG, TAB_S1, TAU_HOLD, calibrate,
                                     gravity_moments, limiting_module, per_module_capacity,
                                     stack_capacity, straight_beam, tab_s1_comparison, worn_mass)
from srlplan.modules.types import BUILTIN_MODULES, LIGHTWEIGHT, STRONG, ModuleSpec


def test_stored_constants_are_the_fit():
    fit, _ = calibrate()
    assert fit["k_leg"] == pytest.approx(K_LEG, rel=2e-4)
    assert fit["tau_hold"] == pytest.approx(TAU_HOLD, rel=2e-4)


def test_residuals_against_tab_s1():
    """Two constants shared by every module type, three measurements."""
    rows = {stack: (kg, model, err) for stack, kg, model, err in tab_s1_comparison()}
    assert rows[("strong",)][0] == 3.0 and rows[("strong",)][2] == pytest.approx(-0.126, abs=0.005)
    assert rows[("strong", "strong")][2] == pytest.approx(+0.123, abs=0.005)     # 1.12 vs 1.0
    assert abs(rows[("strong", "strong", "lightweight")][2]) < 1e-3               # 0.30 kg
    assert max(abs(e) for *_, e in tab_s1_comparison()) < 0.13
    # the default safety factor plans every Tab. S1 stack at least 10 % below its measurement
    assert all(model / DEFAULT_SAFETY_FACTOR <= 0.9 * kg + 1e-9 for kg, model, _ in rows.values())


def test_the_lightweight_tip_limits_the_three_module_arm():
    # Fig. S7: "the third module is a lightweight module due to payload limitations"
    assert limiting_module([STRONG, STRONG, LIGHTWEIGHT]) == 2
    assert limiting_module([STRONG, STRONG]) == 0


def test_masses_match_tab_s1_weights():
    assert worn_mass([STRONG]) == pytest.approx(0.25)
    assert worn_mass([STRONG, STRONG, LIGHTWEIGHT]) == pytest.approx(0.65)


def test_stacks_that_cannot_hold_themselves_have_negative_capacity():
    assert stack_capacity([STRONG] * 4) > 0 > stack_capacity([STRONG] * 5)
    assert stack_capacity([LIGHTWEIGHT] * 2) > 0 > stack_capacity([LIGHTWEIGHT] * 3)
    assert per_module_capacity([STRONG] * 5)[0] < 0


def _spec(torque, kind="plugin", mass=0.25, link=0.059):
    return ModuleSpec(kind=kind, mass=mass, motor_stall_torque=torque, motor_mass=0.05, link=link)


def test_capacity_comes_from_the_declared_torque_not_the_kind():
    three, weak = _spec(3.0), _spec(1.4)
    assert stack_capacity([weak]) == pytest.approx(stack_capacity([STRONG]))   # same parameters
    assert stack_capacity([three]) > 2 * stack_capacity([weak])
    assert stack_capacity([_spec(3.0, kind="strong")]) == stack_capacity([three])
    assert stack_capacity([_spec(TAU_HOLD)]) < 0            # motors that only hold the legs


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(0.3, 5.0), st.floats(0.05, 0.6)), min_size=1, max_size=5),
       st.tuples(st.floats(0.3, 5.0), st.floats(0.05, 0.6)), st.integers(0, 4), st.floats(1.0, 3.0))
def test_more_torque_never_less_capacity_and_another_module_never_more(stack, extra, i, gain):
    specs = [_spec(t, mass=m) for t, m in stack]
    before = stack_capacity(specs)
    after = stack_capacity(specs + [_spec(*extra[:1], mass=extra[1])])
    assert after <= before + 1e-12 or before <= 0 and after <= 0   # (< 0: by how much short)
    i = i % len(specs)
    stronger = list(specs)
    stronger[i] = _spec(specs[i].motor_stall_torque * gain, mass=specs[i].mass)
    assert stack_capacity(stronger) >= before - 1e-12


def test_the_straight_beam_is_the_worst_pose():
    specs = [STRONG, STRONG]
    bases, centres, tip = straight_beam(specs)
    own, per_kg = gravity_moments(specs, bases, centres, tip)
    # about the base: 0.25 kg at 0.07 m and 0.21 m, payload at 0.28 m, moments about +y
    assert own[0] == pytest.approx([0.0, 9.81 * 0.25 * (0.07 + 0.21), 0.0])
    assert per_kg[0] == pytest.approx([0.0, 9.81 * 0.28, 0.0])
    # the same arm raised 60 deg: shorter lever arms, more capacity
    c, s = np.cos(np.radians(60)), np.sin(np.radians(60))
    R = np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])
    raised = tuple(x @ R.T for x in (bases, centres, tip))
    assert stack_capacity(specs, pose=raised) > 1.9 * stack_capacity(specs)


# ------------------------------------------------------------- through the CLI ----
CUP = {"type": "cylinder", "center_m": [0.40, 0.0, 1.30], "radius_m": 0.04, "height_m": 0.06}


def _solve(tmp_path, capsys, task, *extra):
    p = tmp_path / "task.yaml"
    p.write_text(yaml.safe_dump(task))
    rc = main(["solve", str(p), "--json", *extra])
    return rc, json.loads(capsys.readouterr().out)


def _cup(payload, **constraints):
    return {"srlplan": 1, "name": "cup", "regions": [{"name": "cup", "kind": "non-collaborative",
                                                      "shape": CUP, "payload_kg": payload}],
            "constraints": {"placements": ["chest"], **constraints}}


def test_the_margin_refuses_what_the_model_alone_would_plan(tmp_path, capsys):
    # 1.1 kg at the cup on two strong modules: model 1.12 kg, measured 1.0 kg (Tab. S1)
    rc, d = _solve(tmp_path, capsys, _cup(1.1, inventory={"strong": 2}))
    assert rc == 1 and d["chosen"] is None
    ss = [c for c in d["candidates"] if c["modules"] == ["strong", "strong"]][0]
    assert ss["payload_capacity_kg"] == pytest.approx(1.1228, abs=1e-3)
    assert ss["payload_safety_factor"] == 1.25 and ss["payload_allowed_kg"] < 1.0
    assert any("reach is fine: chest n=2 [strong, strong]" in s and "short by 0.20 kg" in s
               for s in d["suggestions"])
    # the factor is the user's: at 1.0 the model's own figure is planned
    rc, d = _solve(tmp_path, capsys, _cup(1.1, inventory={"strong": 2},
                                          payload_safety_factor=1.0))
    assert rc == 0 and d["chosen"]["modules"] == ["strong", "strong"]
    main(["solve", str(tmp_path / "task.yaml"), "--explain"])
    out = " ".join(capsys.readouterr().out.split())
    assert "safety factor 1" in out and "payload 1.10 kg of 1.12 kg allowed" in out


def test_no_stack_that_cannot_hold_itself_is_chosen_or_suggested(tmp_path, capsys):
    rc, d = _solve(tmp_path, capsys, _cup(0.0, inventory={"strong": 5}))
    assert rc == 0 and d["chosen"]["n"] == 2
    for c in d["candidates"]:
        if c["payload_capacity_kg"] <= 0:
            assert not c["feasible"]
    assert any(c["n"] == 5 and not c["feasible"] for c in d["candidates"])
    # lightweight modules only: two reach the cup and hold 0.037 kg (0.03 allowed), three
    # or more cannot hold themselves: no change of the lightweight stack works
    rc, d = _solve(tmp_path, capsys, _cup(0.05, inventory={"lightweight": 3}))
    assert rc == 1
    assert all(not c["feasible"] for c in d["candidates"])
    assert any(c["n"] == 3 and c["payload_capacity_kg"] < 0 for c in d["candidates"])
    text = d["suggestions"]
    assert any(s.startswith("no stack of 1-5 modules of the types lightweight") for s in text)
    assert not any(s.startswith(("swap", "add", "larger", "raise")) for s in text)
    assert any(s.startswith("reach is fine: chest n=2 [lightweight, lightweight]") for s in text)


def _fake_module_plugins(root, monkeypatch):
    info = root / "srlplan_test_torque-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: srlplan-test-torque\n"
                                   "Version: 0.1\n")
    (info / "entry_points.txt").write_text(textwrap.dedent("""\
        [srlplan.modules]
        torque3 = srlplan_test_torque:T3
        torque14 = srlplan_test_torque:T14
        strong3 = srlplan_test_torque:T3_STRONG
        """))
    (root / "srlplan_test_torque.py").write_text(textwrap.dedent("""\
        from srlplan.modules.types import ModuleSpec
        T3 = ModuleSpec(kind="torque3", mass=0.25, motor_stall_torque=3.0, motor_mass=0.057)
        T14 = ModuleSpec(kind="torque14", mass=0.25, motor_stall_torque=1.4, motor_mass=0.057)
        T3_STRONG = ModuleSpec(kind="strong", mass=0.25, motor_stall_torque=3.0,
                               motor_mass=0.057)
        """))
    monkeypatch.syspath_prepend(str(root))


def test_a_3_nm_plugin_module_carries_more_than_a_1_4_nm_one(tmp_path, capsys, monkeypatch):
    from srlplan.body import load_body

    _fake_module_plugins(tmp_path / "site", monkeypatch)
    T = load_body("average").placements["chest"].pose()
    point = (T[:3, :3] @ [0.0, 0.0, 0.10] + T[:3, 3]).tolist()      # on the arm's axis
    caps = {}
    for kind in ("torque3", "torque14", "strong3"):
        task = {"srlplan": 1, "name": kind, "regions": [
            {"name": "tip", "kind": "non-collaborative", "payload_kg": 2.5,
             "shape": {"type": "points", "points_m": [point]}}],
            "constraints": {"placements": ["chest"], "inventory": {kind: 1}}}
        rc, d = _solve(tmp_path, capsys, task)
        caps[kind] = (rc, d["candidates"][0]["payload_capacity_kg"])
    assert caps["torque3"][1] > 2 * caps["torque14"][1]
    assert caps["torque14"][1] == pytest.approx(stack_capacity([BUILTIN_MODULES["strong"]]),
                                                abs=1e-3)
    assert caps["strong3"] == caps["torque3"]                 # kind="strong" changes nothing
    assert caps["torque3"][0] == 0 and caps["torque14"][0] == 1   # 2.5 kg: 5.5 vs 2.1 allowed


def test_tab_s1_rows_are_the_papers():
    assert TAB_S1 == ((("strong",), 3.0), (("strong", "strong"), 1.0),
                      (("strong", "strong", "lightweight"), 0.3))
