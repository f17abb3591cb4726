"""The experiment runner: one graph per session, one bag, every trial through the commander.

:func:`run_experiment` executes an :class:`~softarm_control.experiments.definitions.ExperimentSpec`
of any kind (shape, sine, positioning) the same way:

- the simulated graph is brought up by :func:`softarm_control.bringup.launch_graph` on a private
  ROS network (``softarm_control.bringup.ros_network``: a free domain and localhost discovery
  unless ``ROS_DOMAIN_ID`` / ``ROS_AUTOMATIC_DISCOVERY_RANGE`` are set; the runner's own rclpy
  context joins the same one), once per *session*: the trials that need the same controller
  configuration and scene (a positioning trial needs its own: the simulator reads the ball's
  place at configure). With ``--attach`` the graph that is running is used instead (the
  hardware, or a ``softarm_bringup`` whose printed ``export`` line this shell has run);
- one bag (``DIR/bag``, rosbag2 MCAP) is recorded by the ``recorder`` in a process of its own
  (:class:`RecorderProcess`), beside the runner's progress on ``experiment/events``;
- the arm is driven through :class:`~softarm_control.commander.SoftArmCommander` (``arm/shape``
  for the shape and sine trials, ``arm/move_to_point`` for positioning) and returned to hanging
  straight between shape trials on one graph;
- a trial starts only once the loop can close: the action servers are up, ``arm/state`` has
  arrived steadily for :data:`STEADY_WINDOW` s (no gap over :data:`STEADY_MAX_GAP` s) and the
  configuration controller says on ``/diagnostics`` that it takes those states;
- the runner keeps the graph's clock: sim time in simulation and, attached, whatever clock the
  ``arm/state`` stamps are on (a simulated graph's /clock is followed; the stamps decide, not
  whether /clock's publisher has been discovered yet), so that the events and the bag's stamps
  cut the same windows;
- the terminal: a progress bar on its own last line; every other line of the run (the bringup's,
  rclpy's log lines, the per-trial lines) is written above it
  (:class:`~softarm_control.experiments.terminal.ProgressLine`);
- then everything is computed **from the bag** by :func:`~softarm_control.experiments.report.write_report`
  (what ``softarm_experiment report`` runs on any bag).
"""
from __future__ import annotations

import json
import math
import os
import signal
import sys
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus

from softarm_control.experiments.definitions import ExperimentSpec, PositioningTarget, make_spec
from softarm_control.experiments.positioning import judge, scene_with_ball

EVENTS = 'experiment/events'
RETURN_VELOCITY = 15.0
"""κ̇_max for the return to hanging straight between trials, 1/(m s) (5x the controller's default).

The return is not measured: it only has to end straight and settled, which the controller's
success (within tolerance for its ``settle_time``) already says; the pistons' own rate limit
bounds how fast the arm really moves. The paper gives no speed for it."""
RETURN_ACCELERATION = 30.0
"""κ̈_max for the return, 1/(m s²)."""
KNOWN_SCENES = ('kinematic', 'hanging', 'sine_tracking', 'ball')
GRAPH_NODES = ('softarm_sim/sim_hardware', 'softarm_perception/state_estimator',
               'softarm_control/configuration_controller', 'softarm_control/arm_visualizer')
"""What the shape and sine experiments need of the sim graph (no positioner: it would only take
CPU); the visualizer so that every bag holds ``arm/markers``."""
POSITIONING_NODES = GRAPH_NODES + ('softarm_control/positioner',)
STEADY_WINDOW = 1.0
"""s of graph time over which ``arm/state`` must have arrived steadily before a trial starts."""
STEADY_MAX_GAP = 0.1
"""Longest gap between two ``arm/state`` that counts as steady, s of graph time (the
controller's ``stale_timeout`` is 0.5 s)."""
SIM_CLOCK_BEFORE = 1e9
"""Stamps below this (s, 2001-09-09 as Unix time) are on a simulated clock, which starts at 0."""
TRIAL_TIMEOUT = {'shape': 60.0, 'sine': 60.0, 'positioning': 400.0}
"""Default ``--trial-timeout``: s of graph time per goal (shape, sine); s of wall time per
positioning trial (several re-planned moves and a turn of the stage)."""
READY_TIMEOUT = {'shape': 90.0, 'sine': 90.0, 'positioning': 120.0}
"""s of wall time to wait for a session's graph."""


class GraphNotReady(RuntimeError):
    """A session's graph did not come up (servers, states, recorder, controller); says what is missing."""


def installed_scenes() -> dict[str, Path]:
    """Scene name → file, from ``share/softarm_sim/scenes/*.yaml`` (empty if not installed)."""
    from softarm_ros.paths import share_dir

    share = share_dir('softarm_sim')
    if share is None or not (share / 'scenes').is_dir():
        return {}
    return {p.stem: p for p in sorted((share / 'scenes').glob('*.yaml'))}


def scene_file(scene: str) -> Path:
    """The file of a scene name or path. :raises FileNotFoundError: if there is none."""
    if Path(scene).suffix in ('.yaml', '.yml'):
        return Path(scene)
    path = installed_scenes().get(scene)
    if path is None:
        raise FileNotFoundError(f'scene {scene!r} is not installed')
    return path


@dataclass
class RunOptions:
    """What ``softarm_experiment NAME`` was asked to do."""

    name: str
    trials: int | None
    seed: int | None
    scene: str | None
    """Scene name or file (None when attached)."""
    out: Path
    attach: bool
    real_time_factor: float = -1.0
    """sim_hardware's ``real_time_factor`` (sim s per wall s; 0 = as fast as possible; < 0 = the scene's)."""
    trial_timeout: float | None = None
    """See :data:`TRIAL_TIMEOUT` (None = its default for the experiment's kind)."""
    ready_timeout: float | None = None
    """s of wall time to wait for the graph (None = :data:`READY_TIMEOUT`'s)."""
    progress: bool = True
    duration: float | None = None
    """sine_tracking: s each condition lasts (None = the paper-like durations of ``make_spec``)."""
    conditions: tuple[str, ...] | None = None
    """sine_tracking: the conditions to run (None = all six)."""


@dataclass
class Session:
    """Trials that run on one bring-up of the graph."""

    controller: dict[str, Any]
    """configuration_controller parameters."""
    items: list[tuple[int, Any]]
    """(trial index, ShapeTrial | SineCondition | PositioningTarget)."""
    scene: str | None = None
    """Scene name or file of this session's simulator (None = the run's)."""
    log_dir: Path | None = None
    extra: dict[str, Any] = field(default_factory=dict)


class RecorderProcess:
    """The ``recorder`` node in its own process (its own interpreter, so the runner never slows it).

    It is started in its own session: a Ctrl-C in the terminal reaches the runner only, which
    then records its last events before it stops the recorder (SIGINT: index, footer, metadata).
    """

    def __init__(self, bag: Path, log_path: Path) -> None:
        import subprocess

        from softarm_control.recorder import DEFAULT_TOPICS

        self.bag, self.log_path = Path(bag), Path(log_path)
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        topics = json.dumps(list(DEFAULT_TOPICS) + [EVENTS])
        cmd = [sys.executable, '-m', 'softarm_control.recorder', '--ros-args',
               '-p', f'output:={self.bag}', '-p', f'topics:={topics}',
               '-p', 'flush_period:=1.0', '-p', 'discovery_period:=0.1']
        with open(self.log_path, 'wb') as log:
            self.proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                                         env={**os.environ, 'PYTHONUNBUFFERED': '1'})

    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self, timeout: float = 30.0) -> dict:
        """Stop the recorder (SIGINT, SIGKILL after ``timeout``); its counts from ``metadata.yaml``,
        or, when the bag was left truncated (the recorder killed), the counts read from the bag."""
        import signal
        import subprocess

        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        from softarm_control.bag import BagError, bag_report, bag_summary

        try:
            info = bag_summary(self.bag)
            contents = bag_report(self.bag)
        except (BagError, OSError) as exc:
            raise RuntimeError(f'the recorder left no bag: {exc} (see {self.log_path})') from None
        custom = info.get('custom_data') or {}
        out = {'written': int(info.get('message_count', 0)),
               'dropped': int(custom.get('softarm.dropped_messages', 0)),
               'dropped_detail': custom.get('softarm.dropped_detail', ''),
               'exit_code': self.proc.returncode, 'truncated': contents.truncated}
        if contents.truncated:   # metadata.yaml is the last flush's: count what the file holds
            out.update(written=contents.message_count, cut_bytes=contents.cut_bytes,
                       metadata_message_count=out['written'])
        return out


class ControllerReadiness:
    """Whether the configuration controller takes ``arm/state``, from its ``/diagnostics``.

    Its ``NODE: control`` status says so when one report, at level OK (no refusal in the last
    second), holds a ``last_stamp`` (the newest state it accepted) within ``stale_timeout`` of
    the report's own stamp (its clock), or when two successive reports show
    ``stamps_accepted`` grown and no new refusal. A controller that does not judge stamps
    (fixed-rate loop) counts neither: two reports with none are enough. Refusals (its clock not
    started, stamps ahead of it) keep it not ready: a goal would start on no measurement or go
    stale at once.
    """

    def __init__(self, stale_timeout: float = 0.5) -> None:
        self.stale_timeout = stale_timeout
        self._last: tuple[int, int] | None = None
        self.ready = False

    def on_diagnostics(self, msg) -> None:
        now = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        for st in msg.status:
            if not st.name.endswith(': control'):
                continue
            values = {kv.key: kv.value for kv in st.values}
            try:
                counts = (int(values['stamps_accepted']), int(values['stamps_refused']))
                last_stamp = float(values.get('last_stamp', 'nan'))
            except (KeyError, ValueError):
                continue
            last, self._last = self._last, counts
            recent = st.level == DiagnosticStatus.OK and now > 0.0 and abs(now - last_stamp) <= self.stale_timeout
            grew = last is not None and counts[0] > last[0] and counts[1] == last[1]
            unjudged = last is not None and counts == last == (0, 0)
            self.ready = self.ready or recent or grew or unjudged


class Runner:
    """Executes an :class:`ExperimentSpec` against a running graph; see :func:`run_experiment`."""

    def __init__(self, spec: ExperimentSpec, opts: RunOptions, context) -> None:
        from rclpy.parameter import Parameter
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String

        from softarm_control.commander import SoftArmCommander

        self.spec, self.opts, self._String = spec, opts, String
        self.trial_timeout = opts.trial_timeout or TRIAL_TIMEOUT[spec.kind]
        self.ready_timeout = opts.ready_timeout or READY_TIMEOUT[spec.kind]
        self.recorder = RecorderProcess(opts.out / 'bag', opts.out / 'logs' / 'recorder.log')
        # the metrics come from the bag: the runner itself needs only the latest arm/state
        self.arm = SoftArmCommander('softarm_experiment', context=context, track_reference=False,
                                    parameter_overrides=[Parameter('use_sim_time', value=not opts.attach)])
        self._events = self.arm.create_publisher(String, EVENTS, QoSProfile(
            depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.actions = ('arm/move_to_point',) if spec.kind == 'positioning' else ('arm/shape',)
        self.sim_time_s = 0.0
        self._session_t0: float | None = None
        self._clock_end: float | None = None  # the graph's time when the last session ended
        self.say = lambda text: print(text, flush=True)   # a line for the user (above the progress bar)

    def _recorder_ready(self) -> bool:
        if self._events.get_subscription_count() == 0:
            return False
        return any(i.node_name == 'recorder' for i in self.arm.get_subscriptions_info_by_topic('/arm/state'))

    # -------------------------------------------------------------- helpers
    def now(self) -> float:
        """The graph's time (sim time in sim mode), s."""
        return self.arm.now()

    def event(self, kind: str, **fields) -> None:
        msg = self._String()
        msg.data = json.dumps({'event': kind, 't': self.now(), 'wall': time.time(), **fields})
        self._events.publish(msg)

    def wait_sim(self, seconds: float) -> bool:
        """Let ``seconds`` of graph time pass (spinning); False if the clock stalls (wall limit)."""
        end = self.now() + seconds
        return self.arm.wait_until(lambda: self.now() >= end, timeout=max(10.0, 20.0 * seconds))

    def _follow_the_graph_clock(self) -> None:
        """Attached: run on the clock the graph's ``arm/state`` stamps are on.

        A simulated graph (stamps from 0) is followed on its ``/clock``, waiting for that
        publisher to be discovered (a graph just up may not have announced it yet).

        :raises GraphNotReady: stamps on a simulated clock but no ``/clock`` within the timeout.
        """
        from rclpy.parameter import Parameter

        st = self.arm.state()
        if st is None or st.stamp >= SIM_CLOCK_BEFORE or self.arm.get_parameter('use_sim_time').value:
            return
        if not self.arm.wait_until(lambda: self.arm.count_publishers('/clock') > 0, timeout=self.ready_timeout):
            raise GraphNotReady(f'arm/state is stamped on a simulated clock ({st.stamp:.3f} s) but nothing '
                                f'publishes /clock within {self.ready_timeout:.0f} s')
        self.arm.set_parameters([Parameter('use_sim_time', value=True)])

    def start_session(self, status) -> None:
        """Wait until the graph can run trials; see the module docstring.

        :raises GraphNotReady: saying what did not come up.
        """
        from diagnostic_msgs.msg import DiagnosticArray

        status('waiting for the graph')
        # the controller's reports are taken while everything else comes up
        readiness = ControllerReadiness()
        sub = self.arm.create_subscription(DiagnosticArray, '/diagnostics', readiness.on_diagnostics, 50)
        try:
            self._wait_graph(readiness)
        finally:
            self.arm.destroy_subscription(sub)
        self._session_t0 = self.now()

    def _wait_graph(self, readiness: ControllerReadiness) -> None:
        logs = self.opts.out / 'logs'
        if not self.arm.wait_until_ready(timeout=self.ready_timeout, actions=self.actions):
            raise GraphNotReady(f'the graph did not come up: no {" / ".join(self.actions)} server or no '
                                f'arm/state within {self.ready_timeout:.0f} s (see the logs in {logs})')
        if self.opts.attach:
            self._follow_the_graph_clock()
        ok = self.arm.wait_until(lambda: self._recorder_ready() or not self.recorder.alive(), timeout=30.0)
        if not ok or not self.recorder.alive():
            raise GraphNotReady('the recorder did not subscribe to arm/state and experiment/events '
                                f'(see {self.recorder.log_path})')
        # a new simulated graph's clock restarts at 0; until its first /clock arrives the runner's
        # still reads the previous session's end (a sine trial was timed from there and stalled)
        end = math.inf if self.opts.attach or self._clock_end is None else self._clock_end
        if not self.arm.wait_until(lambda: 0.0 < self.now() < end, timeout=30.0):
            raise GraphNotReady('the graph clock did not start (no /clock)')
        if not self.wait_steady_state(timeout=self.ready_timeout):
            raise GraphNotReady(f'arm/state did not arrive steadily (gaps under {STEADY_MAX_GAP:g} s for '
                                f'{STEADY_WINDOW:g} s of graph time) within {self.ready_timeout:.0f} s')
        if not self.arm.wait_until(lambda: readiness.ready, self.ready_timeout):
            raise GraphNotReady('the configuration controller does not take arm/state (its /diagnostics '
                                f'show no accepted stamps) within {self.ready_timeout:.0f} s (see {logs})')

    def end_session(self) -> None:
        if self._session_t0 is not None:
            self.sim_time_s += self.now() - self._session_t0
            self._session_t0 = None
            self._clock_end = self.now()

    def wait_steady_state(self, timeout: float = 15.0) -> bool:
        """Spin until the latest ``arm/state`` is valid, on the runner's clock, and the stream has
        been steady for :data:`STEADY_WINDOW` s (:meth:`SoftArmCommander.state_is_steady`).

        After the controller aborted on stale measurements, the next goal would be refused at
        once for the same reason: waiting here lets a starved estimator catch up first.
        """
        def ready():
            st = self.arm.state()
            return (st is not None and st.valid and abs(self.now() - st.stamp) <= 2 * STEADY_MAX_GAP
                    and self.arm.state_is_steady(STEADY_WINDOW, STEADY_MAX_GAP))

        return self.arm.wait_until(ready, timeout=timeout)

    def _drive(self, goal, active, timeout: float, max_velocity: float = 0.0,
               max_acceleration: float = 0.0) -> tuple[bool, str, dict]:
        from softarm_control.commander import TaskResult

        if not self.arm.shape(goal, active, max_velocity=max_velocity, max_acceleration=max_acceleration):
            return False, self.arm.task_message() or 'goal not accepted', {}
        t_end = self.now() + timeout
        wall_end = time.monotonic() + max(30.0, 20 * timeout)
        try:
            while not self.arm.is_task_complete():
                if self.now() > t_end or time.monotonic() > wall_end:
                    self.arm.cancel()
                    self.arm.wait_for_task(timeout=10.0)
                    return False, f'no result within {timeout:.0f} s; goal canceled', {}
        except KeyboardInterrupt:
            self.arm.cancel()
            raise
        r = self.arm.result_detail()
        detail = {} if r is None else {'success': r.success, 'message': r.message,
                                       'curvature_final': r.curvature_final.tolist(),
                                       'error': r.error.tolist(), 'elapsed': r.elapsed}
        res = self.arm.result()
        if res is TaskResult.SUCCEEDED:
            return True, 'reached', detail
        return False, f'{res.name.lower()}: {self.arm.task_message()}', detail

    def return_straight(self, index: int, active, status) -> bool:
        """Drive back to hanging straight (κ = 0) until the controller says it settled (one retry)."""
        status('returning to straight')
        n = len(active)
        self.event('return_start', trial=index)
        for attempt in range(2):
            self.wait_steady_state()
            ok, why, _ = self._drive([0.0] * n, list(active), self.trial_timeout,
                                     max_velocity=RETURN_VELOCITY, max_acceleration=RETURN_ACCELERATION)
            if ok:
                break
        self.event('return_end', trial=index, success=ok, reason=why)
        return ok

    # -------------------------------------------------------------- trials
    def run_trial(self, index: int, item, status) -> bool:
        """Run trial ``index`` of the spec (its kind decides how)."""
        kind = self.spec.kind
        if kind == 'shape':
            return self.shape_trial(index, item, status)
        if kind == 'sine':
            return self.sine_trial(index, item, status)
        return self.positioning_trial(index, item, status)

    def shape_trial(self, index: int, trial, status) -> bool:
        status('driving')
        self.wait_steady_state()
        self.event('trial_start', trial=index, label=trial.label, goal=list(trial.goal), active=list(trial.active))
        ok, why, detail = self._drive(list(trial.goal), list(trial.active), self.trial_timeout)
        if ok:
            status('holding')
            if not self.wait_sim(self.spec.hold):
                ok, why = False, 'graph clock stalled while holding the goal'
        self.event('trial_end', trial=index, success=ok, reason=why, result=detail)
        return ok

    def sine_trial(self, index: int, cond, status) -> bool:
        """Stream the sine reference as a sequence of ``arm/shape`` goals (every ``period`` s).

        Each goal preempts the previous one and the controller plans it from the running
        reference's position *and velocity*, so the limits can come from the sine itself:
        κ̇_max = 1.5 × its peak slope + 0.5, κ̈_max = 1.5 × its peak κ̈ + 1 (1/m, s). A goal is a
        place to stop: aimed at the sine one period ahead, every plan would brake early and
        the reference lag by the stopping distance κ̇²/(2 κ̈_max) (at most A/3 here). So
        each goal is the sine one period ahead plus its stopping distance there: the plan to
        stop at it runs along the sine until the next goal replaces it.
        """
        status(f'tracking {cond.label}')
        self.wait_steady_state()  # also: the clock is the graph's (a state is fresh by it)
        n = 4
        self.event('trial_start', trial=index, label=cond.label, goal=cond.goal_at(0.0, n),
                   active=cond.active(n), condition=cond.__dict__)
        t0 = self.now()
        period = 0.1
        vmax = 1.5 * cond.peak_rate + 0.5
        amax = 1.5 * cond.peak_acceleration + 1.0
        ok, why = True, 'tracked'
        next_t = t0
        while self.now() - t0 < cond.duration:
            self.arm.wait_until(lambda: self.now() >= next_t, timeout=30.0)
            ahead = self.now() - t0 + period
            goal = cond.goal_at(ahead, n)
            rate = float(cond.rate(ahead))
            goal[cond.segment] += rate * abs(rate) / (2.0 * amax)
            if not self.arm.shape(goal, cond.active(n), max_velocity=vmax,
                                  max_acceleration=amax, timeout=5.0):
                ok, why = False, f'goal refused at t = {ahead:.1f} s: {self.arm.task_message()}'
                break
            next_t += period
        self.arm.cancel()
        self.arm.wait_for_task(timeout=5.0)
        self.event('trial_end', trial=index, success=ok, reason=why)
        return ok

    def positioning_trial(self, index: int, target: PositioningTarget, status) -> bool:
        """``moveToObject``: the ball's centre with T_offset, until the positioner's result or
        the trial timeout (s of wall time; then the goal is cancelled). The verdict is the
        report's (:func:`~softarm_control.experiments.positioning.judge`, from the bag); the
        line printed here is the same rule on the live result."""
        status('positioning')
        self.wait_steady_state()
        self.event('trial_start', trial=index, label='', goal=list(target.target), target=list(target.target),
                   ball_center=list(target.ball_center), offset=list(target.offset))
        result: dict[str, Any] = {}
        t0 = self.now()
        if not self.arm.move_to_point(target.ball_center, offset=target.offset, timeout=30.0):
            why = self.arm.task_message()
        else:
            result['goal_id'] = self.arm.goal_id()
            wall_end = time.monotonic() + self.trial_timeout
            why = ''
            try:
                while not self.arm.is_task_complete():
                    if time.monotonic() > wall_end:
                        self.arm.cancel()
                        self.arm.wait_for_task(timeout=10.0)
                        why = 'no result within the trial timeout (canceled)'
                        break
            except KeyboardInterrupt:
                self.arm.cancel()
                raise
            r = self.arm.result_detail()
            if not why and r is not None:
                why = r.message
                result.update(success=r.success, message=r.message, reached=r.reached.tolist(),
                              distance=r.distance, iterations=r.iterations, curvature=r.curvature.tolist())
        sim_s = self.now() - t0
        self.event('trial_end', trial=index, success=bool(result.get('success')), reason=why, result=result)
        self._print_positioning(target, result, why, sim_s)
        return bool(result.get('success'))

    def _print_positioning(self, target: PositioningTarget, result: dict[str, Any], why: str, sim_s: float) -> None:
        m = self.spec.meta
        if 'reached' in result:
            v = judge(result['reached'], target.target, target.ball_center, m['ball_radius'], m['effector_radius'],
                      result['success'], m['contact_tolerance'], m['position_tolerance'])
            ok, d, sd = v.success, v.distance, v.surface_distance
        else:
            ok, d, sd = False, math.nan, math.nan
        self.say(f'[positioning]   {"success" if ok else "FAILED"}: {why}; {d * 1e3:.1f} mm from the goal, '
                 f'{sd * 1e3:.1f} mm from the ball, {sim_s:.1f} s sim, {result.get("iterations", 0)} iteration(s)')

    def close(self) -> dict:
        self.arm.spin_for(0.3)  # let the last events reach the recorder
        self.arm.destroy()
        return self.recorder.close()


def sessions(spec: ExperimentSpec, opts: RunOptions) -> list[Session]:
    """Group the trials by what their graph needs: the controller configuration (one bring-up
    each) or, for positioning, the ball's place (one bring-up per trial, its scene in its logs)."""
    if spec.kind == 'positioning':
        out = []
        for i, t in enumerate(spec.positioning_targets):
            logs = opts.out / 'logs' / f'trial{i}'
            out.append(Session(dict(spec.controller), [(i, t)], log_dir=logs))
        return out
    groups: dict[str, Session] = {}
    for i, it in enumerate(spec.items):
        ctrl = dict(spec.controller)
        if spec.kind == 'sine':
            ctrl['prefill_volume'] = it.prefill_volume
        key = json.dumps(ctrl, sort_keys=True)
        groups.setdefault(key, Session(ctrl, [], log_dir=opts.out / 'logs')).items.append((i, it))
    return list(groups.values())


def _graph(session: Session, spec: ExperimentSpec, opts: RunOptions):
    """The ``launch_graph`` context of a session on the simulated hardware."""
    from softarm_control.bringup import launch_graph

    if spec.kind == 'positioning':
        (index, target), = session.items
        session.log_dir.mkdir(parents=True, exist_ok=True)
        scene = scene_with_ball(scene_file(opts.scene), target.ball_center, session.log_dir / 'scene.yaml')
        # dynamic scenes run in lockstep with the controller: a loaded machine slows the trial
        # down instead of delaying the loop
        return launch_graph('sim', scene=str(scene), log_dir=session.log_dir, nodes=list(POSITIONING_NODES),
                            params={'sim_hardware': {'lockstep': True}})
    # lockstep: the simulator waits for the controller's answer to each mocap frame, so that a
    # loaded machine slows the run instead of feeding the closed loop stale data (ignored by a
    # sim_hardware that does not declare it)
    sim = {'real_time_factor': float(opts.real_time_factor), 'lockstep': True}
    if opts.seed is not None:
        sim['seed'] = int(opts.seed)
    return launch_graph(
        'sim', scene=opts.scene, log_dir=session.log_dir, nodes=list(GRAPH_NODES),
        # the estimator observes the plane the controller bends the arm in
        params={'configuration_controller': session.controller, 'sim_hardware': sim,
                'state_estimator': {'plane_angle': float(session.controller.get('plane_angle', 0.0))}})


def _spec(opts: RunOptions) -> ExperimentSpec:
    if opts.name != 'positioning':
        return make_spec(opts.name, opts.trials, opts.duration, opts.conditions)
    from softarm_control.experiments.positioning import ball_geometry

    return make_spec('positioning', opts.trials, seed=0 if opts.seed is None else opts.seed,
                     ball=ball_geometry(scene_file(opts.scene)))


def run_experiment(opts: RunOptions) -> int:
    """Run ``opts.name`` end to end; print the table; return the exit status (see
    :mod:`~softarm_control.experiments.cli`)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from softarm_control.bringup import BringupError, announce_network, network_from_environ, ros_network
    from softarm_control.experiments.report import positioning_line, print_result, write_report, write_summary

    wall0 = time.monotonic()
    spec = _spec(opts)
    try:
        # before this process's context: the graph's children and this context share the domain
        net = network_from_environ() if opts.attach else ros_network('sim')
    except BringupError as exc:
        print(f'softarm_experiment: {exc}', file=sys.stderr)
        return 2
    announce_network(net, lambda text: print(f'softarm_experiment: {text}', file=sys.stderr, flush=True))
    if opts.attach and not os.environ.get('ROS_DOMAIN_ID', '').strip():
        print('softarm_experiment: attach: ROS_DOMAIN_ID is not set, so this joins domain 0; a sim or '
              'emulated softarm_bringup runs on a domain of its own and prints the line to paste',
              file=sys.stderr)
    context = Context()
    # Python's own SIGINT handling (KeyboardInterrupt) lets us stop cleanly and keep the bag;
    # installed whatever this process inherited (a shell starts background jobs with SIGINT ignored)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    rclpy.init(context=context, domain_id=net.domain_id, signal_handler_options=SignalHandlerOptions.NO)
    interrupted = False
    error = None
    runner = None
    progress = None
    timing = dict.fromkeys(('setup', 'graph_launch', 'graph_ready_wait', 'trials', 'returns',
                            'graph_shutdown', 'recorder_close', 'report'), 0.0)
    try:
        runner = Runner(spec, opts, context)
        timing['setup'] = time.monotonic() - wall0
        from softarm_control.experiments.terminal import ProgressLine

        # from here on, whatever reaches stderr (bringup, rclpy logs) goes above the bar
        progress = ProgressLine(len(spec.items), spec.name, enabled=opts.progress).__enter__()
        runner.say = progress.write
        status = progress.status

        meta = {'scene': opts.scene if not opts.attach else None, 'seed': opts.seed,
                'real_time_factor': opts.real_time_factor if not opts.attach else None,
                'mode': 'attach' if opts.attach else 'sim'}
        announced = False
        for session in sessions(spec, opts):
            _run_session(runner, session, spec, opts, status, timing, progress, announced, meta)
            announced = True
        runner.event('end', interrupted=False, sim_time_s=runner.sim_time_s)
    except KeyboardInterrupt:
        interrupted = True
        print('\ninterrupted: stopping, keeping the bag and a partial summary', file=sys.stderr)
        if runner is not None:
            try:
                runner.end_session()
                runner.event('end', interrupted=True, sim_time_s=runner.sim_time_s)
            except Exception:  # noqa: BLE001 - best effort while stopping
                pass
    except Exception as exc:  # noqa: BLE001 - reported below, the bag is kept
        error = f'{type(exc).__name__}: {exc}'
        if runner is not None:
            try:
                runner.end_session()
                runner.event('end', interrupted=True, error=error, sim_time_s=runner.sim_time_s)
            except Exception:  # noqa: BLE001
                pass
    finally:
        if progress is not None:
            progress.close()
        rec_stats = None
        if runner is not None:
            t = time.monotonic()
            try:
                rec_stats = runner.close()
                timing['recorder_close'] = time.monotonic() - t
            except RuntimeError as exc:
                print(f'softarm_experiment: {exc}', file=sys.stderr)
        context.try_shutdown()
        net.release()
    if error:
        print(f'softarm_experiment: {error}', file=sys.stderr)
    if rec_stats is None:
        return 1
    try:
        t = time.monotonic()
        summary = write_report(opts.out / 'bag', opts.out, wall_time_s=None, extra={
            'recorder': rec_stats, 'interrupted': interrupted or bool(error),
            **({'error': error} if error else {})})
        if spec.kind != 'positioning':   # the sessions' graph time; positioning sums its actions'
            summary['sim_time_s'] = runner.sim_time_s
    except ValueError as exc:
        print(f'softarm_experiment: no results: {exc}', file=sys.stderr)
        return 130 if interrupted else 1
    timing['report'] = time.monotonic() - t
    # wall time of the whole run, report included; where it went, by phase (s)
    summary['wall_time_s'] = time.monotonic() - wall0
    summary['wall_time_breakdown_s'] = {k: round(v, 3) for k, v in timing.items()}
    path = write_summary(summary, opts.out)
    if spec.kind == 'positioning':
        print(f'[positioning] {positioning_line(summary)}; {path}', flush=True)
    else:
        print_result(summary, opts.out)
    if rec_stats['dropped']:
        print(f"recorder: {rec_stats['dropped']} messages could not be kept: {rec_stats['dropped_detail']}")
    if interrupted:
        return 130
    ok = summary['n_trials'] == len(spec.items) and summary['n_succeeded'] == summary['n_trials'] and not error
    return 0 if ok else 1


def _run_session(runner: Runner, session: Session, spec: ExperimentSpec, opts: RunOptions, status,
                 timing: dict[str, float], progress, announced: bool, meta: dict[str, Any]) -> None:
    """Bring up the session's graph (unless attached), wait for it, run its trials."""
    with ExitStack() as stack:
        if spec.kind == 'positioning':
            (index, target), = session.items
            runner.say(f'[positioning] trial {index + 1}/{len(spec.items)}: point '
                       f'{np.round(target.target, 3).tolist()} m, ball at {np.round(target.ball_center, 3).tolist()} m')
        if not opts.attach:
            status('starting the simulated graph')
            t = time.monotonic()
            stack.enter_context(_graph(session, spec, opts))
            timing['graph_launch'] += time.monotonic() - t
        elif not announced:
            print(f'attach: the running configuration_controller must use {session.controller} '
                  '(its allocation parameters are read-only); this run does not change them',
                  file=sys.stderr)
        t = time.monotonic()
        try:
            runner.start_session(status)
        except GraphNotReady as exc:
            if spec.kind != 'positioning':
                raise
            # one trial's graph: that trial fails, the next gets a graph of its own
            if not announced:
                runner.event('experiment', spec=spec.to_dict(), controller=session.controller, **meta)
            runner.event('trial_start', trial=index, label='', goal=list(target.target))
            runner.event('trial_end', trial=index, success=False, reason=str(exc), result={})
            runner._print_positioning(target, {}, str(exc), math.nan)
            progress.update(1)
            return
        finally:
            timing['graph_ready_wait'] += time.monotonic() - t
        if not announced:
            runner.event('experiment', spec=spec.to_dict(), controller=session.controller, **meta)
        runner.event('session', controller=session.controller)
        active = None
        for k, (index, item) in enumerate(session.items):
            t = time.monotonic()
            if spec.kind != 'positioning':
                active = item.active if spec.kind == 'shape' else item.active(4)
                if k > 0 or opts.attach:
                    # every trial starts from hanging straight (a fresh simulation already is)
                    runner.return_straight(index, active, status)
            t1 = time.monotonic()
            timing['returns'] += t1 - t
            runner.run_trial(index, item, status)
            timing['trials'] += time.monotonic() - t1
            progress.update(1)
        if opts.attach and active is not None:
            runner.return_straight(session.items[-1][0] + 1, active, status)  # leave the arm hanging
        runner.end_session()
        t_stop = time.monotonic()
    timing['graph_shutdown'] += time.monotonic() - t_stop
