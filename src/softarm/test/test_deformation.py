"""Tests of softarm.deformation: the slice model's invariants, eq. 12, eqs. 13–15 and Table 2."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softarm.deformation import (ECOFLEX_00_30, ECOFLEX_00_30_STIFF, INNER_MODULUS_RATIO, TABLE1, TABLE2,
                                 WALL_THICKNESS, WALL_THICKNESS_STIFF, DeformationError, SliceState,
                                 bend_angle_at_volume, initial_state, pressure_profile, simulate,
                                 slice_bend_angles, step, table2)

pressures = st.floats(0.0, 45e3)
thicknesses = st.floats(1.0e-3, 3.0e-3)


@given(st.floats(1.001, 6.0), st.sampled_from([ECOFLEX_00_30, ECOFLEX_00_30_STIFF]))
def test_material_inverse_round_trips(stretch, material):
    sigma = material.true_stress(stretch)
    assert sigma > 0
    assert material.true_strain_for_stress(sigma) == pytest.approx(math.log(stretch), abs=1e-9)


def test_material_curve_is_monotone_and_near_the_datasheet():
    lam = np.linspace(1.0, 8.0, 500)
    for material in (ECOFLEX_00_30, ECOFLEX_00_30_STIFF):
        assert np.all(np.diff(material.true_stress(lam)) > 0)
    # engineering stress at 100 % strain = true stress / stretch; Smooth-On lists 69 kPa.
    assert 40e3 < ECOFLEX_00_30_STIFF.true_stress(2.0) / 2.0 < 80e3
    # the default (SOROTOKI's 8.4 kPa preset) is the softer published fit: 30.8 kPa, 0.45 of the bulletin
    assert ECOFLEX_00_30.true_stress(2.0) / 2.0 == pytest.approx(30.8e3, rel=1e-3)
    assert 6 * ECOFLEX_00_30.c1 == pytest.approx(50.4e3)


@given(pressures, thicknesses, st.sampled_from(['literal', 'stretch']))
@settings(max_examples=100)
def test_each_slice_conserves_rubber_volume(p, t_bar, reading):
    geom = replace(TABLE1, wall_thickness=t_bar)
    state = initial_state(geom)
    for _ in range(3):
        try:
            state = step(geom, state, p, strain_reading=reading)
        except DeformationError:
            return
        w_bar, h_bar, t0 = geom.per_slice()
        a_bar = math.pi * ((h_bar / 2 + t0) ** 2 - (h_bar / 2) ** 2)          # eq. 10
        a_hat = math.pi * ((state.h / 2 + state.t) ** 2 - (state.h / 2) ** 2)  # eq. 11
        np.testing.assert_allclose(a_bar * w_bar, a_hat * w_bar + a_hat * (state.w - w_bar) / 2, rtol=1e-12)  # eq. 9
        # eq. 6-8: the mid-wall circumference is the undeformed one stretched circumferentially
        assert np.all(state.h + state.t >= h_bar + t0 - 1e-15)


def test_zero_pressure_gives_zero_bend_and_no_deformation():
    res = simulate(TABLE1, n_iterations=12, pressures=np.zeros(12))
    assert np.all(res.theta == 0.0) or np.allclose(res.theta, 0.0, atol=1e-12)
    w, h, t = TABLE1.per_slice()
    np.testing.assert_allclose(res.h[-1], h)
    np.testing.assert_allclose(res.w[-1], w)
    np.testing.assert_allclose(res.t[-1], t)


@given(st.floats(0.2, 1.0), st.floats(0.0, 0.3))
@settings(max_examples=20)
def test_bend_is_monotone_in_pressure(scale, extra):
    """Scaling the whole pressure schedule up never bends the channel less, at any iteration."""
    base = pressure_profile(np.arange(10) * 8.0)  # the 'uniform' schedule's pressures
    lo = simulate(TABLE1, pressures=scale * base)
    hi = simulate(TABLE1, pressures=(scale + extra) * base)
    assert np.all(hi.theta >= lo.theta - 1e-12)
    assert np.all(np.diff(lo.theta) >= -1e-12)  # and the filling schedule bends it monotonically


def _quad_bend(h_prev, h, w_bar, w_hat):
    """Independent geometry of Fig. 7c: place the slice's four sides and measure the bend.

    Neutral-axis side from (0,0) to (w_bar,0); the ĥ_{i-1} side straight up from (0,0); the ĥ_i
    side from (w_bar,0) at the angle that makes the outer wall w_hat long (bisection on the
    distance). The bend is that side's tilt from the vertical, toward -x (the channel opens).
    """
    top_prev = np.array([0.0, h_prev])

    def wall(phi):
        top = np.array([w_bar + h * math.sin(phi), h * math.cos(phi)])
        return np.linalg.norm(top - top_prev)

    lo = math.atan2(-w_bar, h_prev)  # closest to the ĥ_{i-1} top; the distance grows for half a turn
    hi = lo + math.pi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if wall(mid) < w_hat:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@given(st.floats(2e-3, 2e-2), st.floats(0.8, 1.25), st.floats(1.0, 1.6))
@settings(max_examples=80)
def test_eq12_grouped_reading_is_the_slice_geometry(h_prev, h_ratio, w_ratio):
    geom = replace(TABLE1, inlet_diameter=h_prev, n_slices=1, length=TABLE1.slice_length)
    w_bar = geom.slice_length
    h = h_prev * h_ratio
    w_hat = w_bar * w_ratio
    state = SliceState(h=np.array([h]), w=np.array([w_hat]), t=np.array([1e-3]))
    try:
        ours = float(slice_bend_angles(geom, state)[0])
    except DeformationError:
        return
    assert ours == pytest.approx(_quad_bend(h_prev, h, w_bar, w_hat), abs=1e-9)


def test_eq12_printed_grouping_is_not_zero_at_rest():
    geom = TABLE1
    state = initial_state(geom)
    assert np.allclose(slice_bend_angles(geom, state, 'grouped'), 0.0, atol=1e-12)
    printed = float(np.sum(slice_bend_angles(geom, state, 'printed')))
    w, h, _ = geom.per_slice()
    assert printed == pytest.approx((geom.n_slices - 1) * math.atan(w[0] / h[0]))
    assert math.degrees(printed) > 700  # a 780 deg "bend" of an empty channel


def test_uniform_channel_bends_at_constant_curvature():
    """Eqs. 13-15: a uniform channel (w̄, h̄, t̄ constant) bends with equal slice angles.

    With a free inlet (ĥ_0 = ĥ_1) every slice is equal at every iteration. With the stiff inlet
    (ĥ_0 = h̄) its influence travels one slice per iteration (slice i's stresses use ĥ_{i-1} of the
    previous iteration), so after k iterations the slices i > k are still exactly equal, and the
    disturbance decays downstream.
    """
    free = simulate(replace(TABLE1, inlet_diameter='free'))
    ang = free.slice_theta[-1]
    assert ang[0] > 0.01
    np.testing.assert_allclose(ang, ang[0], rtol=1e-12)
    stiff = simulate(TABLE1)
    k = len(stiff.theta) - 1
    a = stiff.slice_theta[-1]
    np.testing.assert_allclose(a[k:], a[-1], rtol=1e-12)
    assert abs(a[0] - a[-1]) > 1e-3                 # the inlet slice differs ...
    assert abs(a[k - 2] - a[-1]) < abs(a[0] - a[-1]) * 1e-2  # ... and the difference decays


def test_non_uniform_channel_does_not_bend_at_constant_curvature():
    t = np.linspace(0.8, 1.2, TABLE1.n_slices) * WALL_THICKNESS
    ang = simulate(replace(TABLE1, wall_thickness=tuple(t))).slice_theta[-1]
    assert np.ptp(ang[1:]) / np.mean(ang[1:]) > 0.1


def test_table2_schedule_and_inputs():
    uni = simulate(TABLE1, schedule='uniform')
    np.testing.assert_allclose(uni.volume_ccm, np.arange(10) * 8.0)  # Table 1: 10 iterations
    res = simulate(TABLE1)
    np.testing.assert_allclose(res.volume_ccm, [0, 32, 40, 48, 56, 64, 72])
    for label, v, p_kpa, _, _ in TABLE2:
        assert pressure_profile(v) == pytest.approx(p_kpa * 1e3)
    np.testing.assert_allclose(res.pressure[1:], [r[2] * 1e3 for r in TABLE2[::-1]])
    rows = table2()
    assert [r['label'] for r in rows] == ['F', 'E', 'D', 'C', 'B', 'A']
    assert rows[0]['theta_pred_deg'] == pytest.approx(math.degrees(bend_angle_at_volume(res, 72.0)), abs=0.01)
    assert rows[0]['theta_pred_deg'] == pytest.approx(math.degrees(res.theta[-1]), abs=0.01)


def test_table2_agreement_achieved():
    """What the calibrated default reaches (reported): every row within 3 deg, RMS under 2.5 deg, and
    the bend grows with the fill."""
    rows = {r['label']: r for r in table2()}
    err = np.array([r['error_deg'] for r in rows.values()])
    assert np.all(np.abs(err) <= 3.0)
    assert np.sqrt(np.mean(err**2)) < 2.5
    th = [rows[k]['theta_pred_deg'] for k in 'ABCDEF']
    assert np.all(np.diff(th) > 0)


def test_inner_layer_stretch_option():
    """A 5.5x stiffer inner layer stretches the neutral side a little, bends less; a very stiff one
    reproduces the inextensible layer."""
    base = simulate(TABLE1)
    assert base.w_inner is None
    inner = simulate(replace(TABLE1, inner_modulus_ratio=INNER_MODULUS_RATIO))
    assert np.all(inner.w_inner[0] == TABLE1.slice_length)
    assert np.all(inner.w_inner[-1] > TABLE1.slice_length)
    assert np.all(inner.w_inner[-1] < inner.w[-1])          # the inner layer stretches less than the wall
    assert inner.theta[-1] < base.theta[-1]
    na = inner.neutral_axis(-1)
    assert np.sum(np.linalg.norm(np.diff(na, axis=0), axis=1)) == pytest.approx(np.sum(inner.w_inner[-1]))
    stiff_in = simulate(replace(TABLE1, inner_modulus_ratio=1e9))
    np.testing.assert_allclose(stiff_in.theta, base.theta, atol=1e-6)


def test_former_default_is_still_selectable_and_misses_the_goal_narrowly():
    """The 17 kPa fit with its t̄ (1.24 mm): C-E inside the goal, A +10.3, B +5.3, F -5.1 deg."""
    rows = {r['label']: r for r in table2(replace(TABLE1, wall_thickness=WALL_THICKNESS_STIFF),
                                          material=ECOFLEX_00_30_STIFF)}
    assert all(abs(rows[k]['error_deg']) <= 5 for k in 'CDE')
    assert rows['A']['error_deg'] == pytest.approx(10.3, abs=0.05)
    assert rows['B']['error_deg'] == pytest.approx(5.32, abs=0.05)
    assert rows['F']['error_deg'] == pytest.approx(-5.06, abs=0.05)


def test_uniform_ten_iteration_schedule_is_much_worse():
    """Table 1's 10 equal-volume iterations lag differently: the best t̄ for them (2.41 mm) leaves 25 deg on A."""
    rows = {r['label']: r for r in table2(replace(TABLE1, wall_thickness=2.41e-3), schedule='uniform')}
    assert abs(rows['A']['error_deg']) > 20


def test_wall_thickness_sensitivity_sign_and_size():
    th = [table2(replace(TABLE1, wall_thickness=WALL_THICKNESS * f))[0]['theta_pred_deg'] for f in (0.95, 1.05)]
    rel = (th[0] - th[1]) / table2()[0]['theta_pred_deg'] / 0.10  # % of θ_F per % of t̄
    assert 1.0 < rel < 2.0


def test_table2_goal():
    """The model's goal: within 5 deg of θᴹ on rows B-F and within 10 deg on row A (default model)."""
    rows = {r['label']: r for r in table2()}
    assert all(abs(rows[k]['error_deg']) <= 5 for k in 'BCDEF')
    assert abs(rows['A']['error_deg']) <= 10


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError):
        pressure_profile(80.0)
    with pytest.raises(DeformationError):
        step(TABLE1, initial_state(TABLE1), -1.0)
    with pytest.raises(ValueError):
        simulate(TABLE1, n_iterations=1)
