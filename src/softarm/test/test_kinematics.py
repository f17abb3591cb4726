"""PCC kinematics: identities (hypothesis), a hard-case table against mpmath, planar ⇔ 3-D.

Reference values come from an independent evaluation in mpmath at high precision of the
formulas *as printed* in the paper (Algorithm 4's ``(sin θ − sin θ₀)/κ`` form, eq. 16 as a
product of elementary transforms), with the working precision raised until the cancellation
in those forms is harmless.
"""
from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from softarm.arm import ArmSpec
from softarm.estimation import to_sagittal
from softarm.kinematics import (THETA0_HANGING, arc_point, arm_frames, arm_frames_batch, arm_transform,
                                backbone_3d, chord_length, endpoints_3d, endpoints_3d_batch,
                                planar_backbone, planar_backbone_batch, planar_endpoints,
                                planar_endpoints_batch, planar_forward, planar_frames_batch,
                                planar_tip, planar_tip_batch, rot_y, rot_z, segment_point_transform,
                                segment_transform, segment_transform_batch, sinc, trans,
                                versinc, webster_jones_transform)

EPS = np.finfo(float).eps

# --------------------------------------------------------------------------------------------
# mpmath references
# --------------------------------------------------------------------------------------------


def _dps_for(kappa: float, s: float = 1.0) -> int:
    """Digits so that the printed 0/0-prone forms keep >= 30 correct digits at κs (no underflow)."""
    if kappa == 0.0 or s == 0.0:
        return 40
    return 40 + max(0, int(-(math.log10(abs(kappa)) + math.log10(abs(s)))) + 1)


def mp_planar_arc(kappa: float, s: float, theta0: float = THETA0_HANGING):
    """Algorithm 4 as printed, one arc from the origin: (x, y, θ) as mpf."""
    with mpmath.workdps(_dps_for(kappa, s)):
        k, s_, t0 = mpmath.mpf(kappa), mpmath.mpf(s), mpmath.mpf(theta0)
        th = t0 + k * s_
        if k == 0:
            return s_ * mpmath.cos(t0), s_ * mpmath.sin(t0), th
        return ((mpmath.sin(th) - mpmath.sin(t0)) / k, (-mpmath.cos(th) + mpmath.cos(t0)) / k, th)


def mp_planar_endpoints(kappa, lengths, theta0=THETA0_HANGING):
    """Algorithm 4 recursively (forwardKin(κ, L, i, L_i) for i = 1..N), mpmath."""
    dps = max(_dps_for(float(k), float(L)) for k, L in zip(kappa, lengths))
    out = []
    with mpmath.workdps(dps):
        x = y = mpmath.mpf(0)
        th = mpmath.mpf(theta0)
        for k, L in zip(kappa, lengths):
            k, L = mpmath.mpf(float(k)), mpmath.mpf(float(L))
            th1 = th + k * L
            if k == 0:
                x, y = x + L * mpmath.cos(th), y + L * mpmath.sin(th)
            else:
                x, y = x + (mpmath.sin(th1) - mpmath.sin(th)) / k, y + (mpmath.cos(th) - mpmath.cos(th1)) / k
            th = th1
            out.append((x, y, th))
    return out


def _mp_rz(a):
    c, s = mpmath.cos(a), mpmath.sin(a)
    return mpmath.matrix([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])


def _mp_ry(a):
    c, s = mpmath.cos(a), mpmath.sin(a)
    return mpmath.matrix([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]])


def _mp_tz(z):
    m = mpmath.eye(4)
    m[2, 3] = z
    return m


def mp_segment_transform(gamma, theta, length, passive=0.0):
    """Eq. 16 as the printed product, with d(θ) = (2L/θ) sin(θ/2) (eq. 17), mpmath."""
    with mpmath.workdps(_dps_for(theta)):  # θ underflow is harmless here: θ is the input
        g, th, L, hp = (mpmath.mpf(float(v)) for v in (gamma, theta, length, 0.5 * passive))
        d = L if th == 0 else 2 * L / th * mpmath.sin(th / 2)
        M = _mp_rz(g) * _mp_tz(hp) * _mp_ry(th / 2) * _mp_tz(d) * _mp_ry(th / 2) * _mp_tz(hp)
        return np.array([[float(M[i, j]) for j in range(4)] for i in range(4)])


# The hard cases: curvature 0, ±1e-15, ±1e-8, 1e3 1/m, a subnormal and a
# sub-1e-300 one, bend angles 2π ± 1e-9 and 3π (L = 0.1 m, so κ = θ / 0.1).
L_HARD = 0.1
HARD_KAPPAS = [0.0, 1e-15, -1e-15, 1e-8, -1e-8, 1e3, -1e3, 1e-301, -5e-324,
               (2 * math.pi + 1e-9) / L_HARD, (2 * math.pi - 1e-9) / L_HARD, 3 * math.pi / L_HARD,
               -3 * math.pi / L_HARD, 1.0, 20.0]


@pytest.mark.parametrize('kappa', HARD_KAPPAS)
def test_hard_cases_planar_against_mpmath(kappa):
    x, y, th = planar_forward([kappa], [L_HARD], 1, L_HARD)
    rx, ry, rth = mp_planar_arc(kappa, L_HARD)
    # absolute error on the 0.1 m length scale: a few ulp of L (the result is O(L))
    assert abs(x - float(rx)) <= 4 * EPS * L_HARD
    assert abs(y - float(ry)) <= 4 * EPS * L_HARD
    assert abs(th - float(rth)) <= 4 * EPS * abs(float(rth))
    assert all(math.isfinite(v) for v in (x, y, th))


@pytest.mark.parametrize('kappa', HARD_KAPPAS)
@pytest.mark.parametrize('passive', [0.0, 0.026])
def test_hard_cases_segment_transform_against_mpmath(kappa, passive):
    T = segment_transform(0.3, kappa * L_HARD, L_HARD, passive)
    R = mp_segment_transform(0.3, kappa * L_HARD, L_HARD, passive)
    assert np.all(np.isfinite(T))
    assert np.max(np.abs(T[:3, :3] - R[:3, :3])) <= 8 * EPS
    assert np.max(np.abs(T[:3, 3] - R[:3, 3])) <= 8 * EPS * (L_HARD + passive)


def test_canned_reference_default_arm():
    """A canned configuration (Fig. 25's S-shape goal on the default arm, base straight).

    Literal values computed once with mpmath at 60 digits from Algorithm 4 as printed.
    """
    spec = ArmSpec.default()
    kappa = [0.0, 5.0, -10.0, 20.0]
    ref = mp_planar_endpoints(kappa, spec.lengths)
    got = planar_endpoints(kappa, spec.lengths)
    for (rx, ry, _), (gx, gy) in zip(ref, got):
        assert abs(gx - float(rx)) <= 1e-16 and abs(gy - float(ry)) <= 1e-16
    # the literal tip (independent of the mp helper above): x, y in m, θ in rad
    x, y, th = planar_tip(kappa, spec.lengths)
    assert x == pytest.approx(0.049833482981382524476, abs=2e-16)
    assert y == pytest.approx(-0.36914996697212521663, abs=2e-16)
    assert th == pytest.approx(5.7073889803846897006, abs=1e-15)


def test_sinc_versinc_hard():
    u = np.array([0.0, 5e-324, -1e-300, 1e-8, 1.0, math.pi, 2 * math.pi, 1e3])
    s = sinc(u)
    assert s[0] == 1.0 and s[1] == 1.0 and s[2] == 1.0
    with mpmath.workdps(50):
        for ui, si, vi in zip(u[3:], s[3:], versinc(u)[3:]):
            ref = mpmath.sin(mpmath.mpf(ui)) / mpmath.mpf(ui)
            vref = (1 - mpmath.cos(mpmath.mpf(ui))) / mpmath.mpf(ui)
            assert abs(si - float(ref)) <= 4 * EPS
            assert abs(vi - float(vref)) <= 4 * EPS
    assert np.all(versinc(np.array([0.0, -0.0])) == 0.0)


def test_chord_is_eq17():
    th = 1.3
    assert chord_length(th, 0.2) == pytest.approx(2 * 0.2 / th * math.sin(th / 2), rel=1e-15)
    assert chord_length(0.0, 0.2) == 0.2


def test_segment_transform_is_the_printed_product():
    g, th, L, P = 0.7, -1.1, 0.09, 0.03
    M = rot_z(g) @ trans(z=P / 2) @ rot_y(th / 2) @ trans(z=2 * L / th * math.sin(th / 2)) \
        @ rot_y(th / 2) @ trans(z=P / 2)
    np.testing.assert_allclose(segment_transform(g, th, L, P), M, atol=1e-15)


def test_positive_theta_turns_z_toward_x():
    T = segment_transform(0.0, 0.5, 0.1)
    assert T[0, 3] > 0 and T[0, 2] > 0      # tip displaced and tangent turned toward +x
    assert abs(T[1, 3]) == 0.0


# --------------------------------------------------------------------------------------------
# hypothesis: identities
# --------------------------------------------------------------------------------------------
angles = st.floats(-50.0, 50.0, allow_nan=False)
lengths_ = st.floats(1e-3, 1.0)
passives = st.floats(0.0, 0.1)
curv = st.one_of(st.floats(-300.0, 300.0), st.floats(-1e-6, 1e-6), st.just(0.0))


@given(angles, angles, lengths_, passives)
def test_segment_rotation_orthonormal(g, th, L, P):
    T = segment_transform(g, th, L, P)
    R = T[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    # the tip lies within the arc's reach and on its chord-length sphere
    chord = np.linalg.norm(T[:3, 3])
    assert chord <= L + P + 1e-12


@given(st.integers(1, 7).flatmap(lambda n: st.tuples(
    hnp.arrays(float, n, elements=st.floats(-math.pi, math.pi)),
    hnp.arrays(float, n, elements=st.floats(-8.0, 8.0)),
    hnp.arrays(float, n, elements=st.floats(0.01, 0.3)),
    hnp.arrays(float, n, elements=st.floats(0.0, 0.05)),
    st.integers(0, n))))
def test_arm_transform_composition(args):
    g, th, L, P, k = args
    T = arm_transform(g, th, L, P)
    R = T[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-13)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-13)
    left = arm_transform(g[:k], th[:k], L[:k], P[:k]) if k else np.eye(4)
    right = arm_transform(g[k:], th[k:], L[k:], P[k:]) if k < len(g) else np.eye(4)
    np.testing.assert_allclose(left @ right, T, atol=1e-13)
    frames = arm_frames(g, th, L, P)
    np.testing.assert_allclose(frames[-1], T, atol=0)
    np.testing.assert_allclose(frames[0], np.eye(4), atol=0)


@given(curv, st.floats(1e-3, 0.5), st.floats(1e-3, 0.5), angles)
def test_arc_splits_compose(kappa, s1, s2, g):
    """PCC: an arc of length s1 + s2 is the arc s1 followed by the arc s2 (same plane)."""
    a = segment_transform(g, kappa * s1, s1) @ segment_transform(0.0, kappa * s2, s2)
    b = segment_transform(g, kappa * (s1 + s2), s1 + s2)
    np.testing.assert_allclose(a, b, atol=1e-13)


@given(curv, angles, lengths_)
def test_webster_jones_equals_eq16(kappa, phi, ell):
    np.testing.assert_allclose(webster_jones_transform(kappa, phi, ell),
                               segment_transform(phi, kappa * ell, ell), atol=1e-14)


@given(curv, angles, st.floats(0.0, 0.3), st.floats(0.0, 0.06))
def test_eq19_point_at_s(kappa, g, s, P):
    """Eq. 19 at s = L equals eq. 16 without the trailing half passive length."""
    T19 = segment_point_transform(g, kappa, s, P)
    T16 = segment_transform(g, kappa * s, s, P) @ trans(z=-P / 2)
    np.testing.assert_allclose(T19, T16, atol=1e-14)


@st.composite
def configurations(draw, max_n=8, kmax=40.0):
    n = draw(st.integers(1, max_n))
    L = draw(hnp.arrays(float, n, elements=st.floats(0.01, 0.3)))
    k = draw(hnp.arrays(float, n, elements=st.one_of(st.floats(-kmax, kmax), st.floats(-1e-9, 1e-9))))
    P = draw(hnp.arrays(float, n, elements=st.floats(0.0, 0.05)))
    return k, L, P


@settings(max_examples=100)
@given(configurations(), st.floats(-math.pi, math.pi))
def test_planar_agrees_with_3d_chain(cfg, gamma):
    """Eq. 16/20 with γ = [γ, 0, …] and Algorithm 4 (θ₀ = 3π/2) describe the same arm."""
    k, L, P = cfg
    n = len(k)
    frames = arm_frames([gamma] + [0.0] * (n - 1), k * L, L, P)
    e3 = endpoints_3d(k, L, gamma, passive_lengths=P)
    np.testing.assert_allclose(e3, frames[1:, :3, 3], atol=1e-13)
    # tangents: the frames' z axes, taken to the sagittal plane, are (cos θ, sin θ)
    pl = planar_frames_batch(k, L, THETA0_HANGING, P)
    tz = to_sagittal(frames[1:, :3, 2], gamma)
    np.testing.assert_allclose(tz, np.stack([np.cos(pl[1:, 2]), np.sin(pl[1:, 2])], -1), atol=1e-13)
    # and the planar points are the sagittal projections
    np.testing.assert_allclose(to_sagittal(e3, gamma), pl[1:, :2], atol=1e-13)
    if not np.any(P):
        np.testing.assert_allclose(planar_endpoints(k, L), pl[1:, :2], atol=1e-15)


@settings(max_examples=100)
@given(configurations(kmax=200.0), st.floats(0.0, 2 * math.pi))
def test_planar_forward_matches_printed_algorithm4(cfg, theta0):
    k, L, _ = cfg
    n = len(k)
    ends = planar_frames_batch(k, L, theta0)
    for i in range(1, n + 1):
        x, y, th = planar_forward(k, L, i, L[i - 1], theta0)
        np.testing.assert_allclose([x, y, th], ends[i], atol=1e-14)
        x0, y0, th0 = planar_forward(k, L, i, 0.0, theta0)
        np.testing.assert_allclose([x0, y0, th0], ends[i - 1], atol=1e-14)
        # printed form (float): fine where |κ s| is not small
        ki = k[i - 1]
        if abs(ki * L[i - 1]) > 1e-2:
            xp = ends[i - 1, 0] + (math.sin(th) - math.sin(ends[i - 1, 2])) / ki
            yp = ends[i - 1, 1] + (-math.cos(th) + math.cos(ends[i - 1, 2])) / ki
            assert abs(xp - x) <= 1e-11 and abs(yp - y) <= 1e-11
    assert planar_forward(k, L, 0, 0.3, theta0) == (0.0, 0.0, theta0)


@settings(max_examples=60)
@given(st.integers(1, 6), st.integers(1, 5), st.integers(0, 2**32 - 1))
def test_batch_equals_single(m, n, seed):
    rng = np.random.default_rng(seed)
    k = rng.uniform(-30, 30, (m, n))
    L = rng.uniform(0.02, 0.2, n)
    P = rng.uniform(0.0, 0.03, n)
    g = rng.uniform(-3, 3, m)
    th0 = rng.uniform(0, 6, m)
    eb = planar_endpoints_batch(k, L, th0[:, None][:, 0], P)
    e3 = endpoints_3d_batch(k, L, g, th0, P)
    bb = planar_backbone_batch(k, L, 7, th0, P)
    tips = planar_tip_batch(k, L, th0, P)
    Sb = segment_transform_batch(g[:, None], k * L, L, P)
    Fb = arm_frames_batch(np.concatenate([g[:, None], np.zeros((m, n - 1))], 1), k * L, L, P)
    for j in range(m):
        np.testing.assert_allclose(eb[j], planar_endpoints(k[j], L, th0[j], P), rtol=0, atol=1e-15)
        np.testing.assert_array_equal(e3[j], endpoints_3d(k[j], L, g[j], th0[j], P))
        np.testing.assert_array_equal(bb[j], planar_backbone(k[j], L, 7, th0[j], P))
        np.testing.assert_allclose(tips[j], planar_tip(k[j], L, th0[j], P), rtol=1e-15, atol=1e-15)
        for i in range(n):
            np.testing.assert_allclose(Sb[j, i], segment_transform(g[j], k[j, i] * L[i], L[i], P[i]), atol=0)
        np.testing.assert_allclose(Fb[j, -1], arm_transform([g[j]] + [0] * (n - 1), k[j] * L, L, P), atol=1e-15)


@settings(max_examples=100)
@given(configurations(), st.integers(1, 30))
def test_backbone(cfg, pps):
    k, L, P = cfg
    b = planar_backbone(k, L, pps, passive_lengths=P)
    n = len(k)
    assert b.shape == (1 + n * pps, 3)
    np.testing.assert_allclose(b[0], [0, 0, THETA0_HANGING])
    # the two evaluate the tangent angles in different orders: an angle's rounding (one ulp near
    # θ₀ = 3π/2 is 8.9e-16 rad) moves a point by up to that times the arm's length
    ulp = np.spacing(abs(THETA0_HANGING) + np.sum(np.abs(k) * L))
    np.testing.assert_allclose(b[pps::pps, :2], planar_endpoints(k, L, passive_lengths=P), rtol=0,
                               atol=8 * ulp * np.sum(L + P))
    # consecutive samples are at most one arc step apart (chord <= arc)
    steps = np.linalg.norm(np.diff(b[:, :2], axis=0), axis=1)
    allowed = np.repeat((L + P) / pps, pps)
    assert np.all(steps <= allowed + 1e-14)
    b3 = backbone_3d(k, L, 0.4, pps, passive_lengths=P)
    np.testing.assert_allclose(b3[pps::pps], endpoints_3d(k, L, 0.4, passive_lengths=P), atol=1e-15)


@given(st.floats(1e-300, 1e-6), st.floats(0.01, 0.3))
def test_smooth_through_zero(kappa, L):
    """No switch near κ = 0: the endpoint moves by at most L²|κ|/2 (the exact sensitivity)."""
    e0 = planar_endpoints([0.0], [L])[0]
    for k in (kappa, -kappa):
        e = planar_endpoints([k], [L])[0]
        assert np.linalg.norm(e - e0) <= 0.5 * L * L * kappa * (1 + 1e-6) + 4 * EPS * L


def test_beyond_full_turn_finite():
    k = np.array([4 * math.pi / 0.1, 1e6, -1e9])
    e = planar_endpoints(k, [0.1, 0.1, 0.1])
    assert np.all(np.isfinite(e))
    # a full 4π loop returns to the start point
    np.testing.assert_allclose(e[0], [0, 0], atol=1e-16)


def test_planar_forward_bad_index():
    with pytest.raises(ValueError, match='segment index'):
        planar_forward([1.0, 2.0], [0.1, 0.1], 3, 0.1)
    with pytest.raises(ValueError, match='segment index'):
        planar_forward([1.0, 2.0], [0.1, 0.1], -1, 0.1)


def test_planar_forward_array_s():
    s = np.linspace(0, 0.1, 5)
    x, y, th = planar_forward([3.0, 4.0], [0.1, 0.1], 2, s)
    assert x.shape == y.shape == th.shape == (5,)
    assert x[-1] == pytest.approx(planar_tip([3.0, 4.0], [0.1, 0.1])[0], abs=1e-16)


@pytest.mark.parametrize('kappa', HARD_KAPPAS)
def test_arc_point_scalar_matches_arrays(kappa):
    x, y, th = arc_point(0.0, 0.0, THETA0_HANGING, kappa, L_HARD)
    assert (x, y, th) == pytest.approx(planar_forward([kappa], [L_HARD], 1, L_HARD), abs=4 * EPS * L_HARD)
    assert isinstance(x, float)
