"""One pipe insertion with the paper's base schedule, on the ROS-free pipe model.

The schedule of Sec. 6.1.1 / Fig. 21 (:class:`InsertionSchedule`): the linear stage at a constant
12 mm/s until 40 cm depth, the rotary stage at a constant 0.11 rev/s from a few seconds after the
start (about when the arm enters the pipe) until 2.43 revolutions; then the base holds. The
stages' own acceleration ramps are left out here (the Tic's at the default 0.1 m/s² last 0.1 s).

:func:`run_trial` steps a :class:`~softarm_sim.models.pipe.PipeArm` through it and returns a
:class:`TrialRecord`: time series (load cell force, depth, stage velocities, the tip's arc
coordinate along the pipe), whether and when the tip passed the exit, the peak force, and a
failure reason: a jam (the tip advanced less than ``jam_advance`` in ``jam_window`` s while the
base was pushing, or the force exceeded ``force_limit``) ends the trial at once with the depth
and the peak force in the reason, instead of pushing on.

:func:`paper_pipe` is the pipe of Sec. 6.1.1 as far as the paper gives it (three bends of
curvature 15.2 1/m, 5 cm inside diameter); the bend angles and planes are not in the paper (see
its docstring).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from softarm_sim.models.pipe import Pipe, PipeArm, PipeSegment

__all__ = ['InsertionSchedule', 'TrialRecord', 'run_trial', 'paper_pipe', 'PAPER_CURVATURE']

#: Curvature of each of the paper's three pipe bends, 1/m (Sec. 6.1.1).
PAPER_CURVATURE = 15.2


def paper_pipe(entry_gap: float = 0.04, arm_length: float = 0.5, bend_angle: float = math.pi / 2,
               inside_diameter: float = 0.05) -> Pipe:
    """The pipe of Sec. 6.1.1: three bends of κ = 15.2 1/m, 5 cm inside diameter.

    ASSUMPTION (the paper gives curvature and diameter only): each bend turns by ``bend_angle``
    (90°: the three arcs are then 31 cm, so the tip exits before the 40 cm depth at which the
    base stops, as in every trial of the paper), the first toward +x, the second out of that
    plane (toward +y), the third back down (+z): a spatial pipe that starts and ends along gravity.
    The mouth is ``entry_gap`` below the hanging arm's tip, so that the tip enters about
    ``entry_gap`` / 12 mm/s after the start (the paper starts the rotation then).
    """
    L = bend_angle / PAPER_CURVATURE
    return Pipe(inside_diameter, arm_length + entry_gap,
                (PipeSegment(PAPER_CURVATURE, L, 0.0), PipeSegment(PAPER_CURVATURE, L, math.pi / 2),
                 PipeSegment(PAPER_CURVATURE, L, math.pi)))


@dataclass(frozen=True)
class InsertionSchedule:
    """The base's motion (m/s, m, rev/s, rev, s).

    :ivar linear_velocity: 12 mm/s. :ivar depth: stop at 40 cm.
    :ivar rotary_velocity: 0.11 rev/s (0 = no rotation). :ivar revolutions: stop after 2.43.
    :ivar rotation_start: s after the linear start. :ivar hold: s held after both stopped.
    """

    linear_velocity: float = 0.012
    depth: float = 0.40
    rotary_velocity: float = 0.11
    revolutions: float = 2.43
    rotation_start: float = 3.3
    hold: float = 2.0

    def base(self, t: float) -> tuple[float, float, float, float]:
        """``(depth m, angle rad, linear velocity m/s, angular velocity rad/s)`` at time ``t``."""
        t_lin = self.depth / self.linear_velocity
        depth = self.linear_velocity * min(max(t, 0.0), t_lin)
        v = self.linear_velocity if 0.0 <= t < t_lin else 0.0
        if self.rotary_velocity > 0.0:
            t_rot = self.revolutions / self.rotary_velocity
            tr = min(max(t - self.rotation_start, 0.0), t_rot)
            w = 2 * math.pi * self.rotary_velocity if 0.0 < t - self.rotation_start < t_rot else 0.0
            angle = 2 * math.pi * self.rotary_velocity * tr
        else:
            angle, w = 0.0, 0.0
        return depth, angle, v, w

    @property
    def duration(self) -> float:
        """Until both stages stopped, plus ``hold``, s."""
        t = self.depth / self.linear_velocity
        if self.rotary_velocity > 0.0:
            t = max(t, self.rotation_start + self.revolutions / self.rotary_velocity)
        return t + self.hold


@dataclass
class TrialRecord:
    """One trial's outcome and time series (s, N, m, m/s, rev/s)."""

    t: np.ndarray
    force: np.ndarray
    depth: np.ndarray
    linear_velocity: np.ndarray
    rotary_velocity: np.ndarray
    tip_arc: np.ndarray
    exited: bool
    time_to_exit: float
    peak_force: float
    max_penetration: float
    reason: str
    wall: float
    sim_time: float
    extra: dict = field(default_factory=dict)

    @property
    def real_time_factor(self) -> float:
        return self.sim_time / self.wall if self.wall > 0 else math.inf


def run_trial(arm: PipeArm, schedule: InsertionSchedule = InsertionSchedule(), record_every: float = 0.02,
              force_window: float = 0.1, jam_window: float = 5.0, jam_advance: float = 0.005,
              force_limit: float = 100.0) -> TrialRecord:
    """Step ``arm`` through ``schedule``; see the module docstring.

    :param record_every: sample period of the returned series, s.
    :param force_window: the load cell's averaging window, s (the peak is of this mean: the
        model's step-to-step contact chatter is not what a load cell reads).
    """
    dt = arm.p.dt
    n = int(math.ceil(schedule.duration / dt))
    every = max(1, int(round(record_every / dt)))
    win = max(1, int(round(force_window / dt)))
    buf = np.zeros(win)
    rec = {k: [] for k in ('t', 'force', 'depth', 'lv', 'rv', 'tip')}
    exited_at = math.nan
    peak, pen = 0.0, 0.0
    reason = ''
    tip_hist: list[tuple[float, float]] = []
    t0 = time.perf_counter()
    t = 0.0
    for k in range(n):
        t = (k + 1) * dt
        depth, angle, v, w = schedule.base(t)
        arm.step(depth, angle)
        buf[k % win] = arm.axial_force
        f = float(buf.mean()) if k + 1 >= win else float(buf[:k + 1].mean())
        peak = max(peak, f)
        tr_tip = arm._tip_arc
        pen = max(pen, float(arm._pen.max()))
        if math.isnan(exited_at) and tr_tip > arm.pipe.length:
            exited_at = t
        if k % every == 0:
            rec['t'].append(t)
            rec['force'].append(f)
            rec['depth'].append(depth)
            rec['lv'].append(v)
            rec['rv'].append(w / (2 * math.pi))
            rec['tip'].append(tr_tip)
            tip_hist.append((t, tr_tip))
            while tip_hist and tip_hist[0][0] < t - jam_window:
                tip_hist.pop(0)
        if f > force_limit:
            reason = f'jammed: force {f:.1f} N above {force_limit:g} N at depth {depth:.3f} m'
            break
        if (math.isnan(exited_at) and v > 0.0 and 0.0 <= tr_tip and t > jam_window and tip_hist
                and tr_tip - tip_hist[0][1] < jam_advance):
            reason = (f'jammed: the tip advanced {1e3 * (tr_tip - tip_hist[0][1]):.1f} mm in {jam_window:g} s at '
                      f'depth {depth:.3f} m, tip {tr_tip:.3f} m into the pipe, peak force {peak:.2f} N')
            break
    wall = time.perf_counter() - t0
    exited = not math.isnan(exited_at)
    if not reason and not exited:
        reason = f'the tip did not pass the exit: {rec["tip"][-1]:.3f} of {arm.pipe.length:.3f} m at depth ' \
                 f'{rec["depth"][-1]:.3f} m, peak force {peak:.2f} N'
    return TrialRecord(np.array(rec['t']), np.array(rec['force']), np.array(rec['depth']), np.array(rec['lv']),
                       np.array(rec['rv']), np.array(rec['tip']), exited and not reason, exited_at, peak, pen,
                       reason or 'exited', wall, t)
