"""Pneumatics: each channel a closed, isothermal gas volume between piston and channel.

Per channel, the gas fills the cylinder (dead volume + the part of the stroke ahead of the
piston), the transmission line and the channel. The channel's compliance is the Table 2
volume–pressure relation (:func:`softarm.actuation.channel_pressure`): filled by V it stands at
p(V). Isothermal ideal gas: p_abs · V_gas = amount (here in m³ at atmospheric pressure).

Two modes:

``static``
    The gas is everywhere at one pressure (no flow resistance): the piston's displaced volume
    ΔV_p = A x fixes the fill through p_atm V₀ = (p_atm + p(V)) (V₀ − ΔV_p + V)
    (:func:`softarm.actuation.displaced_volume_for_fill`), inverted by table.
``dynamic``
    Two lumped volumes — cylinder + line (pressure p₁) and channel (p₂) — joined by the line's
    laminar (Hagen–Poiseuille) resistance R: flow q = (p₁ − p₂)/R at the mean density. Stepped
    with a linearly implicit (backward Euler) update, stable for any step.

Either way the compressed gas is what costs piston travel: filling the tip channel by 72 cm³
takes ≈ 146 cm³ of displacement from the fully retracted piston (46 mm at 43 mm/s ≈ 1.1 s) —
the delay of Fig. 27 (Sec. 6.3: "compressibility of the transmission medium as well as the
relatively large residual volume of the pistons").

These parameters are the simulated rig's own gas, its truth. The arm's *description* of it,
``ArmSpec.gas_volume0``, is the model that the controller, the Jrk driver's rupture guard and the
simulator's command clamp use (:func:`softarm.actuation.guard_displacement`); the default
parameters here give the same volume, a scene may differ from it as a real arm would.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from softarm.actuation import P_ATM, channel_pressure
from softarm.arm import ArmSpec

__all__ = ['PneumaticParams', 'Pneumatics']

_AIR_VISCOSITY = 1.81e-5  # Pa s, 20 °C


@dataclass(frozen=True)
class PneumaticParams:
    """:ivar mode: ``'static'`` or ``'dynamic'``.
    :ivar dead_volume: cylinder volume left at full stroke (ports, nose), m³. ASSUMPTION: 10 cm³.
    :ivar line_length: transmission line length, m. ASSUMPTION: 1.5 m (Fig. 3(d)).
    :ivar line_diameter: line inner diameter, m. ASSUMPTION: 2 mm.
    :ivar channel_rest_volume: channel volume at rest, m³ (Table 1: ⌀3.2 mm × 7.1 cm ≈ 0.6 cm³).
    :ivar stroke: piston stroke, m (``ArmSpec.cylinder_stroke``).
    :ivar area: piston area, m² (``ArmSpec.cylinder_area``).
    """

    mode: str = 'dynamic'
    dead_volume: float = 10e-6
    line_length: float = 1.5
    line_diameter: float = 0.002
    channel_rest_volume: float = 0.6e-6
    stroke: float = field(kw_only=True)
    area: float = field(kw_only=True)

    @classmethod
    def for_arm(cls, spec: ArmSpec, **kwargs) -> 'PneumaticParams':
        """The gas of ``spec``'s cylinders (its bore and stroke); ``kwargs`` set the other fields."""
        return cls(stroke=spec.cylinder_stroke, area=spec.cylinder_area, **kwargs)

    @property
    def line_volume(self) -> float:
        """m³."""
        return self.line_length * math.pi * (0.5 * self.line_diameter) ** 2

    @property
    def line_resistance(self) -> float:
        """Hagen–Poiseuille resistance 128 μ ℓ / (π d⁴), Pa s/m³."""
        return 128.0 * _AIR_VISCOSITY * self.line_length / (math.pi * self.line_diameter ** 4)

    @property
    def gas_volume0(self) -> float:
        """Gas volume with the piston fully retracted and the channel at rest, m³."""
        return self.dead_volume + self.area * self.stroke + self.line_volume + self.channel_rest_volume


class Pneumatics:
    """The 16 channels' gas. State: channel fills (m³) and, in ``dynamic`` mode, the gas amount
    on the cylinder side.

    :param params: :class:`PneumaticParams`. :param n: number of channels.
    :param x0: (n,) initial piston positions, m; the gas starts at equilibrium there, having been
        sealed at atmospheric pressure with the piston fully retracted.
    """

    _GRID = np.linspace(-20e-6, 400e-6, 4201)

    def __init__(self, params: PneumaticParams, n: int, x0=0.0):
        if params.mode not in ('static', 'dynamic'):
            raise ValueError(f"pneumatics mode must be 'static' or 'dynamic', got {params.mode!r}")
        self.p = params
        g = self._GRID
        pg = channel_pressure(g)
        self._p_grid = pg
        v0 = params.gas_volume0
        self._disp_grid = g + v0 * pg / (P_ATM + pg)          # displaced volume for fill g
        self._n2_grid = (P_ATM + pg) * (params.channel_rest_volume + g) / P_ATM
        dn2 = np.gradient(self._n2_grid, g)
        self._dp2dn2_grid = np.gradient(pg, g) / dn2
        x0 = np.broadcast_to(np.asarray(x0, float), (n,))
        self.fill = np.interp(params.area * x0, self._disp_grid, g)
        self.pressure = channel_pressure(self.fill)
        self._n2 = np.interp(self.fill, g, self._n2_grid)
        v1 = self._v1(x0)
        self._n1 = v1 * (P_ATM + self.pressure) / P_ATM
        self.cylinder_pressure = self.pressure.copy()
        self._r = params.line_resistance

    def _v1(self, x):
        p = self.p
        return p.dead_volume + p.area * (p.stroke - x) + p.line_volume

    def step(self, dt: float, x) -> None:
        """Advance by ``dt`` s with the pistons at ``x`` (n,), m."""
        g = self._GRID
        if self.p.mode == 'static':
            self.fill = np.interp(self.p.area * x, self._disp_grid, g)
            self.pressure = np.interp(self.fill, g, self._p_grid)
            self.cylinder_pressure = self.pressure
            return
        v1 = self._v1(x)
        p1 = P_ATM * self._n1 / v1 - P_ATM
        p2 = self.pressure
        density = 1.0 + 0.5 * (p1 + p2) / P_ATM
        c = density / self._r
        stiff = P_ATM / v1 + np.interp(self.fill, g, self._dp2dn2_grid)
        dn = dt * c * (p1 - p2) / (1.0 + dt * c * stiff)
        self._n1 -= dn
        self._n2 += dn
        self.fill = np.interp(self._n2, self._n2_grid, g)
        self.pressure = np.interp(self.fill, g, self._p_grid)
        self.cylinder_pressure = P_ATM * self._n1 / v1 - P_ATM

    def equilibrium_fill(self, x) -> np.ndarray:
        """(n,) fill the channels reach when the gas settles with the pistons at ``x``, m³."""
        return np.interp(self.p.area * np.asarray(x, float), self._disp_grid, self._GRID)
