"""The reports (srlplan.view.report) as a person reads them: `srlplan solve TASK --report`
and `srlplan report run.jsonl`, opened in Debian's headless Chromium (tests/browser.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from browser import Browser, keep_screenshot as _keep, png_stats
from srlplan.cli.main import main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def browser():
    with Browser() as b:
        yield b


def _images_loaded(page, ids):
    return page.evaluate("[" + ",".join(
        f"document.getElementById('{i}').naturalWidth" for i in ids) + "]")


def _clean(page):
    assert page.console_errors() == []
    assert all(u.startswith(("file:", "data:", "about:")) for u in page.requests()), page.requests()


def test_solve_report(browser, tmp_path, capsys):
    report = tmp_path / "fondue.html"
    code = main(["solve", str(ROOT / "tasks" / "fondue.yaml"), "--json", "--report", str(report)])
    out, err = capsys.readouterr()
    assert code == 0 and f"report written to {report}" in err
    solved = json.loads(out)                       # stdout stays one JSON object
    page = browser.open(report, ready="document.readyState === 'complete'")
    assert page.evaluate("document.title") == "srlplan solve: fondue"
    verdict = page.evaluate("document.getElementById('verdict').textContent")
    assert verdict == "Wear the arm on the back with n = 2 modules (strong, strong), autonomous control."
    reasons = page.evaluate("[...document.querySelectorAll('#reasons li')].map(li => li.textContent)")
    assert any(r.startswith("autonomy rule: non-collaborative: T_NC in E_NV") for r in reasons)
    rows = page.evaluate("""[...document.querySelectorAll('#candidates tbody tr')].map(tr =>
        ({chosen: tr.classList.contains('chosen'), feasible: tr.dataset.feasible === '1',
          cells: [...tr.children].map(td => td.textContent)}))""")
    assert len(rows) == len(solved["candidates"])
    assert [r["feasible"] for r in rows] == [c["feasible"] for c in solved["candidates"]]
    chosen = [r for r in rows if r["chosen"]]
    assert len(chosen) == 1 and chosen[0]["cells"][1:4] == ["back", "2", "strong, strong"]
    region = page.evaluate("""[...document.querySelectorAll('#regions tbody tr')].map(tr =>
        [...tr.children].map(td => td.textContent))""")
    assert region == [["stirring", "non-collaborative", "0.10", "0.0 %", "100.0 %", "100.0 %",
                       "100.0 %", "0.0 %"]]
    assert all(w > 300 for w in _images_loaded(page, ["fig2b", "fig2c"]))
    # the plan's 3-D page inside the report draws and reports the chosen configuration
    page.wait_for("(() => { const d = document.getElementById('view').contentDocument;"
                  " return d && d.getElementById('status') &&"
                  " d.getElementById('status').dataset.ready === '1'; })()")
    assert page.evaluate("document.getElementById('view').contentDocument"
                         ".getElementById('status').dataset.config") == "back/2"
    shot = page.screenshot()
    _keep(shot, tmp_path, "solve-report.png")
    st = png_stats(shot)
    assert st["non_background"] > 0.05 and st["colours"] > 20
    _clean(page)


def test_infeasible_solve_report_says_what_to_change(browser, tmp_path, capsys):
    report = tmp_path / "shelf.html"
    code = main(["solve", str(ROOT / "tasks" / "high_shelf.yaml"), "--json", "--report", str(report)])
    solved = json.loads(capsys.readouterr().out)
    assert code == 1 and report.is_file()
    page = browser.open(report, ready="document.readyState === 'complete'")
    assert page.evaluate("document.getElementById('verdict').textContent") == "No feasible configuration."
    assert page.evaluate("[...document.querySelectorAll('#suggestions li')].map(li => li.textContent)") \
        == solved["suggestions"] and solved["suggestions"]
    assert page.evaluate("document.getElementById('view')") is None   # no plan, no 3-D view
    _clean(page)


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    plan, log = d / "plan.yaml", d / "run.jsonl"
    for args in (["solve", str(ROOT / "tasks" / "cup.yaml"), "--out", str(plan)],
                 ["run", str(plan), "--hardware", "sim", "--duration", "0.5", "--no-realtime",
                  "--log", str(log), "--json"]):
        proc = subprocess.run([sys.executable, "-m", "srlplan", *args], capture_output=True,
                              text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
    return log, json.loads(proc.stdout[proc.stdout.index("{"):])


def test_run_report(browser, run_log, capsys):
    log, summary = run_log
    assert main(["report", str(log)]) == 0
    out = capsys.readouterr().out
    page_path = log.with_name("run.report.html")
    assert out.strip() == f"report written: {page_path} ({summary['ticks']} ticks)"
    page = browser.open(page_path, ready="document.readyState === 'complete'")
    assert page.evaluate("document.getElementById('verdict').textContent") == \
        f"{summary['ticks']} ticks, stopped by duration"
    errs = dict(page.evaluate("[...document.querySelectorAll('#task-errors tbody tr')]"
                              ".map(tr => [tr.dataset.task, tr.children[1].textContent])"))
    assert errs == {k: f"{v:.4g}" for k, v in summary["max_task_error"].items()}
    events = dict(page.evaluate("[...document.querySelectorAll('#safety tbody tr')]"
                                ".map(tr => [tr.dataset.kind, Number(tr.children[1].textContent)])"))
    assert events == summary["safety_events"]
    assert "lockstep: no deadlines" in page.evaluate("document.body.textContent")
    assert all(w > 300 for w in _images_loaded(page, ["fig-joints", "fig-task-errors", "fig-safety"]))
    shot = page.screenshot()
    _keep(shot, log.parent, "run-report.png")
    st = png_stats(shot)   # text, tables and three plots on a light page
    assert st["non_background"] > 0.02 and st["colours"] > 50
    _clean(page)


@pytest.mark.parametrize("content, words, line", [
    (None, "this looks like YAML", 1),
    ('{"type": "header", "srlplan_log": 1}\n{"type": "tick", "t": 0.0, "measured"\n',
     "not a JSON line", 2),
    ('{"type": "tick"}\n', "header record", 1),
    ("", "empty", None),
    ('{"type": "header", "srlplan_log": 1}\n{"type": "tick", "t": 0, "measured": {"theta": 3}}\n',
     "measured.theta", 2),
])
def test_bad_logs_are_located_errors(tmp_path, capsys, content, words, line):
    path = ROOT / "tasks" / "cup.yaml" if content is None else tmp_path / "bad.jsonl"
    if content is not None:
        path.write_text(content)
    code = main(["report", str(path), "--out", str(tmp_path / "r.html")])
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and words in err and str(path) in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    if line is not None:
        assert f":{line}" in err
    assert not (tmp_path / "r.html").exists()
