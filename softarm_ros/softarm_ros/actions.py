"""An ``ActionClient`` without rclpy 7.1's lost-answer race (ros2/rclpy#1123).

rclpy 7.1 (Jazzy) registers a request's future only *after* sending the request. When another
thread spins the client (a ``MultiThreadedExecutor``, or any executor in a background thread
while a script sends from the main thread), the answer can be taken in between, found in no
table and dropped with "Ignoring unexpected goal response ..."; the future never completes.
Seen here twice: a re-planned shape goal the controller accepted never answered (positioner), and
a CI run whose test client waited 20 s for the positioner's acceptance. Fixed upstream by
ros2/rclpy#1308, not in the Jazzy wheels used here.

Here a request is sent and registered under one lock, and an answer is handled only after any
send in progress has registered its future.
"""
from __future__ import annotations

import threading

from rclpy import action


class ActionClient(action.ActionClient):
    """rclpy's ``ActionClient``, safe to send from one thread while another spins it."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._request_lock = threading.Lock()

    def send_goal_async(self, *args, **kwargs):
        with self._request_lock:
            return super().send_goal_async(*args, **kwargs)

    def _cancel_goal_async(self, goal_handle):
        with self._request_lock:
            return super()._cancel_goal_async(goal_handle)

    def _get_result_async(self, goal_handle):
        with self._request_lock:
            return super()._get_result_async(goal_handle)

    async def execute(self, taken_data):
        with self._request_lock:     # a barrier: the answer's request is registered by now
            pass
        await super().execute(taken_data)
