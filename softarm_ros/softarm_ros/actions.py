"""An ``ActionClient`` without rclpy 7.1's lost-answer race (ros2/rclpy#1123), and an
``ActionServer`` whose goals leave no task spinning in the executor.

**ActionClient.** rclpy 7.1 (Jazzy) registers a request's future only *after* sending the
request. When another thread spins the client (a ``MultiThreadedExecutor``, or any executor in a
background thread while a script sends from the main thread), the answer can be taken in between,
found in no table and dropped with "Ignoring unexpected goal response ..."; the future never
completes: a goal the server accepted runs, and its sender never hears of it. Fixed upstream by
ros2/rclpy#1308, not in the Jazzy wheels used here. Here a request is sent and
registered under one lock, and an answer is handled only after any send in progress has
registered its future.

**ActionServer.** rclpy runs a goal's execute callback as an executor task, and a coroutine that
awaits keeps that task pending until the goal ends. rclpy 7.1's C++ ``EventsExecutor`` runs a
pending task again as soon as it yields, over and over: a node serving one goal on it keeps a
whole core busy for the goal's duration (measured: ``configuration_controller`` 1.0 core while a
shape goal runs, 0.07 while it holds). Here an execute callback may instead *return* a
``rclpy.task.Future``: no task is left behind, and the goal's result is sent when that future
completes (from its done callback, on an executor task). The callback moves the goal handle to
its terminal state (``succeed``, ``abort``, ``canceled``) before it completes the future with the
result message; a goal still active then is aborted, as rclpy does. An execute callback that
returns the result itself, or is a coroutine, runs as in rclpy.

**Plain copies of goals and results.** The action's own topics (``NAME/_action/feedback``, of
type ``pkg/action/X_FeedbackMessage``) cannot be decoded by every bag reader: the ``mcap``
Python reader (``mcap_ros2``) rejects the ``_`` in ``X_FeedbackMessage``. So the server also
publishes every goal it starts executing on ``NAME/goal`` (type ``pkg/action/X_Goal``) and every
result it sends on ``NAME/result`` (``pkg/action/X_Result``), reliable and latched (depth 1):
plain messages that every reader decodes, for viewers (``arm_visualizer``) and bags.
"""
from __future__ import annotations

import inspect
import threading
import traceback

from rclpy import action
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future

__all__ = ['ActionClient', 'ActionServer', 'end_goal', 'echo_topics']

InvalidHandle = _rclpy.InvalidHandle


def echo_topics(action_name: str) -> tuple[str, str]:
    """The topics of an action's plain goal and result copies: ``(NAME/goal, NAME/result)``."""
    return f'{action_name}/goal', f'{action_name}/result'


ECHO_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""QoS of the goal and result copies: a late subscriber (a viewer, the recorder) gets the last one."""


class ActionClient(action.ActionClient):
    """rclpy's ``ActionClient``, safe to send from one thread while another spins it."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._request_lock = threading.Lock()

    def send_goal_async(self, *args, **kwargs):
        with self._request_lock:
            return super().send_goal_async(*args, **kwargs)

    def _cancel_goal_async(self, goal_handle):
        with self._request_lock:
            return super()._cancel_goal_async(goal_handle)

    def _get_result_async(self, goal_handle):
        with self._request_lock:
            return super()._get_result_async(goal_handle)

    async def execute(self, taken_data):
        with self._request_lock:     # a barrier: the answer's request is registered by now
            pass
        await super().execute(taken_data)


class ActionServer(action.ActionServer):
    """rclpy's ``ActionServer``; an execute callback may return a ``Future`` of the result; goals
    and results copied to ``NAME/goal`` and ``NAME/result`` (see the module docstring)."""

    def __init__(self, node, action_type, action_name, *args, **kwargs) -> None:
        super().__init__(node, action_type, action_name, *args, **kwargs)
        goal_topic, result_topic = echo_topics(action_name)
        self._goal_pub = node.create_publisher(action_type.Goal, goal_topic, ECHO_QOS)
        self._result_pub = node.create_publisher(action_type.Result, result_topic, ECHO_QOS)
        self._echo_destroyed = False

    def _echo(self, goal_handle) -> None:
        self._goal_pub.publish(goal_handle.request)
        fut = self._result_futures.get(bytes(goal_handle.goal_id.uuid))
        if fut is None:
            return
        # published where the result is set (rclpy's path and ours both set this future): a done
        # callback would be scheduled on the executor, which may have shut down by then
        set_result = fut.set_result

        def set_and_publish(response) -> None:
            set_result(response)
            if self._echo_destroyed:          # (a goal ended by the server's destruction)
                return
            try:
                self._result_pub.publish(response.result)
            except InvalidHandle:             # the node destroyed its publishers first
                pass

        fut.set_result = set_and_publish

    def notify_execute(self, goal_handle, execute_callback):
        self._echo(goal_handle)
        if execute_callback is None:
            if self._execute_callback is None:
                return
            execute_callback = self._execute_callback
        if inspect.iscoroutinefunction(execute_callback):
            super().notify_execute(goal_handle, execute_callback)
            return
        self._node.executor.create_task(self._start_goal, execute_callback, goal_handle)

    def _start_goal(self, execute_callback, goal_handle) -> None:
        try:
            out = execute_callback(goal_handle)
        except Exception as ex:  # noqa: BLE001 - as rclpy: an empty result, the goal aborted
            self._logger.error(f'Error raised in execute callback: {ex}\n' + traceback.format_exc().rstrip())
            out = self._action_type.Result()
        if isinstance(out, Future):
            out.add_done_callback(lambda fut: self._schedule_result(goal_handle, fut))
        else:
            self._send_result(goal_handle, out)

    def _schedule_result(self, goal_handle, fut: Future) -> None:
        # the future completes in whatever callback ended the goal: the result goes out on a task
        executor = self._node.executor
        if executor is None or getattr(executor, '_is_shutdown', False):   # (a node being destroyed)
            self._result_of(goal_handle, fut)
        else:
            executor.create_task(self._result_of, goal_handle, fut)

    def _result_of(self, goal_handle, fut: Future) -> None:
        try:
            result = fut.result()
        except Exception as ex:  # noqa: BLE001 - as rclpy: an empty result, the goal aborted
            self._logger.error(f'Error raised by the execute future: {ex}')
            result = self._action_type.Result()
        self._send_result(goal_handle, result)

    def _send_result(self, goal_handle, result) -> None:
        """The tail of rclpy's ``_execute_goal``: a goal left active is aborted; the result is sent."""
        goal_uuid = bytes(goal_handle.goal_id.uuid)
        if goal_handle.is_active:
            self._logger.warning(f'Goal state not set, assuming aborted. Goal ID: {goal_handle.goal_id.uuid}')
            goal_handle.abort()
        response = self._action_type.Impl.GetResultService.Response()
        response.status = goal_handle.status
        response.result = result
        fut = self._result_futures.get(goal_uuid)
        if fut is not None:      # (gone: the server was destroyed meanwhile)
            fut.set_result(response)


    def destroy(self) -> None:
        self._echo_destroyed = True
        super().destroy()
        self._node.destroy_publisher(self._goal_pub)
        self._node.destroy_publisher(self._result_pub)


def end_goal(goal_handle, succeeded: bool) -> None:
    """Move a server goal to its terminal state: ``succeed``; else ``canceled`` when its client asked
    for a cancel (rclpy allows it only then), else ``abort``."""
    if succeeded:
        goal_handle.succeed()
    elif goal_handle.is_cancel_requested:
        goal_handle.canceled()
    else:
        goal_handle.abort()
