"""``sim_hardware``: the simulated arm, drop-in for ``mocap_endpoints`` + ``jrk_driver`` + ``rotary_stage``.

Same names as the hardware (ARCHITECTURE.md): subscribes ``cylinders/command``; publishes
``cylinders/state``, ``stage/state``, ``mocap/endpoints`` (sensor-data QoS), ``/diagnostics`` and
``/clock``, and the scene's objects once per configure on ``scene/markers`` (latched,
:mod:`softarm_sim.scene_markers`); serves the ``stage/rotate`` action and the latched ``cylinders/stop`` / ``stage/stop``
with ``cylinders/enable`` / ``stage/enable`` services. The physics is
:class:`softarm_sim.models.simulator.Simulator` (no rclpy there).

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

import math
import time
from dataclasses import dataclass

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Point
from rclpy.action import CancelResponse, GoalResponse
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from softarm_msgs.action import RotateStage
from softarm_msgs.msg import ArmState, CylinderCommand, CylinderState, SegmentEndpoints, StageState
from softarm_ros import diagnostics
from softarm_ros.actions import ECHO_QOS, ActionServer, end_goal
from softarm_ros.executors import events_executor
from softarm_ros.lifecycle import ManagedNode
from softarm_ros.node import run
from softarm_ros.params import declare, param, read
from softarm_ros.safety import StopLatch, serve_stop
from softarm_ros.stamps import StampOutOfRange, ns_from_time, time_from_seconds
from visualization_msgs.msg import MarkerArray

from softarm_sim.models.scene import Scene, SceneError, load_scene
from softarm_sim.scene_markers import scene_markers
from softarm_sim.models.simulator import Simulator

NODE_NAME = 'sim_hardware'

#: Jrk G2 error bits used in ``CylinderState.error_flags``.
JRK_AWAITING_COMMAND = 1 << 0
JRK_SERIAL_TIMEOUT = 1 << 12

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
                           choices=('internal', 'external'))
    lockstep: bool = param(False, 'after each mocap frame wait for the answer stamped with it: the '
                                  "controller's arm/reference while a loop runs, else the estimator's arm/state")
    lockstep_timeout: float = param(0.25, 'wall s to wait for an answer before running on', range=(1e-3, 60.0))


class _Lockstep:
    """Lockstep bookkeeping (no ROS): the recent frames, which were answered, whether to wait.

    A frame is answered when the link this tracks (the control loop's ``arm/reference`` or the
    estimator's ``arm/state``) publishes a message stamped with the frame's capture stamp.
    Engaged once two answers came within ``timeout`` (wall s) of each other (the link is
    running, even if it was answering frames far behind the newest); then the
    newest frame must be answered before the simulator steps on, or ``timeout`` pass, which
    lets go again.
    """

    def __init__(self, timeout: float, history: int = 4096) -> None:
        self.timeout = timeout
        self._frames: dict[int, bool] = {}     # capture stamp (ns) -> answered, oldest first
        self._history = history
        self._latest: int | None = None
        self._sent_at = 0.0
        self._last_answer = -math.inf
        self.engaged = False
        self.answered = 0                       # frames answered
        self.timeouts = 0                       # waits given up

    def published(self, stamp_ns: int, wall: float) -> None:
        """A frame with capture stamp ``stamp_ns`` went out at wall time ``wall``."""
        self._frames[stamp_ns] = False
        if len(self._frames) > self._history:
            del self._frames[next(iter(self._frames))]
        self._latest, self._sent_at = stamp_ns, wall

    def answer(self, stamp_ns: int, wall: float) -> bool:
        """An answer stamped ``stamp_ns`` arrived at ``wall``; True if it answers the newest frame."""
        if self._frames.get(stamp_ns, True):    # not a recent frame's stamp, or answered already
            return False
        self._frames[stamp_ns] = True
        self.answered += 1
        if wall - self._last_answer <= self.timeout:
            self.engaged = True
        self._last_answer = wall
        return stamp_ns == self._latest

    def waiting(self) -> bool:
        """Whether the simulator must wait for the newest frame's answer."""
        return self.engaged and self._latest is not None and not self._frames[self._latest]

    def expired(self, wall: float) -> bool:
        """Give up waiting if the answer is ``timeout`` late; True if it was."""
        if self.waiting() and wall - self._sent_at >= self.timeout:
            self.engaged = False
            self.timeouts += 1
            return True
        return False


class _LockstepChain:
    """Lockstep on the last link of the chain that answers: the control loop (``arm/reference``)
    while one runs, else the state estimator (``arm/state``), so that between goals an unpaced
    simulator does not outrun the estimator either (the next goal would find only stale states)."""

    def __init__(self, timeout: float) -> None:
        self.loop = _Lockstep(timeout)
        self.estimator = _Lockstep(timeout)

    def _active(self) -> _Lockstep:
        return self.loop if self.loop.engaged else self.estimator

    @property
    def engaged(self) -> str:
        return 'loop' if self.loop.engaged else 'estimator' if self.estimator.engaged else 'none'

    def published(self, stamp_ns: int, wall: float) -> None:
        self.loop.published(stamp_ns, wall)
        self.estimator.published(stamp_ns, wall)

    def answer(self, link: _Lockstep, stamp_ns: int, wall: float) -> bool:
        """``link`` answered ``stamp_ns``; True if that releases the newest frame."""
        return link.answer(stamp_ns, wall) and link is self._active()

    def waiting(self) -> bool:
        return self._active().waiting()

    def expired(self, wall: float) -> bool:
        return self._active().expired(wall)


class SimHardware(ManagedNode):
    """Lifecycle node wrapping the :class:`Simulator`; see the module docstring.

    ``configure`` loads the scene (a malformed scene fails the transition, naming the field) and
    makes publishers, subscription, services, action and the stepping timer; ``activate`` starts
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
        self._active = False
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._goal = None          # (goal_handle, Future) of the running stage/rotate goal
        self._action = None
        self._external = False
        self._epoch = 0.0          # added to sim time in every stamp (external: system time at t = 0)
        self._system = Clock(clock_type=ClockType.SYSTEM_TIME)
        self._ext_counts = {'cylinder_states': 0, 'stage_states': 0, 'refused_cylinder_states': 0}
        self._cyl_latch, self._stage_latch = StopLatch(), StopLatch()
        self._input_counts = {'ignored_inactive': 0, 'refused_stopped': 0, 'goals_refused': 0}
        self.start_autostart()

    # -- lifecycle ----------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Read parameters, load and validate the scene, build the simulator and the ROS side."""
        try:
            self.config = read(self, SimHardwareConfig)
        except ValueError as exc:
            return self.configure_failed(str(exc))
        self._external = self.config.actuators == 'external'
        try:
            scene = load_scene(self.config.scene)
        except SceneError as exc:
            return self.configure_failed(f'refusing scene {self.config.scene!r}: {exc}')
        if self.config.seed >= 0:
            scene = scene.with_(seed=self.config.seed)
        self.scene = scene
        self.sim = Simulator(scene, compile='background')
        rtf = scene.time.real_time_factor if self.config.real_time_factor < 0 else self.config.real_time_factor
        if self._external:
            if self.config.real_time_factor >= 0 and self.config.real_time_factor != 1.0:
                self.get_logger().warning(f'actuators external: real_time_factor {rtf:g} ignored, '
                                          'running at real time (the emulators run on the wall clock)')
            rtf = 1.0
            self._anchor_epoch()
        else:
            self._epoch = 0.0
        self._rtf = rtf
        mocap_period = self.sim.mocap_every * self.sim.dt
        self._frame_steps = self.sim.mocap_every
        self._state_every = max(1, round(1.0 / (scene.time.state_rate * self.sim.dt)))
        self._diag_every = max(1, round(1.0 / self.sim.dt))
        reliable = QoSProfile(depth=10)
        self._pub_clock = self.create_publisher(ClockMsg, '/clock', reliable)
        self._pub_mocap = self.create_lifecycle_publisher(SegmentEndpoints, 'mocap/endpoints',
                                                          qos_profile_sensor_data)
        self._pub_diag = self.create_lifecycle_publisher(DiagnosticArray, '/diagnostics', reliable)
        if self._external:
            self._ext_counts = dict.fromkeys(self._ext_counts, 0)
            self._sub_cyl_state = self.create_subscription(CylinderState, 'cylinders/state',
                                                           self._on_cylinder_state, reliable)
            self._sub_stage_state = self.create_subscription(StageState, 'stage/state',
                                                             self._on_stage_state, reliable)
            self._entities = [self._pub_clock, self._pub_mocap, self._pub_diag,
                              self._sub_cyl_state, self._sub_stage_state]
        else:
            self._pub_cyl = self.create_lifecycle_publisher(CylinderState, 'cylinders/state', reliable)
            self._pub_stage = self.create_lifecycle_publisher(StageState, 'stage/state', reliable)
            self._sub_cmd = self.create_subscription(CylinderCommand, 'cylinders/command', self._on_command,
                                                     reliable)
            services = (serve_stop(self, 'cylinders', self._cyl_latch, self._stop_cylinders_now)
                        + serve_stop(self, 'stage', self._stage_latch, self._stop_stage_now))
            # every goal accepted: _execute_rotate refuses one that cannot run, saying why
            self._action = ActionServer(self, RotateStage, 'stage/rotate', self._execute_rotate,
                                        goal_callback=lambda _: GoalResponse.ACCEPT,
                                        cancel_callback=lambda _: CancelResponse.ACCEPT)
            self._entities = [self._pub_clock, self._pub_mocap, self._pub_cyl, self._pub_stage,
                              self._pub_diag, self._sub_cmd, *services]
            if self.config.lockstep:
                self._entities += [
                    self.create_subscription(ArmState, 'arm/reference',
                                             lambda m: self._on_answer(self._ls.loop, m), reliable),
                    self.create_subscription(ArmState, 'arm/state',
                                             lambda m: self._on_answer(self._ls.estimator, m), reliable)]
        period = 0.0 if rtf == 0.0 else mocap_period / rtf
        self._timer = self.create_timer(period, self._tick, clock=self._steady)
        self._timer.cancel()
        self._lockstep = self.config.lockstep and not self._external
        if self.config.lockstep and self._external:
            self.get_logger().warning('lockstep ignored: actuators external run on the wall clock')
        self._ls = _LockstepChain(self.config.lockstep_timeout)
        self._ls_timer = self.create_timer(self.config.lockstep_timeout, self._on_lockstep_timeout,
                                           clock=self._steady)
        self._ls_timer.cancel()
        self._wall0 = None
        self._sim0 = 0.0
        self._lag_warned = False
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
            f'real_time_factor {rtf:g}, seed {scene.seed}, actuators {self.config.actuators}')
        return TransitionCallbackReturn.SUCCESS

    def _anchor_epoch(self) -> None:
        """External actuators: stamps on the system clock, sim time ``sim.time`` = now."""
        sim_t = self.sim.time if self.sim is not None else 0.0
        self._epoch = self._system.now().nanoseconds * 1e-9 - sim_t

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start the clock: the stepping timer runs; lifts latched stops (deactivate → activate)."""
        self._cyl_latch.enable()
        self._stage_latch.enable()
        self._active = True
        self._wall0 = None
        if self._external:
            self._anchor_epoch()
        self._timer.reset()
        self.get_logger().info('active: simulating' + (' (actuators external)' if self._external else ''))
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Motors off and pause."""
        self.make_safe()
        self._finish_goal(False, 'deactivated')
        return super().on_deactivate(state)

    def make_safe(self) -> None:
        """Pause, every simulated motor off (external actuators: the drivers own the motors)."""
        self._active = False
        for t in (self._timer, getattr(self, '_ls_timer', None)):
            if t is not None:
                t.cancel()
        if self.sim is not None and not self._external:
            self.sim.stop_cylinders()
            self.sim.stop_stage()

    def release(self) -> None:
        self._active = False
        self._finish_goal(False, 'shutting down')
        if self._timer is not None:
            self._timer.cancel()
            self.destroy_timer(self._timer)
            self._timer = None
        if getattr(self, '_ls_timer', None) is not None:
            self._ls_timer.cancel()
            self.destroy_timer(self._ls_timer)
            self._ls_timer = None
        if getattr(self, '_action', None) is not None:
            self._action.destroy()
            self._action = None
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
        if self._rtf == 0.0:
            n = self._frame_steps
        else:
            now = time.perf_counter()
            if self._wall0 is None:
                self._wall0, self._sim0 = now, sim.time
            target = self._sim0 + (now - self._wall0) * self._rtf
            n = int((target - sim.time) / sim.dt)
            n = min(n, 10 * self._frame_steps)     # bounded work per tick: stay responsive
            if n <= 0:
                return
            if target - sim.time > 0.5 * self._rtf and not self._lag_warned and not self._lockstep:
                self._lag_warned = True
                self.get_logger().warning('physics slower than real_time_factor asks: sim time lags')
            if target - sim.time > 2.0 * self._rtf:   # do not try to catch up forever
                self._wall0, self._sim0 = now, sim.time
        t0 = time.perf_counter()
        for _ in range(n):
            frames = sim.step(1)
            for f in frames:
                self._publish_clock()
                self._publish_frame(f)
            if sim.k % self._state_every == 0 and not self._external:
                self._publish_clock()
                self._publish_state()
                self._update_goal()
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

    def _publish_clock(self) -> None:
        self._pub_clock.publish(ClockMsg(clock=time_from_seconds(self._epoch + self.sim.time)))

    def _publish_frame(self, f) -> None:
        m = SegmentEndpoints()
        m.header.stamp = time_from_seconds(self._epoch + f.stamp)
        m.header.frame_id = self.config.frame_id
        m.endpoints = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in f.endpoints]
        m.valid = [bool(v) for v in f.valid]
        self._frames += 1
        m.frame_number = self._frames
        self._pub_mocap.publish(m)
        if self._lockstep:
            self._ls.published(ns_from_time(m.header.stamp), time.perf_counter())

    def _publish_state(self) -> None:
        sim = self.sim
        stamp = time_from_seconds(sim.time)
        c = CylinderState()
        c.header.stamp = stamp
        c.position = sim.cylinders.x.tolist()
        c.target = sim.cylinders.target.tolist()
        c.current = sim.cylinder_current().tolist()
        flags = np.zeros(sim.spec.n_channels, dtype=int)
        if sim._timed_out:  # noqa: SLF001 - the simulator's own state, read-only
            flags |= JRK_SERIAL_TIMEOUT
        flags |= np.where(sim.cylinders.enabled, 0, JRK_AWAITING_COMMAND)
        c.error_flags = [int(v) for v in flags]
        c.connected = [True] * sim.spec.n_channels
        c.stopped = self._cyl_latch.stopped
        self._pub_cyl.publish(c)
        s = StageState()
        s.header.stamp = stamp
        s.angle = float(sim.stage.angle)
        s.velocity = float(sim.stage.velocity)
        s.moving = bool(sim.stage.moving)
        s.error_status = 0 if sim.stage.enabled else 1   # Tic "intentionally de-energized"
        s.target = float(sim.stage.target)
        s.stopped = self._stage_latch.stopped
        s.min_angle, s.max_angle = self.scene.stage.min_angle, self.scene.stage.max_angle
        self._pub_stage.publish(s)

    def _publish_diagnostics(self) -> None:
        sim = self.sim
        wall = time.perf_counter() - self._wall_started
        cnt = sim.counters.as_dict()
        bad = cnt['refused_length'] + cnt['refused_non_finite'] + cnt['clamped']
        over = int(np.sum(sim.over_max_fill()))
        if self._external:
            cnt = dict(self._ext_counts)
            bad = cnt['refused_cylinder_states']
        else:
            cnt.update(self._input_counts)
            cnt.update({f'cylinders_{k}': v for k, v in self._cyl_latch.counts().items()})
            cnt.update({f'stage_{k}': v for k, v in self._stage_latch.counts().items()})
        if over:
            level, message = DiagnosticStatus.WARN, f'{over} channel(s) beyond channel_max_volume'
        elif self._external and not cnt['cylinder_states']:
            level, message = DiagnosticStatus.WARN, 'actuators external: no cylinders/state yet'
        elif self._external and bad:
            level, message = DiagnosticStatus.WARN, f'{bad} cylinders/state message(s) refused'
        elif self._external:
            level, message = DiagnosticStatus.OK, 'actuators external: pistons from cylinders/state'
        elif self._cyl_latch.stopped or self._stage_latch.stopped:
            which = ' and '.join(n for n, latch in (('cylinders', self._cyl_latch), ('stage', self._stage_latch))
                                 if latch.stopped)
            level, message = DiagnosticStatus.WARN, f'stopped (latched): {which}, until */enable'
        elif sim._timed_out:  # noqa: SLF001
            level, message = DiagnosticStatus.WARN, 'command timeout: holding'
        elif bad:
            level, message = DiagnosticStatus.WARN, f'{bad} bad command(s) so far'
        else:
            level, message = DiagnosticStatus.OK, 'ok'
        cyl = diagnostics.status(f'{self.get_name()}: cylinders', level, message,
                                 {**cnt, 'over_max_fill': over,
                                  'max_fill_ratio': f'{float(np.max(sim.peak_fill_ratio())):.4f}'}, hardware_id='sim')
        values = {'sim_time': f'{sim.time:.3f}', 'wall_time': f'{wall:.3f}',
                  'real_time_factor_requested': f'{self._rtf:g}',
                  'real_time_factor_physics': f'{sim.time / self._stepping_wall:.1f}' if self._stepping_wall else 'inf',
                  'mocap_markers_dropped': sim.mocap.frames_dropped_markers}
        if self._lockstep:
            ls = self._ls
            values.update(lockstep_engaged=ls.engaged, lockstep_frames_answered=ls.loop.answered,
                          lockstep_states_answered=ls.estimator.answered,
                          lockstep_timeouts=ls.loop.timeouts + ls.estimator.timeouts)
        level, message = DiagnosticStatus.OK, f'scene {self.scene.name}'
        if self._external:
            lag = self._system.now().nanoseconds * 1e-9 - (self._epoch + sim.time)
            values['lag_behind_wall_clock'] = f'{lag:.3f}'
            if lag > 0.5:
                level, message = DiagnosticStatus.WARN, f'physics {lag:.1f} s behind the wall clock'
        simst = diagnostics.status(f'{self.get_name()}: simulator', level, message, values, hardware_id='sim')
        self._pub_diag.publish(diagnostics.array(self, [cyl, simst],
                                                 stamp=time_from_seconds(self._epoch + sim.time)))

    # -- inputs -------------------------------------------------------------------------------
    def _on_cylinder_state(self, msg: CylinderState) -> None:
        """External actuators: the measured piston displacements (NaN = keep the last)."""
        if self.sim is None or not self._active:
            return
        if self.sim.set_actuators(pistons=msg.position):
            self._ext_counts['cylinder_states'] += 1
        else:
            self._ext_counts['refused_cylinder_states'] += 1
            self.get_logger().warning(f'cylinders/state: expected {self.sim.spec.n_channels} positions, '
                                      f'got {len(msg.position)}', throttle_duration_sec=2.0)

    def _on_stage_state(self, msg: StageState) -> None:
        """External actuators: the measured stage angle γ."""
        if self.sim is None or not self._active:
            return
        self.sim.set_actuators(gamma=float(msg.angle))
        self._ext_counts['stage_states'] += 1

    def _on_command(self, msg: CylinderCommand) -> None:
        if self.sim is None or not self._active:
            self._input_counts['ignored_inactive'] += 1
            return
        if not self._cyl_latch.admit():
            self._input_counts['refused_stopped'] += 1
            self.get_logger().warning('cylinders/command refused: stopped (latched) until cylinders/enable',
                                      throttle_duration_sec=1.0)
            return
        res = self.sim.command(msg.position)
        if not res.accepted or res.reason:
            self.get_logger().warning(f'cylinders/command: {res.reason}', throttle_duration_sec=2.0)

    def _on_answer(self, link: _Lockstep, msg: ArmState) -> None:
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

    def _stop_cylinders_now(self) -> tuple[bool, str]:
        """``cylinders/stop`` (the latch is already set): every simulated Jrk off now."""
        if self.sim is None:
            return False, 'not configured'
        self.sim.stop_cylinders()
        return True, 'all cylinder motors off'

    def _stop_stage_now(self) -> tuple[bool, str]:
        """``stage/stop`` (the latch is already set): the stage motor off now, the goal ended."""
        if self.sim is None:
            return False, 'not configured'
        self.sim.stop_stage()
        self._finish_goal(False, 'stopped (stage/stop)')
        return True, 'stage motor off'

    def _refusal(self, angle: float) -> str:
        """Why a stage/rotate goal of ``angle`` (rad) cannot run now ('' if it can)."""
        if not self._active or self.sim is None:
            return 'not active'
        if self._stage_latch.stopped:
            return 'stopped: stage/stop is latched until stage/enable'
        if not math.isfinite(angle):
            return f'non-finite angle {angle}'
        lo, hi = self.scene.stage.min_angle, self.scene.stage.max_angle
        if not lo <= angle <= hi:
            return (f'angle {angle:.6g} rad outside [min_angle, max_angle] = [{lo:.6g}, {hi:.6g}] rad '
                    '(the tubing through the stage must not wind up)')
        return ''

    def _execute_rotate(self, goal_handle) -> RotateStage.Result | Future:
        """Start the turn; the future of its result, completed by :meth:`_finish_goal` (the
        simulator reached the angle, a cancel, a new goal, a stop). One that cannot run: aborted,
        its result at once."""
        why = self._refusal(goal_handle.request.angle)
        if why:
            self._input_counts['goals_refused'] += 1
            self.get_logger().warning(f'stage/rotate goal refused: {why}')
            goal_handle.abort()
            return RotateStage.Result(success=False, message=why,
                                      angle=float(self.sim.stage.angle) if self.sim else math.nan)
        self._finish_goal(False, 'preempted by a new goal')
        done = Future()
        self._goal = (goal_handle, done)
        self.sim.rotate_stage(goal_handle.request.angle)
        return done

    def _update_goal(self) -> None:
        if self._goal is None:
            return
        gh, _ = self._goal
        st = self.sim.stage
        if gh.is_cancel_requested:
            st.set_target(st.angle)
            self._finish_goal(False, 'canceled')
            return
        gh.publish_feedback(RotateStage.Feedback(angle=float(st.angle)))
        if not st.moving:
            self._finish_goal(True, 'reached')

    def _finish_goal(self, success: bool, message: str) -> None:
        """End the running ``stage/rotate`` goal, if any: its terminal state, then its result."""
        if self._goal is None:
            return
        gh, fut = self._goal
        self._goal = None
        r = RotateStage.Result(success=success, message=message,
                               angle=float(self.sim.stage.angle) if self.sim else math.nan)
        end_goal(gh, success)
        fut.set_result(r)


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
