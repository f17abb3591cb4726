"""Node tests of :class:`SoftArmCommander` against a TEST DOUBLE of the ``arm/shape`` server.

The double (``_ShapeServerDouble``, below) is not the configuration controller: it answers
goals by a rule that each test sets (succeed after a few feedbacks, run until cancelled,
reject). It runs on its own executor thread; the commander spins itself in the test's thread,
as in a script. Real rclpy actions over DDS in one process.
"""
from __future__ import annotations

import threading
from pathlib import Path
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
        self.handles: list = []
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
        self.handles.append(handle)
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
    assert arm.goal_id() == bytes(double.handles[-1].goal_id.uuid).hex()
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
    assert arm.result() is TaskResult.FAILED and arm.goal_id() is None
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


# ------------------------------------------------------------------ no graph: the edge

def test_goals_are_built_from_array_likes_and_refuse_a_wrong_length():
    from softarm_control.commander import move_to_point_goal, rotate_stage_goal, shape_goal

    g = move_to_point_goal(np.array([0.05, -0.02, 0.4]), tolerance=0.002, max_iterations=3,
                           offset=(0.0, 0.0, -0.03))
    assert (g.target.x, g.target.y, g.target.z) == (0.05, -0.02, 0.4)
    assert (g.offset.x, g.offset.y, g.offset.z) == (0.0, 0.0, -0.03)
    assert g.tolerance == 0.002 and g.max_iterations == 3
    g = move_to_point_goal([0.0, 0.0, 0.4])
    assert (g.offset.x, g.offset.y, g.offset.z) == (0.0, 0.0, 0.0)   # the positioner's parameter
    with pytest.raises(ValueError, match='target must have 3 entries'):
        move_to_point_goal([0.0, 0.4])
    with pytest.raises(ValueError, match='offset must have 3 entries'):
        move_to_point_goal([0.0, 0.0, 0.4], offset=[1.0, 2.0, 3.0, 4.0])
    assert rotate_stage_goal(np.float32(0.5)).angle == pytest.approx(0.5)
    s = shape_goal(np.array([0.0, 5.0, -10.0, 20.0]), active=np.array([False, True, True, True]),
                   max_velocity=6.0)
    assert list(s.curvature) == [0.0, 5.0, -10.0, 20.0] and list(s.active) == [False, True, True, True]
    assert s.max_velocity == 6.0 and shape_goal([1.0]).active == []


def test_results_and_feedback_become_numpy_once():
    from softarm_control.commander import (move_to_point_feedback_from_msg, move_to_point_result_from_msg,
                                           rotate_stage_feedback_from_msg, rotate_stage_result_from_msg,
                                           shape_result_from_msg)
    from softarm_msgs.action import MoveToPoint, RotateStage

    r = MoveToPoint.Result(success=False, message='stopped approaching (contact?)', distance=0.004,
                           iterations=3, curvature=[0.0, 3.0, 2.0, 1.0])
    r.reached.x, r.reached.y, r.reached.z = 0.1, 0.2, 0.3
    m = move_to_point_result_from_msg(r)
    assert isinstance(m.reached, np.ndarray) and m.reached.tolist() == [0.1, 0.2, 0.3]
    assert m.curvature.shape == (4,) and m.iterations == 3 and not m.success and m.distance == 0.004
    fb = move_to_point_feedback_from_msg(MoveToPoint.Feedback(distance=0.01, iteration=2,
                                                              curvature_plan=[0.0, 1.0, 2.0, 3.0]), 7.5)
    assert fb.curvature_plan.tolist() == [0.0, 1.0, 2.0, 3.0] and fb.iteration == 2 and fb.stamp == 7.5
    s = rotate_stage_result_from_msg(RotateStage.Result(success=True, message='reached', angle=0.5))
    assert s.success and s.angle == 0.5
    assert rotate_stage_feedback_from_msg(RotateStage.Feedback(angle=0.25), 1.0).angle == 0.25
    sr = shape_result_from_msg(ShapeTarget.Result(success=True, curvature_final=[1.0, 2.0], error=[0.1, 0.2]))
    assert sr.error.tolist() == [0.1, 0.2] and sr.curvature_final.dtype == float


def test_task_result_needs_both_the_status_and_the_success_flag():
    from action_msgs.msg import GoalStatus

    from softarm_control.commander import task_result

    assert task_result(GoalStatus.STATUS_SUCCEEDED, True) is TaskResult.SUCCEEDED
    assert task_result(GoalStatus.STATUS_SUCCEEDED, False) is TaskResult.FAILED
    assert task_result(GoalStatus.STATUS_ABORTED, False) is TaskResult.FAILED
    assert task_result(GoalStatus.STATUS_CANCELED, False) is TaskResult.CANCELED


def test_state_arrivals_are_steady_only_without_gaps_over_the_whole_window():
    from softarm_control.commander import StateArrivals

    a = StateArrivals()
    assert not a.steady(0.0, 1.0, 0.1)
    for k in range(5):                       # 0.4 s of states at 100 Hz ... not yet a whole second
        a.add(0.1 * k)
    assert not a.steady(0.4, 1.0, 0.15)
    for k in range(5, 12):
        a.add(0.1 * k)
    assert a.steady(1.1, 1.0, 0.15)
    assert not a.steady(1.4, 1.0, 0.15)      # the newest is too old
    a.add(1.7)                               # a 0.6 s gap inside the window
    assert not a.steady(1.7, 1.0, 0.15)
    for k in range(18, 28):
        a.add(0.1 * k)
    assert a.steady(2.7, 0.9, 0.15)          # the gap has left the window
    a.clear()
    assert not a.steady(2.7, 0.1, 0.15)


def test_an_unknown_action_name_is_refused(arm_and_double):
    arm, _ = arm_and_double
    with pytest.raises(ValueError, match="unknown action 'arm/fly'"):
        arm.server_is_ready('arm/fly')
    with pytest.raises(ValueError, match='target must have 3 entries'):
        arm.move_to_point([0.0, 0.1])
    assert arm.result() is TaskResult.UNKNOWN


# ------------------------------------------------------------------ the real nodes

@pytest.fixture
def sim_graph(rclpy_context, tmp_path):
    """sim_hardware (kinematic scene, a fast stage, lockstep), state_estimator,
    configuration_controller and positioner composed in this process on one executor thread."""
    import yaml
    from ament_index_python.packages import get_package_share_directory
    from rclpy.parameter import Parameter

    from softarm_control import configuration_controller, positioner
    from softarm_perception import state_estimator
    from softarm_sim import sim_hardware

    src = Path(get_package_share_directory('softarm_sim')) / 'scenes' / 'kinematic.yaml'
    scene = yaml.safe_load(src.read_text())
    scene['stage'] = {'max_speed': 4.0, 'max_acceleration': 8.0, 'initial_angle': 0.0}
    path = tmp_path / 'scene.yaml'
    path.write_text(yaml.safe_dump(scene))
    sim_time = [Parameter('use_sim_time', value=True)]
    nodes = [sim_hardware.make_node(context=rclpy_context, parameter_overrides=[
                 Parameter('scene', value=str(path)), Parameter('lockstep', value=True)]),
             state_estimator.make_node(context=rclpy_context, parameter_overrides=sim_time),
             configuration_controller.make_node(context=rclpy_context, parameter_overrides=sim_time),
             # the kinematic scene has no gravity: the positioner plans for none
             positioner.make_node(context=rclpy_context, parameter_overrides=[
                 *sim_time, Parameter('tolerance', value=0.002), Parameter('gravity', value=0.0)])]
    executor = MultiThreadedExecutor(context=rclpy_context)
    for n in nodes:
        executor.add_node(n)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    arm = SoftArmCommander(context=rclpy_context, parameter_overrides=sim_time)
    try:
        yield arm
    finally:
        arm.destroy()
        executor.shutdown()
        thread.join(5.0)
        for n in nodes:
            n.destroy_node()


def test_rotate_stage_and_move_to_point_on_the_real_nodes(sim_graph):
    """The stage/rotate of sim_hardware and the positioner's arm/move_to_point, driven as
    tasks: feedback and results as numpy, success, a refusal with its reason, a cancel."""
    from softarm.kinematics import planar_tip, planar_to_base
    from softarm.arm import ArmSpec
    from softarm_control.commander import MoveToPointFeedback, MoveToPointResult, RotateStageResult

    arm = sim_graph
    assert arm.wait_until_ready(timeout=60, actions=('stage/rotate', 'arm/move_to_point', 'arm/shape'),
                                steady_for=1.0)
    assert arm.rotate_stage(0.6)
    assert arm.wait_for_task(timeout=60) is TaskResult.SUCCEEDED, arm.task_message()
    detail = arm.result_detail()
    assert isinstance(detail, RotateStageResult) and detail.angle == pytest.approx(0.6, abs=0.01)
    assert arm.wait_until(lambda: arm.state() is not None and abs(arm.state().gamma - 0.6) < 0.01, 10)

    L = np.asarray(ArmSpec.default().total_lengths)
    target = planar_to_base(planar_tip(np.array([0.0, 3.0, -2.0, 4.0]), L)[:2], -0.4)
    assert arm.move_to_point(target)
    fb = []
    while not arm.is_task_complete():
        if arm.feedback() is not None:
            fb.append(arm.feedback())
    assert arm.result() is TaskResult.SUCCEEDED, arm.task_message()
    r = arm.result_detail()
    assert isinstance(r, MoveToPointResult) and r.success and r.distance <= 0.002
    assert np.linalg.norm(r.reached - target) == pytest.approx(r.distance, abs=1e-9)
    assert fb and all(isinstance(f, MoveToPointFeedback) for f in fb)
    assert any(f.iteration == 1 and f.curvature_plan.shape == (4,) for f in fb)   # the plan of iteration 1
    assert arm.state().gamma == pytest.approx(-0.4, abs=0.01)

    assert arm.move_to_point([0.0, 0.0, 0.7])           # beyond the arm's length
    assert arm.wait_for_task(timeout=30) is TaskResult.FAILED
    assert 'unreachable' in arm.task_message()
    assert isinstance(arm.result_detail(), MoveToPointResult) and not arm.result_detail().success

    far = planar_to_base(planar_tip(np.array([0.0, -4.0, 4.0, -6.0]), L)[:2], 2.0)
    assert arm.move_to_point(far)
    assert arm.wait_until(lambda: arm.feedback() is not None, timeout=30)
    assert arm.cancel()
    assert arm.wait_for_task(timeout=30) is TaskResult.CANCELED
