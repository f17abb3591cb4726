"""Lockstep of ``sim_hardware``: the bookkeeping alone, then the node against a slow loop.

The system test plays the control loop in this process: it answers the newest mocap frame with
a ``cylinders/command`` and an ``arm/reference`` stamped with the frame's capture stamp,
deliberately late. In lockstep
the simulator, unpaced, must not run ahead of those answers; when the answers stop it must
run on after ``lockstep_timeout`` and count the timeout on /diagnostics.
"""
from __future__ import annotations

import time

import pytest
from hypothesis import given
from hypothesis import strategies as st

from softarm_sim.lockstep import Lockstep, LockstepChain

PERIOD_NS = 8_333_333


def test_engages_after_two_answers_then_waits_for_each_frame():
    ls = Lockstep(timeout=0.25)
    ls.published(PERIOD_NS, 0.0)
    assert not ls.waiting()                       # no loop yet: run on
    assert ls.answer(PERIOD_NS, 0.005) and not ls.engaged
    ls.published(2 * PERIOD_NS, 0.01)
    assert ls.answer(2 * PERIOD_NS, 0.015) and ls.engaged
    ls.published(3 * PERIOD_NS, 0.02)
    assert ls.waiting()
    assert not ls.answer(2 * PERIOD_NS, 0.021)    # an old frame's second answer does not count
    assert not ls.answer(123, 0.022)              # a stamp that is no frame's
    assert ls.waiting()
    assert ls.answer(3 * PERIOD_NS, 0.03) and not ls.waiting()
    assert ls.answered == 3 and ls.timeouts == 0


def test_answers_far_apart_do_not_engage():
    ls = Lockstep(timeout=0.25)
    for k, wall in ((1, 0.0), (2, 1.0), (3, 2.0)):
        ls.published(k * PERIOD_NS, wall)
        ls.answer(k * PERIOD_NS, wall + 0.01)
    assert not ls.engaged and ls.answered == 3


def test_a_late_answer_lets_go_and_answers_behind_a_free_running_sim_engage_again():
    ls = Lockstep(timeout=0.25)
    for k in (1, 2):
        ls.published(k * PERIOD_NS, 0.0)
        ls.answer(k * PERIOD_NS, 0.001 * k)
    ls.published(3 * PERIOD_NS, 1.0)
    assert not ls.expired(1.2) and ls.waiting()
    assert ls.expired(1.26) and not ls.engaged and not ls.waiting() and ls.timeouts == 1
    # free-running again: frames 4..60 go out; a slow loop answers frames 4 and 30 behind them
    for k in range(4, 61):
        ls.published(k * PERIOD_NS, 2.0 + 0.001 * k)
    assert not ls.answer(4 * PERIOD_NS, 2.05) and not ls.engaged
    assert not ls.answer(30 * PERIOD_NS, 2.08) and ls.engaged   # a loop runs
    assert ls.waiting()                                          # for frame 60


def test_chain_waits_for_the_loop_while_it_runs_else_for_the_estimator():
    ch = LockstepChain(timeout=0.25)
    for k in (1, 2):                                   # only the estimator answers: it engages
        ch.published(k * PERIOD_NS, 0.01 * k)
        assert ch.answer(ch.estimator, k * PERIOD_NS, 0.01 * k + 0.002)
    assert ch.engaged == 'estimator'
    ch.published(3 * PERIOD_NS, 0.03)
    assert ch.waiting()
    assert ch.answer(ch.estimator, 3 * PERIOD_NS, 0.032) and not ch.waiting()
    for k in (4, 5):                                   # a goal: the loop answers too
        ch.published(k * PERIOD_NS, 0.01 * k)
        ch.answer(ch.estimator, k * PERIOD_NS, 0.01 * k + 0.001)
        ch.answer(ch.loop, k * PERIOD_NS, 0.01 * k + 0.002)
    assert ch.engaged == 'loop'
    ch.published(6 * PERIOD_NS, 0.06)
    assert not ch.answer(ch.estimator, 6 * PERIOD_NS, 0.061)   # the estimator alone does not release
    assert ch.waiting()
    assert ch.answer(ch.loop, 6 * PERIOD_NS, 0.062) and not ch.waiting()
    ch.published(7 * PERIOD_NS, 0.07)                  # the goal ended: no reference comes
    ch.answer(ch.estimator, 7 * PERIOD_NS, 0.071)
    assert ch.waiting() and not ch.expired(0.2)
    assert ch.expired(0.33) and ch.engaged == 'estimator' and not ch.waiting()
    ch.published(8 * PERIOD_NS, 0.34)
    assert ch.waiting()                                # now the estimator's answer is awaited
    assert ch.answer(ch.estimator, 8 * PERIOD_NS, 0.345) and not ch.waiting()


@given(st.lists(st.tuples(st.booleans(), st.floats(0.0, 1.0)), max_size=60))
def test_never_waits_on_an_answered_frame_and_history_stays_bounded(events):
    ls = Lockstep(timeout=0.5, history=8)
    wall = 0.0
    for k, (answer, dt) in enumerate(events, start=1):
        wall += dt
        ls.published(k * PERIOD_NS, wall)
        if answer:
            assert ls.answer(k * PERIOD_NS, wall)
            assert not ls.waiting()
        ls.expired(wall + dt)
        assert len(ls._frames) <= 8  # noqa: SLF001
        assert ls.answered <= k


@pytest.mark.system
def test_unpaced_sim_waits_for_a_slow_loop_then_runs_on(processes, executable, rclpy_context):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data
    from softarm_msgs.msg import ArmState, CylinderCommand, SegmentEndpoints

    delay = 0.03     # wall s the "loop" takes to answer each frame
    sim = processes.start([str(executable('softarm_sim', 'sim_hardware')), '--ros-args',
                           '-p', 'scene:=kinematic', '-p', 'real_time_factor:=0.0',
                           '-p', 'lockstep:=true', '-p', 'lockstep_timeout:=0.3'], name='sim_hardware')
    node = rclpy.create_node('slow_loop', context=rclpy_context)
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(node)
    frames, diags = [], []
    node.create_subscription(SegmentEndpoints, 'mocap/endpoints', frames.append, qos_profile_sensor_data)
    node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    pub = node.create_publisher(CylinderCommand, 'cylinders/command', 10)
    ref = node.create_publisher(ArmState, 'arm/reference', 10)

    def spin_for(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.005)

    def answer(frame):
        m = CylinderCommand()
        m.header.stamp = frame.header.stamp
        m.position = [0.01] * 16
        pub.publish(m)
        r = ArmState()                       # published after the command, as the controller does
        r.header.stamp = frame.header.stamp
        ref.publish(r)

    try:
        end = time.monotonic() + 60.0
        while len(frames) < 3:
            assert time.monotonic() < end, sim.output()[-3000:]
            ex.spin_once(timeout_sec=0.05)
        # the loop: answer the newest frame, `delay` late, for 3 s
        answered, t_end = set(), time.monotonic() + 3.0
        first = None
        while time.monotonic() < t_end:
            if first is None and time.monotonic() > t_end - 2.0:   # engaged by now: count
                first, first_answered = len(frames), len(answered)
            latest = frames[-1]
            if latest.frame_number in answered:
                ex.spin_once(timeout_sec=0.005)
                continue
            spin_for(delay)
            answer(latest)
            answered.add(latest.frame_number)
        during = len(frames) - first
        answered = len(answered)
        answered_during = answered - first_answered
        # unpaced, free-running it would have sent hundreds of frames in 3 s; in lockstep it
        # sends one frame per answer once the loop has engaged it
        assert answered_during > 15
        assert during <= answered_during + 2, (during, answered_during)
        # the loop stops answering: after lockstep_timeout the simulator runs on by itself
        n = len(frames)
        spin_for(2.0)
        assert len(frames) - n > 50, (len(frames) - n, sim.output()[-2000:])
        spin_for(1.2)   # a diagnostics period of sim time
        values = {kv.key: kv.value for a in diags for s in a.status for kv in s.values}
        assert int(values['lockstep_timeouts']) >= 1
        assert int(values['lockstep_frames_answered']) >= answered - 2
    finally:
        node.destroy_node()
