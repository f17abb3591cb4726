"""``jrk_driver``: the 16 Pololu Jrk controllers that position the drive cylinders (paper Sec. 4).

Lifecycle node. ``configure`` opens the port(s), checks that every controller answers (one
that does not is reported, the others carry on) and sets each Jrk G2's serial timeout
(``jrk_serial_timeout``); ``activate`` starts commanding; ``deactivate`` turns every motor off;
``cleanup`` closes the ports. With ``autostart`` a configure that fails ends the process (status 2,
one error line saying why): an unconfigured driver serves nothing. Serial I/O runs on one thread
per port (:mod:`softarm_drivers.jrk_bus`, a :class:`~softarm_drivers.worker.SerialWorker` that no
exception ends); callbacks only hand targets over and take snapshots.

Topics: subscribes ``cylinders/command`` (``CylinderCommand``, piston displacement m, 16 values);
publishes ``cylinders/state`` (``CylinderState``, at ``state_rate``; ``stopped`` while a stop is
latched) and ``/diagnostics`` (one status per controller, error flags decoded to names, then one
per port: its serial thread's liveness, the age of its last bus cycle, exceptions, the stop latch
and the serial timeout; ERROR when the thread is dead or its last cycle older than
``cycle_stale_after``). Watchdog: no command for ``command_timeout`` s → ``timeout_action``
(``hold`` the last targets or turn the motors ``off``).

Latched stop (:mod:`softarm_ros.safety`): ``cylinders/stop`` (``std_srvs/Trigger``) turns all 16
motors off at once (the "Motor off" packets go out within the bus cycle in progress, led on a
shared bus by the compact one-byte "Motor off" every Jrk obeys: ``broadcast_off``) and latches:
every ``cylinders/command`` is then refused (counted, logged once a second) until
``cylinders/enable`` or a deactivate → activate. While motors are meant to be off, a controller
whose read-back lacks "awaiting command" is sent "Motor off" again. Lifting the latch restarts
nothing: the motors stay off until the next command.

Hardware limits: the target of each cylinder moves at most ``max_rate`` (m/s; default the
actuator's 43 mm/s) toward its command; each Jrk G2 stops its motor by itself after
``jrk_serial_timeout`` s without a "Set target" (a dead driver or host leaves the motors off; the
original jrk cannot be told over serial: set its serial timeout with Pololu's Jrk Configuration
Utility).

Commands are checked at the edge: a wrong-length array is refused with a message; NaN/inf
entries are refused (that cylinder keeps its previous target); displacements are clamped to
``[0, x_max]``, the rupture guard of Sec. 7.1: each channel's fill limit ``max_volume`` (default
``ArmSpec.channel_max_volume``) converted with the gas model and margin of
:func:`softarm.actuation.guard_displacement`, the limit the controller's allocation stays within;
a command while unconfigured, inactive or stopped is counted and dropped; each refusal and clamp is
counted in the diagnostics. Nothing out of range is ever sent.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from softarm_msgs.msg import CylinderCommand, CylinderState

from softarm.arm import ACTUATOR_SPEED      # the default max_rate: no faster than the piston follows
from softarm.protocols import jrk
from softarm_drivers.calibration import DEFAULT_STROKE, Calibration, CalibrationError, default_max_volume
from softarm_drivers.jrk_bus import BusConfig, JrkBusWorker, PortConfig
from softarm_ros import diagnostics
from softarm_ros.lifecycle import ManagedNode
from softarm_ros.node import Throttled, log_callback, run
from softarm_ros.params import declare, param, read
from softarm_ros.paths import share_path
from softarm_ros.safety import StopLatch, serve_stop

N_CYLINDERS = 16
NODE_NAME = 'jrk_driver'
#: s, the default ``jrk_serial_timeout``: ~100 bus cycles, far beyond a loaded host's pauses.
SERIAL_TIMEOUT_DEFAULT = 0.5
#: ``stroke`` parameter value meaning "the calibration file's ``stroke:`` (else its default)".
STROKE_FROM_FILE = -1.0
STROKE_RANGE = (0.001, 1.0)     #: m, an explicit ``stroke``


def default_calibration_file() -> str:
    """``share/softarm_drivers/config/jrk_calibration.yaml`` of the install (or the source tree)."""
    return str(share_path('softarm_drivers', 'config', 'jrk_calibration.yaml'))


def _nonempty(ports: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(p for p in ports if p)


@dataclass(frozen=True)
class JrkDriverConfig:
    """The node's parameters, read once at configure (units: m, s, bit/s, Hz, m/s)."""

    port: str = param('/dev/ttyACM0', 'pyserial port or URL of the shared bus')
    ports: tuple[str, ...] = param([''], 'one port per controller (16) instead of a shared bus; [""] = unused',
                                   convert=_nonempty)
    baud_rate: int = param(115200, 'bit/s', range=(300, 2_000_000))
    device_numbers: tuple[int, ...] = param(list(range(N_CYLINDERS)), 'Pololu device number per cylinder (16)')
    protocol: str = param('g2', "'g2' (Jrk G2) or 'legacy' (original jrk 12v12/21v3)", choices=('g2', 'legacy'))
    crc: bool = param(False, 'append CRC-7 to every command')
    target_at_zero: tuple[int, ...] = param([-1], 'Jrk target units at displacement 0 (16); [-1] = calibration file',
                                            convert=lambda v: tuple(int(x) for x in v if x >= 0))
    target_at_stroke: tuple[int, ...] = param([-1], 'Jrk target units at displacement stroke (16); [-1] = file',
                                              convert=lambda v: tuple(int(x) for x in v if x >= 0))
    # the range admits the -1 sentinel; __post_init__ refuses what lies between it and STROKE_RANGE
    stroke: float = param(STROKE_FROM_FILE, f"cylinder stroke, m; -1 = the calibration file's stroke "
                                            f'({DEFAULT_STROKE} if it has none)',
                          range=(STROKE_FROM_FILE, STROKE_RANGE[1]))
    calibration_file: str = param('', 'per-cylinder calibration YAML; "" = the installed default')
    max_volume: tuple[float, ...] = param([-1.0], 'per-channel largest fill (rupture guard), m^3 (16); [-1] = file, '
                                                  'then ArmSpec.channel_max_volume',
                                          convert=lambda v: tuple(float(x) for x in v if x > 0))
    command_timeout: float = param(0.5, 's without cylinders/command before timeout_action', range=(0.01, 3600.0))
    timeout_action: str = param('hold', "'hold' the last targets or turn motors 'off'", choices=('hold', 'off'))
    max_rate: float = param(ACTUATOR_SPEED,
                            'hard limit on how fast each target moves toward its command, m/s; 0 = none. Default: the '
                            "actuators' no-load speed, 43 mm/s (paper Sec. 4): no faster than the piston can follow, "
                            'so a command step cannot drive a Jrk at full duty into a piston far behind its target',
                            range=(0.0, 10.0))
    state_rate: float = param(50.0, 'cylinders/state rate, Hz', range=(1.0, 1000.0))
    # >= 1: with 0 no controller is ever read and a dead one is never noticed
    reads_per_cycle: int = param(4, 'controllers read per bus cycle (round-robin)', range=(1, 16))
    response_timeout: float = param(0.02, 's a controller may take to answer', range=(0.001, 1.0))
    missed_reads_limit: int = param(3, 'unanswered reads in a row before a controller counts as disconnected',
                                    range=(1, 1000))
    reconnect_backoff_max: float = param(5.0, 'longest wait between reopen attempts, s', range=(0.05, 60.0))
    serial_timeout: float = param(
        SERIAL_TIMEOUT_DEFAULT,
        "each Jrk G2 stops its motor by itself after this long without a target, s (its RAM 'serial "
        "timeout', 10 ms steps, written at configure and after a reconnect); 0 = off. The original jrk "
        '(protocol legacy) cannot be told over serial: set it with the Jrk Configuration Utility',
        range=(0.0, 655.35), name='jrk_serial_timeout')
    cycle_stale_after: float = param(1.0, 'a bus cycle older than this is an ERROR on /diagnostics, s',
                                     range=(0.05, 60.0))
    broadcast_off: bool = param(
        True, 'a stop (or deactivate) on a shared bus leads with the compact one-byte Motor off that every Jrk '
              'on the line obeys, then one per device; false if other devices share the line')

    def __post_init__(self) -> None:
        if self.stroke != STROKE_FROM_FILE and not STROKE_RANGE[0] <= self.stroke <= STROKE_RANGE[1]:
            raise ValueError(f'stroke must be {STROKE_FROM_FILE:g} (from the calibration file) or '
                             f'{STROKE_RANGE[0]}..{STROKE_RANGE[1]} m, got {self.stroke}')
        if self.ports and len(self.ports) != N_CYLINDERS:
            raise ValueError(f'ports needs {N_CYLINDERS} entries, got {len(self.ports)}')
        dup = sorted({p for p in self.ports if self.ports.count(p) > 1})
        if dup:   # two workers on one port would interleave their bytes
            raise ValueError(f'ports has duplicate entries {dup}: one port per controller')
        if not self.ports:
            if len(self.device_numbers) != N_CYLINDERS:
                raise ValueError(f'device_numbers needs {N_CYLINDERS} entries, got {len(self.device_numbers)}')
            if len(set(self.device_numbers)) != N_CYLINDERS or not all(0 <= n <= 127 for n in self.device_numbers):
                raise ValueError('device_numbers must be 16 distinct numbers 0..127')


class JrkDriver(ManagedNode):
    """Lifecycle node for the 16 Jrk controllers; see the module docstring."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        declare(self, JrkDriverConfig, read=False)   # read (and checked) at configure
        self.config: JrkDriverConfig | None = None
        self.calibration: Calibration | None = None
        self._workers: list[JrkBusWorker] = []
        self._channel_worker: dict[int, JrkBusWorker] = {}
        self._pub_state = None
        self._pub_diag = None
        self._sub = None
        self._node_timers = []
        self._lock = threading.Lock()
        self._last_command: float | None = None
        self._timed_out = False
        self._active = False
        self.latch = StopLatch()
        self._stop_srvs = ()
        self.counters = {'commands': 0, 'refused_length': 0, 'refused_nan': 0, 'clamped': 0,
                         'ignored_unconfigured': 0, 'ignored_inactive': 0, 'refused_stopped': 0,
                         'timeouts': 0}
        # per refused command: a time check, at most one line a second per reason
        self._warn = {k: Throttled(self) for k in ('unconfigured', 'inactive', 'stopped', 'length', 'nan')}
        # from the start, so that a command before configure is counted, not unheard
        self._sub = self.create_subscription(CylinderCommand, 'cylinders/command', self._on_command, 10)
        self.start_autostart()

    # -- lifecycle ----------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Read parameters, load the calibration, open the port(s), probe every controller."""
        try:
            c = read(self, JrkDriverConfig)
            mv = c.max_volume or None
            cal = Calibration.from_yaml(
                c.calibration_file or default_calibration_file(), N_CYLINDERS,
                default_max_volume=default_max_volume(N_CYLINDERS),
                stroke=None if c.stroke == STROKE_FROM_FILE else c.stroke,   # None: the file's
                target_at_zero=list(c.target_at_zero) or None,
                target_at_stroke=list(c.target_at_stroke) or None,
                **({'max_volume': list(mv)} if mv else {}))
        except (ValueError, CalibrationError, OSError, KeyError) as e:
            return self.configure_failed(f"calibration file has no {e}" if isinstance(e, KeyError) else str(e))
        self.config, self.calibration = c, cal
        rates = None
        if c.max_rate > 0:
            rates = tuple(float(r) for r in cal.units_per_metre() * c.max_rate)
        serial_timeout = c.serial_timeout if c.protocol == 'g2' else None
        if c.protocol == 'legacy' and c.serial_timeout > 0:
            self.get_logger().warning(
                f'jrk_serial_timeout {c.serial_timeout:g} s not set: the original jrk has no serial command '
                "for it; set 'serial timeout' with the Jrk Configuration Utility (USB) on every controller")
        gain = (cal.target_at_stroke - cal.target_at_zero) / (cal.feedback_at_stroke - cal.feedback_at_zero)
        fb_map = tuple((float(a), float(tz - a * fz)) for a, tz, fz in zip(gain, cal.target_at_zero,
                                                                          cal.feedback_at_zero))
        bus = BusConfig(baud_rate=c.baud_rate, protocol=c.protocol, crc=c.crc,
                        reads_per_cycle=c.reads_per_cycle, response_timeout=c.response_timeout,
                        missed_reads_limit=c.missed_reads_limit, backoff_max=c.reconnect_backoff_max, max_rate_units=rates,
                        serial_timeout=serial_timeout, feedback_to_target=fb_map, broadcast_off=c.broadcast_off)
        if c.ports:
            pcs = [PortConfig(p, (i,), (None,)) for i, p in enumerate(c.ports)]
            bus = BusConfig(**{**vars(bus), 'reads_per_cycle': 1})
        else:
            pcs = [PortConfig(c.port, tuple(range(N_CYLINDERS)), c.device_numbers)]
        log = log_callback(self)
        workers = [JrkBusWorker(pc, bus, log) for pc in pcs]
        try:
            for w in workers:
                w.open()
        except Exception as e:  # noqa: BLE001 - pyserial raises SerialException, OSError, ValueError
            for w in workers:
                w.stop()
            return self.configure_failed(f'cannot open {e}')
        missing, unset = [], []
        for w in workers:
            try:
                answered = w.probe()
                unset += [ch for ch, ok in w.configure_controllers().items() if ok is False and answered[ch]]
            except Exception as e:  # noqa: BLE001 - a port that dies during the probe
                answered = {ch: False for ch in w.channels}
                self.get_logger().error(f'configure: probing {w.port_config.url}: {e}')
            missing += [ch for ch, ok in answered.items() if not ok]
        if missing:
            self.get_logger().warning(f'configure: cylinders {missing} did not answer; '
                                      'they are reported and retried, the others run')
        if unset:
            self.get_logger().warning(f'configure: cylinders {unset} did not read back the serial timeout '
                                      f'{serial_timeout:g} s just written')
        self._workers = workers
        self._channel_worker = {ch: w for w in workers for ch in w.channels}
        self._pub_state = self.create_lifecycle_publisher(CylinderState, 'cylinders/state', 10)
        self._pub_diag = self.create_lifecycle_publisher(DiagnosticArray, '/diagnostics', 10)
        self._stop_srvs = serve_stop(self, 'cylinders', self.latch, self._stop_now)
        self._node_timers = [self.create_timer(1.0 / c.state_rate, self._publish_state),
                             self.create_timer(1.0, self._publish_diagnostics),
                             self.create_timer(min(0.05, c.command_timeout / 4), self._watchdog)]
        for w in workers:
            w.start()
        self.configure_error = None
        self.get_logger().info(
            f'configured: {len(workers)} port(s), protocol {c.protocol}, {N_CYLINDERS - len(missing)}'
            f'/{N_CYLINDERS} controllers answering')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start commanding (motors stay off until the first ``cylinders/command``); lifts a
        latched stop (deactivate → activate is the other way to lift it)."""
        if self.latch.enable():
            self.get_logger().info('activate: latched stop lifted; motors stay off until the next command')
        with self._lock:
            self._active = True
            self._last_command = None
            self._timed_out = False
        for w in self._workers:
            w.set_commanding(True)
        return super().on_activate(state)

    def make_safe(self) -> None:
        """Every motor off, and wait (bounded) until "Motor off" is on the wire; a port whose
        serial thread is not running gets it from this thread."""
        with self._lock:
            self._active = False
            for w in self._workers:
                w.set_commanding(False)
                w.motors_off()
        for w in self._workers:
            if not w.make_safe_now():
                w.wait_off_sent(0.5)   # bounded: the thread sends it within the cycle in progress

    def _stop_now(self) -> tuple[bool, str]:
        """``cylinders/stop`` (the latch is already set): every motor off now."""
        with self._lock:    # after a command that passed the latch just before it was set
            for w in self._workers:
                w.motors_off()
        for w in self._workers:
            w.make_safe_now()
        return True, f'motor off sent to all {N_CYLINDERS} controllers'

    def release(self) -> None:
        """Stop the serial threads, close the ports, drop publishers, timers, services."""
        for w in self._workers:
            w.stop()
        self._workers, self._channel_worker = [], {}
        for t in self._node_timers:
            self.destroy_timer(t)
        self._node_timers = []
        for srv in self._stop_srvs:
            self.destroy_service(srv)
        self._stop_srvs = ()
        for p in (self._pub_state, self._pub_diag):
            if p is not None:
                self.destroy_lifecycle_publisher(p)
        self._pub_state = self._pub_diag = None

    # -- callbacks ----------------------------------------------------------------------------
    def _on_command(self, msg: CylinderCommand) -> None:
        with self._lock:
            if self.calibration is None or not self._workers:
                self.counters['ignored_unconfigured'] += 1
                self._warn['unconfigured'].warn('cylinders/command ignored: not configured')
                return
            if not self._active:
                self.counters['ignored_inactive'] += 1
                self._warn['inactive'].warn('cylinders/command ignored: not active')
                return
            if not self.latch.admit():
                self.counters['refused_stopped'] += 1
                self._warn['stopped'].warn('cylinders/command refused: stopped (latched) until cylinders/enable')
                return
            x = np.asarray(msg.position, dtype=float)
            if x.shape != (N_CYLINDERS,):
                self.counters['refused_length'] += 1
                self._warn['length'].warn(f'cylinders/command refused: {x.size} positions, expected {N_CYLINDERS}')
                return
            ok = np.isfinite(x)
            if not ok.all():
                self.counters['refused_nan'] += int((~ok).sum())
                self._warn['nan'].warn(f'cylinders/command: non-finite entries {np.flatnonzero(~ok).tolist()} '
                                       'refused (those cylinders keep their targets)')
            xc, clamped = self.calibration.clamp(np.where(ok, x, 0.0))
            self.counters['clamped'] += int((clamped & ok).sum())
            units = self.calibration.to_target(xc)
            self.counters['commands'] += 1
            self._last_command = time.monotonic()
            if self._timed_out:
                self.get_logger().info('cylinders/command resumed')
            self._timed_out = False
            per_worker: dict[int, dict[int, int]] = {}
            for ch in np.flatnonzero(ok):
                w = self._channel_worker[int(ch)]
                per_worker.setdefault(id(w), {})[int(ch)] = int(units[ch])
            for w in self._workers:   # under the lock: a stop that follows turns these off
                if id(w) in per_worker:
                    w.set_targets(per_worker[id(w)])

    def _watchdog(self) -> None:
        c = self.config
        with self._lock:
            if not self._active or self._last_command is None or self._timed_out or self.latch.stopped:
                return
            if time.monotonic() - self._last_command <= c.command_timeout:
                return
            self._timed_out = True
            self.counters['timeouts'] += 1
        if c.timeout_action == 'off':
            with self._lock:
                for w in self._workers:
                    w.motors_off()
            self.get_logger().warning(f'no cylinders/command for {c.command_timeout} s: motors off')
        else:
            self.get_logger().warning(f'no cylinders/command for {c.command_timeout} s: holding targets')

    def _snapshot(self):
        snap = {}
        for w in self._workers:
            snap.update(w.snapshot())
        return snap

    def _publish_state(self) -> None:
        if self._pub_state is None:
            return
        snap = self._snapshot()
        cal = self.calibration
        fb = np.array([snap[i].feedback if snap[i].feedback is not None else np.nan for i in range(N_CYLINDERS)])
        tg = np.array([snap[i].target_read if snap[i].target_read is not None else np.nan
                       for i in range(N_CYLINDERS)])
        msg = CylinderState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.position = cal.feedback_to_position(fb).tolist()
        msg.target = cal.target_to_position(tg).tolist()
        msg.current = [float(snap[i].current) for i in range(N_CYLINDERS)]
        msg.error_flags = [int(snap[i].error_flags) & 0xFFFF for i in range(N_CYLINDERS)]
        msg.connected = [bool(snap[i].connected) for i in range(N_CYLINDERS)]
        msg.stopped = self.latch.stopped
        self._pub_state.publish(msg)

    def _thread_problem(self, w: JrkBusWorker, now: float) -> str:
        """Why ``w``'s serial thread cannot be trusted now ('' if it can)."""
        if not w.alive:
            return 'serial thread not running: nothing reaches the controllers'
        age = w.cycle_age(now)
        if age > self.config.cycle_stale_after and w.port_open:
            return f'last bus cycle {age:.1f} s ago (serial thread stuck)'
        return ''

    def _publish_diagnostics(self) -> None:
        if self._pub_diag is None:
            return
        snap = self._snapshot()
        proto = self.config.protocol
        now = time.monotonic()
        problems = {id(w): self._thread_problem(w, now) for w in self._workers}
        held_off = not self._active or self.latch.stopped
        # while a motor is meant to be off its Jrk's serial timeout firing is expected, not a fault
        expected_off = (1 << jrk.ErrorBit.AWAITING_COMMAND) | (1 << jrk.ErrorBit.SERIAL_TIMEOUT)
        statuses = []
        for i in range(N_CYLINDERS):
            st = snap[i]
            w = self._channel_worker[i]
            names = jrk.error_names(st.error_flags, proto)
            off_ok = expected_off if held_off or st.commanded is None else 1 << jrk.ErrorBit.AWAITING_COMMAND
            if problems[id(w)]:
                level, message = DiagnosticStatus.ERROR, problems[id(w)]
            elif not w.port_open:
                level, message = DiagnosticStatus.ERROR, f'port lost: {w.port_error}'
            elif not st.connected:
                level, message = DiagnosticStatus.ERROR, st.problem or 'no answer'
            elif st.error_flags & ~off_ok:
                level, message = DiagnosticStatus.ERROR, ', '.join(names)
            elif st.missed_in_a_row:
                level = DiagnosticStatus.WARN
                message = f'{st.problem}: {st.missed_in_a_row} read(s) in a row missed'
            elif st.error_flags:
                level = DiagnosticStatus.OK
                message = 'motor off (awaiting command)' + (': stopped (latched)' if self.latch.stopped else '')
            else:
                level, message = DiagnosticStatus.OK, 'ok'
            kv = {'error_flags_halting': f'0x{st.error_flags:04X}',
                  'error_names': ' '.join(names),
                  'errors_occurred': ' '.join(jrk.error_names(st.errors_occurred, proto)),
                  'feedback': str(st.feedback), 'target': str(st.target_read),
                  'current_A': f'{st.current:.3f}', 'read_timeouts': str(st.timeouts),
                  'missed_in_a_row': str(st.missed_in_a_row),
                  'bad_responses': str(st.bad_responses), 'reconnects': str(w.health.reconnects),
                  'motor_off_resent': str(st.off_resent), 'stopped': str(self.latch.stopped),
                  'serial_timeout_read_back': {None: 'not checked', True: 'yes', False: 'NO'}[st.serial_timeout_ok],
                  **{k: str(v) for k, v in self.counters.items()}}
            statuses.append(diagnostics.status(
                f'{self.get_name()}: cylinder {i}', level, message, kv,
                hardware_id=f'jrk {w.port_config.url}' + (f' #{st.device}' if st.device is not None else '')))
        statuses += [self._bus_status(w, problems[id(w)], now) for w in self._workers]
        self._pub_diag.publish(diagnostics.array(self, statuses))

    def _bus_status(self, w: JrkBusWorker, problem: str, now: float) -> DiagnosticStatus:
        """One port's serial thread, the stop latch and the serial timeout, after the cylinders."""
        h, c = w.health, self.config
        recent = h.exceptions and now - h.t_last_exception < 10.0
        if problem:
            level, message = DiagnosticStatus.ERROR, problem
        elif recent:
            level, message = DiagnosticStatus.ERROR, f'serial thread recovering from {h.last_exception}'
        elif not w.port_open:
            level, message = DiagnosticStatus.ERROR, f'port lost: {w.port_error}'
        elif self.latch.stopped:
            level, message = DiagnosticStatus.WARN, 'stopped (latched): motors off until cylinders/enable'
        elif h.exceptions:
            level, message = DiagnosticStatus.WARN, f'{h.exceptions} exception(s) in the serial thread so far'
        else:
            level, message = DiagnosticStatus.OK, 'ok'
        timeout = ('off' if c.serial_timeout == 0 else f'{c.serial_timeout:g} s') if c.protocol == 'g2' \
            else 'not settable over serial (original jrk)'
        snap = w.snapshot()
        kv = {'thread_alive': w.alive, 'last_cycle_age_s': f'{w.cycle_age(now):.3f}', 'cycles': h.cycles,
              'exceptions': h.exceptions, 'last_exception': h.last_exception, 'port_errors': h.port_errors,
              'reconnects': h.reconnects, 'motor_off_flushes': w.stats.off_flushes,
              'motor_off_resent': sum(st.off_resent for st in snap.values()), 'jrk_serial_timeout': timeout,
              'serial_timeout_read_back': sum(bool(st.serial_timeout_ok) for st in snap.values()),
              **self.latch.counts()}
        return diagnostics.status(f'{self.get_name()}: bus {w.port_config.url}', level, message, kv,
                                  hardware_id=f'jrk {w.port_config.url}')


def make_node(**node_kwargs) -> JrkDriver:
    """A :class:`JrkDriver` (kwargs go to the Node constructor: ``context``, ``cli_args``,
    ``parameter_overrides``, ...), for composition by ``softarm_bringup``."""
    return JrkDriver(**node_kwargs)


def main(args=None) -> int:
    """Spin the driver; 2 if a parameter is refused or an autostart configure fails."""
    # single-threaded is enough: every callback is short (serial I/O is on the bus threads)
    return run(make_node, NODE_NAME, SingleThreadedExecutor, args)


if __name__ == '__main__':
    raise SystemExit(main())
