"""System tests of ``softarm_experiment`` on the simulated graph (``kinematic`` scene).

Real parts end to end: the installed ``softarm_experiment`` executable starts sim_hardware,
state_estimator and configuration_controller as processes over Fast DDS (on this test's
domain), records a real rosbag2 MCAP bag, and reports from it. The bag is then opened with the
``mcap`` library's indexed reader and every message decoded with ``mcap-ros2-support``, using
only the definitions embedded in the bag.
"""
from __future__ import annotations

import json
import signal
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.system, pytest.mark.slow]

SUMMARY_FIELDS = ('experiment', 'trials', 'steady_state_error_mean', 'steady_state_error_std',
                  'sim_time_s', 'wall_time_s')


def _experiment(processes, executable, *args, name='softarm_experiment', **kw):
    return processes.start([str(executable('softarm_control', 'softarm_experiment')), *args], name=name, **kw)


def test_s_shape_end_to_end_then_report(processes, executable, tmp_path: Path):
    out = tmp_path / 'run'
    # real_time_factor 2 rather than the scene's "as fast as possible": on a shared machine an
    # unpaced simulator outruns the state estimator and the controller aborts on stale data
    proc = _experiment(processes, executable, 's_shape', '--trials', '2', '--scene', 'kinematic',
                       '--real-time-factor', '2', '--seed', '1', '--out', str(out), '--no-progress')
    rc = proc.popen.wait(timeout=150)
    log = proc.output()
    assert rc == 0, log[-4000:]
    assert 'paper' in log and '-0.11 ± 0.03' in log, log[-2000:]  # the table against the paper

    s = json.loads((out / 'summary.json').read_text())
    for key in SUMMARY_FIELDS:
        assert key in s, key
    assert s['experiment'] == 's_shape' and s['n_trials'] == 2 and s['n_succeeded'] == 2
    assert s['scene'] == 'kinematic' and s['seed'] == 1
    for tr in s['trials']:
        assert tr['success'] and tr['reason'] == 'reached'
        assert len(tr['steady_state_error']) == 4
        # the controller's own tolerance (0.25 1/m) bounds the steady-state error of a reached goal
        assert max(abs(e) for e in tr['steady_state_error'][1:]) < 0.5, tr
    assert s['recorder']['dropped'] == 0
    assert s['sim_time_s'] > 0 and s['wall_time_s'] > 0
    for p in ('s_shape_curvature.png', 's_shape_shape.png', 'trials.csv'):
        assert (out / p).stat().st_size > 200, p

    # the bag: rosbag2 metadata + an indexed MCAP that the mcap library reads and decodes
    import yaml
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from softarm_control.bag import read_messages

    meta = yaml.safe_load((out / 'bag' / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['storage_identifier'] == 'mcap' and meta['version'] == 9
    topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    for t in ('/arm/state', '/arm/reference', '/mocap/endpoints', '/cylinders/command', '/experiment/events',
              '/arm/shape/_action/status', '/arm/shape/_action/feedback'):
        assert topics.get(t, {}).get('message_count', 0) > 0, t
    assert topics['/mocap/endpoints']['topic_metadata']['offered_qos_profiles'][0]['reliability'] == 'best_effort'
    mcap_file = out / 'bag' / meta['relative_file_paths'][0]
    with open(mcap_file, 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == meta['message_count']
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        n_state = 0
        for schema, channel, message, decoded in reader.iter_decoded_messages(topics=['/arm/state']):
            assert len(decoded.curvature) == 4
            n_state += 1
    assert n_state == topics['/arm/state']['message_count']
    assert sum(1 for _ in read_messages(out / 'bag')) == meta['message_count']  # every message decodes
    # ... and rosbags decodes every message too, from the embedded definitions alone
    from softarm_control.bag import read_messages_rosbags

    assert sum(1 for _ in read_messages_rosbags(out / 'bag')) == meta['message_count']

    # report BAGDIR recomputes the same metrics from the recorded bag
    rep = tmp_path / 'report'
    p2 = processes.start([str(executable('softarm_control', 'softarm_experiment')), 'report',
                          str(out / 'bag'), '--out', str(rep)], name='report')
    assert p2.popen.wait(timeout=60) == 0, p2.output()[-3000:]
    s2 = json.loads((rep / 'summary.json').read_text())
    np.testing.assert_allclose(s2['steady_state_error_mean'], s['steady_state_error_mean'], atol=1e-12)
    assert (rep / 's_shape_shape.png').exists() and (rep / 's_shape_curvature.png').exists()


def test_ctrl_c_keeps_bag_and_partial_summary(processes, executable, tmp_path: Path):
    """Started as a shell starts a background job (SIGINT ignored), a SIGINT still stops it."""
    out = tmp_path / 'run'
    proc = _experiment(processes, executable, 'c_shape', '--trials', '5', '--scene', 'kinematic',
                       '--real-time-factor', '2', '--out', str(out), sigint_ignored=True)
    proc.wait_for_output(r'1/5', timeout=120)  # the progress bar: one trial done
    rc = processes.stop(proc, sig=signal.SIGINT, timeout=60)
    assert rc == 130, proc.output()[-3000:]
    s = json.loads((out / 'summary.json').read_text())
    assert s['interrupted'] is True and s['experiment'] == 'c_shape'
    assert 1 <= s['n_trials'] < 5  # the trials run so far, each with its outcome
    assert all('reason' in t for t in s['trials'])
    assert (out / 'bag' / 'metadata.yaml').exists()


def test_attach_to_a_running_bringup(processes, executable, tmp_path: Path):
    """``--attach``: the graph is softarm_bringup's (as on the hardware); the experiment only
    records and drives it, and leaves the arm hanging straight."""
    cfg = tmp_path / 'bringup.yaml'
    cfg.write_text(
        'modes:\n  sim:\n    use_sim_time: true\n    nodes:\n'
        '      - softarm_sim/sim_hardware\n      - softarm_perception/state_estimator\n'
        '      - softarm_control/configuration_controller\n'
        'parameters:\n  /**:\n    ros__parameters:\n      autostart: true\n')
    graph = processes.start([str(executable('softarm_control', 'softarm_bringup')), '--processes',
                             '--config', str(cfg), '--scene', 'kinematic', '--log-dir', str(tmp_path / 'graph'),
                             '--param', 'sim_hardware.real_time_factor:=2.0',
                             '--param', 'sim_hardware.lockstep:=true',
                             '--param', 'configuration_controller.allocation:=single',
                             '--param', 'configuration_controller.plane_angle:=0.0'], name='bringup')
    out = tmp_path / 'run'
    proc = _experiment(processes, executable, 's_shape', '--attach', '--trials', '1', '--out', str(out),
                       '--no-progress')
    rc = proc.popen.wait(timeout=150)
    assert rc == 0, proc.output()[-4000:]
    s = json.loads((out / 'summary.json').read_text())
    assert s['mode'] == 'attach' and s['n_trials'] == 1 and s['n_succeeded'] == 1, s['trials']
    assert s['sim_time_s'] > 0  # it followed the simulator's /clock
    assert max(abs(e) for e in s['trials'][0]['steady_state_error'][1:]) < 0.5
    assert processes.stop(graph, sig=signal.SIGINT, timeout=30) == 0, graph.output()[-3000:]


def test_c_shape_one_trial_against_the_paper(processes, executable, tmp_path: Path):
    """C shape (Fig. 26): paired allocation 45° each side; one trial reaches [-5, 5, 20].

    The bend lies between two channels, 45° out of the stage's sagittal plane: the experiment
    gives the estimator the controller's ``plane_angle`` (without it the arm looked 76 mm out of
    plane and the estimator lost the tip near 19.5 1/m)."""
    out = tmp_path / 'run'
    proc = _experiment(processes, executable, 'c_shape', '--trials', '1', '--scene', 'kinematic',
                       '--real-time-factor', '2', '--out', str(out), '--no-progress')
    rc = proc.popen.wait(timeout=120)
    log = proc.output()
    assert rc == 0, log[-4000:]
    assert '0.05 ± 0.09' in log, log[-2000:]  # the paper's segment-2 error next to ours
    s = json.loads((out / 'summary.json').read_text())
    assert s['experiment'] == 'c_shape' and s['n_succeeded'] == 1
    tr = s['trials'][0]
    assert tr['goal'] == [0.0, -5.0, 5.0, 20.0]
    assert max(abs(e) for e in tr['steady_state_error'][1:]) < 0.5, tr
