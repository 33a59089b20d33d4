"""R_n by composition (srlplan.workspace.robot) and the voxel set (occupancy)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from srlplan.modules.kinematics import arm_transforms, module_transform
from srlplan.modules.types import STRONG
from srlplan.workspace.occupancy import Occupancy, close_and_fill, empty_grid, mark
from srlplan.workspace.robot import (
    compose,
    module_poses,
    module_reaches,
    robot_workspaces,
    single_module_workspace,
    voxel_distance,
)


def test_module_reaches_accepts_every_forward_kinematics_point():
    rng = np.random.default_rng(3)
    t = rng.uniform(STRONG.theta_min, STRONG.theta_max, (5000, 3))
    p = module_transform((t[:, 0], t[:, 1], t[:, 2]), STRONG)[:, :3, 3]
    assert module_reaches(STRONG, p).all()


def test_module_reaches_rejects_points_off_the_workspace():
    # above the fully extended top, below the flat one, and far to the side
    pts = np.array([[0, 0, STRONG.max_length + 0.005], [0, 0, STRONG.min_length - 0.005],
                    [0.2, 0, 0.08], [0, 0, -0.05]])
    assert not module_reaches(STRONG, pts).any()


def test_single_module_volume_converges_with_resolution():
    v = [single_module_workspace(STRONG, r).volume for r in (32, 64, 96)]
    assert abs(v[1] - v[2]) / v[2] < 0.005
    assert abs(v[0] - v[2]) / v[2] < 0.01


def test_composition_contains_direct_samples_of_the_stack():
    """Every tip position of randomly sampled 1-3-module stacks lies in R_n or in the
    voxel layer around it (the centre rule drops boundary voxels whose centre is out)."""
    rs = robot_workspaces([STRONG] * 3, resolution=32, pose_samples=7)
    rng = np.random.default_rng(0)
    th = rng.uniform(STRONG.theta_min, STRONG.theta_max, (20000, 3, 3))
    tips = arm_transforms(th, [STRONG] * 3)[:, :, :3, 3]
    for n in (1, 2, 3):
        R = rs[n - 1]
        grown = Occupancy(R.origin, R.pitch, ndimage.binary_dilation(R.grid, iterations=1))
        assert grown.contains(tips[:, n - 1]).mean() > 0.999, n
        assert R.contains(tips[:, n - 1]).mean() > 0.85, n
    # prefix property: R_2 is inside R_3's bounding box and smaller
    assert rs[1].volume < rs[2].volume


def test_a_cavity_the_filling_closes_is_reopened():
    """The push-close-fill candidate closes every enclosed cavity; the interior test and the
    minimisation must re-open a genuine one. Constructed case: the inner set is a spherical
    shell about the top frame's origin whose inner radius exceeds the distance rho from a
    point c to every top-centre position of the module. Then T(theta)^{-1} c is within rho
    of the shell's centre for every theta, so c is in none of the moved shells: the union
    (closed, the shell is thick) has an enclosed cavity around c."""
    tops = module_poses(STRONG, 9)[:, :3, 3]
    c = 0.5 * (tops.min(0) + tops.max(0))
    rho = float(np.linalg.norm(tops - c, axis=1).max())
    r_in, r_out = rho + 0.015, rho + 0.045
    occ = empty_grid(np.full(3, -r_out), np.full(3, r_out), 0.003, pad=4)
    idx = np.indices(occ.shape).reshape(3, -1).T
    rad = np.linalg.norm((idx + 0.5) * occ.pitch + occ.origin, axis=1)
    grid = ((rad > r_in) & (rad < r_out)).reshape(occ.shape)
    shell = Occupancy(occ.origin, occ.pitch, grid, voxel_distance(grid, occ.pitch))
    out = compose(shell, STRONG, 40)
    assert not out.contains(c[None])[0]
    assert close_and_fill(out.grid)[tuple(out.index(c[None])[0][0])]   # the fill closed it
    # every point at mid-shell radius from a sampled pose's top frame is in the union
    rng = np.random.default_rng(0)
    t = rng.uniform(STRONG.theta_min, STRONG.theta_max, (300, 3))
    T = module_transform((t[:, 0], t[:, 1], t[:, 2]), STRONG)
    d = rng.normal(size=(300, 3))
    d *= 0.5 * (r_in + r_out) / np.linalg.norm(d, axis=1, keepdims=True)
    assert out.contains(np.einsum("kij,kj->ki", T[:, :3, :3], d) + T[:, :3, 3]).mean() > 0.97


def test_straight_stack_reach_is_the_maximum_length_not_beyond():
    """Drift check: along the base axis R_n's farthest voxel centre lies within one voxel
    below n * max_length (the fully extended stack), never beyond it."""
    rs = robot_workspaces([STRONG] * 4, resolution=32)
    for n, R in enumerate(rs, 1):
        pts = R.points()
        axial = pts[np.linalg.norm(pts[:, :2], axis=1) < R.pitch]
        top = axial[:, 2].max()
        assert top <= n * STRONG.max_length + 1e-9, n
        assert top >= n * STRONG.max_length - 1.5 * R.pitch, n


def test_pose_grid_includes_the_motor_limits():
    P = module_poses(STRONG, 3)
    heights = np.sort(P[:, 2, 3])
    assert heights[0] == pytest.approx(STRONG.min_length)
    assert heights[-1] == pytest.approx(STRONG.max_length)


def test_occupancy_contains_points_roundtrip():
    occ = empty_grid(np.zeros(3), np.ones(3), 0.1)
    occ.grid[3:6, 3:6, 3:6] = True
    c = occ.points()
    assert len(c) == 27 and occ.contains(c).all()
    assert occ.volume == pytest.approx(27e-3)
    assert not occ.contains(np.array([[5.0, 5.0, 5.0], [-1.0, 0.5, 0.5]])).any()
    back = Occupancy.from_npz(np.load(__import__("io").BytesIO(occ.to_bytes())))
    assert np.array_equal(back.grid, occ.grid) and back.pitch == occ.pitch


def test_short_stacks_do_not_depend_on_the_push_pose_grid():
    """The push only locates the boundary; the signed distance is minimised over the motor
    angles, so R_2 is the same (to 0.5 %) with a 5- or a 13-per-axis push grid."""
    r1 = single_module_workspace(STRONG, 32)
    v = [compose(r1, STRONG, 32, m).volume for m in (5, 13)]
    assert abs(v[1] / v[0] - 1) < 0.005


def test_levels_resumed_from_the_cache_equal_one_run():
    """A chain resumed from a cached level (its grid and signed distance) gives the same
    sets as one run."""
    rs = robot_workspaces([STRONG] * 3, resolution=32, pose_samples=7)
    for j in (0, 1):
        resumed = robot_workspaces([STRONG] * (2 - j), resolution=32, pose_samples=7, start=rs[j])
        for a, b in zip(rs[j + 1:], resumed):
            assert np.array_equal(a.grid, b.grid) and a.pitch == b.pitch
