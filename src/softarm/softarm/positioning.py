"""Algorithm 5's policy without ROS: what the ``positioner`` node decides (Sec. 6.3).

* :func:`sagittal_target` — a 3-D goal's sagittal plane angle γ and the goal in that plane
  (planar ``(x, y) = (x_sag, −z_sag)``, m), which :func:`softarm.ik.inverse_kin` solves.
* :func:`stage_angle_within` — which stage angle turns the arm into that plane. The stage turns
  the arm (and the tubing through it) about ``arm_base`` +z; every angle γ + 2πk points the arm
  the same way, and choosing the one nearest the current angle each time winds the stage (twelve
  goals 120° apart end at 1440°). It chooses among the equivalents inside the stage's allowed
  range ``[min_angle, max_angle]`` (``StageState.min_angle/max_angle``), nearest the current
  angle, so that no sequence of goals ever leaves the range.
* :class:`ApproachMonitor` — when the approach loop ends: at the goal, at the iteration limit,
  or when the tip stops getting closer (contact).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

__all__ = ['StageLimitError', 'stage_range', 'stage_angle_within', 'sagittal_target',
           'ApproachMonitor']

TWO_PI = 2.0 * math.pi
_SNAP = 1e-9
"""rad: an equivalent angle this close outside a closed bound is the bound (rounding of γ + 2πk)."""


class StageLimitError(ValueError):
    """No angle equivalent to the goal's is inside the stage's range, or the range is invalid."""


def stage_range(min_angle: float, max_angle: float) -> tuple[float, float, bool]:
    """The allowed stage angles, rad: ``(lo, hi, lo_open)``.

    Both limits 0 (a ``StageState`` publisher that does not set them) means (−π, π]: one turn,
    open at −π so that every direction has exactly one angle. Otherwise ``[min_angle, max_angle]``.

    :raises StageLimitError: for a non-finite range or ``min_angle > max_angle``.
    """
    if min_angle == 0.0 and max_angle == 0.0:
        return -math.pi, math.pi, True
    if not (math.isfinite(min_angle) and math.isfinite(max_angle)) or min_angle > max_angle:
        raise StageLimitError(f'invalid stage range [{min_angle:g}, {max_angle:g}] rad')
    return float(min_angle), float(max_angle), False


def stage_angle_within(gamma: float, current: float, min_angle: float = 0.0,
                       max_angle: float = 0.0) -> float:
    """The stage angle equivalent to ``gamma`` (mod 2π) inside the stage's range, nearest ``current``.

    :param gamma: the goal's sagittal plane angle, rad (any multiple of 2π).
    :param current: the stage's angle now, rad (it may be outside the range: the choice is
        inside all the same, which unwinds a wound stage).
    :param min_angle: lowest allowed angle, rad. :param max_angle: highest, rad (both 0: (−π, π]).
    :return: ``gamma + 2πk`` for the integer k that puts it inside and nearest ``current``
        (within 1e-9 rad of that value: a result at a bound is the bound itself).
    :raises StageLimitError: when no equivalent angle is inside (a range narrower than a turn),
        or for non-finite input or an invalid range.
    """
    lo, hi, lo_open = stage_range(min_angle, max_angle)
    if not (math.isfinite(gamma) and math.isfinite(current)):
        raise StageLimitError(f'stage angle: goal {gamma!r} rad and current {current!r} rad must be finite')
    # the equivalents inside form one progression from `first` to `last` (None: none there)
    first = last = None
    k = math.ceil((lo - gamma) / TWO_PI)
    for a in (gamma + TWO_PI * (k - 1), gamma + TWO_PI * k, gamma + TWO_PI * (k + 1)):
        if not lo_open and lo - _SNAP <= a < lo:
            a = lo
        if a > lo or (a == lo and not lo_open):
            first = a
            break
    k = math.floor((hi - gamma) / TWO_PI)
    for a in (gamma + TWO_PI * (k + 1), gamma + TWO_PI * k, gamma + TWO_PI * (k - 1)):
        if hi < a <= hi + _SNAP:
            a = hi
        if a <= hi:
            last = a
            break
    if first is None or last is None or first > hi or last < first:
        raise StageLimitError(f'no stage angle equivalent to {gamma:.4f} rad is inside '
                              f'{"(" if lo_open else "["}{lo:.4f}, {hi:.4f}] rad')
    nearest = gamma + TWO_PI * round((current - gamma) / TWO_PI)   # nearest of all equivalents
    if nearest < first or (lo_open and nearest <= lo):
        return first
    if nearest > last:
        return last
    return nearest


def sagittal_target(target: ArrayLike, gamma_now: float = 0.0) -> tuple[float, float, float]:
    """The stage angle for a 3-D goal and the goal in that sagittal plane.

    γ = atan2(y, x) over the full circle (the printed arctan(y/x) loses the quadrant: a goal at
    −x would be turned toward +x), then moved by a multiple of 2π to the value nearest the
    current stage angle so that the stage never turns more than π (:func:`stage_angle_within`
    then keeps it inside the stage's range). A goal on the z axis keeps the current angle.

    :param target: (3,) goal in ``arm_base``, m.
    :param gamma_now: current stage angle, rad.
    :return: ``(gamma rad, x planar m (≥ 0), y planar m = −z)``.
    """
    x, y, z = (float(v) for v in np.asarray(target, dtype=float).reshape(3))
    r = math.hypot(x, y)
    if r < 1e-12:
        return float(gamma_now), 0.0, -z
    g = math.atan2(y, x)
    g += 2.0 * math.pi * round((gamma_now - g) / (2.0 * math.pi))
    return g, r, -z


@dataclass
class ApproachMonitor:
    """When to stop Algorithm 5's loop: at the goal, at the iteration limit, or on no progress.

    The paper repeats until the tip is within ε of the goal (Sec. 6.3.1); when the tip touches an
    object it stops approaching (Fig. 27b) and the loop would never end, so it also ends after
    ``stall_iterations`` consecutive iterations that bring the tip less than ``min_progress``
    closer.

    :ivar tolerance: ε, m. :ivar max_iterations: plans allowed.
    :ivar min_progress: m per iteration. :ivar stall_iterations: iterations without progress.
    """

    tolerance: float
    max_iterations: int
    min_progress: float = 5e-4
    stall_iterations: int = 2
    distances: list = field(default_factory=list)

    def update(self, distance: float) -> tuple[str | None, str]:
        """Record the distance after an iteration (or before the first).

        :return: ``(outcome, reason)``, outcome one of ``None`` (continue), ``'reached'``,
            ``'iterations'``, ``'stalled'``.
        """
        self.distances.append(float(distance))
        iters = len(self.distances) - 1
        if distance <= self.tolerance:
            return 'reached', (f'reached: {distance * 1e3:.2f} mm from the goal after {iters} '
                               f'iteration(s) (tolerance {self.tolerance * 1e3:.2f} mm)')
        if iters >= self.stall_iterations:
            recent = self.distances[-self.stall_iterations - 1:]
            if all(b > a - self.min_progress for a, b in zip(recent[:-1], recent[1:])):
                why = ('contact?' if distance <= min(recent) + self.min_progress
                       else 'moving away: the shapes planned are not being reached')
                return 'stalled', (f'stopped approaching ({why}): {distance * 1e3:.2f} mm from '
                                   f'the goal, less than {self.min_progress * 1e3:.2f} mm closer in '
                                   f'each of the last {self.stall_iterations} iteration(s)')
        if iters >= self.max_iterations:
            return 'iterations', (f'iteration limit {self.max_iterations} reached: '
                                  f'{distance * 1e3:.2f} mm from the goal')
        return None, ''
