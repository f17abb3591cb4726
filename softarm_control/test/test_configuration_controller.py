"""Node tests of ``configuration_controller`` on a private context, closed around a TEST DOUBLE.

The double (:class:`FakeArmPlant`, *not* the simulator) stands in for sim_hardware +
state_estimator: it turns ``cylinders/command`` into channel volumes, maps them through the core
fill → bend map (:func:`softarm.actuation.bend_from_channel_volumes`, treating displaced volume as
fill), adds a constant gravity-like offset the PI has to integrate away, lags the result
(first order) and publishes ``arm/state`` at 100 Hz. Against the real simulator see
``test/test_controller_system.py``.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from softarm_msgs.action import ShapeTarget
from softarm_msgs.msg import ArmState, CylinderCommand
# the client sends from the test's thread while another spins: rclpy's can drop the answer (rclpy#1123)
from softarm_ros.actions import ActionClient

from softarm.actuation import bend_from_channel_volumes
from softarm.arm import ArmSpec
from softarm_control.configuration_controller import make_node

SPEC = ArmSpec.default()
GOAL_S = [0.0, 5.0, -10.0, 20.0]
ACTIVE = [False, True, True, True]
FAST = [Parameter('max_velocity', value=20.0), Parameter('max_acceleration', value=40.0),
        Parameter('settle_time', value=0.3), Parameter('goal_timeout', value=5.0),
        Parameter('stale_timeout', value=1.0), Parameter('hold_rate', value=20.0),
        Parameter('kp', value=[4e-4] * 4), Parameter('ki', value=[4e-3] * 4),
        Parameter('gas_volume0', value=0.0)]  # the double's gas is incompressible


class FakeArmPlant(Node):
    """TEST DOUBLE of sim_hardware + state_estimator: cylinders/command -> arm/state (100 Hz)."""

    def __init__(self, context, tau: float = 0.15, offset=(0.0, -1.0, 0.8, -1.5)):
        super().__init__('fake_arm_plant', context=context)
        self.kappa = np.zeros(SPEC.n_segments)
        self.positions = np.zeros(SPEC.n_channels)
        self.tau, self.offset = tau, np.asarray(offset)
        self.publishing = True
        self.commands: list[tuple[float, np.ndarray]] = []
        self.references: list[tuple[float, np.ndarray]] = []
        self.lock = threading.Lock()
        self.pub = self.create_publisher(ArmState, 'arm/state', 10)
        self.create_subscription(CylinderCommand, 'cylinders/command', self._on_cmd, 10)
        self.create_subscription(ArmState, 'arm/reference', self._on_ref, 10)
        self.create_timer(0.01, self._tick)

    def _on_cmd(self, msg):
        with self.lock:
            self.positions = np.asarray(msg.position)
            self.commands.append((time.monotonic(), self.positions.copy()))

    def _on_ref(self, msg):
        with self.lock:
            self.references.append((time.monotonic(), np.asarray(msg.curvature)))

    def _tick(self):
        with self.lock:
            vol = (self.positions * SPEC.cylinder_area).reshape(SPEC.n_segments, 4)
            k_ss = bend_from_channel_volumes(vol, SPEC)[0] + self.offset
            self.kappa += 0.01 / self.tau * (k_ss - self.kappa)
            if not self.publishing:
                return
            msg = ArmState()
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.curvature = self.kappa.tolist()
            msg.valid = True
            self.pub.publish(msg)


class Harness:
    def __init__(self, ctx, overrides, plant=True):
        self.ctrl = make_node(context=ctx, parameter_overrides=overrides)
        self.plant = FakeArmPlant(ctx) if plant else None
        self.client_node = Node('test_client', context=ctx)
        self.client = ActionClient(self.client_node, ShapeTarget, 'arm/shape')
        self.feedback: list[tuple[float, ShapeTarget.Feedback]] = []
        self.ex = SingleThreadedExecutor(context=ctx)
        for n in (self.ctrl, self.plant, self.client_node):
            if n is not None:
                self.ex.add_node(n)
        self.thread = threading.Thread(target=self.ex.spin, daemon=True)
        self.thread.start()
        assert self.client.wait_for_server(timeout_sec=10.0)
        if plant:  # the controller has heard the plant (discovery done)
            wait_for(lambda: self.ctrl._meas is not None, 10.0, 'a first arm/state')

    def send(self, curvature, active=ACTIVE, **kw):
        goal = ShapeTarget.Goal(curvature=[float(x) for x in curvature], active=list(active), **kw)
        fut = self.client.send_goal_async(goal, feedback_callback=lambda m: self.feedback.append(
            (time.monotonic(), m.feedback)))
        wait_future(fut, 5.0)
        gh = fut.result()
        assert gh.accepted  # every goal is accepted; invalid ones are aborted with the reason
        return gh

    def result(self, gh, timeout=15.0):
        fut = gh.get_result_async()
        wait_future(fut, timeout)
        return fut.result()

    def close(self):
        self.ex.shutdown(timeout_sec=2.0)
        self.thread.join(timeout=5.0)
        for n in (self.ctrl, self.plant, self.client_node):
            if n is not None:
                n.destroy_node()


def wait_future(fut, timeout):
    deadline = time.monotonic() + timeout
    while not fut.done():
        assert time.monotonic() < deadline, 'timed out waiting for a future'
        time.sleep(0.01)


def wait_for(pred, timeout, what='condition'):
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.01)


@pytest.fixture
def harness(rclpy_context):
    h = Harness(rclpy_context, FAST)
    try:
        yield h
    finally:
        h.close()


def test_s_shape_success_passive_base_and_feedback_rate(harness):
    h = harness
    t0 = time.monotonic()
    gh = h.send(GOAL_S)
    res = h.result(gh)
    assert res.status == 4, res.result.message  # STATUS_SUCCEEDED
    r = res.result
    assert r.success and 'reached the goal' in r.message
    assert np.all(np.abs(np.asarray(r.error)[1:]) <= 0.25)
    # the PI integrated the plant's offsets away
    with h.plant.lock:
        k = h.plant.kappa.copy()
        cmds = [c for _, c in h.plant.commands]
    np.testing.assert_allclose(k[1:], GOAL_S[1:], atol=0.25)
    # passive base segment: its four cylinders stay at the neutral position (0) in every command
    assert cmds and all(np.all(c[:4] == 0.0) for c in cmds)
    # single allocation: only the in-plane pair (k = 0, 2) of each active segment moves
    assert all(np.all(c.reshape(4, 4)[:, [1, 3]] == 0.0) for c in cmds)
    assert cmds[-1][4 * 3 + 2] > 0 and cmds[-1][4 * 2 + 0] > 0  # tip bends +, segment 3 bends -
    # feedback at >= 10 Hz while the goal ran
    fb_t = [t for t, _ in h.feedback]
    assert len(fb_t) >= 10 * (fb_t[-1] - fb_t[0]) * 0.8 and np.max(np.diff(fb_t)) < 0.2
    assert time.monotonic() - t0 < 15


@pytest.mark.parametrize('curvature,active,kw,reason', [
    ([0.0, 5.0, -10.0], ACTIVE, {}, 'one entry per segment'),
    ([0.0, 5.0, math.nan, 20.0], ACTIVE, {}, 'finite'),
    ([0.0, 5.0, -10.0, 45.0], ACTIVE, {}, 'outside its limits'),
    ([0.0, 5.0, -10.0, 20.0], [True, False], {}, 'active must be empty or have one entry'),
    ([0.0, 5.0, -10.0, 20.0], ACTIVE, {'max_velocity': -1.0}, 'max_velocity'),
])
def test_invalid_goals_are_aborted_with_the_reason(harness, curvature, active, kw, reason):
    r = harness.result(harness.send(curvature, active, **kw), timeout=5.0)
    assert r.status == 6  # STATUS_ABORTED
    assert not r.result.success and r.result.message.startswith('invalid goal') and reason in r.result.message


def test_invalid_goal_leaves_the_running_goal_alone(harness):
    h = harness
    gh = h.send(GOAL_S)
    time.sleep(0.3)
    bad = h.result(h.send([0.0, 50.0, 0.0, 0.0]), timeout=5.0)
    assert bad.status == 6 and 'outside its limits' in bad.result.message
    assert h.result(gh).status == 4


def test_passive_segment_out_of_limits_is_not_checked_but_active_one_is(harness):
    """The base segment's value is unused when it is passive (paper: base left passive)."""
    r = harness.result(harness.send([99.0, 1.0, 1.0, 1.0]))
    assert r.status == 4, r.result.message
    r = harness.result(harness.send([99.0, 1.0, 1.0, 1.0], active=[]), timeout=5.0)
    assert r.status == 6 and 'segment 0' in r.result.message


def test_preemption_continues_from_the_current_reference(harness):
    h = harness
    gh1 = h.send(GOAL_S, max_velocity=4.0, max_acceleration=8.0)
    time.sleep(1.0)
    t_pre = time.monotonic()
    gh2 = h.send([0.0, -5.0, 5.0, 10.0])
    r1 = h.result(gh1, timeout=5.0)
    assert r1.status == 6 and 'preempted' in r1.result.message
    r2 = h.result(gh2)
    assert r2.status == 4, r2.result.message
    with h.plant.lock:
        refs = [(t, k) for t, k in h.plant.references]
    before = [k for t, k in refs if t < t_pre][-1]
    after = [k for t, k in refs if t > t_pre + 0.05][0]
    # no jump: the new trajectory starts where the old reference was (velocity <= 20 1/(m s))
    assert np.max(np.abs(after[1:] - before[1:])) < 2.0
    assert abs(before[3]) > 1.0  # the first goal was really under way


def test_cancel_holds_the_cylinders(harness):
    h = harness
    gh = h.send(GOAL_S, max_velocity=4.0, max_acceleration=8.0)
    time.sleep(1.0)
    fut = gh.cancel_goal_async()
    wait_future(fut, 5.0)
    r = h.result(gh, timeout=5.0)
    assert r.status == 5, r.result.message  # STATUS_CANCELED
    time.sleep(0.2)
    with h.plant.lock:
        n0 = len(h.plant.commands)
        held = h.plant.commands[-1][1]
    time.sleep(0.5)
    with h.plant.lock:
        later = [c for _, c in h.plant.commands[n0:]]
    assert len(later) >= 5  # republished at hold_rate (20 Hz) so a driver's timeout never fires
    assert all(np.array_equal(c, held) for c in later)
    assert np.any(held != 0.0)


def test_stale_measurements_hold_and_abort_and_resume_only_on_a_new_goal(harness):
    h = harness
    gh = h.send(GOAL_S, max_velocity=4.0, max_acceleration=8.0)
    time.sleep(1.0)
    h.plant.publishing = False
    t_stop = time.monotonic()
    r = h.result(gh, timeout=5.0)
    assert r.status == 6 and 'stale measurements' in r.result.message
    assert time.monotonic() - t_stop < 2.5  # stale_timeout 1 s + watchdog period (+ load)
    time.sleep(0.2)
    with h.plant.lock:
        held = h.plant.commands[-1][1]
        n0 = len(h.plant.commands)
    h.plant.publishing = True           # measurements come back ...
    time.sleep(0.5)
    with h.plant.lock:
        later = [c for _, c in h.plant.commands[n0:]]
    assert later and all(np.array_equal(c, held) for c in later)  # ... but it keeps holding
    r = h.result(h.send(GOAL_S))  # a new goal resumes
    assert r.status == 4, r.result.message


def test_no_measurement_aborts_with_the_reason(rclpy_context):
    h = Harness(rclpy_context, FAST, plant=False)
    try:
        r = h.result(h.send(GOAL_S), timeout=5.0)
        assert r.status == 6 and 'no valid arm/state' in r.result.message
    finally:
        h.close()


def test_gains_change_at_run_time_and_are_validated(harness):
    node = harness.ctrl
    ok = node.set_parameters([Parameter('kp', value=[1e-4, 2e-4, 3e-4, 4e-4])])[0]
    assert ok.successful
    np.testing.assert_allclose(node.loop.pi.gains.kp, [1e-4, 2e-4, 3e-4, 4e-4])
    for bad, why in (([1e-4] * 3, 'one entry per segment'), ([-1e-4] * 4, '>= 0'),
                     ([math.inf] * 4, 'finite')):
        res = node.set_parameters([Parameter('ki', value=bad)])[0]
        assert not res.successful and why in res.reason
    np.testing.assert_allclose(node.loop.pi.gains.ki, [4e-3] * 4)
    res = node.set_parameters([Parameter('stale_timeout', value=2.0)])[0]
    assert not res.successful  # read-only
    assert node.set_parameters([Parameter('feedforward', value=True)])[0].successful
    assert node.loop.feedforward
    # the new gains are in use: a goal still succeeds
    r = harness.result(harness.send(GOAL_S))
    assert r.status == 4, r.result.message


def test_fixed_rate_mode_drives_the_loop_from_a_timer(rclpy_context):
    """control_mode fixed_rate: steps at control_rate on the latest measurement (node clock)."""
    h = Harness(rclpy_context, FAST + [Parameter('control_mode', value='fixed_rate'),
                                       Parameter('control_rate', value=40.0)])
    try:
        r = h.result(h.send(GOAL_S))
        assert r.status == 4, r.result.message
        with h.plant.lock:
            t = [tc for tc, _ in h.plant.commands]
        rate = (len(t) - 1) / (t[-1] - t[0])
        assert 25.0 < rate < 45.0  # 40 Hz timer (the plant publishes at 100 Hz)
    finally:
        h.close()


def test_a_running_goal_leaves_the_events_executor_idle_between_measurements(rclpy_context):
    """On rclpy's EventsExecutor (what ``main`` spins) a goal must cost only its control steps: an
    execute callback that awaits the goal's end is resumed without pause there, and the node held
    a whole core for as long as a goal ran (1.0 core against 0.07 while holding)."""
    from softarm_ros.executors import events_executor

    ctrl = make_node(context=rclpy_context, parameter_overrides=FAST)
    plant = FakeArmPlant(rclpy_context)
    client_node = Node('test_client', context=rclpy_context)
    client = ActionClient(client_node, ShapeTarget, 'arm/shape')
    peers = SingleThreadedExecutor(context=rclpy_context)
    for n in (plant, client_node):
        peers.add_node(n)
    thread = threading.Thread(target=peers.spin, daemon=True)
    thread.start()
    ex = events_executor(context=rclpy_context)       # the controller's, spun by this thread
    ex.add_node(ctrl)

    def spin_until(pred, timeout, what):
        deadline = time.monotonic() + timeout
        while not pred():
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            ex.spin_once(timeout_sec=0.05)
    try:
        assert client.wait_for_server(timeout_sec=10.0)
        spin_until(lambda: ctrl._meas is not None, 10.0, 'a first arm/state')
        send = client.send_goal_async(ShapeTarget.Goal(curvature=GOAL_S, active=ACTIVE, max_velocity=1.0))
        spin_until(send.done, 10.0, 'the goal response')
        assert send.result().accepted
        result = send.result().get_result_async()
        spin_until(lambda: ctrl.cycles > 10, 10.0, 'control steps')
        cycles0, cpu0, t0 = ctrl.cycles, time.thread_time(), time.monotonic()
        while time.monotonic() - t0 < 1.5:
            ex.spin_once(timeout_sec=0.05)
        cpu = (time.thread_time() - cpu0) / (time.monotonic() - t0)
        assert ctrl.cycles - cycles0 > 20 and not result.done()      # the goal ran, stepped by arm/state
        assert cpu < 0.3, f'the controller thread used {cpu:.2f} CPU-s per s while its goal ran'
        send.result().cancel_goal_async()
        spin_until(result.done, 10.0, 'the canceled result')
        assert result.result().status == 5                           # STATUS_CANCELED
    finally:
        ex.shutdown()
        peers.shutdown(timeout_sec=2.0)
        thread.join(timeout=5.0)
        for n in (ctrl, plant, client_node):
            n.destroy_node()


def test_a_backlog_of_states_is_answered_newest_first_and_the_skipped_are_counted(rclpy_context):
    """States that queue up while the controller is busy were answered one by one or dropped
    uncounted (a queue depth of 1); it answers the newest waiting and counts the others, on
    ``/diagnostics`` too (on the EventsExecutor ``main`` spins)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from softarm_ros.executors import events_executor

    ctrl = make_node(context=rclpy_context, parameter_overrides=FAST)
    client_node = Node('test_client', context=rclpy_context)
    client = ActionClient(client_node, ShapeTarget, 'arm/shape')
    seen, commands, skipped_diag = [], [], []
    client_node.create_subscription(ArmState, 'arm/state', lambda m: seen.append(m), 100)
    client_node.create_subscription(CylinderCommand, 'cylinders/command', lambda m: commands.append(
        m.header.stamp.sec * 10**9 + m.header.stamp.nanosec), 100)
    client_node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: skipped_diag.extend(
        int(kv.value) for st in m.status for kv in st.values if kv.key == 'states_skipped'), 10)
    pub = client_node.create_publisher(ArmState, 'arm/state', 10)
    peers = SingleThreadedExecutor(context=rclpy_context)
    peers.add_node(client_node)
    thread = threading.Thread(target=peers.spin, daemon=True)
    thread.start()
    ex = events_executor(context=rclpy_context)       # the controller's, spun by this thread only
    ex.add_node(ctrl)

    def spin_until(pred, timeout, what):
        deadline = time.monotonic() + timeout
        while not pred():
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            ex.spin_once(timeout_sec=0.05)

    def publish(t_ns):
        msg = ArmState(curvature=[0.0, 1.0, -1.0, 2.0], valid=True)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 10**9)
        pub.publish(msg)
        return msg.header.stamp
    try:
        assert client.wait_for_server(timeout_sec=10.0)
        deadline = time.monotonic() + 10.0
        while ctrl._meas is None:                       # discovery: until the controller hears us
            assert time.monotonic() < deadline, 'the controller never heard arm/state'
            publish(ctrl.get_clock().now().nanoseconds)
            ex.spin_once(timeout_sec=0.1)
        send = client.send_goal_async(ShapeTarget.Goal(curvature=GOAL_S, active=ACTIVE, max_velocity=1.0))
        spin_until(send.done, 10.0, 'the goal response')
        assert send.result().accepted
        for _ in range(5):                               # one at a time: each answered
            stamp = publish(ctrl.get_clock().now().nanoseconds)
            spin_until(lambda: ctrl._meas_stamp_msg == stamp and commands, 10.0, 'an answer')
        n = 20
        t0 = ctrl.get_clock().now().nanoseconds
        stamps = [t0 + k * 10**5 for k in range(n)]     # 0.1 ms apart, after every earlier one
        seen.clear()
        for t in stamps:                                # while the controller is not spun
            publish(t)
        wait_for(lambda: len(seen) >= n, 10.0, 'the burst delivered')
        cycles0, skipped0 = ctrl.cycles, ctrl.states_skipped
        spin_until(lambda: stamps[-1] in commands, 10.0, 'the answer to the newest state')
        spin_until(lambda: ctrl.cycles - cycles0 + ctrl.states_skipped - skipped0 == n, 5.0,
                   'every state of the burst answered or counted')
        assert ctrl.states_skipped - skipped0 >= n // 2, (ctrl.cycles - cycles0, ctrl.states_skipped - skipped0)
        answered = [t for t in commands if t in stamps]
        assert len(answered) == ctrl.cycles - cycles0 and answered[-1] == stamps[-1]
        spin_until(lambda: skipped_diag and skipped_diag[-1] == ctrl.states_skipped, 5.0,
                   'states_skipped on /diagnostics')
    finally:
        ex.shutdown()
        peers.shutdown(timeout_sec=2.0)
        thread.join(timeout=5.0)
        for node in (ctrl, client_node):
            node.destroy_node()


def test_a_stream_of_refused_states_costs_a_check_not_a_log_call_each(rclpy_context):
    """Each arm/state refused for its stamp went through rclpy's throttled warning, which looks
    its caller up (``inspect``) even when it suppresses the line: ~0.3 ms of CPU a state. A
    refused state now costs the stamp rule, a counter and a time check."""
    ctrl = make_node(context=rclpy_context, parameter_overrides=FAST)
    try:
        def state(t_ns):
            msg = ArmState(curvature=[0.0, 1.0, -1.0, 2.0], valid=True)
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 10**9)
            return msg
        now = ctrl.get_clock().now().nanoseconds
        ctrl._on_state(state(now))                  # accepted
        old = state(now - 10**8)                    # 0.1 s before it: refused, 'backwards'
        ctrl._on_state(old)                         # the one line a second that is logged
        n = 1000
        t0 = time.thread_time()
        for _ in range(n):
            ctrl._on_state(old)
        per_state = (time.thread_time() - t0) / n
        assert ctrl.stamps.refused['backwards'] == n + 1
        assert per_state < 60e-6, f'{per_state * 1e6:.0f} us of CPU per refused state'
    finally:
        ctrl.destroy_node()
