"""sim_hardware with a pipe scene, in this process over rclpy: stage/translate moves the base into
a short bent pipe, stage/force reads the contact forces, sim/pipe_truth says when the tip is out;
targets beyond the travel are refused naming it, stage/linear_stop latches; malformed pipe
scenes are refused naming the field."""
from __future__ import annotations

import math

import pytest
import rclpy
import yaml
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.action import ActionClient
from rclpy.parameter import Parameter
from softarm_msgs.action import TranslateStage
from softarm_msgs.msg import LinearStageState, PipeTruth
from std_srvs.srv import Trigger

from softarm_ros.executors import MultiThreadedExecutor
from softarm_sim.models.scene import SceneError, parse_scene
from softarm_sim.sim_hardware import make_node

from conftest import wait_until

#: one 90 degree bend of the paper's curvature, the mouth 1 cm below the hanging arm's tip
SHORT_PIPE = {
    'name': 'short_pipe', 'arm': 'default',
    'time': {'physics_rate': 500.0, 'real_time_factor': 2.0, 'state_rate': 25.0},
    'pneumatics': {'mode': 'static'}, 'mechanics': {'mode': 'kinematic', 'gravity': 0.0},
    'mocap': {'rate': 25.0},
    'stage': {'max_speed': 0.6912, 'min_angle': -20.0, 'max_angle': 20.0},
    'linear_stage': {'max_speed': 0.05, 'max_acceleration': 0.5, 'max_position': 0.3},
    'pipe': {'inside_diameter': 0.05, 'entry_depth': 0.51,
             'segments': [{'curvature': 15.2, 'length': 0.1033, 'plane': 0.0}]},
    'rod': {'friction': 0.3},
}


@pytest.fixture
def pipe_sim(rclpy_context, tmp_path):
    path = tmp_path / 'short_pipe.yaml'
    path.write_text(yaml.safe_dump(SHORT_PIPE))
    node = make_node(context=rclpy_context, parameter_overrides=[Parameter('scene', value=str(path))])
    peer = rclpy.create_node('peer', context=rclpy_context)
    ex = MultiThreadedExecutor(num_threads=2, context=rclpy_context)
    ex.add_node(node)
    ex.add_node(peer)
    got = {'force': [], 'truth': [], 'linear': []}
    peer.create_subscription(WrenchStamped, 'stage/force', got['force'].append, 10)
    peer.create_subscription(PipeTruth, 'sim/pipe_truth', got['truth'].append, 10)
    peer.create_subscription(LinearStageState, 'stage/linear_state', got['linear'].append, 10)
    client = ActionClient(peer, TranslateStage, 'stage/translate')

    def wait(pred, timeout=30.0, what='condition'):
        wait_until(pred, timeout, lambda: ex.spin_once(timeout_sec=0.01), what)
    try:
        wait(lambda: got['truth'] and got['linear'], what='first pipe truth and linear state')
        yield node, peer, client, got, wait
    finally:
        ex.shutdown()
        node.destroy_node()
        peer.destroy_node()


def _goal(client, wait, position, max_speed=0.0):
    assert client.wait_for_server(timeout_sec=10.0)
    fut = client.send_goal_async(TranslateStage.Goal(position=position, max_speed=max_speed))
    wait(fut.done, what='goal response')
    return fut.result()


def _call(peer, wait, name):
    cli = peer.create_client(Trigger, name)
    assert cli.wait_for_service(timeout_sec=10.0)
    fut = cli.call_async(Trigger.Request())
    wait(fut.done, what=name)
    return fut.result()


def test_translate_pushes_the_arm_through_the_bend_and_the_load_cell_reads_it(pipe_sim):
    node, peer, client, got, wait = pipe_sim
    assert got['truth'][-1].tip_arc < 0 and not got['truth'][-1].entered
    gh = _goal(client, wait, 0.16, max_speed=0.03)
    res = gh.get_result_async()
    wait(res.done, timeout=60.0, what='the insertion to 16 cm')
    r = res.result()
    assert r.status == GoalStatus.STATUS_SUCCEEDED and abs(r.result.position - 0.16) < 1e-6
    assert max(v.velocity for v in got['linear']) <= 0.03 + 1e-9      # the goal's speed limit
    wait(lambda: got['truth'][-1].exited, what='the tip out of the pipe')
    t = got['truth'][-1]
    assert t.entered and abs(t.depth - 0.16) < 1e-6 and len(t.backbone) == 41
    assert t.max_penetration < 5e-4
    assert max(f.wrench.force.z for f in got['force']) > 0.05      # the bend pushes back, N
    assert all(f.header.frame_id == 'arm_base' for f in got['force'])


def test_targets_beyond_the_travel_are_refused_and_linear_stop_latches(pipe_sim):
    node, peer, client, got, wait = pipe_sim
    for position, why in ((0.31, 'outside [min_position, max_position] = [0, 0.3] m'),
                          (math.nan, 'non-finite position')):
        gh = _goal(client, wait, position)
        res = gh.get_result_async()
        wait(res.done, what='refusal')
        assert res.result().status == GoalStatus.STATUS_ABORTED and why in res.result().result.message
    gh = _goal(client, wait, 0.2, max_speed=0.02)
    wait(lambda: got['linear'][-1].moving, what='moving')
    r = _call(peer, wait, 'stage/linear_stop')
    assert r.success and 'stage/linear_enable' in r.message
    res = gh.get_result_async()
    wait(res.done, what='the running goal ends')
    assert 'stage/linear_stop' in res.result().result.message
    wait(lambda: got['linear'][-1].stopped and not got['linear'][-1].moving, what='stopped, latched')
    gh = _goal(client, wait, 0.05)
    res = gh.get_result_async()
    wait(res.done, what='refused while latched')
    assert res.result().status == GoalStatus.STATUS_ABORTED and 'latched' in res.result().result.message
    assert _call(peer, wait, 'stage/linear_enable').success
    wait(lambda: not got['linear'][-1].stopped, what='lifted')


@pytest.mark.parametrize('change, field', [
    ({'pipe': {'inside_diameter': 0.04, 'entry_depth': 0.51, 'segments': [{'curvature': 0.0, 'length': 0.2}]}},
     'pipe.inside_diameter'),
    ({'pipe': {'inside_diameter': 0.05, 'entry_depth': 0.51,
               'segments': [{'curvature': 0.0, 'length': 0.1},
                            {'curvature': 15.2, 'length': 0.1, 'start': [0.0, 0.02, 0.61]}]}},
     'pipe.segments[1].start'),
    ({'rod': {'friction': -0.1}}, 'rod.friction'),
    ({'linear_stage': {'min_position': 0.3, 'max_position': 0.2}}, 'linear_stage.min_position'),
])
def test_malformed_pipe_scenes_are_refused_naming_the_field(change, field):
    with pytest.raises(SceneError) as e:
        parse_scene({**SHORT_PIPE, **change})
    assert e.value.field == field, str(e.value)

