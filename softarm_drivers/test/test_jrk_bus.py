"""The ROS-free parts of jrk_driver: calibration maths and the bus worker against the emulator."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given, strategies as st

from softarm.actuation import RUPTURE_MARGIN, displaced_volume_for_fill
from softarm.arm import ArmSpec
from softarm_drivers.calibration import Calibration, CalibrationError, default_max_volume
from softarm_drivers.jrk_bus import BusConfig, JrkBusWorker, PortConfig
from softarm_sim.jrk_emulator import JrkEmulator

from conftest import wait_until

CAL = Calibration.build(0.0762, [200] * 16, [3320] * 16, max_volume=[7.2e-5] * 16)


def test_rupture_guard_from_fill_gas_and_bore():
    area = math.pi * 0.03175 ** 2                  # 63.5 mm bore (paper Sec. 4)
    # 72 ccm of fill, less the margin, through the arm's 256.6 ccm of gas: 43.1 mm of piston travel
    fill = (1.0 - RUPTURE_MARGIN) * 7.2e-5
    assert np.allclose(CAL.x_max, displaced_volume_for_fill(fill, ArmSpec.default().gas_volume0) / area)
    assert np.allclose(CAL.x_max, 0.04305, atol=1e-4)
    x, clamped = CAL.clamp(np.array([-0.01, 0.01] + [0.05] * 14))
    assert x[0] == 0.0 and x[1] == 0.01 and np.allclose(x[2:], CAL.x_max[2:])
    assert clamped.tolist() == [True, False] + [True] * 14


@given(st.lists(st.floats(0.0, 0.0762), min_size=16, max_size=16))
def test_target_round_trip(xs):
    cal = Calibration.build(0.0762, [200] * 16, [3320] * 16)
    u = cal.to_target(np.array(xs))
    assert u.dtype.kind == 'i' and np.all((u >= 200) & (u <= 3320))
    assert np.allclose(cal.target_to_position(u), xs, atol=0.0762 / 3120)


def test_bad_calibrations_are_refused():
    with pytest.raises(CalibrationError):
        Calibration.build(0.0762, [200] * 15, [3320] * 15, n=16)
    with pytest.raises(CalibrationError):
        Calibration.build(0.0762, [200] * 16, [200] * 16)
    with pytest.raises(CalibrationError):
        Calibration.build(0.0762, [200] * 16, [5000] * 16)


def test_armspec_volume_per_segment_is_spread_over_its_cylinders():
    mv = default_max_volume(16)
    if mv is None:
        pytest.skip('ArmSpec has no channel_max_volume yet')
    assert mv.shape == (16,) and np.all(mv[:4] == mv[0])


def test_a_controller_that_dies_mid_run_is_named_and_the_batch_recovers(tmp_path):
    with JrkEmulator(range(16), link=tmp_path / 'bus') as emu:
        w = JrkBusWorker(PortConfig(emu.url, tuple(range(16)), tuple(range(16))),
                         BusConfig(reads_per_cycle=16, response_timeout=0.1))   # a loaded host
        w.open()
        assert all(w.probe().values())
        w.set_commanding(True)
        w.set_targets({i: 1000 + 10 * i for i in range(16)})
        w.start()
        try:
            wait_until(lambda: all(s.feedback == 1000 + 10 * i for i, s in w.snapshot().items()), 5.0,
                       what='all at target')
            fallbacks = w.stats.batch_fallbacks     # (a loaded host can cause a few: timeouts)
            emu.device(4).dead = True
            w.set_targets({i: 1500 for i in range(16)})
            wait_until(lambda: not w.snapshot()[4].connected, 5.0, what='device 4 named')
            wait_until(lambda: all(s.feedback == 1500 for i, s in w.snapshot().items() if i != 4), 5.0,
                       what='the fifteen others')
            assert w.stats.batch_fallbacks > fallbacks and w.snapshot()[4].problem == 'no answer'
            emu.device(4).dead = False
            wait_until(lambda: w.snapshot()[4].connected, 5.0, what='device 4 back')
        finally:
            w.stop()


def test_missed_answers_are_counted_and_only_a_run_of_them_disconnects(tmp_path):
    # the test drives the cycles itself (no thread): each reads all 16 controllers once; the
    # timeout is generous because the emulator's thread must get a CPU on a loaded host
    with JrkEmulator(range(16), link=tmp_path / 'bus') as emu:
        w = JrkBusWorker(PortConfig(emu.url, tuple(range(16)), tuple(range(16))),
                         BusConfig(reads_per_cycle=16, missed_reads_limit=3, response_timeout=0.1))
        w.open()
        try:
            assert all(w.probe().values())
            emu.device(4).dead = True
            for k in (1, 2):                      # fewer than the limit: reported, still connected
                w._cycle()
                s = w.snapshot()[4]
                assert s.connected and s.missed_in_a_row == k and s.problem == 'no answer'
                assert s.timeouts == k
            assert all(s.connected and not s.missed_in_a_row for i, s in w.snapshot().items() if i != 4)
            w._cycle()                            # the third in a row: disconnected
            assert not w.snapshot()[4].connected and w.snapshot()[4].missed_in_a_row == 3
            emu.device(4).dead = False
            w._cycle()
            s = w.snapshot()[4]
            assert s.connected and s.missed_in_a_row == 0 and s.problem == '' and s.timeouts == 3
            emu.device(4).dead = True             # one miss, then an answer: the run starts over
            w._cycle()
            emu.device(4).dead = False
            w._cycle()
            assert w.snapshot()[4].connected and w.snapshot()[4].missed_in_a_row == 0
        finally:
            w.stop()


def test_a_missed_reads_limit_below_one_is_refused():
    with pytest.raises(ValueError, match='missed_reads_limit'):
        JrkBusWorker(PortConfig('loop://', (0,), (0,)), BusConfig(missed_reads_limit=0))


def test_the_rate_limit_ramps_from_the_piston_in_target_units(tmp_path):
    """With feedback units that differ from target units (feedback_at_* != target_at_*), the ramp's
    first target was the raw feedback number: a jump, not a ramp from where the piston is."""
    with JrkEmulator(range(16), link=tmp_path / 'bus', initial_feedback=1000) as emu:
        w = JrkBusWorker(PortConfig(emu.url, tuple(range(16)), tuple(range(16))),
                         BusConfig(reads_per_cycle=16, response_timeout=0.1, max_rate_units=(100.0,) * 16,
                                   feedback_to_target=((1.0, 100.0),) * 16))   # target = feedback + 100
        w.open()
        try:
            assert all(w.probe().values())
            w.set_commanding(True)
            w.set_targets({i: 3000 for i in range(16)})
            w._cycle()                            # the first cycle: no time has passed, no step yet
            assert all(emu.device(i).target == 1100 for i in range(16))
        finally:
            w.stop()



def test_a_new_target_goes_out_at_once_not_after_the_cycle_in_progress(tmp_path):
    """A new command's "Set target" waited for the next bus cycle, i.e. for the reads in
    progress, here a silent controller's ``response_timeout`` of 1 s; it goes out at the head of
    the queue while the line waits for answers (RX and TX are separate wires)."""
    import random
    import threading

    from softarm.protocols import jrk
    from softarm_sim.rig import NoisyLine

    rng = random.Random(7)
    timeout = 1.0
    wire: list[tuple[int, float]] = []          # (byte, wire time s) the bus receives
    lock = threading.Lock()
    with JrkEmulator(range(16), link=tmp_path / 'bus') as emu:
        line = NoisyLine(emu.bus)

        def tap(b, t):
            with lock:
                wire.append((b, t))
        line.tap = tap
        emu.server.device = line
        w = JrkBusWorker(PortConfig(emu.url, tuple(range(16)), tuple(range(16))),
                         BusConfig(reads_per_cycle=16, response_timeout=timeout))
        w.open()
        assert all(w.probe().values())
        w.set_commanding(True)
        w.set_targets({i: 1000 for i in range(16)})
        emu.device(15).dead = True                # every cycle now waits ``timeout`` for it
        w.start()
        delays = []                               # s from set_targets to the target's first byte
        try:
            wait_until(lambda: w.stats.cycles > 1, 10.0, what='the bus cycling')
            for k in range(6):
                value = 1100 + 10 * k
                packet = jrk.set_target(value, 0)
                with lock:
                    n0 = len(wire)
                t_set = time.monotonic()
                w.set_targets({i: value for i in range(16)})

                def seen():
                    with lock:
                        return packet in bytes(b for b, _ in wire[n0:])
                wait_until(seen, 10.0, what=f'target {value} on the wire')
                with lock:
                    got = wire[n0:]
                delays.append(got[bytes(b for b, _ in got).index(packet)][1] - t_set)
                time.sleep(rng.uniform(0.0, timeout))   # another phase of the cycle next time
        finally:
            w.stop()
    assert max(delays) < timeout / 2, f'delays {sorted(round(d, 3) for d in delays)} s'
