"""softarm_ros.diagnostics: one way to build a node's /diagnostics."""
from __future__ import annotations

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus

from softarm_ros import diagnostics


def test_status_formats_values_and_takes_either_level_form():
    s = diagnostics.status('node: part', DiagnosticStatus.WARN, 'why', {'n': 3, 'x': 0.1234567891, 'ok': True,
                                                                       'text': 'as is', 'pre': f'{1.5:.3f}'},
                           hardware_id='hw')
    assert (s.name, s.level, s.message, s.hardware_id) == ('node: part', DiagnosticStatus.WARN, 'why', 'hw')
    assert {kv.key: kv.value for kv in s.values} == {'n': '3', 'x': '0.123457', 'ok': 'True', 'text': 'as is',
                                                     'pre': '1.500'}
    assert diagnostics.status('n', 2, 'm').level == DiagnosticStatus.ERROR
    assert not diagnostics.status('n', 0, 'm').values


def test_array_is_stamped_with_the_nodes_clock(rclpy_context):
    node = rclpy.create_node('diag_test', context=rclpy_context)
    try:
        before = node.get_clock().now().nanoseconds
        arr = diagnostics.array(node, [diagnostics.status('a', 0, 'ok'), diagnostics.status('b', 1, 'w')])
        stamp = arr.header.stamp.sec * 1_000_000_000 + arr.header.stamp.nanosec
        assert [s.name for s in arr.status] == ['a', 'b'] and stamp >= before
        assert diagnostics.array(node, [], stamp=arr.header.stamp).header.stamp == arr.header.stamp
    finally:
        node.destroy_node()
