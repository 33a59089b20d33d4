"""Property-based robustness of `srlplan solve`: generated specs and random bytes give
exit 0, 1 or 2 with a message, never a traceback."""

import json

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from srlplan.cli.main import main

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                      HealthCheck.too_slow])

num = st.one_of(st.floats(-0.5, 2.0, allow_nan=False), st.integers(-1, 2),
                st.sampled_from([0.0, -0.0, 1e-9, float("nan"), float("inf")]), st.text(max_size=3))
vec = st.one_of(st.lists(num, min_size=3, max_size=3), st.lists(num, max_size=4), num)

shape = st.one_of(
    st.fixed_dictionaries({"type": st.just("box"), "center_m": vec, "size_m": vec}),
    st.fixed_dictionaries({"type": st.just("sphere"), "center_m": vec, "radius_m": num}),
    st.fixed_dictionaries({"type": st.just("cylinder"), "center_m": vec, "radius_m": num,
                           "height_m": num, "axis": vec}),
    st.fixed_dictionaries({"type": st.just("points"),
                           "points_m": st.lists(st.lists(num, min_size=3, max_size=3),
                                                max_size=3)}),
    st.fixed_dictionaries({"type": st.sampled_from(["mesh", "blob"]),
                           "file": st.sampled_from(["missing.stl", "", "task.yaml"])}),
)
region = st.fixed_dictionaries(
    {"name": st.sampled_from(["a", "b", ""]),
     "kind": st.sampled_from(["collaborative", "non-collaborative", "other"]),
     "frame": st.just("wearer"), "shape": shape},
    optional={"payload_kg": num, "colour": st.just("red"),
              "orientation": st.fixed_dictionaries({"tolerance_deg": num})})
spec = st.fixed_dictionaries(
    {"srlplan": st.sampled_from([1, 1, 1, 2, "1"]), "name": st.sampled_from(["t", ""]),
     "regions": st.lists(region, max_size=3)},
    optional={"body": st.sampled_from(["average", "nobody", "female-05"]),
              "constraints": st.fixed_dictionaries(
                  {}, optional={"placements": st.lists(st.sampled_from(
                      ["chest", "back", "leg-front", "leg-side", "elbow"]), max_size=3),
                      "inventory": st.dictionaries(st.sampled_from(["strong", "lightweight",
                                                                    "titanium"]),
                                                   st.integers(-1, 3), max_size=2),
                      "max_modules": st.integers(0, 4)}),
              "preferences": st.fixed_dictionaries(
                  {}, optional={"autonomy_bias": st.sampled_from(["manual", "autonomous",
                                                                  "none", "maybe"])})})


def _no_nan(token):
    raise AssertionError(f"non-standard JSON constant {token}")


def _check(rc, out, err):
    assert rc in (0, 1, 2)
    assert "Traceback" not in err and "Traceback" not in out
    if rc == 2:
        assert err.startswith("error: ") and err.count("\n") == 1
        assert out == ""
    else:
        d = json.loads(out, parse_constant=_no_nan)   # strict JSON: no NaN / Infinity
        assert (d["chosen"] is None) == (rc == 1)
        if rc == 1:   # infeasible: a change that works, or the reason no change can work
            inside = [m for m in d["diagnosis"] if "lies inside the wearer's body" in m]
            assert d["suggestions"] or inside, d["diagnosis"]


@settings(max_examples=30, **SETTINGS)
@given(spec)
def test_generated_specs(tmp_path_factory, capsys, data):
    p = tmp_path_factory.mktemp("fuzz") / "task.yaml"
    p.write_text(yaml.safe_dump(data, allow_unicode=True))
    rc = main(["solve", str(p), "--json"])
    cap = capsys.readouterr()
    _check(rc, cap.out, cap.err)


@settings(max_examples=60, **SETTINGS)
@given(st.binary(max_size=300))
def test_random_bytes(tmp_path_factory, capsys, blob):
    p = tmp_path_factory.mktemp("fuzz") / "task.yaml"
    p.write_bytes(blob)
    out = p.parent / "plan.yaml"
    rc = main(["solve", str(p), "--json", "--out", str(out)])
    cap = capsys.readouterr()
    _check(rc, cap.out, cap.err)
    assert rc != 2 or not out.exists()
    rc = main(["solve", str(p), "--day", "--json"])
    cap = capsys.readouterr()
    assert rc == 2 and cap.err.startswith("error: ") and "Traceback" not in cap.err


coord = st.tuples(st.floats(-0.6, 0.7), st.floats(-0.5, 0.5), st.floats(0.3, 1.8))
valid_region = st.fixed_dictionaries({
    "name": st.sampled_from(["a"]),
    "kind": st.sampled_from(["collaborative", "non-collaborative"]),
    "shape": st.one_of(
        st.builds(lambda c, r: {"type": "sphere", "center_m": list(c), "radius_m": r},
                  coord, st.floats(0.005, 0.08)),
        st.builds(lambda c, s: {"type": "box", "center_m": list(c), "size_m": list(s)},
                  coord, st.tuples(*[st.floats(0.005, 0.1)] * 3)),
        st.builds(lambda pts: {"type": "points", "points_m": [list(p) for p in pts]},
                  st.lists(coord, min_size=1, max_size=4))),
    "payload_kg": st.floats(0.0, 3.0)})


@settings(max_examples=15, **SETTINGS)
@given(valid_region, st.sampled_from(["manual", "autonomous", "none"]),
       st.lists(st.sampled_from(["chest", "back", "leg-front", "leg-side"]), min_size=1,
                max_size=4, unique=True))
def test_valid_specs_are_solved_or_explained(tmp_path_factory, capsys, reg, bias, placements):
    data = {"srlplan": 1, "name": "gen", "regions": [reg],
            "constraints": {"placements": placements},
            "preferences": {"autonomy_bias": bias}}
    p = tmp_path_factory.mktemp("fuzz") / "task.yaml"
    p.write_text(yaml.safe_dump(data))
    rc = main(["solve", str(p), "--json"])
    cap = capsys.readouterr()
    assert rc in (0, 1), cap.err
    _check(rc, cap.out, cap.err)
    d = json.loads(cap.out, parse_constant=_no_nan)
    assert {c["placement"] for c in d["candidates"]} == set(placements)
    if rc == 0:
        chosen = d["chosen"]
        best = [c for c in d["candidates"] if c["feasible"]][0]
        assert (best["placement"], best["modules"]) == (chosen["placement"], chosen["modules"])
        assert best["payload_margin_kg"] >= 0
        # never a stack that cannot hold itself, always within capacity / safety factor
        assert best["payload_capacity_kg"] > 0
        assert best["payload_allowed_kg"] >= reg["payload_kg"] - 1e-4
        assert best["payload_allowed_kg"] == pytest.approx(
            best["payload_capacity_kg"] / best["payload_safety_factor"], abs=2e-4)
        if reg["kind"] == "collaborative":
            assert chosen["autonomy"] == "manual"
