"""Solver logic without the analysis engine: autonomy rules, module mixes, ranking,
region geometry and sampling, the day-plan graph."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from srlplan.modules.types import LIGHTWEIGHT, STRONG
from srlplan.planner.autonomy import (RULE_COLLABORATIVE, RULE_DEFAULT, RULE_NON_VISIBLE,
                                      select_autonomy)
from srlplan.planner.day import module_changes, plan_day
from srlplan.geometry import matrix_rpy, rpy_matrix
from srlplan.planner.regions import (region_in_wearer, region_volume,
                                     sample_region, task_to_wearer)
from srlplan.planner.schema import DaySpec, Region, Stance
from srlplan.planner.evaluate import Candidate, module_mixes, rank_key
from srlplan.planner.solver import Solution
from srlplan.planner.autonomy import AutonomyChoice

SPECS = {"strong": STRONG, "lightweight": LIGHTWEIGHT}


# ---------------------------------------------------------------- autonomy ----
def test_collaborative_in_C_is_manual_whatever_the_preference():
    c = select_autonomy(tc_in_c=1.0, tnc_in_env=1.0, tolerance=0.99, bias="autonomous")
    assert (c.autonomy, c.rule) == ("manual", RULE_COLLABORATIVE)


def test_non_collaborative_in_E_NV_is_autonomous_whatever_the_preference():
    c = select_autonomy(tc_in_c=None, tnc_in_env=0.995, tolerance=0.99, bias="manual")
    assert (c.autonomy, c.rule) == ("autonomous", RULE_NON_VISIBLE)


@pytest.mark.parametrize("bias, expected", [("manual", "manual"), ("autonomous", "autonomous"),
                                            ("none", "manual")])
def test_otherwise_the_preference_decides(bias, expected):
    c = select_autonomy(tc_in_c=None, tnc_in_env=0.2, tolerance=0.99, bias=bias)
    assert c.autonomy == expected
    assert (c.rule == RULE_DEFAULT) == (bias == "none")
    assert "20.0%" in c.reason


# ------------------------------------------------------------------ mixes ----
def test_module_mixes_put_the_strong_modules_at_the_base():
    assert module_mixes({"strong": 2, "lightweight": 1}, 2, SPECS) == [
        ("strong", "lightweight"), ("strong", "strong")]
    assert module_mixes({"strong": 2, "lightweight": 1}, 3, SPECS) == [
        ("strong", "strong", "lightweight")]
    assert module_mixes({"strong": 2, "lightweight": 1}, 4, SPECS) == []
    assert module_mixes({"lightweight": 1, "strong": 1}, 1, SPECS) == [("lightweight",),
                                                                       ("strong",)]


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 4), st.integers(0, 4), st.integers(1, 6))
def test_module_mixes_respect_the_inventory(k, m, n):
    mixes = module_mixes({"strong": k, "lightweight": m}, n, SPECS)
    assert len(mixes) == len({x for x in mixes})
    assert len(mixes) == sum(1 for s in range(n + 1) if s <= k and n - s <= m)
    for mix in mixes:
        assert len(mix) == n and mix.count("strong") <= k and mix.count("lightweight") <= m
        assert list(mix) == sorted(mix, key=lambda x: x != "strong")


# ---------------------------------------------------------------- ranking ----
def _cand(placement, modules, cap=1.0, sep=None, w=(1.0, 0.0, 0.0), feasible=True, cost=None):
    c = Candidate(placement=placement, modules=tuple(modules), coverage_TC_in_C=None,
                  coverage_T_in_A=1.0, coverage_TNC_in_ENV=None, coverage_TNC_in_R=1.0,
                  separation=sep, payload_capacity_kg=cap, payload_required_kg=0.1,
                  weight_kg=0.25 * len(modules), w_C=w[0], w_EV=w[1], w_ENV=w[2],
                  per_region={}, tolerance=0.99)
    c.cost = float(len(modules)) if cost is None else cost
    if feasible:
        c.choice = AutonomyChoice("manual", RULE_DEFAULT, "")
    else:
        c.failures = ["T in A: 0% < 99%"]
    return c


def test_rank_order_fewest_modules_then_margin_then_separation_then_w_max():
    a = _cand("chest", ["strong"] * 2, cap=1.12)
    b = _cand("chest", ["strong", "lightweight"], cap=0.30)
    c = _cand("back", ["strong"] * 3, cap=0.54)
    d = _cand("back", ["strong"] * 2, cap=1.12, sep=1.0, w=(0, 0, 1))
    e = _cand("leg-side", ["strong"] * 2, cap=1.12, sep=1.0, w=(0.1, 0.2, 0.7))
    order = sorted([c, b, e, a, d], key=rank_key)
    assert [x.placement for x in order[:3]] == ["back", "leg-side", "chest"]
    assert order[3] is b and order[4] is c


# ---------------------------------------------------------------- regions ----
def _region(shape, frame="wearer", name="r"):
    return Region.model_validate({"name": name, "kind": "non-collaborative", "frame": frame,
                                  "shape": shape})


@settings(max_examples=25, deadline=None)
@given(st.tuples(*[st.floats(-180, 180)] * 3))
def test_rpy_round_trip(rpy):
    R = rpy_matrix(rpy)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.allclose(rpy_matrix(matrix_rpy(R)), R, atol=1e-9)


SHAPES = [
    {"type": "box", "center_m": [0.1, 0.2, 1.0], "size_m": [0.2, 0.1, 0.05],
     "rpy_deg": [10, 20, 30]},
    {"type": "sphere", "center_m": [0.0, 0.0, 1.0], "radius_m": 0.1},
    {"type": "cylinder", "center_m": [0.3, 0.0, 1.2], "radius_m": 0.05, "height_m": 0.2,
     "axis": [1, 1, 0]},
]


def _inside(shape, pts):
    c = np.asarray(shape["center_m"])
    if shape["type"] == "box":
        local = (pts - c) @ rpy_matrix(shape["rpy_deg"])
        return np.all(np.abs(local) <= np.asarray(shape["size_m"]) / 2 + 1e-12, axis=1)
    if shape["type"] == "sphere":
        return np.linalg.norm(pts - c, axis=1) <= shape["radius_m"] + 1e-12
    a = np.asarray(shape["axis"], float) / np.linalg.norm(shape["axis"])
    along = (pts - c) @ a
    radial = np.linalg.norm((pts - c) - np.outer(along, a), axis=1)
    return (np.abs(along) <= shape["height_m"] / 2 + 1e-12) & (radial <= shape["radius_m"] + 1e-12)


@pytest.mark.parametrize("shape", SHAPES)
def test_samples_are_inside_and_uniform(shape, tmp_path):
    r = _region(shape)
    pts = sample_region(r, tmp_path, 4000)
    assert pts.shape == (4000, 3) and _inside(shape, pts).all()
    assert np.allclose(pts.mean(axis=0), shape["center_m"], atol=0.01)   # uniform: mean = centre
    assert np.array_equal(pts, sample_region(r, tmp_path, 4000))          # deterministic
    # uniform in volume: the half-size copy about the centre holds 1/8 of the samples
    # (a sampler that crowds the centre, e.g. radius ~ U(0, r), gives far more)
    half = dict(shape)
    for key in ("size_m", "radius_m", "height_m"):
        if key in half:
            half[key] = np.asarray(half[key]) / 2
    assert _inside(half, pts).mean() == pytest.approx(1 / 8, abs=0.02)


def test_region_volumes(tmp_path):
    vols = [region_volume(_region(s), tmp_path) for s in SHAPES]
    assert vols == pytest.approx([0.2 * 0.1 * 0.05, 4 / 3 * math.pi * 0.1 ** 3,
                                  math.pi * 0.05 ** 2 * 0.2])


def test_mesh_region_samples_inside_the_mesh(tmp_path):
    import trimesh

    trimesh.creation.icosphere(subdivisions=2, radius=0.05).export(tmp_path / "ball.stl")
    r = _region({"type": "mesh", "file": "ball.stl", "xyz_m": [0.3, 0.0, 1.2]})
    pts = sample_region(r, tmp_path, 500)
    assert len(pts) == 500
    assert (np.linalg.norm(pts - [0.3, 0.0, 1.2], axis=1) <= 0.0501).all()
    assert region_volume(r, tmp_path) == pytest.approx(4 / 3 * math.pi * 0.05 ** 3, rel=0.05)


def test_thin_slanted_mesh_is_sampled_within_a_small_budget(tmp_path, monkeypatch):
    # a 4 mm rod along the diagonal fills 0.006 % of its axis-aligned box: rejection
    # sampling there took minutes; in the oriented box it takes one round
    import trimesh

    import srlplan.planner.regions as regions

    rod = trimesh.creation.cylinder(radius=0.002, height=1.0, sections=16)
    axis = np.ones(3) / np.sqrt(3)
    rod.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], axis))
    rod.export(tmp_path / "rod.stl")
    monkeypatch.setattr(regions, "MESH_CANDIDATES", 20_000)
    pts = sample_region(_region({"type": "mesh", "file": "rod.stl"}), tmp_path, 500)
    assert len(pts) == 500
    along = pts @ axis
    assert (np.linalg.norm(pts - np.outer(along, axis), axis=1) <= 0.0021).all()
    assert along.min() < -0.4 and along.max() > 0.4             # spread along the rod
    # no point inside within the budget: an input error naming the region, not a traceback
    # (a torus: the first quadrature point is its box's centre, in the hole)
    trimesh.creation.torus(0.1, 0.01).export(tmp_path / "ring.stl")
    monkeypatch.setattr(regions, "MESH_CANDIDATES", 1)
    from srlplan.errors import SrlplanInputError
    from srlplan.planner.load import LoadedTask
    from srlplan.planner.schema import TaskSpec
    from srlplan.planner.evaluate import Evaluator

    spec = TaskSpec.model_validate({"srlplan": 1, "name": "t", "regions": [
        {"name": "ring", "kind": "non-collaborative",
         "shape": {"type": "mesh", "file": "ring.stl"}}]})
    with pytest.raises(SrlplanInputError) as exc:
        Evaluator(LoadedTask(spec=spec, source="t.yaml", base_dir=tmp_path, body=None))
    assert (exc.value.file, exc.value.field) == ("t.yaml", "regions.0.shape")
    assert "no quadrature point fell inside" in exc.value.message


@settings(max_examples=20, deadline=None)
@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(-180, 180))
def test_task_frame_regions_move_with_the_stance(x, y, yaw):
    stance = Stance(xyz_m=(x, y, 0.0), yaw_deg=yaw)
    T_WT = task_to_wearer(stance)
    from pathlib import Path

    for shape in SHAPES:
        r = _region(shape, frame="task")
        pts_T = sample_region(r, Path("."), 300)
        rw = region_in_wearer(r, T_WT, Path("."))
        assert rw.frame == "wearer"
        pts_W = pts_T @ T_WT[:3, :3].T + T_WT[:3, 3]
        assert _inside(rw.shape.model_dump(), pts_W).all()
    # the wearer's origin is at the stance position in the task frame
    assert np.allclose(T_WT[:3, :3] @ np.array([x, y, 0.0]) + T_WT[:3, 3], 0.0, atol=1e-12)


# --------------------------------------------------------------- day plan ----
def test_module_changes_work_from_the_tip():
    assert module_changes(("s", "s"), ("s", "s", "l")) == (0, 1)
    assert module_changes(("s", "l"), ("s", "s")) == (1, 1)
    assert module_changes(("s", "s", "l"), ("s",)) == (2, 0)
    assert module_changes(("l",), ("s", "l")) == (1, 2)


class _Task:
    def __init__(self, name):
        self.spec = type("S", (), {"name": name})()


def test_day_plan_prefers_a_shared_configuration_over_each_tasks_best():
    # task 1's best is chest SS, but back SS also works; task 2 works only on the back
    t1 = Solution(_Task("one"), [_cand("chest", ["strong"] * 2), _cand("back", ["strong"] * 2)],
                  None, [], [])
    t1.chosen = t1.candidates[0]
    t2 = Solution(_Task("two"), [_cand("back", ["strong"] * 2),
                                 _cand("back", ["strong", "strong", "lightweight"])], None, [], [])
    t2.chosen = t2.candidates[0]
    t3 = Solution(_Task("three"), [_cand("chest", ["strong"]), _cand("back", ["strong"] * 2)],
                  None, [], [])
    t3.chosen = t3.candidates[0]
    day = DaySpec(srlplan=1, name="d", tasks=["a", "b", "c"])
    dp = plan_day(day, [t1, t2, t3])
    assert [(s.candidate.placement, s.candidate.n) for s in dp.steps] == [
        ("back", 2), ("back", 2), ("back", 2)]
    assert dp.cost == 0.0


@pytest.mark.parametrize("move, swap, first, cost", [(0.1, 5.0, "chest", 0.1),
                                                     (5.0, 0.1, "back", 0.1)])
def test_day_plan_weighs_moves_against_module_swaps(move, swap, first, cost):
    t1 = Solution(_Task("one"), [_cand("chest", ["strong"] * 2),
                                 _cand("back", ["strong", "strong", "lightweight"])],
                  None, [], [])
    t2 = Solution(_Task("two"), [_cand("back", ["strong"] * 2)], None, [], [])
    for t in (t1, t2):
        t.chosen = t.candidates[0]
    day = DaySpec(srlplan=1, name="d", tasks=["a", "b"],
                  costs={"placement_change": move, "module_change": swap})
    dp = plan_day(day, [t1, t2])
    assert dp.steps[0].candidate.placement == first
    assert dp.cost == pytest.approx(cost)


def test_day_plan_reports_infeasible_tasks():
    t1 = Solution(_Task("one"), [_cand("chest", ["strong"], feasible=False)], None, [], [])
    dp = plan_day(DaySpec(srlplan=1, name="d", tasks=["a"]), [t1])
    assert dp.infeasible == ["one"] and dp.steps == []


def test_day_plan_rank_tie_break_never_outweighs_a_real_cost():
    # task 1: back (rank 2) needs no change for task 2; chest (rank 0) needs a move of 0.001.
    # A rank bonus of 1e-3 per place (0.002 here) must not buy the move.
    t1 = Solution(_Task("one"), [_cand("chest", ["strong"] * 2), _cand("leg-side", ["strong"] * 2),
                                 _cand("back", ["strong"] * 2)], None, [], [])
    t2 = Solution(_Task("two"), [_cand("back", ["strong"] * 2)], None, [], [])
    for t in (t1, t2):
        t.chosen = t.candidates[0]
    day = DaySpec(srlplan=1, name="d", tasks=["a", "b"],
                  costs={"placement_change": 0.001, "module_change": 1.0})
    dp = plan_day(day, [t1, t2])
    assert [s.candidate.placement for s in dp.steps] == ["back", "back"]
    assert dp.cost == 0.0


@pytest.mark.parametrize("yaw0, turn, heading", [(300.0, 135.0, 75.0), (-300.0, -135.0, -75.0),
                                                 (0.0, 90.0, 90.0), (90.0, 90.0, -180.0)])
def test_suggested_stance_heading_is_within_the_schema_bounds(yaw0, turn, heading):
    from types import SimpleNamespace

    import yaml

    from srlplan.planner.suggest import _describe_move

    ev = SimpleNamespace(spec=SimpleNamespace(stance=Stance(xyz_m=(0.2, 0.0, 0.0), yaw_deg=yaw0)))
    text = _describe_move(ev, 0.1, 0.0, turn)
    stance = Stance.model_validate(yaml.safe_load(text.split("(stance: ")[1][:-1]))
    assert stance.yaw_deg == pytest.approx(heading)
    assert stance.xyz_m == pytest.approx((0.3, 0.0, 0.0))


# --------------------------------------------------------------- coverage ----
class _HalfSpaces:
    """A stand-in WorkspaceSet in W: R = {x > 0.5}, H = {y > 0}, V = {z > 1}, and the
    other sets by Eq. 2."""

    ratios = {"w_C": 0.5, "w_EV": 0.25, "w_ENV": 0.25}

    def contains(self, name, pts):
        r, h, v = pts[:, 0] > 0.5, pts[:, 1] > 0.0, pts[:, 2] > 1.0
        return {"H": h, "R": r, "V": v, "A": r | h, "C": r & h, "E_NV": r & ~h & ~v}[name]


def test_coverage_is_the_share_of_the_region_volume_with_the_stance_applied(tmp_path):
    from srlplan.planner.load import LoadedTask
    from srlplan.planner.schema import TaskSpec
    from srlplan.planner.evaluate import Evaluator

    spec = TaskSpec.model_validate({
        "srlplan": 1, "name": "t",
        # the wearer stands at x = 0.5 of the task frame, facing +y (yaw 90 deg), so
        # x_W = y_T and y_W = 0.5 - x_T
        "stance": {"xyz_m": [0.5, 0.0, 0.0], "yaw_deg": 90.0},
        "regions": [
            # task frame: x_T in [0.4, 0.8], y_T in [0.4, 0.8]  ->  x_W in [0.4, 0.8],
            # y_W in [-0.3, 0.1], z 0.8-1.2
            {"name": "nc", "kind": "non-collaborative", "frame": "task",
             "shape": {"type": "box", "center_m": [0.6, 0.6, 1.0], "size_m": [0.4, 0.4, 0.4]}},
            # wearer frame, not moved: x_W in [0.4, 0.8], y_W in [0.1, 0.5]
            {"name": "co", "kind": "collaborative", "frame": "wearer",
             "shape": {"type": "box", "center_m": [0.6, 0.3, 1.0], "size_m": [0.4, 0.4, 0.4]}}]})
    task = LoadedTask(spec=spec, source="t.yaml", base_dir=tmp_path, body=None)
    ev = Evaluator(task, workspace_fn=lambda body, placement, modules, specs: _HalfSpaces())
    c = ev.evaluate("chest", ("strong",))
    nc, co = c.per_region["nc"], c.per_region["co"]
    assert nc["R"] == pytest.approx(0.75, abs=0.03)             # x_W > 0.5
    assert nc["H"] == pytest.approx(0.25, abs=0.03)             # y_W > 0
    assert nc["A"] == pytest.approx(1 - 0.25 * 0.75, abs=0.03)
    assert nc["E_NV"] == pytest.approx(0.75 * 0.75 * 0.5, abs=0.03)
    assert co["H"] == 1.0 and co["C"] == pytest.approx(0.75, abs=0.03)
    assert c.coverage_TNC_in_R == nc["R"] and c.coverage_TC_in_C == co["C"]
    assert c.coverage_T_in_A == min(nc["A"], co["A"])
    assert c.separation == pytest.approx(1 - nc["H"])
    assert not c.feasible and len(c.failures) == 3              # T_C in C, T in A, T_NC in R


_PLACES = ("chest", "back", "leg-front", "leg-side")
_STACKS = (("strong",), ("strong", "strong"), ("strong", "lightweight"),
           ("strong", "strong", "lightweight"))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.lists(st.tuples(st.sampled_from(_PLACES), st.sampled_from(_STACKS)),
                         min_size=1, max_size=4), min_size=1, max_size=4),
       st.sampled_from([0.001, 0.5, 1.0, 3.0]), st.sampled_from([0.001, 0.5, 1.0, 2.0]))
def test_day_plan_equals_brute_force_lexicographic_optimum(layers, move, swap):
    """The networkx two-pass search gives exactly the brute-force optimum of
    (reconfiguration cost, rank sum) over every sequence of feasible candidates."""
    import itertools

    sols = []
    for i, layer in enumerate(layers):
        cands = [_cand(p, list(m)) for p, m in layer]
        sols.append(Solution(_Task(f"t{i}"), cands, cands[0], [], []))
    day = DaySpec(srlplan=1, name="d", tasks=[f"t{i}" for i in range(len(layers))],
                  costs={"placement_change": move, "module_change": swap})
    dp = plan_day(day, sols)

    def cost(seq):
        total = 0.0
        for (pa, ma), (pb, mb) in zip(seq, seq[1:]):
            removed, added = module_changes(tuple(ma), tuple(mb))
            total += move * (pa != pb) + swap * (removed + added)
        return total

    def key(seq):
        return round(cost([c for _, c in seq]), 9), sum(j for j, _ in seq)

    best = min(itertools.product(*[list(enumerate(layer)) for layer in layers]), key=key)
    # the chosen sequence: candidate indices from the solutions' candidate lists
    chosen = [(next(j for j, c in enumerate(sol.candidates) if c is s.candidate),
               (s.candidate.placement, list(s.candidate.modules)))
              for sol, s in zip(sols, dp.steps)]
    assert key(chosen) == key(best)      # ties in both may be broken either way
    assert dp.cost == pytest.approx(cost([c for _, c in best]))
