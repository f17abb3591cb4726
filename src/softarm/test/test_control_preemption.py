"""Preemption from a moving reference (ShapeController.start with the old plan's κ̇).

A goal that preempts a running one starts from the running reference's position *and
velocity*: the reference stays C¹ across the switch, and a stream of goals along a sine (the
sine-tracking experiment, Fig. 24) follows the sine with limits taken from the sine itself.
No ROS: the controller's planning only (the plant is irrelevant to the reference).
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softarm.arm import ArmSpec
from softarm.control import LoopOptions, ShapeController
from softarm.trajectory import generate_traj

SPEC = ArmSpec.default()
ACTIVE = [False, True, True, True]


def _ctrl():
    return ShapeController(SPEC, 4e-4, 4e-3, LoopOptions(settle_time=0.3, goal_timeout=3.0))


@settings(max_examples=60)
@given(st.floats(0.05, 1.4), st.floats(-15.0, 15.0), st.floats(1.0, 20.0), st.floats(2.0, 40.0))
def test_preemption_continues_with_the_references_position_and_velocity(t_pre, k_new, vmax2, amax2):
    ctrl = _ctrl()
    meas = np.zeros(4)
    tr1 = ctrl.start([0.0, 5.0, -10.0, 20.0], ACTIVE, 10.0, 20.0, 0.1, 0.0, meas)
    ctrl.step(t_pre - 0.01, meas)
    tr2 = ctrl.start([0.0, k_new, -k_new, 0.5 * k_new], ACTIVE, vmax2, amax2, 0.1, t_pre, meas)
    np.testing.assert_allclose(tr2.k0[1:], tr1.position(t_pre)[1:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(tr2.v0[1:], tr1.velocity(t_pre)[1:], rtol=0, atol=1e-12)
    assert tr2.v0[0] == 0.0 and tr2.k0[0] == 0.0                    # passive base: untouched
    # C¹ reference across the switch: position and its slope continue
    h = 1e-4
    before = (tr1.position(t_pre) - tr1.position(t_pre - h)) / h
    after = (ctrl.step(t_pre + h, meas).reference - tr2.position(0.0)) / h
    assert np.all(np.abs(after - before)[1:] <= (max(20.0, amax2) * 2 * h + 1e-6))


def test_preemption_of_a_stopped_or_held_goal_starts_at_rest():
    ctrl = _ctrl()
    meas = np.array([0.0, 1.0, 2.0, 3.0])
    ctrl.start([0.0, 5.0, -10.0, 20.0], ACTIVE, 10.0, 20.0, 0.1, 0.0, meas)
    ctrl.step(0.5, meas)
    ctrl.hold()
    tr = ctrl.start([0.0, 0.0, 0.0, 0.0], ACTIVE, 10.0, 20.0, 0.1, 1.0, meas)
    np.testing.assert_array_equal(tr.k0, meas)
    np.testing.assert_array_equal(tr.v0, 0.0)
    # a segment active only in the new goal starts at rest from the measurement
    ctrl = _ctrl()
    ctrl.start([0.0, 5.0, 0.0, 0.0], [False, True, False, False], 10.0, 20.0, 0.1, 0.0, meas)
    ctrl.step(0.5, meas)
    tr = ctrl.start([0.0, 5.0, 5.0, 0.0], [False, True, True, False], 10.0, 20.0, 0.1, 0.5, meas)
    assert tr.v0[1] != 0.0 and tr.v0[2] == 0.0 and tr.k0[2] == meas[2]


def _stream(omega, amplitude, period, vmax, amax, from_rest, aim, duration, t_from=5.0):
    """RMS of κ_target − sine after ``t_from`` s for a stream of goals, one every ``period`` s at the
    sine ``period`` s ahead (``aim``: plus the sine's stopping distance there, as the runner does)."""
    ctrl = _ctrl()
    meas = np.zeros(4)
    t, dt, next_goal, err = 0.0, 1.0 / 120.0, 0.0, []
    while t < duration:
        if t >= next_goal - 1e-12:
            ahead = t + period
            g = amplitude * np.sin(omega * ahead)
            if aim:
                v = amplitude * omega * np.cos(omega * ahead)
                g += v * abs(v) / (2 * amax)
            goal = [0.0, 0.0, 0.0, g]
            if from_rest and ctrl.running:  # Algorithm 2 as printed: plan from the reference, at rest
                k0 = ctrl.reference
                ctrl.hold()
                ctrl.start(goal, [False, False, False, True], vmax, amax, 0.1, t, k0)
            else:
                ctrl.start(goal, [False, False, False, True], vmax, amax, 0.1, t, meas)
            next_goal += period
        out = ctrl.step(t, meas)
        if t >= t_from:
            err.append(out.reference[3] - amplitude * np.sin(omega * t))
        t += dt
    return float(np.sqrt(np.mean(np.square(err))))


@pytest.mark.parametrize('omega', [0.16, 0.63])
def test_a_goal_stream_follows_a_sine_with_limits_from_the_sine(omega):
    """Limits from the sine itself (κ̇_max 1.5 × its peak slope, κ̈_max 1.5 × its peak κ̈ + 1).

    From the moving reference and aimed at the sine's stopping point, the plan stays on the
    sine (the residue is the κ̈_max · period chatter); replanning from rest it creeps (the old
    behaviour, which needed κ̈_max ≥ 4 slope / period); aimed at the sine itself, each plan
    brakes early and the reference lags by about the stopping distance."""
    amplitude, period = 7.5, 0.1
    slope, curv = amplitude * omega, amplitude * omega ** 2
    vmax, amax = 1.5 * slope + 0.5, 1.5 * curv + 1.0
    T = 2 * np.pi / omega + 5.0
    aimed = _stream(omega, amplitude, period, vmax, amax, False, True, T)
    plain = _stream(omega, amplitude, period, vmax, amax, False, False, T)
    rest = _stream(omega, amplitude, period, vmax, amax, True, True, T)
    assert aimed < 0.02 * amplitude, aimed
    assert plain > 3 * aimed and rest > 30 * aimed, (aimed, plain, rest)
