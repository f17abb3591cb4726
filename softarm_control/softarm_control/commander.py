"""A task-level Python API for scripts and notebooks, in the style of ``nav2_simple_commander``.

::

    import rclpy
    from softarm_control.commander import SoftArmCommander, TaskResult

    rclpy.init()
    arm = SoftArmCommander()
    arm.wait_until_ready()
    arm.shape([0.0, 5.0, -10.0, 20.0], active=[False, True, True, True])   # Fig. 25's S shape
    while not arm.is_task_complete():
        fb = arm.feedback()                  # ShapeFeedback (numpy) or None
    if arm.result() is TaskResult.SUCCEEDED:
        print(arm.result_detail().error)
    arm.move_to_point([0.05, 0.02, 0.40])    # Algorithm 5 (arm/move_to_point), arm_base, m
    arm.wait_for_task()
    arm.rotate_stage(0.5)                    # stage/rotate, rad
    arm.wait_for_task()
    arm.destroy()
    rclpy.shutdown()

Three tasks, one at a time, each an action of ARCHITECTURE.md: :meth:`~SoftArmCommander.shape`
(``arm/shape``), :meth:`~SoftArmCommander.move_to_point` (``arm/move_to_point``) and
:meth:`~SoftArmCommander.rotate_stage` (``stage/rotate``). A new task forgets the previous one
(its goal runs on at the server unless cancelled or preempted there). Every task answers the
same calls: :meth:`~SoftArmCommander.is_task_complete`, :meth:`~SoftArmCommander.feedback`,
:meth:`~SoftArmCommander.cancel`, :meth:`~SoftArmCommander.result` (a :class:`TaskResult`) and
:meth:`~SoftArmCommander.result_detail` (the action's result as numpy).

The commander is a :class:`rclpy.node.Node` that spins **itself** inside its methods (with
its own executor), as ``BasicNavigator`` does. It is for scripts, notebooks and command-line
tools — **never call it from a ROS callback** (it would spin an executor inside another and
wait there); it raises :class:`CommanderError` if that is attempted from its own callbacks.
Messages become numpy arrays once, here at the edge (the ``*_from_msg`` and ``*_goal``
functions, usable without a graph).
"""
from __future__ import annotations

import collections
import enum
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import Point, Vector3
from rclpy.action import ActionClient
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import deserialize_message

from softarm_msgs.action import MoveToPoint, RotateStage, ShapeTarget
from softarm_msgs.msg import ArmState
from softarm_ros.executors import events_executor
from softarm_ros.signals import deferred_interrupt


class TaskResult(enum.Enum):
    """Outcome of the last task, as ``nav2_simple_commander.robot_navigator.TaskResult``."""

    UNKNOWN = 0
    SUCCEEDED = 1
    CANCELED = 2
    FAILED = 3


class CommanderError(RuntimeError):
    """The commander was used wrongly (e.g. from a callback) or the graph is not there."""


# ------------------------------------------------------------------------------ numpy at the edge

@dataclass(frozen=True)
class ShapeFeedback:
    """``arm/shape`` feedback as numpy: reference and measured curvature per segment (1/m)."""

    curvature_reference: np.ndarray
    curvature_measured: np.ndarray
    error_norm: float
    stamp: float
    """Commander clock time when received, s."""


@dataclass(frozen=True)
class ShapeResult:
    """``arm/shape`` result as numpy."""

    success: bool
    message: str
    curvature_final: np.ndarray
    error: np.ndarray
    """Final measured minus goal curvature per segment, 1/m."""
    elapsed: float
    """Seconds the controller took."""


@dataclass(frozen=True)
class MoveToPointFeedback:
    """``arm/move_to_point`` feedback as numpy."""

    distance: float
    """End effector to target, m."""
    iteration: int
    """Measure → inverse kinematics → shape goal iteration, from 1."""
    curvature_plan: np.ndarray
    """Curvature per segment planned this iteration, 1/m."""
    stamp: float
    """Commander clock time when received, s."""


@dataclass(frozen=True)
class MoveToPointResult:
    """``arm/move_to_point`` result as numpy."""

    success: bool
    message: str
    reached: np.ndarray
    """(3,) end-effector position when done, ``arm_base``, m."""
    distance: float
    """From ``reached`` to the target, m."""
    iterations: int
    curvature: np.ndarray
    """Measured curvature per segment when done, 1/m."""


@dataclass(frozen=True)
class RotateStageFeedback:
    """``stage/rotate`` feedback: the stage angle γ, rad, and the commander time, s."""

    angle: float
    stamp: float


@dataclass(frozen=True)
class RotateStageResult:
    """``stage/rotate`` result: the stage angle when done, rad."""

    success: bool
    message: str
    angle: float


@dataclass(frozen=True)
class ArmStateData:
    """``arm/state`` (or ``arm/reference``) as numpy."""

    stamp: float
    """Header stamp, s."""
    gamma: float
    curvature: np.ndarray
    length: np.ndarray
    tip_angle: np.ndarray
    valid: bool


def _vector3(values: Sequence[float] | np.ndarray, what: str) -> np.ndarray:
    v = np.asarray(values, dtype=float).reshape(-1)
    if v.shape != (3,):
        raise ValueError(f'{what} must have 3 entries (x, y, z in arm_base, m), not {v.size}')
    return v


def arm_state_from_msg(msg: ArmState) -> ArmStateData:
    """Convert an ``ArmState`` message once, at the edge."""
    return ArmStateData(stamp=msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
                        gamma=float(msg.gamma), curvature=np.asarray(msg.curvature, dtype=float),
                        length=np.asarray(msg.length, dtype=float),
                        tip_angle=np.asarray(msg.tip_angle, dtype=float), valid=bool(msg.valid))


def shape_goal(kappa: Sequence[float], active: Sequence[bool] | None = None, max_velocity: float = 0.0,
               max_acceleration: float = 0.0, tolerance: float = 0.0) -> ShapeTarget.Goal:
    """An ``arm/shape`` goal (see :meth:`SoftArmCommander.shape` for the units)."""
    return ShapeTarget.Goal(curvature=[float(k) for k in kappa],
                            active=[bool(a) for a in active] if active is not None else [],
                            max_velocity=float(max_velocity), max_acceleration=float(max_acceleration),
                            tolerance=float(tolerance))


def move_to_point_goal(target: Sequence[float] | np.ndarray, tolerance: float = 0.0, max_iterations: int = 0,
                       offset: Sequence[float] | np.ndarray | None = None) -> MoveToPoint.Goal:
    """An ``arm/move_to_point`` goal (see :meth:`SoftArmCommander.move_to_point` for the units).

    :raises ValueError: if ``target`` or ``offset`` does not have 3 entries.
    """
    t = _vector3(target, 'target')
    o = np.zeros(3) if offset is None else _vector3(offset, 'offset')
    return MoveToPoint.Goal(target=Point(x=float(t[0]), y=float(t[1]), z=float(t[2])),
                            tolerance=float(tolerance), max_iterations=int(max_iterations),
                            offset=Vector3(x=float(o[0]), y=float(o[1]), z=float(o[2])))


def rotate_stage_goal(angle: float) -> RotateStage.Goal:
    """A ``stage/rotate`` goal: the stage angle γ, rad."""
    return RotateStage.Goal(angle=float(angle))


def shape_feedback_from_msg(fb: ShapeTarget.Feedback, stamp: float) -> ShapeFeedback:
    """``arm/shape`` feedback → :class:`ShapeFeedback` (``stamp``: when received, s)."""
    return ShapeFeedback(np.asarray(fb.curvature_reference, dtype=float),
                         np.asarray(fb.curvature_measured, dtype=float), float(fb.error_norm), stamp)


def shape_result_from_msg(r: ShapeTarget.Result) -> ShapeResult:
    """``arm/shape`` result → :class:`ShapeResult`."""
    return ShapeResult(bool(r.success), r.message, np.asarray(r.curvature_final, dtype=float),
                       np.asarray(r.error, dtype=float), float(r.elapsed))


def move_to_point_feedback_from_msg(fb: MoveToPoint.Feedback, stamp: float) -> MoveToPointFeedback:
    """``arm/move_to_point`` feedback → :class:`MoveToPointFeedback`."""
    return MoveToPointFeedback(float(fb.distance), int(fb.iteration),
                               np.asarray(fb.curvature_plan, dtype=float), stamp)


def move_to_point_result_from_msg(r: MoveToPoint.Result) -> MoveToPointResult:
    """``arm/move_to_point`` result → :class:`MoveToPointResult`."""
    return MoveToPointResult(bool(r.success), r.message, np.array([r.reached.x, r.reached.y, r.reached.z]),
                             float(r.distance), int(r.iterations), np.asarray(r.curvature, dtype=float))


def rotate_stage_feedback_from_msg(fb: RotateStage.Feedback, stamp: float) -> RotateStageFeedback:
    """``stage/rotate`` feedback → :class:`RotateStageFeedback`."""
    return RotateStageFeedback(float(fb.angle), stamp)


def rotate_stage_result_from_msg(r: RotateStage.Result) -> RotateStageResult:
    """``stage/rotate`` result → :class:`RotateStageResult`."""
    return RotateStageResult(bool(r.success), r.message, float(r.angle))


def task_result(status: int, success: bool) -> TaskResult:
    """The :class:`TaskResult` of a goal that ended with ``status`` (``GoalStatus``) and the
    result's ``success``: SUCCEEDED only when both say so."""
    if status == GoalStatus.STATUS_SUCCEEDED and success:
        return TaskResult.SUCCEEDED
    if status == GoalStatus.STATUS_CANCELED:
        return TaskResult.CANCELED
    return TaskResult.FAILED


@dataclass(frozen=True)
class _Action:
    """One action the commander drives: its client and its message converters."""

    name: str
    client: ActionClient
    feedback: Callable[[Any, float], Any]
    result: Callable[[Any], Any]


class StateArrivals:
    """When ``arm/state`` messages arrived (graph clock, s): is the stream steady?

    The closed loop needs states without gaps (the controller aborts a goal after
    ``stale_timeout`` without one); a first message says only that a publisher is matched.
    """

    def __init__(self, maxlen: int = 2000) -> None:
        self._t: collections.deque[float] = collections.deque(maxlen=maxlen)

    def add(self, t: float) -> None:
        """One message received at graph time ``t``, s."""
        self._t.append(t)

    def clear(self) -> None:
        self._t.clear()

    def steady(self, now: float, window: float, max_gap: float) -> bool:
        """Whether messages came over the last ``window`` s (graph time ``now``) with no gap
        longer than ``max_gap`` s, the newest at most ``max_gap`` old."""
        if not self._t or now - self._t[-1] > max_gap:
            return False
        last = self._t[-1]
        for t in reversed(self._t):
            if last - t > max_gap:
                return False       # a gap inside the window
            if now - t >= window:
                return True
            last = t
        return False               # the record does not reach back a whole window


class SoftArmCommander(Node):
    """Drive the arm through its actions from a script; see the module docstring."""

    def __init__(self, node_name: str = 'softarm_commander', namespace: str = '', *,
                 track_reference: bool = True, **node_kwargs) -> None:
        """:param node_name: node name.
        :param namespace: namespace of the arm's graph (the actions and ``arm/state`` resolve in it).
        :param track_reference: subscribe to ``arm/reference`` (for :meth:`reference`); a script
            that never asks for it saves the messages.
        :param node_kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``
            e.g. ``use_sim_time``).
        """
        super().__init__(node_name, namespace=namespace, **node_kwargs)
        self._executor = events_executor(context=self.context)
        self._executor.add_node(self)
        self._spinning = threading.Lock()
        self._in_callback = threading.local()
        self._actions = {
            'arm/shape': _Action('arm/shape', ActionClient(self, ShapeTarget, 'arm/shape'),
                                 shape_feedback_from_msg, shape_result_from_msg),
            'arm/move_to_point': _Action('arm/move_to_point', ActionClient(self, MoveToPoint, 'arm/move_to_point'),
                                         move_to_point_feedback_from_msg, move_to_point_result_from_msg),
            'stage/rotate': _Action('stage/rotate', ActionClient(self, RotateStage, 'stage/rotate'),
                                    rotate_stage_feedback_from_msg, rotate_stage_result_from_msg),
        }
        # arm/state and arm/reference arrive serialized and are decoded only when asked for:
        # a script that reads the state now and then should not pay for every message
        self._state_raw: bytes | None = None
        self._state: ArmStateData | None = None
        self._state_arrivals = StateArrivals()
        self._reference_raw: bytes | None = None
        self._reference: ArmStateData | None = None
        self.create_subscription(ArmState, 'arm/state', self._on_state, qos_profile_sensor_data, raw=True)
        if track_reference:
            self.create_subscription(ArmState, 'arm/reference', self._on_reference, 10, raw=True)
        self._action: _Action | None = None
        self._goal_id: str | None = None
        self._goal_handle = None
        self._send_future = None
        self._result_future = None
        self._feedback: Any = None
        self._status = TaskResult.UNKNOWN
        self._result: Any = None
        self._task_message = ''

    # ------------------------------------------------------------------ spinning

    def _guard(self) -> None:
        if getattr(self._in_callback, 'active', False):
            raise CommanderError('SoftArmCommander is for scripts and notebooks; '
                                 'never call it from a ROS callback')

    def spin_for(self, seconds: float) -> None:
        """Process callbacks for ``seconds`` of wall time (e.g. to let data arrive)."""
        self._guard()
        end = time.monotonic() + max(0.0, seconds)
        while True:
            remaining = end - time.monotonic()
            if remaining <= 0:
                break
            self._spin_once(min(remaining, 0.05))

    def _spin_once(self, timeout: float) -> None:
        with self._spinning:
            self._in_callback.active = True
            try:
                with deferred_interrupt():     # Ctrl-C raises here, not inside the executor's C++
                    self._executor.spin_once(timeout_sec=timeout)
            finally:
                self._in_callback.active = False

    def wait_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Spin until ``predicate()`` holds; return whether it did within ``timeout`` s (wall)."""
        self._guard()
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                return False
            self._spin_once(0.02)
        return True

    # ------------------------------------------------------------------ graph

    def now(self) -> float:
        """The commander's clock (the graph's sim time with ``use_sim_time``), s."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_state(self, data: bytes) -> None:
        self._state_raw, self._state = data, None
        self._state_arrivals.add(self.now())

    def _on_reference(self, data: bytes) -> None:
        self._reference_raw, self._reference = data, None

    def server_is_ready(self, action: str = 'arm/shape') -> bool:
        """Whether the server of ``action`` (``arm/shape``, ``arm/move_to_point``, ``stage/rotate``)
        is discovered."""
        return self._action_named(action).client.server_is_ready()

    def _action_named(self, action: str) -> _Action:
        try:
            return self._actions[action]
        except KeyError:
            raise ValueError(f'unknown action {action!r}; one of {", ".join(self._actions)}') from None

    def state_is_steady(self, window: float = 1.0, max_gap: float = 0.1) -> bool:
        """Whether ``arm/state`` has come over the last ``window`` s of the commander's clock with
        no gap longer than ``max_gap`` s (see :class:`StateArrivals`)."""
        return self._state_arrivals.steady(self.now(), window, max_gap)

    def wait_until_ready(self, timeout: float = 30.0, need_state: bool = True,
                         actions: Sequence[str] = ('arm/shape',), steady_for: float = 0.0,
                         max_gap: float = 0.1) -> bool:
        """Wait for the servers of ``actions`` and, if ``need_state``, a first ``arm/state``
        (with ``steady_for`` > 0: ``arm/state`` arriving steadily for that long, see
        :meth:`state_is_steady`).

        :param timeout: s of wall time.
        :param steady_for: s of the commander's clock; 0 = one message is enough.
        :param max_gap: longest gap between two states that still counts as steady, s.
        :return: ``True`` if ready within ``timeout``.
        """
        self._guard()
        clients = [self._action_named(a).client for a in actions]

        def ready() -> bool:
            if not all(c.server_is_ready() for c in clients):
                return False
            if not need_state:
                return True
            if steady_for > 0.0:
                return self.state_is_steady(steady_for, max_gap)
            return self._state_raw is not None

        return self.wait_until(ready, timeout)

    def state(self) -> ArmStateData | None:
        """The latest measured ``arm/state``, or ``None`` before the first."""
        if self._state is None and self._state_raw is not None:
            self._state = arm_state_from_msg(deserialize_message(self._state_raw, ArmState))
        return self._state

    def reference(self) -> ArmStateData | None:
        """The latest ``arm/reference`` (κ_target along the trajectory), or ``None`` (also when
        constructed with ``track_reference=False``)."""
        if self._reference is None and self._reference_raw is not None:
            self._reference = arm_state_from_msg(deserialize_message(self._reference_raw, ArmState))
        return self._reference

    # ------------------------------------------------------------------ tasks

    def shape(self, kappa: Sequence[float], active: Sequence[bool] | None = None, *,
              max_velocity: float = 0.0, max_acceleration: float = 0.0, tolerance: float = 0.0,
              timeout: float = 10.0) -> bool:
        """Send an ``arm/shape`` goal and wait until it is accepted or rejected.

        :param kappa: goal curvature per segment, 1/m (all segments, base first).
        :param active: per segment, ``False`` leaves it passive; ``None`` = all active.
        :param max_velocity: κ̇_max, 1/(m s); 0 = the controller's default.
        :param max_acceleration: κ̈_max, 1/(m s²); 0 = default.
        :param tolerance: 1/m; 0 = default.
        :param timeout: seconds (wall) to wait for the server and for acceptance.
        :return: ``True`` if the goal was accepted; otherwise :meth:`result` is ``FAILED`` and
            :meth:`task_message` says why. :meth:`result_detail` is then a :class:`ShapeResult`.
        """
        return self._send('arm/shape', shape_goal(kappa, active, max_velocity, max_acceleration, tolerance),
                          timeout)

    def move_to_point(self, target: Sequence[float] | np.ndarray, tolerance: float = 0.0,
                      max_iterations: int = 0, offset: Sequence[float] | np.ndarray | None = None, *,
                      timeout: float = 10.0) -> bool:
        """Send an ``arm/move_to_point`` goal (Algorithm 5) and wait until it is accepted or rejected.

        :param target: (3,) point in ``arm_base``, m (an object's centre when ``offset`` is given).
        :param tolerance: success distance, m; 0 = the positioner's default.
        :param max_iterations: measure → IK → shape iterations; 0 = default.
        :param offset: (3,) T_offset of ``moveToObject`` (the end effector goes to ``target +
            offset``), ``arm_base``, m; ``None`` = the positioner's ``target_offset`` parameter.
        :param timeout: seconds (wall) to wait for the server and for acceptance.
        :return: as :meth:`shape`; :meth:`result_detail` is a :class:`MoveToPointResult`.
        :raises ValueError: if ``target`` or ``offset`` does not have 3 entries.
        """
        return self._send('arm/move_to_point', move_to_point_goal(target, tolerance, max_iterations, offset),
                          timeout)

    def rotate_stage(self, angle: float, *, timeout: float = 10.0) -> bool:
        """Send a ``stage/rotate`` goal and wait until it is accepted or rejected.

        :param angle: stage angle γ, rad.
        :param timeout: seconds (wall) to wait for the server and for acceptance.
        :return: as :meth:`shape`; :meth:`result_detail` is a :class:`RotateStageResult`.
        """
        return self._send('stage/rotate', rotate_stage_goal(angle), timeout)

    def _send(self, action: str, goal, timeout: float) -> bool:
        self._guard()
        act = self._action_named(action)
        self._action = act
        self._goal_id = None
        self._goal_handle = None
        self._result_future = None
        self._feedback = None
        self._result = None
        self._status = TaskResult.UNKNOWN
        self._task_message = ''
        if not self.wait_until(act.client.server_is_ready, timeout):
            return self._fail(f'{action} server not available within {timeout} s')
        self._send_future = act.client.send_goal_async(goal, feedback_callback=self._on_feedback)
        if not self.wait_until(self._send_future.done, timeout):
            return self._fail(f'{action} goal not answered within {timeout} s')
        handle = self._send_future.result()
        if handle is None or not handle.accepted:
            return self._fail(f'goal rejected by {action}')
        self._goal_handle = handle
        self._goal_id = bytes(handle.goal_id.uuid).hex()
        self._result_future = handle.get_result_async()
        return True

    def _fail(self, why: str) -> bool:
        self._status = TaskResult.FAILED
        self._task_message = why
        self.get_logger().warning(why)
        return False

    def _on_feedback(self, msg) -> None:
        if self._action is not None:
            self._feedback = self._action.feedback(msg.feedback, self.now())

    def is_task_complete(self) -> bool:
        """Spin briefly (≤ 0.1 s); ``True`` once the current task has a result (or there is none)."""
        self._guard()
        if self._result_future is None:
            return True
        if not self._result_future.done():
            self._spin_once(0.1)
        if not self._result_future.done():
            return False
        res = self._result_future.result()
        self._result = self._action.result(res.result)
        self._task_message = res.result.message
        self._status = task_result(res.status, self._result.success)
        self._result_future = None
        self._goal_handle = None
        return True

    def wait_for_task(self, timeout: float | None = None) -> TaskResult:
        """Spin until the current task is complete (or ``timeout`` s wall); return :meth:`result`."""
        end = None if timeout is None else time.monotonic() + timeout
        while not self.is_task_complete():
            if end is not None and time.monotonic() > end:
                return TaskResult.UNKNOWN
        return self.result()

    def feedback(self) -> ShapeFeedback | MoveToPointFeedback | RotateStageFeedback | None:
        """The latest feedback of the current task (the type of its action), or ``None``."""
        return self._feedback

    def cancel(self, timeout: float = 5.0) -> bool:
        """Ask the server to cancel the current task; ``True`` if the request was accepted."""
        self._guard()
        if self._goal_handle is None:
            return False
        fut = self._goal_handle.cancel_goal_async()
        if not self.wait_until(fut.done, timeout):
            return False
        resp = fut.result()
        return bool(resp is not None and resp.goals_canceling)

    def goal_id(self) -> str | None:
        """The last accepted goal's id (its UUID as hex; the ``goal_id`` of its feedback and
        status messages, e.g. in a bag), or ``None`` if the last task was not accepted."""
        return self._goal_id

    def result(self) -> TaskResult:
        """Outcome of the last completed task (``UNKNOWN`` while one runs or before any)."""
        return self._status

    def result_detail(self) -> ShapeResult | MoveToPointResult | RotateStageResult | None:
        """The last task's result as numpy (the type of its action), or ``None``."""
        return self._result

    def task_message(self) -> str:
        """Why the last task ended as it did (the server's message, or the commander's reason)."""
        return self._task_message

    def destroy(self) -> None:
        """Destroy the action clients, the executor and the node."""
        for act in self._actions.values():
            act.client.destroy()
        self._executor.remove_node(self)
        self._executor.shutdown()
        self.destroy_node()
