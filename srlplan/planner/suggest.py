"""Suggestions when nothing is feasible (paper, text after Eq. 4: "If no SRL
configuration satisfies these conditions, the user must change position
relative to the task and repeat the search").

Order of the search, each step only if the previous found nothing:

1. larger stacks than the constraints allow (n_max + 1 ... n_max + EXTRA_MODULES,
   any count of the inventory's module types), at the current stance;
2. repositioning of the wearer relative to the task (regions given in the
   ``task`` frame only): a grid of translations (+-0.4 m in 0.1 m steps in x
   and y of the task frame) and turns (0, +-45, +-90, +-135, 180 deg), tried in
   order of the move's size ``|d| + 0.2 m per 45 deg`` with the inventory's
   stacks;
3. only if neither 1 nor 2 found anything: repositioning with the larger stacks.

Both 1 and 2 are reported when both succeed (buy modules or step aside: the
user's call). Each stance is screened on the first SCREEN_SAMPLES samples of
each region and confirmed by a full
evaluation on all samples.

The nearest feasible option found is reported with its numbers; the exit code
stays 1 (the task as written is infeasible).
"""

from __future__ import annotations

import math

import numpy as np

from srlplan.planner.evaluate import (Candidate, Evaluator, enumerate_candidates,
                                      module_mixes, rank_key)

EXTRA_MODULES = 2
SCREEN_SAMPLES = 256
GRID_STEP_M = 0.1
GRID_HALF_M = 0.4
YAWS_DEG = (0.0, 45.0, -45.0, 90.0, -90.0, 135.0, -135.0, 180.0)
M_PER_45_DEG = 0.2


def _stances() -> list[tuple[float, float, float]]:
    steps = np.round(np.arange(-GRID_HALF_M, GRID_HALF_M + 1e-9, GRID_STEP_M), 3)
    grid = [(float(dx), float(dy), yaw) for dx in steps for dy in steps for yaw in YAWS_DEG
            if (dx, dy, yaw) != (0.0, 0.0, 0.0)]
    return sorted(grid, key=lambda s: (math.hypot(s[0], s[1]) + M_PER_45_DEG * abs(s[2]) / 45.0,
                                       abs(s[2]), s))


def _best(cands: list[Candidate], value, what: str, tol: float) -> str | None:
    """'<what>: the best is X with y %' (ties: the longer stack, which reaches further)."""
    best = max(cands, key=lambda c: (value(c), c.n))
    v = value(best)
    if v >= tol:
        return None
    if v == 0.0:
        return f"{what} holds for no configuration: none covers any of it (needs {tol:.0%})"
    return (f"{what} holds for no configuration: the best is {best.label()} with {v:.1%} "
            f"(needs {tol:.0%})")


def _summary(infeasible: list[Candidate], tol: float) -> list[str]:
    checks = [(infeasible, lambda c: c.coverage_T_in_A, "T in A (Eq. 4)"),
              ([c for c in infeasible if c.coverage_TC_in_C is not None],
               lambda c: c.coverage_TC_in_C, "T_C in C (Eq. 4)"),
              ([c for c in infeasible if c.coverage_TNC_in_R is not None],
               lambda c: c.coverage_TNC_in_R, "T_NC in R (the arm reaches the task)")]
    out = [m for cands, fn, what in checks if cands
           for m in [_best(cands, fn, what, tol)] if m is not None]
    reach = [c for c in infeasible if c.coverage_T_in_A >= tol
             and (c.coverage_TC_in_C is None or c.coverage_TC_in_C >= tol)
             and (c.coverage_TNC_in_R is None or c.coverage_TNC_in_R >= tol)]
    if reach:
        best_p = max(reach, key=lambda c: c.payload_margin_kg)
        out.append(f"the configurations that reach the task cannot carry the payload: the best "
                   f"is {best_p.label()}, capacity {best_p.payload_capacity_kg:.2f} kg for "
                   f"{best_p.payload_required_kg:.2f} kg (short by "
                   f"{-best_p.payload_margin_kg:.2f} kg); lighten the load to "
                   f"<= {best_p.payload_capacity_kg:.2f} kg or bring the task closer so fewer "
                   "modules reach it")
    return out


def _describe_move(ev: Evaluator, dx: float, dy: float, yaw: float) -> str:
    yaw0 = ev.spec.stance.yaw_deg if ev.spec.stance is not None else 0.0
    c, s = math.cos(math.radians(yaw0)), math.sin(math.radians(yaw0))
    fwd, left = c * dx + s * dy, -s * dx + c * dy
    parts = []
    if abs(fwd) > 1e-9:
        parts.append(f"{abs(fwd):.2f} m {'forward' if fwd > 0 else 'back'}")
    if abs(left) > 1e-9:
        parts.append(f"{abs(left):.2f} m to the {'left' if left > 0 else 'right'}")
    move = "step " + " and ".join(parts) if parts else ""
    turn = f"turn {abs(yaw):.0f} deg {'left' if yaw > 0 else 'right'}" if yaw else ""
    x0 = np.array(ev.spec.stance.xyz_m if ev.spec.stance is not None else (0.0, 0.0, 0.0))
    new = (round(float(x0[0] + dx), 3), round(float(x0[1] + dy), 3), round(float(x0[2]), 3))
    what = ", then ".join(p for p in (move, turn) if p)
    heading = (yaw0 + yaw + 180.0) % 360.0 - 180.0   # in [-180, 180): valid to paste
    return f"{what} (stance: {{xyz_m: [{new[0]}, {new[1]}, {new[2]}], yaw_deg: {heading:g}}})"


def _fmt(c: Candidate) -> str:
    tc = "" if c.coverage_TC_in_C is None else f"T_C in C {c.coverage_TC_in_C:.1%}, "
    tc += "" if c.coverage_TNC_in_R is None else f"T_NC in R {c.coverage_TNC_in_R:.1%}, "
    return (f"{c.label()} ({tc}T in A {c.coverage_T_in_A:.1%}, payload margin "
            f"{c.payload_margin_kg:.2f} kg)")


def _need(ev: Evaluator, c: Candidate) -> str:
    inv = ev.spec.constraints.inventory
    short = {k: c.modules.count(k) - inv.get(k, 0) for k in set(c.modules)}
    extra = [f"{v} more {k}" for k, v in sorted(short.items()) if v > 0]
    parts = []
    if extra:
        parts.append("add " + " and ".join(extra) + " module" + ("s" if sum(
            v for v in short.values() if v > 0) > 1 else "") + " to the inventory")
    mm = ev.spec.constraints.max_modules
    if mm is not None and c.n > mm:
        parts.append(f"raise max_modules to {c.n}")
    return "; ".join(parts) if parts else "within the current constraints"


def _larger_inventory(ev: Evaluator, n_max: int) -> dict[str, int]:
    return {k: n_max for k in ev.spec.constraints.inventory}


def _search_stances(ev: Evaluator, inventory: dict[str, int] | None, n_lo: int, n_hi: int
                    ) -> tuple[tuple[float, float, float], Candidate] | None:
    """Nearest stance (grid order) where some stack of n_lo..n_hi is feasible."""
    placements = ev.spec.constraints.placements or list(ev.task.body.placements)
    inventory = inventory if inventory is not None else ev.spec.constraints.inventory
    specs = dict(zip(inventory, ev.specs(list(inventory))))
    mixes = [m for n in range(n_lo, n_hi + 1) for m in module_mixes(inventory, n, specs)]
    if not mixes:
        return None
    for dx, dy, yaw in _stances():
        pts, counts = ev.points_W(d_xy=(dx, dy), d_yaw_deg=yaw, subsample=SCREEN_SAMPLES)
        passed = [(p, m) for p in placements for m in mixes if ev.screen(p, m, pts, counts)]
        if not passed:
            continue
        full, fcounts = ev.points_W(d_xy=(dx, dy), d_yaw_deg=yaw)
        confirmed = [c for c in (ev.evaluate(p, m, full, fcounts) for p, m in passed)
                     if c.feasible]
        if confirmed:
            return (dx, dy, yaw), min(confirmed, key=rank_key)
    return None


def suggest(ev: Evaluator, infeasible: list[Candidate]) -> list[str]:
    """Explain the failure and search for the nearest feasible options."""
    tol = ev.tol
    out = _summary(infeasible, tol) if infeasible else []
    n_max = ev.spec.constraints.n_max
    big_n = n_max + EXTRA_MODULES
    big_inv = _larger_inventory(ev, big_n)

    bigger = [c for c in enumerate_candidates(ev, n_max=big_n, inventory=big_inv,
                                              n_min=n_max + 1) if c.feasible]
    if bigger:
        best = min(bigger, key=rank_key)
        out.append(f"larger stack: {_fmt(best)} is feasible; {_need(ev, best)}")
    else:
        out.append(f"no stack of up to {big_n} modules is feasible from the current stance")

    if not ev.has_task_frame:
        out.append("every region is given in the wearer frame, so moving the wearer does not "
                   "help; give regions in the task frame (with a stance) to search repositioning")
        return out

    found = _search_stances(ev, None, 1, n_max)
    if found is not None:
        (dx, dy, yaw), best = found
        out.append(f"reposition: {_describe_move(ev, dx, dy, yaw)} makes {_fmt(best)} feasible "
                   "with the modules you have")
        return out
    if not bigger:
        found = _search_stances(ev, big_inv, n_max + 1, big_n)
        if found is not None:
            (dx, dy, yaw), best = found
            out.append(f"reposition and extend: {_describe_move(ev, dx, dy, yaw)} makes "
                       f"{_fmt(best)} feasible; {_need(ev, best)}")
            return out
    out.append(f"no repositioning within +-{GRID_HALF_M} m and any of the turns "
               f"{', '.join(f'{y:g}' for y in YAWS_DEG)} deg makes the task feasible with the "
               f"modules you have" + ("" if bigger else f" or with up to {big_n} modules"))
    return out
