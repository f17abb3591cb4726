"""A ``MultiThreadedExecutor`` without rclpy 7.1's busy loop (ros2/rclpy#1452).

rclpy 7.1 (Jazzy) yields every task that is neither executing nor done, including one it has just
handed to its thread pool and that no worker has started yet. ``spin_once`` then returns at once
without waiting, the spinning thread submits the same task again, and again, holding the GIL all
the while -- so the worker that would start the task, and every other Python thread of the
process (the drivers' serial threads, in-process emulators), waits for the GIL. Measured in
``test_rotary_stage``: the spinning thread at 1.5 s of CPU in 1.7 s, a Tic answer 0.56 s late.
(Fixed upstream after 7.1.5, not in the Jazzy wheels used here.)

Here a task yielded again while it still waits for a worker is not resubmitted: the spinning
thread blocks (releasing the GIL) until a worker has started it. And a SIGINT that shuts the
context down while the wait set is being built ends the spin like any shutdown (rclpy raises
``RCLError: ... context is not valid`` there, and the process exited 1).
"""
from __future__ import annotations

import threading

from rclpy import executors
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

#: Longest wait for a worker to start a queued task when ``spin_once`` has no timeout, s (a pool
#: whose every thread runs a long callback must still let the spin loop take new work).
START_WAIT_MAX = 0.05


class MultiThreadedExecutor(executors.MultiThreadedExecutor):
    """rclpy's ``MultiThreadedExecutor``, each ready task submitted to the pool once."""

    def __init__(self, num_threads: int | None = None, *, context=None) -> None:
        super().__init__(num_threads, context=context)
        self._queued: set = set()             # submitted, not yet started by a worker
        self._started = threading.Condition()

    def _spin_once_impl(self, timeout_sec=None, wait_condition=lambda: False) -> None:
        try:
            handler, _, _ = self.wait_for_ready_callbacks(timeout_sec, None, wait_condition)
        except (executors.ExternalShutdownException, executors.ShutdownException,
                executors.TimeoutException, executors.ConditionReachedException):
            return
        except _rclpy.RCLError:
            if self._context.ok():
                raise
            return        # shut down while the wait set was being built
        with self._started:
            if handler in self._queued:   # yielded again before a worker took it: wait, not spin
                t = getattr(timeout_sec, 'timeout', timeout_sec)
                t = START_WAIT_MAX if t is None or t < 0 else min(t, START_WAIT_MAX)
                self._started.wait_for(lambda: handler not in self._queued, t)
                return
            self._queued.add(handler)
        self._executor.submit(self._start, handler)
        self._futures.append(handler)
        for future in self._futures[:]:
            if future.done():
                self._futures.remove(future)
                future.result()   # raise any exception of a callback

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        done = super().shutdown(timeout_sec)
        # rclpy leaves the pool's threads running (one set per executor, for the process's life);
        # they end once what is already queued has run, as it would have there
        self._executor.shutdown(wait=False)
        return done

    def _start(self, handler) -> None:
        with self._started:
            self._queued.discard(handler)
            self._started.notify_all()
        handler()


def events_executor(*, context=None):
    """rclpy's C++ ``EventsExecutor`` (``rclpy.experimental``) for a single-threaded node.

    It dispatches each ready entity from an event queue instead of rebuilding a wait set of
    every subscription, timer and action for every callback, as ``SingleThreadedExecutor``
    does: at 120-600 messages per second that rebuilding was most of a node's CPU (measured in
    bench_perception and the kinematic experiment). ``SOFTARM_EXECUTOR=single`` selects the
    classic ``SingleThreadedExecutor`` (also the fallback where rclpy has no EventsExecutor).
    Spin it with :func:`spin_until_shutdown`, never with its own ``spin()``.
    """
    import os

    if os.environ.get('SOFTARM_EXECUTOR', 'events') != 'single':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            pass
        else:
            return EventsExecutor(context=context)
    return executors.SingleThreadedExecutor(context=context)


def spin_until_shutdown(executor, context, period: float = 0.1, stop=None) -> None:
    """Run ``executor`` until ``context`` shuts down (or ``stop()`` is true), one
    ``spin_once(period)`` at a time.

    The Jazzy wheels' ``EventsExecutor.spin()`` busy-waits at ~50 % of a core and never fires
    a timer (measured: 0 of 30 callbacks of a 10 Hz timer in 3 s), while a ``spin_once`` loop
    fires all 30 at ~0.2 % CPU; a shutdown is noticed within ``period``.
    """
    try:
        while context.ok() and not (stop is not None and stop()):
            executor.spin_once(timeout_sec=period)
    except executors.ExternalShutdownException:
        pass
