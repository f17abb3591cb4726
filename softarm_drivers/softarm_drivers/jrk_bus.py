"""The serial side of ``jrk_driver``: one thread per port, commanding and reading the Jrks.

ROS-free (pyserial + :mod:`softarm.protocols.jrk`), so it is tested and benchmarked without a
graph. The node puts targets in (:meth:`JrkBusWorker.set_targets`), takes snapshots out
(:meth:`JrkBusWorker.snapshot`) and never waits on the wire.

Schedule of one cycle on a port: every channel's "Set target" (4 bytes in Pololu protocol, 2 in
compact, +1 with CRC) or one "Motor off" when its motor was turned off, sent as one burst; then
``reads_per_cycle`` controllers, round-robin, are read: feedback (0xA5), target (0xA3), current
(0xBA on the G2 in mA, 0x8F on the original jrk), error flags halting (0xB3, which also clears the
latched errors: the answer is kept), and about once a second error flags occurred (0xB5, which
clears that register: OR-ed into :attr:`ChannelState.errors_occurred`). The requests of all the
controllers that answered last time go out back to back in the same burst as the targets and are
answered in order: one round trip per cycle. The batch is trusted only when every byte came, every
value is in range and each controller reports the target it was just sent; otherwise, and always
for a controller that did not answer last time, each is read on its own, so a silent or garbling
controller costs a timeout and is named, and cannot shift another's answer. One missed answer
is counted and reported, not a lost controller: only ``missed_reads_limit`` unanswered (or
garbled) reads in a row mark it disconnected (a loaded host can delay a single answer).

The thread is a :class:`~softarm_drivers.worker.SerialWorker`: a port that fails to open or fails
mid-cycle is closed, reported and reopened with exponential backoff, and the targets are re-sent
on the first cycle after it returns; any other exception in a cycle is logged (traceback once, then
counted), every motor is turned off through the port and the targets are dropped (the motors stay
off until the next command), and the port is reopened the same way. The thread never ends by
itself: its liveness and the age of its last cycle are for ``/diagnostics``.

Writing: a burst's packets are queued and written as the wire frees, never more than
``WRITE_LEAD`` s of bytes ahead of it (a whole cycle's burst would otherwise sit in the OS and USB
buffers ahead of anything written later); the line stays as busy as before.

New targets do not wait for the next cycle: :meth:`JrkBusWorker.set_targets` wakes the thread
(also out of the read it waits in). A "Set target" still queued takes its channel's newest target
when it is written (late binding: no extra bytes); a changed channel with no packet queued gets
one at once, ahead of the queued read requests (at most ``OVERTAKE_BYTES`` per cycle, so reads are
never starved by a stream of commands) or, while the line waits for the controllers' answers with
nothing left to write (RX and TX are separate wires), as many as the answers still take. The next
cycle re-sends every target as before (the keep-alive of the Jrks' serial timeout). A batch
read-back of a controller may then show either target.

Motors off: :meth:`JrkBusWorker.motors_off` wakes the thread, and its "Motor off" packets go out
at once, even in the middle of a cycle (between a read request and its answer), ahead of the
packets still queued; a queued "Set target" of a controller turned off is dropped. When every
controller of a shared bus goes off together (a stop, deactivate) the first packet is the compact
protocol's one-byte "Motor off" (0xFF), which every Jrk on the line obeys (0J73 Sec. 12, 0J38 Sec.
4.c: compact commands reach all devices; ``BusConfig.broadcast_off``), then one per device, so a
stop reaches all 16 within one bus cycle. A controller the driver wants off (not commanding, or no
target) whose read-back does not show "awaiting command" (the Jrk's motor-off flag) is sent
"Motor off" again, so one lost byte cannot leave a motor on.

Serial timeout (G2, ``BusConfig.serial_timeout``): written to each Jrk's RAM settings when the
port opens (configure, and again after a reconnect, since a Jrk that lost power reloads them from
EEPROM) and when a controller answers again after a loss, and read back once at configure
(:meth:`JrkBusWorker.configure_controllers`). A Jrk that hears no "Set target" for that long stops
its motor by itself: a dead driver or host leaves every motor off.
"""
from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import serial

from softarm.protocols import jrk
from softarm_drivers.worker import SerialWorker

AWAITING = 1 << jrk.ErrorBit.AWAITING_COMMAND

#: How often each controller's "error flags occurred" is read (and cleared), s.
OCCURRED_PERIOD = 1.0


@dataclass(frozen=True)
class PortConfig:
    """One serial port and the controllers on it.

    :ivar url: pyserial port or URL (``/dev/ttyACM0``, ``socket://host:port``, a pty path).
    :ivar channels: cylinder indices on this port.
    :ivar devices: Pololu device number per channel, or ``None`` each for the compact protocol
        (one controller per port).
    """

    url: str
    channels: tuple[int, ...]
    devices: tuple[int | None, ...]


@dataclass(frozen=True)
class BusConfig:
    """Serial settings shared by every port (units: s, bit/s, target units/s)."""

    baud_rate: int = 115200
    protocol: str = 'g2'
    crc: bool = False
    reads_per_cycle: int = 4
    response_timeout: float = 0.02
    missed_reads_limit: int = 3        #: unanswered reads in a row before "disconnected"
    backoff_initial: float = 0.2
    backoff_max: float = 5.0
    max_rate_units: tuple[float, ...] | None = None   #: per channel, units/s; None = no limit
    min_cycle_period: float = 0.0
    #: the Jrks' serial timeout to set, s (0 = off); None = leave their setting alone (G2 only)
    serial_timeout: float | None = None
    #: per channel (gain, offset): target units = gain * feedback units + offset, for the rate
    #: limit's first step (it ramps from where the piston is); None = the same units
    feedback_to_target: tuple[tuple[float, float], ...] | None = None
    #: when every controller of a shared bus goes off, lead with the compact one-byte "Motor off"
    #: that all Jrks on the line obey (False if other devices share the line, or a Jrk's compact
    #: protocol is disabled and the per-device packets are to be the only ones)
    broadcast_off: bool = True


@dataclass
class ChannelState:
    """What the driver knows about one controller (units: Jrk units, A)."""

    device: int | None
    commanded: int | None = None        #: the target asked for; None = motor off
    sent: float | None = None           #: rate-limited target last sent
    sent_at: float | None = None        #: monotonic s when ``sent`` was computed (the rate limit's dt)
    off_pending: bool = False
    feedback: int | None = None
    target_read: int | None = None
    current: float = math.nan
    error_flags: int = 0                #: last "error flags halting" read (kept: the read clears)
    errors_occurred: int = 0            #: OR of every "error flags occurred" read
    connected: bool = False
    problem: str = 'not read yet'       #: what went wrong last ('' after an answer)
    missed_in_a_row: int = 0            #: reads without a valid answer since the last one
    reads_ok: int = 0
    timeouts: int = 0
    bad_responses: int = 0
    last_ok: float = 0.0
    last_occurred_read: float = 0.0
    off_resent: int = 0                 #: "Motor off" sent again because the read-back showed it on
    settings_pending: bool = False      #: RAM settings (serial timeout) to write on the next cycle
    serial_timeout_ok: bool | None = None   #: read back as set at configure (None = not checked)


@dataclass
class BusStats:
    cycles: int = 0
    bytes_written: int = 0
    bytes_read: int = 0
    commands: int = 0
    state_reads: int = 0
    batch_fallbacks: int = 0
    off_flushes: int = 0            #: "Motor off" packets written in the middle of a cycle
    fresh_targets: int = 0          #: "Set target" packets rebuilt or written mid-cycle for a new command
    t_start: float = field(default_factory=time.monotonic)


class JrkBusWorker(SerialWorker):
    """Drive the controllers of one :class:`PortConfig` on a thread.

    :param port: the port and its channels.
    :param config: serial settings.
    :param log: called with ``(level, message)`` from the worker thread (``level`` in
        ``'info' | 'warn' | 'error'``); must not block.
    """

    def __init__(self, port: PortConfig, config: BusConfig, log=None) -> None:
        if config.missed_reads_limit < 1:
            raise ValueError(f'missed_reads_limit must be >= 1, got {config.missed_reads_limit}')
        if config.reads_per_cycle < 1:   # 0: nothing ever read, a dead controller never noticed
            raise ValueError(f'reads_per_cycle must be >= 1, got {config.reads_per_cycle}')
        self._cs = {'g2': jrk.G2, 'legacy': jrk.LEGACY}[config.protocol]
        if config.serial_timeout is not None:
            if config.serial_timeout and not self._cs.ram_settings:
                raise ValueError('the original jrk (protocol legacy) has no serial command that sets its '
                                 'serial timeout: set it with the Jrk Configuration Utility')
            jrk.serial_timeout_units(config.serial_timeout)   # raises ValueError for a bad value
        super().__init__(f'jrk-bus {port.url}', log, config.backoff_initial, config.backoff_max)
        self.port_config = port
        self.config = config
        self.channels = {c: ChannelState(d) for c, d in zip(port.channels, port.devices)}
        self.stats = BusStats()
        self._lock = threading.Lock()
        self._sent = threading.Condition(self._lock)   # notified when "Motor off" went out
        self._serial: serial.SerialBase | None = None
        self._rr = 0
        self.commanding = False
        self._off_requested = False
        self._wire_free = 0.0       # monotonic time the bytes written so far are off the wire
        self._tx: deque[tuple[int | None, str, bytes]] = deque()   # (channel, kind, packet) to write
        self._dropped: set[int] = set()   # channels whose queued target a "Motor off" dropped
        self._fresh = False         # set_targets changed a target since the last packets were built
        self._fresh_gen_seen: dict[int, bool] = {}   # per channel: changed since its packet was built
        self._fresh_sent: dict[int, set[int]] = {}   # targets written mid-cycle, per channel
        self._overtaken = 0         # bytes of new targets put ahead of queued packets this cycle
        self._reads = [jrk.Var.FEEDBACK, jrk.Var.TARGET,
                       jrk.Var.CURRENT if self._cs.current_ma else jrk.Var.CURRENT_LOW_RES,
                       jrk.Var.ERROR_FLAGS_HALTING]

    # -- node side (any thread) ---------------------------------------------------------------
    @property
    def port_open(self) -> bool:
        return self._serial is not None

    def open(self) -> None:
        """Open the port now (configure): raises ``serial.SerialException`` if it cannot."""
        self._open_port()

    def probe(self) -> dict[int, bool]:
        """Read every controller once (before the thread runs); ``{channel: answered}``."""
        out = {}
        for ch in self.channels:
            out[ch] = self._read_state(ch, time.monotonic(), [])
        return out

    def configure_controllers(self) -> dict[int, bool | None]:
        """Write the RAM settings (the serial timeout) to every controller and read them back
        (before the thread runs, or on it); ``{channel: read back as written}`` (``None`` when
        there is nothing to set)."""
        out = {ch: self._write_settings(ch, verify=True) for ch in self.channels}
        with self._lock:
            for ch, ok in out.items():
                self.channels[ch].serial_timeout_ok = ok
        return out

    def set_targets(self, targets: dict[int, int]) -> None:
        """New targets (Jrk units) for some channels; those that changed go out in the cycle in
        progress where the line allows (see the module docstring), every one again each cycle."""
        changed = False
        with self._lock:
            for ch, t in targets.items():
                st = self.channels.get(ch)
                if st is not None and st.commanded != int(t):
                    st.commanded = int(t)
                    self._fresh_gen_seen[ch] = True
                    changed = True
            if changed:
                self._fresh = True
        if changed:
            self.wake()
            s = self._serial
            cancel = getattr(s, 'cancel_read', None)
            if cancel is not None:     # out of a read the thread waits in (posix ports)
                try:
                    cancel()
                except (OSError, ValueError, serial.SerialException):
                    pass

    def motors_off(self, channels=None) -> None:
        """Turn motors off (all by default): "Motor off" goes out now, within the current cycle."""
        with self._lock:
            for ch, st in self.channels.items():
                if channels is None or ch in channels:
                    st.commanded = None
                    st.sent = None
                    st.off_pending = True
            self._off_requested = True
        self.wake()

    def wait_off_sent(self, timeout: float) -> bool:
        """Block until every "Motor off" asked for is on the wire (or ``timeout`` s; not while the
        port is closed); ``True`` if none is pending."""
        with self._sent:
            return self._sent.wait_for(lambda: not self.port_open or not any(
                st.off_pending for st in self.channels.values()), timeout)

    def set_commanding(self, on: bool) -> None:
        with self._lock:
            self.commanding = on

    def snapshot(self) -> dict[int, ChannelState]:
        """A copy of every channel's state."""
        with self._lock:
            return {c: ChannelState(**vars(s)) for c, s in self.channels.items()}

    # -- worker thread ------------------------------------------------------------------------
    def _open_port(self) -> None:
        s = serial.serial_for_url(self.port_config.url, baudrate=self.config.baud_rate,
                                  timeout=0.002, write_timeout=1.0)
        try:
            s.reset_input_buffer()
        except (serial.SerialException, OSError):
            pass
        self._serial = s
        self.port_error = ''

    def _close_port(self) -> None:
        self._tx.clear()            # nothing queued for the old line goes to the new one
        s, self._serial = self._serial, None
        if s is not None:
            try:
                s.close()
            except (serial.SerialException, OSError):
                pass
        with self._sent:
            for st in self.channels.values():
                st.connected = False
            self._sent.notify_all()

    def _on_reopen(self) -> None:
        with self._lock:   # re-send every target on the first cycle back; motors off stay off
            for st in self.channels.values():
                if st.commanded is None and st.sent is None:
                    st.off_pending = True
        self.configure_controllers()

    def _make_safe_on_port(self) -> None:
        """Every motor off through the port now, and the targets dropped (after an exception)."""
        self._tx.clear()
        with self._lock:
            for st in self.channels.values():
                st.commanded = None
                st.sent = None
                st.off_pending = True
            off = b''.join(p[2] for p in self._off_packets())
        if self._serial is not None:
            self._write(off)
            self._serial.flush()
        with self._sent:
            self._sent.notify_all()

    def _write_settings(self, ch: int, verify: bool) -> bool | None:
        """The serial timeout to controller ``ch``; read back if ``verify`` (True if it matched)."""
        if self.config.serial_timeout is None:
            return None
        st, crc = self.channels[ch], self.config.crc
        units = jrk.serial_timeout_units(self.config.serial_timeout)
        self._write(jrk.set_ram_settings(jrk.Setting.SERIAL_TIMEOUT, units.to_bytes(2, 'little'), st.device, crc))
        if not verify:
            return None
        self._serial.reset_input_buffer()
        self._write(jrk.get_ram_settings(jrk.Setting.SERIAL_TIMEOUT, 2, st.device, crc))
        data = self._read_exact(2, self.config.response_timeout + 10.0 / self.config.baud_rate * 16)
        return len(data) == 2 and int.from_bytes(data, 'little') == units

    def _off_packets(self) -> list[tuple[int | None, str, bytes]]:
        """ "Motor off" for every channel waiting for one (lock held), led by the compact one-byte
        broadcast when that is all of a shared bus's controllers."""
        crc = self.config.crc
        offs = [(ch, 'off', jrk.motor_off(st.device, crc)) for ch, st in self.channels.items() if st.off_pending]
        for ch, _, _ in offs:
            self.channels[ch].off_pending = False
        self.stats.commands += len(offs)
        devices = [st.device for st in self.channels.values()]
        if (self.config.broadcast_off and len(offs) == len(self.channels) > 1
                and all(d is not None for d in devices)):
            offs.insert(0, (None, 'off', jrk.motor_off(None, crc)))
        return offs

    def _motion_packets(self, now: float, sent_now: dict[int, int]) -> list[tuple[int | None, str, bytes]]:
        """This cycle's "Motor off" / "Set target" / RAM settings packets (call with the lock held)."""
        crc = self.config.crc
        pk = self._off_packets()
        for ch, st in self.channels.items():
            if st.settings_pending:
                st.settings_pending = False
                units = jrk.serial_timeout_units(self.config.serial_timeout)
                pk.append((ch, 'settings', jrk.set_ram_settings(
                    jrk.Setting.SERIAL_TIMEOUT, units.to_bytes(2, 'little'), st.device, crc)))
            if any(c == ch and kind == 'off' for c, kind, _ in pk):
                continue
            if self.commanding and st.commanded is not None:
                sent_now[ch] = self._next_target(ch, st, now)
                self._fresh_gen_seen[ch] = False
                pk.append((ch, 'target', jrk.set_target(sent_now[ch], st.device, crc)))
                self.stats.commands += 1
        self._off_requested = False
        self._fresh = False
        return pk

    def _next_target(self, ch: int, st: ChannelState, now: float) -> int:
        """The target to send ``ch`` at monotonic time ``now`` (s): its command, moved at most
        ``max_rate_units`` times the time since the last one was sent (lock held); Jrk units."""
        rates, fb_map = self.config.max_rate_units, self.config.feedback_to_target
        t = float(st.commanded)
        dt = 0.0
        if rates is not None and st.sent is None and st.feedback is not None:
            gain, offset = fb_map[ch] if fb_map is not None else (1.0, 0.0)
            st.sent = gain * st.feedback + offset      # ramp from where the piston is
        elif st.sent_at is not None:
            dt = max(0.0, now - st.sent_at)
        if rates is not None and st.sent is not None and rates[ch] > 0:
            step = rates[ch] * dt
            t = st.sent + max(-step, min(step, t - st.sent))
        st.sent = t
        st.sent_at = now
        return int(round(t))

    def _flush_fresh(self, max_bytes: int) -> None:
        """Write a "Set target" now for the channels whose target changed and has no packet in the
        queue (a queued one is late-bound): at least one, then as many as take at most
        ``max_bytes``; the others ride the next cycle's burst. With the queue empty (the line
        waits for answers) they are queued; otherwise they go ahead of it, taking from the
        cycle's ``OVERTAKE_BYTES``, so that queued read requests wait at most that long."""
        crc = self.config.crc
        overtake = bool(self._tx)
        if overtake:
            max_bytes = min(max_bytes, OVERTAKE_BYTES - self._overtaken)
            if max_bytes <= 0:
                return            # this cycle's reads have waited enough: the answer wait or the next burst
        queued = {p[0] for p in self._tx if p[1] == 'target'}
        with self._lock:
            self._fresh = False
            if not self.commanding:
                return
            now = time.monotonic()
            pk = []
            for ch, st in self.channels.items():
                if st.commanded is None or st.off_pending or st.sent is None or ch in queued:
                    continue      # off, never sent (the cycle starts its ramp), or late-bound
                if int(round(st.sent)) == st.commanded:
                    continue      # the target on the wire is this one
                packet = jrk.set_target(int(round(st.commanded)), st.device, crc)
                if pk and sum(len(p[2]) for p in pk) + len(packet) > max_bytes:
                    self._fresh = overtake        # the rest in the answer wait, else the next burst
                    break
                units = self._next_target(ch, st, now)
                self._fresh_gen_seen[ch] = False
                self._fresh_sent.setdefault(ch, set()).add(units)
                pk.append((ch, 'target', jrk.set_target(units, st.device, crc)))
                self.stats.commands += 1
        if not pk:
            return
        self.stats.fresh_targets += len(pk)
        if overtake:
            self._overtaken += sum(len(p[2]) for p in pk)
            self._tx.extendleft(reversed(pk))
            self._pump()
        else:
            self._send(pk)

    def _rebind(self, packet: tuple[int | None, str, bytes]) -> tuple[int | None, str, bytes]:
        """A queued "Set target" about to be written, with its channel's newest target."""
        ch, kind, _ = packet
        if kind != 'target' or not self._fresh_gen_seen.get(ch, True):
            return packet
        with self._lock:
            st = self.channels[ch]
            self._fresh_gen_seen[ch] = False
            if not self.commanding or st.commanded is None or st.off_pending or st.sent is None \
                    or int(round(st.sent)) == st.commanded:
                return packet
            units = self._next_target(ch, st, time.monotonic())
            self._fresh_sent.setdefault(ch, set()).add(units)
            self.stats.fresh_targets += 1
            return ch, kind, jrk.set_target(units, st.device, self.config.crc)

    def _flush_offs(self) -> None:
        """Write the "Motor off" asked for since this cycle's packets were built, now, ahead of
        what is still queued; a queued target of a controller turned off would undo it: dropped."""
        with self._lock:
            offs = self._off_packets()
            self._off_requested = False
        if offs:
            off_chs = {ch for ch, _, _ in offs}
            if None in off_chs:
                off_chs = set(self.channels)
            kept = deque(p for p in self._tx if not (p[1] == 'target' and p[0] in off_chs))
            self._dropped |= {p[0] for p in self._tx if p[1] == 'target' and p[0] in off_chs}
            self._tx = kept
            self._write(b''.join(p[2] for p in offs))
            self.stats.off_flushes += 1
        with self._sent:
            self._sent.notify_all()

    # -- the line -----------------------------------------------------------------------------
    def _send(self, packets) -> None:
        """Queue ``packets`` ((channel, kind, bytes)) for the line and write what fits now."""
        self._tx.extend(packets)
        self._pump()

    def _pump(self) -> None:
        """Write queued packets (whole ones) while at most ``WRITE_LEAD`` s of bytes are ahead of
        the wire."""
        bt = 10.0 / self.config.baud_rate
        while self._tx:
            ahead = max(0.0, self._wire_free - time.monotonic())
            if ahead >= WRITE_LEAD:
                return
            out = bytearray(self._rebind(self._tx.popleft())[2])
            while self._tx and ahead + (len(out) + len(self._tx[0][2])) * bt <= WRITE_LEAD:
                out += self._rebind(self._tx.popleft())[2]
            self._write(bytes(out))

    def _drain(self) -> None:
        """Write everything queued (serving a stop meanwhile)."""
        while self._tx:
            if self._off_requested:
                self._flush_offs()
            self._pump()
            if self._tx:
                time.sleep(0.001)   # the worker thread pacing the line: the wire frees meanwhile

    def _cycle(self) -> None:
        now = time.monotonic()
        sent_now: dict[int, int] = {}
        self._dropped = set()
        self._fresh_sent = {}
        self._overtaken = 0
        with self._lock:
            buf = self._motion_packets(now, sent_now)
        chans = list(self.channels)
        k = min(self.config.reads_per_cycle, len(chans))
        chosen = [chans[(self._rr + i) % len(chans)] for i in range(k)]
        self._rr = (self._rr + k) % max(1, len(chans))
        with self._lock:   # one that missed its last answer is read on its own
            batch = [ch for ch in chosen if self.channels[ch].connected
                     and not self.channels[ch].missed_in_a_row]
        solo = [ch for ch in chosen if ch not in batch]
        if batch:
            self._read_batch(batch, now, buf, sent_now)
            buf = []
        for ch in solo:
            self._read_state(ch, now, buf)
            buf = []
        rest = self.config.min_cycle_period - (time.monotonic() - now)
        if buf:     # a write-only cycle: paced by the wire, not by answers
            self._send(buf)
            self._drain()
            t = time.monotonic()
            rest = max(rest, self._wire_free - WRITE_LEAD - t)
        elif k == 0:          # a port with no channels: nothing to read, do not spin hot
            rest = max(rest, 0.005)
        self.stats.cycles += 1
        with self._sent:
            self._sent.notify_all()
        if self._off_requested:
            self._flush_offs()
        elif rest > 0:
            self._wait(rest)

    def _write(self, data: bytes) -> None:
        self._serial.write(data)
        self.stats.bytes_written += len(data)
        self._wire_free = max(self._wire_free, time.monotonic()) + 10.0 / self.config.baud_rate * len(data)

    def _read_exact(self, n: int, budget: float) -> bytes:
        """Read ``n`` bytes within ``budget`` s of the last queued byte's writing, writing the
        queue and any stop meanwhile."""
        deadline = time.monotonic() + budget
        data = bytearray()
        while len(data) < n:
            if self._off_requested:   # a stop does not wait for this answer: the TX line is free
                self._flush_offs()
            if self._fresh:           # nor does a new target
                self._flush_fresh(n - len(data) if not self._tx else OVERTAKE_BYTES)
            self._pump()
            chunk = self._serial.read(n - len(data))
            if chunk:
                data += chunk
            elif self._tx:            # still writing the requests: the wait starts after them
                deadline = max(deadline, time.monotonic() + budget)
            elif time.monotonic() > deadline:
                break
        self.stats.bytes_read += len(data)
        return bytes(data)

    def _request(self, ch: int, now: float) -> tuple[list, bytes, int]:
        """The reads of controller ``ch`` this time: (variables, request bytes, answer length)."""
        st = self.channels[ch]
        reads = list(self._reads)
        if now - st.last_occurred_read >= OCCURRED_PERIOD:
            reads.append(jrk.Var.ERROR_FLAGS_OCCURRED)
        req = b''.join(jrk.read_variable(v, st.device, self.config.crc, self._cs) for v in reads)
        return reads, req, sum(jrk.response_length(v) for v in reads)

    @staticmethod
    def _decode(reads, data: bytes) -> dict | None:
        """Values of ``reads`` from ``data``; ``None`` if they cannot be the Jrk's (out of range)."""
        vals, i = {}, 0
        for v in reads:
            m = jrk.response_length(v)
            vals[v] = jrk.decode_variable(v, data[i:i + m])
            i += m
        if vals[jrk.Var.FEEDBACK] > jrk.TARGET_MAX or vals[jrk.Var.TARGET] > jrk.TARGET_MAX:
            return None
        return vals

    def _apply(self, ch: int, vals: dict, now: float) -> None:
        st = self.channels[ch]
        st.feedback, st.target_read = vals[jrk.Var.FEEDBACK], vals[jrk.Var.TARGET]
        if jrk.Var.CURRENT in vals:
            st.current = vals[jrk.Var.CURRENT] / 1000.0
        else:  # original jrk: raw current byte; its scale depends on the unit's calibration
            st.current = float(vals[jrk.Var.CURRENT_LOW_RES]) * LEGACY_CURRENT_A_PER_UNIT
        st.error_flags = vals[jrk.Var.ERROR_FLAGS_HALTING]
        if ((not self.commanding or st.commanded is None) and not st.error_flags & AWAITING
                and not st.off_pending):
            st.off_pending = True     # wanted off, but its motor is not: the "Motor off" was lost
            st.off_resent += 1
            self._off_requested = True
        if jrk.Var.ERROR_FLAGS_OCCURRED in vals:
            st.errors_occurred |= vals[jrk.Var.ERROR_FLAGS_OCCURRED]
            st.last_occurred_read = now
        if not st.connected:
            self._log('info', f'cylinder {ch} (device {st.device}): answering')
            # back after a loss (maybe power-cycled: RAM settings reloaded from EEPROM)
            st.settings_pending = self.config.serial_timeout is not None and st.reads_ok > 0
        st.connected = True
        st.problem = ''
        st.missed_in_a_row = 0
        st.reads_ok += 1
        st.last_ok = now

    def _read_batch(self, chs: list[int], now: float, prefix: list, sent_now: dict) -> None:
        """Read several controllers with one round trip; fall back to one by one on any doubt.

        The requests go out back to back and the answers come back in order (a Jrk answers a
        one-byte read right after it, in fewer bytes than the next request, so answers never
        overlap). The batch is trusted only if every byte came, every value is in range and every
        controller that was just sent a target reports exactly that target; otherwise (a silent,
        late or garbling controller) each is read again on its own, which attributes the fault.
        """
        plan = [(ch, *self._request(ch, now)) for ch in chs]
        packets = list(prefix) + [(ch, 'read', r) for ch, _, r, _ in plan]
        n = sum(p[3] for p in plan)
        self._drain()
        self._serial.reset_input_buffer()
        self._send(packets)
        wire = 10.0 / self.config.baud_rate * (sum(len(p[2]) for p in packets) + n)
        data = self._read_exact(n, self.config.response_timeout + wire)
        self.stats.state_reads += len(chs)
        decoded, i = [], 0
        if len(data) == n:
            for ch, reads, _, m in plan:
                vals = self._decode(reads, data[i:i + m])
                i += m
                if vals is None or (ch in sent_now and ch not in self._dropped
                                    and vals[jrk.Var.TARGET] != sent_now[ch]
                                    and vals[jrk.Var.TARGET] not in self._fresh_sent.get(ch, ())):
                    break
                decoded.append((ch, vals))
        if len(decoded) == len(plan):
            with self._lock:
                for ch, vals in decoded:
                    self._apply(ch, vals, now)
            return
        self.stats.batch_fallbacks += 1
        if data:
            self._read_exact(256, 2 * self.config.response_timeout)   # let stragglers arrive
        for ch in chs:
            self.stats.state_reads -= 1
            self._read_state(ch, now, [])

    def _read_state(self, ch: int, now: float, prefix: list) -> bool:
        """Ask controller ``ch`` alone for its state (after writing the ``prefix`` packets); True
        if it answered."""
        st = self.channels[ch]
        reads, r, n = self._request(ch, now)
        packets = list(prefix) + [(ch, 'read', r)]
        self._drain()
        self._serial.reset_input_buffer()   # stale bytes (a late or babbling answer) go here
        self._send(packets)
        wire = 10.0 / self.config.baud_rate * (sum(len(p[2]) for p in packets) + n)
        data = self._read_exact(n, self.config.response_timeout + wire)
        self.stats.state_reads += 1
        vals = self._decode(reads, data) if len(data) == n else None
        with self._lock:
            if vals is not None:
                self._apply(ch, vals, now)
                return True
            if len(data) == n:
                st.bad_responses += 1
                st.problem = 'garbled answer (values out of range)'
            elif data:
                st.bad_responses += 1
                st.problem = f'garbled answer ({len(data)} of {n} bytes)'
            else:
                st.timeouts += 1
                st.problem = 'no answer'
            st.missed_in_a_row += 1
            if st.connected and st.missed_in_a_row >= self.config.missed_reads_limit:
                self._log('warn', f'cylinder {ch} (device {st.device}): {st.problem} '
                                  f'({st.missed_in_a_row} reads in a row)')
                st.connected = False
        if data and len(data) != n:   # a partial answer: let the rest of it arrive, then drop it
            self._read_exact(256, 2 * self.config.response_timeout)
            self._serial.reset_input_buffer()
        return False


#: Original jrk "Get current" byte → A. Its scale depends on the unit's current calibration
#: setting, which is not read over serial: NaN (current unknown) until set for your units.
LEGACY_CURRENT_A_PER_UNIT = math.nan
#: The most bytes (as s of wire time) written ahead of the wire: what a stop, and a new target,
#: may wait behind (~17 bytes, four Pololu-protocol packets, at 115200 baud). Measured against the
#: emulator at 360 commands/s: command -> its first "Set target" on the wire p50 1.35 / p99 3.7 ms
#: at 1.5 ms, 3.7 / 15.7 ms at 4 ms; the line stays busy (bus cycles 71/s against 61/s).
WRITE_LEAD = 0.0015
#: Bytes of new targets that may go ahead of a cycle's queued packets (read requests): three
#: Pololu-protocol "Set target"s, so reads wait at most ~2 ms per cycle for a stream of commands.
OVERTAKE_BYTES = 12

