"""Benchmark: stop latency, from the ``cylinders/stop`` call to the last "Motor off" on the wire.

The real ``jrk_driver`` (the installed executable, its own process, default parameters) drives 16
emulated Jrk G2 over a pseudo-terminal at 115200 baud (:class:`softarm_sim.jrk_emulator.JrkEmulator`,
in this process; bytes paced at 10 bits per byte). Each round: lift the stop
(``cylinders/enable``), command all 16 cylinders until every emulated Jrk has its motor on, then
call ``cylinders/stop`` (``std_srvs/Trigger`` over DDS, from this process) and wait until all 16
have carried out a "Motor off". The latency of a round is, over the 16 controllers, the latest of
the wire times at which each carried out its first "Motor off" after the call (the last byte of
that packet as the emulator receives it; the driver leads with the compact one-byte broadcast,
then one packet per device), minus ``time.monotonic()`` just before the call (one clock: both are
this machine's monotonic clock). Also reported: the wire time of the last per-device packet of the
stop (all 48 bytes of them on the wire) and the service's response time (the latch is set before
the response). The goal is one bus cycle: the cycle period while commanding all 16 (targets plus
``reads_per_cycle`` reads) is measured from the ``cycles`` counter on the driver's
``/diagnostics`` over a commanding window, and each percentile is reported as a ratio to it.

Writes ``bench/results/stop_latency.json``. Run: ``scripts/run.sh python bench/bench_stop.py
[--stops 200]``.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from common import table, write_result  # noqa: E402

BAUD = 115200
N = 16


def _percentiles(values):
    import numpy as np
    a = np.asarray(values, dtype=float)
    return {'p50': float(np.percentile(a, 50)), 'p90': float(np.percentile(a, 90)),
            'p99': float(np.percentile(a, 99)), 'max': float(a.max()), 'min': float(a.min()),
            'mean': float(a.mean())}


def run(stops: int, log_dir: Path) -> dict:
    import rclpy
    from ament_index_python.packages import get_package_prefix
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from softarm_msgs.msg import CylinderCommand, CylinderState
    from std_srvs.srv import Trigger

    from softarm.protocols import jrk
    from softarm_sim.jrk_emulator import JrkEmulator

    awaiting = 1 << jrk.ErrorBit.AWAITING_COMMAND
    link = log_dir / 'jrk0'
    emu = JrkEmulator(range(N), baud=BAUD, link=link, initial_feedback=1000).start()
    exe = Path(get_package_prefix('softarm_drivers')) / 'lib' / 'softarm_drivers' / 'jrk_driver'
    log = open(log_dir / 'jrk_driver.log', 'wb')
    proc = subprocess.Popen([str(exe), '--ros-args', '-p', f'port:={link}', '-p', f'baud_rate:={BAUD}',
                             '-p', 'autostart:=true'], stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(os.environ['ROS_DOMAIN_ID']))
    node = rclpy.create_node('bench_stop', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    states, cycles = [], []          # (monotonic time, bus cycles) from /diagnostics

    def on_diag(arr):
        for s in arr.status:
            if ': bus ' in s.name:
                cycles.append((time.monotonic(), int({kv.key: kv.value for kv in s.values}['cycles'])))

    node.create_subscription(CylinderState, 'cylinders/state', states.append, 10)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    pub = node.create_publisher(CylinderCommand, 'cylinders/command', 10)
    stop, enable = (node.create_client(Trigger, n) for n in ('cylinders/stop', 'cylinders/enable'))

    def spin_until(pred, timeout, what):
        deadline = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > deadline:
                raise RuntimeError(f'timed out waiting for {what}')
            if proc.poll() is not None:
                raise RuntimeError(f'jrk_driver exited {proc.returncode}: see {log_dir / "jrk_driver.log"}')
            ex.spin_once(timeout_sec=0.002)

    devices = emu.bus.devices
    latency, response, first, last_packet = [], [], [], []
    try:
        spin_until(lambda: states and all(states[-1].connected), 60.0, 'the driver running')
        for srv in (stop, enable):
            if not srv.wait_for_service(timeout_sec=30.0):
                raise RuntimeError(f'no {srv.srv_name}')
        # the bus cycle while commanding all 16: three diagnostics (1 Hz) of held targets
        n0 = len(cycles)
        spin_until(lambda: (pub.publish(CylinderCommand(position=[0.02] * N)), len(cycles) >= n0 + 4)[1],
                   20.0, 'diagnostics while commanding')
        (t_a, c_a), (t_b, c_b) = cycles[n0 + 1], cycles[-1]
        cycle = (t_b - t_a) / max(1, c_b - c_a)
        for k in range(stops):
            f = enable.call_async(Trigger.Request())
            spin_until(f.done, 10.0, 'cylinders/enable')
            x = 0.01 + 0.01 * (k % 2)
            spin_until(lambda: (pub.publish(CylinderCommand(position=[x] * N)),
                                not any(d.error_flags_halting & awaiting for d in devices))[1],
                       10.0, 'all 16 motors on')
            t0 = time.monotonic()
            f = stop.call_async(Trigger.Request())
            t_resp = None
            # every controller off, and its own packet of the stop out too (the broadcast is first)
            while not all(sum(t > t0 for t in list(d.motor_off_times)) >= 2 for d in devices):
                ex.spin_once(timeout_sec=0.001)
                if t_resp is None and f.done():
                    t_resp = time.monotonic()
                if time.monotonic() - t0 > 10.0:
                    raise RuntimeError('not all 16 motors off within 10 s')
            spin_until(f.done, 10.0, 'the cylinders/stop response')
            t_resp = t_resp or time.monotonic()
            if not f.result().success:
                raise RuntimeError(f'cylinders/stop failed: {f.result().message}')
            firsts = [min(t for t in list(d.motor_off_times) if t > t0) for d in devices]
            seconds = [sorted(t for t in list(d.motor_off_times) if t > t0)[1] for d in devices]
            latency.append(max(firsts) - t0)
            first.append(min(firsts) - t0)
            last_packet.append(max(seconds) - t0)
            response.append(t_resp - t0)
    finally:
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()
        emu.stop()
    return {'latency': latency, 'first_off': first, 'last_packet': last_packet, 'response': response,
            'cycle_period_s': cycle, 'cycles_per_s': 1.0 / cycle}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--stops', type=int, default=200, help='stop rounds (>= 100 for a p99)')
    ns = p.parse_args(argv)
    if 'ROS_DOMAIN_ID' not in os.environ:
        from conftest import _acquire_domain   # a domain no test on this machine holds
        dom, _fd = _acquire_domain()
        os.environ['ROS_DOMAIN_ID'] = str(dom)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    with tempfile.TemporaryDirectory(prefix='bench-stop-') as d:
        r = run(ns.stops, Path(d))
    cycle = r['cycle_period_s']
    rows = []
    for name, key in (('stop call -> all 16 off (last first-Motor-off)', 'latency'),
                      ('stop call -> first Motor off on the wire', 'first_off'),
                      ('stop call -> last per-device Motor off', 'last_packet'),
                      ('stop call -> service response', 'response')):
        pc = _percentiles(r[key])
        rows.append({'interval': name, 'n': len(r[key]), **{k: v * 1000 for k, v in pc.items()},
                     'p99_in_cycles': pc['p99'] / cycle, 'max_in_cycles': pc['max'] / cycle})
    path = write_result('stop_latency', {
        'baud_rate': BAUD, 'cylinders': N, 'stops': ns.stops, 'bus_cycle_period_ms': cycle * 1000,
        'goal': 'every controller off within one bus cycle of the cylinders/stop call',
        'clock': 'time.monotonic() before the call vs the emulator wire time of each Motor off packet\'s last byte',
        'bus_cycle': 'while commanding all 16 (16 Set target + 4 controllers read), from /diagnostics cycles',
        'driver': 'jrk_driver executable, default parameters (reads_per_cycle 4, max_rate 0.043 m/s)',
        'rows': rows, 'latency_ms': [v * 1000 for v in r['latency']]})
    print(f'bus cycle while commanding {cycle * 1000:.2f} ms ({r["cycles_per_s"]:.0f} cycles/s); times in ms')
    print(table(rows, ['interval', 'n', 'p50', 'p90', 'p99', 'max', 'p99_in_cycles', 'max_in_cycles']))
    print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
