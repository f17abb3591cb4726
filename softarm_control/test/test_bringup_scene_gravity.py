"""The sim graph's positioner plans against the gravity of the scene the simulator runs."""
from __future__ import annotations

from softarm_control.bringup import GraphConfig, scene_gravity


def test_scene_gravity_reads_the_scene():
    assert scene_gravity('kinematic') == 0.0            # mechanics.mode kinematic: no gravity
    assert scene_gravity('hanging') == 9.80665
    assert scene_gravity(None) is None and scene_gravity('/no/such/scene.yaml') is None


def test_the_positioner_gets_the_scenes_gravity_unless_told_otherwise():
    assert GraphConfig.load(None, 'sim', scene='kinematic').parameters['positioner'] == {
        'ros__parameters': {'gravity': 0.0}}
    told = GraphConfig.load(None, 'sim', scene='kinematic', overrides={'positioner': {'gravity': 3.0}})
    assert told.parameters['positioner']['ros__parameters']['gravity'] == 3.0
    assert GraphConfig.load(None, 'sim').parameters['positioner']['ros__parameters']['gravity'] == 9.80665


def test_a_graph_without_the_simulator_keeps_the_positioner_s_default():
    hw = GraphConfig.load(None, 'hardware')     # the global config names a scene for sim_hardware
    assert 'gravity' not in hw.parameters.get('positioner', {}).get('ros__parameters', {})
