"""``softarm_experiment pipe_insertion`` end to end on a short pipe: the graph, the bag, the
metrics from the bag, the Fig. 21 plot; and its refusals of options it does not take."""
from __future__ import annotations

import json

import pytest
import yaml

from softarm_control.experiments.cli import main
from softarm_control.experiments.pipe_insertion import PipeInsertionSpec, run

SHORT = {
    'name': 'short_pipe', 'arm': 'default',
    'time': {'physics_rate': 500.0, 'real_time_factor': 3.0, 'state_rate': 50.0},
    'pneumatics': {'mode': 'static'}, 'mechanics': {'mode': 'kinematic', 'gravity': 0.0},
    'mocap': {'rate': 25.0},
    'stage': {'max_speed': 0.6912, 'min_angle': -20.0, 'max_angle': 20.0},
    'linear_stage': {'max_speed': 0.05, 'max_acceleration': 0.5, 'max_position': 0.45},
    'pipe': {'inside_diameter': 0.05, 'entry_depth': 0.51,
             'segments': [{'curvature': 15.2, 'length': 0.1033, 'plane': 0.0}]},
    'rod': {'friction': 0.3},
}


@pytest.mark.system
def test_two_short_insertions_pass_and_are_measured_from_the_bag(tmp_path):
    scene = tmp_path / 'short.yaml'
    scene.write_text(yaml.safe_dump(SHORT))
    out = tmp_path / 'out'
    out.mkdir()
    status = run(PipeInsertionSpec(trials=2, depth=0.2, revolutions=0.5), str(scene), out, 3.0)
    summary = json.loads((out / 'summary.json').read_text())
    assert status == 0, summary
    assert summary['n'] == 2 and summary['passes'] == 2
    for t in summary['trials']:
        assert t['reason'] == 'exited' and 0.0 < t['peak_force_N'] < 20.0
        assert 0.0 < t['time_to_exit_s'] < 0.2 / 0.012 and t['final_depth_m'] == pytest.approx(0.2, abs=1e-4)
    assert (out / 'pipe_insertion_fig21.png').stat().st_size > 10_000
    assert len((out / 'trials.csv').read_text().splitlines()) == 3


@pytest.mark.parametrize('args, why', [
    (['pipe_insertion', '--attach'], 'pipe_insertion does not take --attach'),
    (['pipe_insertion', '--trials', '0'], '--trials must be >= 1'),
    (['pipe_insertion', '--scene', 'nowhere.yaml'], 'does not exist'),
    (['s_shape', '--no-rotation'], '--no-rotation is for pipe_insertion only'),
])
def test_options_it_does_not_take_are_refused(args, why, capsys, tmp_path):
    assert main(args + ['--out', str(tmp_path / 'o')]) == 2
    assert why in capsys.readouterr().err
