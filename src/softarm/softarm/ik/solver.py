"""Algorithm 5's ``inverseKin``: :func:`inverse_kin` chooses the solver and verifies its answer.

The compiled casadi ``sqpmethod`` (:mod:`softarm.ik.casadi_backend`) from the warm start first,
the fastest; it misses some targets from a neutral start, so when its verified answer fails, the
active-set SQP of :mod:`softarm.ik.sqp` with its phases and coarse-grid restarts
(:func:`softarm.ik.problem.grid_seeds`), which solved every benchmark target
(``bench/bench_ik.py``). Planar coordinates, metres and
radians as in :mod:`softarm.ik`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from softarm.ik.casadi_backend import try_casadi
from softarm.ik.problem import ReducedProblem, as_bounds, default_theta_bounds, grid_seeds
from softarm.ik.sqp import solve, sqp
from softarm.kinematics import THETA0_HANGING, planar_endpoints_batch

__all__ = ['IKResult', 'inverse_kin']


@dataclass(frozen=True)
class IKResult:
    """Outcome of :func:`inverse_kin`.

    :ivar kappa: (N,) curvatures, 1/m; ``kappa[0]`` is the measured base curvature. When
        ``success`` is false, the configuration whose tip is nearest to the goal.
    :ivar success: the goal is met within ``tol`` under every constraint.
    :ivar residual: distance between the tip of ``kappa`` and the goal, m.
    :ivar message: why it ended.
    :ivar tip: (2,) planar tip of ``kappa``, m.
    :ivar theta_tip: tip tangent angle, rad.
    :ivar iterations: SQP iterations used (all phases).
    :ivar objective: ½ Σ Rᵢ κᵢ² at ``kappa``.
    """

    kappa: np.ndarray
    success: bool
    residual: float
    message: str
    tip: np.ndarray = field(default_factory=lambda: np.zeros(2))
    theta_tip: float = float('nan')
    iterations: int = 0
    objective: float = float('nan')



def inverse_kin(x: float, y: float, kappa_meas_1: float, lengths: ArrayLike,
                weights: ArrayLike | None = None,
                theta_bounds: tuple[float, float] | None = None,
                kappa_bounds: tuple[ArrayLike, ArrayLike] | None = None,
                theta0: float = THETA0_HANGING, *,
                kappa_init: ArrayLike | None = None,
                all_tangents: bool = True,
                tol: float = 1e-9,
                max_iter: int = 60,
                method: str = 'auto') -> IKResult:
    """Algorithm 5's ``inverseKin``: the minimal-strain configuration with its tip at (x, y).

    The printed objective Σ Rᵢκᵢ is linear in *signed* curvature and so unbounded below (any
    segment could bend ever more negatively, limited only by the bounds, and the optimum would
    sit on a vertex of the box rather than be "minimal strain"). The paper's stated intent —
    a weighted *minimal-strain* solution — is the weighted squared strain ½ Σ Rᵢκᵢ², which is
    smooth, convex in κ and zero for the straight arm; it is what is minimised here.

    Condition (c) — no segment's centre of mass above the previous connector — is enforced as
    linear bounds on the tangent angle: by default (``all_tangents``) on the end tangent of
    every active segment, which keeps the tangent within [θ_min, θ_max] along the whole arm; with
    the default bounds θ₀ ± π/2 every point of a segment then lies at or below its start, hence
    its centre of mass too (:func:`segment_com_heights` ≤ 0). ``all_tangents=False`` bounds
    only the end-effector approach angle, as printed.

    :param x: goal, planar x (= x_sag), m.
    :param y: goal, planar y (= −z_sag), m.
    :param kappa_meas_1: measured curvature of the passive base segment, 1/m (held fixed).
    :param lengths: (N,) arc lengths of the planar model (measured), m; N ≥ 2.
    :param weights: (N,) strain weights Rᵢ ≥ 0 (> 0 for active segments); default ``lengths``
        (strain energy of a uniform segment ∝ κ²L).
    :param theta_bounds: ``(theta_min, theta_max)`` tangent-angle bounds, rad; default
        :func:`default_theta_bounds`.
    :param kappa_bounds: ``(kappa_min, kappa_max)``, each (N,) or scalar, 1/m; entry 0 (the
        passive base) is ignored. Default unbounded.
    :param theta0: base tangent angle, rad.
    :param kappa_init: (N,) warm start, e.g. the measured state; default all zero (straight).
    :param all_tangents: bound every segment's end tangent (default) or only the tip's.
    :param tol: position tolerance of success, m.
    :param max_iter: SQP iterations per phase.
    :param method: ``'auto'`` (default): the compiled casadi ``sqpmethod`` (exact Hessian, qrqp)
        from the warm start, its answer verified here, and on failure the dedicated active-set
        SQP of :mod:`softarm.ik.sqp` (low-strain approach, goal SQP, nearest-point phase,
        coarse-grid restarts), which is slower but solved every benchmark target; ``'casadi'``
        or ``'sqp'`` alone. Chosen by ``bench/bench_ik.py``.
    :return: an :class:`IKResult`; never raises for an unreachable or infeasible goal
        (``success`` false, ``kappa`` the configuration with the nearest reachable tip).
    :raises ValueError: for malformed input (shapes, non-finite goal, N < 2).
    """
    L = np.asarray(lengths, dtype=float).reshape(-1)
    N = L.shape[0]
    if N < 2:
        raise ValueError(f'inverse_kin needs at least 2 segments (1 passive + 1 active), got {N}')
    if np.any(L <= 0) or not np.all(np.isfinite(L)):
        raise ValueError(f'lengths must be finite and > 0, got {L.tolist()}')
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(kappa_meas_1)):
        raise ValueError(f'goal and base curvature must be finite, got {(x, y, kappa_meas_1)}')
    w = L.copy() if weights is None else np.broadcast_to(np.asarray(weights, dtype=float), (N,)).copy()
    if np.any(w[1:] <= 0):
        raise ValueError(f'weights of the active segments must be > 0, got {w.tolist()}')
    tb = default_theta_bounds(theta0) if theta_bounds is None else (float(theta_bounds[0]),
                                                                  float(theta_bounds[1]))
    lo, hi = as_bounds(kappa_bounds, N)
    prob = ReducedProblem((x, y), kappa_meas_1, L, w, lo, hi, tb, theta0, all_tangents)
    z0 = np.zeros(N - 1) if kappa_init is None else np.asarray(kappa_init, dtype=float).reshape(-1)[1:]
    if z0.shape[0] != N - 1:
        raise ValueError(f'kappa_init must have {N} entries')
    z = prob.feasible_start(z0.copy())
    if z is None:
        kap = prob.full(np.clip(np.zeros(N - 1), prob.lo, prob.hi))
        tip = planar_endpoints_batch(kap, L, theta0)[-1]
        return IKResult(kap, False, float(np.linalg.norm(tip - prob.target)),
                        'infeasible: no configuration satisfies the angle and curvature bounds '
                        f'with the base at kappa={kappa_meas_1:.4g} 1/m', tip, float('nan'), 0,
                        float('nan'))
    ok, total, z1, phase = False, 0, z, ''
    if method not in ('auto', 'casadi', 'sqp'):
        raise ValueError(f"method must be 'auto', 'casadi' or 'sqp', got {method!r}")
    if math.hypot(x, y) > float(L.sum()) + tol:
        # Farther than the straight arm reaches (every tip lies within ΣL of the base): no
        # solve, only the nearest reachable tip, from the straight start and the nearest seed.
        best, best_res = None, math.inf
        for zs in [prob.feasible_start(np.zeros(N - 1))] + grid_seeds(prob, 1):
            if zs is None:
                continue
            zn, it, _ = sqp(prob, zs, 'nearest', tol, max_iter)
            total += it
            res_n = float(np.linalg.norm(prob.eval(zn, False)[0] - prob.target))
            if res_n < best_res:
                best, best_res = zn, res_n
        z1 = z if best is None else best
        method = 'none'
    if method in ('auto', 'casadi'):
        # Warm start first (the positioning loop's continuity), then the nearest grid seed.
        # Without one (or from the straight arm) a slight uniform bend: the straight arm is a
        # singular point of the tip map (every column of J parallel), where an SQP's
        # linearisation is inconsistent.
        starts = []
        if kappa_init is not None and float(np.max(np.abs(z), initial=0.0)) > 0.1:
            starts.append(z)
        else:
            zb = prob.feasible_start(z + 1.0)
            if zb is not None:
                starts.append(zb)
        for attempt in range(2):
            if attempt == 1 or not starts:
                starts = grid_seeds(prob, 1)
                if not starts:
                    break
            zc, ok = try_casadi(prob, starts[0], tol, all_tangents)
            total += 1
            if ok:
                z1, phase = zc, 'casadi sqpmethod' + (' (grid seed)' if attempt else '')
                break
    if not ok and method in ('auto', 'sqp'):
        z1, ok, it, phase = solve(prob, z, tol, max_iter)
        total += it
    if not ok and method in ('auto', 'sqp'):
        best = z1
        best_res = float(np.linalg.norm(prob.eval(z1, False)[0] - prob.target))
        for zs in grid_seeds(prob):
            zt, ok, it, phase = solve(prob, zs, tol, max_iter)
            total += it
            phase = 'seeded ' + phase
            res_t = float(np.linalg.norm(prob.eval(zt, False)[0] - prob.target))
            if ok:
                z1 = zt
                break
            if res_t < best_res:
                best, best_res = zt, res_t
        if not ok:
            z1 = best
    kap = prob.full(z1)
    tip, th, _, _ = prob.eval(z1, False)
    res = float(np.linalg.norm(tip - prob.target))
    success = bool(ok and res <= tol)
    obj = 0.5 * float(np.sum(w[1:] * kap[1:] ** 2))
    if success:
        msg = f'solved ({phase}, {total} iterations), residual {res:.2e} m'
    else:
        msg = (f'unreachable: nearest reachable tip ({tip[0]:.4f}, {tip[1]:.4f}) m is '
               f'{res * 1e3:.3f} mm from the goal')
    return IKResult(kap, success, res, msg, tip, th, total, obj)


