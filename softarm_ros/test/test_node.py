"""softarm_ros.node: the log callback handed to ROS-free workers logs at the severity asked."""
from __future__ import annotations

import rclpy

from softarm_ros.node import log_callback


def test_log_callback_logs_each_level_at_its_severity(rclpy_context, capfd):
    node = rclpy.create_node('log_test', context=rclpy_context)
    try:
        log = log_callback(node)
        for level in ('error', 'warn', 'info', 'error'):        # (a severity per call site, reused)
            log(level, f'a {level} line')
        lines = capfd.readouterr().err.splitlines()
        for tag, text, n in (('[ERROR]', 'a error line', 2), ('[WARN]', 'a warn line', 1), ('[INFO]', 'a info line', 1)):
            assert sum(tag in ln and text in ln for ln in lines) == n, lines
    finally:
        node.destroy_node()


def test_throttled_logs_once_per_period_and_says_so(rclpy_context):
    """:class:`Throttled`: the first warning is logged, the ones within the period are not."""
    from softarm_ros.node import Throttled

    node = rclpy.create_node('throttled_test', context=rclpy_context)
    try:
        warn = Throttled(node, period=3600.0)
        assert warn.warn('first') is True
        assert [warn.warn('again') for _ in range(100)] == [False] * 100
        assert Throttled(node, period=0.0).warn('no period') is True
    finally:
        node.destroy_node()
