"""``rotary_stage``: the Pololu Tic stepper controller that turns the arm's base about z (γ).

A :class:`~softarm_drivers.tic_stage.TicStage` (lifecycle, homing, the Tic's command timeout
required, latched stop, diagnostics and goal handling are described there, shared with
``linear_stage``) on the angle axis.

Interfaces: action ``stage/rotate`` (``RotateStage``: goal angle rad, feedback angle, cancel =
halt and hold), topic ``stage/state`` (``StageState`` at ``state_rate``, with ``stopped`` and the
angle limits), services ``stage/stop`` / ``stage/enable``, ``/diagnostics``.

Limits: goals outside [``min_angle``, ``max_angle``] (rad, default [-π, π]) are refused: the
tubing through the stage twists with it, so the stage never turns more than half a turn either
way from zero; a planner picks the equivalent angle inside.

Angle ↔ microsteps: ``microsteps = (angle - zero_offset) · steps_per_revolution · microsteps ·
gear_ratio / 2π``; max speed in the Tic's microsteps per 10 000 s, acceleration in microsteps per
100 s².
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from softarm_msgs.action import RotateStage
from softarm_msgs.msg import StageState

from softarm_ros.executors import MultiThreadedExecutor
from softarm_ros.node import run
from softarm_ros.params import param
from softarm_drivers.tic_stage import (STEP_MODE_CODE, TIC_MAX_ACCEL, TIC_MAX_ACCEL_MIN,  # noqa: F401 - re-exported
                                       TIC_MAX_SPEED, TIC_POSITION_MAX, TIC_POSITION_MIN, StageAxis,
                                       TicStage, TicStageConfig)

NODE_NAME = 'rotary_stage'

AXIS = StageAxis(unit='rad', quantity='angle', action_type=RotateStage, action_name='stage/rotate',
                 state_type=StageState, state_topic='stage/state', stop_service='stage/stop',
                 enable_service='stage/enable', limit_names=('min_angle', 'max_angle'),
                 limit_reason=' (the tubing through the stage must not wind up)')


@dataclass(frozen=True)
class RotaryStageConfig(TicStageConfig):
    """Parameters, read once at configure (units: rad, rad/s, rad/s², s, bit/s)."""

    gear_ratio: float = param(1.0, 'motor revolutions per stage revolution', range=(0.001, 10000.0))
    max_speed: float = param(1.0, 'rad/s', range=(1e-4, 100.0))
    max_acceleration: float = param(2.0, 'rad/s^2', range=(1e-4, 1000.0))
    zero_offset: float = param(0.0, 'stage angle at Tic position 0 / at the home switch, rad', range=(-10.0, 10.0))
    goal_tolerance: float = param(0.002, 'rad', range=(0.0, 1.0))
    rotate_timeout: float = param(60.0, 'longest stage/rotate goal, s', range=(0.1, 3600.0))
    min_angle: float = param(-math.pi, 'smallest stage/rotate goal, rad: goals outside [min_angle, max_angle] '
                                       'are refused, so that the tubing through the stage cannot wind up',
                             range=(-1e9, 1e9))
    max_angle: float = param(math.pi, 'largest stage/rotate goal, rad', range=(-1e9, 1e9))

    unit = 'rad'
    limit_names = AXIS.limit_names

    @property
    def microsteps_per_unit(self) -> float:
        """Microsteps per radian of the stage."""
        return self.steps_per_revolution * self.microsteps * self.gear_ratio / (2 * math.pi)

    microsteps_per_rad = microsteps_per_unit

    @property
    def limits(self) -> tuple[float, float]:
        return self.min_angle, self.max_angle

    @property
    def goal_timeout_s(self) -> float:
        return self.rotate_timeout

    def to_angle(self, microsteps: float) -> float:
        return self.to_units(microsteps)


class RotaryStage(TicStage):
    """Lifecycle node for the Tic-driven rotary stage; see the module docstring."""

    AXIS = AXIS
    CONFIG = RotaryStageConfig

    def __init__(self, node_name: str = NODE_NAME, **kwargs) -> None:
        super().__init__(node_name, **kwargs)

    def goal_request(self, request) -> tuple[float, float]:
        return request.angle, 0.0

    def fill_result(self, result, value: float) -> None:
        result.angle = value

    def fill_feedback(self, feedback, value: float, velocity: float) -> None:
        feedback.angle = value

    def fill_state(self, msg, value: float, velocity: float, target: float) -> None:
        msg.angle, msg.velocity, msg.target = value, velocity, target
        msg.min_angle, msg.max_angle = self.config.min_angle, self.config.max_angle


def make_node(**node_kwargs) -> RotaryStage:
    """A :class:`RotaryStage` (kwargs to the Node constructor), for composition by bringup.

    Its action and service callbacks share a reentrant group: spin it on a multi-threaded
    executor (:class:`softarm_ros.executors.MultiThreadedExecutor`: rclpy 7.1's own busy-loops
    while a goal runs and starves this process's serial thread).
    """
    return RotaryStage(**node_kwargs)


def main(args=None) -> int:
    """Spin the stage; 2 if a parameter is refused or an autostart configure fails."""
    return run(make_node, NODE_NAME, MultiThreadedExecutor, args)


if __name__ == '__main__':
    raise SystemExit(main())
