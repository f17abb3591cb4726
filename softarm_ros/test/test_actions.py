"""softarm_ros.actions: an answer taken by the spinning thread before the sender has registered
its request is still delivered (rclpy 7.1's ActionClient drops it, ros2/rclpy#1123); a goal whose
execute callback returns a Future is finished when it completes and leaves the executor idle
meanwhile (rclpy 7.1's EventsExecutor spins a pending coroutine without pause)."""
from __future__ import annotations

import threading
import time

import pytest
import rclpy
from rclpy import action
from rclpy.executors import SingleThreadedExecutor

from softarm_msgs.action import RotateStage
from softarm_ros.actions import ActionClient


class _AnswerFirst:
    """The client's C handle, its ``send_goal_request`` returning only once the spinning thread
    has taken the answer: the race's losing order, every time."""

    def __init__(self, handle) -> None:
        self._handle = handle
        self.taken = threading.Event()

    def __getattr__(self, name):
        return getattr(self._handle, name)

    def send_goal_request(self, request):
        seq = self._handle.send_goal_request(request)
        self.taken.wait(3.0)
        return seq

    def take_goal_response(self, *args):
        taken = self._handle.take_goal_response(*args)
        if taken[0] is not None:
            self.taken.set()
        return taken


@pytest.mark.parametrize('client_type, answered', [(ActionClient, True), (action.ActionClient, False)],
                         ids=['softarm_ros', 'rclpy'])
def test_an_answer_taken_before_the_send_returns_is_delivered(rclpy_context, client_type, answered):
    server_node = rclpy.create_node('server', context=rclpy_context)
    client_node = rclpy.create_node('client', context=rclpy_context)

    def execute(goal_handle):
        goal_handle.succeed()
        return RotateStage.Result(success=True)

    server = action.ActionServer(server_node, RotateStage, 'rotate', execute)
    client = client_type(client_node, RotateStage, 'rotate')
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(server_node)
    ex.add_node(client_node)
    thread = threading.Thread(target=ex.spin, daemon=True)
    thread.start()
    try:
        assert client.wait_for_server(timeout_sec=10.0)
        client._client_handle = hook = _AnswerFirst(client._client_handle)
        future = client.send_goal_async(RotateStage.Goal(angle=0.5))
        assert hook.taken.is_set(), 'the answer was not taken while the request was being sent'
        deadline = time.monotonic() + (5.0 if answered else 1.0)
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert future.done() is answered
        if answered:
            assert future.result().accepted
    finally:
        ex.shutdown()
        thread.join(5.0)
        client.destroy()
        server.destroy()
        client_node.destroy_node()
        server_node.destroy_node()


# -- ActionServer: a goal whose execute callback returns a Future -------------------------------

class _CountedWait:
    """Awaits ``fut`` like ``await fut``, counting how often the coroutine is resumed meanwhile."""

    def __init__(self, fut) -> None:
        self.fut = fut
        self.resumed = 0

    def __await__(self):
        while not self.fut.done():
            self.resumed += 1
            yield
        return self.fut.result()


def _executors():
    from softarm_ros.executors import MultiThreadedExecutor, events_executor
    return {'events': events_executor, 'single': SingleThreadedExecutor,
            'multi': lambda context: MultiThreadedExecutor(num_threads=2, context=context)}


def _serve(rclpy_context, make_executor, server_type, execute):
    server_node = rclpy.create_node('server', context=rclpy_context)
    client_node = rclpy.create_node('client', context=rclpy_context)
    server = server_type(server_node, RotateStage, 'rotate', execute)
    client = ActionClient(client_node, RotateStage, 'rotate')
    ex = make_executor(context=rclpy_context)
    ex.add_node(server_node)
    ex.add_node(client_node)
    return server_node, client_node, server, client, ex


def _spin_until(ex, pred, timeout, what):
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, f'no {what} within {timeout} s'
        ex.spin_once(timeout_sec=0.05)


def _teardown(server_node, client_node, server, client, ex):
    ex.shutdown()
    client.destroy()
    server.destroy()
    client_node.destroy_node()
    server_node.destroy_node()


@pytest.mark.parametrize('kind', ['events', 'single', 'multi'])
def test_a_goal_returning_a_future_is_finished_when_the_future_completes(rclpy_context, kind):
    from action_msgs.msg import GoalStatus
    from rclpy.task import Future

    from softarm_ros.actions import ActionServer

    pending: list[tuple[object, Future]] = []

    def execute(goal_handle):
        fut = Future()
        pending.append((goal_handle, fut))
        return fut

    parts = _serve(rclpy_context, _executors()[kind], ActionServer, execute)
    _, _, _, client, ex = parts
    try:
        assert client.wait_for_server(timeout_sec=10.0)
        send = client.send_goal_async(RotateStage.Goal(angle=0.5))
        _spin_until(ex, lambda: send.done() and pending, 10.0, 'acceptance and execution')
        result = send.result().get_result_async()
        for _ in range(10):
            ex.spin_once(timeout_sec=0.01)
        assert not result.done()                                 # the goal runs: no result yet
        gh, fut = pending[0]
        gh.succeed()
        fut.set_result(RotateStage.Result(success=True, message='reached', angle=0.5))
        _spin_until(ex, result.done, 10.0, 'the result')
        assert result.result().status == GoalStatus.STATUS_SUCCEEDED
        assert result.result().result.message == 'reached'
    finally:
        _teardown(*parts)


def test_a_goal_left_active_or_raising_is_aborted_with_an_empty_result(rclpy_context):
    from action_msgs.msg import GoalStatus

    from softarm_ros.actions import ActionServer

    def execute(goal_handle):
        if goal_handle.request.angle > 0:
            return RotateStage.Result(success=True, message='not terminal')   # left active
        raise RuntimeError('the execute callback failed')

    parts = _serve(rclpy_context, SingleThreadedExecutor, ActionServer, execute)
    _, _, _, client, ex = parts
    try:
        assert client.wait_for_server(timeout_sec=10.0)
        for angle, message in ((0.5, 'not terminal'), (-0.5, '')):
            send = client.send_goal_async(RotateStage.Goal(angle=angle))
            _spin_until(ex, send.done, 10.0, 'acceptance')
            result = send.result().get_result_async()
            _spin_until(ex, result.done, 10.0, 'the result')
            assert result.result().status == GoalStatus.STATUS_ABORTED
            assert result.result().result.message == message
    finally:
        _teardown(*parts)


@pytest.mark.parametrize('server', ['softarm_ros', 'rclpy'])
def test_a_running_goal_leaves_the_events_executor_idle(rclpy_context, server):
    """rclpy 7.1's EventsExecutor runs a pending coroutine task again as soon as it yields: a goal
    awaiting its outcome resumes thousands of times a second and keeps a core busy. A goal whose
    execute callback returns a Future leaves no task behind: the spinning thread sleeps."""
    from rclpy.task import Future

    from softarm_ros.actions import ActionServer

    outcome = Future()
    wait = _CountedWait(outcome)

    async def execute_awaiting(goal_handle):
        await wait
        goal_handle.succeed()
        return RotateStage.Result(success=True)

    def execute_returning(goal_handle):
        outcome.add_done_callback(lambda _f: goal_handle.succeed())
        done = Future()
        outcome.add_done_callback(lambda _f: done.set_result(RotateStage.Result(success=True)))
        return done

    server_type, execute = ((ActionServer, execute_returning) if server == 'softarm_ros'
                            else (action.ActionServer, execute_awaiting))
    parts = _serve(rclpy_context, _executors()['events'], server_type, execute)
    _, _, _, client, ex = parts
    try:
        assert client.wait_for_server(timeout_sec=10.0)
        send = client.send_goal_async(RotateStage.Goal(angle=0.5))
        _spin_until(ex, send.done, 10.0, 'acceptance')
        result = send.result().get_result_async()
        ex.spin_once(timeout_sec=0.05)
        cpu0, t0 = time.thread_time(), time.monotonic()
        while time.monotonic() - t0 < 1.0:
            ex.spin_once(timeout_sec=0.05)
        cpu = (time.thread_time() - cpu0) / (time.monotonic() - t0)
        outcome.set_result(True)
        _spin_until(ex, result.done, 10.0, 'the result')
        assert result.result().result.success
        if server == 'softarm_ros':
            assert cpu < 0.1, f'the spinning thread used {cpu:.2f} CPU-s per s while the goal ran'
        else:   # rclpy's: the coroutine is resumed without pause (the busy loop this server avoids)
            assert wait.resumed > 1000, wait.resumed
    finally:
        _teardown(*parts)



def test_end_goal_cancels_only_a_goal_whose_client_asked(rclpy_context):
    from action_msgs.msg import GoalStatus
    from rclpy.action import CancelResponse
    from rclpy.task import Future

    from softarm_ros.actions import ActionServer, end_goal

    running: list[tuple[object, Future]] = []

    def execute(goal_handle):
        running.append((goal_handle, Future()))
        return running[-1][1]

    parts = _serve(rclpy_context, SingleThreadedExecutor,
                   lambda *a: ActionServer(*a, cancel_callback=lambda _g: CancelResponse.ACCEPT), execute)
    _, _, _, client, ex = parts
    try:
        assert client.wait_for_server(timeout_sec=10.0)
        for succeeded, cancel, status in ((True, False, GoalStatus.STATUS_SUCCEEDED),
                                          (False, True, GoalStatus.STATUS_CANCELED),
                                          (False, False, GoalStatus.STATUS_ABORTED)):
            send = client.send_goal_async(RotateStage.Goal(angle=0.5))
            _spin_until(ex, lambda: send.done() and len(running) == 1, 10.0, 'execution')
            if cancel:
                asked = send.result().cancel_goal_async()
                _spin_until(ex, asked.done, 10.0, 'the cancel response')
            gh, fut = running.pop()
            end_goal(gh, succeeded)
            fut.set_result(RotateStage.Result())
            result = send.result().get_result_async()
            _spin_until(ex, result.done, 10.0, 'the result')
            assert result.result().status == status
    finally:
        _teardown(*parts)


# -- ActionServer: plain copies of goals and results --------------------------------------------

@pytest.mark.parametrize('kind', ['returns the result', 'returns a Future', 'coroutine'])
def test_goals_and_results_are_copied_to_plain_latched_topics(rclpy_context, kind):
    """The action's own feedback type (X_FeedbackMessage) is not decodable by every bag reader;
    every goal the server executes and every result it sends also go out as plain X_Goal /
    X_Result messages on NAME/goal and NAME/result, latched for late subscribers."""
    from rclpy.task import Future

    from softarm_ros.actions import ECHO_QOS, ActionServer, echo_topics

    server_node = rclpy.create_node('server', context=rclpy_context)
    client_node = rclpy.create_node('client', context=rclpy_context)

    def result_of(goal_handle):
        goal_handle.succeed()
        return RotateStage.Result(success=True, message='turned', angle=goal_handle.request.angle)

    def execute(goal_handle):
        if kind == 'returns a Future':
            fut = Future()
            fut.set_result(result_of(goal_handle))
            return fut
        return result_of(goal_handle)

    async def execute_async(goal_handle):
        return result_of(goal_handle)

    server = ActionServer(server_node, RotateStage, 'stage/rotate',
                          execute_async if kind == 'coroutine' else execute)
    client = ActionClient(client_node, RotateStage, 'stage/rotate')
    ex = SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(server_node)
    ex.add_node(client_node)

    def spin_until(pred, timeout=20.0):
        deadline = time.monotonic() + timeout
        while not pred():
            assert time.monotonic() < deadline, 'timed out'
            ex.spin_once(timeout_sec=0.02)

    try:
        assert echo_topics('stage/rotate') == ('stage/rotate/goal', 'stage/rotate/result')
        spin_until(client.server_is_ready)
        done = client.send_goal_async(RotateStage.Goal(angle=0.25))
        spin_until(done.done)
        res = done.result().get_result_async()
        spin_until(res.done)
        assert res.result().result.message == 'turned'
        # a subscriber that comes after the goal ended still gets both (latched)
        goals, results = [], []
        client_node.create_subscription(RotateStage.Goal, 'stage/rotate/goal', goals.append, ECHO_QOS)
        client_node.create_subscription(RotateStage.Result, 'stage/rotate/result', results.append, ECHO_QOS)
        spin_until(lambda: goals and results)
        assert goals[0].angle == 0.25
        assert results[0].success and results[0].angle == 0.25
    finally:
        ex.shutdown()
        client.destroy()
        server.destroy()
        client_node.destroy_node()
        server_node.destroy_node()
