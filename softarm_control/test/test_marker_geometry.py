"""The geometry of ``arm/markers`` (no ROS graph): the backbone against eq. 20 and Algorithm 4."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from softarm.arm import ArmSpec
from softarm.kinematics import arm_frames, arm_transform, endpoints_3d
from softarm_control import marker_geometry as mg

SPEC = ArmSpec.default()
kappas = st.lists(st.floats(-40.0, 40.0, allow_nan=False), min_size=4, max_size=4)
gammas = st.floats(-np.pi, np.pi, allow_nan=False)


@settings(max_examples=100)
@given(k=kappas, gamma=gammas)
def test_tip_of_the_measured_backbone_is_the_tip_of_arm_transform(k, gamma):
    L, P = SPEC.lengths, SPEC.passive_lengths
    prims = mg.measured_arm(k, L, gamma, SPEC.outer_diameters, P)
    tip = arm_transform([gamma, 0.0, 0.0, 0.0], np.asarray(k) * L, L, P)[:3, 3]
    np.testing.assert_allclose(prims[-1].points[-1], tip, atol=1e-12)


@settings(max_examples=60)
@given(k=kappas, gamma=gammas)
def test_each_segment_runs_from_the_previous_end_to_its_own_eq20_frame(k, gamma):
    L, P = SPEC.lengths, SPEC.passive_lengths
    segs = mg.segment_backbones(k, L, gamma, P)
    frames = arm_frames([gamma, 0.0, 0.0, 0.0], np.asarray(k) * L, L, P)
    assert len(segs) == 4
    np.testing.assert_allclose(segs[0][0], [0.0, 0.0, 0.0], atol=1e-15)
    for i, seg in enumerate(segs):
        np.testing.assert_allclose(seg[0], frames[i][:3, 3], atol=1e-12)
        np.testing.assert_allclose(seg[-1], frames[i + 1][:3, 3], atol=1e-12)
        # every point lies in the sagittal plane turned by gamma (normal (-sin g, cos g, 0))
        np.testing.assert_allclose(seg @ np.array([-np.sin(gamma), np.cos(gamma), 0.0]), 0.0, atol=1e-12)
    np.testing.assert_allclose([s[-1] for s in segs], endpoints_3d(k, L, gamma, passive_lengths=P), atol=1e-12)


def test_straight_hanging_arm_points_down_plus_z_and_the_stage_turns_it():
    L, P = SPEC.lengths, SPEC.passive_lengths
    straight = mg.shape_line('reference', [0.0] * 4, L, 0.0, mg.REFERENCE_RED, P)
    np.testing.assert_allclose(straight.points[:, :2], 0.0, atol=1e-15)
    assert straight.points[-1, 2] == np.sum(L) + np.sum(P)
    bent = mg.shape_line('reference', [0.0, 0.0, 10.0, 10.0], L, 0.0, mg.REFERENCE_RED, P).points[-1]
    turned = mg.shape_line('reference', [0.0, 0.0, 10.0, 10.0], L, np.pi / 2, mg.REFERENCE_RED, P).points[-1]
    assert bent[0] > 0.05 and abs(bent[1]) < 1e-12          # positive kappa bends toward +x
    np.testing.assert_allclose(turned, [-bent[1], bent[0], bent[2]], atol=1e-12)   # R_z(pi/2)


def test_measured_segments_are_as_wide_as_the_arm_and_the_reference_is_thinner():
    prims = mg.measured_arm([1.0, 2.0, 3.0, 4.0], SPEC.lengths, 0.3, SPEC.outer_diameters, SPEC.passive_lengths)
    assert [p.width for p in prims] == list(SPEC.outer_diameters)
    assert len({p.color for p in prims}) == 4 and all(p.kind == mg.LINE_STRIP for p in prims)
    ref = mg.shape_line('reference', [1.0] * 4, SPEC.lengths, 0.3, mg.REFERENCE_RED)
    assert ref.width < min(SPEC.outer_diameters) / 2 and ref.color == mg.REFERENCE_RED


def test_occluded_endpoints_are_grey():
    p = mg.endpoint_spheres(np.ones((4, 3)), [True, False, True, False])
    assert p.colors == (mg.SEEN_COLOUR, mg.OCCLUDED_COLOUR, mg.SEEN_COLOUR, mg.OCCLUDED_COLOUR)
    assert mg.endpoint_spheres(np.ones((2, 3)), []).colors == (mg.SEEN_COLOUR,) * 2


def test_sizes_that_do_not_match_are_refused():
    import pytest

    with pytest.raises(ValueError, match='3 curvatures for 4 lengths'):
        mg.segment_backbones([1.0, 2.0, 3.0], SPEC.lengths, 0.0)


def test_whole_segment_lengths_are_drawn_without_passive_ends_and_end_at_the_endpoints():
    """state_estimator (by default) fits each segment endplate to endplate: its lengths are the
    whole segments, and the drawn arm ends at the measured endpoints; the controller's reference
    has the actuated lengths, drawn with the straight passive ends."""
    k = np.array([-1.0, 4.8, -9.7, 19.6])
    whole = SPEC.lengths + SPEC.passive_lengths
    assert mg.passive_for(whole, SPEC.lengths, SPEC.passive_lengths) is None
    np.testing.assert_array_equal(mg.passive_for(SPEC.lengths, SPEC.lengths, SPEC.passive_lengths),
                                  SPEC.passive_lengths)
    segs = mg.segment_backbones(k, whole, 0.4, None)
    np.testing.assert_allclose([s[-1] for s in segs], endpoints_3d(k, whole, 0.4), atol=1e-12)
