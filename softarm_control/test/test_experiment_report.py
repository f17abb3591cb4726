"""The report path (metrics, summary, CSV, plots, table) on bags written by the real BagWriter.

No graph here: the bag is synthesised with known errors so that the numbers can be checked
exactly; the end-to-end run on the simulated graph is in test/test_experiment_system.py.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from softarm_control.bag import BagWriter, make_qos
from softarm_control.experiments.cli import main as experiment_main
from softarm_control.experiments.definitions import make_spec

OFFSET = np.array([0.0, -0.1, 0.05, 0.2])  # injected steady-state error per segment, 1/m


def _write_run(path: Path, n_trials: int = 3, with_events: bool = True, interrupted: bool = False,
               close: bool = True, offset: np.ndarray = OFFSET):
    from action_msgs.msg import GoalStatus, GoalStatusArray
    from softarm_msgs.msg import ArmState
    from std_msgs.msg import String

    spec = make_spec('s_shape', n_trials)
    goal = np.array(spec.shape_trials[0].goal)
    w = BagWriter(path)
    for topic, typ in (('/experiment/events', 'std_msgs/msg/String'), ('/arm/state', 'softarm_msgs/msg/ArmState'),
                       ('/arm/reference', 'softarm_msgs/msg/ArmState'),
                       ('/arm/shape/_action/status', 'action_msgs/msg/GoalStatusArray')):
        w.add_topic(topic, typ, [make_qos(True, False)])
    wall0 = 1_000.0  # receive-time base, s (the recorder's wall clock)
    sim = 0.0        # graph time restarts at 0: receive time and header stamps differ on purpose

    def ev(kind, t, **f):
        msg = String(data=json.dumps({'event': kind, 't': t, 'wall': wall0 + t, **f}))
        w.write_message('/experiment/events', int((wall0 + t) * 1e9), msg)

    def state(topic, t, k):
        m = ArmState(curvature=[float(x) for x in k], length=[0.115, 0.105, 0.095, 0.071], valid=True)
        m.header.stamp.sec, m.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))
        w.write_message(topic, int((wall0 + t) * 1e9 + 1000), m)

    if with_events:
        ev('experiment', sim, spec=spec.to_dict(), scene='kinematic', seed=3, mode='sim')
    t = 0.1
    for i in range(n_trials):
        t0 = t
        if with_events:
            ev('trial_start', t0, trial=i, label='S', goal=goal.tolist(), active=[False, True, True, True])
        st = GoalStatusArray()
        gs = GoalStatus(status=2)
        gs.goal_info.goal_id.uuid = [i + 1] * 16
        gs.goal_info.stamp.sec, gs.goal_info.stamp.nanosec = int(t0), int(round((t0 % 1) * 1e9))
        st.status_list = [gs]
        w.write_message('/arm/shape/_action/status', int((wall0 + t0) * 1e9), st)
        for k in range(300):  # 10 s at 30 Hz: ramp over 5 s, then hold
            tt = t0 + k / 30.0
            frac = min(1.0, (k / 30.0) / 5.0)
            state('/arm/reference', tt, goal * frac)
            state('/arm/state', tt, goal * frac + offset * (i + 1) / 2 * (frac >= 1.0))
        t = t0 + 300 / 30.0
        gs.status = 4
        w.write_message('/arm/shape/_action/status', int((wall0 + t) * 1e9), st)
        if with_events and not (interrupted and i == n_trials - 1):
            ev('trial_end', t, trial=i, success=True, reason='reached')
        t += 0.5
        w.flush()
    if with_events and not interrupted:
        ev('end', t, interrupted=False, sim_time_s=t)
    if close:
        w.close()
    else:
        w.flush()      # the writer is then killed: no summary, no footer
    return spec


def test_report_recomputes_metrics_plots_and_table(tmp_path: Path, capsys):
    bag = tmp_path / 'run' / 'bag'
    bag.parent.mkdir()
    _write_run(bag, n_trials=3)
    assert experiment_main(['report', str(bag), '--out', str(tmp_path / 'rep')]) == 0
    out = tmp_path / 'rep'
    s = json.loads((out / 'summary.json').read_text())
    for key in ('experiment', 'trials', 'steady_state_error_mean', 'steady_state_error_std',
                'sim_time_s', 'wall_time_s'):
        assert key in s, key
    assert s['experiment'] == 's_shape' and s['n_trials'] == 3 and s['n_succeeded'] == 3
    assert s['scene'] == 'kinematic' and s['seed'] == 3
    assert s['active_segments'] == [2, 3, 4]
    # trial i has error OFFSET * (i+1)/2: mean over trials = OFFSET, std = OFFSET/2 (ddof 1)
    np.testing.assert_allclose(s['steady_state_error_mean'], OFFSET, atol=1e-9)
    np.testing.assert_allclose(s['steady_state_error_std'], np.abs(OFFSET) / 2, atol=1e-9)
    for i, tr in enumerate(s['trials']):
        assert tr['success'] and len(tr['steady_state_error']) == 4
        np.testing.assert_allclose(tr['steady_state_error'], OFFSET * (i + 1) / 2, atol=1e-9)
    assert s['paper']['steady_state_error'][0] == [-0.11, 0.03]
    rows = list(csv.DictReader(open(out / 'trials.csv')))
    assert len(rows) == 3 and float(rows[2]['steady_state_error_4']) == pytest.approx(0.3)
    for p in ('s_shape_curvature.png', 's_shape_shape.png'):
        assert (out / p).stat().st_size > 5000
    text = capsys.readouterr().out
    assert '-0.11 ± 0.03' in text and '+0.20 ± 0.10' in text and '3/3' in text


def test_report_without_events_splits_by_action_status(tmp_path: Path):
    bag = tmp_path / 'bag'
    _write_run(bag, n_trials=2, with_events=False)
    assert experiment_main(['report', str(bag), '--out', str(tmp_path / 'rep')]) == 0
    s = json.loads((tmp_path / 'rep' / 'summary.json').read_text())
    assert s['source'] == 'action_status' and s['n_trials'] == 2
    assert s['experiment'] == 's_shape'  # recognised by its goal
    np.testing.assert_allclose(s['trials'][0]['goal'], [0, 5, -10, 20], atol=1e-9)


def test_report_marks_an_interrupted_run_partial(tmp_path: Path):
    bag = tmp_path / 'bag'
    _write_run(bag, n_trials=2, interrupted=True)
    assert experiment_main(['report', str(bag), '--out', str(tmp_path / 'rep')]) == 0
    s = json.loads((tmp_path / 'rep' / 'summary.json').read_text())
    assert s['interrupted'] is True
    assert [t['success'] for t in s['trials']] == [True, False]
    assert 'interrupted' in s['trials'][1]['reason']


def test_bad_input_fails_at_once(tmp_path: Path, capsys):
    assert experiment_main(['no_such_experiment']) == 2
    assert 'unknown experiment' in capsys.readouterr().err
    assert experiment_main(['s_shape', '--scene', 'no_such_scene', '--out', str(tmp_path / 'x')]) == 2
    assert 'unknown scene' in capsys.readouterr().err
    ro = tmp_path / 'ro'
    ro.mkdir()
    ro.chmod(0o500)
    try:
        import os
        if os.access(ro, os.W_OK):  # running as root: use a path under a regular file instead
            target = tmp_path / 'file'
            target.write_text('')
            bad = target / 'out'
        else:
            bad = ro / 'out'
        assert experiment_main(['s_shape', '--scene', 'kinematic', '--out', str(bad)]) == 2
        assert 'cannot be written' in capsys.readouterr().err
    finally:
        ro.chmod(0o700)
    assert experiment_main(['s_shape', '--trial-timeout', '0', '--out', str(tmp_path / 's')]) == 2
    assert '--trial-timeout must be > 0' in capsys.readouterr().err
    # positioning refuses what it cannot do instead of ignoring it
    for argv, why in ((['--duration', '5'], 'does not take --duration'),
                      (['--real-time-factor', '2', '--conditions', 'a'],
                       'does not take --real-time-factor, --conditions'),
                      (['--trials', '0'], '--trials must be >= 1'),
                      (['--scene', 'moon'], "unknown scene 'moon'")):
        assert experiment_main(['positioning', *argv, '--out', str(tmp_path / 'pos')]) == 2, argv
        assert why in capsys.readouterr().err, argv
    assert experiment_main(['report', str(tmp_path / 'missing')]) == 2


def test_report_reads_a_truncated_bag_and_says_so(tmp_path: Path, capsys):
    """A recorder killed mid-chunk leaves a file cut inside a record; the report uses every
    trial flushed before the cut, counts what it read and says the bag was truncated."""
    bag = tmp_path / 'bag'
    _write_run(bag, n_trials=3, close=False)
    mcap = bag / 'bag.mcap'
    data = mcap.read_bytes()
    meta_count = json.loads(json.dumps(__import__('yaml').safe_load((bag / 'metadata.yaml').read_text())))[
        'rosbag2_bagfile_information']['message_count']
    mcap.write_bytes(data[:len(data) - 1000])       # into the last trial's chunk
    assert experiment_main(['report', str(bag), '--out', str(tmp_path / 'rep')]) == 0
    s = json.loads((tmp_path / 'rep' / 'summary.json').read_text())
    contents = s['bag_contents']
    assert contents['truncated'] is True and contents['cut_bytes'] > 0
    assert contents['metadata_message_count'] == meta_count
    assert 0 < contents['message_count'] < meta_count
    assert contents['message_count'] == sum(contents['message_counts'].values())
    assert [t['success'] for t in s['trials']][:2] == [True, True]     # the flushed trials
    np.testing.assert_allclose(s['trials'][0]['steady_state_error'], OFFSET / 2, atol=1e-9)
    assert 'bag TRUNCATED' in capsys.readouterr().out


def _dark_pixels_in_axes(png: Path) -> int:
    """Pixels of the plot area darker than mid-grey (the black and grey lines, not the red)."""
    import matplotlib.image as mpimg

    img = mpimg.imread(png)[..., :3]
    h, w, _ = img.shape
    inner = img[int(0.15 * h):int(0.85 * h), int(0.25 * w):int(0.9 * w)]   # inside the axes box
    grey = (inner.max(axis=-1) < 0.55) & (np.ptp(inner, axis=-1) < 0.08)
    return int(grey.sum())


@pytest.mark.parametrize('base_kappa', [0.0, -2.0], ids=['straight base', 'base bent as measured in sim'])
def test_shape_plot_draws_no_warning_and_shows_the_measured_backbone(tmp_path: Path, caplog, base_kappa):
    """matplotlib logged "Ignoring fixed x limits to fulfill fixed data aspect" for shape plots
    wider than tall (its logger, not Python warnings), and the measured backbone (a thin black
    line) was hidden under the red reference."""
    import logging
    import warnings

    from softarm_control.experiments import metrics, plots

    bag = tmp_path / 'bag'
    _write_run(bag, n_trials=1, offset=np.array([base_kappa, -0.1, 0.05, 0.2]))
    run = metrics.load_run(bag)
    with warnings.catch_warnings(record=True) as caught, caplog.at_level(logging.INFO, logger='matplotlib'):
        warnings.simplefilter('always')
        png = plots.plot_shape(run, tmp_path / 'shape.png')
    assert [str(w.message) for w in caught] == []
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING] == []
    # the backbone is ~0.45 m long on a ~0.5 m wide plot: a band of several pixels along it
    assert _dark_pixels_in_axes(png) > 1500, _dark_pixels_in_axes(png)


def test_sine_tracking_table_has_no_steady_state_rows():
    """sine_tracking printed a steady-state table with one row "4, 0.0, —, —" and a success
    row "2/2 —/—" above its RMS table: a sine has no steady state and the paper no count."""
    from softarm_control.experiments.report import table

    summary = {'experiment': 'sine_tracking', 'n_trials': 2, 'n_succeeded': 2, 'mode': 'sim',
               'scene': 'sine_tracking', 'active_segments': [4],
               'steady_state_error_mean': None, 'steady_state_error_std': None,
               'paper': {'citation': 'Marchese & Rus 2016, Sec. 6.2.3 and Fig. 24', 'rms_tracking_error': None},
               'rms_tracking_error': {'exp1_w0.63': [0.02, 0.07, 0.43, 1.18], 'exp2_w0.63': [0.02, 0.07, 0.42, 0.92]},
               'trials': [{'index': i, 'success': True, 'goal': [0.0] * 4,
                           'condition': {'label': lab, 'segment': 3}} for i, lab in enumerate(('exp1_w0.63', 'exp2_w0.63'))],
               'sim_time_s': 40.0, 'wall_time_s': 50.0}
    text = table(summary)
    assert 'steady-state' not in text and '—' not in text and 'success ' not in text
    assert 'exp1_w0.63: segment 4: 1.18' in text and 'exp2_w0.63: segment 4: 0.92' in text
    assert 'sine_tracking: 2/2 trials succeeded' in text and 'Fig. 24' in text
