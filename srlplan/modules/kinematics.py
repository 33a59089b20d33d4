"""Closed-form forward kinematics of the Robogami module and of serial stacks.

Paper, Methods "SRL Workspace Calculation": each module i has a forward model
T_i(theta) and the arm is T_arm = prod_i T_i(theta), theta in [5, 85] deg.

The module is a Canfield-joint parallel structure (Fig. S1). Its symmetry gives
a closed form: the plane through the three leg mid-joints is a plane of mirror
symmetry, so the top plate is the reflection of the base plate through it.

Frames. The module base frame has its origin at the centre of the module's base
face, z along the module axis. Leg i (i = 0, 1, 2) is hinged at
b_i = a (cos phi_i, sin phi_i, h) with phi_i = 2 pi i / 3, a the apothem and h the
plate offset; motor i tilts the lower link by theta_i above the hinge plane, so
the mid-joint is m_i = b_i + L (cos theta_i u_i + sin theta_i z) with u_i the
radial unit vector. With n the unit normal of the mid-joint plane and
d = n . (m_0 - h z) (the plane's distance from the base hinge centre):

    p_top = h z + 2 d n + R h z,      R = (I - 2 n n^T) diag(1, 1, -1),

a proper rotation by 2 acos(n_z) about z x n. Equal motor angles give R = I and
length 2 h + 2 L sin(theta).

One definition serves numpy (vectorised over samples) and CasADi (symbolic, for
the QP): the maths is written on scalar components through a small ``ops``
namespace.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from srlplan.modules.types import ModuleSpec

_PHI = (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)


class NumpyOps:
    """Elementwise maths on numpy arrays of shape (N,)."""

    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    sqrt = staticmethod(np.sqrt)

    @staticmethod
    def matrix(rows: Sequence[Sequence[Any]]) -> np.ndarray:
        """Rows of (N,) arrays -> array (N, r, c)."""
        return np.stack([np.stack(np.broadcast_arrays(*r), axis=-1) for r in rows], axis=-2)


class CasadiOps:
    """The same maths on CasADi SX/MX scalars."""

    def __init__(self) -> None:
        # lazy: start-up time: casadi (~0.3 s) only for the symbolic path, never for numpy
        import casadi as ca

        self._ca = ca
        self.sin = ca.sin
        self.cos = ca.cos
        self.sqrt = ca.sqrt

    def matrix(self, rows: Sequence[Sequence[Any]]):
        ca = self._ca
        return ca.vertcat(*[ca.horzcat(*r) for r in rows])


def module_mid_joints(theta: Sequence[Any], spec: ModuleSpec, ops: Any = NumpyOps):
    """Mid-joint positions m_i (3 tuples of x, y, z components), base frame."""
    a, L, h = spec.apothem, spec.link, spec.plate_offset
    mids = []
    for t, phi in zip(theta, _PHI):
        r = a + L * ops.cos(t)
        mids.append((r * math.cos(phi), r * math.sin(phi), h + L * ops.sin(t)))
    return mids


def module_transform(theta: Sequence[Any], spec: ModuleSpec, ops: Any = NumpyOps):
    """Homogeneous transform base face -> top face of one module, T_i(theta).

    Args:
        theta: the three motor angles [rad]; numpy arrays of shape (N,) with
            ``NumpyOps`` (returns (N, 4, 4)) or CasADi scalars with ``CasadiOps``
            (returns a 4x4 CasADi matrix).
    """
    h = spec.plate_offset
    m0, m1, m2 = module_mid_joints(theta, spec, ops)
    e1 = [m1[k] - m0[k] for k in range(3)]
    e2 = [m2[k] - m0[k] for k in range(3)]
    nx = e1[1] * e2[2] - e1[2] * e2[1]
    ny = e1[2] * e2[0] - e1[0] * e2[2]
    nz = e1[0] * e2[1] - e1[1] * e2[0]
    norm = ops.sqrt(nx * nx + ny * ny + nz * nz)
    nx, ny, nz = nx / norm, ny / norm, nz / norm
    d = nx * m0[0] + ny * m0[1] + nz * (m0[2] - h)
    # R = (I - 2 n n^T) diag(1, 1, -1)
    r00, r01, r02 = 1 - 2 * nx * nx, -2 * nx * ny, 2 * nx * nz
    r10, r11, r12 = -2 * nx * ny, 1 - 2 * ny * ny, 2 * ny * nz
    r20, r21, r22 = -2 * nx * nz, -2 * ny * nz, 2 * nz * nz - 1
    px = 2 * d * nx + r02 * h
    py = 2 * d * ny + r12 * h
    pz = h + 2 * d * nz + r22 * h
    zero = 0 * nx
    return ops.matrix([
        [r00, r01, r02, px],
        [r10, r11, r12, py],
        [r20, r21, r22, pz],
        [zero, zero, zero, zero + 1],
    ])


def arm_transforms(theta: np.ndarray, specs: Sequence[ModuleSpec]) -> np.ndarray:
    """Forward kinematics of a serial stack, T_arm = prod_i T_i(theta_i).

    Args:
        theta: motor angles [rad], shape (N, n, 3) or (n, 3).
        specs: the n module specs, base first.

    Returns:
        (N, n, 4, 4): the top-face frame of every module in the arm base frame
        (the last one is the end effector). Prefix k gives the (k+1)-module arm.
    """
    theta = np.asarray(theta, dtype=float)
    single = theta.ndim == 2
    if single:
        theta = theta[None]
    if theta.shape[1] != len(specs) or theta.shape[2] != 3:
        raise ValueError(f"theta must be (N, {len(specs)}, 3), got {theta.shape}")
    out = np.empty(theta.shape[:2] + (4, 4))
    acc = np.broadcast_to(np.eye(4), (theta.shape[0], 4, 4))
    for i, spec in enumerate(specs):
        t = theta[:, i, :]
        acc = acc @ module_transform((t[:, 0], t[:, 1], t[:, 2]), spec)
        out[:, i] = acc
    return out[0] if single else out


def arm_transform_casadi(theta, specs: Sequence[ModuleSpec]):
    """Symbolic end-effector transform of the stack (CasADi 4x4), theta of length 3n."""
    ops = CasadiOps()
    T = None
    for i, spec in enumerate(specs):
        Ti = module_transform((theta[3 * i], theta[3 * i + 1], theta[3 * i + 2]), spec, ops)
        T = Ti if T is None else T @ Ti
    return T
