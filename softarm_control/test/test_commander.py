"""Node tests of :class:`SoftArmCommander` against a TEST DOUBLE of the ``arm/shape`` server.

The double (``_ShapeServerDouble``, below) is not the configuration controller: it answers
goals by a rule that each test sets (succeed after a few feedbacks, run until cancelled,
reject). It runs on its own executor thread; the commander spins itself in the test's thread,
as in a script. Real rclpy actions over DDS in one process.
"""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import rclpy
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup

from softarm_control.commander import CommanderError, SoftArmCommander, TaskResult
from softarm_msgs.action import ShapeTarget
from softarm_msgs.msg import ArmState
from softarm_ros.executors import MultiThreadedExecutor   # not rclpy's: rclpy#1452


class _ShapeServerDouble:
    """TEST DOUBLE of ``arm/shape``: mode 'succeed', 'hold' (until cancelled) or 'reject'."""

    def __init__(self, context, mode='succeed'):
        self.mode = mode
        self.goals: list = []
        self.node = rclpy.create_node('shape_server_double', context=context)
        self.state_pub = self.node.create_publisher(ArmState, 'arm/state', 10)
        self.server = ActionServer(self.node, ShapeTarget, 'arm/shape', self._execute,
                                   goal_callback=self._goal, cancel_callback=lambda _: CancelResponse.ACCEPT,
                                   callback_group=ReentrantCallbackGroup())
        self.node.create_timer(0.05, lambda: self.state_pub.publish(ArmState(curvature=[0.0] * 4, valid=True)))
        self.executor = MultiThreadedExecutor(num_threads=2, context=context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _goal(self, goal):
        self.goals.append(goal)
        return GoalResponse.REJECT if self.mode == 'reject' else GoalResponse.ACCEPT

    def _execute(self, handle):
        kf = np.asarray(handle.request.curvature)
        for i in range(200):
            if handle.is_cancel_requested:
                handle.canceled()
                return ShapeTarget.Result(success=False, message='canceled')
            fb = ShapeTarget.Feedback(curvature_reference=list(kf * min(1.0, i / 3)),
                                      curvature_measured=list(kf * min(1.0, i / 4)), error_norm=float(i))
            handle.publish_feedback(fb)
            if self.mode == 'succeed' and i >= 4:
                break
            time.sleep(0.02)  # test double only: a real server never sleeps in a callback
        handle.succeed()
        return ShapeTarget.Result(success=True, message='reached', curvature_final=list(kf),
                                  error=[0.01] * len(kf), elapsed=0.1)

    def close(self):
        self.executor.shutdown()
        self.thread.join(5.0)      # a spin still building its wait set would find the server gone
        self.server.destroy()
        self.node.destroy_node()


@pytest.fixture
def arm_and_double(rclpy_context):
    double = _ShapeServerDouble(rclpy_context)
    arm = SoftArmCommander(context=rclpy_context)
    try:
        yield arm, double
    finally:
        arm.destroy()
        double.close()


def test_shape_succeeds_with_feedback_and_result(arm_and_double):
    arm, double = arm_and_double
    assert arm.get_name() == 'softarm_commander'
    assert arm.wait_until_ready(timeout=20)
    assert arm.state() is not None and arm.state().curvature.shape == (4,)
    assert arm.shape([0.0, 5.0, -10.0, 20.0], active=[False, True, True, True])
    assert list(double.goals[-1].active) == [False, True, True, True]
    seen = []
    deadline = time.monotonic() + 10
    while not arm.is_task_complete():
        assert time.monotonic() < deadline
        if arm.feedback() is not None:
            seen.append(arm.feedback())
    assert arm.result() is TaskResult.SUCCEEDED
    detail = arm.result_detail()
    np.testing.assert_allclose(detail.curvature_final, [0, 5, -10, 20])
    assert detail.error.shape == (4,) and detail.success
    assert seen and isinstance(seen[-1].curvature_reference, np.ndarray)


def test_cancel_gives_canceled(arm_and_double):
    arm, double = arm_and_double
    double.mode = 'hold'
    assert arm.wait_until_ready(timeout=20)
    assert arm.shape([0.0, 1.0, 1.0, 1.0])
    assert arm.wait_until(lambda: arm.feedback() is not None, timeout=5)
    assert arm.cancel()
    assert arm.wait_for_task(timeout=10) is TaskResult.CANCELED


def test_rejected_goal_fails_with_reason(arm_and_double):
    arm, double = arm_and_double
    double.mode = 'reject'
    assert arm.wait_until_ready(timeout=20)
    assert not arm.shape([0.0, 1.0, 1.0, 1.0])
    assert arm.result() is TaskResult.FAILED
    assert 'rejected' in arm.task_message()
    assert arm.is_task_complete()


def test_no_server_fails_quickly(rclpy_context):
    arm = SoftArmCommander(context=rclpy_context)
    try:
        t0 = time.monotonic()
        assert not arm.shape([0.0], timeout=0.5)
        assert time.monotonic() - t0 < 3
        assert arm.result() is TaskResult.FAILED and 'not available' in arm.task_message()
    finally:
        arm.destroy()


def test_refuses_to_run_inside_a_callback(arm_and_double):
    arm, _ = arm_and_double
    errors = []

    def cb():
        try:
            arm.is_task_complete()
        except CommanderError as exc:
            errors.append(exc)

    timer = arm.create_timer(0.01, cb)
    arm.spin_for(0.2)
    arm.destroy_timer(timer)
    assert errors and 'callback' in str(errors[0])
