"""Bad driver parameters fail configure (or the process) with a message naming them.

The executables run as processes (an autostart whose configure fails must end the process, so
bringup --processes sees it); the in-process checks run the nodes against the emulators, so a
refused value is seen not reaching the wire.
"""
from __future__ import annotations

import math
import re

import pytest
import rclpy
from rclpy.exceptions import InvalidParameterValueException
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from softarm_msgs.action import RotateStage

from softarm_drivers import jrk_driver, rotary_stage
from softarm_drivers.jrk_bus import BusConfig, JrkBusWorker, PortConfig
from softarm_ros.actions import ActionClient
from softarm_ros.executors import MultiThreadedExecutor
from softarm_sim.jrk_emulator import JrkEmulator
from softarm_sim.tic_emulator import TicEmulator

from conftest import wait_until


def _error_lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if '[ERROR]' in ln or ln.startswith('ERROR')]


# -- 1. autostart + failed configure ends the process ------------------------------------------
@pytest.mark.parametrize('exe, params, pattern', [
    ('jrk_driver', ['protocol:=G2'], r"protocol must be 'g2' or 'legacy', got 'G2'"),
    ('jrk_driver', ['timeout_action:=stop'], r"timeout_action must be 'hold' or 'off', got 'stop'"),
    ('rotary_stage', ['homing:=Forward'], r"homing must be .* got 'Forward'"),
    ('rotary_stage', ['microsteps:=3'], r'microsteps must be one of'),
    ('rotary_stage', ['gear_ratio:=3.0', 'max_speed:=100.0'], r"max_speed 100.0 rad/s .* outside the Tic's"),
])
def test_autostart_with_a_bad_parameter_exits_nonzero_naming_it(processes, executable, exe, params, pattern):
    cmd = [str(executable('softarm_drivers', exe)), '--ros-args', '-p', 'autostart:=true']
    for p in params:
        cmd += ['-p', p]
    proc = processes.start(cmd, name=exe)
    rc = proc.popen.wait(30)           # a node that stays up unconfigured serves nothing
    out = proc.output()
    assert rc != 0, out
    errors = _error_lines(out)
    assert len(errors) == 1 and re.search(pattern, errors[0]), out
    assert 'Traceback' not in out, out


@pytest.mark.parametrize('exe, param', [('jrk_driver', 'reads_per_cycle:=0'), ('rotary_stage', 'max_speed:=1000.0')])
def test_an_out_of_range_parameter_exits_nonzero_naming_it(processes, executable, exe, param):
    proc = processes.start([str(executable('softarm_drivers', exe)), '--ros-args',
                            '-p', 'autostart:=true', '-p', param], name=exe)
    rc = proc.popen.wait(30)
    out = proc.output()
    assert rc != 0, out
    errors = _error_lines(out)
    assert len(errors) == 1 and param.split(':=')[0] in errors[0], out
    assert 'Traceback' not in out, out


def test_without_autostart_a_bad_parameter_only_fails_configure(rclpy_context):
    node = jrk_driver.make_node(context=rclpy_context, parameter_overrides=[Parameter('protocol', value='G2')])
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert "got 'G2'" in node.configure_error and node.startup_error is None
    finally:
        node.destroy_node()


# -- 2. reads_per_cycle >= 1 ------------------------------------------------------------------
def test_reads_per_cycle_zero_is_refused(rclpy_context):
    with pytest.raises(InvalidParameterValueException, match='reads_per_cycle'):
        jrk_driver.make_node(context=rclpy_context, parameter_overrides=[Parameter('reads_per_cycle', value=0)])
    with pytest.raises(ValueError, match='reads_per_cycle'):
        JrkBusWorker(PortConfig('loop://', (0,), (0,)), BusConfig(reads_per_cycle=0))


# -- 3. stroke from the calibration file; duplicate ports -------------------------------------
@pytest.fixture
def jrk_emu(tmp_path):
    with JrkEmulator(range(16), baud=115200, mode='pty', link=tmp_path / 'jrk0') as emu:
        yield emu


def _calibration(tmp_path, stroke):
    p = tmp_path / 'cal.yaml'
    text = 'target_at_zero: [200]\ntarget_at_stroke: [3320]\n'.replace('[200]', str([200] * 16)).replace(
        '[3320]', str([3320] * 16))
    if stroke is not None:
        text = f'stroke: {stroke}\n' + text
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize('file_stroke, param, expected', [
    (0.05, None, 0.05),          # the file's stroke is used (was: always the parameter default)
    (0.05, 0.06, 0.06),          # an explicit parameter still overrides it
    (None, None, 0.0762),        # neither: the built-in default
])
def test_stroke_comes_from_the_calibration_file_unless_given(rclpy_context, jrk_emu, tmp_path,
                                                              file_stroke, param, expected):
    params = [Parameter('port', value=jrk_emu.url),
              Parameter('calibration_file', value=_calibration(tmp_path, file_stroke))]
    if param is not None:
        params.append(Parameter('stroke', value=param))
    node = jrk_driver.make_node(context=rclpy_context, parameter_overrides=params)
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS, node.configure_error
        assert node.calibration.stroke == pytest.approx(expected)
        assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
    finally:
        node.destroy_node()


@pytest.mark.parametrize('stroke', [0.0, -0.5, 0.0005])
def test_a_stroke_that_is_neither_minus_one_nor_in_range_is_refused(rclpy_context, stroke):
    try:
        node = jrk_driver.make_node(context=rclpy_context, parameter_overrides=[Parameter('stroke', value=stroke)])
    except InvalidParameterValueException as e:
        assert 'stroke' in str(e)
        return
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert 'stroke' in node.configure_error
    finally:
        node.destroy_node()


def test_duplicate_ports_are_refused_at_configure(rclpy_context, tmp_path):
    emus = [JrkEmulator([0], link=tmp_path / f'p{i}').start() for i in range(15)]
    try:
        ports = [e.url for e in emus] + [emus[3].url]     # two controllers on one port
        node = jrk_driver.make_node(context=rclpy_context, parameter_overrides=[Parameter('ports', value=ports)])
        try:
            assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
            assert 'duplicate' in node.configure_error and emus[3].url in node.configure_error
            assert node._workers == []
        finally:
            node.destroy_node()
    finally:
        for e in emus:
            e.stop()


# -- 4. Tic value ranges ----------------------------------------------------------------------
@pytest.fixture
def tic_emu(tmp_path):
    emu = TicEmulator(14, link=tmp_path / 'tic').start()
    try:
        yield emu
    finally:
        emu.stop()


@pytest.mark.parametrize('params, pattern', [
    # 2.5e8 rad/s * ... : above 2^32, raised ValueError out of on_configure with the port left open
    (dict(microsteps=256, steps_per_revolution=100000, gear_ratio=10000.0, max_speed=100.0), 'max_speed'),
    # 7.6e8 microsteps per 10 000 s: fits 32 bits but is above the Tic's 500 000 000
    (dict(gear_ratio=3.0, max_speed=100.0), 'max_speed'),
    # 2.5e9 microsteps per 100 s^2: above the Tic's 2 147 483 647
    (dict(gear_ratio=1000.0, max_speed=0.1, max_acceleration=100.0), 'max_acceleration'),
])
def test_tic_speed_and_acceleration_beyond_the_tic_limits_fail_configure(rclpy_context, tic_emu, params, pattern):
    before = (tic_emu.device.max_speed, tic_emu.device.max_accel)
    node = rotary_stage.make_node(context=rclpy_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in dict(port=tic_emu.url, **params).items()])
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert pattern in node.configure_error and 'Tic' in node.configure_error
        assert node.link is None            # nothing opened, nothing sent
        assert (tic_emu.device.max_speed, tic_emu.device.max_accel) == before
    finally:
        node.destroy_node()


def test_goals_beyond_the_tic_position_range_are_rejected(rclpy_context, tic_emu):
    usteps_per_rad = 200 * 8 * 3.0 / (2 * math.pi)
    reach = (2**31 - 1000) / usteps_per_rad              # just inside the 32-bit target position
    node = rotary_stage.make_node(context=rclpy_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in dict(port=tic_emu.url, homing='zero_here', gear_ratio=3.0,
                                               min_angle=-reach, max_angle=reach, autostart=True).items()])
    peer = rclpy.create_node('peer', context=rclpy_context)
    ex = MultiThreadedExecutor(num_threads=4, context=rclpy_context)
    ex.add_node(node)
    ex.add_node(peer)
    client = ActionClient(peer, RotateStage, 'stage/rotate')
    spin = lambda: ex.spin_once(timeout_sec=0.01)  # noqa: E731
    try:
        wait_until(lambda: node._active and tic_emu.device.energized, 10.0, spin, 'active')
        assert client.wait_for_server(timeout_sec=5.0)
        # 2^31 / 763.9 = 2.81e6 rad: 3e6 rad fits 32 unsigned bits and was sent wrapped (negative)
        for angle in (3.0e6, -3.0e6, 1e300):
            fut = client.send_goal_async(RotateStage.Goal(angle=angle))
            wait_until(fut.done, 5.0, spin, f'goal response for {angle}')
            res = fut.result().get_result_async()
            wait_until(res.done, 5.0, spin, f'result for {angle}')
            assert not res.result().result.success and 'outside' in res.result().result.message, angle
        assert tic_emu.device.target_position == 0
        fut = client.send_goal_async(RotateStage.Goal(angle=reach))   # inside: runs
        wait_until(fut.done, 5.0, spin, 'goal response in range')
        gh = fut.result()
        assert gh.accepted
        wait_until(lambda: tic_emu.device.target_position == round(reach * usteps_per_rad), 5.0, spin,
                   'the target on the wire')
        cf = gh.cancel_goal_async()
        wait_until(cf.done, 5.0, spin, 'cancel')
    finally:
        ex.shutdown()
        node.destroy_node()
        peer.destroy_node()


@pytest.mark.parametrize('limits, pattern', [
    (dict(min_angle=1.0, max_angle=-1.0), 'must be below max_angle'),
    (dict(gear_ratio=3.0, max_angle=3.0e6), "max_angle 3000000.0 rad is beyond the Tic's 32-bit"),
])
def test_stage_angle_limits_out_of_order_or_beyond_the_tic_fail_configure(rclpy_context, tic_emu, limits, pattern):
    node = rotary_stage.make_node(context=rclpy_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in dict(port=tic_emu.url, **limits).items()])
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert pattern in node.configure_error and node.link is None
    finally:
        node.destroy_node()
