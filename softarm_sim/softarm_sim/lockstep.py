"""Lockstep bookkeeping of ``sim_hardware``, without ROS: which frames were answered, whether to wait.

On a loaded machine a paced or unpaced simulator outruns the nodes that close the loop: the
controller then acts on old measurements, sim time runs on while it waits, and stale-data aborts
follow. In lockstep the simulator, after publishing a mocap frame, does not step on until the
control loop has answered that frame. A frame is answered when the link tracked here publishes a
message stamped with the frame's capture stamp (ns): the configuration controller's
``arm/reference`` while a loop runs, else the state estimator's ``arm/state``
(:class:`LockstepChain`). Wall times are seconds on any monotonic clock.

Use::

    ls = LockstepChain(timeout=0.25)
    ls.published(stamp_ns, wall)              # a frame went out
    ls.answer(ls.loop, stamp_ns, wall)        # an arm/reference arrived: True = step on
    if ls.waiting() and not ls.expired(wall): # the adapter pauses its stepping timer
        ...
"""
from __future__ import annotations

import math

__all__ = ['Lockstep', 'LockstepChain']


class Lockstep:
    """One answering link: the recent frames, which were answered, whether to wait.

    Engaged once two answers came within ``timeout`` (wall s) of each other (the link is
    running, even if it was answering frames far behind the newest); then the
    newest frame must be answered before the simulator steps on, or ``timeout`` pass, which
    lets go again.

    :param timeout: wall s to wait for an answer before running on.
    :param history: how many recent frames' stamps are remembered.
    """

    def __init__(self, timeout: float, history: int = 4096) -> None:
        self.timeout = timeout
        self._frames: dict[int, bool] = {}     # capture stamp (ns) -> answered, oldest first
        self._history = history
        self._latest: int | None = None
        self._sent_at = 0.0
        self._last_answer = -math.inf
        self.engaged = False
        self.answered = 0                       # frames answered
        self.timeouts = 0                       # waits given up

    def published(self, stamp_ns: int, wall: float) -> None:
        """A frame with capture stamp ``stamp_ns`` went out at wall time ``wall``."""
        self._frames[stamp_ns] = False
        if len(self._frames) > self._history:
            del self._frames[next(iter(self._frames))]
        self._latest, self._sent_at = stamp_ns, wall

    def answer(self, stamp_ns: int, wall: float) -> bool:
        """An answer stamped ``stamp_ns`` arrived at ``wall``; True if it answers the newest frame."""
        if self._frames.get(stamp_ns, True):    # not a recent frame's stamp, or answered already
            return False
        self._frames[stamp_ns] = True
        self.answered += 1
        if wall - self._last_answer <= self.timeout:
            self.engaged = True
        self._last_answer = wall
        return stamp_ns == self._latest

    def waiting(self) -> bool:
        """Whether the simulator must wait for the newest frame's answer."""
        return self.engaged and self._latest is not None and not self._frames[self._latest]

    def expired(self, wall: float) -> bool:
        """Give up waiting if the answer is ``timeout`` late; True if it was."""
        if self.waiting() and wall - self._sent_at >= self.timeout:
            self.engaged = False
            self.timeouts += 1
            return True
        return False


class LockstepChain:
    """Lockstep on the last link of the chain that answers: the control loop (``arm/reference``)
    while one runs, else the state estimator (``arm/state``), so that between goals an unpaced
    simulator does not outrun the estimator either (the next goal would find only stale states)."""

    def __init__(self, timeout: float) -> None:
        self.loop = Lockstep(timeout)
        self.estimator = Lockstep(timeout)

    def _active(self) -> Lockstep:
        return self.loop if self.loop.engaged else self.estimator

    @property
    def engaged(self) -> str:
        """``'loop'``, ``'estimator'`` or ``'none'``: the link the simulator waits for."""
        return 'loop' if self.loop.engaged else 'estimator' if self.estimator.engaged else 'none'

    def published(self, stamp_ns: int, wall: float) -> None:
        self.loop.published(stamp_ns, wall)
        self.estimator.published(stamp_ns, wall)

    def answer(self, link: Lockstep, stamp_ns: int, wall: float) -> bool:
        """``link`` answered ``stamp_ns``; True if that releases the newest frame."""
        return link.answer(stamp_ns, wall) and link is self._active()

    def waiting(self) -> bool:
        return self._active().waiting()

    def expired(self, wall: float) -> bool:
        return self._active().expired(wall)

    @property
    def timeouts(self) -> int:
        """Waits given up, both links."""
        return self.loop.timeouts + self.estimator.timeouts
