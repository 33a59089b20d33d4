"""Answers that depend on geometry only (issue 9 item 3) and tables readable at 80 and
100 columns (item 5), through the CLI on generated files."""

import json
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from srlplan.cli.main import main

TASKS = Path(__file__).resolve().parents[1] / "tasks"
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                      HealthCheck.too_slow])


def _fondue(radius=0.06, names=("stirring",)):
    t = yaml.safe_load((TASKS / "fondue.yaml").read_text())
    t["regions"][0]["shape"]["radius_m"] = radius
    t["constraints"]["placements"] = ["back", "chest"]
    extra = {"name": "", "kind": "non-collaborative", "frame": "task",
             "shape": {"type": "sphere", "center_m": [0.05, 0.02, 1.25], "radius_m": 0.02}}
    regions = [t["regions"][0]] + [dict(extra) for _ in names[1:]]
    for r, n in zip(regions, names):
        r["name"] = n
    t["regions"] = regions
    return t


def _answer(capsys, tmp_path, task):
    p = tmp_path / "task.yaml"
    p.write_text(yaml.safe_dump(task))
    rc = main(["solve", str(p), "--json"])
    d = json.loads(capsys.readouterr().out)
    d.pop("task")
    return rc, d


@settings(max_examples=6, **SETTINGS)
@given(names=st.lists(st.text(st.characters(codec="utf-8", exclude_categories=["Cs"]),
                              min_size=1, max_size=10), min_size=2, max_size=2, unique=True),
       swap=st.booleans())
def test_renaming_or_reordering_regions_never_changes_the_answer(tmp_path_factory, capsys,
                                                                 names, swap):
    tmp = tmp_path_factory.mktemp("rename")
    base = _answer(capsys, tmp, _fondue(names=("stirring", "fork")))
    assert base[0] == 0
    t = _fondue(names=names)
    if swap:
        t["regions"].reverse()
    assert _answer(capsys, tmp, t) == base


def test_fondue_at_six_centimetres_answers_the_same_for_stir_and_stirring(tmp_path, capsys):
    # the case: renaming "stirring" -> "stir" flipped back n = 2 to back n = 3
    a = _answer(capsys, tmp_path, _fondue(names=("stirring",)))
    b = _answer(capsys, tmp_path, _fondue(names=("stir",)))
    assert a == b and a[0] == 0


def _points_task(inside: int, outside: int, tol: float):
    import numpy as np

    rng = np.random.default_rng(1)
    cup = np.array([0.40, 0.0, 1.30]) + rng.uniform(-0.02, 0.02, (inside, 3))
    far = np.array([3.0, 3.0, 3.0]) + rng.uniform(-0.02, 0.02, (outside, 3))
    return {"srlplan": 1, "name": "edge",
            "regions": [{"name": "cloud", "kind": "non-collaborative", "shape": {
                "type": "points", "points_m": np.vstack([cup, far]).tolist()}}],
            "constraints": {"placements": ["chest"], "inventory": {"strong": 2},
                            "coverage_tolerance": tol}}


@pytest.mark.parametrize("inside, outside, tol, feasible", [(96, 4, 0.955, True),
                                                            (95, 5, 0.955, False)])
def test_borderline_coverage_is_flagged_in_json_table_and_explain(tmp_path, capsys,
                                                                  monkeypatch, inside, outside,
                                                                  tol, feasible):
    monkeypatch.setenv("COLUMNS", "100")
    p = tmp_path / "edge.yaml"
    p.write_text(yaml.safe_dump(_points_task(inside, outside, tol)))
    rc = main(["solve", str(p), "--json"])
    d = json.loads(capsys.readouterr().out)
    chest2 = [c for c in d["candidates"] if c["n"] == 2][0]
    assert chest2["feasible"] is feasible and rc == (0 if feasible else 1)
    assert "T in A" in chest2["borderline"] and "T_NC in R" in chest2["borderline"]
    if feasible:
        assert "T in A" in d["chosen"]["borderline"]
    main(["solve", str(p), "--explain"])
    out = capsys.readouterr().out
    assert ("yes*" if feasible else "no*") in out and "*: borderline" in out
    assert "chest n=2 [strong, strong]: T in A, T_NC in R within 1 percentage" \
        in " ".join(out.split())
    # a clear answer is not flagged
    p.write_text(yaml.safe_dump(_points_task(100, 0, tol)))
    main(["solve", str(p), "--json"])
    assert all(c["borderline"] == [] for c in json.loads(capsys.readouterr().out)["candidates"]
               if c["n"] == 2)


@pytest.mark.parametrize("columns", [80, 100])
def test_solve_and_analyze_fit_the_terminal(capsys, monkeypatch, columns):
    monkeypatch.setenv("COLUMNS", str(columns))
    main(["solve", str(TASKS / "floor_pick.yaml"), "--explain"])
    out = capsys.readouterr().out
    assert max(map(len, out.splitlines())) <= columns
    header = next(line for line in out.splitlines() if "placement" in line and "#" in line)
    assert header.split()[:3] == ["#", "placement", "n"]
    assert "leg-front" in out and "…" not in out          # nothing truncated
    main(["solve", str(TASKS / "day_kitchen.yaml")])
    out = capsys.readouterr().out
    assert max(map(len, out.splitlines())) <= columns and "…" not in out
    main(["analyze", "--placements", "chest,leg-front", "--modules", "1-2"])
    out = capsys.readouterr().out
    assert max(map(len, out.splitlines())) <= columns and "…" not in out
    for col in ("|H| m3", "|E_NV| m3", "r_e", "w_ENV", "rel.err", "leg-front"):
        assert col in out
