"""The PCC arc kernel (:mod:`softarm.arc`): one formula, three backends.

numpy and math evaluate the same floating-point operations (equal up to the libraries' sine and
cosine); casadi evaluates the same expressions with a series below |u| < 1e-2, within a few ulp
of them and with finite, exact derivatives through the straight arc; the bend-vector arc of the statics is the planar arc in
its bending plane; the moments are checked against mpmath quadrature.
"""
from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softarm.arc import (CASADI_SERIES_BELOW, MATH, MOMENT_SERIES_BELOW, NUMPY, arc_moments,
                         backend_for, bend_arc, bend_rotation, casadi_backend, planar_arc, sinc)

EPS = np.finfo(float).eps
L = 0.1
# bend angles (rad): the straight arc, subnormal and tiny, around the casadi series switch, a
# quarter turn, a full turn ± 1e-9, 3π and a huge bend
THETAS = [0.0, -0.0, 5e-324, 1e-300, 1e-15, -1e-8, 1e-5, 0.999 * 2 * CASADI_SERIES_BELOW,
          1.001 * 2 * CASADI_SERIES_BELOW, -0.3, math.pi / 2, 2 * math.pi - 1e-9,
          2 * math.pi + 1e-9, 3 * math.pi, -100.0, 1e6]


@pytest.mark.parametrize('theta', THETAS)
@pytest.mark.parametrize('phi0', [0.0, 4.712388980384690, -2.0])
def test_numpy_and_math_evaluate_the_same_operations(theta, phi0):
    a = planar_arc(phi0, theta, L, MATH)
    b = planar_arc(np.array([phi0]), np.array([theta]), L, NUMPY)
    assert all(isinstance(v, float) for v in a)
    assert a == pytest.approx((b[0][0], b[1][0]), rel=0, abs=2 * EPS * L)
    assert sinc(theta, MATH) == pytest.approx(float(sinc(np.array(theta))), rel=2 * EPS, abs=0)


def _casadi_eval(fn, *args):
    import casadi as ca

    xs = [ca.SX.sym(f'x{i}') for i in range(len(args))]
    out = fn(*xs)
    f = ca.Function('f', xs, list(out) if isinstance(out, tuple) else [out])
    res = f(*args)
    return tuple(float(r) for r in res) if isinstance(res, (list, tuple)) else float(res)


@pytest.mark.parametrize('theta', [t for t in THETAS if abs(t) < 1e5])
def test_casadi_evaluates_the_same_arc(theta):
    xp = casadi_backend()
    got = _casadi_eval(lambda p, t: planar_arc(p, t, L, xp), 0.7, theta)
    ref = planar_arc(0.7, theta, L, MATH)
    assert np.allclose(got, ref, rtol=0, atol=4 * EPS * L)


def test_casadi_sinc_is_smooth_through_zero_and_the_switch():
    """Value, first and second derivative of sinc on casadi against the closed forms: exact at
    u = 0 (0/0 for the closed form) and continuous across |u| = CASADI_SERIES_BELOW."""
    import casadi as ca

    xp = casadi_backend()
    u = ca.SX.sym('u')
    s = xp.sinc(u)
    d1 = ca.gradient(s, u)
    d2 = ca.gradient(d1, u)
    f = ca.Function('f', [u], [s, d1, d2])
    vals = [float(v) for v in f(0.0)]
    assert vals == [1.0, 0.0, pytest.approx(-1.0 / 3.0, abs=1e-15)]
    for x in (0.5 * CASADI_SERIES_BELOW, 0.999999 * CASADI_SERIES_BELOW,
              1.000001 * CASADI_SERIES_BELOW, 0.3, 2.0):
        v, g1, g2 = (float(a) for a in f(x))
        with mpmath.workdps(40):
            m = mpmath.mpf(x)
            ref = [mpmath.sin(m) / m, mpmath.diff(lambda t: mpmath.sin(t) / t, m),
                   mpmath.diff(lambda t: mpmath.sin(t) / t, m, 2)]
        assert v == pytest.approx(float(ref[0]), abs=2 * EPS)
        assert g1 == pytest.approx(float(ref[1]), abs=1e-14)
        assert g2 == pytest.approx(float(ref[2]), abs=1e-12)


def test_casadi_bend_arc_derivatives_are_finite_at_the_straight_arc():
    """The statics' Hessian and the dynamics differentiate the bend-vector arc twice at q = 0."""
    import casadi as ca

    xp = casadi_backend()
    u = ca.SX.sym('u', 2)
    p = ca.vertcat(*bend_arc(u[0], u[1], L, xp))
    hess = [ca.hessian(p[i], u)[0] for i in range(3)]
    f = ca.Function('f', [u], [p, ca.jacobian(p, u)] + hess)
    out = [np.asarray(v) for v in f([0.0, 0.0])]
    assert all(np.all(np.isfinite(v)) for v in out)
    np.testing.assert_allclose(out[0].ravel(), [0.0, 0.0, L], atol=0)
    # d(x, y)/du = L/2 at the straight arc, and z = L sin θ/θ ≈ L (1 − θ²/6)
    np.testing.assert_allclose(out[1], [[L / 2, 0], [0, L / 2], [0, 0]], atol=1e-17)
    np.testing.assert_allclose(out[4], -L / 3 * np.eye(2), atol=1e-17)


@settings(max_examples=200)
@given(st.floats(-20.0, 20.0), st.floats(-math.pi, math.pi), st.floats(0.01, 0.3))
def test_bend_arc_is_the_planar_arc_in_its_bending_plane(theta, direction, length):
    c, s = math.cos(direction), math.sin(direction)
    x, y, z = bend_arc(theta * c, theta * s, length, MATH)
    along, side = planar_arc(0.0, theta, length, MATH)      # tangent +z at angle 0, toward u
    assert z == pytest.approx(along, abs=8 * EPS * length)
    assert x == pytest.approx(side * c, abs=8 * EPS * length)
    assert y == pytest.approx(side * s, abs=8 * EPS * length)


@settings(max_examples=200)
@given(st.floats(-20.0, 20.0), st.floats(-20.0, 20.0))
def test_bend_rotation_is_a_rotation_turning_z_to_the_end_tangent(ux, uy):
    R = np.array(bend_rotation(ux, uy, MATH))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
    th = math.hypot(ux, uy)
    if th > 0:
        # the end tangent: turned by θ from +z toward the bend direction
        np.testing.assert_allclose(R[:, 2], [math.sin(th) * ux / th, math.sin(th) * uy / th,
                                             math.cos(th)], atol=1e-14)
    # numpy gives the same rotation
    Rn = np.array([[float(v) for v in row] for row in bend_rotation(np.float64(ux), np.float64(uy), NUMPY)])
    np.testing.assert_allclose(Rn, R, rtol=0, atol=4 * EPS)


def _mp_moment(n: int, b: float):
    with mpmath.workdps(40):
        f = mpmath.quad(lambda t: t ** n * mpmath.expj(mpmath.mpf(b) * t), [0, 1])
        return complex(f)


@pytest.mark.parametrize('b', [0.0, 1e-12, -1e-5, 0.1, 0.999999 * MOMENT_SERIES_BELOW,
                               1.000001 * MOMENT_SERIES_BELOW, -0.7, 2.0, 2 * math.pi, -20.0])
def test_moments_against_quadrature(b):
    ref = [_mp_moment(n, b) for n in range(3)]
    # G0 to an ulp; each step of the recurrence divides by b (G2 just above the switch)
    bounds = (2e-16, 1e-15, 4e-15)
    for xp, arg in ((MATH, b), (NUMPY, np.array([b]))):
        got = [complex(np.ravel(g)[0]) for g in arc_moments(arg, xp)]
        for g, r, bound in zip(got, ref, bounds):
            assert abs(g - r) <= bound, (xp.name, b, g, r)
    # G0 is the planar chord over L as a complex number
    dx, dy = planar_arc(0.0, b, 1.0, MATH)
    assert abs(arc_moments(b, MATH)[0] - complex(dx, dy)) <= 2 * EPS


def test_backend_for():
    import casadi as ca

    assert backend_for(1.0) is MATH and backend_for(np.float64(1.0)) is MATH
    assert backend_for(np.zeros(3)) is NUMPY
    assert backend_for(ca.SX.sym('q')) is casadi_backend()
    assert backend_for(ca.MX.sym('q')) is casadi_backend()
