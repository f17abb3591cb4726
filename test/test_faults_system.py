"""Faults on the hardware path end safe: the real graph with only the wires emulated.

:class:`softarm_sim.rig.Rig` runs every node of ``hardware`` bringup as its own process, the Jrk
bus and the Tic as byte-exact emulators on ptys in this process (so the test sees what the motors
do), the physics in ``sim_hardware`` streaming through a real NatNet server. The long version of
each fault, with timings, is ``bench/bench_faults.py``.
"""
from __future__ import annotations

import time

import pytest

from softarm_sim.rig import Rig, RigConfig

pytestmark = pytest.mark.system

S_SHAPE = ([0.0, 5.0, -10.0, 20.0], [False, True, True, True])
STRAIGHT = ([0.0, 0.0, 0.0, 0.0], [False, True, True, True])


@pytest.fixture
def rig(tmp_path, rclpy_context):
    nodes = tuple(n for n in RigConfig().nodes if n != 'recorder')
    r = Rig(tmp_path / 'rig', RigConfig(scene='kinematic', nodes=nodes), rclpy_context)
    r.start()
    try:
        yield r
    finally:
        r.stop()


def _moving(rig):
    """Start the S shape and wait until the pistons move."""
    start = rig.motors()['targets']
    handle = rig.send_shape(*S_SHAPE)
    rig.wait_for(lambda: max(abs(a - b) for a, b in zip(rig.motors()['targets'], start)) > 50, 10.0,
                 'the pistons to move')
    return handle


def test_a_stop_stays_stopped_until_enable_and_enable_starts_nothing(rig):
    handle = _moving(rig)
    r = rig.call_trigger('cylinders/stop')
    assert r.success, r.message
    rig.wait_for(lambda: rig.motors()['energized'] == 0, 1.0, 'all 16 motors off')
    # the controller's goal ends, and commands from anyone on the graph are refused
    result = rig.result(handle, 10.0)
    assert not result.success and 'stop' in result.message
    for _ in range(10):
        rig.publish_command([0.03] * 16)
        time.sleep(0.05)
    watched = rig.watch_motors(1.0)
    assert watched['energized_max'] == 0, watched
    rig.wait_for(lambda: rig.cylinder_state is not None and rig.cylinder_state.stopped, 2.0,
                 'cylinders/state stopped')
    # lifting the stop moves nothing by itself
    assert rig.call_trigger('cylinders/enable').success
    watched = rig.watch_motors(1.5)
    assert watched['energized_max'] == 0, watched
    # a new goal drives the arm again
    assert rig.result(rig.send_shape(*STRAIGHT), 60.0).success


def test_a_spoofed_natnet_sender_is_ignored(rig):
    from softarm_sim.rig import spoofed_frames

    template = rig.capture_frame()
    time.sleep(0.5)
    with rig._lock:
        before = rig.states[-1][4]
    n0 = len(rig.states)
    rig.send_datagrams(spoofed_frames(template, 200), source='127.0.0.2', rate=200.0)
    time.sleep(0.3)
    with rig._lock:
        during = rig.states[n0:]
    # the spoofed frames move every endplate 5 cm: any that got through is an invalid state or
    # another shape; the real ones keep coming at the mocap rate, all valid, the arm at rest
    assert len(during) > 100
    assert all(valid and max(abs(a - b) for a, b in zip(kappa, before)) < 0.5
               for _, _, _, valid, kappa in during)
    name = 'mocap_endpoints: motion capture'
    rig.wait_for(lambda: int(rig.diag_last[name][2].get('foreign', 0)) >= 200, 3.0,
                 'the 200 foreign datagrams counted on /diagnostics')
    assert rig.diag_last[name][2]['last_foreign_source'].startswith('127.0.0.2')
    assert rig.died() == []


def test_fuzzed_natnet_datagrams_are_counted_and_dropped(rig):
    from softarm_sim.rig import fuzzed_datagrams

    template = rig.capture_frame()
    sent = rig.send_datagrams(fuzzed_datagrams(template, 10_000, seed=3), source='127.0.0.1', rate=5000.0)
    assert sent == 10_000
    name = 'mocap_endpoints: motion capture'
    rig.wait_for(lambda: int(rig.diag_last[name][2].get('dropped', 0)) > 1000, 5.0,
                 'the fuzzed datagrams counted on /diagnostics')
    assert rig.died() == []
    assert rig.state_rate(0.5) > 0.5 * rig.config.mocap_rate


def test_a_lost_jrk_port_is_reported_and_the_loop_resumes(rig):
    handle = _moving(rig)
    t0 = time.monotonic()
    rig.jrk.stop()
    rig.wait_for(lambda: any('port lost' in m for _, n, lv, m in rig.problems_since(t0)
                             if n.startswith('jrk_driver')), 5.0, 'jrk_driver: port lost on /diagnostics')
    rig.jrk.start()
    rig.wait_for(lambda: rig.cylinder_state is not None and all(rig.cylinder_state.connected), 15.0,
                 'all 16 Jrks answering again')
    rig.result(handle, 60.0)
    assert rig.result(rig.send_shape(*STRAIGHT), 60.0).success
    assert rig.died() == []


def test_a_dead_driver_leaves_the_jrks_off_by_their_own_serial_timeout(rig):
    _moving(rig)
    assert rig.motors()['energized'] == 16
    rig.kill('jrk_driver')
    rig.wait_for(lambda: rig.motors()['energized'] == 0, 3.0, 'every Jrk off by its serial timeout')


def test_a_killed_estimator_stops_the_loop_and_a_restarted_one_resumes_it(rig):
    handle = _moving(rig)
    rig.kill('state_estimator')
    result = rig.result(handle, 10.0)
    assert not result.success and 'stale' in result.message
    watched = rig.watch_motors(1.0)
    assert watched['largest_target_step_units'] <= 1, watched     # holding
    rig.start_process('state_estimator')
    rig.wait_for(lambda: rig.state_rate(0.5) > 0.5 * rig.config.mocap_rate, 30.0, 'arm/state again')
    rig.wait_controller_takes_states(30.0)    # the controller discovers the new estimator later
    assert rig.result(rig.send_shape(*STRAIGHT), 60.0).success
