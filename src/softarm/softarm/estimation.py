"""Configuration estimation from measured segment end points (Algorithm 2, singleSegInvKin).

Marchese & Rus (2016), Sec. 5 and Fig. 16; singleSegInvKin is from Marchese et al. (2014b):
"given the start and end points of a segment as well as its starting orientation we can
uniquely determine its signed curvature". The measured 3-D points are first taken into the
sagittal plane, ``E^γ = [T_γ^base(γ)]⁻¹ E^base`` (:func:`to_sagittal`).

Geometry (exact for PCC data). A circular arc leaving ``p₀`` with unit tangent ``t`` and
ending at ``p₁`` has its chord ``c = p₁ − p₀`` at half the bend angle from the tangent:
``δ = atan2(t × c, t · c) = θ/2``. With ``D = |c|``::

    κ = 2 sin δ / D = 2 (t × c) / D²        L = D / sinc(δ)        θ_end = θ_start + 2δ

No division by a small angle appears: straight segments (``t × c → 0``) give κ → 0 and
L → D smoothly, with no threshold.

Passive lengths (eq. 16 with ``L_P = P/2`` straight at each end; ``P`` the total passive length
as in :class:`softarm.arm.ArmSpec`): the segment is symmetric about its chord's perpendicular
bisector, so the chord still leaves at half the bend angle, δ is unchanged, and only the arc's
share of the chord changes: ``D = L·sinc(δ) + P cos δ``, hence::

    κ = 2 sin δ / (D − P cos δ)        L = (D − P cos δ) / sinc(δ)

(exact; P = 0 gives the plain form). When the bend exceeds π with long passive ends the chord
can point backward (``L sinc(h) + P cos h < 0`` for the true half angle h), then
``h = δ ∓ π``: κ keeps the same formula, ``L = (D − P cos δ)·h / sin δ`` and the end tangent
is ``θ_start + 2h`` — the one solution with |θ| < 2π. Fig. 16's estimator assumes ``L_P → 0``: pass
``passive_lengths`` for markers on the connectors of a real arm (see bench_estimation for the
bias of leaving them out). Segments are cascaded from the known base (origin,
tangent ``theta0``): each one starts at the previous end point with the previous end tangent.
Bend angles must lie in (−2π, 2π): a chord pointing backward along the tangent (δ → ±π) needs
an arc of unbounded length; bends within :data:`FULL_TURN_MARGIN` of a full turn are refused
(float tangents cannot resolve them; the physical arm bends < 130°). This is a *rejection*
bound only, the answer for accepted input has no switch.

Frames: input points are planar sagittal ``(x, y) = (x_sag, −z_sag)`` (ARCHITECTURE.md), the
hanging base tangent is θ₀ = 3π/2; ``mocap/endpoints`` carry ``arm_base`` 3-D points.
Segment twist (an unactuated DOF, Sec. 3.3) shows as end points off the sagittal plane:
:func:`out_of_plane` measures it so that callers can flag frames.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from numpy.typing import ArrayLike

from softarm.kinematics import THETA0_HANGING

__all__ = ['FULL_TURN_MARGIN', 'InvKinError', 'to_sagittal', 'out_of_plane', 'single_seg_inv_kin',
           'single_seg_inv_kin_batch', 'SagittalEstimate', 'estimate_from_base']

_PI = math.pi

#: Bends |θ| > 2π − FULL_TURN_MARGIN (rad) are refused as "no arc" (|δ| > π − margin/2).
FULL_TURN_MARGIN = 1e-9
_DELTA_MAX = _PI - 0.5 * FULL_TURN_MARGIN


class InvKinError(ValueError):
    """No constant-curvature arc explains a segment's data.

    :ivar segment: 0-based index of the offending segment (``endpoints[segment]``), or ``None``
        when the input as a whole is malformed (e.g. wrong shape).
    """

    def __init__(self, segment: Optional[int], reason: str):
        self.segment = segment
        where = 'endpoints' if segment is None else f'segment {segment + 1} (endpoints[{segment}])'
        super().__init__(f'single_seg_inv_kin: {where}: {reason}')


def to_sagittal(points_base: ArrayLike, gamma: ArrayLike) -> np.ndarray:
    """``arm_base`` points → planar sagittal ``(x, y)``: Algorithm 2's ``[T_γ^base(γ)]⁻¹ E^base``.

    ``p_sag = R_z(−γ) p``, then ``(x, y) = (x_sag, −z_sag)``; the out-of-plane component
    ``y_sag`` is dropped (see :func:`out_of_plane`). The inverse for in-plane points is
    :func:`softarm.kinematics.planar_to_base`.

    :param points_base: ``(..., 3)`` points in ``arm_base``, m (e.g. (M, 3)).
    :param gamma: sagittal-plane angle, rad; scalar or broadcast with ``points_base[..., 0]``.
    :return: ``(..., 2)`` planar points, m.
    """
    p = np.asarray(points_base, dtype=float)
    if p.shape[-1:] != (3,):
        raise ValueError(f'to_sagittal: points must have shape (..., 3), got {p.shape}')
    c, s = _cos_sin(gamma)
    out = np.empty(np.broadcast(p[..., 0], c).shape + (2,))
    out[..., 0] = c * p[..., 0] + s * p[..., 1]
    out[..., 1] = -p[..., 2]
    return out


def out_of_plane(points_base: ArrayLike, gamma: ArrayLike) -> np.ndarray:
    """Signed distance of each point from the sagittal plane, m (``y_sag`` of ``R_z(−γ) p``).

    Positive toward ``R_z(γ)·(+y)``. For an untwisted PCC arm every end point lies in the
    plane; a non-zero value is segment twist or marker error.

    :param points_base: ``(..., 3)`` in ``arm_base``, m (e.g. the N end points).
    :param gamma: rad, scalar or broadcast with ``points_base[..., 0]``.
    :return: ``(...)``, m.
    """
    p = np.asarray(points_base, dtype=float)
    if p.shape[-1:] != (3,):
        raise ValueError(f'out_of_plane: points must have shape (..., 3), got {p.shape}')
    c, s = _cos_sin(gamma)
    return -s * p[..., 0] + c * p[..., 1]


def _cos_sin(gamma: ArrayLike):
    # a scalar angle (the estimator's every frame) through math: numpy's ufuncs on a 0-d array
    # cost more than the rotation itself
    if np.ndim(gamma) == 0:
        g = float(gamma)
        return math.cos(g), math.sin(g)
    g = np.asarray(gamma, dtype=float)
    return np.cos(g), np.sin(g)


def _check_max_lengths(max_lengths: Optional[ArrayLike], n: int) -> Optional[np.ndarray]:
    if max_lengths is None:
        return None
    m = np.broadcast_to(np.asarray(max_lengths, dtype=float), (n,))
    if not np.all(m > 0.0):
        raise ValueError(f'single_seg_inv_kin: max_lengths must be > 0, got {m.tolist()}')
    return m


def _check_passive(passive_lengths: Optional[ArrayLike], n: int) -> Optional[np.ndarray]:
    if passive_lengths is None:
        return None
    p = np.broadcast_to(np.asarray(passive_lengths, dtype=float), (n,))
    if not np.all(np.isfinite(p) & (p >= 0.0)):
        raise ValueError(f'single_seg_inv_kin: passive_lengths must be finite and >= 0, got {p.tolist()}')
    return p


def single_seg_inv_kin(endpoints: ArrayLike, theta0: float = THETA0_HANGING,
                       max_lengths: Optional[ArrayLike] = None,
                       passive_lengths: Optional[ArrayLike] = None):
    """singleSegInvKin, cascaded: each segment's signed curvature, arc length and end tangent.

    :param endpoints: (N, 2) planar sagittal end point of each segment (base segment first), m.
        The base point (0, 0) and the base tangent ``theta0`` are known, not passed.
    :param theta0: planar base tangent angle, rad (hanging arm 3π/2).
    :param max_lengths: optional (N,) (or scalar) longest admissible arc per segment, m: a chord
        longer than this, or an estimated arc longer than this, is refused (e.g.
        ``1.2 * spec.total_lengths``).
    :param passive_lengths: optional (N,) total passive length per segment, m (half straight at
        each end, as ``ArmSpec.passive_lengths``); ``None`` = 0 (Fig. 16). ``lengths`` returned
        are then the actuated arc lengths.
    :return: ``(kappa, lengths, thetas)``, each (N,): curvature 1/m, arc length m, planar end
        tangent angle rad (unwrapped, continuing from ``theta0``).
    :raises InvKinError: (a ``ValueError``) naming the segment and the reason: wrong shape,
        NaN/inf, an end point coincident with its start, a chord pointing back along the start
        tangent (a full turn, no arc with |θ| < 2π), a chord or arc longer than ``max_lengths``.
    """
    e = np.asarray(endpoints, dtype=float)
    if e.ndim != 2 or e.shape[1] != 2 or e.shape[0] < 1:
        raise InvKinError(None, f'expected shape (N, 2) with N >= 1, got {e.shape}')
    n = e.shape[0]
    if not math.isfinite(theta0):
        raise InvKinError(None, f'theta0 must be finite, got {theta0!r}')
    mx = _check_max_lengths(max_lengths, n)
    mxl = None if mx is None else mx.tolist()
    pv = _check_passive(passive_lengths, n)
    pvl = [0.0] * n if pv is None else pv.tolist()
    pts = e.tolist()
    kap = [0.0] * n
    lens = [0.0] * n
    ths = [0.0] * n
    x0 = y0 = 0.0
    phi = float(theta0)
    for i in range(n):
        x1, y1 = pts[i]
        if not (math.isfinite(x1) and math.isfinite(y1)):
            raise InvKinError(i, f'end point is not finite: {pts[i]}')
        dx, dy = x1 - x0, y1 - y0
        d2 = dx * dx + dy * dy
        if d2 == 0.0:
            raise InvKinError(i, 'end point coincides with the segment start (zero chord)')
        c, s = math.cos(phi), math.sin(phi)
        along = c * dx + s * dy
        across = c * dy - s * dx
        dist = math.sqrt(d2)
        if mxl is not None and dist > mxl[i]:
            raise InvKinError(i, f'chord {dist:.6g} m is longer than any admissible arc '
                                 f'(max length {mxl[i]:.6g} m)')
        delta = math.atan2(across, along)
        arc_chord = dist - pvl[i] * math.cos(delta)        # ± the arc's own chord L·sinc(h)
        h = delta if arc_chord > 0.0 else delta - math.copysign(_PI, delta)
        if abs(h) > _DELTA_MAX or arc_chord == 0.0:
            raise InvKinError(i, 'chord points back along the start tangent: the bend would be a '
                                 'full turn (no arc with |bend angle| < 2*pi reaches it)')
        kap[i] = 2.0 * across / (dist * arc_chord)
        lens[i] = arc_chord if h == 0.0 else arc_chord * (h / math.sin(delta))
        if mxl is not None and lens[i] > mxl[i]:
            raise InvKinError(i, f'arc length {lens[i]:.6g} m exceeds the admissible '
                                 f'{mxl[i]:.6g} m (bend {2 * h:.4g} rad)')
        phi = phi + 2.0 * h
        ths[i] = phi
        x0, y0 = x1, y1
    return np.array(kap), np.array(lens), np.array(ths)


def single_seg_inv_kin_batch(endpoints: ArrayLike, theta0: ArrayLike = THETA0_HANGING,
                             max_lengths: Optional[ArrayLike] = None, return_valid: bool = False,
                             passive_lengths: Optional[ArrayLike] = None):
    """:func:`single_seg_inv_kin` over a whole recording, vectorised over frames.

    Invalid data never raises here (a recording has dropped markers): a segment that no arc
    explains (non-finite point, zero chord, full turn, chord or arc > ``max_lengths``) gets
    NaN for κ, L and θ, and so does every segment after it in that frame (their start is
    unknown). ``valid = np.isfinite(kappa)``.

    :param endpoints: ``(M, N, 2)`` (any leading shape ``(..., N, 2)``) planar end points, m.
    :param theta0: base tangent, rad, scalar or ``(...)`` per frame.
    :param max_lengths: optional (N,) longest admissible arc per segment, m.
    :param return_valid: also return the ``(..., N)`` bool mask.
    :param passive_lengths: optional (N,) total passive lengths, m (see :func:`single_seg_inv_kin`).
    :return: ``(kappa, lengths, thetas)`` each ``(..., N)`` [1/m, m, rad], plus ``valid`` if asked.
    :raises InvKinError: only for a malformed array (wrong shape).
    """
    e = np.asarray(endpoints, dtype=float)
    if e.ndim < 2 or e.shape[-1] != 2 or e.shape[-2] < 1:
        raise InvKinError(None, f'expected shape (..., N, 2) with N >= 1, got {e.shape}')
    lead, n = e.shape[:-2], e.shape[-2]
    mx = _check_max_lengths(max_lengths, n)
    pv = _check_passive(passive_lengths, n)
    kap = np.empty(lead + (n,))
    lens = np.empty(lead + (n,))
    ths = np.empty(lead + (n,))
    phi = np.broadcast_to(np.asarray(theta0, dtype=float), lead).astype(float)
    x0 = np.zeros(lead)
    y0 = np.zeros(lead)
    with np.errstate(invalid='ignore', divide='ignore'):
        for i in range(n):
            x1, y1 = e[..., i, 0], e[..., i, 1]
            dx, dy = x1 - x0, y1 - y0
            d2 = dx * dx + dy * dy
            c, s = np.cos(phi), np.sin(phi)
            along = c * dx + s * dy
            across = c * dy - s * dx
            dist = np.sqrt(d2)
            delta = np.atan2(across, along)
            sd = np.sin(delta)
            arc_chord = dist if pv is None else dist - pv[i] * np.cos(delta)
            h = np.where(arc_chord > 0.0, delta, delta - np.copysign(_PI, delta))
            bad = (~(np.isfinite(d2) & np.isfinite(phi)) | (d2 == 0.0) | (np.abs(h) > _DELTA_MAX)
                   | (arc_chord == 0.0))
            k = 2.0 * across / (dist * arc_chord)
            ln = np.where(h == 0.0, arc_chord, arc_chord * (h / np.where(sd == 0.0, 1.0, sd)))
            if mx is not None:
                bad |= (dist > mx[i]) | (ln > mx[i])
            phi = np.where(bad, np.nan, phi + 2.0 * h)
            kap[..., i] = np.where(bad, np.nan, k)
            lens[..., i] = np.where(bad, np.nan, ln)
            ths[..., i] = phi
            x0, y0 = x1, y1
    kap = np.where(np.isnan(ths), np.nan, kap)
    lens = np.where(np.isnan(ths), np.nan, lens)
    if return_valid:
        return kap, lens, ths, np.isfinite(kap)
    return kap, lens, ths


@dataclass(frozen=True)
class SagittalEstimate:
    """One frame's estimated configuration (see :func:`estimate_from_base`).

    :ivar kappa: (N,) curvatures, 1/m.
    :ivar lengths: (N,) arc lengths, m.
    :ivar thetas: (N,) planar end tangents, rad.
    :ivar out_of_plane: (N,) signed distance of each end point from the sagittal plane, m.
    :ivar planar: (N, 2) the sagittal end points used, m.
    """

    kappa: np.ndarray
    lengths: np.ndarray
    thetas: np.ndarray
    out_of_plane: np.ndarray
    planar: np.ndarray

    @property
    def max_out_of_plane(self) -> float:
        """Largest |out-of-plane distance|, m: compare with a twist tolerance to flag a frame."""
        return float(np.max(np.abs(self.out_of_plane)))


def estimate_from_base(points_base: ArrayLike, gamma: float, theta0: float = THETA0_HANGING,
                       max_lengths: Optional[ArrayLike] = None,
                       passive_lengths: Optional[ArrayLike] = None) -> SagittalEstimate:
    """Algorithm 2's measurement step: ``arm_base`` end points → κ, L, θ and twist.

    :func:`to_sagittal`, :func:`single_seg_inv_kin` and :func:`out_of_plane` of one frame (the
    geometry of ``state_estimator``, whose core adds the rules of which frames to believe).

    :param points_base: (N, 3) end of each segment in ``arm_base``, m (``mocap/endpoints``).
    :param gamma: stage angle γ, rad.
    :param theta0: planar base tangent angle, rad.
    :param max_lengths: optional (N,) longest admissible arc, m (see :func:`single_seg_inv_kin`).
    :param passive_lengths: optional (N,) total passive lengths, m (see :func:`single_seg_inv_kin`).
    :raises InvKinError: as :func:`single_seg_inv_kin`, also for a wrong shape.
    """
    p = np.asarray(points_base, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvKinError(None, f'expected (N, 3) points in arm_base, got shape {p.shape}')
    # to_sagittal's and out_of_plane's rotation as one product: (x_sag, y_sag, -z) of each point
    c, s = math.cos(gamma), math.sin(gamma)
    q = p @ np.array(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, -1.0)))
    planar = q[:, ::2]
    k, ln, th = single_seg_inv_kin(planar, theta0, max_lengths, passive_lengths)
    return SagittalEstimate(k, ln, th, q[:, 1], planar)
