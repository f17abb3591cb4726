"""The drivers' serial threads survive whatever a cycle raises, and leave the motors off when it does.

Before, ``JrkBusWorker._run`` and ``TicLink._run`` caught only ``SerialException`` / ``OSError``:
any other exception ended the thread without a word, and afterwards stop, deactivate and shutdown
sent nothing while the Jrks held their last targets. The Jrk and Tic tests run the real workers
against the emulators over a pty.
"""
from __future__ import annotations

import threading

from softarm.protocols import jrk, tic
from softarm_drivers.jrk_bus import BusConfig, JrkBusWorker, PortConfig
from softarm_drivers.tic_link import TicLink, TicLinkConfig
from softarm_drivers.worker import SerialWorker
from softarm_sim.jrk_emulator import JrkEmulator
from softarm_sim.tic_emulator import TicEmulator

from conftest import wait_until

AWAITING = 1 << jrk.ErrorBit.AWAITING_COMMAND


def test_an_exception_in_a_bus_cycle_turns_every_motor_off_and_the_thread_carries_on(tmp_path):
    logs = []
    with JrkEmulator(range(16), link=tmp_path / 'bus', initial_feedback=1000) as emu:
        w = JrkBusWorker(PortConfig(emu.url, tuple(range(16)), tuple(range(16))),
                         BusConfig(reads_per_cycle=4, response_timeout=0.1, backoff_initial=0.05),
                         lambda level, msg: logs.append((level, msg)))
        w.open()
        assert all(w.probe().values())
        w.set_commanding(True)
        w.start()
        try:
            w.set_targets({i: 1500 for i in range(16)})
            wait_until(lambda: all(not d.error_flags_halting & AWAITING and d.target == 1500
                                   for d in emu.bus.devices), 5.0, what='all 16 motors on')
            # beyond the Jrk's 12 bits: what a NaN in a calibration would turn into
            w.set_targets({3: -2**63})
            wait_until(lambda: all(emu.device(i).error_flags_halting & AWAITING for i in range(16)), 5.0,
                       what='every motor off after the exception')
            assert w.alive and w.health.exceptions == 1 and 'ValueError' in w.health.last_exception
            wait_until(lambda: w.health.reconnects >= 1 and w.port_open, 5.0, what='the port reopened')
            tracebacks = [m for lvl, m in logs if lvl == 'error' and 'Traceback' in m]
            assert len(tracebacks) == 1 and 'ValueError' in tracebacks[0]
            # the targets were dropped (the motors stay off): a new command runs them again
            assert all(st.commanded is None for st in w.snapshot().values())
            w.set_targets({3: -1})                      # a second one: counted, no second traceback
            wait_until(lambda: w.health.exceptions == 2 and w.port_open, 5.0, what='the second exception')
            assert len([m for lvl, m in logs if 'Traceback' in m]) == 1
            w.set_targets({i: 1600 for i in range(16)})
            wait_until(lambda: all(round(emu.device(i).feedback) == 1600 for i in range(16)), 10.0,
                       what='commanding again after the exceptions')
            w.motors_off()                              # and a stop still reaches every controller
            assert w.wait_off_sent(2.0)
            wait_until(lambda: all(emu.device(i).error_flags_halting & AWAITING for i in range(16)), 5.0,
                       what='all off')
        finally:
            w.stop()


def test_an_exception_in_the_tic_thread_deenergizes_the_stage_and_the_thread_carries_on(tmp_path):
    logs = []
    with TicEmulator(14, link=tmp_path / 'tic') as emu:
        link = TicLink(TicLinkConfig(emu.url, response_timeout=0.1, backoff_initial=0.05),
                       lambda level, msg: logs.append((level, msg)))
        link.open()
        assert link.probe()
        link.start()
        try:
            start = [link.cmd(tic.Cmd.RESET_COMMAND_TIMEOUT), link.cmd(tic.Cmd.EXIT_SAFE_START),
                     link.cmd(tic.Cmd.ENERGIZE)]
            link.init_packets = list(start)
            link.keepalive = True
            link.send(*start, link.cmd(tic.Cmd.SET_TARGET_VELOCITY, 2_000_000))
            wait_until(lambda: emu.device.energized and emu.device.velocity != 0, 5.0, what='turning')
            link.send('not a packet')                  # what no poll can write
            wait_until(lambda: not emu.device.energized and emu.device.safe_start, 5.0,
                       what='halted, de-energized and in safe start after the exception')
            assert link.alive and link.health.exceptions == 1 and 'TypeError' in link.health.last_exception
            assert not link.keepalive                  # and the Tic's own timeout will not be fed
            wait_until(lambda: link.health.reconnects >= 1 and link.status().connected, 5.0, what='serving again')
            assert not emu.device.energized            # the reopen did not energize it again
            assert len([m for lvl, m in logs if 'Traceback' in m]) == 1
            link.keepalive = True
            link.send(*start)
            wait_until(lambda: emu.device.energized, 5.0, what='energized on request')
        finally:
            link.stop()


class _Failing(SerialWorker):
    """A worker whose every cycle raises (the loop mechanism alone, no device)."""

    def __init__(self):
        super().__init__('failing', backoff_initial=0.05, backoff_max=0.4)
        self.opened = 0
        self.safe = 0
        self.is_open = True

    @property
    def port_open(self):
        return self.is_open

    def _open_port(self):
        self.opened += 1
        self.is_open = True

    def _close_port(self):
        self.is_open = False

    def _cycle(self):
        raise RuntimeError('always')

    def _make_safe_on_port(self):
        self.safe += 1


def test_a_cycle_that_always_fails_is_retried_with_growing_backoff_never_in_a_hot_loop():
    w = _Failing()
    w.start()
    try:
        wait_until(lambda: w.health.exceptions >= 5, 10.0, what='five failures')
        # 0.05, 0.1, 0.2, 0.4, 0.4 s apart: five failures take >= 0.75 s; made safe every time
        assert w.alive and w.safe == w.health.exceptions and w.opened >= 4
        assert w.health.cycles == 0 and w.cycle_age() > 0.7
        done = threading.Event()
        t = threading.Thread(target=lambda: (w.stop(), done.set()))
        t.start()
        assert done.wait(5.0) and not w.alive          # stop() ends it promptly, mid-backoff
    finally:
        w.stop()
