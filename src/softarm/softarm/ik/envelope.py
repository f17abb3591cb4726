"""The statically reachable envelope in the sagittal plane (Section 6.3), and the exact test.

:func:`reachable_envelope` rasterises the tips of the feasible configurations for one measured
base curvature; :func:`is_reachable` asks :func:`~softarm.ik.solver.inverse_kin` about one point.
Planar coordinates, metres and radians as in :mod:`softarm.ik`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike

from softarm.ik.problem import ReducedProblem, as_bounds, default_theta_bounds, feasible_grid
from softarm.ik.solver import inverse_kin
from softarm.kinematics import THETA0_HANGING, planar_endpoints_batch

__all__ = ['ReachableEnvelope', 'reachable_envelope', 'is_reachable']


@dataclass(frozen=True)
class ReachableEnvelope:
    """The statically reachable envelope in the sagittal plane, as an occupancy raster.

    :ivar origin: (2,) planar (x, y) of cell [0, 0]'s centre, m.
    :ivar resolution: cell size, m.
    :ivar mask: (ny, nx) bool, True where a tip position is reachable (row = y, column = x).
    :ivar samples: (M, 2) planar tips of the sampled feasible configurations, m.
    :ivar kappa_meas_1: the base curvature it was computed for, 1/m.
    """

    origin: np.ndarray
    resolution: float
    mask: np.ndarray
    samples: np.ndarray
    kappa_meas_1: float

    def contains(self, points: ArrayLike, margin: float = 0.0) -> np.ndarray:
        """Whether planar points lie inside the envelope (shrunk by ``margin``).

        :param points: (..., 2) planar points, m.
        :param margin: m; > 0 requires the point that far inside (erodes the raster), < 0
            accepts points that close outside (dilates it; the raster's edge is accurate to
            about one cell).
        :return: (...,) bool.
        """
        p = np.asarray(points, dtype=float)
        mask = self.mask
        if margin != 0:
            from scipy import ndimage
            r = int(math.ceil(abs(margin) / self.resolution))
            if margin > 0:
                mask = ndimage.binary_erosion(mask, iterations=r, border_value=0)
            else:
                mask = ndimage.binary_dilation(np.pad(mask, r), iterations=r)[r:-r, r:-r]
        ij = np.rint((p - self.origin) / self.resolution).astype(int)
        ix, iy = ij[..., 0], ij[..., 1]
        inside = (ix >= 0) & (iy >= 0) & (ix < mask.shape[1]) & (iy < mask.shape[0])
        out = np.zeros(p.shape[:-1], dtype=bool)
        out[inside] = mask[iy[inside], ix[inside]]
        return out

    @property
    def area(self) -> float:
        """Area of the envelope, m²."""
        return float(self.mask.sum()) * self.resolution ** 2

    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the raster's cell edges, m (for ``imshow``)."""
        h = 0.5 * self.resolution
        ny, nx = self.mask.shape
        return (self.origin[0] - h, self.origin[0] + (nx - 1) * self.resolution + h,
                self.origin[1] - h, self.origin[1] + (ny - 1) * self.resolution + h)



def reachable_envelope(lengths: ArrayLike, kappa_meas_1: float,
                       kappa_bounds: tuple[ArrayLike, ArrayLike],
                       theta_bounds: tuple[float, float] | None = None,
                       theta0: float = THETA0_HANGING, *, all_tangents: bool = True,
                       resolution: float = 0.003, samples_per_axis: int | None = None,
                       rng_samples: int = 40000, seed: int = 0) -> ReachableEnvelope:
    """The statically reachable envelope (Section 6.3) for a measured base curvature.

    Method: the feasible set of active curvatures (box (d) ∩ tangent-angle bounds (c), base
    fixed (b)) — a polytope, since every constraint on the active curvatures is linear — is
    sampled on a regular grid, uniformly at random, and on its boundary (random points pushed
    along random directions until a constraint is active: the envelope's edges are the images
    of the polytope's faces and of the tip map's folds); their tips are rasterised at ``resolution`` and the
    raster is closed (dilation then erosion by one cell and holes filled), since the tip map
    is continuous and its image is a connected region. Accuracy at the edge is about one cell;
    :func:`inverse_kin` remains the exact test for a single point.

    :param lengths: (N,) planar arc lengths, m.
    :param kappa_meas_1: base curvature, 1/m.
    :param kappa_bounds: ``(kappa_min, kappa_max)`` (N,), 1/m (must be finite).
    :param theta_bounds: tangent-angle bounds, rad; default θ₀ ± π/2.
    :param resolution: raster cell size, m.
    :param samples_per_axis: grid points per active segment; default chosen for ≈ 60 000 grid
        configurations.
    :param rng_samples: additional uniform random configurations, and as many pushed onto the
        feasible polytope's boundary along random directions.
    :param seed: of those random samples.
    :return: a :class:`ReachableEnvelope`.
    """
    from scipy import ndimage

    L = np.asarray(lengths, dtype=float).reshape(-1)
    N = L.shape[0]
    lo, hi = as_bounds(kappa_bounds, N)
    if not (np.all(np.isfinite(lo[1:])) and np.all(np.isfinite(hi[1:]))):
        raise ValueError('reachable_envelope needs finite curvature bounds')
    tb = default_theta_bounds(theta0) if theta_bounds is None else theta_bounds
    n = N - 1
    prob = ReducedProblem((0.0, 0.0), kappa_meas_1, L, L.copy(), lo, hi, tb, theta0, all_tangents)
    G, h = prob.G, prob.h
    per = samples_per_axis or max(3, int(round(60000 ** (1.0 / n))))
    z = feasible_grid(n, lo[1:], hi[1:], per)
    rng = np.random.default_rng(seed)
    if rng_samples:
        z = np.vstack([z, rng.uniform(lo[1:], hi[1:], size=(rng_samples, n))])
    z = z[np.all(z @ G.T <= h + 1e-12, axis=1)] if G.shape[0] else z
    if z.shape[0] and rng_samples:
        # The envelope's edges are images of the feasible polytope's faces, which uniform
        # samples rarely hit: push samples along random directions onto the boundary
        # (t_max = min over rows with G d > 0 of (h − G z) / (G d), exact for linear constraints).
        zi = z[rng.integers(0, z.shape[0], size=rng_samples)]
        d = rng.normal(size=zi.shape)
        Gd = d @ G.T
        slack = h - zi @ G.T
        with np.errstate(divide='ignore', invalid='ignore'):
            tt = np.where(Gd > 1e-12, slack / Gd, np.inf)
        tmax = tt.min(axis=1)
        keep = np.isfinite(tmax)
        z = np.vstack([z, zi[keep] + tmax[keep, None] * d[keep]])
    kap = np.hstack([np.full((z.shape[0], 1), float(kappa_meas_1)), z])
    ok = np.ones(z.shape[0], dtype=bool)
    pts = planar_endpoints_batch(kap[ok], L, theta0)[:, -1, :]
    if pts.shape[0] == 0:
        return ReachableEnvelope(np.zeros(2), resolution, np.zeros((1, 1), dtype=bool), pts,
                                 float(kappa_meas_1))
    pad = 3 * resolution
    origin = pts.min(axis=0) - pad
    size = np.ceil((pts.max(axis=0) + pad - origin) / resolution).astype(int) + 1
    mask = np.zeros((size[1], size[0]), dtype=bool)
    ij = np.rint((pts - origin) / resolution).astype(int)
    mask[ij[:, 1], ij[:, 0]] = True
    mask = ndimage.binary_closing(mask, iterations=1)
    mask = ndimage.binary_fill_holes(mask)
    return ReachableEnvelope(origin, float(resolution), mask, pts, float(kappa_meas_1))


def is_reachable(x: float, y: float, kappa_meas_1: float, lengths: ArrayLike,
                 kappa_bounds: tuple[ArrayLike, ArrayLike] | None = None,
                 theta_bounds: tuple[float, float] | None = None,
                 theta0: float = THETA0_HANGING, *, tol: float = 1e-6,
                 starts: Sequence[ArrayLike] | None = None, all_tangents: bool = True) -> bool:
    """Whether the planar point (x, y) is statically reachable (exact, by the IK's nearest phase).

    Tries the straight start and ``starts`` (each (N,)); a point is reachable when one of them
    reaches it within ``tol``.
    """
    L = np.asarray(lengths, dtype=float)
    inits = [None] + list(starts or [])
    for k0 in inits:
        r = inverse_kin(x, y, kappa_meas_1, L, theta_bounds=theta_bounds,
                        kappa_bounds=kappa_bounds, theta0=theta0, kappa_init=k0, tol=tol,
                        all_tangents=all_tangents)
        if r.success:
            return True
    return False


