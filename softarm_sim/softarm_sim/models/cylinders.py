"""Drive cylinders: the Pololu Jrk position loop on each linear actuator (paper Sec. 4).

Each of the 16 cylinders is a 12 V, 100 mm, 43 mm/s linear actuator (Pololu 2319) pushing the
piston of an air cylinder (Bimba 503-D; bore and stroke from ``ArmSpec``: 63.5 mm, 76.2 mm),
under a Jrk (1393) feedback position loop: :class:`~softarm_sim.models.jrk_loop.JrkLoop`, in m,
x ∈ [0, stroke] (targets are clamped to the stroke by the caller, so x stays inside). The
pneumatic load slows the motor a little (``load_speed_drop``: fraction of v_max lost per
100 kPa on the piston).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softarm.arm import ArmSpec
from softarm_sim.models.jrk_loop import ACTUATOR_SPEED, JrkLoop

__all__ = ['CylinderParams', 'Cylinders', 'ARRIVE']

#: Within this error (m) the loop has arrived (the Jrk resolves ~0.1 mm): it lands exactly, so
#: that a settled array can be recognised (and skipped by the simulator).
ARRIVE = 1e-9


@dataclass(frozen=True)
class CylinderParams:
    """:ivar stroke: usable piston stroke, m (``ArmSpec.cylinder_stroke``).
    :ivar area: piston area, m² (``ArmSpec.cylinder_area``).
    :ivar speed_limit: actuator no-load speed, m/s (Sec. 4: 0.043).
    :ivar gain: position loop gain k_p, 1/s (Jrk proportional term as seen at the piston).
    :ivar load_speed_drop: fractional speed loss per 100 kPa gauge on the piston.
    :ivar idle_current: motor current at no load, A. :ivar current_per_newton: A/N of piston force.
    """

    stroke: float
    area: float
    speed_limit: float = ACTUATOR_SPEED
    gain: float = 40.0
    load_speed_drop: float = 0.1
    idle_current: float = 0.15
    current_per_newton: float = 0.004

    @classmethod
    def for_arm(cls, spec: ArmSpec, **kwargs) -> 'CylinderParams':
        """The cylinders of ``spec`` (its bore and stroke); ``kwargs`` set the other fields."""
        return cls(stroke=spec.cylinder_stroke, area=spec.cylinder_area, **kwargs)

    @property
    def loop(self) -> JrkLoop:
        """The position loop, in m."""
        return JrkLoop(self.gain, self.speed_limit, self.load_speed_drop * 1e-5, ARRIVE)


class Cylinders:
    """The cylinder array's pistons, stepped with a fixed step.

    :param params: :class:`CylinderParams`. :param n: number of cylinders.
    :param x0: (n,) initial piston displacement from fully retracted, m.
    """

    def __init__(self, params: CylinderParams, n: int, x0=0.0):
        self.p = params
        self.loop = params.loop
        self.x = np.clip(np.broadcast_to(np.asarray(x0, float), (n,)).copy(), 0.0, params.stroke)
        self.target = self.x.copy()
        self.velocity = np.zeros(n)
        self.enabled = np.ones(n, dtype=bool)
        self._decay_dt = -1.0
        self._decay = 0.0
        self._all_enabled = True
        self.settled = bool(np.all(self.target == self.x))

    def set_target(self, target) -> None:
        """Targets, m (already validated and clamped to the stroke by the caller); re-enables."""
        self.target[:] = target
        self.enabled[:] = True
        self._all_enabled = True
        self.settled = bool(np.all(self.target == self.x))

    def hold(self) -> None:
        """Hold every piston where it is (Jrk command timeout / stop: target := position)."""
        self.target[:] = self.x
        self.velocity[:] = 0.0
        self.settled = True

    def motors_off(self) -> None:
        """Motors off now: pistons stop where they are until a new target arrives."""
        self.hold()
        self.enabled[:] = False
        self._all_enabled = False

    def step(self, dt: float, pressure=None) -> None:
        """Advance by ``dt`` s. :param pressure: (n,) gauge pressure on each piston, Pa."""
        if self._decay_dt != dt:
            self._decay_dt = dt
            self._decay = self.loop.decay(dt)
        dx = self.loop.displacement(self.target - self.x, self._decay, self.loop.step_limit(dt, pressure))
        if not self._all_enabled:
            dx *= self.enabled
        self.x += dx
        self.velocity = dx / dt
        self.settled = not dx.any()

    def current(self, pressure) -> np.ndarray:
        """(n,) motor current, A, from the pressure on the piston (Pa gauge)."""
        force = np.maximum(pressure, 0.0) * self.p.area
        return self.enabled * (self.p.idle_current + self.p.current_per_newton * force)
