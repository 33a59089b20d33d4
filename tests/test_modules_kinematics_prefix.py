"""Composition properties of sampled serial stacks that the workspace engine relies on
(paper, Methods "SRL Workspace Calculation": T_arm = prod_i T_i(theta)).

* Prefixes: the first k frames of a sampled n-module chain are exactly the end frames of
  the k-module chain sampled with the same angles, so one long sample serves every n.
* Composition from the base: R_n = U_theta T_1(theta) R_{n-1}, where R_{n-1} is the
  position workspace of the sub-stack of modules 2..n in the first module's top frame.
"""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from srlplan.modules.kinematics import arm_transforms, module_transform
from srlplan.modules.types import LIGHTWEIGHT, STRONG, ModuleSpec

ODD = ModuleSpec(kind="odd", plate_side=0.050, link=0.075, plate_offset=0.004, mass=0.2,
                 motor_stall_torque=1.0, motor_mass=0.03)

stacks = st.lists(st.sampled_from([STRONG, LIGHTWEIGHT, ODD]), min_size=2, max_size=7)


def _sample(seed, n_samples, n):
    rng = np.random.default_rng(seed)
    return rng.uniform(math.radians(5), math.radians(85), (n_samples, n, 3))


@settings(max_examples=25, deadline=None)
@given(specs=stacks, seed=st.integers(0, 2**31 - 1))
def test_prefixes_are_samples_of_every_shorter_chain(specs, seed):
    n = len(specs)
    th = _sample(seed, 64, n)
    frames = arm_transforms(th, specs)
    assert frames.shape == (64, n, 4, 4)
    for k in range(1, n + 1):
        short = arm_transforms(th[:, :k], specs[:k])
        assert np.allclose(frames[:, :k], short, atol=1e-12, rtol=0)
    # the stack really moves: distinct samples give distinct end points
    ends = frames[:, -1, :3, 3]
    assert np.linalg.norm(ends - ends.mean(axis=0), axis=1).max() > 0.01


@settings(max_examples=25, deadline=None)
@given(specs=stacks, seed=st.integers(0, 2**31 - 1))
def test_position_workspace_composes_from_the_base(specs, seed):
    """p_n(theta_1..n) = T_1(theta_1) p_{n-1}(theta_2..n) for every sample."""
    n = len(specs)
    th = _sample(seed, 64, n)
    ends = arm_transforms(th, specs)[:, -1, :3, 3]
    t1 = th[:, 0]
    T1 = module_transform((t1[:, 0], t1[:, 1], t1[:, 2]), specs[0])
    sub = arm_transforms(th[:, 1:], specs[1:])[:, -1, :3, 3]
    composed = np.einsum("nij,nj->ni", T1[:, :3, :3], sub) + T1[:, :3, 3]
    assert np.allclose(ends, composed, atol=1e-12, rtol=0)
    # and from the tip: p_n = T_{1..n-1} p_last, the last module's reach in its base frame
    prefix = arm_transforms(th[:, :-1], specs[:-1])[:, -1]
    tl = th[:, -1]
    last = module_transform((tl[:, 0], tl[:, 1], tl[:, 2]), specs[-1])[:, :3, 3]
    from_tip = np.einsum("nij,nj->ni", prefix[:, :3, :3], last) + prefix[:, :3, 3]
    assert np.allclose(ends, from_tip, atol=1e-12, rtol=0)


def test_position_set_depends_only_on_sub_stack_positions():
    """Set level: the end points of a 3-module arm lie in T_1(theta_1) applied to the
    position cloud of an *independently* sampled 2-module sub-stack, up to the cloud's
    sampling gap; with the wrong sub-stack (one module) they do not."""
    from scipy.spatial import cKDTree

    specs = [STRONG, STRONG, LIGHTWEIGHT]
    rng = np.random.default_rng(42)
    th = rng.uniform(STRONG.theta_min, STRONG.theta_max, (300, 3, 3))
    ends = arm_transforms(th, specs)[:, -1, :3, 3]
    t1 = th[:, 0]
    T1 = module_transform((t1[:, 0], t1[:, 1], t1[:, 2]), specs[0])
    local = np.einsum("nji,nj->ni", T1[:, :3, :3], ends - T1[:, :3, 3])  # T_1^-1 p
    cloud2 = arm_transforms(rng.uniform(STRONG.theta_min, STRONG.theta_max, (60000, 2, 3)),
                            specs[1:])[:, -1, :3, 3]
    d_right, _ = cKDTree(cloud2).query(local)
    cloud1 = arm_transforms(rng.uniform(STRONG.theta_min, STRONG.theta_max, (60000, 1, 3)),
                            specs[1:2])[:, -1, :3, 3]
    d_wrong, _ = cKDTree(cloud1).query(local)
    assert np.median(d_right) < 0.003
    assert np.median(d_wrong) > 0.02
