"""Benchmark of ``configuration_controller``: latency, CPU per cycle, tracking error against rate.

Three parts, each reported against a baseline measured in the same run:

1. **Latency** from an ``arm/state`` message to the ``cylinders/command`` it causes, p50/p99, with
   the controller in this process (its own executor thread) and in another process (the installed
   executable). Ping-pong: one state out, wait for its command, next state. Baseline: an *echo*
   node that republishes each ``arm/state`` as a ``cylinders/command`` without computing
   anything, in the same placement — the ratio is what the controller adds to DDS + rclpy.
2. **CPU per control cycle**: process time of the node's ``arm/state`` callback (conversion,
   :class:`softarm.control.ShapeController` step, two publishes, feedback) and of the core step
   alone, against the echo callback.
3. **Tracking error against loop rate** (the speed-against-error table): Algorithm 2 closed in one
   process around the simulator (:class:`softarm_sim.models.simulator.Simulator`, scene
   ``hanging``) and the estimator core (:class:`softarm_perception.estimator_core.StateEstimatorCore`),
   the loop running once per motion-capture frame at 30, 60 and 120 Hz, with and without the
   feed-forward; plus repeated S and C trials (seeds) for the steady-state statistics of
   Figs. 25–26. Trials are in-process and deterministic, so this part measures control, not the
   machine.

``python bench/bench_controller.py [--quick]`` writes ``bench/results/controller.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from common import table, write_result  # noqa: E402

GOAL_S = np.array([0.0, 5.0, -10.0, 20.0])
GOAL_C = np.array([0.0, -5.0, 5.0, 20.0])
ACTIVE = np.array([False, True, True, True])
PAPER_SS = {'S': [[-0.11, 0.03], [-0.02, 0.07], [0.03, 0.12]],     # Fig. 25, mean/std, seg 2..4
            'C': [[0.05, 0.09], [-0.04, 0.07], [0.02, 0.09]]}      # Fig. 26

ECHO_NODE = r'''
import rclpy
from rclpy.node import Node
from softarm_msgs.msg import ArmState, CylinderCommand
class Echo(Node):
    def __init__(self, **kw):
        super().__init__('echo', **kw)
        self.pub = self.create_publisher(CylinderCommand, 'cylinders/command', 10)
        self.create_subscription(ArmState, 'arm/state', self.cb, 1)
    def cb(self, msg):
        out = CylinderCommand(); out.header.stamp = msg.header.stamp
        out.position = [0.0] * 16
        self.pub.publish(out)
if __name__ == '__main__':
    rclpy.init(); n = Echo(); print('echo ready', flush=True)
    try: rclpy.spin(n)
    except Exception: pass
'''


# --------------------------------------------------------------------------- 3. closed loop
def closed_loop(goal, rate=120.0, feedforward=True, seed=1, duration=14.0, kdot=3.0, kddot=3.0,
                strategy=None, mounted_45=False):
    """One trial in one process; returns tracking and steady-state errors (segments 2..4).

    ``mounted_45``: the arm's channels at 45, 135, 225, 315 deg from the sagittal plane (the
    mounting that the ``paired`` strategy of the C shape, Fig. 5C(c), needs).
    """
    from softarm_perception.estimator_core import EstimatorConfig, StateEstimatorCore
    from softarm_sim.models.scene import load_scene
    from softarm_sim.models.simulator import Simulator

    from softarm.control import LoopOptions, LoopStatus, ShapeController
    from softarm_control.configuration_controller import GAS_VOLUME_FROM_ARM, default_parameters

    p = default_parameters()
    sc = load_scene('hanging')
    sc = sc.with_(mocap=replace(sc.mocap, rate=rate), seed=seed)
    if mounted_45:
        sc = sc.with_(arm=type(sc.arm).from_dict(sc.arm.to_dict() | {
            'channel_angles': [np.pi / 4, 3 * np.pi / 4, 5 * np.pi / 4, 7 * np.pi / 4]}))
    sim = Simulator(sc)
    spec = sc.arm
    est = StateEstimatorCore(EstimatorConfig(tuple(spec.total_lengths)))
    gas = None if p['gas_volume0'] == GAS_VOLUME_FROM_ARM else p['gas_volume0']   # as the node reads it
    opts = LoopOptions(strategy=strategy or p['allocation'], gas_volume0=gas, settle_time=p['settle_time'],
                       goal_timeout=p['goal_timeout'], error_filter=p['error_filter'], max_dt=p['max_dt'])
    ctrl = ShapeController(spec, p['kp'], p['ki'], opts, feedforward=feedforward)
    frames = sim.advance(0.5)
    e = est.update(frames[-1].endpoints, frames[-1].valid, 0.0, frames[-1].stamp)
    traj = ctrl.start(goal, ACTIVE, kdot, kddot, p['tolerance'], frames[-1].stamp, e.kappa)
    t0 = frames[-1].stamp
    log, t_success, cycles, cpu = [], None, 0, 0.0
    while sim.time < duration:
        for f in sim.step(1):
            e = est.update(f.endpoints, f.valid, 0.0, f.stamp)
            if not e.valid:
                continue
            c0 = time.process_time()
            out = ctrl.step(f.stamp, e.kappa)
            cpu += time.process_time() - c0
            cycles += 1
            sim.command(out.positions)
            log.append((f.stamp - t0, e.kappa, out.reference))
            if out.status is LoopStatus.SUCCEEDED:
                t_success = out.t
    t = np.array([x[0] for x in log])
    k = np.array([x[1] for x in log])[:, 1:]
    r = np.array([x[2] for x in log])[:, 1:]
    moving = t <= traj.duration
    ss = t >= duration - t0 - 3.0  # the last 3 s
    return {'rate': rate, 'feedforward': feedforward, 'seed': seed, 't_final': traj.duration,
            'success_time': t_success,
            'tracking_rms': np.sqrt(np.mean((k[moving] - r[moving]) ** 2, axis=0)).tolist(),
            'tracking_max': np.max(np.abs(k[moving] - r[moving]), axis=0).tolist(),
            'ss_mean': (k[ss] - goal[1:]).mean(axis=0).tolist(),
            'ss_std': (k[ss] - goal[1:]).std(axis=0).tolist(),
            'core_cpu_us_per_cycle': 1e6 * cpu / max(cycles, 1)}


def _pool_map(fn, jobs, workers=2):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context('spawn')) as ex:
        return list(ex.map(fn, jobs))


def _run_job(job):
    name, goal, kw = job
    return name, closed_loop(goal, **kw)


# --------------------------------------------------------------------------- 1./2. ROS parts
def _spin(ex):
    from rclpy.executors import ExternalShutdownException

    try:
        ex.spin()
    except ExternalShutdownException:
        pass


def _percentiles(x):
    if len(x) == 0:
        return {'p50_ms': float('nan'), 'p99_ms': float('nan'), 'mean_ms': float('nan'), 'n': 0}
    x = np.asarray(x) * 1e3
    return {'p50_ms': float(np.percentile(x, 50)), 'p99_ms': float(np.percentile(x, 99)),
            'mean_ms': float(np.mean(x)), 'n': int(len(x))}


class Driver:
    """Publishes arm/state, times the cylinders/command each one causes (ping-pong)."""

    def __init__(self, ctx, spin_executor):
        from rclpy.node import Node
        from softarm_msgs.msg import ArmState, CylinderCommand

        self.ArmState = ArmState
        self.node = Node('bench_driver', context=ctx)
        self.pub = self.node.create_publisher(ArmState, 'arm/state', 10)
        self.got = threading.Event()
        self.node.create_subscription(CylinderCommand, 'cylinders/command', lambda m: self.got.set(), 10)
        self.ex = spin_executor
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=_spin, args=(self.ex,), daemon=True)
        self.thread.start()

    def state(self, k):
        msg = self.ArmState()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.curvature = [float(x) for x in k]
        msg.valid = True
        return msg

    def warm(self, seconds, until_answer=False, timeout=20.0):
        """Publish states at 100 Hz for ``seconds`` (and, optionally, until a command came back)."""
        t_start = time.monotonic()
        self.got.clear()
        i = 0
        while time.monotonic() - t_start < seconds or (until_answer and not self.got.is_set()):
            if time.monotonic() - t_start > timeout:
                raise RuntimeError('no cylinders/command in answer to arm/state; arm/state subscribers: '
                                   f'{[x.node_name for x in self.node.get_subscriptions_info_by_topic("/arm/state")]}')
            self.pub.publish(self.state([0.0, 0.01 * (i % 7), 0.0, 0.0]))
            i += 1
            time.sleep(0.01)

    def ping_pong(self, n, period=0.01, timeout=0.5):
        """``n`` round trips, one every ``period`` s; returns (latencies s, lost count)."""
        lat, lost = [], 0
        for i in range(n):
            self.got.clear()
            msg = self.state([0.0, 0.05 * np.sin(i), -0.05 * np.cos(i), 0.1 * np.sin(0.3 * i)])
            t0 = time.perf_counter()
            self.pub.publish(msg)
            if self.got.wait(timeout):
                lat.append(time.perf_counter() - t0)
            else:
                lost += 1
            time.sleep(max(0.0, period - (time.perf_counter() - t0)))
        return lat, lost

    def close(self):
        self.ex.shutdown(timeout_sec=2.0)
        self.thread.join(timeout=5.0)
        self.node.destroy_node()


def _send_long_goal(ctx, drv):
    """A goal that keeps the controller tracking for the whole measurement (retried until the
    controller has measurements and answers; ``drv`` keeps publishing states meanwhile).

    :return: the commander that holds the goal (destroy it after the measurement).
    """
    from softarm_control.commander import SoftArmCommander

    # the commander spins itself only inside its calls: it takes no CPU while the loop is timed
    arm = SoftArmCommander('bench_client', context=ctx, track_reference=False)
    if not arm.wait_until_ready(timeout=30.0, need_state=False):
        raise RuntimeError('no arm/shape server')
    for _ in range(30):
        accepted = arm.shape([0.0, 2.0, -2.0, 4.0], active=ACTIVE.tolist(), max_velocity=0.01,
                             max_acceleration=0.01, timeout=10.0)
        drv.warm(1.0)
        if accepted:
            for _ in range(10):
                drv.warm(0.5)  # clears the answer flag, publishes states for 0.5 s
                if arm.is_task_complete():
                    break      # aborted (no measurement yet): send again
                if drv.got.is_set():
                    return arm  # commands are coming: it is tracking
    raise RuntimeError('controller did not take the goal')


def _controller_overrides():
    from rclpy.parameter import Parameter

    # long goal: it must neither succeed nor time out while we measure
    return [Parameter('goal_timeout', value=3600.0), Parameter('stale_timeout', value=5.0)]


def latency_in_process(n):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from softarm_control.configuration_controller import make_node

    out = {}
    for which in ('echo', 'controller'):
        ctx = Context()
        rclpy.init(context=ctx)
        try:
            if which == 'controller':
                node = make_node(context=ctx, parameter_overrides=_controller_overrides())
            else:
                ns = {}
                exec(ECHO_NODE.split("if __name__")[0], ns)
                node = ns['Echo'](context=ctx)
            node_ex = SingleThreadedExecutor(context=ctx)
            node_ex.add_node(node)
            th = threading.Thread(target=_spin, args=(node_ex,), daemon=True)
            th.start()
            drv = Driver(ctx, SingleThreadedExecutor(context=ctx))
            drv.warm(1.5)
            client = _send_long_goal(ctx, drv) if which == 'controller' else None
            drv.warm(0.5, until_answer=True)
            lat, lost = drv.ping_pong(n)
            out[which] = _percentiles(lat) | {'lost': lost}
            if which == 'controller':
                out['cpu'] = cpu_per_cycle(node, drv)
            drv.close()
            node_ex.shutdown(timeout_sec=2.0)
            th.join(timeout=5.0)
            if client is not None:
                client.destroy()
            node.destroy_node()
        finally:
            ctx.try_shutdown()
    return out


def cpu_per_cycle(node, drv, n=2000):
    """Process time of the node's arm/state callback, called directly ``n`` times while the driver
    is silent (so nothing else runs in the node), against an echo republish and the core step."""
    from softarm_msgs.msg import ArmState

    msgs = [drv.state([0.0, 0.05 * np.sin(i), -0.05 * np.cos(i), 0.1 * np.sin(0.3 * i)]) for i in range(n)]
    t0 = time.process_time()
    for m in msgs:
        node._on_state(m)
    ros_cb = (time.process_time() - t0) / n
    # the echo callback's work: conversion-free republish
    from softarm_msgs.msg import CylinderCommand

    pub = node.create_publisher(CylinderCommand, 'bench/echo', 10)
    t0 = time.process_time()
    for m in msgs:
        out = CylinderCommand()
        out.header.stamp = m.header.stamp
        out.position = [0.0] * 16
        pub.publish(out)
    echo_cb = (time.process_time() - t0) / n
    # the core step alone
    loop = node.loop
    k = np.zeros(4)
    t0 = time.process_time()
    for i in range(n):
        loop.step(1e6 + i / 120.0, k)
    core = (time.process_time() - t0) / n
    ArmState  # noqa: B018 - imported for symmetry
    return {'callback_us': 1e6 * ros_cb, 'core_step_us': 1e6 * core, 'echo_callback_us': 1e6 * echo_cb,
            'callback_over_echo': ros_cb / echo_cb}


def latency_cross_process(n):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    sys.path.insert(0, str(HERE.parent))
    from conftest import lib_executable

    out = {}
    for which in ('echo', 'controller'):
        if which == 'echo':
            cmd = [sys.executable, '-c', ECHO_NODE]
        else:
            cmd = [str(lib_executable('softarm_control', 'configuration_controller')), '--ros-args',
                   '-p', 'goal_timeout:=3600.0', '-p', 'stale_timeout:=5.0']
        log = open(f'/tmp/bench_controller_{which}.log', 'wb')
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        ctx = Context()
        rclpy.init(context=ctx)
        try:
            drv = Driver(ctx, SingleThreadedExecutor(context=ctx))
            drv.warm(1.0)
            client = _send_long_goal(ctx, drv) if which == 'controller' else None
            drv.warm(1.0, until_answer=True)
            lat, lost = drv.ping_pong(n)
            out[which] = _percentiles(lat) | {'lost': lost}
            drv.close()
            if client is not None:
                client.destroy()
        finally:
            ctx.try_shutdown()
            os.killpg(proc.pid, 2)
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, 9)
    return out


# --------------------------------------------------------------------------- main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--quick', action='store_true', help='fewer samples and trials')
    ap.add_argument('--skip-ros', action='store_true', help='only the closed-loop part')
    args = ap.parse_args(argv)
    sys.path.insert(0, str(HERE.parent))
    from conftest import _acquire_domain

    dom, _fd = _acquire_domain()
    os.environ['ROS_DOMAIN_ID'] = str(dom)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    n_ping = 200 if args.quick else 1000
    trials = 2 if args.quick else 5
    result = {'load_before': os.getloadavg()}

    if not args.skip_ros:
        inproc = latency_in_process(n_ping)
        cross = latency_cross_process(n_ping)
        result['latency'] = {'in_process': {k: v for k, v in inproc.items() if k != 'cpu'},
                             'cross_process': cross}
        result['cpu_per_cycle'] = inproc['cpu']
        rows = []
        for place, d in (('in-process', inproc), ('cross-process', cross)):
            for which in ('echo', 'controller'):
                r = d[which]
                rows.append({'placement': place, 'node': which, 'p50_ms': r['p50_ms'], 'p99_ms': r['p99_ms'],
                             'lost': r['lost'], 'p50_vs_echo': r['p50_ms'] / d['echo']['p50_ms']})
        print('arm/state -> cylinders/command latency (ping-pong, %d samples)' % n_ping)
        print(table(rows))
        c = inproc['cpu']
        print('\nCPU per control cycle (process time)')
        print(table([{'what': 'node arm/state callback', 'us': c['callback_us'], 'vs_echo': c['callback_over_echo']},
                     {'what': 'core ShapeController.step', 'us': c['core_step_us'],
                      'vs_echo': c['core_step_us'] / c['echo_callback_us']},
                     {'what': 'echo callback (baseline)', 'us': c['echo_callback_us'], 'vs_echo': 1.0}]))

    jobs = [(f'rate{r:g}_ff{int(ff)}', GOAL_S, {'rate': r, 'feedforward': ff})
            for r in (30.0, 60.0, 120.0) for ff in (True, False)]
    jobs += [(f'S_seed{s}', GOAL_S, {'seed': s}) for s in range(1, trials + 1)]
    jobs += [(f'C_seed{s}', GOAL_C, {'seed': s}) for s in range(1, trials + 1)]
    jobs += [('C_paired', GOAL_C, {'strategy': 'paired', 'mounted_45': True})]
    t0 = time.perf_counter()
    res = dict(_pool_map(_run_job, jobs))
    result['closed_loop_wall_s'] = time.perf_counter() - t0
    rate_rows = []
    for r in (30.0, 60.0, 120.0):
        for ff in (True, False):
            x = res[f'rate{r:g}_ff{int(ff)}']
            rate_rows.append({'rate_hz': r, 'ff': ff, 'succ_s': x['success_time'] or float('nan'),
                              'track_rms_2': x['tracking_rms'][0], 'track_rms_3': x['tracking_rms'][1],
                              'track_rms_4': x['tracking_rms'][2], 'ss_mean_max': float(np.max(np.abs(x['ss_mean']))),
                              'ss_std_4': x['ss_std'][2]})
    result['rate_vs_error'] = rate_rows
    base = {r['rate_hz']: r for r in rate_rows if r['ff']}
    print('\nS shape, tracking error against loop rate (= mocap rate), hanging scene, in-process; '
          'track_rms_n: RMS(kappa_meas - kappa_target) while moving, 1/m')
    print(table(rate_rows))
    ff_gain = {f'{r:g}': float(np.mean([res[f'rate{r:g}_ff0']['tracking_rms'][i] / res[f'rate{r:g}_ff1']['tracking_rms'][i]
                                         for i in range(3)])) for r in (30.0, 60.0, 120.0)}
    result['feedforward_rms_ratio_off_over_on'] = ff_gain
    print('\nfeed-forward benefit: mean over segments of RMS tracking error without / with:', 
          {k: round(v, 2) for k, v in ff_gain.items()})
    stats, srows = {}, []
    for shape in ('S', 'C'):
        tr = [res[f'{shape}_seed{s}'] for s in range(1, trials + 1)]
        means = np.array([x['ss_mean'] for x in tr])
        stats[shape] = {'trials': trials, 'success': sum(x['success_time'] is not None for x in tr),
                        'ss_mean_of_trial_means': means.mean(0).tolist(), 'ss_std_of_trial_means': means.std(0).tolist(),
                        'ss_std_within_trial': np.mean([x['ss_std'] for x in tr], axis=0).tolist(),
                        'paper': PAPER_SS[shape]}
        for i in range(3):
            srows.append({'shape': shape, 'segment': i + 2, 'mean': float(means[:, i].mean()),
                          'std_across_trials': float(means[:, i].std()),
                          'std_within_trial': stats[shape]['ss_std_within_trial'][i],
                          'paper_mean': PAPER_SS[shape][i][0], 'paper_std': PAPER_SS[shape][i][1]})
    x = res['C_paired']
    stats['C_paired_45deg_mount'] = {'trials': 1, 'success': x['success_time'] is not None,
                                     'ss_mean': x['ss_mean'], 'ss_std': x['ss_std'], 'tracking_rms': x['tracking_rms']}
    for i in range(3):
        srows.append({'shape': 'C paired', 'segment': i + 2, 'mean': x['ss_mean'][i], 'std_across_trials': float('nan'),
                      'std_within_trial': x['ss_std'][i], 'paper_mean': PAPER_SS['C'][i][0],
                      'paper_std': PAPER_SS['C'][i][1]})
    result['steady_state'] = stats
    print(f'\nsteady-state error (measured - goal, last 3 s of 14 s), {trials} trials (seeds) each, 1/m')
    print(table(srows))
    result['trials'] = res
    path = write_result('controller', result)
    print(f'\nwrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
