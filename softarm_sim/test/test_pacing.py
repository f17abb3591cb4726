"""Pacing of ``sim_hardware`` without ROS: steps due per tick, the real-time factor, the epoch."""
from __future__ import annotations

import pytest

from softarm_sim.pacing import Pacer, StampEpoch, resolve_real_time_factor

DT = 1e-3
FRAME = 8          # physics steps per mocap frame


def test_unpaced_runs_one_frame_per_tick_and_the_timer_fires_every_turn():
    p = Pacer(0.0, DT, FRAME)
    assert p.timer_period == 0.0
    assert p.steps_due(123.0, 5.0) == (FRAME, False)


def test_paced_steps_follow_the_wall_clock_times_the_factor():
    p = Pacer(2.0, DT, FRAME)
    assert p.timer_period == pytest.approx(FRAME * DT / 2.0)
    assert p.steps_due(10.0, 0.0) == (0, False)        # anchors: nothing due yet
    n, warn = p.steps_due(10.004, 0.0)                 # 4 ms wall = 8 ms sim
    assert n in (7, 8) and not warn                    # int() of a float quotient
    assert p.steps_due(10.004, n * DT)[0] == 0         # caught up


def test_work_per_tick_is_bounded_and_lag_is_reported_once():
    p = Pacer(1.0, DT, FRAME)
    p.steps_due(0.0, 0.0)
    n, warn = p.steps_due(1.0, 0.0)                    # a second behind
    assert n == 10 * FRAME and warn
    n, warn = p.steps_due(1.0, n * DT)
    assert n == 10 * FRAME and not warn                # reported once only


def test_a_lag_beyond_two_seconds_moves_the_anchor_instead_of_catching_up():
    p = Pacer(1.0, DT, FRAME)
    p.steps_due(0.0, 0.0)
    p.steps_due(5.0, 0.0)                              # 5 s behind: re-anchored at (5.0, 0.0)
    assert p.steps_due(5.0, 0.0) == (0, False)


def test_restart_anchors_anew():
    p = Pacer(1.0, DT, FRAME)
    p.steps_due(0.0, 0.0)
    p.restart()
    assert p.steps_due(100.0, 0.0) == (0, False)       # a pause is not lag


def test_no_lag_warning_when_asked_not_to():
    p = Pacer(1.0, DT, FRAME, warn_lag=False)
    p.steps_due(0.0, 0.0)
    assert not p.steps_due(1.0, 0.0)[1]


@pytest.mark.parametrize('requested, scene, wall, expected', [
    (-1.0, 3.0, False, (3.0, False)),     # < 0: the scene's
    (0.0, 3.0, False, (0.0, False)),
    (20.0, 3.0, False, (20.0, False)),
    (-1.0, 3.0, True, (1.0, False)),      # wall clock: real time, the scene's value is not asked for
    (1.0, 3.0, True, (1.0, False)),
    (5.0, 3.0, True, (1.0, True)),        # asked for, overridden
])
def test_real_time_factor(requested, scene, wall, expected):
    assert resolve_real_time_factor(requested, scene, wall) == expected


def test_epoch_on_the_wall_clock_and_off_it():
    now = [1000.0]
    wall = StampEpoch(True, lambda: now[0])
    wall.anchor(2.0)
    assert wall.offset == 998.0
    now[0] = 1001.5
    assert wall.lag(3.0) == pytest.approx(0.5)
    sim = StampEpoch(False, lambda: pytest.fail('the system clock is not read off the wall clock'))
    sim.anchor(2.0)
    assert sim.offset == 0.0 and sim.lag(2.0) is None
