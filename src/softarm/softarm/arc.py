"""The circular arc of the piecewise-constant-curvature (PCC) model, written once.

An arc of length L whose tangent turns by θ = κL ends at its chord ``c = L·sinc(θ/2)``, leaving
the start point at half the bend angle from the start tangent (eq. 17's
``d(θ) = (2L/θ) sin(θ/2)`` without its 0/0), with its end tangent turned by θ. Every model of
the arm evaluates the arc through this module:

* :func:`planar_arc` — the arc in a plane, from a start tangent angle: Algorithm 4 and its
  chains (:mod:`softarm.kinematics`, the IK's casadi NLP), eq. 16's position in the bending plane;
* :func:`bend_arc`, :func:`bend_rotation` — the arc of a *bend vector* (θx, θy) in 3-D, smooth
  through the straight arc in both components (:mod:`softarm.statics`, hence the simulator's
  quasi-static, dynamic and fused models);
* :func:`arc_moments` — the chord factor and the two moments that its derivatives with respect
  to κ need (the IK's exact Jacobian and Hessian, :mod:`softarm.ik.model`).

Backends. The kernel functions take a namespace ``xp`` of primitives (sin, cos, sqrt, where,
complex exponential) and of the one place where the arc branches, ``sinc`` and its
even form ``half_angle``, so that arrays, floats and symbols evaluate the same expressions:

* :data:`NUMPY` — arrays, broadcast elementwise;
* :data:`MATH` — Python floats (the scalar loops of one small configuration, where numpy's
  per-call overhead would dominate);
* :func:`casadi_backend` — casadi SX/MX expressions (built on first use), which casadi
  differentiates.

The series branch. ``sin(u)/u`` by the libm sine and one division is accurate to a few ulp for
every finite ``u ≠ 0`` (``sin(u) == u`` exactly for ``|u| < 1.5e-8``), so numbers branch only at
``u = 0``, to the limit 1: there is no threshold whose two sides disagree, and results are
finite for every finite κ, at and beyond a full turn. A graph that casadi differentiates needs
more: the closed form's derivatives are 0/0 at ``u = 0`` (and those of ``sqrt`` at 0), so below
:data:`CASADI_SERIES_BELOW` it switches (``if_else``) to the Taylor series to ``u⁶``, whose error
there is below ``u⁸/9! ≈ 3e-22`` and whose derivatives are exact and finite.
"""
from __future__ import annotations

import cmath
import functools
import math

import numpy as np

__all__ = ['NUMPY', 'MATH', 'CASADI_SERIES_BELOW', 'MOMENT_SERIES_BELOW', 'casadi_backend',
           'backend_for', 'sinc', 'planar_arc', 'bend_arc', 'bend_rotation', 'arc_moments']

#: |u| below which the casadi backend evaluates sinc(u) (and cos u) by their series, rad.
CASADI_SERIES_BELOW = 1e-2
#: |κL| below which :func:`arc_moments` takes G₁, G₂ from their series (the recurrence cancels), rad.
MOMENT_SERIES_BELOW = 0.25
_MOMENT_SERIES_TERMS = 12          # 0.25**12 / 12! ≈ 1e-16
# Taylor coefficients in u² of sin(u)/u and cos(u), to u⁶
_SINC_SERIES = (1.0, -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0)
_COS_SERIES = (1.0, -0.5, 1.0 / 24.0, -1.0 / 720.0)


def _poly(coeffs, s):
    """Σ cₖ sᵏ by Horner's rule."""
    out = coeffs[-1]
    for c in coeffs[-2::-1]:
        out = out * s + c
    return out


def _sinc_branch(xp, u, small, series):
    """``sin(u)/u``, and ``series`` where ``small`` (the closed form sees u = 1 there)."""
    safe = xp.where(small, 1.0, u)
    return xp.where(small, series, xp.sin(safe) / safe)


class _Numpy:
    """Arrays (any shape, broadcast): sinc branches at u == 0 only, to its limit 1."""

    name = 'numpy'

    def __init__(self) -> None:
        # instance attributes: the cheapest lookup for the scalar loops of the math backend
        self.sin, self.cos, self.sqrt, self.abs = np.sin, np.cos, np.sqrt, np.abs
        self.where, self.any = np.where, np.any
        self.sinc, self.cis = self._sinc, self._cis

    @staticmethod
    def _cis(x):
        """e^{ix}."""
        return np.exp(1j * np.asarray(x, dtype=float))

    def _sinc(self, u):
        """sin(u)/u, 1 at u = 0."""
        u = np.asarray(u, dtype=float)
        return _sinc_branch(self, u, u == 0.0, 1.0)

    def half_angle(self, s):
        """(sinc(h), cos h) of h = √s, s = h² ≥ 0: the half-angle pair as even functions."""
        h = self.sqrt(s)
        return self.sinc(h), self.cos(h)


def _where_scalar(cond, a, b):
    return a if cond else b


def _cis_scalar(x):
    """e^{ix}."""
    return cmath.exp(1j * x)


def _sinc_scalar(u):
    """sin(u)/u, 1 at u = 0 (:func:`_sinc_branch` with a conditional)."""
    return math.sin(u) / u if u else 1.0


class _Math(_Numpy):
    """Python floats: the same branch as :class:`_Numpy` with a conditional for ``where``."""

    name = 'math'

    def __init__(self) -> None:
        self.sin, self.cos, self.sqrt, self.abs = math.sin, math.cos, math.sqrt, abs
        self.where, self.any = _where_scalar, bool
        self.sinc, self.cis = _sinc_scalar, _cis_scalar


class _Casadi:
    """casadi SX/MX: the series below :data:`CASADI_SERIES_BELOW`, so that derivatives are exact."""

    name = 'casadi'

    def __init__(self, ca) -> None:
        self.ca = ca
        self.sin, self.cos, self.sqrt, self.abs = ca.sin, ca.cos, ca.sqrt, ca.fabs
        self.where = ca.if_else

    def sinc(self, u):
        """sin(u)/u, by its series in u² below |u| < CASADI_SERIES_BELOW."""
        return _sinc_branch(self, u, self.ca.fabs(u) < CASADI_SERIES_BELOW,
                            _poly(_SINC_SERIES, u * u))

    def half_angle(self, s):
        """(sinc(h), cos h) of h = √s, by their series in s below h < CASADI_SERIES_BELOW (the
        guarded square root never sees 0, whose derivative is infinite)."""
        ca = self.ca
        small = s < CASADI_SERIES_BELOW ** 2
        h = ca.sqrt(ca.if_else(small, 1.0, s))
        return (ca.if_else(small, _poly(_SINC_SERIES, s), ca.sin(h) / h),
                ca.if_else(small, _poly(_COS_SERIES, s), ca.cos(h)))


#: Backend for numpy arrays.
NUMPY = _Numpy()
#: Backend for Python floats.
MATH = _Math()


@functools.lru_cache(maxsize=1)
def casadi_backend() -> _Casadi:
    """The backend for casadi SX/MX expressions (imports casadi)."""
    import casadi

    return _Casadi(casadi)


def backend_for(x):
    """The backend that evaluates values like ``x``: casadi symbols, numpy arrays or floats."""
    if type(x).__module__.startswith('casadi'):
        return casadi_backend()
    return NUMPY if isinstance(x, np.ndarray) else MATH


def sinc(u, xp=NUMPY):
    """Unnormalised sinc, ``sin(u)/u`` with the value 1 at ``u = 0``.

    :param u: angle(s), rad.
    :param xp: backend.
    :return: dimensionless, like ``u``.
    """
    return xp.sinc(u)


def planar_arc(phi0, theta, length, xp=NUMPY):
    """Displacement along a planar arc: the chord ``L·sinc(θ/2)`` at the mid angle ``φ₀ + θ/2``.

    The end tangent is ``φ₀ + θ``. Arguments broadcast (numpy) or are floats / casadi expressions.

    :param phi0: start tangent angle, rad.
    :param theta: bend angle θ = κL, rad (positive turns the tangent toward increasing angle).
    :param length: arc length L, m.
    :param xp: backend.
    :return: ``(dx, dy)``, m.
    """
    h = 0.5 * theta
    c = length * xp.sinc(h)
    mid = phi0 + h
    return c * xp.cos(mid), c * xp.sin(mid)


def bend_arc(ux, uy, length, xp=NUMPY):
    """End point of an arc bent by the bend vector ``(ux, uy)``, in the arc's base frame.

    The base tangent is +z; the arc bends by θ = |u| toward the direction of u in the x–y
    plane. Its end is the chord ``c = L·sinc(h)`` at the half angle ``h = θ/2`` from +z, written
    ``(c·sinc(h)·u/2, c·cos h)`` (as ``sin(h)·u/θ = sinc(h)·u/2``), smooth in ``(ux, uy)``.

    :param ux: bend angle toward +x, rad. :param uy: toward +y, rad.
    :param length: arc length L, m.
    :param xp: backend.
    :return: ``(x, y, z)``, m.
    """
    sh, ch = xp.half_angle(0.25 * (ux * ux + uy * uy))
    c = length * sh
    side = 0.5 * c * sh
    return side * ux, side * uy, c * ch


def bend_rotation(ux, uy, xp=NUMPY):
    """Rotation of the end frame of an arc bent by ``(ux, uy)``: about (−uy, ux, 0) by |u|.

    Rodrigues' ``R = I + f₁[w]× + f₂[w]×²`` with ``w = (−uy, ux, 0)``, ``f₁ = sin θ/θ = sinc(h)·cos h``
    and ``f₂ = (1 − cos θ)/θ² = sinc(h)²/2`` from the half-angle pair of :func:`bend_arc`.

    :return: 3 rows of 3 entries (lists), dimensionless.
    """
    s = ux * ux + uy * uy
    sh, ch = xp.half_angle(0.25 * s)
    f1 = sh * ch
    f2 = 0.5 * sh * sh
    return [[1 - f2 * ux * ux, -f2 * ux * uy, f1 * ux],
            [-f2 * ux * uy, 1 - f2 * uy * uy, f1 * uy],
            [-f1 * ux, -f1 * uy, 1 - f2 * s]]


def arc_moments(b, xp=NUMPY):
    """``Gₙ(b) = ∫₀¹ tⁿ e^{ibt} dt`` for n = 0, 1, 2: the planar arc's chord and its moments.

    ``L e^{iφ₀} G₀(κL)`` is the chord of :func:`planar_arc` as a complex number
    (``G₀ = e^{ib/2} sinc(b/2)``); its derivatives with respect to κ are
    ``dG₀/db = i G₁`` and ``d²G₀/db² = −G₂``. G₁ and G₂ follow by parts,
    ``Gₙ = (e^{ib} − n Gₙ₋₁)/(ib)``, and below ``|b| <`` :data:`MOMENT_SERIES_BELOW`, where that
    recurrence cancels, from their series ``Σₖ (ib)ᵏ / (k! (n + k + 1))``.

    :param b: bend angle(s) κL, rad (numpy or math backend).
    :param xp: backend.
    :return: ``(G0, G1, G2)`` complex, like ``b``.
    """
    h = 0.5 * b
    eh = xp.cis(h)
    g0 = eh * xp.sinc(h)
    e = eh * eh                         # e^{ib}
    ib = 1j * b
    small = xp.abs(b) < MOMENT_SERIES_BELOW
    safe = xp.where(small, 1j, ib)
    g1 = (e - g0) / safe
    g2 = (e - 2.0 * g1) / safe
    if xp.any(small):
        s1 = s2 = 0.0
        term = 1.0 + 0.0 * ib
        for k in range(_MOMENT_SERIES_TERMS):
            s1 = s1 + term / (k + 2)
            s2 = s2 + term / (k + 3)
            term = term * ib / (k + 1)
        g1 = xp.where(small, s1, g1)
        g2 = xp.where(small, s2, g2)
    return g0, g1, g2
