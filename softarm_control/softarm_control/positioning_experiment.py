"""``softarm_experiment positioning``: Sec. 6.3's experiment (Fig. 27) on the simulated graph.

Each trial places the ``ball`` scene's 4 cm ball (Sec. 6.3.2: a table-tennis ball) ahead of a
random statically reachable end-effector point (:func:`random_targets`), along the tip's
tangent there, its surface ``press`` short of the point; the positioner is given the **ball's
centre** with T_offset (centre → point) in the goal's ``offset``, as ``moveToObject`` does. The
goal thus lies just inside the ball, as the paper tuned T_offset "to continually improve the
contact": contact stops the tip before it (Fig. 27b), and the action ends "stopped approaching
(contact?)" with the distance. One graph bring-up per trial (the simulator reads its objects
from the scene at configure); dynamic scenes run ``sim_hardware`` in lockstep with the
controller, so that a loaded machine slows the trial down instead of delaying the loop.

**Success** follows the paper's (10 of 10 "made contact with the ball"): the end effector ended
touching the ball (its surface within ``contact_tolerance``) near the goal (within
``position_tolerance``), or the positioner reached the goal. Per trial: success, final distance
to the goal point, distance to the ball's surface, time to reach (sim and wall; the time of the
action), iterations, the positioner's reason. Written: ``DIR/summary.json`` (the keys of
ARCHITECTURE.md's experiment contract), ``DIR/bag/`` (rosbag2 MCAP of the graph's topics),
``DIR/positioning_configuration.png`` (Fig. 27a/b: planned vs measured configuration) and
``DIR/positioning_curvature.png`` (Fig. 27d: κ_target vs κ_meas over time).

Entry point for the runner: :func:`run_positioning_trials` (``softarm_experiment`` calls it).
"""
from __future__ import annotations

import json
import math
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ['run_positioning_trials', 'random_targets', 'ball_for_target', 'PositioningTrial']

PAPER = {'trials': 10, 'successes': 10, 'source': 'Sec. 6.3.2 (paper_facts.yaml positioning_fig27)'}


@dataclass
class PositioningTrial:
    """One trial's goal and outcome (SI units, ``arm_base``)."""

    index: int
    target: list                     # end-effector point, m
    ball_center: list                # m
    offset: list                     # T_offset = target − ball centre, m
    success: bool = False
    reason: str = ''
    distance: float = math.nan       # final tip to target, m
    surface_distance: float = math.nan   # final tip (effector surface) to ball surface, m
    iterations: int = 0
    sim_time_s: float = math.nan
    wall_time_s: float = math.nan
    curvature_final: list = field(default_factory=list)
    plans: list = field(default_factory=list)
    series: dict = field(default_factory=dict, repr=False)


def random_targets(n: int, seed: int, fraction: float = 0.35, base_margin: float = 0.3,
                   gravity: float = 9.80665):
    """``n`` statically reachable tip points with their tip tangent (the hanging arm, Sec. 6.3.2).

    *Statically reachable* (the paper's term) for the heavy arm: the active segments are drawn
    within ``fraction`` of their curvature limits, and the passive base is where gravity leaves
    it for that shape (:meth:`softarm.statics.ArmStatics.equilibrium`, only the base free), not
    straight: a point drawn with a straight base moves out of reach as the base sags under the
    bent arm (seen: −2.2 1/m, 12 mm outside the envelope). Point and tangent are those of that
    equilibrium (connectors included, as the simulator's arm).

    :param fraction: of the curvature limits for the active segments.
    :param base_margin: the point must also be reachable (IK in the estimator's L_P → 0
        representation) with the base bent ± this from its equilibrium, 1/m.
    :return: list of ``(point (3,), tangent (3,), gamma)`` in ``arm_base``.
    """
    from softarm.arm import ArmSpec
    from softarm.ik import inverse_kin, planar_bounds_from_spec
    from softarm.kinematics import THETA0_HANGING
    from softarm.positioning import sagittal_target
    from softarm.statics import ArmStatics, StaticsError, mass_point_positions

    spec = ArmSpec.default()
    statics = ArmStatics(spec, gravity=gravity)
    L = np.asarray(spec.total_lengths)
    lo, hi = planar_bounds_from_spec(spec)
    free = np.zeros(2 * spec.n_segments, bool)
    free[:2] = True                                   # the passive base's bend vector
    rng = np.random.default_rng(seed)
    out = []
    for _attempt in range(20000):
        if len(out) == n:
            break
        k = np.concatenate([[0.0], rng.uniform(fraction * lo[1:], fraction * hi[1:])])
        q = np.zeros(2 * spec.n_segments)
        q[0::2] = k * L                               # bend angle of each segment in the x-z plane
        try:
            q = statics.equilibrium(np.zeros_like(q), q0=q, free=free)
        except StaticsError:
            continue
        k[0] = q[0] / L[0]
        ang = THETA0_HANGING + np.cumsum(k * L)
        if not np.all(np.abs(ang - THETA0_HANGING) < 0.35 * math.pi):
            continue
        points, ends = mass_point_positions(spec, q)
        tip = np.array(ends[-1])
        tangent = tip - np.array(points[-1])          # the last connector's axis
        if tip[0] < 0.03 or not np.linalg.norm(tangent) > 0:
            continue
        _, x, y = sagittal_target(tip, 0.0)
        if not all(inverse_kin(x, y, k[0] + b, L, kappa_bounds=(lo, hi)).success
                   for b in (-base_margin, 0.0, base_margin)):
            continue
        gamma = float(rng.uniform(-math.pi, math.pi))
        c, si = math.cos(gamma), math.sin(gamma)
        rot = np.array([[c, -si, 0.0], [si, c, 0.0], [0.0, 0.0, 1.0]])
        out.append((rot @ tip, rot @ (tangent / np.linalg.norm(tangent)), gamma))
    if len(out) < n:
        raise RuntimeError(f'random_targets: only {len(out)} of {n} targets found')
    return out


def ball_for_target(point, tangent, radius: float, effector_radius: float, press: float = 0.0):
    """Ball centre ahead of the tip along its tangent, touching the effector ``press`` before
    ``point`` (so that the end effector bears on the ball when the goal is ``point``).

    :return: ``(centre (3,), T_offset (3,) = point − centre)``, m.
    """
    c = np.asarray(point) + (radius + effector_radius - press) * np.asarray(tangent)
    return c, np.asarray(point) - c


def _scene_file(base: str | None, center, directory: Path) -> tuple[Path, float, float]:
    import yaml

    from softarm_control.experiment import installed_scenes

    if base and Path(base).suffix in ('.yaml', '.yml'):
        src = Path(base)
    else:
        src = installed_scenes().get(base or 'ball')
        if src is None:
            raise FileNotFoundError(f'scene {base or "ball"!r} is not installed')
    scene = yaml.safe_load(src.read_text())
    objs = scene.get('objects') or [{'type': 'sphere', 'radius': 0.02, 'stiffness': 2000.0,
                                     'damping': 5.0, 'effector_radius': 0.01}]
    obj = dict(objs[0])
    obj['center'] = [float(v) for v in center]
    scene['objects'] = [obj] + list(objs[1:])
    path = directory / 'scene.yaml'
    path.write_text(yaml.safe_dump(scene))
    return path, float(obj.get('radius', 0.02)), float(obj.get('effector_radius', 0.0))


def _ball_geometry(base: str | None) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as d:
        _, r, re_ = _scene_file(base, [0.0, 0.0, 0.0], Path(d))
    return r, re_


class _Client:
    """The experiment's node: move_to_point client, arm/state + arm/reference + feedback log."""

    def __init__(self, context):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter

        from softarm_msgs.action import MoveToPoint
        from softarm_msgs.msg import ArmState

        self.MoveToPoint = MoveToPoint
        self.node = rclpy.create_node('softarm_positioning_experiment', context=context,
                                      parameter_overrides=[Parameter('use_sim_time', value=True)])
        # goals are sent from this thread while the executor spins in another (rclpy#1123)
        from softarm_ros.actions import ActionClient

        self.client = ActionClient(self.node, MoveToPoint, 'arm/move_to_point')
        self.lock = threading.Lock()
        self.meas: list = []
        self.ref: list = []
        self.feedback: list = []
        self.node.create_subscription(ArmState, 'arm/state', lambda m: self._log(self.meas, m), 10)
        self.node.create_subscription(ArmState, 'arm/reference', lambda m: self._log(self.ref, m), 10)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 - the context is shut down under the thread at the end
            pass

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def _log(self, buf, msg) -> None:
        if msg.valid and len(msg.curvature):
            with self.lock:
                buf.append((self.now(), list(msg.curvature), float(msg.gamma), list(msg.length)))

    def reset(self) -> None:
        with self.lock:
            self.meas, self.ref, self.feedback = [], [], []

    def wait_ready(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                n = len(self.meas)
            if self.client.server_is_ready() and n > 20:
                return True
            time.sleep(0.1)
        return False

    def move(self, target, offset, timeout: float):
        from geometry_msgs.msg import Point, Vector3

        goal = self.MoveToPoint.Goal(target=Point(x=float(target[0]), y=float(target[1]),
                                                  z=float(target[2])),
                                     offset=Vector3(x=float(offset[0]), y=float(offset[1]),
                                                    z=float(offset[2])))
        fut = self.client.send_goal_async(goal, feedback_callback=self._on_feedback)
        gh = _await(fut, 30.0)
        if gh is None or not gh.accepted:
            return None
        res = _await(gh.get_result_async(), timeout)
        if res is None:
            _await(gh.cancel_goal_async(), 10.0)
            return None
        return res

    def _on_feedback(self, msg) -> None:
        with self.lock:
            self.feedback.append((self.now(), msg.feedback.iteration, msg.feedback.distance,
                                  list(msg.feedback.curvature_plan)))

    def close(self) -> None:
        self.executor.shutdown()
        self.thread.join(5.0)      # a spin still building its wait set would find the node gone
        self.node.destroy_node()


def _await(fut, timeout: float):
    deadline = time.monotonic() + timeout
    while not fut.done():
        if time.monotonic() > deadline:
            return None
        time.sleep(0.01)
    return fut.result()


def run_positioning_trials(trials: int | None = None, seed: int = 0, scene: str | None = None,
                           out: Path | str | None = None, attach: bool = False, *,
                           trial_timeout: float = 400.0, contact_tolerance: float = 0.002,
                           position_tolerance: float = 0.005, press: float = 0.003,
                           ready_timeout: float = 120.0, record: bool = True) -> int:
    """Run the positioning experiment; write ``out/summary.json``, the bag and the plots.

    :param trials: number of trials (default 10, as the paper's).
    :param seed: seeds the random targets.
    :param scene: a scene name or file with a sphere object (default ``ball``).
    :param out: output directory (default ``results/positioning``).
    :param attach: not supported (each trial needs the simulator restarted with its ball).
    :param trial_timeout: s of wall time per trial.
    :param contact_tolerance: the end effector touches the ball when its surface is within
        this of the ball's, m.
    :param position_tolerance: a touching end effector must be within this of the goal, m.
    :param press: the ball's surface lies this far short of the goal point along the tip's
        tangent (the goal is inside the ball), m.
    :return: exit status: 0 all succeeded, 1 some failed, 2 bad input.
    """
    import sys

    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from softarm_control.bringup import BringupError, announce_network, launch_graph, ros_network

    if attach:
        print('softarm_experiment positioning: --attach is not supported (the ball moves between '
              'trials, which needs the simulator)', file=sys.stderr)
        return 2
    n = int(trials or PAPER['trials'])
    if n < 1:
        print('softarm_experiment positioning: --trials must be >= 1', file=sys.stderr)
        return 2
    out = Path(out or Path('results') / 'positioning')
    out.mkdir(parents=True, exist_ok=True)
    radius, eff = _ball_geometry(scene)
    goals = random_targets(n, seed)
    try:
        net = ros_network('sim')      # before the context: every trial's graph and it share the domain
    except BringupError as exc:
        print(f'softarm_experiment positioning: {exc}', file=sys.stderr)
        return 2
    announce_network(net, lambda text: print(f'[positioning] {text}', file=sys.stderr, flush=True))
    ctx = Context()
    rclpy.init(context=ctx, domain_id=net.domain_id)
    wall0 = time.monotonic()
    results: list[PositioningTrial] = []
    recorder = rec_exec = None
    client = _Client(ctx)
    try:
        if record:
            from rclpy.executors import SingleThreadedExecutor

            from softarm_control.recorder import DEFAULT_TOPICS, Recorder

            recorder = Recorder(context=ctx, parameter_overrides=[
                Parameter('output', value=str(out / 'bag')),
                Parameter('topics', value=list(DEFAULT_TOPICS)),
                Parameter('flush_period', value=1.0), Parameter('discovery_period', value=0.1)])
            rec_exec = SingleThreadedExecutor(context=ctx)
            rec_exec.add_node(recorder)
            threading.Thread(target=lambda: _spin_quiet(rec_exec), daemon=True).start()
        for i, (point, tangent, _gamma) in enumerate(goals):
            centre, offset = ball_for_target(point, tangent, radius, eff, press)
            tr = PositioningTrial(i, point.tolist(), centre.tolist(), offset.tolist())
            logs = out / 'logs' / f'trial{i}'
            logs.mkdir(parents=True, exist_ok=True)
            scene_path, _, _ = _scene_file(scene, centre, logs)
            print(f'[positioning] trial {i + 1}/{n}: point {np.round(point, 3).tolist()} m, ball at '
                  f'{np.round(centre, 3).tolist()} m', flush=True)
            with launch_graph('sim', scene=str(scene_path), log_dir=logs,
                              params={'sim_hardware': {'lockstep': True}}):
                client.reset()
                if not client.wait_ready(ready_timeout):
                    tr.reason = (f'graph not ready within {ready_timeout:.0f} s: move_to_point server '
                                 f'{"up" if client.client.server_is_ready() else "not up"}, '
                                 f'{len(client.meas)} arm/state (logs in {logs})')
                else:
                    t_sim0, t_wall0 = client.now(), time.monotonic()
                    res = client.move(centre, offset, trial_timeout)    # moveToObject: the ball's centre
                    tr.sim_time_s = client.now() - t_sim0
                    tr.wall_time_s = time.monotonic() - t_wall0
                    _finish_trial(tr, res, client, radius, eff, contact_tolerance, position_tolerance)
            print(f'[positioning]   {"success" if tr.success else "FAILED"}: {tr.reason}; '
                  f'{tr.distance * 1e3:.1f} mm from the goal, {tr.surface_distance * 1e3:.1f} mm from '
                  f'the ball, {tr.sim_time_s:.1f} s sim, {tr.iterations} iteration(s)', flush=True)
            results.append(tr)
    finally:
        client.close()
        stats = {}
        if recorder is not None:
            stats = recorder.close()
            rec_exec.shutdown()
            recorder.destroy_node()
        ctx.try_shutdown()
        net.release()
    summary = _summary(results, seed, scene or 'ball', time.monotonic() - wall0, stats, contact_tolerance)
    (out / 'summary.json').write_text(json.dumps(summary, indent=2, default=float) + '\n')
    summary['plots'] = [str(p) for p in (plot_configurations(results, out / 'positioning_configuration.png'),
                                         plot_curvature_time(results, out / 'positioning_curvature.png'))
                        if p is not None]
    (out / 'summary.json').write_text(json.dumps(summary, indent=2, default=float) + '\n')
    print(f"[positioning] {summary['n_succeeded']}/{n} succeeded, {summary['n_contact']}/{n} ended on "
          f"the ball (paper: {PAPER['successes']}/"
          f"{PAPER['trials']}), distance median {summary['distance_median'] * 1e3:.2f} mm, "
          f"time to reach median {summary['time_to_reach_median_s']:.1f} s sim; {out / 'summary.json'}")
    return 0 if summary['n_succeeded'] == n else 1


def _spin_quiet(executor) -> None:
    try:
        executor.spin()
    except Exception:  # noqa: BLE001 - shut down at the end
        pass


def _finish_trial(tr: PositioningTrial, res, client: _Client, radius: float, eff: float,
                  contact_tolerance: float, position_tolerance: float = 0.005) -> None:
    with client.lock:
        tr.series = {'meas': list(client.meas), 'ref': list(client.ref), 'feedback': list(client.feedback)}
    tr.plans = [fb[3] for fb in tr.series['feedback'] if fb[3]]
    if res is None:
        tr.reason = 'no result within the trial timeout (canceled)'
        return
    r = res.result
    tr.iterations = int(r.iterations)
    tr.curvature_final = list(r.curvature)
    reached = np.array([r.reached.x, r.reached.y, r.reached.z])
    tr.distance = float(np.linalg.norm(reached - np.asarray(tr.target)))
    tr.surface_distance = float(np.linalg.norm(reached - np.asarray(tr.ball_center))) - radius - eff
    touching = tr.surface_distance <= contact_tolerance
    tr.success = bool(r.success or (touching and tr.distance <= position_tolerance))
    tr.reason = r.message


def _summary(results: list[PositioningTrial], seed: int, scene: str, wall: float, stats,
             contact_tolerance: float = 0.002) -> dict[str, Any]:
    d = np.array([t.distance for t in results], dtype=float)
    ok = [t for t in results if t.success]
    times = np.array([t.sim_time_s for t in ok], dtype=float)
    err = []
    for t in results:
        if t.plans and t.curvature_final:
            err.append(np.asarray(t.curvature_final) - np.asarray(t.plans[-1]))
    err = np.array(err) if err else np.zeros((0, 4))
    fin = d[np.isfinite(d)]
    return {
        'experiment': 'positioning', 'scene': scene, 'seed': seed, 'n_trials': len(results),
        'n_succeeded': len(ok), 'success_rate': len(ok) / max(1, len(results)),
        # ended with the effector on the ball, anywhere (the paper's looser "made contact")
        'n_contact': int(sum(t.surface_distance <= contact_tolerance for t in results)),
        'paper': PAPER,
        'trials': [{k: v for k, v in t.__dict__.items() if k != 'series'} for t in results],
        'distance_median': float(np.median(fin)) if fin.size else math.nan,
        'distance_max': float(np.max(fin)) if fin.size else math.nan,
        'time_to_reach_median_s': float(np.median(times)) if times.size else math.nan,
        # the shape controller's final error against the last plan, per segment, 1/m
        'steady_state_error_mean': err.mean(axis=0).tolist() if len(err) else [],
        'steady_state_error_std': err.std(axis=0).tolist() if len(err) else [],
        'sim_time_s': float(np.nansum([t.sim_time_s for t in results])),
        'wall_time_s': float(wall),
        'recorder': stats,
    }


# ----------------------------------------------------------------------------- plots (Fig. 27)

def _plt():
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def plot_configurations(results: list[PositioningTrial], path: Path, max_trials: int = 4) -> Path | None:
    """Fig. 27a/b: the first plan (red) and the measured configuration at the end (blue) in the
    trial's sagittal plane, with the ball."""
    from softarm.arm import ArmSpec
    from softarm.kinematics import planar_backbone
    from softarm.positioning import sagittal_target

    shown = [t for t in results if t.plans and t.series.get('meas')][:max_trials]
    if not shown:
        return None
    plt = _plt()
    L = np.asarray(ArmSpec.default().total_lengths)
    fig, axes = plt.subplots(1, len(shown), figsize=(3.2 * len(shown), 3.8), squeeze=False)
    for ax, t in zip(axes[0], shown):
        _, k_meas, gamma, lengths = t.series['meas'][-1]
        lm = np.asarray(lengths) if len(lengths) == len(L) else L
        for k, color, label in ((t.plans[0], 'tab:red', 'plan (first)'), (k_meas, 'tab:blue', 'measured (end)')):
            bb = planar_backbone(np.asarray(k), lm, 12)
            ax.plot(bb[:, 0], -bb[:, 1], color=color, lw=2, label=label)
        _, cx, cy = sagittal_target(t.ball_center, gamma)
        r = 0.02
        ax.add_patch(plt.Circle((cx, -cy), r, color='orange', alpha=0.5))
        _, px, py = sagittal_target(t.target, gamma)
        ax.plot(px, -py, 'k+', ms=8)
        ax.set_aspect('equal')
        ax.invert_yaxis()
        ax.set_title(f'trial {t.index}: {t.distance * 1e3:.1f} mm', fontsize=8)
        ax.set_xlabel('x_sag [m]')
        ax.grid(True, alpha=0.3)
    axes[0][0].set_ylabel('z_sag [m] (down)')
    axes[0][0].legend(fontsize=7, loc='upper left')
    fig.suptitle('Positioning (Fig. 27a/b): planned vs measured configuration', fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_curvature_time(results: list[PositioningTrial], path: Path) -> Path | None:
    """Fig. 27d: κ_target (red) and κ_meas (black) over time per active segment, first trial."""
    t = next((t for t in results if t.series.get('meas') and t.series.get('ref')), None)
    if t is None:
        return None
    plt = _plt()
    tm = np.array([m[0] for m in t.series['meas']])
    km = np.array([m[1] for m in t.series['meas']])
    tr = np.array([m[0] for m in t.series['ref']])
    kr = np.array([m[1] for m in t.series['ref']])
    t0 = min(tm[0], tr[0])
    n = km.shape[1]
    fig, axes = plt.subplots(n - 1, 1, figsize=(6.0, 1.6 * (n - 1) + 0.6), sharex=True, squeeze=False)
    for j in range(1, n):
        ax = axes[j - 1][0]
        ax.plot(tr - t0, kr[:, j], color='tab:red', lw=1.5, label='κ_target')
        ax.plot(tm - t0, km[:, j], color='black', lw=1.0, label='κ_meas')
        ax.set_ylabel(f'κ{j + 1} [1/m]')
        ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=7)
    axes[-1][0].set_xlabel('t [s] (sim)')
    fig.suptitle(f'Positioning (Fig. 27d), trial {t.index}', fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
