"""jrk_driver against the Jrk emulator: real pyserial bytes over a pty / socket, real rclpy + DDS.

Each test gets a private context on its own domain (conftest ``rclpy_context``); the emulator
runs in-process at 115200 baud on a pseudo-terminal (or ``socket://`` for the replug test).
"""
from __future__ import annotations

import dataclasses
import math
import socket
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from lifecycle_msgs.msg import State
from rclpy.executors import SingleThreadedExecutor
from rclpy.exceptions import InvalidHandle
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from softarm_msgs.msg import CylinderCommand, CylinderState
from std_srvs.srv import Trigger

from softarm.protocols import jrk
from softarm_drivers.jrk_driver import make_node
from softarm_sim.jrk_emulator import JrkEmulator

from conftest import wait_until

AWAITING = 1 << jrk.ErrorBit.AWAITING_COMMAND


class Harness:
    def __init__(self, ctx, url, **params):
        overrides = [Parameter('port', value=url)] + [Parameter(k, value=v) for k, v in params.items()]
        self.node = make_node(context=ctx, parameter_overrides=overrides)
        self.peer = rclpy.create_node('peer', context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.ex.add_node(self.peer)
        self.states: list[CylinderState] = []
        self.diags: list[DiagnosticArray] = []
        self.pub = self.peer.create_publisher(CylinderCommand, 'cylinders/command', 10)
        self.peer.create_subscription(CylinderState, 'cylinders/state', self.states.append, 10)
        self.peer.create_subscription(DiagnosticArray, '/diagnostics', self.diags.append, 10)
        self.stop_client = self.peer.create_client(Trigger, 'cylinders/stop')
        self.enable_client = self.peer.create_client(Trigger, 'cylinders/enable')

    def spin(self):
        self.ex.spin_once(timeout_sec=0.01)

    def wait(self, pred, timeout=5.0, what='condition'):
        wait_until(pred, timeout, self.spin, what)

    def command(self, x):
        msg = CylinderCommand()
        msg.position = [float(v) for v in x]
        self.pub.publish(msg)

    def call(self, client):
        assert client.wait_for_service(timeout_sec=5.0), client.srv_name
        fut = client.call_async(Trigger.Request())
        self.wait(fut.done, what=f'{client.srv_name} response')
        return fut.result()

    def cycles_pass(self, n=5):
        """Wait until the bus thread completed ``n`` more cycles (time for a byte to go out)."""
        w = self.node._workers[0]
        c0 = w.stats.cycles
        self.wait(lambda: w.stats.cycles >= c0 + n, what=f'{n} bus cycles')

    def bus_status(self):
        """The latest /diagnostics status of the bus (after the 16 cylinders), as (status, values)."""
        for arr in reversed(self.diags):
            for st in arr.status:
                if ': bus ' in st.name:
                    return st, {kv.key: kv.value for kv in st.values}
        return None, {}

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()


@pytest.fixture
def emulator(tmp_path):
    with JrkEmulator(range(16), baud=115200, mode='pty', link=tmp_path / 'jrk0') as emu:
        yield emu


def units(x):  # default calibration: 200 + 3120 x / 0.0762
    return int(round(200 + 3120 * x / 0.0762))


def test_lifecycle_commands_clamp_refuse_and_stop(rclpy_context, emulator):
    h = Harness(rclpy_context, emulator.url)
    try:
        node = h.node
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert node._state_machine.current_state[1] == 'inactive'
        h.command([0.01] * 16)            # inactive: ignored, nothing sent
        h.wait(lambda: node.counters['ignored_inactive'] == 1, what='ignored command')
        assert all(d.error_flags_halting & AWAITING for d in emulator.bus.devices)
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        x = np.full(16, 0.02)
        x[15] = 0.05                      # beyond segment 4's rupture guard (ArmSpec max volume)
        h.command(x)
        h.wait(lambda: all(emulator.device(i).target == units(0.02) for i in range(15)),
               what='targets on the wire')
        x_max = node.calibration.x_max[15]
        assert x_max < 0.05
        assert emulator.device(15).target == units(x_max)
        assert node.counters['clamped'] == 1
        h.wait(lambda: h.states and abs(h.states[-1].position[0] - 0.02) < 5e-4, 10.0, 'feedback')
        s = h.states[-1]
        assert len(s.position) == len(s.target) == len(s.connected) == 16 and all(s.connected)
        assert s.error_flags[0] == 0 and abs(s.target[0] - 0.02) < 5e-4
        # NaN: that cylinder keeps its target; a wrong-length array is refused
        y = np.full(16, 0.03)
        y[3] = math.nan
        h.command(y)
        h.wait(lambda: emulator.device(0).target == units(0.03), what='second command')
        assert emulator.device(3).target == units(0.02) and node.counters['refused_nan'] == 1
        h.command([0.01] * 15)
        h.wait(lambda: node.counters['refused_length'] == 1, what='length refusal')
        assert emulator.device(0).target == units(0.03)
        # stop service: every motor off
        assert h.stop_client.wait_for_service(timeout_sec=5.0)
        fut = h.stop_client.call_async(Trigger.Request())
        h.wait(fut.done, what='stop response')
        assert fut.result().success
        h.wait(lambda: all(d.error_flags_halting & AWAITING for d in emulator.bus.devices),
               what='motors off')
        h.wait(lambda: h.diags and h.diags[-1].status[0].message.startswith('motor off'), 3.0, 'diag')
        assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        assert node._workers == []
    finally:
        h.close()


def test_watchdog_turns_motors_off(rclpy_context, emulator):
    h = Harness(rclpy_context, emulator.url, command_timeout=0.3, timeout_action='off', autostart=True)
    try:
        h.wait(lambda: h.node._active, what='autostart')
        h.command([0.01] * 16)
        h.wait(lambda: not emulator.device(7).error_flags_halting & AWAITING, what='motor on')
        h.wait(lambda: h.node.counters['timeouts'] == 1, 3.0, 'watchdog')
        h.wait(lambda: all(d.error_flags_halting & AWAITING for d in emulator.bus.devices), what='off')
    finally:
        h.close()


def test_dead_controller_is_reported_others_run(rclpy_context, emulator):
    emulator.device(5).dead = True
    h = Harness(rclpy_context, emulator.url, autostart=True)
    try:
        h.wait(lambda: h.node._active, what='autostart')
        h.command([0.015] * 16)
        h.wait(lambda: h.states and h.states[-1].connected.count(True) == 15
               and abs(h.states[-1].position[6] - 0.015) < 5e-4, 10.0, 'fifteen running')
        assert not h.states[-1].connected[5] and math.isnan(h.states[-1].position[5])
        h.wait(lambda: h.diags and h.diags[-1].status[5].level == DiagnosticStatus.ERROR, 3.0, 'diag')
        assert h.diags[-1].status[5].message == 'no answer'
        assert h.diags[-1].status[6].level == DiagnosticStatus.OK
    finally:
        h.close()


def test_a_controller_missing_answers_is_a_warning_until_the_limit(rclpy_context, emulator):
    h = Harness(rclpy_context, emulator.url, autostart=True, missed_reads_limit=1000)
    try:
        h.wait(lambda: h.node._active and h.states and all(h.states[-1].connected), 10.0, 'running')
        emulator.device(5).dead = True
        h.wait(lambda: h.diags and h.diags[-1].status[5].level == DiagnosticStatus.WARN, 5.0, 'warning')
        s = h.diags[-1].status[5]
        assert s.message.startswith('no answer:') and 'in a row missed' in s.message
        assert int({kv.key: kv.value for kv in s.values}['missed_in_a_row']) >= 1
        assert h.states[-1].connected[5]               # not yet the limit: still connected
        emulator.device(5).dead = False
        h.wait(lambda: h.diags and h.diags[-1].status[5].level == DiagnosticStatus.OK, 5.0, 'ok again')
    finally:
        h.close()


def test_legacy_protocol_with_crc(rclpy_context, tmp_path):
    with JrkEmulator(range(16), protocol='legacy', crc=True, link=tmp_path / 'j') as emu:
        h = Harness(rclpy_context, emu.url, protocol='legacy', crc=True, autostart=True)
        try:
            h.wait(lambda: h.node._active, what='autostart')
            h.command([0.03] * 16)
            h.wait(lambda: h.states and abs(h.states[-1].position[0] - 0.03) < 5e-4, 10.0, 'feedback')
            assert emu.bus.framing_errors == 0
            assert all(math.isnan(c) for c in h.states[-1].current)  # no current scale on the original jrk
        finally:
            h.close()


def _free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_reconnect_after_the_emulator_disappears_and_returns(rclpy_context):
    port = _free_port()
    emu = JrkEmulator(range(16), mode='tcp', port=port).start()
    h = Harness(rclpy_context, f'socket://127.0.0.1:{port}', autostart=True, reconnect_backoff_max=0.2)
    try:
        h.wait(lambda: h.node._active, what='autostart')
        h.command([0.02] * 16)
        h.wait(lambda: emu.device(0).target == units(0.02), what='target')
        emu.stop()                                   # unplugged
        h.wait(lambda: h.states and not any(h.states[-1].connected), 5.0, 'disconnect seen')
        h.wait(lambda: h.diags and 'port lost' in h.diags[-1].status[0].message, 3.0, 'diagnostic')
        emu = JrkEmulator(range(16), mode='tcp', port=port).start()   # replugged: a fresh device
        h.wait(lambda: h.states and all(h.states[-1].connected), 10.0, 'reconnect')
        h.wait(lambda: emu.device(9).target == units(0.02), what='targets resent')
        assert emu.device(9).serial_timeout == pytest.approx(0.5)   # a fresh Jrk: set again
        assert h.node._workers[0].health.reconnects >= 1
        assert h.node._state_machine.current_state[0] == State.PRIMARY_STATE_ACTIVE
    finally:
        h.close()
        emu.stop()


def test_garbage_from_a_controller_is_a_diagnostic(rclpy_context, emulator):
    emulator.device(2).garbage = True
    h = Harness(rclpy_context, emulator.url, autostart=True)
    try:
        h.wait(lambda: h.node._active, what='autostart')
        h.command([0.01] * 16)
        h.wait(lambda: h.states and h.states[-1].connected.count(True) == 15
               and abs(h.states[-1].position[3] - 0.01) < 5e-4, 10.0, 'others unaffected')
        h.wait(lambda: h.diags and h.diags[-1].status[2].message.startswith('garbled answer'), 3.0, 'diag')
        assert h.node._workers[0].snapshot()[2].bad_responses > 0
    finally:
        h.close()


def test_hold_on_timeout_and_rate_limit(rclpy_context, emulator):
    # the emulator starts at feedback 2048 (x = 0.0451 m); at 0.01 m/s the target ramps down
    h = Harness(rclpy_context, emulator.url, autostart=True, command_timeout=0.3,
                timeout_action='hold', max_rate=0.01)
    try:
        h.wait(lambda: h.node._active and h.states and all(h.states[-1].connected), what='running')
        h.command([0.0] * 16)
        h.wait(lambda: emulator.device(0).target < 2048, what='ramp started')
        t0 = emulator.device(0).target
        assert t0 > units(0.0) + 1000          # not a jump to the command
        h.wait(lambda: h.node.counters['timeouts'] == 1, 3.0, 'watchdog')
        assert not emulator.device(0).error_flags_halting & AWAITING   # hold: motors stay on
        h.wait(lambda: emulator.device(0).target == units(0.0), 10.0, 'ramp done')
    finally:
        h.close()


def test_one_port_per_controller(rclpy_context, tmp_path):
    emus = [JrkEmulator([0], link=tmp_path / f'p{i}').start() for i in range(16)]
    try:
        h = Harness(rclpy_context, '', ports=[e.url for e in emus], autostart=True)
        try:
            h.wait(lambda: h.node._active, what='autostart')
            h.command([0.005 * (i % 4) for i in range(16)])
            h.wait(lambda: all(e.device(0).target == units(0.005 * (i % 4)) for i, e in enumerate(emus)),
                   what='each port commanded')
            h.wait(lambda: h.states and all(h.states[-1].connected), what='all read')
        finally:
            h.close()
    finally:
        for e in emus:
            e.stop()


def all_off(emu):
    return all(emu.device(i).error_flags_halting & AWAITING for i in range(16))


def all_on(emu):
    return not any(emu.device(i).error_flags_halting & AWAITING for i in range(16))


def test_stop_latches_every_motor_off_until_enable(rclpy_context, emulator):
    """cylinders/stop latches: the next held target (the controller republishes them at 10 Hz) must
    not re-energize the 16 motors after the "motor off"."""
    h = Harness(rclpy_context, emulator.url, autostart=True)
    try:
        h.wait(lambda: h.node._active, what='autostart')
        h.wait(lambda: (h.command([0.02] * 16), all_on(emulator))[1], what='all 16 motors on')
        t0 = time.monotonic()
        r = h.call(h.stop_client)
        assert r.success and 'latched' in r.message
        h.wait(lambda: all_off(emulator), what='all 16 motors off')
        assert all(d.t_motor_off is not None and d.t_motor_off > t0 for d in emulator.bus.devices)
        for _ in range(5):                          # the controller's held targets: refused
            h.command([0.03] * 16)
        h.wait(lambda: h.node.counters['refused_stopped'] >= 5, what='five commands refused')
        h.cycles_pass()
        assert all_off(emulator) and h.node.latch.refused == h.node.counters['refused_stopped']
        h.wait(lambda: h.states and h.states[-1].stopped, what='CylinderState.stopped')
        h.wait(lambda: int(h.bus_status()[1].get('refused_while_stopped', 0)) >= 5, 3.0, 'counted on /diagnostics')
        st, kv = h.bus_status()
        assert st.level == DiagnosticStatus.WARN and 'stopped' in st.message and kv['stopped'] == 'True'
        assert h.call(h.enable_client).success
        h.wait(lambda: h.states and not h.states[-1].stopped, what='stop lifted')
        h.cycles_pass()
        assert all_off(emulator)                    # lifting the stop restarts nothing
        h.wait(lambda: (h.command([0.03] * 16), all_on(emulator))[1], what='commanded again')
        # deactivate -> activate lifts it too
        assert h.call(h.stop_client).success
        h.wait(lambda: all_off(emulator), what='off again')
        assert h.node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        assert h.node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert not h.node.latch.stopped
        h.wait(lambda: (h.command([0.02] * 16), all_on(emulator))[1], what='commanded after activate')
    finally:
        h.close()


def test_a_lost_motor_off_is_sent_again(rclpy_context, emulator):
    """While the motors are meant to be off, a Jrk whose read-back lacks "awaiting command" is sent
    "Motor off" again: one lost byte does not leave a motor on."""
    h = Harness(rclpy_context, emulator.url, autostart=True)
    try:
        h.wait(lambda: h.node._active, what='autostart')
        h.wait(lambda: (h.command([0.02] * 16), all_on(emulator))[1], what='all 16 motors on')
        with emulator.bus.lock:
            emulator.bus.by_number[5].lose_motor_offs = 2       # the next two never arrive
        assert h.call(h.stop_client).success
        h.wait(lambda: all_off(emulator), what='all off, device 5 included')
        assert emulator.bus.by_number[5].lose_motor_offs == 0
        assert h.node._workers[0].snapshot()[5].off_resent >= 1
    finally:
        h.close()


def test_an_exception_in_the_serial_thread_turns_the_motors_off_and_is_an_error(rclpy_context, emulator):
    """A NaN that got into the calibration (the checks now refuse it at configure) made the serial
    thread raise ValueError and end: stop and deactivate then sent nothing, /diagnostics said OK."""
    h = Harness(rclpy_context, emulator.url, autostart=True)
    try:
        h.wait(lambda: h.node._active, what='autostart')
        h.wait(lambda: (h.command([0.02] * 16), all_on(emulator))[1], what='all 16 motors on')
        good = h.node.calibration
        ts = good.target_at_stroke.copy()
        ts[7] = math.nan
        h.node.calibration = dataclasses.replace(good, target_at_stroke=ts)
        with np.errstate(invalid='ignore'):
            h.command([0.03] * 16)
            h.wait(lambda: all_off(emulator), what='every motor off after the exception')
        w = h.node._workers[0]
        assert w.alive and w.health.exceptions >= 1 and 'ValueError' in w.health.last_exception
        h.wait(lambda: h.bus_status()[0] is not None and h.bus_status()[0].level == DiagnosticStatus.ERROR
               and 'ValueError' in h.bus_status()[0].message, 3.0, 'an ERROR on /diagnostics')
        h.node.calibration = good
        h.wait(lambda: (h.command([0.03] * 16), all_on(emulator))[1], 10.0, 'commanded again')
        assert h.call(h.stop_client).success
        h.wait(lambda: all_off(emulator), what='and stopped')
    finally:
        h.close()


def test_a_dead_serial_thread_is_an_error_and_deactivate_still_turns_the_motors_off(rclpy_context, emulator):
    h = Harness(rclpy_context, emulator.url, autostart=True)
    try:
        h.wait(lambda: h.node._active, what='autostart')
        h.wait(lambda: (h.command([0.02] * 16), all_on(emulator))[1], what='all 16 motors on')
        w = h.node._workers[0]
        w._stop_event.set()                         # the thread ends, port open, motors on
        w.wake()
        h.wait(lambda: not w.alive, what='the thread ended')
        h.wait(lambda: h.diags and h.diags[-1].status[0].level == DiagnosticStatus.ERROR
               and 'serial thread not running' in h.diags[-1].status[0].message, 3.0, 'ERROR per cylinder')
        st, kv = h.bus_status()
        assert st.level == DiagnosticStatus.ERROR and kv['thread_alive'] == 'False'
        assert all_on(emulator)
        assert h.node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        h.wait(lambda: all_off(emulator), what='off, sent from the node\'s thread instead')
    finally:
        h.close()


def test_a_stale_bus_cycle_is_an_error(rclpy_context, emulator):
    for d in emulator.bus.devices:
        d.dead = True                               # every read waits out response_timeout
    h = Harness(rclpy_context, emulator.url, autostart=True, response_timeout=0.25, cycle_stale_after=0.05)
    try:
        h.wait(lambda: h.bus_status()[0] is not None and 'last bus cycle' in h.bus_status()[0].message,
               10.0, 'a stale cycle reported')
        assert h.bus_status()[0].level == DiagnosticStatus.ERROR
    finally:
        h.close()


def test_configure_sets_each_jrk_serial_timeout_and_reads_it_back(rclpy_context, emulator):
    h = Harness(rclpy_context, emulator.url, jrk_serial_timeout=0.3, autostart=True)
    try:
        h.wait(lambda: h.node._active, what='autostart')
        assert all(d.serial_timeout == pytest.approx(0.3) for d in emulator.bus.devices)
        assert all(st.serial_timeout_ok for st in h.node._workers[0].snapshot().values())
        h.wait(lambda: h.bus_status()[1].get('serial_timeout_read_back') == '16', 3.0, 'on /diagnostics')
        assert h.bus_status()[1]['jrk_serial_timeout'] == '0.3 s'
    finally:
        h.close()


def test_the_default_rate_limit_is_the_actuators_speed(rclpy_context, emulator):
    # the emulator starts at feedback 2048 (x = 0.0451 m); a step to 0 ramps at <= 43 mm/s
    h = Harness(rclpy_context, emulator.url, autostart=True)
    try:
        assert h.node.get_parameter('max_rate').value == pytest.approx(0.043)
        h.wait(lambda: h.node._active and h.states and all(h.states[-1].connected), what='running')
        h.command([0.0] * 16)
        h.wait(lambda: emulator.device(0).target < 2048, what='ramp started')
        t0, u0 = time.monotonic(), emulator.device(0).target
        assert u0 > units(0.0) + 1000               # not a jump to the command
        h.wait(lambda: emulator.device(0).target <= u0 - 500, 5.0, 'ramp')
        speed = 500 / (3120 / 0.0762) / (time.monotonic() - t0)   # m/s
        assert speed <= 0.043 * 1.1
        h.wait(lambda: emulator.device(0).target == units(0.0), 5.0, 'ramp done')
    finally:
        h.close()


def test_a_command_before_configure_is_counted(rclpy_context, emulator):
    h = Harness(rclpy_context, emulator.url)
    try:
        h.wait(lambda: (h.command([0.01] * 16), h.node.counters['ignored_unconfigured'] >= 1)[1],
               what='a command while unconfigured counted')
        assert all(d.commands == 0 for d in emulator.bus.devices)
    finally:
        h.close()


def test_cleanup_destroys_every_timer_configure_made(rclpy_context, emulator):
    """The node kept its timers in ``_timers``, which is rclpy's own list: cleanup's loop removed
    from the list it iterated and left every second timer alive."""
    h = Harness(rclpy_context, emulator.url)
    try:
        assert h.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        timers = list(h.node.timers)
        assert len(timers) >= 3
        assert h.node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        assert list(h.node.timers) == []
        for t in timers:
            with pytest.raises(InvalidHandle):
                with t.handle:
                    pass
    finally:
        h.close()


def test_a_stream_of_refused_commands_costs_a_check_not_a_log_call_each(rclpy_context):
    """Each refused command went through rclpy's throttled warning, which looks its caller up
    (``inspect``) even when it suppresses the line: ~0.3 ms of CPU a command, more than the
    driver's real work. A refused command now costs a counter and a time check."""
    node = make_node(context=rclpy_context)         # not configured: every command is ignored
    try:
        msg = CylinderCommand(position=[0.01] * 16)
        node._on_command(msg)                       # the one line a second that is logged
        n = 1000
        t0 = time.thread_time()
        for _ in range(n):
            node._on_command(msg)
        per_command = (time.thread_time() - t0) / n
        assert node.counters['ignored_unconfigured'] == n + 1
        assert per_command < 50e-6, f'{per_command * 1e6:.0f} us of CPU per refused command'
    finally:
        node.destroy_node()
