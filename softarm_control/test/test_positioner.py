"""Node tests of the ``positioner`` (Algorithm 5) against TEST DOUBLES of its peers.

``_ArmDouble`` below is **not** the configuration controller, the simulator or the state
estimator: it is a labelled test double serving ``arm/shape`` and ``stage/rotate`` and
publishing ``arm/state`` from a trivial plant (each curvature slews toward the last shape goal,
optionally with a steady-state bias or stopped short as by contact; the stage slews toward its
goal). The positioner under test is the real node; real rclpy actions over DDS in one process,
on a private context and domain. The system test with the real peers is
``test/test_positioning_system.py``.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
import rclpy
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import Point, Vector3
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.parameter import Parameter
from rclpy.task import Future
# the client sends from the test's thread while another spins: rclpy's can drop the answer
# (rclpy#1123); rclpy's MultiThreadedExecutor busy-loops (rclpy#1452)
from softarm_ros.actions import ActionClient
from softarm_ros.executors import MultiThreadedExecutor

from softarm.arm import ArmSpec
from softarm.kinematics import planar_endpoints, planar_to_base
from softarm_control.positioner import make_node
from softarm_msgs.action import MoveToPoint, RotateStage, ShapeTarget
from softarm_msgs.msg import ArmState, CylinderState, StageState

SPEC = ArmSpec.default()
L = np.asarray(SPEC.total_lengths, dtype=float)
BASE = 0.3            # the double's passive base curvature, 1/m


class _ArmDouble:
    """TEST DOUBLE of arm/shape + stage/rotate + arm/state (see the module docstring).

    :ivar mode: ``'track'`` (reach the goal plus ``bias``), ``'hold'`` (the shape goal never
        ends until canceled) or ``'contact'`` (the plant stops moving where the tip would come
        closer than ``obstacle_radius`` to ``obstacle``, a ball in the way, as in Fig. 27b).
    :ivar sag: passive base sag per unit of active curvature (a stand-in for gravity: the base
        slews toward ``BASE − sag·Σκ_active`` at ``base_speed``), 0 = a fixed base.
    :ivar swing: ``(rest, amplitude, period, duration)`` or None: after every new shape goal the
        base swings as ``rest + amplitude·sin(2π t/period)`` for ``duration`` s, then stays at
        ``rest`` (a stand-in for the heavy base set swinging by each change of load).
    :ivar stage_range: ``(min_angle, max_angle)`` or None: with a range, ``stage/state`` is
        published too (the stage's angle and that range) on every step.
    A new shape goal preempts the running one (it ends aborted), as the controller's do.
    """

    def __init__(self, node, mode='track', bias=(0.0, 0.25, -0.15, 0.1), stage_speed=4.0):
        self.mode = mode
        self.sag = 0.0
        self.swing = None
        self.goal_time = None              # time.monotonic() of the latest shape goal
        self.base_speed = 1.0
        self.speed = 40.0                  # active curvature slew, 1/(m s)
        self.generation = 0                # number of the latest shape goal
        self.preempted = 0                 # shape goals that ended because a newer one came
        self.stage_speed = stage_speed
        self.bias = np.asarray(bias, dtype=float)
        self.kappa = np.array([BASE, 0.0, 0.0, 0.0])
        self.kappa_goal = self.kappa.copy()
        self.gamma = 0.0
        self.gamma_goal = 0.0
        self.shape_goals: list = []
        self.stage_goals: list = []
        self.shape_cancels = 0
        self.obstacle = None                 # (3,) arm_base, m
        self.obstacle_radius = 0.02
        self.stage_range = None
        self._lock = threading.Lock()
        group = ReentrantCallbackGroup()
        self.pub = node.create_publisher(ArmState, 'arm/state', 10)
        self.pub_stage = node.create_publisher(StageState, 'stage/state', 10)
        self.shape = ActionServer(node, ShapeTarget, 'arm/shape', self._shape,
                                  goal_callback=lambda _g: GoalResponse.ACCEPT,
                                  cancel_callback=self._shape_cancel, callback_group=group)
        self.stage = ActionServer(node, RotateStage, 'stage/rotate', self._stage,
                                  goal_callback=lambda _g: GoalResponse.ACCEPT,
                                  cancel_callback=lambda _h: CancelResponse.ACCEPT, callback_group=group)
        self.dt = 0.02
        node.create_timer(self.dt, self._step, callback_group=group)

    def _shape_cancel(self, _h):
        self.shape_cancels += 1
        return CancelResponse.ACCEPT

    def _step(self) -> None:
        with self._lock:
            nxt = self.kappa.copy()
            nxt[1:] += np.clip(self.kappa_goal[1:] - self.kappa[1:], -self.speed * self.dt, self.speed * self.dt)
            if self.swing is not None and self.goal_time is not None:
                rest, amp, period, duration = self.swing
                t = time.monotonic() - self.goal_time
                nxt[0] = rest + (amp * math.sin(2.0 * math.pi * t / period) if t < duration else 0.0)
            elif self.sag:
                sag = BASE - self.sag * float(np.sum(self.kappa[1:]))
                nxt[0] += float(np.clip(sag - self.kappa[0], -self.base_speed * self.dt, self.base_speed * self.dt))
            if self.obstacle is not None:
                tip = planar_to_base(planar_endpoints(nxt, L)[-1], self.gamma)
                if np.linalg.norm(tip - self.obstacle) < self.obstacle_radius:
                    nxt = self.kappa.copy()              # blocked: stays in contact
                    self.kappa_goal = nxt.copy()         # (the controller would time out)
            self.kappa = nxt
            self.gamma += float(np.clip(self.gamma_goal - self.gamma, -self.stage_speed * self.dt,
                                       self.stage_speed * self.dt))
            msg = ArmState(gamma=float(self.gamma), curvature=[float(k) for k in self.kappa],
                           length=[float(v) for v in L], valid=True)
            stage = None if self.stage_range is None else StageState(
                angle=float(self.gamma), min_angle=float(self.stage_range[0]),
                max_angle=float(self.stage_range[1]))
        self.pub.publish(msg)
        if stage is not None:
            self.pub_stage.publish(stage)

    async def _wait_until(self, handle, done) -> bool:
        while not done():
            if handle.is_cancel_requested:
                return False
            tick = Future()
            t = threading.Timer(self.dt, lambda: tick.set_result(True))
            t.start()
            await tick
        return True

    async def _shape(self, handle):
        req = np.asarray(handle.request.curvature, dtype=float)
        with self._lock:
            self.shape_goals.append((req.copy(), list(handle.request.active), float(self.kappa[0])))
            goal = req + self.bias
            goal[0] = self.kappa[0]                        # the base is passive
            self.kappa_goal = goal
            self.generation += 1
            self.goal_time = time.monotonic()
            mine = self.generation
        if self.mode == 'hold':
            ok = await self._wait_until(handle, lambda: self.generation != mine)
        else:
            ok = await self._wait_until(handle, lambda: self.generation != mine or np.allclose(
                self.kappa[1:], self.kappa_goal[1:], atol=1e-9))
        if ok and self.generation != mine:
            self.preempted += 1
            handle.abort()
            return ShapeTarget.Result(success=False, message='preempted by a new goal')
        if not ok:
            with self._lock:
                self.kappa_goal = self.kappa.copy()
            handle.canceled()
            return ShapeTarget.Result(success=False, message='canceled: holding')
        handle.succeed()
        return ShapeTarget.Result(success=True, message='reached', curvature_final=list(self.kappa))

    async def _stage(self, handle):
        self.stage_goals.append(handle.request.angle)
        with self._lock:
            self.gamma_goal = float(handle.request.angle)
        ok = await self._wait_until(handle, lambda: abs(self.gamma - self.gamma_goal) < 1e-12)
        if not ok:
            with self._lock:
                self.gamma_goal = self.gamma
            handle.canceled()
            return RotateStage.Result(success=False, message='canceled', angle=self.gamma)
        handle.succeed()
        return RotateStage.Result(success=True, message='reached', angle=self.gamma)


class _Graph:
    """The positioner, the double and a client node on one executor thread."""

    def __init__(self, context, mode='track', overrides=(), stage_speed=4.0):
        self.node = rclpy.create_node('positioner_test_peer', context=context)
        self.arm = _ArmDouble(self.node, mode, stage_speed=stage_speed)
        # the double has no actuation limits and its base moves only as told: the plans are
        # made in ArmSpec's curvature limits from the measured base
        self.positioner = make_node(context=context, parameter_overrides=[
            Parameter('max_fill_ratio', value=0.0)] + list(overrides))
        self.client = ActionClient(self.node, MoveToPoint, 'arm/move_to_point')
        self.feedback: list = []
        self.executor = MultiThreadedExecutor(num_threads=4, context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.positioner)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def send(self, target, tolerance=0.0, max_iterations=0, offset=(0.0, 0.0, 0.0)):
        assert self.client.wait_for_server(timeout_sec=10.0)
        goal = MoveToPoint.Goal(target=Point(x=float(target[0]), y=float(target[1]), z=float(target[2])),
                                tolerance=float(tolerance), max_iterations=int(max_iterations),
                                offset=Vector3(x=float(offset[0]), y=float(offset[1]), z=float(offset[2])))
        fut = self.client.send_goal_async(goal, feedback_callback=lambda m: self.feedback.append(m.feedback))
        gh = _result(fut, 10.0)
        assert gh.accepted
        return gh

    def close(self):
        self.executor.shutdown()
        self.thread.join(5.0)      # a spin still building its wait set would find the nodes gone
        self.positioner.destroy_node()
        self.node.destroy_node()


def _result(fut, timeout: float):
    deadline = time.monotonic() + timeout
    while not fut.done():
        assert time.monotonic() < deadline, 'timed out waiting for a future'
        time.sleep(0.01)
    return fut.result()


@pytest.fixture
def graph_factory(rclpy_context):
    made = []

    def make(**kw):
        g = _Graph(rclpy_context, **kw)
        made.append(g)
        # wait until the positioner has a state
        deadline = time.monotonic() + 10
        while g.positioner._state is None:
            assert time.monotonic() < deadline, 'no arm/state reached the positioner'
            time.sleep(0.02)
        return g

    try:
        yield make
    finally:
        for g in made:
            g.close()


def _target(kappa_active, gamma):
    """A reachable 3-D point: the tip of [BASE, *kappa_active] in the plane turned by gamma."""
    k = np.array([BASE, *kappa_active])
    return planar_to_base(planar_endpoints(k, L)[-1], gamma)


@pytest.mark.parametrize('gamma', [2.6, -2.2], ids=['149deg', '-126deg'])
def test_reaches_a_point_turning_the_stage_beyond_90deg(graph_factory, gamma):
    g = graph_factory()
    target = _target([4.0, -3.0, 8.0], gamma)
    gh = g.send(target)
    res = _result(gh.get_result_async(), 60.0)
    r = res.result
    assert res.status == GoalStatus.STATUS_SUCCEEDED, r.message
    assert r.success and r.distance <= 0.002
    reached = np.array([r.reached.x, r.reached.y, r.reached.z])
    assert np.linalg.norm(reached - target) == pytest.approx(r.distance, abs=1e-9)
    # the stage went to the full-quadrant atan2 of the target
    assert g.arm.stage_goals == [pytest.approx(math.atan2(target[1], target[0]), abs=1e-9)]
    # every shape goal leaves the base passive; the double's bias needs more than one plan
    assert all(active == [False, True, True, True] for _, active, _ in g.arm.shape_goals)
    assert r.iterations == len(g.arm.shape_goals) >= 2
    assert len(g.feedback) >= r.iterations
    assert [f.iteration for f in g.feedback[:r.iterations]] == list(range(1, r.iterations + 1))
    assert all(len(f.curvature_plan) == 4 for f in g.feedback[:r.iterations])


def test_target_offset_parameter(graph_factory):
    offset = [0.0, 0.0, -0.02]   # T_offset: the end effector 2 cm above the object's centre
    g = graph_factory(overrides=[Parameter('target_offset', value=offset)])
    goal_point = _target([3.0, 2.0, 5.0], 0.5)
    obj = goal_point - np.asarray(offset)
    gh = g.send(obj, tolerance=0.003)
    r = _result(gh.get_result_async(), 60.0).result
    assert r.success, r.message
    reached = np.array([r.reached.x, r.reached.y, r.reached.z])
    assert np.linalg.norm(reached - goal_point) <= 0.003
    assert np.linalg.norm(reached - obj) > 0.015


def test_target_offset_goal_field_overrides_the_parameter(graph_factory):
    g = graph_factory(overrides=[Parameter('target_offset', value=[0.0, 0.0, -0.02])])
    offset = np.array([0.015, 0.0, -0.025])         # the goal's T_offset wins
    goal_point = _target([3.0, 2.0, 5.0], 0.5)
    r = _result(g.send(goal_point - offset, tolerance=0.003, offset=offset).get_result_async(), 60.0).result
    assert r.success, r.message
    reached = np.array([r.reached.x, r.reached.y, r.reached.z])
    assert np.linalg.norm(reached - goal_point) <= 0.003
    assert r.distance == pytest.approx(np.linalg.norm(reached - goal_point), abs=1e-9)


def test_non_finite_offset_is_refused(graph_factory):
    g = graph_factory()
    res = _result(g.send(_target([3.0, 2.0, 5.0], 0.5), offset=(math.nan, 0.0, 0.0)).get_result_async(), 10.0)
    assert res.status == GoalStatus.STATUS_ABORTED
    assert 'invalid goal' in res.result.message and 'offset' in res.result.message
    assert g.arm.shape_goals == [] and g.arm.stage_goals == []


@pytest.mark.parametrize('replan', [True, False], ids=['replan', 'await-each-goal'])
def test_a_moving_passive_base_preempts_the_running_shape_goal(graph_factory, replan):
    """Algorithm 5 plans from every measurement: when the passive base sags under the moving
    arm, a new IK solution replaces the running shape goal (the controller preempts it from its
    current reference); it is not canceled first, and the goal is still reached. (The double's
    base creeps all through the move, never at rest: the re-plan on any change is tested.)"""
    overrides = ([Parameter('replan_quiet_window', value=0.0)] if replan
                 else [Parameter('replan_base_change', value=0.0)])
    g = graph_factory(overrides=overrides)
    g.arm.bias[:] = 0.0
    g.arm.sag, g.arm.base_speed, g.arm.speed = 0.06, 0.6, 3.0     # a slow move, base sagging
    target = _target([4.0, -3.0, 8.0], 0.0)
    r = _result(g.send(target, max_iterations=20).get_result_async(), 60.0).result
    assert r.success and r.distance <= 0.002, r.message
    assert g.arm.shape_cancels == 0
    assert abs(g.arm.kappa[0] - BASE) > 0.15                         # the base did sag
    if replan:
        assert g.arm.preempted >= 1 and len(g.arm.shape_goals) > r.iterations
        # each re-plan was made for the base measured when it was sent
        for req, _, base_then in g.arm.shape_goals[1:]:
            assert req[0] == pytest.approx(base_then, abs=0.1)
    else:
        assert g.arm.preempted == 0 and len(g.arm.shape_goals) == r.iterations


@pytest.mark.parametrize('target', [(0.0, 0.0, 0.7), (0.05, 0.05, -0.05), (0.6, 0.0, 0.2)],
                         ids=['below-reach', 'above-base', 'too-far-out'])
def test_unreachable_point_refused_fast_before_anything_moves(graph_factory, target):
    g = graph_factory()
    t0 = time.monotonic()
    res = _result(g.send(target).get_result_async(), 10.0)
    elapsed = time.monotonic() - t0
    assert res.status == GoalStatus.STATUS_ABORTED
    assert 'unreachable' in res.result.message and not res.result.success
    assert g.arm.stage_goals == [] and g.arm.shape_goals == []
    assert elapsed < 2.0          # one IK, no motion (generous for a loaded machine)


def test_cancel_mid_move_reaches_the_shape_action(graph_factory):
    g = graph_factory(mode='hold')
    gh = g.send(_target([2.0, 2.0, 2.0], 0.3))
    deadline = time.monotonic() + 20
    while not g.arm.shape_goals:
        assert time.monotonic() < deadline, 'no shape goal was sent'
        time.sleep(0.02)
    _result(gh.cancel_goal_async(), 10.0)
    res = _result(gh.get_result_async(), 10.0)
    assert res.status == GoalStatus.STATUS_CANCELED, res.result.message
    assert 'canceled' in res.result.message
    assert g.arm.shape_cancels == 1
    assert math.isfinite(res.result.distance)


def test_cancel_during_the_stage_turn_reaches_the_stage(graph_factory):
    g = graph_factory(stage_speed=0.5)
    gh = g.send(_target([2.0, 2.0, 2.0], 3.0))          # a long turn: 6 s at 0.5 rad/s
    deadline = time.monotonic() + 10
    while not g.arm.stage_goals:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    _result(gh.cancel_goal_async(), 10.0)
    res = _result(gh.get_result_async(), 10.0)
    assert res.status == GoalStatus.STATUS_CANCELED
    # the positioner answers after the stage accepted the cancel; the double stops on its
    # next step
    deadline = time.monotonic() + 2.0
    while abs(g.arm.gamma_goal - g.arm.gamma) > 0.1:
        assert time.monotonic() < deadline, (g.arm.gamma, g.arm.gamma_goal)
        time.sleep(0.01)
    assert abs(g.arm.gamma - 3.0) > 0.05
    assert g.arm.shape_goals == []


def test_contact_ends_with_the_distance_and_the_reason(graph_factory):
    g = graph_factory(mode='contact')
    target = _target([5.0, 5.0, 5.0], 0.0)
    g.arm.obstacle = target                       # the goal is the ball's centre
    res = _result(g.send(target, max_iterations=20).get_result_async(), 60.0)
    r = res.result
    assert res.status == GoalStatus.STATUS_ABORTED
    assert 'stopped approaching' in r.message
    assert r.distance == pytest.approx(0.02, abs=0.003)     # touching the ball's surface
    assert r.iterations < 20


REST = BASE - 0.4     # where the swinging double's base comes to rest, 1/m


@pytest.mark.parametrize('window', [1.0, 0.0], ids=['at-rest', 'any-change'])
def test_mid_move_replans_wait_for_the_swinging_base_to_rest(graph_factory, window):
    """Each new shape goal sets the double's base swinging (±0.5 1/m for 1 s) before it rests at
    REST. Re-planned on the swing's measurements, every plan restarts the swing (the limit cycle
    of the hanging scene); with ``replan_quiet_window`` the re-plans wait for the base at rest,
    so each is made for REST, and the goal is reached."""
    g = graph_factory(overrides=[Parameter('replan_quiet_window', value=window)])
    g.arm.bias[:] = 0.0
    g.arm.speed = 0.5                  # a move of > 4 s: the swing ends mid-move, not at its end
    g.arm.swing = (REST, 0.5, 0.4, 1.0)
    target = _target([4.0, -3.0, 8.0], 0.0)
    gh = g.send(target, max_iterations=10)
    if window > 0:
        r = _result(gh.get_result_async(), 60.0).result
        assert r.success and r.distance <= 0.002, r.message
        assert g.arm.shape_cancels == 0
        assert g.arm.preempted >= 1                     # a mid-move re-plan, once at rest
        for req, _, base_then in g.arm.shape_goals[1:]:
            assert req[0] == pytest.approx(REST, abs=0.1), [q[0] for q, _, _ in g.arm.shape_goals]
            assert base_then == pytest.approx(REST, abs=0.1)
    else:
        deadline = time.monotonic() + 20.0
        while len(g.arm.shape_goals) < 5:
            assert time.monotonic() < deadline, 'the re-plan on any change stopped re-planning'
            time.sleep(0.02)
        _result(gh.cancel_goal_async(), 10.0)
        _result(gh.get_result_async(), 10.0)
        # re-planned for bases met mid-swing, each restarting the swing
        assert max(abs(req[0] - REST) for req, _, _ in g.arm.shape_goals[1:]) > 0.2


def test_goals_around_the_circle_do_not_wind_the_stage(graph_factory):
    """Goal after goal 120° further round: the stage stays inside (−π, π] (its StageState sets
    no limits) instead of winding 120° further each time."""
    g = graph_factory()
    g.arm.stage_range = (0.0, 0.0)
    for i in range(1, 5):
        gamma = math.remainder(math.radians(120.0 * i), 2.0 * math.pi)
        r = _result(g.send(_target([3.0, 2.0, 5.0], gamma), tolerance=0.003).get_result_async(), 60.0)
        assert r.status == GoalStatus.STATUS_SUCCEEDED, r.result.message
    assert len(g.arm.stage_goals) == 4
    assert all(-math.pi < a <= math.pi for a in g.arm.stage_goals), g.arm.stage_goals


def test_a_target_outside_the_stage_range_is_refused(graph_factory):
    g = graph_factory()
    g.arm.stage_range = (-1.0, 1.0)
    deadline = time.monotonic() + 10
    while g.positioner._stage_state is None:
        assert time.monotonic() < deadline, 'no stage/state reached the positioner'
        time.sleep(0.01)
    res = _result(g.send(_target([3.0, 2.0, 5.0], 2.6)).get_result_async(), 10.0)
    assert res.status == GoalStatus.STATUS_ABORTED
    assert 'unreachable for the stage' in res.result.message and '[-1.0000, 1.0000]' in res.result.message
    assert g.arm.stage_goals == [] and g.arm.shape_goals == []
    r = _result(g.send(_target([3.0, 2.0, 5.0], 0.8), tolerance=0.003).get_result_async(), 60.0)
    assert r.status == GoalStatus.STATUS_SUCCEEDED, r.result.message
    assert g.arm.stage_goals == [pytest.approx(0.8, abs=1e-9)]


@pytest.mark.parametrize('which', ['cylinders', 'stage'])
def test_a_latched_stop_aborts_the_goal_and_refuses_new_ones(graph_factory, which):
    g = graph_factory(mode='hold')
    pub = (g.node.create_publisher(CylinderState, 'cylinders/state', 10) if which == 'cylinders'
           else g.node.create_publisher(StageState, 'stage/state', 10))
    make = (lambda s: CylinderState(stopped=s)) if which == 'cylinders' else (lambda s: StageState(stopped=s))
    deadline = time.monotonic() + 10
    while pub.get_subscription_count() == 0:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    gh = g.send(_target([2.0, 2.0, 2.0], 0.3))
    while not g.arm.shape_goals:
        assert time.monotonic() < deadline, 'no shape goal was sent'
        time.sleep(0.01)
    pub.publish(make(True))
    res = _result(gh.get_result_async(), 10.0)
    assert res.status == GoalStatus.STATUS_ABORTED
    assert res.result.message.startswith(f'{which} stopped (latched)'), res.result.message
    assert g.arm.shape_cancels == 1                      # its arm/shape goal was canceled
    res = _result(g.send(_target([2.0, 2.0, 2.0], 0.3)).get_result_async(), 10.0)
    assert res.status == GoalStatus.STATUS_ABORTED and 'goals are refused' in res.result.message
    assert len(g.arm.shape_goals) == 1
    pub.publish(make(False))
    deadline = time.monotonic() + 10
    while g.positioner._stopped[which]:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    g.arm.mode = 'track'
    r = _result(g.send(_target([2.0, 2.0, 2.0], 0.3), tolerance=0.003).get_result_async(), 60.0)
    assert r.status == GoalStatus.STATUS_SUCCEEDED, r.result.message
