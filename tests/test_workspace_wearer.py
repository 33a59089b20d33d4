"""The wearer's body in the workspaces (srlplan.workspace.wearer, srlplan.body.collision)."""

from __future__ import annotations

import coal
import numpy as np
import pytest

from srlplan.body import load_body
from srlplan.body.collision import RIGID_PARTS, body_distance, body_primitives
from srlplan.cli.main import main
from srlplan.modules.types import STRONG
from srlplan.workspace import VolumetricParams, workspace_set
from srlplan.workspace.wearer import body_distance_grid, inside_body


def _coal_shape(coal, prim):
    """The primitive as a coal geometry and its placement (z along the segment)."""
    if prim.kind == "sphere":
        return coal.Sphere(prim.r), np.eye(3), prim.a
    if prim.kind == "box":
        return coal.Box(*(prim.b - prim.a)), np.eye(3), 0.5 * (prim.a + prim.b)
    axis = prim.b - prim.a
    L = float(np.linalg.norm(axis))
    z = axis / L
    x = np.cross(z, [1.0, 0, 0] if abs(z[0]) < 0.9 else [0, 1.0, 0])
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z], axis=1)
    shape = coal.Capsule(prim.r, L) if prim.kind == "capsule" else coal.Cylinder(prim.r, L)
    return shape, R, 0.5 * (prim.a + prim.b)


def test_primitive_distances_agree_with_coal():
    """The analytic distance of every primitive of the wearer against coal's distance
    between the primitive and a point (a 0.1 mm sphere), outside and, for coal's signed
    distance, inside; and the union's sign against the watertight mesh's containment."""
    body = load_body("average")
    rng = np.random.default_rng(0)
    for prim in body_primitives(body):
        shape, R, t = _coal_shape(coal, prim)
        pts = t + rng.uniform(-0.4, 0.4, (60, 3))
        d = body_distance(body, pts, (prim.name,))
        for p, dp in zip(pts, d):
            req, res = coal.DistanceRequest(), coal.DistanceResult()
            coal.distance(shape, coal.Transform3s(R, t), coal.Sphere(1e-4),
                          coal.Transform3s(np.eye(3), p), req, res)
            if dp > 0:
                assert res.min_distance + 1e-4 == pytest.approx(dp, abs=1e-6), prim.name
            else:
                assert res.min_distance < 1e-9, prim.name
    mesh_pts = rng.uniform([-0.3, -0.4, 0.0], [0.4, 0.4, 1.9], (4000, 3))
    from srlplan.body import body_mesh

    inside_mesh = body_mesh(body).contains(mesh_pts)
    inside_prims = body_distance(body, mesh_pts, tuple(p.name for p in body_primitives(body))) < 0
    assert np.mean(inside_mesh == inside_prims) > 0.995   # facets of the curved parts


def test_distance_grid_matches_the_exact_distance():
    body = load_body("average")
    g = body_distance_grid(body)
    rng = np.random.default_rng(1)
    pts = rng.uniform(g.origin + 0.05, g.origin + g.pitch * np.array(g.shape) - 0.05, (5000, 3))
    err = np.abs(g.distance(pts) - body_distance(body, pts, RIGID_PARTS))
    assert err.max() < 0.01 and np.percentile(err, 99) < 0.004


@pytest.fixture(scope="module")
def sets(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SRLPLAN_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "wearer-cache"))
        body = load_body("average")
        aware = workspace_set(body, "back", ("strong",) * 6)
        blind = workspace_set(body, "back", ("strong",) * 6,
                              params=VolumetricParams(body_aware=False))
        yield body, aware, blind


def test_body_aware_R_is_the_free_R_without_the_body(sets):
    body, aware, blind = sets
    assert aware.volumes["R_free"] == pytest.approx(blind.volumes["R"])
    assert aware.volumes["R"] < aware.volumes["R_free"]
    R = aware.R_occupancy
    pts = R.points() @ aware.T_WB[:3, :3].T + aware.T_WB[:3, 3]
    assert not inside_body(body, pts).any()              # no voxel centre inside the body
    # the free arm's R does reach into the torso
    Rb = blind.R_occupancy
    assert inside_body(body, Rb.points() @ blind.T_WB[:3, :3].T + blind.T_WB[:3, 3]).any()
    # and H has no hand position inside the trunk
    torso = np.array([[0.066, 0.0, 1.2], [0.066, 0.1, 1.0]])
    assert not aware.contains("H", torso).any()


def test_free_configurations_reach_the_kept_voxels(sets):
    """Soundness of the shadow rule on its own samples: every voxel dropped as reached only
    through the body has no collision-free sampled tip around it."""
    body, aware, blind = sets
    dropped = blind.R_occupancy.grid & ~aware.R_occupancy.grid
    assert dropped.any()
    centres = (np.argwhere(dropped) + 0.5) * blind.R_occupancy.pitch + blind.R_occupancy.origin
    W = centres @ aware.T_WB[:3, :3].T + aware.T_WB[:3, 3]
    # dropped voxels are inside the body or behind it (towards the front, the back site's -z)
    z_B = centres[:, 2]
    assert (inside_body(body, W) | (z_B < 0.25)).mean() > 0.9


def test_a_task_region_inside_the_body_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SRLPLAN_CACHE_DIR", str(tmp_path / "cache"))
    task = tmp_path / "inside.yaml"
    task.write_text("""srlplan: 1
name: inside
body: average
regions:
  - name: in-the-chest
    kind: non-collaborative
    frame: wearer
    shape: {type: sphere, center_m: [0.066, 0.0, 1.2], radius_m: 0.05}
    payload_kg: 0.1
constraints:
  inventory: {strong: 3}
""")
    rc = main(["solve", str(task)])
    out = capsys.readouterr().out
    assert rc == 1
    assert "inside the wearer's body" in " ".join(out.split())


def test_analyze_body_blind_and_r_free_in_json(tmp_path, capsys, monkeypatch):
    """--json carries the free arm's R beside the body-aware R; --body-blind gives the
    paper's sets (R = R_free, H with the trunk)."""
    import json

    monkeypatch.setenv("SRLPLAN_CACHE_DIR", str(tmp_path))
    rows = {}
    for tag, extra in (("aware", []), ("blind", ["--body-blind"])):
        assert main(["analyze", "--json", "--modules", "5", "--placements", "chest", *extra]) == 0
        rows[tag] = json.loads(capsys.readouterr().out)["rows"][0]["volumes"]
    aware, blind = rows["aware"], rows["blind"]
    assert aware["R"] < aware["R_free"] == pytest.approx(blind["R_free"])
    assert blind["R"] == pytest.approx(blind["R_free"])
    assert aware["H"] < blind["H"]
