"""softarm_ros.signals: a Ctrl-C during a spin is raised when the spin has returned, so no
KeyboardInterrupt starts inside Python code that rclpy's C++ runs (pybind11 would turn it into
a TypeError, and a callback would stop half way)."""
from __future__ import annotations

import os
import signal

import pytest

from softarm_ros.signals import deferred_interrupt


def test_a_sigint_inside_the_block_is_raised_on_leaving_it():
    reached = []
    with pytest.raises(KeyboardInterrupt):
        with deferred_interrupt():
            os.kill(os.getpid(), signal.SIGINT)
            reached.extend(range(10_000))   # bytecodes for a pending handler to run between
            reached.append('end')
    assert reached[-1] == 'end'
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_without_a_sigint_the_block_runs_and_leaves_the_handler():
    with deferred_interrupt():
        pass
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_program_s_own_handler_is_left_alone():
    seen = []
    old = signal.signal(signal.SIGINT, lambda *_: seen.append(1))
    try:
        with deferred_interrupt():
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(10_000):
                pass
        assert seen == [1]
    finally:
        signal.signal(signal.SIGINT, old)
