"""Hostile and huge task files through `srlplan solve` (issue 9 item 4): every one gets an
answer or exit 2 with one bounded line; user strings print literally on every output path.
Timings of the large cases are in benchmarks/large_inputs.py, not here."""

import json
import re

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from srlplan.cli.main import main

CUP = {"type": "cylinder", "center_m": [0.40, 0.0, 1.30], "radius_m": 0.04, "height_m": 0.06}


def _task(name="t", regions=None, **extra):
    return {"srlplan": 1, "name": name,
            "regions": regions or [{"name": "cup", "kind": "non-collaborative", "shape": CUP,
                                    "payload_kg": 0.2}],
            "constraints": {"placements": ["chest"], "inventory": {"strong": 2}}, **extra}


def _run(capsys, *args):
    rc = main(["solve", *map(str, args)])
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err and "internal error" not in cap.err, cap.err
    return rc, cap.out, cap.err


def _error_line(capsys, path) -> str:
    rc, out, err = _run(capsys, path)
    assert rc == 2 and out == ""
    assert err.startswith("error: ") and err.count("\n") == 1
    return err


def alias_bomb(levels: int = 10, width: int = 9) -> str:
    """A 'billion laughs' document: ``name`` expands to width**levels scalars."""
    lines = ["srlplan: 1", "a0: &a0 [" + ", ".join(["lol"] * width) + "]"]
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    lines += [f"name: *a{levels - 1}", "regions: []"]
    return "\n".join(lines) + "\n"


def test_alias_bomb_in_a_name_field_is_rejected(tmp_path, capsys):
    p = tmp_path / "bomb.yaml"
    p.write_text(alias_bomb())
    assert len(p.read_bytes()) < 800                      # the file: 716 bytes
    err = _error_line(capsys, p)
    assert "expands to more than 1,000,000 YAML nodes" in err and len(err) < 400


def test_bomb_just_under_the_node_limit_still_echoes_a_bounded_value(tmp_path, capsys):
    # 2 x 8**6 = 524k scalars: allowed by the bounds, wrong for `name: str`; the message
    # must quote a few items, not the half-million (or the whole shared graph)
    p = tmp_path / "bomb6.yaml"
    p.write_text(alias_bomb(levels=6, width=8))
    err = _error_line(capsys, p)
    assert "[name]" in err and len(err) < 400


@pytest.mark.parametrize("text, needle", [
    ("a: &a [*a]\n", "recursive alias"),
    ("x: " + "[" * 70 + "]" * 70 + "\n", "nesting deeper than 64"),
    ("x: &x [1]\ny: [" + ", ".join(["*x"] * 1500) + "]\n", "1,500 alias uses"),
])
def test_recursion_depth_and_alias_count_are_bounded(tmp_path, capsys, text, needle):
    p = tmp_path / "t.yaml"
    p.write_text(text)
    assert needle in _error_line(capsys, p)


def test_huge_file_is_refused_by_its_size_before_parsing(tmp_path, capsys):
    p = tmp_path / "big.yaml"
    with p.open("wb") as fh:                    # sparse: 50 MB without writing them
        fh.truncate(50_000_000)
    err = _error_line(capsys, p)
    assert "47.7 MiB" in err and "up to 8 MiB" in err and "docs/tasks.md" in err


def test_too_many_points_is_a_located_limit(tmp_path, capsys, monkeypatch):
    import srlplan.planner.load as load

    monkeypatch.setattr(load, "MAX_POINTS", 50)
    pts = (np.array([0.40, 0.0, 1.30]) + 0.01 * np.random.default_rng(0).random((51, 3)))
    p = tmp_path / "pts.yaml"
    p.write_text(yaml.safe_dump(_task(regions=[{"name": "cloud", "kind": "non-collaborative",
                                                 "shape": {"type": "points",
                                                           "points_m": pts.tolist()}}])))
    err = _error_line(capsys, p)
    assert "[regions.0.shape.points_m] 51 points; a points region holds up to 50" in err


def test_long_values_are_cut_in_error_messages(tmp_path, capsys):
    t = _task()
    t["regions"][0]["payload_kg"] = "x" * 100_000          # not a number
    t["constraints"]["placements"] = ["chest"]
    t["body"] = "average"
    p = tmp_path / "long.yaml"
    p.write_text(yaml.safe_dump(t))
    err = _error_line(capsys, p)
    assert "[regions.0.payload_kg]" in err and len(err) < 400
    t = _task()
    t["constraints"]["placements"] = ["p" * 5000 + "\x1b[2J"]   # echoed by our own validator
    p.write_text(yaml.safe_dump(t))
    err = _error_line(capsys, p)
    assert "unknown placement" in err and len(err) < 1000 and "\x1b" not in err


def test_a_day_file_inside_a_day_file_says_they_cannot_nest(tmp_path, capsys):
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(_task()))
    (tmp_path / "inner.yaml").write_text(yaml.safe_dump({"srlplan": 1, "name": "in",
                                                         "tasks": ["t.yaml"]}))
    (tmp_path / "outer.yaml").write_text(yaml.safe_dump({"srlplan": 1, "name": "out",
                                                         "tasks": ["t.yaml", "inner.yaml"]}))
    err = _error_line(capsys, tmp_path / "outer.yaml")
    assert "outer.yaml:5: [tasks.1]" in err and "day files cannot nest" in err


def test_a_20k_face_mesh_region_is_solved(tmp_path, capsys):
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=5, radius=0.04)
    assert len(ball.faces) == 20480
    ball.export(tmp_path / "ball.stl")
    t = _task(regions=[{"name": "ball", "kind": "non-collaborative", "payload_kg": 0.2,
                        "shape": {"type": "mesh", "file": "ball.stl",
                                  "xyz_m": [0.40, 0.0, 1.30]}}])
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(t))
    rc, out, _ = _run(capsys, tmp_path / "m.yaml", "--json")
    d = json.loads(out)
    assert rc == 0 and (d["chosen"]["placement"], d["chosen"]["n"]) == ("chest", 2)


def test_mesh_containment_matches_the_exact_ball_and_trimesh(tmp_path):
    import trimesh

    from srlplan.planner.regions import MeshIndex

    rng = np.random.default_rng(3)
    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    pts = rng.uniform(-0.06, 0.06, (4000, 3))
    r = np.linalg.norm(pts, axis=1)
    far = np.abs(r - 0.05) > 2e-4            # the facets lie within 1.2e-4 of the sphere
    got = MeshIndex(ball.vertices, ball.faces).contains(pts)
    assert np.array_equal(got[far], r[far] < 0.05)
    for mesh in (trimesh.creation.torus(0.1, 0.03), trimesh.creation.box((0.1, 0.2, 0.05))):
        p = rng.uniform(-0.2, 0.2, (3000, 3))
        assert np.array_equal(MeshIndex(mesh.vertices, mesh.faces).contains(p), mesh.contains(p))


# ---------------------------------------------------------------- markup ----
NAMES = st.lists(st.sampled_from(list("[]/\\b:=# ") + ["[/]", "[bold]", "[red]x[/red]", "\x1b",
                                                         "\n", "é", "nm", "\\["]),
                 min_size=1, max_size=6).map("".join).filter(lambda s: s.strip() != "")


@settings(max_examples=12, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(task=NAMES, region=NAMES, day=NAMES)
def test_names_print_literally_through_every_output(tmp_path_factory, capsys, monkeypatch,
                                                    task, region, day):
    from srlplan.errors import printable

    monkeypatch.setenv("COLUMNS", "400")
    d = tmp_path_factory.mktemp("names")
    t = _task(name=task, regions=[{"name": region, "kind": "non-collaborative", "shape": CUP,
                                   "payload_kg": 0.2}])
    (d / "t.yaml").write_text(yaml.safe_dump(t))
    (d / "day.yaml").write_text(yaml.safe_dump({"srlplan": 1, "name": day, "tasks": ["t.yaml"]}))
    for args in ([d / "t.yaml"], [d / "t.yaml", "--explain"], [d / "day.yaml"]):
        rc, out, err = _run(capsys, *args)
        assert rc == 0, err
        assert "\x1b" not in out
        for name in ([task] if len(args) == 1 and "day" not in str(args[0]) else []) + \
                ([region] if "--explain" in args else []) + \
                ([day, task] if "day" in str(args[0]) else []):
            assert printable(name) in out, (name, out)
    rc, out, _ = _run(capsys, d / "t.yaml", "--json")
    assert json.loads(out)["task"] == task
    # and in an error message: the unknown placement is echoed literally, on one line
    t["constraints"]["placements"] = [region]
    (d / "bad.yaml").write_text(yaml.safe_dump(t))
    rc, out, err = _run(capsys, d / "bad.yaml")
    assert rc == 2 and err.count("\n") == 1 and "\x1b" not in err
    assert re.sub(r"\s", "", printable(repr(region))) in re.sub(r"\s", "", err)
