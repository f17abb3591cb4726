"""The ``main`` of every softarm node (:func:`run`), the log callback a node hands the ROS-free
code it drives (:func:`log_callback`), and the throttled warning of a per-message path
(:class:`Throttled`)."""
from __future__ import annotations

import time
from typing import Callable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.logging import get_logger
from rclpy.node import Node

from softarm_ros.executors import spin_until_shutdown

__all__ = ['run', 'log_callback', 'Throttled']


def run(make_node: Callable[[], Node], node_name: str, executor: Callable[[], Executor],
        args=None, *, refused: tuple[type[BaseException], ...] = ()) -> int:
    """Make the node, spin it until shutdown, destroy it (which makes a driver's motors safe).

    :param make_node: builds the node (after ``rclpy.init``).
    :param node_name: for the log line of a refused parameter.
    :param executor: builds the executor to spin it on (its choice is the node's).
    :param refused: more exception types that mean the node's parameters cannot work (e.g. the
        recorder's ``BagError`` for an ``output`` that exists).
    :return: 0; 2 when a parameter is refused (its descriptor's range or type, or the node's own
        check raising ``ValueError`` or one of ``refused``) or an autostart failed
        (``node.startup_error``; the reason already logged, one line). A callback that raises ends
        the spin: the node is destroyed (its hardware made safe) before the exception leaves.
    """
    rclpy.init(args=args)
    node = None
    rc = 0
    try:
        try:
            node = make_node()
        except (ParameterException, ValueError, *refused) as e:   # a descriptor's range, or the node's check
            get_logger(node_name).error(f'refusing the parameters: {e}')
            return 2
        ex = executor()
        ex.add_node(node)
        spin_until_shutdown(ex, node.context, stop=lambda: getattr(node, 'startup_error', None) is not None)
        if getattr(node, 'startup_error', None) is not None:
            rc = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        if rclpy.ok():
            raise        # else SIGINT shut the context down while the executor built its wait set
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return rc


def log_callback(node: Node) -> Callable[[str, str], None]:
    """``log(level, message)`` through ``node``'s logger, for ROS-free code that logs (the drivers'
    serial workers): ``level`` ``'error'``, ``'warn'`` or anything else for info; any thread."""
    logger = node.get_logger()

    def log(level: str, message: str) -> None:
        # one call site per severity: rclpy refuses a call site whose severity changes
        if level == 'error':
            logger.error(message)
        elif level == 'warn':
            logger.warning(message)
        else:
            logger.info(message)
    return log


class Throttled:
    """A warning logged at most once per ``period`` s (steady clock), for paths that run per
    message (refused commands, refused states): ``warn(message)`` returns whether it was logged.

    rclpy's own ``throttle_duration_sec`` looks the caller's frame up (``inspect``, file system
    calls) on every call, also when it then suppresses the message: ~0.3 ms a call here, so a
    stream of refused input cost a node more than its real work. This checks the time first.

    :param node: whose logger. :param period: s between two warnings.
    """

    def __init__(self, node: Node, period: float = 1.0) -> None:
        self._logger = node.get_logger()
        self._period = float(period)
        self._next = -float('inf')

    def warn(self, message: str) -> bool:
        now = time.monotonic()
        if now < self._next:
            return False
        self._next = now + self._period
        self._logger.warning(message)
        return True
