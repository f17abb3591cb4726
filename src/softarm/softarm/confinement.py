"""Minimum confining space of a rigid link and of a soft (continuum) link, Section 6.1, eqs. 21–28.

A curved environment is a torus sector: centreline curvature ``kappa_e`` [1/m] (radius
``1/kappa_e``), tube radius ``r_e`` [m] and bend angle ``theta_e`` [rad]. A robot link is a
cylinder of diameter ``w_r`` [m] and length ``L_r`` [m].

Rigid link (Fig. 18a). In the smallest tube that lets it pass, the link's inner side touches the
inner wall at its middle and its two outer corners touch the outer wall. The right triangle with
legs ``s1 = 1/kappa_e - r_e + w_r`` (eq. 21), ``s2 = L_r/2`` (eq. 22) and hypotenuse
``s3 = 1/kappa_e + r_e`` (eq. 23) gives eq. 24 (solved for ``r_e``; ``s3**2 = s1**2 + s2**2``)::

    r_e = (8 w_r + 4 w_r**2 kappa_e + L_r**2 kappa_e) / (8 (2 + w_r kappa_e))

which is written here in the form ``r_e = w_r/2 + kappa_e L_r**2 / (8 (2 + w_r kappa_e))``, finite
and exact at ``kappa_e = 0`` (``r_e = w_r/2``, a straight tube). The link spans the bend angle of
eq. 26, the angle its outer chord subtends at the centre of curvature::

    theta_e = 2 Re(arcsin(L_r kappa_e / (2 (1 + r_e kappa_e))))

and the minimum confining space is the torus sector's volume, eq. 27::

    V_H = 2 pi**2 (1/kappa_e) r_e**2 (theta_e / (2 pi)) = pi r_e**2 theta_e / kappa_e

As ``kappa_e -> 0``, ``theta_e / kappa_e -> L_r`` and ``V_H -> pi (w_r/2)**2 L_r`` (the link's own
cylinder); this limit is used at and near ``kappa_e = 0``.

Soft link (eq. 28): the same construction with ``r_e = w_r/2 + epsilon`` independent of
``kappa_e`` (``epsilon`` [m] accounts for circumferential strain or clearance; the paper's ideal
case is ``epsilon -> 0``).

**The Re(.) of eq. 26.** With the rigid link's own ``r_e`` the argument of the arcsine is
``s2/s3 <= 1`` (a leg over the hypotenuse), so it never exceeds one. It does with the soft link's
``r_e = w_r/2``: ``L_r kappa_e / (2 + w_r kappa_e) > 1`` once ``kappa_e > 2/(L_r - w_r)``, i.e. once
the link's length exceeds the diameter of the outer wall, ``2/kappa_e + w_r``; a straight chord
of that length no longer fits in the circle, and ``arcsin`` is complex. For real ``x > 1``,
``Re(arcsin x) = pi/2``, so the printed ``Re(.)`` saturates the bend angle at ``theta_e = pi``
(half a turn). That is what :func:`environment_bend_angle` computes (``arcsin`` of the argument
clipped to [-1, 1], identical to the real part). A soft link that conforms to the tube occupies
the arc angle ``kappa_e L_r`` instead; pass ``theta_e`` explicitly to evaluate any other bend.

The construction assumes a torus: ``r_e kappa_e <= 1`` (the inner wall's radius ``1/kappa_e - r_e``
not negative). Beyond it the formulas still evaluate, but the sector intersects itself and the
volumes no longer compare a rigid and a soft link.

Reference: Marchese & Rus (2016), Section 6.1, Figs. 17–19 (shared/reference/).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

__all__ = [
    'environment_radius', 'environment_radius_derivative', 'environment_bend_angle',
    'rigid_min_volume', 'soft_min_volume', 'volume_ratio', 'curvature_for_bend_angle',
    'max_rigid_link_length', 'PipeCheck', 'pipe_check', 'fig18b_numbers',
]

# Below this |kappa_e * L_r| the kappa_e -> 0 series of theta_e / kappa_e is used.
_SMALL = 1e-6


def _as_float_array(*xs):
    return [np.asarray(x, dtype=float) for x in xs]


def environment_radius(w_r, L_r, kappa_e):
    """Tube radius of a rigid link's minimum confining space, eq. 24.

    :param w_r: link diameter, m (scalar or array, broadcast).
    :param L_r: link length, m.
    :param kappa_e: environment (centreline) curvature, 1/m, >= 0.
    :return: ``r_e``, m, same broadcast shape; ``w_r/2`` at ``kappa_e = 0``.
    :raises ValueError: for negative curvature, diameter or length.
    """
    w_r, L_r, kappa_e = _as_float_array(w_r, L_r, kappa_e)
    if np.any(kappa_e < 0) or np.any(w_r < 0) or np.any(L_r < 0):
        raise ValueError('w_r, L_r and kappa_e must be >= 0 (curvature magnitude)')
    return w_r / 2.0 + kappa_e * L_r**2 / (8.0 * (2.0 + w_r * kappa_e))


def environment_radius_derivative(w_r, L_r, kappa_e):
    """``d r_e / d kappa_e`` of eq. 25, m²: ``L_r**2 / (4 (2 + w_r kappa_e)**2) > 0``.

    :param w_r: link diameter, m.
    :param L_r: link length, m.
    :param kappa_e: environment curvature, 1/m.
    :return: the derivative, m², broadcast shape.
    """
    w_r, L_r, kappa_e = _as_float_array(w_r, L_r, kappa_e)
    return L_r**2 / (4.0 * (2.0 + w_r * kappa_e) ** 2)


def environment_bend_angle(L_r, kappa_e, r_e):
    """Bend angle spanned by a link of length ``L_r`` in a tube of radius ``r_e``, eq. 26.

    ``theta_e = 2 Re(arcsin(L_r kappa_e / (2 (1 + r_e kappa_e))))``; an argument above one (only
    possible when ``r_e`` is smaller than the rigid link's eq.-24 radius, e.g. the soft link's
    ``w_r/2``) gives ``Re(arcsin) = pi/2``, i.e. ``theta_e = pi`` (see the module docstring).

    :param L_r: link length, m.
    :param kappa_e: environment curvature, 1/m, >= 0.
    :param r_e: tube radius, m.
    :return: ``theta_e``, rad, in [0, pi]; 0 at ``kappa_e = 0``.
    """
    L_r, kappa_e, r_e = _as_float_array(L_r, kappa_e, r_e)
    arg = 0.5 * L_r * kappa_e / (1.0 + r_e * kappa_e)
    return 2.0 * np.arcsin(np.clip(arg, -1.0, 1.0))


def _sector_volume(L_r, kappa_e, r_e, theta_e):
    """``pi r_e**2 theta_e / kappa_e`` (eqs. 27/28), with its ``kappa_e -> 0`` limit ``pi r_e**2 L_r``."""
    L_r, kappa_e, r_e = _as_float_array(L_r, kappa_e, r_e)
    small = np.abs(kappa_e * L_r) < _SMALL
    safe_k = np.where(small, 1.0, kappa_e)
    if theta_e is None:
        theta = environment_bend_angle(L_r, safe_k, r_e)
    else:
        theta = np.broadcast_to(np.asarray(theta_e, dtype=float), safe_k.shape)
    # theta_e / kappa_e -> L_r / (1 + r_e kappa_e) -> L_r as kappa_e -> 0 (eq. 26 to first order).
    centreline = np.where(small, L_r, theta / safe_k)
    if theta_e is not None:
        centreline = np.where(small & (np.asarray(theta_e) != 0), np.inf, centreline)
    out = np.pi * r_e**2 * centreline
    return out[()] if out.ndim == 0 else out


def rigid_min_volume(w_r, L_r, kappa_e, theta_e=None):
    """Minimum confining space of a rigid cylindrical link, ``V_H`` of eq. 27, m³.

    :param w_r: link diameter, m (broadcast with the others).
    :param L_r: link length, m.
    :param kappa_e: environment curvature, 1/m, >= 0; 0 gives the link's own volume
        ``pi (w_r/2)**2 L_r``.
    :param theta_e: environment bend angle, rad; ``None`` (default) = eq. 26, the smallest bend
        that holds the link. Given explicitly, the volume of that whole bend is returned.
    :return: ``V_H``, m³.
    """
    r_e = environment_radius(w_r, L_r, kappa_e)
    return _sector_volume(L_r, kappa_e, r_e, theta_e)


def soft_min_volume(w_r, L_r, kappa_e, theta_e=None, epsilon=0.0):
    """Minimum confining space of a soft (continuum) link, ``V_S`` of eq. 28, m³.

    The tube radius is ``w_r/2 + epsilon`` whatever the curvature; the bend angle is eq. 26 with
    that radius (saturating at pi where its arcsine argument exceeds one, the printed Re(.)),
    unless ``theta_e`` is given.

    :param w_r: link diameter, m.
    :param L_r: link length, m.
    :param kappa_e: environment curvature, 1/m, >= 0.
    :param theta_e: environment bend angle, rad, or ``None`` for eq. 26.
    :param epsilon: radial clearance / circumferential strain allowance, m (>= 0).
    :return: ``V_S``, m³.
    """
    w_r, L_r, kappa_e = _as_float_array(w_r, L_r, kappa_e)
    if np.any(kappa_e < 0):
        raise ValueError('kappa_e must be >= 0 (curvature magnitude)')
    r_e = w_r / 2.0 + float(epsilon)
    return _sector_volume(L_r, kappa_e, r_e, theta_e)


def volume_ratio(aspect_ratio, kappa_e_w, same_bend_angle=False):
    """``V_H / V_S`` (Fig. 19) in dimensionless form, for a link of diameter 1.

    :param aspect_ratio: ``L_r / w_r`` (scalar or array).
    :param kappa_e_w: environment curvature times link diameter, ``kappa_e w_r`` (dimensionless).
    :param same_bend_angle: ``False`` (default) = each volume with its own eq.-26 bend angle, as
        eqs. 27–28 are printed; ``True`` = both over the rigid link's bend angle, in which case the
        ratio is ``(2 r_e / w_r)**2``.
    :return: the ratio (>= 1 where the rigid link needs the larger tube).
    """
    ar, kw = _as_float_array(aspect_ratio, kappa_e_w)
    vh = rigid_min_volume(1.0, ar, kw)
    if same_bend_angle:
        r_e = environment_radius(1.0, ar, kw)
        return (2.0 * r_e) ** 2 + 0.0 * kw
    return vh / soft_min_volume(1.0, ar, kw)


def curvature_for_bend_angle(w_r, L_r, theta_e):
    """Environment curvature at which a rigid link's minimum confining bend equals ``theta_e``.

    Solves eq. 26 (with eq. 24) for ``kappa_e`` by bisection; ``theta_e`` increases monotonically
    with ``kappa_e`` from 0 toward pi.

    :param w_r: link diameter, m (scalar).
    :param L_r: link length, m (scalar).
    :param theta_e: bend angle, rad, in (0, pi).
    :return: ``kappa_e``, 1/m.
    :raises ValueError: if ``theta_e`` is not reachable.
    """
    if not 0.0 < theta_e < math.pi:
        raise ValueError('theta_e must lie in (0, pi)')

    def f(k):
        return float(environment_bend_angle(L_r, k, environment_radius(w_r, L_r, k))) - theta_e

    lo, hi = 0.0, 1.0 / max(w_r, L_r)
    while f(hi) < 0.0:
        hi *= 2.0
        if hi > 1e12 / max(w_r, L_r):
            raise ValueError(f'bend angle {theta_e} rad is not reachable for this link')
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if f(mid) < 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def max_rigid_link_length(w_r, r_e, kappa_e):
    """Longest rigid link of diameter ``w_r`` that passes a tube of radius ``r_e``, m (eq. 24 inverted).

    ``L_r**2 = (8 r_e (2 + w_r kappa_e) - 8 w_r - 4 w_r**2 kappa_e) / kappa_e``; infinite for a
    straight tube wide enough, 0 if the link is wider than the tube.

    :param w_r: link diameter, m.
    :param r_e: tube (inside) radius, m.
    :param kappa_e: tube centreline curvature, 1/m.
    :return: the length, m (``inf`` at ``kappa_e = 0`` with ``r_e >= w_r/2``).
    """
    w_r, r_e, kappa_e = _as_float_array(w_r, r_e, kappa_e)
    with np.errstate(divide='ignore', invalid='ignore'):
        num = 8.0 * r_e * (2.0 + w_r * kappa_e) - 8.0 * w_r - 4.0 * w_r**2 * kappa_e
        l2 = np.where(kappa_e > 0, num / np.where(kappa_e > 0, kappa_e, 1.0), np.where(num >= 0, np.inf, 0.0))
    out = np.sqrt(np.maximum(l2, 0.0))
    return out[()] if out.ndim == 0 else out


@dataclass(frozen=True)
class PipeCheck:
    """Would a rigid link of one segment's size pass the pipe? (lengths in m, curvature in 1/m)."""

    segment: int                 # 1-based, 1 = base (paper's numbering)
    w_r: float                   # link diameter = the segment's widest outer diameter, m
    L_r: float                   # link length = the segment's whole length (arc + passive), m
    pipe_radius: float           # pipe inside radius, m
    pipe_curvature: float        # 1/m
    required_radius: float       # eq. 24 r_e at the pipe's curvature, m
    max_passable_length: float   # longest rigid link of this diameter that passes, m
    rigid_passes: bool
    soft_passes: bool            # soft link: needs only r_e = w_r/2 (epsilon -> 0)


def pipe_check(diameters: Sequence[float], lengths: Sequence[float], pipe_inside_diameter: float = 0.05,
               pipe_curvature: float = 15.2) -> list[PipeCheck]:
    """Section 6.1.1's pipe: for each segment, would a rigid link of its size pass?

    Defaults: 5 cm inside diameter, curvature 15.2 1/m (paper_facts.yaml ``pipe_insertion_fig21``).

    :param diameters: (N,) widest outer diameter per segment, m.
    :param lengths: (N,) whole length per segment, m.
    :param pipe_inside_diameter: m.
    :param pipe_curvature: 1/m.
    :return: one :class:`PipeCheck` per segment, base first.
    """
    r_pipe = pipe_inside_diameter / 2.0
    out = []
    for n, (w, length) in enumerate(zip(diameters, lengths), start=1):
        r_req = float(environment_radius(w, length, pipe_curvature))
        out.append(PipeCheck(segment=n, w_r=float(w), L_r=float(length), pipe_radius=r_pipe,
                             pipe_curvature=pipe_curvature, required_radius=r_req,
                             max_passable_length=float(max_rigid_link_length(w, r_pipe, pipe_curvature)),
                             rigid_passes=r_req <= r_pipe, soft_passes=w / 2.0 <= r_pipe))
    return out


def fig18b_numbers(aspect_ratio: float = 6.0, theta_e: float = math.pi / 2, w_r: float = 1.0) -> dict:
    """The numbers behind Fig. 18b: aspect ratio 6:1, environment bend angle pi/2.

    The curvature is the one at which the rigid link's minimum confining bend (eq. 26) is
    ``theta_e``; at that curvature the rigid and soft minimum confining spaces are compared both
    with their own eq.-26 bend angles and over the same bend ``theta_e``.

    :param aspect_ratio: ``L_r / w_r``.
    :param theta_e: environment bend angle, rad.
    :param w_r: link diameter, m (1 gives values in units of ``w_r``).
    :return: dict of the curvature (1/m and times ``w_r``), radii, bend angles, volumes, ratios.
    """
    L_r = aspect_ratio * w_r
    k = curvature_for_bend_angle(w_r, L_r, theta_e)
    r_h = float(environment_radius(w_r, L_r, k))
    th_s = float(environment_bend_angle(L_r, k, w_r / 2.0))
    vh = float(rigid_min_volume(w_r, L_r, k))
    vs = float(soft_min_volume(w_r, L_r, k))
    vs_same = float(soft_min_volume(w_r, L_r, k, theta_e=theta_e))
    return {'aspect_ratio': aspect_ratio, 'w_r': w_r, 'L_r': L_r, 'theta_e': theta_e,
            'kappa_e': k, 'kappa_e_w_r': k * w_r, 'bend_radius_over_w_r': 1.0 / (k * w_r),
            'r_e_rigid': r_h, 'r_e_rigid_over_w_r': r_h / w_r, 'r_e_soft': w_r / 2.0,
            'theta_e_soft_eq26': th_s, 'V_H': vh, 'V_S': vs, 'V_S_same_bend': vs_same,
            'V_link': math.pi * (w_r / 2.0) ** 2 * L_r,
            'ratio_V_H_over_V_S': vh / vs, 'ratio_same_bend': vh / vs_same,
            'radius_ratio_squared': (2.0 * r_h / w_r) ** 2}


def _arm_sizes() -> tuple[list[float], list[float]]:
    """(diameters, whole lengths) of the default arm, from :mod:`softarm.arm`."""
    from softarm.arm import ArmSpec

    spec = ArmSpec.default()
    lengths = np.asarray(spec.lengths, dtype=float) + np.asarray(spec.passive_lengths, dtype=float)
    return [float(d) for d in spec.outer_diameters], [float(x) for x in lengths]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m softarm.confinement [--json]``: Fig. 18b numbers and the pipe check."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--json', action='store_true', help='print JSON instead of text')
    parser.add_argument('--pipe-diameter', type=float, default=0.05, help='pipe inside diameter, m')
    parser.add_argument('--pipe-curvature', type=float, default=15.2, help='pipe curvature, 1/m')
    args = parser.parse_args(argv)
    fig18 = fig18b_numbers()
    fig18_arm = fig18b_numbers(w_r=0.05)
    d, lengths = _arm_sizes()
    pipe = [asdict(p) for p in pipe_check(d, lengths, args.pipe_diameter, args.pipe_curvature)]
    if args.json:
        print(json.dumps({'fig18b': fig18, 'fig18b_w5cm': fig18_arm, 'pipe': pipe}, indent=2))
        return 0
    print('Fig. 18b (L_r:w_r = 6:1, rigid link spans pi/2), in units of w_r:')
    for key in ('kappa_e_w_r', 'r_e_rigid_over_w_r', 'theta_e_soft_eq26', 'V_H', 'V_S', 'V_S_same_bend',
                'ratio_V_H_over_V_S', 'ratio_same_bend'):
        print(f'  {key:22s} {fig18[key]:.4g}')
    print(f'Pipe: inside diameter {args.pipe_diameter} m, curvature {args.pipe_curvature} 1/m')
    for p in pipe:
        print(f"  segment {p['segment']}: w_r={p['w_r']:.4f} m L_r={p['L_r']:.3f} m  needs r_e="
              f"{p['required_radius']:.4f} m (pipe {p['pipe_radius']:.4f})  rigid passes: {p['rigid_passes']}"
              f"  (longest passable rigid link {p['max_passable_length']:.4f} m)  soft passes: {p['soft_passes']}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
