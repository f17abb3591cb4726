"""Realizable curvature trajectories: Algorithm 2's generateTraj (Marchese & Rus 2016, Sec. 5).

Per segment, a trapezoidal velocity profile from κ₀ to κ_f limited by ``kdot_max`` (κ̇_max)
and ``kddot_max`` (κ̈_max): accelerate at κ̈_max, cruise at κ̇_max, decelerate at κ̈_max; when
the move is too short to reach κ̇_max the profile is triangular with peak ``sqrt(|Δκ| κ̈_max)``
(Fig. 16(b)). Time ``t`` is relative to the trajectory's start (t = 0 at κ₀); before 0 the
position is κ₀, after ``t_final`` it is exactly κ_f, velocity and acceleration 0.

Initial velocity (not in the paper, which plans every goal from rest). A goal that preempts a
running one starts where that one's reference *is and how fast it moves*: ``kdot0`` = κ̇₀.
The profile is then the time-optimal one from (κ₀, κ̇₀) to (κ_f, 0) under |κ̈| ≤ κ̈_max and
|κ̇| ≤ κ̇_max — bang-coast-bang with at most one switch of the acceleration's sign:

* direction ``s`` = sign(κ_f − κ_stop), κ_stop = κ₀ + κ̇₀|κ̇₀| / (2 κ̈_max) the point where
  braking at once would stop. If κ̇₀ points away from the goal, or the goal is closer than the
  stopping distance, ``s`` is against κ̇₀: the profile brakes (past the goal, in the second
  case) and comes back.
* with u₀ = s κ̇₀ and D = s (κ_f − κ₀), the peak speed in direction s is
  ``v_p = min(κ̇_max, sqrt(κ̈_max D + u₀²/2))`` (the triangle: (v_p² − u₀²)/(2κ̈) + v_p²/(2κ̈) = D);
  phase 1 takes κ̇ from κ̇₀ to s v_p at ±κ̈_max (``t_ramp``), then a cruise at v_p
  (``t_cruise``, 0 for a triangle), then the deceleration to rest (v_p / κ̈_max).
* |κ̇₀| > κ̇_max (e.g. a goal with a lower limit preempts a fast one): phase 1 brakes at κ̈_max
  until |κ̇| = κ̇_max — the only place where the velocity limit is exceeded, and it is left as
  fast as the acceleration limit allows. Everywhere else |κ̇| ≤ κ̇_max, and |κ̈| ≤ κ̈_max always.

With κ̇₀ = 0 every formula reduces to the rest-to-rest one above, operation for operation, so
the result is the same bit for bit (``test_trajectory.py`` checks that against the original).

Switching condition — a discrepancy in the paper. Algorithm 2 as printed takes the triangular
branch when ``|κ_f − κ₀| < 2 (κ̇_max)² / κ̈_max``. Accelerating to κ̇_max and back down covers
``2 · (κ̇_max)²/(2 κ̈_max) = (κ̇_max)²/κ̈_max``, so the correct switch is
``|Δκ| < (κ̇_max)² / κ̈_max``. With the printed factor 2, moves with
``(κ̇_max)²/κ̈_max ≤ |Δκ| < 2 (κ̇_max)²/κ̈_max`` become triangles whose peak
``sqrt(|Δκ| κ̈_max)`` reaches up to ``√2 · κ̇_max``, i.e. they exceed the velocity limit by up to
41 %. This module uses the physically correct threshold (``test_trajectory.py`` checks both
the printed rule's overshoot and that this implementation never exceeds the limits).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

__all__ = ['TrapezoidalTrajectory', 'generate_traj', 'printed_switch_is_triangular']


def printed_switch_is_triangular(k0: ArrayLike, kf: ArrayLike, kdot_max: ArrayLike,
                                 kddot_max: ArrayLike) -> np.ndarray:
    """The switching condition exactly as printed in Algorithm 2 (kept to document the erratum).

    :return: bool array, True where the printed algorithm would plan a triangular profile.
    """
    dk = np.abs(np.asarray(kf, dtype=float) - np.asarray(k0, dtype=float))
    v = np.asarray(kdot_max, dtype=float)
    return dk < 2.0 * v * v / np.asarray(kddot_max, dtype=float)


@dataclass(frozen=True, eq=False)
class TrapezoidalTrajectory:
    """Per-segment trapezoidal/triangular curvature trajectories; all arrays (N,).

    :ivar k0: start curvature, 1/m.
    :ivar kf: goal curvature, 1/m.
    :ivar direction: sign ``s`` of the peak velocity: of ``kf − k0`` when starting from rest; against
        ``v0`` when the profile must brake past the goal and come back (0: nothing to do).
    :ivar v_peak: peak κ̇ in ``direction``, 1/(m s) (0 ≤ v_peak ≤ ``kdot_max``).
    :ivar accel: |κ̈| used, 1/(m s²) (= ``kddot_max``).
    :ivar t_ramp: duration of the first phase, s: κ̇ from ``v0`` to ``direction · v_peak``
        (accelerating, or braking when |v0| > ``kdot_max``).
    :ivar t_cruise: duration of the constant-velocity phase, s (0 for a triangle).
    :ivar t_final: end time of each segment's move, s.
    :ivar v0: initial κ̇, 1/(m s) (0: from rest, Algorithm 2 as printed). The final deceleration
        to rest takes ``v_peak / accel`` (= ``t_ramp`` from rest).
    """

    k0: np.ndarray
    kf: np.ndarray
    direction: np.ndarray
    v_peak: np.ndarray
    accel: np.ndarray
    t_ramp: np.ndarray
    t_cruise: np.ndarray
    t_final: np.ndarray
    v0: np.ndarray

    @property
    def duration(self) -> float:
        """``max(t_final)``, s: when the whole configuration has arrived."""
        return float(np.max(self.t_final)) if self.t_final.size else 0.0

    @property
    def triangular(self) -> np.ndarray:
        """(N,) bool: True where the move never reaches a cruise phase."""
        return self.t_cruise <= 0.0

    def _t(self, t: ArrayLike) -> np.ndarray:
        return np.asarray(t, dtype=float)[..., None]

    def _phase1(self) -> tuple[np.ndarray, np.ndarray]:
        """(u0, a1): initial velocity and phase-1 acceleration, both along ``direction``."""
        u0 = self.direction * self.v0 + 0.0                    # + 0.0: no -0.0 from rest
        return u0, np.sign(self.v_peak - u0) * self.accel

    def position(self, t: ArrayLike) -> np.ndarray:
        """κ_target(t), 1/m: ``(N,)`` for scalar t, ``(T..., N)`` for an array of times (s)."""
        if not isinstance(t, float):
            t = self._t(t)
        a, v, d = self.accel, self.v_peak, self.direction
        u0, a1 = self._phase1()
        t1, tf = self.t_ramp, self.t_final
        t2 = t1 + self.t_cruise
        acc = self.k0 + d * (u0 * t + 0.5 * a1 * np.square(t))
        cru = self.k0 + d * (0.5 * (u0 + v) * t1 + v * (t - t1))
        dec = self.kf - d * 0.5 * a * np.square(tf - t)
        out = np.where(t < t1, acc, np.where(t < t2, cru, dec))
        out = np.where(t <= 0.0, self.k0, out)
        return np.where(t >= tf, self.kf, out)

    def velocity(self, t: ArrayLike) -> np.ndarray:
        """κ̇(t), 1/(m s): shape as :meth:`position`; ``v0`` at 0, 0 before 0 and after ``t_final``."""
        t = self._t(t)
        a, v, d = self.accel, self.v_peak, self.direction
        u0, a1 = self._phase1()
        t1, tf = self.t_ramp, self.t_final
        t2 = t1 + self.t_cruise
        mag = np.where(t < t1, u0 + a1 * t, np.where(t < t2, v, a * (tf - t)))
        mag = np.clip(mag, np.minimum(u0, 0.0), np.maximum(u0, v))
        out = np.where(t <= 0.0, self.v0 + 0.0, d * mag)
        return np.where((t < 0.0) | (t >= tf), 0.0, out)

    def acceleration(self, t: ArrayLike) -> np.ndarray:
        """κ̈(t), 1/(m s²): ``±kddot_max`` on the ramps, 0 elsewhere (right-continuous)."""
        t = self._t(t)
        a, d = self.accel, self.direction
        _, a1 = self._phase1()
        t1, tf = self.t_ramp, self.t_final
        t2 = t1 + self.t_cruise
        out = np.where(t < t1, d * a1, np.where(t < t2, 0.0, -d * a))
        return np.where((t < 0.0) | (t >= tf), 0.0, out)


def generate_traj(k0: ArrayLike, kf: ArrayLike, kdot_max: ArrayLike,
                  kddot_max: ArrayLike, kdot0: ArrayLike = 0.0) -> TrapezoidalTrajectory:
    """Algorithm 2's generateTraj: a realizable trajectory from κ₀ to κ_f for every segment.

    :param k0: (N,) start curvatures, 1/m (scalars broadcast).
    :param kf: (N,) goal curvatures, 1/m.
    :param kdot_max: κ̇_max > 0, 1/(m s), scalar or (N,).
    :param kddot_max: κ̈_max > 0, 1/(m s²), scalar or (N,).
    :param kdot0: (N,) initial κ̇₀, 1/(m s) (default 0: from rest, the paper's case); the
        profile is the time-optimal one from (κ₀, κ̇₀) to (κ_f, 0) (module docstring).
    :return: :class:`TrapezoidalTrajectory`; ``position(t)`` starts at ``k0`` for t ≤ 0 and is
        exactly ``kf`` for ``t ≥ t_final``; velocity ``kdot0`` at 0; |κ̈| ≤ κ̈_max everywhere and
        |κ̇| ≤ κ̇_max everywhere except while braking from |κ̇₀| > κ̇_max.
        Zero-length moves from rest have ``t_final = 0``.
    :raises ValueError: non-finite input or limits that are not > 0.
    """
    k0, kf, vmax, amax, v0 = np.broadcast_arrays(*(np.atleast_1d(np.asarray(x, dtype=float))
                                                  for x in (k0, kf, kdot_max, kddot_max, kdot0)))
    for name, x in (('k0', k0), ('kf', kf), ('kdot_max', vmax), ('kddot_max', amax), ('kdot0', v0)):
        if not np.all(np.isfinite(x)):
            raise ValueError(f'generate_traj: {name} must be finite, got {x.tolist()}')
    for name, x in (('kdot_max', vmax), ('kddot_max', amax)):
        if not np.all(x > 0.0):
            raise ValueError(f'generate_traj: {name} must be > 0, got {x.tolist()}')
    v0 = v0 + 0.0                                        # -0.0 -> 0.0
    dk = kf - k0
    # direction of the peak velocity: towards the goal from where braking at once would stop
    with np.errstate(over='ignore'):   # a tiny kddot_max: an infinite stopping distance and t_f
        s = np.sign(dk - v0 * np.abs(v0) / (2.0 * amax))
    s = np.where(s == 0.0, np.sign(v0), s)               # exactly on the braking curve: brake
    u0 = s * v0 + 0.0                                    # initial velocity along s (< 0: brake first)
    dist = s * dk                                        # D (< 0 when it overshoots and returns)
    # Correct switch: triangle peak sqrt(D amax + u0^2/2) < vmax (see module docstring); from
    # rest that is |dk| < vmax^2 / amax. The radicand is > 0 by the choice of s.
    v = np.minimum(vmax, np.sqrt(np.maximum(dist * amax + 0.5 * np.square(u0), 0.0)))
    with np.errstate(invalid='ignore', divide='ignore', over='ignore'):
        t1 = np.abs(v - u0) / amax
        t3 = v / amax
        vs = np.where(v > 0.0, v, 1.0)
        # cruise = (D - phase-1 distance (u0 + v) t1 / 2 - deceleration distance v t3 / 2) / v
        tc = np.where(v > 0.0, np.maximum(dist / vs - (0.5 * (t1 + t3) + 0.5 * u0 * t1 / vs), 0.0), 0.0)
    tf = (t1 + t3) + tc
    return TrapezoidalTrajectory(k0=k0.copy(), kf=kf.copy(), direction=s, v_peak=v,
                                 accel=amax.copy(), t_ramp=t1, t_cruise=tc, t_final=tf,
                                 v0=v0)
