"""Shape fitting of a PCC (soft) and a rigid-link robot to a planar path: Sections 6.2.1–6.2.2,
eqs. 29–30, Algorithm 3, Fig. 23.

A path ``P(s)``, ``s ∈ [0, S]`` [m], starts at the origin with tangent angle ``theta0`` [rad]
(planar coordinates of ARCHITECTURE.md; the default 3π/2 is the hanging arm). A robot made of
links of equal length ``L0 = link_fraction · S`` is advanced along it: at advance ``s`` the
point a distance ``s`` behind its tip is held at the path's origin with the path's tangent (the
"origin pose constraint" of Sec. 6.2.1), so the ``s`` metres in front of it lie along the path.
Counted from the origin, the links on the path have lengths ``[s − (N−1) L0, L0, …, L0]``: the
tip link is whole, the one at the origin only partly advanced (Algorithm 3, line 2).

* Soft robot (Algorithm 3, line 3): the curvatures ``κ`` (N,) of the PCC segments on the path
  minimise the distances of each segment's mid point and end point, by
  :func:`softarm.kinematics.planar_frames_batch` (Algorithm 4), to the path points at the same arc
  lengths. Squared distances are summed (least squares) where Algorithm 3 prints a sum of norms;
  both vanish together, and squares make the fit smooth. The start is eq. 30 (each segment's
  curvature = the path's curvature at its middle), then the previous step's fit.
* Rigid robot (the analogous fit): straight links joined by revolute joints. The first link is
  held along the path's tangent by the origin pose constraint; the ``N − 1`` joint angles minimise
  the same squared distances of each link's mid and end point to the path points at the same arc
  lengths.

Error: the mean distance [m] of the robot's backbone on the path (sampled uniformly in arc
length) to the path (closest point), averaged over the advance steps; the final step's value is
reported too.

Eq. 29 (curvature of a parametric path) is :func:`parametric_curvature`.
Reference: Marchese & Rus (2016), Sec. 6.2 (shared/reference/); paper_facts.yaml
``shape_fitting_fig23``: link length 25 % … 41 % of the path, claim "the PCC robot fits the
curved path better than the rigid-link robot in all cases".
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from scipy.optimize import least_squares

from softarm.kinematics import THETA0_HANGING, planar_frames_batch

__all__ = ['Path', 'make_path', 'arc_path', 's_curve_path', 'spiral_path', 'corner_path', 'default_kappa_bound', 'PATHS', 'parametric_curvature',
           'link_lengths_on_path', 'soft_points', 'rigid_points', 'fit_soft', 'fit_rigid', 'FitRun',
           'advance', 'run_all', 'LINK_FRACTIONS']

#: Link length as a fraction of the path length: Fig. 23's columns (25 % … 41 %) and one between.
LINK_FRACTIONS = (0.25, 0.33, 0.41)


def parametric_curvature(x: np.ndarray, y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Eq. 29: signed curvature of ``(x(t), y(t))``, 1/m, by central differences on the samples.

    ``κ = (x' y'' − y' x'') / (x'² + y'²)^{3/2}`` (the printed denominator's ``∂x²/∂t`` is
    ``(∂x/∂t)²``).

    :param x: (M,) m. :param y: (M,) m. :param t: (M,) parameter, increasing.
    :return: (M,) curvature, 1/m.
    """
    dx, dy = np.gradient(x, t), np.gradient(y, t)
    ddx, ddy = np.gradient(dx, t), np.gradient(dy, t)
    return (dx * ddy - dy * ddx) / (dx**2 + dy**2) ** 1.5


@dataclass(frozen=True)
class Path:
    """A planar path sampled densely by arc length.

    :ivar name: label.
    :ivar s: (M,) arc length, m, from 0 to ``length``.
    :ivar xy: (M, 2) points, m.
    :ivar heading: (M,) tangent angle, rad.
    :ivar curvature: (M,) signed curvature, 1/m.
    """

    name: str
    s: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray

    @property
    def length(self) -> float:
        return float(self.s[-1])

    @property
    def theta0(self) -> float:
        return float(self.heading[0])

    def at(self, s) -> np.ndarray:
        """Points at arc lengths ``s`` (any shape), ``s.shape + (2,)``, m (linear between samples)."""
        s = np.asarray(s, dtype=float)
        return np.stack([np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1])], axis=-1)

    def curvature_at(self, s) -> np.ndarray:
        return np.interp(np.asarray(s, dtype=float), self.s, self.curvature)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance of each point (…, 2) to the path polyline (closest point), m."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        a, b = self.xy[:-1], self.xy[1:]
        ab = b - a
        ab2 = np.einsum('ij,ij->i', ab, ab)
        ap = p[:, None, :] - a[None, :, :]
        u = np.clip(np.einsum('kij,ij->ki', ap, ab) / ab2, 0.0, 1.0)
        d = ap - u[..., None] * ab[None]
        return np.sqrt(np.min(np.einsum('kij,kij->ki', d, d), axis=1)).reshape(np.shape(points)[:-1])


def make_path(name: str, curvature: Callable[[np.ndarray], np.ndarray], length: float,
              theta0: float = THETA0_HANGING, samples: int = 2001) -> Path:
    """A path from its curvature ``κ_p(s)`` [1/m] over ``[0, length]`` m, starting at the origin along ``theta0``.

    Heading and points are integrated exactly per sample interval: each interval is a PCC arc
    at the mean of its ends' curvatures (:func:`softarm.kinematics.planar_frames_batch`), so a
    constant ``κ_p`` gives an exact arc.
    """
    s = np.linspace(0.0, length, samples)
    k = np.asarray(curvature(s), dtype=float) * np.ones_like(s)
    frames = planar_frames_batch(0.5 * (k[1:] + k[:-1]), np.diff(s), theta0)
    return Path(name=name, s=s, xy=frames[:, :2].copy(), heading=frames[:, 2].copy(), curvature=k)


def arc_path(length: float = 0.5, turn: float = math.pi, theta0: float = THETA0_HANGING) -> Path:
    """A circular arc of ``length`` m turning by ``turn`` rad (κ = turn / length)."""
    return make_path('arc', lambda s: np.full_like(s, turn / length), length, theta0)


def s_curve_path(length: float = 0.5, max_turn: float = math.pi / 2, theta0: float = THETA0_HANGING) -> Path:
    """An S-curve: ``κ(s) = A sin(2π s / S)``; the heading swings out by ``max_turn`` and back (one inflection)."""
    a = max_turn * math.pi / length
    return make_path('s_curve', lambda s: a * np.sin(2 * np.pi * s / length), length, theta0)


def spiral_path(length: float = 0.5, k_start: float = 2.0, k_end: float = 20.0,
                theta0: float = THETA0_HANGING) -> Path:
    """A spiral winding inward (Euler spiral): curvature rising linearly from ``k_start`` to ``k_end`` 1/m."""
    return make_path('spiral', lambda s: k_start + (k_end - k_start) * s / length, length, theta0)


def corner_path(length: float = 0.5, turn: float = math.pi / 2, width: float = 0.01,
                theta0: float = THETA0_HANGING) -> Path:
    """Not a smooth curve: straight, a sharp ``turn`` (Gaussian curvature bump of ``width`` m) at mid-length, straight.

    A path made for a rigid chain (a corner is a joint), to probe the paper's "in all cases".
    """
    c = 0.5 * length
    amp = turn / (width * math.sqrt(2 * math.pi))
    return make_path('corner', lambda s: amp * np.exp(-0.5 * ((s - c) / width) ** 2), length, theta0)


def _default_paths() -> dict[str, Path]:
    return {'arc': arc_path(), 's_curve': s_curve_path(), 'spiral': spiral_path(), 'corner': corner_path()}


#: The paths of the CLI and the figures (0.5 m long, the arm's length; hanging start): three
#: curved paths (an arc, an S-curve, a spiral) and a sharp corner.
PATHS = ('arc', 's_curve', 'spiral', 'corner')


def link_lengths_on_path(s: float, link_length: float) -> np.ndarray:
    """Lengths of the links on the path at advance ``s``, origin first: ``[s − (N−1) L0, L0, …, L0]``, m."""
    if s <= 0:
        return np.zeros(0)
    n = max(1, int(math.ceil(s / link_length - 1e-9)))
    lengths = np.full(n, float(link_length))
    lengths[0] = s - (n - 1) * link_length
    return lengths


def _targets(path: Path, lengths: np.ndarray) -> np.ndarray:
    """Path points at each link's mid and end arc length, (2N, 2), ordered mid₁, end₁, mid₂, …"""
    ends = np.cumsum(lengths)
    mids = ends - 0.5 * lengths
    return path.at(np.stack([mids, ends], axis=1).reshape(-1))


def soft_points(kappa: np.ndarray, lengths: np.ndarray, theta0: float, per_segment: int = 2) -> np.ndarray:
    """Points of a PCC backbone at ``per_segment`` equal steps within each segment, batched.

    :param kappa: (..., N) 1/m. :param lengths: (N,) m. :param theta0: rad.
    :param per_segment: points per segment (2 = mid and end, the fit's points).
    :return: (..., N·per_segment, 2), m (base excluded).
    """
    k = np.repeat(np.asarray(kappa, dtype=float), per_segment, axis=-1)
    L = np.repeat(np.asarray(lengths, dtype=float) / per_segment, per_segment)
    return planar_frames_batch(k, L, theta0)[..., 1:, :2]


def rigid_points(q: np.ndarray, lengths: np.ndarray, theta0: float, per_link: int = 2) -> np.ndarray:
    """Points of a rigid chain (first link along ``theta0``, joint angles ``q`` (..., N−1)), batched.

    :return: (..., N·per_link, 2), m (base excluded).
    """
    q = np.asarray(q, dtype=float)
    n = len(lengths)
    lead = q.shape[:-1]
    ang = theta0 + np.concatenate([np.zeros(lead + (1,)), np.cumsum(q, axis=-1)], axis=-1)  # (..., N)
    ang = np.repeat(ang, per_link, axis=-1)
    step = np.repeat(np.asarray(lengths, dtype=float) / per_link, per_link)
    d = np.stack([step * np.cos(ang), step * np.sin(ang)], axis=-1)
    assert d.shape[-2] == n * per_link
    return np.cumsum(d, axis=-2)


def _lsq(points_fn, x0, target, bounds=(-np.inf, np.inf)):
    """Least squares of ``points_fn(x) − target`` with a batched forward-difference Jacobian."""
    target = target.reshape(-1)
    if x0.size == 0:
        return x0

    def res(x):
        return points_fn(x).reshape(-1) - target

    def jac(x):
        h = 1e-7 * (1.0 + np.abs(x))
        if np.ndim(bounds[1]):  # step inward at an upper bound
            h = np.where(x + h > bounds[1], -h, h)
        xs = x[None, :] + np.diag(h)
        batch = points_fn(np.vstack([x[None, :], xs])).reshape(len(x) + 1, -1)
        return ((batch[1:] - batch[0]) / h[:, None]).T

    if np.linalg.norm(res(x0)) < 1e-11:  # already exact (e.g. a straight start): nothing to fit
        return x0
    with np.errstate(over='ignore', divide='ignore', invalid='ignore'):  # scipy's trust-region internals
        return least_squares(res, x0, jac=jac, bounds=bounds, method='trf', xtol=1e-12, ftol=1e-12,
                             gtol=1e-12).x


def fit_soft(path: Path, lengths: np.ndarray, kappa0: np.ndarray | None = None,
             kappa_bounds: tuple[float, float] = (-np.inf, np.inf)) -> np.ndarray:
    """Algorithm 3, line 3: curvatures (N,) [1/m] fitting each segment's mid and end point to the path."""
    lengths = np.asarray(lengths, dtype=float)
    if kappa0 is None:  # eq. 30: the path's curvature at each segment's middle
        kappa0 = path.curvature_at(np.cumsum(lengths) - 0.5 * lengths)
    kappa0 = np.clip(np.asarray(kappa0, dtype=float), *kappa_bounds)
    # Solved for the bend angles θ = κ L: a short, partly advanced segment at the origin moves the
    # whole robot downstream through its θ (well conditioned), but only by L² through its κ.
    lo = np.maximum(kappa_bounds[0] * lengths, -1e6)
    hi = np.minimum(kappa_bounds[1] * lengths, 1e6)
    theta = _lsq(lambda th: soft_points(th / lengths, lengths, path.theta0), kappa0 * lengths,
                 _targets(path, lengths), (lo, hi))
    return theta / lengths


def fit_rigid(path: Path, lengths: np.ndarray, q0: np.ndarray | None = None) -> np.ndarray:
    """The rigid chain's joint angles (N−1,) [rad] fitting each link's mid and end point to the path."""
    lengths = np.asarray(lengths, dtype=float)
    if q0 is None:  # the path's turn between consecutive link middles
        mids = np.cumsum(lengths) - 0.5 * lengths
        h = np.interp(mids, path.s, path.heading)
        q0 = np.diff(h)
    return _lsq(lambda q: rigid_points(q, lengths, path.theta0), np.asarray(q0, dtype=float),
                _targets(path, lengths))


def _best(candidates, points_fn, target):
    """The candidate with the smallest squared fit residual."""
    costs = [float(np.sum((points_fn(c) - target) ** 2)) for c in candidates]
    return candidates[int(np.argmin(costs))]


def _backbone_error(path: Path, pts: np.ndarray, weights: np.ndarray) -> float:
    return float(np.sum(path.distance(pts) * weights) / np.sum(weights))


@dataclass
class FitRun:
    """Both robots advanced along one path with one link length.

    :ivar advances: (T,) advance s per step, m.
    :ivar soft_error, rigid_error: (T,) mean backbone-to-path distance per step, m.
    :ivar soft_kappa: per step (N_t,) curvatures; :ivar rigid_q: per step (N_t − 1,) joint angles.
    :ivar lengths: per step (N_t,) link lengths on the path.
    """

    path: Path
    link_fraction: float
    advances: np.ndarray
    soft_error: np.ndarray
    rigid_error: np.ndarray
    soft_kappa: list = field(default_factory=list)
    rigid_q: list = field(default_factory=list)
    lengths: list = field(default_factory=list)

    def summary(self) -> dict:
        """The CLI row: ``path, link_fraction, soft_error, rigid_error`` (m, mean over steps) and finals."""
        return {'path': self.path.name, 'link_fraction': self.link_fraction,
                'soft_error': float(np.mean(self.soft_error)), 'rigid_error': float(np.mean(self.rigid_error)),
                'soft_error_final': float(self.soft_error[-1]), 'rigid_error_final': float(self.rigid_error[-1]),
                'soft_better': bool(np.mean(self.soft_error) < np.mean(self.rigid_error))}

    def soft_backbone(self, k: int, per_segment: int = 16) -> np.ndarray:
        """(1 + N·per_segment, 2) backbone of the soft robot at step k, m (base first)."""
        pts = soft_points(self.soft_kappa[k], self.lengths[k], self.path.theta0, per_segment)
        return np.vstack([[0.0, 0.0], pts])

    def rigid_backbone(self, k: int) -> np.ndarray:
        """(1 + N, 2) joints of the rigid robot at step k (base, joints, tip), m."""
        return np.vstack([[0.0, 0.0], rigid_points(self.rigid_q[k], self.lengths[k], self.path.theta0, 1)])


def default_kappa_bound(path: Path) -> float:
    """|κ| bound of the soft fit, 1/m: twice the path's largest curvature, at least 4π/S.

    Algorithm 3 bounds each κ; without a bound the short, partly advanced segment at the origin
    can take a huge curvature and act as a joint, which no soft segment can do.
    """
    return max(2.0 * float(np.max(np.abs(path.curvature))), 4.0 * math.pi / path.length)


def advance(path: Path, link_fraction: float, steps: int = 40, samples_per_link: int = 16,
            kappa_bound: float | None = None) -> FitRun:
    """Algorithm 3: advance both robots along ``path`` in ``steps`` equal steps to its full length.

    :param path: the path.
    :param link_fraction: link length / path length.
    :param steps: advance steps T.
    :param samples_per_link: backbone samples per link for the error (uniform in arc length).
    :param kappa_bound: |κ| limit of the soft segments, 1/m; ``None`` = :func:`default_kappa_bound`.
    :return: :class:`FitRun`.
    """
    if not 0 < link_fraction:
        raise ValueError('link_fraction must be positive')
    L0 = link_fraction * path.length
    kb = default_kappa_bound(path) if kappa_bound is None else float(kappa_bound)
    adv = path.length * np.arange(1, steps + 1) / steps
    soft_err, rigid_err, ks, qs, ls = [], [], [], [], []
    k_prev = np.zeros(0)
    q_prev = np.zeros(0)
    for s in adv:
        lengths = link_lengths_on_path(float(s), L0)
        n = len(lengths)
        # Starts: the previous step's fit (link identity counted from the tip; a link entering at the
        # origin takes eq. 30), eq. 30 itself, and straight; the best fit of the three is kept (a
        # single warm start can stay in a poor local minimum after a sharp turn of the path).
        tgt = _targets(path, lengths)
        k_eq30 = path.curvature_at(np.cumsum(lengths) - 0.5 * lengths)
        k_warm = k_eq30.copy()
        m = min(n, len(k_prev))
        if m:
            k_warm[n - m:] = k_prev[len(k_prev) - m:]
        kappa = _best([fit_soft(path, lengths, k0, (-kb, kb)) for k0 in (k_warm, k_eq30, np.zeros(n))],
                      lambda k: soft_points(k, lengths, path.theta0), tgt)
        q_head = np.diff(np.interp(np.cumsum(lengths) - 0.5 * lengths, path.s, path.heading))
        q_warm = q_head.copy()
        mq = min(n - 1, len(q_prev))
        if mq:
            q_warm[n - 1 - mq:] = q_prev[len(q_prev) - mq:]
        q = _best([fit_rigid(path, lengths, q0) for q0 in (q_warm, q_head, np.zeros(n - 1))],
                  lambda qq: rigid_points(qq, lengths, path.theta0), tgt)
        w = np.repeat(lengths / samples_per_link, samples_per_link)
        soft_err.append(_backbone_error(path, soft_points(kappa, lengths, path.theta0, samples_per_link), w))
        rigid_err.append(_backbone_error(path, rigid_points(q, lengths, path.theta0, samples_per_link), w))
        ks.append(kappa)
        qs.append(q)
        ls.append(lengths)
        k_prev, q_prev = kappa, q
    return FitRun(path=path, link_fraction=float(link_fraction), advances=adv, soft_error=np.array(soft_err),
                  rigid_error=np.array(rigid_err), soft_kappa=ks, rigid_q=qs, lengths=ls)


def run_all(fractions: Sequence[float] = LINK_FRACTIONS, steps: int = 40,
            paths: dict[str, Path] | None = None) -> list[FitRun]:
    """Every (path, link fraction) pair, paths in :data:`PATHS` order."""
    paths = paths if paths is not None else _default_paths()
    return [advance(p, f, steps) for p in paths.values() for f in fractions]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m softarm.shape_fitting [--json] [--steps T] [--fractions F ...]``."""
    ap = argparse.ArgumentParser(description='Algorithm 3 shape fitting, soft PCC vs rigid links (Fig. 23).')
    ap.add_argument('--json', action='store_true', help='one JSON object per (path, link fraction)')
    ap.add_argument('--steps', type=int, default=40)
    ap.add_argument('--fractions', type=float, nargs='+', default=list(LINK_FRACTIONS))
    args = ap.parse_args(argv)
    runs = run_all(args.fractions, args.steps)
    rows = [r.summary() for r in runs]
    if args.json:
        for r in rows:
            print(json.dumps(r))
    else:
        print(f"{'path':9s}{'fraction':>9s}{'soft m':>10s}{'rigid m':>10s}{'rigid/soft':>11s}")
        for r in rows:
            ratio = r['rigid_error'] / r['soft_error'] if r['soft_error'] > 0 else math.inf
            print(f"{r['path']:9s}{r['link_fraction']:9.2f}{r['soft_error']:10.5f}{r['rigid_error']:10.5f}{ratio:11.1f}")
        print('soft better in every case:', all(r['soft_better'] for r in rows))
    return 0


if __name__ == '__main__':
    sys.exit(main())
