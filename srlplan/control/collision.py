"""Self-collision geometry and velocity-damper rows (paper, Methods "Quadratic
Programming-based Control Policy: Formulation", fourth module constraint).

Bodies, all expressed in the arm base frame ``B``:

* ``plate<k>``, k = 0..n: the face between module k-1 and module k (plate 0 is
  the base face, plate n the end-effector face) with the two plates and motor
  housings on either side of it: a coal ``Cylinder`` of radius = hexagon
  circumradius (= side) and length 2 h (h = plate offset), centred on the face.
* ``m<i>.leg<j>.lower`` / ``.upper``: the two folding panels of leg j of module
  i: coal ``Box`` (link length x leg width x thickness), from the motor hinge to
  the mid-joint and from the mid-joint to the upper hinge.

The default (minimal) pair set: plates that are not adjacent (k, l >= k + 2),
and every leg panel of module i against every plate other than its own two
(i, i+1). Pairs within one module are left to the joint and hinge limits,
which already keep its plates and legs apart.

Per tick (mc_rtc's collision constraint, Kanoun et al. velocity damper):
a vectorised bounding-sphere test picks candidate pairs within iDist; coal gives
the distance d and witness points p_a, p_b of each candidate; with the unit
normal n = (p_b - p_a) / d and the point Jacobians J_a, J_b (CasADi algorithmic
differentiation of the body frames), the row n^T (J_b - J_a) dtheta >=
-xi (d - d_s) / (d_i - d_s) enters one of the QP's reserved collision rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import coal
import numpy as np

from srlplan.control.codegen import compiled
from srlplan.control.config import body_names
from srlplan.modules.kinematics import _PHI, CasadiOps, module_mid_joints, module_transform
from srlplan.modules.types import ModuleSpec


def _cross(a, b):
    return ca.vertcat(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                      a[0] * b[1] - a[1] * b[0])


def body_frames_casadi(theta, specs: list[ModuleSpec]) -> tuple[list, list]:
    """Frames (4x4 SX) of every body in :func:`body_names` order, arm base frame, and
    the end points (hinge, mid-joint) of every leg panel, in the same frame."""
    ops = CasadiOps()
    face = ca.SX.eye(4)
    faces = [face]
    legs, ends = [], []
    for i, spec in enumerate(specs):
        th = (theta[3 * i], theta[3 * i + 1], theta[3 * i + 2])
        T = module_transform(th, spec, ops)
        mids = module_mid_joints(th, spec, ops)
        a, h, L = spec.apothem, spec.plate_offset, spec.link
        R_top = T[:3, :3]
        for phi, m in zip(_PHI, mids):
            c, s = math.cos(phi), math.sin(phi)
            b = ca.vertcat(a * c, a * s, h)
            m = ca.vertcat(*m)
            t_top = R_top @ ca.DM([a * c, a * s, -h]) + T[:3, 3]
            axis = ca.DM([-s, c, 0.0])
            for start, end, y in ((b, m, axis), (m, t_top, R_top @ axis)):
                x = (end - start) / L
                y = y - ca.dot(y, x) * x
                y = y / ca.norm_2(y)
                z = _cross(x, y)
                F = ca.SX.eye(4)
                F[:3, 0], F[:3, 1], F[:3, 2] = x, y, z
                F[:3, 3] = 0.5 * (start + end)
                legs.append(face @ F)
                ends.append((face[:3, :3] @ start + face[:3, 3], face[:3, :3] @ end + face[:3, 3]))
        # the two panels of a leg share the mid-joint: use one expression for it
        for j in range(len(ends) - 6, len(ends), 2):
            ends[j + 1] = (ends[j][1], ends[j + 1][1])
        face = face @ T
        faces.append(face)
    return faces + legs, ends


@dataclass
class Body:
    """A collision body: coal geometry plus the bounds used by the broad phase.

    The support (half-width) of the body along a unit direction u is
    sum_i half[i] |u . a_i| + disc * sqrt(1 - (u . a_z)^2), with a_i the frame
    axes: a box has ``half`` = its half extents and ``disc`` = 0; a cylinder has
    half = (0, 0, half-length) and ``disc`` = its radius.
    """

    name: str
    geometry: object
    radius: float  # bounding sphere about the frame origin [m]
    half: tuple[float, float, float]
    disc: float


def make_bodies(specs: list[ModuleSpec], leg_width: float, leg_thickness: float) -> list[Body]:
    """coal geometry of every body (see module docstring)."""
    n = len(specs)
    out = []
    for k in range(n + 1):
        s = specs[min(k, n - 1)]
        r, half = s.plate_side, s.plate_offset
        out.append(Body(f"plate{k}", coal.Cylinder(r, 2.0 * half), math.hypot(r, half),
                        (0.0, 0.0, half), r))
    for i, s in enumerate(specs):
        rad = 0.5 * math.sqrt(s.link ** 2 + leg_width ** 2 + leg_thickness ** 2)
        for j in range(3):
            for part in ("lower", "upper"):
                out.append(Body(f"m{i}.leg{j}.{part}",
                                coal.Box(s.link, leg_width, leg_thickness), rad,
                                (0.5 * s.link, 0.5 * leg_width, 0.5 * leg_thickness), 0.0))
    return out


def default_pairs(n: int) -> list[tuple[str, str]]:
    """The minimal self-collision set (module docstring)."""
    pairs = [(f"plate{k}", f"plate{m}") for k in range(n + 1) for m in range(k + 2, n + 1)]
    for i in range(n):
        for j in range(3):
            for part in ("lower", "upper"):
                for k in range(n + 1):
                    if k not in (i, i + 1):
                        pairs.append((f"m{i}.leg{j}.{part}", f"plate{k}"))
    return pairs


@dataclass
class CollisionRow:
    """One active pair this tick."""

    pair: int
    distance: float
    row: np.ndarray      # (3n,) coefficients of d_dot in dtheta
    lower: float         # lower bound of row . dtheta [m/s]


@dataclass
class SelfCollisionModel:
    """Collision bodies, pairs and per-body point-Jacobian functions of one arm.

    Built once per configuration (construction cost excluded from the tick);
    :meth:`rows` runs every tick. Keeps the automatic damping of each pair
    while it stays inside its interaction distance (mc_rtc's behaviour).
    """

    specs: list[ModuleSpec]
    pairs: list[tuple[int, int]]
    interaction: np.ndarray   # (P,)
    safety: np.ndarray        # (P,)
    damping: np.ndarray       # (P,), 0 = automatic
    damping_offset: float
    leg_width: float = 0.049
    leg_thickness: float = 0.004
    jit: bool = False
    names: list[str] = field(init=False)
    bodies: list[Body] = field(init=False)
    _xi: dict = field(init=False, default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.specs)
        self.names = body_names(n)
        self.bodies = make_bodies(self.specs, self.leg_width, self.leg_thickness)
        th = ca.SX.sym("theta", 3 * n)
        frames, ends = body_frames_casadi(th, self.specs)
        idx = np.array(self.pairs, dtype=int).reshape(-1, 2)
        n_plates = n + 1
        plane: dict = {}

        def height(k, pt):  # signed height of a leg end point above plate k
            key = (k, id(pt))
            if key not in plane:
                plane[key] = ca.dot(frames[k][:3, 2], pt - frames[k][:3, 3])
            return plane[key]

        gap = []
        for a, b in idx:
            A, B = self.bodies[a], self.bodies[b]
            if a >= n_plates and b < n_plates:
                # leg panel vs plate: both panel end points on one side of the plate's
                # slab, by more than the panel's half width (its support bound)
                e1, e2 = ends[a - n_plates]
                s1, s2 = height(b, e1), height(b, e2)
                side = ca.fmin(ca.fabs(s1), ca.fabs(s2)) * ca.sign(s1 * s2)
                gap.append(side - 0.5 * self.leg_width - B.half[2])
            else:
                gap.append(self._lower_bound(frames[a], frames[b], A, B))
        self.frames_fn = ca.Function("srlplan_body_frames", [th], [ca.densify(ca.horzcat(
            *[ca.vertcat(ca.reshape(F[:3, :3].T, 9, 1), F[:3, 3]) for F in frames])),
            ca.densify(ca.vertcat(*gap)) if gap else ca.DM.zeros(0, 1)])
        if self.jit and gap:
            self.frames_fn = compiled(self.frames_fn)
        pl = ca.SX.sym("p_local", 3)
        self._point_jac = [ca.Function(f"pj_{k}", [th, pl], [ca.jacobian(
            F[:3, :3] @ pl + F[:3, 3], th)]) for k, F in enumerate(frames)]
        self._ia, self._ib = idx[:, 0], idx[:, 1]
        self._half = np.array([b.half for b in self.bodies])
        self._disc = np.array([b.disc for b in self.bodies])
        self._fbuf, self._feval = self.frames_fn.buffer()
        self._th = np.zeros(3 * n)
        self._fr = np.zeros(12 * len(self.bodies))
        self._gap = np.zeros(len(self.pairs))
        self._fbuf.set_arg(0, memoryview(self._th))
        self._fbuf.set_res(0, memoryview(self._fr))
        self._fbuf.set_res(1, memoryview(self._gap))
        self._req = coal.DistanceRequest()
        self._res = coal.DistanceResult()

    @staticmethod
    def _support(u, F, body: Body):
        """Half-width of ``body`` (frame F) along the unit direction u (symbolic)."""
        c = [ca.dot(u, F[:3, i]) for i in range(3)]
        s = sum(h * ca.fabs(ci) for h, ci in zip(body.half, c) if h > 0)
        if body.disc > 0:
            s = s + body.disc * ca.sqrt(ca.fmax(0.0, 1.0 - c[2] * c[2]))
        return s

    @classmethod
    def _lower_bound(cls, Fa, Fb, a: Body, b: Body):
        """Lower bound of the distance between two bodies (broad phase, symbolic).

        The largest of: the bounding-sphere gap, and the support gaps along the
        z axis of either body (a plate's normal, a leg panel's thin axis), i.e.
        a separating-axis test on two axes.
        """
        dc = Fb[:3, 3] - Fa[:3, 3]
        lb = ca.norm_2(dc) - a.radius - b.radius
        for F, own, other, Fo in ((Fa, a, b, Fb), (Fb, b, a, Fa)):
            u = F[:3, 2]
            lb = ca.fmax(lb, ca.fabs(ca.dot(u, dc)) - own.half[2] - cls._support(u, Fo, other))
        return lb

    @classmethod
    def from_config(cls, cfg, specs: list[ModuleSpec], jit: bool = False) -> SelfCollisionModel:
        """From ``constraints.self_collision`` of a ControllerConfig (``jit``: compile the
        frame/broad-phase function, see :func:`srlplan.control.codegen.compiled`)."""
        n = len(specs)
        names = body_names(n)
        index = {b: k for k, b in enumerate(names)}
        if cfg.pairs is not None:
            raw = [(p.body_a, p.body_b, p.interaction_distance, p.safety_distance, p.damping)
                   for p in cfg.pairs]
        else:
            raw = [(a, b, cfg.interaction_distance, cfg.safety_distance, cfg.damping)
                   for a, b in default_pairs(n)]
        return cls(specs=specs, pairs=[(index[r[0]], index[r[1]]) for r in raw],
                   interaction=np.array([r[2] for r in raw], float),
                   safety=np.array([r[3] for r in raw], float),
                   damping=np.array([r[4] for r in raw], float),
                   damping_offset=cfg.automatic_damping_offset,
                   leg_width=cfg.leg_width, leg_thickness=cfg.leg_thickness, jit=jit)

    def pair_name(self, p: int) -> str:
        return f"collision:{self.names[self.pairs[p][0]]}/{self.names[self.pairs[p][1]]}"

    def frames(self, theta: np.ndarray) -> np.ndarray:
        """(12, B): rotation (row-major) and origin of every body; also refreshes
        :attr:`lower_bounds` (broad-phase distance bounds of every pair)."""
        self._th[:] = theta
        self._feval()
        return self._fr.reshape(-1, 12).T.copy()

    @property
    def lower_bounds(self) -> np.ndarray:
        """(P,) broad-phase lower bounds of the pair distances at the last :meth:`frames`."""
        return self._gap.copy()

    def distances(self, theta: np.ndarray, which=None) -> np.ndarray:
        """coal distances of pairs ``which`` (default all) at ``theta`` [m] (diagnostics, tests)."""
        fr = self.frames(theta)
        which = range(len(self.pairs)) if which is None else which
        return np.array([self._distance(fr, p)[0] for p in which])

    def _distance(self, fr: np.ndarray, p: int):
        a, b = self.pairs[p]
        ta = coal.Transform3s(fr[:9, a].reshape(3, 3), fr[9:, a])
        tb = coal.Transform3s(fr[:9, b].reshape(3, 3), fr[9:, b])
        self._res.clear()
        d = coal.distance(self.bodies[a].geometry, ta, self.bodies[b].geometry, tb,
                          self._req, self._res)
        return d, self._res.getNearestPoint1(), self._res.getNearestPoint2(), self._res.normal

    def rows(self, theta: np.ndarray, dtheta: np.ndarray, limit: int) -> list[CollisionRow]:
        """Velocity-damper rows of the ``limit`` nearest pairs inside their iDist."""
        if not self.pairs:
            return []
        fr = self.frames(theta)
        cand = np.flatnonzero(self._gap < self.interaction)
        found = []
        for p in cand:
            d, pa, pb, normal = self._distance(fr, int(p))
            if d < self.interaction[p]:
                found.append((d, int(p), pa, pb, normal))
        active = set()
        out = []
        found.sort(key=lambda f: f[0])
        for d, p, pa, pb, normal in found[:limit]:
            active.add(p)
            a, b = self.pairs[p]
            nvec = np.asarray(normal, float)  # unit, from body a to body b
            la = fr[:9, a].reshape(3, 3).T @ (pa - fr[9:, a])
            lb = fr[:9, b].reshape(3, 3).T @ (pb - fr[9:, b])
            Ja = np.asarray(self._point_jac[a](theta, la))
            Jb = np.asarray(self._point_jac[b](theta, lb))
            row = nvec @ (Jb - Ja)
            di, ds = self.interaction[p], self.safety[p]
            xi = self.damping[p]
            if xi == 0.0:
                if p not in self._xi:
                    self._xi[p] = max(-float(row @ dtheta), 0.0) + self.damping_offset
                xi = self._xi[p]
            out.append(CollisionRow(p, float(d), row, -xi * (d - ds) / (di - ds)))
        for p in list(self._xi):
            if p not in active:
                del self._xi[p]
        return out
