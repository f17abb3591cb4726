"""``jrk_emulator``: N emulated Pololu Jrk controllers on one serial bus (pty or ``socket://``).

The bytes are parsed as the Jrk parses them (:mod:`softarm.protocols.jrk`, shared with the driver):
compact and Pololu protocol, device numbers, optional CRC-7, the G2 command set or the original
jrk's subset (``--protocol legacy``). Each device runs the simulator's position loop
(:class:`softarm_sim.models.jrk_loop.JrkLoop`, in feedback units): the linear actuator moves its
feedback toward the target, first order with time constant ``tau`` and limited to the
actuator's speed (43 mm/s over its 100 mm stroke, paper Sec. 4). Variables read back as the guides
describe them, and the device keeps its own error flags: "awaiting command" at power-up and after
"motor off", serial protocol and CRC errors for malformed input, "serial timeout" when no target,
"motor off" or forced duty cycle came within the serial timeout (if set: at start, or by the G2's
"Set RAM settings" at offset 0x26 in 10 ms units, read back with "Get RAM settings"; the setting
is lost when the emulator restarts, as a real Jrk's RAM copy is at power-up). Serial errors latch
and halt the motor until "error flags halting" (0xB3) is read; reading it also clears them, reading
"error flags occurred" (0xB5) clears that register. Bytes are paced at the baud rate
(:mod:`softarm_sim.serial_emulation`).

For tests and benchmarks each device records the wire times of the "Motor off" packets it carried
out (:attr:`JrkDevice.t_motor_off`, the last; :attr:`JrkDevice.motor_off_times`, the recent ones) and can lose the next "Motor off" packets addressed to it
(:attr:`JrkDevice.lose_motor_offs`: as if a byte of each was lost on the line).

Run: ``jrk_emulator --link /tmp/jrk0 --devices 16`` (pty) or ``jrk_emulator --tcp 5760``; it
prints ``jrk_emulator serving N devices on URL`` and serves until SIGINT/SIGTERM. In-process:
:func:`make_emulator`. It publishes nothing on ROS: in the ``emulated`` bringup the simulator takes
the cylinder positions from the real driver's ``cylinders/state``.
"""
from __future__ import annotations

import argparse
import functools
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field

from softarm.protocols import jrk
from softarm.protocols.pololu import FramingError, Packet
from softarm_sim.models.cylinders import ARRIVE
from softarm_sim.models.jrk_loop import ACTUATOR_SPEED, ACTUATOR_STROKE, MATH, JrkLoop
from softarm_sim.serial_emulation import PacedSerialServer, ServedEmulator

#: The loop lands on its target within the simulator's :data:`~softarm_sim.models.cylinders.ARRIVE`,
#: in feedback units (0..4095 over the actuator's stroke).
_ARRIVE_UNITS = ARRIVE / ACTUATOR_STROKE * jrk.TARGET_MAX


@functools.lru_cache(maxsize=16)
def _loop(tau: float, speed_units: float) -> JrkLoop:
    """The position loop of time constant ``tau`` (s) and speed limit ``speed_units`` (units/s)."""
    return JrkLoop(1.0 / tau, speed_units, arrive=_ARRIVE_UNITS)
#: Longest step the position loop integrates at once, s: a device is advanced to the wire time of
#: each byte it receives, and may have been idle (no bytes) for any time before it.
MAX_STEP = 0.01
#: Bytes of the G2's settings (``JRK_SETTINGS_SIZE``); the RAM copy is what 0xE6 / 0xEA reach.
RAM_SETTINGS_SIZE = 0x76


@dataclass
class JrkDevice:
    """One emulated Jrk with its actuator.

    :ivar device_number: Pololu-protocol device number.
    :ivar feedback: actuator position, Jrk feedback units (0..4095 over
        :data:`~softarm_sim.models.jrk_loop.ACTUATOR_STROKE`).
    :ivar tau: position loop time constant, s.
    :ivar speed_units: speed limit, feedback units per second.
    :ivar serial_timeout: s; 0 = disabled (the Jrk's default); RAM setting 0x26 over serial.
    :ivar dead: a dead device does not answer and does not move.
    :ivar garbage: a broken device answers every read with 0xFF bytes plus one extra byte.
    :ivar lose_motor_offs: the next this many "Motor off" packets addressed to the device are lost.
    :ivar t_motor_off: wire time (s, monotonic) of the last "Motor off" carried out, or None.
    :ivar motor_off_times: wire times of the recent ones (oldest first).
    """

    device_number: int
    feedback: float = 2048.0
    tau: float = 0.05
    speed_units: float = ACTUATOR_SPEED / ACTUATOR_STROKE * jrk.TARGET_MAX
    serial_timeout: float = 0.0
    dead: bool = False
    garbage: bool = False
    lose_motor_offs: int = 0
    target: int = 2048
    halting_active: int = 1 << jrk.ErrorBit.AWAITING_COMMAND
    latched: int = 0
    occurred: int = 1 << jrk.ErrorBit.AWAITING_COMMAND
    duty_cycle: int = 0
    t_last: float | None = None
    t_last_command: float | None = None
    commands: int = 0
    t_motor_off: float | None = None
    motor_off_times: deque = field(default_factory=lambda: deque(maxlen=64))
    motor_offs: int = 0
    ram_settings: bytearray = field(default_factory=lambda: bytearray(RAM_SETTINGS_SIZE))

    @property
    def error_flags_halting(self) -> int:
        return self.halting_active | self.latched

    def raise_error(self, bit: int) -> None:
        """Set (and latch, for serial errors) error ``bit``."""
        mask = 1 << bit
        self.occurred |= mask
        if mask & jrk.SERIAL_ERRORS:
            self.latched |= mask
        else:
            self.halting_active |= mask

    def step(self, t: float) -> None:
        """Advance the actuator to time ``t`` (s), in steps of at most :data:`MAX_STEP`."""
        if self.t_last is None:
            self.t_last = t
            return
        while t - self.t_last > MAX_STEP and not self.at_rest:
            self._advance(self.t_last + MAX_STEP)
        self._advance(t)

    @property
    def at_rest(self) -> bool:
        """Nothing moves until the next command (so a long idle interval is one step)."""
        return self.feedback == self.target or self.dead or bool(self.error_flags_halting)

    def _advance(self, t: float) -> None:
        dt = t - self.t_last
        if dt <= 0:     # wire-stamped bytes may run ahead of an observer's clock: never step back
            return
        self.t_last = t
        if (self.serial_timeout > 0 and self.t_last_command is not None
                and t - self.t_last_command > self.serial_timeout):
            self.raise_error(jrk.ErrorBit.SERIAL_TIMEOUT)
            self.t_last_command = None
        if self.error_flags_halting or self.dead:
            self.duty_cycle = 0
            return
        loop = _loop(self.tau, self.speed_units)
        dx = loop.displacement(self.target - self.feedback, loop.decay(dt, MATH), loop.step_limit(dt), MATH)
        self.feedback += dx
        self.duty_cycle = int(round(jrk.DUTY_CYCLE_MAX * dx / dt / self.speed_units))

    def variables(self) -> bytes:
        """The variable block (G2 Sec. 10 layout), offsets 0x00..0x1A."""
        fb = int(round(min(max(self.feedback, 0.0), jrk.TARGET_MAX)))
        current_ma = int(abs(self.duty_cycle) / jrk.DUTY_CYCLE_MAX * 2000)
        b = bytearray(0x1B)

        def put(off, value, n=2):
            b[off:off + n] = int(value & (1 << 8 * n) - 1).to_bytes(n, 'little')
        put(jrk.Var.INPUT, self.target)
        put(jrk.Var.TARGET, self.target)
        put(jrk.Var.FEEDBACK, fb)
        put(jrk.Var.SCALED_FEEDBACK, fb)
        put(jrk.Var.INTEGRAL, 0)
        put(jrk.Var.DUTY_CYCLE_TARGET, self.duty_cycle)
        put(jrk.Var.DUTY_CYCLE, self.duty_cycle)
        put(jrk.Var.CURRENT_LOW_RES, min(255, current_ma // 16), 1)
        put(jrk.Var.PID_PERIOD_EXCEEDED, 0, 1)
        put(jrk.Var.PID_PERIOD_COUNT, 0)
        put(jrk.Var.ERROR_FLAGS_HALTING, self.error_flags_halting)
        put(jrk.Var.ERROR_FLAGS_OCCURRED, self.occurred)
        put(jrk.Var.FORCE_MODE, 0, 1)
        put(jrk.Var.VIN_VOLTAGE, 12000)
        put(jrk.Var.CURRENT, current_ma)
        return bytes(b)

    def execute(self, pkt: Packet, t: float, protocol: jrk.CommandSet) -> bytes:
        """Carry out one command addressed to this device; return its response bytes."""
        out = self._execute(pkt, t, protocol)
        return b'\xff' * (len(out) + 1) if out and self.garbage else out

    def _execute(self, pkt: Packet, t: float, protocol: jrk.CommandSet) -> bytes:
        c, d = pkt.command, pkt.data
        if self.dead:
            return b''
        if c == jrk.Cmd.MOTOR_OFF and self.lose_motor_offs > 0:
            self.lose_motor_offs -= 1
            return b''
        self.commands += 1
        if 0xC0 <= c <= 0xDF:
            self.target = (c & 0x1F) | d[0] << 5
            self._commanded(t)
        elif c in (jrk.Cmd.SET_TARGET_LOW_RES_FWD, jrk.Cmd.SET_TARGET_LOW_RES_REV):
            mag = d[0]
            if mag == 0 and c == jrk.Cmd.SET_TARGET_LOW_RES_REV:
                self._motor_off(t)
            else:  # analog feedback mode formula (0J38 Sec. 4.e): 2048 ± 16 * magnitude
                self.target = min(jrk.TARGET_MAX, 2048 + (16 * mag if c & 1 else -16 * mag))
                self._commanded(t)
        elif c == jrk.Cmd.MOTOR_OFF:
            self._motor_off(t)
        elif c in (jrk.Cmd.FORCE_DUTY_CYCLE, jrk.Cmd.FORCE_DUTY_CYCLE_TARGET):
            self.t_last_command = t  # accepted; the emulated loop ignores forced duty
        elif c == jrk.Cmd.GET_VARIABLES:
            offset, length = d
            block = self.variables()
            return (block + bytes(max(0, offset + length - len(block))))[offset:offset + length]
        elif c == jrk.Cmd.SET_RAM_SETTINGS:
            offset, data = jrk.decode_ram_settings_write(d)
            if offset + len(data) > RAM_SETTINGS_SIZE:
                self.raise_error(jrk.ErrorBit.SERIAL_PROTOCOL)
                return b''
            self._sync_ram()
            self.ram_settings[offset:offset + len(data)] = data
            s = jrk.Setting.SERIAL_TIMEOUT
            self.serial_timeout = int.from_bytes(self.ram_settings[s:s + 2], 'little') * jrk.SERIAL_TIMEOUT_UNIT
        elif c == jrk.Cmd.GET_RAM_SETTINGS:
            offset, length = d
            self._sync_ram()
            return bytes(self.ram_settings[offset:offset + length]).ljust(length, b'\0')
        elif jrk.Cmd.GET_VARIABLE_8 <= c <= 0x9F or jrk.Cmd.GET_VARIABLE_16 <= c <= 0xBF:
            n = 1 if c <= 0x9F else 2
            off = c - (jrk.Cmd.GET_VARIABLE_8 if n == 1 else jrk.Cmd.GET_VARIABLE_16)
            block = self.variables() + bytes(64)
            out = block[off:off + n]
            if off == jrk.Var.ERROR_FLAGS_HALTING and n == 2:
                self.latched = 0
            elif off == jrk.Var.ERROR_FLAGS_OCCURRED and n == 2:
                self.occurred = 0
            return out
        return b''

    def _commanded(self, t: float) -> None:
        self.halting_active &= ~(1 << jrk.ErrorBit.AWAITING_COMMAND)
        self.t_last_command = t

    def _motor_off(self, t: float) -> None:
        self.halting_active |= 1 << jrk.ErrorBit.AWAITING_COMMAND
        self.occurred |= 1 << jrk.ErrorBit.AWAITING_COMMAND
        self.t_last_command = t
        self.t_motor_off = t
        self.motor_off_times.append(t)
        self.motor_offs += 1

    def _sync_ram(self) -> None:
        """The serial timeout attribute into the RAM settings (tests may set the attribute)."""
        s = jrk.Setting.SERIAL_TIMEOUT
        units = min(0xFFFF, int(round(self.serial_timeout / jrk.SERIAL_TIMEOUT_UNIT)))
        self.ram_settings[s:s + 2] = units.to_bytes(2, 'little')


@dataclass
class JrkBus:
    """The devices sharing one serial line, and the line's parser.

    Every device sees every byte: a Pololu-protocol packet is carried out by the device with that
    number; a compact-protocol packet by all of them (so on a shared bus a compact read makes
    their answers collide, as on the real wire); a malformed packet sets a serial error on the
    device it was addressed to (or on all when the address is unknown).
    """

    devices: list[JrkDevice]
    protocol: jrk.CommandSet = jrk.G2
    crc: bool = False
    lock: threading.Lock = field(default_factory=threading.Lock)
    framing_errors: int = 0

    def __post_init__(self) -> None:
        self.parser = jrk.make_parser(self.crc, self.protocol)
        self.by_number = {d.device_number: d for d in self.devices}

    def receive(self, byte: int, t: float) -> bytes:
        with self.lock:
            out = bytearray()
            for ev in self.parser.feed(byte):
                if isinstance(ev, Packet):
                    targets = self.devices if ev.device is None else (
                        [self.by_number[ev.device]] if ev.device in self.by_number else [])
                    for dev in targets:
                        dev.step(t)
                        out += dev.execute(ev, t, self.protocol)
                elif isinstance(ev, FramingError):
                    self.framing_errors += 1
                    bit = jrk.ErrorBit.SERIAL_CRC if ev.kind == 'crc' else jrk.ErrorBit.SERIAL_PROTOCOL
                    targets = (self.devices if ev.device is None
                               else [self.by_number[ev.device]] if ev.device in self.by_number else [])
                    for dev in targets:
                        if not dev.dead:
                            dev.raise_error(bit)
            return bytes(out)

    def advance(self, t: float) -> None:
        """Advance every device to time ``t`` (s, monotonic): what an observer calls to see now."""
        with self.lock:
            for dev in self.devices:
                dev.step(t)

    def positions(self) -> list[float]:
        """Feedback of every device now, units."""
        self.advance(time.monotonic())
        with self.lock:
            return [d.feedback for d in self.devices]


class JrkEmulator(ServedEmulator):
    """A :class:`JrkBus` served by a :class:`~softarm_sim.serial_emulation.PacedSerialServer`.

    :param device_numbers: one emulated Jrk per number.
    :param protocol: ``'g2'`` or ``'legacy'``.
    :param crc: commands carry CRC-7.
    :param baud: emulated baud rate (bit/s), 0 = unpaced.
    :param mode: ``'pty'`` or ``'tcp'``; ``link``/``port`` as for the server.
    :param initial_feedback: starting feedback of every device, units.
    :param serial_timeout: the devices' serial timeout, s (0 = off).
    """

    def __init__(self, device_numbers=range(16), protocol: str = 'g2', crc: bool = False,
                 baud: int = 115200, mode: str = 'pty', link=None, port: int = 0,
                 initial_feedback: float = 2048.0, serial_timeout: float = 0.0,
                 host: str = '127.0.0.1') -> None:
        cs = {'g2': jrk.G2, 'legacy': jrk.LEGACY}[protocol]
        self.bus = JrkBus([JrkDevice(int(n), feedback=float(initial_feedback),
                                     target=int(round(initial_feedback)),
                                     serial_timeout=serial_timeout) for n in device_numbers],
                          protocol=cs, crc=crc)
        self.server = PacedSerialServer(self.bus, baud=baud, mode=mode, link=link, port=port,
                                        host=host)

    def device(self, number: int) -> JrkDevice:
        """Device ``number``, advanced to now (between bytes the devices do not step themselves)."""
        self.bus.advance(time.monotonic())
        return self.bus.by_number[number]


def make_emulator(**kwargs) -> JrkEmulator:
    """A started :class:`JrkEmulator` (for composition in one process, e.g. by bringup)."""
    return JrkEmulator(**kwargs).start()


def _parse_args(argv):
    p = argparse.ArgumentParser(prog='jrk_emulator', description=__doc__.split('\n')[0])
    p.add_argument('--devices', type=int, default=16, help='number of devices (numbers 0..N-1)')
    p.add_argument('--device-numbers', type=int, nargs='*', help='explicit device numbers')
    p.add_argument('--protocol', choices=('g2', 'legacy'), default='g2')
    p.add_argument('--crc', action='store_true')
    p.add_argument('--baud', type=int, default=115200, help='emulated baud rate, 0 = unpaced')
    p.add_argument('--link', help='pty mode: make this path a symlink to the pty slave')
    p.add_argument('--tcp', type=int, metavar='PORT', help='serve socket://HOST:PORT instead of a pty')
    p.add_argument('--host', default='127.0.0.1')
    p.add_argument('--initial-feedback', type=float, default=2048.0)
    p.add_argument('--serial-timeout', type=float, default=0.0, help='s, 0 = off')
    return p.parse_args(argv)


def main(args=None) -> int:
    ns = _parse_args(sys.argv[1:] if args is None else args)
    numbers = ns.device_numbers if ns.device_numbers else range(ns.devices)
    emu = JrkEmulator(numbers, protocol=ns.protocol, crc=ns.crc, baud=ns.baud,
                      mode='tcp' if ns.tcp is not None else 'pty', link=ns.link,
                      port=ns.tcp or 0, host=ns.host, initial_feedback=ns.initial_feedback,
                      serial_timeout=ns.serial_timeout)
    return emu.serve(f'jrk_emulator serving {len(emu.bus.devices)} devices on {{url}}')


if __name__ == '__main__':
    raise SystemExit(main())
