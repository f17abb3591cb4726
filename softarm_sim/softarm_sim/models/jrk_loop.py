"""The Jrk position loop on a linear actuator, written once (paper Sec. 4).

A Pololu Jrk (1393) drives each 12 V linear actuator (Pololu 2319: 100 mm stroke, 43 mm/s no
load) toward its target with a feedback position loop, modelled as a proportional loop whose
speed saturates at the actuator's speed: ẋ = clip(k_p (x_target − x), −v_max, v_max). One step
of length dt is the exact update of the unsaturated loop, then limited to the (load-reduced)
speed, so it never overshoots the target:

    dx = clip((x_target − x) (1 − e^(−k_p dt)), −v_lim dt, v_lim dt),
    v_lim = v_max (1 − drop · max(p, 0))

Units are the caller's (m for the simulator, Jrk feedback units for the emulator); the loop is
evaluated on an ``ops`` namespace so that the same expressions serve:

* :data:`NUMPY` — arrays: :class:`softarm_sim.models.cylinders.Cylinders`, the simulator's 16;
* :data:`MATH` — Python floats: :class:`softarm_sim.jrk_emulator.JrkDevice`, one per byte;
* :func:`casadi_ops` — casadi SX: :class:`softarm_sim.models.fused.FusedStep`, compiled.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from softarm.arm import ACTUATOR_SPEED, ACTUATOR_STROKE   # noqa: F401 - re-exported for the models

__all__ = ['JrkLoop', 'NUMPY', 'MATH', 'casadi_ops', 'ACTUATOR_SPEED', 'ACTUATOR_STROKE']


#: numpy arrays (minimum/maximum: NaN never reaches the loop, targets are validated)
NUMPY = SimpleNamespace(fmin=np.minimum, fmax=np.maximum, exp=np.exp, abs=np.abs, where=np.where)
#: Python floats
MATH = SimpleNamespace(fmin=min, fmax=max, exp=math.exp, abs=abs, where=lambda c, a, b: a if c else b)


@functools.lru_cache(maxsize=1)
def casadi_ops() -> SimpleNamespace:
    """casadi SX/MX expressions (casadi imported on first use)."""
    import casadi as ca

    return SimpleNamespace(fmin=ca.fmin, fmax=ca.fmax, exp=ca.exp, abs=ca.fabs, where=ca.if_else)


@dataclass(frozen=True)
class JrkLoop:
    """:ivar gain: loop gain k_p, 1/s (the Jrk's proportional term as seen at the actuator).
    :ivar speed_limit: v_max, units/s.
    :ivar load_speed_drop: fraction of v_max lost per Pa of gauge pressure on the piston.
    :ivar arrive: |error| below which a step lands exactly on the target, units (0 = never): the
        exact update only approaches it, and a loop at rest is recognised by error 0.
    """

    gain: float
    speed_limit: float
    load_speed_drop: float = 0.0
    arrive: float = 0.0

    def decay(self, dt, ops=NUMPY):
        """Fraction of the error the unsaturated loop removes in ``dt`` s."""
        return 1.0 - ops.exp(-self.gain * dt)

    def step_limit(self, dt, pressure=None, ops=NUMPY):
        """Largest travel in ``dt`` s, units; ``pressure``: gauge on the piston, Pa (None = no load)."""
        lim = self.speed_limit * dt
        if pressure is not None:
            lim = lim * (1.0 - self.load_speed_drop * ops.fmax(pressure, 0.0))
        return lim

    def displacement(self, error, decay, limit, ops=NUMPY):
        """The step's travel for ``error`` = target − position, with :meth:`decay` and
        :meth:`step_limit` of the step."""
        dx = ops.fmin(ops.fmax(error * decay, -limit), limit)
        if self.arrive > 0.0:
            dx = ops.where(ops.abs(error) < self.arrive, error, dx)
        return dx
