"""The reconfiguration solver (paper, "Reconfiguration Strategy" and Eq. 4).

Every allowed placement p x module count n x module mix the inventory allows is
evaluated (srlplan.planner.evaluate: coverages of Eq. 4, payload margin, w_i of
Eq. 3, ranking), the best-ranked feasible candidate is chosen and its level of
autonomy selected (srlplan.planner.autonomy). When none is feasible, the nearest
misses are diagnosed and the suggestion search runs (srlplan.planner.suggest:
larger stacks, repositioning of the wearer).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from srlplan.planner.evaluate import (Candidate, Evaluator, WorkspaceFn, enumerate_candidates,
                                      rank_key)
from srlplan.planner.load import LoadedTask
from srlplan.planner.suggest import suggest
from srlplan.workspace.wearer import inside_body


@dataclass
class Solution:
    """The solver's answer for one task."""

    task: LoadedTask
    candidates: list[Candidate]
    chosen: Candidate | None
    suggestions: list[str]
    diagnosis: list[str]

    def to_json(self) -> dict[str, Any]:
        chosen = None
        if self.chosen is not None:
            c = self.chosen
            chosen = {"placement": c.placement, "n": c.n, "modules": list(c.modules),
                      "autonomy": c.choice.autonomy, "rule": c.choice.rule,
                      "borderline": c.borderline}
        return {"task": self.task.spec.name, "chosen": chosen,
                "candidates": [c.to_json() for c in self.candidates],
                "suggestions": list(self.suggestions), "diagnosis": list(self.diagnosis)}


INSIDE_SHARE = 0.5
"""A region with more of its samples inside the wearer's rigid body than this is reported as
inside the body (the body-aware workspaces exclude it: srlplan.workspace.wearer)."""


def regions_inside_body(ev: Evaluator) -> list[tuple[str, float]]:
    """(name, share) of the regions, at the task's stance, mostly inside the wearer's body."""
    pts, counts = ev.points_W()
    inside = inside_body(ev.task.body, pts)
    out, k = [], 0
    for region, m in zip(ev.spec.regions, counts):
        share = float(inside[k:k + m].mean()) if m else 0.0
        k += m
        if share > INSIDE_SHARE:
            out.append((region.name, share))
    return out


def solve(task: LoadedTask, workspace_fn: WorkspaceFn | None = None,
          search: bool = True) -> Solution:
    """Solve one task: rank candidates, pick one, choose autonomy; suggest when infeasible."""
    ev = Evaluator(task, workspace_fn)
    cands = enumerate_candidates(ev)
    feasible = sorted([c for c in cands if c.feasible], key=rank_key)
    # nearest misses first; ties: the longer stack (it reaches further)
    infeasible = sorted([c for c in cands if not c.feasible],
                        key=lambda c: (round(c.deficit, 9), -c.n, -round(c.payload_margin_kg, 6),
                                       c.placement, c.modules))
    chosen = feasible[0] if feasible else None
    diagnosis: list[str] = []
    suggestions: list[str] = []
    if chosen is None:
        inside = regions_inside_body(ev)
        diagnosis += [f"region {name!r} lies inside the wearer's body ({share:.0%} of it): no arm "
                      "reaches it without passing through the wearer" for name, share in inside]
        for c in infeasible[:3]:
            diagnosis.append(f"{c.label()}: " + "; ".join(c.failures))
        wearer_frame = {r.name for r in ev.spec.regions if r.frame != "task"}
        if search and not any(name in wearer_frame for name, _ in inside):
            suggestions = suggest(ev, infeasible)
    return Solution(task=task, candidates=feasible + infeasible, chosen=chosen,
                    suggestions=suggestions, diagnosis=diagnosis)
