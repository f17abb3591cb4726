"""SIGINT at a safe point: Ctrl-C while rclpy runs Python code from C++.

An executor calls Python callbacks (and builds Python messages) from inside pybind11 functions.
A ``KeyboardInterrupt`` raised there does not reach the caller as itself: pybind11 turns it
into ``TypeError: Unable to convert function return value``, so a script that stops cleanly on
Ctrl-C fails instead. :func:`deferred_interrupt` holds SIGINT for the duration of such a call
and raises the ``KeyboardInterrupt`` when the call has returned.
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator


@contextmanager
def deferred_interrupt() -> Iterator[None]:
    """Within the block, a SIGINT is recorded instead of raised; on leaving it, a recorded SIGINT
    raises ``KeyboardInterrupt``. Only where Python's default SIGINT handler is installed in the
    main thread; elsewhere (other threads, a program's own handler) the block runs as is."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield
        return
    received: list[int] = []
    signal.signal(signal.SIGINT, lambda signum, _frame: received.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if received:
        raise KeyboardInterrupt
