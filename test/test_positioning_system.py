"""System test of 3-D positioning (Algorithm 5) on the simulated graph.

Real parts end to end, each the installed executable in its own process over Fast DDS on this
test's domain: ``sim_hardware`` (a kinematic scene with a faster stage, written below),
``state_estimator``, ``configuration_controller`` and ``positioner``. The test is a client of
``arm/move_to_point`` and judges the end effector by the simulator's own ``mocap/endpoints``
(not by the estimator the positioner uses).
"""
from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytestmark = [pytest.mark.system, pytest.mark.slow]

NODES = [('softarm_sim', 'sim_hardware'), ('softarm_perception', 'state_estimator'),
         ('softarm_control', 'configuration_controller'), ('softarm_control', 'positioner')]


def _scene(tmp_path: Path) -> Path:
    from ament_index_python.packages import get_package_share_directory

    src = Path(get_package_share_directory('softarm_sim')) / 'scenes' / 'kinematic.yaml'
    scene = yaml.safe_load(src.read_text())
    scene['name'] = 'kinematic_fast_stage'
    scene['stage'] = {'max_speed': 4.0, 'max_acceleration': 8.0, 'initial_angle': 0.0}
    path = tmp_path / 'scene.yaml'
    path.write_text(yaml.safe_dump(scene))
    return path


def _params(tmp_path: Path) -> Path:
    params = {
        '/**': {'ros__parameters': {'use_sim_time': True, 'autostart': True}},
        # lockstep: the kinematic scene runs as fast as it can, and a free-running simulator
        # outruns the estimator and the loop (the controller then refuses goals as stale)
        'sim_hardware': {'ros__parameters': {'scene': str(_scene(tmp_path)), 'lockstep': True}},
        'positioner': {'ros__parameters': {'tolerance': 0.002}},
    }
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump(params))
    return path


def _targets(rng, n: int):
    """n reachable points: interior configurations (base straight), γ spread over the circle,
    at least two needing a turn of more than 90 degrees."""
    from softarm.arm import ArmSpec
    from softarm.ik import planar_bounds_from_spec
    from softarm.kinematics import THETA0_HANGING, planar_endpoints, planar_to_base

    spec = ArmSpec.default()
    L = np.asarray(spec.total_lengths)
    lo, hi = planar_bounds_from_spec(spec)
    gammas = [2.4, -2.1] + list(rng.uniform(-1.4, 1.4, size=n - 2))
    out = []
    while len(out) < n:
        k = np.concatenate([[0.0], rng.uniform(0.4 * lo[1:], 0.4 * hi[1:])])
        ang = THETA0_HANGING + np.cumsum(k * L)
        tip = planar_endpoints(k, L)[-1]
        if np.all(np.abs(ang - THETA0_HANGING) < 0.4 * math.pi) and tip[0] > 0.04:
            out.append(planar_to_base(tip, gammas[len(out)]))
    return out


class _Client:
    """The test's rclpy node: an arm/move_to_point client and a mocap/endpoints listener."""

    def __init__(self, context):
        import rclpy
        from softarm_ros.actions import ActionClient   # rclpy's can drop the answer (rclpy#1123)
        from action_msgs.msg import GoalStatusArray
        from softarm_ros.executors import MultiThreadedExecutor   # rclpy#1452
        from rclpy.qos import qos_profile_sensor_data

        from softarm_msgs.action import MoveToPoint
        from softarm_msgs.msg import ArmState, SegmentEndpoints

        self.node = rclpy.create_node('positioning_system_test', context=context)
        self.client = ActionClient(self.node, MoveToPoint, 'arm/move_to_point')
        self.tip = None
        self.states = 0
        self.shape_status: dict = {}
        self.stage_status: dict = {}
        self.node.create_subscription(SegmentEndpoints, 'mocap/endpoints', self._on_endpoints,
                                      qos_profile_sensor_data)
        self.state_sub = self.node.create_subscription(ArmState, 'arm/state', self._on_state, 10)
        self.node.create_subscription(GoalStatusArray, 'arm/shape/_action/status',
                                      lambda m: self._on_status(m, self.shape_status), 10)
        self.node.create_subscription(GoalStatusArray, 'stage/rotate/_action/status',
                                      lambda m: self._on_status(m, self.stage_status), 10)
        self.executor = MultiThreadedExecutor(num_threads=3, context=context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()
        self.MoveToPoint = MoveToPoint

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 - shut down under us at the end of the test
            pass

    def _on_endpoints(self, msg):
        if msg.endpoints and all(msg.valid):
            p = msg.endpoints[-1]
            self.tip = np.array([p.x, p.y, p.z])

    def _on_state(self, msg):
        if msg.valid:
            self.states += 1

    @staticmethod
    def _on_status(msg, table):
        for s in msg.status_list:
            table[bytes(s.goal_info.goal_id.uuid)] = s.status

    def send(self, target, **kw):
        from geometry_msgs.msg import Point

        goal = self.MoveToPoint.Goal(target=Point(x=float(target[0]), y=float(target[1]),
                                                  z=float(target[2])), **kw)
        self.feedback = []
        fut = self.client.send_goal_async(goal, feedback_callback=lambda m: self.feedback.append(m.feedback))
        gh = _await(fut, 20.0)
        assert gh.accepted
        return gh

    def close(self):
        self.executor.shutdown()
        self.thread.join(5.0)      # a spin still building its wait set would find the node gone
        self.node.destroy_node()


def _await(fut, timeout: float):
    deadline = time.monotonic() + timeout
    while not fut.done():
        assert time.monotonic() < deadline, f'no answer within {timeout} s'
        time.sleep(0.01)
    return fut.result()


def test_positioning_on_the_simulated_graph(processes, executable, rclpy_context, tmp_path: Path):
    from action_msgs.msg import GoalStatus

    params = _params(tmp_path)
    procs = [processes.start([str(executable(pkg, exe)), '--ros-args', '--params-file', str(params)],
                             name=exe) for pkg, exe in NODES]
    client = _Client(rclpy_context)
    try:
        deadline = time.monotonic() + 90
        while not (client.client.server_is_ready() and client.tip is not None and client.states > 20):
            for p in procs:
                assert p.popen.poll() is None, f'{p.name} exited:\n{p.output()[-3000:]}'
            assert time.monotonic() < deadline, (
                f'graph not up: server {client.client.server_is_ready()}, tip {client.tip}, '
                f'states {client.states}:\n' + '\n'.join(p.output()[-1500:] for p in procs))
            time.sleep(0.1)
        # arm/state runs far faster than real time in this scene: stop reading it here
        client.node.destroy_subscription(client.state_sub)

        # 1. four random reachable points, two of them more than 90 degrees around
        rng = np.random.default_rng(2016)
        for i, target in enumerate(_targets(rng, 4)):
            gh = client.send(target)
            res = _await(gh.get_result_async(), 90.0)
            r = res.result
            assert res.status == GoalStatus.STATUS_SUCCEEDED, (i, target, r.message,
                                                                procs[3].output()[-3000:])
            assert r.distance <= 0.005, (i, r.message)
            time.sleep(0.3)                              # a fresh mocap frame
            measured = float(np.linalg.norm(client.tip - target))
            assert measured <= 0.005, (i, measured, r.message)
            assert r.iterations >= 1 and len(client.feedback) >= r.iterations

        # 2. an unreachable point is refused fast, before anything moves
        n_shape, n_stage = len(client.shape_status), len(client.stage_status)
        t0 = time.monotonic()
        res = _await(client.send([0.0, 0.0, 0.7]).get_result_async(), 10.0)
        assert res.status == GoalStatus.STATUS_ABORTED and 'unreachable' in res.result.message
        assert time.monotonic() - t0 < 3.0
        time.sleep(0.3)
        assert (len(client.shape_status), len(client.stage_status)) == (n_shape, n_stage)

        # 3. cancel mid-move reaches the running arm/shape goal
        far = _targets(np.random.default_rng(7), 3)[2]
        gh = client.send(far)
        deadline = time.monotonic() + 30
        while not client.feedback:
            assert time.monotonic() < deadline, 'no feedback from the positioner'
            time.sleep(0.02)
        time.sleep(0.3)
        _await(gh.cancel_goal_async(), 10.0)
        res = _await(gh.get_result_async(), 10.0)
        assert res.status == GoalStatus.STATUS_CANCELED, res.result.message
        deadline = time.monotonic() + 5
        while GoalStatus.STATUS_CANCELED not in client.shape_status.values():
            assert time.monotonic() < deadline, f'arm/shape goal not canceled: {client.shape_status}'
            time.sleep(0.05)
    finally:
        client.close()
