"""``srlplan analyze`` (srlplan/cli/analyze.py): JSON object, table, plots, view, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from srlplan.cli.main import main


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    # shared across this module's tests (and with the findings table): a warm cache
    monkeypatch.setenv("SRLPLAN_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "srlplan-cache"))


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_json_is_exactly_one_object(capsys):
    code, out, _ = run(capsys, "analyze", "--json", "--modules", "1-3")
    assert code == 0
    data = json.loads(out)  # the whole stdout is one JSON document
    assert set(data) == {"body", "method", "rows"}
    assert data["body"] == "average" and data["method"] == "volumetric"
    assert len(data["rows"]) == 4 * 3
    row = data["rows"][0]
    assert set(row) == {"placement", "n", "volumes", "r_e", "r_ev", "r_c", "w_C", "w_EV",
                        "w_ENV", "rel_error"}
    assert set(row["volumes"]) == {"H", "R", "A", "C", "E_V", "E_NV", "R_free"}
    assert {r["placement"] for r in data["rows"]} == {"chest", "back", "leg-front", "leg-side"}


def test_table_output(capsys):
    code, out, _ = run(capsys, "analyze", "--modules", "2", "--placements", "chest")
    assert code == 0 and "chest" in out and "w_C" in out


def test_paper_method_json(capsys):
    code, out, _ = run(capsys, "analyze", "--json", "--method", "paper", "--modules", "2",
                       "--placements", "back")
    assert code == 0
    row = json.loads(out)["rows"][0]
    assert row["w_ENV"] >= 0.98


def test_plots_and_view(capsys, tmp_path):
    code, out, _ = run(capsys, "analyze", "--json", "--modules", "1-3", "--plot",
                       str(tmp_path / "figs"), "--view", str(tmp_path / "scene.glb"))
    assert code == 0
    json.loads(out)
    for name in ("fig2b.png", "fig2c.png"):
        data = (tmp_path / "figs" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    import trimesh

    scene = trimesh.load(tmp_path / "scene.glb")
    names = set(scene.geometry)
    assert "body" in names and "arm" in names and "C" in names
    pts = np.vstack([g.vertices for k, g in scene.geometry.items() if k in ("C", "E_V", "E_NV")])
    assert len(pts) > 100


def test_html_view(capsys, tmp_path):
    code, _, _ = run(capsys, "analyze", "--json", "--modules", "2", "--placements", "leg-front",
                     "--view", str(tmp_path / "v.html"))
    assert code == 0
    assert "<html" in (tmp_path / "v.html").read_text()[:2000].lower()


@pytest.mark.parametrize("argv, where", [
    (["--modules", "3-1"], "--modules"),
    (["--modules", "0"], "--modules"),
    (["--modules", "11"], "--modules"),
    (["--modules", "two"], "--modules"),
    (["--placements", "chest,belly"], "--placements"),
    (["--method", "hull"], "--method"),
    (["--view", "scene.obj"], "--view"),
    (["--body", "no-such-body.yaml"], "no-such-body.yaml"),
])
def test_bad_input_exit_2_one_message(capsys, argv, where):
    code, out, err = run(capsys, "analyze", *argv)
    assert code == 2
    assert out == ""
    assert where in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("option, target", [
    ("--plot", "missing/parent"),          # parent of the folder cannot be made (a file)
    ("--plot", "a_file"),                  # a file where the folder should be
    ("--view", "missing/v.html"),
    ("--view", "missing/v.glb"),
])
def test_unwritable_outputs_exit_2_naming_the_option(capsys, tmp_path, option, target):
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "missing").write_text("a file, so nothing can be made below it")
    code, out, err = run(capsys, "analyze", "--modules", "1", "--placements", "chest",
                         option, str(tmp_path / target))
    assert code == 2, err
    assert option in err and "internal error" not in err and "Traceback" not in err


def test_incomplete_body_file(capsys, tmp_path):
    bad = tmp_path / "body.yaml"
    bad.write_text("name: broken\ndimensions:\n  stature_m: 1.7\n")
    code, out, err = run(capsys, "analyze", "--body", str(bad))
    assert code == 2 and out == ""
    assert str(bad) in err and "Traceback" not in err
