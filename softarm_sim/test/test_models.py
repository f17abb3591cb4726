"""ROS-free sim models: cylinders, pneumatics, stage, mocap, scenes, simulator sanity."""
from __future__ import annotations

import math
import os

# The SX virtual machine instead of compiling the dynamics to C (seconds of gcc per model on a
# cold cache); the compiled path is exercised by bench/bench_sim.py and the node.
os.environ.setdefault('SOFTARM_SIM_NO_COMPILE', '1')

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from softarm import actuation
from softarm.arm import ArmSpec
from softarm_sim.models.cylinders import CylinderParams, Cylinders
from softarm_sim.models.mocap import MocapParams, MotionCapture
from softarm_sim.models.pneumatics import PneumaticParams, Pneumatics
from softarm_sim.models.scene import SceneError, load_scene, parse_scene, scene_names
from softarm_sim.models.simulator import Simulator
from softarm_sim.models.stage import RotaryStage, StageParams

SPEC = ArmSpec.default()


# --- cylinders -----------------------------------------------------------------------------
def test_cylinder_speed_limit_is_43_mm_per_s():
    c = Cylinders(CylinderParams.for_arm(SPEC), 16)
    c.set_target(np.full(16, 0.0762))
    for _ in range(1000):
        c.step(1e-3)
    assert c.x == pytest.approx(np.full(16, 0.043), rel=1e-9)   # Sec. 4: 43 mm/s
    for _ in range(2000):
        c.step(1e-3)
    assert np.all(c.x <= 0.0762) and c.x == pytest.approx(np.full(16, 0.0762), abs=1e-6)


@given(st.floats(0.0, 0.0762), st.floats(0.0, 0.0762))
@settings(max_examples=40)
def test_cylinder_never_overshoots(x0, target):
    c = Cylinders(CylinderParams.for_arm(SPEC), 1, x0)
    c.set_target([target])
    prev = abs(target - x0)
    for _ in range(200):
        c.step(5e-3)
        err = abs(target - c.x[0])
        assert err <= prev + 1e-15
        prev = err
        assert 0.0 <= c.x[0] <= 0.0762


def test_cylinder_hold_and_off():
    c = Cylinders(CylinderParams.for_arm(SPEC), 2)
    c.set_target([0.05, 0.05])
    for _ in range(100):
        c.step(1e-3)
    c.hold()
    x = c.x.copy()
    for _ in range(100):
        c.step(1e-3)
    assert np.all(c.x == x)


# --- pneumatics ----------------------------------------------------------------------------
def test_static_pneumatics_match_isothermal_relation():
    p = PneumaticParams.for_arm(SPEC, mode='static')
    pn = Pneumatics(p, 1)
    for fill in (10e-6, 32e-6, 72e-6):
        disp = actuation.displaced_volume_for_fill(fill, p.gas_volume0)
        pn.step(1e-3, np.array([disp / p.area]))
        assert pn.fill[0] == pytest.approx(fill, rel=1e-3)
        assert pn.pressure[0] == pytest.approx(actuation.channel_pressure(fill), rel=1e-3)


def test_dynamic_pneumatics_settle_on_the_static_answer_and_conserve_gas():
    p = PneumaticParams.for_arm(SPEC, mode='dynamic')
    pn = Pneumatics(p, 2)
    x = np.array([0.03, 0.046])
    for _ in range(3000):
        pn.step(1e-3, x)
    assert pn.fill == pytest.approx(pn.equilibrium_fill(x), rel=1e-4)
    # isothermal: p_abs V of all the gas equals the sealed amount
    v1 = p.dead_volume + p.area * (p.stroke - x) + p.line_volume
    total = (actuation.P_ATM + pn.cylinder_pressure) * v1 + (actuation.P_ATM + pn.pressure) * (
        p.channel_rest_volume + pn.fill)
    assert total == pytest.approx(np.full(2, actuation.P_ATM * p.gas_volume0), rel=1e-3)


def test_gas_compressibility_delays_the_fill():
    """Sec. 6.3 / Fig. 27: the channel lags the piston (the line resistance and compressed gas)."""
    p = PneumaticParams.for_arm(SPEC, mode='dynamic')
    pn = Pneumatics(p, 1)
    cyl = Cylinders(CylinderParams.for_arm(SPEC), 1)
    target_fill = 60e-6
    disp = actuation.displaced_volume_for_fill(target_fill, p.gas_volume0)
    cyl.set_target([disp / p.area])
    t_piston = t_fill = None
    for k in range(5000):
        cyl.step(1e-3, pn.cylinder_pressure)
        pn.step(1e-3, cyl.x)
        if t_piston is None and cyl.x[0] >= 0.9 * disp / p.area:
            t_piston = k * 1e-3
        if t_fill is None and pn.fill[0] >= 0.9 * target_fill:
            t_fill = k * 1e-3
    assert disp > 1.8 * target_fill           # twice the volume must be pushed
    assert t_fill > t_piston > 0.7            # seconds, not milliseconds


# --- stage and mocap -----------------------------------------------------------------------
def test_stage_respects_speed_and_acceleration():
    s = RotaryStage(StageParams(max_speed=1.0, max_acceleration=2.0))
    s.set_target(2.0)
    v_prev = 0.0
    for _ in range(5000):
        s.step(1e-3)
        assert abs(s.velocity) <= 1.0 + 1e-12
        # a * dt per step; the step that lands on the target may drop the last 2 a dt
        limit = 2.0 * 1e-3 if s.velocity != 0.0 else 4.0 * 1e-3
        assert abs(s.velocity - v_prev) <= limit + 1e-12
        v_prev = s.velocity
    assert s.angle == pytest.approx(2.0, abs=1e-9) and not s.moving


def test_mocap_noise_dropout_latency_twist():
    rng = np.random.default_rng(5)
    m = MotionCapture(MocapParams(noise=0.0002, latency=0.01, dropout=0.1, twist=(0.0, 0.1)), 4, rng)
    truth = np.array([[0.0, 0, 0.1], [0.02, 0, 0.2], [0.05, 0, 0.3], [0.1, 0, 0.4]])
    for k in range(1200):
        m.capture(k / 120, truth.copy())
    assert len(m.deliver(0.0)) == 0                 # latency: not yet delivered
    frames = m.deliver(20.0)
    assert len(frames) == 1200
    pts = np.array([f.endpoints for f in frames])
    valid = np.array([f.valid for f in frames])
    assert 0.07 < 1 - valid.mean() < 0.13
    rows = pts[:, 0][valid[:, 0]]
    assert np.std(rows - truth[0], axis=0) == pytest.approx([2e-4] * 3, rel=0.15)
    # twist turns segment 2's end (and beyond) about z by 0.1 rad
    ang = np.arctan2(np.nanmean(pts[:, 2, 1]), np.nanmean(pts[:, 2, 0]))
    assert ang == pytest.approx(0.1, abs=0.01)


# --- scenes --------------------------------------------------------------------------------
def test_shipped_scenes_load():
    assert {'kinematic', 'hanging', 'sine_tracking', 'ball'} <= set(scene_names())
    for name in ('kinematic', 'hanging', 'sine_tracking', 'ball'):
        assert load_scene(name).name == name


@pytest.mark.parametrize('raw,field', [
    ({'name': 'x', 'mocap': {'rate': -1.0}}, 'mocap.rate'),
    ({'name': 'x', 'mechanics': {'mode': 'magic'}}, 'mechanics.mode'),
    ({'name': 'x', 'pneumatics': {'colour': 'red'}}, 'pneumatics.colour'),
    ({'name': 'x', 'time': {'physics_rate': 'fast'}}, 'time.physics_rate'),
    ({'name': 'x', 'initial': {'cylinders': [0.0] * 3}}, 'initial.cylinders'),
    ({'name': 'x', 'initial': {'cylinders': 0.5}}, 'initial.cylinders'),
    ({'name': 'x', 'arm': {'name': 'a'}}, 'arm.'),
    ({'name': 'x', 'objects': [{'type': 'sphere', 'center': [0, 0]}], 'mechanics': {'mode': 'dynamic'}},
     'objects[0].center'),
    ({'name': 'x', 'objects': [{'type': 'sphere', 'center': [0, 0, 0.4]}]}, 'objects'),
    ({'mocap': {}}, 'name'),
    ({'name': 'x', 'bogus': 1}, 'bogus'),
    ({'name': 'x', 'seed': -3}, 'seed'),
])
def test_malformed_scene_is_refused_with_the_field_named(raw, field):
    with pytest.raises(SceneError) as exc:
        parse_scene(raw)
    assert exc.value.field.startswith(field)
    assert field.split('.')[0] in str(exc.value)


def test_scene_file_errors(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: bad\nmocap: {noise: [1, 2\n')
    with pytest.raises(SceneError, match='YAML'):
        load_scene(str(bad))
    with pytest.raises(SceneError, match='unknown scene'):
        load_scene('no_such_scene')


# --- simulator -----------------------------------------------------------------------------
def _cmd(**fills) -> np.ndarray:
    c = np.zeros(SPEC.n_channels)
    for key, x in fills.items():
        c[int(key[1:])] = x
    return c


def test_bad_commands_are_counted_not_fatal():
    sim = Simulator(load_scene('kinematic'))
    assert not sim.command([0.01] * 3).accepted
    assert not sim.command([math.nan] * 16).accepted
    assert not sim.command('sixteen').accepted
    r = sim.command([0.2] * 16)
    assert r.accepted and 'clamped' in r.reason
    np.testing.assert_array_equal(sim.cylinders.target, sim.x_guard)
    c = sim.counters
    assert (c.refused_length, c.refused_non_finite, c.clamped, c.commands) == (1, 2, 16, 4)


def test_commands_are_clamped_to_the_rupture_guard_the_driver_applies():
    """The simulated Jrk loops take what jrk_driver would send: each target clamped to [0, x_max]
    of the driver's default calibration (the rupture guard, not the stroke), each clamped
    cylinder counted."""
    from softarm_drivers.calibration import Calibration, default_max_volume

    cal = Calibration.build(SPEC.cylinder_stroke, [200] * 16, [3320] * 16, max_volume=default_max_volume(16))
    sim = Simulator(load_scene('kinematic'))
    x = np.full(16, 0.01)
    x[[2, 6, 10, 14]] = SPEC.cylinder_stroke           # every segment's agonist at full stroke
    x[0] = -0.005
    r = sim.command(x)
    assert r.accepted and '5 target(s) clamped' in r.reason
    expected, clamped = cal.clamp(x)
    np.testing.assert_array_equal(sim.cylinders.target, expected)
    assert sim.counters.clamped == int(clamped.sum()) == 5
    assert np.all(sim.cylinders.target[[2, 6, 10, 14]] < 0.059)      # 58.9 ... 43.1 mm


def test_guarded_cylinders_keep_every_channel_below_its_tested_fill():
    """The hanging scene's gas (dynamic, the arm's gas volume): every cylinder pushed as far as
    a command can take it fills its channel to the guard's 1 − margin of channel_max_volume and
    no further, on the way there or settled; at full stroke the channels would go far beyond."""
    from softarm.actuation import RUPTURE_MARGIN

    sim = Simulator(load_scene('hanging'))
    assert sim.pneumatics.p.gas_volume0 == pytest.approx(SPEC.gas_volume0, rel=1e-3)
    for _ in range(30):                                # 59 mm at 43 mm/s, then the gas settles
        sim.command([1.0] * 16)                        # (within the scene's command timeout)
        sim.advance(0.1)
    assert not sim.over_max_fill().any()
    peak = sim.peak_fill_ratio()
    assert np.all(peak <= 1.0 - RUPTURE_MARGIN + 1e-3) and np.all(peak > 1.0 - RUPTURE_MARGIN - 0.01)
    full = sim.pneumatics.equilibrium_fill(np.full(16, SPEC.cylinder_stroke)) / np.repeat(SPEC.channel_max_volume, 4)
    assert np.all(full > 1.25)


def test_command_timeout_holds_the_pistons():
    sim = Simulator(load_scene('kinematic'))
    sim.command(_cmd(c14=0.07))
    sim.advance(1.2)                    # timeout 1 s: held after ~43 mm
    x = sim.cylinders.x.copy()
    assert sim.counters.timeouts == 1 and 0.03 < x[14] < 0.05
    sim.advance(1.0)
    assert np.all(sim.cylinders.x == x)


def test_kinematic_scene_bends_the_right_way():
    sim = Simulator(load_scene('kinematic'))
    sim.command(_cmd(c14=0.05))          # tip agonist (k = 2): positive kappa, toward +x
    sim.advance(3.0)
    assert sim.curvature()[3] > 5.0 and np.allclose(sim.curvature()[:3], 0.0)
    assert sim.endpoints()[3, 0] > 0.03
    sim.command(_cmd(c12=0.05))          # antagonist (k = 0)
    sim.advance(5.0)
    assert sim.curvature()[3] < -5.0 and sim.endpoints()[3, 0] < -0.03


def test_no_motion_without_input_and_sag_under_gravity():
    for name in ('hanging', 'kinematic'):
        sim = Simulator(load_scene(name).with_(seed=0))
        sim.advance(0.5)
        assert np.max(np.abs(sim.q)) < 1e-12
        assert sim.endpoints()[-1] == pytest.approx([0, 0, SPEC.total_length], abs=1e-12)
    # same fills: gravity makes the loaded arm bend less than the gravity-free one
    kin = Simulator(load_scene('kinematic'))
    qs = Simulator(load_scene('kinematic').with_(
        mechanics=load_scene('hanging').mechanics.__class__(mode='quasi_static')))
    for s in (kin, qs):
        s.command(_cmd(c6=0.05))        # segment 1 agonist
        s.advance(3.0)
    assert 0 < qs.curvature()[1] < kin.curvature()[1]
    assert qs.endpoints()[-1, 2] > kin.endpoints()[-1, 2]


def test_dynamic_arm_settles_on_the_quasi_static_equilibrium():
    h = load_scene('hanging').with_(seed=0)
    dyn = Simulator(h)
    qs = Simulator(h.with_(mechanics=h.mechanics.__class__(mode='quasi_static')))
    for s in (dyn, qs):
        s.command(_cmd(c10=0.045, c14=0.04))
        s.advance(6.0)
    assert np.max(np.abs(dyn.arm.qd)) < 1e-4
    assert dyn.q == pytest.approx(qs.q, abs=1e-4)


def test_dynamic_energy_decays_without_input():
    """Released from a bent shape with no actuation: damped, so the energy never grows."""
    sim = Simulator(load_scene('hanging').with_(seed=0))
    sim.arm.set_state(np.r_[0.0, 0, 0.2, 0, -0.3, 0.1, 0.5, 0])
    e = [sim.arm.energy()]
    for _ in range(300):
        sim.step(10)
        e.append(sim.arm.energy())
    assert np.all(np.diff(e) <= 1e-9)
    assert e[-1] < 0.05 * e[0] + 1e-9 or e[-1] < 1e-6


def test_stepped_mode_is_deterministic_bit_for_bit():
    def run(seed):
        sim = Simulator(load_scene('hanging').with_(seed=seed))
        frames = []
        for k in range(4):
            sim.command(_cmd(c10=0.01 * k, c14=0.02))
            frames += sim.advance(0.1)
        return sim.q.copy(), np.array([f.endpoints for f in frames])

    q1, f1 = run(1)
    q2, f2 = run(1)
    q3, f3 = run(2)
    assert np.array_equal(q1, q2) and np.array_equal(f1, f2)
    assert np.array_equal(q1, q3) and not np.array_equal(f1, f3)   # only the noise differs


def test_pressurising_takes_seconds():
    """Fig. 27(d): the curvature follows a piston step with a delay of seconds."""
    sim = Simulator(load_scene('hanging').with_(seed=0))
    sim.command(_cmd(c14=0.045))
    kappa = []
    for _ in range(400):
        sim.advance(0.01)
        kappa.append(sim.curvature()[3])
    kappa = np.array(kappa)
    t90 = (np.argmax(kappa >= 0.9 * kappa[-1]) + 1) * 0.01
    assert kappa[-1] > 5.0 and t90 > 1.0


def test_ball_stops_the_end_effector():
    scene = load_scene('ball').with_(seed=0)
    ball = scene.objects[0]
    free = Simulator(scene.with_(objects=()))
    sim = Simulator(scene)
    for s in (free, sim):
        s.command(_cmd(c10=0.05, c14=0.05))
        s.advance(2.5)
    c = np.array(ball.center)
    d_free = np.linalg.norm(free.endpoints()[-1] - c)
    d = np.linalg.norm(sim.endpoints()[-1] - c)
    contact = ball.radius + ball.effector_radius
    assert d_free < contact - 0.005          # without the ball the tip would go through it
    assert d > contact - 0.003               # with it, the tip stays outside (penalty: < 3 mm)


def test_bistable_channels_and_prefill():
    """Sec. 6.2.3: from empty channels a small differential barely bends (Experiment 1);
    pre-filled to 50 cm3 the same differential bends much more (Experiment 2)."""
    scene = load_scene('sine_tracking').with_(seed=0)
    scene = scene.with_(time=scene.time.__class__(physics_rate=500.0))   # 2 ms: enough here
    area = SPEC.cylinder_area
    v0 = Simulator(scene).pneumatics.p.gas_volume0
    pre = actuation.displaced_volume_for_fill(50e-6, v0) / area
    bends = {}
    for name, base in (('empty', 0.0), ('prefilled', pre)):
        sim = Simulator(scene)
        cmd = _cmd(c12=base, c14=base)
        sim.command(cmd)
        sim.advance(4.0)
        k0 = sim.curvature()[3]
        cmd[14] += 0.006                   # 6 mm more on the agonist (the guard leaves 7.0 mm)
        sim.command(cmd)
        sim.advance(3.0)
        bends[name] = sim.curvature()[3] - k0
    assert bends['prefilled'] > 3 * bends['empty'] > 0


def test_fused_step_matches_the_numpy_models():
    """The one-call compiled step (dynamic scenes) evaluates the same equations as the numpy
    models (cylinders, pneumatics, bistable moments, arm), up to its Newton fill update."""
    from dataclasses import replace

    sc = load_scene('sine_tracking').with_(seed=0)
    fused = Simulator(sc)
    ref = Simulator(sc.with_(time=replace(sc.time, actuation_rate=sc.time.physics_rate)))
    assert fused.fused is not None and ref.fused is None
    for s in (fused, ref):
        s.command(_cmd(c10=0.035, c14=0.05, c12=0.02, c6=0.03))
        s.advance(2.0)
    assert fused.cylinders.x == pytest.approx(ref.cylinders.x, abs=1e-9)   # speed depends on p
    assert fused.fills() == pytest.approx(ref.fills(), abs=2e-8)          # 0.02 cm3
    assert fused.q == pytest.approx(ref.q, abs=2e-5)
    assert fused.curvature()[3] > 1.0
