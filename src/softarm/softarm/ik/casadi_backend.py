"""The reduced IK problem as a casadi NLP, solved by casadi's ``sqpmethod`` (exact Hessian, qrqp).

The tip is the planar chain of :func:`softarm.arc.planar_arc` on casadi's backend (its series
branch makes casadi's exact Hessian finite through the straight arm). An answer is verified
against :class:`~softarm.ik.problem.ReducedProblem` before it is used, not trusted.
"""
from __future__ import annotations

import functools

import numpy as np

from softarm.arc import casadi_backend, planar_arc
from softarm.ik.problem import ReducedProblem

__all__ = ['sqpmethod_solver', 'try_casadi']


@functools.lru_cache(maxsize=8)
def sqpmethod_solver(n_segments: int, all_tangents: bool, max_iter: int = 20):
    """The NLP for ``n_segments`` segments, built once per process and shape (on first use).

    Parameters ``p = [x, y, κ₁, θ₀, L (N), R (N-1)]`` (m, m, 1/m, rad, m, weights); unknowns the
    active curvatures z (N-1, 1/m); constraints ``g = [tip − goal (2), prefix bend angles of the
    active segments (N-1, or 1 with ``all_tangents`` false)]``.
    """
    import casadi as ca

    xp = casadi_backend()
    N = n_segments
    n = N - 1
    z = ca.SX.sym('z', n)
    p = ca.SX.sym('p', 4 + N + n)
    theta0 = p[3]
    Ls = p[4:4 + N]
    wts = p[4 + N:]
    k = ca.vertcat(p[2], z)
    ang = theta0
    x = y = 0.0
    cum = []
    for j in range(N):
        phi = k[j] * Ls[j]
        dx, dy = planar_arc(ang, phi, Ls[j], xp)
        x, y = x + dx, y + dy
        ang = ang + phi
        if j >= 1:
            cum.append(ang - theta0 - p[2] * Ls[0])
    angles = ca.vertcat(*cum) if all_tangents else cum[-1]
    g = ca.vertcat(x - p[0], y - p[1], angles)
    f = 0.5 * ca.sum1(wts * z * z)
    opts = {'qpsol': 'qrqp', 'qpsol_options': {'print_iter': False, 'print_header': False,
                                               'error_on_fail': False},
            'print_header': False, 'print_iteration': False, 'print_status': False,
            'print_time': False, 'tol_pr': 1e-12, 'tol_du': 1e-9, 'max_iter': max_iter,
            'error_on_fail': False}
    return ca.nlpsol('softarm_ik', 'sqpmethod', {'x': z, 'p': p, 'f': f, 'g': g}, opts)


def try_casadi(prob: ReducedProblem, z0, tol: float, all_tangents: bool):
    """One sqpmethod solve from ``z0`` (n,), 1/m; its answer is verified here.

    :return: ``(z, ok)``: ok when the tip is within ``tol`` m and every linear constraint holds.
    """
    solver = sqpmethod_solver(prob.n + 1, all_tangents)
    alo = np.array([r[1] for r in prob.angle_rows])
    ahi = np.array([r[2] for r in prob.angle_rows])
    big = 1e20
    r = solver(x0=z0, p=np.concatenate([prob.target, [prob.k1, prob.theta0], prob.L, prob.w]),
               lbx=np.where(np.isfinite(prob.lo), prob.lo, -big),
               ubx=np.where(np.isfinite(prob.hi), prob.hi, big),
               lbg=np.concatenate([[0.0, 0.0], np.where(np.isfinite(alo), alo, -big)]),
               ubg=np.concatenate([[0.0, 0.0], np.where(np.isfinite(ahi), ahi, big)]))
    z = np.asarray(r['x'], dtype=float).reshape(-1)
    if not np.all(np.isfinite(z)):
        return z0, False
    z = np.clip(z, prob.lo, prob.hi)
    if prob.G.shape[0] and np.any(prob.G @ z > prob.h + 1e-10):
        return z, False
    res = float(np.linalg.norm(prob.eval(z, False)[0] - prob.target))
    return z, res <= tol
