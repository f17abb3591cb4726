"""Node tests of ``arm_visualizer``: real rclpy + DDS in one process, a test node as the graph.

The markers it publishes on ``arm/markers`` are checked against the kinematics, the goal and
point markers against the actions' plain goal/result copies and status, and bad input against
``/diagnostics`` (counted, the last good shape kept, the node alive).
"""
from __future__ import annotations

import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import qos_profile_sensor_data

from softarm.arm import ArmSpec
from softarm.kinematics import arm_transform
from softarm_ros.actions import ECHO_QOS

SPEC = ArmSpec.default()


class Graph:
    """The visualizer, a test node publishing its inputs and one taking its outputs."""

    def __init__(self, context, **params):
        from diagnostic_msgs.msg import DiagnosticArray
        from visualization_msgs.msg import MarkerArray

        from softarm_control.arm_visualizer import make_node

        self.viz = make_node(context=context, parameter_overrides=[
            rclpy.parameter.Parameter(k, value=v) for k, v in params.items()])
        self.node = rclpy.create_node('test_graph_double', context=context)
        self.ex = SingleThreadedExecutor(context=context)
        self.ex.add_node(self.viz)
        self.ex.add_node(self.node)
        self.markers: list = []
        self.diags: list = []
        self.node.create_subscription(MarkerArray, 'arm/markers', self.markers.append, 10)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self.diags.append, 10)

    def publisher(self, msg_type, topic, qos=10):
        pub = self.node.create_publisher(msg_type, topic, qos)
        self.spin_until(lambda: pub.get_subscription_count() > 0)
        return pub

    def spin_until(self, pred, timeout=20.0):
        deadline = time.monotonic() + timeout
        while not pred():
            assert time.monotonic() < deadline, 'timed out'
            self.ex.spin_once(timeout_sec=0.02)

    def next_markers(self, pred=lambda arr: True):
        """The first ``arm/markers`` published from now on that satisfies ``pred``."""
        n = len(self.markers)
        self.spin_until(lambda: any(pred(a) for a in self.markers[n:]))
        return next(a for a in self.markers[n:] if pred(a))

    def close(self):
        self.viz.destroy_node()
        self.node.destroy_node()
        self.ex.shutdown()


@pytest.fixture
def graph(rclpy_context):
    g = Graph(rclpy_context)
    try:
        yield g
    finally:
        g.close()


def _by_ns(arr, ns):
    from visualization_msgs.msg import Marker

    return [m for m in arr.markers if m.ns == ns and m.action == Marker.ADD]


def _state(k, gamma=0.0, lengths=SPEC.lengths):
    from softarm_msgs.msg import ArmState

    m = ArmState(curvature=[float(x) for x in k], length=[float(x) for x in lengths], gamma=float(gamma), valid=True)
    m.header.frame_id = 'arm_base'
    return m


def test_measured_reference_and_mocap_markers_follow_the_arm(graph):
    from softarm_msgs.msg import ArmState, SegmentEndpoints
    from geometry_msgs.msg import Point

    p_state = graph.publisher(ArmState, 'arm/state', qos_profile_sensor_data)
    p_ref = graph.publisher(ArmState, 'arm/reference')
    p_mocap = graph.publisher(SegmentEndpoints, 'mocap/endpoints', qos_profile_sensor_data)
    k, gamma = np.array([0.5, -3.0, 8.0, 12.0]), 0.7
    p_state.publish(_state(k, gamma))
    p_ref.publish(_state(k + 1.0, gamma))
    ends = SegmentEndpoints(endpoints=[Point(x=0.0, y=0.0, z=0.1 * (i + 1)) for i in range(4)],
                            valid=[True, False, True, True])
    p_mocap.publish(ends)
    arr = graph.next_markers(lambda a: _by_ns(a, 'measured') and _by_ns(a, 'reference') and _by_ns(a, 'mocap'))
    measured = sorted(_by_ns(arr, 'measured'), key=lambda m: m.id)
    assert [m.header.frame_id for m in measured] == ['arm_base'] * 4
    assert [m.scale.x for m in measured] == pytest.approx(list(SPEC.outer_diameters))
    tip = arm_transform([gamma, 0, 0, 0], k * SPEC.lengths, SPEC.lengths, SPEC.passive_lengths)[:3, 3]
    last = measured[-1].points[-1]
    np.testing.assert_allclose([last.x, last.y, last.z], tip, atol=1e-9)
    ref = _by_ns(arr, 'reference')[0]
    assert (ref.color.r, ref.color.g, ref.color.b) == pytest.approx((0.84, 0.15, 0.16))
    mocap = _by_ns(arr, 'mocap')[0]
    assert len(mocap.points) == 4 and mocap.colors[1].r == mocap.colors[1].g == mocap.colors[1].b  # grey
    assert mocap.colors[0].g > mocap.colors[0].r


def test_publishes_at_its_rate_not_per_input(graph):
    from softarm_msgs.msg import ArmState

    p_state = graph.publisher(ArmState, 'arm/state', qos_profile_sensor_data)
    graph.next_markers()
    t0, n0, sent = time.monotonic(), len(graph.markers), 0
    while time.monotonic() - t0 < 1.0:       # inputs at ~ 300 Hz for one second
        p_state.publish(_state([0.0, 0.0, float(sent % 10), 0.0]))
        sent += 1
        graph.ex.spin_once(timeout_sec=0.003)
    published = len(graph.markers) - n0
    assert sent > 100 and published <= 35, (sent, published)


def test_goal_shown_while_running_and_move_to_point_target_and_reached(graph):
    from action_msgs.msg import GoalStatus, GoalStatusArray
    from softarm_msgs.action import MoveToPoint, ShapeTarget
    from softarm_msgs.msg import ArmState

    p_state = graph.publisher(ArmState, 'arm/state', qos_profile_sensor_data)
    p_goal = graph.publisher(ShapeTarget.Goal, 'arm/shape/goal', ECHO_QOS)
    p_status = graph.publisher(GoalStatusArray, 'arm/shape/_action/status', ECHO_QOS)
    p_target = graph.publisher(MoveToPoint.Goal, 'arm/move_to_point/goal', ECHO_QOS)
    p_mstatus = graph.publisher(GoalStatusArray, 'arm/move_to_point/_action/status', ECHO_QOS)
    p_result = graph.publisher(MoveToPoint.Result, 'arm/move_to_point/result', ECHO_QOS)
    p_state.publish(_state([0.0] * 4, gamma=0.0))
    p_goal.publish(ShapeTarget.Goal(curvature=[0.0, 0.0, 10.0, 10.0]))
    p_status.publish(GoalStatusArray(status_list=[GoalStatus(status=GoalStatus.STATUS_EXECUTING)]))
    goal = MoveToPoint.Goal()
    goal.target.x, goal.target.z, goal.offset.x = 0.05, 0.4, 0.01
    p_target.publish(goal)
    p_mstatus.publish(GoalStatusArray(status_list=[GoalStatus(status=GoalStatus.STATUS_EXECUTING)]))
    arr = graph.next_markers(lambda a: _by_ns(a, 'goal') and _by_ns(a, 'target'))
    tip = _by_ns(arr, 'goal')[0].points[-1]
    want = arm_transform([0, 0, 0, 0], np.array([0, 0, 10.0, 10.0]) * SPEC.lengths, SPEC.lengths,
                         SPEC.passive_lengths)[:3, 3]
    np.testing.assert_allclose([tip.x, tip.y, tip.z], want, atol=1e-9)
    t = _by_ns(arr, 'target')[0].pose.position
    assert (t.x, t.y, t.z) == pytest.approx((0.06, 0.0, 0.4))
    # both goals end: the goal line and the target go (DELETE), the reached point appears
    p_status.publish(GoalStatusArray(status_list=[GoalStatus(status=GoalStatus.STATUS_SUCCEEDED)]))
    p_mstatus.publish(GoalStatusArray(status_list=[GoalStatus(status=GoalStatus.STATUS_SUCCEEDED)]))
    res = MoveToPoint.Result(success=True)
    res.reached.x, res.reached.z = 0.058, 0.41
    p_result.publish(res)
    from visualization_msgs.msg import Marker

    graph.spin_until(lambda: any(m.ns == 'goal' and m.action == Marker.DELETE
                                 for a in graph.markers for m in a.markers))
    later = graph.next_markers()
    assert not _by_ns(later, 'goal') and not _by_ns(later, 'target')
    r = _by_ns(later, 'reached')[0].pose.position
    assert (r.x, r.z) == pytest.approx((0.058, 0.41))


def test_bad_state_is_counted_on_diagnostics_and_the_last_good_shape_stays(graph):
    from softarm_msgs.msg import ArmState

    p_state = graph.publisher(ArmState, 'arm/state', qos_profile_sensor_data)
    p_state.publish(_state([1.0, 2.0, 3.0, 4.0]))
    good = graph.next_markers(lambda a: _by_ns(a, 'measured'))
    tip = _by_ns(good, 'measured')[-1].points[-1]
    p_state.publish(_state([1.0, 2.0, 3.0]))                         # one segment short
    graph.spin_until(lambda: graph.viz.rejected.get('arm/state', 0) >= 1)
    p_state.publish(_state([1.0, float('nan'), 3.0, 4.0]))           # not finite
    graph.spin_until(lambda: graph.viz.rejected.get('arm/state', 0) >= 2)
    later = graph.next_markers(lambda a: _by_ns(a, 'measured'))
    assert _by_ns(later, 'measured')[-1].points[-1] == tip

    def reported(arr):
        return any(s.name.endswith('arm_visualizer: markers') and s.level == b'\x01'
                   and any(kv.key == 'rejected arm/state' and kv.value == '2' for kv in s.values)
                   and 'non-finite' in s.message
                   for s in arr.status)
    graph.spin_until(lambda: any(reported(d) for d in graph.diags))


def test_scene_markers_are_passed_on(graph):
    from visualization_msgs.msg import MarkerArray

    from softarm_sim.models.scene import ObjectConfig
    from softarm_sim.scene_markers import scene_markers

    arr, skipped = scene_markers([ObjectConfig(center=(0.07, 0.0, 0.44), radius=0.02)])
    assert not skipped
    p_scene = graph.publisher(MarkerArray, 'scene/markers', ECHO_QOS)
    p_scene.publish(arr)
    out = graph.next_markers(lambda a: _by_ns(a, 'scene'))
    ball = _by_ns(out, 'scene')[0]
    assert ball.type == ball.SPHERE and ball.scale.x == pytest.approx(0.04)
    assert (ball.pose.position.x, ball.pose.position.z) == pytest.approx((0.07, 0.44))


def test_a_state_marked_not_valid_leaves_the_last_valid_shape(graph):
    from softarm_msgs.msg import ArmState

    p_state = graph.publisher(ArmState, 'arm/state', qos_profile_sensor_data)
    p_state.publish(_state([1.0, 2.0, 3.0, 4.0]))
    tip = _by_ns(graph.next_markers(lambda a: _by_ns(a, 'measured')), 'measured')[-1].points[-1]
    held = _state([0.0, 0.0, 0.0, 0.0])
    held.valid = False
    p_state.publish(held)
    # (one callback per spin_once: the message is seen arrive, then taken by a publish)
    graph.spin_until(lambda: 'arm/state' in graph.viz._raw)
    graph.spin_until(lambda: 'arm/state' not in graph.viz._raw)
    later = graph.next_markers(lambda a: _by_ns(a, 'measured'))
    assert _by_ns(later, 'measured')[-1].points[-1] == tip and not graph.viz.rejected
