"""The paper's three scenarios, the infeasible tasks and the plan file, on the real
analysis engine (srlplan.workspace; workspaces cached for the session)."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from srlplan.cli.main import main
from srlplan.planner.load import load_task
from srlplan.planner.plan import build_plan, load_plan
from srlplan.planner.solver import solve

TASKS = Path(__file__).resolve().parents[1] / "tasks"

# the documented --json object (docs/tasks.md, srlplan/cli/solve.py), exactly
TOP_KEYS = {"task", "chosen", "candidates", "suggestions", "diagnosis"}
CHOSEN_KEYS = {"placement", "n", "modules", "autonomy", "rule", "borderline"}
CANDIDATE_KEYS = {"placement", "n", "modules", "feasible", "coverage_TC_in_C",
                  "coverage_T_in_A", "coverage_TNC_in_R", "coverage_TNC_in_ENV",
                  "payload_capacity_kg", "payload_safety_factor", "payload_allowed_kg",
                  "payload_margin_kg", "w_C", "w_EV", "w_ENV", "borderline"}
DAY_KEYS = {"day", "cost", "infeasible_tasks", "steps", "tasks"}
STEP_KEYS = {"task", "placement", "n", "modules", "autonomy", "rule", "placement_changed",
             "modules_removed", "modules_added"}


def _solve_json(capsys, name, *extra):
    rc = main(["solve", str(TASKS / name), "--json", *extra])
    out = capsys.readouterr().out
    return rc, json.loads(out)   # exactly one JSON object on stdout


@pytest.mark.parametrize("name, placement, n, autonomy, rule", [
    ("cup.yaml", "chest", 2, "autonomous", "both feasible: preference autonomous"),
    ("floor_pick.yaml", "leg-front", 3, "manual", "collaborative: T_C in C"),
    ("fondue.yaml", "back", 2, "autonomous", "non-collaborative: T_NC in E_NV"),
])
def test_paper_scenarios(capsys, name, placement, n, autonomy, rule):
    rc, d = _solve_json(capsys, name)
    assert rc == 0
    c = d["chosen"]
    assert (c["placement"], c["n"], c["autonomy"]) == (placement, n, autonomy)
    assert c["rule"].startswith(rule)
    assert len(c["modules"]) == n
    assert d["suggestions"] == [] and d["diagnosis"] == []
    assert set(d) == TOP_KEYS and set(c) == CHOSEN_KEYS
    for cand in d["candidates"]:
        assert set(cand) == CANDIDATE_KEYS
    # feasible first in rank order, then the misses; the first is the chosen one
    feasible = [x["feasible"] for x in d["candidates"]]
    assert feasible == sorted(feasible, reverse=True) and feasible[0]
    assert (d["candidates"][0]["placement"], d["candidates"][0]["modules"]) == (
        c["placement"], c["modules"])
    # every feasible candidate with fewer modules is absent: n is the minimum
    assert all(x["n"] >= n for x in d["candidates"] if x["feasible"])


def test_paper_workspace_ratios_of_the_choices():
    """The paper quotes w_max for each scenario (Results, three scenarios)."""
    by = {}
    for name in ("cup.yaml", "floor_pick.yaml", "fondue.yaml"):
        sol = solve(load_task(TASKS / name))
        by[name] = sol.chosen
    assert by["cup.yaml"].w_C > 0.95                          # paper: w_max = w_C = 1.0
    assert by["fondue.yaml"].w_ENV > 0.95                     # paper: w_max = w_ENV = 1.0
    fp = by["floor_pick.yaml"]                                 # paper: w_C 0.21, w_EV 0.79
    assert fp.w_EV == max(fp.w_C, fp.w_EV, fp.w_ENV)
    assert abs(fp.w_C - 0.21) < 0.08 and abs(fp.w_EV - 0.79) < 0.08


def test_fondue_default_output_names_plan_and_reason(capsys):
    assert main(["solve", str(TASKS / "fondue.yaml")]) == 0
    out = capsys.readouterr().out
    assert "Wear the arm on the back with n = 2 modules" in out
    assert "T_NC in E_NV -> autonomous" in out
    assert "fewer modules do not suffice" in out
    assert main(["solve", str(TASKS / "fondue.yaml"), "--explain"]) == 0
    out = capsys.readouterr().out
    assert "per-region coverage" in out and "payload model vs Tab. S1" in out


def test_high_shelf_suggests_a_larger_stack(capsys):
    rc, d = _solve_json(capsys, "high_shelf.yaml")
    assert rc == 1 and d["chosen"] is None and set(d) == TOP_KEYS
    assert all(set(c) == CANDIDATE_KEYS and not c["feasible"] for c in d["candidates"])
    text = " ".join(d["suggestions"])
    assert "add one module: a strong: chest n=4" in text and "1 more strong module" in text
    assert "wearer frame" in text          # repositioning cannot help, and it says why


def test_heavy_jug_reports_the_payload_shortfall_and_a_move(capsys):
    rc, d = _solve_json(capsys, "heavy_jug.yaml")
    assert rc == 1 and d["chosen"] is None
    text = " ".join(d["suggestions"])
    # S,S reach the handle: 1.12 kg / 1.25 = 0.90 kg allowed for 1.6 kg
    assert "reach is fine: chest n=2 [strong, strong]" in text and "short by 0.70 kg" in text
    assert "reposition:" in text and "n=1 [strong]" in text
    reach = [c for c in d["candidates"] if c["coverage_T_in_A"] >= 0.99
             and c["coverage_TNC_in_R"] >= 0.99]
    assert reach and all(c["payload_margin_kg"] < 0 for c in reach)


def test_far_table_suggests_stepping_closer(tmp_path, capsys):
    rc, d = _solve_json(capsys, "far_table.yaml")
    assert rc == 1
    move = [s for s in d["suggestions"] if s.startswith("reposition:")]
    assert move and "forward" in move[0]
    # the suggested stance really is feasible
    stance = yaml.safe_load(move[0].split("(stance: ")[1].split(") makes")[0])
    spec = yaml.safe_load((TASKS / "far_table.yaml").read_text())
    spec["stance"] = stance
    p = tmp_path / "moved.yaml"
    p.write_text(yaml.safe_dump(spec))
    assert main(["solve", str(p), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["chosen"] is not None


def test_plan_file_round_trip(tmp_path, capsys):
    out = tmp_path / "plan.yaml"
    assert main(["solve", str(TASKS / "fondue.yaml"), "--out", str(out), "--json"]) == 0
    capsys.readouterr()
    plan = load_plan(out)
    assert plan.srlplan == 1 and plan.task == "fondue"
    assert plan.chosen.placement == "back" and plan.chosen.n == 2
    assert plan.controller.arm.modules == plan.chosen.modules
    assert plan.controller.autonomy == "autonomous"
    traj = plan.controller.tasks.trajectory
    assert traj.enabled and traj.path.frame == "base"
    # the circle centre maps back onto the stirring region's centre in W
    T = np.asarray(plan.chosen.mount_pose)
    centre_W = T[:3, :3] @ np.asarray(traj.path.centre) + T[:3, 3]
    region = plan.regions[0]
    assert region.frame == "wearer"
    assert np.allclose(centre_W, region.shape.center_m, atol=1e-9)


def test_cup_plan_keeps_level(tmp_path):
    plan = build_plan(solve(load_task(TASKS / "cup.yaml")))
    keep = plan.controller.tasks.keep_orientation
    assert keep.enabled
    assert tuple(keep.body_axis) == (1.0, 0.0, 0.0) and tuple(keep.world_axis) == (0.0, 0.0, 1.0)
    assert plan.chosen.rule.startswith("both feasible")


def test_load_plan_rejects_inconsistent_files(tmp_path, capsys):
    out = tmp_path / "plan.yaml"
    assert main(["solve", str(TASKS / "cup.yaml"), "--out", str(out), "--json"]) == 0
    capsys.readouterr()
    data = yaml.safe_load(out.read_text())
    data["chosen"]["n"] = 3
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data, sort_keys=False))
    from srlplan.errors import SrlplanInputError

    with pytest.raises(SrlplanInputError) as exc:
        load_plan(bad)
    assert "chosen" in exc.value.field and "2 modules are listed" in exc.value.message


def test_day_plan_minimises_reconfiguration(tmp_path, capsys):
    out = tmp_path / "day.yaml"
    assert main(["solve", str(TASKS / "day_kitchen.yaml"), "--json", "--out", str(out)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d) == DAY_KEYS and all(set(s) == STEP_KEYS for s in d["steps"])
    assert [set(t) for t in d["tasks"]] == [TOP_KEYS] * 3
    steps = d["steps"]
    assert [s["placement"] for s in steps] == ["chest", "leg-front", "back"]
    # keeping the three-module stack for the fondue saves removing a module
    assert steps[2]["modules"] == ["strong", "strong", "lightweight"]
    assert d["cost"] == 3.0
    assert yaml.safe_load(out.read_text())["plans"][2]["chosen"]["placement"] == "back"


def test_mesh_region_solves_like_the_primitive(tmp_path, capsys):
    import trimesh

    trimesh.creation.cylinder(radius=0.04, height=0.06, sections=48).export(tmp_path / "cup.stl")
    spec = yaml.safe_load((TASKS / "cup.yaml").read_text())
    spec["regions"][0]["shape"] = {"type": "mesh", "file": "cup.stl", "xyz_m": [0.40, 0.0, 1.30]}
    p = tmp_path / "cup_mesh.yaml"
    p.write_text(yaml.safe_dump(spec))
    assert main(["solve", str(p), "--json"]) == 0
    c = json.loads(capsys.readouterr().out)["chosen"]
    assert (c["placement"], c["n"], c["autonomy"]) == ("chest", 2, "autonomous")


def test_infeasible_task_writes_no_plan(tmp_path, capsys):
    out = tmp_path / "plan.yaml"
    assert main(["solve", str(TASKS / "high_shelf.yaml"), "--out", str(out)]) == 1
    text = capsys.readouterr().out
    assert "No feasible configuration" in text and "Suggestions" in text
    assert not out.exists()


def test_day_file_with_a_missing_task_is_a_located_error(tmp_path, capsys):
    p = tmp_path / "day.yaml"
    p.write_text("srlplan: 1\nname: d\ntasks:\n  - nothere.yaml\n")
    assert main(["solve", str(p)]) == 2
    err = capsys.readouterr().err
    assert "day.yaml:4: [tasks.0] task file not found" in err


def test_day_with_an_infeasible_task_exits_1(tmp_path, capsys):
    p = tmp_path / "day.yaml"
    p.write_text(f"srlplan: 1\nname: d\ntasks:\n  - {TASKS / 'cup.yaml'}\n"
                 f"  - {TASKS / 'high_shelf.yaml'}\n")
    assert main(["solve", str(p)]) == 1
    out = capsys.readouterr().out
    assert "no feasible configuration for high_shelf" in out and "add one module" in out
    assert main(["solve", str(p), "--json"]) == 1
    d = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(c))
    assert d["infeasible_tasks"] == ["high_shelf"] and d["steps"] == [] and d["cost"] is None
