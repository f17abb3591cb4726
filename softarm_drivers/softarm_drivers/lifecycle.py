"""What both drivers do around their lifecycle: configure and activate on start (``autostart``),
and a ``main`` that ends the process when that configure fails -- an unconfigured driver serves
nothing (no ``/diagnostics``, no stop service) yet would look alive to bringup."""
from __future__ import annotations

from typing import Callable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.logging import get_logger

from softarm_ros.executors import spin_until_shutdown


class Autostart:
    """Mixin for a driver's :class:`LifecycleNode` (listed before it): call
    :meth:`_init_autostart` at the end of ``__init__`` and return :meth:`_configure_failed` for
    every failure of ``on_configure``."""

    def _init_autostart(self) -> None:
        #: why the last configure failed (None after a success)
        self.configure_error: str | None = None
        #: set when an autostart configure failed: :func:`run` then exits 2
        self.startup_error: str | None = None
        self._autostarting = False
        self._autostart_timer = None
        if self.get_parameter('autostart').value:
            self._autostart_timer = self.create_timer(0.0, self._autostart)

    def _autostart(self) -> None:
        self._autostart_timer.cancel()
        self.destroy_timer(self._autostart_timer)
        self._autostart_timer = None
        self._autostarting = True
        try:
            ok = self.trigger_configure() == TransitionCallbackReturn.SUCCESS
        finally:
            self._autostarting = False
        if ok:
            self.trigger_activate()
        else:
            self.startup_error = self.configure_error or 'configure failed'

    def _configure_failed(self, msg: str) -> TransitionCallbackReturn:
        self.configure_error = msg
        self.get_logger().error(f'configure: {msg}' + ('; autostart: exiting' if self._autostarting else ''))
        return TransitionCallbackReturn.FAILURE


def run(make_node: Callable[[], LifecycleNode], node_name: str, executor: Callable[[], Executor],
        args=None) -> int:
    """A driver's ``main``: spin until shutdown; 2 if a parameter is refused or an autostart
    configure fails (the reason already logged, one line), else 0."""
    rclpy.init(args=args)
    node = None
    rc = 0
    try:
        node = make_node()
        ex = executor()
        ex.add_node(node)
        spin_until_shutdown(ex, node.context, stop=lambda: node.startup_error is not None)
        if node.startup_error is not None:
            rc = 2
    except ParameterException as e:  # a value outside its descriptor's range or of the wrong type
        get_logger(node_name).error(f'refusing the parameters: {e}')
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
