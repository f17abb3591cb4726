"""The installed executables as separate processes: jrk_emulator + jrk_driver, tic_emulator +
rotary_stage, observed over DDS from the test (the ``emulated`` hardware path)."""
from __future__ import annotations

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from softarm_msgs.msg import CylinderCommand, CylinderState, StageState

from conftest import lib_executable, wait_until

pytestmark = pytest.mark.system


def test_emulated_hardware_in_processes(processes, rclpy_context, tmp_path):
    jrk_link, tic_link = tmp_path / 'jrk0', tmp_path / 'tic0'
    processes.start([str(lib_executable('softarm_sim', 'jrk_emulator')), '--link', str(jrk_link),
                     '--initial-feedback', '200'], name='jrk_emulator').wait_for_output('serving 16 devices')
    processes.start([str(lib_executable('softarm_sim', 'tic_emulator')), '--link', str(tic_link)],
                    name='tic_emulator').wait_for_output('serving device 14')
    drv = processes.start([str(lib_executable('softarm_drivers', 'jrk_driver')), '--ros-args',
                           '-p', f'port:={jrk_link}', '-p', 'autostart:=true'], name='jrk_driver')
    stg = processes.start([str(lib_executable('softarm_drivers', 'rotary_stage')), '--ros-args',
                           '-p', f'port:={tic_link}', '-p', 'autostart:=true',
                           '-p', 'homing:=zero_here'], name='rotary_stage')
    node = rclpy.create_node('observer', context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    cyl, stage = [], []
    node.create_subscription(CylinderState, 'cylinders/state', cyl.append, 10)
    node.create_subscription(StageState, 'stage/state', stage.append, 10)
    pub = node.create_publisher(CylinderCommand, 'cylinders/command', 10)
    spin = lambda: ex.spin_once(timeout_sec=0.05)  # noqa: E731
    try:
        wait_until(lambda: cyl and all(cyl[-1].connected), 30.0, spin, 'cylinders/state from the driver process')
        wait_until(lambda: stage and stage[-1].angle == 0.0, 30.0, spin, 'stage/state')
        msg = CylinderCommand(position=[0.01] * 16)
        wait_until(lambda: (pub.publish(msg), abs(cyl[-1].position[3] - 0.01) < 5e-4)[1], 20.0, spin,
                   'piston at 10 mm')
    finally:
        ex.shutdown()
        node.destroy_node()
    for p in (drv, stg):
        assert processes.stop(p) in (0, -2, 130), p.output()[-2000:]


def test_start_emulated_hardware_composes_both_drivers(rclpy_context):
    from softarm_drivers import jrk_driver, rotary_stage
    from softarm_sim.emulated import start_emulated_hardware
    from softarm_ros.executors import MultiThreadedExecutor

    hw = start_emulated_hardware(mode='tcp')
    drv = jrk_driver.make_node(context=rclpy_context, parameter_overrides=hw.overrides('jrk_driver'))
    stg = rotary_stage.make_node(context=rclpy_context, parameter_overrides=hw.overrides('rotary_stage'))
    obs = rclpy.create_node('observer', context=rclpy_context)
    ex = MultiThreadedExecutor(context=rclpy_context)
    for n in (drv, stg, obs):
        ex.add_node(n)
    cyl, stage = [], []
    obs.create_subscription(CylinderState, 'cylinders/state', cyl.append, 10)
    obs.create_subscription(StageState, 'stage/state', stage.append, 10)
    try:
        wait_until(lambda: cyl and all(cyl[-1].connected) and abs(cyl[-1].position[0]) < 1e-3
                   and stage and stage[-1].angle == 0.0 and hw.tic.device.energized, 20.0,
                   lambda: ex.spin_once(timeout_sec=0.02), 'both drivers on the emulators, Tic energized')
    finally:
        ex.shutdown()
        for n in (drv, stg, obs):
            n.destroy_node()
        hw.stop()
