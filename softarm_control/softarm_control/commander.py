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
    arm.destroy()
    rclpy.shutdown()

The commander is a :class:`rclpy.node.Node` that spins **itself** inside its methods (with
its own executor), as ``BasicNavigator`` does. It is for scripts, notebooks and command-line
tools — **never call it from a ROS callback** (it would spin an executor inside another and
wait there); it raises :class:`CommanderError` if that is attempted from its own callbacks.
Messages become numpy arrays once, here at the edge.
"""
from __future__ import annotations

import enum
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import rclpy
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import deserialize_message

from softarm_msgs.action import ShapeTarget
from softarm_msgs.msg import ArmState
from softarm_ros.executors import events_executor


class TaskResult(enum.Enum):
    """Outcome of the last task, as ``nav2_simple_commander.robot_navigator.TaskResult``."""

    UNKNOWN = 0
    SUCCEEDED = 1
    CANCELED = 2
    FAILED = 3


class CommanderError(RuntimeError):
    """The commander was used wrongly (e.g. from a callback) or the graph is not there."""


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
class ArmStateData:
    """``arm/state`` (or ``arm/reference``) as numpy."""

    stamp: float
    """Header stamp, s."""
    gamma: float
    curvature: np.ndarray
    length: np.ndarray
    tip_angle: np.ndarray
    valid: bool


def arm_state_from_msg(msg: ArmState) -> ArmStateData:
    """Convert an ``ArmState`` message once, at the edge."""
    return ArmStateData(stamp=msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
                        gamma=float(msg.gamma), curvature=np.asarray(msg.curvature, dtype=float),
                        length=np.asarray(msg.length, dtype=float),
                        tip_angle=np.asarray(msg.tip_angle, dtype=float), valid=bool(msg.valid))


class SoftArmCommander(Node):
    """Shape the arm through the ``arm/shape`` action from a script; see the module docstring."""

    def __init__(self, node_name: str = 'softarm_commander', namespace: str = '', *,
                 track_reference: bool = True, **node_kwargs) -> None:
        """:param node_name: node name.
        :param namespace: namespace of the arm's graph (``arm/shape`` and ``arm/state`` resolve in it).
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
        self._client = ActionClient(self, ShapeTarget, 'arm/shape')
        # arm/state and arm/reference arrive serialized and are decoded only when asked for:
        # a script that reads the state now and then should not pay for every message
        self._state_raw: bytes | None = None
        self._state: ArmStateData | None = None
        self._reference_raw: bytes | None = None
        self._reference: ArmStateData | None = None
        self.create_subscription(ArmState, 'arm/state', self._on_state, qos_profile_sensor_data, raw=True)
        if track_reference:
            self.create_subscription(ArmState, 'arm/reference', self._on_reference, 10, raw=True)
        self._goal_handle = None
        self._send_future = None
        self._result_future = None
        self._feedback: ShapeFeedback | None = None
        self._status = TaskResult.UNKNOWN
        self._result: ShapeResult | None = None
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

    def _on_state(self, data: bytes) -> None:
        self._state_raw, self._state = data, None

    def _on_reference(self, data: bytes) -> None:
        self._reference_raw, self._reference = data, None

    def wait_until_ready(self, timeout: float = 30.0, need_state: bool = True) -> bool:
        """Wait for the ``arm/shape`` server (and, if ``need_state``, a first ``arm/state``).

        :return: ``True`` if ready within ``timeout`` s of wall time.
        """
        self._guard()
        return self.wait_until(lambda: self._client.server_is_ready()
                               and (self._state_raw is not None or not need_state), timeout)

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
            :meth:`task_message` says why.
        """
        self._guard()
        goal = ShapeTarget.Goal(curvature=[float(k) for k in kappa],
                                active=[bool(a) for a in active] if active is not None else [],
                                max_velocity=float(max_velocity),
                                max_acceleration=float(max_acceleration), tolerance=float(tolerance))
        self._goal_handle = None
        self._result_future = None
        self._feedback = None
        self._result = None
        self._status = TaskResult.UNKNOWN
        self._task_message = ''
        if not self.wait_until(self._client.server_is_ready, timeout):
            return self._fail(f'arm/shape server not available within {timeout} s')
        self._send_future = self._client.send_goal_async(goal, feedback_callback=self._on_feedback)
        if not self.wait_until(self._send_future.done, timeout):
            return self._fail(f'arm/shape goal not answered within {timeout} s')
        handle = self._send_future.result()
        if handle is None or not handle.accepted:
            return self._fail('goal rejected by arm/shape')
        self._goal_handle = handle
        self._result_future = handle.get_result_async()
        return True

    def _fail(self, why: str) -> bool:
        self._status = TaskResult.FAILED
        self._task_message = why
        self.get_logger().warning(why)
        return False

    def _on_feedback(self, msg) -> None:
        fb = msg.feedback
        self._feedback = ShapeFeedback(np.asarray(fb.curvature_reference, dtype=float),
                                       np.asarray(fb.curvature_measured, dtype=float),
                                       float(fb.error_norm), self.get_clock().now().nanoseconds * 1e-9)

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
        status = res.status
        r = res.result
        self._result = ShapeResult(bool(r.success), r.message, np.asarray(r.curvature_final, dtype=float),
                                   np.asarray(r.error, dtype=float), float(r.elapsed))
        self._task_message = r.message
        if status == GoalStatus.STATUS_SUCCEEDED and r.success:
            self._status = TaskResult.SUCCEEDED
        elif status == GoalStatus.STATUS_CANCELED:
            self._status = TaskResult.CANCELED
        else:
            self._status = TaskResult.FAILED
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

    def feedback(self) -> ShapeFeedback | None:
        """The latest feedback of the current task, or ``None``."""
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

    def result(self) -> TaskResult:
        """Outcome of the last completed task (``UNKNOWN`` while one runs or before any)."""
        return self._status

    def result_detail(self) -> ShapeResult | None:
        """The last task's result as numpy, or ``None``."""
        return self._result

    def task_message(self) -> str:
        """Why the last task ended as it did (the server's message, or the commander's reason)."""
        return self._task_message

    def destroy(self) -> None:
        """Destroy the action client, the executor and the node."""
        self._client.destroy()
        self._executor.remove_node(self)
        self._executor.shutdown()
        self.destroy_node()
