"""Sine tracking (Fig. 24) end to end in a short form, and its options' validation.

Real parts: the installed ``softarm_experiment`` starts sim_hardware (``sine_tracking`` scene:
the hanging arm with bistable channels), state_estimator and configuration_controller as
processes over DDS, streams the sine as preempting ``arm/shape`` goals, records the bag and
reports from it. Two conditions for 10 s each (one period of the fast wave; Experiment 2 needs
its own graph for the pre-fill, so the second session's restarted clock is covered too) keep
it short; the full experiment is ``softarm_experiment sine_tracking`` (bench/results/experiments).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from softarm_control.experiments.cli import main as experiment_main
from softarm_control.experiments.definitions import make_spec

CONDITIONS = ['exp1_w0.63', 'exp2_w0.63']
DURATION = 10.0


def _wave_rms(cond) -> float:
    """RMS of the reference itself over the condition: what an arm that does not move scores."""
    t = np.linspace(0.0, cond.duration, 10001)
    return float(np.sqrt(np.mean(np.square(cond.reference(t)))))


@pytest.mark.system
@pytest.mark.slow
def test_short_sine_tracking_end_to_end(processes, executable, tmp_path: Path):
    out = tmp_path / 'run'
    proc = processes.start([str(executable('softarm_control', 'softarm_experiment')), 'sine_tracking',
                            '--conditions', ','.join(CONDITIONS), '--duration', str(DURATION), '--seed', '1',
                            '--out', str(out), '--no-progress'], name='softarm_experiment')
    rc = proc.popen.wait(timeout=150)
    log = proc.output()
    assert rc == 0, log[-4000:]
    s = json.loads((out / 'summary.json').read_text())
    n = len(CONDITIONS)
    assert s['experiment'] == 'sine_tracking' and s['n_trials'] == n and s['n_succeeded'] == n, s['trials']
    assert s['condition_duration_s'] == DURATION and s['conditions'] == CONDITIONS
    assert s['sim_time_s'] == pytest.approx(n * DURATION, rel=0.5)  # each session timed on its own clock
    conds = make_spec('sine_tracking', 1, DURATION, CONDITIONS).sine_conditions
    for tr, cond in zip(s['trials'], conds):
        label = cond.label
        assert f'{label}: segment 4:' in log, log[-2000:]  # the table
        assert tr['label'] == label and tr['condition']['duration'] == DURATION
        assert tr['duration_s'] == pytest.approx(DURATION, abs=1.0)
        assert tr['samples'] > 20 * DURATION  # arm/state at 50 Hz
        still = _wave_rms(cond)  # ~5.3 1/m: the arm not tracking at all
        rms = s['rms_tracking_error'][label]
        assert len(rms) == 4 and all(math.isfinite(r) for r in rms), rms
        assert tr['rms_tracking_error'] == pytest.approx(rms)
        # the tracked tip segment: well below the wave's own RMS (2026-12-17: 1.2-1.5 1/m, most
        # of it the bistable channels snapping at the zero crossings); the others are held at 0
        assert rms[cond.segment] < 0.4 * still, (label, rms, still)
        assert max(rms[:cond.segment]) < 0.2 * still, (label, rms)
    # counted, never silent; 2 of 10 runs on a loaded 2-core machine lost 1 of ~6500 (the
    # recorder's own tests cover its loss accounting): not this test's subject
    assert s['recorder']['dropped'] <= 1e-3 * s['recorder']['written'], s['recorder']


@pytest.mark.parametrize('args, text', [
    (['--duration', '0'], '--duration must be a finite number of seconds > 0'),
    (['--duration', '-3'], '--duration must be a finite number of seconds > 0'),
    (['--duration', 'nan'], '--duration must be a finite number of seconds > 0'),
    (['--conditions', 'exp4_w0.16'], 'unknown condition(s) exp4_w0.16; choose from exp1_w0.16'),
    (['--conditions', ','], 'unknown condition(s) (none given)'),
])
def test_bad_sine_options_fail_at_once(args, text, tmp_path: Path, capsys):
    assert experiment_main(['sine_tracking', *args, '--out', str(tmp_path / 'x')]) == 2
    assert text in capsys.readouterr().err
    assert not (tmp_path / 'x').exists()  # nothing started, nothing written


def test_sine_options_are_for_sine_tracking_only(tmp_path: Path, capsys):
    assert experiment_main(['s_shape', '--duration', '5', '--out', str(tmp_path / 'x')]) == 2
    assert '--duration applies to sine_tracking only' in capsys.readouterr().err


def test_duration_and_conditions_shape_the_spec():
    full = make_spec('sine_tracking', 2)
    assert full.meta == {'condition_duration_s': None, 'conditions': [c.label for c in full.sine_conditions][::2]}
    assert [c.duration for c in full.sine_conditions[::2]] == pytest.approx(
        [2 * math.pi / 0.16, 20.0, 2 * math.pi / 0.16, 20.0, 4 * math.pi / 0.16, 20.0 + 2 * math.pi / 0.16])
    short = make_spec('sine_tracking', 2, 3.0, ['exp3_w0.63', 'exp1_w0.16'])
    assert [c.label for c in short.sine_conditions] == ['exp1_w0.16'] * 2 + ['exp3_w0.63'] * 2
    assert all(c.duration == 3.0 for c in short.sine_conditions)
    assert short.meta == {'condition_duration_s': 3.0, 'conditions': ['exp1_w0.16', 'exp3_w0.63']}
    # the spec round-trips through the bag's event stream with its options
    from softarm_control.experiments.definitions import ExperimentSpec

    assert ExperimentSpec.from_dict(json.loads(json.dumps(short.to_dict()))).meta == short.meta


def test_sine_rate_and_peaks_match_the_reference():
    for cond in make_spec('sine_tracking').sine_conditions:
        t = np.linspace(0.05, cond.duration - 0.05, 20001)
        h = 1e-6
        fd = (cond.reference(t + h) - cond.reference(t - h)) / (2 * h)
        away = np.abs(t - cond.offset_ramp) > 1e-3  # not across the ramp's corner
        np.testing.assert_allclose(cond.rate(t)[away], fd[away], atol=1e-6)
        assert np.max(np.abs(cond.rate(t))) <= cond.peak_rate * (1 + 1e-12)
        k2 = (cond.reference(t + 1e-4) - 2 * cond.reference(t) + cond.reference(t - 1e-4)) / 1e-8
        assert np.max(np.abs(k2[np.abs(t - cond.offset_ramp) > 1e-3])) <= cond.peak_acceleration * 1.001 + 1e-3
