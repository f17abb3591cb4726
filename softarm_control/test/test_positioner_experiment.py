"""The positioning experiment's helpers (no graph): targets, ball placement, summary, plots.

The end-to-end run (``run_positioning_trials`` on the ``ball`` scene, one graph per trial) is
a long experiment, not a test; these check what it computes from its parts.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from softarm.arm import ArmSpec
from softarm.ik import inverse_kin, planar_bounds_from_spec
from softarm.kinematics import planar_tip
from softarm.positioning import sagittal_target
from softarm_control.positioning_experiment import (PositioningTrial, _finish_trial, _summary,
                                                    ball_for_target, plot_configurations,
                                                    plot_curvature_time, random_targets)

SPEC = ArmSpec.default()
L = np.asarray(SPEC.total_lengths)
LO, HI = planar_bounds_from_spec(SPEC)


def test_random_targets_are_statically_reachable_and_seeded():
    from softarm.statics import ArmStatics

    a = random_targets(3, seed=3)
    b = random_targets(3, seed=3)
    assert all(np.allclose(p, q) for (p, _, _), (q, _, _) in zip(a, b))
    statics = ArmStatics(SPEC)
    for p, tangent, gamma in a:
        assert np.linalg.norm(tangent) == pytest.approx(1.0)
        g, x, y = sagittal_target(p, gamma)
        assert g == pytest.approx(gamma)
        # a configuration with the passive base in gravity equilibrium puts the tip there:
        # the IK's solution with that base, held by the active segments, is at rest
        bases = np.linspace(-3.0, 0.5, 36)
        sols = [(kb, inverse_kin(x, y, kb, L, kappa_bounds=(LO, HI))) for kb in bases]
        residual = []
        for kb, r in sols:
            if r.success:
                q = np.zeros(8)
                q[0::2] = r.kappa * L
                residual.append(statics.inverse(q)[0])     # moment needed to hold the base
        assert residual, 'unreachable for every base curvature'
        # the moment changes sign along the bases: there is a base at which the IK's plan is
        # at rest, the fixed point Algorithm 5's re-planning from the measured base converges to
        assert min(residual) <= 0.0 <= max(residual)


def test_a_straight_base_is_not_statically_reachable_for_a_bent_arm():
    """The reason for the gravity equilibrium: bending the active segments to +x sags the
    passive base to −x (the heavy arm's Sec. 7.1), by more than 1/m for these targets."""
    from softarm.statics import ArmStatics, mass_point_positions

    statics = ArmStatics(SPEC)
    q = np.zeros(8)
    q[0::2] = np.array([0.0, 3.0, 2.0, 1.0]) * L
    free = np.zeros(8, bool)
    free[:2] = True
    qe = statics.equilibrium(np.zeros(8), q0=q, free=free)
    assert qe[0] / L[0] < -1.0 and abs(qe[1]) < 1e-9
    assert mass_point_positions(SPEC, qe)[1][-1][0] < mass_point_positions(SPEC, q)[1][-1][0] - 0.02


def test_ball_touches_the_effector_at_the_point_along_the_tangent():
    p, t = np.array([0.1, 0.05, 0.42]), np.array([0.6, 0.0, 0.8])
    c, off = ball_for_target(p, t, 0.02, 0.01)
    assert np.linalg.norm(c - p) == pytest.approx(0.03)
    assert np.allclose(np.cross(c - p, t), 0.0)
    assert np.allclose(c + off, p)
    # pressed: the ball's surface 3 mm short of the goal point, the goal inside the ball
    c, off = ball_for_target(p, t, 0.02, 0.01, press=0.003)
    assert np.linalg.norm(c - p) == pytest.approx(0.027) and np.dot(c - p, t) > 0
    assert np.allclose(c + off, p)


class _Res:
    """The shape of a MoveToPoint result, for _finish_trial."""

    class result:  # noqa: N801 - mirrors the message attribute
        success = False
        message = 'stopped approaching (contact?)'
        iterations = 3
        curvature = [0.0, 3.0, 2.0, 1.0]

        class reached:  # noqa: N801
            x, y, z = 0.0, 0.0, 0.0


class _ClientLog:
    def __init__(self, meas, ref, feedback):
        import threading

        self.lock = threading.Lock()
        self.meas, self.ref, self.feedback = meas, ref, feedback


def _trial(index=0):
    k = np.array([0.0, 3.0, 2.0, 1.0])
    x, y, _ = planar_tip(k, L)
    gamma = 0.4
    point = np.array([x * math.cos(gamma), x * math.sin(gamma), -y])
    tangent = np.array([0.0, 0.0, 1.0])
    c, off = ball_for_target(point, tangent, 0.02, 0.01)
    tr = PositioningTrial(index, point.tolist(), c.tolist(), off.tolist())
    ts = np.linspace(0, 5, 50)
    meas = [(t, list(k * min(1, t / 4)), gamma, list(L)) for t in ts]
    ref = [(t, list(k * min(1, t / 3)), gamma, list(L)) for t in ts]
    fb = [(0.0, 1, 0.1, list(k)), (4.0, 2, 0.001, list(k + 0.1))]
    res = _Res()
    res.result.reached.x, res.result.reached.y, res.result.reached.z = point + [0.0, 0.0, 0.001]
    _finish_trial(tr, res, _ClientLog(meas, ref, fb), 0.02, 0.01, 0.005)
    return tr


def test_a_trial_touching_the_ball_at_the_point_counts(tmp_path):
    tr = _trial()
    assert tr.success and tr.distance == pytest.approx(0.001)
    assert tr.surface_distance == pytest.approx(-0.001, abs=1e-9)   # 1 mm pressed in
    s = _summary([tr, _trial(1)], seed=1, scene='ball', wall=3.0, stats={})
    assert s['experiment'] == 'positioning' and s['n_succeeded'] == 2 and s['success_rate'] == 1.0
    assert s['n_contact'] == 2
    for key in ('trials', 'steady_state_error_mean', 'steady_state_error_std', 'sim_time_s', 'wall_time_s'):
        assert key in s
    assert all('distance' in t and 'success' in t for t in s['trials'])
    json.dumps(s, default=float)
    assert np.allclose(s['steady_state_error_mean'], [-0.1] * 4)
    p1 = plot_configurations([tr], tmp_path / 'conf.png')
    p2 = plot_curvature_time([tr], tmp_path / 'curv.png')
    assert p1.stat().st_size > 5000 and p2.stat().st_size > 5000


def test_a_trial_far_from_the_point_fails():
    tr = _trial()
    res = _Res()
    res.result.reached.x, res.result.reached.y, res.result.reached.z = np.asarray(tr.target) + [0.02, 0, 0]
    _finish_trial(tr, res, _ClientLog([], [], []), 0.02, 0.01, 0.005)
    assert not tr.success and tr.distance == pytest.approx(0.02)
