"""The reduced IK problem of :func:`softarm.ik.inverse_kin` and its linear constraints.

With the base curvature fixed (constraint (b)), the unknowns are the active curvatures
``z = κ[1:]``; every inequality constraint ((c) tangent angles, (d) curvature box) is linear in
z, only the tip position is not. Also here: the curvature limits of an arm in the planar model,
the default approach-angle bounds, and feasible coarse-grid starts nearest a goal. Planar
coordinates, metres and radians as in :mod:`softarm.ik`.
"""
from __future__ import annotations

import cmath
import functools
import math

import numpy as np
from numpy.typing import ArrayLike

from softarm.ik.model import tip_derivatives
from softarm.kinematics import THETA0_HANGING, planar_endpoints_batch

__all__ = ['default_theta_bounds', 'planar_bounds_from_spec', 'as_bounds', 'ReducedProblem',
           'feasible_grid', 'grid_seeds']


def default_theta_bounds(theta0: float = THETA0_HANGING) -> tuple[float, float]:
    """Approach-angle bounds θ₀ ± π/2: the tangent never points above the horizontal, rad."""
    return (theta0 - 0.5 * math.pi, theta0 + 0.5 * math.pi)


def planar_bounds_from_spec(spec, planar_lengths: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Curvature limits of an :class:`~softarm.arm.ArmSpec` in the planar representation.

    The spec's limits hold for the actuated arc L; a planar PCC model over the whole segment
    (``planar_lengths``, e.g. the estimator's measured lengths or ``spec.total_lengths``) with
    the same bend angle has κ scaled by L / L_planar.

    :param spec: the arm.
    :param planar_lengths: (N,) arc lengths of the planar model, m; default ``spec.total_lengths``.
    :return: ``(kappa_min (N,), kappa_max (N,))``, 1/m.
    """
    Lp = np.asarray(spec.total_lengths if planar_lengths is None else planar_lengths, dtype=float)
    scale = np.asarray(spec.lengths, dtype=float) / Lp
    return np.asarray(spec.kappa_min) * scale, np.asarray(spec.kappa_max) * scale


def as_bounds(kappa_bounds, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(lo (n,), hi (n,))`` from ``(kappa_min, kappa_max)`` (each scalar or (n,)), or ±inf for None, 1/m."""
    if kappa_bounds is None:
        return np.full(n, -np.inf), np.full(n, np.inf)
    lo, hi = kappa_bounds
    lo = np.broadcast_to(np.asarray(lo, dtype=float), (n,)).copy()
    hi = np.broadcast_to(np.asarray(hi, dtype=float), (n,)).copy()
    return lo, hi


class ReducedProblem:
    """The problem in the free curvatures z = κ[1:] (n = N − 1).

    :param target: (2,) planar goal, m. :param k1: base curvature, 1/m (held).
    :param L: (N,) arc lengths, m. :param w: (N,) strain weights. :param lo: (N,) and
    :param hi: (N,) curvature bounds, 1/m. :param theta_bounds: tangent-angle bounds, rad.
    :param theta0: base tangent, rad. :param all_tangents: bound every segment's end tangent
        (else only the tip's).

    ``G z ≤ h`` are the linear constraints; ``angle_rows`` lists ``(a, lo, hi)`` with
    ``lo ≤ a·z ≤ hi`` for each bounded prefix angle.
    """

    def __init__(self, target, k1, L, w, lo, hi, theta_bounds, theta0, all_tangents):
        self.target = np.asarray(target, dtype=float)
        self.k1 = float(k1)
        self.L = L
        self.Ll = [float(v) for v in L]
        self.w = w[1:]
        self.theta0 = theta0
        n = L.shape[0] - 1
        self.n = n
        self.lo = lo[1:]
        self.hi = hi[1:]
        rows, rhs = [], []
        eye = np.eye(n)
        for i in range(n):
            if np.isfinite(self.hi[i]):
                rows.append(eye[i]); rhs.append(self.hi[i])
            if np.isfinite(self.lo[i]):
                rows.append(-eye[i]); rhs.append(-self.lo[i])
        tmin, tmax = theta_bounds
        base = theta0 + self.k1 * L[0]
        self.angle_rows = []
        prefixes = range(1, n + 1) if all_tangents else [n]
        for m in prefixes:
            a = np.zeros(n)
            a[:m] = L[1:m + 1]
            self.angle_rows.append((a, tmin - base, tmax - base))
            if np.isfinite(tmax):
                rows.append(a); rhs.append(tmax - base)
            if np.isfinite(tmin):
                rows.append(-a); rhs.append(base - tmin)
        self.G = np.array(rows).reshape(-1, n)
        self.h = np.array(rhs, dtype=float)

    def full(self, z):
        """(N,) κ with the base curvature first."""
        return np.concatenate(([self.k1], z))

    def eval(self, z, hessian=True):
        """``(tip (2,), theta_tip, J (2, n), H (2, n, n) or None)`` in the free curvatures."""
        kl = [self.k1] + [float(v) for v in z]
        tip, th, J, H = tip_derivatives(kl, self.Ll, self.theta0, hessian)
        return tip, th, J[:, 1:], (H[:, 1:, 1:] if H is not None else None)

    def feasible_start(self, z0):
        """A point of the linear polytope near ``z0`` (greedy along the chain), or None."""
        z = np.clip(np.where(np.isfinite(z0), z0, 0.0), self.lo, self.hi)
        L = self.L[1:]
        for _ in range(3):
            viol = self.G @ z - self.h if self.G.size else np.zeros(0)
            if not np.any(viol > 1e-12):
                return z
            # Walk the chain: each prefix angle into its interval with the next segment.
            s = 0.0
            for m in range(self.n):
                lo_m, hi_m = self.lo[m], self.hi[m]
                for a, amin, amax in self.angle_rows:
                    if np.count_nonzero(a) == m + 1:
                        lo_m = max(lo_m, (amin - s) / L[m])
                        hi_m = min(hi_m, (amax - s) / L[m])
                if lo_m <= hi_m:
                    z[m] = min(max(z[m], lo_m), hi_m)
                s += L[m] * z[m]
            # Tip-only angle: shift every free segment together (monotone in the shift).
            for a, amin, amax in self.angle_rows:
                val = a @ z
                if val > amax + 1e-12 or val < amin - 1e-12:
                    goal = min(max(val, amin), amax)
                    tl, th_ = -1e3, 1e3
                    for _b in range(80):
                        t = 0.5 * (tl + th_)
                        if a @ np.clip(z + t, self.lo, self.hi) < goal:
                            tl = t
                        else:
                            th_ = t
                    z = np.clip(z + 0.5 * (tl + th_), self.lo, self.hi)
        viol = self.G @ z - self.h if self.G.size else np.zeros(0)
        return z if not np.any(viol > 1e-9) else None


def feasible_grid(n_free: int, lo, hi, per_axis: int) -> np.ndarray:
    """(per_axis**n_free, n_free) regular grid of the box [lo, hi], 1/m."""
    axes = [np.linspace(lo[i], hi[i], per_axis) for i in range(n_free)]
    mesh = np.meshgrid(*axes, indexing='ij')
    return np.stack([m.reshape(-1) for m in mesh], axis=-1)


@functools.lru_cache(maxsize=16)
def _seed_grid(L: tuple, lo: tuple, hi: tuple, theta0: float, per: int):
    """A coarse grid of the active curvatures with their tips relative to the base segment.

    :return: ``(z (M, n), rest (M,) complex tip of segments 1.. from the origin at θ₀,
        prefix (M, n) cumulative bend angles of the active segments)``.
    """
    Lr = np.asarray(L[1:])
    z = feasible_grid(len(Lr), np.asarray(lo), np.asarray(hi), per)
    pts = planar_endpoints_batch(z, Lr, theta0)[:, -1, :]
    rest = pts[:, 0] + 1j * pts[:, 1]
    prefix = np.cumsum(z * Lr, axis=1)
    for arr in (z, rest, prefix):
        arr.setflags(write=False)
    return z, rest, prefix


def grid_seeds(prob: ReducedProblem, count: int = 4) -> list[np.ndarray]:
    """Feasible configurations of a coarse grid whose tips are nearest to the goal.

    The grid's tips are cached relative to the base segment, so that for any base curvature
    the tips are one rotation and one translation: P = E₁(κ₁) + e^{iκ₁L₁} P_rest.
    """
    n = prob.n
    lo = np.where(np.isfinite(prob.lo), prob.lo, -30.0)
    hi = np.where(np.isfinite(prob.hi), prob.hi, 30.0)
    per = max(3, int(round(400 ** (1.0 / n))))
    z, rest, prefix = _seed_grid(tuple(prob.Ll), tuple(lo.tolist()), tuple(hi.tolist()),
                                 prob.theta0, per)
    ok = np.ones(z.shape[0], dtype=bool)
    for a, amin, amax in prob.angle_rows:
        m = int(np.count_nonzero(a)) - 1
        ok &= (prefix[:, m] >= amin - 1e-12) & (prefix[:, m] <= amax + 1e-12)
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return []
    phi1 = prob.k1 * prob.Ll[0]
    e1 = complex(*planar_endpoints_batch([prob.k1], [prob.Ll[0]], prob.theta0)[0])
    tips = e1 + cmath.exp(1j * phi1) * rest[idx]
    dist = np.abs(tips - complex(prob.target[0], prob.target[1]))
    order = idx[np.argsort(dist)[:count]]
    return [z[i].copy() for i in order]


