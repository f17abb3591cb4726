"""The positioning experiment without a graph: targets, ball placement, verdict, and the
summary and plots computed from a bag written by the real BagWriter.

The end-to-end run (``softarm_experiment positioning`` on the ``ball`` scene, one graph per
trial) is a long experiment, not a test; these check what it computes from its parts.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from softarm.arm import ArmSpec
from softarm.ik import inverse_kin, planar_bounds_from_spec
from softarm.kinematics import planar_tip
from softarm.positioning import sagittal_target
from softarm_control.experiments.definitions import ExperimentSpec, PositioningTarget, make_spec
from softarm_control.experiments.positioning import ball_for_target, judge, random_targets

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


def test_random_targets_are_within_what_the_channels_hold():
    """A target whose shape needs more fill than the rupture guard holds under gravity is
    refused by the positioner: the experiment draws none of those."""
    from softarm.positioning import ArmLimits, plan_within_limits

    limits = ArmLimits(SPEC, 9.80665)
    for p, _, gamma in random_targets(10, seed=1):
        _, x, y = sagittal_target(p, gamma)
        lp = plan_within_limits((x, y), np.zeros(4), L, (LO, HI), limits)
        assert lp.ok, lp.reason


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


BALL = {'ball_radius': 0.02, 'effector_radius': 0.01, 'press': 0.0, 'contact_tolerance': 0.002,
        'position_tolerance': 0.005, 'seed': 1}


def _target():
    k = np.array([0.0, 3.0, 2.0, 1.0])
    x, y, _ = planar_tip(k, L)
    gamma = 0.4
    point = np.array([x * math.cos(gamma), x * math.sin(gamma), -y])
    tangent = np.array([0.0, 0.0, 1.0])
    c, off = ball_for_target(point, tangent, 0.02, 0.01)
    return k, gamma, PositioningTarget(tuple(point), tuple(c), tuple(off), gamma)


def _write_positioning_bag(path: Path, n_trials: int = 2):
    """Two trials as the runner records them: events, arm/state, arm/reference and the
    move_to_point feedback of each trial's goal; each ends 1 mm past the point, on the ball."""
    from softarm_control.bag import BagWriter, make_qos
    from softarm_msgs.action import MoveToPoint
    from softarm_msgs.msg import ArmState
    from std_msgs.msg import String

    k, gamma, tgt = _target()
    spec = ExperimentSpec('positioning', 'positioning', {}, n_trials,
                          positioning_targets=(tgt,) * n_trials, meta=dict(BALL))
    w = BagWriter(path)
    for topic, typ in (('/experiment/events', 'std_msgs/msg/String'), ('/arm/state', 'softarm_msgs/msg/ArmState'),
                       ('/arm/reference', 'softarm_msgs/msg/ArmState'),
                       ('/arm/move_to_point/_action/feedback', 'softarm_msgs/action/MoveToPoint_FeedbackMessage')):
        w.add_topic(topic, typ, [make_qos(True, False)])
    wall0 = 1_000.0

    def ev(kind, t, **f):
        w.write_message('/experiment/events', int((wall0 + t) * 1e9),
                        String(data=json.dumps({'event': kind, 't': t, 'wall': wall0 + 2 * t, **f})))

    def state(topic, t, kappa):
        m = ArmState(curvature=[float(x) for x in kappa], length=[float(x) for x in L], gamma=gamma, valid=True)
        m.header.stamp.sec, m.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))
        w.write_message(topic, int((wall0 + t) * 1e9 + 1000), m)

    ev('experiment', 0.0, spec=spec.to_dict(), scene='ball', seed=1, mode='sim')
    reached = (np.asarray(tgt.target) + [0.0, 0.0, 0.001]).tolist()
    for i in range(n_trials):
        t0 = 0.1 + 10.0 * i       # every trial's graph restarts its clock: here one session
        gid = bytes([i + 1] * 16)
        ev('trial_start', t0, trial=i, label='', goal=list(tgt.target), target=list(tgt.target),
           ball_center=list(tgt.ball_center), offset=list(tgt.offset))
        for j in range(50):
            tt = t0 + j * 0.1
            state('/arm/state', tt, k * min(1, (tt - t0) / 4))
            state('/arm/reference', tt, k * min(1, (tt - t0) / 3))
        for tt, it, plan in ((t0, 1, k), (t0 + 4.0, 2, k + 0.1)):
            fb = MoveToPoint.Impl.FeedbackMessage()
            fb.goal_id.uuid = list(gid)
            fb.feedback.iteration, fb.feedback.distance, fb.feedback.curvature_plan = it, 0.1, [float(x) for x in plan]
            w.write_message('/arm/move_to_point/_action/feedback', int((wall0 + tt) * 1e9), fb)
        ev('trial_end', t0 + 5.0, trial=i, success=False, reason='stopped approaching (contact?)',
           result={'goal_id': gid.hex(), 'success': False, 'message': 'stopped approaching (contact?)',
                   'reached': reached, 'distance': 0.001, 'iterations': 3, 'curvature': k.tolist()})
    ev('end', 10.0 * n_trials, interrupted=False, sim_time_s=10.0 * n_trials)
    w.close()
    return tgt


def test_a_trial_touching_the_ball_at_the_point_counts(tmp_path):
    from softarm_control.experiments.report import write_report

    _write_positioning_bag(tmp_path / 'bag')
    s = write_report(tmp_path / 'bag', tmp_path, wall_time_s=3.0, extra={'recorder': {}})
    tr = s['trials'][0]
    assert tr['success'] and tr['distance'] == pytest.approx(0.001)
    assert tr['surface_distance'] == pytest.approx(-0.001, abs=1e-9)   # 1 mm pressed in
    assert s['experiment'] == 'positioning' and s['n_succeeded'] == 2 and s['success_rate'] == 1.0
    assert s['n_contact'] == 2
    for key in ('trials', 'steady_state_error_mean', 'steady_state_error_std', 'sim_time_s', 'wall_time_s'):
        assert key in s
    assert all('distance' in t and 'success' in t for t in s['trials'])
    json.dumps(s, default=float)
    assert np.allclose(s['steady_state_error_mean'], [-0.1] * 4)
    # the time to reach is the action's, from the trial's events (sim 5 s, wall 10 s)
    assert tr['sim_time_s'] == pytest.approx(5.0) and tr['wall_time_s'] == pytest.approx(10.0)
    assert s['time_to_reach_median_s'] == pytest.approx(5.0) and s['sim_time_s'] == pytest.approx(10.0)
    assert tr['iterations'] == 3 and len(tr['plans']) == 2 and tr['plans'][0] == [0.0, 3.0, 2.0, 1.0]
    p1, p2 = tmp_path / 'positioning_configuration.png', tmp_path / 'positioning_curvature.png'
    assert sorted(s['plots']) == sorted([str(p1), str(p2)])
    assert p1.stat().st_size > 5000 and p2.stat().st_size > 5000
    assert json.loads((tmp_path / 'summary.json').read_text())['n_contact'] == 2


def test_a_trial_far_from_the_point_fails():
    _, _, tgt = _target()
    v = judge(np.asarray(tgt.target) + [0.02, 0, 0], tgt.target, tgt.ball_center, 0.02, 0.01, False,
              0.002, 0.005)
    assert not v.success and v.distance == pytest.approx(0.02)
    # the positioner's own success counts wherever the ball is
    assert judge(np.asarray(tgt.target) + [0.02, 0, 0], tgt.target, tgt.ball_center, 0.02, 0.01, True).success


def test_the_positioning_spec_is_seeded_and_round_trips_through_the_bag_events():
    a = make_spec('positioning', 3, seed=3, ball=(0.02, 0.01), press=0.003)
    assert a == make_spec('positioning', 3, seed=3, ball=(0.02, 0.01), press=0.003)
    assert a.kind == 'positioning' and a.trials == 3 and len(a.items) == 3
    for t, (p, tangent, gamma) in zip(a.positioning_targets, random_targets(3, seed=3)):
        assert np.allclose(t.target, p) and t.gamma == gamma
        assert np.allclose(np.asarray(t.ball_center) + t.offset, t.target)
        assert np.linalg.norm(np.asarray(t.ball_center) - p) == pytest.approx(0.027)
    assert ExperimentSpec.from_dict(json.loads(json.dumps(a.to_dict()))) == a
    assert make_spec('positioning').trials == 10          # the paper's


def test_time_to_contact_is_the_first_measured_touch_of_the_ball():
    """The tip approaches a ball along a straight-arm swing; the time is from the goal to the
    first sample whose effector surface is within the tolerance of the ball's."""
    from softarm.kinematics import planar_endpoints_batch, planar_to_base
    from softarm_control.experiments.metrics import Series, Trial, time_to_contact

    t = np.linspace(10.0, 20.0, 101)
    kappa = np.zeros((t.size, 4))
    kappa[:, 3] = np.linspace(0.0, 10.0, t.size)            # the tip segment bends toward +x
    gamma = np.full(t.size, 0.3)
    tips = planar_endpoints_batch(kappa, L)[:, -1]
    touch = 60                                              # the ball placed on the tip of sample 60
    radius, eff = 0.02, 0.01
    tip = planar_to_base(tips[touch], 0.3)
    centre = tip + (radius + eff) * np.array([math.cos(0.3), math.sin(0.3), 0.0])
    tgt = PositioningTarget(tuple(tip), tuple(centre), tuple(tip - centre), 0.3)
    tr = Trial(index=0, label='', goal=np.zeros(4), active=np.zeros(4, bool), t0=9.0, t1=20.0, success=True,
               reason='', measured=Series(t, kappa, np.zeros(t.size, int), L, gamma), target=tgt)
    got = time_to_contact(tr, radius, eff, 0.0)
    first = np.flatnonzero(np.linalg.norm(np.array([planar_to_base(p, 0.3) for p in tips]) - centre, axis=1)
                           - radius - eff <= 0.0)[0]
    assert first <= touch and got == pytest.approx(t[first] - 9.0)
    far = PositioningTarget(tuple(tip), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), 0.3)
    tr.target = far
    assert math.isnan(time_to_contact(tr, radius, eff, 0.0))
