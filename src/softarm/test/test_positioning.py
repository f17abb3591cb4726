"""Algorithm 5's policy without ROS (:mod:`softarm.positioning`).

The stage angle choice (:func:`~softarm.positioning.stage_angle_within`), invariants over any
goal sequence: the chosen angle is the goal's modulo 2π, inside the stage's range, the nearest
such to the current angle; so a sequence of goals never winds the stage. The sagittal target
(round trip with :func:`softarm.kinematics.planar_to_base` and the estimator's projection) and
the approach monitor's outcomes.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from softarm.estimation import to_sagittal
from softarm.kinematics import planar_to_base
from softarm.positioning import (ApproachMonitor, StageLimitError, sagittal_target,
                                 stage_angle_within, stage_range)

TWO_PI = 2.0 * math.pi
angles = st.floats(-50.0, 50.0, allow_nan=False)


def _equivalent(a: float, b: float) -> bool:
    return abs(math.remainder(a - b, TWO_PI)) <= 1e-9


def _inside(a: float, lo: float, hi: float, lo_open: bool) -> bool:
    return (a > lo if lo_open else a >= lo) and a <= hi


def test_twelve_goals_120_degrees_apart_do_not_wind_the_stage():
    """Each goal's plane 120° beyond the last: choosing the nearest equivalent alone winds the
    stage to 1440°; the range keeps it inside."""
    current = 0.0
    for i in range(1, 13):
        goal = math.radians(120.0 * i)
        current = stage_angle_within(goal, current)
        assert -math.pi < current <= math.pi and _equivalent(current, goal)
    assert current == pytest.approx(0.0, abs=1e-9)


@given(st.lists(angles, min_size=1, max_size=30), angles,
       st.one_of(st.just((0.0, 0.0)),
                 st.tuples(st.floats(-10.0, 10.0), st.floats(TWO_PI, 20.0)).map(lambda t: (t[0], t[0] + t[1]))))
def test_no_goal_sequence_winds_the_stage(goals, start, limits):
    lo, hi, lo_open = stage_range(*limits)
    current = start
    for goal in goals:
        chosen = stage_angle_within(goal, current, *limits)
        assert _equivalent(chosen, goal)
        assert _inside(chosen, lo, hi, lo_open), (chosen, lo, hi)
        # nearest the current angle among the equivalents inside
        for k in (-1, 1):
            other = chosen + k * TWO_PI
            if _inside(other, lo, hi, lo_open):
                assert abs(chosen - current) <= abs(other - current) + 1e-9
        current = chosen


@given(angles, angles, st.floats(-10.0, 10.0), st.floats(0.0, TWO_PI - 1e-6))
def test_a_narrow_range_takes_the_angle_inside_or_refuses(goal, current, lo, width):
    hi = lo + width
    assume((lo, hi) != (0.0, 0.0))          # both 0: (-pi, pi]
    inside = [goal + k * TWO_PI for k in range(-20, 21) if lo <= goal + k * TWO_PI <= hi]
    if inside:
        chosen = stage_angle_within(goal, current, lo, hi)
        assert lo <= chosen <= hi and _equivalent(chosen, goal)
    elif not any(abs(math.remainder(b - goal, TWO_PI)) <= 1e-9 for b in (lo, hi)):
        with pytest.raises(StageLimitError, match='no stage angle equivalent'):
            stage_angle_within(goal, current, lo, hi)


def test_the_bounds_and_bad_input():
    assert stage_angle_within(-math.pi, 0.0) == math.pi           # (-pi, pi]: open at -pi
    assert stage_angle_within(math.pi, 0.0) == math.pi
    assert stage_angle_within(0.5, 100.0) == pytest.approx(0.5)   # a wound stage unwinds
    assert stage_angle_within(0.0, 0.0, 0.0, TWO_PI) == 0.0
    assert stage_angle_within(TWO_PI, 5.0, 0.0, TWO_PI) == pytest.approx(TWO_PI)
    with pytest.raises(StageLimitError, match='no stage angle'):
        stage_angle_within(math.pi, 0.0, -1.0, 1.0)
    for bad in ((1.0, -1.0), (math.nan, 1.0), (-math.inf, 0.0)):
        with pytest.raises(StageLimitError, match='invalid stage range'):
            stage_angle_within(0.0, 0.0, *bad)
    with pytest.raises(StageLimitError, match='finite'):
        stage_angle_within(math.nan, 0.0)


# ------------------------------------------------------------------------------------------
# the sagittal target and the approach monitor
# ------------------------------------------------------------------------------------------
@settings(max_examples=80)
@given(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4), st.floats(0.0, 0.5), st.floats(-7.0, 7.0))
def test_sagittal_target_round_trips_and_keeps_the_quadrant(x, y, z, gamma_now):
    g, px, py = sagittal_target([x, y, z], gamma_now)
    assert px >= 0.0
    assert abs(g - gamma_now) <= math.pi + 1e-12          # never more than half a turn
    assert np.allclose(planar_to_base([px, py], g), [x, y, z], atol=1e-12)
    # agrees with the estimator's projection into the sagittal plane
    assert np.allclose(to_sagittal(np.array([[x, y, z]]), g)[0], [px, py], atol=1e-12)


def test_sagittal_target_full_quadrant():
    # -x, -y: the printed arctan(y/x) would give +45 deg and a point at +x
    g, px, _ = sagittal_target([-0.1, -0.1, 0.4])
    assert g == pytest.approx(-0.75 * math.pi) and px == pytest.approx(math.hypot(0.1, 0.1))
    g, _, _ = sagittal_target([-0.1, 0.0, 0.4], gamma_now=3.0)
    assert g == pytest.approx(math.pi)
    g, px, py = sagittal_target([0.0, 0.0, 0.45], gamma_now=1.2)
    assert (g, px, py) == (1.2, 0.0, -0.45)


def test_approach_monitor():
    m = ApproachMonitor(tolerance=0.002, max_iterations=5, min_progress=0.0005, stall_iterations=2)
    assert m.update(0.05)[0] is None
    assert m.update(0.01)[0] is None
    assert m.update(0.0098)[0] is None           # one iteration without progress is allowed
    out, why = m.update(0.0097)
    assert out == 'stalled' and 'contact' in why
    m = ApproachMonitor(tolerance=0.002, max_iterations=9, min_progress=0.0005, stall_iterations=2)
    for d in (0.05, 0.04, 0.045):
        assert m.update(d)[0] is None
    out, why = m.update(0.05)
    assert out == 'stalled' and 'moving away' in why
    m = ApproachMonitor(tolerance=0.002, max_iterations=2)
    assert m.update(0.05)[0] is None and m.update(0.02)[0] is None
    assert m.update(0.01)[0] == 'iterations'
    assert ApproachMonitor(0.002, 3).update(0.0015)[0] == 'reached'
