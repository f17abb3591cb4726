"""Pacing of ``sim_hardware``, without ROS: how many physics steps are due, and the stamps' epoch.

``real_time_factor`` is sim seconds per wall second: ``1.0`` = real time, ``20.0`` = twenty
times faster, paced; ``0.0`` = as fast as possible (one mocap frame of physics per executor turn,
so that subscriptions are still served between frames). When the physics cannot keep up, sim
time simply runs slower than asked (never skips steps): each tick does a bounded amount of work
and the wall anchor moves on when the lag grows beyond 2 s of asked-for sim time.

Wall times are seconds on a monotonic clock; sim times are seconds (``Simulator.time``).
"""
from __future__ import annotations

from typing import Callable

__all__ = ['Pacer', 'StampEpoch', 'resolve_real_time_factor']


def resolve_real_time_factor(requested: float, scene_rtf: float, wall_clock: bool) -> tuple[float, bool]:
    """The real-time factor to run at and whether ``requested`` is ignored.

    :param requested: the node parameter; < 0 = the scene's.
    :param scene_rtf: the scene's ``time.real_time_factor``.
    :param wall_clock: the actuators move on the wall clock (real time only).
    :return: (sim s per wall s, True if a requested factor other than 1 is overridden).
    """
    rtf = scene_rtf if requested < 0 else requested
    if wall_clock:
        return 1.0, requested >= 0 and requested != 1.0
    return rtf, False


class Pacer:
    """Steps due at each tick of the stepping timer.

    :param rtf: sim s per wall s (0 = as fast as possible).
    :param dt: physics step, s.
    :param frame_steps: physics steps per mocap frame.
    :param warn_lag: report (once) that sim time lags the asked-for factor.
    """

    def __init__(self, rtf: float, dt: float, frame_steps: int, warn_lag: bool = True) -> None:
        self.rtf = rtf
        self.dt = dt
        self.frame_steps = frame_steps
        self.warn_lag = warn_lag
        self.lag_reported = False
        self._wall0: float | None = None
        self._sim0 = 0.0

    @property
    def timer_period(self) -> float:
        """Wall s between ticks: one mocap frame of sim time (0 = every executor turn)."""
        return 0.0 if self.rtf == 0.0 else self.frame_steps * self.dt / self.rtf

    def restart(self) -> None:
        """Anchor the wall clock anew at the next tick (after a pause)."""
        self._wall0 = None

    def steps_due(self, wall: float, sim_time: float) -> tuple[int, bool]:
        """Physics steps to take now, at most ten frames' worth (stay responsive).

        :param wall: now, s. :param sim_time: the simulator's time, s.
        :return: (steps, True the first time sim time lags by more than half a wall second).
        """
        if self.rtf == 0.0:
            return self.frame_steps, False
        if self._wall0 is None:
            self._wall0, self._sim0 = wall, sim_time
        target = self._sim0 + (wall - self._wall0) * self.rtf
        n = int((target - sim_time) / self.dt)
        n = min(n, 10 * self.frame_steps)
        if n <= 0:
            return 0, False
        warn = False
        if target - sim_time > 0.5 * self.rtf and not self.lag_reported and self.warn_lag:
            self.lag_reported = warn = True
        if target - sim_time > 2.0 * self.rtf:   # do not try to catch up forever
            self._wall0, self._sim0 = wall, sim_time
        return n, warn


class StampEpoch:
    """What is added to sim time in every stamp, s: 0, or on the wall clock the system time at
    sim time 0 (so the messages share the time base of nodes on ``use_sim_time: false``).

    :param wall_clock: stamps on the system clock.
    :param now: the system time, s (called only when ``wall_clock``).
    """

    def __init__(self, wall_clock: bool, now: Callable[[], float]) -> None:
        self.wall_clock = wall_clock
        self._now = now
        self.offset = 0.0

    def anchor(self, sim_time: float) -> None:
        """On the wall clock: sim time ``sim_time`` is now."""
        if self.wall_clock:
            self.offset = self._now() - sim_time

    def lag(self, sim_time: float) -> float | None:
        """How far the stamps fall behind the system clock, s (None off the wall clock)."""
        return self._now() - (self.offset + sim_time) if self.wall_clock else None
