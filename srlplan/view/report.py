"""Reports people would rather look at: one self-contained HTML page each, figures drawn by
matplotlib and inlined as base64 PNG, no network at view time.

* :func:`solve_report` (``srlplan solve TASK --report FILE.html``): the chosen plan and why,
  the candidate table, each region's coverage, the Fig. 2B / 2C plots of the chosen
  placement and the plan's 3-D view (srlplan.view.page, in an iframe).
* :func:`run_report` (``srlplan report run.jsonl``): a run log (docs/runtime.md): the summary,
  task errors, safety events and joint traces over time.

Every user string goes through :func:`html.escape`.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from srlplan.errors import SrlplanInputError

MAX_LOG_BYTES = 512 * 1024 * 1024
"""A run log larger than this is refused (a 10 s run at 200 Hz writes about 3 MB)."""
MAX_PLOT_POINTS = 4000

_CSS = """
body { font: 14px/1.45 system-ui, sans-serif; color: #222; background: #fafaf7; margin: 0 auto;
       max-width: 1200px; padding: 16px 24px 48px; }
h1 { font-size: 22px; } h2 { font-size: 17px; margin-top: 28px; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 8px 0; font-size: 13px; }
th, td { border-bottom: 1px solid #e4e2dc; padding: 3px 8px; text-align: left; vertical-align: top; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
tr.chosen td { font-weight: 600; background: #eef6ee; }
.ok { color: #2b7a3d; } .no { color: #b3261e; }
img { max-width: 100%; border: 1px solid #e4e2dc; background: white; }
iframe { width: 100%; height: 720px; border: 1px solid #ccc; }
.verdict { font-size: 16px; padding: 8px 12px; border-radius: 4px; background: #eef6ee; }
.verdict.none { background: #fbeaea; }
"""


def _e(x: Any) -> str:
    return html.escape(str(x))


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.1f} %"


def page(title: str, body: str) -> str:
    """The shell of a report page (no script: a report is read, not run)."""
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; "
            "style-src 'unsafe-inline'; img-src data:; frame-src 'self' about:; "
            "script-src 'unsafe-inline'\">"
            f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>"
            f"<h1 id=\"title\">{_e(title)}</h1>{body}</body></html>\n")


def png_data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _img(png: bytes, alt: str, ident: str) -> str:
    return f'<figure><img id="{ident}" alt="{_e(alt)}" src="{png_data_uri(png)}"></figure>'


def _fig_png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    return buf.getvalue()


# ----------------------------------------------------------------------------- solve
def solve_report(sol, reasons: list[str], figures: dict[str, bytes], view_html: str | None,
                 source: str) -> str:
    """The page for a solved task. ``figures``: {"fig2b": png, "fig2c": png} of the chosen
    (or best) placement; ``view_html``: the plan's 3-D page, or None without a plan."""
    spec = sol.task.spec
    c = sol.chosen
    parts = [f'<p>task file <code>{_e(source)}</code>, body <code>{_e(sol.task.body.name)}</code>; '
             f"coverage needed: {spec.constraints.coverage_tolerance:.0%} of each region</p>"]
    if c is not None:
        parts.append(f'<p class="verdict" id="verdict">Wear the arm on the <b>{_e(c.placement)}</b> '
                     f"with n = <b>{c.n}</b> modules ({_e(', '.join(c.modules))}), "
                     f"<b>{_e(c.choice.autonomy)}</b> control.</p>")
    else:
        parts.append('<p class="verdict none" id="verdict">No feasible configuration.</p>')
    parts.append('<h2>Why</h2><ul id="reasons">' + "".join(f"<li>{_e(r)}</li>" for r in reasons)
                 + "</ul>")
    if c is None and sol.suggestions:
        parts.append('<h2>What to change</h2><ul id="suggestions">'
                     + "".join(f"<li>{_e(s)}</li>" for s in sol.suggestions) + "</ul>")
    # candidates
    rows = []
    rank = 0
    for x in sol.candidates:
        rank += int(x.feasible)
        cls = ' class="chosen"' if x is c else ""
        rows.append(
            f"<tr{cls} data-feasible=\"{int(x.feasible)}\"><td class=num>{rank if x.feasible else ''}</td>"
            f"<td>{_e(x.placement)}</td><td class=num>{x.n}</td><td>{_e(', '.join(x.modules))}</td>"
            f"<td class=num>{_pct(x.coverage_TC_in_C)}</td><td class=num>{_pct(x.coverage_TNC_in_R)}</td>"
            f"<td class=num>{_pct(x.coverage_T_in_A)}</td><td class=num>{x.payload_capacity_kg:.2f}</td>"
            f"<td class=num>{x.payload_margin_kg:+.2f}</td>"
            f"<td class=num>{x.w_C:.2f} / {x.w_EV:.2f} / {x.w_ENV:.2f}</td>"
            f"<td class=\"{'ok' if x.feasible else 'no'}\">{'yes' if x.feasible else 'no'}</td>"
            f"<td>{_e(x.choice.autonomy if x.choice else '; '.join(x.failures))}</td></tr>")
    parts.append("<h2>Candidates</h2><p>ranked: feasible first, in rank order, then the nearest "
                 "misses; T_C in C and T in A are Eq. 4, T_NC in R: the arm reaches the "
                 "non-collaborative regions</p><table id=\"candidates\"><thead><tr><th>#</th>"
                 "<th>placement</th><th>n</th><th>stack</th><th>T_C in C</th><th>T_NC in R</th>"
                 "<th>T in A</th><th>capacity kg</th><th>margin kg</th><th>w_C / w_EV / w_ENV</th>"
                 "<th>feasible</th><th>autonomy or why not</th></tr></thead><tbody>"
                 + "".join(rows) + "</tbody></table>")
    show = c or (sol.candidates[0] if sol.candidates else None)
    if show is not None:
        reg = []
        for r in spec.regions:
            pr = show.per_region[r.name]
            reg.append(f"<tr data-region=\"{_e(r.name)}\"><td>{_e(r.name)}</td><td>{_e(r.kind)}</td>"
                       f"<td class=num>{r.payload_kg:.2f}</td>"
                       + "".join(f"<td class=num>{_pct(pr[k])}</td>" for k in ("C", "R", "A", "E_NV", "H"))
                       + "</tr>")
        parts.append(f"<h2>Coverage of each region ({_e(show.label())})</h2>"
                     "<table id=\"regions\"><thead><tr><th>region</th><th>kind</th><th>payload kg</th>"
                     "<th>in C</th><th>in R</th><th>in A</th><th>in E_NV</th><th>in H</th></tr></thead>"
                     "<tbody>" + "".join(reg) + "</tbody></table>")
    if figures:
        parts.append(f"<h2>Augmentation of the {_e(show.placement if show else '')} placement "
                     "(paper Fig. 2B, 2C)</h2>"
                     + _img(figures["fig2b"], "augmentation ratios r_e, r_ev, r_c against n", "fig2b")
                     + _img(figures["fig2c"], "workspace ratios w_C, w_EV, w_ENV against n", "fig2c"))
    if view_html is not None:
        parts.append("<h2>3-D view of the plan</h2><iframe id=\"view\" title=\"3-D view\" srcdoc=\""
                     + html.escape(view_html, quote=True) + "\"></iframe>")
    return page(f"srlplan solve: {spec.name}", "".join(parts))


# ----------------------------------------------------------------------------- run logs
def read_log(path: str | Path) -> list[dict]:
    """A run log's records (docs/runtime.md), bounded and checked: every error names the
    file and the line."""
    path = Path(path)
    src = str(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise SrlplanInputError(src, "", "file not found") from None
    except OSError as exc:
        raise SrlplanInputError(src, "", f"cannot read: {exc.strerror}") from None
    if path.is_dir():
        raise SrlplanInputError(src, "", "expected a run log file, found a directory")
    if size > MAX_LOG_BYTES:
        raise SrlplanInputError(src, "", f"{size / 2**20:.0f} MiB is larger than the "
                                f"{MAX_LOG_BYTES // 2**20} MiB a run log may have")
    records = []
    with open(path, "rb") as fh:
        for i, raw in enumerate(fh, 1):
            if not raw.strip():
                continue
            try:
                rec = json.loads(raw)
            except (json.JSONDecodeError, UnicodeDecodeError):
                hint = (" (this looks like YAML: a task or plan file? `srlplan report` takes the "
                        "log of `srlplan run --log`)") if i == 1 else ""
                raise SrlplanInputError(src, "", "not a JSON line" + hint, i) from None
            if not isinstance(rec, dict) or not isinstance(rec.get("type"), str):
                raise SrlplanInputError(src, "type", "expected a record object with a 'type'", i)
            if i == 1 and (rec["type"] != "header" or rec.get("srlplan_log") != 1):
                raise SrlplanInputError(src, "type", "expected the header record of a run log "
                                        "(srlplan_log: 1) on the first line", i)
            records.append(rec)
    if not records:
        raise SrlplanInputError(src, "", "file is empty; expected a run log")
    return records


def _num(v) -> float:
    """A logged number (non-finite ones are logged as strings, docs/runtime.md)."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _series(ticks: list[dict], src: str):
    t = np.array([_num(r.get("t")) for r in ticks])
    n = None
    meas, cmd = [], []
    for k, r in enumerate(ticks):
        m = (r.get("measured") or {}).get("theta")
        c = (r.get("command") or {}).get("theta_d")
        if not isinstance(m, list):
            raise SrlplanInputError(src, "measured.theta", "expected a list of joint angles",
                                    k + 2)
        n = len(m) if n is None else n
        if len(m) != n:
            raise SrlplanInputError(src, "measured.theta", f"expected {n} joint angles, got "
                                    f"{len(m)}", k + 2)
        meas.append([_num(v) for v in m])
        cmd.append([_num(v) for v in c] if isinstance(c, list) and len(c) == n else [math.nan] * n)
    return t, np.array(meas).reshape(len(ticks), n or 0), np.array(cmd).reshape(len(ticks), n or 0)


def _every(n: int) -> int:
    return max(1, int(math.ceil(n / MAX_PLOT_POINTS)))


def run_figures(ticks: list[dict], src: str) -> dict[str, bytes]:
    """Joint traces, task errors and safety events over time (matplotlib PNGs)."""
    # lazy: start-up time: matplotlib (~0.5 s) loads only when a figure is drawn
    import matplotlib

    matplotlib.use("Agg")
    # lazy: as above; pyplot only after the Agg backend is chosen
    import matplotlib.pyplot as plt

    t, meas, cmd = _series(ticks, src)
    s = slice(None, None, _every(len(t)))
    figs = {}
    n_motors = meas.shape[1]
    fig, axes = plt.subplots(max(1, math.ceil(n_motors / 3)), 1, figsize=(10, 2.2 * max(1, math.ceil(n_motors / 3))),
                             sharex=True, squeeze=False)
    for m in range(n_motors):
        ax = axes[m // 3][0]
        line, = ax.plot(t[s], np.degrees(meas[s, m]), lw=1.2, label=f"motor {m} measured")
        ax.plot(t[s], np.degrees(cmd[s, m]), lw=0.8, ls="--", color=line.get_color(),
                label=f"motor {m} command")
    for i, row in enumerate(axes):
        row[0].set_ylabel(f"module {i + 1}\nangle [deg]")
        row[0].grid(alpha=0.3)
        row[0].legend(fontsize=7, ncol=3, loc="upper right")
    axes[-1][0].set_xlabel("loop time t [s]")
    fig.suptitle("Joint traces: measured (solid) and commanded after the safety filter (dashed)")
    figs["joints"] = _fig_png(fig)
    plt.close(fig)

    names = sorted({k for r in ticks for k in (r.get("task_errors") or {})})
    fig, ax = plt.subplots(figsize=(10, 2.8))
    for name in names:
        e = np.array([_num((r.get("task_errors") or {}).get(name)) for r in ticks])
        ax.plot(t[s], np.abs(e[s]), lw=1, label=name)
    ax.set_yscale("symlog", linthresh=1e-4)
    ax.set_xlabel("loop time t [s]")
    ax.set_ylabel("|task error|")
    ax.grid(alpha=0.3)
    if names:
        ax.legend(fontsize=8, ncol=4)
    ax.set_title("Task errors of the QP (units of each task: m, rad)")
    figs["task_errors"] = _fig_png(fig)
    plt.close(fig)

    kinds = sorted({e.get("kind", "?") for r in ticks for e in (r.get("safety") or [])
                    if isinstance(e, dict)})
    fig, ax = plt.subplots(figsize=(10, 0.6 + 0.35 * max(1, len(kinds))))
    for y, kind in enumerate(kinds):
        ts = [_num(r.get("t")) for r in ticks
              if any(isinstance(e, dict) and e.get("kind") == kind for e in (r.get("safety") or []))]
        ax.plot(ts, [y] * len(ts), "|", ms=8)
    ax.set_yticks(range(len(kinds)), kinds)
    ax.set_xlim(float(np.nanmin(t)) if len(t) else 0, float(np.nanmax(t)) if len(t) else 1)
    ax.set_xlabel("loop time t [s]")
    ax.set_title("Safety events (one mark per tick with the event)" if kinds else
                 "Safety events: none")
    figs["safety"] = _fig_png(fig)
    plt.close(fig)
    return figs


def run_report(records: list[dict], source: str) -> str:
    """The page for a run log."""
    header = records[0]
    ticks = [r for r in records if r["type"] == "tick"]
    summary = next((r for r in records if r["type"] == "summary"), None)
    faults = [r for r in records if r["type"] == "fault"]
    stops = [r for r in records if r["type"] == "stop"]
    parts = ['<table id="header"><tbody>' + "".join(
        f"<tr><th>{_e(k)}</th><td>{_e(header.get(k))}</td></tr>"
        for k in ("plan", "hardware", "interface", "placement", "modules", "n_motors", "dt",
                  "realtime", "started_utc") if k in header) + "</tbody></table>"]
    if summary is None:
        parts.append('<p class="verdict none" id="verdict">No summary record: the log is '
                     "incomplete.</p>")
    else:
        stopped = summary.get("stopped_by")
        parts.append(f'<p class="verdict{"" if stopped in ("duration", "interface") else " none"}" '
                     f'id="verdict">{_e(summary.get("ticks"))} ticks, stopped by {_e(stopped)}'
                     + (f": {_e(summary.get('error'))}" if summary.get("error") else "") + "</p>")
        errs = summary.get("max_task_error") or {}
        parts.append('<h2>Task errors</h2><table id="task-errors"><thead><tr><th>task</th>'
                     "<th>max |error|</th></tr></thead><tbody>"
                     + "".join(f"<tr data-task=\"{_e(k)}\"><td>{_e(k)}</td><td class=num>"
                               f"{_num(v):.4g}</td></tr>" for k, v in sorted(errs.items()))
                     + "</tbody></table>")
        if summary.get("orientation_tolerance_deg") is not None:
            parts.append(f"<p>keep orientation: {_e(summary.get('orientation_ticks_beyond'))} ticks "
                         f"beyond the {_e(summary.get('orientation_tolerance_deg'))} deg tolerance</p>")
        ev = summary.get("safety_events") or {}
        parts.append('<h2>Safety events</h2><table id="safety"><thead><tr><th>kind</th>'
                     "<th>ticks</th></tr></thead><tbody>"
                     + "".join(f"<tr data-kind=\"{_e(k)}\"><td>{_e(k)}</td><td class=num>{_e(v)}</td></tr>"
                               for k, v in sorted(ev.items()))
                     + "</tbody></table>" + ("" if ev else "<p>none</p>"))
        rt = summary.get("realtime", header.get("realtime"))
        parts.append(f"<p>deadline overruns: {_e(summary.get('overruns'))}"
                     + (" (lockstep: no deadlines)" if rt is False else "")
                     + f"; QP solve time median {1e3 * _num(summary.get('solve_time_median_s')):.3f} ms, "
                     f"p99 {1e3 * _num(summary.get('solve_time_p99_s')):.3f} ms</p>")
    for f in faults:
        parts.append(f'<p class="verdict none">fault: {_e(f.get("cause"))}; detected after '
                     f"{1e3 * _num(f.get('detection_latency_s')):.1f} ms, hold sent after "
                     f"{1e3 * _num(f.get('hold_latency_s')):.1f} ms</p>")
    for s in stops:
        parts.append(f"<p>stop: {_e(s.get('reason'))}, hold sent at {_num(s.get('hold_sent_s')):.3f} s</p>")
    if ticks:
        figs = run_figures(ticks, source)
        parts.append("<h2>Over time</h2>" + _img(figs["joints"], "joint traces", "fig-joints")
                     + _img(figs["task_errors"], "task errors", "fig-task-errors")
                     + _img(figs["safety"], "safety events", "fig-safety"))
    else:
        parts.append("<p>no ticks were logged</p>")
    return page(f"srlplan run report: {Path(source).name}", "".join(parts))
