"""Piecewise-constant-curvature (PCC) kinematics: eqs. 16–20, Webster–Jones, Algorithm 4.

Marchese & Rus (2016), Secs. 1.2.1, 3.3.5 and 6.2.1 (Algorithm 4, from Marchese et al. 2014b).

Frames and signs (ARCHITECTURE.md, "Frames, units, signs"):

* ``arm_base``: origin at the base connector's centre, +z along the straight arm (down for the
  hanging arm); the rotary stage turns the arm about z by γ.
* A segment bends in its x–z plane by θ = κL; positive θ turns the tangent from +z toward +x,
  as ``R_y(θ/2)`` in eq. 16.
* Planar coordinates (Algorithm 4) are ``(x, y) = (x_sag, −z_sag)`` in the sagittal plane
  (``arm_base`` turned by ``R_z(−γ)``); the tangent angle is measured from planar +x, the hanging
  arm has θ₀ = 3π/2, positive κ increases the tangent angle. Angles are *not* wrapped.
* ``passive_length(s)`` are the **total** passive lengths per segment (as
  :attr:`softarm.arm.ArmSpec.passive_lengths`): half sits straight before the arc, half after,
  i.e. eq. 16's ``L_P = passive_length / 2``.

Numerics: every arc is :func:`softarm.arc.planar_arc`, the chord ``L·sinc(θ/2)`` leaving at the
mid angle ``φ₀ + θ/2`` (eq. 17's ``d(θ) = (2L/θ) sin(θ/2)`` without its 0/0), evaluated by numpy
for arrays and by ``math`` for one configuration: ``sin(u)/u`` is exact to a few ulp for every
``u ≠ 0`` and its limit 1 is used at ``u == 0`` only, so nothing changes near κ = 0 (see
:mod:`softarm.arc`). ``(1 − cos u)/u`` is written as ``sin(u/2)·sinc(u/2)`` for the same reason.
There is no cancellation of ``sin θ − sin θ₀`` (Algorithm 4 as printed divides that difference
by κ). Results are finite for every finite κ, including bend angles at and beyond a full turn.

Shapes: functions named ``*_batch`` broadcast over leading axes (``kappa`` of shape ``(..., N)``);
the others take one configuration.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np
from numpy.typing import ArrayLike

from softarm import arc
from softarm.arc import MATH, NUMPY, planar_arc

__all__ = [
    'THETA0_HANGING', 'arc_point', 'sinc', 'versinc', 'chord_length', 'rot_x', 'rot_y', 'rot_z', 'trans',
    'segment_transform', 'segment_transform_batch', 'segment_point_transform', 'arm_transform',
    'arm_frames', 'arm_frames_batch', 'webster_jones_transform', 'planar_forward',
    'planar_frames_batch', 'planar_endpoints', 'planar_endpoints_batch', 'planar_tip',
    'planar_tip_batch', 'planar_backbone', 'planar_backbone_batch', 'planar_to_base',
    'endpoints_3d', 'endpoints_3d_batch', 'backbone_3d',
]

#: Planar tangent angle of the hanging arm's base (Algorithm 4's θ₀; Sec. 6.2.4: 3π/2), rad.
THETA0_HANGING = 1.5 * math.pi


# --------------------------------------------------------------------------------------------
# scalar building blocks
# --------------------------------------------------------------------------------------------
def sinc(u: ArrayLike) -> np.ndarray:
    """Unnormalised sinc, ``sin(u)/u`` with the value 1 at ``u = 0``; elementwise.

    Accurate to a few ulp for every finite ``u`` (no series switch: ``sin(u) == u`` exactly
    in floating point for ``|u| < 1.5e-8``, so the quotient is exactly 1 there).

    :param u: angle(s), rad, any shape.
    :return: same shape, dimensionless.
    """
    return arc.sinc(u)


def versinc(u: ArrayLike) -> np.ndarray:
    """``(1 − cos u)/u`` computed as ``sin(u/2)·sinc(u/2)`` (no cancellation); 0 at ``u = 0``.

    :param u: angle(s), rad, any shape.
    :return: same shape, dimensionless.
    """
    h = 0.5 * np.asarray(u, dtype=float)
    return np.sin(h) * sinc(h)


def chord_length(theta: ArrayLike, length: ArrayLike) -> np.ndarray:
    """Chord of an arc of length ``length`` and bend angle ``theta``: eq. 17, ``L·sinc(θ/2)``.

    :param theta: bend angle(s) θ = κL, rad.
    :param length: arc length(s) L, m (broadcast with ``theta``).
    :return: chord length(s) d(θ), m (signed only if ``length`` is negative).
    """
    return np.asarray(length, dtype=float) * sinc(0.5 * np.asarray(theta, dtype=float))


def rot_x(a: float) -> np.ndarray:
    """(4,4) homogeneous rotation about x by ``a`` rad."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def rot_y(a: float) -> np.ndarray:
    """(4,4) homogeneous rotation about y by ``a`` rad (turns +z toward +x for ``a > 0``)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s, 0], [0, 1.0, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])


def rot_z(a: float) -> np.ndarray:
    """(4,4) homogeneous rotation about z by ``a`` rad."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])


def trans(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    """(4,4) homogeneous translation by (x, y, z) m."""
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


# --------------------------------------------------------------------------------------------
# 3-D transforms: eqs. 16, 19, 20 and Webster & Jones (2010)
# --------------------------------------------------------------------------------------------
def segment_transform_batch(gamma: ArrayLike, theta: ArrayLike, length: ArrayLike,
                            passive_length: ArrayLike = 0.0) -> np.ndarray:
    """Eq. 16 for many segments at once (arguments broadcast together to shape ``S``).

    ``S_tip^base = R_z(γ) T_z(P/2) R_y(θ/2) T_z(d(θ)) R_y(θ/2) T_z(P/2)`` with
    ``d(θ) = L·sinc(θ/2)`` (eq. 17, exact; eq. 18's fitted approximation is not used) and
    ``P = passive_length`` the total passive length (eq. 16's ``L_P = P/2``). In closed form the
    rotation is ``R_z(γ) R_y(θ)`` and the position
    ``R_z(γ)·[d sin(θ/2) + (P/2) sin θ, 0, P/2 + d cos(θ/2) + (P/2) cos θ]``.

    :param gamma: rotation of the bending plane about the segment's base z axis, rad.
    :param theta: bend angle θ = κL, rad.
    :param length: actuated arc length L, m.
    :param passive_length: total passive length P, m (half at each end).
    :return: ``S + (4, 4)`` homogeneous transforms, base frame → tip frame, m.
    """
    g, th, L, P = np.broadcast_arrays(*(np.asarray(a, dtype=float)
                                        for a in (gamma, theta, length, passive_length)))
    cg, sg = np.cos(g), np.sin(g)
    ct, st = np.cos(th), np.sin(th)
    # position in the bending plane (before R_z(γ)): along z, then the arc (tangent +z at angle
    # 0, turning toward +x), then along the tip's z
    dz, dx = planar_arc(0.0, th, L)
    hp = 0.5 * P
    px = dx + hp * st
    pz = hp + dz + hp * ct
    T = np.zeros(g.shape + (4, 4))
    T[..., 0, 0] = cg * ct
    T[..., 0, 1] = -sg
    T[..., 0, 2] = cg * st
    T[..., 1, 0] = sg * ct
    T[..., 1, 1] = cg
    T[..., 1, 2] = sg * st
    T[..., 2, 0] = -st
    T[..., 2, 2] = ct
    T[..., 0, 3] = cg * px
    T[..., 1, 3] = sg * px
    T[..., 2, 3] = pz
    T[..., 3, 3] = 1.0
    return T


def segment_transform(gamma: float, theta: float, length: float,
                      passive_length: float = 0.0) -> np.ndarray:
    """Eq. 16: one segment's base → tip transform; see :func:`segment_transform_batch`.

    :param gamma: bending-plane rotation about the base z axis, rad.
    :param theta: bend angle θ = κL, rad (any finite value, 0 and beyond 2π included).
    :param length: actuated arc length L, m.
    :param passive_length: total passive length, m (half before, half after the arc).
    :return: (4, 4) homogeneous transform, m.
    """
    g, th, L, P = float(gamma), float(theta), float(length), float(passive_length)
    cg, sg, ct, st = math.cos(g), math.sin(g), math.cos(th), math.sin(th)
    dz, dx = planar_arc(0.0, th, L, MATH)
    hp = 0.5 * P
    px = dx + hp * st
    pz = hp + dz + hp * ct
    return np.array([[cg * ct, -sg, cg * st, cg * px],
                     [sg * ct, cg, sg * st, sg * px],
                     [-st, 0.0, ct, pz],
                     [0.0, 0.0, 0.0, 1.0]])


def segment_point_transform(gamma: ArrayLike, kappa: ArrayLike, s: ArrayLike,
                            passive_length: ArrayLike = 0.0) -> np.ndarray:
    """Eq. 19: the frame at arc length ``s`` into the curved region, from the segment base.

    ``S_s^base = R_z(γ) T_z(P/2) R_y(κs/2) T_z(d(κs)) R_y(κs/2)`` with ``d = s·sinc(κs/2)``
    (only the leading half of the passive length is passed).

    :param gamma: bending-plane rotation about the base z axis, rad.
    :param kappa: curvature, 1/m.
    :param s: arc length into the curved region, m.
    :param passive_length: total passive length P of the segment, m.
    :return: ``broadcast shape + (4, 4)``.
    """
    kappa = np.asarray(kappa, dtype=float)
    s = np.asarray(s, dtype=float)
    P = np.asarray(passive_length, dtype=float)
    # leading half only: T(P/2)·arc  ==  eq. 16 with passive P/2 in front and 0 behind
    T = segment_transform_batch(gamma, kappa * s, s, 0.0)
    lead = np.zeros(np.broadcast(kappa, s, P, np.asarray(gamma, dtype=float)).shape + (4, 4))
    lead[...] = np.eye(4)
    lead[..., 2, 3] = 0.5 * P
    # R_z(γ) T_z(P/2) R_z(−γ) is the same translation along z: rotations about z keep z.
    return lead @ T


def arm_frames_batch(gammas: ArrayLike, thetas: ArrayLike, lengths: ArrayLike,
                     passive_lengths: Optional[ArrayLike] = None) -> np.ndarray:
    """Eq. 20's partial products for many configurations: every segment's tip frame.

    :param gammas: ``(..., N)`` each γᵢ relative to the previous segment's tip frame, rad.
    :param thetas: ``(..., N)`` bend angles, rad.
    :param lengths: ``(..., N)`` (or broadcastable) actuated lengths, m.
    :param passive_lengths: ``(..., N)`` total passive lengths, m; ``None`` = 0.
    :return: ``(..., N + 1, 4, 4)``: index 0 is the identity (``arm_base``), index n the tip of
        segment n (1-based), all in ``arm_base``.
    """
    P = 0.0 if passive_lengths is None else passive_lengths
    S = segment_transform_batch(gammas, thetas, lengths, P)
    if S.ndim < 3:
        raise ValueError(f'arm_frames_batch: expected (..., N) inputs, got shape {S.shape[:-2]}')
    n = S.shape[-3]
    out = np.empty(S.shape[:-3] + (n + 1, 4, 4))
    out[..., 0, :, :] = np.eye(4)
    for i in range(n):
        out[..., i + 1, :, :] = out[..., i, :, :] @ S[..., i, :, :]
    return out


def arm_frames(gammas: ArrayLike, thetas: ArrayLike, lengths: ArrayLike,
               passive_lengths: Optional[ArrayLike] = None) -> np.ndarray:
    """(N+1, 4, 4): base and every segment's tip frame in ``arm_base``; see :func:`arm_frames_batch`."""
    return arm_frames_batch(np.atleast_1d(gammas), np.atleast_1d(thetas), np.atleast_1d(lengths),
                            None if passive_lengths is None else np.atleast_1d(passive_lengths))


def arm_transform(gammas: ArrayLike, thetas: ArrayLike, lengths: ArrayLike,
                  passive_lengths: Optional[ArrayLike] = None) -> np.ndarray:
    """Eq. 20: ``M_tipN^base = S(γ₁, θ₁) S(γ₂, θ₂) ⋯ S(γ_N, θ_N)``.

    :param gammas: (N,) γᵢ relative to the previous segment's tip frame, rad (for a sagittal
        arm: ``[γ, 0, …, 0]``).
    :param thetas: (N,) bend angles θᵢ = κᵢLᵢ, rad.
    :param lengths: (N,) actuated lengths, m.
    :param passive_lengths: (N,) total passive lengths, m; ``None`` = 0 (Fig. 16's L_P → 0).
    :return: (4, 4) ``arm_base`` → tip of segment N.
    """
    return arm_frames(gammas, thetas, lengths, passive_lengths)[-1]


def webster_jones_transform(kappa: ArrayLike, phi: ArrayLike, ell: ArrayLike) -> np.ndarray:
    """The robot-independent arc transform of Webster & Jones (2010) (Sec. 1.2.1), batched.

    Arc parameters (κ, φ, ℓ): curvature κ [1/m], bending-plane angle φ about the base z [rad],
    arc length ℓ [m]. With u = κℓ::

        T = [[cosφ cos u, −sinφ, cosφ sin u, cosφ (1 − cos u)/κ],
             [sinφ cos u,  cosφ, sinφ sin u, sinφ (1 − cos u)/κ],
             [   −sin u,     0,      cos u,        sin u / κ     ],
             [        0,     0,          0,            1         ]]

    where ``sin u/κ`` and ``(1 − cos u)/κ`` are the arc's advance and offset in its bending plane,
    :func:`softarm.arc.planar_arc` (stable at κ = 0). It is eq. 16 with ``γ = φ``, ``θ = κℓ`` and
    no passive length (tested).

    :return: ``broadcast shape + (4, 4)``.
    """
    k, p, l = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (kappa, phi, ell)))
    u = k * l
    cu, su, cp, sp = np.cos(u), np.sin(u), np.cos(p), np.sin(p)
    along, r = planar_arc(0.0, u, l)
    T = np.zeros(k.shape + (4, 4))
    T[..., 0, :] = np.stack([cp * cu, -sp, cp * su, cp * r], axis=-1)
    T[..., 1, :] = np.stack([sp * cu, cp, sp * su, sp * r], axis=-1)
    T[..., 2, :] = np.stack([-su, np.zeros_like(u), cu, along], axis=-1)
    T[..., 3, 3] = 1.0
    return T


# --------------------------------------------------------------------------------------------
# planar kinematics: Algorithm 4 (forwardKin) and friends
# --------------------------------------------------------------------------------------------
def arc_point(x0: float, y0: float, phi0: float, kappa: float, s: float,
              xp=MATH) -> tuple[float, float, float]:
    """One planar arc step: in pure Python floats by default (no numpy), for scalar hot loops.

    The arc :func:`softarm.arc.planar_arc`: chord ``s·sinc(κs/2)`` at the mid angle.

    :param x0: start x, m.
    :param y0: start y, m.
    :param phi0: start tangent angle, rad.
    :param kappa: curvature, 1/m.
    :param s: arc length, m.
    :param xp: backend (:data:`softarm.arc.NUMPY` for arrays, broadcast).
    :return: ``(x, y, phi)`` at the end of the arc, m, m, rad.
    """
    u = kappa * s
    dx, dy = planar_arc(phi0, u, s, xp)
    return x0 + dx, y0 + dy, phi0 + u


def _segment_at(x, y, phi, kappa, L, P, sigma):
    """Point at parameter σ ∈ [0, L + P] along a segment: straight P/2, arc L, straight P/2."""
    hp = 0.5 * P
    s1 = np.clip(sigma, 0.0, hp)
    s2 = np.clip(sigma - hp, 0.0, L)
    s3 = np.clip(sigma - hp - L, 0.0, hp)
    x, y, phi = arc_point(x, y, phi, 0.0 * kappa, s1, NUMPY)
    x, y, phi = arc_point(x, y, phi, kappa, s2, NUMPY)
    x, y, phi = arc_point(x, y, phi, 0.0 * kappa, s3, NUMPY)
    return x, y, phi


def _segment_step(start, end, theta, length, passive, xp):
    """``(dx, dy)`` over one segment: ``P/2`` straight along the start tangent, the arc, ``P/2``
    along the end tangent (``end = start + theta``, passed as the caller summed it), m."""
    dx, dy = planar_arc(start, theta, length, xp)
    if passive is not None:
        hp = 0.5 * passive
        dx = dx + hp * (xp.cos(start) + xp.cos(end))
        dy = dy + hp * (xp.sin(start) + xp.sin(end))
    return dx, dy


def _prep(kappa: ArrayLike, lengths: ArrayLike, passive_lengths: Optional[ArrayLike]):
    k = np.asarray(kappa, dtype=float)
    if k.ndim < 1:
        raise ValueError(f'kappa must have a segment axis (..., N), got shape {k.shape}')
    L = np.broadcast_to(np.asarray(lengths, dtype=float), k.shape)
    P = np.broadcast_to(np.asarray(0.0 if passive_lengths is None else passive_lengths,
                                   dtype=float), k.shape)
    return k, L, P


def planar_frames_batch(kappa: ArrayLike, lengths: ArrayLike,
                        theta0: ArrayLike = THETA0_HANGING,
                        passive_lengths: Optional[ArrayLike] = None) -> np.ndarray:
    """Planar pose at the base and at the end of every segment, for many configurations.

    Vectorised over segments too: start angles are ``θ₀ + cumsum(κL)`` (sequential sums, as
    Algorithm 4's recursion), each segment contributes its chord ``L·sinc(κL/2)`` at its mid
    angle plus, with passive lengths, ``P/2`` straight along its start and end tangents.

    :param kappa: ``(..., N)`` signed curvatures, 1/m.
    :param lengths: ``(N,)`` or ``(..., N)`` actuated arc lengths, m.
    :param theta0: base tangent angle, rad, scalar or shape ``(...)``.
    :param passive_lengths: total passive lengths (straight, half at each end), m; ``None`` = 0.
    :return: ``(..., N + 1, 3)`` rows ``[x, y, θ]`` (m, m, rad): row 0 is the base ``(0, 0, θ₀)``,
        row n the end of segment n (1-based), in planar sagittal coordinates.
    """
    k = np.asarray(kappa, dtype=float)
    if k.ndim < 1:
        raise ValueError(f'kappa must have a segment axis (..., N), got shape {k.shape}')
    L = np.asarray(lengths, dtype=float)
    u = k * L
    lead = u.shape[:-1]
    out = np.empty(lead + (u.shape[-1] + 1, 3))
    t0 = np.asarray(theta0, dtype=float)[..., None]
    out[..., 0, 0:2] = 0.0
    out[..., 0, 2] = t0[..., 0]
    ang = out[..., 1:, 2]
    np.cumsum(u, axis=-1, out=ang)
    ang += t0                                   # end tangent of every segment
    start = out[..., :-1, 2]                    # start tangent = previous end tangent (exactly)
    P = None if passive_lengths is None else np.asarray(passive_lengths, dtype=float)
    dx, dy = _segment_step(start, ang, u, L, P, NUMPY)
    np.cumsum(dx, axis=-1, out=out[..., 1:, 0])
    np.cumsum(dy, axis=-1, out=out[..., 1:, 1])
    return out


def _frames_py(kappa: ArrayLike, lengths: ArrayLike, theta0: float,
               passive_lengths: Optional[ArrayLike]) -> list[tuple[float, float, float]]:
    """One configuration in pure Python floats (the arc and the passive ends of
    :func:`planar_frames_batch`): for small N numpy's per-call overhead would dominate."""
    k = np.asarray(kappa, dtype=float)
    if k.ndim != 1:
        raise ValueError(f'kappa must have shape (N,), got {k.shape}')
    n = k.shape[0]
    L = np.broadcast_to(np.asarray(lengths, dtype=float), (n,)).tolist()
    P = None if passive_lengths is None else \
        np.broadcast_to(np.asarray(passive_lengths, dtype=float), (n,)).tolist()
    x = y = 0.0
    phi = float(theta0)
    out = [(x, y, phi)]
    for i, ki in enumerate(k.tolist()):
        u = ki * L[i]
        end = phi + u
        dx, dy = _segment_step(phi, end, u, L[i], None if P is None else P[i], MATH)
        x, y, phi = x + dx, y + dy, end
        out.append((x, y, phi))
    return out


def planar_forward(kappa: ArrayLike, lengths: ArrayLike, i: int, s: ArrayLike,
                   theta0: float = THETA0_HANGING):
    """Algorithm 4 (forwardKin): the planar pose at arc length ``s`` on segment ``i``.

    Printed as ``θ = θᵢ(0) + κᵢs``, ``x = xᵢ(0) + (sin θ − sin θᵢ(0))/κᵢ``,
    ``y = yᵢ(0) + (cos θᵢ(0) − cos θ)/κᵢ``, recursively from the base; evaluated here as the
    chord ``s·sinc(κᵢs/2)`` at the mid angle (identical, and exact at κ = 0). Passive lengths
    are 0 (Fig. 16's L_P → 0).

    :param kappa: (N,) signed curvatures, 1/m.
    :param lengths: (N,) arc lengths, m.
    :param i: segment, 1-based; ``i = 0`` returns the base ``(0, 0, θ₀)`` whatever ``s``.
    :param s: arc length along segment i, m (scalar or array; values outside [0, Lᵢ] extend
        the arc).
    :param theta0: base tangent angle, rad (hanging arm 3π/2).
    :return: ``(x, y, theta)`` — floats for scalar ``s``, else arrays of ``s``'s shape; m, m, rad.
    :raises ValueError: for ``i`` outside ``0..N``.
    """
    k = np.atleast_1d(np.asarray(kappa, dtype=float))
    n = k.shape[-1]
    if not 0 <= int(i) <= n or int(i) != i:
        raise ValueError(f'planar_forward: segment index i must be an integer in 0..{n}, got {i!r}')
    i = int(i)
    s_arr = np.asarray(s, dtype=float)
    if i == 0:
        res = (np.zeros_like(s_arr), np.zeros_like(s_arr), np.full_like(s_arr, float(theta0)))
    else:
        start = _frames_py(k[:i - 1], np.broadcast_to(lengths, k.shape)[:i - 1], theta0, None)[-1]
        res = arc_point(start[0], start[1], start[2], k[i - 1], s_arr, NUMPY)
        res = tuple(np.broadcast_to(r, s_arr.shape) for r in res)
    if s_arr.ndim == 0:
        return tuple(float(r) for r in res)
    return tuple(np.array(r) for r in res)


def planar_endpoints_batch(kappa: ArrayLike, lengths: ArrayLike, theta0: ArrayLike = THETA0_HANGING,
                           passive_lengths: Optional[ArrayLike] = None) -> np.ndarray:
    """``(..., N, 2)`` planar end point of every segment (base point excluded), m."""
    return planar_frames_batch(kappa, lengths, theta0, passive_lengths)[..., 1:, :2]


def planar_endpoints(kappa: ArrayLike, lengths: ArrayLike, theta0: float = THETA0_HANGING,
                     passive_lengths: Optional[ArrayLike] = None) -> np.ndarray:
    """(N, 2) planar end point ``(x, y)`` of every segment, m (the estimator's input).

    :param kappa: (N,) signed curvatures, 1/m.
    :param lengths: (N,) actuated arc lengths, m.
    :param theta0: base tangent angle, rad.
    :param passive_lengths: (N,) total passive lengths, m; ``None`` = 0.
    :return: (N, 2), m.
    """
    if np.ndim(theta0) == 0 and np.ndim(kappa) <= 1:
        return np.array(_frames_py(np.atleast_1d(kappa), lengths, theta0, passive_lengths)[1:])[:, :2]
    return planar_endpoints_batch(np.atleast_1d(kappa), lengths, theta0, passive_lengths)


def planar_tip_batch(kappa: ArrayLike, lengths: ArrayLike, theta0: ArrayLike = THETA0_HANGING,
                     passive_lengths: Optional[ArrayLike] = None) -> np.ndarray:
    """``(..., 3)`` tip pose ``[x, y, θ]`` (m, m, rad) for many configurations."""
    return planar_frames_batch(kappa, lengths, theta0, passive_lengths)[..., -1, :]


def planar_tip(kappa: ArrayLike, lengths: ArrayLike, theta0: float = THETA0_HANGING,
               passive_lengths: Optional[ArrayLike] = None) -> tuple[float, float, float]:
    """Tip pose ``(x, y, theta)`` of the arm, m, m, rad (= ``planar_forward(κ, L, N, L_N)``)."""
    if np.ndim(theta0) == 0 and np.ndim(kappa) <= 1:
        return _frames_py(np.atleast_1d(kappa), lengths, theta0, passive_lengths)[-1]
    t = planar_tip_batch(np.atleast_1d(kappa), lengths, theta0, passive_lengths)
    return float(t[0]), float(t[1]), float(t[2])


def planar_backbone_batch(kappa: ArrayLike, lengths: ArrayLike, points_per_segment: int = 20,
                          theta0: ArrayLike = THETA0_HANGING,
                          passive_lengths: Optional[ArrayLike] = None) -> np.ndarray:
    """Points along the whole backbone for many configurations.

    :return: ``(..., 1 + N·points_per_segment, 3)`` rows ``[x, y, θ]``: the base, then for each
        segment ``points_per_segment`` points equally spaced in its whole length (passive
        parts included), the last one being the segment's end.
    """
    pps = int(points_per_segment)
    if pps < 1:
        raise ValueError(f'points_per_segment must be >= 1, got {points_per_segment!r}')
    k, L, P = _prep(kappa, lengths, passive_lengths)
    frames = planar_frames_batch(k, L, theta0, P)
    n = k.shape[-1]
    frac = np.arange(1, pps + 1) / pps                                  # (pps,)
    out = np.empty(k.shape[:-1] + (1 + n * pps, 3))
    out[..., 0, :] = frames[..., 0, :]
    for i in range(n):
        f = frames[..., i, :, None]                                       # (..., 3, 1)
        tot = (L[..., i] + P[..., i])[..., None]
        x, y, phi = _segment_at(f[..., 0, :], f[..., 1, :], f[..., 2, :], k[..., i, None],
                                L[..., i, None], P[..., i, None], tot * frac)
        sl = slice(1 + i * pps, 1 + (i + 1) * pps)
        out[..., sl, 0], out[..., sl, 1], out[..., sl, 2] = x, y, phi
    return out


def planar_backbone(kappa: ArrayLike, lengths: ArrayLike, points_per_segment: int = 20,
                    theta0: float = THETA0_HANGING,
                    passive_lengths: Optional[ArrayLike] = None) -> np.ndarray:
    """(1 + N·points_per_segment, 3) backbone ``[x, y, θ]`` for plotting; see the batch form."""
    return planar_backbone_batch(np.atleast_1d(kappa), lengths, points_per_segment, theta0,
                                 passive_lengths)


def planar_to_base(points: ArrayLike, gamma: ArrayLike) -> np.ndarray:
    """Planar sagittal ``(x, y)`` → ``arm_base`` 3-D; the inverse of ``estimation.to_sagittal``.

    ``(x_sag, y_sag, z_sag) = (x, 0, −y)``, then ``R_z(γ)``.

    :param points: ``(..., 2)`` planar points, m.
    :param gamma: sagittal-plane angle, rad (scalar, or broadcast with ``points[..., 0]``).
    :return: ``(..., 3)`` in ``arm_base``, m.
    """
    p = np.asarray(points, dtype=float)
    g = np.asarray(gamma, dtype=float)
    x = p[..., 0]
    out = np.empty(np.broadcast(x, g).shape + (3,))
    out[..., 0] = x * np.cos(g)
    out[..., 1] = x * np.sin(g)
    out[..., 2] = -p[..., 1]
    return out


def endpoints_3d_batch(kappa: ArrayLike, lengths: ArrayLike, gamma: ArrayLike,
                       theta0: ArrayLike = THETA0_HANGING,
                       passive_lengths: Optional[ArrayLike] = None) -> np.ndarray:
    """``(..., N, 3)`` segment end points in ``arm_base`` for many configurations, m.

    :param gamma: scalar or ``(...)`` sagittal-plane angle per configuration, rad.
    """
    e = planar_endpoints_batch(kappa, lengths, theta0, passive_lengths)
    return planar_to_base(e, np.asarray(gamma, dtype=float)[..., None])


def endpoints_3d(kappa: ArrayLike, lengths: ArrayLike, gamma: float,
                 theta0: float = THETA0_HANGING,
                 passive_lengths: Optional[ArrayLike] = None) -> np.ndarray:
    """(N, 3) end of every segment in ``arm_base`` (what ``mocap/endpoints`` carries), m.

    The arm bends in the sagittal plane turned by γ (Fig. 16); for ``theta0 = 3π/2`` this
    equals eq. 20 with ``gammas = [γ, 0, …, 0]`` (tested).
    """
    return endpoints_3d_batch(np.atleast_1d(kappa), lengths, gamma, theta0, passive_lengths)


def backbone_3d(kappa: ArrayLike, lengths: ArrayLike, gamma: float, points_per_segment: int = 20,
                theta0: float = THETA0_HANGING,
                passive_lengths: Optional[ArrayLike] = None) -> np.ndarray:
    """(1 + N·points_per_segment, 3) backbone points in ``arm_base`` for plotting, m."""
    b = planar_backbone(kappa, lengths, points_per_segment, theta0, passive_lengths)
    return planar_to_base(b[:, :2], gamma)
