"""The 3-D pages (srlplan.view) as a person sees them: written by the CLI, opened in Debian's
headless Chromium (tests/browser.py, DevTools protocol over a pipe), read back from the
page, clicked, and photographed.

Set ``SRLPLAN_SCREENSHOTS=DIR`` to keep the screenshots for a look.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from browser import Browser, keep_screenshot as _keep, pixels_near, png_stats
from srlplan.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
MODULE_BLUE = "#3d5a80"


@pytest.fixture(scope="module")
def browser():
    with Browser() as b:
        yield b


def _scene(page_path: Path) -> dict:
    text = page_path.read_text()
    marker = '<script type="application/json" id="scene-data">'
    start = text.index(marker) + len(marker)
    return json.loads(text[start:text.index("</script>", start)])


def _legend(page) -> dict:
    return page.evaluate("""Object.fromEntries([...document.querySelectorAll('#legend tbody tr')]
        .map(tr => [tr.dataset.class, {volume: Number(tr.dataset.volumeL),
                                       text: tr.children[2].textContent,
                                       shown: Number(tr.children[4].textContent)}]))""")


def _select(page, placement: str, n: int) -> None:
    page.evaluate(f"""(() => {{ const p = document.getElementById('placement');
        p.value = {json.dumps(placement)}; p.dispatchEvent(new Event('change'));
        const s = document.getElementById('n'); s.value = '{n}';
        s.dispatchEvent(new Event('change')); }})()""")
    page.wait_for(f"document.getElementById('status').dataset.config === '{placement}/{n}'")


def _no_errors(page) -> None:
    assert page.console_errors() == []
    assert page.evaluate("document.getElementById('status').dataset.errors") == "0"
    assert page.evaluate("document.getElementById('errors').hidden") is True
    # self-contained: the page itself is the only thing it loads
    assert all(u.startswith(("file:", "data:")) for u in page.requests()), page.requests()


def test_analyze_view_in_chromium(browser, tmp_path, capsys):
    page_path = tmp_path / "view.html"
    code = main(["analyze", "--json", "--placements", "chest,back", "--modules", "2-3",
                 "--view", str(page_path)])
    out, err = capsys.readouterr()
    assert code == 0
    assert f"3-D view written: {page_path}" in err and "opens at chest, n = 3" in err
    rows = {(r["placement"], r["n"]): r for r in json.loads(out)["rows"]}

    page = browser.open(page_path)
    assert page.evaluate("document.title") == "srlplan analyze: body average"
    assert page.evaluate("[...document.getElementById('placement').options].map(o => o.value)") \
        == ["chest", "back"]
    assert page.evaluate("[...document.getElementById('n').options].map(o => o.value)") == ["2", "3"]
    assert page.evaluate("document.getElementById('status').dataset.config") == "chest/3"

    # the legend reports the analysis' volumes (analyze --json, m^3) in litres
    for placement, n in (("chest", 3), ("back", 2)):
        if (placement, n) != ("chest", 3):
            _select(page, placement, n)
        legend = _legend(page)
        assert set(legend) == {"C", "E_V", "E_NV"}
        for cls, row in legend.items():
            assert row["volume"] == pytest.approx(1e3 * rows[(placement, n)]["volumes"][cls],
                                                  abs=2e-3), (placement, n, cls)
            assert row["text"].endswith(" L")
        assert page.evaluate("document.getElementById('config-line').textContent") == \
            f"body average, arm on the {placement}, n = {n} ({', '.join(['strong'] * n)})"
    # back n = 2: the arm works out of sight only (paper: the fondue scenario)
    assert legend["E_NV"]["volume"] > 0 and legend["C"]["volume"] == 0
    assert legend["E_NV"]["shown"] > 100

    _select(page, "chest", 3)
    shot = page.screenshot()
    _keep(shot, tmp_path, "analyze-chest-3.png")
    st = png_stats(shot)
    assert st["shape"][:2] == (900, 1400)
    assert st["non_background"] > 0.10 and st["colours"] > 50
    c_pixels = pixels_near(st["image"], "#2a9d8f")
    assert c_pixels > 200                                   # C's cloud is drawn
    assert pixels_near(st["image"], MODULE_BLUE, 60) > 30   # the arm's plates are drawn

    # unticking C in the legend takes its cloud off the picture
    page.evaluate("document.querySelector('#legend tr[data-class=\"C\"] input').click()")
    page.wait_for("document.getElementById('status').dataset.points === "
                  "String([...document.querySelectorAll('#legend tbody tr')].slice(1)"
                  ".reduce((s, tr) => s + Number(tr.children[4].textContent), 0))")
    without = png_stats(page.screenshot())
    assert pixels_near(without["image"], "#2a9d8f") < 0.2 * c_pixels
    _no_errors(page)


@pytest.fixture(scope="module")
def cup_plan(tmp_path_factory):
    d = tmp_path_factory.mktemp("cup")
    proc = subprocess.run([sys.executable, "-m", "srlplan", "solve", str(ROOT / "tasks" / "cup.yaml"),
                           "--out", str(d / "plan.yaml"), "--json"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return d / "plan.yaml", json.loads(proc.stdout)


def test_plan_view_in_chromium(browser, cup_plan, tmp_path, capsys):
    plan, solved = cup_plan
    page_path = tmp_path / "cup.html"
    code = main(["view", str(plan), "--out", str(page_path)])
    out, _ = capsys.readouterr()
    assert code == 0 and f"3-D view written: {page_path} (chest, n = 2; cup-hold" in out
    page = browser.open(page_path)
    assert page.evaluate("document.title") == "srlplan plan: cup"
    assert page.evaluate("[...document.getElementById('placement').options].map(o => o.value)") == ["chest"]
    assert page.evaluate("[...document.getElementById('n').options].map(o => o.value)") == ["2"]
    regions = page.evaluate("""[...document.querySelectorAll('#regions tbody tr')].map(tr =>
        ({name: tr.dataset.region, share: Number(tr.dataset.share), text: tr.children[4].textContent}))""")
    chosen = solved["chosen"]
    best = next(c for c in solved["candidates"] if c["placement"] == chosen["placement"]
                and c["modules"] == chosen["modules"])
    assert [r["name"] for r in regions] == ["cup-hold"]
    # the page's own sample agrees with the solver's coverage of T_NC in R
    assert regions[0]["share"] == pytest.approx(best["coverage_TNC_in_R"], abs=0.02)
    assert regions[0]["text"] == f"{100 * regions[0]['share']:.1f} %"
    assert "chest, n = 2, autonomous" in page.evaluate("document.getElementById('plan-line').textContent")
    assert "reaching for cup-hold" in page.evaluate("document.getElementById('arm-line').textContent")
    shot = page.screenshot()
    _keep(shot, tmp_path, "plan-cup.png")
    st = png_stats(shot)
    assert st["non_background"] > 0.10
    scene = _scene(page_path)
    assert pixels_near(st["image"], scene["regions"][0]["colour"], 40) > 30  # region drawn, covered
    assert pixels_near(st["image"], MODULE_BLUE, 60) > 30
    _no_errors(page)


def test_hostile_names_stay_text(browser, tmp_path):
    """A task or body name is user text: it is shown, never run as markup or script."""
    from srlplan.body import load_body
    from srlplan.view.page import write_page
    from srlplan.view.scene import workspace_scene
    from srlplan.workspace import workspace_set

    body = load_body("average")
    evil = "</script><script>window.pwned=1</script><b>[red]x[/red]</b> & \u2028"
    scene = workspace_scene(body, [workspace_set(body, "chest", ("strong",))], evil)
    path = write_page(tmp_path / "evil.html", scene)
    page = browser.open(path)
    assert page.evaluate("document.getElementById('title').textContent") == evil
    assert page.evaluate("window.pwned === undefined") is True
    _no_errors(page)


def test_the_drawn_arm_is_the_kinematic_arm():
    """Each module is drawn from its mid-joints and mirrored plate; the mirrored top face
    centre must be where the closed-form kinematics put the next module, and every leg
    link must keep its length."""
    from srlplan.body import load_body
    from srlplan.modules.resolve import resolve_modules
    from srlplan.view.scene import arm_drawing
    from srlplan.workspace.sets import placement_pose

    specs = resolve_modules(["strong", "lightweight", "strong"])
    T = placement_pose(load_body("average"), "chest")
    rng = np.random.default_rng(3)
    for _ in range(5):
        lo, hi = specs[0].theta_min, specs[0].theta_max
        theta = lo + (hi - lo) * rng.random((3, 3))
        d = arm_drawing(specs, theta, T)
        np.testing.assert_allclose(d["top_centres"], d["frames"][:, :3, 3], atol=1e-9)
        for spec, legs in zip(specs, d["legs"]):
            lengths = np.linalg.norm(np.diff(legs, axis=1), axis=2)
            np.testing.assert_allclose(lengths, spec.link, rtol=1e-9)
        assert np.allclose(d["plates"][0, 0, :6].mean(axis=0), T[:3, 3])
