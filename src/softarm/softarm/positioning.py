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
* :func:`goal_point` — the end-effector goal of a request: target plus T_offset, validated.
* :func:`plan_shape` — the IK plan with the base at its measured curvature, the better of two
  starts (the minimal-strain branch whatever the warm start).
* :func:`plan_iteration` — one iteration's plan: aimed at the corrected goal, else the goal,
  else the nearest reachable tip, or the reason the goal is unreachable (the arm's limits in).
* :class:`ReplanGate` — the re-plan-mid-move rules: a base that moved by more than a threshold,
  no sooner than a minimum interval, and only once the base is at rest over a quiet window.
* :func:`steady_state_correction` — the target correction after a settled shape goal (the
  active segments' measured miss).
* :func:`shape_failure_is_fatal` — which ``arm/shape`` aborts end the goal.
* :class:`ArmLimits` — what the actuation delivers, from the statics model of the scene's
  gravity: the passive base's sag under a planned shape and the channel fills the shape needs
  against the rupture guard; :func:`plan_within_limits` plans with both (the planner's limits are
  the arm's, not only ``ArmSpec``'s curvature box).

Planar coordinates, units and frames are those of :mod:`softarm.ik` (m, 1/m, rad; segment 0 is
the passive base).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from softarm.ik import IKResult, inverse_kin, planar_tip_derivatives
from softarm.kinematics import planar_to_base

__all__ = ['ArmLimits', 'plan_within_limits', 'LimitedPlan', 'StageLimitError', 'stage_range', 'stage_angle_within', 'sagittal_target',
           'ApproachMonitor', 'GoalError', 'goal_point', 'tip_position', 'plan_shape',
           'IterationPlan', 'plan_iteration', 'ReplanGate', 'steady_state_correction',
           'shape_failure_is_fatal']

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


class GoalError(ValueError):
    """A ``arm/move_to_point`` request that cannot be served as given (the reason in the text)."""


def goal_point(target: ArrayLike, offset: ArrayLike, default_offset: ArrayLike) -> np.ndarray:
    """The end-effector goal: ``target`` plus T_offset (``moveToObject``), in ``arm_base``, m.

    :param target: (3,) the object's centre, m. :param offset: (3,) the request's T_offset, m;
        all zero means ``default_offset`` (the node's ``target_offset``).
    :raises GoalError: for a non-finite target or offset.
    """
    off = np.asarray(offset, dtype=float).reshape(3)
    if not np.any(off):
        off = np.asarray(default_offset, dtype=float).reshape(3)
    tgt = np.asarray(target, dtype=float).reshape(3)
    goal = tgt + off
    if not np.all(np.isfinite(goal)):
        raise GoalError(f'invalid goal: target and offset must be finite, got target '
                        f'{tgt.tolist()}, offset {off.tolist()}')
    return goal


def tip_position(kappa: ArrayLike, lengths: ArrayLike, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """The tip (Algorithm 4): planar ``(x, y)`` (2,) and in ``arm_base`` (3,), m.

    :param kappa: (N,) 1/m. :param lengths: (N,) m. :param gamma: stage angle, rad.
    """
    tip, _, _, _ = planar_tip_derivatives(kappa, lengths, hessian=False)
    return tip, planar_to_base(tip, gamma)


def plan_shape(goal_xy: ArrayLike, kappa_meas: ArrayLike, lengths: ArrayLike, kappa_bounds,
               kappa_init: ArrayLike | None = None) -> IKResult:
    """IK with the base at its measured curvature: the better of a solve warm-started from the
    measured configuration (or ``kappa_init``'s active part) and, when that one succeeds, one
    from the IK's own start.

    The IK is a local solver and the minimal-strain problem has more than one local minimum (an
    S-shaped branch beside the C): warm-started from a shape met mid-move it can settle on the
    strained branch, and successive plans would jump between branches. The lower objective of
    the two keeps every plan the minimal-strain one; an unreachable goal stays one solve.

    :param goal_xy: (2,) planar goal, m. :param kappa_meas: (N,) measured curvature, 1/m (its
        base, index 0, is held). :param lengths: (N,) m. :param kappa_bounds: ``(lo, hi)`` (N,).
    :param kappa_init: (N,) or None, the warm start's active curvatures, 1/m.
    """
    kappa_meas = np.asarray(kappa_meas, dtype=float)
    init = kappa_meas if kappa_init is None else np.concatenate(
        [kappa_meas[:1], np.asarray(kappa_init, dtype=float)[1:]])
    args = (float(goal_xy[0]), float(goal_xy[1]), float(kappa_meas[0]), lengths)
    warm = inverse_kin(*args, kappa_bounds=kappa_bounds, kappa_init=init)
    if not warm.success:
        return warm           # it has tried the IK's own seeds already
    cold = inverse_kin(*args, kappa_bounds=kappa_bounds)
    return cold if cold.success and cold.objective < warm.objective else warm


@dataclass
class IterationPlan:
    """One iteration's plan (:func:`plan_iteration`).

    :ivar plan: the IK result. :ivar aim: (2,) the planar point aimed at, m.
    :ivar correction: (2,) the target correction in use (zeroed when dropped), m.
    :ivar unreachable: the reason the goal ends, or None. :ivar nearest: True when the plan is
        the nearest reachable tip of a goal just outside the envelope.
    :ivar base: the base curvature the plan assumes, 1/m.
    """

    plan: IKResult
    aim: np.ndarray
    correction: np.ndarray
    unreachable: str | None = None
    nearest: bool = False
    base: float = math.nan


def plan_iteration(goal_xy: ArrayLike, correction: ArrayLike, kappa_meas: ArrayLike, lengths: ArrayLike,
                   kappa_bounds, max_correction: float, limits: 'ArmLimits | None' = None,
                   predict_sag: bool = True) -> IterationPlan:
    """Plan one iteration of Algorithm 5's loop (:func:`plan_within_limits`).

    Aims at ``goal + correction``; when that is out of reach, drops the correction and aims at
    the goal. A goal missed by at most ``max_correction`` (the passive base has moved the
    envelope a little past it: gravity, contact) is planned as the nearest reachable tip (the
    base may come back, and the approach monitor ends the loop if nothing improves); a larger
    miss, or a shape the channels cannot hold (``limits``), is the goal's end, with the reason.

    :param goal_xy: (2,) m. :param correction: (2,) m. :param kappa_meas: (N,) 1/m.
    :param lengths: (N,) m. :param kappa_bounds: ``(lo, hi)``. :param max_correction: m.
    :param limits: the actuation's limits, or None (the curvature box alone).
    :param predict_sag: plan for the base's predicted sag (:func:`plan_within_limits`).
    """
    goal_xy = np.asarray(goal_xy, dtype=float)
    correction = np.array(correction, dtype=float)
    aim = goal_xy + correction
    lp = plan_within_limits(aim, kappa_meas, lengths, kappa_bounds, limits, predict_sag=predict_sag)
    if not lp.ok and np.any(correction):
        aim = goal_xy
        correction[:] = 0.0
        lp = plan_within_limits(aim, kappa_meas, lengths, kappa_bounds, limits, predict_sag=predict_sag)
    plan = lp.plan
    out = IterationPlan(plan, aim, correction, base=lp.base)
    if not lp.ok:
        if plan.success or plan.residual > max_correction:
            out.unreachable = (f'unreachable with the measured base curvature '
                               f'{float(np.asarray(kappa_meas)[0]):.3f} 1/m ({lp.reason or plan.message})')
        else:
            out.nearest = True
    return out


@dataclass
class ReplanGate:
    """Whether a new measurement mid-move calls for a new plan (the positioner's step 3).

    A plan depends on the measurement only through the passive base's curvature, so a re-plan
    is due when the base moved more than ``base_change`` from the one the running plan was made
    for, no sooner than ``min_interval`` after the last plan, and (``quiet_window`` > 0) only
    when a whole window has passed since that plan and the base moved less than
    ``base_change`` over the last window: the plan is a statics one, and a plan made from a
    swinging base's measurement changes the load and swings it back (a limit cycle).

    :ivar base_change: 1/m (0: never re-plan). :ivar min_interval: s. :ivar quiet_window: s.
    Times are any monotonic clock in s (the node's).
    """

    base_change: float
    min_interval: float
    quiet_window: float
    base: float = math.nan           #: the base the running plan was made for, 1/m
    last_plan: float = -math.inf     #: time of that plan, s
    recent: deque = field(default_factory=deque)   #: (time s, base 1/m) within the window

    @property
    def enabled(self) -> bool:
        return self.base_change > 0

    def planned(self, now: float, base: float) -> None:
        """A plan for base curvature ``base`` (1/m) was sent at ``now`` (s)."""
        self.base = float(base)
        self.last_plan = float(now)

    def due(self, now: float, base: float) -> bool:
        """Record a measured base ``base`` (1/m) at ``now`` (s); whether to re-plan now."""
        b = float(base)
        self.recent.append((now, b))
        while self.recent and self.recent[0][0] < now - self.quiet_window:
            self.recent.popleft()
        if abs(b - self.base) <= self.base_change or now - self.last_plan < self.min_interval:
            return False
        if self.quiet_window > 0 and (
                now - self.last_plan < self.quiet_window
                or max(v for _, v in self.recent) - min(v for _, v in self.recent) > self.base_change):
            return False              # the base is swinging: its measurement is no plan's base
        return True


def steady_state_correction(kappa_meas: ArrayLike, kappa_sent: ArrayLike, lengths: ArrayLike,
                            tip_xy: ArrayLike, max_correction: float) -> np.ndarray:
    """The target correction after a settled shape goal, (2,) planar, m.

    The miss is the active segments' alone: the last plan's tip with the base as measured now,
    minus the measured tip (the base's own change is already in the next plan). It estimates the
    steady-state offset itself (aim = goal + correction), so it replaces the previous one;
    its length is capped at ``max_correction``.

    :param kappa_meas: (N,) measured now, 1/m. :param kappa_sent: (N,) the last shape goal, 1/m.
    :param lengths: (N,) m. :param tip_xy: (2,) measured planar tip, m. :param max_correction: m.
    """
    kappa_meas = np.asarray(kappa_meas, dtype=float)
    planned = np.concatenate([kappa_meas[:1], np.asarray(kappa_sent, dtype=float)[1:]])
    want, _, _, _ = planar_tip_derivatives(planned, lengths, hessian=False)
    correction = want - np.asarray(tip_xy, dtype=float)
    nrm = float(np.linalg.norm(correction))
    if nrm > max_correction:
        correction *= max_correction / nrm
    return correction


def shape_failure_is_fatal(aborted: bool, message: str) -> bool:
    """Whether an ``arm/shape`` result ends the positioning goal: an abort for an invalid goal,
    no measured state or a latched stop. Any other end (succeeded, or not settled, e.g. in
    contact) leaves the loop to judge by the tip."""
    return aborted and (message.startswith('invalid goal') or message.startswith('no valid arm/state')
                        or 'stopped (latched)' in message)


class ArmLimits:
    """What the arm's actuation delivers in a scene with gravity ``gravity`` (m/s², 0 = none),
    from the one statics model (:mod:`softarm.statics`) and the one rupture guard
    (:data:`softarm.actuation.RUPTURE_MARGIN` of ``ArmSpec.channel_max_volume``).

    A curvature inside ``ArmSpec``'s limits is not always one the channels can hold: under
    gravity a segment that carries the segments below it needs far more fill to bend (the
    hanging arm's segment 2 holds about half of its limit at the guard), and the tip segment's
    limit needs more than the guard's fill even without gravity. The planner asks this object.

    Curvatures are planar (over ``lengths``, the planar model's arc lengths, m): the bend angle
    θ = κ·length is what the statics take.

    :param spec: the arm. :param gravity: m/s².
    :param max_fill_ratio: the largest agonist fill a plan may need, as a fraction of the
        guard's fill (headroom for the closed loop to settle), by the model.
    """

    def __init__(self, spec, gravity: float, max_fill_ratio: float = 0.98) -> None:
        from softarm import actuation
        from softarm.statics import ArmStatics

        self.spec = spec
        self.gravity = float(gravity)
        self.max_fill_ratio = float(max_fill_ratio)
        self.statics = ArmStatics(spec, gravity=self.gravity)
        #: (N,) the fill the rupture guard lets a channel hold, m³
        self.guard_fill = (1.0 - actuation.RUPTURE_MARGIN) * np.asarray(spec.channel_max_volume, dtype=float)
        self._free = np.zeros(2 * spec.n_segments, bool)
        self._free[:2] = True                         # the passive base's bend vector

    def _q(self, kappa, lengths) -> np.ndarray:
        q = np.zeros(2 * self.spec.n_segments)
        q[0::2] = np.asarray(kappa, dtype=float) * np.asarray(lengths, dtype=float)
        return q

    def sagged_base(self, kappa, lengths) -> float:
        """The passive base's planar curvature at equilibrium with the active segments held at
        ``kappa[1:]`` (1/m): gravity of the arm below bends it (straight without gravity).

        :raises softarm.statics.StaticsError: when the equilibrium is not found.
        """
        q = self._q(kappa, lengths)
        q[:2] = 0.0
        qe = self.statics.equilibrium(np.zeros_like(q), q0=q, free=self._free)
        return float(qe[0] / float(np.asarray(lengths)[0]))

    def fill_ratios(self, kappa, lengths) -> np.ndarray:
        """(N,) the agonist fill each segment needs to hold ``kappa`` (1/m, the base as given)
        under gravity, as a fraction of the guard's fill (the base's entry: 0, it is passive)."""
        from softarm.statics import volumes_for_shape

        theta = self._q(kappa, lengths)[0::2]
        v = volumes_for_shape(theta / np.asarray(self.spec.lengths, dtype=float), self.spec, statics=self.statics)
        r = v.max(axis=1) / self.guard_fill
        r[0] = 0.0
        return r


@dataclass
class LimitedPlan:
    """A plan of :func:`plan_within_limits`.

    :ivar plan: the IK result (its ``kappa[0]`` is the base planned for).
    :ivar base: the base curvature the plan assumes, 1/m.
    :ivar fill_ratios: (N,) the fills the plan needs, fraction of the guard's fill.
    :ivar reason: why no plan inside the arm's limits exists (then ``plan.success`` may still be
        True for the curvature box alone), or None.
    """

    plan: IKResult
    base: float
    fill_ratios: np.ndarray
    reason: str | None = None

    @property
    def ok(self) -> bool:
        return self.plan.success and self.reason is None


def plan_within_limits(goal_xy: ArrayLike, kappa_meas: ArrayLike, lengths: ArrayLike, kappa_bounds,
                       limits: ArmLimits | None, kappa_init: ArrayLike | None = None,
                       predict_sag: bool = True, rounds: int = 8) -> LimitedPlan:
    """:func:`plan_shape` inside what the actuation delivers (``limits``; None: the curvature
    box alone, the measured base).

    With ``predict_sag`` the base is the one the arm will have under the plan: the statics'
    equilibrium for the planned active shape, offset by the measured base's difference from the
    equilibrium of the measured shape (what the model misses). The plan and its base are iterated
    to a fixed point. A segment whose planned curvature needs more than ``max_fill_ratio`` of its
    guard's fill has its bound on that side pulled in to a curvature it can hold, and the plan is
    made again; a goal that needs more is refused with the reason.

    The plan, the base and the pulled bounds depend on where the iteration starts (the IK is
    local and the sag feeds back into the plan), so a start that ends outside the limits is
    followed by one from the measured base with the active segments straight.

    :param goal_xy: (2,) m. :param kappa_meas: (N,) measured, 1/m. :param lengths: (N,) m.
    :param kappa_bounds: ``(lo, hi)`` (N,), 1/m (``ArmSpec``'s, planar).
    """
    kappa_meas = np.asarray(kappa_meas, dtype=float)
    if limits is None:
        plan = plan_shape(goal_xy, kappa_meas, lengths, kappa_bounds, kappa_init)
        return LimitedPlan(plan, float(kappa_meas[0]), np.zeros_like(kappa_meas))
    bias = float(kappa_meas[0]) - limits.sagged_base(kappa_meas, lengths) if predict_sag else 0.0
    first = _limited(goal_xy, kappa_meas, lengths, kappa_bounds, limits, kappa_init, predict_sag, rounds, bias)
    if first.ok:
        return first
    straight = np.zeros_like(kappa_meas)
    straight[0] = kappa_meas[0]
    again = _limited(goal_xy, straight, lengths, kappa_bounds, limits, None, predict_sag, rounds, bias)
    return again if again.ok else first


def _limited(goal_xy, kappa_meas, lengths, kappa_bounds, limits: ArmLimits, kappa_init, predict_sag: bool,
             rounds: int, bias: float) -> LimitedPlan:
    """The fixed-point iteration of :func:`plan_within_limits` from ``kappa_meas``; ``bias`` is
    the measured base's miss of the model's equilibrium, 1/m."""
    lo, hi = (np.array(b, dtype=float) for b in kappa_bounds)
    base = float(kappa_meas[0])
    km = kappa_meas.copy()
    pulled: dict[int, float] = {}
    plan = None
    for _ in range(rounds):
        km[0] = base
        plan = plan_shape(goal_xy, km, lengths, (lo, hi), kappa_init)
        if not plan.success:
            # the nearest reachable shape sags the base too: follow it, so that the miss
            # reported is the one with the base the arm will have
            new_base = limits.sagged_base(plan.kappa, lengths) + bias if predict_sag else base
            if abs(new_base - base) < 0.02:
                break
            base = new_base
            continue
        ratios = limits.fill_ratios(plan.kappa, lengths)
        over = np.flatnonzero(ratios > limits.max_fill_ratio)
        new_base = limits.sagged_base(plan.kappa, lengths) + bias if predict_sag else base
        if over.size == 0 and abs(new_base - base) < 0.02:
            return LimitedPlan(plan, base, ratios)
        for i in over:
            # fill grows slower than the curvature near the guard: shrink by more than the ratio
            k_ok = float(plan.kappa[i]) * (limits.max_fill_ratio / ratios[i]) ** 1.5
            pulled[int(i)] = k_ok
            if plan.kappa[i] > 0:
                hi[i] = max(min(hi[i], k_ok), lo[i])
            else:
                lo[i] = min(max(lo[i], k_ok), hi[i])
        base = new_base
    ratios = np.zeros_like(kappa_meas) if plan is None or not plan.success else limits.fill_ratios(plan.kappa, lengths)
    if plan is not None and plan.success and np.all(ratios <= limits.max_fill_ratio):
        return LimitedPlan(plan, base, ratios)      # the base still moving a little: the loop re-plans
    held = ', '.join(f'segment {i + 1} to {k:+.2f} 1/m' for i, k in sorted(pulled.items()))
    why = ((f'needs more fill than the rupture guard holds under {limits.gravity:g} m/s^2 gravity '
            f'(segments limited: {held}), ' if held else '') + f'with the base sagged to {base:.2f} 1/m')
    if plan is not None and not plan.success:
        why += f': {plan.message}'
    elif over_fills := [f'segment {i + 1} {r:.2f}' for i, r in enumerate(ratios) if r > limits.max_fill_ratio]:
        why += f' (fill of the guard: {", ".join(over_fills)})'
    return LimitedPlan(plan, base, ratios, why)
