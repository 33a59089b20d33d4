"""Closed-form Canfield module kinematics (paper Methods, T_arm = prod T_i)."""

import math

import casadi as ca
import numpy as np
import pytest

from srlplan.modules.kinematics import (
    arm_transform_casadi,
    arm_transforms,
    module_mid_joints,
    module_transform,
)
from srlplan.modules.types import LIGHTWEIGHT, STRONG


def _random_theta(rng, shape, spec=STRONG):
    return rng.uniform(spec.theta_min, spec.theta_max, shape)


def test_equal_angles_give_pure_extension():
    t = np.full(4, math.radians(40.0))
    T = module_transform((t, t, t), STRONG)
    assert np.allclose(T[:, :3, :3], np.eye(3))
    expected = 2 * STRONG.plate_offset + 2 * STRONG.link * math.sin(math.radians(40))
    assert np.allclose(T[:, 2, 3], expected)
    assert np.allclose(T[:, :2, 3], 0.0)


def test_extension_range_matches_tab_s1():
    assert STRONG.max_length == pytest.approx(0.140)
    assert STRONG.max_length / STRONG.min_length == pytest.approx(4.28, abs=0.01)


def test_rotation_is_proper_and_mirror_property_holds():
    rng = np.random.default_rng(0)
    th = _random_theta(rng, (200, 3))
    T = module_transform((th[:, 0], th[:, 1], th[:, 2]), STRONG)
    R, p = T[:, :3, :3], T[:, :3, 3]
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-12)
    mids = module_mid_joints((th[:, 0], th[:, 1], th[:, 2]), STRONG)
    for i, phi in enumerate((0.0, 2 * math.pi / 3, 4 * math.pi / 3)):
        b_top_local = np.array([STRONG.apothem * math.cos(phi), STRONG.apothem * math.sin(phi),
                                -STRONG.plate_offset])
        b_top = np.einsum("nij,j->ni", R, b_top_local) + p
        m = np.stack(mids[i], axis=-1)
        # each upper link is exactly one link length long
        assert np.allclose(np.linalg.norm(m - b_top, axis=1), STRONG.link)


def test_stack_is_product_and_casadi_matches_numpy():
    rng = np.random.default_rng(1)
    specs = [STRONG, STRONG, LIGHTWEIGHT]
    th = _random_theta(rng, (7, 3, 3))
    frames = arm_transforms(th, specs)
    for k in range(7):
        T = np.eye(4)
        for i, s in enumerate(specs):
            t = th[k, i]
            T = T @ module_transform((np.array([t[0]]), np.array([t[1]]), np.array([t[2]])), s)[0]
            assert np.allclose(frames[k, i], T)
    x = ca.SX.sym("x", 9)
    f = ca.Function("fk", [x], [arm_transform_casadi(x, specs)])
    for k in range(7):
        assert np.allclose(np.array(f(th[k].reshape(-1))), frames[k, -1], atol=1e-12)
