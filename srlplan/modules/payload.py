"""Static payload capacity of a Robogami stack (paper, Methods "Robogami Third Arm:
Design and Capacity", Fig. S7, Tab. S1), from each module's declared physical parameters.

**Load.** In a pose, module i (0 = base) is driven by its own three motors, which must
hold the gravity moment about its base face of everything beyond it::

    M_i = | sum_{j >= i} m_j (c_j - b_i) x g  +  P (t - b_i) x g |,

with b_i the centre of module i's base face, c_j the centre of module j (mid-way between
its faces), t the tip and P the payload. The planner uses Fig. S7's pose, the one the
paper measured and calls "the most challenging orientation for the base motors": the arm
straight, horizontal and fully extended (every module ``ModuleSpec.max_length`` long), so
the lever arms are distances along the beam. :func:`gravity_moments` takes any pose
(module frames from the forward kinematics) for a task that needs another.

**Strength.** A bending moment on a Canfield module is carried by its three legs as
axial forces at the hinge radius a (the apothem): the worst leg carries 2 M / (3 a). A
leg's motor holds an axial force through its link of length L, so the moment a module
can hold is proportional to (a / L) times the motor torque left once the motor holds the
folded origami leg itself at full extension::

    M_max,i = K * (a_i / L_i) * (tau_stall,i - TAU_HOLD)

K lumps the leg pose at full extension (the share of the axial force the link's angle
turns into motor torque) and the failure criterion of the experiments; TAU_HOLD is the
torque the folding hinges and the leg's own weight take at full extension. Both are
properties of the shared origami leg design, not of a module type: the same two constants
serve every module, built-in or plugin, and a module's ``kind`` plays no part. A 3 N m
module therefore holds more than a 1.4 N m one of the same geometry, and a module whose
motors cannot exceed TAU_HOLD holds nothing.

**Capacity.** The largest P for which every module holds (a negative value: the stack
cannot even hold itself, by that many kg at the tip)::

    P_max = min_i ( M_max,i / g - sum_{j >= i} m_j |c_j - b_i|_h ) / |t - b_i|_h

(|.|_h the horizontal lever arm). Calibration (:func:`calibrate`): least squares on the
log of the three Tab. S1 capacities (3000 g one strong, 1000 g two strong, 300 g two strong
+ one lightweight) over (K, TAU_HOLD). Two constants, three rows: a static moment balance
cannot make a second strong module cost two thirds of the capacity, so rows one and two
keep residuals of -12.6 % and +12.3 % while row three is met (docs/modules.md). The
planner divides the capacity by a safety factor (``constraints.payload_safety_factor``,
default :data:`DEFAULT_SAFETY_FACTOR`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from srlplan.modules.types import BUILTIN_MODULES, ModuleSpec

G = 9.81
"""Gravity [m/s^2]."""

TAB_S1: tuple[tuple[tuple[str, ...], float], ...] = (
    (("strong",), 3.0),
    (("strong", "strong"), 1.0),
    (("strong", "strong", "lightweight"), 0.3),
)
"""Measured payload capacities of Tab. S1 / Fig. S7 [kg], stacks base first."""

K_LEG = 3.87783
"""Moment per unit of (a / L) x net motor torque [-], fitted by :func:`calibrate` (stored
so that a plan does not depend on running an optimiser; the tests refit and compare)."""
TAU_HOLD = 0.38080
"""Motor torque spent holding the folded leg at full extension [N m], fitted with K_LEG."""

DEFAULT_SAFETY_FACTOR = 1.25
"""Default ratio of modelled capacity to planned payload. The model overestimates the two
strong modules' measured 1.0 kg by 12.3 % (its largest optimistic residual); at 1.25 every
Tab. S1 stack is planned at least 10 % below its measured capacity (docs/modules.md)."""


def moment_capacity(spec: ModuleSpec, k_leg: float = K_LEG, tau_hold: float = TAU_HOLD) -> float:
    """Largest bending moment about its base face a module's motors hold [N m] (>= 0)."""
    return max(0.0, k_leg * spec.apothem / spec.link * (spec.motor_stall_torque - tau_hold))


def straight_beam(specs: Sequence[ModuleSpec]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fig. S7's pose: (base-face centres (n,3), module centres (n,3), tip (3,)) of the
    arm straight along +x, horizontal, every module fully extended."""
    lengths = np.array([s.max_length for s in specs], dtype=float)
    base = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    x = np.zeros((len(specs), 3))
    bases, centres = x.copy(), x.copy()
    bases[:, 0], centres[:, 0] = base, base + 0.5 * lengths
    return bases, centres, np.array([float(lengths.sum()), 0.0, 0.0])


def gravity_moments(specs: Sequence[ModuleSpec], bases: np.ndarray, centres: np.ndarray,
                    tip: np.ndarray, gravity=(0.0, 0.0, -G)) -> tuple[np.ndarray, np.ndarray]:
    """(moment of the modules' own weight, moment per kg of payload) about each module's
    base face [N m], (n,3) each, for the pose given by base-face centres, module centres and
    the tip (any frame; ``gravity`` in the same frame)."""
    g = np.asarray(gravity, dtype=float)
    masses = np.array([s.mass for s in specs], dtype=float)
    n = len(specs)
    rel = centres[None, :, :] - bases[:, None, :]                        # (i, j, 3)
    beyond = np.triu(np.ones((n, n)))[:, :, None]                       # j >= i
    own = np.sum(beyond * masses[None, :, None] * np.cross(rel, g), axis=1)
    per_kg = np.cross(tip[None, :] - bases, g)
    return own, per_kg


def per_module_capacity(specs: Sequence[ModuleSpec], pose=None, k_leg: float = K_LEG,
                        tau_hold: float = TAU_HOLD) -> np.ndarray:
    """Payload [kg] each module's motors could hold at the tip (base first), in ``pose``
    ((bases, centres, tip) as for :func:`gravity_moments`; default Fig. S7's straight beam).

    The largest P with |own_i + P u_i| <= M_max,i (u_i the moment per kg). A module that
    cannot hold the modules beyond it gets the negative (M_max,i - |own_i|) / |u_i|: how
    many kg at the tip it is short of holding itself."""
    bases, centres, tip = straight_beam(specs) if pose is None else pose
    own, u = gravity_moments(specs, bases, centres, tip)
    cap = np.array([moment_capacity(s, k_leg, tau_hold) for s in specs])
    uu = np.maximum(np.einsum("ij,ij->i", u, u), 1e-300)
    ou = np.einsum("ij,ij->i", own, u)
    oo = np.einsum("ij,ij->i", own, own)
    holds = oo <= cap ** 2
    # |own + P u|^2 = cap^2: the larger root (real whenever the module holds itself)
    largest = (-ou + np.sqrt(np.maximum(ou ** 2 - uu * (oo - cap ** 2), 0.0))) / uu
    return np.where(holds, largest, (cap - np.sqrt(oo)) / np.sqrt(uu))


def stack_capacity(specs: Sequence[ModuleSpec], pose=None, k_leg: float = K_LEG,
                   tau_hold: float = TAU_HOLD) -> float:
    """Payload capacity [kg] of a stack (base first) in ``pose`` (default: Fig. S7).

    Negative when the stack cannot hold itself: the planner treats any capacity <= 0 as
    infeasible, whatever the payload."""
    return float(per_module_capacity(specs, pose, k_leg, tau_hold).min())


def limiting_module(specs: Sequence[ModuleSpec], pose=None) -> int:
    """Index (0 = base) of the module whose motors saturate first."""
    return int(np.argmin(per_module_capacity(specs, pose)))


def allowed_payload(capacity_kg: float, safety_factor: float = DEFAULT_SAFETY_FACTOR) -> float:
    """Payload the planner allows on a stack: the capacity over the safety factor (<= 0
    when the stack cannot hold itself)."""
    return capacity_kg / safety_factor


def worn_mass(specs: Sequence[ModuleSpec]) -> float:
    """Mass of the stack the wearer carries [kg] (Tab. S1 'Weight')."""
    return float(sum(s.mass for s in specs))


def calibrate() -> tuple[dict[str, float], list[tuple[tuple[str, ...], float, float]]]:
    """Fit (K_LEG, TAU_HOLD) to Tab. S1 (least squares on log capacity, straight beam).

    Returns:
        ({"k_leg", "tau_hold"}, rows) with rows = (stack, measured kg, model kg).
    """
    # lazy: start-up time: scipy.optimize (~0.3 s) loads only when the constants are refitted
    from scipy.optimize import least_squares

    stacks = [[BUILTIN_MODULES[k] for k in stack] for stack, _ in TAB_S1]
    measured = np.array([kg for _, kg in TAB_S1])

    def model(x: np.ndarray) -> np.ndarray:
        return np.array([stack_capacity(s, k_leg=float(x[0]), tau_hold=float(x[1]))
                         for s in stacks])

    def residual(x: np.ndarray) -> np.ndarray:
        return np.log(np.maximum(model(x), 1e-6)) - np.log(measured)

    sol = least_squares(residual, x0=np.array([3.0, 0.3]), bounds=([0.1, 0.0], [20.0, 0.5]),
                        xtol=1e-12, ftol=1e-12)
    pred = model(sol.x)
    return ({"k_leg": float(sol.x[0]), "tau_hold": float(sol.x[1])},
            [(stack, kg, float(p)) for (stack, kg), p in zip(TAB_S1, pred)])


def tab_s1_comparison() -> list[tuple[tuple[str, ...], float, float, float]]:
    """(stack, measured kg, model kg, relative error) for the three Tab. S1 rows."""
    out = []
    for stack, kg in TAB_S1:
        model = stack_capacity([BUILTIN_MODULES[k] for k in stack])
        out.append((stack, kg, model, model / kg - 1.0))
    return out


__all__ = ["G", "TAB_S1", "K_LEG", "TAU_HOLD", "DEFAULT_SAFETY_FACTOR", "moment_capacity",
           "straight_beam", "gravity_moments", "per_module_capacity", "stack_capacity",
           "limiting_module", "allowed_payload", "worn_mass", "calibrate", "tab_s1_comparison"]
