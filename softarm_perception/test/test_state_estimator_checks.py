"""``state_estimator`` says when it cannot estimate: frames with another endpoint count than the
arm's segments, a stream of frames none of which is good, and reference lengths <= 0 at start."""
from __future__ import annotations

import math
import re
import subprocess
import time

import numpy as np
import pytest

from softarm.arm import ArmSpec
from softarm.kinematics import endpoints_3d
from softarm_perception.estimator_core import EstimatorConfig, StateEstimatorCore

SPEC = ArmSpec.default()
KAPPA = np.array([2.0, -5.0, 10.0, 3.0])
ERROR, WARN, OK = b'\x02', b'\x01', b'\x00'


def _points(n=4):
    pts = endpoints_3d(KAPPA, SPEC.total_lengths, 0.0)           # the node's default: L_P -> 0
    extra = [pts[-1] + [0.0, 0.0, 0.05 * (k + 1)] for k in range(n - len(pts))]   # a fifth endplate...
    return np.vstack([pts[:n], *extra]) if extra else pts[:n]


# --- core ----------------------------------------------------------------------------------------

def test_wrong_endpoint_count_is_its_own_reason_with_the_count():
    c = StateEstimatorCore(EstimatorConfig(tuple(SPEC.total_lengths)))
    est = c.update(_points(3), np.ones(3, bool), 0.0, 1.0)
    assert not est.valid and est.reason == 'endpoint count'
    assert c.counts['wrong_count'] == 1 and c.counts['occluded'] == 0
    assert c.last_wrong_count == (3, 3)
    c.update(_points(4), np.ones(3, bool), 0.0, 1.1)                # flags do not match the points
    assert c.last_wrong_count == (4, 3) and c.counts['wrong_count'] == 2
    assert c.update(_points(4), np.ones(4, bool), 0.0, 1.2).valid   # the right count still works


@pytest.mark.parametrize('bad', [0.0, -0.1, math.nan, math.inf])
def test_reference_lengths_must_be_positive(bad):
    lengths = list(SPEC.total_lengths)
    lengths[2] = bad
    with pytest.raises(ValueError, match='reference_lengths must all be > 0 m, entry 3'):
        EstimatorConfig(tuple(lengths))


# --- the node -------------------------------------------------------------------------------------

def _graph(graph, *params):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter
    from rclpy.qos import qos_profile_sensor_data
    from softarm_msgs.msg import ArmState, SegmentEndpoints

    from softarm_perception.state_estimator import make_node

    est = graph.add(make_node(context=graph.context, parameter_overrides=[Parameter(k, value=v) for k, v in params]))
    io = graph.add(rclpy.create_node('feeder', context=graph.context))
    out, diags = [], []
    io.create_subscription(ArmState, 'arm/state', out.append, 100)
    io.create_subscription(DiagnosticArray, '/diagnostics',
                           lambda m: diags.extend(s for s in m.status if s.name.startswith('state_estimator')), 50)
    pub = io.create_publisher(SegmentEndpoints, 'mocap/endpoints', qos_profile_sensor_data)
    graph.spin_until(lambda: pub.get_subscription_count(), 10, 'discovery')
    return est, out, diags, pub


def _feed(graph, pub, seconds, n=4, valid=None, rate=100.0):
    from softarm_perception.conversions import endpoints_to_msg

    pts = _points(n)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pub.publish(endpoints_to_msg(time.time_ns(), pts, valid if valid is not None else [True] * n, 0))
        graph.spin_for(1.0 / rate)


def _feed_until(graph, pub, predicate, timeout=10.0, **kw):
    """Feed frames until ``predicate()`` holds (by diagnostics ticks, not by wall time: a loaded
    CI machine fires the 0.1 s timer late, never early)."""
    end = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < end, 'timed out feeding frames'
        _feed(graph, pub, 0.05, **kw)


def test_wrong_endpoint_count_is_an_error_on_diagnostics(graph):
    est, out, diags, pub = _graph(graph, ('diagnostics_period', 0.1))
    _feed_until(graph, pub, lambda: len(diags) >= 2)
    assert out and out[-1].valid
    n = len(diags)
    _feed_until(graph, pub, lambda: len(diags) >= n + 4, n=3)
    errors = [s for s in diags[n + 1:] if s.level == ERROR]
    assert errors, [s.message for s in diags[n:]]
    assert 'mocap/endpoints carries 3 endpoints for 4 segments' in errors[-1].message
    d = {kv.key: kv.value for kv in errors[-1].values}
    assert d['segments'] == '4' and int(d['wrong_count']) > 0
    # the right count again: the error clears (it is not latched; frames still queued from before
    # may hold it for a tick on a loaded machine)
    n = len(diags)
    _feed_until(graph, pub, lambda: len(diags) > n and diags[-1].level == OK)
    assert diags[-1].message == 'estimating'


def test_frames_without_a_good_one_are_not_ok(graph):
    est, out, diags, pub = _graph(graph, ('diagnostics_period', 0.1), ('good_frame_timeout', 0.3))
    _feed_until(graph, pub, lambda: len(diags) >= 3)
    assert diags[-1].level == OK
    n = len(diags)
    _feed_until(graph, pub, lambda: len(diags) >= n + 8, valid=[True, False, True, True])  # all occluded
    late = [s for s in diags[n:]]
    assert late and late[-1].level == ERROR, [s.message for s in late]
    assert late[-1].message.startswith('no good frame for') and 'occluded' in late[-1].message
    # once the timeout (+ one tick that may still hold good frames, + one of slack) has passed: never OK
    assert len(late) >= 6 and all(s.level == ERROR for s in late[5:]), [s.message for s in late]
    n = len(diags)
    _feed_until(graph, pub, lambda: len(diags) >= n + 3)          # good frames again
    assert diags[-1].level == OK
    # no frames at all is not 'no good frame' (that is mocap_endpoints' stream timeout)
    graph.spin_for(0.5)
    assert diags[-1].level == OK


def test_reference_lengths_of_zero_refused_by_the_node(rclpy_context):
    from rclpy.parameter import Parameter

    from softarm_perception.state_estimator import make_node

    with pytest.raises(ValueError, match='reference_lengths must all be > 0 m, entry 2'):
        make_node(context=rclpy_context, parameter_overrides=[Parameter('reference_lengths',
                                                                        value=[0.2, 0.0, 0.2, 0.2])])


# --- the process ----------------------------------------------------------------------------------

def _errors(out: str) -> list[str]:
    return [ln for ln in out.splitlines() if re.search(r'ERROR|Traceback|Error:', ln)]


@pytest.mark.parametrize('args, what', [
    (('-p', 'reference_lengths:=[0.2, -0.1, 0.2, 0.2]'), 'reference_lengths must all be > 0 m'),
    (('-p', 'reference_lengths:=[0.2, 0.2]'), 'reference_lengths has 2 entries for 4 segments'),
    (('-p', 'diagnostics_period:=0.0'), 'diagnostics_period'),
])
def test_process_refuses_bad_parameters_with_one_line(processes, executable, args, what):
    proc = processes.start([str(executable('softarm_perception', 'state_estimator')), '--ros-args', *args],
                           name='state_estimator')
    try:
        rc = proc.popen.wait(20)
    except subprocess.TimeoutExpired:
        raise AssertionError(f'still running:\n{proc.output()[-3000:]}') from None
    errors = _errors(proc.output())
    assert rc == 2 and len(errors) == 1 and what in errors[0], proc.output()


def test_process_logs_a_wrong_count_once(processes, executable, rclpy_context):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from softarm_msgs.msg import SegmentEndpoints

    from softarm_perception.conversions import endpoints_to_msg, sensor_qos

    proc = processes.start([str(executable('softarm_perception', 'state_estimator')), '--ros-args',
                            '-p', 'diagnostics_period:=0.1'], name='state_estimator')
    node = rclpy.create_node('feeder', context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    seen = []
    node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: seen.extend(m.status), 50)

    def error_ticks():
        return [s for s in seen if s.level == ERROR and s.name.startswith('state_estimator')]
    pub = node.create_publisher(SegmentEndpoints, 'mocap/endpoints', sensor_qos())
    try:
        deadline = time.monotonic() + 20
        while len(error_ticks()) < 10:           # ~1 s of ERROR ticks, once discovery is done
            assert proc.popen.poll() is None and time.monotonic() < deadline, \
                (proc.output()[-3000:], [(s.level, s.message) for s in seen[-3:]])
            pub.publish(endpoints_to_msg(time.time_ns(), _points(5), [True] * 5, 0))
            ex.spin_once(timeout_sec=0.01)
    finally:
        ex.shutdown()
        node.destroy_node()
    assert all('5 endpoints for 4 segments' in s.message for s in error_ticks())
    assert processes.stop(proc) == 0
    logged = [ln for ln in _errors(proc.output())]
    assert len(logged) == 1 and '5 endpoints for 4 segments' in logged[0], proc.output()
