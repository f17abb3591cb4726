"""``configuration_controller``: Algorithm 2 of the paper (Sec. 5, Fig. 16) on ``arm/shape``.

Drives the measured curvatures (``arm/state``) to a goal along a realisable trajectory:

* **Goal** (``arm/shape``, ``softarm_msgs/action/ShapeTarget``). Every goal request is
  *accepted*; an invalid one (wrong length, non-finite, outside the ArmSpec's curvature limits,
  ``active`` of the wrong length, negative limits, κ̇_max above ``max_velocity_limit`` or κ̈_max
  above ``max_acceleration_limit``, a planned t_f that is not finite or above ``max_duration``),
  one that arrives while there is no valid measurement, or one that arrives while the cylinders
  or the stage are stopped is then **aborted at once with the reason** in ``result.message`` and
  leaves any running goal untouched. (A rejection could not tell the client why.) The hard
  limits are read-only parameters; a goal above them is refused, never clamped.
* **generateTraj**: from the latest measured κ at rest (or, when preempting, from the current
  reference's κ and κ̇) to the goal with κ̇_max / κ̈_max (the goal's or the defaults),
  :func:`softarm.trajectory.generate_traj`.
* **driveSegments**: on every valid ``arm/state`` (``control_mode: on_state``, the paper's "when a
  new measurement is available") or on a timer (``fixed_rate``): κ_target(t) from the
  trajectory, the error to the outer PI of each active segment (:class:`softarm.control.CurvaturePI`),
  optional feed-forward through the inverse fill → bend map
  (:func:`softarm.allocation.feedforward_command`), channel allocation
  (:func:`softarm.allocation.allocate`), cylinder targets on ``cylinders/command``, κ_target on
  ``arm/reference``, feedback at ``feedback_rate`` (≥ 10 Hz).
* **End**: success when every active segment stays within ``tolerance`` of its goal for
  ``settle_time`` after t_f (judged on the error low-passed with ``error_filter``, because
  motion-capture noise on the short tip segment is of the order of the tolerance); abort on ``goal_timeout`` after t_f. After success the loop keeps
  regulating at the goal (the shape is held closed-loop) until the next goal.
* **Preemption**: a new valid goal aborts the running one ("preempted") and starts from the
  current reference's position *and velocity* (the paper plans every goal from rest; a stream
  of goals, as in sine tracking, would then stop the reference at every goal and creep), the
  PI continuing without a bump. A new goal with a lower κ̇_max than the reference's speed
  brakes at its κ̈_max down to it (:mod:`softarm.trajectory`). **Cancel**: the goal ends canceled and
  the cylinders hold their current targets (open loop) until a new goal.
* **Stale measurements**: no valid ``arm/state`` for ``stale_timeout`` → the cylinders hold their
  targets, the goal is aborted with the reason; control resumes only with a new goal.
* **Stops**: when ``cylinders/state.stopped`` or ``stage/state.stopped`` turns true (a latched
  ``cylinders/stop`` / ``stage/stop``), the running goal is aborted ("cylinders stopped
  (latched) ..."), the loop holds and the held targets are **no longer republished**, so that a
  later ``cylinders/enable`` re-energises nothing by itself; goals are refused while either is
  stopped and accepted again once both say ``stopped`` false. Both topics are taken reliable
  (the drivers and ``sim_hardware`` publish them so), so the rising edge is not lost.
* **Passive segments** (``active`` false; the paper leaves the base segment passive) receive no
  actuation: all four channels go to the neutral position.
* **Time base**: with ``time_source: stamp`` (default, ``on_state`` mode) the trajectory, the PI's
  sample time and the settle time run on the ``arm/state`` capture stamps, so processing delays
  and ``/clock`` delivery jitter do not distort the loop; staleness is judged on this node's
  clock (receipt time minus the state's ``age``). In that mode ``cylinders/command`` and
  ``arm/reference`` carry the loop time too, the capture stamp of the measurement they answer:
  the reference lines up with the measurement it was compared to, and a simulator stepping in
  lockstep (``sim_hardware`` ``lockstep``) can tell that its frame was answered.
  **Newest measurement first**: a loop that falls behind acts on the newest ``arm/state``, never
  on a backlog (on a loaded machine answering a queue of 10 added ~80 ms of delay and made the
  tip segment ring): each callback first takes every newer sample already waiting and answers
  only the newest; the others are counted (``states_skipped`` on ``/diagnostics``). The queue
  (``STATE_QUEUE_DEPTH``) only holds what arrives while a cycle runs, so that nothing is dropped
  uncounted.
* **Stamps** (loop on stamps only): a state whose stamp jumped is refused by
  :class:`softarm.control.StampGate`: earlier than the last accepted stamp, or more than
  ``stamp_max_step`` after it *and* more than ``stamp_max_lead`` ahead of this node's clock (sim
  time in ``sim`` mode, the system clock in ``emulated`` and ``hardware`` modes). So a 2038
  stamp is refused, while the fresh frames after a motion-capture drop-out of seconds, which
  agree with the clock, are not. A refused state is not stepped on and does not count as a
  measurement (only refused states for ``stale_timeout``: stale, the goal is aborted); refusals
  are counted, logged (throttled) and reported.
* **Diagnostics**: once a second (steady clock) a ``DiagnosticStatus`` ``configuration_controller:
  control`` on ``/diagnostics``: the state (``goal running``, ``regulating``, ``holding``,
  ``released``, ``idle``, ``stopped``), WARN while stopped or when states were refused in the last
  second, and the counts (control cycles, arm/state skipped for a newer one, refused stamps per
  reason, refused goals, stops).

Never blocking: the action's execute callback starts the goal and returns the future of its result,
which the control loop or the watchdog completes when the goal ends (:class:`softarm_ros.actions.ActionServer`:
no task waits in the executor meanwhile), so the node runs on any single-threaded executor (``main``:
rclpy's EventsExecutor, ``SOFTARM_EXECUTOR=single`` for the classic one) or a multi-threaded one. A
lock guards the state for multi-threaded executors; the control loop runs in a mutually exclusive
callback group.

Parameters: see ``config/controller.yaml`` (whose values are the defaults; the configured
defaults ``max_velocity`` / ``max_acceleration`` must be within their hard limits). ``kp``, ``ki`` and
``feedforward`` can be changed at run time (validated: one finite, non-negative gain per
segment); everything else is read-only, read once into :class:`ControllerParams`.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.task import Future
from softarm_msgs.action import ShapeTarget
from softarm_msgs.msg import ArmState, CylinderCommand, CylinderState, StageState
from softarm_ros import diagnostics
from softarm_ros.actions import ActionServer
from softarm_ros.executors import events_executor
from softarm_ros.node import Throttled, run
from softarm_ros.params import REQUIRED, declare, param
from softarm_ros.paths import share_path
from softarm_ros.safety import StopsSeen

from softarm.allocation import AllocationError
from softarm.arm import ArmSpec
from softarm.control import ControlError, LoopOptions, LoopStatus, ShapeController, StampGate
from softarm_control.conversions import (GoalError, arm_state_to_numpy, cylinder_command_msg,
                                         feedback_msg, reference_msg, result_msg,
                                         shape_goal_from_msg)

__all__ = ['ConfigurationController', 'ControllerParams', 'make_node', 'main', 'default_parameters',
           'STATE_QUEUE_DEPTH']

NODE_NAME = 'configuration_controller'
RUNTIME_PARAMETERS = ('kp', 'ki', 'feedforward')
RESULT_TIMEOUT = 15.0
"""s a finished goal's result is kept for a late ``get_result`` (rclpy's default: 900 s).

Every goal kept is in every ``arm/shape/_action/status`` message: sine tracking streams 10
goals/s, and with 900 s the array grew to ~1900 goals (~55 kB a message, several a goal) by
the end of a session, which starved the runner (gaps of up to 0.5 s between its goals).
Clients ask for the result right after the goal is accepted (SoftArmCommander does)."""
#: ``arm/state`` samples held while a control cycle runs; every one but the newest is skipped,
#: counted. Deep enough that a stall of the node (~0.25 s at 360 Hz) loses none uncounted.
STATE_QUEUE_DEPTH = 100
#: ``gas_volume0`` value meaning "the arm's closed gas volume" (``ArmSpec.gas_volume0``).
GAS_VOLUME_FROM_ARM = -1.0


def default_parameters() -> dict[str, Any]:
    """The parameter defaults: ``configuration_controller.ros__parameters`` of controller.yaml."""
    import yaml

    with open(share_path('softarm_control', 'config', 'controller.yaml'), encoding='utf-8') as fh:
        doc = yaml.safe_load(fh)
    return dict(doc[NODE_NAME]['ros__parameters'])


def _ro(description: str, **kw) -> Any:
    """A read-only parameter whose default is controller.yaml's."""
    return param(REQUIRED, description, **kw)


@dataclass(frozen=True)
class ControllerParams:
    """The parameters, read once at construction (units in ``config/controller.yaml``, whose
    values are their defaults). ``kp``, ``ki`` and ``feedforward`` change at run time: here
    their values at construction."""

    arm_file: str = _ro("ArmSpec YAML; '' = ArmSpec.default()")
    allocation: str = _ro('channel allocation strategy: single | paired', choices=('single', 'paired'))
    plane_angle: float = _ro('sagittal direction in the segment channel frame, rad', range=(-math.pi, math.pi))
    prefill_volume: float = _ro('pre-fill of every used channel, m^3', range=(0.0, 1e-3))
    neutral_position: float = _ro('piston displacement of the channels at rest, m', range=(0.0, 1.0))
    gas_volume0: float = _ro('closed gas volume per channel at neutral, m^3 (rupture guard, feed-forward); '
                             f'{GAS_VOLUME_FROM_ARM:g} = the arm\'s (ArmSpec.gas_volume0), 0 = incompressible',
                             range=(GAS_VOLUME_FROM_ARM, 1e-2))
    control_mode: str = _ro('on_state (one step per arm/state) | fixed_rate (timer)',
                            choices=('on_state', 'fixed_rate'))
    control_rate: float = _ro('control rate in fixed_rate mode, Hz', range=(1.0, 2000.0))
    feedback_rate: float = _ro('action feedback rate, Hz', range=(10.0, 1000.0))
    max_velocity: float = _ro('default kdot_max, 1/(m s)', range=(1e-3, 1e3))
    max_acceleration: float = _ro('default kddot_max, 1/(m s^2)', range=(1e-3, 1e4))
    max_velocity_limit: float = _ro('largest kdot_max a goal may ask for, 1/(m s); above: refused',
                                    range=(1e-3, 1e4))
    max_acceleration_limit: float = _ro('largest kddot_max a goal may ask for, 1/(m s^2); above: refused',
                                        range=(1e-3, 1e5))
    max_duration: float = _ro('longest planned trajectory t_f, s; a goal planned longer (or not finite) '
                              'is refused', range=(1e-3, 86400.0))
    stamp_max_step: float = _ro('an arm/state stamp more than this after the last accepted one must be '
                                'within stamp_max_lead of the node clock, s', range=(1e-4, 60.0))
    stamp_max_lead: float = _ro('how far an arm/state stamp may be ahead of the node clock after a '
                                'jump, s', range=(1e-4, 60.0))
    tolerance: float = _ro('default success tolerance, 1/m', range=(1e-4, 100.0))
    settle_time: float = _ro('time within tolerance after t_f for success, s', range=(0.0, 600.0))
    goal_timeout: float = _ro('time after t_f before a goal is aborted, s', range=(0.0, 3600.0))
    stale_timeout: float = _ro('time without a valid arm/state before holding and aborting, s',
                               range=(1e-3, 60.0))
    hold_rate: float = _ro('watchdog and held-target republishing rate, Hz', range=(0.5, 1000.0))
    max_dt: float = _ro('cap on the PI sample time, s', range=(1e-4, 10.0))
    time_source: str = _ro('time base of the loop: stamp (the arm/state capture stamps, on_state only) '
                           '| clock (this node\'s clock)', choices=('stamp', 'clock'))
    error_filter: float = _ro('time constant of the low-pass on the goal error the success test uses, s',
                              range=(0.0, 10.0))
    kp: tuple[float, ...] = param(REQUIRED, 'proportional gain per segment, m per 1/m (>= 0; run-time changeable)',
                                  read_only=False)
    ki: tuple[float, ...] = param(REQUIRED, 'integral gain per segment, m per (1/m s) (>= 0; run-time changeable)',
                                  read_only=False)
    feedforward: bool = param(REQUIRED, 'add the inverse fill->bend map feed-forward (run-time changeable)',
                              read_only=False)

    def __post_init__(self) -> None:
        if self.gas_volume0 < 0.0 and self.gas_volume0 != GAS_VOLUME_FROM_ARM:
            raise ValueError(f'parameter gas_volume0 must be {GAS_VOLUME_FROM_ARM:g} (the arm\'s) or >= 0 m^3, '
                             f'got {self.gas_volume0!r}')
        for name in ('max_velocity', 'max_acceleration'):
            v, limit = getattr(self, name), getattr(self, f'{name}_limit')
            if v > limit:
                raise ValueError(f'parameter {name} {v:g} is above {name}_limit {limit:g}')


@dataclass(eq=False)
class _Goal:
    """An accepted, running action goal (the loop's state is in :class:`ShapeController`)."""

    handle: Any                      # ServerGoalHandle; None once finished
    curvature: np.ndarray            # (N,) goal, 1/m
    active: np.ndarray               # (N,) bool
    t0: float                        # node clock, s
    done: Future = field(default_factory=Future)  # result: the ShapeTarget.Result, when it ends
    outcome: tuple[str, ShapeTarget.Result] | None = None
    last_feedback: float = -math.inf


class ConfigurationController(Node):
    """Algorithm 2 on the ``arm/shape`` action; see the module docstring."""

    def __init__(self, **node_kwargs) -> None:
        """:param node_kwargs: passed to :class:`rclpy.node.Node` (``context``, ``cli_args``,
        ``parameter_overrides``, ...); the node name defaults to ``configuration_controller``.
        :raises ValueError: (ArmSpecError, AllocationError, ControlError) for a bad configuration.
        """
        node_kwargs.setdefault('node_name', NODE_NAME)
        super().__init__(**node_kwargs)
        self.params = p = declare(self, ControllerParams, defaults=default_parameters())
        self.spec = ArmSpec.from_yaml(p.arm_file) if p.arm_file else ArmSpec.default()
        n = self.spec.n_segments
        options = LoopOptions(strategy=p.allocation, plane_angle=p.plane_angle,
                              prefill_volume=p.prefill_volume, neutral_position=p.neutral_position,
                              gas_volume0=None if p.gas_volume0 == GAS_VOLUME_FROM_ARM else p.gas_volume0,
                              settle_time=p.settle_time,
                              goal_timeout=p.goal_timeout, max_dt=p.max_dt,
                              error_filter=p.error_filter, max_duration=p.max_duration)
        self.loop = ShapeController(self.spec, list(p.kp), list(p.ki), options, feedforward=p.feedforward)

        self._lock = threading.RLock()
        self._goal: _Goal | None = None       # the action goal running, if any
        self._meas: np.ndarray | None = None
        self._meas_gamma = 0.0
        self._meas_time = -math.inf          # node clock, s, of the latest valid measurement
        self._meas_stamp = -math.inf         # its capture stamp, s (loop time with time_source stamp)
        self._meas_stamp_msg = None          # the same stamp as received (exact, for our stamps)
        self.cycles = 0                       # control steps done (diagnostics, benchmarks)
        self.states_skipped = 0               # arm/state not answered: a newer one was waiting
        self._warn_refused = Throttled(self)    # per refused arm/state: a check, at most one line a second
        self.stamps = StampGate(p.stamp_max_step, p.stamp_max_lead)  # the loop's stamp rule
        self._refused_reported = 0            # stamps refused (not before_clock) at the last diagnostics
        self.goals_refused = 0                # goals aborted at once (invalid, stopped, no state)
        self._stopped = StopsSeen()            # the latched stops the drivers report
        self.stops = 0                        # rising edges of a stop seen
        self._released = False                # held targets not republished (after a stop)
        self.watchdog_ticks = 0               # watchdog cycles run (diagnostics)

        self._control_group = MutuallyExclusiveCallbackGroup()
        self._action_group = ReentrantCallbackGroup()
        self._cmd_pub = self.create_publisher(CylinderCommand, 'cylinders/command', 10)
        self._cmd_msg, self._ref_msg = CylinderCommand(), ArmState()   # refilled by each control cycle
        self._ref_pub = self.create_publisher(ArmState, 'arm/reference', 10)
        # every sample is queued, and each callback answers only the newest (Algorithm 2: "when a
        # new measurement is available"), counting the others: see _newest_state
        self._state_sub = self.create_subscription(ArmState, 'arm/state', self._on_state, STATE_QUEUE_DEPTH,
                                                   callback_group=self._control_group)
        self._watchdog = self.create_timer(1.0 / p.hold_rate, self._on_watchdog,
                                           callback_group=self._control_group)
        # reliable, as the drivers and sim_hardware publish them: the edge to stopped is not lost
        self.create_subscription(CylinderState, 'cylinders/state',
                                 lambda m: self._on_stopped('cylinders', m.stopped), QoSProfile(depth=10),
                                 callback_group=self._control_group)
        self.create_subscription(StageState, 'stage/state',
                                 lambda m: self._on_stopped('stage', m.stopped), QoSProfile(depth=10),
                                 callback_group=self._control_group)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        # steady clock: reports before /clock arrives and at any real-time factor
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics,
                                             callback_group=self._control_group,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._control_timer = None
        if p.control_mode == 'fixed_rate':
            self._control_timer = self.create_timer(1.0 / p.control_rate, self._on_control_timer,
                                                    callback_group=self._control_group)
        self._action = ActionServer(self, ShapeTarget, 'arm/shape', self._execute,
                                    goal_callback=lambda _goal: GoalResponse.ACCEPT,
                                    cancel_callback=lambda _handle: CancelResponse.ACCEPT,
                                    callback_group=self._action_group, result_timeout=RESULT_TIMEOUT)
        self.add_on_set_parameters_callback(self._validate_runtime_params)
        self.add_post_set_parameters_callback(self._apply_runtime_params)
        self.get_logger().info(
            f'{n} segments, allocation {p.allocation}, control {p.control_mode}'
            + (f' at {p.control_rate:g} Hz' if self._control_timer else '')
            + f', kp {self.loop.pi.gains.kp.tolist()}, ki {self.loop.pi.gains.ki.tolist()}, '
              f'feed-forward {"on" if self.loop.feedforward else "off"}')

    # ------------------------------------------------------------------ parameters

    def _validate_runtime_params(self, parameters) -> SetParametersResult:
        kp, ki = self.loop.pi.gains.kp, self.loop.pi.gains.ki
        for prm in parameters:
            if prm.name == 'kp':
                kp = prm.value
            elif prm.name == 'ki':
                ki = prm.value
            elif prm.name == 'feedforward' and not isinstance(prm.value, bool):
                return SetParametersResult(successful=False, reason='feedforward must be a bool')
        try:
            self.loop.make_gains(kp, ki)
        except (ControlError, TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_runtime_params(self, parameters) -> None:
        with self._lock:
            for prm in parameters:
                if prm.name == 'feedforward':
                    self.loop.feedforward = bool(prm.value)
            if any(prm.name in ('kp', 'ki') for prm in parameters):
                self.loop.set_gains(self.get_parameter('kp').value, self.get_parameter('ki').value)
                self.get_logger().info(f'gains now kp {self.loop.pi.gains.kp.tolist()}, '
                                       f'ki {self.loop.pi.gains.ki.tolist()}')

    # ------------------------------------------------------------------ helpers

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_stamps(self) -> bool:
        """Whether the loop runs on the measurements' capture stamps (``time_source: stamp`` in
        ``on_state`` mode, once a stamped measurement has arrived): independent of processing
        delays and /clock delivery."""
        return (self.params.time_source == 'stamp' and self._control_timer is None
                and math.isfinite(self._meas_stamp) and self._meas_stamp > 0.0)

    def _loop_time(self, now: float) -> float:
        """Time of the loop (trajectory, PI sample time, settling), s: the latest measurement's
        capture stamp (see :meth:`_on_stamps`) or the node clock ``now``."""
        return self._meas_stamp if self._on_stamps() else now

    def _loop_stamp(self):
        """Stamp of what this cycle publishes: the answered measurement's own stamp when the
        loop runs on stamps (exact, not rebuilt from a float), else the node clock."""
        return self._meas_stamp_msg if self._on_stamps() else self.get_clock().now().to_msg()

    def _fresh(self, now: float) -> bool:
        return self._meas is not None and now - self._meas_time <= self.params.stale_timeout

    def _finish(self, goal: _Goal, status: str, message: str, now: float) -> None:
        """End a goal: its terminal state, then its result to the action server (lock held)."""
        if goal.handle is None or goal.outcome is not None:
            return
        handle, goal.handle = goal.handle, None
        goal.outcome = (status, result_msg(status == 'succeeded', message, self._meas,
                                           goal.curvature, now - goal.t0))
        if status == 'succeeded':  # (rclpy: one severity per call site)
            handle.succeed()
            self.get_logger().info(f'goal succeeded: {message}')
        else:
            if status == 'canceled':
                handle.canceled()
            else:
                handle.abort()
            self.get_logger().warning(f'goal {status}: {message}')
        goal.done.set_result(goal.outcome[1])

    # ------------------------------------------------------------------ control loop

    def _judges_stamps(self) -> bool:
        """Whether the loop's time comes from the stamps, so that they must pass the stamp rule."""
        return self.params.time_source == 'stamp' and self._control_timer is None

    def _newest_state(self, msg: ArmState) -> ArmState:
        """``msg`` or, when newer ``arm/state`` samples are already waiting, the newest of them;
        the others are counted in :attr:`states_skipped` (executor thread)."""
        sub = self._state_sub
        skipped = 0
        with sub.handle:
            while (got := sub.handle.take_message(ArmState, False)) is not None:
                skipped += 1
                msg = got[0]
        if skipped:
            with self._lock:
                self.states_skipped += skipped
        return msg

    def _on_state(self, msg: ArmState) -> None:
        msg = self._newest_state(msg)
        m = arm_state_to_numpy(msg, self.spec.n_segments)
        now = self._now()
        if not m.valid or m.age > self.params.stale_timeout:
            return
        with self._lock:
            if self._judges_stamps():
                last = self.stamps.last
                why = self.stamps.judge(m.stamp, now)
                if why is not None:
                    if why != 'before_clock':
                        self._warn_refused.warn(
                            f'arm/state refused ({why}): stamp {m.stamp:.6f} s, last accepted '
                            f'{last:.6f} s, clock {now:.6f} s; holding ({self.stamps.total_refused} '
                            'refused so far)')
                    return
            self._meas = m.curvature
            self._meas_gamma = m.gamma
            self._meas_time = now - m.age
            self._meas_stamp = m.stamp
            self._meas_stamp_msg = msg.header.stamp
        if self._control_timer is None:
            self.control_step(now)

    def _on_control_timer(self) -> None:
        self.control_step(self._now())

    def control_step(self, now: float) -> None:
        """One cycle of driveSegments at node time ``now`` (s) on the latest measurement."""
        with self._lock:
            t_loop = self._loop_time(now)
            if not self.loop.running or not self._fresh(now):
                return  # idle or holding; stale data: the watchdog decides
            goal = self._goal
            if goal is not None and goal.handle is not None and goal.handle.is_cancel_requested:
                self._finish(goal, 'canceled', 'canceled: holding the cylinders', now)
                self.loop.hold()
                return
            out = self.loop.step(t_loop, self._meas)
            if out is None:
                return
            self.cycles += 1
            stamp = self._loop_stamp()
            # one message per publisher, refilled every cycle (rclpy serializes on publish)
            self._cmd_pub.publish(cylinder_command_msg(out.positions, stamp, self._cmd_msg))
            self._ref_pub.publish(reference_msg(out.reference, stamp, self._meas_gamma, self.spec.lengths,
                                                self._ref_msg))
            if goal is None or goal.handle is None:
                return
            if now - goal.last_feedback >= 1.0 / self.params.feedback_rate:
                goal.last_feedback = now
                goal.handle.publish_feedback(feedback_msg(out.reference, self._meas, goal.active))
            err = out.error_filtered[goal.active]
            if out.status is LoopStatus.SUCCEEDED:
                self._finish(goal, 'succeeded', f'reached the goal: max |low-passed error| '
                             f'{np.max(np.abs(err)):.3f} 1/m after {out.t:.2f} s', now)
            elif out.status is LoopStatus.TIMED_OUT:
                self._finish(goal, 'aborted', f'timeout: not within tolerance for '
                             f'{self.params.settle_time:g} s by {self.params.goal_timeout:g} s after '
                             f't_f (low-passed errors {np.round(err, 3).tolist()} 1/m); holding the '
                             'cylinders', now)

    def _on_watchdog(self) -> None:
        now = self._now()
        with self._lock:
            self.watchdog_ticks += 1
            goal = self._goal
            if self.loop.running and not self._fresh(now):
                age = now - self._meas_time
                self.loop.hold()
                refused = self.stamps.total_refused
                message = (f'stale measurements: no valid arm/state for {age:.2f} s (stale_timeout '
                           f'{self.params.stale_timeout:g} s'
                           + (f'; {refused} arm/state refused for their stamps so far' if refused else '')
                           + '); holding the cylinders until a new goal')
                if goal is not None and goal.handle is not None:
                    self._finish(goal, 'aborted', message, now)
                else:
                    self.get_logger().warning(message)
            elif (self.loop.running and goal is not None and goal.handle is not None
                  and goal.handle.is_cancel_requested):
                self._finish(goal, 'canceled', 'canceled: holding the cylinders', now)
                self.loop.hold()
            held = self.loop.held_positions
            if not self.loop.running and held is not None and not self._released:
                self._cmd_pub.publish(cylinder_command_msg(held, self.get_clock().now().to_msg()))

    def _stop_reason(self) -> str | None:
        """Why goals are refused now (a latched stop), or None (lock held)."""
        return self._stopped.reason()

    def _on_stopped(self, which: str, stopped: bool) -> None:
        """``cylinders/state`` / ``stage/state``: act on the edge of their ``stopped`` field."""
        stopped = bool(stopped)
        with self._lock:
            if not self._stopped.update(which, stopped):
                return
            if not stopped:
                self.get_logger().info(f'{which} no longer stopped: goals are accepted again '
                                       '(nothing moves until a new goal)')
                return
            self.stops += 1
            self.loop.hold()
            self._released = True   # the drivers are off: republishing would re-energise on enable
            message = (f'{which} stopped (latched): goal aborted; the cylinders are no longer '
                       f'commanded until {which}/enable and a new goal')
            goal = self._goal
            if goal is not None and goal.handle is not None:
                self._finish(goal, 'aborted', message, self._now())
            else:
                self.get_logger().warning(message)

    def _state_name(self) -> str:
        """What the controller is doing, for /diagnostics (lock held)."""
        if self._stopped.any():
            return 'stopped'
        goal = self._goal
        if self.loop.running:
            return 'goal running' if goal is not None and goal.handle is not None else 'regulating'
        if self.loop.held_positions is None:
            return 'idle'
        return 'released' if self._released else 'holding'

    def _publish_diagnostics(self) -> None:
        with self._lock:
            state = self._state_name()
            refused = dict(self.stamps.refused)
            total = self.stamps.total_refused
            bad = total - refused['before_clock']      # waiting for /clock is no fault
            recent = bad - self._refused_reported
            self._refused_reported = bad
            values = {'state': state, 'cycles': self.cycles, 'states_skipped': self.states_skipped,
                      'stamps_accepted': self.stamps.accepted,
                      'stamps_refused': total,
                      **{f'stamps_refused_{k}': v for k, v in refused.items()},
                      'clock_resets': self.stamps.clock_resets, 'last_stamp': f'{self.stamps.last:.9f}',
                      'goals_refused': self.goals_refused, 'stops': self.stops,
                      'watchdog_ticks': self.watchdog_ticks,
                      'cylinders_stopped': self._stopped['cylinders'],
                      'stage_stopped': self._stopped['stage']}
        level, message = DiagnosticStatus.OK, state
        if state == 'stopped':
            level, message = DiagnosticStatus.WARN, self._stop_reason() or state
        if recent > 0:
            level = DiagnosticStatus.WARN
            message = f'{state}; {recent} arm/state refused for their stamps in the last second'
        self._diag_pub.publish(diagnostics.array(self, [diagnostics.status(
            f'{self.get_name()}: control', level, message, values)]))

    # ------------------------------------------------------------------ action

    def _start_goal(self, handle, now: float) -> _Goal:
        """Validate and start a goal (lock held). :raises GoalError: with the reason."""
        p = self.params
        try:
            g = shape_goal_from_msg(handle.request, self.spec, p.max_velocity, p.max_acceleration,
                                    p.tolerance, p.max_velocity_limit, p.max_acceleration_limit)
        except GoalError as exc:
            raise GoalError(f'invalid goal: {exc}') from exc
        stop = self._stop_reason()
        if stop is not None:
            raise GoalError(stop)
        if not self._fresh(now):
            raise GoalError('no valid arm/state within the last '
                            f'{p.stale_timeout:g} s: cannot start from the measured shape')
        try:   # planned before the running goal is preempted: a refused plan leaves it running
            traj = self.loop.start(g.curvature, g.active, g.max_velocity, g.max_acceleration, g.tolerance,
                                   self._loop_time(now), self._meas)
        except ControlError as exc:
            raise GoalError(f'invalid goal: {exc}') from exc
        self._released = False
        if self._goal is not None:
            self._finish(self._goal, 'aborted', 'preempted by a new goal', now)
        goal = _Goal(handle=handle, curvature=g.curvature, active=g.active, t0=now)
        self._goal = goal
        self.get_logger().info(
            f'goal accepted: kappa_f {np.round(g.curvature, 3).tolist()} active {g.active.tolist()} '
            f'from {np.round(traj.k0, 3).tolist()} at {np.round(traj.v0, 3).tolist()} 1/(m s), '
            f't_f {traj.duration:.2f} s')
        return goal

    def _execute(self, handle) -> ShapeTarget.Result | Future:
        """Start the goal; the future of its result, completed by the control loop or the
        watchdog when it ends (:meth:`_finish`). A refused goal: aborted, its result at once."""
        now = self._now()
        with self._lock:
            try:
                goal = self._start_goal(handle, now)
            except (GoalError, AllocationError, ValueError) as exc:
                message = str(exc)
                self.goals_refused += 1
                self.get_logger().warning(f'goal aborted: {message}')
                handle.abort()
                return result_msg(False, message, self._meas, None, 0.0)
        return goal.done

    def destroy_node(self) -> None:
        with self._lock:
            if self._goal is not None:
                self._finish(self._goal, 'aborted', 'node shutting down', self._now())
        self._action.destroy()
        super().destroy_node()


def make_node(**node_kwargs) -> ConfigurationController:
    """The node, for composition (``context``, ``cli_args``, ``parameter_overrides``, ...)."""
    return ConfigurationController(**node_kwargs)


def main(args=None) -> int:
    """Run the controller; 2 when a parameter is refused."""
    return run(make_node, NODE_NAME, events_executor, args)


if __name__ == '__main__':
    raise SystemExit(main())
