"""The human arms workspace H (both arms) as a voxel set in the wearer frame W.

Paper, Methods "SRL Workspace Calculation": a 4-DoF arm per side (shoulder 3,
elbow 1) within the paper's joint limits; H is the union of both arms' hand
positions. The map from the 4-D joint box to 3-D is onto a solid set.

Composition (as for R): the three shoulder axes meet at the shoulder centre s,
so hand(q1, q2, q3, q4) = s + S(q1, q2, q3) a(q4), with a(q4) = hand(0, 0, 0, q4) - s
the elbow arc and S the shoulder rotation. S is recovered from two forward
kinematics calls (q4 = 0 and a bent elbow), both through
:func:`srlplan.body.hand_positions` (the single definition of the arm), and the
identity is checked on every call. Then k^3 shoulder rotations times m elbow
angles are one BLAS product instead of k^3 m chain evaluations.

Every voxel a hand position falls in is marked (hit rule); the closing rule of
:func:`srlplan.workspace.occupancy.close_and_fill` closes the gaps between
neighbouring samples and fills the interior. The hit rule overshoots the
boundary by a fraction of a voxel: volumes are extrapolated from two
resolutions and the residual is reported (docs/fidelity.md).
"""

from __future__ import annotations

import numpy as np

from srlplan.body import JOINTS, SIDES, arm_joint_limits, hand_positions, human_model, joint_name
from srlplan.workspace.occupancy import Occupancy, close_and_fill, empty_grid, push


def _frames(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Orthonormal frames (N, 3, 3) whose columns are built from vectors a, b (N, 3)."""
    e1 = a / np.linalg.norm(a, axis=-1, keepdims=True)
    e3 = np.cross(a, b)
    e3 /= np.linalg.norm(e3, axis=-1, keepdims=True)
    return np.stack([e1, np.cross(e3, e1), e3], axis=-1)


def shoulder_rotations_and_arc(body, side: str, shoulder_per_axis: int, elbow_samples: int):
    """(S (K, 3, 3), arc (m, 3), s (3,)): hand = s + S_k arc_j for every (k, j)."""
    lo, hi = arm_joint_limits(body)
    model = human_model(body)
    axes = [np.linspace(lo[i], hi[i], shoulder_per_axis) for i in range(3)]
    qs = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    q_bend = 0.5 * (lo[3] + hi[3]) if hi[3] - lo[3] > 0.5 else hi[3]
    zero = np.zeros((1, 3))
    s = body.shoulder_position(side)
    ref = [hand_positions(body, side, np.c_[zero, [[q4]]], model)[0] - s for q4 in (lo[3], q_bend)]
    F0 = _frames(ref[0][None], ref[1][None])[0]
    cur = [hand_positions(body, side, np.c_[qs, np.full(len(qs), q4)], model) - s
           for q4 in (lo[3], q_bend)]
    S = _frames(cur[0], cur[1]) @ F0.T
    q4 = np.linspace(lo[3], hi[3], elbow_samples)
    arc = hand_positions(body, side, np.c_[np.zeros((elbow_samples, 3)), q4], model) - s
    # the composition identity must hold (concurrent shoulder axes); check a subset
    idx = np.linspace(0, len(qs) - 1, 64).astype(int)
    j = elbow_samples // 3
    direct = hand_positions(body, side, np.c_[qs[idx], np.full(len(idx), q4[j])], model)
    if not np.allclose(direct, s + S[idx] @ arc[j], atol=1e-9):
        raise ValueError("shoulder axes of the body model are not concurrent; "
                         "H cannot be composed (srlplan.workspace.human)")
    return S, arc, s


def _shoulder_axes(body, side: str) -> np.ndarray:
    """Unit axes (3, 3) of the three shoulder joints in W, read from the Pinocchio model;
    checks that they are concurrent at the shoulder centre with aligned placements."""
    model = human_model(body)
    axes = []
    for k, joint in enumerate(JOINTS[:3]):
        jid = model.getJointId(joint_name(side, joint))
        M = model.jointPlacements[jid]
        if not np.allclose(M.rotation, np.eye(3)) or (k > 0 and not np.allclose(M.translation, 0)):
            raise ValueError("shoulder joints must be concurrent and aligned for H's exact test")
        axes.append(np.asarray(model.joints[jid].extract().axis, dtype=float))
    return np.array(axes)


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def _perpendicular(w: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The part of x (N, 3) perpendicular to unit w (3,)."""
    return x - (x @ w)[:, None] * w


def _angle_basis(w: np.ndarray, x: np.ndarray, y: np.ndarray,
                 xp: np.ndarray | None = None) -> np.ndarray:
    """Paden-Kahan subproblem 1: the angle about unit w (3,) taking x (N, 3) to y (N, 3).

    ``xp``: :func:`_perpendicular` (w, x) when the caller already has it (the same x is
    used for both branches of subproblem 2)."""
    xp = _perpendicular(w, x) if xp is None else xp
    yp = _perpendicular(w, y)
    cx = xp[:, 1] * yp[:, 2] - xp[:, 2] * yp[:, 1]
    cy = xp[:, 2] * yp[:, 0] - xp[:, 0] * yp[:, 2]
    cz = xp[:, 0] * yp[:, 1] - xp[:, 1] * yp[:, 0]
    return np.arctan2(cx * w[0] + cy * w[1] + cz * w[2], np.einsum("ij,ij->i", xp, yp))


def arm_reaches(body, side: str, pts: np.ndarray, rotation_samples: int = 96) -> np.ndarray:
    """Is ``pts`` (N, 3) in W a hand position of one arm? bool (N,) (the centre rule for H).

    hand = s + R1(q1) R2(q2) R3(q3) a(q4) with concurrent shoulder axes: the
    distance |p - s| fixes the elbow angle q4 (|a(q4)| is monotonic; tabulated);
    for each of ``rotation_samples`` values of q3, the two-axis problem
    R1(q1) R2(q2) v = p - s, v = R3(q3) a(q4), is solved in closed form (Paden-Kahan
    subproblem 2, both branches) and the joint limits are checked. The only
    approximation is the sampling of q3 (a union over a 1-D family).
    """
    lo, hi = arm_joint_limits(body)
    w1, w2, w3 = _shoulder_axes(body, side)
    s = body.shoulder_position(side)
    model = human_model(body)
    q4_tab = np.linspace(lo[3], hi[3], 2001)
    r_tab = np.linalg.norm(hand_positions(body, side, np.c_[np.zeros((2001, 3)), q4_tab], model)
                           - s, axis=1)
    if not np.all(np.diff(r_tab) < 0) and not np.all(np.diff(r_tab) > 0):
        raise ValueError("hand distance is not monotonic in the elbow angle")
    order = np.argsort(r_tab)
    d = np.asarray(pts, dtype=float) - s
    r = np.linalg.norm(d, axis=1)
    inside = np.zeros(len(d), dtype=bool)
    ok = (r >= r_tab.min()) & (r <= r_tab.max())
    idx = np.nonzero(ok)[0]
    if idx.size == 0:
        return inside
    d, r = d[idx], r[idx]
    q4 = np.interp(r, r_tab[order], q4_tab[order])
    a = hand_positions(body, side, np.c_[np.zeros((len(q4), 3)), q4], model) - s
    a *= (r / np.linalg.norm(a, axis=1))[:, None]
    # work in the orthonormal basis (e1, e2, e3) = (w1, unit(w2 - c12 w1), unit(w1 x w2))
    c12 = float(w1 @ w2)
    cr = np.cross(w1, w2)
    sn = float(np.linalg.norm(cr))
    E = np.array([w1, (w2 - c12 * w1) / sn, cr / sn])
    W2 = E @ w2                                     # (c12, sn, 0)
    D = d @ E.T                                     # target in the basis
    found = np.zeros(len(d), dtype=bool)
    todo = np.arange(len(d))
    for q3 in np.linspace(lo[2], hi[2], rotation_samples):
        if todo.size == 0:
            break
        V = a[todo] @ (E @ _rot(w3, q3)).T          # v = R3(q3) a, in the basis
        Dt, rt = D[todo], r[todo]
        pv = V @ W2                                  # w2 . v
        pd = Dt[:, 0]                                # w1 . d
        alpha = (c12 * pv - pd) / (c12 ** 2 - 1)
        beta = (c12 * pd - pv) / (c12 ** 2 - 1)
        g2 = (rt ** 2 - alpha ** 2 - beta ** 2 - 2 * alpha * beta * c12) / sn ** 2
        solv = g2 >= 0
        g = np.sqrt(np.where(solv, g2, 0.0)) * sn
        # z = alpha w1 + beta w2 + gamma (w1 x w2), in the basis
        zx = alpha + beta * c12
        zy = beta * sn
        hit = np.zeros(todo.size, dtype=bool)
        Vp = _perpendicular(W2, V)
        for zz in (g, -g):
            # theta2: rotation about w2 taking v to z (subproblem 1)
            t2 = _angle_basis(W2, V, np.stack([zx, zy, zz], axis=1), Vp)
            # theta1: rotation about w1 = e1 taking z to d
            t1 = np.arctan2(zy * Dt[:, 2] - zz * Dt[:, 1], zy * Dt[:, 1] + zz * Dt[:, 2])
            hit |= (solv & (t1 >= lo[0] - 1e-9) & (t1 <= hi[0] + 1e-9)
                    & (t2 >= lo[1] - 1e-9) & (t2 <= hi[1] + 1e-9))
        found[todo[hit]] = True
        todo = todo[~hit]
    inside[idx] = found
    return inside


def human_workspace(body, pitch: float, shoulder_per_axis: int = 48,
                    elbow_samples: int = 48, refine_layers: int = 2) -> Occupancy:
    """H: hand positions of both arms, voxelised at ``pitch`` [m] in W.

    Push the joint-grid samples (hit rule), close and fill, then re-test the outer
    ``refine_layers`` voxel layers with :func:`arm_reaches` (the centre rule), which
    removes the hit rule's overshoot.
    """
    arms = [shoulder_rotations_and_arc(body, side, shoulder_per_axis, elbow_samples)
            for side in SIDES]
    reach = max(float(np.linalg.norm(arc, axis=1).max()) for _, arc, _ in arms)
    centres = np.array([s for _, _, s in arms])
    occ = empty_grid(centres.min(0) - reach, centres.max(0) + reach, pitch)
    for S, arc, s in arms:
        poses = np.zeros((len(S), 4, 4))
        poses[:, :3, :3] = S
        poses[:, :3, 3] = s
        poses[:, 3, 3] = 1.0
        push(occ, arc, poses)
    out = Occupancy(occ.origin, occ.pitch, close_and_fill(occ.grid))
    if refine_layers:
        band = np.argwhere(out.boundary(refine_layers))
        c = (band + 0.5) * pitch + out.origin
        keep = np.zeros(len(c), dtype=bool)
        for side in SIDES:  # each arm tests only the centres the other has not reached
            rest = np.nonzero(~keep)[0]
            keep[rest] = arm_reaches(body, side, c[rest])
        drop = band[~keep]
        out.grid[drop[:, 0], drop[:, 1], drop[:, 2]] = False
    return out
