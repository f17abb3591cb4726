"""What the two Tic-driven stages share: ``rotary_stage`` (γ, rad) and ``linear_stage`` (m).

A :class:`TicStage` is the lifecycle node of one Pololu Tic stepper controller driving one stage
axis; a subclass names its axis (:class:`StageAxis`: unit, action, state message, topic and
service names) and its parameters (a :class:`TicStageConfig` subclass with the unit-bearing
fields), and converts its goal, feedback, result and state messages.

Lifecycle. ``configure`` opens the port, checks the Tic answers, checks that its own "command
timeout" setting is on (``require_command_timeout``: the Tic then stops by itself when this node
or its host dies; the setting is written with the Tic Control Center, serial can only read it)
and sets step mode, max speed and acceleration; ``activate`` exits safe start, energizes and
zeroes the stage (``homing``: ``none`` keeps the Tic's position, ``zero_here`` declares the
present position to be ``zero_offset``, ``forward`` / ``reverse`` run the Tic's homing procedure
toward that limit switch); while energized the serial thread sends "Reset command timeout" every
poll; ``deactivate`` halts, holds and de-energizes; ``cleanup`` closes the port. With
``autostart`` a configure that fails ends the process (status 2, one error line saying why). Max
speed and acceleration outside the Tic's ranges, or limits that are not finite, not in order or
beyond its 32-bit target position, fail configure. The serial thread is a
:class:`~softarm_drivers.worker.SerialWorker` (no exception ends it; see
:mod:`softarm_drivers.tic_link`).

Goals: every goal is accepted and then checked; one that cannot run is aborted at once with the
reason in ``result.message`` (a running goal is untouched): not active, stopped, homing, a
non-finite target, or a target outside the axis's limits (the refusal names them). A valid goal
preempts the running one. A running goal awaits each status poll of the serial thread
(:attr:`TicLink.on_status`, with a ``poll_period`` timer when no poll comes): it holds no executor
thread while the stage moves.

Latched stop (:mod:`softarm_ros.safety`): the axis's stop service halts and de-energizes now and
latches: goals are aborted until its enable service or a deactivate → activate. Lifting the latch
moves nothing: the stage stays where it is, de-energized, until the next goal (which energizes it).

``/diagnostics``: the Tic's error status decoded, its command timeout, the serial thread's
liveness and the age of its last poll (ERROR when the thread is dead or the poll older than
``cycle_stale_after``), the limits, refused goals and the latch's counts.

Units ↔ microsteps: ``microsteps = (x - zero_offset) · microsteps_per_unit`` with the subclass's
``microsteps_per_unit`` (steps per revolution · microsteps, over 2π/gear ratio for the rotary
stage, over the lead for the linear one); max speed in the Tic's microsteps per 10 000 s,
acceleration in microsteps per 100 s².
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.task import Future

from softarm.protocols import tic
from softarm_ros import diagnostics
from softarm_ros.actions import end_goal
from softarm_ros.lifecycle import ManagedNode
from softarm_ros.node import log_callback
from softarm_ros.params import declare, param, read
from softarm_ros.safety import StopLatch, serve_stop
from softarm_drivers.tic_link import TicLink, TicLinkConfig

__all__ = ['STEP_MODE_CODE', 'TIC_MAX_SPEED', 'TIC_MAX_ACCEL_MIN', 'TIC_MAX_ACCEL', 'TIC_POSITION_MIN',
           'TIC_POSITION_MAX', 'StageAxis', 'TicStageConfig', 'TicStage']

#: "Set step mode" code per microsteps per full step (Tic guide Sec. 8).
STEP_MODE_CODE = {1: 0, 2: 1, 4: 2, 8: 3, 16: 4, 32: 5, 64: 7, 128: 8, 256: 9}
# The Tic's ranges (Tic user's guide, pololu.com/docs/0J71, Sec. 8 "Command reference": "Set max
# speed", "Set max acceleration" / "Set max deceleration", "Set target position"):
TIC_MAX_SPEED = 500_000_000        #: microsteps per 10 000 s (0..500 000 000)
TIC_MAX_ACCEL_MIN = 100            #: microsteps per 100 s²; the Tic takes 1..99 as 100
TIC_MAX_ACCEL = 2_147_483_647      #: microsteps per 100 s² (100..0x7FFF FFFF), decel the same
TIC_POSITION_MIN, TIC_POSITION_MAX = -2**31, 2**31 - 1   #: microsteps, signed 32-bit


@dataclass(frozen=True)
class StageAxis:
    """What names one stage axis: its unit, messages and ROS names.

    :ivar unit: ``'rad'`` or ``'m'``. :ivar quantity: ``'angle'`` or ``'position'`` (in messages).
    :ivar action_type: the action (``RotateStage``, ``TranslateStage``). :ivar action_name: its name.
    :ivar state_type: the state message. :ivar state_topic: its topic.
    :ivar stop_service: the latched stop. :ivar enable_service: lifts it.
    :ivar limit_names: the two limit parameters, e.g. ``('min_angle', 'max_angle')``.
    :ivar limit_reason: appended to a refusal outside the limits.
    """

    unit: str
    quantity: str
    action_type: type
    action_name: str
    state_type: type
    state_topic: str
    stop_service: str
    enable_service: str
    limit_names: tuple[str, str]
    limit_reason: str = ''


@dataclass(frozen=True)
class TicStageConfig:
    """The parameters every Tic stage has (read once at configure; s, bit/s, Hz).

    A subclass adds ``max_speed`` (unit/s), ``max_acceleration`` (unit/s²), ``zero_offset``,
    ``goal_tolerance``, ``goal_timeout`` and its two limits, and defines
    :attr:`microsteps_per_unit`, :attr:`limits` and :attr:`goal_timeout_s`.
    """

    port: str = param('/dev/ttyACM1', 'pyserial port or URL')
    baud_rate: int = param(115200, 'bit/s', range=(300, 2_000_000))
    device_number: int = param(14, 'Pololu device number; -1 = compact protocol', range=(-1, 127))
    crc: bool = param(False, 'append CRC-7 to commands')
    steps_per_revolution: int = param(200, 'full steps per motor revolution', range=(1, 100000))
    microsteps: int = param(8, 'microsteps per full step (1, 2, 4, ..., 256)', range=(1, 256),
                            validate=lambda m: None if m in STEP_MODE_CODE else
                            f'must be one of {sorted(STEP_MODE_CODE)}')
    homing: str = param('none', "'none', 'zero_here', 'forward' or 'reverse' (Tic homing)",
                        choices=('none', 'zero_here', 'forward', 'reverse'))
    state_rate: float = param(50.0, 'state topic rate, Hz', range=(1.0, 500.0))
    poll_period: float = param(0.02, 'serial poll period, s', range=(0.002, 1.0))
    response_timeout: float = param(0.2, 's', range=(0.001, 1.0))
    require_command_timeout: bool = param(
        True, "refuse to configure when the Tic's own command timeout setting is off (0 ms): then a dead "
              'host leaves the stage energized (set it with the Tic Control Center)')
    cycle_stale_after: float = param(1.0, 'a serial poll older than this is an ERROR on /diagnostics, s',
                                     range=(0.05, 60.0))

    unit = 'unit'   #: the axis's unit, for messages (a subclass sets it)

    def __post_init__(self) -> None:
        # the Tic's ranges are checked here, before the port opens: a refusal leaves nothing to undo
        self.tic_speed()
        self.tic_accel()
        lo, hi = self.limits
        lo_name, hi_name = self.limit_names
        if not lo < hi:
            raise ValueError(f'{lo_name} ({lo}) must be below {hi_name} ({hi}), {self.unit}')
        for name, a in ((lo_name, lo), (hi_name, hi)):
            if not self.position_in_range(a):
                raise ValueError(f"{name} {a} {self.unit} is beyond the Tic's 32-bit target position "
                                 f'(±{self.reach:.6g} {self.unit} from zero_offset)')

    # -- defined by the axis ---------------------------------------------------------------
    @property
    def microsteps_per_unit(self) -> float:   # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def limits(self) -> tuple[float, float]:   # pragma: no cover - abstract
        raise NotImplementedError

    limit_names = ('min', 'max')

    @property
    def goal_timeout_s(self) -> float:   # pragma: no cover - abstract
        raise NotImplementedError

    # -- shared ----------------------------------------------------------------------------
    @property
    def reach(self) -> float:
        """How far from ``zero_offset`` a Tic target position reaches, in the axis's unit."""
        return TIC_POSITION_MAX / self.microsteps_per_unit

    def to_microsteps(self, x: float) -> int:
        return int(round((x - self.zero_offset) * self.microsteps_per_unit))

    def to_units(self, microsteps: float) -> float:
        return microsteps / self.microsteps_per_unit + self.zero_offset

    def position_in_range(self, x: float) -> bool:
        """Whether ``x`` is a Tic target position (signed 32 bits; beyond it wraps)."""
        u = (x - self.zero_offset) * self.microsteps_per_unit   # float: inf never reaches int()
        return math.isfinite(u) and TIC_POSITION_MIN <= round(u) <= TIC_POSITION_MAX

    def tic_speed(self, speed: float | None = None) -> int:
        """``speed`` (default ``max_speed``, unit/s) in the Tic's units; :raises ValueError: outside
        the Tic's range."""
        speed = self.max_speed if speed is None else speed
        s = round(speed * self.microsteps_per_unit * tic.SPEED_UNITS_PER_S)
        if not 1 <= s <= TIC_MAX_SPEED:
            raise ValueError(f'max_speed {speed} {self.unit}/s is {s} microsteps per 10 000 s, outside '
                             f"the Tic's 1..{TIC_MAX_SPEED} (microsteps per {self.unit} too large or too small)")
        return s

    def tic_accel(self) -> int:
        """``max_acceleration`` in the Tic's units; :raises ValueError: above the Tic's range."""
        accel = round(self.max_acceleration * self.microsteps_per_unit * tic.ACCEL_UNITS_PER_S2)
        if accel > TIC_MAX_ACCEL:
            raise ValueError(f'max_acceleration {self.max_acceleration} {self.unit}/s^2 is {accel} microsteps '
                             f"per 100 s^2, above the Tic's {TIC_MAX_ACCEL}")
        return max(TIC_MAX_ACCEL_MIN, accel)   # below 100 the Tic uses 100 anyway: send what it does


class TicStage(ManagedNode):
    """Lifecycle node for one Tic-driven stage axis; see the module docstring.

    Subclasses set :attr:`AXIS` and :attr:`CONFIG` and implement :meth:`goal_request`,
    :meth:`fill_result`, :meth:`fill_feedback` and :meth:`fill_state`.
    """

    AXIS: StageAxis
    CONFIG: type

    def __init__(self, node_name: str, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        declare(self, self.CONFIG, read=False)   # read (and checked) at configure
        self.config = None
        self.link: TicLink | None = None
        self._group = ReentrantCallbackGroup()
        self._pub_state = self._pub_diag = self._action = None
        self._node_timers = []
        self._active = False
        self.latch = StopLatch()
        self._stop_srvs = ()
        self._tic_command_timeout: int | None = None   # ms, as read at configure
        self._goal_lock = threading.Lock()
        self._goal_seq = 0
        self._wakers: list[tuple[float, Future]] = []   # (steady deadline, future) of waiting goals
        self._preempt_reason = ''
        self.goal_refusals = 0
        self._setup: list[bytes] = []
        self._homing_poll: int | None = None
        self._speed_changed = False   # a goal set a speed limit below max_speed on the Tic
        self.start_autostart()

    # -- what a subclass defines -----------------------------------------------------------
    def goal_request(self, request) -> tuple[float, float]:
        """``(target, speed limit)`` of a goal (unit, unit/s; speed 0 = ``max_speed``)."""
        raise NotImplementedError

    def fill_result(self, result, value: float) -> None:
        raise NotImplementedError

    def fill_feedback(self, feedback, value: float, velocity: float) -> None:
        raise NotImplementedError

    def fill_state(self, msg, value: float, velocity: float, target: float) -> None:
        raise NotImplementedError

    # -- lifecycle ----------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Read parameters, open the port, check the Tic answers, set step mode / speed / accel."""
        try:
            c = read(self, self.CONFIG)
        except ValueError as e:
            return self.configure_failed(str(e))
        speed, accel = c.tic_speed(), c.tic_accel()
        link = TicLink(TicLinkConfig(c.port, c.baud_rate, None if c.device_number < 0 else c.device_number,
                                     c.crc, c.poll_period, c.response_timeout), log_callback(self))
        try:
            link.open()
        except Exception as e:  # noqa: BLE001 - SerialException, OSError, ValueError from pyserial
            return self.configure_failed(f'cannot open {c.port}: {e}')
        if not link.probe():
            self.get_logger().warning(f'configure: the Tic on {c.port} did not answer; retrying')
        raw = link.read_setting(tic.Setting.COMMAND_TIMEOUT, 2)
        self._tic_command_timeout = None if raw is None else int.from_bytes(raw, 'little')
        if self._tic_command_timeout == 0 and c.require_command_timeout:
            link.stop()
            return self.configure_failed(
                f"the Tic on {c.port} has its command timeout off (0 ms): a dead host would leave the stage "
                'energized; set it (e.g. 1000 ms) with the Tic Control Center, or require_command_timeout:=false')
        keepalive_gap = c.poll_period + 3 * c.response_timeout   # longest wait between two resets
        if self._tic_command_timeout is None:
            self.get_logger().warning("configure: could not read the Tic's command timeout setting")
        elif 0 < self._tic_command_timeout < 1000 * keepalive_gap:
            self.get_logger().warning(
                f"configure: the Tic's command timeout {self._tic_command_timeout} ms is shorter than the "
                f'{1000 * keepalive_gap:.0f} ms this node may take between two resets: it may stop the stage')
        self.config, self.link = c, link
        self.configure_error = None
        self._setup = [link.cmd(tic.Cmd.SET_STEP_MODE, STEP_MODE_CODE[c.microsteps]),
                       link.cmd(tic.Cmd.SET_MAX_SPEED, speed),
                       link.cmd(tic.Cmd.SET_MAX_ACCELERATION, accel),
                       link.cmd(tic.Cmd.SET_MAX_DECELERATION, accel)]
        link.init_packets = list(self._setup)
        link.send(*self._setup)
        if c.homing == 'zero_here':
            link.send(link.cmd(tic.Cmd.HALT_AND_SET_POSITION, 0))
        ax = self.AXIS
        self._pub_state = self.create_lifecycle_publisher(ax.state_type, ax.state_topic, 10)
        self._pub_diag = self.create_lifecycle_publisher(DiagnosticArray, '/diagnostics', 10)
        self._stop_srvs = serve_stop(self, ax.stop_service.rsplit('/', 1)[0], self.latch, self._stop_now,
                                     callback_group=self._group, stop_name=ax.stop_service,
                                     enable_name=ax.enable_service)
        # every goal accepted: _execute refuses one that cannot run with the reason in the result
        self._action = ActionServer(self, ax.action_type, ax.action_name, self._execute,
                                    goal_callback=lambda g: GoalResponse.ACCEPT,
                                    cancel_callback=lambda g: CancelResponse.ACCEPT, callback_group=self._group)
        self._node_timers = [self.create_timer(1.0 / c.state_rate, self._publish_state),
                             self.create_timer(1.0, self._publish_diagnostics),
                             # wakes a waiting goal when no poll comes (the port lost, the thread stuck)
                             self.create_timer(c.poll_period, lambda: self._wake_goals(overdue_only=True),
                                               callback_group=self._group,
                                               clock=Clock(clock_type=ClockType.STEADY_TIME))]
        link.on_status = self._wake_goals    # a waiting goal looks at every status the thread reads
        link.start()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Exit safe start, energize, keep the command timeout reset, home if configured; lifts a
        latched stop (deactivate → activate is the other way to lift it)."""
        L, c = self.link, self.config
        if self.latch.enable():
            self.get_logger().info('activate: latched stop lifted')
        self._energize()
        if c.homing in ('forward', 'reverse'):
            self._homing_poll = L.status().polls   # homing until a later status says otherwise
            L.send(L.cmd(tic.Cmd.GO_HOME, 1 if c.homing == 'forward' else 0))
        self._active = True
        return super().on_activate(state)

    def _energize(self) -> None:
        """Exit safe start, energize and keep the command timeout reset from now on."""
        L = self.link
        start = [L.cmd(tic.Cmd.RESET_COMMAND_TIMEOUT), L.cmd(tic.Cmd.EXIT_SAFE_START), L.cmd(tic.Cmd.ENERGIZE)]
        # a replugged Tic comes back from reset: set it up and energize it again (its position is
        # then uncertain, which the diagnostics say; re-home or re-zero before trusting it)
        L.init_packets = self._setup + start
        L.keepalive = True
        L.send(*start)

    def make_safe(self) -> None:
        """Halt, de-energize, safe start, and wait (bounded) until that is written; a port whose
        serial thread is not running gets it from this thread."""
        self._active = False
        self._halt_and_deenergize('deactivated')
        if self.link is not None and not self.link.make_safe_now():
            self.link.wait_sent(0.5)   # bounded: the thread writes the queue within one poll

    def _halt_and_deenergize(self, why: str) -> None:
        L = self.link
        if L is None:
            return
        L.keepalive = False
        L.init_packets = list(self._setup)
        self._end_goals(why)
        L.send(L.cmd(tic.Cmd.HALT_AND_HOLD), L.cmd(tic.Cmd.DEENERGIZE), L.cmd(tic.Cmd.ENTER_SAFE_START))

    def _end_goals(self, why: str) -> int:
        """End the running goal (it returns ``why``); the sequence number of the next one."""
        with self._goal_lock:
            self._goal_seq += 1
            self._preempt_reason = why
            seq = self._goal_seq
        self._wake_goals()
        return seq

    def _next_poll(self, timeout: float) -> Future:
        """A future done after the serial thread's next poll (or a goal's end), at most ``timeout`` s
        (steady) from now: what a running goal awaits instead of blocking an executor thread."""
        fut = Future()
        with self._goal_lock:
            self._wakers.append((time.monotonic() + timeout, fut))
        return fut

    def _wake_goals(self, overdue_only: bool = False) -> None:
        """Complete the futures of :meth:`_next_poll` (those past their deadline only, with
        ``overdue_only``); called by the serial thread after each poll and by the node's timer."""
        now = time.monotonic()
        with self._goal_lock:
            if not self._wakers:
                return
            due = [f for t, f in self._wakers if not overdue_only or t <= now]
            self._wakers = [(t, f) for t, f in self._wakers if overdue_only and t > now]
        for f in due:
            f.set_result(None)
        executor = self.executor
        if due and executor is not None:
            executor.wake()     # the goal's task resumes at the executor's next turn, not its next timer

    def release(self) -> None:
        """Let queued commands go out, stop the serial thread, drop the ROS entities."""
        if self.link is not None:
            self.link.wait_sent(0.5)   # bounded: the thread writes the queue within one poll
            self.link.stop()
            self.link = None
        for t in self._node_timers:
            self.destroy_timer(t)
        self._node_timers = []
        if self._action is not None:
            self._action.destroy()
        for srv in self._stop_srvs:
            self.destroy_service(srv)
        self._stop_srvs = ()
        for p in (self._pub_state, self._pub_diag):
            if p is not None:
                self.destroy_lifecycle_publisher(p)
        self._pub_state = self._pub_diag = self._action = None

    # -- callbacks ----------------------------------------------------------------------------
    def _refusal(self, target: float, speed: float) -> str:
        """Why a goal to ``target`` at ``speed`` cannot run now ('' if it can)."""
        c, L, ax = self.config, self.link, self.AXIS
        if not self._active or L is None:
            return 'not active'
        if self.latch.stopped:
            return f'stopped: {ax.stop_service} is latched until {ax.enable_service}'
        st = L.status()
        if self._homing_poll is not None and not st.homing and st.polls >= self._homing_poll + 2:
            self._homing_poll = None            # a status read after "Go home" shows it finished
        if st.homing or self._homing_poll is not None:
            return 'homing in progress'
        if not math.isfinite(target):
            return f'non-finite {ax.quantity} {target}'
        lo, hi = c.limits
        if not lo <= target <= hi:
            return (f'{ax.quantity} {target:.6g} {ax.unit} outside [{ax.limit_names[0]}, {ax.limit_names[1]}] = '
                    f'[{lo:.6g}, {hi:.6g}] {ax.unit}{ax.limit_reason}')
        if not c.position_in_range(target):
            return (f"{ax.quantity} {target} {ax.unit} is beyond the Tic's 32-bit target position "
                    f'(±{c.reach:.6g} {ax.unit} from zero_offset)')
        if not (math.isfinite(speed) and speed >= 0.0):
            return f'max_speed {speed} {ax.unit}/s must be finite and >= 0 (0 = the configured max_speed)'
        if speed > 0.0:
            try:
                c.tic_speed(min(speed, c.max_speed))
            except ValueError as e:     # slower than the Tic's 1 microstep per 10 000 s
                return str(e)
        return ''

    def _result(self, goal_handle, success: bool, message: str):
        L, c = self.link, self.config
        st = L.status() if L is not None else None
        r = self.AXIS.action_type.Result()
        r.success, r.message = success, message
        self.fill_result(r, c.to_units(st.position) if st is not None and c is not None and st.connected
                         else math.nan)
        end_goal(goal_handle, success)
        return r

    async def _execute(self, goal_handle):
        c, L, ax = self.config, self.link, self.AXIS
        target_x, speed = self.goal_request(goal_handle.request)
        why = self._refusal(target_x, speed)
        if why:
            self.goal_refusals += 1
            self.get_logger().warning(f'{ax.action_name} goal refused: {why}')
            return self._result(goal_handle, False, why)
        seq = self._end_goals('preempted by a new goal')
        if not L.keepalive:     # de-energized by a stop (since lifted) or after a fault: energize
            self._energize()
        target = c.to_microsteps(target_x)
        tol = max(1, int(round(c.goal_tolerance * c.microsteps_per_unit)))
        polls0 = L.status().polls
        if speed > 0.0 or self._speed_changed:
            # this goal's speed limit (at most max_speed); the next goal without one restores it
            tic_speed = c.tic_speed(min(speed, c.max_speed) if speed > 0.0 else None)
            self._speed_changed = speed > 0.0
            L.send(L.cmd(tic.Cmd.SET_MAX_SPEED, tic_speed))
        L.send(L.cmd(tic.Cmd.SET_TARGET_POSITION, target))
        t_end = time.monotonic() + c.goal_timeout_s
        fb = ax.action_type.Feedback()
        while True:
            await self._next_poll(c.poll_period)
            st = L.status()
            if goal_handle.is_cancel_requested:
                L.send(L.cmd(tic.Cmd.HALT_AND_HOLD))
                return self._result(goal_handle, False, 'canceled: halted and holding')
            if seq != self._goal_seq:
                return self._result(goal_handle, False, self._preempt_reason or 'preempted')
            if not st.connected:
                return self._result(goal_handle, False, f'Tic not answering ({L.port_error})')
            if st.polls < polls0 + 2:   # not yet a status read that follows the target command
                continue
            if st.error_status:
                return self._result(goal_handle, False,
                                    'Tic error: ' + ', '.join(tic.error_names(st.error_status)))
            self.fill_feedback(fb, c.to_units(st.position), st.velocity / c.microsteps_per_unit)
            goal_handle.publish_feedback(fb)
            if (st.target_position == target
                    and abs(st.position - target) <= tol and st.velocity == 0):
                return self._result(goal_handle, True, 'reached')
            if time.monotonic() > t_end:
                L.send(L.cmd(tic.Cmd.HALT_AND_HOLD))
                return self._result(goal_handle, False, f'timeout after {c.goal_timeout_s} s')

    def _stop_now(self) -> tuple[bool, str]:
        """The stop service (the latch is already set): halt and de-energize now."""
        self._halt_and_deenergize(f'stopped ({self.AXIS.stop_service})')
        return True, 'halted and de-energized'

    def _publish_state(self) -> None:
        if self._pub_state is None or self.link is None:
            return
        st, c = self.link.status(), self.config
        m = self.AXIS.state_type()
        m.header.stamp = self.get_clock().now().to_msg()
        self.fill_state(m, c.to_units(st.position) if st.connected else math.nan,
                        st.velocity / c.microsteps_per_unit if st.connected else math.nan,
                        c.to_units(st.target_position))
        m.moving = bool(st.connected and (st.velocity != 0 or st.position != st.target_position))
        m.error_status = int(st.error_status)
        m.stopped = self.latch.stopped
        self._pub_state.publish(m)

    def _publish_diagnostics(self) -> None:
        if self._pub_diag is None or self.link is None:
            return
        L, c, ax = self.link, self.config, self.AXIS
        st, h, now = L.status(), L.health, time.monotonic()
        names = tic.error_names(st.error_status)
        if not L.alive:
            level, message = DiagnosticStatus.ERROR, 'serial thread not running: nothing reaches the Tic'
        elif L.port_open and L.cycle_age(now) > c.cycle_stale_after:
            level, message = DiagnosticStatus.ERROR, f'last poll {L.cycle_age(now):.1f} s ago (serial thread stuck)'
        elif h.exceptions and now - h.t_last_exception < 10.0:
            level, message = DiagnosticStatus.ERROR, f'serial thread recovering from {h.last_exception}'
        elif not self.link.port_open:
            level, message = DiagnosticStatus.ERROR, f'port lost: {self.link.port_error}'
        elif not st.connected:
            level, message = DiagnosticStatus.ERROR, 'no answer'
        elif st.error_status & ~(1 << tic.ErrorBit.INTENTIONALLY_DEENERGIZED | 1 << tic.ErrorBit.SAFE_START_VIOLATION):
            level, message = DiagnosticStatus.ERROR, ', '.join(names)
        elif self.latch.stopped:
            level, message = DiagnosticStatus.WARN, f'stopped (latched): de-energized until {ax.enable_service}'
        elif st.error_status:
            level, message = DiagnosticStatus.OK, 'de-energized: ' + ', '.join(names)
        else:
            level, message = DiagnosticStatus.OK, 'ok'
        timeout = 'unknown' if self._tic_command_timeout is None else (
            'off' if self._tic_command_timeout == 0 else f'{self._tic_command_timeout} ms')
        lo, hi = c.limits
        values = {
            'thread_alive': L.alive, 'last_poll_age_s': f'{L.cycle_age(now):.3f}',
            'exceptions': h.exceptions, 'last_exception': h.last_exception, 'port_errors': h.port_errors,
            'tic_command_timeout': timeout, ax.limit_names[0]: f'{lo:.6g}', ax.limit_names[1]: f'{hi:.6g}',
            'goals_refused': self.goal_refusals, **self.latch.counts(),
            'error_status': f'0x{st.error_status:04X}', 'error_names': ' '.join(names),
            'errors_occurred': ' '.join(tic.error_names(st.errors_occurred)),
            'operation_state': st.operation_state, 'position_microsteps': st.position,
            'position_uncertain': st.position_uncertain, 'homing': st.homing,
            'timeouts': st.timeouts, 'missed_in_a_row': st.missed_in_a_row, 'reconnects': st.reconnects}
        self._pub_diag.publish(diagnostics.array(self, [diagnostics.status(
            f'{self.get_name()}: Tic', level, message, values, hardware_id=f'tic {self.config.port}')]))
