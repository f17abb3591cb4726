"""Tests of softarm.confinement (Section 6.1, eqs. 21–28) against hand-derived limits."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softarm.confinement import (curvature_for_bend_angle, environment_bend_angle, environment_radius,
                                 environment_radius_derivative, fig18b_numbers, max_rigid_link_length,
                                 pipe_check, rigid_min_volume, soft_min_volume, volume_ratio)

widths = st.floats(0.005, 0.1)
aspects = st.floats(0.5, 20.0)
curvs = st.floats(0.0, 200.0)
pos_curvs = st.floats(1e-3, 200.0)


def eq24_printed(w, L, k):
    """Eq. 24 exactly as printed (no rearrangement)."""
    return (8 * w + 4 * w**2 * k + L**2 * k) / (8 * (2 + w * k))


@given(widths, aspects, curvs)
def test_radius_is_printed_eq24(w, ar, k):
    L = ar * w
    assert float(environment_radius(w, L, k)) == pytest.approx(eq24_printed(w, L, k), rel=1e-12)


@given(widths, aspects, pos_curvs)
def test_radius_satisfies_the_triangle_of_fig18a(w, ar, k):
    L = ar * w
    r = float(environment_radius(w, L, k))
    s1, s2, s3 = 1 / k - r + w, L / 2, 1 / k + r  # eqs. 21–23, right angle at the link's mid-side
    assert s3**2 == pytest.approx(s1**2 + s2**2, rel=1e-9)


def test_zero_curvature_gives_half_width_and_link_volume():
    w, L = 0.05, 0.3
    assert environment_radius(w, L, 0.0) == pytest.approx(w / 2)
    assert environment_bend_angle(L, 0.0, w / 2) == 0.0
    v_link = math.pi * (w / 2) ** 2 * L
    assert rigid_min_volume(w, L, 0.0) == pytest.approx(v_link, rel=1e-12)
    assert soft_min_volume(w, L, 0.0) == pytest.approx(v_link, rel=1e-12)
    # ... and continuously so: the small-kappa branch meets eq. 27 evaluated directly.
    for k in (1e-5, 1e-4, 1e-3):
        r = eq24_printed(w, L, k)
        direct = 2 * math.pi**2 / k * r**2 * (2 * math.asin(0.5 * L * k / (1 + r * k)) / (2 * math.pi))
        assert rigid_min_volume(w, L, k) == pytest.approx(direct, rel=1e-9)
        assert rigid_min_volume(w, L, k) == pytest.approx(v_link, rel=1e-2)


@given(widths, aspects, st.floats(0.0, 100.0))
def test_radius_derivative_matches_finite_difference_and_is_positive(w, ar, k):
    L = ar * w
    h = 1e-6 * (1 + k)
    fd = (eq24_printed(w, L, k + h) - eq24_printed(w, L, max(k - h, 0.0))) / (k + h - max(k - h, 0.0))
    d = float(environment_radius_derivative(w, L, k))
    assert d > 0
    assert d == pytest.approx(fd, rel=1e-4)


@given(widths, aspects, st.floats(1e-4, 1.0))
def test_rigid_needs_at_least_the_soft_volume(w, ar, frac):
    """Over environments that exist as tori for the soft link (r_e kappa_e = w kappa_e / 2 <= 1:
    the inner wall's radius 1/kappa_e - r_e is not negative); beyond, the sector intersects itself
    and eq. 26's angles compare nothing (w = 0.0625, L = 0.0703, kappa_e = 254 gives V_H < V_S)."""
    L = ar * w
    k = frac * 2.0 / w
    assert environment_radius(w, L, k) >= w / 2
    # Over the same bend the ratio is the squared radius ratio; with eq. 26 per link, also >= 1.
    theta = float(environment_bend_angle(L, k, environment_radius(w, L, k)))
    assert rigid_min_volume(w, L, k) == pytest.approx(
        soft_min_volume(w, L, k, theta_e=theta) * (2 * environment_radius(w, L, k) / w) ** 2, rel=1e-9)
    assert rigid_min_volume(w, L, k) >= soft_min_volume(w, L, k) * (1 - 1e-12)


@given(widths, aspects, st.floats(1e-3, 1e4))
def test_rigid_arcsine_argument_never_exceeds_one(w, ar, k):
    L = ar * w
    r = eq24_printed(w, L, k)
    assert 0.5 * L * k / (1 + r * k) <= 1 + 1e-12


def test_soft_arcsine_argument_above_one_saturates_at_pi():
    w, L = 1.0, 6.0
    k_crit = 2 / (L - w)  # L k / (2 + w k) = 1
    assert environment_bend_angle(L, k_crit * 0.999, w / 2) < math.pi
    assert environment_bend_angle(L, k_crit * 1.5, w / 2) == pytest.approx(math.pi)
    # Re(arcsin x) for x > 1 is pi/2: compare with complex arcsine.
    x = 0.5 * L * (1.5 * k_crit) / (1 + w / 2 * 1.5 * k_crit)
    assert x > 1
    assert 2 * np.arcsin(complex(x)).real == pytest.approx(float(environment_bend_angle(L, 1.5 * k_crit, w / 2)))


def test_ratio_over_the_same_bend_grows_with_aspect_ratio_and_curvature():
    kw = np.linspace(0.0, 2.0, 41)
    r3, r6, r12 = (volume_ratio(a, kw, same_bend_angle=True) for a in (3, 6, 12))
    assert r6[0] == pytest.approx(1.0)
    assert np.all(np.diff(r6) > 0)
    assert np.all(r12[1:] > r6[1:]) and np.all(r6[1:] > r3[1:])
    # large-curvature limit of (2 r_e / w)**2: (1 + (L/2w)**2)**2
    assert volume_ratio(6, 1e9, same_bend_angle=True) == pytest.approx((1 + 9) ** 2, rel=1e-6)


def test_ratio_with_each_links_own_bend_dips_where_the_soft_bend_saturates():
    # Eqs. 27-28 as printed (eq. 26 per link): >= 1 and growing with aspect ratio, but not monotone
    # in curvature: the soft link's eq.-26 bend rises steeply to pi at kappa w = 2 w/(L - w).
    kw = np.linspace(0.0, 2.0, 401)
    r3, r6, r12 = (volume_ratio(a, kw) for a in (3, 6, 12))
    assert r6[0] == pytest.approx(1.0) and np.all(r6 >= 1 - 1e-12)
    assert np.all(r12[1:] > r6[1:]) and np.all(r6[1:] > r3[1:])
    d = np.diff(r6)
    k_sat = 2 / (6 - 1)
    assert np.all(d[kw[1:] < 0.8 * k_sat] > -1e-12) and np.all(d[kw[:-1] > k_sat] > 0)
    assert np.any(d < 0)


def test_fig18b_bend_angle_is_pi_over_two():
    out = fig18b_numbers()
    k, L = out['kappa_e'], out['L_r']
    r = environment_radius(1.0, L, k)
    assert environment_bend_angle(L, k, r) == pytest.approx(math.pi / 2, abs=1e-9)
    assert out['ratio_V_H_over_V_S'] > 1 and out['ratio_same_bend'] > 1
    assert curvature_for_bend_angle(0.05, 0.3, math.pi / 2) == pytest.approx(k / 0.05, rel=1e-9)


@given(widths, aspects, st.floats(0.1, 100.0))
@settings(max_examples=100)
def test_max_rigid_link_length_inverts_eq24(w, ar, k):
    r_pipe = 0.6 * w + 0.2 * ar * w
    L = float(max_rigid_link_length(w, r_pipe, k))
    assert environment_radius(w, L, k) == pytest.approx(r_pipe, rel=1e-9)


def test_pipe_check_of_a_full_width_link_fails_and_a_short_thin_one_passes():
    out = pipe_check([0.05, 0.02], [0.10, 0.05])
    assert not out[0].rigid_passes and out[0].soft_passes
    assert out[0].max_passable_length == 0.0  # already as wide as the pipe: no length fits a bend
    assert out[1].rigid_passes


def test_negative_curvature_is_refused():
    with pytest.raises(ValueError):
        environment_radius(0.05, 0.3, -1.0)
