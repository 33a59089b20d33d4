"""The parametric body plugin: stature-proportional scaling of a sex-specific reference body."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from srlplan import plugins
from srlplan.body import BodySpec, body_mesh, hand_positions, in_visual_field, load_body
from srlplan.body.load import check_body_plugin
from srlplan.errors import SrlplanInputError
from srlplan_parametric_body import parametric_body


def _dims(body: BodySpec) -> dict:
    return body.dimensions.model_dump()


def test_registered_and_checked_as_a_body_plugin():
    assert plugins.load("bodies", "parametric") is parametric_body
    rec = next(r for r in plugins.discover(kinds=("bodies",), checks={"bodies": check_body_plugin})
               if r.name == "parametric")
    assert rec.status == "ok" and rec.package == "srlplan-parametric-body"


@pytest.mark.parametrize("sex, reference", [("male", "average"), ("female", "female-05")])
def test_reference_stature_reproduces_the_reference_body(sex, reference):
    ref = load_body(reference)
    body = parametric_body(stature_m=ref.dimensions.stature_m, sex=sex)
    for key, value in _dims(ref).items():
        assert _dims(body)[key] == pytest.approx(value, rel=1e-12), key
    for site, placement in ref.placements.items():
        np.testing.assert_allclose(body.placements[site].pose(), placement.pose(), atol=1e-12)
    assert body.joint_limits_deg == ref.joint_limits_deg


@settings(max_examples=15, deadline=None)
@given(st.floats(1.45, 2.05), st.sampled_from(["male", "female"]),
       st.lists(st.floats(0.0, 1.2), min_size=4, max_size=4))
def test_hand_positions_and_sites_scale_with_stature(stature, sex, q):
    ref = parametric_body(sex=sex, stature_m=1.70)
    body = parametric_body(sex=sex, stature_m=stature)
    k = stature / 1.70
    q = np.array([q])
    for side in ("left", "right"):
        np.testing.assert_allclose(hand_positions(body, side, q), k * hand_positions(ref, side, q),
                                   atol=1e-12)
    np.testing.assert_allclose(body.placements["chest"].position_m,
                               k * np.asarray(ref.placements["chest"].position_m), atol=1e-12)
    # V is a half-space/cone at the eyes: scaled points keep their membership
    pts = np.random.default_rng(0).uniform(-1, 2, (200, 3))
    np.testing.assert_array_equal(in_visual_field(body, k * pts), in_visual_field(ref, pts))


def test_sexes_differ_and_mesh_follows_the_stature():
    man, woman = parametric_body(stature_m=1.70, sex="male"), parametric_body(stature_m=1.70, sex="female")
    assert man.dimensions.biacromial_breadth_m > woman.dimensions.biacromial_breadth_m
    assert man.name == "parametric-male-1700"
    small, big = body_mesh(parametric_body(stature_m=1.5)), body_mesh(parametric_body(stature_m=1.8))
    assert small.is_watertight and big.is_watertight
    assert small.bounds[1][2] == pytest.approx(1.5) and big.bounds[1][2] == pytest.approx(1.8)
    # the mesh has a few fixed sizes (foot height, pelvis margin: srlplan.body.mesh), so its
    # volume scales close to, not exactly, cubically
    assert big.volume / small.volume == pytest.approx((1.8 / 1.5) ** 3, rel=0.03)


def test_parameters_through_load_body_reference():
    body = load_body("parametric:stature_m=1.62,sex=female,name=alice")
    assert body.name == "alice" and body.dimensions.stature_m == pytest.approx(1.62)


@pytest.mark.parametrize("ref, field", [
    ("parametric:stature_m=2.5", "stature_m"),
    ("parametric:sex=other", "sex"),
    ("parametric:height_m=1.7", "height_m"),
    ("parametric:stature_m=tall", "stature_m"),
])
def test_bad_parameters_are_located_errors(ref, field):
    with pytest.raises(SrlplanInputError) as info:
        load_body(ref)
    assert info.value.file == "<body plugin parametric>" and info.value.field == field
