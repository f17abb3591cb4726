"""linear_stage against the Tic emulator: the bytes it sends (microsteps from the lead, a goal's
speed limit), travel limits, the latched stage/linear_stop, homing and the lifecycle."""
from __future__ import annotations

import pytest
import rclpy
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from softarm_msgs.action import TranslateStage
from softarm_msgs.msg import LinearStageState
from std_srvs.srv import Trigger

from softarm.protocols import tic
from softarm_ros.executors import MultiThreadedExecutor
from softarm_drivers.linear_stage import make_node
from softarm_sim.tic_emulator import TicEmulator

from conftest import wait_until

LEAD = 0.008                       # m per motor revolution
USTEPS_PER_M = 200 * 8 / LEAD      # 200 000 microsteps per metre


@pytest.fixture
def stage(rclpy_context, tmp_path):
    emu = TicEmulator(15, link=tmp_path / 'tic1', command_timeout=0.5).start()
    emu.device.position = 555.0
    params = dict(port=emu.url, device_number=15, homing='zero_here', lead=LEAD, max_speed=0.05,
                  max_acceleration=0.5, microsteps=8, steps_per_revolution=200, max_position=0.45, autostart=True)
    node = make_node(context=rclpy_context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    peer = rclpy.create_node('peer', context=rclpy_context)
    ex = MultiThreadedExecutor(num_threads=4, context=rclpy_context)
    ex.add_node(node)
    ex.add_node(peer)
    states = []
    peer.create_subscription(LinearStageState, 'stage/linear_state', states.append, 10)
    client = ActionClient(peer, TranslateStage, 'stage/translate')

    def wait(pred, timeout=10.0, what='condition'):
        wait_until(pred, timeout, lambda: ex.spin_once(timeout_sec=0.01), what)
    try:
        wait(lambda: node._active and emu.device.energized and emu.device.position == 0.0, what='active, zeroed')
        yield emu, node, peer, client, states, wait
    finally:
        ex.shutdown()
        node.destroy_node()
        peer.destroy_node()
        emu.stop()


def _send(client, wait, position, max_speed=0.0, feedback=None):
    assert client.wait_for_server(timeout_sec=5.0)
    fut = client.send_goal_async(TranslateStage.Goal(position=position, max_speed=max_speed),
                                 feedback_callback=(feedback.append if feedback is not None else None))
    wait(fut.done, what='goal response')
    gh = fut.result()
    assert gh.accepted
    return gh


def _result(client, wait, position, max_speed=0.0):
    res = _send(client, wait, position, max_speed).get_result_async()
    wait(res.done, what=f'result of {position}')
    return res.result()


def _call(peer, wait, name):
    cli = peer.create_client(Trigger, name)
    assert cli.wait_for_service(timeout_sec=5.0)
    fut = cli.call_async(Trigger.Request())
    wait(fut.done, what=name)
    return fut.result()


def test_translate_sends_microsteps_from_the_lead_and_the_goals_speed_limit(stage):
    emu, node, peer, client, states, wait = stage
    assert emu.device.step_mode == 3                                   # 1/8 step
    assert emu.device.max_speed == round(0.05 * USTEPS_PER_M * 10_000)  # max_speed, microsteps / 10 000 s
    assert emu.device.max_accel == round(0.5 * USTEPS_PER_M * 100)      # microsteps / 100 s^2
    fb = []
    gh = _send(client, wait, 0.02, max_speed=0.012, feedback=fb)
    wait(lambda: emu.device.max_speed == round(0.012 * USTEPS_PER_M * 10_000), what="the goal's speed limit")
    res = gh.get_result_async()
    wait(res.done, what='result')
    r = res.result().result
    assert res.result().status == GoalStatus.STATUS_SUCCEEDED and abs(r.position - 0.02) < 2e-4
    assert emu.device.target_position == round(0.02 * USTEPS_PER_M)
    assert fb and 0.0 < max(f.feedback.velocity for f in fb) <= 0.012 + 1e-9
    wait(lambda: states and abs(states[-1].position - 0.02) < 2e-4 and not states[-1].moving, what='state')
    assert (states[-1].min_position, states[-1].max_position) == (0.0, 0.45)
    # the next goal without a limit runs at max_speed again
    r = _result(client, wait, 0.0)
    assert r.status == GoalStatus.STATUS_SUCCEEDED
    assert emu.device.max_speed == round(0.05 * USTEPS_PER_M * 10_000)
    assert not emu.device.timed_out                                    # the driver keeps the timeout reset


def test_targets_beyond_the_travel_or_not_finite_are_refused_naming_the_limit(stage):
    emu, node, peer, client, states, wait = stage
    gh = _send(client, wait, 0.03)                       # running while the bad ones arrive
    for position, speed, why in ((0.5, 0.0, 'outside [min_position, max_position] = [0, 0.45] m'),
                                 (-0.01, 0.0, 'outside [min_position'),
                                 (float('nan'), 0.0, 'non-finite position'),
                                 (0.01, -1.0, 'max_speed -1.0 m/s'),
                                 (0.01, 1e-12, "outside the Tic's 1..")):
        r = _result(client, wait, position, speed)
        assert r.status == GoalStatus.STATUS_ABORTED and why in r.result.message, (position, r.result.message)
    assert emu.device.target_position in (0, round(0.03 * USTEPS_PER_M))   # nothing else reached the Tic
    res = gh.get_result_async()
    wait(res.done, what='the running goal')
    assert res.result().status == GoalStatus.STATUS_SUCCEEDED
    assert node.goal_refusals == 5


def test_linear_stop_latches_until_linear_enable(stage):
    emu, node, peer, client, states, wait = stage
    gh = _send(client, wait, 0.3)
    wait(lambda: abs(emu.device.velocity) > 0, what='moving')
    r = _call(peer, wait, 'stage/linear_stop')
    assert r.success and 'latched until stage/linear_enable' in r.message
    res = gh.get_result_async()
    wait(res.done, what='the running goal ends')
    assert res.result().status == GoalStatus.STATUS_ABORTED and 'stage/linear_stop' in res.result().result.message
    wait(lambda: not emu.device.energized and emu.device.safe_start, what='de-energized')
    wait(lambda: states and states[-1].stopped, what='LinearStageState.stopped')
    where = emu.device.position
    r = _result(client, wait, 0.01)
    assert r.status == GoalStatus.STATUS_ABORTED and 'stopped' in r.result.message
    assert not emu.device.energized and emu.device.position == where
    assert _call(peer, wait, 'stage/linear_enable').success
    wait(lambda: states and not states[-1].stopped, what='stop lifted')
    assert not emu.device.energized                     # lifting it moves nothing
    r = _result(client, wait, 0.01)
    assert r.status == GoalStatus.STATUS_SUCCEEDED and abs(r.result.position - 0.01) < 2e-4
    assert emu.device.energized


def test_deactivate_deenergizes_and_cleanup_closes(stage):
    emu, node, peer, client, states, wait = stage
    assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
    wait(lambda: not emu.device.energized, what='de-energized')
    assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
    assert node.link is None
    assert emu.device.error_status >> tic.ErrorBit.INTENTIONALLY_DEENERGIZED & 1


def test_homing_reverse_runs_to_the_switch_and_zeroes(rclpy_context, tmp_path):
    emu = TicEmulator(15, link=tmp_path / 'tic1', home_switch=-800.0).start()
    emu.device.position = 300.0
    node = make_node(context=rclpy_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in dict(port=emu.url, device_number=15, homing='reverse',
                                               autostart=True).items()])
    peer = rclpy.create_node('peer', context=rclpy_context)
    ex = MultiThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    ex.add_node(peer)
    spin = lambda: ex.spin_once(timeout_sec=0.01)  # noqa: E731
    try:
        wait_until(lambda: node._active and emu.device.homing is not None, 10.0, spin, 'homing started')
        wait_until(lambda: emu.device.homing is None, 10.0, spin, 'homing done')
        assert emu.device.position == 0.0 and not emu.device.position_uncertain
    finally:
        ex.shutdown()
        node.destroy_node()
        peer.destroy_node()
        emu.stop()


@pytest.mark.parametrize('params, why', [
    (dict(min_position=0.3, max_position=0.2), 'min_position (0.3) must be below max_position (0.2), m'),
    (dict(max_speed=1.5, lead=1e-5), 'max_speed 1.5 m/s'),
])
def test_bad_configuration_fails_configure_naming_it(rclpy_context, tmp_path, params, why):
    with TicEmulator(15, link=tmp_path / 'tic1') as emu:
        node = make_node(context=rclpy_context, parameter_overrides=[
            Parameter(k, value=v) for k, v in dict(port=emu.url, device_number=15, **params).items()])
        try:
            assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
            assert why in node.configure_error
        finally:
            node.destroy_node()


def test_start_emulated_hardware_serves_the_linear_stage_its_own_tic(rclpy_context):
    from softarm_sim.emulated import start_emulated_hardware
    hw = start_emulated_hardware(mode='tcp', linear_stage=True)
    node = make_node(context=rclpy_context, parameter_overrides=hw.overrides('linear_stage'))
    obs = rclpy.create_node('observer', context=rclpy_context)
    ex = MultiThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    ex.add_node(obs)
    states = []
    obs.create_subscription(LinearStageState, 'stage/linear_state', states.append, 10)
    try:
        wait_until(lambda: states and states[-1].position == 0.0 and hw.tic_linear.device.energized, 20.0,
                   lambda: ex.spin_once(timeout_sec=0.02), 'linear_stage on the second emulated Tic')
        assert hw.tic_linear.device.device_number == 15 and not hw.tic.device.energized
    finally:
        ex.shutdown()
        node.destroy_node()
        obs.destroy_node()
        hw.stop()
