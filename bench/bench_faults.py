"""Fault injection on the hardware path: what detects each fault, what the motors do, recovery.

The real graph of ``hardware`` bringup runs with only the wires emulated
(:class:`softarm_sim.rig.Rig`: the Jrk bus and the Tic are byte-exact emulators on ptys, the
physics is ``sim_hardware`` streaming through a real NatNet server). During a shape goal (the
paper's S shape) each fault is injected once, with a fresh graph for each:

=====================  =========================================================================
serial_port_lost       the Jrk bus's port disappears for 2 s mid-move, then returns
jrk_silent             one Jrk (device 14) stops answering for 2 s
bus_garbage            1 % of the bytes on the Jrk line in both directions replaced for 2 s
mocap_dropout          the NatNet server stops streaming for 2 s
estimator_sigkill      ``state_estimator`` SIGKILLed, restarted 2 s later
controller_sigkill     ``configuration_controller`` SIGKILLed, restarted 2 s later
recorder_sigkill       ``recorder`` SIGKILLed (its bag must stay readable)
natnet_fuzz            1e5 mutated NatNet datagrams at the running ``mocap_endpoints``
natnet_spoof           valid frames of another shape from another host for 2 s
stop_then_commands     ``cylinders/stop`` mid-move, then 20 ``cylinders/command`` from the graph
=====================  =========================================================================

For each: who detected it (the first ``/diagnostics`` status that turned WARN/ERROR, and the goal's
result) and how fast, what the motors did (energized count, largest target step), whether the
loop recovered (a new goal reached) and how fast, ``arm/state`` messages lost against the mocap
rate, and any node that died. Then a soak: ``--soak-minutes`` at 360 Hz mocap with the loop
closed (a shape goal every 10 s): messages lost and ``arm/state`` latency p99 per minute, and
the memory of each process.

``python bench/bench_faults.py [--only NAME ...] [--soak-minutes 10] [--fuzz 100000]``
→ ``bench/results/faults.json`` and a table.
"""
from __future__ import annotations

import argparse
import os
import random
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import table, write_result  # noqa: E402

S_SHAPE = ([0.0, 5.0, -10.0, 20.0], [False, True, True, True])     # Fig. 25
STRAIGHT = ([0.0, 0.0, 0.0, 0.0], [False, True, True, True])
FAULT_AT = 1.0        # s after the goal's acceptance: mid-move (t_f of the S shape is ~7 s)
FAULT_FOR = 2.0       # s
GOAL_TIMEOUT = 60.0   # s, to wait for a goal's result


def _domain() -> int:
    # above the tests' 1..101 unless the caller set one
    return int(os.environ.get('ROS_DOMAIN_ID') or random.randint(140, 200))


class Session:
    """A ROS context on this run's domain, shared by every rig of the run."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.context import Context

        os.environ['ROS_DOMAIN_ID'] = str(_domain())
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = Context()
        rclpy.init(context=self.context, domain_id=int(os.environ['ROS_DOMAIN_ID']))

    def close(self) -> None:
        self.context.try_shutdown()


def run_fault(session, name: str, args, log_root: Path) -> dict:
    from softarm_sim.rig import Rig, RigConfig

    cfg = RigConfig(scene=args.scene, mocap_rate=args.mocap_rate, record=name == 'recorder_sigkill', crc=args.crc)
    if cfg.record is False:
        cfg.nodes = tuple(n for n in cfg.nodes if n != 'recorder')
    row: dict = {'fault': name}
    rig = Rig(log_root / name, cfg, session.context)
    rig.start()
    try:
        handle = rig.send_shape(*S_SHAPE)
        result = handle.get_result_async()
        ended: list[float] = []
        result.add_done_callback(lambda _f: ended.append(time.monotonic()))
        t_goal = time.monotonic()
        time.sleep(FAULT_AT)
        n_states0 = len(rig.states)
        t0 = time.monotonic()
        motors = {}
        watch = threading.Thread(target=lambda: motors.update(rig.watch_motors(FAULT_FOR + 1.0)))
        watch.start()
        inject[name](rig, args)
        watch.join()
        t_end = time.monotonic()
        row['motors'] = motors
        expected = args.mocap_rate * (t_end - t0)
        row['arm_state_lost'] = max(0, round(expected - (len(rig.states) - n_states0)))
        # a killed controller takes its goal with it: no result will come
        wait = 5.0 if name == 'controller_sigkill' else GOAL_TIMEOUT - (time.monotonic() - t_goal)
        try:
            rig.wait_for(result.done, wait, 'the goal\'s result')
            res = result.result().result
            row['goal'] = {'success': bool(res.success), 'message': res.message,
                           'ended_after_s': round((ended[0] if ended else time.monotonic()) - t0, 3)}
        except TimeoutError:
            row['goal'] = {'success': False, 'message': f'no result within {wait:.0f} s (its server is gone)'}
        probs = rig.problems_since(t0)
        row['detected_by'] = [{'after_s': round(dt, 3), 'status': n, 'level': lv, 'message': m}
                              for dt, n, lv, m in probs[:6]]
        row['detection_s'] = round(probs[0][0], 3) if probs else None
        # recovery: the loop closes again and a new goal is reached
        t_rec = time.monotonic()
        try:
            if rig.cylinder_state is not None and rig.cylinder_state.stopped:
                rig.call_trigger('cylinders/enable')
                # the controller learns it from cylinders/state (50 Hz): a goal sent before that
                # is refused with "stopped"
                rig.wait_for(lambda: not rig.cylinder_state.stopped, 2.0, 'cylinders/state not stopped')
                time.sleep(0.1)
            rig.wait_for(lambda: rig.state_rate(0.5) > 0.5 * args.mocap_rate, 30.0, 'arm/state again')
            # a restarted node is discovered by this client before the controller sees it: the
            # goal waits for a controller report (1/s) with more states accepted and none refused
            rig.wait_controller_takes_states(30.0)
            h2 = rig.send_shape(*STRAIGHT)
            r2 = rig.result(h2, GOAL_TIMEOUT)
            row['recovered'] = bool(r2.success)
            row['recovery_s'] = round(time.monotonic() - t_rec, 2)
            row['recovery_goal'] = r2.message
        except (TimeoutError, RuntimeError) as exc:
            row['recovered'] = False
            row['recovery_goal'] = str(exc).splitlines()[0]
        row['died'] = rig.died()
        if name == 'recorder_sigkill':
            from softarm_control.bag import read_messages

            n = sum(1 for _ in read_messages(rig.run_dir / 'bag'))
            row['bag_messages_readable'] = n
    finally:
        rig.stop()
    return row


# -- the faults (each runs for FAULT_FOR s, then removes what it did) -------------------------------

def _port_lost(rig, args):
    rig.jrk.stop()
    time.sleep(FAULT_FOR)
    rig.jrk.start()


def _jrk_silent(rig, args):
    dev = rig.jrk.bus.by_number[14]
    dev.dead = True
    time.sleep(FAULT_FOR)
    dev.dead = False


def _garbage(rig, args):
    rig.jrk_line.rate = 0.01
    time.sleep(FAULT_FOR)
    rig.jrk_line.rate = 0.0


def _mocap_dropout(rig, args):
    rig.change_state('natnet_server', 'deactivate')
    time.sleep(FAULT_FOR)
    rig.change_state('natnet_server', 'activate')


def _sigkill(node):
    def run(rig, args):
        rig.kill(node)
        time.sleep(FAULT_FOR)
        if node != 'recorder':
            rig.start_process(node)
    return run


def _fuzz(rig, args):
    from softarm_sim.rig import fuzzed_datagrams

    template = rig.capture_frame()
    rig.send_datagrams(fuzzed_datagrams(template, args.fuzz), source='127.0.0.1', rate=args.fuzz_rate)


def _spoof(rig, args):
    from softarm_sim.rig import spoofed_frames

    template = rig.capture_frame()
    n = int(args.mocap_rate * FAULT_FOR)
    rig.send_datagrams(spoofed_frames(template, n), source='127.0.0.2', rate=args.mocap_rate)


def _stop_then_commands(rig, args):
    r = rig.call_trigger('cylinders/stop')
    for _ in range(20):
        rig.publish_command([0.03] * 16)
        time.sleep(FAULT_FOR / 20)
    rig.stop_response = (r.success, r.message)


inject = {'serial_port_lost': _port_lost, 'jrk_silent': _jrk_silent, 'bus_garbage': _garbage,
          'mocap_dropout': _mocap_dropout, 'estimator_sigkill': _sigkill('state_estimator'),
          'controller_sigkill': _sigkill('configuration_controller'),
          'recorder_sigkill': _sigkill('recorder'), 'natnet_fuzz': _fuzz, 'natnet_spoof': _spoof,
          'stop_then_commands': _stop_then_commands}


def soak(session, args, log_root: Path) -> dict:
    """``--soak-minutes`` at 360 Hz mocap, loop closed: per minute losses, latency, memory."""
    import numpy as np

    from softarm_sim.rig import Rig, RigConfig

    rig = Rig(log_root / 'soak', RigConfig(scene=args.scene, mocap_rate=360.0, record=True), session.context)
    rig.start()
    minutes = []
    try:
        rss0 = rig.rss()
        cpu0 = rig.cpu_seconds()
        goals = [S_SHAPE, STRAIGHT]
        t_start = time.monotonic()
        for m in range(args.soak_minutes):
            n0 = len(rig.states)
            t_m = time.monotonic()
            k = 0
            results = []
            while time.monotonic() - t_m < 60.0:
                h = rig.send_shape(*goals[k % 2])
                k += 1
                t_g = time.monotonic()
                while time.monotonic() - t_g < 10.0 and time.monotonic() - t_m < 60.0:
                    time.sleep(0.1)
                results.append(h)
            with rig._lock:
                window = [s for s in rig.states[n0:]]
            # stamps are capture times on the system clock (mocap_endpoints): receipt - stamp is
            # capture -> arm/state in this process
            lat = np.array([wall - stamp for _, wall, stamp, *_ in window])
            dt = time.monotonic() - t_m
            minutes.append({'minute': m + 1, 'arm_state': len(window),
                            'lost': max(0, round(360.0 * dt - len(window))),
                            'latency_p99_ms': round(float(np.percentile(lat, 99)) * 1e3, 2) if lat.size else None,
                            'rss_mb': {n: round(v / 2**20, 1) for n, v in rig.rss().items()}})
            print(f"soak minute {m + 1}: {minutes[-1]['arm_state']} states, lost {minutes[-1]['lost']}, "
                  f"p99 {minutes[-1]['latency_p99_ms']} ms", flush=True)
        rss1 = rig.rss()
        cpu1 = rig.cpu_seconds()
        wall = time.monotonic() - t_start
        return {'minutes': minutes, 'died': rig.died(),
                'rss_growth_mb': {n: round((rss1.get(n, 0) - rss0.get(n, 0)) / 2**20, 2) for n in rss0},
                'cpu_percent': {n: round(100 * (cpu1.get(n, 0) - cpu0.get(n, 0)) / wall, 1) for n in cpu0}}
    finally:
        rig.stop()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--only', nargs='*', choices=sorted(inject), help='these faults only')
    p.add_argument('--soak-minutes', type=int, default=10)
    p.add_argument('--fuzz', type=int, default=100_000, help='fuzzed NatNet datagrams')
    p.add_argument('--fuzz-rate', type=float, default=5000.0, help='fuzzed datagrams per second')
    p.add_argument('--mocap-rate', type=float, default=120.0)
    p.add_argument('--scene', default='hanging')
    p.add_argument('--crc', action='store_true', help='CRC-7 on the Jrk line (Jrks and driver)')
    p.add_argument('--logs', help='keep the run directories here')
    p.add_argument('--name', default='faults')
    args = p.parse_args(argv)
    faults = args.only if args.only is not None else sorted(inject)
    log_root = Path(args.logs) if args.logs else Path(tempfile.mkdtemp(prefix='softarm-faults-'))
    session = Session()
    rows = []
    try:
        for name in faults:
            print(f'--- {name}', flush=True)
            t0 = time.perf_counter()
            try:
                row = run_fault(session, name, args, log_root)
            except Exception as exc:  # noqa: BLE001 - one fault's failure is a result, not the end
                row = {'fault': name, 'error': f'{type(exc).__name__}: {str(exc)[:2000]}'}
            row['wall_s'] = round(time.perf_counter() - t0, 1)
            rows.append(row)
            print(row, flush=True)
        soak_result = soak(session, args, log_root) if args.soak_minutes > 0 else None
    finally:
        session.close()
    write_result(args.name, {'command': 'python bench/bench_faults.py ' + ' '.join(argv or sys.argv[1:]),
                             'load_average_at_end': os.getloadavg(),
                             'mocap_rate': args.mocap_rate, 'scene': args.scene, 'faults': rows,
                             'soak': soak_result, 'logs': str(log_root)})
    print(table([{'fault': r['fault'], 'detection_s': r.get('detection_s'),
                  'by': (r.get('detected_by') or [{}])[0].get('status', r.get('error', '')[:40]),
                  'energized': f"{r.get('motors', {}).get('energized_min', '')}..{r.get('motors', {}).get('energized_max', '')}",
                  'goal': (r.get('goal') or {}).get('message', '')[:50],
                  'recovered': r.get('recovered'), 'recovery_s': r.get('recovery_s'),
                  'lost': r.get('arm_state_lost'), 'died': ','.join(r.get('died', []))} for r in rows]))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
