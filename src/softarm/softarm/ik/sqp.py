"""The IK's own solver: a primal active-set SQP with exact Hessians on the reduced problem.

Iterates stay inside the linear polytope ``G z ≤ h`` (constraints (c), (d)); the tip equality
(a) is linearised with the analytic Jacobian and Hessian of :mod:`softarm.ik.model`. Two modes:
``'goal'`` (minimal strain with the tip at the goal, ℓ1 merit, second-order correction) and
``'nearest'`` (the nearest reachable tip, optionally with a small strain term). :func:`solve`
chains them from one start: a low-strain approach, the goal SQP, a nearest-point phase and the
goal SQP again.
"""
from __future__ import annotations

import numpy as np

from softarm.ik.problem import ReducedProblem

__all__ = ['MAX_STEP', 'sqp', 'solve']

#: Largest SQP step in any curvature, 1/m.
MAX_STEP = 50.0


def _null_space(A: np.ndarray, n: int, rtol: float = 1e-12):
    if A.shape[0] == 0:
        return np.eye(n), 0
    _, s, vt = np.linalg.svd(A)
    r = int(np.sum(s > rtol * max(s[0], 1e-300))) if s.size else 0
    return vt[r:].T, r


def _eqp(H, g, A, c, Gw, n):
    """Step of the equality-constrained QP min ½dᵀHd + gᵀd, A d = −c (least squares), Gw d = 0.

    :return: ``(d, lin_residual)``: the step and ‖A d + c‖.
    """
    Y, _ = _null_space(Gw, n)
    if Y.shape[1] == 0:
        return np.zeros(n), (float(np.linalg.norm(c)) if c.size else 0.0)
    Hr = Y.T @ H @ Y
    gr = Y.T @ g
    if A.shape[0]:
        AY = A @ Y
        u_, s, vt = np.linalg.svd(AY, full_matrices=True)
        r = int(np.sum(s > 1e-10 * max(s[0], 1e-300))) if s.size else 0
        un = -(vt[:r].T @ ((u_[:, :r].T @ c) / s[:r]))
        N = vt[r:].T
    else:
        un = np.zeros(Y.shape[1])
        N = np.eye(Y.shape[1])
    u = un
    if N.shape[1]:
        Hn = N.T @ Hr @ N
        rhs = -(N.T @ (gr + Hr @ un))
        # Inertia control: shift the reduced Hessian until it is positive definite.
        shift = 0.0
        scale = max(1e-12, float(np.max(np.abs(Hn))))
        v = np.zeros(Hn.shape[0])
        if np.all(np.isfinite(Hn)) and np.all(np.isfinite(rhs)):
            for _ in range(60):
                try:
                    cf = np.linalg.cholesky(Hn + shift * np.eye(Hn.shape[0]))
                except np.linalg.LinAlgError:
                    shift = max(4.0 * shift, 1e-8 * scale)
                    continue
                v = np.linalg.solve(cf.T, np.linalg.solve(cf, rhs))
                break
        u = un + N @ v
    d = Y @ u
    lin = float(np.linalg.norm(A @ d + c)) if A.shape[0] else 0.0
    return d, lin


def _multipliers(grad_l, A, Gw):
    """Least-squares λ, μ with ∇ + Aᵀλ + Gwᵀμ = 0."""
    M = np.vstack([A, Gw]) if Gw.shape[0] else A
    if M.shape[0] == 0:
        return np.zeros(0), np.zeros(0)
    lam = np.linalg.lstsq(M.T, -grad_l, rcond=None)[0]
    return lam[:A.shape[0]], lam[A.shape[0]:]


def sqp(prob: ReducedProblem, z, mode: str, tol: float, max_iter: int, rho: float = 0.0):
    """Primal active-set SQP with exact Hessians; iterates stay inside the linear polytope.

    ``mode == 'goal'``: min ½ Σ w z² s.t. tip = target (ℓ1 merit, second-order correction).
    ``mode == 'nearest'``: min ½‖tip − target‖² + ½ ρ Σ w z² (ρ = 0: the nearest reachable
    tip; ρ > 0: a near-feasible, low-strain start for the goal phase).

    :return: ``(z, iterations, converged)``.
    """
    n = prob.n
    G, h = prob.G, prob.h
    w = prob.w
    W = np.diag(w)
    work: list[int] = [i for i in range(G.shape[0]) if G[i] @ z >= h[i] - 1e-10]
    goal = mode == 'goal'
    empty = np.zeros((0, n))
    it = 0

    def parts(zz, hess=True):
        tip, _, J, Hp = prob.eval(zz, hess)
        c = tip - prob.target
        if goal:
            f = 0.5 * float(np.sum(w * zz * zz))
            gfun = w * zz
        else:
            f = 0.5 * float(c @ c) + 0.5 * rho * float(np.sum(w * zz * zz))
            gfun = J.T @ c + rho * w * zz
        return f, gfun, c, J, Hp

    def inside(zz):
        return not G.shape[0] or bool(np.all(G @ zz <= h + 1e-12))

    f, g, c, J, Hp = parts(z)
    lam = _multipliers(g, J, empty)[0] if goal else np.zeros(2)
    for it in range(1, max_iter + 1):
        Gw = G[work] if work else empty
        if goal:
            H = W + lam[0] * Hp[0] + lam[1] * Hp[1]
            A, cc = J, c
        else:
            H = J.T @ J + c[0] * Hp[0] + c[1] * Hp[1] + rho * W
            A, cc = empty, np.zeros(0)
        with np.errstate(all='ignore'):
            d, lin = _eqp(H, g, A, cc, Gw, n)
        if not np.all(np.isfinite(d)):
            return z, it, False
        dn = float(np.max(np.abs(d))) if n else 0.0
        if dn > MAX_STEP:   # a near-singular linearisation: keep the step meaningful
            d *= MAX_STEP / dn
            dn = MAX_STEP
        cn = float(np.linalg.norm(c))
        lam_new, mu = _multipliers(g + H @ d, A, Gw)
        small_step = dn <= 1e-11 * (1.0 + float(np.max(np.abs(z))))
        if small_step or (goal and cn <= tol and dn <= 1e-8):
            if goal and cn > tol:
                # Stuck off the goal: drop a constraint that holds the residual, else give up.
                _, mu_r = _multipliers(J.T @ c, empty, Gw)
                if mu_r.size and float(np.min(mu_r)) < -1e-14:
                    work.pop(int(np.argmin(mu_r)))
                    continue
                return z, it, False
            if mu.size and float(np.min(mu)) < -1e-9 * (1.0 + float(np.max(np.abs(g)))):
                work.pop(int(np.argmin(mu)))
                continue
            return z, it, True
        if goal:
            # multipliers of a near-singular J can be meaningless: keep them and ν finite
            lam = lam_new if np.all(np.isfinite(lam_new)) else np.zeros_like(lam_new)
            lam = np.clip(lam, -1e8, 1e8)
            nu = 1.5 * float(np.max(np.abs(lam))) + 1e-6
        # Ratio test against the inactive linear constraints.
        alpha, block = 1.0, -1
        if G.shape[0]:
            Gd = G @ d
            slack = h - G @ z
            for i in range(G.shape[0]):
                if Gd[i] > 1e-15 and i not in work:
                    a_i = max(0.0, slack[i] / Gd[i])
                    if a_i < alpha:
                        alpha, block = a_i, i
        if goal:
            phi0 = f + nu * float(np.sum(np.abs(c)))
            dphi = float(g @ d) - nu * (float(np.sum(np.abs(c))) - float(np.sum(np.abs(J @ d + c))))
        else:
            phi0, dphi = f, float(g @ d)
        a = alpha
        accepted = False
        for ls in range(30):
            zn = z + a * d
            fn, gn, cv, Jn, Hpn = parts(zn)
            phin = fn + (nu * float(np.sum(np.abs(cv))) if goal else 0.0)
            if phin <= phi0 + 1e-4 * a * min(dphi, 0.0) + 1e-14 * abs(phi0):
                accepted = True
                break
            if goal and ls == 0:
                # Second-order correction (Maratos): restore the constraint from the trial point.
                dc, _ = _eqp(np.eye(n) * 1e-12, np.zeros(n), Jn, cv, Gw, n)
                zs = zn + dc
                if inside(zs):
                    fs, gs, cs, Js, Hps = parts(zs)
                    if fs + nu * float(np.sum(np.abs(cs))) <= phi0 + 1e-4 * a * min(dphi, 0.0):
                        zn, fn, gn, cv, Jn, Hpn = zs, fs, gs, cs, Js, Hps
                        accepted = True
                        break
            a *= 0.5
        if not accepted:
            return z, it, not goal
        z, f, g, c, J, Hp = zn, fn, gn, cv, Jn, Hpn
        if block >= 0 and a == alpha:
            work.append(block)
    return z, it, False




def solve(prob: ReducedProblem, z0, tol: float, max_iter: int):
    """Phases from one start: low-strain approach, goal SQP, nearest point, goal SQP again.

    :return: ``(z, success, iterations, phase)``.
    """
    total = 0
    z = z0
    c0 = float(np.linalg.norm(prob.eval(z, False)[0] - prob.target))
    phase = 'sqp'
    if c0 > 1e-3:
        z, it, _ = sqp(prob, z, 'nearest', tol, max_iter, rho=1e-6)
        total += it
        phase = 'approach+sqp'
    z1, it, ok = sqp(prob, z, 'goal', tol, max_iter)
    total += it
    if ok:
        return z1, True, total, phase
    zn, it, _ = sqp(prob, z1, 'nearest', tol, max_iter)
    total += it
    if np.linalg.norm(prob.eval(zn, False)[0] - prob.target) <= max(tol, 1e-7):
        z2, it, ok = sqp(prob, zn, 'goal', tol, max_iter)
        total += it
        if ok:
            return z2, True, total, phase + '+nearest+sqp'
    return zn, False, total, phase


