"""Figures of ``srlplan analyze --plot`` (paper Fig. 2B and Fig. 2C) and the 3-D view.

* fig2b.png: r_e, r_ev, r_c (Eq. 1) against n, one panel per placement (Fig. 2B);
* fig2c.png: w_C, w_EV, w_ENV (Eq. 3) stacked against n, one panel per placement (Fig. 2C);
* view: a GLB (trimesh scene: body mesh, the arm's voxels coloured by C, E_V, E_NV,
  a straight arm axis at the nominal pose) or a self-contained HTML page.

All files are written through srlplan.io (atomic).
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from srlplan.errors import SrlplanInputError
from srlplan.io import atomic_write_bytes, atomic_write_text
from srlplan.modules.resolve import resolve_modules

COLOURS = {"C": "#2a9d8f", "E_V": "#e9c46a", "E_NV": "#e76f51"}


def _panels(result):
    placements = list(dict.fromkeys(r["placement"] for r in result.rows))
    return placements, {p: sorted((r for r in result.rows if r["placement"] == p),
                                  key=lambda r: r["n"]) for p in placements}


def _save(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def write_plots(result, out_dir: str | Path) -> list[Path]:
    """Write fig2b.png and fig2c.png into ``out_dir``; returns their paths."""
    # lazy: start-up time: matplotlib (~0.5 s) loads only when a figure is drawn
    import matplotlib

    matplotlib.use("Agg")
    # lazy: as above; pyplot only after the Agg backend is chosen
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    placements, rows = _panels(result)
    k = len(placements)
    fig, axes = plt.subplots(1, k, figsize=(3.6 * k, 3.3), squeeze=False, sharey=True)
    for ax, p in zip(axes[0], placements):
        n = [r["n"] for r in rows[p]]
        for key, label, style in (("r_e", "$r_e$", "o-"), ("r_ev", "$r_{e,v}$", "s--"),
                                  ("r_c", "$r_c$", "^:")):
            ax.plot(n, [r[key] for r in rows[p]], style, label=label, ms=4)
        ax.set_title(p)
        ax.set_xlabel("number of modules n")
        ax.set_xticks(n)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("augmentation ratio")
    axes[0][0].legend()
    fig.suptitle(f"Augmentation ratios (Eq. 1), body {result.body}, method {result.method}", y=1.04)
    paths = [out_dir / "fig2b.png", out_dir / "fig2c.png"]
    _save(fig, paths[0])
    plt.close(fig)

    fig, axes = plt.subplots(1, k, figsize=(3.6 * k, 3.3), squeeze=False, sharey=True)
    for ax, p in zip(axes[0], placements):
        n = np.array([r["n"] for r in rows[p]])
        bottom = np.zeros(len(n))
        for key, name in (("w_C", "C"), ("w_EV", "E_V"), ("w_ENV", "E_NV")):
            vals = np.array([r[key] for r in rows[p]])
            tex = {"C": "C", "E_V": "E_V", "E_NV": "E_{NV}"}[name]
            ax.bar(n, vals, bottom=bottom, color=COLOURS[name], label=f"$w_{{{tex}}}$")
            bottom += vals
        ax.set_title(p)
        ax.set_xlabel("number of modules n")
        ax.set_xticks(n)
        ax.set_ylim(0, 1.0)
    axes[0][0].set_ylabel("workspace ratio $w_{i,n}$")
    axes[0][-1].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.suptitle(f"Workspace ratios (Eq. 3), body {result.body}, method {result.method}", y=1.04)
    _save(fig, paths[1])
    plt.close(fig)
    return paths


def _classified_points(ws, max_points: int = 60_000) -> dict[str, np.ndarray]:
    """Points of R in W, split into C, E_V and E_NV (a regular subsample for the view)."""
    R = ws.R_occupancy
    if R is None:
        raise ValueError("the 3-D view needs the volumetric method")
    pts = R.points() @ ws.T_WB[:3, :3].T + ws.T_WB[:3, 3]
    if len(pts) > max_points:
        pts = pts[:: int(np.ceil(len(pts) / max_points))]
    return {name: pts[ws.contains(name, pts)] for name in ("C", "E_V", "E_NV")}


def write_view(ws, path: str | Path) -> Path:
    """A 3-D scene of the body, the arm axis and R coloured by C / E_V / E_NV.

    ``.glb``: a trimesh scene; ``.html``: a self-contained page (trimesh's viewer).
    """
    # lazy: start-up time: trimesh (~1 s) loads only when a mesh is built or read
    import trimesh

    from srlplan.body import body_mesh

    path = Path(path)
    scene = trimesh.Scene()
    mesh = body_mesh(ws.body).copy()
    mesh.visual.face_colors = [200, 200, 210, 255]
    scene.add_geometry(mesh, node_name="body", geom_name="body")
    for name, pts in _classified_points(ws).items():
        if len(pts):
            rgb = [int(COLOURS[name][i:i + 2], 16) for i in (1, 3, 5)]
            cloud = trimesh.PointCloud(pts, colors=np.tile(rgb + [255], (len(pts), 1)))
            scene.add_geometry(cloud, node_name=name, geom_name=name)
    # the arm at its nominal pose: every module extended, a straight segment along z_B

    length = sum(s.max_length for s in resolve_modules(ws.modules))
    axis = trimesh.creation.cylinder(radius=0.03, segment=[[0, 0, 0], [0, 0, length]])
    axis.apply_transform(ws.T_WB)
    axis.visual.face_colors = [60, 60, 200, 255]
    scene.add_geometry(axis, node_name="arm", geom_name="arm")
    suffix = path.suffix.lower()
    if suffix == ".glb":
        atomic_write_bytes(path, scene.export(file_type="glb"))
    elif suffix in (".html", ".htm"):
        from trimesh.viewer import scene_to_html

        atomic_write_text(path, scene_to_html(scene))
    else:
        raise SrlplanInputError("<cli>", "--view", f"unsupported view file {path.name!r}; "
                                                   "expected a .glb or .html path")
    return path
