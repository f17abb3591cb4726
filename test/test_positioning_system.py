"""System test of 3-D positioning (Algorithm 5) on the simulated graph.

Real parts end to end, each the installed executable in its own process over Fast DDS on this
test's domain: ``sim_hardware`` (a kinematic scene with a faster stage, written below),
``state_estimator``, ``configuration_controller`` and ``positioner``. The test drives
``arm/move_to_point`` through ``SoftArmCommander`` and judges the end effector by the simulator's
own ``mocap/endpoints`` (not by the estimator the positioner uses).
"""
from __future__ import annotations

import math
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
        # the kinematic scene has no gravity: plans hold no weight and the base does not sag
        'positioner': {'ros__parameters': {'tolerance': 0.002, 'gravity': 0.0}},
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


class _Probe:
    """What the test watches beside the commander: the simulator's tip and the goals of the
    actions the positioner sends (subscriptions on the commander's node, spun by it)."""

    def __init__(self, arm):
        from action_msgs.msg import GoalStatusArray
        from rclpy.qos import qos_profile_sensor_data

        from softarm_msgs.msg import SegmentEndpoints

        self.tip = None
        self.frames = 0
        self.shape_status: dict = {}
        self.stage_status: dict = {}
        arm.create_subscription(SegmentEndpoints, 'mocap/endpoints', self._on_endpoints, qos_profile_sensor_data)
        arm.create_subscription(GoalStatusArray, 'arm/shape/_action/status',
                                lambda m: self._on_status(m, self.shape_status), 10)
        arm.create_subscription(GoalStatusArray, 'stage/rotate/_action/status',
                                lambda m: self._on_status(m, self.stage_status), 10)

    def _on_endpoints(self, msg):
        if msg.endpoints and all(msg.valid):
            p = msg.endpoints[-1]
            self.tip = np.array([p.x, p.y, p.z])
            self.frames += 1

    @staticmethod
    def _on_status(msg, table):
        for s in msg.status_list:
            table[bytes(s.goal_info.goal_id.uuid)] = s.status


def test_positioning_on_the_simulated_graph(processes, executable, rclpy_context, tmp_path: Path):
    from action_msgs.msg import GoalStatus
    from rclpy.parameter import Parameter

    from softarm_control.commander import SoftArmCommander, TaskResult

    params = _params(tmp_path)
    procs = [processes.start([str(executable(pkg, exe)), '--ros-args', '--params-file', str(params)],
                             name=exe) for pkg, exe in NODES]
    # arm/state runs far faster than real time in this scene: the commander only keeps the latest
    arm = SoftArmCommander('positioning_system_test', context=rclpy_context, track_reference=False,
                           parameter_overrides=[Parameter('use_sim_time', value=True)])
    probe = _Probe(arm)

    def alive() -> bool:
        for p in procs:
            assert p.popen.poll() is None, f'{p.name} exited:\n{p.output()[-3000:]}'
        return True

    def fresh_tip():
        """The tip of a mocap frame that comes after this call, m."""
        n = probe.frames
        assert arm.wait_until(lambda: probe.frames > n + 1, timeout=10.0), 'no new mocap frame'
        return probe.tip

    try:
        ready = arm.wait_until(lambda: alive() and arm.server_is_ready('arm/move_to_point')
                               and probe.tip is not None and arm.state_is_steady(1.0, 0.1), timeout=90.0)
        assert ready, (f'graph not up: server {arm.server_is_ready("arm/move_to_point")}, tip {probe.tip}, '
                       f'state {arm.state()}:\n' + '\n'.join(p.output()[-1500:] for p in procs))

        # 1. four random reachable points, two of them more than 90 degrees around
        rng = np.random.default_rng(2016)
        for i, target in enumerate(_targets(rng, 4)):
            assert arm.move_to_point(target, timeout=20.0), arm.task_message()
            n_fb = 0
            deadline = time.monotonic() + 90.0
            while not arm.is_task_complete():
                assert time.monotonic() < deadline, f'no result within 90 s ({i}, {target})'
                fb = arm.feedback()
                n_fb = max(n_fb, fb.iteration if fb is not None else 0)
            n_fb = max(n_fb, arm.feedback().iteration if arm.feedback() is not None else 0)
            r = arm.result_detail()
            assert arm.result() is TaskResult.SUCCEEDED, (i, target, r.message, procs[3].output()[-3000:])
            assert r.distance <= 0.005, (i, r.message)
            measured = float(np.linalg.norm(fresh_tip() - target))
            assert measured <= 0.005, (i, measured, r.message)
            assert r.iterations >= 1 and n_fb >= r.iterations

        # 2. an unreachable point is refused fast, before anything moves
        n_shape, n_stage = len(probe.shape_status), len(probe.stage_status)
        t0 = time.monotonic()
        assert arm.move_to_point([0.0, 0.0, 0.7], timeout=20.0)
        assert arm.wait_for_task(timeout=10.0) is TaskResult.FAILED and 'unreachable' in arm.task_message()
        assert time.monotonic() - t0 < 3.0
        arm.spin_for(0.3)                                # would a goal have gone out meanwhile?
        assert (len(probe.shape_status), len(probe.stage_status)) == (n_shape, n_stage)

        # 3. cancel mid-move reaches the running arm/shape goal
        far = _targets(np.random.default_rng(7), 3)[2]
        assert arm.move_to_point(far, timeout=20.0)
        assert arm.wait_until(lambda: arm.feedback() is not None, timeout=30.0), 'no feedback from the positioner'
        assert arm.wait_until(lambda: GoalStatus.STATUS_EXECUTING in probe.shape_status.values(), timeout=30.0)
        assert arm.cancel(timeout=10.0)
        assert arm.wait_for_task(timeout=10.0) is TaskResult.CANCELED, arm.task_message()
        assert arm.wait_until(lambda: GoalStatus.STATUS_CANCELED in probe.shape_status.values(), timeout=5.0), \
            f'arm/shape goal not canceled: {probe.shape_status}'
    finally:
        arm.destroy()
