"""rotary_stage against the Tic emulator: action with feedback and cancel, stop, lifecycle."""
from __future__ import annotations

import math
import time

import pytest
import rclpy
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from softarm_msgs.action import RotateStage
from softarm_msgs.msg import StageState
from std_srvs.srv import Trigger

from softarm.protocols import tic
from softarm_ros.executors import MultiThreadedExecutor
from softarm_drivers.rotary_stage import make_node
from softarm_sim.tic_emulator import TicEmulator

from conftest import wait_until


@pytest.fixture
def stage(rclpy_context, tmp_path):
    emu = TicEmulator(14, link=tmp_path / 'tic', command_timeout=0.5).start()
    emu.device.position = 777.0
    params = dict(port=emu.url, homing='zero_here', max_speed=2.0, max_acceleration=8.0,
                  microsteps=8, steps_per_revolution=200, gear_ratio=3.0, autostart=True)
    node = make_node(context=rclpy_context,
                     parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    peer = rclpy.create_node('peer', context=rclpy_context)
    ex = MultiThreadedExecutor(num_threads=4, context=rclpy_context)
    ex.add_node(node)
    ex.add_node(peer)
    states = []
    peer.create_subscription(StageState, 'stage/state', states.append, 10)
    client = ActionClient(peer, RotateStage, 'stage/rotate')

    def wait(pred, timeout=10.0, what='condition'):
        wait_until(pred, timeout, lambda: ex.spin_once(timeout_sec=0.01), what)
    try:
        yield emu, node, peer, client, states, wait
    finally:
        ex.shutdown()
        node.destroy_node()
        peer.destroy_node()
        emu.stop()


def _send(client, wait, angle, feedback):
    assert client.wait_for_server(timeout_sec=5.0)
    fut = client.send_goal_async(RotateStage.Goal(angle=angle), feedback_callback=feedback.append)
    wait(fut.done, what='goal response')
    gh = fut.result()
    assert gh.accepted
    return gh


def test_rotate_with_feedback_then_stop(stage):
    emu, node, peer, client, states, wait = stage
    wait(lambda: node._active and emu.device.energized and emu.device.position == 0.0, what='active, zeroed')
    fb = []
    gh = _send(client, wait, 0.5, fb)
    res = gh.get_result_async()
    wait(res.done, what='result')
    r = res.result().result
    assert r.success and abs(r.angle - 0.5) < 0.002 and fb
    usteps = 200 * 8 * 3.0 / (2 * math.pi)
    assert emu.device.target_position == round(0.5 * usteps)
    assert emu.device.step_mode == 3                       # 1/8 step
    assert not emu.device.timed_out                        # the driver resets the command timeout
    wait(lambda: states and abs(states[-1].angle - 0.5) < 0.002 and not states[-1].moving, what='state')
    srv = peer.create_client(Trigger, 'stage/stop')
    assert srv.wait_for_service(timeout_sec=5.0)
    fut = srv.call_async(Trigger.Request())
    wait(fut.done, what='stop')
    assert fut.result().success
    wait(lambda: not emu.device.energized and emu.device.safe_start, what='de-energized')


def test_cancel_halts(stage):
    emu, node, peer, client, states, wait = stage
    wait(lambda: node._active and emu.device.energized, what='active')
    gh = _send(client, wait, 3.0, [])
    wait(lambda: abs(emu.device.velocity) > 0, what='moving')
    cf = gh.cancel_goal_async()
    wait(cf.done, what='cancel response')
    res = gh.get_result_async()
    wait(res.done, what='result')
    assert not res.result().result.success and 'cancel' in res.result().result.message
    wait(lambda: emu.device.velocity == 0.0, what='halted')
    assert abs(emu.device.position) < 3.0 * 200 * 8 * 3 / (2 * math.pi)


def test_lifecycle_deactivate_deenergizes(stage):
    emu, node, peer, client, states, wait = stage
    wait(lambda: node._active and emu.device.energized, what='active')
    assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
    wait(lambda: not emu.device.energized, what='de-energized')
    assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
    assert node.link is None
    assert tic.ErrorBit.INTENTIONALLY_DEENERGIZED in [tic.ErrorBit(b) for b in range(9)
                                                       if emu.device.error_status >> b & 1]


def test_reconnect_after_the_tic_disappears(rclpy_context):
    import socket
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    emu = TicEmulator(14, mode='tcp', port=port).start()
    node = make_node(context=rclpy_context, parameter_overrides=[
        Parameter('port', value=f'socket://127.0.0.1:{port}'), Parameter('autostart', value=True)])
    peer = rclpy.create_node('peer', context=rclpy_context)
    ex = MultiThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    ex.add_node(peer)
    states = []
    peer.create_subscription(StageState, 'stage/state', states.append, 10)
    spin = lambda: ex.spin_once(timeout_sec=0.01)  # noqa: E731
    try:
        wait_until(lambda: states and not math.isnan(states[-1].angle), 10.0, spin, 'state')
        wait_until(lambda: emu.device.energized, 5.0, spin, 'energized')
        emu.stop()                                          # unplugged
        wait_until(lambda: math.isnan(states[-1].angle), 10.0, spin, 'loss reported')
        emu = TicEmulator(14, mode='tcp', port=port).start()   # replugged: a Tic fresh from reset
        wait_until(lambda: not math.isnan(states[-1].angle), 10.0, spin, 'answering again')
        assert node.link.status().reconnects >= 1
        wait_until(lambda: emu.device.energized and not emu.device.safe_start, 5.0, spin,
                   'the replugged Tic set up and energized again')
        assert emu.device.step_mode == 3
    finally:
        ex.shutdown()
        node.destroy_node()
        peer.destroy_node()
        emu.stop()


def test_tic_homing_on_activate(rclpy_context, tmp_path):
    emu = TicEmulator(14, link=tmp_path / 'tic', home_switch=-1500.0).start()
    emu.device.position = 400.0
    node = make_node(context=rclpy_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in dict(port=emu.url, homing='reverse', max_speed=5.0,
                                               max_acceleration=20.0, autostart=True).items()])
    peer = rclpy.create_node('peer', context=rclpy_context)
    ex = MultiThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    ex.add_node(peer)
    client = ActionClient(peer, RotateStage, 'stage/rotate')
    spin = lambda: ex.spin_once(timeout_sec=0.01)  # noqa: E731
    try:
        wait_until(lambda: node._active and emu.device.homing is not None, 10.0, spin, 'homing started')
        assert client.wait_for_server(timeout_sec=5.0)
        fut = client.send_goal_async(RotateStage.Goal(angle=0.1))
        wait_until(fut.done, 5.0, spin, 'goal response')
        res = fut.result().get_result_async()
        wait_until(res.done, 5.0, spin, 'result')
        assert res.result().status == GoalStatus.STATUS_ABORTED   # refused while homing, saying why
        assert 'homing' in res.result().result.message
        wait_until(lambda: emu.device.homing is None, 10.0, spin, 'homing done')
        assert emu.device.position == 0.0 and not emu.device.position_uncertain
    finally:
        ex.shutdown()
        node.destroy_node()
        peer.destroy_node()
        emu.stop()


def _result(client, wait, angle):
    assert client.wait_for_server(timeout_sec=5.0)
    fut = client.send_goal_async(RotateStage.Goal(angle=angle))
    wait(fut.done, what=f'goal {angle} answered')
    res = fut.result().get_result_async()
    wait(res.done, what=f'result of {angle}')
    return res.result()


def _call(peer, wait, name):
    cli = peer.create_client(Trigger, name)
    assert cli.wait_for_service(timeout_sec=5.0)
    fut = cli.call_async(Trigger.Request())
    wait(fut.done, what=name)
    return fut.result()


def test_stop_latches_goals_until_enable_and_the_next_goal_energizes(stage):
    """stage/stop latches like cylinders/stop: goals are aborted until stage/enable, not only until the next goal."""
    emu, node, peer, client, states, wait = stage
    wait(lambda: node._active and emu.device.energized and emu.device.position == 0.0, what='active, zeroed')
    fb = []
    gh = _send(client, wait, 1.5, fb)                        # a long turn, stopped half way
    wait(lambda: abs(emu.device.velocity) > 0, what='turning')
    r = _call(peer, wait, 'stage/stop')
    assert r.success and 'latched' in r.message
    res = gh.get_result_async()
    wait(res.done, what='the running goal ends')
    assert res.result().status == GoalStatus.STATUS_ABORTED and 'stop' in res.result().result.message
    wait(lambda: not emu.device.energized and emu.device.safe_start, what='de-energized')
    wait(lambda: states and states[-1].stopped, what='StageState.stopped')
    where = emu.device.position
    r = _result(client, wait, 0.3)
    assert r.status == GoalStatus.STATUS_ABORTED and 'stopped' in r.result.message
    assert emu.device.target_position != round(0.3 * 200 * 8 * 3 / (2 * math.pi)) and not emu.device.energized
    assert _call(peer, wait, 'stage/enable').success
    wait(lambda: states and not states[-1].stopped, what='stop lifted')
    assert not emu.device.energized and emu.device.position == where   # lifting it moves nothing
    r = _result(client, wait, 0.3)
    assert r.status == GoalStatus.STATUS_SUCCEEDED and abs(r.result.angle - 0.3) < 0.002
    assert emu.device.energized
    # deactivate -> activate lifts a latched stop too
    assert _call(peer, wait, 'stage/stop').success
    assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
    assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
    assert not node.latch.stopped
    assert _result(client, wait, 0.0).status == GoalStatus.STATUS_SUCCEEDED


def test_goals_outside_the_limits_or_not_finite_are_refused_saying_why_and_leave_the_running_goal(stage):
    """A 1000 rad goal was accepted (and a series of goals wound the tubing through the stage);
    a NaN goal was rejected without a reason."""
    emu, node, peer, client, states, wait = stage
    wait(lambda: node._active and emu.device.energized, what='active')
    wait(lambda: states and (states[-1].min_angle, states[-1].max_angle) == (-math.pi, math.pi),
         what='the limits in StageState')
    gh = _send(client, wait, 2.0, [])                        # running while the bad ones arrive
    for angle, why in ((1000.0, 'outside [min_angle, max_angle]'), (-3.2, 'outside'),
                       (math.nan, 'non-finite'), (math.inf, 'non-finite')):
        r = _result(client, wait, angle)
        assert r.status == GoalStatus.STATUS_ABORTED and why in r.result.message, (angle, r.result.message)
    res = gh.get_result_async()
    wait(res.done, what='the running goal')
    assert res.result().status == GoalStatus.STATUS_SUCCEEDED and abs(res.result().result.angle - 2.0) < 0.002
    assert node.goal_refusals == 4


def test_a_tic_with_its_command_timeout_off_fails_configure(rclpy_context, tmp_path):
    """Without the Tic's own command timeout a dead host leaves the stage energized."""
    with TicEmulator(14, link=tmp_path / 'tic', command_timeout=0.0) as emu:
        for required, expected in ((True, TransitionCallbackReturn.FAILURE), (False, TransitionCallbackReturn.SUCCESS)):
            node = make_node(context=rclpy_context, parameter_overrides=[
                Parameter('port', value=emu.url), Parameter('require_command_timeout', value=required)])
            try:
                assert node.trigger_configure() == expected
                if required:
                    assert 'command timeout off' in node.configure_error and node.link is None
            finally:
                node.destroy_node()


def test_cleanup_destroys_every_timer_configure_made(rclpy_context, tmp_path):
    from rclpy.exceptions import InvalidHandle
    with TicEmulator(14, link=tmp_path / 'tic') as emu:
        node = make_node(context=rclpy_context, parameter_overrides=[Parameter('port', value=emu.url)])
        try:
            assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
            timers = list(node.timers)
            assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
            for t in timers:
                with pytest.raises(InvalidHandle):
                    with t.handle:
                        pass
        finally:
            node.destroy_node()


def test_a_dead_serial_thread_is_an_error_and_deactivate_still_deenergizes(stage):
    emu, node, peer, client, states, wait = stage
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    diags = []
    peer.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    wait(lambda: node._active and emu.device.energized, what='active')
    link = node.link
    link._stop_event.set()                         # the thread ends, the Tic energized
    link.wake()
    wait(lambda: not link.alive, what='the thread ended')
    wait(lambda: diags and diags[-1].status[0].level == DiagnosticStatus.ERROR
         and 'serial thread not running' in diags[-1].status[0].message, what='ERROR on /diagnostics')
    assert emu.device.energized
    assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
    wait(lambda: not emu.device.energized and emu.device.safe_start, what="de-energized from the node's thread")


@pytest.mark.filterwarnings('ignore:MultiThreadedExecutor is used with a single thread')
def test_a_running_goal_holds_no_executor_thread(rclpy_context, tmp_path):
    """A stage/rotate goal waits for the serial thread's status polls without occupying an
    executor thread: on a one-thread executor its feedback reaches a client in the same process
    and ``stage/stop`` is served while a long turn runs, and ends it (a goal that polled in its
    callback left every other callback waiting until it finished)."""
    emu = TicEmulator(14, link=tmp_path / 'tic', command_timeout=0.5).start()
    params = dict(port=emu.url, homing='zero_here', max_speed=0.5, max_acceleration=8.0, autostart=True)
    node = make_node(context=rclpy_context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    peer = rclpy.create_node('peer', context=rclpy_context)
    ex = MultiThreadedExecutor(num_threads=1, context=rclpy_context)
    ex.add_node(node)
    ex.add_node(peer)
    client = ActionClient(peer, RotateStage, 'stage/rotate')
    stop = peer.create_client(Trigger, 'stage/stop')

    def wait(pred, timeout=10.0, what='condition'):
        wait_until(pred, timeout, lambda: ex.spin_once(timeout_sec=0.01), what)
    try:
        wait(lambda: node._active and emu.device.energized, what='active')
        fb = []
        gh = _send(client, wait, 3.0, fb)                 # 6 s at 0.5 rad/s
        res = gh.get_result_async()
        wait(lambda: fb and emu.device.velocity != 0, what='moving, with feedback')
        assert stop.wait_for_service(timeout_sec=5.0)
        t0 = time.monotonic()
        answer = stop.call_async(Trigger.Request())
        wait(answer.done, timeout=5.0, what='the stop answered while the goal runs')
        assert answer.result().success and time.monotonic() - t0 < 2.0
        wait(res.done, timeout=5.0, what='the goal ended by the stop')
        assert not res.result().result.success and 'stopped' in res.result().result.message
        wait(lambda: not emu.device.energized, what='de-energized')
        assert abs(emu.device.position) < 3.0 * 200 * 8 / (2 * math.pi)
    finally:
        ex.shutdown()
        node.destroy_node()
        peer.destroy_node()
        emu.stop()
