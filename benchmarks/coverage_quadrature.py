"""Accuracy of the planner's coverage quadrature (docs/tasks.md, "Borderline answers").

Regions (balls, boxes, cylinders, 1-8 cm) centred on the boundary of R (chest, two strong
modules, average body) are covered with SAMPLES_PER_REGION R3 points and with 65,536; the
difference is the quadrature error. It sets the borderline band (BORDERLINE_BAND): a
coverage within the band of the tolerance is flagged.

    python benchmarks/coverage_quadrature.py [--regions 600] [--seed 5]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--regions", type=int, default=600)
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args()

    from srlplan.body import load_body
    from srlplan.planner.regions import BORDERLINE_BAND, SAMPLES_PER_REGION, sample_region
    from srlplan.planner.schema import Region
    from srlplan.workspace import workspace_set

    ws = workspace_set(load_body("average"), "chest", ("strong", "strong"))
    rng = np.random.default_rng(args.seed)
    cands = rng.uniform([-0.5, -0.8, 0.5], [1.0, 0.8, 2.0], (200_000, 3))
    inside = cands[ws.contains("R", cands)]
    d = rng.normal(size=inside.shape)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    edge = inside[~ws.contains("R", inside + 0.04 * d)]
    errs = []
    for _ in range(args.regions):
        c = edge[rng.integers(len(edge))].tolist()
        kind = rng.choice(["sphere", "box", "cylinder"])
        if kind == "sphere":
            shape = {"type": "sphere", "center_m": c, "radius_m": float(rng.uniform(0.01, 0.05))}
        elif kind == "box":
            shape = {"type": "box", "center_m": c, "size_m": rng.uniform(0.02, 0.08, 3).tolist(),
                     "rpy_deg": rng.uniform(-90, 90, 3).tolist()}
        else:
            shape = {"type": "cylinder", "center_m": c, "radius_m": float(rng.uniform(0.01, 0.04)),
                     "height_m": float(rng.uniform(0.02, 0.08)), "axis": rng.normal(size=3).tolist()}
        r = Region.model_validate({"name": "x", "kind": "non-collaborative", "shape": shape})
        a = ws.contains("R", sample_region(r, Path("."), SAMPLES_PER_REGION)).mean()
        b = ws.contains("R", sample_region(r, Path("."), 1 << 16)).mean()
        if 0.5 < b < 1.0:
            errs.append(abs(a - b))
    e = 100 * np.array(errs)
    print(f"{len(e)} regions cut by the boundary of R; |coverage({SAMPLES_PER_REGION}) - "
          f"coverage(65536)| in percentage points: median {np.median(e):.2f}, "
          f"90 % {np.percentile(e, 90):.2f}, 99 % {np.percentile(e, 99):.2f}, max {e.max():.2f}; "
          f"borderline band +-{100 * BORDERLINE_BAND:.1f}")


if __name__ == "__main__":
    main()
