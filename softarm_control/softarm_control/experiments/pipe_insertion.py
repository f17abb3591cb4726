"""``softarm_experiment pipe_insertion``: the pipe insertion of Sec. 6.1.1 (Figs. 20-21), simulated.

::

    softarm_experiment pipe_insertion [--trials N] [--scene pipe|FILE] [--out DIR] [--no-rotation]
                                      [--real-time-factor F]

The simulated graph (``sim_hardware`` with a pipe scene, default ``pipe``) is brought up on a
private ROS network and recorded into one bag (``DIR/bag``) with the runner's progress on
``experiment/events``. Each trial, as the paper's: ``stage/translate`` to 40 cm at 12 mm/s; once
``sim/pipe_truth`` says the arm entered the pipe, ``stage/rotate`` by 2.43 revolutions (the
scene's stage speed is the paper's 0.11 rev/s); both run to their end. The arm's state inside the
opaque pipe comes from the simulator's ground truth on ``sim/pipe_truth`` (the motion capture
cannot see it). A jam (the tip advancing less than 5 mm in 5 s while the base pushes, or the load
cell above ``force_limit``) cancels both goals: a failed trial with the depth and the peak force
in its reason. Between trials the arm is pulled back out and the stage turned back.

Then everything is computed **from the bag** (:func:`analyse`): per trial the peak insertion
force (the load cell, ``stage/force``, averaged over 0.1 s; ``sim/pipe_truth``'s copy of it if
the bag has no ``stage/force``), the force and depth against time, the time
to exit; ``DIR/summary.json``, ``DIR/trials.csv``, ``DIR/pipe_insertion_fig21.png`` (Fig. 21:
force and depth against time for every trial, the base velocities below) and a table beside the
paper's 10/10 and 11.8 ± 1.2 N. Success = the tip passed the pipe's exit. The "actuated task"
after the insertion is not run: the simulator's arm in the pipe is passive.

Exit status: 0 when every trial passed, 1 when one failed, 2 for bad input, 130 after Ctrl-C.
"""
from __future__ import annotations

import csv
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

EVENTS = 'experiment/events'
PAPER = {'trials': 10, 'successes': 10, 'peak_force_N': (11.8, 1.2), 'linear_velocity': 0.012,
         'depth': 0.40, 'rotary_velocity_rev_s': 0.11, 'revolutions': 2.43}
"""Sec. 6.1.1 (``shared/data/paper_facts.yaml``, ``pipe_insertion_fig21``)."""


@dataclass(frozen=True)
class PipeInsertionSpec:
    """The schedule and the trial rules (m, m/s, rev, s, N)."""

    trials: int = 10
    linear_velocity: float = 0.012
    depth: float = 0.40
    revolutions: float = 2.43          #: 0 = no rotation
    retract_speed: float = 0.02
    force_limit: float = 100.0
    jam_window: float = 5.0
    jam_advance: float = 0.005
    trial_timeout: float = 120.0       #: wall s

    def __post_init__(self) -> None:
        if isinstance(self.trials, bool) or not isinstance(self.trials, int) or self.trials < 1:
            raise ValueError(f'--trials must be >= 1, not {self.trials}')


# ------------------------------------------------------------------------------------------ run
class _Trials:
    """The runner's node: the two stage actions, the ground truth, the events."""

    def __init__(self, spec: PipeInsertionSpec, context) -> None:
        import rclpy
        from rclpy.action import ActionClient
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from softarm_msgs.action import RotateStage, TranslateStage
        from softarm_msgs.msg import PipeTruth
        from std_msgs.msg import String

        self.spec, self._String = spec, String
        self.node = rclpy.create_node('softarm_experiment', context=context,
                                      parameter_overrides=[Parameter('use_sim_time', value=True)])
        self.ex = SingleThreadedExecutor(context=context)
        self.ex.add_node(self.node)
        self.translate = ActionClient(self.node, TranslateStage, 'stage/translate')
        self.rotate = ActionClient(self.node, RotateStage, 'stage/rotate')
        self._Translate, self._Rotate = TranslateStage, RotateStage
        self.truth = None
        self.node.create_subscription(PipeTruth, 'sim/pipe_truth', self._on_truth, 10)
        self._events = self.node.create_publisher(String, EVENTS, QoSProfile(
            depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))

    def _on_truth(self, msg) -> None:
        self.truth = msg

    def spin_until(self, pred, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > end:
                return False
            self.ex.spin_once(timeout_sec=0.02)
        return True

    def event(self, kind: str, **fields) -> None:
        m = self._String()
        m.data = json.dumps({'event': kind, 'wall': time.time(), **fields})
        self._events.publish(m)

    def ready(self, timeout: float = 60.0) -> bool:
        def ok():
            subs = self.node.get_subscriptions_info_by_topic('/' + EVENTS)
            return (self.truth is not None and self.translate.server_is_ready() and self.rotate.server_is_ready()
                    and any(i.node_name == 'recorder' for i in subs))
        return self.spin_until(ok, timeout)

    def _goal(self, client, goal, timeout: float = 10.0):
        """Send ``goal``; its result future (the goal accepted), :raises RuntimeError: if not."""
        fut = client.send_goal_async(goal)
        if not self.spin_until(fut.done, timeout) or not fut.result().accepted:
            raise RuntimeError(f'{client._action_name}: goal not accepted')
        return fut.result(), fut.result().get_result_async()

    def trial(self, index: int) -> dict:
        """One insertion; ``{'index', 'reason'}`` ('' = both stages reached their ends)."""
        s = self.spec
        self.event('trial_start', index=index)
        t_start = time.monotonic()
        goals = [self._goal(self.translate, self._Translate.Goal(position=s.depth, max_speed=s.linear_velocity))]
        rotating = s.revolutions > 0
        tips: list[tuple[float, float]] = []
        reason = ''
        angle0 = self.truth.angle
        peak = 0.0
        while True:
            self.ex.spin_once(timeout_sec=0.02)
            tr = self.truth
            peak = max(peak, tr.insertion_force)
            if rotating and len(goals) == 1 and tr.entered:    # the paper starts turning there
                goals.append(self._goal(self.rotate, self._Rotate.Goal(angle=angle0 + 2 * math.pi * s.revolutions)))
                self.event('rotation_start', index=index)
            t = tr.header.stamp.sec + 1e-9 * tr.header.stamp.nanosec
            if not tips or t > tips[-1][0]:
                tips.append((t, tr.tip_arc))
            while tips and tips[0][0] < t - s.jam_window:
                tips.pop(0)
            pushing = tr.depth < s.depth - 1e-4
            if tr.insertion_force > s.force_limit:
                reason = f'jammed: force {tr.insertion_force:.1f} N above {s.force_limit:g} N at depth {tr.depth:.3f} m'
            elif (pushing and not tr.exited and tr.tip_arc >= 0 and t - tips[0][0] >= 0.99 * s.jam_window
                  and tr.tip_arc - tips[0][1] < s.jam_advance):
                reason = (f'jammed: the tip advanced {1e3 * (tr.tip_arc - tips[0][1]):.1f} mm in {s.jam_window:g} s '
                          f'at depth {tr.depth:.3f} m, {tr.tip_arc:.3f} m into the pipe, peak force {peak:.2f} N')
            elif time.monotonic() - t_start > s.trial_timeout:
                reason = f'timeout after {s.trial_timeout:g} s (wall)'
            if reason or all(res.done() for _, res in goals):
                if reason or not rotating or len(goals) == 2 or not tr.entered:
                    break
        if reason:
            for gh, _ in goals:
                gh.cancel_goal_async()
        self.spin_until(lambda: all(res.done() for _, res in goals), 10.0)
        results = [res.result().result if res.done() else None for _, res in goals]
        if not reason and any(r is None or not r.success for r in results):
            reason = 'stage goal failed: ' + '; '.join(r.message if r else 'no result' for r in results)
        self.event('trial_end', index=index, reason=reason)
        return {'index': index, 'reason': reason}

    def retract(self) -> None:
        """Pull the arm back out of the pipe and turn the stage back to 0."""
        s = self.spec
        goals = [self._goal(self.translate, self._Translate.Goal(position=0.0, max_speed=s.retract_speed)),
                 self._goal(self.rotate, self._Rotate.Goal(angle=0.0))]
        self.spin_until(lambda: all(res.done() for _, res in goals), 300.0)

    def close(self) -> None:
        # the last events (and the last ground truth) reach the recorder before it stops
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.05)
        self.node.destroy_node()
        self.ex.shutdown()


def run(spec: PipeInsertionSpec, scene: str, out: Path, real_time_factor: float = -1.0) -> int:
    """Bring up the graph, run ``spec``'s trials, analyse the bag; the exit status."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    from softarm_control.bringup import BringupError, launch_graph, ros_network
    from softarm_control.experiments.runner import RecorderProcess

    try:
        net = ros_network('sim')
    except BringupError as exc:
        print(f'softarm_experiment: {exc}', file=sys.stderr)
        return 2
    context = Context()
    rclpy.init(context=context, domain_id=net.domain_id, signal_handler_options=SignalHandlerOptions.NO)
    status, wall0, interrupted = 0, time.monotonic(), False
    try:
        with launch_graph('sim', scene=scene, log_dir=out / 'logs', nodes=['softarm_sim/sim_hardware'],
                          params={'sim_hardware': {'real_time_factor': float(real_time_factor)}}):
            recorder = RecorderProcess(out / 'bag', out / 'logs' / 'recorder.log')
            runner = _Trials(spec, context)
            try:
                if not runner.ready():
                    raise RuntimeError('the pipe scene did not come up (stage/translate, stage/rotate, '
                                       'sim/pipe_truth, the recorder) within 60 s')
                for i in range(spec.trials):
                    r = runner.trial(i)
                    print(f'trial {i + 1}/{spec.trials}: {r["reason"] or "passed"}', file=sys.stderr, flush=True)
                    if i + 1 < spec.trials:
                        runner.retract()
            except KeyboardInterrupt:
                interrupted = True
            finally:
                runner.close()
                recorder.close()
    except (BringupError, RuntimeError) as exc:
        print(f'softarm_experiment: {exc}', file=sys.stderr)
        status = 1
    finally:
        context.try_shutdown()
    summary = analyse(out / 'bag', spec)
    summary['wall_s'] = time.monotonic() - wall0
    write(summary, out)
    print_table(summary)
    if interrupted:
        return 130
    return status or (0 if summary['passes'] == summary['n'] and summary['n'] == spec.trials else 1)


# -------------------------------------------------------------------------------------- analysis
def analyse(bag: Path, spec: PipeInsertionSpec, force_window: float = 0.1) -> dict[str, Any]:
    """Per-trial metrics and series from the bag alone (see the module docstring)."""
    from softarm_control.bag import read_messages

    def stamp(m) -> float:
        return m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec

    windows, cur = [], None
    series: dict[str, list] = {'truth': [], 'linear': [], 'rotary': [], 'force': []}
    for bm in read_messages(bag, ['/' + EVENTS, '/sim/pipe_truth', '/stage/linear_state', '/stage/state',
                                  '/stage/force']):
        if bm.topic == '/' + EVENTS:
            ev = json.loads(bm.msg.data)
            if ev['event'] == 'trial_start':
                cur = {'index': ev['index'], 't0': bm.log_time_ns, 'reason': None}
            elif ev['event'] == 'trial_end' and cur is not None:
                cur['t1'], cur['reason'] = bm.log_time_ns, ev.get('reason', '')
                windows.append(cur)
                cur = None
        elif bm.topic == '/sim/pipe_truth':
            m = bm.msg
            series['truth'].append((bm.log_time_ns, stamp(m), m.depth, m.tip_arc, m.exited, m.insertion_force))
        elif bm.topic == '/stage/force':       # the load cell
            series['force'].append((bm.log_time_ns, stamp(bm.msg), bm.msg.wrench.force.z))
        elif bm.topic == '/stage/linear_state':
            series['linear'].append((bm.log_time_ns, stamp(bm.msg), bm.msg.velocity))
        else:
            series['rotary'].append((bm.log_time_ns, stamp(bm.msg), bm.msg.velocity))
    trials = []
    for w in windows:
        rows = [r for r in series['truth'] if w['t0'] <= r[0] <= w['t1']]
        if not rows:
            trials.append({'index': w['index'], 'passed': False, 'reason': 'no sim/pipe_truth in the trial'})
            continue
        t = np.array([r[1] for r in rows])
        t0 = t[0]
        t = t - t0
        cell = [r for r in series['force'] if w['t0'] <= r[0] <= w['t1']]
        force_t = np.array([r[1] - t0 for r in cell]) if cell else t
        force = np.array([r[2] for r in cell]) if cell else np.array([r[5] for r in rows])
        dt = float(np.median(np.diff(force_t))) if len(force_t) > 1 else force_window
        k = max(1, int(round(force_window / dt)))
        smooth = np.convolve(force, np.ones(k) / k, mode='valid') if len(force) >= k else force
        exited = [r[4] for r in rows]
        exit_t = float(t[exited.index(True)]) if True in exited else math.nan
        lin = [(r[1] - t0, r[2]) for r in series['linear'] if w['t0'] <= r[0] <= w['t1']]
        rot = [(r[1] - t0, r[2] / (2 * math.pi)) for r in series['rotary'] if w['t0'] <= r[0] <= w['t1']]
        passed = (not w['reason']) and not math.isnan(exit_t)
        reason = w['reason'] or ('exited' if passed else f'the tip did not pass the exit (tip {rows[-1][3]:.3f} m)')
        trials.append({'index': w['index'], 'passed': passed, 'reason': reason,
                       'peak_force_N': float(smooth.max()), 'time_to_exit_s': exit_t,
                       'final_depth_m': float(rows[-1][2]),
                       'series': {'t': t.round(3).tolist(), 'depth': [round(r[2], 5) for r in rows],
                                  'force_t': force_t.round(3).tolist(), 'force': force.round(4).tolist(),
                                  'linear_t': [round(a, 3) for a, _ in lin], 'linear_velocity': [b for _, b in lin],
                                  'rotary_t': [round(a, 3) for a, _ in rot], 'rotary_velocity': [b for _, b in rot]}})
    peaks = np.array([tr['peak_force_N'] for tr in trials if 'peak_force_N' in tr])
    return {'experiment': 'pipe_insertion', 'spec': asdict(spec), 'paper': PAPER, 'n': len(trials),
            'passes': int(sum(tr['passed'] for tr in trials)),
            'peak_force_mean_N': float(peaks.mean()) if peaks.size else math.nan,
            'peak_force_std_N': float(peaks.std(ddof=1)) if peaks.size > 1 else 0.0,
            'trials': trials}


def write(summary: dict, out: Path) -> None:
    """``summary.json`` (without the series), ``trials.csv``, the Fig. 21 plot."""
    slim = {**summary, 'trials': [{k: v for k, v in t.items() if k != 'series'} for t in summary['trials']]}
    (out / 'summary.json').write_text(json.dumps(slim, indent=2, default=float) + '\n')
    with open(out / 'trials.csv', 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(['trial', 'passed', 'peak_force_N', 'time_to_exit_s', 'final_depth_m', 'reason'])
        for t in summary['trials']:
            w.writerow([t['index'] + 1, t['passed'], t.get('peak_force_N', ''), t.get('time_to_exit_s', ''),
                        t.get('final_depth_m', ''), t['reason']])
    if summary['trials']:
        plot(summary, out / 'pipe_insertion_fig21.png')


def plot(summary: dict, path: Path) -> Path:
    """Fig. 21: force and depth against time for every trial; the base velocities below."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, (ax, axv) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True, gridspec_kw={'height_ratios': [2.2, 1]})
    axd = ax.twinx()
    for i, t in enumerate(x for x in summary['trials'] if 'series' in x):
        s = t['series']
        ax.plot(s['force_t'], s['force'], color='tab:blue', lw=0.8, alpha=0.7, label='insertion force' if i == 0 else None)
        axd.plot(s['t'], [100 * d for d in s['depth']], color='tab:gray', lw=0.8, label='depth' if i == 0 else None)
        if i == 0:
            axv.plot(s['linear_t'], [1000 * v for v in s['linear_velocity']], color='tab:purple', label='linear, mm/s')
            axv2 = axv.twinx()
            axv2.plot(s['rotary_t'], s['rotary_velocity'], color='tab:brown', label='rotation, rev/s')
            axv2.set_ylabel('rotation, rev/s')
    mean, std = PAPER['peak_force_N']
    ax.axhspan(mean - std, mean + std, color='tab:green', alpha=0.15, label=f'paper: mean peak {mean} ± {std} N')
    ax.set_ylabel('insertion force, N')
    axd.set_ylabel('insertion depth, cm')
    ax.legend(loc='upper left', fontsize=8)
    ax.set_title(f"pipe insertion: {summary['passes']}/{summary['n']} passed, peak "
                 f"{summary['peak_force_mean_N']:.2f} ± {summary['peak_force_std_N']:.2f} N", fontsize=10)
    axv.set_ylabel('linear, mm/s')
    axv.set_xlabel('time since the trial started, s')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def print_table(summary: dict) -> None:
    p = summary['paper']
    print(f"{'':28s}{'paper':>16s}{'ours':>22s}")
    print(f"{'trials passed':28s}{p['successes']:>10d}/{p['trials']:<5d}{summary['passes']:>16d}/{summary['n']}")
    print(f"{'mean peak insertion force':28s}{p['peak_force_N'][0]:>9.1f} ± {p['peak_force_N'][1]:.1f} N"
          f"{summary['peak_force_mean_N']:>13.2f} ± {summary['peak_force_std_N']:.2f} N")
    for t in summary['trials']:
        print(f"  trial {t['index'] + 1}: {t['reason']}, peak {t.get('peak_force_N', math.nan):.2f} N, "
              f"exit at {t.get('time_to_exit_s', math.nan):.1f} s")
