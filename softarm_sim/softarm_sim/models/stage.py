"""Rotary stage (Pololu Tic stepper under the arm's base): angle with speed and acceleration
limits, and the motion profile it moves on, written once.

:func:`profile_step` moves toward a target on a trapezoidal (or triangular) velocity profile:
each step the speed is the fastest from which steps of deceleration ``d·dt`` still stop at the
target, reached with at most ``a·dt`` (speeding up) or ``d·dt`` (slowing down) of change;
:func:`coast` ramps toward a wanted velocity the same way. Units are the caller's (rad for the
simulator's :class:`RotaryStage`, microsteps for :class:`softarm_sim.tic_emulator.TicDevice`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ['StageParams', 'RotaryStage', 'profile_step', 'coast']


def coast(position: float, velocity: float, wanted: float, acceleration: float, deceleration: float,
          dt: float) -> tuple[float, float]:
    """One step of ``dt`` s toward velocity ``wanted`` (units/s): (position, velocity) after it.

    ``acceleration`` limits a change that raises the speed, ``deceleration`` one that lowers it
    (units/s²); the position moves by the new velocity times ``dt``.
    """
    adt = (acceleration if abs(wanted) > abs(velocity) else deceleration) * dt
    v_new = velocity + max(-adt, min(adt, wanted - velocity))
    return position + v_new * dt, v_new


def profile_step(position: float, velocity: float, target: float, max_speed: float,
                 acceleration: float, deceleration: float, dt: float) -> tuple[float, float]:
    """One step of ``dt`` s toward ``target``: (position, velocity) after it; exactly
    (``target``, 0) once the step reaches it at a speed that one step of deceleration stops."""
    err = target - position
    ddt = deceleration * dt
    if ddt <= 0.0:      # no deceleration: the speed cannot change (a Tic set to 0 over serial)
        return position + velocity * dt, velocity
    # fastest speed from which steps of deceleration d·dt still stop at the target
    v_stop = math.copysign(min(max_speed, ddt * (math.sqrt(0.25 + 2.0 * abs(err) / (ddt * dt)) - 0.5)), err)
    new, v_new = coast(position, velocity, v_stop, acceleration, deceleration, dt)
    if abs(err) <= abs(v_new * dt) + 1e-15 and abs(v_new) <= ddt + 1e-12:
        return target, 0.0
    return new, v_new


@dataclass(frozen=True)
class StageParams:
    """:ivar max_speed: rad/s. :ivar max_acceleration: rad/s². :ivar initial_angle: rad."""

    max_speed: float = 1.0
    max_acceleration: float = 2.0
    initial_angle: float = 0.0


class RotaryStage:
    """Stage angle γ about ``arm_base`` +z, stepped with a fixed step."""

    def __init__(self, params: StageParams):
        self.p = params
        self.angle = float(params.initial_angle)
        self.velocity = 0.0
        self.target = self.angle
        self.enabled = True

    @property
    def moving(self) -> bool:
        return abs(self.velocity) > 1e-9 or abs(self.target - self.angle) > 1e-9

    def set_target(self, angle: float) -> None:
        self.target = float(angle)
        self.enabled = True

    def stop(self) -> None:
        """Motor off now: the stage stops where it is (no deceleration ramp, like de-energising)."""
        self.velocity = 0.0
        self.target = self.angle
        self.enabled = False

    def step(self, dt: float) -> None:
        if not self.enabled:
            return
        a = self.p.max_acceleration
        self.angle, self.velocity = profile_step(self.angle, self.velocity, self.target,
                                                 self.p.max_speed, a, a, dt)
