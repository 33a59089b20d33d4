"""Folding-hinge angles of the Robogami legs (srlplan.modules.legs, part 1)."""

import math

import casadi as ca
import numpy as np
import pytest

from srlplan.modules.kinematics import CasadiOps, module_mid_joints
from srlplan.modules.legs import hinge_angles, hinge_constraints, hinge_limits
from srlplan.modules.types import LIGHTWEIGHT, STRONG


def _cols(th):
    return (th[:, 0], th[:, 1], th[:, 2])


@pytest.fixture(scope="module")
def box_samples():
    rng = np.random.default_rng(7)
    return rng.uniform(STRONG.theta_min, STRONG.theta_max, (2000, 3))


def test_equal_angles_fold_is_twice_motor_angle():
    t = np.radians(np.linspace(5, 85, 17))
    ang = hinge_angles((t, t, t), STRONG)
    for i in range(3):
        assert np.allclose(ang.mid[i], 2 * t, atol=1e-12)
        assert np.allclose(ang.top[i], t, atol=1e-12)
        assert np.allclose(ang.twist[i], 0.0, atol=1e-12)
        assert np.array_equal(ang.base[i], t)


def test_numpy_and_casadi_agree(box_samples):
    th = box_samples[:50]
    ang = hinge_angles(_cols(th), LIGHTWEIGHT)
    x = ca.SX.sym("x", 3)
    sym = hinge_angles((x[0], x[1], x[2]), LIGHTWEIGHT, CasadiOps())
    f = ca.Function("h", [x], [ca.vertcat(*sym.mid, *sym.top, *sym.twist)])
    out = np.array(f.map(th.shape[0])(th.T))  # (9, N)
    ref = np.vstack([np.stack(ang.mid), np.stack(ang.top), np.stack(ang.twist)])
    assert np.allclose(out, ref, atol=1e-12)


def test_fold_matches_mirror_formula(box_samples):
    """psi_i = 2 asin(l_i . n / L): the mirror image of the lower link is the upper link."""
    th = box_samples
    mids = [np.stack(m, axis=-1) for m in module_mid_joints(_cols(th), STRONG)]
    n = np.cross(mids[1] - mids[0], mids[2] - mids[0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    ang = hinge_angles(_cols(th), STRONG)
    a, h = STRONG.apothem, STRONG.plate_offset
    for i, phi in enumerate((0.0, 2 * math.pi / 3, 4 * math.pi / 3)):
        b = np.array([a * math.cos(phi), a * math.sin(phi), h])
        lvec = mids[i] - b
        psi_mirror = 2 * np.arcsin(np.einsum("nk,nk->n", lvec, n) / STRONG.link)
        assert np.allclose(ang.mid[i], psi_mirror, atol=1e-10)
        assert np.allclose(ang.top[i], th[:, i], atol=1e-12)


def test_fold_range_over_the_motor_box_is_the_equal_angle_range(box_samples):
    """Unequal angles deviate from psi = 2 theta by tens of degrees but stay in [10, 170] deg."""
    ang = hinge_angles(_cols(box_samples), STRONG)
    psi = np.stack(ang.mid, axis=1)
    assert psi.min() >= 2 * STRONG.theta_min - 1e-12
    assert psi.max() <= 2 * STRONG.theta_max + 1e-12
    assert np.abs(psi - 2 * box_samples).max() > math.radians(20)
    g = np.stack(hinge_constraints(_cols(box_samples), STRONG), axis=1)
    assert g.shape == (box_samples.shape[0], 9)
    assert (g >= 0).all()


def test_limits_bind_outside_the_box():
    lim = hinge_limits(STRONG)
    assert lim.mid[0] == pytest.approx(math.radians(9.5))
    assert lim.mid[1] == pytest.approx(math.radians(170.5))
    assert math.radians(40) < lim.twist < math.radians(45)
    over = np.full(1, math.radians(88.0))  # overstretched: psi = 176 deg
    g = hinge_constraints((over, over, over), STRONG)
    assert g[1][0] < 0 and g[0][0] > 0
    flat = np.full(1, math.radians(2.0))  # nearly flat: psi = 4 deg
    g = hinge_constraints((flat, flat, flat), STRONG)
    assert g[0][0] < 0
    # a strongly unequal command beyond the box violates the twist bound
    g = hinge_constraints((np.array([0.0]), np.array([math.radians(100)]), np.array([0.0])), STRONG)
    assert min(g[2][0], g[5][0], g[8][0]) < 0


def test_casadi_constraint_jacobian_finite_at_symmetric_state():
    x = ca.SX.sym("x", 3)
    g = ca.vertcat(*hinge_constraints((x[0], x[1], x[2]), STRONG, CasadiOps()))
    J = ca.Function("J", [x], [ca.jacobian(g, x)])
    for deg in (5.0, 45.0, 85.0):
        val = np.array(J(np.full(3, math.radians(deg))))
        assert np.isfinite(val).all()
        # along the equal-angle direction psi_0 = 2 theta: the row sums to 2
        assert val[0].sum() == pytest.approx(2.0, abs=1e-9)
        # the twist constraint is stationary at the symmetric state (twist = 0)
        assert np.allclose(val[2], 0.0, atol=1e-12)
