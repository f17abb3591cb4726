"""The pipe scene's model (softarm_sim.models.pipe): geometry, refusals and the contact model's
invariants (no penetration beyond tolerance, friction only dissipates, a straight pipe needs only
friction force, stable at the paper's insertion speeds)."""
import math

import numpy as np
import pytest

from softarm.arm import ArmSpec
from softarm_sim.models.pipe import (Pipe, PipeArm, PipeError, PipeSegment, RodParams, pipe_from_dict,
                                     rigid_chain_stiffness)

K_PAPER = 15.2            # 1/m, each bend of the paper's pipe (Sec. 6.1.1)
V_LINEAR = 0.012          # m/s
W_ROTARY = 2 * math.pi * 0.11   # rad/s


@pytest.fixture(scope='module')
def spec():
    return ArmSpec.default()


def one_bend(entry=0.52, angle=math.pi / 2):
    return Pipe(0.05, entry, (PipeSegment(K_PAPER, angle / K_PAPER, 0.0),))


def test_centreline_of_three_quarter_bends_ends_where_the_arcs_say():
    L = (math.pi / 2) / K_PAPER
    R = 1 / K_PAPER
    p = Pipe(0.05, 0.5, (PipeSegment(K_PAPER, L, 0.0), PipeSegment(K_PAPER, L, math.pi / 2),
                         PipeSegment(K_PAPER, L, math.pi)))
    assert np.allclose(np.linalg.norm(p.tangents, axis=1), 1.0)
    assert p.length == pytest.approx(3 * L)
    # down, turn to +x; turn toward +y; turn down again (+z)
    assert np.allclose(p.tangents[-1], [0, 0, 1], atol=1e-9)
    assert np.allclose(p.exit_point, [2 * R, 2 * R, 0.5 + 2 * R], atol=1e-9)
    # samples are the arc length apart
    assert np.allclose(np.linalg.norm(np.diff(p.points, axis=0), axis=1), np.diff(p.arclength), rtol=1e-4)


def test_pipe_refusals_name_the_field(spec):
    with pytest.raises(PipeError, match=r'segments\[1\].start.*do not join'):
        pipe_from_dict({'inside_diameter': 0.05, 'entry_depth': 0.5,
                        'segments': [{'curvature': 0.0, 'length': 0.1},
                                     {'curvature': 10.0, 'length': 0.1, 'start': [0.0, 0.0, 0.7]}]})
    # a stated start that does join is accepted
    pipe_from_dict({'inside_diameter': 0.05, 'entry_depth': 0.5,
                    'segments': [{'curvature': 0.0, 'length': 0.1},
                                 {'curvature': 10.0, 'length': 0.1, 'start': [0.0, 0.0, 0.6]}]})
    with pytest.raises(PipeError, match=r'segments\[0\].curvature.*folds'):
        Pipe(0.05, 0.5, (PipeSegment(50.0, 0.1),))
    with pytest.raises(PipeError, match='unknown'):
        pipe_from_dict({'inside_diameter': 0.05, 'entry_depth': 0.5, 'segments': [], 'colour': 'red'})
    with pytest.raises(PipeError, match='inside_diameter.*cannot enter'):
        PipeArm(spec, Pipe(0.04, 0.52, (PipeSegment(0.0, 0.3),)))
    with pytest.raises(PipeError, match='entry_depth.*below'):
        PipeArm(spec, Pipe(0.05, 0.0, (PipeSegment(0.0, 0.3),)))
    with pytest.raises(PipeError, match='rod.dt.*stable step'):
        PipeArm(spec, one_bend(), RodParams(dt=0.01))


def insert(arm, depth_end, spin=0.0, spin_start=0.0, t_end=None, every=None):
    """Drive the base at V_LINEAR to depth_end (then hold) and spin it from spin_start; yields
    each step's time if ``every`` divides it."""
    dt = arm.p.dt
    d0 = arm.depth
    t_end = t_end if t_end is not None else (depth_end - d0) / V_LINEAR
    for i in range(int(round(t_end / dt))):
        t = (i + 1) * dt
        arm.step(min(d0 + V_LINEAR * t, depth_end), spin * max(0.0, t - spin_start))
        if every and i % every == 0:
            yield t


def test_no_penetration_beyond_tolerance_and_quasi_static_at_the_paper_speeds(spec):
    """Through a 90 degree bend at 12 mm/s and 0.11 rev/s: the wall holds the arm within 0.5 mm
    (penalty), no node moves much faster than the base (sliding along the pipe at the base's
    speed is all a quasi-static insertion does: no oscillation builds up) and it passes the bend."""
    arm = PipeArm(spec, one_bend(entry=0.52))
    for _ in insert(arm, 0.0, t_end=1.0):      # settle the arm's stretch under its weight
        pass
    pen, speed = [], []
    for _ in insert(arm, 0.30, spin=W_ROTARY, spin_start=2.0, every=25):
        tr = arm.truth()
        pen.append(tr.max_penetration)
        speed.append(float(np.max(np.linalg.norm(arm.v, axis=1))))
    tr = arm.truth()
    assert tr.exited, tr.tip_arc
    assert max(pen) > 0.0            # it did touch
    assert max(pen) < 5e-4
    assert max(speed) < 2.0 * V_LINEAR, max(speed)
    assert np.all(np.isfinite(arm.x))


def test_friction_only_dissipates_and_the_arm_settles(spec):
    """Friction's work is never positive; with the base stopped in the bend, the model's
    energy does not grow and the arm comes to rest."""
    arm = PipeArm(spec, one_bend(entry=0.52))
    for _ in insert(arm, 0.18):
        pass
    assert arm.truth().contact_nodes > 0
    works = []
    energies = []
    for _ in insert(arm, 0.18, t_end=2.0, every=50):
        works.append(arm.friction_work)
        energies.append(arm.energy())
    assert all(w <= 0.0 for w in works)
    assert works[-1] < 0.0
    # energy non-increasing (to the integrator's round-off)
    assert np.all(np.diff(energies) <= 1e-6), np.diff(energies).max()
    assert float(np.max(np.linalg.norm(arm.v, axis=1))) < 1e-3


def straight_horizontal(spec, friction, **kw):
    """The arm inside a straight pipe from just past its base clamp, with gravity across it (a
    horizontal pipe; 2 mm wider than the arm's base, so all of the arm fits)."""
    pipe = Pipe(0.052, 0.02, (PipeSegment(0.0, 0.6),))
    return PipeArm(spec, pipe, RodParams(friction=friction, gravity=(9.80665, 0.0, 0.0), **kw),
                   initial_depth=0.0, max_depth=0.05)


def test_a_straight_pipe_needs_only_friction_force(spec):
    """In a straight pipe the wall's normal forces are across the axis: pushing the arm takes
    exactly the sliding friction mu * sum(N), and nothing without friction."""
    for mu in (0.0, 0.3):
        arm = straight_horizontal(spec, mu)
        for _ in insert(arm, 0.0, t_end=1.0):      # settle onto the floor of the pipe
            pass
        for _ in insert(arm, 0.03):
            pass
        normal = float(np.sum(arm._normal))
        assert normal > 0.5 * float(np.sum(arm.mass)) * 9.80665   # the floor carries the arm
        assert arm.axial_force == pytest.approx(mu * normal, rel=0.02, abs=1e-6)


def test_spinning_the_arm_turns_the_friction_away_from_the_axis(spec):
    """With the base spinning, the slip at the wall is mostly circumferential: the axial friction
    falls to mu N v / sqrt(v^2 + (omega r)^2) (why the paper spins the base)."""
    arm = straight_horizontal(spec, 0.3)
    for _ in insert(arm, 0.0, t_end=1.0):
        pass
    for _ in insert(arm, 0.03, spin=W_ROTARY):
        pass
    on = arm._normal > 0
    r = float(np.average(arm.radius[on], weights=arm._normal[on]))
    expect = 0.3 * float(np.sum(arm._normal)) * V_LINEAR / math.hypot(V_LINEAR, W_ROTARY * r)
    assert arm.axial_force == pytest.approx(expect, rel=0.05)
    assert arm.axial_force < 0.75 * 0.3 * float(np.sum(arm._normal))


def test_rigid_chain_has_free_joints_at_the_segment_ends(spec):
    assert np.array_equal(PipeArm(spec, one_bend(), RodParams(rigid_chain=100.0, mass_scale=100.0, dt=0.001)).ei,
                          rigid_chain_stiffness(spec, PipeArm(spec, one_bend()).s, 100.0))
    arm = PipeArm(spec, one_bend())
    ei = rigid_chain_stiffness(spec, arm.s)
    assert np.count_nonzero(ei == 0.0) == spec.n_segments - 1
    assert np.all(ei[ei > 0] >= 100 * arm.ei.min())


def test_the_paper_schedule():
    from softarm_sim.models.pipe_trial import InsertionSchedule
    s = InsertionSchedule(rotation_start=3.0)
    assert s.base(1.0) == pytest.approx((0.012, 0.0, 0.012, 0.0))
    d, a, v, w = s.base(10.0)
    assert d == pytest.approx(0.12) and a == pytest.approx(2 * math.pi * 0.11 * 7.0) and w == pytest.approx(W_ROTARY)
    d, a, v, w = s.base(40.0)       # both stopped: 40 cm, 2.43 rev
    assert (d, v, w) == pytest.approx((0.40, 0.0, 0.0)) and a == pytest.approx(2 * math.pi * 2.43)
    assert s.duration == pytest.approx(0.40 / 0.012 + 2.0)


def test_a_trial_that_jams_ends_at_once_with_the_depth_and_force_in_its_reason(spec):
    """A jam is a failed trial with its reason, not a push that goes on (here: a force limit far
    below what the bend takes)."""
    from softarm_sim.models.pipe_trial import InsertionSchedule, run_trial
    arm = PipeArm(spec, one_bend(entry=0.51))
    r = run_trial(arm, InsertionSchedule(depth=0.3, rotation_start=1.0), force_limit=0.2)
    assert not r.exited and r.reason.startswith('jammed: force') and 'at depth' in r.reason
    assert r.sim_time < 0.3 / 0.012      # it stopped early
    arm = PipeArm(spec, one_bend(entry=0.51))
    r = run_trial(arm, InsertionSchedule(depth=0.2, rotation_start=1.0))
    assert r.exited and r.reason == 'exited' and 0 < r.time_to_exit < 0.2 / 0.012 and r.peak_force > 0
