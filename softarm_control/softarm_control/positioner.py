"""``positioner``: Algorithm 5 of the paper (Sec. 6.3, Fig. 27) on ``arm/move_to_point``.

Brings the end effector to a point in 3-D:

1. **Goal** (``arm/move_to_point``, ``softarm_msgs/action/MoveToPoint``), the point in
   ``arm_base`` plus T_offset (``moveToObject``: the target is an object's centre, T_offset
   the translation to the end-effector goal point): the goal's ``offset`` field, or the
   ``target_offset`` parameter when that field is all zero. Every request is *accepted*; an invalid or unreachable one is then **aborted at once
   with the reason**, before anything moves (a rejection could not tell the client why).
   Reachable means: :func:`softarm.ik.inverse_kin` finds a configuration with the base at its
   latest measured curvature (the exact form of "inside the statically reachable envelope"),
   or one whose tip is within the goal's tolerance of it — and the arm can hold it: every plan
   is made inside :class:`softarm.positioning.ArmLimits` for the scene's ``gravity`` (the fills
   the plan needs within the rupture guard, by the statics model) and, with
   ``predict_base_sag``, for the base the arm will have under the planned shape (the statics'
   equilibrium, offset by the measured base's miss of it), not the base measured before the move.
2. γ = atan2(y, x) over the full circle (:func:`softarm.positioning.sagittal_target`; the printed
   arctan(y/x) loses the quadrant), taken as the equivalent angle (mod 2π) inside the stage's
   range ``[StageState.min_angle, max_angle]`` nearest the current stage angle
   (:func:`softarm.positioning.stage_angle_within`; both limits 0: (−π, π]), so that no series
   of goals winds the stage and the tubing through it; a goal with no equivalent inside is
   aborted with the reason. The stage is turned through ``stage/rotate`` (awaited). The current
   angle and the range are the latest ``stage/state``'s (before one arrives: ``arm/state``'s γ
   and (−π, π]).
3. The loop: on each new ``arm/state`` after the previous move — IK in the sagittal plane from the
   measured passive-base curvature, warm-started from the measured configuration; a goal to
   ``arm/shape`` (base passive), awaited; the tip (Algorithm 4 on the measured state, as the
   paper's loop condition) compared with the goal.
   **Re-plan mid-move**: the printed loop re-plans on *every* measurement, and its inverseKin
   depends on the measurement only through κ_meas₁ (the goal is fixed). So while a shape goal
   runs, every new ``arm/state`` whose passive-base curvature differs from the one the running
   plan was made for by more than ``replan_base_change`` gets a new IK solution, sent at once
   as a new ``arm/shape`` goal: the configuration controller preempts the running goal and
   starts the new trajectory from its current reference with the PI continuing (no bump). A
   measurement with an unchanged base would give the same plan, so none is sent
   (``replan_base_change`` = 0 turns this off: then each shape goal is awaited to its end).
   **Only at rest** (``replan_quiet_window``): a re-plan is made only when the measured base has
   moved less than ``replan_base_change`` over the last window (and a whole window has passed
   since the last shape goal was sent). The plan is a statics one (the base as it will stay
   under the planned shape); the heavy base swings when the arm moves, and re-planning on the
   swing's measurements changed the load, which swung the base back: in the hanging scene the
   plans chased a swing of 0 ↔ −2 1/m until the shape goal's timeout (a limit cycle). At rest,
   the measured base is the equilibrium for the shape being driven, which the plan assumes.
   Feedback every iteration (distance, iteration, plan). It ends when the tip is within
   ``tolerance`` (success), at
   ``max_iterations``, or when the tip stops approaching (contact, Fig. 27b) — these two with
   the distance and the reason.
   Addition to the printed loop (``correct_target``, default on): each plan aims at the goal
   plus the accumulated measured miss after every *settled* shape goal, so that the
   controller's steady-state curvature error does not leave a constant tip offset (the printed
   loop re-plans only for the base's change).
4. **Cancel** reaches both the running ``arm/shape`` goal and the ``stage/rotate`` goal; the
   result is *canceled* with the distance at that moment.
5. **Stops**: when ``cylinders/state.stopped`` or ``stage/state.stopped`` turns true (a latched
   stop), the running goal is aborted with the reason and its ``arm/shape`` / ``stage/rotate``
   goals are canceled; goals are refused while either is stopped (both topics reliable, as the
   drivers and ``sim_hardware`` publish them).

The policy (goal point, plans, re-plan rules, target correction, approach monitoring) is
:mod:`softarm.positioning`; this node adapts it to the actions and topics.

Never blocking: the execute callback is a coroutine awaiting futures (action client futures,
"next arm/state", deadlines, the cancel request; :mod:`softarm_ros.futures`), so one goal is
served while the executor keeps spinning; callbacks are in a reentrant group, ``main`` spins a
``MultiThreadedExecutor``. One goal at a time: a new goal preempts (aborts) the running one.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math
import threading

import numpy as np
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import Point
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.task import Future
from softarm_msgs.action import MoveToPoint, RotateStage, ShapeTarget
from softarm_msgs.msg import ArmState, CylinderState, StageState
# not rclpy's: its 7.1 ActionClient can drop an answer taken by another thread (rclpy#1123), and
# its 7.1 MultiThreadedExecutor busy-loops with the GIL held (rclpy#1452)
from softarm_ros.actions import ActionClient
from softarm_ros.executors import MultiThreadedExecutor
from softarm_ros.futures import Deadlines, Interrupted, Latest, first, settle, wait_for
from softarm_ros.node import run
from softarm_ros.params import declare, param
from softarm_ros.safety import StopsSeen

from softarm.arm import ArmSpec
from softarm.ik import planar_bounds_from_spec
from softarm.positioning import (ApproachMonitor, ArmLimits, GoalError, LimitedPlan, ReplanGate,
                                 StageLimitError, goal_point, plan_iteration, plan_within_limits,
                                 sagittal_target, shape_failure_is_fatal, stage_angle_within,
                                 steady_state_correction, tip_position)
from softarm_control.conversions import arm_state_to_numpy

__all__ = ['Positioner', 'PositionerParams', 'make_node', 'main']

NODE_NAME = 'positioner'


def _three_finite(v: tuple[float, ...]) -> str | None:
    return None if len(v) == 3 and all(math.isfinite(x) for x in v) else 'must be 3 finite numbers'


@dataclass(frozen=True)
class PositionerParams:
    """Read-only parameters, read once at construction (units: m, s, 1/m, rad)."""

    arm_file: str = param('', "ArmSpec YAML; '' = ArmSpec.default()")
    tolerance: float = param(0.002, 'default success distance (epsilon of Algorithm 5), m', range=(1e-5, 0.1))
    max_iterations: int = param(10, 'default limit of plan-and-move iterations', range=(1, 1000))
    min_progress: float = param(0.0005, 'an iteration that brings the tip less than this closer makes no progress, m',
                                range=(0.0, 0.1))
    stall_iterations: int = param(2, 'iterations without progress before ending (contact), count', range=(1, 100))
    replan_base_change: float = param(0.1, 'a running shape goal is re-planned when the measured passive-base '
                                           'curvature moved this far from the one it was planned for, 1/m '
                                           '(0 = never: await each shape goal)', range=(0.0, 100.0))
    replan_min_interval: float = param(0.2, 'shortest time between two mid-move re-plans, s (node clock)',
                                       range=(0.0, 60.0))
    replan_quiet_window: float = param(1.0, 'a mid-move re-plan is made only when the measured passive base moved '
                                            'less than replan_base_change over this last window (the base at '
                                            'rest, not swinging), s (node clock; 0 = re-plan on any change)',
                                       range=(0.0, 60.0))
    target_offset: tuple[float, float, float] = param(
        [0.0, 0.0, 0.0], "T_offset used when a goal's offset is all zero: added to the target "
                         "(object centre -> end-effector goal point), m",
        convert=lambda v: tuple(float(x) for x in v), validate=_three_finite)
    correct_target: bool = param(True, 'aim each plan at the goal plus the accumulated measured miss')
    max_correction: float = param(0.03, 'largest accumulated target correction, m', range=(0.0, 0.2))
    shape_tolerance: float = param(0.05, 'tolerance of the arm/shape goals, 1/m (0 = the controller default)',
                                   range=(0.0, 10.0))
    shape_max_velocity: float = param(0.0, 'kdot_max of the arm/shape goals, 1/(m s) (0 = controller default)',
                                      range=(0.0, 1e3))
    move_timeout: float = param(30.0, 'longest wait for one arm/shape goal (with its mid-move re-plans), s',
                                range=(0.1, 3600.0))
    stage_timeout: float = param(60.0, 'longest wait for the stage turn, s', range=(0.1, 3600.0))
    state_timeout: float = param(2.0, 'longest wait for a new valid arm/state, s', range=(0.01, 60.0))
    stage_tolerance: float = param(0.01, 'arm/state gamma must be this close to the turned stage, rad',
                                   range=(1e-5, 1.0))
    server_timeout: float = param(2.0, 'wait for the arm/shape and stage/rotate servers, s', range=(0.0, 60.0))
    gravity: float = param(9.80665, 'gravity along +z of arm_base the plans hold the arm against, m/s^2 '
                                    '(0 = a gravity-free scene): the base sag predicted and the fills the '
                                    'rupture guard allows, from softarm.statics', range=(0.0, 100.0))
    predict_base_sag: bool = param(True, "plan for the passive base's sag under the planned shape (statics "
                                         'equilibrium, offset by the measured miss of the model)')
    max_fill_ratio: float = param(0.98, 'largest channel fill a plan may need, fraction of the rupture '
                                        "guard's fill (by the statics model); 0 = plan in ArmSpec's "
                                        'curvature limits alone, from the measured base', range=(0.0, 1.0))


class _Aborted(Exception):
    """Ends a goal with a result; ``status`` is ``'aborted'`` or ``'canceled'``."""

    def __init__(self, status: str, message: str):
        super().__init__(message)
        self.status = status


def _angle_diff(a: float, b: float) -> float:
    """|a − b| modulo 2π, in [0, π], rad."""
    return abs(math.remainder(a - b, 2.0 * math.pi))


class Positioner(Node):
    """Algorithm 5 (moveToPoint) on the ``arm/move_to_point`` action; see the module docstring."""

    def __init__(self, **node_kwargs) -> None:
        """:param node_kwargs: to :class:`rclpy.node.Node` (``context``, ``cli_args``,
        ``parameter_overrides``, ...); the node name defaults to ``positioner``.
        :raises ValueError: (ArmSpecError) for a bad arm file.
        """
        node_kwargs.setdefault('node_name', NODE_NAME)
        super().__init__(**node_kwargs)
        self.params = p = declare(self, PositionerParams)
        self.spec = ArmSpec.from_yaml(p.arm_file) if p.arm_file else ArmSpec.default()
        self.limits = ArmLimits(self.spec, p.gravity, p.max_fill_ratio) if p.max_fill_ratio > 0 else None
        self._lock = threading.RLock()
        self._states: Latest = Latest()        # valid MeasuredStates, counted
        self._active = None                    # the running goal's _Run
        self._stopped = StopsSeen()            # the latched stops the drivers report
        self._stage_state: StageState | None = None    # latest stage/state (angle, range)
        self._group = ReentrantCallbackGroup()
        self.create_subscription(ArmState, 'arm/state', self._on_state, 10, callback_group=self._group)
        self.create_subscription(CylinderState, 'cylinders/state',
                                 lambda m: self._on_stopped('cylinders', m.stopped), QoSProfile(depth=10),
                                 callback_group=self._group)
        self.create_subscription(StageState, 'stage/state', self._on_stage_state, QoSProfile(depth=10),
                                 callback_group=self._group)
        self._shape = ActionClient(self, ShapeTarget, 'arm/shape', callback_group=self._group)
        self._stage = ActionClient(self, RotateStage, 'stage/rotate', callback_group=self._group)
        self._deadlines = Deadlines(self, 0.02, callback_group=self._group)
        self._server = ActionServer(self, MoveToPoint, 'arm/move_to_point', self._execute,
                                    goal_callback=lambda _g: GoalResponse.ACCEPT,
                                    cancel_callback=self._on_cancel, callback_group=self._group)
        self.get_logger().info(
            f'{self.spec.n_segments} segments, tolerance {p.tolerance * 1e3:g} mm, at most '
            f'{p.max_iterations} iterations, offset {list(p.target_offset)} m, '
            f'target correction {"on" if p.correct_target else "off"}')

    @property
    def _state(self):
        """The latest valid measured state, or None."""
        return self._states.value

    # ------------------------------------------------------------------ subscriptions, cancel

    def _now(self) -> float:
        return self._deadlines.now()

    def _on_state(self, msg: ArmState) -> None:
        m = arm_state_to_numpy(msg, self.spec.n_segments)
        if not m.valid or m.age > self.params.state_timeout:
            return
        if m.length.shape != (self.spec.n_segments,) or not np.all(m.length > 0):
            m = dataclasses.replace(m, length=np.asarray(self.spec.total_lengths, dtype=float))
        self._states.push(m)

    def _on_stage_state(self, msg: StageState) -> None:
        with self._lock:
            self._stage_state = msg
        self._on_stopped('stage', msg.stopped)

    def _on_stopped(self, which: str, stopped: bool) -> None:
        """On the edge to ``stopped``: end the running goal (its children are canceled)."""
        stopped = bool(stopped)
        with self._lock:
            if not self._stopped.update(which, stopped):
                return
            run = self._active
        if not stopped:
            self.get_logger().info(f'{which} no longer stopped: goals are accepted again')
        elif run is not None and not run.stopped.done():
            run.stopped.set_result(f'{which} stopped (latched): goal aborted, its arm/shape and '
                                   'stage/rotate goals canceled')

    def _on_cancel(self, _handle) -> CancelResponse:
        with self._lock:
            run = self._active
        if run is not None and not run.cancel.done():
            run.cancel.set_result('cancel')
        return CancelResponse.ACCEPT

    # ------------------------------------------------------------------ waiting without blocking

    async def _wait(self, run: '_Run', fut: Future, timeout: float, what: str):
        """Await ``fut``; raise on cancel (canceled), preemption or a stop (aborted) or after
        ``timeout`` s of node time (TimeoutError)."""
        try:
            return await wait_for(fut, self._deadlines, timeout, what, run.interrupts())
        except Interrupted as exc:
            if exc.name == 'cancel':
                raise _Aborted('canceled', f'canceled while waiting for {what}') from None
            if exc.name == 'preempt':
                raise _Aborted('aborted', 'preempted by a new goal') from None
            raise _Aborted('aborted', exc.value) from None

    async def _next_state(self, run: '_Run', after_seq: int | None = None):
        try:
            return await self._wait(run, self._states.after(after_seq), self.params.state_timeout,
                                    'valid arm/state')
        except TimeoutError as exc:
            raise _Aborted('aborted', str(exc)) from exc

    async def _server_ready(self, run: '_Run', client: ActionClient, name: str) -> bool:
        deadline = self._now() + self.params.server_timeout
        while not client.server_is_ready():
            if self._now() > deadline:
                return False
            try:
                await self._wait(run, self._deadlines.after(0.05), 1.0, f'{name} server')
            except TimeoutError:
                pass
        return True

    # ------------------------------------------------------------------ the algorithm

    def _plan(self, state, goal_xy: np.ndarray, kappa_init=None) -> LimitedPlan:
        """:func:`softarm.positioning.plan_within_limits` from a measured state: the spec's
        curvature limits and what the actuation holds under ``gravity``."""
        return plan_within_limits(goal_xy, state.curvature, state.length,
                                  planar_bounds_from_spec(self.spec, state.length), self.limits, kappa_init,
                                  self.params.predict_base_sag)

    async def _execute(self, handle) -> MoveToPoint.Result:
        run = _Run(handle)
        with self._lock:
            if self._active is not None and not self._active.preempt.done():
                self._active.preempt.set_result(True)
            self._active = run
        try:
            status, message = await self._move(run)
        except _Aborted as exc:
            status, message = exc.status, str(exc)
            await self._cancel_children(run)
        except TimeoutError as exc:          # a peer did not answer in time
            status, message = 'aborted', f'timeout: {exc}'
            await self._cancel_children(run)
        except Exception as exc:             # noqa: BLE001 - the node boundary: a clear result
            self.get_logger().error(f'goal failed with {type(exc).__name__}: {exc}')
            status, message = 'aborted', f'internal error: {type(exc).__name__}: {exc}'
            await self._cancel_children(run)
        finally:
            with self._lock:
                if self._active is run:
                    self._active = None
        result = self._result(run, status == 'succeeded', message)
        if status == 'succeeded':
            handle.succeed()
            self.get_logger().info(f'goal succeeded: {message}')
        else:
            if status == 'canceled' and handle.is_cancel_requested:
                handle.canceled()
            else:
                handle.abort()
            self.get_logger().warning(f'goal {status}: {message}')
        return result

    def _result(self, run: '_Run', success: bool, message: str) -> MoveToPoint.Result:
        r = MoveToPoint.Result(success=bool(success), message=message, iterations=run.iterations)
        st = self._state
        r.distance = math.nan
        if st is not None:
            _, tip3 = tip_position(st.curvature, st.length, st.gamma)
            r.reached = Point(x=float(tip3[0]), y=float(tip3[1]), z=float(tip3[2]))
            r.curvature = [float(k) for k in st.curvature]
            if run.target is not None:
                r.distance = float(np.linalg.norm(tip3 - run.target))
        return r

    async def _cancel_children(self, run: '_Run') -> None:
        """Cancel the running arm/shape and stage/rotate goals, if any, and await the servers'
        answers (at most ``server_timeout`` s), so that the result is sent after they stopped."""
        timeout = self.params.server_timeout
        pending = []
        for send_attr, goal_attr in (('shape_send', 'shape_goal'), ('stage_send', 'stage_goal')):
            send = getattr(run, send_attr)
            setattr(run, send_attr, None)
            if send is not None and getattr(run, goal_attr) is None:
                # canceled while the server's answer to our goal was on its way: the goal may be
                # accepted and running there, so wait for the answer and cancel that goal too
                await settle(send, self._deadlines, timeout)
                gh = send.result() if send.done() else None
                if gh is not None and gh.accepted:
                    setattr(run, goal_attr, gh)
        for gh in (run.shape_goal, run.stage_goal):
            if gh is not None and gh.status in (GoalStatus.STATUS_ACCEPTED, GoalStatus.STATUS_EXECUTING,
                                                GoalStatus.STATUS_UNKNOWN):
                pending.append(gh.cancel_goal_async())
        run.shape_goal = run.stage_goal = None
        for fut in pending:
            await settle(fut, self._deadlines, timeout)

    async def _move(self, run: '_Run') -> tuple[str, str]:
        p = self.params
        with self._lock:
            stop = self._stopped.reason()
        if stop is not None:
            return 'aborted', stop
        req = run.handle.request
        try:
            target = goal_point([req.target.x, req.target.y, req.target.z],
                                [req.offset.x, req.offset.y, req.offset.z], p.target_offset)
        except GoalError as exc:
            return 'aborted', str(exc)
        tol = float(req.tolerance) if req.tolerance > 0 else p.tolerance
        max_it = int(req.max_iterations) if req.max_iterations > 0 else p.max_iterations
        if not math.isfinite(tol) or tol < 0:
            return 'aborted', f'invalid goal: tolerance must be finite and >= 0, got {req.tolerance}'
        run.target = target
        state = self._state
        if state is None:
            try:
                state = await self._next_state(run)
            except _Aborted as exc:
                if exc.status == 'canceled':
                    raise
                return 'aborted', ('no valid arm/state: cannot plan from the measured base '
                                   f'curvature ({exc})')
        with self._lock:
            stage = self._stage_state
        current = (float(stage.angle) if stage is not None and math.isfinite(stage.angle)
                   else float(state.gamma))
        gamma, gx, gy = sagittal_target(target, current)
        try:
            gamma = stage_angle_within(gamma, current, *((stage.min_angle, stage.max_angle)
                                                         if stage is not None else (0.0, 0.0)))
        except StageLimitError as exc:
            return 'aborted', f'unreachable for the stage: {exc}'
        goal_xy = np.array([gx, gy])
        # Reachability before anything moves (exact: the IK with the measured base curvature).
        # A goal whose nearest reachable tip is within the tolerance is accepted: success is
        # judged with that tolerance, and the measured lengths may put a point at the
        # envelope's edge (straight down) a fraction of a millimetre outside it.
        first_plan = self._plan(state, goal_xy)
        if not first_plan.ok and (first_plan.plan.success or first_plan.plan.residual > tol):
            return 'aborted', (f'unreachable: target {np.round(target, 4).tolist()} m is outside the '
                               f'statically reachable envelope for the measured base curvature '
                               f'{state.curvature[0]:.3f} 1/m ({first_plan.reason or first_plan.plan.message})')
        for client, name in ((self._stage, 'stage/rotate'), (self._shape, 'arm/shape')):
            if not await self._server_ready(run, client, name):
                return 'aborted', f'{name} server not available within {p.server_timeout:g} s'
        # 1. Turn the stage into the target's sagittal plane (by the angle inside its range: a
        # wound stage turns back even when the plane is the same).
        if abs(gamma - current) > p.stage_tolerance:
            run.stage_send = self._stage.send_goal_async(RotateStage.Goal(angle=float(gamma)))
            gh = await self._wait(run, run.stage_send, p.server_timeout + 10.0, 'stage/rotate to accept the goal')
            run.stage_send = None
            if not gh.accepted:
                return 'aborted', 'stage/rotate refused the goal'
            run.stage_goal = gh
            try:
                res = await self._wait(run, gh.get_result_async(), p.stage_timeout, 'the stage turn')
            except TimeoutError as exc:
                return 'aborted', f'stage: {exc}'
            run.stage_goal = None
            if res.status != GoalStatus.STATUS_SUCCEEDED or not res.result.success:
                return 'aborted', f'stage/rotate failed: {res.result.message}'
        # 2. Wait for a measurement in the new plane.
        state = await self._next_state(run)
        until = self._now() + max(1.0, 5.0 * p.state_timeout)
        while _angle_diff(state.gamma, gamma) > p.stage_tolerance:   # stage may report wrapped
            if self._now() > until:
                return 'aborted', (f'arm/state gamma {state.gamma:.4f} rad never reached the stage '
                                   f'angle {gamma:.4f} rad')
            state = await self._next_state(run)
        # 3. Algorithm 5's loop.
        monitor = ApproachMonitor(tol, max_it, p.min_progress, p.stall_iterations)
        _, tip3 = tip_position(state.curvature, state.length, state.gamma)
        outcome, reason = monitor.update(float(np.linalg.norm(tip3 - target)))
        correction = np.zeros(2)
        while outcome is None:
            run.iterations += 1
            it = plan_iteration(goal_xy, correction, state.curvature, state.length,
                                planar_bounds_from_spec(self.spec, state.length), p.max_correction,
                                self.limits, p.predict_base_sag)
            plan, correction = it.plan, it.correction
            if it.unreachable:
                return 'aborted', f'iteration {run.iterations}: {it.unreachable}'
            if it.nearest:
                self.get_logger().warning(f'iteration {run.iterations}: goal just outside the envelope '
                                          f'for base curvature {state.curvature[0]:.3f} 1/m; '
                                          f'planning the nearest reachable tip ({plan.residual * 1e3:.1f} mm off)')
            run.handle.publish_feedback(MoveToPoint.Feedback(
                distance=float(monitor.distances[-1]), iteration=run.iterations,
                curvature_plan=[float(k) for k in plan.kappa]))
            self.get_logger().info(f'iteration {run.iterations}: {monitor.distances[-1] * 1e3:.2f} mm '
                                   f'to go, plan {np.round(plan.kappa, 3).tolist()}')
            fatal, settled, sent = await self._drive(run, plan.kappa, it.base, it.aim)
            if fatal:
                return 'aborted', fatal
            state = await self._next_state(run, self._states.seq)
            tip_xy, tip3 = tip_position(state.curvature, state.length, state.gamma)
            outcome, reason = monitor.update(float(np.linalg.norm(tip3 - target)))
            if p.correct_target and settled:
                # only a settled shape tells the steady-state miss; an unsettled one (timeout,
                # contact) would feed the controller's transient into the target
                correction = steady_state_correction(state.curvature, sent, state.length, tip_xy,
                                                     p.max_correction)
        run.handle.publish_feedback(MoveToPoint.Feedback(distance=float(monitor.distances[-1]),
                                                         iteration=run.iterations, curvature_plan=[]))
        return ('succeeded' if outcome == 'reached' else 'aborted'), reason

    async def _drive(self, run: '_Run', kappa: np.ndarray, base: float, aim: np.ndarray
                     ) -> tuple[str | None, bool, np.ndarray]:
        """Send one ``arm/shape`` goal and await it, re-planning mid-move when
        :class:`softarm.positioning.ReplanGate` says so (module docstring, step 3).

        :param base: the passive-base curvature ``kappa`` was planned for, 1/m.
        :param aim: the planar point the plans aim at.
        :return: ``(fatal, settled, kappa)``: the reason of a failure that ends the goal (else
            None), whether the last shape goal succeeded (settled within its tolerance), and the
            curvature of that last goal.
        """
        p = self.params
        gh = await self._send_shape(run, kappa)
        if gh is None:
            return 'arm/shape refused the goal', False, kappa
        gate = ReplanGate(p.replan_base_change, p.replan_min_interval, p.replan_quiet_window)
        gate.planned(self._now(), float(base))
        deadline = gate.last_plan + p.move_timeout    # re-plans keep it: in contact they never settle
        seq = self._states.seq
        result = gh.get_result_async()
        while True:
            state_fut = self._states.after(seq) if gate.enabled else Future()
            try:
                await self._wait(run, first(result, state_fut), max(0.0, deadline - self._now()),
                                 'the shape goal')
            except TimeoutError:
                run.shape_goal.cancel_goal_async()
                run.shape_goal = None
                self.get_logger().warning(f'arm/shape goal not done in {p.move_timeout:g} s; canceled, '
                                          're-planning from the measured state')
                return None, False, kappa
            if result.done():
                break
            state = state_fut.result()
            seq = self._states.seq
            if not gate.due(self._now(), float(state.curvature[0])):
                continue
            # warm start from the running plan: the re-plan follows the base continuously
            # (from the measured shape mid-move, the IK jumps between solution branches and
            # the jumps rock the heavy base)
            lp = self._plan(state, aim, kappa_init=kappa)
            plan = lp.plan
            if not lp.ok and (plan.success or plan.residual > p.max_correction):
                continue              # the loop decides at the end of the running goal
            # the new goal preempts the running one in the controller, from its current reference
            gh = await self._send_shape(run, plan.kappa)
            if gh is None:
                return 'arm/shape refused the goal', False, kappa
            kappa = plan.kappa
            run.replans += 1
            self.get_logger().info(f'iteration {run.iterations}: base moved {gate.base:.3f} -> '
                                   f'{state.curvature[0]:.3f} 1/m, re-planned '
                                   f'{np.round(plan.kappa, 3).tolist()}')
            run.handle.publish_feedback(MoveToPoint.Feedback(
                distance=float(np.linalg.norm(tip_position(state.curvature, state.length, state.gamma)[1]
                                              - run.target)),
                iteration=run.iterations, curvature_plan=[float(k) for k in plan.kappa]))
            gate.planned(self._now(), lp.base)
            result = gh.get_result_async()
        res = result.result()
        run.shape_goal = None
        msg = res.result.message
        if shape_failure_is_fatal(res.status == GoalStatus.STATUS_ABORTED, msg):
            return f'arm/shape: {msg}', False, kappa
        # succeeded, or not settled (e.g. contact): the loop judges by the tip
        return None, res.status == GoalStatus.STATUS_SUCCEEDED, kappa

    async def _send_shape(self, run: '_Run', kappa: np.ndarray):
        """Send an ``arm/shape`` goal (base passive); the accepted goal handle, or None."""
        p = self.params
        n = self.spec.n_segments
        goal = ShapeTarget.Goal(curvature=[float(k) for k in kappa], active=[False] + [True] * (n - 1),
                                max_velocity=p.shape_max_velocity, max_acceleration=0.0,
                                tolerance=p.shape_tolerance)
        run.shape_send = self._shape.send_goal_async(goal)
        gh = await self._wait(run, run.shape_send, p.server_timeout + 10.0, 'arm/shape to accept the goal')
        run.shape_send = None
        if not gh.accepted:
            return None
        run.shape_goal = gh
        return gh

    def destroy_node(self) -> None:
        with self._lock:
            run = self._active
        if run is not None and not run.preempt.done():
            run.preempt.set_result(True)
        self._server.destroy()
        self._shape.destroy()
        self._stage.destroy()
        super().destroy_node()


class _Run:
    """One goal being served."""

    def __init__(self, handle) -> None:
        self.handle = handle
        self.cancel = Future()
        self.preempt = Future()
        self.stopped = Future()   #: done with the reason when a latched stop is seen
        self.shape_goal = None
        self.shape_send = None    #: arm/shape send_goal future not answered yet
        self.stage_goal = None
        self.stage_send = None    #: stage/rotate send_goal future not answered yet
        self.iterations = 0
        self.replans = 0          #: mid-move re-plans (a new shape goal while one ran)
        self.target: np.ndarray | None = None

    def interrupts(self) -> dict[str, Future]:
        """What ends every wait of this goal early."""
        return {'cancel': self.cancel, 'preempt': self.preempt, 'stopped': self.stopped}


def make_node(**node_kwargs) -> Positioner:
    """The node, for composition (``context``, ``cli_args``, ``parameter_overrides``, ...)."""
    return Positioner(**node_kwargs)


def main(args=None) -> int:
    """Run the positioner; 2 when a parameter is refused."""
    return run(make_node, NODE_NAME, MultiThreadedExecutor, args)


if __name__ == '__main__':
    raise SystemExit(main())
