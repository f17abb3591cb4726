"""softarm_ros.executors: a task waiting for a worker is handed to the pool once, not re-spun;
the events executor fires timers without a busy loop and ends at shutdown."""
from __future__ import annotations

import threading
import time
from collections import Counter

import pytest
import rclpy
from rclpy.callback_groups import ReentrantCallbackGroup

from rclpy.executors import SingleThreadedExecutor

from softarm_ros.executors import MultiThreadedExecutor, events_executor, spin_until_shutdown


def test_a_task_waiting_for_a_worker_is_submitted_once(rclpy_context):
    node = rclpy.create_node('busy', context=rclpy_context)
    group = ReentrantCallbackGroup()
    release = threading.Event()
    busy = []

    def blocker():   # one-shot: holds a worker until released
        timers[len(busy)].cancel()
        busy.append(1)
        release.wait(5.0)

    ticks = []
    timers = [node.create_timer(0.001, blocker, callback_group=group) for _ in range(2)]
    node.create_timer(0.01, lambda: ticks.append(1), callback_group=group)
    ex = MultiThreadedExecutor(num_threads=2, context=rclpy_context)
    ex.add_node(node)
    submitted = Counter()
    submit = ex._executor.submit
    ex._executor.submit = lambda fn, *a: (submitted.update([a[0] if a else fn]), submit(fn, *a))[1]
    spins = 0
    try:
        t_end = time.monotonic() + 5.0
        while len(busy) < 2:
            assert time.monotonic() < t_end, 'the blocking callbacks never started'
            ex.spin_once(timeout_sec=0.01)
        t_end = time.monotonic() + 0.3           # both workers busy: the ticks' tasks queue up
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.01)
            spins += 1
        release.set()
        t_end = time.monotonic() + 5.0
        while not ticks:
            assert time.monotonic() < t_end, 'the queued tick never ran'
            ex.spin_once(timeout_sec=0.01)
    finally:
        release.set()
        ex.shutdown()
        node.destroy_node()
    # rclpy 7.1's executor resubmits the waiting tick thousands of times in those 0.3 s
    assert max(submitted.values()) == 1, submitted.most_common(1)
    assert spins < 100


@pytest.mark.parametrize("n", [2, 4])
def test_shutdown_ends_the_pool_threads(rclpy_context, n):
    before = set(threading.enumerate())
    node = rclpy.create_node('idle', context=rclpy_context)
    node.create_timer(0.001, lambda: None)
    ex = MultiThreadedExecutor(num_threads=n, context=rclpy_context)
    ex.add_node(node)
    for _ in range(20):
        ex.spin_once(timeout_sec=0.01)
    ex.shutdown()
    node.destroy_node()
    t_end = time.monotonic() + 5.0
    while [t for t in threading.enumerate() if t not in before and t.is_alive()]:
        assert time.monotonic() < t_end, 'pool threads still running after shutdown'
        time.sleep(0.01)


def test_events_executor_fires_timers_idles_and_ends_at_shutdown(rclpy_context):
    """The loop `spin_until_shutdown` runs, not EventsExecutor.spin() (which busy-waits at ~50 %
    of a core and never fires a timer in the Jazzy wheels)."""
    node = rclpy.create_node('ticker', context=rclpy_context)
    ticks = []
    node.create_timer(0.01, lambda: ticks.append(time.monotonic()))
    ex = events_executor(context=rclpy_context)
    ex.add_node(node)
    cpu = {}

    def run():
        c0 = time.thread_time()
        spin_until_shutdown(ex, rclpy_context, period=0.05)
        cpu['s'] = time.thread_time() - c0

    th = threading.Thread(target=run, daemon=True)
    t0 = time.monotonic()
    th.start()
    time.sleep(1.0)
    rclpy_context.try_shutdown()
    th.join(2.0)
    try:
        assert not th.is_alive(), 'spin_until_shutdown did not end at shutdown'
        assert len(ticks) >= 50, f'{len(ticks)} ticks of a 100 Hz timer in 1 s'
        # 100 callbacks cost a few ms; a busy wait would cost ~0.5 s of this thread's CPU
        assert cpu['s'] < 0.25 * (time.monotonic() - t0), cpu
    finally:
        node.destroy_node()


def test_softarm_executor_single_selects_the_classic_executor(rclpy_context, monkeypatch):
    monkeypatch.setenv('SOFTARM_EXECUTOR', 'single')
    assert isinstance(events_executor(context=rclpy_context), SingleThreadedExecutor)
    monkeypatch.setenv('SOFTARM_EXECUTOR', 'events')
    assert not isinstance(events_executor(context=rclpy_context), SingleThreadedExecutor)


def test_spin_until_shutdown_ends_when_stop_says_so(rclpy_context):
    node = rclpy.create_node('stopper', context=rclpy_context)
    ticks = []
    node.create_timer(0.01, lambda: ticks.append(1))
    ex = events_executor(context=rclpy_context)
    ex.add_node(node)
    try:
        spin_until_shutdown(ex, rclpy_context, stop=lambda: len(ticks) >= 5)
        assert len(ticks) == 5 and rclpy_context.ok()
    finally:
        node.destroy_node()
