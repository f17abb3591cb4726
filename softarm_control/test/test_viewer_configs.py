"""The viewer configurations in docs/: the Foxglove layout and the RViz config parse, and every
topic and message path they name is one the recorder records, on a message that has it.
(test/test_visualization_system.py checks the same against a bag recorded by a real run.)"""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LAYOUT = ROOT / 'docs' / 'foxglove' / 'softarm_experiment.json'
RVIZ = ROOT / 'docs' / 'rviz' / 'softarm.rviz'
_PATH = re.compile(r'^(/[A-Za-z0-9_/]+?)\.([A-Za-z_][A-Za-z0-9_]*)\[(\d+)\]$')


def layout_panels(layout: dict) -> list[str]:
    """The panel ids of a Foxglove layout tree."""
    node = layout['layout']
    if isinstance(node, str):
        return [node]
    out, stack = [], [node]
    while stack:
        n = stack.pop()
        for k in ('first', 'second'):
            (out.append if isinstance(n[k], str) else stack.append)(n[k])
    return out


def layout_topics(layout: dict) -> tuple[set[str], list[tuple[str, str, int]]]:
    """(topics the layout shows, [(topic, field, index)] of its plot paths)."""
    topics, paths = set(), []
    for pid, cfg in layout['configById'].items():
        topics |= set(cfg.get('topics', {}))
        if cfg.get('topicToRender'):
            topics.add(cfg['topicToRender'])
        for p in cfg.get('paths', []):
            m = _PATH.match(p['value'])
            assert m, f'{pid}: unexpected message path {p["value"]!r}'
            topics.add(m.group(1))
            paths.append((m.group(1), m.group(2), int(m.group(3))))
    return topics, paths


def test_foxglove_layout_parses_and_has_the_panels():
    layout = json.loads(LAYOUT.read_text())
    panels = layout_panels(layout)
    assert set(panels) == set(layout['configById'])          # every panel placed has a config
    kinds = sorted(p.split('!')[0] for p in panels)
    assert kinds.count('3D') == 1 and kinds.count('Plot') == 5 and 'DiagnosticSummary' in kinds
    assert layout['configById']['3D!arm']['followTf'] == 'arm_base'
    topics, paths = layout_topics(layout)
    assert topics == {'/arm/markers', '/arm/reference', '/arm/state', '/cylinders/state', '/diagnostics'}
    # kappa_target against kappa_measured for each of the 4 segments, and the 16 cylinders
    assert sorted(i for t, f, i in paths if t == '/arm/reference') == [0, 1, 2, 3]
    assert sorted(i for t, f, i in paths if t == '/arm/state') == [0, 1, 2, 3]
    assert sorted(i for t, f, i in paths if t == '/cylinders/state') == list(range(16))


def test_layout_topics_are_recorded_and_its_paths_exist_on_their_messages():
    from softarm_msgs.msg import ArmState, CylinderState

    from softarm_control.recorder import DEFAULT_TOPICS

    recorded = {t if t.startswith('/') else '/' + t for t in DEFAULT_TOPICS}
    topics, paths = layout_topics(json.loads(LAYOUT.read_text()))
    assert topics <= recorded, topics - recorded
    types = {'/arm/reference': ArmState, '/arm/state': ArmState, '/cylinders/state': CylinderState}
    for topic, fieldname, _ in paths:
        assert fieldname in types[topic].get_fields_and_field_types(), (topic, fieldname)


def test_rviz_config_shows_the_markers_in_arm_base():
    yaml = pytest.importorskip('yaml')
    cfg = yaml.safe_load(RVIZ.read_text())
    vm = cfg['Visualization Manager']
    assert vm['Global Options']['Fixed Frame'] == 'arm_base'
    displays = {d['Class']: d for d in vm['Displays']}
    markers = displays['rviz_default_plugins/MarkerArray']
    assert markers['Topic']['Value'] == '/arm/markers' and markers['Enabled']
    assert set(markers['Namespaces']) == {'measured', 'reference', 'goal', 'mocap', 'target', 'reached', 'scene'}
