"""The sets of Eq. 2 (srlplan.workspace.sets), checked against a computation that shares
nothing with the voxel engine but the forward kinematics.

The reference is brute force: random joint angles within the limits, through the arm's
closed form (srlplan.modules.kinematics.arm_transforms) and the human arm's
(srlplan.body.sample_hand_points, uniform in the joint limits of Eq. 5), and nearest
neighbours among those samples (scipy's k-d tree). A reachable position is in its set by
definition; a point far from every sample is outside it. The grid is allowed to be wrong
by up to one voxel at a boundary (the centre rule, docs/fidelity.md), nowhere else.

V is the paper's "space in front of the human": the half-space x_W > x_eye of the body's
default visual field (srlplan.body.vision).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial import cKDTree

from srlplan.body import load_body, sample_hand_points
from srlplan.body.collision import TRUNK_PARTS
from srlplan.errors import SrlplanInputError
from srlplan.modules.kinematics import arm_transforms
from srlplan.modules.types import STRONG
from srlplan.workspace import VolumetricParams, eq2_masks, ratios_from_volumes, workspace_set
from srlplan.workspace.wearer import inside_body

PARAMS = VolumetricParams()            # the defaults: the sets srlplan answers with
STACKS = [("chest", 2), ("leg-front", 2), ("back", 2)]   # mostly C, C and E_V, E_NV
HAND_SAMPLES = 150_000                 # per arm
TIP_SAMPLES = 100_000
FAR_FROM_H = 0.08    # [m] > the largest gap between hand samples inside H (~5.5 cm measured)
FAR_FROM_R = 0.04    # [m] > the largest gap between tip samples of a 2-module R (~1.9 cm)
NEIGHBOURS = np.array(list(itertools.product((-1.0, 0.0, 1.0), repeat=3)))


@pytest.fixture(scope="module")
def body():
    return load_body("average")


@pytest.fixture(scope="module")
def hands(body):
    pts = sample_hand_points(body, HAND_SAMPLES, np.random.default_rng(11), "uniform")
    return pts, cKDTree(pts)


@pytest.fixture(scope="module")
def stacks(body):
    """(WorkspaceSet, FK tip samples in W) per placement and n."""
    rng = np.random.default_rng(12)
    out = {}
    for placement, n in STACKS:
        ws = workspace_set(body, placement, ("strong",) * n, params=PARAMS)
        theta = rng.uniform(STRONG.theta_min, STRONG.theta_max, (TIP_SAMPLES, n, 3))
        tip_B = arm_transforms(theta, [STRONG] * n)[:, -1, :3, 3]
        out[placement, n] = ws, tip_B @ ws.T_WB[:3, :3].T + ws.T_WB[:3, 3]
    return out


def _within_a_voxel(ws, name: str, pts: np.ndarray, pitch: float) -> np.ndarray:
    """In ``name`` or one voxel step (26-neighbourhood) away from it."""
    out = np.zeros(len(pts), dtype=bool)
    for step in NEIGHBOURS:
        out |= ws.contains(name, pts + step * pitch)
    return out


def test_eq2_masks_is_the_papers_truth_table():
    """Eq. 2 written out for the 8 memberships (R, H, V), from the paper's definitions:
    A = R u H, C = R n H, E_V = (R minus H) n V, E_NV = R minus (E_V u H)."""
    rh_v = np.array(list(itertools.product((False, True), repeat=3)))
    expected = {  # (R, H, V) -> the sets it is in, written by hand
        (0, 0, 0): set(), (0, 0, 1): set(), (0, 1, 0): {"A"}, (0, 1, 1): {"A"},
        (1, 0, 0): {"A", "E_NV"}, (1, 0, 1): {"A", "E_V"},
        (1, 1, 0): {"A", "C"}, (1, 1, 1): {"A", "C"}}
    m = eq2_masks(rh_v[:, 0], rh_v[:, 1], rh_v[:, 2])
    assert set(m) == {"A", "C", "E_V", "E_NV"}
    for i, row in enumerate(rh_v):
        assert {k for k in m if m[k][i]} == expected[tuple(int(x) for x in row)], row


def test_every_hand_position_is_in_H_up_to_a_voxel(body, stacks, hands):
    """(H is body-aware: hand positions inside the trunk are not in it.)"""
    pts, _ = hands
    pts = pts[~inside_body(body, pts, TRUNK_PARTS)]
    ws = stacks["chest", 2][0]
    inside = ws.contains("H", pts)
    assert inside.mean() >= 0.95        # the misses pile up on the shell of the extended arm
    assert _within_a_voxel(ws, "H", pts[~inside], PARAMS.human_pitch).mean() >= 0.995


@pytest.mark.parametrize("stack", STACKS)
def test_every_arm_tip_is_in_R_up_to_a_voxel(stacks, stack):
    ws, tips = stacks[stack]
    inside = ws.contains("R", tips)
    assert inside.mean() >= 0.99
    assert _within_a_voxel(ws, "R", tips[~inside], ws.R_occupancy.pitch).all()


def test_no_point_of_H_is_far_from_every_hand_position(stacks, hands):
    pts, tree = hands
    ws = stacks["chest", 2][0]
    probe = np.random.default_rng(13).uniform(pts.min(0) - 0.1, pts.max(0) + 0.1, (100_000, 3))
    in_h = ws.contains("H", probe)
    assert in_h.sum() > 1000
    assert tree.query(probe[in_h])[0].max() < FAR_FROM_H


@pytest.mark.parametrize("stack", STACKS)
def test_no_point_of_R_is_far_from_every_arm_tip(stacks, stack):
    ws, tips = stacks[stack]
    probe = np.random.default_rng(14).uniform(tips.min(0) - 0.05, tips.max(0) + 0.05,
                                              (100_000, 3))
    in_r = ws.contains("R", probe)
    assert in_r.sum() > 1000
    assert cKDTree(tips).query(probe[in_r])[0].max() < FAR_FROM_R


@pytest.mark.parametrize("stack", STACKS)
def test_arm_tips_are_classified_as_eq2_says(body, stacks, hands, stack):
    """Reachable by the arm (so in R) and far from every hand position (so not in H): in
    E_V in front of the eyes, in E_NV behind, never in C; always in A. Within 3 mm of a
    hand position: in C (up to the boundary band of H)."""
    assert body.visual_field.kind == "half-space"
    ws, tips = stacks[stack]
    in_r = ws.contains("R", tips)
    d_h = hands[1].query(tips)[0]
    front = tips[:, 0] > body.eye_position()[0]
    member = {k: ws.contains(k, tips) for k in ("A", "C", "E_V", "E_NV")}
    assert member["A"][in_r].all()
    far = (d_h > FAR_FROM_H) & in_r
    assert not member["C"][far].any()
    assert np.array_equal(member["E_V"][far], front[far])
    assert np.array_equal(member["E_NV"][far], ~front[far])
    near = (d_h < 0.003) & in_r
    if near.sum() > 100:
        assert member["C"][near].mean() >= 0.9


def test_w_i_are_the_shares_of_R_in_each_part(stacks):
    """Eq. 3 from the volumes agrees with the share of uniform random points of R (inside
    R's bounding box in B, classified by ``contains``) that fall in C, E_V, E_NV."""
    rng = np.random.default_rng(15)
    for ws, _ in stacks.values():
        R = ws.R_occupancy
        lo, hi = R.points().min(0) - R.pitch, R.points().max(0) + R.pitch
        pts_B = rng.uniform(lo, hi, (200_000, 3))
        pts = pts_B @ ws.T_WB[:3, :3].T + ws.T_WB[:3, 3]
        in_r = ws.contains("R", pts)
        assert in_r.sum() > 10_000
        share = {k: ws.contains(k, pts[in_r]).mean() for k in ("C", "E_V", "E_NV")}
        ratios = ws.ratios
        for k, w in (("C", "w_C"), ("E_V", "w_EV"), ("E_NV", "w_ENV")):
            assert ratios[w] == pytest.approx(share[k], abs=0.02), (ws.placement, k)
        vol_box = float(np.prod(hi - lo))
        assert ws.volumes["R"] == pytest.approx(in_r.mean() * vol_box, rel=0.03)


def test_ratios_from_volumes_by_hand():
    r = ratios_from_volumes({"H": 2.0, "R": 1.0, "A": 2.5, "C": 0.5, "E_V": 0.3, "E_NV": 0.2})
    assert r == pytest.approx({"r_e": 1.25, "r_ev": 1.15, "r_c": 0.25, "w_C": 0.5, "w_EV": 0.3,
                               "w_ENV": 0.2})


def test_bad_input(body):
    with pytest.raises(SrlplanInputError, match="unknown placement"):
        workspace_set(body, "belly", ("strong",), params=PARAMS)
    with pytest.raises(SrlplanInputError, match="method"):
        workspace_set(body, "chest", ("strong",), method="hull")
    with pytest.raises(SrlplanInputError):
        workspace_set(body, "chest", ("titanium",), params=PARAMS)
    with pytest.raises(SrlplanInputError):
        workspace_set(body, "chest", (), params=PARAMS)
    with pytest.raises(ValueError, match="unknown set"):
        workspace_set(body, "chest", ("strong",) * 2, params=PARAMS).contains("X", np.zeros((1, 3)))
