"""The stepped simulator: cylinders → pneumatics → actuation → mechanics, stage, motion capture.

No rclpy: the ``sim_hardware`` node wraps it, tests and benchmarks step it directly. Time is an
integer step count k; sim time is k·dt with dt = 1 / ``time.physics_rate``, so the same scene,
seed and command sequence (applied at the same steps) give the same trajectory bit for bit.

Per step (dt): the Jrk loops move the pistons (exact exponential update of the proportional loop,
speed-limited), the gas moves (static or dynamic pneumatics), the fills give the actuation moment
(core :mod:`softarm.statics` / :mod:`softarm.actuation`), the mechanics advance, the stage turns.
Mocap frames are captured every 1/``mocap.rate`` s (rounded to whole steps).

Frames: the mechanics live in the stage-rotated frame; endpoints are reported in ``arm_base``,
p_base = R_z(γ) p_rotated. Scene objects are fixed in ``arm_base``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from softarm import actuation
from softarm.statics import ArmStatics
from softarm_sim.models.cylinders import CylinderParams, Cylinders
from softarm_sim.models.mechanics import (ActuationMoments, BistableParams, DynamicArm,
                                          KinematicArm, QuasiStaticArm, SphereObstacle)
from softarm_sim.models.mocap import MocapFrame, MocapParams, MotionCapture
from softarm_sim.models.pneumatics import PneumaticParams, Pneumatics
from softarm_sim.models.scene import Scene
from softarm_sim.models.stage import RotaryStage, StageParams

__all__ = ['Simulator', 'CommandResult', 'Counters']


@dataclass
class Counters:
    """Bad-input and event counts, reported on ``/diagnostics``."""

    commands: int = 0
    refused_length: int = 0
    refused_non_finite: int = 0
    clamped: int = 0
    """cylinder targets clamped to ``[0, guard]`` (one per cylinder per command, as ``jrk_driver``)"""
    timeouts: int = 0
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {'commands': self.commands, 'refused_length': self.refused_length,
                'refused_non_finite': self.refused_non_finite, 'clamped': self.clamped,
                'timeouts': self.timeouts}


@dataclass(frozen=True)
class CommandResult:
    """:ivar accepted: the command was applied (possibly clamped). :ivar reason: why not / what."""

    accepted: bool
    reason: str = ''


def _rot_z(points: np.ndarray, gamma: float) -> np.ndarray:
    if gamma == 0.0:
        return points.copy()
    c, s = math.cos(gamma), math.sin(gamma)
    out = points.copy()
    out[:, 0] = c * points[:, 0] - s * points[:, 1]
    out[:, 1] = s * points[:, 0] + c * points[:, 1]
    return out


class Simulator:
    """All simulated hardware of one scene, advanced with a fixed step.

    :param scene: a validated :class:`~softarm_sim.models.scene.Scene`.
    :param compile: ``'sync'`` (default: compile the dynamic scenes' step to C before the first
        step, cached by content in ``~/.cache/softarm_sim``), ``'background'`` (start on the
        casadi VM and switch to compiled code when gcc is done: what the node does, so that a cold
        cache never delays its start) or ``'never'``. ``SOFTARM_SIM_NO_COMPILE=1`` forces the VM.
    """

    def __init__(self, scene: Scene, compile: str = 'sync'):  # noqa: A002
        self.scene = scene
        spec = scene.arm
        self.spec = spec
        n_ch = spec.n_channels
        self.dt = 1.0 / scene.time.physics_rate
        self.k = 0
        self.rng = np.random.default_rng(scene.seed)
        self.counters = Counters()
        mech = scene.mechanics
        gravity = 0.0 if mech.mode == 'kinematic' else mech.gravity
        self.statics = ArmStatics(spec, gravity=gravity, points_per_segment=mech.points_per_segment)
        c = scene.cylinders
        self.cyl_params = CylinderParams(speed_limit=c.speed_limit, gain=c.gain,
                                         stroke=spec.cylinder_stroke, area=spec.cylinder_area)
        x0 = np.broadcast_to(np.asarray(scene.initial.cylinders, float), (n_ch,))
        self.cylinders = Cylinders(self.cyl_params, n_ch, x0)
        pc = scene.pneumatics
        self.pneumatics = Pneumatics(PneumaticParams(
            mode=pc.mode, dead_volume=pc.dead_volume, line_length=pc.line_length,
            line_diameter=pc.line_diameter, channel_rest_volume=pc.channel_rest_volume,
            stroke=spec.cylinder_stroke, area=spec.cylinder_area), n_ch, x0)
        a = scene.actuation
        self.moments = ActuationMoments(
            self.statics, BistableParams(a.bistable, a.snap_up_fill, a.snap_down_fill),
            passive_segments=a.passive_segments, fill0=self.pneumatics.fill)
        self.obstacles = [SphereObstacle(tuple(o.center), o.radius, o.stiffness, o.damping,
                                         o.effector_radius) for o in scene.objects]
        tau0 = self.moments(self.pneumatics.fill)
        if mech.mode == 'kinematic':
            self.arm = KinematicArm(self.statics)
            self.arm.step(self.dt, tau0)
        elif mech.mode == 'quasi_static':
            self.arm = QuasiStaticArm(self.statics)
            self.arm.step(self.dt, tau0)
            self.arm.settle()
        else:
            q0 = self.statics.equilibrium(tau0)
            fuse = pc.mode == 'dynamic' and not scene.time.actuation_rate
            self.arm = DynamicArm(self.statics, damping_time=mech.damping_time,
                                  obstacle=self.obstacles[0] if self.obstacles else None,
                                  points_per_segment=mech.points_per_segment, q0=q0,
                                  compile_step=not fuse)
        sc = scene.stage
        self.stage = RotaryStage(StageParams(sc.max_speed, sc.max_acceleration, sc.initial_angle))
        mc = scene.mocap
        self.mocap = MotionCapture(MocapParams(mc.rate, mc.noise, mc.latency, mc.dropout, mc.twist),
                                   spec.n_segments, self.rng)
        self.mocap_every = max(1, round(scene.time.physics_rate / mc.rate))
        self.command_timeout = c.command_timeout
        self.timeout_action = c.timeout_action
        self._last_command_k: int | None = None
        self._timed_out = False
        self._max_fill = np.repeat(spec.channel_max_volume, 4)
        self._peak_fill = self.pneumatics.fill.copy()
        #: (4N,) largest piston target a command may set, m: the rupture guard, the rule the Jrk
        #: driver and the controller's allocation apply (the physics below may differ from its
        #: model, as a real arm's would: over_max_fill says whether the true fill stayed inside)
        self.x_guard = np.repeat(actuation.arm_guard_displacement(spec), 4)
        # a settled static system (pistons at their targets, gas at equilibrium, stage still)
        # does not change: its steps are skipped (exact, not an approximation)
        self._can_skip = pc.mode == 'static' and mech.mode != 'dynamic'
        ar = scene.time.actuation_rate
        self.actuation_every = 1 if not ar else max(1, round(scene.time.physics_rate / ar))
        self._tau = tau0
        self._ends = None
        self.fused = None
        if isinstance(self.arm, DynamicArm) and pc.mode == 'dynamic' and not ar:
            self._fuse(mech, compile)
        self._update_obstacle()

    def _fuse(self, mech, compile: str) -> None:  # noqa: A002
        """Switch to the compiled one-call step (:mod:`.fused`); the numpy models' arrays become
        views of its state, so every reader and writer (hold, stop, set_state) still works."""
        from softarm_sim.models.fused import FusedStep

        f = FusedStep(self, mech.points_per_segment, mech.damping_time,
                      self.obstacles[0] if self.obstacles else None, compile=compile)
        cyl, pn, arm = self.cylinders, self.pneumatics, self.arm
        f.x[:] = cyl.x
        f.target[:] = cyl.target
        f.n1[:] = pn._n1  # noqa: SLF001 - the simulator owns its models
        f.n2[:] = pn._n2  # noqa: SLF001
        f.fill[:] = pn.fill
        bi = self.moments.bistable
        f.large[:] = bi.large if bi is not None else 1.0
        f.q[:] = arm.q
        f.qd[:] = arm.qd
        f.par[:] = [self.dt, self.statics.gravity, 0.0, 0.0, 0.0]
        f.p1[:] = pn.cylinder_pressure
        f.p2[:] = pn.pressure
        cyl.x, cyl.target = f.x, f.target
        pn.fill, pn.pressure, pn.cylinder_pressure = f.fill, f.p2, f.p1
        arm._q, arm._qd = f.q, f.qd  # noqa: SLF001
        self.fused = f

    # --- time ------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Sim time, s (k · dt)."""
        return self.k * self.dt

    @property
    def timed_out(self) -> bool:
        """No command came within ``cylinders.command_timeout`` s (sim) of the last one; the
        pistons are held or off (``timeout_action``) until the next."""
        return self._timed_out

    # --- inputs ----------------------------------------------------------------------------
    def command(self, positions) -> CommandResult:
        """Cylinder targets (piston displacement from fully retracted, m), as on
        ``cylinders/command``. Wrong length or non-finite → refused; below 0 or beyond the rupture
        guard (:attr:`x_guard`, which the stroke caps) → clamped, each clamped cylinder counted as
        ``jrk_driver`` counts them. Every outcome is counted in :attr:`counters`; nothing raises."""
        self.counters.commands += 1
        try:
            x = np.asarray(positions, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            self.counters.refused_non_finite += 1
            return CommandResult(False, 'not numbers')
        if x.shape[0] != self.spec.n_channels:
            self.counters.refused_length += 1
            return CommandResult(False, f'expected {self.spec.n_channels} positions, got {x.shape[0]}')
        if not np.all(np.isfinite(x)):
            self.counters.refused_non_finite += 1
            return CommandResult(False, 'NaN or infinite position')
        clamped = np.clip(x, 0.0, self.x_guard)
        reason = ''
        n_clamped = int(np.count_nonzero(clamped != x))
        if n_clamped:
            self.counters.clamped += n_clamped
            reason = f'{n_clamped} target(s) clamped to [0, rupture guard]'
        self.cylinders.set_target(clamped)
        self._last_command_k = self.k
        self._timed_out = False
        return CommandResult(True, reason)

    def stop_cylinders(self) -> None:
        """``cylinders/stop``: all cylinder motors off now."""
        self.cylinders.motors_off()

    def rotate_stage(self, angle: float) -> None:
        """Start turning the stage to ``angle`` (rad)."""
        self.stage.set_target(angle)

    def stop_stage(self) -> None:
        """``stage/stop``: stage motor off now."""
        self.stage.stop()

    def set_actuators(self, pistons=None, gamma: float | None = None) -> bool:
        """External actuators (``sim_hardware`` ``actuators: external``): put the pistons at
        ``pistons`` (n,) m from fully retracted (NaN = keep that one; clamped to the stroke) and
        the stage at ``gamma`` rad, as measured by real drivers. The simulated Jrk loop then has
        nothing to do (target := position) and the stage does not move by itself; the gas, the
        actuation and the mechanics follow from the next step on. Returns False (and changes
        nothing) for pistons of the wrong length."""
        if pistons is not None:
            x = np.asarray(pistons, dtype=float).reshape(-1)
            if x.shape[0] != self.spec.n_channels:
                return False
            cyl = self.cylinders
            keep = ~np.isfinite(x)
            new = np.where(keep, cyl.x, np.clip(np.where(keep, 0.0, x), 0.0, self.spec.cylinder_stroke))
            changed = bool(np.any(new != cyl.x))
            cyl.x[:] = new           # in place: with the fused step these are views of its state
            cyl.target[:] = new
            cyl.velocity[:] = 0.0
            if changed:
                cyl.settled = False  # a static scene must step the gas once for the new pistons
                self._ends = None
        if gamma is not None and math.isfinite(gamma):
            st = self.stage
            if float(gamma) != st.angle:
                st.angle = st.target = float(gamma)
                st.velocity = 0.0
                self._update_obstacle()
                self._ends = None
        return True

    # --- stepping --------------------------------------------------------------------------
    def step(self, n: int = 1) -> list[MocapFrame]:
        """Advance ``n`` physics steps; return the mocap frames delivered meanwhile."""
        frames: list[MocapFrame] = []
        dt = self.dt
        dt_act = dt * self.actuation_every
        cyl, pn, arm = self.cylinders, self.pneumatics, self.arm
        for _ in range(n):
            if (self._last_command_k is not None and not self._timed_out
                    and (self.k - self._last_command_k) * dt > self.command_timeout):
                self._timed_out = True
                self.counters.timeouts += 1
                if self.timeout_action == 'hold':
                    cyl.hold()
                else:
                    cyl.motors_off()
            if self.fused is not None:
                f = self.fused
                f.enabled[:] = cyl.enabled
                f.step()
                self._ends = None
            elif not (self._can_skip and cyl.settled):
                if self.k % self.actuation_every == 0:
                    cyl.step(dt_act, pn.cylinder_pressure)
                    pn.step(dt_act, cyl.x)
                    self._tau = self.moments(pn.fill)
                arm.step(dt, self._tau)
                self._ends = None
            if self.stage.moving:
                self.stage.step(dt)
                self._update_obstacle()
                self._ends = None
            np.maximum(self._peak_fill, pn.fill, out=self._peak_fill)
            self.k += 1
            if self.k % self.mocap_every == 0:
                self.mocap.capture(self.time, self.endpoints())
                frames.extend(self.mocap.deliver(self.time))
        return frames

    def advance(self, duration: float) -> list[MocapFrame]:
        """Advance by ``duration`` s (rounded to whole steps)."""
        return self.step(max(0, round(duration / self.dt)))

    def _update_obstacle(self) -> None:
        if self.obstacles and isinstance(self.arm, DynamicArm):
            c = np.array(self.obstacles[0].center, float)[None, :]
            centre = _rot_z(c, -self.stage.angle)[0]
            self.arm.set_obstacle_center(centre)
            if getattr(self, 'fused', None) is not None:
                self.fused.par[2:5] = centre

    # --- outputs ---------------------------------------------------------------------------
    @property
    def q(self) -> np.ndarray:
        """(2N,) bend vectors (θx, θy) per segment in the stage-rotated frame, rad."""
        if isinstance(self.arm, QuasiStaticArm):
            self.arm.settle()
        return self.arm.q

    def curvature(self) -> np.ndarray:
        """(N,) true sagittal curvature κ = θx / L, 1/m."""
        return self.q[0::2] / self.spec.lengths

    def endpoints(self) -> np.ndarray:
        """(N, 3) true segment ends in ``arm_base``, m (end of segment n+1 at row n)."""
        if self._ends is None:
            self._ends = _rot_z(self.statics.segment_ends(self.q), self.stage.angle)
        return self._ends.copy()

    def fills(self) -> np.ndarray:
        """(4N,) channel fills, m³."""
        return self.pneumatics.fill

    def over_max_fill(self) -> np.ndarray:
        """(4N,) bool: channels filled beyond ``ArmSpec.channel_max_volume`` (rupture guard)."""
        return self.pneumatics.fill > self._max_fill

    def peak_fill_ratio(self) -> np.ndarray:
        """(4N,) the largest fill each channel has held since the start (any physics step), as a
        fraction of ``ArmSpec.channel_max_volume`` (> 1: the channel went beyond its tested fill)."""
        return self._peak_fill / self._max_fill

    def cylinder_current(self) -> np.ndarray:
        return self.cylinders.current(self.pneumatics.cylinder_pressure)

    def true_kappa_free(self) -> np.ndarray:
        """(N,) gravity-free sagittal curvature of the current fills (the core map), 1/m."""
        v = self.pneumatics.fill.reshape(-1, 4)
        return actuation.bend_from_channel_volumes(v, self.spec)[0]
