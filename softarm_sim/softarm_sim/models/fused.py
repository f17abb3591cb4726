"""One compiled physics step for the dynamic scenes: cylinders → gas → actuation → arm.

The same equations as :mod:`.cylinders` (its :mod:`.jrk_loop`, on casadi), :mod:`.pneumatics`
(``dynamic``) and :class:`.mechanics.ActuationMoments` (same table knots, bistable branches),
written as casadi SX so that a whole 1 kHz step is a single call into compiled code (through a
function buffer: no Python per model); the arm is :func:`.mechanics.arm_acceleration`, the
expressions :class:`.mechanics.DynamicArm` compiles, whose arcs are the core's
(:func:`softarm.statics.mass_point_positions` on :mod:`softarm.arc`). Three places differ from
the numpy models by design, all below the models' accuracy: the channel fill follows the gas amount
by one Newton step per physics step (the numpy model inverts a dense table),
piecewise-linear tables are written as sums of ramps, and the pistons do not land on their
targets within :data:`.cylinders.ARRIVE` (1 nm). ``test_models.py`` checks the fused path
against the numpy one.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from softarm.actuation import P_ATM, channel_pressure
from softarm_sim.models.jrk_loop import casadi_ops
from softarm_sim.models.mechanics import (ActuationMoments, SphereObstacle, arm_acceleration,
                                          maybe_compile)

__all__ = ['FusedStep']


def _pwl(ca, x, knots, values):
    """Piecewise-linear interpolation of (knots, values) at SX ``x``, clamped at both ends."""
    knots = np.asarray(knots, float)
    values = np.asarray(values, float)
    xc = ca.fmin(ca.fmax(x, knots[0]), knots[-1])
    slopes = np.diff(values) / np.diff(knots)
    out = values[0] + slopes[0] * (xc - knots[0])
    for i in range(1, len(slopes)):
        ds = slopes[i] - slopes[i - 1]
        if ds != 0.0:
            out = out + ds * ca.fmax(xc - knots[i], 0.0)
    return out


def _pwl_slope(ca, x, knots, values):
    """Slope of the piecewise-linear table at SX ``x`` (right-continuous)."""
    knots = np.asarray(knots, float)
    slopes = np.diff(np.asarray(values, float)) / np.diff(knots)
    out = slopes[0]
    for i in range(1, len(slopes)):
        ds = slopes[i] - slopes[i - 1]
        if ds != 0.0:
            out = out + ds * (x >= knots[i])
    return out


class FusedStep:
    """Build and call the compiled step. State arrays are owned here and updated in place.

    :param sim: the :class:`~softarm_sim.models.simulator.Simulator` whose models define the
        parameters and the initial state (its numpy models stay the reference).
    """

    def __init__(self, sim, points_per_segment: int, damping_time: float,
                 obstacle: SphereObstacle | None, compile: str = 'sync'):  # noqa: A002
        import casadi as ca

        spec = sim.spec
        n = spec.n_channels
        n2 = 2 * spec.n_segments
        cp, pp = sim.cyl_params, sim.pneumatics.p
        mom: ActuationMoments = sim.moments
        # pressure table knots: the channel's Table 2 p–V relation (exact, it is piecewise linear)
        from softarm import actuation as act

        pk = np.concatenate(([-20e-6], act._KNOT_FILL, [400e-6]))  # noqa: SLF001 - same package family
        pv = channel_pressure(pk)
        # symbols
        x = ca.SX.sym('x', n)
        tgt = ca.SX.sym('target', n)
        en = ca.SX.sym('enabled', n)
        n1 = ca.SX.sym('n1', n)
        n2s = ca.SX.sym('n2', n)
        fill = ca.SX.sym('fill', n)
        large = ca.SX.sym('large', n)
        q = ca.SX.sym('q', n2)
        qd = ca.SX.sym('qd', n2)
        par = ca.SX.sym('par', 5)        # dt, g, obstacle centre (3)
        dt, gz, obj = par[0], par[1], par[2:5]
        # --- cylinders (Jrk loop): as Cylinders.step, pressure = last cylinder-side pressure;
        # no landing within ARRIVE: that exists to skip settled static scenes, never fused ones
        loop, ops = replace(cp.loop, arrive=0.0), casadi_ops()
        v1_old = pp.dead_volume + pp.area * (pp.stroke - x) + pp.line_volume
        p1_old = P_ATM * n1 / v1_old - P_ATM
        dx = loop.displacement(tgt - x, loop.decay(dt, ops), loop.step_limit(dt, p1_old, ops), ops) * en
        xn = x + dx
        # --- pneumatics (dynamic): as Pneumatics.step
        v1 = pp.dead_volume + pp.area * (pp.stroke - xn) + pp.line_volume
        p1 = P_ATM * n1 / v1 - P_ATM
        p2 = _pwl(ca, fill, pk, pv)
        dpdv = _pwl_slope(ca, fill, pk, pv)
        dn2dv = (1.0 + p2 / P_ATM) + (pp.channel_rest_volume + fill) * dpdv / P_ATM
        c = (1.0 + 0.5 * (p1 + p2) / P_ATM) / pp.line_resistance
        stiff = P_ATM / v1 + dpdv / dn2dv
        dn = dt * c * (p1 - p2) / (1.0 + dt * c * stiff)
        n1n = n1 - dn
        n2n = n2s + dn
        # fill from the gas amount: one Newton step on n2(V) = (1 + p(V)/P)(V_rest + V)
        n2_of_fill = (1.0 + p2 / P_ATM) * (pp.channel_rest_volume + fill)
        filln = fill + (n2n - n2_of_fill) / dn2dv
        p2n = _pwl(ca, filln, pk, pv)
        p1n = P_ATM * n1n / v1 - P_ATM
        # --- actuation moments (same knots as ActuationMoments)
        knots = mom.KNOTS
        m_l = ca.vertcat(*[_pwl(ca, filln[i], knots, mom.table_large[i // 4]) for i in range(n)])
        if mom.bistable_params is not None:
            bp = mom.bistable_params
            m_s = ca.vertcat(*[_pwl(ca, filln[i], knots, mom.table_small[i // 4]) for i in range(n)])
            largen = ca.if_else(filln >= bp.snap_up_fill, 1.0, ca.if_else(filln <= bp.snap_down_fill, 0.0, large))
            m = largen * m_l + (1.0 - largen) * m_s
        else:
            largen = large
            m = m_l
        m = m * ca.DM(mom.active)
        dirs = mom.directions
        tau = ca.vertcat(*[ca.vertcat(
            sum(m[4 * s + k] * dirs[k, 0] for k in range(4)),
            sum(m[4 * s + k] * dirs[k, 1] for k in range(4))) for s in range(spec.n_segments)])
        # --- arm
        qdd, _ = arm_acceleration(spec, sim.statics, points_per_segment, damping_time, obstacle,
                                  1.0, q, qd, tau, gz, obj)
        qdn = qd + dt * qdd
        qn = q + dt * qdn
        state_in = ca.vertcat(x, n1, n2s, fill, large, q, qd)
        state_out = ca.vertcat(xn, n1n, n2n, filln, largen, qn, qdn, p1n, p2n)
        fn = ca.Function('softarm_fused_step', [state_in, tgt, en, par], [state_out])
        self._pending = None
        if compile == 'sync':
            fn = maybe_compile(fn)
        elif compile == 'background':
            import threading

            def work(f=fn):
                compiled = maybe_compile(f)
                if compiled is not f:
                    self._pending = compiled

            threading.Thread(target=work, name='softarm-sim-compile', daemon=True).start()
        elif compile != 'never':
            raise ValueError(f"compile must be 'sync', 'background' or 'never', got {compile!r}")
        self.fn = fn
        self.compiled = compile == 'sync' and fn.class_name() == 'External'
        self._n, self._n2 = n, n2
        size = 5 * n + 2 * n2
        self.state = np.zeros(size)
        self.target = np.zeros(n)
        self.enabled = np.ones(n)
        self.par = np.zeros(5)
        self.out = np.zeros(size + 2 * n)
        self._bind(self.fn)
        # views
        o = 0
        self.x = self.state[o:o + n]; o += n            # noqa: E702
        self.n1 = self.state[o:o + n]; o += n           # noqa: E702
        self.n2 = self.state[o:o + n]; o += n           # noqa: E702
        self.fill = self.state[o:o + n]; o += n         # noqa: E702
        self.large = self.state[o:o + n]; o += n        # noqa: E702
        self.q = self.state[o:o + n2]; o += n2          # noqa: E702
        self.qd = self.state[o:o + n2]; o += n2         # noqa: E702
        self._size = size
        self.p1 = self.out[size:size + n]
        self.p2 = self.out[size + n:size + 2 * n]

    def _bind(self, fn) -> None:
        self.fn = fn
        self._buf, self._eval = fn.buffer()
        for i, a in enumerate((self.state, self.target, self.enabled, self.par)):
            self._buf.set_arg(i, memoryview(a))
        self._buf.set_res(0, memoryview(self.out))

    def step(self) -> None:
        if self._pending is not None:   # the background compilation finished: same equations
            self._bind(self._pending)
            self._pending = None
            self.compiled = True
        self._eval()
        self.state[:] = self.out[:self._size]
