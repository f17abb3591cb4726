"""``sim_hardware``: the simulated arm, drop-in for ``mocap_endpoints`` + ``jrk_driver`` + ``rotary_stage``.

Same names as the hardware (ARCHITECTURE.md): subscribes ``cylinders/command``; publishes
``cylinders/state``, ``stage/state``, ``mocap/endpoints`` (sensor-data QoS), ``/diagnostics`` and
``/clock``, and the scene's objects once per configure on ``scene/markers`` (latched,
:mod:`softarm_sim.scene_markers`); serves the ``stage/rotate`` action and the latched
``cylinders/stop`` / ``stage/stop`` with ``cylinders/enable`` / ``stage/enable`` services. The physics is
:class:`softarm_sim.models.simulator.Simulator` (no rclpy there).

The node is an adapter: it owns the simulator, the clock, the mocap frames and the diagnostics,
and leaves the rest to three modules, each tested without a graph where it has no ROS side:
:mod:`softarm_sim.pacing` (how many steps are due; the stamps' epoch), :mod:`softarm_sim.lockstep`
(which frames were answered) and :mod:`softarm_sim.actuators` (who moves the pistons and the
stage, and their topics, services and action: one back-end per value of ``actuators``).

Stops and goals behave as the drivers' (:mod:`softarm_ros.safety`): ``cylinders/stop`` turns every
simulated Jrk off and latches: ``cylinders/command`` is refused (counted on ``/diagnostics``)
until ``cylinders/enable`` or a deactivate → activate, and the pistons stay where they are until
the next command; ``stage/stop`` stops the stage where it is, ends the running goal and latches
the same way for ``stage/rotate``. ``CylinderState.stopped`` / ``StageState.stopped`` say so.
Every ``stage/rotate`` goal is accepted and one that cannot run is aborted at once with the
reason (not active, stopped, non-finite, or outside the scene's ``stage.min_angle`` /
``stage.max_angle``, rad, default [-π, π], published in ``StageState``); a running goal is
untouched by it.

Time
----
The node *is* the clock: it advances the simulator by fixed physics steps and publishes
``/clock`` (sim time) with every mocap frame; every other node runs with ``use_sim_time:=true``.
Its own timers run on the steady (wall) clock, whatever ``use_sim_time`` says.

``real_time_factor`` (scene ``time.real_time_factor``, overridable by the parameter):
sim seconds per wall second. ``1.0`` = real time; ``20.0`` = twenty times faster, paced;
``0.0`` = as fast as possible (one mocap frame of physics per executor turn, so that
subscriptions are still served between frames). When the physics cannot keep up, sim time
simply runs slower than asked (never skips steps) and ``/diagnostics`` says so.

Lockstep (``lockstep: true``, internal actuators only)
-----------------------------------------------------
On a loaded machine a paced or unpaced simulator outruns the nodes that close the loop: the
controller then acts on old measurements, sim time runs on while it waits, and stale-data aborts
follow. In lockstep the simulator, after publishing a mocap frame, does not step on until the
control loop has answered that frame: the configuration controller stamps ``cylinders/command``
and ``arm/reference`` with the capture stamp of the measurement it acted on and publishes the
reference right after the command, so an answer is an ``arm/reference`` (subscribed in lockstep
only) whose stamp equals the frame's. Held targets the controller republishes while idle carry
no reference and answer nothing. Lockstep engages once two answers came within
``lockstep_timeout`` s of wall time of each other (a loop is running) and lets go when an answer
has not come within ``lockstep_timeout`` (the loop ended, the estimator dropped the frame, or a
node is that slow). Without a running loop the estimator is the last link: its ``arm/state``
(stamped with the frame) answers in the same way, so that between goals the simulator does not
outrun the estimator either and the next goal starts from a fresh state. With neither answering
the simulator runs at its ``real_time_factor``. The closed loop thus
sees the same sim-time delays on any machine; only the wall time it takes changes.
``/diagnostics`` counts the answered frames and the timeouts.

Bad input never crashes the node: commands with the wrong length or non-finite entries are
refused, targets below 0 or beyond the rupture guard (``softarm.actuation.guard_displacement``,
the limit ``jrk_driver`` clamps to) are clamped; all are counted on ``/diagnostics``, with the
channels now beyond their tested fill (``over_max_fill``) and the largest fill any channel has
held, as a fraction of ``channel_max_volume`` (``max_fill_ratio``). After
``command_timeout`` s (sim) without a command the pistons are held where they are
(``timeout_action: hold``, as the Jrk driver does) or switched off (``off``).

Parameters (read once, at configure): ``scene`` (name of a shipped scene or a YAML path;
default ``hanging``), ``real_time_factor`` (< 0 = the scene's), ``seed`` (< 0 = the scene's),
``frame_id`` (``arm_base``), ``autostart`` (default true: configure + activate at start),
``actuators`` (``internal`` or ``external``, below).

The pipe scene (a scene with ``pipe``, e.g. ``scene:=pipe``) takes the back-end of
:mod:`softarm_sim.pipe_actuators` (``actuators`` must be ``internal``): the internal one plus the
linear stage (``stage/translate``, ``stage/linear_state``, ``stage/linear_stop`` /
``stage/linear_enable``), the passive arm in the pipe, the load cell ``stage/force`` and the
ground truth ``sim/pipe_truth``, stepped after every physics step.

External actuators (``actuators: external``, the ``emulated`` bringup mode)
---------------------------------------------------------------------------
The real ``jrk_driver`` and ``rotary_stage`` run against the serial emulators, which move the
pistons and the stage on the wall clock. The node then takes the piston displacements from
``cylinders/state`` (``position``, m; NaN = keep the last one) and γ from ``stage/state``
(``angle``, rad) instead of simulating the Jrk loops and the stage, and only simulates
pneumatics → actuation → mechanics → motion capture. It publishes ``mocap/endpoints``,
``/diagnostics`` and ``/clock``, but not ``cylinders/state`` / ``stage/state``, does not
subscribe ``cylinders/command`` and serves neither ``cylinders/stop``, ``stage/stop`` nor
``stage/rotate`` (the drivers do). It always runs at real time (``real_time_factor`` 1; another
value is ignored with a warning), and its stamps (mocap, diagnostics, ``/clock``) are on the
system clock: sim time 0 is the wall time at configure, so its messages share the time base of
the drivers and of every node running with ``use_sim_time: false``. When the physics cannot keep
up, its stamps fall behind the wall clock and ``/diagnostics`` says so.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Point
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock as ClockMsg
from softarm_msgs.msg import ArmState, SegmentEndpoints
from softarm_ros import diagnostics
from softarm_ros.actions import ECHO_QOS
from softarm_ros.executors import events_executor
from softarm_ros.lifecycle import ManagedNode
from softarm_ros.node import run
from softarm_ros.params import declare, param, read
from softarm_ros.stamps import StampOutOfRange, ns_from_time, time_from_seconds
from visualization_msgs.msg import MarkerArray

from softarm_sim.actuators import BACKENDS, ActuatorBackend
from softarm_sim.lockstep import Lockstep, LockstepChain
from softarm_sim.models.scene import Scene, SceneError, load_scene
from softarm_sim.models.simulator import Simulator
from softarm_sim.pacing import Pacer, StampEpoch, resolve_real_time_factor
from softarm_sim.scene_markers import scene_markers

NODE_NAME = 'sim_hardware'


def _backend_class(kind: str) -> type[ActuatorBackend]:
    if kind == 'pipe':
        from softarm_sim.pipe_actuators import PipeActuators   # the pipe scene's, with its stages
        return PipeActuators
    return BACKENDS[kind]

__all__ = ['SimHardware', 'SimHardwareConfig', 'make_node', 'main', 'NODE_NAME']


@dataclass(frozen=True)
class SimHardwareConfig:
    """Parameters, read once at configure."""

    scene: str = param('hanging', 'scene name (softarm_sim/scenes) or YAML path')
    real_time_factor: float = param(-1.0, 'sim s per wall s; 0 = as fast as possible; < 0 = scene', range=(-1.0, 1e6))
    seed: int = param(-1, 'random seed; < 0 = the scene seed', range=(-1, 2**31 - 1))
    frame_id: str = param('arm_base', 'frame of mocap/endpoints')
    actuators: str = param('internal', "'internal' (simulate the Jrk loops and the stage) or 'external' "
                                       '(pistons from cylinders/state, gamma from stage/state; real time)',
                           choices=tuple(BACKENDS))
    lockstep: bool = param(False, 'after each mocap frame wait for the answer stamped with it: the '
                                  "controller's arm/reference while a loop runs, else the estimator's arm/state")
    lockstep_timeout: float = param(0.25, 'wall s to wait for an answer before running on', range=(1e-3, 60.0))


class SimHardware(ManagedNode):
    """Lifecycle node wrapping the :class:`Simulator`; see the module docstring.

    ``configure`` loads the scene (a malformed scene fails the transition, naming the field) and
    makes publishers, the back-end's entities and the stepping timer; ``activate`` starts
    the clock; ``deactivate`` switches every motor off and pauses; ``cleanup`` frees all.
    """

    def __init__(self, node_name: str = NODE_NAME, **kwargs) -> None:
        kwargs.setdefault('autostart', True)
        super().__init__(node_name, **kwargs)
        declare(self, SimHardwareConfig, read=False)   # read (and checked) at configure
        self.config: SimHardwareConfig | None = None
        self.scene: Scene | None = None
        self.sim: Simulator | None = None
        self._entities: list = []
        self._timer = None
        self._ls_timer = None
        self._active = False
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._system = Clock(clock_type=ClockType.SYSTEM_TIME)
        self._backends: dict[str, ActuatorBackend] = {}   # one per kind, kept across configures
        self._backend = ActuatorBackend()
        self._epoch = StampEpoch(False, self._system_seconds)
        self.start_autostart()

    def _system_seconds(self) -> float:
        return self._system.now().nanoseconds * 1e-9

    # -- lifecycle ----------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Read parameters, load and validate the scene, build the simulator and the ROS side."""
        try:
            self.config = read(self, SimHardwareConfig)
        except ValueError as exc:
            return self.configure_failed(str(exc))
        try:
            scene = load_scene(self.config.scene)
        except SceneError as exc:
            return self.configure_failed(f'refusing scene {self.config.scene!r}: {exc}')
        if self.config.seed >= 0:
            scene = scene.with_(seed=self.config.seed)
        self.scene = scene
        self.sim = Simulator(scene, compile='background')
        kind = self.config.actuators
        if scene.pipe is not None:      # the pipe scene simulates its stages and load cell itself
            if kind != 'internal':
                return self.configure_failed(f'scene {scene.name!r} has a pipe: it needs actuators internal, '
                                             f'got {kind!r}')
            kind = 'pipe'
        if kind not in self._backends:
            self._backends[kind] = _backend_class(kind)()
        backend = self._backend = self._backends[kind]
        rtf, ignored = resolve_real_time_factor(self.config.real_time_factor, scene.time.real_time_factor,
                                                backend.wall_clock)
        if ignored:
            self.get_logger().warning(f'actuators {kind}: real_time_factor {self.config.real_time_factor:g} '
                                      'ignored, running at real time (the emulators run on the wall clock)')
        self._epoch = StampEpoch(backend.wall_clock, self._system_seconds)
        self._epoch.anchor(self.sim.time)
        self._lockstep = self.config.lockstep and not backend.wall_clock
        if self.config.lockstep and backend.wall_clock:
            self.get_logger().warning(f'lockstep ignored: actuators {kind} run on the wall clock')
        self._pacer = Pacer(rtf, self.sim.dt, self.sim.mocap_every, warn_lag=not self._lockstep)
        self._state_every = max(1, round(1.0 / (scene.time.state_rate * self.sim.dt)))
        self._diag_every = max(1, round(1.0 / self.sim.dt))
        reliable = QoSProfile(depth=10)
        self._pub_clock = self.create_publisher(ClockMsg, '/clock', reliable)
        self._pub_mocap = self.create_lifecycle_publisher(SegmentEndpoints, 'mocap/endpoints',
                                                          qos_profile_sensor_data)
        self._pub_diag = self.create_lifecycle_publisher(DiagnosticArray, '/diagnostics', reliable)
        try:
            made = backend.configure(self, self.sim, scene, reliable)
        except ValueError as exc:
            return self.configure_failed(f'refusing scene {self.config.scene!r}: {exc}')
        self._entities = [self._pub_clock, self._pub_mocap, self._pub_diag, *made]
        self._ls = LockstepChain(self.config.lockstep_timeout)
        if self._lockstep:
            self._entities += [
                self.create_subscription(ArmState, 'arm/reference',
                                         lambda m: self._on_answer(self._ls.loop, m), reliable),
                self.create_subscription(ArmState, 'arm/state',
                                         lambda m: self._on_answer(self._ls.estimator, m), reliable)]
        self._timer = self.create_timer(self._pacer.timer_period, self._tick, clock=self._steady)
        self._timer.cancel()
        self._ls_timer = self.create_timer(self.config.lockstep_timeout, self._on_lockstep_timeout,
                                           clock=self._steady)
        self._ls_timer.cancel()
        self._wall_started = time.perf_counter()
        self._stepping_wall = 0.0
        self._frames = 0
        self._publish_clock()
        # the scene's objects for viewers (arm_visualizer passes them on in arm/markers)
        markers, skipped = scene_markers(scene.objects)
        self._pub_scene = self.create_publisher(MarkerArray, 'scene/markers', ECHO_QOS)
        self._pub_scene.publish(markers)
        self._entities.append(self._pub_scene)
        if skipped:
            self.get_logger().warning(f'scene/markers: objects of type {sorted(set(skipped))} are not drawn')
        self.get_logger().info(
            f'scene {scene.name!r}: {scene.arm.n_segments} segments, mechanics '
            f'{scene.mechanics.mode}, pneumatics {scene.pneumatics.mode}, physics '
            f'{scene.time.physics_rate:g} Hz, mocap {scene.mocap.rate:g} Hz, '
            f'real_time_factor {rtf:g}, seed {scene.seed}, actuators {kind}')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start the clock: the stepping timer runs; the back-end lifts latched stops."""
        self._backend.activate()
        self._active = True
        self._pacer.restart()
        self._epoch.anchor(self.sim.time)
        self._timer.reset()
        self.get_logger().info('active: simulating' + self._backend.description)
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Motors off and pause."""
        self.make_safe()
        self._backend.deactivate()
        return super().on_deactivate(state)

    def make_safe(self) -> None:
        """Pause, every motor the back-end owns off (external actuators: the drivers own them)."""
        self._active = False
        for t in (self._timer, self._ls_timer):
            if t is not None:
                t.cancel()
        self._backend.make_safe()

    def release(self) -> None:
        self._active = False
        self._backend.release()
        for t in (self._timer, self._ls_timer):
            if t is not None:
                t.cancel()
                self.destroy_timer(t)
        self._timer = self._ls_timer = None
        for e in self._entities:
            if hasattr(e, 'topic_name') and hasattr(e, 'publish'):
                self.destroy_publisher(e)
            elif isinstance(e, rclpy.subscription.Subscription):
                self.destroy_subscription(e)
            else:
                self.destroy_service(e)
        self._entities = []
        self.sim = None

    # -- stepping -----------------------------------------------------------------------------
    def _tick(self) -> None:
        if not self._active or self.sim is None or not self.context.ok():
            return
        if self._lockstep and self._ls.waiting() and not self._ls.expired(time.perf_counter()):
            self._pause_for_answer()
            return
        sim = self.sim
        n, lagging = self._pacer.steps_due(time.perf_counter(), sim.time)
        if n <= 0:
            return
        if lagging:
            self.get_logger().warning('physics slower than real_time_factor asks: sim time lags')
        backend = self._backend
        t0 = time.perf_counter()
        for _ in range(n):
            frames = sim.step(1)
            backend.after_step()
            for f in frames:
                self._publish_clock()
                self._publish_frame(f)
            if sim.k % self._state_every == 0 and backend.publishes_state:
                self._publish_clock()
                backend.publish_state(time_from_seconds(self._epoch.offset + sim.time))
            if sim.k % self._diag_every == 0:
                self._publish_diagnostics()
            if self._lockstep and self._ls.waiting():
                break    # a loop is running: its answer to this frame first
        self._stepping_wall += time.perf_counter() - t0
        if self._lockstep and self._ls.waiting():
            self._pause_for_answer()

    def _pause_for_answer(self) -> None:
        """Lockstep: stop the stepping timer until the answer (``_on_answer``) or the timeout."""
        self._timer.cancel()
        if self._ls_timer.is_canceled():
            self._ls_timer.reset()

    def _resume(self) -> None:
        self._ls_timer.cancel()
        if self._active and self._timer is not None:
            self._timer.reset()
            self._tick()

    def _on_lockstep_timeout(self) -> None:
        self._ls_timer.cancel()
        if self._ls.waiting() and not self._ls.expired(time.perf_counter()):
            self._ls_timer.reset()      # answer not yet late (the timer restarted meanwhile)
            return
        self._resume()

    def _on_answer(self, link: Lockstep, msg: ArmState) -> None:
        """Lockstep: the loop's (or the estimator's) answer to the frame it is stamped with."""
        if self.sim is None or not self._active:
            return
        try:
            stamp_ns = ns_from_time(msg.header.stamp)
        except StampOutOfRange:
            return                      # no frame's stamp: it answers nothing
        paused = not self._ls_timer.is_canceled()
        if self._ls.answer(link, stamp_ns, time.perf_counter()) and paused:
            self._resume()

    # -- outputs ------------------------------------------------------------------------------
    def _publish_clock(self) -> None:
        self._pub_clock.publish(ClockMsg(clock=time_from_seconds(self._epoch.offset + self.sim.time)))

    def _publish_frame(self, f) -> None:
        m = SegmentEndpoints()
        m.header.stamp = time_from_seconds(self._epoch.offset + f.stamp)
        m.header.frame_id = self.config.frame_id
        m.endpoints = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in f.endpoints]
        m.valid = [bool(v) for v in f.valid]
        self._frames += 1
        m.frame_number = self._frames
        self._pub_mocap.publish(m)
        if self._lockstep:
            self._ls.published(ns_from_time(m.header.stamp), time.perf_counter())

    def _publish_diagnostics(self) -> None:
        sim = self.sim
        wall = time.perf_counter() - self._wall_started
        over = int(np.sum(sim.over_max_fill()))
        if over:
            level, message = DiagnosticStatus.WARN, f'{over} channel(s) beyond channel_max_volume'
        else:
            level, message = self._backend.status()
        cyl = diagnostics.status(f'{self.get_name()}: cylinders', level, message,
                                 {**self._backend.counts(), 'over_max_fill': over,
                                  'max_fill_ratio': f'{float(np.max(sim.peak_fill_ratio())):.4f}'}, hardware_id='sim')
        values = {'sim_time': f'{sim.time:.3f}', 'wall_time': f'{wall:.3f}',
                  'real_time_factor_requested': f'{self._pacer.rtf:g}',
                  'real_time_factor_physics': f'{sim.time / self._stepping_wall:.1f}' if self._stepping_wall else 'inf',
                  'mocap_markers_dropped': sim.mocap.frames_dropped_markers}
        if self._lockstep:
            ls = self._ls
            values.update(lockstep_engaged=ls.engaged, lockstep_frames_answered=ls.loop.answered,
                          lockstep_states_answered=ls.estimator.answered, lockstep_timeouts=ls.timeouts)
        level, message = DiagnosticStatus.OK, f'scene {self.scene.name}'
        lag = self._epoch.lag(sim.time)
        if lag is not None:
            values['lag_behind_wall_clock'] = f'{lag:.3f}'
            if lag > 0.5:
                level, message = DiagnosticStatus.WARN, f'physics {lag:.1f} s behind the wall clock'
        simst = diagnostics.status(f'{self.get_name()}: simulator', level, message, values, hardware_id='sim')
        self._pub_diag.publish(diagnostics.array(self, [cyl, simst],
                                                 stamp=time_from_seconds(self._epoch.offset + sim.time)))


def make_node(**node_kwargs) -> SimHardware:
    """A :class:`SimHardware` (kwargs to the Node constructor), for composition by bringup.

    All callbacks are short and non-blocking; a single-threaded executor is enough (``main``
    uses rclpy's EventsExecutor, :func:`softarm_ros.executors.events_executor`).
    """
    return SimHardware(**node_kwargs)


def main(args=None) -> int:
    return run(make_node, NODE_NAME, events_executor, args)


if __name__ == '__main__':
    raise SystemExit(main())
