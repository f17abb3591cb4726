"""``tic_emulator``: an emulated Pololu Tic stepper controller on a pty or ``socket://``.

Parses the Tic's serial protocol with the codec the driver uses (:mod:`softarm.protocols.tic`):
compact and Pololu protocol, device number, optional CRC-7. The emulated Tic starts as a real one
in serial control mode: de-energized ("intentionally de-energized") with "safe start violation"
set and "position uncertain"; it moves only when energized with no error. Position control
follows the simulated stage's trapezoidal profile (:func:`softarm_sim.models.stage.profile_step`,
in microsteps) at the max speed / acceleration / deceleration set over serial; "Go home" runs
toward a limit switch at ``home_switch`` microsteps and sets position 0 there; "Halt and set
position", "Halt and hold", "Reset command timeout" (the command timeout error stops the motor
after ``command_timeout`` s without one, or without a new target: the soft-error response
decelerates it to a halt and holds), "Get variable", "Get variable and clear errors occurred" and
"Get setting" (the command timeout setting at offset 0x09, ms; the other settings read as 0)
behave as Sec. 8 of the Tic guide describes. Malformed input sets "serial error" and the serial
format / CRC bits in "errors occurred". Bytes are paced at the baud rate.

Run: ``tic_emulator --link /tmp/tic0`` or ``tic_emulator --tcp 5761``.
"""
from __future__ import annotations

import argparse
import sys
import threading
import time
from dataclasses import dataclass, field

from softarm.protocols import tic
from softarm.protocols.pololu import FramingError, Packet
from softarm_sim.models.stage import coast, profile_step
from softarm_sim.serial_emulation import PacedSerialServer, ServedEmulator

B = tic.ErrorBit
#: Longest step the motion profile integrates at once, s: a Tic is advanced to the wire time of
#: each byte it receives, and may have been idle (no bytes) for any time before it.
MAX_STEP = 0.01


@dataclass
class TicDevice:
    """One emulated Tic (units: microsteps, s; speeds in the Tic's units as set over serial)."""

    device_number: int = 14
    position: float = 0.0
    velocity: float = 0.0                    #: microsteps/s
    target_position: int = 0
    target_velocity: int = 0
    planning_mode: int = 0                   #: 0 off, 1 target position, 2 target velocity
    max_speed: int = 2_000_000               #: microsteps / 10 000 s (Tic default 200 steps/s)
    starting_speed: int = 0
    max_accel: int = 40_000                  #: microsteps / 100 s²
    max_decel: int = 0                       #: 0 = same as max_accel
    step_mode: int = 0
    current_limit: int = 0
    energized: bool = False
    safe_start: bool = True
    position_uncertain: bool = True
    homing: int | None = None                #: None, or direction 0 reverse / 1 forward
    home_switch: float = -2000.0             #: where the emulated limit switch is, microsteps
    command_timeout: float = 1.0             #: s, 0 = off
    timed_out: bool = False
    errors_occurred: int = (1 << B.INTENTIONALLY_DEENERGIZED) | (1 << B.SAFE_START_VIOLATION)
    dead: bool = False
    t_last: float | None = None
    t_last_reset: float | None = None

    @property
    def error_status(self) -> int:
        e = 0
        if not self.energized:
            e |= 1 << B.INTENTIONALLY_DEENERGIZED
        if self.safe_start:
            e |= 1 << B.SAFE_START_VIOLATION
        if self.timed_out:
            e |= 1 << B.COMMAND_TIMEOUT
        return e

    def misc_flags(self) -> int:
        return ((1 << tic.MiscFlag.ENERGIZED if self.energized else 0)
                | (1 << tic.MiscFlag.POSITION_UNCERTAIN if self.position_uncertain else 0)
                | (1 << tic.MiscFlag.HOMING_ACTIVE if self.homing is not None else 0)
                | (1 << tic.MiscFlag.REVERSE_LIMIT_ACTIVE if self.position <= self.home_switch else 0))

    def operation_state(self) -> int:
        if not self.energized:
            return tic.OperationState.DEENERGIZED
        return tic.OperationState.SOFT_ERROR if self.error_status else tic.OperationState.NORMAL

    def step(self, t: float) -> None:
        """Advance the motor to time ``t`` (s), in steps of at most :data:`MAX_STEP`."""
        if self.t_last is None:
            self.t_last = self.t_last_reset = t
            return
        while t - self.t_last > MAX_STEP and not self.at_rest:
            self._advance(self.t_last + MAX_STEP)
        self._advance(t)

    @property
    def at_rest(self) -> bool:
        """Standing still until the next command (so a long idle interval is one step)."""
        return self.velocity == 0.0 and self.homing is None and (
            self.planning_mode == 0 or self.dead or bool(self.error_status)
            or (self.planning_mode == 1 and self.position == self.target_position))

    def _advance(self, t: float) -> None:
        dt = t - self.t_last
        if dt <= 0:     # wire-stamped bytes may run ahead of an observer's clock: never step back
            return
        self.t_last = t
        if self.command_timeout > 0 and t - self.t_last_reset > self.command_timeout and not self.timed_out:
            self.timed_out = True
            self.errors_occurred |= 1 << B.COMMAND_TIMEOUT
        vmax = self.max_speed / tic.SPEED_UNITS_PER_S
        acc = self.max_accel / tic.ACCEL_UNITS_PER_S2
        dec = (self.max_decel or self.max_accel) / tic.ACCEL_UNITS_PER_S2
        if self.error_status or self.dead:
            # a soft error decelerates the motor to a stop (the Tic's default soft-error response)
            wanted = 0.0
        elif self.homing is not None:
            wanted = vmax if self.homing else -vmax
            if (not self.homing and self.position <= self.home_switch) or (self.homing and self.position >= self.home_switch):
                self.position, self.velocity, self.homing = 0.0, 0.0, None
                self.target_position, self.position_uncertain, self.planning_mode = 0, False, 0
                return
        elif self.planning_mode == 1:
            self.position, self.velocity = profile_step(self.position, self.velocity, float(self.target_position),
                                                        vmax, acc, dec, dt)
            return
        elif self.planning_mode == 2:
            wanted = max(-vmax, min(vmax, self.target_velocity / tic.SPEED_UNITS_PER_S))
        else:
            wanted = 0.0
        self.position, self.velocity = coast(self.position, self.velocity, wanted, acc, dec, dt)

    def variables(self) -> bytes:
        b = bytearray(0x60)

        def put(var, value):
            n, signed = tic.VAR_TYPES[var]
            b[var:var + n] = int(value).to_bytes(n, 'little', signed=signed)
        put(tic.Var.OPERATION_STATE, self.operation_state())
        put(tic.Var.MISC_FLAGS, self.misc_flags())
        put(tic.Var.ERROR_STATUS, self.error_status)
        put(tic.Var.ERRORS_OCCURRED, self.errors_occurred)
        put(tic.Var.PLANNING_MODE, self.planning_mode)
        put(tic.Var.TARGET_POSITION, self.target_position)
        put(tic.Var.TARGET_VELOCITY, self.target_velocity)
        put(tic.Var.STARTING_SPEED, self.starting_speed)
        put(tic.Var.MAX_SPEED, self.max_speed)
        put(tic.Var.MAX_DECELERATION, self.max_decel or self.max_accel)
        put(tic.Var.MAX_ACCELERATION, self.max_accel)
        put(tic.Var.CURRENT_POSITION, int(round(self.position)))
        put(tic.Var.CURRENT_VELOCITY, int(round(self.velocity * tic.SPEED_UNITS_PER_S)))
        put(tic.Var.ACTING_TARGET_POSITION, self.target_position)
        put(tic.Var.VIN_VOLTAGE, 12000)
        put(tic.Var.STEP_MODE, self.step_mode)
        put(tic.Var.CURRENT_LIMIT, self.current_limit)
        return bytes(b)

    def settings(self) -> bytes:
        """The settings block "Get setting" reads (only the command timeout is not 0)."""
        b = bytearray(0x60)
        ms = min(0xFFFF, int(round(self.command_timeout * 1000)))
        b[tic.Setting.COMMAND_TIMEOUT:tic.Setting.COMMAND_TIMEOUT + 2] = ms.to_bytes(2, 'little')
        return bytes(b)

    def execute(self, pkt: Packet, t: float) -> bytes:
        """Carry out one command; return the response bytes."""
        if self.dead:
            return b''
        c, d = tic.Cmd(pkt.command), pkt.data
        C = tic.Cmd
        if c in tic.WRITE32:
            v = tic.decode32(d, signed=c in (C.SET_TARGET_POSITION, C.SET_TARGET_VELOCITY,
                                              C.HALT_AND_SET_POSITION))
            if c == C.SET_TARGET_POSITION:
                self.target_position, self.planning_mode, self.homing = v, 1, None
            elif c == C.SET_TARGET_VELOCITY:
                self.target_velocity, self.planning_mode, self.homing = v, 2, None
            elif c == C.HALT_AND_SET_POSITION:
                self.position, self.velocity, self.target_position = float(v), 0.0, v
                self.planning_mode, self.position_uncertain, self.homing = 0, False, None
            elif c == C.SET_MAX_SPEED:
                self.max_speed = v
            elif c == C.SET_STARTING_SPEED:
                self.starting_speed = v
            elif c == C.SET_MAX_ACCELERATION:
                self.max_accel = v
            elif c == C.SET_MAX_DECELERATION:
                self.max_decel = v
        elif c == C.HALT_AND_HOLD:
            self.velocity, self.planning_mode, self.homing = 0.0, 0, None
            self.target_position = int(round(self.position))
            self.position_uncertain = True
        elif c == C.RESET_COMMAND_TIMEOUT:
            self.t_last_reset, self.timed_out = t, False
        elif c == C.DEENERGIZE:
            self.energized, self.velocity, self.planning_mode = False, 0.0, 0
            self.position_uncertain = True
            self.errors_occurred |= 1 << B.INTENTIONALLY_DEENERGIZED
        elif c == C.ENERGIZE:
            self.energized = True
        elif c == C.EXIT_SAFE_START:
            self.safe_start = False
        elif c == C.ENTER_SAFE_START:
            self.safe_start = True
            self.errors_occurred |= 1 << B.SAFE_START_VIOLATION
        elif c == C.RESET:
            self.__init__(self.device_number, position=self.position, home_switch=self.home_switch,
                          command_timeout=self.command_timeout)
        elif c == C.GO_HOME:
            self.homing, self.position_uncertain = d[0] & 1, True
        elif c == C.SET_STEP_MODE:
            self.step_mode = d[0]
        elif c == C.SET_CURRENT_LIMIT:
            self.current_limit = d[0]
        elif c in (C.GET_VARIABLE, C.GET_VARIABLE_AND_CLEAR_ERRORS_OCCURRED):
            offset, length = d
            if not 1 <= length <= 15:
                self.serial_error(B.SERIAL_FORMAT)
                return b''
            out = self.variables()[offset:offset + length].ljust(length, b'\0')
            if c == C.GET_VARIABLE_AND_CLEAR_ERRORS_OCCURRED:
                self.errors_occurred = 0
            return out
        elif c == C.GET_SETTING:
            offset, length = d
            return self.settings()[offset:offset + length].ljust(length, b'\0')
        if c in (C.SET_TARGET_POSITION, C.SET_TARGET_VELOCITY):
            self.t_last_reset, self.timed_out = t, False
        return b''

    def serial_error(self, bit: int) -> None:
        self.errors_occurred |= (1 << B.SERIAL_ERROR) | (1 << bit)


@dataclass
class TicBus:
    """The Tic(s) on one line: the parser plus the devices (usually one)."""

    devices: list[TicDevice]
    crc: bool = False
    lock: threading.Lock = field(default_factory=threading.Lock)
    framing_errors: int = 0

    def __post_init__(self) -> None:
        self.parser = tic.make_parser(self.crc)
        self.by_number = {d.device_number: d for d in self.devices}

    def receive(self, byte: int, t: float) -> bytes:
        with self.lock:
            out = bytearray()
            for ev in self.parser.feed(byte):
                targets = (self.devices if ev.device is None
                           else [self.by_number[ev.device]] if ev.device in self.by_number else [])
                for dev in targets:
                    if isinstance(ev, Packet):
                        dev.step(t)
                        out += dev.execute(ev, t)
                    elif isinstance(ev, FramingError):
                        dev.serial_error(B.SERIAL_CRC if ev.kind == 'crc' else B.SERIAL_FORMAT)
                if isinstance(ev, FramingError):
                    self.framing_errors += 1
            return bytes(out)

    def advance(self, t: float) -> None:
        """Advance every device to time ``t`` (s, monotonic): what an observer calls to see now."""
        with self.lock:
            for d in self.devices:
                d.step(t)


class TicEmulator(ServedEmulator):
    """A :class:`TicBus` behind a :class:`~softarm_sim.serial_emulation.PacedSerialServer`."""

    def __init__(self, device_number: int = 14, crc: bool = False, baud: int = 115200,
                 mode: str = 'pty', link=None, port: int = 0, host: str = '127.0.0.1',
                 home_switch: float = -2000.0, command_timeout: float = 1.0) -> None:
        self._device = TicDevice(device_number, home_switch=home_switch, command_timeout=command_timeout)
        self.bus = TicBus([self._device], crc=crc)
        self.server = PacedSerialServer(self.bus, baud=baud, mode=mode, link=link, port=port, host=host)

    @property
    def device(self) -> TicDevice:
        """The Tic, advanced to now (between bytes it does not step itself)."""
        self.bus.advance(time.monotonic())
        return self._device


def make_emulator(**kwargs) -> TicEmulator:
    """A started :class:`TicEmulator` (for composition in one process)."""
    return TicEmulator(**kwargs).start()


def main(args=None) -> int:
    p = argparse.ArgumentParser(prog='tic_emulator', description=__doc__.split('\n')[0])
    p.add_argument('--device-number', type=int, default=14)
    p.add_argument('--crc', action='store_true')
    p.add_argument('--baud', type=int, default=115200)
    p.add_argument('--link')
    p.add_argument('--tcp', type=int, metavar='PORT')
    p.add_argument('--host', default='127.0.0.1')
    p.add_argument('--home-switch', type=float, default=-2000.0, help='limit switch, microsteps')
    p.add_argument('--command-timeout', type=float, default=1.0, help='s, 0 = off')
    ns = p.parse_args(sys.argv[1:] if args is None else args)
    emu = TicEmulator(ns.device_number, ns.crc, ns.baud, 'tcp' if ns.tcp is not None else 'pty',
                      ns.link, ns.tcp or 0, ns.host, ns.home_switch, ns.command_timeout)
    return emu.serve(f'tic_emulator serving device {ns.device_number} on {{url}}')


if __name__ == '__main__':
    raise SystemExit(main())
