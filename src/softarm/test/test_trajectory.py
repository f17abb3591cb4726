"""generateTraj (Algorithm 2): limits never exceeded, exact end, the printed switching erratum."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from softarm.trajectory import generate_traj, printed_switch_is_triangular


@st.composite
def moves(draw):
    n = draw(st.integers(1, 6))
    k0 = draw(hnp.arrays(float, n, elements=st.floats(-30, 30)))
    kf = draw(hnp.arrays(float, n, elements=st.one_of(st.floats(-30, 30), st.just(0.0))))
    same = draw(hnp.arrays(bool, n))
    kf = np.where(same, k0, kf)                       # some zero-length moves
    v = draw(st.one_of(st.floats(0.05, 50.0), hnp.arrays(float, n, elements=st.floats(0.05, 50.0))))
    a = draw(st.one_of(st.floats(0.05, 100.0), hnp.arrays(float, n, elements=st.floats(0.05, 100.0))))
    return k0, kf, v, a


@settings(max_examples=100)
@given(moves())
def test_profile_properties(move):
    k0, kf, v, a = move
    tr = generate_traj(k0, kf, v, a)
    n = len(k0)
    v = np.broadcast_to(v, (n,))
    a = np.broadcast_to(a, (n,))
    assert tr.t_final.shape == (n,)
    # ends: exactly k0 before/at start, exactly kf at and after the end, every segment
    np.testing.assert_array_equal(tr.position(-1.0), k0)
    np.testing.assert_array_equal(tr.position(0.0), k0)
    np.testing.assert_array_equal(tr.position(tr.duration + 1.0), kf)
    for i in range(n):
        assert tr.position(tr.t_final[i])[i] == kf[i]
    assert np.all(tr.velocity(-0.5) == 0) and np.all(tr.velocity(tr.duration + 0.1) == 0)
    # minimal time of a bang-coast-bang move (independent closed form)
    d = np.abs(kf - k0)
    t_min = np.where(d >= v * v / a, d / v + v / a, 2 * np.sqrt(d / a))
    np.testing.assert_allclose(tr.t_final, t_min, rtol=1e-12, atol=1e-15)
    # limits on a dense grid, velocity = d position / dt, monotone position
    t = np.linspace(-0.01 * tr.duration - 1e-9, tr.duration * 1.01 + 1e-9, 4001)
    pos, vel, acc = tr.position(t), tr.velocity(t), tr.acceleration(t)
    assert pos.shape == (t.size, n)
    assert np.all(np.abs(vel) <= v * (1 + 1e-12))
    assert np.all(np.abs(acc) <= a)
    step = np.diff(pos, axis=0) * np.sign(kf - k0)
    assert np.all(step >= -1e-12 * (1 + np.abs(kf)))
    lo, hi = np.minimum(k0, kf), np.maximum(k0, kf)
    assert np.all(pos >= lo - 1e-12 * (1 + np.abs(lo))) and np.all(pos <= hi + 1e-12 * (1 + np.abs(hi)))
    dt = t[1] - t[0]
    if dt > 0:
        fd = np.diff(pos, axis=0) / dt                     # mean velocity on each step
        mid = tr.velocity(0.5 * (t[1:] + t[:-1]))
        # the mean over a step differs from the midpoint value by at most a·dt/4 (kinks)
        assert np.all(np.abs(fd - mid) <= a * dt / 2 + 1e-9 * (1 + np.abs(kf - k0)) / dt)


def test_trapezoid_known_values():
    """κ: 0 → 10, κ̇_max = 2, κ̈_max = 1: ramp 2 s (2 1/m), cruise 3 s (6 1/m), ramp 2 s."""
    tr = generate_traj([0.0], [10.0], 2.0, 1.0)
    assert tr.t_final[0] == pytest.approx(7.0)
    assert tr.t_ramp[0] == pytest.approx(2.0) and tr.t_cruise[0] == pytest.approx(3.0)
    assert tr.position(2.0)[0] == pytest.approx(2.0)
    assert tr.position(5.0)[0] == pytest.approx(8.0)
    assert tr.position(3.5)[0] == pytest.approx(5.0)
    assert tr.velocity(1.0)[0] == pytest.approx(1.0) and tr.velocity(4.0)[0] == pytest.approx(2.0)
    assert tr.acceleration(1.0)[0] == 1.0 and tr.acceleration(4.0)[0] == 0.0
    assert tr.acceleration(6.0)[0] == -1.0
    assert not tr.triangular[0]


def test_triangle_known_values():
    """κ: 0 → −2, κ̇_max = 2, κ̈_max = 1: peak √2 < 2 at t = √2, end at 2√2."""
    tr = generate_traj(0.0, -2.0, 2.0, 1.0)
    assert tr.triangular[0]
    assert tr.v_peak[0] == pytest.approx(math.sqrt(2.0))
    assert tr.t_final[0] == pytest.approx(2 * math.sqrt(2.0))
    assert tr.velocity(math.sqrt(2.0))[0] == pytest.approx(-math.sqrt(2.0))
    assert tr.position(math.sqrt(2.0))[0] == pytest.approx(-1.0)


@given(st.floats(1.0, 1.999), st.floats(0.1, 20.0), st.floats(0.1, 20.0), st.floats(-10, 10))
def test_printed_switching_condition_erratum(ratio, v, a, k0):
    """Algorithm 2 prints ``|Δκ| < 2 κ̇²/κ̈`` for the triangular branch. For
    κ̇²/κ̈ ≤ |Δκ| < 2 κ̇²/κ̈ that rule plans a triangle peaking at ``sqrt(|Δκ| κ̈) ≥ κ̇_max``
    (up to √2 κ̇_max): above the limit. The implementation switches at ``κ̇²/κ̈`` instead."""
    kf = k0 + ratio * v * v / a
    printed_triangle = bool(printed_switch_is_triangular(k0, kf, v, a))
    printed_peak = math.sqrt(abs(kf - k0) * a)            # the printed triangular branch
    assert printed_triangle and printed_peak >= v * (1 - 1e-12)
    if ratio > 1.01:
        assert printed_peak > 1.004 * v                     # the printed form exceeds κ̇_max
    tr = generate_traj(k0, kf, v, a)
    assert tr.v_peak[0] <= v
    assert tr.t_cruise[0] >= 0.0 and (ratio < 1.0001 or not tr.triangular[0])
    t = np.linspace(0, tr.t_final[0], 2001)
    assert np.max(np.abs(tr.velocity(t))) <= v * (1 + 1e-12)


def test_zero_length_and_scalar_shapes():
    tr = generate_traj([1.0, 2.0], [1.0, 5.0], [1.0, 2.0], 3.0)
    assert tr.t_final[0] == 0.0 and tr.t_final[1] > 0
    np.testing.assert_array_equal(tr.position(np.array([-1.0, 0.0, 0.5, 100.0]))[:, 0], 1.0)
    assert np.all(tr.velocity([0.0, 0.5, 10.0])[:, 0] == 0.0)
    assert tr.position(0.3).shape == (2,)
    assert tr.position(np.zeros((3, 4))).shape == (3, 4, 2)
    tr1 = generate_traj(0.5, 0.5, 1.0, 1.0)
    assert tr1.duration == 0.0 and tr1.position(1.0)[0] == 0.5


@pytest.mark.parametrize('args, name', [
    ((0.0, 1.0, 0.0, 1.0), 'kdot_max'),
    ((0.0, 1.0, 1.0, -1.0), 'kddot_max'),
    ((0.0, np.nan, 1.0, 1.0), 'kf'),
    ((np.inf, 1.0, 1.0, 1.0), 'k0'),
])
def test_invalid(args, name):
    with pytest.raises(ValueError, match=name):
        generate_traj(*args)


def test_fig25_goal():
    """The S-shape of Fig. 25 from the hanging arm: segments finish in order of |Δκ|."""
    tr = generate_traj([0.0, 0.0, 0.0], [5.0, -10.0, 20.0], 2.0, 1.0)
    assert np.all(np.diff(tr.t_final) > 0)
    np.testing.assert_array_equal(tr.position(tr.duration), [5.0, -10.0, 20.0])


# --- initial velocity (preemption from a moving reference) -------------------------------------

def _v1(k0, kf, vmax, amax):
    """generateTraj from rest without ``kdot0``, a frozen reference copy: the times and the
    position/velocity/acceleration functions that ``kdot0 = 0`` must give bit for bit."""
    k0, kf, vmax, amax = np.broadcast_arrays(*(np.atleast_1d(np.asarray(x, dtype=float))
                                              for x in (k0, kf, vmax, amax)))
    dk = kf - k0
    dist = np.abs(dk)
    v = np.minimum(vmax, np.sqrt(dist * amax))
    with np.errstate(invalid='ignore', divide='ignore'):
        t1 = v / amax
        tc = np.where(v > 0.0, np.maximum(dist / np.where(v > 0.0, v, 1.0) - t1, 0.0), 0.0)
    tf = 2.0 * t1 + tc
    d, a = np.sign(dk), amax

    def position(t):
        t = np.asarray(t, dtype=float)[..., None]
        t2 = t1 + tc
        acc = k0 + d * 0.5 * a * np.square(t)
        cru = k0 + d * (0.5 * v * t1 + v * (t - t1))
        dec = kf - d * 0.5 * a * np.square(tf - t)
        out = np.where(t < t1, acc, np.where(t < t2, cru, dec))
        out = np.where(t <= 0.0, k0, out)
        return np.where(t >= tf, kf, out)

    def velocity(t):
        t = np.asarray(t, dtype=float)[..., None]
        t2 = t1 + tc
        mag = np.where(t < t1, a * t, np.where(t < t2, v, a * (tf - t)))
        mag = np.clip(mag, 0.0, v)
        return np.where((t <= 0.0) | (t >= tf), 0.0, d * mag)

    def acceleration(t):
        t = np.asarray(t, dtype=float)[..., None]
        t2 = t1 + tc
        out = np.where(t < t1, d * a, np.where(t < t2, 0.0, -d * a))
        return np.where((t < 0.0) | (t >= tf), 0.0, out)

    return dict(v_peak=v, t_ramp=t1, t_cruise=tc, t_final=tf, direction=d), position, velocity, acceleration


def _bits(x):
    return np.ascontiguousarray(x, dtype=float).view(np.uint64)


@settings(max_examples=150)
@given(moves(), st.sampled_from([0.0, -0.0, None]))
def test_zero_initial_velocity_is_the_rest_to_rest_profile_bit_for_bit(move, zero):
    k0, kf, v, a = move
    tr = generate_traj(k0, kf, v, a) if zero is None else generate_traj(k0, kf, v, a, kdot0=zero)
    fields, pos, vel, acc = _v1(k0, kf, v, a)
    for name, val in fields.items():
        np.testing.assert_array_equal(_bits(getattr(tr, name)), _bits(val), err_msg=name)
    t = np.concatenate([np.linspace(-0.1, tr.duration * 1.05 + 1e-9, 997), tr.t_final, tr.t_ramp,
                        tr.t_ramp + tr.t_cruise, [0.0]])
    np.testing.assert_array_equal(_bits(tr.position(t)), _bits(pos(t)))
    np.testing.assert_array_equal(_bits(tr.velocity(t)), _bits(vel(t)))
    np.testing.assert_array_equal(_bits(tr.acceleration(t)), _bits(acc(t)))


@st.composite
def moving_starts(draw):
    """Moves with an initial velocity: towards or away from the goal, above the limit, overshooting."""
    k0, kf, v, a = draw(moves())
    n = k0.size
    v_arr = np.broadcast_to(v, (n,))
    ratio = draw(hnp.arrays(float, n, elements=st.one_of(st.floats(-3.0, 3.0), st.just(0.0),
                                                         st.just(1.0), st.just(-1.0))))
    return k0, kf, v, a, ratio * v_arr


def _bound(tr, vmax, t):
    """The velocity limit the profile must respect: κ̇_max, or the braking envelope from |v0| > κ̇_max."""
    return np.maximum(vmax, np.abs(tr.v0) - tr.accel * np.maximum(t, 0.0)[:, None])


@settings(max_examples=200)
@given(moving_starts())
def test_initial_velocity_profile_properties(move):
    k0, kf, v, a, v0 = move
    tr = generate_traj(k0, kf, v, a, kdot0=v0)
    n = k0.size
    v = np.broadcast_to(v, (n,))
    a = np.broadcast_to(a, (n,))
    scale = 1.0 + np.abs(k0) + np.abs(kf)
    # starts at (k0, v0), ends exactly at kf at rest at t_final
    np.testing.assert_array_equal(tr.position(0.0), k0)
    np.testing.assert_array_equal(tr.velocity(0.0), v0)
    for i in range(n):
        assert tr.position(tr.t_final[i])[i] == kf[i]
        assert tr.velocity(tr.t_final[i])[i] == 0.0
    assert np.all(tr.t_final >= 0) and np.all((tr.t_final > 0) | ((v0 == 0) & (k0 == kf)))
    assert np.all(tr.v_peak <= v) and np.all(tr.v_peak >= 0)
    # limits on a dense grid plus both sides of every phase boundary
    bounds = np.concatenate([tr.t_ramp, tr.t_ramp + tr.t_cruise, tr.t_final])
    eps = 1e-7 * (1.0 + tr.duration)
    t = np.sort(np.concatenate([np.linspace(0.0, tr.duration, 4001), bounds - eps, bounds + eps]))
    t = t[(t >= 0.0) & (t <= tr.duration)]
    pos, vel, acc = tr.position(t), tr.velocity(t), tr.acceleration(t)
    assert np.all(np.abs(acc) <= a)
    assert np.all(np.abs(vel) <= _bound(tr, v, t) * (1 + 1e-9) + 1e-12)
    # after the initial braking the velocity limit holds
    t_brake = np.maximum(np.abs(v0) - v, 0.0) / a
    late = t[:, None] >= t_brake + 1e-9 * (1 + t_brake)
    assert np.all(np.where(late, np.abs(vel) <= v * (1 + 1e-9) + 1e-12, True))
    # continuity: position across each phase boundary moves by at most |v| eps, velocity by a eps
    for tb in bounds:
        lo, hi = np.array([max(tb - eps, 0.0)]), np.array([min(tb + eps, tr.duration)])
        dp = np.abs(tr.position(hi) - tr.position(lo))[0]
        vb = np.max(np.abs(tr.velocity(np.concatenate([lo, hi]))), axis=0)
        assert np.all(dp <= vb * (hi - lo) + a * (hi - lo) ** 2 + 1e-9 * scale), (tb, dp)
        dv = np.abs(tr.velocity(hi) - tr.velocity(lo))[0]
        assert np.all(dv <= a * (hi - lo) * (1 + 1e-6) + 1e-9 * (1 + np.abs(v0) + v)), (tb, dv)
    # velocity = d position / dt (the mean over a step vs. the midpoint value, up to a dt / 4)
    tg = np.linspace(0.0, tr.duration, 2001)
    dt = tg[1] - tg[0]
    if dt > 1e-9:
        fd = np.diff(tr.position(tg), axis=0) / dt
        mid = tr.velocity(0.5 * (tg[1:] + tg[:-1]))
        assert np.all(np.abs(fd - mid) <= a * dt / 2 + 1e-9 * scale / dt)


def _reachable_relaxed(x0, v0, xf, vmax, amax, T, K=400):
    """Brute force, independent of the closed form: can (x0, v0) reach (xf, 0) in time T?

    A *relaxation* of the continuous problem, so that "infeasible" is a proof that no profile
    does it faster: the acceleration's means over K equal steps ``abar_k`` are in [-amax, amax];
    the knot velocities are exact in them (v_k = v0 + dt sum abar_j) and must obey the
    velocity limit (κ̇_max, or the braking envelope from |v0| > κ̇_max); the end position is
    exact up to ``amax T dt / 2`` (within a step a(t) may sit anywhere against its mean).
    """
    from scipy.optimize import linprog

    dt = T / K
    lower = np.tril(np.ones((K, K))) * dt                   # v_k - v0 = lower @ abar, k = 1..K
    tk = dt * np.arange(1, K + 1)
    bound = np.maximum(vmax, abs(v0) - amax * tk)
    w = dt * dt * (K - np.arange(K) - 0.5)                   # x_K - x0 - v0 T = w @ abar
    slack = amax * T * dt / 2 + 1e-9 * (1 + abs(xf) + abs(x0))
    A_ub = np.vstack([lower, -lower, w[None], -w[None]])
    b_ub = np.concatenate([bound - v0, bound + v0, [xf - x0 - v0 * T + slack], [-(xf - x0 - v0 * T) + slack]])
    res = linprog(np.zeros(K), A_ub=A_ub, b_ub=b_ub, A_eq=np.full((1, K), dt), b_eq=[-v0],
                  bounds=[(-amax, amax)] * K, method='highs')
    assert res.status in (0, 2), res.message
    return res.status == 0


@settings(max_examples=40)
@given(st.floats(-6.0, 6.0), st.one_of(st.floats(-3.0, 3.0), st.sampled_from([0.0, 1.0, -1.0, 2.0])))
def test_initial_velocity_profile_is_time_optimal(dk, v0):
    """t_final against a brute-force LP (the problem in units of κ̇_max and κ̈_max: by scaling,
    κ → κ κ̈/κ̇², t → t κ̈/κ̇, that is every case): feasible at t_final, infeasible 2 % earlier."""
    tr = generate_traj(0.0, dk, 1.0, 1.0, kdot0=v0)
    T = float(tr.t_final[0])
    if T < 1e-3:
        return
    assert _reachable_relaxed(0.0, v0, dk, 1.0, 1.0, T * (1 + 1e-9))
    assert not _reachable_relaxed(0.0, v0, dk, 1.0, 1.0, T * 0.98), (dk, v0, T)


def test_initial_velocity_known_values():
    """Hand-computed cases (κ̈_max = 1): away from the goal, faster than κ̇_max, overshoot."""
    # away: 0 -> 10 at v0 = -2, vmax 2: turn at t = 2 (κ = -2), accelerate to 2 by t = 4 (κ = 0),
    # cruise 8 1/m (4 s), brake 2 s: t_f = 10
    tr = generate_traj(0.0, 10.0, 2.0, 1.0, kdot0=-2.0)
    assert tr.direction[0] == 1 and tr.t_ramp[0] == pytest.approx(4.0)
    assert tr.t_cruise[0] == pytest.approx(4.0) and tr.t_final[0] == pytest.approx(10.0)
    assert tr.position(2.0)[0] == pytest.approx(-2.0) and tr.velocity(2.0)[0] == pytest.approx(0.0)
    assert tr.position(4.0)[0] == pytest.approx(0.0) and tr.position(8.0)[0] == pytest.approx(8.0)
    # too fast: 0 -> 10 at v0 = 4 > vmax 2: brake to 2 (6 1/m, 2 s), cruise 2 1/m (1 s), brake 2 s
    tr = generate_traj(0.0, 10.0, 2.0, 1.0, kdot0=4.0)
    assert tr.t_ramp[0] == pytest.approx(2.0) and tr.acceleration(1.0)[0] == -1.0
    assert tr.t_cruise[0] == pytest.approx(1.0) and tr.t_final[0] == pytest.approx(5.0)
    assert tr.position(2.0)[0] == pytest.approx(6.0) and tr.velocity(2.5)[0] == pytest.approx(2.0)
    # overshoot: 0 -> 1 at v0 = 10 (stops at 50): brake through 0 at t = 10, back at peak -7
    # (0.5 (10 - 7) 17 = 25.5 1/m, then 7²/2 = 24.5: net 1), t_f = 17 + 7 = 24
    tr = generate_traj(0.0, 1.0, 20.0, 1.0, kdot0=10.0)
    assert tr.direction[0] == -1 and tr.v_peak[0] == pytest.approx(7.0)
    assert tr.t_final[0] == pytest.approx(24.0) and tr.triangular[0]
    assert tr.position(10.0)[0] == pytest.approx(50.0) and tr.velocity(17.0)[0] == pytest.approx(-7.0)
    # exactly on the braking curve: one deceleration, no cruise, no turn
    tr = generate_traj(0.0, 2.0, 5.0, 1.0, kdot0=2.0)
    assert tr.t_final[0] == pytest.approx(2.0) and tr.direction[0] == 1
    assert np.all(tr.acceleration(np.linspace(0, 1.99, 50)) == -1.0)
    # at the goal already but moving: out and back
    tr = generate_traj(3.0, 3.0, 5.0, 1.0, kdot0=-1.0)
    assert tr.t_final[0] > 0 and tr.position(1.0)[0] == pytest.approx(2.5) and tr.position(tr.t_final)[0] == 3.0


def test_invalid_initial_velocity():
    with pytest.raises(ValueError, match='kdot0'):
        generate_traj(0.0, 1.0, 1.0, 1.0, kdot0=np.nan)
    with pytest.raises(ValueError):
        generate_traj([0.0, 1.0], [1.0, 2.0], 1.0, 1.0, kdot0=[0.0, 1.0, 2.0])
