"""System tests of ``configuration_controller`` on the simulated arm: three processes over DDS.

``sim_hardware`` (scene ``hanging``: gravity, gas dynamics, PCC dynamics, 120 Hz mocap with
0.2 mm noise; it publishes ``/clock``), ``state_estimator`` and ``configuration_controller``
(both ``use_sim_time``) run as separate processes; this test drives ``arm/shape`` from its own
node. Every graph starts from the hanging straight arm with segment 1 (the base) passive, as in
the paper's Sec. 6.2.4 experiments (Figs. 25–26).

Steady-state error: the mean of ``κ_meas − κ_f`` over :data:`SS_WINDOW` s of sim time after
success, per active segment; the issue asks for |mean| ≤ 0.05 1/m (the paper reports up to
0.11 1/m: S shape −0.11 ± 0.03 on segment 2, ``shared/data/paper_facts.yaml``).
"""
from __future__ import annotations

import json
import math
import os
import threading
import time

import numpy as np
import pytest

GOAL_S = [0.0, 5.0, -10.0, 20.0]       # Fig. 25: segments 2..4
GOAL_C = [0.0, -5.0, 5.0, 20.0]        # Fig. 26
ACTIVE = [False, True, True, True]     # segment 1 passive
# Faster than the controller's defaults (3 1/(m s), 3 1/(m s^2)) to keep the tests short: the
# tip's 20 1/m takes t_f = 20/6 + 1 = 4.3 s.
LIMITS = {'max_velocity': 6.0, 'max_acceleration': 6.0}
SS_WINDOW = 2.0                        # s of sim time after success
SS_LIMIT = 0.05                        # 1/m, mean steady-state error per active segment
RTF = os.environ.get('SOFTARM_TEST_RTF', '1.0')  # sim s per wall s asked of sim_hardware


def _start_graph(processes, executable, controller_args=()):
    sim = processes.start([str(executable('softarm_sim', 'sim_hardware')), '--ros-args',
                           '-p', 'scene:=hanging', '-p', f'real_time_factor:={RTF}'], name='sim_hardware')
    est = processes.start([str(executable('softarm_perception', 'state_estimator')), '--ros-args',
                           '-p', 'use_sim_time:=true'], name='state_estimator')
    ctrl = processes.start([str(executable('softarm_control', 'configuration_controller')), '--ros-args',
                            '-p', 'use_sim_time:=true', *controller_args], name='configuration_controller')
    return sim, est, ctrl


class Client:
    """The test's own node: the arm/shape action client and an arm/state recorder (sim stamps)."""

    def __init__(self, ctx):
        from softarm_ros.actions import ActionClient   # rclpy's can drop the answer (rclpy#1123)
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from softarm_msgs.action import ShapeTarget
        from softarm_msgs.msg import ArmState, CylinderCommand

        self.ShapeTarget = ShapeTarget
        self.node = Node('controller_system_test', context=ctx)
        self.client = ActionClient(self.node, ShapeTarget, 'arm/shape')
        self.lock = threading.Lock()
        self.states: list[tuple[float, np.ndarray]] = []
        self.commands: list[tuple[float, np.ndarray]] = []
        self.feedback: list[float] = []
        self.node.create_subscription(ArmState, 'arm/state', self._on_state, 50)
        self.node.create_subscription(CylinderCommand, 'cylinders/command', self._on_cmd, 50)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self.ex.spin, daemon=True)
        self.thread.start()

    def _on_state(self, msg):
        if msg.valid:
            with self.lock:
                self.states.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
                                    np.asarray(msg.curvature)))

    def _on_cmd(self, msg):
        with self.lock:
            self.commands.append((time.monotonic(), np.asarray(msg.position)))

    def sim_time(self) -> float:
        with self.lock:
            return self.states[-1][0] if self.states else -math.inf

    def wait_ready(self, timeout=60.0):
        assert self.client.wait_for_server(timeout_sec=timeout), 'arm/shape server not found'
        wait(lambda: len(self.states) > 10, timeout, 'arm/state from the estimator')
        # A service response can be lost while discovery is still matching the server's response
        # writer to this client: warm the goal and result services up with harmless invalid
        # goals (aborted at once, nothing moves) until one round trip completes.
        deadline = time.monotonic() + timeout
        while True:
            assert time.monotonic() < deadline, 'no goal round trip with the controller'
            fut = self.client.send_goal_async(self.ShapeTarget.Goal())
            t0 = time.monotonic()
            while not fut.done() and time.monotonic() - t0 < 2.0:
                time.sleep(0.02)
            if not fut.done():
                continue
            res = fut.result().get_result_async()
            t0 = time.monotonic()
            while not res.done() and time.monotonic() - t0 < 2.0:
                time.sleep(0.02)
            if res.done():
                assert 'invalid goal' in res.result().result.message
                return

    def send(self, curvature, active=ACTIVE, **kw):
        goal = self.ShapeTarget.Goal(curvature=[float(x) for x in curvature], active=list(active), **kw)
        fut = self.client.send_goal_async(goal, feedback_callback=lambda m: self.feedback.append(time.monotonic()))
        wait(fut.done, 20.0, 'goal response')
        gh = fut.result()
        assert gh.accepted
        return gh

    def result(self, gh, timeout):
        fut = gh.get_result_async()
        wait(fut.done, timeout, 'goal result')
        return fut.result()

    def close(self):
        self.ex.shutdown(timeout_sec=2.0)
        self.thread.join(timeout=5.0)
        self.node.destroy_node()


def wait(pred, timeout, what):
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, f'timed out after {timeout} s waiting for {what}'
        time.sleep(0.02)


@pytest.fixture
def graph(processes, executable, rclpy_context):
    procs = _start_graph(processes, executable)
    client = Client(rclpy_context)
    try:
        client.wait_ready()
        yield client, procs, processes
    finally:
        client.close()


def _steady_state(client, goal, t_from):
    """Mean and std of measured − goal over SS_WINDOW s of sim time from ``t_from``."""
    wait(lambda: client.sim_time() >= t_from + SS_WINDOW, 60.0, 'the steady-state window')
    with client.lock:
        k = np.array([s for t, s in client.states if t_from <= t <= t_from + SS_WINDOW])
    err = k - np.asarray(goal)
    return err.mean(axis=0), err.std(axis=0), len(k)


@pytest.mark.system
@pytest.mark.slow
@pytest.mark.parametrize('shape,goal', [('S', GOAL_S), ('C', GOAL_C)])
def test_shape_from_hanging_straight_arm(graph, shape, goal):
    client, _, _ = graph
    wall0 = time.monotonic()
    res = client.result(client.send(goal, **LIMITS), timeout=90.0)
    assert res.status == 4, res.result.message  # STATUS_SUCCEEDED
    r = res.result
    assert r.success and len(r.error) == 4
    t_succ = client.sim_time()
    mean, std, n = _steady_state(client, goal, t_succ)
    print(json.dumps({'shape': shape, 'ss_mean': mean[1:].round(4).tolist(),
                      'ss_std': std[1:].round(4).tolist(), 'samples': n, 'elapsed_sim': r.elapsed,
                      'wall': round(time.monotonic() - wall0, 1)}))
    assert n > 60  # the window holds real data (120 Hz mocap, 2 s)
    assert np.all(np.abs(mean[1:]) <= SS_LIMIT), f'steady-state mean error {mean[1:]} 1/m'
    # the passive base segment's four cylinders stayed at the neutral position
    with client.lock:
        cmds = [c for _, c in client.commands]
    assert cmds and all(np.all(c[:4] == 0.0) for c in cmds)
    # feedback at >= 10 Hz of sim time: at least ~10 per sim second of the goal
    assert len(client.feedback) >= 10 * r.elapsed * 0.8


@pytest.mark.system
@pytest.mark.slow
def test_validation_preemption_cancel_and_stale_measurements_on_the_sim(graph):
    """One graph for the goal-handling cases, ending with the estimator killed mid-goal."""
    client, (sim, est, ctrl), processes = graph
    for bad, why in (([0.0, 5.0, -10.0], 'one entry per segment'),
                     ([0.0, 5.0, -10.0, 40.0], 'outside its limits'),
                     ([0.0, float('nan'), 0.0, 0.0], 'finite')):
        res = client.result(client.send(bad), timeout=20.0)
        assert res.status == 6 and why in res.result.message
    gh1 = client.send(GOAL_S, **LIMITS)
    wait(lambda: len(client.feedback) > 15, 30.0, 'the first goal under way')
    gh2 = client.send(GOAL_C, **LIMITS)
    res1 = client.result(gh1, timeout=20.0)
    assert res1.status == 6 and 'preempted' in res1.result.message
    n_fb = len(client.feedback)
    wait(lambda: len(client.feedback) > n_fb + 15, 30.0, 'the second goal under way')
    cancel = gh2.cancel_goal_async()
    wait(cancel.done, 20.0, 'cancel response')
    res2 = client.result(gh2, timeout=20.0)
    assert res2.status == 5, res2.result.message  # STATUS_CANCELED
    time.sleep(0.5)
    with client.lock:
        n0 = len(client.commands)
        held = client.commands[-1][1]
    time.sleep(1.0)
    with client.lock:
        later = [c for _, c in client.commands[n0:]]
    assert later and all(np.array_equal(c, held) for c in later)
    # stale measurements: stop the estimator mid-goal; /clock goes on, arm/state stops
    gh3 = client.send(GOAL_S, **LIMITS)
    n_fb = len(client.feedback)
    wait(lambda: len(client.feedback) > n_fb + 15, 30.0, 'the third goal under way')
    processes.stop(est)  # SIGINT, then SIGKILL after 10 s
    res3 = client.result(gh3, timeout=30.0)
    assert res3.status == 6 and 'stale measurements' in res3.result.message, res3.result.message
    time.sleep(0.5)
    with client.lock:
        n0 = len(client.commands)
        held = client.commands[-1][1]
    time.sleep(1.5)
    with client.lock:
        later = [c for _, c in client.commands[n0:]]
    assert later, 'held targets must be republished (hold_rate) for the drivers'
    assert all(np.array_equal(c, held) for c in later)
    # resume only on a new goal, and that needs measurements: refused with the reason
    res = client.result(client.send(GOAL_S), timeout=20.0)
    assert res.status == 6 and 'no valid arm/state' in res.result.message
