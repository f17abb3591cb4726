"""The IK's forward model: the planar tip and its exact first and second derivatives in κ.

The arm is Algorithm 4's planar chain of arcs, as in :mod:`softarm.kinematics`: each segment's
chord and the moments its derivatives in κ need are :func:`softarm.arc.arc_moments` (the chord of
:func:`softarm.arc.planar_arc` as a complex number). Planar coordinates, metres and radians as
in :mod:`softarm.ik`.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from softarm.arc import MATH, NUMPY, arc_moments
from softarm.kinematics import THETA0_HANGING

__all__ = ['tip_derivatives', 'planar_tip_derivatives', 'segment_com_heights']


def tip_derivatives(k: list[float], L: list[float], theta0: float, hessian: bool):
    """:func:`planar_tip_derivatives` on lists of floats (the solver's inner loop).

    :param k: N curvatures, 1/m. :param L: N arc lengths, m. :param theta0: base tangent, rad.
    :param hessian: also return the second derivatives.
    :return: ``(tip (2,) m, theta_tip rad, J (2, N) m², H (2, N, N) m³ or None)``.
    """
    n = len(k)
    ends, m1s, g2s = [], [], []
    pos = 0j
    ang = theta0
    for j in range(n):
        Lj = L[j]
        phi = k[j] * Lj
        g0, g1, g2 = arc_moments(phi, MATH)
        rot = MATH.cis(ang)
        pos += Lj * rot * g0                 # the chord of planar_arc, as a complex number
        ends.append(pos)
        m1s.append(Lj * Lj * rot * g1)
        g2s.append(rot * g2)
        ang += phi
    tip = pos
    d = [1j * (m1s[j] + L[j] * (tip - ends[j])) for j in range(n)]
    J = np.array([[v.real for v in d], [v.imag for v in d]])
    H = None
    if hessian:
        Hc = np.empty((n, n), dtype=complex)
        for j in range(n):
            Hc[j, j] = -(L[j] ** 3 * g2s[j] + L[j] * L[j] * (tip - ends[j]))
            for m in range(j + 1, n):
                Hc[j, m] = Hc[m, j] = 1j * L[j] * d[m]
        H = np.stack([Hc.real, Hc.imag])
    return np.array([tip.real, tip.imag]), ang, J, H


def planar_tip_derivatives(kappa: ArrayLike, lengths: ArrayLike, theta0: float = THETA0_HANGING,
                           hessian: bool = True):
    """Tip position, tip angle and the exact first and second derivatives of the tip.

    With P = x + iy = ∫₀^{ΣL} e^{iθ(s)} ds and ∂θ(s)/∂κⱼ = clip(s − sⱼ, 0, Lⱼ):
    ∂P/∂κⱼ = i (Lⱼ² e^{iΘⱼ} G₁(φⱼ) + Lⱼ (P − Eⱼ)) and ∂²P/∂κⱼ∂κₖ = −∫ e^{iθ} wⱼ wₖ ds, where Θⱼ
    is segment j's start angle, φⱼ = κⱼLⱼ, Eⱼ its end point and Gₙ the arc moments.

    :param kappa: (N,) curvatures, 1/m.
    :param lengths: (N,) arc lengths, m.
    :param theta0: base tangent angle, rad.
    :param hessian: also return the second derivatives.
    :return: ``(tip (2,) m, theta_tip rad, J (2, N) m², H (2, N, N) m³ or None)``.
    """
    k = np.asarray(kappa, dtype=float).reshape(-1)
    L = np.broadcast_to(np.asarray(lengths, dtype=float), k.shape)
    return tip_derivatives(k.tolist(), L.tolist(), float(theta0), hessian)


def segment_com_heights(kappa: ArrayLike, lengths: ArrayLike,
                        theta0: float = THETA0_HANGING) -> np.ndarray:
    """Height of each segment's centre of mass above its start connector (planar y, m).

    Condition (c) of Section 6.3.1 asks that no segment's centre of mass is above connector
    n − 1, i.e. every entry ≤ 0. Uniform mass along the arc is assumed.

    :param kappa: (..., N) curvatures, 1/m.
    :param lengths: (N,) arc lengths, m.
    :return: (..., N) y_com − y_start, m.
    """
    k = np.asarray(kappa, dtype=float)
    L = np.broadcast_to(np.asarray(lengths, dtype=float), k.shape)
    phi = k * L
    start = theta0 + np.cumsum(phi, axis=-1) - phi
    g0, g1, _ = arc_moments(phi, NUMPY)
    # centroid − start = (1/L) ∫₀^L ∫₀^u e^{i(a+κv)} dv du = L e^{ia} (G0 − G1)
    c = L * NUMPY.cis(start) * (g0 - g1)
    return c.imag
