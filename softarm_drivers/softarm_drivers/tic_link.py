"""The serial side of the Tic stages (``rotary_stage``, ``linear_stage``): a thread that talks to one Pololu Tic.

ROS-free. Each poll (``poll_period``) it writes the queued commands, then reads the status block
(offset 0x00, 8 bytes: operation state, misc flags, error status, errors occurred), the motion
block (0x22, 8 bytes: current position, current velocity) and the target position. While
energized every read request carries a "Reset command timeout" (so the Tic's own command timeout
only fires when this thread stops): the Tic hears one at least every ``response_timeout``, however
slow a poll of three reads is.

The thread is a :class:`~softarm_drivers.worker.SerialWorker`: a lost port is closed, reported and
reopened with exponential backoff (``init_packets`` go out first when it is back); any other
exception in a poll is logged (traceback once, then counted), the stage is halted, de-energized
and put in safe start through the port, the keepalive stops (the Tic's own command timeout then
holds it safe as well) and the port is reopened the same way. The thread never ends by itself.

:meth:`TicLink.read_setting` reads one of the Tic's settings (e.g. its command timeout) before the
thread runs. :attr:`TicLink.on_status` is called on the thread after every status poll.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Callable

import serial

from softarm.protocols import tic
from softarm_drivers.worker import SerialWorker


#: Consecutive unanswered status polls after which the Tic counts as not answering.
MISSED_POLLS_LIMIT = 3


@dataclass(frozen=True)
class TicLinkConfig:
    url: str
    baud_rate: int = 115200
    device: int | None = 14
    crc: bool = False
    poll_period: float = 0.02
    response_timeout: float = 0.2
    backoff_initial: float = 0.2
    backoff_max: float = 5.0


@dataclass
class TicStatus:
    """What the Tic said last (microsteps, microsteps/s)."""

    connected: bool = False
    operation_state: int = 0
    misc_flags: int = 0
    error_status: int = 0
    errors_occurred: int = 0         #: OR of every read (read with 0xA2, which clears it)
    position: int = 0
    velocity: float = 0.0
    target_position: int = 0
    t_update: float = 0.0
    timeouts: int = 0
    missed_in_a_row: int = 0         #: status polls without an answer since the last answer
    reconnects: int = 0
    polls: int = 0                   #: successful status reads so far

    @property
    def energized(self) -> bool:
        return bool(self.misc_flags >> tic.MiscFlag.ENERGIZED & 1)

    @property
    def homing(self) -> bool:
        return bool(self.misc_flags >> tic.MiscFlag.HOMING_ACTIVE & 1)

    @property
    def position_uncertain(self) -> bool:
        return bool(self.misc_flags >> tic.MiscFlag.POSITION_UNCERTAIN & 1)


class TicLink(SerialWorker):
    """One Tic on one port, served on a thread; commands are queued, status is snapshotted."""

    def __init__(self, config: TicLinkConfig, log=None) -> None:
        super().__init__(f'tic {config.url}', log, config.backoff_initial, config.backoff_max)
        self.config = config
        self._lock = threading.Lock()
        self._written = threading.Condition(self._lock)   # notified when the queue went out
        self._queue: list[bytes] = []
        self._status = TicStatus()
        self._serial = None
        self.keepalive = False
        #: packets re-sent first whenever the port comes back (a replugged Tic starts from reset)
        self.init_packets: list[bytes] = []
        self.sent: list[bytes] = []   #: every packet written (kept short; for diagnostics / tests)
        #: called on the thread after each status poll, answered or not (the node wakes a waiting
        #: goal with it); must not block; what it raises is logged, not taken as the poll's failure
        self.on_status: Callable[[], None] | None = None

    # -- node side --------------------------------------------------------------------------
    def open(self) -> None:
        self._open_port()

    def probe(self) -> bool:
        """Read the status once (before the thread runs)."""
        return self._poll_status()

    def read_setting(self, offset: int, length: int) -> bytes | None:
        """Read ``length`` bytes of the Tic's settings from ``offset`` ("Get setting"; before the
        thread runs); ``None`` without an answer."""
        return self._read(offset, length, tic.Cmd.GET_SETTING)

    def send(self, *packets: bytes) -> None:
        """Queue packets for the next poll (in order)."""
        with self._lock:
            self._queue.extend(packets)
        self.wake()

    def wait_sent(self, timeout: float) -> bool:
        """Block until the queued packets are written (or ``timeout`` s; at once while the thread
        is not running or the port is closed); ``True`` if the queue is empty."""
        with self._written:
            return self._written.wait_for(lambda: not self._queue or not self.alive or not self.port_open, timeout)

    def cmd(self, command: int, value: int | None = None) -> bytes:
        """Encode a command for this link's device number and CRC setting."""
        c, d, crc = tic.Cmd(command), self.config.device, self.config.crc
        if c in tic.QUICK:
            return tic.quick(c, d, crc)
        if c in tic.WRITE7:
            return tic.write7(c, value, d, crc)
        return tic.write32(c, value, d, crc)

    def status(self) -> TicStatus:
        with self._lock:
            st = TicStatus(**vars(self._status))
        st.reconnects = self.health.reconnects
        return st

    @property
    def port_open(self) -> bool:
        return self._serial is not None

    # -- thread -----------------------------------------------------------------------------
    def _open_port(self) -> None:
        self._serial = serial.serial_for_url(self.config.url, baudrate=self.config.baud_rate,
                                             timeout=0.002, write_timeout=1.0)
        self._serial.reset_input_buffer()
        self.port_error = ''

    def _close_port(self) -> None:
        s, self._serial = self._serial, None
        if s is not None:
            try:
                s.close()
            except (serial.SerialException, OSError):
                pass
        with self._written:
            self._status.connected = False
            self._written.notify_all()

    def _on_reopen(self) -> None:
        with self._lock:
            self._queue[:0] = list(self.init_packets)

    def _make_safe_on_port(self) -> None:
        """Halt, de-energize and safe start now; no keepalive, and nothing energizes on reopen."""
        self.keepalive = False
        packets = [self.cmd(tic.Cmd.HALT_AND_HOLD), self.cmd(tic.Cmd.DEENERGIZE),
                   self.cmd(tic.Cmd.ENTER_SAFE_START)]
        with self._written:
            self._queue = []
            self.init_packets = [p for p in self.init_packets if p not in (
                self.cmd(tic.Cmd.ENERGIZE), self.cmd(tic.Cmd.EXIT_SAFE_START))]
            self._written.notify_all()
        if self._serial is not None:
            self._serial.write(b''.join(packets))
            self._serial.flush()

    def _cycle(self) -> None:
        t0 = time.monotonic()
        with self._lock:
            out, self._queue = b''.join(self._queue), []
        if out:
            self._serial.write(out)
            self.sent = (self.sent + [out])[-50:]
        with self._written:
            self._written.notify_all()
        self._poll_status()
        self._status_read()
        self._wait(max(0.0, self.config.poll_period - (time.monotonic() - t0)))

    def _status_read(self) -> None:
        hook = self.on_status
        if hook is None:
            return
        try:
            hook()
        except Exception as e:  # noqa: BLE001 - the hook's fault, not the port's: report it
            self._log('error', f'{self.name}: on_status raised {type(e).__name__}: {e}')

    def _read(self, offset: int, length: int, cmd=tic.Cmd.GET_VARIABLE) -> bytes | None:
        c = self.config
        # A whole answer that arrived after the last read timed out would otherwise be taken as
        # this request's answer, and every read after it would stay one answer behind.
        self._serial.reset_input_buffer()
        req = tic.block_read(offset, length, c.device, c.crc, cmd)
        if self.keepalive:
            req = self.cmd(tic.Cmd.RESET_COMMAND_TIMEOUT) + req
        self._serial.write(req)
        deadline = time.monotonic() + c.response_timeout + 10.0 / c.baud_rate * (length + len(req))
        data = bytearray()
        while len(data) < length:
            chunk = self._serial.read(length - len(data))
            data += chunk
            if not chunk and time.monotonic() > deadline:
                break
        if len(data) != length:
            if data:
                self._serial.reset_input_buffer()
            return None
        return bytes(data)

    def _poll_status(self) -> bool:
        a = self._read(tic.Var.OPERATION_STATE, 8, tic.Cmd.GET_VARIABLE_AND_CLEAR_ERRORS_OCCURRED)
        b = self._read(tic.Var.CURRENT_POSITION, 8) if a is not None else None
        t = self._read(tic.Var.TARGET_POSITION, 4) if b is not None else None
        with self._lock:
            st = self._status
            if t is None:
                st.timeouts += 1
                st.missed_in_a_row += 1
                # One late or garbled answer is not a lost Tic (it would abort a rotation): only
                # MISSED_POLLS_LIMIT polls in a row without an answer mark it disconnected.
                if st.connected and st.missed_in_a_row >= MISSED_POLLS_LIMIT:
                    self._log('warn', f'Tic on {self.config.url}: no answer')
                    st.connected = False
                return False
            st.missed_in_a_row = 0
            va = tic.decode_block(0, a)
            vb = tic.decode_block(tic.Var.CURRENT_POSITION, b)
            st.operation_state, st.misc_flags = va['operation_state'], va['misc_flags']
            st.error_status = va['error_status']
            st.errors_occurred |= va['errors_occurred']
            st.position = vb['current_position']
            st.velocity = vb['current_velocity'] / tic.SPEED_UNITS_PER_S
            st.target_position = tic.decode_block(tic.Var.TARGET_POSITION, t)['target_position']
            st.t_update = time.monotonic()
            st.polls += 1
            if not st.connected:
                self._log('info', f'Tic on {self.config.url}: answering')
            st.connected = True
            return True
