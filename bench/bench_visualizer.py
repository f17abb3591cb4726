"""Cost of ``arm_visualizer``: CPU % of one core with the inputs at the mocap rate.

The installed ``arm_visualizer`` runs in its own process on a private domain; this process
publishes ``mocap/endpoints``, ``arm/state`` and ``arm/reference`` at ``--input-rate`` (360 Hz:
the paper's OptiTrack rate, each frame followed by its state and reference, as the graph
does) and counts the ``arm/markers`` it receives. Conditions, each ``--seconds`` long:

- ``idle``: no input (the visualizer's timers only: the baseline);
- ``30 Hz``: the default ``rate`` (what a viewer needs);
- ``200 Hz``: ``rate`` at its maximum, near publishing per mocap frame, for comparison.

CPU is the visualizer process's user + system time over the window (``/proc/PID/stat``)
divided by the wall time, in % of one core. Written to ``bench/results/visualizer.json``.

    scripts/run.sh python bench/bench_visualizer.py [--seconds 20] [--input-rate 360]
"""
from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import table, write_result  # noqa: E402


def _cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def run_condition(label: str, rate: float, input_rate: float, seconds: float, env: dict, log: Path) -> dict:
    import rclpy
    from ament_index_python.packages import get_package_prefix
    from geometry_msgs.msg import Point
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data
    from softarm_msgs.msg import ArmState, SegmentEndpoints
    from visualization_msgs.msg import MarkerArray

    from softarm.arm import ArmSpec
    from softarm.kinematics import endpoints_3d

    exe = Path(get_package_prefix('softarm_control')) / 'lib' / 'softarm_control' / 'arm_visualizer'
    with open(log, 'wb') as fh:
        proc = subprocess.Popen([str(exe), '--ros-args', '-p', f'rate:={float(rate)}'], stdout=fh,
                                stderr=subprocess.STDOUT, env=env, start_new_session=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env['ROS_DOMAIN_ID']))
    node = rclpy.create_node('bench_visualizer_inputs', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    got = []
    node.create_subscription(MarkerArray, 'arm/markers', lambda m: got.append(time.monotonic()), 10)
    pubs = [node.create_publisher(SegmentEndpoints, 'mocap/endpoints', qos_profile_sensor_data),
            node.create_publisher(ArmState, 'arm/state', qos_profile_sensor_data),
            node.create_publisher(ArmState, 'arm/reference', 10)]
    spec = ArmSpec.default()
    try:
        deadline = time.monotonic() + 30.0
        while not got or any(p.get_subscription_count() == 0 for p in pubs):
            if time.monotonic() > deadline:
                raise RuntimeError(f'arm_visualizer did not come up; see {log}')
            ex.spin_once(timeout_sec=0.05)
        n0, cpu0, t0 = len(got), _cpu_seconds(proc.pid), time.monotonic()
        sent, k = 0, 0
        period = 1.0 / input_rate
        next_t = t0
        while time.monotonic() - t0 < seconds:
            if label != 'idle':
                kappa = [0.0, 5.0 * (1 + 0.1 * (k % 10)), -10.0, 20.0]
                ends = endpoints_3d(kappa, spec.lengths + spec.passive_lengths, 0.2)
                pubs[0].publish(SegmentEndpoints(endpoints=[Point(x=float(x), y=float(y), z=float(z))
                                                            for x, y, z in ends], valid=[True] * 4))
                st = ArmState(curvature=kappa, length=list(spec.lengths + spec.passive_lengths), gamma=0.2, valid=True)
                pubs[1].publish(st)
                pubs[2].publish(ArmState(curvature=kappa, length=list(spec.lengths), gamma=0.2, valid=True))
                sent += 1
                k += 1
            next_t += period
            while True:   # pace the inputs, taking the markers meanwhile
                left = next_t - time.monotonic()
                if left <= 0:
                    break
                ex.spin_once(timeout_sec=left)
        wall = time.monotonic() - t0
        cpu = _cpu_seconds(proc.pid) - cpu0
        return {'condition': label, 'rate_hz': rate, 'input_rate_hz': input_rate if label != 'idle' else 0.0,
                'inputs_sent_hz': sent / wall, 'markers_received_hz': (len(got) - n0) / wall,
                'cpu_pct_of_core': 100.0 * cpu / wall, 'seconds': wall}
    finally:
        node.destroy_node()
        ex.shutdown()
        ctx.try_shutdown()
        proc.terminate()
        proc.wait(10)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--seconds', type=float, default=20.0)
    p.add_argument('--input-rate', type=float, default=360.0)
    a = p.parse_args()
    domain = os.environ.get('ROS_DOMAIN_ID') or str(random.randint(102, 160))
    env = dict(os.environ, ROS_DOMAIN_ID=domain, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    os.environ.update(ROS_DOMAIN_ID=domain, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    log_dir = Path('/tmp') / f'bench_visualizer_{os.getpid()}'
    log_dir.mkdir(parents=True, exist_ok=True)
    rows = [run_condition(label, rate, a.input_rate, a.seconds, env, log_dir / f'{i}.log')
            for i, (label, rate) in enumerate((('idle', 30.0), ('30 Hz', 30.0), ('200 Hz', 200.0)))]
    path = write_result('visualizer', {'command': 'scripts/run.sh python bench/bench_visualizer.py '
                                                  f'--seconds {a.seconds:g} --input-rate {a.input_rate:g}',
                                       'rows': rows})
    print(table(rows, ['condition', 'rate_hz', 'input_rate_hz', 'inputs_sent_hz', 'markers_received_hz',
                       'cpu_pct_of_core']))
    print(f'written: {path}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
