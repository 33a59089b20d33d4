"""The wearer's body in the workspaces: effect per placement and n, and the table of the
paper's findings with the body-aware and the body-blind sets (docs/fidelity.md).

    python benchmarks/wearer.py [--json]

For every placement and n = 1..10: the share of the free arm's |R| whose voxel centres lie
inside the wearer's rigid body, and the share reached only through it
(srlplan.workspace.wearer); then w_C / w_EV / w_ENV, r_e, r_c of both analyses, and the
wall / CPU time of each cold table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np

from srlplan.body import load_body
from srlplan.modules.types import STRONG
from srlplan.workspace import VolumetricParams, analyze
from srlplan.workspace.sets import placement_pose
from srlplan.workspace.volumetric import body_exclusions, robot_chain
from srlplan.workspace.wearer import inside_body

PLACEMENTS = ["chest", "back", "leg-front", "leg-side"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    body = load_body("average")
    out: dict = {"tables": {}, "time": {}, "effect": {}}
    with tempfile.TemporaryDirectory() as cold:
        os.environ["SRLPLAN_CACHE_DIR"] = cold
        for tag, params in (("aware", VolumetricParams()),
                            ("blind", VolumetricParams(body_aware=False))):
            t0, c0 = time.perf_counter(), time.process_time()
            res = analyze(body, PLACEMENTS, range(1, 11), params=params)
            out["time"][tag] = (time.perf_counter() - t0, time.process_time() - c0)
            out["tables"][tag] = res.as_dict()["rows"]
        p = VolumetricParams()
        levels = robot_chain([STRONG] * 10, p.robot_resolution, p.pose_samples)
        for pl in PLACEMENTS:
            T = placement_pose(body, pl)
            ex = body_exclusions(body, pl, [STRONG] * 10,
                                 {("fine", k): (k, levels[k - 1]) for k in range(1, 11)})
            for k in range(1, 11):
                R = levels[k - 1]
                idx = np.argwhere(R.grid)
                W = ((idx + 0.5) * R.pitch + R.origin) @ T[:3, :3].T + T[:3, 3]
                ins = inside_body(body, W)
                e = ex[("fine", k)][tuple(idx.T)]
                out["effect"][f"{pl} {k}"] = [float(ins.mean()), float((e & ~ins).mean())]
    if args.json:
        print(json.dumps(out))
        return 0
    print("time (wall s, CPU s): " + ", ".join(f"{k} {w:.1f} / {c:.1f}"
                                             for k, (w, c) in out["time"].items()))
    print("| n | " + " | ".join(PLACEMENTS) + " |")
    print("|---|" + "---|" * len(PLACEMENTS))
    for k in range(1, 11):
        cells = [f"{100 * a:.1f} / {100 * b:.1f} %" for a, b in
                 (out["effect"][f"{pl} {k}"] for pl in PLACEMENTS)]
        print(f"| {k} | " + " | ".join(cells) + " |")
    print()
    rows = {(r["placement"], r["n"]): r for r in out["tables"]["aware"]}
    blind = {(r["placement"], r["n"]): r for r in out["tables"]["blind"]}
    print("| placement | n | body-aware w_C / w_EV / w_ENV | body-blind | r_e aware / blind | "
          "r_c aware / blind | error est. |")
    print("|---|---|---|---|---|---|---|")
    for pl in PLACEMENTS:
        for k in range(1, 11):
            a, b = rows[(pl, k)], blind[(pl, k)]
            print(f"| {pl} | {k} | {a['w_C']:.3f} / {a['w_EV']:.3f} / {a['w_ENV']:.3f} | "
                  f"{b['w_C']:.3f} / {b['w_EV']:.3f} / {b['w_ENV']:.3f} | "
                  f"{a['r_e']:.2f} / {b['r_e']:.2f} | {a['r_c']:.3f} / {b['r_c']:.3f} | "
                  f"{a['rel_error']:.1%} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
