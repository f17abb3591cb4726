"""The latched stop every actuator node serves: ``PREFIX/stop`` and ``PREFIX/enable``.

``PREFIX/stop`` (``std_srvs/Trigger``) turns the motors off now and *latches*: every command
that arrives afterwards is refused (counted, logged once a second) until ``PREFIX/enable`` or a
deactivate → activate of the node. Lifting the latch never restarts motion by itself: the
motors stay off until the next command, and a controller that saw the stop has dropped its goal.

The node owns a :class:`StopLatch`, asks it :meth:`StopLatch.admit` for every command, and
publishes :attr:`StopLatch.stopped` in its state topic and its counts on ``/diagnostics``.

A node that commands the actuators (the controller, the positioner) follows the latches through
their state topics (``cylinders/state.stopped``, ``stage/state.stopped``) with a
:class:`StopsSeen`: it acts on the edges and refuses goals with :meth:`StopsSeen.reason`.
"""
from __future__ import annotations

import threading
import time
from typing import Callable

from std_srvs.srv import Trigger

__all__ = ['StopLatch', 'StopsSeen', 'serve_stop']


class StopLatch:
    """Thread-safe latched-stop state (ROS-free). Counts in :meth:`counts`."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._stopped = False
        self.reason = ''
        self.t_stopped: float | None = None     #: time.monotonic() of the latest stop
        self.stops = 0
        self.enables = 0
        self.refused = 0                        #: commands refused while stopped

    @property
    def stopped(self) -> bool:
        return self._stopped

    def stop(self, reason: str = 'stop requested') -> None:
        with self._lock:
            self._stopped = True
            self.reason = reason
            self.t_stopped = time.monotonic()
            self.stops += 1

    def enable(self) -> bool:
        """Lift the latch; ``False`` if it was not latched."""
        with self._lock:
            was, self._stopped = self._stopped, False
            self.reason = ''
            if was:
                self.enables += 1
            return was

    def admit(self) -> bool:
        """Whether a command may pass now; a refused one is counted."""
        if not self._stopped:
            return True
        with self._lock:
            self.refused += 1
        return False

    def counts(self) -> dict[str, object]:
        """For ``/diagnostics``: ``stopped``, ``stops``, ``enables``, ``refused_while_stopped``."""
        return {'stopped': self._stopped, 'stops': self.stops, 'enables': self.enables,
                'refused_while_stopped': self.refused}


class StopsSeen:
    """The latched stops of ``cylinders`` and ``stage`` as their state topics report them (ROS-free;
    the caller serialises updates)."""

    SOURCES = ('cylinders', 'stage')

    def __init__(self) -> None:
        self._stopped = dict.fromkeys(self.SOURCES, False)

    def __getitem__(self, which: str) -> bool:
        return self._stopped[which]

    def any(self) -> bool:
        """Whether either is stopped."""
        return any(self._stopped.values())

    def update(self, which: str, stopped: bool) -> bool:
        """``which``'s latest ``stopped`` field; ``True`` on an edge (it changed)."""
        stopped = bool(stopped)
        if stopped == self._stopped[which]:
            return False
        self._stopped[which] = stopped
        return True

    def reason(self) -> str | None:
        """Why goals are refused now (the latched stops and the services that lift them), or ``None``."""
        which = [k for k in self.SOURCES if self._stopped[k]]
        if not which:
            return None
        return (f'{" and ".join(which)} stopped (latched): goals are refused until '
                + ' and '.join(f'{k}/enable' for k in which))


def serve_stop(node, prefix: str, latch: StopLatch, on_stop: Callable[[], tuple[bool, str]],
               can_enable: Callable[[], tuple[bool, str]] | None = None, callback_group=None,
               stop_name: str | None = None, enable_name: str | None = None):
    """Create the ``PREFIX/stop`` and ``PREFIX/enable`` services of ``node``.

    :param on_stop: turns the motors off now; returns ``(success, message)``. Called after the
        latch is set, so no command slips in between.
    :param can_enable: ``(ok, why not)``: e.g. refuse while the node is not active.
    :param stop_name: the stop service's name instead of ``PREFIX/stop`` (e.g. ``stage/linear_stop``).
    :param enable_name: the enable service's name instead of ``PREFIX/enable``.
    :return: the two services (destroy them with ``node.destroy_service``).
    """
    log = node.get_logger()
    stop_name = stop_name or f'{prefix}/stop'
    enable_name = enable_name or f'{prefix}/enable'

    def stop(request, response):
        latch.stop(stop_name)
        response.success, response.message = on_stop()
        response.message += '; latched until ' + enable_name
        log.warning(f'{stop_name}: {response.message}')
        return response

    def enable(request, response):
        ok, why = can_enable() if can_enable is not None else (True, '')
        if not ok:
            response.success, response.message = False, f'not enabled: {why}'
            log.warning(f'{enable_name} refused: {why}')
            return response
        was = latch.enable()
        response.success = True
        response.message = ('stop lifted: motors stay off until the next command' if was
                            else 'was not stopped')
        log.info(f'{enable_name}: {response.message}')
        return response

    return (node.create_service(Trigger, stop_name, stop, callback_group=callback_group),
            node.create_service(Trigger, enable_name, enable, callback_group=callback_group))
