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
