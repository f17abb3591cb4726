"""The outer loop of the cascaded PI–PID configuration controller (paper Sec. 5, Algorithm 2).

The paper sends the curvature error ``κ_target − κ_meas`` of each segment "to low level cascaded
PI-PID (curvature and cylinder displacement, respectively) controllers" (Sec. 5, after
Marchese et al. 2014b). :class:`CurvaturePI` is the outer PI, vectorised over segments: its
output is a signed cylinder displacement command per segment, m, which
:mod:`softarm.allocation` turns into the four channels of the segment. The inner PID on
cylinder displacement is the Jrk's own loop on hardware (and the emulated one in the simulator),
so it is not here.

Discrete form (one call of :meth:`CurvaturePI.update` per measurement, sample time ``dt``)::

    v      = u_ff + kp * e + I                 (unsaturated output)
    u      = clip(v, u_min, u_max)
    I     += ki * e * dt        unless the output is saturated and e pushes further into it
    I      = clip(I, u_min - u_ff, u_max - u_ff)

This is *conditional integration* (clamping) anti-windup: the integrator never grows while the
output sits on a limit in the direction of the error, and it can never hold more than the output
range, so the output leaves a limit on the first sample the error changes sign.

No ROS here; gains may be replaced at run time (:meth:`CurvaturePI.set_gains`) without a bump
in the output (the integrator is kept).

:class:`ShapeController` is Algorithm 2 around it: generateTraj when a goal starts, then per
measurement κ_target(t), the PI, the optional feed-forward, the channel allocation and the end
condition (success after a settle time within tolerance, or a timeout). A goal whose planned
t_f is not finite or longer than :attr:`LoopOptions.max_duration` is refused before anything
changes. The ``configuration_controller`` node is a thin ROS adapter of it; benchmarks close it
around the simulator in one process.

:class:`StampGate` is the rule by which a loop that runs on the measurements' capture stamps
refuses a measurement whose stamp jumped (backwards, or far ahead of the last one and of the
clock).
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from softarm.allocation import FeedForward, allocate, allocation_constants
from softarm.arm import ArmSpec
from softarm.trajectory import TrapezoidalTrajectory, generate_traj

__all__ = ['PIGains', 'CurvaturePI', 'ControlError', 'LoopStatus', 'LoopOptions', 'LoopOutput',
           'ShapeController', 'StampGate', 'STAMP_REASONS']


class ControlError(ValueError):
    """Invalid controller gains, limits or inputs."""


def _vector(name: str, value: ArrayLike, n: int) -> np.ndarray:
    """``value`` as a finite (N,) float array (not copied when it is one), for the hot path.

    :raises ControlError: on another shape or a non-finite entry.
    """
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        if arr.ndim != 0:
            raise ControlError(f'{name} must have one entry per segment ({n}), got shape {arr.shape}')
        arr = np.full(n, float(arr))
    if not np.isfinite(arr).all():
        raise ControlError(f'{name} must be finite, got {arr.tolist()}')
    return arr


def _per_segment(name: str, value: ArrayLike, n: int) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy() if np.ndim(value) == 0 \
        else np.asarray(value, dtype=float).copy()
    if arr.shape != (n,):
        raise ControlError(f'{name} must have one entry per segment ({n}), got shape {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise ControlError(f'{name} must be finite, got {arr.tolist()}')
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class PIGains:
    """Gains and output limits of :class:`CurvaturePI`, one entry per segment.

    :ivar kp: (N,) proportional gain, m of cylinder displacement per 1/m of curvature error (≥ 0).
    :ivar ki: (N,) integral gain, m per (1/m · s) (≥ 0).
    :ivar u_min: (N,) lowest output, m (signed: negative drives the antagonist side).
    :ivar u_max: (N,) highest output, m (> ``u_min``).
    """

    kp: np.ndarray
    ki: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray

    @classmethod
    def make(cls, n: int, kp: ArrayLike, ki: ArrayLike, u_min: ArrayLike, u_max: ArrayLike) -> 'PIGains':
        """Validate and broadcast (scalars apply to every segment).

        :raises ControlError: on a wrong length, a non-finite or negative gain, or
            ``u_min >= u_max``.
        """
        kp_, ki_ = _per_segment('kp', kp, n), _per_segment('ki', ki, n)
        lo, hi = _per_segment('u_min', u_min, n), _per_segment('u_max', u_max, n)
        if np.any(kp_ < 0) or np.any(ki_ < 0):
            raise ControlError(f'gains must be >= 0, got kp={kp_.tolist()} ki={ki_.tolist()}')
        if np.any(lo >= hi):
            raise ControlError(f'u_min must be below u_max, got {lo.tolist()} / {hi.tolist()}')
        return cls(kp_, ki_, lo, hi)

    @property
    def n(self) -> int:
        """Number of segments."""
        return int(self.kp.shape[0])


class CurvaturePI:
    """Per-segment PI on curvature with output limits and clamping anti-windup.

    :param gains: the gains and limits (:class:`PIGains`), which fix the number of segments N.
    """

    def __init__(self, gains: PIGains):
        self._gains = gains
        self._integral = np.zeros(gains.n)
        self._output = np.zeros(gains.n)

    @property
    def gains(self) -> PIGains:
        """The gains in use."""
        return self._gains

    @property
    def integral(self) -> np.ndarray:
        """(N,) integrator state, m (a copy)."""
        return self._integral.copy()

    @property
    def output(self) -> np.ndarray:
        """(N,) the last output, m (a copy)."""
        return self._output.copy()

    def set_gains(self, gains: PIGains) -> None:
        """Replace the gains; the integrator is kept (clipped to the new limits).

        :raises ControlError: if ``gains`` is for a different number of segments.
        """
        if gains.n != self._gains.n:
            raise ControlError(f'gains are for {gains.n} segments, controller has {self._gains.n}')
        self._gains = gains
        self._integral = np.clip(self._integral, gains.u_min, gains.u_max)

    def reset(self, output: ArrayLike | None = None, error: ArrayLike | None = None,
              feedforward: ArrayLike | None = None) -> None:
        """Set the integrator so that the next output continues from ``output`` (bumpless start).

        With no arguments the integrator is zeroed. Otherwise ``I = output − kp·error − u_ff``,
        so that :meth:`update` with the same ``error`` and ``feedforward`` returns ``output``
        (clipped to the limits).

        :param output: (N,) output to continue from, m.
        :param error: (N,) the curvature error expected at the next update, 1/m (default 0).
        :param feedforward: (N,) feed-forward expected at the next update, m (default 0).
        """
        n, g = self._gains.n, self._gains
        if output is None:
            self._integral = np.zeros(n)
            self._output = np.zeros(n)
            return
        u = np.clip(_per_segment('output', output, n), g.u_min, g.u_max)
        e = np.zeros(n) if error is None else _per_segment('error', error, n)
        ff = np.zeros(n) if feedforward is None else _per_segment('feedforward', feedforward, n)
        self._integral = np.clip(u - g.kp * e - ff, g.u_min - ff, g.u_max - ff)
        self._output = u.copy()

    def update(self, error: ArrayLike, dt: float, feedforward: ArrayLike | None = None,
               mask: ArrayLike | None = None) -> np.ndarray:
        """One controller step.

        :param error: (N,) curvature error ``κ_target − κ_meas``, 1/m.
        :param dt: time since the previous step, s (≥ 0; 0 updates the output, not the integral).
        :param feedforward: (N,) feed-forward displacement added before the limits, m.
        :param mask: (N,) bool, segments to run; the others output 0 and keep their integrator
            (passive segments).
        :return: (N,) output displacement command, m, within ``[u_min, u_max]``.
        :raises ControlError: on a wrong shape, a non-finite input or a negative ``dt``.
        """
        # the control loop's hot path (every measurement): few numpy calls, each on (N,) arrays
        g, n = self._gains, self._gains.n
        e = _vector('error', error, n)
        ff = _vector('feedforward', feedforward, n) if feedforward is not None else None
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ControlError(f'dt must be finite and >= 0, got {dt!r}')
        v = g.kp * e + self._integral if ff is None else ff + g.kp * e + self._integral
        u = np.minimum(np.maximum(v, g.u_min), g.u_max)
        stop = ((v >= g.u_max) & (e > 0)) | ((v <= g.u_min) & (e < 0))   # pushing into a limit
        if mask is not None:
            on = np.asarray(mask, bool)
            if on.shape != (n,):
                on = np.broadcast_to(on, (n,))
            stop |= ~on
        new_i = self._integral + np.where(stop, 0.0, g.ki * e * dt)
        if ff is None:
            new_i = np.minimum(np.maximum(new_i, g.u_min), g.u_max)
        else:
            new_i = np.minimum(np.maximum(new_i, g.u_min - ff), g.u_max - ff)
        if mask is None:
            self._integral, self._output = new_i, u
        else:
            self._integral = np.where(on, new_i, self._integral)
            self._output = np.where(on, u, 0.0)
        return self._output.copy()


# ---------------------------------------------------------------------------------------------
# Algorithm 2's driveSegments as a ROS-free loop: trajectory + PI + feed-forward + allocation.
# ---------------------------------------------------------------------------------------------

class LoopStatus(enum.Enum):
    """What :meth:`ShapeController.step` says about the goal."""

    RUNNING = 'running'        #: tracking the trajectory, not yet settled
    SUCCEEDED = 'succeeded'    #: this step completed the settle time within tolerance
    TIMED_OUT = 'timed_out'    #: ``goal_timeout`` after t_f passed without settling
    REGULATING = 'regulating'  #: after success: holding the goal closed-loop


@dataclass(frozen=True)
class LoopOptions:
    """Fixed options of :class:`ShapeController` (units SI; see ``config/controller.yaml``).

    :ivar strategy: allocation strategy, ``'single'`` or ``'paired'``.
    :ivar plane_angle: sagittal direction in the channel frame, rad.
    :ivar prefill_volume: pre-fill of the used channels, m³.
    :ivar neutral_position: piston displacement of the channels at rest, m.
    :ivar gas_volume0: closed gas volume per channel at neutral, m³ (rupture guard and
        feed-forward); ``None`` = the arm's, ``ArmSpec.gas_volume0``; 0 = incompressible gas.
    :ivar settle_time: time within tolerance after t_f for success, s.
    :ivar goal_timeout: time after t_f before the goal times out, s.
    :ivar max_dt: cap on the PI sample time, s.
    :ivar error_filter: time constant of the first-order low-pass on ``κ_meas − κ_f`` that the end
        condition looks at, s (0 = raw samples). Motion capture noise on a short segment is of
        the order of the tolerance itself (σ ≈ 0.2 1/m on the tip with 0.2 mm marker noise), so
        "stays within tolerance" is judged on the filtered error.
    :ivar max_duration: longest planned trajectory t_f, s: :meth:`ShapeController.start` refuses a
        goal whose t_f is longer or not finite (e.g. from a κ̈_max of 1e-320).
    """

    strategy: str = 'single'
    plane_angle: float = 0.0
    prefill_volume: float = 0.0
    neutral_position: float = 0.0
    gas_volume0: float | None = None
    settle_time: float = 1.0
    goal_timeout: float = 15.0
    max_dt: float = 0.2
    error_filter: float = 0.25
    max_duration: float = math.inf


@dataclass(frozen=True, eq=False)
class LoopOutput:
    """One control step's result.

    :ivar positions: (4N,) cylinder targets, piston displacement from fully retracted, m.
    :ivar reference: (N,) κ_target(t) (measured value on passive segments), 1/m.
    :ivar error: (N,) measured − goal on active segments (0 on passive ones), 1/m.
    :ivar error_filtered: (N,) ``error`` low-passed (``LoopOptions.error_filter``), 1/m.
    :ivar tracking_error: (N,) measured − reference, 1/m.
    :ivar command: (N,) PI output after allocation limits, m of displacement.
    :ivar saturated: (N,) bool, the allocation clipped the command.
    :ivar status: :class:`LoopStatus`.
    :ivar t: time since the goal started, s.
    """

    positions: np.ndarray
    reference: np.ndarray
    error: np.ndarray
    error_filtered: np.ndarray
    tracking_error: np.ndarray
    command: np.ndarray
    saturated: np.ndarray
    status: LoopStatus
    t: float


@dataclass(eq=False)
class _LoopGoal:
    curvature: np.ndarray
    active: np.ndarray
    tolerance: float
    traj: TrapezoidalTrajectory
    t0: float
    succeeded: bool = False
    in_tolerance_since: float | None = None
    error_filtered: np.ndarray | None = None
    duration: float = field(init=False)     #: the trajectory's t_f, s (asked every step)

    def __post_init__(self) -> None:
        self.duration = self.traj.duration


class ShapeController:
    """Algorithm 2 without ROS: generateTraj on :meth:`start`, driveSegments on :meth:`step`.

    The cascade's outer loop: per active segment the PI (:class:`CurvaturePI`) turns
    ``κ_target(t) − κ_meas`` into a signed displacement command, optionally plus the feed-forward
    of the inverse fill → bend map (:class:`softarm.allocation.FeedForward`); the
    allocation (:func:`softarm.allocation.allocate`) turns it into the segment's four cylinder
    targets. Passive segments get the neutral position.

    Starting a goal while one runs (or is being regulated) continues from the current reference
    (position and velocity) with the PI's output unchanged (bumpless preemption); after :meth:`hold` (cancel, abort,
    stale data) a new goal starts from the measured shape and the PI from the held command.

    :param spec: the arm.
    :param kp: scalar or (N,) proportional gain, m per 1/m.
    :param ki: scalar or (N,) integral gain, m per (1/m s).
    :param options: :class:`LoopOptions`.
    :param feedforward: use the feed-forward (may be changed later through the attribute).
    :raises ControlError, AllocationError: for invalid gains or options.
    """

    def __init__(self, spec: ArmSpec, kp: ArrayLike, ki: ArrayLike, options: LoopOptions = LoopOptions(),
                 feedforward: bool = False):
        self.spec = spec
        self.options = options
        self.feedforward = bool(feedforward)
        o = options
        self._area = spec.cylinder_area
        self._alloc_kw = dict(strategy=o.strategy, prefill_volume=o.prefill_volume,
                              neutral_position=o.neutral_position, plane_angle=o.plane_angle,
                              gas_volume0=o.gas_volume0)
        # the rupture guard (softarm.actuation.guard_displacement) bounds the PI's output range
        const = allocation_constants(spec, o.strategy, o.prefill_volume, o.neutral_position, o.plane_angle,
                                     o.gas_volume0)
        lo, hi = const[1], const[2]
        self._u_lo, self._u_hi = lo / self._area, hi / self._area
        self._alloc_kw['precomputed'] = const
        self.pi = CurvaturePI(self.make_gains(kp, ki))
        self._ff_map = FeedForward(spec, o.strategy, o.prefill_volume, o.gas_volume0, o.plane_angle,
                                   o.neutral_position)
        self._goal: _LoopGoal | None = None
        self._holding = False
        self._last_step: float | None = None
        self._u_last = np.zeros(spec.n_segments)
        self._positions: np.ndarray | None = None
        self._reference: np.ndarray | None = None

    # -- gains ---------------------------------------------------------------------------------
    def make_gains(self, kp: ArrayLike, ki: ArrayLike) -> PIGains:
        """Validated :class:`PIGains` with this arm's output limits. :raises ControlError:"""
        return PIGains.make(self.spec.n_segments, kp, ki, self._u_lo, self._u_hi)

    def set_gains(self, kp: ArrayLike, ki: ArrayLike) -> None:
        """Change the gains without a bump. :raises ControlError: for invalid gains."""
        self.pi.set_gains(self.make_gains(kp, ki))

    # -- state ---------------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        """A goal is being tracked or regulated (not holding, not idle)."""
        return self._goal is not None and not self._holding

    @property
    def held_positions(self) -> np.ndarray | None:
        """(4N,) the last cylinder targets, m (None before the first step)."""
        return None if self._positions is None else self._positions.copy()

    @property
    def reference(self) -> np.ndarray | None:
        """(N,) the last κ_target, 1/m."""
        return None if self._reference is None else self._reference.copy()

    def hold(self) -> None:
        """Stop the closed loop; the cylinders keep :attr:`held_positions`."""
        self._holding = True

    def _ff(self, kappa: np.ndarray, active: np.ndarray) -> np.ndarray:
        if not self.feedforward:
            return np.zeros(self.spec.n_segments)
        return np.where(active, self._ff_map(kappa) / self._area, 0.0)

    # -- Algorithm 2 ---------------------------------------------------------------------------
    def start(self, curvature: ArrayLike, active: ArrayLike, max_velocity: float, max_acceleration: float,
              tolerance: float, now: float, measured: ArrayLike) -> TrapezoidalTrajectory:
        """generateTraj: plan from the current reference (running) or ``measured`` (otherwise).

        Preempting a running goal, each segment active in both starts from the old reference's
        position *and velocity* (``generate_traj(..., kdot0=...)``), so the reference stays
        smooth and a stream of goals (sine tracking) never stops it in between; the others
        start at rest from ``measured``.

        :param curvature: (N,) goal κ_f, 1/m (checked by the caller against the arm's limits).
        :param active: (N,) bool. :param max_velocity: κ̇_max > 0. :param max_acceleration: κ̈_max > 0.
        :param tolerance: success tolerance, 1/m. :param now: time, s. :param measured: (N,) κ_meas.
        :return: the planned trajectory (``duration`` = t_f).
        :raises ControlError: if t_f is not finite or longer than ``options.max_duration``; the
            controller's state is then unchanged (a running goal runs on).
        """
        n = self.spec.n_segments
        kf = np.asarray(curvature, dtype=float).reshape(n)
        act = np.asarray(active, dtype=bool).reshape(n)
        meas = np.asarray(measured, dtype=float).reshape(n)
        old = self._goal
        preempting = self.running and old is not None
        if preempting:
            old_ref = np.where(old.active, old.traj.position(now - old.t0), meas)
            start = np.where(old.active & act, old_ref, meas)
            kdot0 = np.where(old.active & act, old.traj.velocity(now - old.t0), 0.0)
            u_now = np.where(act & old.active, self._u_last, 0.0)
        else:
            start = meas.copy()
            kdot0 = np.zeros(n)
            u_now = np.where(act, self._u_last, 0.0) if self._positions is not None else np.zeros(n)
        traj = generate_traj(start, np.where(act, kf, start), max_velocity, max_acceleration, kdot0)
        if not (math.isfinite(traj.duration) and traj.duration <= self.options.max_duration):
            raise ControlError(f't_f {traj.duration:.6g} s of the planned trajectory is not finite or '
                               f'above max_duration {self.options.max_duration:g} s')
        if not preempting:
            self._last_step = None
        self.pi.reset(output=u_now, error=np.where(act, start - meas, 0.0), feedforward=self._ff(start, act))
        self._goal = _LoopGoal(kf, act, float(tolerance), traj, float(now))
        self._holding = False
        return traj

    def step(self, now: float, measured: ArrayLike) -> LoopOutput | None:
        """driveSegments, one measurement: reference, PI, allocation, end condition.

        :param now: time, s (same clock as :meth:`start`).
        :param measured: (N,) κ_meas, 1/m (finite).
        :return: the :class:`LoopOutput`, or None when idle or holding.
        """
        g = self._goal
        if g is None or self._holding:
            return None
        o = self.options
        meas = np.asarray(measured, dtype=float).reshape(self.spec.n_segments)
        act = g.active
        t = float(now - g.t0)
        ref = np.where(act, g.traj.position(t), meas)
        dt = 0.0 if self._last_step is None else min(max(now - self._last_step, 0.0), o.max_dt)
        self._last_step = now
        u = self.pi.update(np.where(act, ref - meas, 0.0), dt, self._ff(ref, act) if self.feedforward else None,
                           mask=act)
        alloc = allocate(u * self._area, self.spec, active=act, **self._alloc_kw)
        self._u_last = alloc.command / self._area
        self._positions = alloc.positions
        self._reference = ref
        err = np.where(act, meas - g.curvature, 0.0)
        if g.error_filtered is None or o.error_filter <= 0.0:
            g.error_filtered = err.copy()
        else:
            g.error_filtered = g.error_filtered + (1.0 - math.exp(-dt / o.error_filter)) * (err - g.error_filtered)
        status = LoopStatus.REGULATING if g.succeeded else LoopStatus.RUNNING
        if not g.succeeded and t >= g.duration:
            within = bool(np.all(np.abs(g.error_filtered[act]) <= g.tolerance))
            if not within:
                g.in_tolerance_since = None
            elif g.in_tolerance_since is None:
                g.in_tolerance_since = now
            if within and now - g.in_tolerance_since >= o.settle_time:
                g.succeeded = True
                status = LoopStatus.SUCCEEDED
            elif t > g.duration + o.goal_timeout:
                status = LoopStatus.TIMED_OUT
                self._holding = True
        return LoopOutput(alloc.positions, ref, err, g.error_filtered.copy(), np.where(act, meas - ref, 0.0),
                          self._u_last.copy(),
                          alloc.saturated, status, t)


# ---------------------------------------------------------------------------------------------
# Which capture stamps a loop running on them may step on.
# ---------------------------------------------------------------------------------------------

STAMP_REASONS = ('not_finite', 'backwards', 'ahead', 'before_clock')
"""Why :meth:`StampGate.judge` refuses a stamp (the keys of :attr:`StampGate.refused`)."""


@dataclass
class StampGate:
    """The rule for the capture stamps a loop runs on (ROS-free; times in s on one clock).

    The loop's time is the stamp of the latest measurement, so a stamp that jumps moves the
    trajectory: a stamp in 2038 put the reference at the goal in one step. ``judge(stamp, now)``
    with ``now`` the clock of the node that receives it (sim time from ``/clock`` in ``sim``
    mode, the system clock in ``emulated`` and ``hardware`` modes) accepts a stamp unless:

    * ``now <= 0``: the node's clock has not started (no ``/clock`` yet): ``'before_clock'``;
    * it is not finite: ``'not_finite'``;
    * it is earlier than the last accepted stamp: ``'backwards'`` (an equal stamp is accepted:
      the same frame again, no time passes);
    * it is more than ``max_step`` after the last accepted stamp **and** more than ``max_lead``
      after ``now``: ``'ahead'``. A forward jump larger than a few frame periods is believed
      only when the node's clock agrees: after a motion-capture drop-out of 2 s the fresh
      frames are 2 s after the last one but not ahead of the clock, so they are accepted;
      a spoofed or corrupted far-future stamp is ahead of both. Small steps are accepted
      without the clock, which in ``sim`` mode may lag the stamps by the ``/clock`` delivery.

    A clock that went back by more than ``max_lead`` before the last accepted stamp (a restarted
    simulator, a stepped system clock) starts the rule afresh: the last stamp is forgotten
    (counted in :attr:`clock_resets`), so the new time base is judged against the clock alone.
    A refused stamp changes nothing but the counts.

    :ivar max_step: largest step after the last accepted stamp taken without the clock's word, s.
    :ivar max_lead: how far a stamp may be ahead of the node's clock, s.
    :ivar last: the last accepted stamp, s (−inf before the first).
    :ivar refused: count per reason (:data:`STAMP_REASONS`).
    """

    max_step: float = 0.05
    max_lead: float = 1.0
    last: float = -math.inf
    accepted: int = 0
    clock_resets: int = 0
    refused: dict = field(default_factory=lambda: dict.fromkeys(STAMP_REASONS, 0))

    def judge(self, stamp: float, now: float) -> str | None:
        """Accept ``stamp`` (return None and remember it) or return the reason it is refused.

        :param stamp: the measurement's capture stamp, s. :param now: the node's clock, s.
        """
        reason = None
        if not now > 0.0:
            reason = 'before_clock'
        elif not math.isfinite(stamp):
            reason = 'not_finite'
        else:
            if math.isfinite(self.last) and now < self.last - self.max_lead:
                self.last = -math.inf
                self.clock_resets += 1
            if stamp < self.last:
                reason = 'backwards'
            elif stamp - self.last > self.max_step and stamp - now > self.max_lead:
                reason = 'ahead'
        if reason is not None:
            self.refused[reason] += 1
            return reason
        self.last = float(stamp)
        self.accepted += 1
        return None

    @property
    def total_refused(self) -> int:
        """Stamps refused for any reason."""
        return sum(self.refused.values())
