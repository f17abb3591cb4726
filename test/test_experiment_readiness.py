"""``softarm_experiment --attach`` starts a trial only once the graph can run it.

The graph here is a TEST DOUBLE (``_GraphDouble``, below), not the simulator: one node that
publishes ``arm/state`` stamped on its own simulated clock (from 0 s, 50 Hz), serves ``arm/shape``
(the arm takes the goal's shape at once and the goal succeeds 0.2 s later) and reports a
``double: control`` status on ``/diagnostics`` as the configuration controller does. Each test
holds back one thing the loop needs, as a real graph coming up on a loaded machine does, and
releases it once the experiment is waiting. The experiment is the installed executable in its
own process with its subprocess recorder, over DDS on this test's domain; its numbers come
from the bag.
"""
from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.system]

GOAL = [0.0, 5.0, -10.0, 20.0]


class _GraphDouble:
    """TEST DOUBLE of an attached simulated graph (see the module docstring).

    :param clock_late: create the ``/clock`` publisher only once the experiment subscribes to
        ``arm/state`` and 1 s has passed (its discovery then comes after the first state).
    :param refuse_states_for: report ``stamps_refused`` growing (its clock not started) and
        abort goals with the controller's reason for this long after the experiment subscribes
        to ``arm/state``, s of wall time.
    """

    def __init__(self, context, clock_late: bool = False, refuse_states_for: float = 0.0):
        from rclpy.action import ActionServer
        from rclpy.callback_groups import ReentrantCallbackGroup
        from rosgraph_msgs.msg import Clock
        from softarm_msgs.action import ShapeTarget
        from softarm_msgs.msg import ArmState
        from diagnostic_msgs.msg import DiagnosticArray

        import rclpy
        from softarm_ros.executors import MultiThreadedExecutor   # rclpy#1452

        self.ShapeTarget, self.ArmState, self.Clock = ShapeTarget, ArmState, Clock
        self.clock_late, self.refuse_states_for = clock_late, refuse_states_for
        self.node = rclpy.create_node('graph_double', context=context)
        self.kappa = [0.0] * 4
        self.t0 = time.monotonic()
        self.seen_at: float | None = None          # when the experiment subscribed to arm/state
        self.accepted = self.refused = 0
        self.goals_refused = 0
        self.state_pub = self.node.create_publisher(ArmState, 'arm/state', 10)
        self.diag_pub = self.node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.clock_pub = None if clock_late else self.node.create_publisher(Clock, '/clock', 10)
        self.server = ActionServer(self.node, ShapeTarget, 'arm/shape', self._execute,
                                   callback_group=ReentrantCallbackGroup())
        self.node.create_timer(0.02, self._tick)
        self.node.create_timer(0.5, self._diagnostics)
        self.executor = MultiThreadedExecutor(num_threads=2, context=context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 - the context is shut down under the thread at the end
            pass

    def sim_time(self) -> float:
        return time.monotonic() - self.t0

    def _refusing(self) -> bool:
        return self.seen_at is None or time.monotonic() - self.seen_at < self.refuse_states_for

    def _tick(self) -> None:
        from builtin_interfaces.msg import Time

        t = self.sim_time()
        stamp = Time(sec=int(t), nanosec=int((t % 1.0) * 1e9))
        if self.seen_at is None and any(i.node_name == 'softarm_experiment'
                                        for i in self.node.get_subscriptions_info_by_topic('/arm/state')):
            self.seen_at = time.monotonic()
        if self.clock_pub is None and self.seen_at is not None and time.monotonic() - self.seen_at > 1.0:
            self.clock_pub = self.node.create_publisher(self.Clock, '/clock', 10)
        if self.clock_pub is not None:
            self.clock_pub.publish(self.Clock(clock=stamp))
        msg = self.ArmState(curvature=list(self.kappa), length=[0.115, 0.105, 0.095, 0.071], valid=True)
        msg.header.stamp = stamp
        self.state_pub.publish(msg)
        if self._refusing():
            self.refused += 1
        else:
            self.accepted += 1

    def _diagnostics(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        values = {'state': 'idle', 'stamps_accepted': self.accepted, 'stamps_refused': self.refused,
                  'last_stamp': f'{-math.inf if self._refusing() else self.sim_time():.9f}'}
        st = DiagnosticStatus(name='double: control', message='idle',
                              values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        msg = DiagnosticArray(status=[st])
        t = self.sim_time()
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), int((t % 1.0) * 1e9)
        self.diag_pub.publish(msg)

    def _execute(self, handle):
        goal = list(handle.request.curvature)
        if self._refusing():
            self.goals_refused += 1
            handle.abort()
            return self.ShapeTarget.Result(success=False, message='no valid arm/state within the last '
                                           '0.5 s: cannot start from the measured shape')
        self.kappa = goal
        end = time.monotonic() + 0.2
        while time.monotonic() < end:   # test double only: a real server never waits in a callback
            time.sleep(0.01)
        handle.succeed()
        return self.ShapeTarget.Result(success=True, message='reached', curvature_final=goal,
                                       error=[0.0] * 4, elapsed=0.2)

    def close(self):
        self.executor.shutdown()
        self.thread.join(5.0)
        self.server.destroy()
        self.node.destroy_node()


def _attach(processes, executable, tmp_path: Path):
    out = tmp_path / 'run'
    proc = processes.start([str(executable('softarm_control', 'softarm_experiment')), 's_shape', '--attach',
                            '--trials', '1', '--out', str(out), '--no-progress'], name='softarm_experiment')
    rc = proc.popen.wait(timeout=120)
    return rc, proc.output(), out


def test_attach_follows_a_clock_discovered_after_the_first_state(processes, executable, rclpy_context,
                                                                  tmp_path: Path):
    """arm/state stamped on a simulated clock whose /clock publisher is discovered late: the
    run follows /clock once it appears (the trial's window and the bag's stamps share a clock),
    so the steady-state error comes out."""
    double = _GraphDouble(rclpy_context, clock_late=True)
    try:
        rc, log, out = _attach(processes, executable, tmp_path)
    finally:
        double.close()
    assert rc == 0, log[-4000:]
    s = json.loads((out / 'summary.json').read_text())
    tr = s['trials'][0]
    assert s['n_succeeded'] == 1 and tr['samples'] > 20, tr
    assert tr['steady_state_error'] is not None and max(abs(e) for e in tr['steady_state_error'][1:]) < 1e-9
    assert 0.0 < tr['t_start'] < 1e6        # the simulated clock, not the wall clock


def test_attach_waits_until_the_controller_takes_the_states(processes, executable, rclpy_context,
                                                           tmp_path: Path):
    """The controller refuses arm/state for 3 s after the experiment sees the first one (as a
    controller whose /clock has not started does): no goal is sent before it takes them."""
    double = _GraphDouble(rclpy_context, refuse_states_for=3.0)
    try:
        rc, log, out = _attach(processes, executable, tmp_path)
    finally:
        double.close()
    assert rc == 0, log[-4000:]
    assert double.goals_refused == 0
    s = json.loads((out / 'summary.json').read_text())
    assert s['n_succeeded'] == 1, s['trials']
