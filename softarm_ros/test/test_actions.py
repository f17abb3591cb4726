"""softarm_ros.actions: an answer taken by the spinning thread before the sender has registered
its request is still delivered (rclpy 7.1's ActionClient drops it, ros2/rclpy#1123)."""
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
