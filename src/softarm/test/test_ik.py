"""Inverse kinematics (Algorithm 5's inverseKin) and the statically reachable envelope.

Reference: Marchese & Rus 2016, Section 6.3.1 (constraints (a)-(d)) and Algorithm 4/5; the
forward model is checked against :mod:`softarm.kinematics` (the project's Algorithm 4).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softarm import kinematics
from softarm.arm import ArmSpec
from softarm.ik import (IKResult, default_theta_bounds, inverse_kin, is_reachable,
                        planar_bounds_from_spec, planar_tip_derivatives, reachable_envelope,
                        segment_com_heights)
from softarm.kinematics import THETA0_HANGING, planar_endpoints_batch

SPEC = ArmSpec.default()
L = np.asarray(SPEC.total_lengths, dtype=float)
LO, HI = planar_bounds_from_spec(SPEC)
TB = default_theta_bounds()
METHODS = ['auto', 'sqp']


def feasible(k: np.ndarray, tb=TB, tol: float = 1e-9) -> bool:
    """Every constraint of the default problem (base excluded from the box)."""
    ang = THETA0_HANGING + np.cumsum(k * L)
    return bool(np.all(k[1:] >= LO[1:] - tol) and np.all(k[1:] <= HI[1:] + tol)
                and np.all(ang[1:] >= tb[0] - tol) and np.all(ang[1:] <= tb[1] + tol))


def tip_of(k) -> np.ndarray:
    x, y, _ = kinematics.planar_tip(k, L)
    return np.array([x, y])


@st.composite
def configurations(draw, base_abs: float = 2.0):
    """Feasible configurations of the default arm (angles within θ₀ ± π/2)."""
    u = draw(st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3))
    k1 = draw(st.floats(-base_abs, base_abs))
    k = np.concatenate([[k1], LO[1:] + np.asarray(u) * (HI[1:] - LO[1:])])
    # pull the prefix angles into the bounds by scaling the active bends (keeps the box)
    for _ in range(60):
        if feasible(k):
            break
        k[1:] *= 0.9
    return k


def kkt_residual(r: IKResult, tb=TB, w=None) -> float:
    """First-order optimality at an IK solution: min ‖∇f + Jᵀλ + G_Aᵀμ‖ over λ free, μ ≥ 0
    (non-negative least squares, so that degenerate vertices with many active constraints are
    judged correctly), relative to 1 + ‖∇f‖."""
    from scipy.optimize import nnls

    k = r.kappa
    w = L if w is None else w
    _, _, J, _ = planar_tip_derivatives(k, L)
    Jf = J[:, 1:]
    g = w[1:] * k[1:]
    rows = []
    n = len(k) - 1
    for i in range(n):
        if abs(k[i + 1] - HI[i + 1]) < 1e-7:
            rows.append(np.eye(n)[i])
        if abs(k[i + 1] - LO[i + 1]) < 1e-7:
            rows.append(-np.eye(n)[i])
    ang = THETA0_HANGING + np.cumsum(k * L)
    for m in range(1, n + 1):
        a = np.zeros(n)
        a[:m] = L[1:m + 1]
        if abs(ang[m] - tb[1]) < 1e-7:
            rows.append(a)
        if abs(ang[m] - tb[0]) < 1e-7:
            rows.append(-a)
    G = np.array(rows).reshape(-1, n)
    M = np.hstack([Jf.T, -Jf.T, G.T])          # λ = λ⁺ − λ⁻, μ ≥ 0
    _, res = nnls(M, -g)
    return float(res) / (1.0 + float(np.linalg.norm(g)))


# ------------------------------------------------------------------------------------------
# forward model with derivatives
# ------------------------------------------------------------------------------------------
@settings(max_examples=80)
@given(st.lists(st.floats(-40.0, 40.0), min_size=4, max_size=4))
def test_tip_of_the_derivatives_matches_kinematics(kl):
    k = np.asarray(kl)
    tip, th, _, _ = planar_tip_derivatives(k, L)
    x, y, th_ref = kinematics.planar_tip(k, L)
    assert np.allclose(tip, [x, y], atol=1e-13) and th == pytest.approx(th_ref, abs=1e-12)


@settings(max_examples=40)
@given(st.lists(st.floats(-40.0, 40.0), min_size=4, max_size=4))
def test_jacobian_and_hessian_match_finite_differences_of_kinematics(kl):
    k = np.asarray(kl)
    _, _, J, H = planar_tip_derivatives(k, L)
    e = 1e-6
    for j in range(4):
        kp, km = k.copy(), k.copy()
        kp[j] += e
        km[j] -= e
        fd = (tip_of(kp) - tip_of(km)) / (2 * e)
        assert np.allclose(J[:, j], fd, atol=1e-8)
        fd2 = (planar_tip_derivatives(kp, L)[2] - planar_tip_derivatives(km, L)[2]) / (2 * e)
        assert np.allclose(H[:, :, j], fd2, atol=1e-7)


def test_derivatives_are_stable_at_zero_curvature():
    _, _, J, H = planar_tip_derivatives(np.zeros(4), L)
    _, _, J2, H2 = planar_tip_derivatives(np.full(4, 1e-9), L)
    assert np.all(np.isfinite(J)) and np.all(np.isfinite(H))
    assert np.allclose(J, J2, atol=1e-9) and np.allclose(H, H2, atol=1e-9)
    # straight arm: every column moves the tip sideways only (rank 1, the singular point)
    assert np.allclose(J[1], 0.0, atol=1e-15) and np.linalg.matrix_rank(J) == 1


def test_com_heights_of_a_quarter_circle():
    # one segment, quarter turn toward +x from hanging: centroid of a quarter arc of radius R
    # lies (1 - 2/π) R below the start... measured from the start point: y = -(2/π) R
    R = 0.1
    k = np.array([1.0 / R])
    h = segment_com_heights(k, [0.5 * math.pi * R])
    assert h[0] == pytest.approx(-2.0 / math.pi * R, rel=1e-12)


# ------------------------------------------------------------------------------------------
# inverse kinematics: hard cases
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize('method', METHODS)
@pytest.mark.parametrize('init', [None, [0.0, 4.0, -3.0, 2.0]])
def test_straight_down_target_gives_all_zero_curvature(method, init):
    r = inverse_kin(0.0, -float(L.sum()), 0.0, L, kappa_bounds=(LO, HI), kappa_init=init,
                    method=method)
    assert r.success, r.message
    assert np.allclose(r.kappa, 0.0, atol=2e-3)
    assert r.residual <= 1e-9


@pytest.mark.parametrize('method', METHODS)
@settings(max_examples=40)
@given(k=configurations())
def test_reachable_targets_are_solved_at_a_kkt_point(method, k):
    t = tip_of(k)
    r = inverse_kin(t[0], t[1], k[0], L, kappa_bounds=(LO, HI), method=method)
    assert r.success, r.message
    assert r.residual <= 1e-9
    assert np.linalg.norm(tip_of(r.kappa) - t) <= 1e-9          # checked by the other model
    assert r.kappa[0] == k[0]                                       # (b) base held
    assert feasible(r.kappa)                                        # (c), (d)
    assert np.all(segment_com_heights(r.kappa, L)[1:] <= 1e-12)     # (c) as the paper states it
    assert kkt_residual(r) < 1e-6


def _push_to_boundary(k: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Move the active curvatures along ``direction`` until a constraint of (c)/(d) is active."""
    lo_t, hi_t = 0.0, 100.0
    for _ in range(200):
        t = 0.5 * (lo_t + hi_t)
        kt = k.copy()
        kt[1:] += t * direction
        lo_t, hi_t = (t, hi_t) if feasible(kt, tol=0.0) else (lo_t, t)
    out = k.copy()
    out[1:] += lo_t * direction
    return out


def _edge_configurations():
    """Configurations on the boundary of the feasible set (a bound of (c) or (d) active)."""
    rng = np.random.default_rng(11)
    out = []
    while len(out) < 6:
        k = np.concatenate([[rng.uniform(-1, 1)], rng.uniform(0.3 * LO[1:], 0.3 * HI[1:])])
        if feasible(k):
            out.append(_push_to_boundary(k, rng.normal(size=3)))
    # tip horizontal: the approach-angle bound θ₀ + π/2 active on segments 3 and 4
    k = np.array([0.0, 0.5 * HI[1], 0.0, 0.0])
    k[2] = (TB[1] - THETA0_HANGING - k[1] * L[1]) / L[2]
    out.append(k)
    # near-limit curvature: segments 3 and 4 at 99.9 % of their limits, an S
    out.append(np.array([0.0, 0.5 * LO[1], 0.999 * HI[2], 0.999 * LO[3]]))
    return out


@pytest.mark.parametrize('method', METHODS)
@pytest.mark.parametrize('k', _edge_configurations(), ids=lambda k: np.array2string(k, precision=1))
def test_targets_at_the_envelope_edge(method, k):
    assert feasible(k)
    t = tip_of(k)
    r = inverse_kin(t[0], t[1], k[0], L, kappa_bounds=(LO, HI), method=method)
    assert r.success, r.message
    assert feasible(r.kappa, tol=1e-9)
    assert kkt_residual(r) < 1e-6


@pytest.mark.parametrize('method', METHODS)
@pytest.mark.parametrize('base', [LO[0], HI[0], 0.9 * HI[0]])
def test_strongly_bent_passive_base(method, base):
    # the base alone bends by ±1.15 rad: the active segments must turn back toward the hanging
    k = np.array([base, -0.6 * base * L[0] / L[1], 0.3 * base * L[0] / L[2], -0.2 * base * L[0] / L[3]])
    assert feasible(k)
    t = tip_of(k)
    r = inverse_kin(t[0], t[1], base, L, kappa_bounds=(LO, HI), method=method)
    assert r.success, r.message
    assert r.kappa[0] == base
    assert feasible(r.kappa)
    assert kkt_residual(r) < 1e-6


# ------------------------------------------------------------------------------------------
# unreachable goals
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize('method', METHODS)
def test_goal_beyond_the_arm_returns_the_nearest_reachable_tip(method):
    r = inverse_kin(0.0, -0.7, 0.0, L, kappa_bounds=(LO, HI), method=method)
    assert not r.success
    assert 'unreachable' in r.message
    # the nearest reachable point straight below is the straight arm's tip
    assert r.residual == pytest.approx(0.7 - L.sum(), abs=1e-6)
    assert np.allclose(r.tip, tip_of(r.kappa), atol=1e-12)
    assert r.residual == pytest.approx(float(np.linalg.norm(r.tip - [0.0, -0.7])), abs=1e-12)
    assert feasible(r.kappa)


@pytest.mark.parametrize('goal', [(0.0, 0.1), (0.1, -0.05), (-0.6, -0.1), (0.3, 0.0)])
def test_unreachable_goals_never_raise(goal):
    r = inverse_kin(goal[0], goal[1], 0.5, L, kappa_bounds=(LO, HI))
    assert not r.success
    assert r.residual > 1e-3
    assert feasible(r.kappa)
    assert r.residual == pytest.approx(float(np.linalg.norm(tip_of(r.kappa) - goal)), abs=1e-12)


def test_infeasible_constraints_are_reported_not_raised():
    # approach angle window that the base alone already leaves, with no room to come back
    r = inverse_kin(0.1, -0.3, 0.0, L, kappa_bounds=(LO, HI), theta_bounds=(0.0, 0.5))
    assert not r.success and 'infeasible' in r.message


@pytest.mark.parametrize('theta0', [0.0, 1.0, THETA0_HANGING - 0.4])
def test_casadi_backend_solves_for_any_base_tangent(theta0):
    """The compiled sqpmethod solves in the given base tangent θ₀, not the hanging arm's."""
    k = np.array([0.3, 3.0, -4.0, 6.0])
    x, y, _ = kinematics.planar_tip(k, L, theta0)
    r = inverse_kin(x, y, k[0], L, kappa_bounds=(LO, HI), theta0=theta0, method='casadi')
    assert r.success, r.message
    assert 'casadi sqpmethod' in r.message
    assert np.allclose(kinematics.planar_tip(r.kappa, L, theta0)[:2], [x, y], atol=1e-9)


def test_malformed_input_raises_value_error():
    with pytest.raises(ValueError):
        inverse_kin(float('nan'), -0.3, 0.0, L)
    with pytest.raises(ValueError):
        inverse_kin(0.0, -0.3, 0.0, L[:1])
    with pytest.raises(ValueError):
        inverse_kin(0.0, -0.3, 0.0, L, method='newton')


# ------------------------------------------------------------------------------------------
# constraint (c), weights, warm start
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize('method', METHODS)
def test_approach_angle_constraint_active(method):
    k = np.array([0.0, 3.0, 4.0, 4.0])
    assert feasible(k)
    t = tip_of(k)
    free = inverse_kin(t[0], t[1], 0.0, L, kappa_bounds=(LO, HI), method=method)
    assert free.success
    # a window around the hanging direction that excludes the free solution's tip angle
    window = (THETA0_HANGING - 0.2, free.theta_tip - 0.3)
    assert window[0] < window[1]
    r = inverse_kin(t[0], t[1], 0.0, L, kappa_bounds=(LO, HI), theta_bounds=window,
                    all_tangents=False, method=method)
    assert r.success, r.message
    assert r.theta_tip == pytest.approx(window[1], abs=1e-8)   # active at its upper bound
    assert r.objective > free.objective                        # the constraint costs strain


def test_tip_only_angle_allows_what_all_tangents_forbids():
    # an S whose middle tangent points above the horizontal but whose tip is back in bounds
    k = np.array([0.0, HI[1], HI[2], LO[3]])
    ang = THETA0_HANGING + np.cumsum(k * L)
    assert ang[2] > TB[1] and TB[0] <= ang[3] <= TB[1]
    t = tip_of(k)
    strict = inverse_kin(t[0], t[1], 0.0, L, kappa_bounds=(LO, HI))
    loose = inverse_kin(t[0], t[1], 0.0, L, kappa_bounds=(LO, HI), all_tangents=False,
                        kappa_init=k)
    assert loose.success
    if strict.success:   # the point may have another stable configuration; it must be stable
        assert np.all(segment_com_heights(strict.kappa, L)[1:] <= 1e-12)


def test_weights_change_the_optimum_consistently():
    t = tip_of(np.array([0.0, 3.0, 4.0, 4.0]))
    w_heavy = np.array([1.0, 1.0, 1.0, 50.0])
    even = inverse_kin(t[0], t[1], 0.0, L, kappa_bounds=(LO, HI))
    heavy = inverse_kin(t[0], t[1], 0.0, L, kappa_bounds=(LO, HI), weights=w_heavy,
                        kappa_init=even.kappa)
    assert even.success and heavy.success
    assert not np.allclose(even.kappa, heavy.kappa, atol=1e-3)

    def cost(k, w):
        return 0.5 * float(np.sum(w[1:] * k[1:] ** 2))

    # each is no worse than the other under its own weights (same feasible set, same branch)
    assert cost(heavy.kappa, w_heavy) <= cost(even.kappa, w_heavy) + 1e-9
    assert cost(even.kappa, L) <= cost(heavy.kappa, L) + 1e-9
    assert kkt_residual(heavy, w=w_heavy) < 1e-6


@pytest.mark.parametrize('method', METHODS)
def test_warm_start_follows_the_previous_plan(method):
    # the positioning loop: the next goal is near the last one; starting from the last plan
    # stays on its branch (small change of curvature) and is cheap
    k = np.array([0.5, -6.0, 9.0, 8.0])
    assert feasible(k)
    t0 = tip_of(k)
    first = inverse_kin(t0[0], t0[1], k[0], L, kappa_bounds=(LO, HI), method=method)
    assert first.success
    t1 = t0 + np.array([0.004, -0.003])
    warm = inverse_kin(t1[0], t1[1], k[0], L, kappa_bounds=(LO, HI), kappa_init=first.kappa,
                       method=method)
    assert warm.success, warm.message
    assert np.max(np.abs(warm.kappa - first.kappa)) < 1.0
    assert kkt_residual(warm) < 1e-6


def test_warm_start_selects_the_branch():
    # one goal, two stable configurations (elbow one way or the other): each warm start keeps
    # its own branch
    a = np.array([0.0, 5.0, -6.0, 8.0])
    t = tip_of(a)
    other = inverse_kin(t[0], t[1], 0.0, L, kappa_bounds=(LO, HI), kappa_init=[0.0, -5.0, 8.0, 2.0])
    mine = inverse_kin(t[0], t[1], 0.0, L, kappa_bounds=(LO, HI), kappa_init=a)
    assert other.success and mine.success
    assert np.linalg.norm(mine.kappa - a) < np.linalg.norm(other.kappa - a)
    assert np.sign(mine.kappa[1]) == np.sign(a[1])


# ------------------------------------------------------------------------------------------
# envelope
# ------------------------------------------------------------------------------------------
@pytest.fixture(scope='module')
def envelope():
    return reachable_envelope(L, 0.0, (LO, HI))


def test_envelope_contains_feasible_tips_and_not_the_outside(envelope):
    rng = np.random.default_rng(4)
    ks = []
    while len(ks) < 300:
        k = np.concatenate([[0.0], rng.uniform(LO[1:], HI[1:])])
        if feasible(k):
            ks.append(k)
    tips = planar_endpoints_batch(np.array(ks), L)[:, -1]
    # every feasible tip is inside, to the raster's accuracy of one cell
    assert np.mean(envelope.contains(tips)) > 0.98
    assert np.all(envelope.contains(tips, margin=-envelope.resolution))
    outside = np.array([[0.0, -0.7], [0.0, 0.05], [0.5, 0.1], [-0.3, 0.2], [0.02, -0.05]])
    assert not np.any(envelope.contains(outside))
    # the straight arm's tip is on the edge; inside the raster, but not 1 cm inside
    straight = np.array([0.0, -L.sum()])
    assert envelope.contains(straight)
    assert not envelope.contains(straight, margin=0.01)


def test_envelope_agrees_with_the_exact_test(envelope):
    rng = np.random.default_rng(5)
    pts = rng.uniform([-0.45, -0.5], [0.45, 0.0], size=(16, 2))
    inside = envelope.contains(pts, margin=2 * envelope.resolution)
    clearly_out = ~envelope.contains(pts)
    for p, i, o in zip(pts, inside, clearly_out):
        if i:
            assert is_reachable(p[0], p[1], 0.0, L, (LO, HI)), p
        elif o:
            assert not is_reachable(p[0], p[1], 0.0, L, (LO, HI)), p


def test_envelope_moves_with_the_passive_base():
    a = reachable_envelope(L, 0.0, (LO, HI), rng_samples=5000)
    b = reachable_envelope(L, 0.8 * HI[0], (LO, HI), rng_samples=5000)
    # positive base curvature turns the whole arm toward +x: the envelope's centroid follows
    assert b.samples[:, 0].mean() > a.samples[:, 0].mean() + 0.02
    assert 0.05 < a.area < 0.5
