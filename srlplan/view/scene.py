"""What the 3-D page shows, as plain data: the wearer's body, the arm drawn as its modules in
a pose, the workspace classes of Eq. 2 (C, E_V, E_NV) as point clouds with their volumes,
and, for a plan, the task regions coloured by coverage.

Everything here is numpy in, JSON-able dicts out (arrays packed as base64); the page
(:mod:`srlplan.view.page`) draws them. Coordinates are the wearer frame W (docs/architecture.md).
"""

from __future__ import annotations

import base64
import math
from collections.abc import Sequence

import numpy as np

from srlplan.modules.kinematics import arm_transforms, module_mid_joints
from srlplan.modules.resolve import resolve_modules
from srlplan.modules.types import ModuleSpec
from srlplan.planner.regions import region_centre, sample_region

CLASSES = ("C", "E_V", "E_NV")
CLASS_COLOURS = {"C": "#2a9d8f", "E_V": "#e9c46a", "E_NV": "#e76f51"}  # as fig2b/fig2c
CLASS_LABELS = {
    "C": "C: collaborative (the arm and both hands reach)",
    "E_V": "E_V: extended, in the visual field",
    "E_NV": "E_NV: extended, out of sight",
}
POINT_BUDGET = 240_000
"""Points of all classes over all configurations on one page (keeps a page of 40
configurations near 2 MB)."""


def pack(a: np.ndarray, dtype: str) -> str:
    """A numpy array as base64 of its little-endian bytes (the page decodes typed arrays)."""
    return base64.b64encode(np.ascontiguousarray(a, dtype=np.dtype(dtype).newbyteorder("<"))
                            .tobytes()).decode("ascii")


def quantise(pts: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> str:
    """Points inside [lo, hi] as uint16 triples (0.03 mm steps on a 2 m box), base64."""
    q = np.round((pts - lo) / np.maximum(hi - lo, 1e-9) * 65535.0)
    return pack(np.clip(q, 0, 65535), "u2")


def body_geometry(body) -> dict:
    """The wearer's collision mesh (srlplan.body.body_mesh) as vertex and face arrays."""
    # lazy: start-up time: trimesh (~1 s) loads only when a mesh is built or read
    from srlplan.body import body_mesh

    mesh = body_mesh(body)
    return {"vertices": pack(mesh.vertices, "f4"), "faces": pack(mesh.faces, "u4"),
            "n_vertices": int(len(mesh.vertices)), "n_faces": int(len(mesh.faces)),
            "bounds": np.asarray(mesh.bounds, dtype=float).round(4).tolist()}


def _transform(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ T[:3, :3].T + T[:3, 3]


def module_drawing(spec: ModuleSpec, theta: Sequence[float]) -> dict[str, np.ndarray]:
    """One Robogami module at motor angles ``theta`` [rad], in its base frame.

    The base plate is a hexagonal prism from the base face (z = 0) to the hinge plane
    (z = plate_offset); leg i runs hinge b_i -> mid-joint m_i (module_mid_joints) ->
    top hinge. The top plate is the base plate mirrored through the plane of the three
    mid-joints (the closed form of srlplan.modules.kinematics), so the top face centre
    is where ``module_transform`` puts the next module.

    Returns ``plates`` (2, 12, 3): bottom/top hexagon rings (6 face + 6 hinge-plane
    corners) and ``legs`` (3, 3, 3): b_i, m_i, b'_i; ``top_centre`` (3,).
    """
    a, h, side = spec.apothem, spec.plate_offset, spec.plate_side
    ang = np.radians(30.0 + 60.0 * np.arange(6))        # hinges sit on edge midpoints 0/120/240
    ring = np.column_stack([side * np.cos(ang), side * np.sin(ang), np.zeros(6)])
    base = np.vstack([ring, ring + [0.0, 0.0, h]])
    phi = np.radians([0.0, 120.0, 240.0])
    hinges = np.column_stack([a * np.cos(phi), a * np.sin(phi), np.full(3, h)])
    mids = np.array([[float(np.asarray(c)) for c in m]
                     for m in module_mid_joints([np.asarray(t, dtype=float) for t in theta], spec)])
    nrm = np.cross(mids[1] - mids[0], mids[2] - mids[0])
    nrm /= np.linalg.norm(nrm)
    offset = float(nrm @ mids[0])

    def mirror(p: np.ndarray) -> np.ndarray:
        return p - 2.0 * ((p @ nrm) - offset)[..., None] * nrm

    legs = np.stack([np.stack([hinges[i], mids[i], mirror(hinges[i])]) for i in range(3)])
    return {"plates": np.stack([base, mirror(base)]), "legs": legs,
            "top_centre": mirror(np.zeros(3))}


def arm_drawing(specs: Sequence[ModuleSpec], theta: np.ndarray, T_WB: np.ndarray) -> dict:
    """Every module of the arm at ``theta`` (n, 3) [rad], in W: plates (n, 2, 12, 3), legs
    (n, 3, 3, 3), and the frames T_WB @ arm_transforms (n, 4, 4) the drawing agrees with."""
    theta = np.asarray(theta, dtype=float).reshape(len(specs), 3)
    frames = np.asarray(T_WB) @ arm_transforms(theta, specs)
    bases = [np.asarray(T_WB)] + list(frames[:-1])
    plates, legs, tops = [], [], []
    for spec, th, T in zip(specs, theta, bases):
        d = module_drawing(spec, th)
        plates.append(_transform(T, d["plates"].reshape(-1, 3)).reshape(2, 12, 3))
        legs.append(_transform(T, d["legs"].reshape(-1, 3)).reshape(3, 3, 3))
        tops.append(_transform(T, d["top_centre"][None])[0])
    return {"plates": np.stack(plates), "legs": np.stack(legs), "top_centres": np.stack(tops),
            "frames": frames}


def reaching_pose(specs: Sequence[ModuleSpec], T_WB: np.ndarray, target_W: np.ndarray,
                  samples: int = 4096, seed: int = 0) -> np.ndarray:
    """The sampled pose (n, 3) [rad] whose tip comes nearest ``target_W`` (the motor angles
    drawn uniformly in each module's limits; a picture, not an IK solution)."""
    rng = np.random.default_rng(seed)
    lo = np.array([[s.theta_min] * 3 for s in specs])
    hi = np.array([[s.theta_max] * 3 for s in specs])
    theta = lo + (hi - lo) * rng.random((samples, len(specs), 3))
    theta[0] = 0.5 * (lo + hi)                          # the straight mid pose is a candidate
    tips = _transform(np.asarray(T_WB), arm_transforms(theta, specs)[:, -1, :3, 3])
    return theta[int(np.argmin(np.linalg.norm(tips - target_W, axis=1)))]


def class_points(ws, per_class: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Voxel centres of R in W split into C, E_V, E_NV (WorkspaceSet.contains: Eq. 2),
    each a seeded random subsample of at most ``per_class`` points."""
    R = ws.R_occupancy
    if R is None:
        raise ValueError("the 3-D view needs the volumetric method")
    pts = _transform(ws.T_WB, R.points())
    rng = np.random.default_rng(seed)
    out = {}
    for name in CLASSES:
        p = pts[ws.contains(name, pts)]
        if len(p) > per_class:
            p = p[np.sort(rng.choice(len(p), per_class, replace=False))]
        out[name] = p
    return out


def configuration(ws, specs: Sequence[ModuleSpec], per_class: int, lo, hi,
                  target_W: np.ndarray | None = None) -> dict:
    """One (placement, stack) of the page: class clouds, volumes [L], ratios, the arm."""
    clouds = class_points(ws, per_class)
    if target_W is None:   # reach out into the first class present (C if there is any)
        base = ws.T_WB[:3, 3]
        nonempty = [clouds[c] for c in CLASSES if len(clouds[c])]
        away = (nonempty[0].mean(axis=0) - base) if nonempty else ws.T_WB[:3, 2]
        if np.linalg.norm(away) < 1e-6:
            away = ws.T_WB[:3, 2]
        reach = 0.8 * sum(sp.max_length for sp in specs)
        target_W = base + reach * away / np.linalg.norm(away)
    theta = reaching_pose(specs, ws.T_WB, np.asarray(target_W, dtype=float))
    arm = arm_drawing(specs, theta, ws.T_WB)
    vol = ws.volumes
    return {
        "key": f"{ws.placement}/{ws.n}",
        "placement": ws.placement, "n": int(ws.n), "modules": list(ws.modules),
        "volumes_L": {k: round(1e3 * float(vol[k]), 3) for k in ("H", "R", "A") + CLASSES},
        "ratios": {k: round(float(v), 4) for k, v in ws.ratios.items()},
        "points": {c: quantise(clouds[c], lo, hi) for c in CLASSES},
        "counts": {c: int(len(clouds[c])) for c in CLASSES},
        "arm": {"plates": arm["plates"].round(5).tolist(), "legs": arm["legs"].round(5).tolist(),
                "theta_deg": np.degrees(theta).round(1).tolist()},
    }


def workspace_scene(body, workspaces: Sequence, title: str, selected: str | None = None) -> dict:
    """The page's data for a set of WorkspaceSets of one body (any placements and n)."""
    if not workspaces:
        raise ValueError("no workspace to show")
    per_class = max(200, min(6000, POINT_BUDGET // (len(CLASSES) * len(workspaces))))
    all_pts = [_transform(ws.T_WB, ws.R_occupancy.points()) for ws in workspaces]
    lo = np.min([p.min(axis=0) for p in all_pts], axis=0) - 0.01
    hi = np.max([p.max(axis=0) for p in all_pts], axis=0) + 0.01
    configs = [configuration(ws, resolve_modules(ws.modules), per_class, lo, hi)
               for ws in workspaces]
    keys = [c["key"] for c in configs]
    return {
        "srlplan_view": 1, "title": title, "body_name": body.name,
        "body": body_geometry(body), "box": {"lo": lo.round(5).tolist(), "hi": hi.round(5).tolist()},
        "classes": [{"name": c, "label": CLASS_LABELS[c], "colour": CLASS_COLOURS[c]}
                    for c in CLASSES],
        "configs": configs, "selected": selected if selected in keys else keys[-1],
        "regions": [], "per_class": per_class,
    }


def coverage_colour(share: float) -> str:
    """Red (0 %) -> amber (50 %) -> green (100 %) for a region's coverage."""
    share = min(max(float(share), 0.0), 1.0)
    r, g = (1.0, 2 * share) if share < 0.5 else (2 * (1 - share), 1.0)
    return "#{:02x}{:02x}{:02x}".format(int(40 + 180 * r), int(40 + 150 * g), 60)


def region_layers(regions, ws, base_dir, samples: int = 600) -> list[dict]:
    """Each task region (wearer frame) as sample points marked covered or not, with its share.

    Covered means what the plan needs of that region (Eq. 4 and the autonomy rules): a
    collaborative region inside C, a non-collaborative one inside R (both then in A).
    """
    out = []
    for r in regions:
        pts = sample_region(r, base_dir, samples)
        need = "C" if r.kind == "collaborative" else "R"
        inside = ws.contains(need, pts)
        in_a = ws.contains("A", pts)
        share = float(inside.mean()) if len(pts) else 0.0
        out.append({"name": r.name, "kind": r.kind, "needs": need, "share": round(share, 4),
                    "share_A": round(float(in_a.mean()) if len(pts) else 0.0, 4),
                    "colour": coverage_colour(share),
                    "points": pack(pts, "f4"), "covered": pack(inside, "u1"),
                    "count": int(len(pts))})
    return out


def plan_scene(plan, body, ws, base_dir) -> dict:
    """The page's data for a plan: its chosen configuration and its regions by coverage."""
    scene = workspace_scene(body, [ws], f"srlplan plan: {plan.task}")
    if plan.regions:
        target = region_centre(plan.regions[0], base_dir)
        cfg = scene["configs"][0]
        specs = resolve_modules(ws.modules)
        theta = reaching_pose(specs, ws.T_WB, target)
        arm = arm_drawing(specs, theta, ws.T_WB)
        cfg["arm"] = {"plates": arm["plates"].round(5).tolist(),
                      "legs": arm["legs"].round(5).tolist(),
                      "theta_deg": np.degrees(theta).round(1).tolist(),
                      "reaching": plan.regions[0].name}
    scene["regions"] = region_layers(plan.regions, ws, base_dir)
    if plan.regions:   # look at the arm and its task, not the whole wearer
        centre = np.mean([region_centre(r, base_dir) for r in plan.regions], axis=0)
        base = ws.T_WB[:3, 3]
        span = float(np.linalg.norm(centre - base)) + sum(s.max_length for s in resolve_modules(ws.modules))
        scene["camera"] = {"target": (0.5 * (centre + base)).round(4).tolist(),
                           "dist": round(max(1.0, 3.0 * span), 3)}
    scene["plan"] = {"task": plan.task, "placement": plan.chosen.placement, "n": plan.chosen.n,
                     "modules": list(plan.chosen.modules), "autonomy": plan.chosen.autonomy,
                     "rule": plan.chosen.rule}
    return scene


def is_finite_scene(scene: dict) -> bool:
    """No NaN or infinity anywhere in the scene's plain numbers (the page cannot draw them)."""
    def ok(x) -> bool:
        if isinstance(x, float):
            return math.isfinite(x)
        if isinstance(x, dict):
            return all(ok(v) for v in x.values())
        if isinstance(x, list):
            return all(ok(v) for v in x)
        return True
    return ok(scene)
