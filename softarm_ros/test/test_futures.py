"""softarm_ros.futures: deadlines on the node clock, the numbered latest-value stream, and the
await that ends on the first of a future, an interrupt or a deadline (a coroutine on a real
executor, spun by the test)."""
from __future__ import annotations

import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.task import Future

from softarm_ros.futures import Deadlines, Interrupted, Latest, first, settle, wait_for


def _spin_until(ex, done, timeout=10.0):
    t_end = time.monotonic() + timeout
    while not done():
        assert time.monotonic() < t_end, 'condition not met'
        ex.spin_once(timeout_sec=0.01)


@pytest.fixture
def graph(rclpy_context):
    node = rclpy.create_node('futures', context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    yield node, ex, Deadlines(node, 0.01)
    ex.shutdown()
    node.destroy_node()


def _run(ex, coro_fn):
    """Run a coroutine as an executor task (an exception in it propagates from the spin); the task."""
    task = ex.create_task(coro_fn)
    _spin_until(ex, task.done)
    return task


def test_a_deadline_is_done_once_its_node_time_has_come(graph):
    node, ex, deadlines = graph
    t0 = deadlines.now()
    fut = deadlines.after(0.1)
    assert deadlines.pending() == 1
    _spin_until(ex, fut.done)
    assert fut.result() == 'timeout' and deadlines.now() - t0 >= 0.1
    _spin_until(ex, lambda: deadlines.pending() == 0)


def test_latest_wakes_waiters_for_values_after_their_count():
    s = Latest()
    assert s.value is None and s.seq == 0
    early = s.after()
    s.push('a')
    assert early.result() == 'a' and s.seq == 1
    assert s.after(0).result() == 'a'                 # already here: done at once, the latest
    nxt = s.after()
    assert not nxt.done()
    s.push('b')
    assert nxt.result() == 'b' and s.value == 'b'


def test_first_is_done_with_the_first_of_several():
    a, b = Future(), Future()
    f = first(a, b)
    assert not f.done()
    b.set_result(1)
    assert f.done()


def test_wait_for_returns_the_result(graph):
    _node, ex, deadlines = graph
    fut = Future()

    async def go():
        return await wait_for(fut, deadlines, 5.0, 'x', {'cancel': Future()})

    fut.set_result(42)
    assert _run(ex, go).result() == 42


def test_wait_for_times_out_with_what_it_waited_for(graph):
    _node, ex, deadlines = graph

    async def go():
        try:
            await wait_for(Future(), deadlines, 0.05, 'valid arm/state')
        except TimeoutError as exc:
            return str(exc)

    assert _run(ex, go).result() == 'no valid arm/state within 0.05 s'


def test_wait_for_ends_on_the_first_interrupt_with_its_value(graph):
    _node, ex, deadlines = graph
    cancel, stop = Future(), Future()

    async def go():
        try:
            await wait_for(Future(), deadlines, 5.0, 'x', {'cancel': cancel, 'stopped': stop})
        except Interrupted as exc:
            return exc

    stop.set_result('cylinders stopped')
    exc = _run(ex, go).result()
    assert isinstance(exc, Interrupted) and exc.name == 'stopped' and exc.value == 'cylinders stopped'


def test_settle_waits_for_the_future_or_the_timeout_without_raising(graph):
    _node, ex, deadlines = graph

    async def never():
        return await settle(Future(), deadlines, 0.05)

    assert _run(ex, never).result() is False
    done = Future()
    done.set_result(None)

    async def at_once():
        return await settle(done, deadlines, 5.0)

    assert _run(ex, at_once).result() is True
