"""The runner's parts that need no graph: sessions, the controller's readiness from its
``/diagnostics``, the scene of a positioning trial."""
from __future__ import annotations

import math
from pathlib import Path

import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from softarm_control.experiments.definitions import make_spec
from softarm_control.experiments.positioning import ball_geometry, scene_with_ball
from softarm_control.experiments.runner import ControllerReadiness, RunOptions, sessions


def _report(accepted: int, refused: int, name: str = 'configuration_controller: control', now: float = 0.0,
            last_stamp: float = -math.inf, level=DiagnosticStatus.OK) -> DiagnosticArray:
    """A report as the configuration controller publishes it (``now``: its clock, s)."""
    values = {'state': 'idle', 'stamps_accepted': accepted, 'stamps_refused': refused,
              'last_stamp': f'{last_stamp:.9f}'}
    msg = DiagnosticArray(status=[
        DiagnosticStatus(name='sim_hardware: simulation', values=[KeyValue(key='stamps_accepted', value='9')]),
        DiagnosticStatus(name=name, level=level, values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])])
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(now), int(round(now % 1 * 1e9))
    return msg


def test_the_controller_is_ready_once_its_accepted_stamps_grow_without_refusals():
    r = ControllerReadiness()
    r.on_diagnostics(_report(0, 5))
    r.on_diagnostics(_report(0, 12))      # its clock has not started: every state refused
    assert not r.ready
    r.on_diagnostics(_report(4, 14))      # taking them, but still refusing some
    assert not r.ready
    r.on_diagnostics(_report(30, 14))
    assert r.ready
    r.on_diagnostics(_report(30, 20))     # readiness is kept: the trials' own checks take over
    assert r.ready


def test_one_report_of_a_recent_accepted_stamp_is_enough_unless_it_warns():
    r = ControllerReadiness(stale_timeout=0.5)
    r.on_diagnostics(_report(100, 3, now=12.0, last_stamp=10.0))      # the newest it took is 2 s old
    assert not r.ready
    r = ControllerReadiness(stale_timeout=0.5)
    r.on_diagnostics(_report(100, 3, now=12.0, last_stamp=11.99, level=DiagnosticStatus.WARN))
    assert not r.ready                                                 # refusing stamps right now
    r.on_diagnostics(_report(100, 3, now=13.0, last_stamp=12.99))
    assert r.ready


def test_a_controller_that_does_not_judge_stamps_is_ready_and_other_nodes_do_not_count():
    r = ControllerReadiness()
    r.on_diagnostics(DiagnosticArray(status=[DiagnosticStatus(name='x: control')]))   # no counts
    r.on_diagnostics(_report(0, 0))
    assert not r.ready                    # one report says nothing about change
    r.on_diagnostics(_report(0, 0))
    assert r.ready
    other = ControllerReadiness()
    for k in range(3):
        other.on_diagnostics(_report(10 * k, 0, name='sim_hardware: simulation'))
    assert not other.ready


def test_sessions_group_by_controller_and_give_each_positioning_trial_its_own(tmp_path: Path):
    opts = RunOptions('sine_tracking', None, None, 'sine_tracking', tmp_path, False)
    spec = make_spec('sine_tracking', 1, 5.0, ['exp1_w0.16', 'exp2_w0.16', 'exp1_w0.63'])
    ss = sessions(spec, opts)
    assert [[i for i, _ in s.items] for s in ss] == [[0, 1], [2]]    # Exp. 2 needs its pre-fill
    assert ss[1].controller['prefill_volume'] > 0 == ss[0].controller['prefill_volume']
    pos = make_spec('positioning', 3, seed=1)
    ps = sessions(pos, RunOptions('positioning', 3, 1, 'ball', tmp_path, False))
    assert [[i for i, _ in s.items] for s in ps] == [[0], [1], [2]]
    assert [s.log_dir for s in ps] == [tmp_path / 'logs' / f'trial{i}' for i in range(3)]


def test_a_positioning_scene_moves_the_ball_and_keeps_the_rest(tmp_path: Path):
    src = tmp_path / 'ball.yaml'
    src.write_text(yaml.safe_dump({'name': 'ball', 'objects': [
        {'type': 'sphere', 'radius': 0.02, 'effector_radius': 0.01, 'center': [0, 0, 0.5]},
        {'type': 'sphere', 'radius': 0.05, 'center': [1, 1, 1]}]}))
    assert ball_geometry(src) == (0.02, 0.01)
    out = yaml.safe_load(scene_with_ball(src, (0.1, 0.2, 0.3), tmp_path / 'scene.yaml').read_text())
    assert out['objects'][0]['center'] == [0.1, 0.2, 0.3] and out['objects'][0]['radius'] == 0.02
    assert out['objects'][1]['center'] == [1, 1, 1] and out['name'] == 'ball'
    bare = tmp_path / 'bare.yaml'
    bare.write_text(yaml.safe_dump({'name': 'bare'}))
    out = yaml.safe_load(scene_with_ball(bare, (0.0, 0.0, 0.4), tmp_path / 's2.yaml').read_text())
    assert out['objects'][0]['type'] == 'sphere' and out['objects'][0]['center'] == [0.0, 0.0, 0.4]
