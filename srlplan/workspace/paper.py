"""The paper's workspace method, as written (Methods "SRL Workspace Calculation", Fig. S6).

"We uniformly sample the joint space with 10000 samples for the human and 10000
samples for the Robogami Third Arm ... We use k-dimensional trees to compute the
intersections and differences between the point clouds. Subsequently, we
convert the computed point clouds into convex polytope meshes to compute the
volume of the different workspaces. The thresholds for the k-dimensional trees
are selected, so that the reconstructed robot volume has a maximum difference
of 10 % to the actual robot volume."

Our reading, step by step (docs/fidelity.md):

* H: ``human_samples`` uniform joint samples split over both arms
  (srlplan.body.sample_hand_points); R: ``robot_samples`` uniform motor-angle
  samples of the whole stack, the tip (top face of the last module) mapped to W.
* An R point is in H when an H point lies within the threshold d
  (scipy.spatial.cKDTree); Eq. 2 (srlplan.workspace.sets.eq2_masks) then puts
  it in C, else in E_V when in V, else in E_NV.
* Volumes are convex hulls (scipy.spatial.ConvexHull). |H| = |hull(left)| +
  |hull(right)| - |hull(left) n hull(right)| (the hull intersection by
  scipy.spatial.HalfspaceIntersection), |R| = |hull(R)| ("the actual robot
  volume"), |A| = |H| + |R| - |C|.
* d: the smallest value on a geometric ladder (0.5 to 4 times the median
  nearest-neighbour spacing of the H cloud) for which the reconstructed robot
  volume |hull(C)| + |hull(E_V)| + |hull(E_NV)| is within ``tolerance`` of
  |hull(R)|; if none is, the closest (and rel_error says by how much).
* w_i are normalised by the reconstructed volume, so they sum to 1.

A convex hull bounds a non-convex set from above, so every volume here is an
over-estimate wherever the set is non-convex (e.g. H, hollow large-n R).
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError, cKDTree

from srlplan.body import in_visual_field, sample_hand_points
from srlplan.modules.kinematics import arm_transforms
from srlplan.workspace.sets import PARTS, WorkspaceSet, eq2_masks, placement_pose


class PaperParams(BaseModel):
    """Parameters of the paper's method (defaults: the paper's figures)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    human_samples: int = Field(10_000, ge=10, description="Joint samples for the human (both arms).")
    robot_samples: int = Field(10_000, ge=10, description="Joint samples for the arm.")
    tolerance: float = Field(0.10, gt=0, description="Max relative difference, reconstructed vs actual R.")
    seed: int = Field(0, description="Random seed of the uniform samples.")


THRESHOLD_LADDER = np.geomspace(0.5, 4.0, 16)
"""Candidate k-d tree thresholds d, in units of the H cloud's median nearest-neighbour
spacing (a threshold below the sample spacing would treat a solid set as dust)."""


def hull_volume(pts: np.ndarray) -> float:
    """Volume of the convex hull [m^3]; 0 for fewer than 4 or coplanar points."""
    if len(pts) < 4:
        return 0.0
    try:
        return float(ConvexHull(pts).volume)
    except QhullError:
        return 0.0


def _hull_intersection_volume(a: np.ndarray, b: np.ndarray) -> float:
    """|hull(a) n hull(b)| via the half-space intersection of both hulls' facets."""
    try:
        ha, hb = ConvexHull(a), ConvexHull(b)
    except QhullError:
        return 0.0
    eq = np.vstack([ha.equations, hb.equations])  # rows [n, c]: n.x + c <= 0 inside
    norm = np.linalg.norm(eq[:, :3], axis=1)
    # Chebyshev centre: max r s.t. n.x + c + r |n| <= 0
    res = linprog(np.r_[0, 0, 0, -1.0], A_ub=np.c_[eq[:, :3], norm], b_ub=-eq[:, 3],
                  bounds=[(None, None)] * 3 + [(0, None)], method="highs")
    if not res.success or res.x[3] <= 1e-9:
        return 0.0
    hs = HalfspaceIntersection(eq, res.x[:3])
    return hull_volume(hs.intersections)


def paper_point_clouds(body, placement: str, specs, params: PaperParams):
    """(H_left, H_right, R_W): the sampled point clouds in W."""
    rng = np.random.default_rng(params.seed)
    h = sample_hand_points(body, params.human_samples // 2, rng, "uniform")
    half = len(h) // 2
    lo = np.array([s.theta_min for s in specs])[:, None]
    hi = np.array([s.theta_max for s in specs])[:, None]
    theta = rng.uniform(lo, hi, size=(params.robot_samples, len(specs), 3))
    tip = arm_transforms(theta, specs)[:, -1, :3, 3]
    T = placement_pose(body, placement)
    return h[:half], h[half:], tip @ T[:3, :3].T + T[:3, 3]


def paper_workspace_set(body, placement: str, specs, modules: tuple[str, ...],
                        params: PaperParams) -> WorkspaceSet:
    """Eq. 2 with the paper's method (see the module docstring)."""
    hl, hr, r = paper_point_clouds(body, placement, specs, params)
    hpts = np.vstack([hl, hr])
    tree_h = cKDTree(hpts)
    dist, _ = tree_h.query(r)
    spacing = float(np.median(tree_h.query(hpts, k=2)[0][:, 1]))
    in_v = in_visual_field(body, r)
    vol_r = hull_volume(r)
    best = None
    in_r = np.ones(len(r), dtype=bool)
    for d in spacing * THRESHOLD_LADDER:
        masks = eq2_masks(in_r, dist <= d, in_v)
        parts = tuple(hull_volume(r[masks[k]]) for k in PARTS)
        dev = abs(sum(parts) - vol_r) / vol_r if vol_r > 0 else 0.0
        if best is None or dev < best[0] - 1e-12:
            best = (dev, d, parts)
        if dev <= params.tolerance:
            best = (dev, d, parts)
            break
    dev, d, (vc, vev, venv) = best
    vol_h = hull_volume(hl) + hull_volume(hr) - _hull_intersection_volume(hl, hr)
    vol = {"H": vol_h, "R": vol_r, "C": vc, "E_V": vev, "E_NV": venv}
    vol["A"] = vol_h + vol_r - vc
    err = {k: dev * vol_r if k in ("R", "C", "E_V", "E_NV") else 0.0 for k in vol}
    tree_r = cKDTree(r)
    d_final = float(d)

    def member(name: str, pts: np.ndarray) -> np.ndarray:
        tree = tree_h if name == "H" else tree_r
        return tree.query(pts, distance_upper_bound=d_final)[0] <= d_final

    return WorkspaceSet(body, placement, modules, "paper", placement_pose(body, placement), vol,
                        err, float(dev), member, threshold=d_final)
