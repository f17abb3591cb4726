"""``linear_stage``: the Pololu Tic stepper on a lead screw that carries the arm's base along its
axis (paper Sec. 6.1.1, Fig. 20(i): pipe insertion).

A :class:`~softarm_drivers.tic_stage.TicStage` (lifecycle, homing, the Tic's command timeout
required, latched stop, diagnostics and goal handling are described there, shared with
``rotary_stage``) on the position axis.

Interfaces: action ``stage/translate`` (``TranslateStage``: goal position m and an optional speed
limit m/s, 0 = ``max_speed``; feedback position and velocity; cancel = halt and hold), topic
``stage/linear_state`` (``LinearStageState`` at ``state_rate``, with ``stopped`` and the travel
limits), services ``stage/linear_stop`` / ``stage/linear_enable`` (std_srvs/Trigger, latched),
``/diagnostics``.

Frame: the stage axis is ``arm_base`` +z at stage angle 0 (down, toward the pipe); position 0 is
the homed position (``homing``: ``reverse`` runs to the limit switch at the top of the travel,
``zero_here`` declares the present position 0). Goals outside [``min_position``,
``max_position``] (m, default [0, 0.5]: the travel between the end stops) are refused.

Position ↔ microsteps: ``microsteps = (position - zero_offset) · steps_per_revolution ·
microsteps / lead`` with ``lead`` the screw's travel per motor revolution (m); a goal's
``max_speed`` (at most the parameter's) is sent to the Tic as its max speed for that goal.
"""
from __future__ import annotations

from dataclasses import dataclass

from softarm_msgs.action import TranslateStage
from softarm_msgs.msg import LinearStageState

from softarm_ros.executors import MultiThreadedExecutor
from softarm_ros.node import run
from softarm_ros.params import param
from softarm_drivers.tic_stage import StageAxis, TicStage, TicStageConfig

NODE_NAME = 'linear_stage'

AXIS = StageAxis(unit='m', quantity='position', action_type=TranslateStage, action_name='stage/translate',
                 state_type=LinearStageState, state_topic='stage/linear_state',
                 stop_service='stage/linear_stop', enable_service='stage/linear_enable',
                 limit_names=('min_position', 'max_position'), limit_reason=' (the travel between the end stops)')


@dataclass(frozen=True)
class LinearStageConfig(TicStageConfig):
    """Parameters, read once at configure (units: m, m/s, m/s², s, bit/s)."""

    port: str = param('/dev/ttyACM2', 'pyserial port or URL')
    device_number: int = param(15, 'Pololu device number; -1 = compact protocol', range=(-1, 127))
    lead: float = param(0.008, 'screw travel per motor revolution, m', range=(1e-5, 1.0))
    max_speed: float = param(0.02, 'm/s (a goal may ask for less)', range=(1e-6, 2.0))
    max_acceleration: float = param(0.1, 'm/s^2', range=(1e-6, 100.0))
    zero_offset: float = param(0.0, 'stage position at Tic position 0 / at the home switch, m', range=(-10.0, 10.0))
    goal_tolerance: float = param(0.0002, 'm', range=(0.0, 0.1))
    translate_timeout: float = param(120.0, 'longest stage/translate goal, s', range=(0.1, 3600.0))
    min_position: float = param(0.0, 'smallest stage/translate goal, m', range=(-100.0, 100.0))
    max_position: float = param(0.5, 'largest stage/translate goal, m (the travel)', range=(-100.0, 100.0))

    unit = 'm'
    limit_names = AXIS.limit_names

    @property
    def microsteps_per_unit(self) -> float:
        """Microsteps per metre of travel."""
        return self.steps_per_revolution * self.microsteps / self.lead

    @property
    def limits(self) -> tuple[float, float]:
        return self.min_position, self.max_position

    @property
    def goal_timeout_s(self) -> float:
        return self.translate_timeout


class LinearStage(TicStage):
    """Lifecycle node for the Tic-driven linear stage; see the module docstring."""

    AXIS = AXIS
    CONFIG = LinearStageConfig

    def __init__(self, node_name: str = NODE_NAME, **kwargs) -> None:
        super().__init__(node_name, **kwargs)

    def goal_request(self, request) -> tuple[float, float]:
        return request.position, request.max_speed

    def fill_result(self, result, value: float) -> None:
        result.position = value

    def fill_feedback(self, feedback, value: float, velocity: float) -> None:
        feedback.position, feedback.velocity = value, velocity

    def fill_state(self, msg, value: float, velocity: float, target: float) -> None:
        msg.position, msg.velocity, msg.target = value, velocity, target
        msg.min_position, msg.max_position = self.config.min_position, self.config.max_position


def make_node(**node_kwargs) -> LinearStage:
    """A :class:`LinearStage` (kwargs to the Node constructor), for composition by bringup; spin
    it on a multi-threaded executor as ``rotary_stage``."""
    return LinearStage(**node_kwargs)


def main(args=None) -> int:
    """Spin the stage; 2 if a parameter is refused or an autostart configure fails."""
    return run(make_node, NODE_NAME, MultiThreadedExecutor, args)


if __name__ == '__main__':
    raise SystemExit(main())
