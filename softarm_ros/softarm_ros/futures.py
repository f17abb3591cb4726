"""Waiting without blocking: deadlines on the node clock, a numbered latest-value stream, and
an await that ends on the first of a future, a deadline or an interrupt.

A coroutine served by an executor (an action's execute callback) must never sleep or spin; it
awaits ``rclpy.task.Future`` objects that other callbacks complete. These are the futures such a
coroutine needs:

* :class:`Deadlines` — futures done at a time of the node's clock (s), serviced by one timer of
  the node (period ``period`` s: the resolution of every deadline).
* :class:`Latest` — the latest value of a stream (e.g. the latest valid ``arm/state``), counted,
  with futures for "the first value after number ``n``".
* :func:`first` — a future done when the first of several is.
* :func:`wait_for` — await a future for at most ``timeout`` s, ending early with
  :class:`Interrupted` when one of a task's interrupt futures (cancel, preempt, stop) is done.
* :func:`settle` — await a future or a timeout, whichever is first, never raising.

Thread-safe: the futures may be completed from any executor thread.
"""
from __future__ import annotations

import threading
from typing import Any, Generic, Mapping, TypeVar

from rclpy.task import Future

__all__ = ['Deadlines', 'Latest', 'Interrupted', 'first', 'wait_for', 'settle']

T = TypeVar('T')


class Deadlines:
    """Futures done (result ``'timeout'``) once the node's clock reaches their time.

    :param node: the rclpy node whose clock and timer are used.
    :param period: timer period, s (every deadline is late by at most about this).
    :param callback_group: of the timer (a reentrant group lets it fire during a long callback).
    """

    def __init__(self, node, period: float = 0.02, callback_group=None) -> None:
        self._node = node
        self._lock = threading.Lock()
        self._due: list[tuple[float, Future]] = []
        self._timer = node.create_timer(period, self._tick, callback_group=callback_group)

    def now(self) -> float:
        """The node clock, s."""
        return self._node.get_clock().now().nanoseconds * 1e-9

    def after(self, seconds: float) -> Future:
        """A future done ``seconds`` s of node time from now (at the next tick for ≤ 0)."""
        fut = Future()
        with self._lock:
            self._due.append((self.now() + float(seconds), fut))
        return fut

    def pending(self) -> int:
        """Deadlines not yet due and not completed otherwise, count."""
        with self._lock:
            return sum(1 for _, f in self._due if not f.done())

    def _tick(self) -> None:
        now = self.now()
        with self._lock:
            due = [f for t, f in self._due if t <= now]
            self._due = [(t, f) for t, f in self._due if t > now and not f.done()]
        for f in due:
            if not f.done():
                f.set_result('timeout')


class Latest(Generic[T]):
    """The latest value of a stream and its count; futures for the next values."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._value: T | None = None
        self._seq = 0
        self._waiters: list[tuple[int, Future]] = []

    @property
    def value(self) -> T | None:
        """The latest value (None before the first)."""
        return self._value

    @property
    def seq(self) -> int:
        """Values pushed so far, count."""
        return self._seq

    def push(self, value: T) -> None:
        """Record ``value`` and complete every future waiting for a value after an earlier count."""
        with self._lock:
            self._value = value
            self._seq += 1
            wake = [f for seq, f in self._waiters if self._seq > seq]
            self._waiters = [(seq, f) for seq, f in self._waiters if self._seq <= seq]
        for f in wake:
            if not f.done():
                f.set_result(value)

    def after(self, seq: int | None = None) -> Future:
        """A future done with the first value after number ``seq`` (None: after the latest);
        done at once when that value is already here (then with the latest)."""
        fut = Future()
        with self._lock:
            seq = self._seq if seq is None else seq
            if self._seq > seq and self._value is not None:
                fut.set_result(self._value)
            else:
                self._waiters.append((seq, fut))
        return fut


class Interrupted(Exception):
    """A :func:`wait_for` ended by one of its interrupts.

    :ivar name: the interrupt's key. :ivar value: the interrupt future's result.
    """

    def __init__(self, name: str, value: Any) -> None:
        super().__init__(f'{name}: {value}')
        self.name = name
        self.value = value


def first(*futs: Future) -> Future:
    """A future done (result True) when the first of ``futs`` is."""
    any_ = Future()
    for f in futs:
        f.add_done_callback(lambda _f: any_.done() or any_.set_result(True))
    return any_


async def wait_for(fut: Future, deadlines: Deadlines, timeout: float, what: str,
                   interrupts: Mapping[str, Future] | None = None):
    """Await ``fut`` for at most ``timeout`` s of node time.

    :param what: what is awaited, for the timeout's message.
    :param interrupts: futures that end the wait early: a task's cancel request, its
        preemption, a latched stop (whichever of ``fut`` and these is done first decides).
    :return: ``fut.result()``.
    :raises Interrupted: with the first done interrupt's key and result.
    :raises TimeoutError: ``no {what} within {timeout} s``.
    """
    interrupts = dict(interrupts or {})
    wake = Future()                    # result: the key of the first future done
    for name, f in (('', fut), *interrupts.items()):
        f.add_done_callback(lambda _f, n=name: wake.done() or wake.set_result(n))
    deadline = deadlines.after(timeout)
    deadline.add_done_callback(lambda _f: wake.done() or wake.set_result(None))
    name = await wake
    if name is None:
        raise TimeoutError(f'no {what} within {timeout:g} s')
    if name:
        raise Interrupted(name, interrupts[name].result())
    return fut.result()


async def settle(fut: Future, deadlines: Deadlines, timeout: float) -> bool:
    """Await ``fut`` or ``timeout`` s of node time, whichever is first; whether ``fut`` is done."""
    await first(fut, deadlines.after(timeout))
    return fut.done()
