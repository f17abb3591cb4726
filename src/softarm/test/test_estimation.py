"""singleSegInvKin: FK → estimator round trips, known arcs, twist, batch, degenerate input."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from softarm.arm import ArmSpec
from softarm.estimation import (InvKinError, estimate_from_base, out_of_plane, single_seg_inv_kin,
                                single_seg_inv_kin_batch, to_sagittal)
from softarm.kinematics import (THETA0_HANGING, arm_frames, endpoints_3d, planar_endpoints,
                                planar_endpoints_batch, planar_to_base, rot_z)


@st.composite
def pcc_arms(draw, max_n=8, max_bend=2 * math.pi - 0.05):
    """N segments with bend angles |θ| ≤ max_bend (< 2π: the estimator's admissible range)."""
    n = draw(st.integers(1, max_n))
    L = draw(hnp.arrays(float, n, elements=st.floats(0.01, 0.3)))
    th = draw(hnp.arrays(float, n, elements=st.one_of(
        st.floats(-max_bend, max_bend), st.floats(-1e-9, 1e-9), st.just(0.0))))
    theta0 = draw(st.floats(-10.0, 10.0))
    return th / L, L, theta0


def _check_round_trip(k, L, theta0, kk, ll, tt, rtol=1e-9):
    scale = np.maximum(np.abs(k), 1.0 / L)        # curvature scale of the segment
    assert np.all(np.abs(kk - k) <= rtol * scale), (kk - k) / scale
    np.testing.assert_allclose(ll, np.broadcast_to(L, ll.shape), rtol=rtol, atol=0)
    expected = theta0 + np.cumsum(k * L, axis=-1)
    assert np.all(np.abs(tt - expected) <= rtol * (1 + np.abs(expected))), tt - expected


@given(pcc_arms())
def test_round_trip_exact(arm):
    k, L, theta0 = arm
    e = planar_endpoints(k, L, theta0)
    kk, ll, tt = single_seg_inv_kin(e, theta0)
    _check_round_trip(k, L, theta0, kk, ll, tt)


@given(pcc_arms(max_n=6), st.data())
def test_round_trip_with_passive_lengths(arm, data):
    """Eq. 16's straight ends (half the passive length each) are inverted exactly too."""
    k, L, theta0 = arm
    P = data.draw(hnp.arrays(float, L.shape, elements=st.floats(0.0, 0.05)))
    e = planar_endpoints(k, L, theta0, passive_lengths=P)
    kk, ll, tt = single_seg_inv_kin(e, theta0, passive_lengths=P)
    _check_round_trip(k, L, theta0, kk, ll, tt, rtol=1e-8)
    kb, lb, tb = single_seg_inv_kin_batch(e[None], theta0, passive_lengths=P)
    _check_round_trip(k, L, theta0, kb[0], lb[0], tb[0], rtol=1e-8)


def test_passive_lengths_ignored_bias_and_too_close():
    spec = ArmSpec.default()
    k = np.array([0.0, 5.0, -10.0, 20.0])
    e = planar_endpoints(k, spec.lengths, passive_lengths=spec.passive_lengths)
    k_ign, l_ign, _ = single_seg_inv_kin(e)                     # Fig. 16: L_P -> 0
    np.testing.assert_allclose(l_ign[0], spec.total_lengths[0], rtol=1e-12)
    assert np.all(np.abs(k_ign[1:]) < np.abs(k[1:]))             # passive parts dilute the bend
    est = estimate_from_base(planar_to_base(e, 0.3), 0.3, passive_lengths=spec.passive_lengths)
    np.testing.assert_allclose(est.kappa, k, atol=1e-12)
    # 2 cm straight ahead cannot hold 3 cm of straight passive parts: no arc with |θ| < 2π
    with pytest.raises(InvKinError, match='full turn') as exc:
        single_seg_inv_kin([[0.0, -0.1], [0.0, -0.12]], passive_lengths=[0.05, 0.03])
    assert exc.value.segment == 1
    kb, *_ = single_seg_inv_kin_batch(np.array([[[0.0, -0.1], [0.0, -0.12]]]), passive_lengths=[0.05, 0.03])
    assert np.isfinite(kb[0, 0]) and np.isnan(kb[0, 1])


def test_passive_bend_beyond_pi_reversed_chord():
    """θ = 4 rad with passive ends twice the arc: the chord points backward, still exact."""
    L, P = np.array([0.015625]), np.array([0.03125])
    e = planar_endpoints(256.0, L, 0.0, passive_lengths=P)
    k, ln, th = single_seg_inv_kin(e, 0.0, passive_lengths=P)
    assert k[0] == pytest.approx(256.0, rel=1e-12) and ln[0] == pytest.approx(L[0], rel=1e-12)
    assert th[0] == pytest.approx(4.0, rel=1e-12)


@given(pcc_arms(max_n=4), st.floats(-math.pi, math.pi))
def test_round_trip_3d(arm, gamma):
    k, L, _ = arm
    p = endpoints_3d(k, L, gamma)
    est = estimate_from_base(p, gamma)
    _check_round_trip(k, L, THETA0_HANGING, est.kappa, est.lengths, est.thetas)
    assert est.max_out_of_plane <= 1e-15
    np.testing.assert_allclose(planar_to_base(est.planar, gamma), p, atol=1e-15)


def test_quarter_circle_literal():
    """κ = 10 1/m, L = π/20: from (0, 0) heading −y the arc ends at (R, −R), tangent 2π."""
    R = 0.1
    k, L, th = single_seg_inv_kin([[R, -R]])
    assert k[0] == pytest.approx(10.0, rel=1e-15)
    assert L[0] == pytest.approx(math.pi * R / 2, rel=1e-15)
    assert th[0] == pytest.approx(2 * math.pi, rel=1e-15)
    k, L, th = single_seg_inv_kin([[-R, -R]])         # mirrored: negative curvature
    assert k[0] == pytest.approx(-10.0, rel=1e-15) and th[0] == pytest.approx(math.pi, rel=1e-15)


def test_straight_is_stable():
    for eps in (0.0, 1e-300, 1e-15, 1e-9):
        k, L, th = single_seg_inv_kin([[eps, -0.1], [2 * eps, -0.2]])
        assert np.all(np.isfinite(k)) and np.all(np.abs(k) <= 2.001 * eps / 0.01 + 1e-14)
        np.testing.assert_allclose(L, [0.1, 0.1], rtol=1e-12)


def test_default_arm_s_shape():
    """Fig. 25's goal on the default arm (segment 1 straight) is recovered to 1e-12 1/m."""
    spec = ArmSpec.default()
    kappa = np.array([0.0, 5.0, -10.0, 20.0])
    for gamma in (0.0, 0.8, -2.5):
        est = estimate_from_base(endpoints_3d(kappa, spec.lengths, gamma), gamma)
        np.testing.assert_allclose(est.kappa, kappa, atol=1e-12)


@given(st.floats(-math.pi, math.pi), hnp.arrays(float, (5, 3), elements=st.floats(-1.0, 1.0)))
def test_to_sagittal_inverse(gamma, p):
    s = to_sagittal(p, gamma)
    # independent route: rotate by R_z(−γ) as a matrix, (x, y) = (x_sag, −z_sag)
    q = (rot_z(-gamma)[:3, :3] @ p.T).T
    np.testing.assert_allclose(s, np.stack([q[:, 0], -q[:, 2]], -1), atol=1e-15)
    np.testing.assert_allclose(out_of_plane(p, gamma), q[:, 1], atol=1e-15)
    # in-plane points come back exactly
    np.testing.assert_allclose(to_sagittal(planar_to_base(s, gamma), gamma), s, atol=1e-15)


@given(pcc_arms(max_n=4), st.floats(-4.0, 4.0), st.floats(0.0, 2e-3))
def test_one_frame_s_rotation_is_to_sagittal_and_out_of_plane(arm, gamma, twist):
    """estimate_from_base rotates a frame in one product: the same points as the general functions."""
    kappa, L, theta0 = arm
    p = endpoints_3d(kappa, L, gamma, theta0) + twist * np.array([-math.sin(gamma), math.cos(gamma), 0.0])
    est = estimate_from_base(p, gamma, theta0)
    np.testing.assert_allclose(est.planar, to_sagittal(p, gamma), rtol=0, atol=1e-15)
    np.testing.assert_allclose(est.out_of_plane, out_of_plane(p, gamma), rtol=0, atol=1e-15)


@given(st.floats(-math.pi, math.pi), st.floats(0.05, 1.0), st.floats(1.0, 15.0))
def test_twist_is_reported(gamma, twist, kappa):
    """A segment whose bending plane is twisted out of the sagittal plane (eq. 20 with
    γ₂ ≠ 0) leaves its end point off the plane by the amount the 3-D chain predicts."""
    L = np.array([0.1, 0.1])
    frames = arm_frames([gamma, twist], [0.0, kappa * 0.1], L)
    p = frames[1:, :3, 3]
    off = out_of_plane(p, gamma)
    assert abs(off[0]) <= 1e-15
    # segment 2 starts on the z axis, bends by θ in a plane turned by `twist`: y_sag = x_local sin(twist)
    x_local = 0.1 * math.sin(kappa * 0.1 / 2) * np.sinc(kappa * 0.1 / 2 / math.pi)
    assert off[1] == pytest.approx(x_local * math.sin(twist), rel=1e-12, abs=1e-16)
    est = estimate_from_base(p, gamma)
    assert est.max_out_of_plane == pytest.approx(abs(off[1]), rel=1e-15)


@settings(max_examples=40)
@given(st.integers(1, 30), st.integers(1, 6), st.integers(0, 2**32 - 1))
def test_batch_equals_single(m, n, seed):
    rng = np.random.default_rng(seed)
    L = rng.uniform(0.02, 0.2, n)
    k = rng.uniform(-5.5, 5.5, (m, n)) / L
    th0 = rng.uniform(0, 2 * math.pi, m)
    e = planar_endpoints_batch(k, L, th0)
    kk, ll, tt, valid = single_seg_inv_kin_batch(e, th0, return_valid=True)
    assert valid.all()
    for j in range(m):
        k1, l1, t1 = single_seg_inv_kin(e[j], th0[j])
        np.testing.assert_allclose(kk[j], k1, rtol=1e-14, atol=1e-12)
        np.testing.assert_allclose(ll[j], l1, rtol=1e-12)
        np.testing.assert_allclose(tt[j], t1, rtol=1e-14, atol=1e-13)
    _check_round_trip(k, L, th0[:, None], kk, ll, tt)


def test_batch_invalid_rows_are_nan_downstream():
    L = np.array([0.1, 0.1, 0.1])
    e = planar_endpoints_batch(np.array([[1.0, 2.0, 3.0]] * 4), L)
    e[1, 1] = np.nan                 # marker of segment 2 lost
    e[2, 0] = 0.0                    # segment 1 end on the base point
    e[3, 2] = e[3, 1]                # segment 3 end coincides with its start
    kk, ll, tt, valid = single_seg_inv_kin_batch(e, return_valid=True)
    np.testing.assert_array_equal(valid, [[1, 1, 1], [1, 0, 0], [0, 0, 0], [1, 1, 0]])
    assert np.all(np.isnan(kk[~valid])) and np.all(np.isnan(ll[~valid])) and np.all(np.isnan(tt[~valid]))
    np.testing.assert_allclose(kk[0], [1, 2, 3], rtol=1e-12)
    np.testing.assert_allclose(kk[1, 0], 1.0, rtol=1e-12)
    kk2, *_ = single_seg_inv_kin_batch(e, max_lengths=[0.05, 1, 1], return_valid=False)
    assert np.all(np.isnan(kk2))
    with pytest.raises(InvKinError, match='shape'):
        single_seg_inv_kin_batch(np.zeros((4, 3, 3)))


@pytest.mark.parametrize('endpoints, segment, reason', [
    ([[0.0, -0.1], [0.0, -0.1]], 1, 'coincides'),
    ([[0.0, 0.0]], 0, 'coincides'),
    ([[0.0, -0.1], [np.nan, -0.2]], 1, 'not finite'),
    ([[np.inf, -0.1]], 0, 'not finite'),
    ([[0.0, 0.1]], 0, 'full turn'),                     # hanging base: tangent −y, chord +y
    ([[0.0, -0.1], [0.0, -0.05]], 1, 'full turn'),
    ([[1e-12, 0.1]], 0, 'full turn'),
])
def test_degenerate_input(endpoints, segment, reason):
    with pytest.raises(InvKinError, match=reason) as exc:
        single_seg_inv_kin(endpoints)
    assert exc.value.segment == segment
    assert f'segment {segment + 1}' in str(exc.value)
    assert isinstance(exc.value, ValueError)


def test_near_full_turn_is_still_estimated():
    # θ = 2π − 1e-6 is admissible (and exact): only the last 1e-9 rad before a full turn is refused
    L = np.array([0.1])
    for th in (2 * math.pi - 1e-6, -(2 * math.pi - 1e-6)):
        k, ll, _ = single_seg_inv_kin(planar_endpoints(th / L, L))
        assert k[0] == pytest.approx(th / 0.1, rel=1e-8) and ll[0] == pytest.approx(0.1, rel=1e-8)


def test_chord_longer_than_any_arc():
    with pytest.raises(InvKinError, match='longer than any admissible arc') as exc:
        single_seg_inv_kin([[0.0, -0.1], [0.05, -0.35]], max_lengths=[0.12, 0.2])
    assert exc.value.segment == 1
    single_seg_inv_kin([[0.0, -0.1], [0.05, -0.25]], max_lengths=[0.12, 0.2])   # fine
    # a short chord far off the tangent needs a long arc: refused when it exceeds max_lengths
    with pytest.raises(InvKinError, match='arc length') as exc:
        single_seg_inv_kin([[0.05, 0.0]], max_lengths=[0.06])   # half circle: L = π/2·0.05
    assert exc.value.segment == 0


@pytest.mark.parametrize('bad', [np.zeros((3, 3)), np.zeros(2), np.zeros((0, 2)), [[1.0, 2.0, 3.0]]])
def test_wrong_shape(bad):
    with pytest.raises(InvKinError, match='shape'):
        single_seg_inv_kin(bad)
    with pytest.raises(ValueError):
        estimate_from_base(np.zeros((3, 2)), 0.0)
