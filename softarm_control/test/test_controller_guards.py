"""Node tests of ``configuration_controller``'s guards: goal limits, the stamp rule, latched stops.

Real rclpy + DDS in one process on a private context. The test's own node is the rest of the
graph: it publishes ``/clock`` (the controller runs on sim time, as in ``sim`` mode, so the test
sets the time exactly), ``arm/state``, ``cylinders/state`` and ``stage/state``, records
``cylinders/command``, ``arm/reference`` and ``/diagnostics`` and sends ``arm/shape`` goals.
There is no plant: the measured curvature stays where the test puts it (the guards act on
stamps, limits and stop flags, not on the arm's response). One test runs on the system clock
(``emulated`` / ``hardware`` modes) instead.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from softarm_msgs.action import ShapeTarget
from softarm_msgs.msg import ArmState, CylinderCommand, CylinderState, StageState
from softarm_ros.actions import ActionClient

from softarm_control.configuration_controller import default_parameters, make_node
from softarm_control.experiments.definitions import make_spec
from softarm_control.experiments.runner import RETURN_ACCELERATION, RETURN_VELOCITY

GOAL_S = [0.0, 5.0, -10.0, 20.0]
ACTIVE = [False, True, True, True]
PERIOD = 1.0 / 120.0                 # the mocap frame period, s
T0 = 100.0                           # sim time the tests start at, s
STAMP_2038 = 2 ** 31 - 1             # 2038-01-19T03:14:07Z, what a spoofed NatNet frame produced
PARAMS = [Parameter('settle_time', value=0.3), Parameter('goal_timeout', value=30.0),
          Parameter('stale_timeout', value=3.0), Parameter('hold_rate', value=20.0),
          Parameter('kp', value=[4e-4] * 4), Parameter('ki', value=[4e-3] * 4),
          Parameter('gas_volume0', value=0.0)]


def wait_for(pred, timeout=10.0, what='condition'):
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.002)


def _time(t: float) -> Time:
    sec = math.floor(t)
    return Time(sec=int(sec), nanosec=int(round((t - sec) * 1e9)))


def _sec(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


class Peer:
    """The controller plus the test's node (publishers, recorders, the action client)."""

    def __init__(self, ctx, sim_time: bool = True, overrides=()):
        self.sim_time = sim_time
        self.ctrl = make_node(context=ctx, parameter_overrides=[
            *PARAMS, Parameter('use_sim_time', value=sim_time), *overrides])
        self.node = Node('controller_guards_peer', context=ctx)
        self.lock = threading.Lock()
        self.commands: list[tuple[float, np.ndarray]] = []     # (header stamp s, positions)
        self.references: list[tuple[float, np.ndarray]] = []   # (header stamp s, kappa)
        self.diagnostics: list[DiagnosticStatus] = []
        self.kappa = np.zeros(4)
        self.t = T0 if sim_time else None
        self.pub_clock = self.node.create_publisher(Clock, '/clock', 10)
        self.pub_state = self.node.create_publisher(ArmState, 'arm/state', 10)
        self.pub_cyl = self.node.create_publisher(CylinderState, 'cylinders/state', 10)
        self.pub_stage = self.node.create_publisher(StageState, 'stage/state', 10)
        self.node.create_subscription(CylinderCommand, 'cylinders/command', self._on_cmd, 100)
        self.node.create_subscription(ArmState, 'arm/reference', self._on_ref, 100)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.client = ActionClient(self.node, ShapeTarget, 'arm/shape')
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.ctrl)
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self.ex.spin, daemon=True)
        self.thread.start()
        assert self.client.wait_for_server(timeout_sec=10.0)
        for pub in (self.pub_state, self.pub_cyl, self.pub_stage):
            wait_for(lambda p=pub: p.get_subscription_count() > 0, what='the controller subscribing')
        if sim_time:
            wait_for(lambda: self.pub_clock.get_subscription_count() > 0, what='/clock subscriber')
            self.set_clock(T0)

    def _on_cmd(self, msg):
        with self.lock:
            self.commands.append((_sec(msg.header.stamp), np.asarray(msg.position)))

    def _on_ref(self, msg):
        with self.lock:
            self.references.append((_sec(msg.header.stamp), np.asarray(msg.curvature)))

    def _on_diag(self, msg):
        with self.lock:
            self.diagnostics += [s for s in msg.status if s.name == 'configuration_controller: control']

    # -- time and states -----------------------------------------------------------------------
    def now(self) -> float:
        return self.ctrl.get_clock().now().nanoseconds * 1e-9

    def set_clock(self, t: float) -> None:
        """Sim time ``t`` on /clock, awaited at the controller."""
        self.t = t
        msg = Clock(clock=_time(t))
        self.pub_clock.publish(msg)
        target = msg.clock.sec * 10 ** 9 + msg.clock.nanosec
        wait_for(lambda: self.ctrl.get_clock().now().nanoseconds == target, what=f'/clock {t}')

    def state(self, stamp: float | None = None, stamp_msg: Time | None = None) -> str | None:
        """Publish one valid arm/state (stamped ``stamp``, default the clock) and await its
        judgement; return the reason it was refused, or None when it was taken."""
        if stamp_msg is None:
            stamp_msg = _time(self.now() if stamp is None else stamp)
        msg = ArmState(curvature=[float(k) for k in self.kappa], valid=True)
        msg.header.stamp = stamp_msg
        gate = self.ctrl.stamps
        before = (gate.accepted, dict(gate.refused))
        self.pub_state.publish(msg)
        wait_for(lambda: (gate.accepted, gate.refused) != before, what='the controller judging a state')
        return next((k for k, v in gate.refused.items() if v != before[1][k]), None)

    def frame(self, n: int = 1) -> None:
        """``n`` mocap frames: the clock advances one period, a state stamped with it."""
        for _ in range(n):
            if self.sim_time:
                self.set_clock(self.t + PERIOD)
            assert self.state() is None

    def advance(self, seconds: float, step: float = 0.05) -> None:
        """Sim time runs on without any arm/state (a drop-out)."""
        for _ in range(int(round(seconds / step))):
            self.set_clock(self.t + step)

    def stop(self, which: str, stopped: bool) -> None:
        (self.pub_cyl if which == 'cylinders' else self.pub_stage).publish(
            CylinderState(stopped=stopped) if which == 'cylinders' else StageState(stopped=stopped))
        wait_for(lambda: self.ctrl._stopped[which] == stopped, what=f'{which} stopped={stopped}')

    # -- goals ----------------------------------------------------------------------------------
    def send(self, curvature=GOAL_S, active=ACTIVE, **kw):
        fut = self.client.send_goal_async(ShapeTarget.Goal(
            curvature=[float(x) for x in curvature], active=list(active), **kw))
        wait_for(fut.done, what='goal response')
        gh = fut.result()
        assert gh.accepted
        return gh

    def result(self, gh):
        fut = gh.get_result_async()
        wait_for(fut.done, what='goal result')
        return fut.result()

    def running(self, gh) -> bool:
        """The controller still runs this goal."""
        goal = self.ctrl._goal
        return goal is not None and goal.handle is not None and bytes(goal.handle.goal_id.uuid) == \
            bytes(gh.goal_id.uuid)

    def close(self):
        self.ex.shutdown(timeout_sec=2.0)
        self.thread.join(timeout=5.0)
        self.ctrl.destroy_node()
        self.node.destroy_node()


@pytest.fixture
def peer(rclpy_context):
    p = Peer(rclpy_context)
    try:
        p.frame(3)
        yield p
    finally:
        p.close()


# ------------------------------------------------------------------------------------ limits

def test_the_limits_admit_the_defaults_the_experiments_and_the_sine_goals():
    """The hard limits refuse nothing the project itself asks for."""
    d = default_parameters()
    assert d['max_velocity'] <= d['max_velocity_limit'] and d['max_acceleration'] <= d['max_acceleration_limit']
    asks = [(RETURN_VELOCITY, RETURN_ACCELERATION)]
    for c in make_spec('sine_tracking').sine_conditions:      # 1.5x the wave's peaks (sine_trial)
        asks.append((1.5 * c.peak_rate + 0.5, 1.5 * c.peak_acceleration + 1.0))
    for v, a in asks:
        assert v <= d['max_velocity_limit'] and a <= d['max_acceleration_limit'], (v, a)
    # the slowest move at the defaults, over the widest curvature range of the arm, is planned
    from softarm.arm import ArmSpec
    from softarm.trajectory import generate_traj
    spec = ArmSpec.default()
    t_f = generate_traj(spec.kappa_min, spec.kappa_max, d['max_velocity'], d['max_acceleration']).duration
    assert t_f <= d['max_duration']


def test_the_default_velocity_above_its_limit_fails_at_construction(rclpy_context):
    with pytest.raises(ValueError, match='max_velocity_limit'):
        make_node(context=rclpy_context, parameter_overrides=[
            Parameter('max_velocity', value=20.0), Parameter('max_velocity_limit', value=10.0)])


@pytest.mark.parametrize('kw,reason', [
    ({'max_velocity': 1e12}, 'max_velocity 1e+12 is above its limit 100'),
    ({'max_acceleration': 1e12}, 'max_acceleration 1e+12 is above its limit 1000'),
    ({'max_acceleration': 1e-320}, 'not finite or above max_duration 600'),
    ({'max_velocity': 1e-320}, 'not finite or above max_duration 600'),
    ({'max_velocity': 1e-3, 'max_acceleration': 1e-3}, 'above max_duration 600'),
], ids=['velocity-1e12', 'acceleration-1e12', 'acceleration-1e-320', 'velocity-1e-320', 'too-slow'])
def test_a_goal_beyond_the_hard_limits_is_refused_and_the_running_goal_runs_on(peer, kw, reason):
    """1e12 planned a 6 us trajectory (a 41 mm cylinder step in one cycle); 1e-320 an infinite
    one that never timed out. Both are refused with the reason, and the running goal is not
    preempted by them."""
    running = peer.send()
    peer.frame(5)
    assert peer.running(running)
    with peer.lock:
        n_ref = len(peer.references)
        last_ref = peer.references[-1][1]
    res = peer.result(peer.send([0.0, -5.0, 5.0, 10.0], **kw))
    assert res.status == GoalStatus.STATUS_ABORTED and not res.result.success
    assert res.result.message.startswith('invalid goal') and reason in res.result.message, res.result.message
    assert peer.running(running)
    peer.frame(2)
    with peer.lock:
        refs = [k for _, k in peer.references[n_ref:]]
    # the reference goes on along the first goal's trajectory at <= 3 1/(m s)
    assert refs and np.max(np.abs(refs[-1] - last_ref)) <= 3.0 * 3 * PERIOD + 1e-9
    assert peer.ctrl.goals_refused == 1


# ------------------------------------------------------------------------------------ stamps

def _ref_step(peer, n_before: int) -> float:
    with peer.lock:
        refs = [k for _, k in peer.references]
    return float(np.max(np.abs(np.diff(np.asarray(refs[n_before - 1:]), axis=0))))


def test_a_2038_stamp_is_refused_and_the_reference_does_not_jump(peer):
    """The stamp a spoofed NatNet frame produced put the reference at the goal in one step (a
    40.7 mm cylinder step); it is refused, the loop holds, the next true frame goes on."""
    gh = peer.send()
    peer.frame(6)
    with peer.lock:
        n_ref, n_cmd = len(peer.references), len(peer.commands)
    assert peer.state(stamp_msg=Time(sec=STAMP_2038, nanosec=0)) == 'ahead'
    peer.frame(3)
    with peer.lock:
        stamps = [t for t, _ in peer.commands[n_cmd:]] + [t for t, _ in peer.references[n_ref:]]
        cmds = np.asarray([c for _, c in peer.commands[n_cmd - 1:]])
    assert stamps and max(stamps) < 1e6, 'nothing answers the refused state'
    assert _ref_step(peer, n_ref) <= 3.0 * 3 * PERIOD + 1e-9      # no jump toward the goal
    assert np.max(np.abs(np.diff(cmds, axis=0))) < 5e-3            # m: no cylinder step
    assert peer.running(gh)
    assert peer.ctrl.stamps.refused['ahead'] == 1


def test_backwards_and_non_finite_stamps_are_refused(peer):
    peer.send()
    peer.frame(3)
    last = peer.now()
    assert peer.state(stamp=last - 0.5) == 'backwards'
    assert peer.state(stamp=last - 1e-6) == 'backwards'
    assert peer.state(stamp=last) is None                 # the same frame again: no time passes
    peer.frame(2)
    assert peer.ctrl.stamps.refused['backwards'] == 2


def test_fresh_frames_after_a_two_second_dropout_are_taken(peer):
    """The motion capture goes silent for 2 s while the clock runs on; the first frame after
    it is 2 s after the last one, and agrees with the clock: it is a measurement."""
    gh = peer.send(max_velocity=1.0, max_acceleration=1.0)
    peer.frame(3)
    peer.advance(2.0)
    with peer.lock:
        n_ref = len(peer.references)
    peer.frame(3)                        # asserts each state is taken
    assert sum(peer.ctrl.stamps.refused.values()) == 0

    def stepped():     # a state is judged before its cycle's reference is published
        with peer.lock:
            return len(peer.references) >= n_ref + 3

    wait_for(stepped, timeout=5.0, what='a reference for each of the 3 states')
    assert peer.running(gh)
    # but a frame 2 s ahead of the clock is not
    assert peer.state(stamp=peer.now() + 2.0) == 'ahead'


def test_refused_stamps_are_on_diagnostics(peer):
    peer.send()
    peer.frame(2)
    assert peer.state(stamp_msg=Time(sec=STAMP_2038, nanosec=0)) == 'ahead'
    peer.frame(1)

    def warned():
        with peer.lock:
            return [s for s in peer.diagnostics if s.level == DiagnosticStatus.WARN]

    wait_for(warned, timeout=5.0, what='a WARN diagnostic')
    st = warned()[-1]
    values = {kv.key: kv.value for kv in st.values}
    assert 'refused for their stamps' in st.message
    assert values['stamps_refused_ahead'] == '1' and values['state'] == 'goal running'


def test_states_before_the_clock_starts_are_not_stepped_on(rclpy_context):
    p = Peer(rclpy_context, sim_time=True)
    try:
        p.set_clock(0.0)       # /clock says 0: the node's ROS time has not started
        assert p.state(stamp=5.0) == 'before_clock'
        p.set_clock(5.0)
        assert p.state(stamp=5.0) is None
    finally:
        p.close()


def test_a_2038_stamp_is_refused_on_the_system_clock(rclpy_context):
    """``emulated`` / ``hardware`` modes: the controller's clock is the system clock."""
    p = Peer(rclpy_context, sim_time=False)
    try:
        p.frame(3)
        p.send()
        p.frame(3)
        with p.lock:
            n_ref = len(p.references)
        assert p.state(stamp_msg=Time(sec=STAMP_2038, nanosec=0)) == 'ahead'
        assert p.state(stamp=p.now() - 10.0) == 'backwards'
        p.frame(2)
        assert _ref_step(p, n_ref) < 1.0
    finally:
        p.close()


# ------------------------------------------------------------------------------------- stops

@pytest.mark.parametrize('which', ['cylinders', 'stage'])
def test_a_latched_stop_aborts_releases_the_cylinders_and_refuses_goals(peer, which):
    """On ``stopped`` the goal ends, the held targets are not republished (a later enable must
    not re-energise the motors by itself), goals are refused while stopped and taken after."""
    gh = peer.send()
    peer.frame(5)
    peer.stop(which, True)
    res = peer.result(gh)
    assert res.status == GoalStatus.STATUS_ABORTED
    assert res.result.message.startswith(f'{which} stopped (latched)'), res.result.message
    t_quiet = peer.now() + PERIOD / 2         # from here on nothing may be commanded
    ticks = peer.ctrl.watchdog_ticks
    for _ in range(4):
        peer.frame(3)
        peer.advance(0.1)
    wait_for(lambda: peer.ctrl.watchdog_ticks >= ticks + 5, what='watchdog cycles while stopped')
    refused = peer.result(peer.send())
    assert refused.status == GoalStatus.STATUS_ABORTED
    assert refused.result.message.startswith(f'{which} stopped (latched): goals are refused until {which}/enable')
    peer.stop(which, False)                    # enabled: still nothing moves by itself
    ticks = peer.ctrl.watchdog_ticks
    for _ in range(4):
        peer.frame(3)
        peer.advance(0.1)
    wait_for(lambda: peer.ctrl.watchdog_ticks >= ticks + 5, what='watchdog cycles after the enable')
    t_goal = peer.now()
    again = peer.send()
    peer.frame(2)
    wait_for(lambda: peer.commands and peer.commands[-1][0] >= t_goal, what='the new goal commanding')
    with peer.lock:
        between = [t for t, _ in peer.commands if t_quiet <= t < t_goal]
    assert between == [], f'{len(between)} cylinder commands while stopped or after the enable'
    assert peer.running(again)
    assert peer.ctrl.stops == 1
