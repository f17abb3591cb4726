"""System test: ``softarm_bringup --mode emulated --processes``, the whole hardware path minus the wires.

The real ``jrk_driver`` and ``rotary_stage`` talk to the byte-exact serial emulators over ptys in
the run directory; ``sim_hardware`` (``actuators: external``) takes the pistons and γ from the
drivers' ``cylinders/state`` / ``stage/state`` and supplies the physics. From a test node: the
driver's state is seen, filling the tip segment's agonist channel bends the tip toward +x, a
``stage/rotate`` goal (sent through ``SoftArmCommander.rotate_stage``) turns the stage and with
it the arm, SIGINT ends everything with status 0.
"""
from __future__ import annotations

import math
import os
import re
import signal
import time

import pytest

pytestmark = pytest.mark.system

TIP_AGONIST = 4 * 3 + 2     # segment 4 (the tip), channel k = 2: drives +kappa, bends toward +x
STAGE_GOAL = 0.5            # rad


def _tip_mean(frames, n: int = 12) -> tuple[float, float]:
    """Mean tip (x, y) over the last ``n`` frames (the mocap noise is 0.2 mm per frame)."""
    last = [f.endpoints[-1] for f in frames[-n:]]
    return sum(p.x for p in last) / len(last), sum(p.y for p in last) / len(last)


def test_emulated_bringup_drivers_emulators_and_physics(processes, executable, rclpy_context, tmp_path):
    from rclpy.qos import qos_profile_sensor_data
    from softarm_msgs.msg import CylinderCommand, CylinderState, SegmentEndpoints, StageState

    from softarm_control.commander import SoftArmCommander, TaskResult

    t_start = time.monotonic()
    log_dir = tmp_path / 'run'
    bringup = processes.start([str(executable('softarm_control', 'softarm_bringup')), '--mode', 'emulated',
                               '--processes', '--log-dir', str(log_dir)], name='bringup')
    bringup.wait_for_output(r'mode emulated:', timeout=30)

    def logs() -> str:
        out = [f'--- bringup\n{bringup.output()[-2000:]}']
        for f in sorted(log_dir.glob('*.log')):
            out.append(f'--- {f.name}\n{f.read_text(errors="replace")[-1500:]}')
        return '\n'.join(out)

    # the commander is the test's node: it drives the stage and spins the probes below
    node = SoftArmCommander('emulated_probe', context=rclpy_context, track_reference=False)
    cyl: list = []
    stage: list = []
    frames: list = []
    node.create_subscription(CylinderState, 'cylinders/state', cyl.append, 10)
    node.create_subscription(StageState, 'stage/state', stage.append, 10)
    node.create_subscription(SegmentEndpoints, 'mocap/endpoints', frames.append, qos_profile_sensor_data)
    pub = node.create_publisher(CylinderCommand, 'cylinders/command', 10)

    def spin_until(pred, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > deadline:
                seen = (f'last cylinders/state {cyl[-1] if cyl else None}\nlast stage/state '
                        f'{stage[-1] if stage else None}\n{len(frames)} mocap frames')
                raise AssertionError(f'timed out after {timeout} s waiting for {what}\n{seen}\n{logs()}')
            if bringup.popen.poll() is not None:
                raise AssertionError(f'bringup exited with {bringup.popen.returncode} while waiting '
                                     f'for {what}\n{logs()}')
            node.spin_for(0.02)

    try:
        # the real driver, on the emulated bus: every controller answers, pistons retracted
        spin_until(lambda: cyl and len(cyl[-1].connected) == 16 and all(cyl[-1].connected), 45.0,
                   'cylinders/state from jrk_driver with all 16 connected')
        assert max(abs(x) for x in cyl[-1].position) < 2e-3, cyl[-1].position
        spin_until(lambda: stage and stage[-1].angle == pytest.approx(0.0, abs=1e-3), 20.0, 'stage/state')
        spin_until(lambda: len(frames) > 12, 30.0, 'mocap/endpoints from sim_hardware')
        # the drivers own the hardware names; the simulator does not publish or serve them
        publishers = lambda topic: [i.node_name for i in node.get_publishers_info_by_topic(topic)]  # noqa: E731
        spin_until(lambda: '_NODE_NAME_UNKNOWN_' not in publishers('/cylinders/state') + publishers('/stage/state'),
                   10.0, 'the graph of the publishers')
        assert publishers('/cylinders/state') == ['jrk_driver']
        assert publishers('/stage/state') == ['rotary_stage']
        spin_until(lambda: 'sim_hardware' in node.get_node_names(), 10.0, 'sim_hardware in the graph')
        sim_services = {n for n, _ in node.get_service_names_and_types_by_node('sim_hardware', '/')}
        assert not sim_services & {'/cylinders/stop', '/stage/stop', '/stage/rotate/_action/send_goal'}
        f0 = frames[-1]
        assert f0.header.frame_id == 'arm_base' and len(f0.endpoints) == 4
        x0, _ = _tip_mean(frames)
        assert abs(x0) < 0.002 and f0.endpoints[-1].z > 0.3, f0.endpoints[-1]
        # stamps on the wall clock (use_sim_time false in this mode)
        assert abs(f0.header.stamp.sec + 1e-9 * f0.header.stamp.nanosec - time.time()) < 30.0

        # fill the tip agonist: the driver moves the emulated piston, the simulated tip bends to +x
        # (40 mm, inside the tip's rupture guard of 43.1 mm: test_emulated_shapes.py drives it there).
        cmd = CylinderCommand()
        cmd.position = [0.0] * 16
        cmd.position[TIP_AGONIST] = 0.04

        def bent() -> bool:
            pub.publish(cmd)
            return _tip_mean(frames)[0] > x0 + 0.002

        spin_until(bent, 30.0, 'the tip endpoint moving toward +x')
        assert cyl[-1].position[TIP_AGONIST] > 0.005
        assert max(abs(cyl[-1].position[i]) for i in range(16) if i != TIP_AGONIST) < 2e-3

        # turn the stage through the real rotary_stage; the simulator follows stage/state
        assert node.rotate_stage(STAGE_GOAL, timeout=10.0), f'{node.task_message()}\n{logs()}'
        spin_until(lambda: (pub.publish(cmd), node.is_task_complete())[1], 20.0, 'stage/rotate result')
        assert node.result() is TaskResult.SUCCEEDED, node.task_message()
        assert node.result_detail().angle == pytest.approx(STAGE_GOAL, abs=5e-3)
        spin_until(lambda: stage[-1].angle == pytest.approx(STAGE_GOAL, abs=5e-3), 5.0, 'stage/state at the goal')

        def arm_turned() -> bool:
            pub.publish(cmd)
            x, y = _tip_mean(frames)
            return math.hypot(x, y) > 0.002 and abs(math.atan2(y, x) - STAGE_GOAL) < 0.15

        spin_until(arm_turned, 10.0, 'the bent arm turned by the stage angle')
    finally:
        node.destroy()
    from pathlib import Path

    from softarm_control.bringup import GraphConfig
    pids = [int(p) for p in re.findall(r'\(pid (\d+)\)', bringup.output())]
    # one process per entry of the mode (two Tic emulators: the rotary and the linear stage's)
    assert len(pids) == len(GraphConfig.load(None, 'emulated', run_dir=Path('/nonexistent')).nodes), bringup.output()
    assert re.search(r'started softarm_drivers/linear_stage', bringup.output())
    os.killpg(bringup.popen.pid, signal.SIGINT)
    assert bringup.popen.wait(30) == 0, logs()
    for pid in pids:  # no orphans: every child the bringup started is gone
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert time.monotonic() - t_start < 90.0
