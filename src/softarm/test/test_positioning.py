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


# --------------------------------------------------------------------------- the approach policy

from softarm.arm import ArmSpec                                          # noqa: E402
from softarm.ik import inverse_kin, planar_bounds_from_spec, planar_tip_derivatives   # noqa: E402
from softarm.positioning import (GoalError, ReplanGate, goal_point, plan_iteration,   # noqa: E402
                                 plan_shape, shape_failure_is_fatal, steady_state_correction,
                                 tip_position)

SPEC = ArmSpec.default()
L = np.asarray(SPEC.total_lengths, dtype=float)
BOUNDS = planar_bounds_from_spec(SPEC)


def test_goal_point_adds_the_offset_or_the_default_and_refuses_non_finite():
    assert goal_point([0.1, 0, 0.4], [0, 0, 0.01], [0, 0, 0.5]).tolist() == pytest.approx([0.1, 0, 0.41])
    assert goal_point([0.1, 0, 0.4], [0, 0, 0], [0, 0, 0.02]).tolist() == pytest.approx([0.1, 0, 0.42])
    with pytest.raises(GoalError, match='must be finite'):
        goal_point([math.nan, 0, 0.4], [0, 0, 0], [0, 0, 0])
    with pytest.raises(GoalError, match='must be finite'):
        goal_point([0.1, 0, 0.4], [math.inf, 0, 0], [0, 0, 0])


def test_plans_are_the_minimal_strain_branch_whatever_the_warm_start():
    """A warm start from an S-shaped configuration (met mid-move) lands the local IK on the
    strained branch; the plan is still the minimal-strain one."""
    goal = np.array([0.0376, -0.4920])
    s_shape = np.array([-1.02, 3.684, -3.014, 3.907])
    warm = inverse_kin(*goal, s_shape[0], L, kappa_bounds=BOUNDS, kappa_init=s_shape)
    cold = inverse_kin(*goal, s_shape[0], L, kappa_bounds=BOUNDS)
    assert warm.success and cold.success and warm.objective > 2 * cold.objective   # two branches
    plan = plan_shape(goal, s_shape, L, BOUNDS)
    assert plan.success and plan.objective == pytest.approx(cold.objective)
    straight = np.array([s_shape[0], 0.0, 0.0, 0.0])
    plan = plan_shape(goal, straight, L, BOUNDS, kappa_init=s_shape)
    assert plan.objective == pytest.approx(cold.objective)


def test_plan_iteration_drops_a_correction_out_of_reach_and_refuses_far_goals():
    base = np.array([0.3, 0.0, 0.0, 0.0])
    goal, _ = tip_position([0.3, 4.0, -3.0, 8.0], L, 0.0)
    it = plan_iteration(goal, [0.001, 0.0], base, L, BOUNDS, 0.03)
    assert it.plan.success and it.unreachable is None and not it.nearest
    assert it.aim == pytest.approx(goal + [0.001, 0.0]) and it.correction.tolist() == [0.001, 0.0]
    tip, _, _, _ = planar_tip_derivatives(it.plan.kappa, L, hessian=False)
    assert np.linalg.norm(tip - it.aim) < 1e-5 and it.plan.kappa[0] == pytest.approx(0.3)
    # straight down at full length: any correction is out of reach, the goal itself is not
    down = np.array([0.0, -float(np.sum(L))])
    it = plan_iteration(down, [0.0, -0.01], np.zeros(4), L, BOUNDS, 0.03)
    assert it.correction.tolist() == [0.0, 0.0] and it.aim.tolist() == down.tolist()
    it = plan_iteration([0.0, 0.2], [0.0, 0.0], base, L, BOUNDS, 0.03)     # above the base
    assert it.unreachable and 'unreachable with the measured base curvature 0.300 1/m' in it.unreachable


def test_steady_state_correction_is_the_active_segments_miss_capped():
    lengths = L
    sent = np.array([0.0, 2.0, -1.0, 3.0])
    meas = np.array([0.5, 2.1, -1.2, 2.9])          # another base, the active segments biased
    tip_meas, _, _, _ = planar_tip_derivatives(meas, lengths, hessian=False)
    c = steady_state_correction(meas, sent, lengths, tip_meas, 1.0)
    want, _, _, _ = planar_tip_derivatives([0.5, 2.0, -1.0, 3.0], lengths, hessian=False)
    assert c == pytest.approx(want - tip_meas)
    cap = 0.5 * float(np.linalg.norm(c))
    capped = steady_state_correction(meas, sent, lengths, tip_meas, cap)
    assert np.linalg.norm(capped) == pytest.approx(cap) and capped == pytest.approx(0.5 * c)
    tip_sent, _, _, _ = planar_tip_derivatives(sent, lengths, hessian=False)
    assert steady_state_correction(sent, sent, lengths, tip_sent, 0.03) == pytest.approx([0.0, 0.0], abs=1e-12)


def test_replan_gate_thresholds():
    gate = ReplanGate(base_change=0.1, min_interval=0.2, quiet_window=0.0)
    gate.planned(0.0, 0.3)
    assert not gate.due(0.5, 0.35)            # the base barely moved
    assert not gate.due(0.1, 0.6)             # too soon after the plan
    assert gate.due(0.5, 0.6)
    assert not ReplanGate(0.0, 0.0, 0.0).enabled and gate.enabled


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=5, max_size=60), st.floats(0.05, 0.5), st.floats(0.2, 2.0))
def test_replan_gate_replans_only_at_rest_for_a_moved_base(bases, change, window):
    """Whatever the measured bases (one each 0.05 s): a re-plan is due only when the base moved
    more than the threshold from the plan's, a window has passed since it, and the base stayed
    within the threshold over the whole last window."""
    gate = ReplanGate(change, 0.0, window)
    gate.planned(0.0, 0.0)
    seen = []
    for i, b in enumerate(bases, start=1):
        now = 0.05 * i
        seen.append((now, b))
        if gate.due(now, b):
            last = [v for t, v in seen if t >= now - window]
            assert abs(b - gate.base) > change and now - gate.last_plan >= window
            assert max(last) - min(last) <= change
            gate.planned(now, b)


def test_replan_gate_waits_for_a_swinging_base_to_rest():
    gate = ReplanGate(0.1, 0.2, 1.0)
    gate.planned(0.0, 0.3)
    t = np.arange(0.02, 3.0, 0.02)
    swing = np.where(t < 1.0, -0.1 + 0.5 * np.sin(2 * np.pi * t / 0.4), -0.1)
    due = [float(tt) for tt, b in zip(t, swing) if gate.due(float(tt), float(b))]
    assert due and due[0] >= 2.0 - 1e-9            # a whole quiet window after the swing ended


def test_which_shape_failures_end_the_goal():
    assert shape_failure_is_fatal(True, 'invalid goal: curvature must be finite')
    assert shape_failure_is_fatal(True, 'no valid arm/state for 2 s')
    assert shape_failure_is_fatal(True, 'cylinders stopped (latched): goal aborted')
    assert not shape_failure_is_fatal(True, 'not within tolerance for 1 s by 15 s after t_f')
    assert not shape_failure_is_fatal(False, 'invalid goal')


# --------------------------------------------------------------------------- the arm's limits

from softarm.positioning import ArmLimits, plan_within_limits                   # noqa: E402

G = 9.80665


def test_the_tip_limit_needs_more_fill_than_the_guard_holds_even_without_gravity():
    """``ArmSpec``'s tip limit is beyond the rupture guard's fill: a plan there cannot settle
    (the sweep of bench/bench_limits.py: the tip stops at 21.1 of 22.7 1/m), so the planner
    pulls the tip's bound in, and refuses a point that needs more."""
    limits = ArmLimits(SPEC, 0.0)
    k = np.array([0.0, 0.0, 0.0, BOUNDS[1][3]])
    assert limits.fill_ratios(k, L)[3] > 1.0
    assert limits.fill_ratios(0.8 * k, L)[3] < limits.max_fill_ratio
    # segments 2 and 3 held by their bounds: the point needs the tip near its limit
    lo, hi = (b.copy() for b in BOUNDS)
    lo[1:3], hi[1:3] = (-0.5, -8.5), (0.5, -7.5)
    goal, _ = tip_position([0.0, 0.3, -8.2, 0.97 * BOUNDS[1][3]], L, 0.0)
    box = plan_shape(goal, np.zeros(4), L, (lo, hi))
    assert box.success and limits.fill_ratios(box.kappa, L)[3] > limits.max_fill_ratio   # the defect
    lp = plan_within_limits(goal, np.zeros(4), L, (lo, hi), limits)
    assert not lp.ok and 'segment 4 to' in lp.reason                   # refused, with the reason
    goal, _ = tip_position([0.0, 0.3, -8.2, 0.7 * BOUNDS[1][3]], L, 0.0)
    lp = plan_within_limits(goal, np.zeros(4), L, (lo, hi), limits)
    assert lp.ok and np.all(lp.fill_ratios <= limits.max_fill_ratio)
    tip, _ = tip_position(lp.plan.kappa, L, 0.0)
    assert np.linalg.norm(tip - goal) < 1e-5


def test_without_gravity_the_base_stays_as_measured():
    lp = plan_within_limits(tip_position([0.3, 4.0, -3.0, 8.0], L, 0.0)[0], np.array([0.3, 0, 0, 0]), L,
                            BOUNDS, ArmLimits(SPEC, 0.0))
    assert lp.ok and lp.base == pytest.approx(0.3) and lp.plan.kappa[0] == pytest.approx(0.3)


def test_under_gravity_the_plan_is_for_the_sagged_base():
    """The base the plan assumes is the statics' equilibrium under the planned shape."""
    limits = ArmLimits(SPEC, G)
    goal, _ = tip_position([-0.4, -0.5, 6.0, 3.5], L, 0.0)
    lp = plan_within_limits(goal, np.zeros(4), L, BOUNDS, limits)
    assert lp.ok, lp.reason
    assert lp.base == pytest.approx(limits.sagged_base(lp.plan.kappa, L), abs=0.02)
    assert lp.plan.kappa[0] == lp.base and abs(lp.base) > 0.1          # it sags
    tip, _ = tip_position(lp.plan.kappa, L, 0.0)
    assert np.linalg.norm(tip - goal) < 1e-5
    # the measured base's miss of the model is kept: measured 0.2 above its equilibrium
    straight = limits.sagged_base(np.zeros(4), L)
    lp2 = plan_within_limits(goal, np.array([straight + 0.2, 0, 0, 0]), L, BOUNDS, limits)
    assert lp2.base == pytest.approx(limits.sagged_base(lp2.plan.kappa, L) + 0.2, abs=0.02)


def test_under_gravity_a_loaded_segment_cannot_hold_its_limit_and_the_goal_is_refused_with_why():
    """Segment 2 carries the arm below: at the guard it holds about half of its limit in the
    hanging scene (bench/bench_limits.py), so a point that needs more is refused."""
    limits = ArmLimits(SPEC, G)
    k = np.array([0.0, 0.8 * BOUNDS[1][1], 0.0, 0.0])
    k[0] = limits.sagged_base(k, L)
    assert limits.fill_ratios(k, L)[1] > 1.0
    goal, _ = tip_position(k, L, 0.0)
    lp = plan_within_limits(goal, np.zeros(4), L, BOUNDS, limits)
    assert not lp.ok and 'base sagged to' in lp.reason
    assert plan_shape(goal, np.zeros(4), L, BOUNDS).success        # in ArmSpec's box all the same
