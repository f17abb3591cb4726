"""System test of what a user sees of an experiment: the terminal, the markers, the bag readers.

The installed ``softarm_experiment`` runs one S-shape trial on the simulated graph (processes
over Fast DDS on this test's domain, ``arm_visualizer`` among them), with its progress bar on.
Checked: stderr as a terminal shows it (the bar on lines of its own, the bringup's lines whole,
no library warning); ``arm/markers`` in the bag at the viewer rate with the measured tip at the
end of the measured arm; every topic of the bag decoded by rosbags, by our reader and (all but
the actions' ``_action/feedback``) by the stock ``mcap_ros2`` decoder; the Foxglove layout's
topics and message paths present in the bag.
"""
from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.system, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
BAR = re.compile(r'^s_shape: +\d+%\|.*\| \d/1 \[.*\]$')
WARNING = re.compile(r'warning|ignoring fixed|deprecat', re.IGNORECASE)


def terminal_problems(stderr: str) -> list[str]:
    """What is wrong with an experiment's stderr as a terminal shows it: lines that mix the
    progress bar with other text, and library warnings."""
    from softarm_control.experiments.terminal import visible_lines

    problems = []
    for line in visible_lines(stderr):
        if '%|' in line and not BAR.match(line):
            problems.append(f'bar and text on one line: {line!r}')
        elif WARNING.search(line):
            problems.append(f'warning: {line!r}')
    return problems


def test_terminal_rules_on_the_old_output_shape():
    """The check itself: the bar with a bringup line inside it (as the runner printed before its
    stderr went above the bar) and matplotlib's warning are both caught."""
    old = ('\rs_shape:   0%|          | 0/1 [00:00<?, ?trial/s, starting the simulated graph]'
           '[softarm_bringup] started softarm_sim/sim_hardware (pid 15376)\n'
           'Ignoring fixed x limits to fulfill fixed data aspect with adjustable data limits.\n')
    assert len(terminal_problems(old)) == 2


def test_an_experiment_as_the_user_sees_it(processes, executable, tmp_path: Path):
    out = tmp_path / 'run'
    err = tmp_path / 'stderr.txt'
    cmd = [str(executable('softarm_control', 'softarm_experiment')), 's_shape', '--trials', '1',
           '--scene', 'kinematic', '--real-time-factor', '2', '--seed', '1', '--out', str(out)]
    proc = processes.start(['bash', '-c', f'exec {shlex.join(cmd)} 2>{shlex.quote(str(err))}'], name='experiment')
    rc = proc.popen.wait(timeout=180)
    stderr = err.read_bytes().decode()       # bytes: keep the bar's carriage returns
    assert rc == 0, proc.output()[-3000:] + stderr[-3000:]

    # the terminal
    assert terminal_problems(stderr) == []
    from softarm_control.experiments.terminal import visible_lines

    lines = visible_lines(stderr)
    assert sum(ln.startswith('[softarm_bringup] started softarm_') for ln in lines) >= 4
    assert any(BAR.match(ln) and '1/1' in ln for ln in lines)
    assert 'steady-state' in proc.output() and (out / 's_shape_markers.png').stat().st_size > 5000

    # the markers in the bag
    from softarm.arm import ArmSpec
    from softarm_control.bag import read_messages, read_messages_rosbags
    from softarm_control.marker_geometry import passive_for, segment_backbones

    s = json.loads((out / 'summary.json').read_text())
    markers = [m for m in read_messages(out / 'bag', topics=['/arm/markers'])]
    stamps = np.array([m.msg.markers[0].header.stamp.sec + 1e-9 * m.msg.markers[0].header.stamp.nanosec
                       for m in markers if m.msg.markers])
    span = stamps.max() - stamps.min()
    assert span > 5.0 and 20.0 < len(stamps) / span < 40.0, (len(stamps), span)     # ~30 Hz of graph time
    last = markers[-1].msg
    measured = sorted((m for m in last.markers if m.ns == 'measured'), key=lambda m: m.id)
    assert len(measured) == 4 and all(m.header.frame_id == 'arm_base' for m in measured)
    state = [m.msg for m in read_messages(out / 'bag', topics=['/arm/state'])][-1]
    spec = ArmSpec.default()
    want = segment_backbones(state.curvature, state.length, state.gamma,
                             passive_for(state.length, spec.lengths, spec.passive_lengths))[-1][-1]
    tip = measured[-1].points[-1]
    # the markers are drawn from a state at most 1/30 s of graph time older than the last one
    assert np.linalg.norm(np.array([tip.x, tip.y, tip.z]) - want) < 0.01

    # every topic decodes: rosbags and ours all of them, stock mcap_ros2 all but action feedback
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    ours = {}
    for m in read_messages(out / 'bag'):
        ours[m.topic] = ours.get(m.topic, 0) + 1
    assert sum(1 for _ in read_messages_rosbags(out / 'bag')) == sum(ours.values())
    plain = sorted(t for t in ours if not t.endswith('/_action/feedback'))
    stock = {}
    with open(next((out / 'bag').glob('*.mcap')), 'rb') as fh:
        for _, ch, _, _ in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=plain):
            stock[ch.topic] = stock.get(ch.topic, 0) + 1
    assert stock == {t: ours[t] for t in plain}
    for t in ('/arm/markers', '/arm/shape/goal', '/arm/shape/result', '/arm/state', '/arm/reference'):
        assert ours.get(t, 0) > 0, (t, sorted(ours))
    assert s['recorder']['dropped'] == 0

    # the Foxglove layout's topics and message paths exist in this bag
    layout = json.loads((ROOT / 'docs' / 'foxglove' / 'softarm_experiment.json').read_text())
    newest = {}
    for m in read_messages(out / 'bag', topics=['/arm/state', '/arm/reference', '/cylinders/state']):
        newest[m.topic] = m.msg
    for pid, cfg in layout['configById'].items():
        for topic in list(cfg.get('topics', {})) + ([cfg['topicToRender']] if 'topicToRender' in cfg else []):
            assert ours.get(topic, 0) > 0, (pid, topic)
        for p in cfg.get('paths', []):
            topic, fieldname, index = re.match(r'^(/[\w/]+?)\.(\w+)\[(\d+)\]$', p['value']).groups()
            assert len(getattr(newest[topic], fieldname)) > int(index), p['value']
