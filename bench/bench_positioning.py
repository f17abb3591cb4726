"""Benchmark: Algorithm 5 end to end on the simulated graph, random targets at random stage angles.

Targets are made as a new user would: configurations with the passive base straight, the
active segments drawn uniformly within ``--fraction`` of ``ArmSpec``'s planar curvature limits
(:func:`softarm.ik.planar_bounds_from_spec`) that satisfy Algorithm 5's condition (c) (every
tangent within the IK's θ bounds), their tips turned by a random stage angle. The graph is
``sim_hardware`` (stage at 4 rad/s, in lockstep with the controller), ``state_estimator``,
``configuration_controller`` and ``positioner`` as processes (``launch_graph``); each goal goes
through :class:`softarm_control.commander.SoftArmCommander`, one after another from where the
last ended. A goal's time budget is ``--budget`` s of wall time: a goal without a result by
then counts as a miss.

The positioner is told the scene's gravity (``gravity`` 0 for ``kinematic``). Refusals (the
action's message starts with ``unreachable``) are listed with their reasons; the distance
statistics are over the goals not refused.

``scripts/run.sh python bench/bench_positioning.py --scene kinematic --targets 20 --fraction 0.8``
writes ``bench/results/positioning_targets_<scene>.json`` (``--name SUFFIX``: ``..._SUFFIX.json``).
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import fast_stage_scene, write_result  # noqa: E402


def targets(n: int, seed: int, fraction: float) -> list[tuple[np.ndarray, float, list]]:
    """``n`` (point (3,) arm_base m, stage angle rad, configuration (N,) 1/m)."""
    from softarm.arm import ArmSpec
    from softarm.ik import default_theta_bounds, planar_bounds_from_spec
    from softarm.kinematics import THETA0_HANGING, planar_endpoints, planar_to_base

    spec = ArmSpec.default()
    L = np.asarray(spec.total_lengths)
    lo, hi = planar_bounds_from_spec(spec)
    t_lo, t_hi = default_theta_bounds()
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        k = np.concatenate([[0.0], rng.uniform(fraction * lo[1:], fraction * hi[1:])])
        ang = THETA0_HANGING + np.cumsum(k * L)
        if not np.all((ang >= t_lo) & (ang <= t_hi)):
            continue                                  # condition (c)
        tip = planar_endpoints(k, L)[-1]
        if tip[0] < 0.02:
            continue                                  # γ is undefined near the axis
        gamma = float(rng.uniform(-math.pi, math.pi))
        out.append((planar_to_base(tip, gamma), gamma, k.tolist()))
    return out


def run(scene_name: str, n: int, seed: int, fraction: float, budget: float, pos_params: dict,
        log_dir: str | None = None) -> dict:
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from softarm_control.bringup import launch_graph, ros_network
    from softarm_control.commander import SoftArmCommander, TaskResult

    goals = targets(n, seed, fraction)
    net = ros_network('sim')
    rows = []
    with tempfile.TemporaryDirectory(prefix='bench-positioning-') as tmp:
        logs = Path(log_dir) if log_dir else Path(tmp) / 'logs'
        scene_path, scene = fast_stage_scene(scene_name, Path(tmp))
        gravity = float((scene.get('mechanics') or {}).get('gravity', 0.0)) \
            if (scene.get('mechanics') or {}).get('mode') != 'kinematic' else 0.0
        params = {'gravity': gravity} | pos_params
        ctx = Context()
        rclpy.init(context=ctx, domain_id=net.domain_id)
        arm = SoftArmCommander('bench_positioning', context=ctx, track_reference=False,
                               parameter_overrides=[Parameter('use_sim_time', value=True)])
        try:
            with launch_graph('sim', scene=str(scene_path), log_dir=logs,
                              params={'positioner': params, 'sim_hardware': {'lockstep': True}}):
                if not arm.wait_until_ready(timeout=120.0, actions=('arm/move_to_point',), steady_for=3.0):
                    raise TimeoutError('the graph did not come up within 120 s')
                # the positioner's state_timeout is on the simulated clock, which runs several
                # times faster than the wall here: give its subscription time to match first
                arm.spin_for(3.0)
                for i, (t, gamma, k) in enumerate(goals):
                    t0, s0 = time.monotonic(), arm.now()
                    if not arm.move_to_point(t, timeout=30.0):
                        raise TimeoutError(arm.task_message())
                    res = arm.wait_for_task(timeout=budget)
                    row = {'index': i, 'target': [float(v) for v in t], 'gamma': gamma, 'configuration': k,
                           'wall_s': time.monotonic() - t0, 'sim_s': arm.now() - s0}
                    if res is TaskResult.UNKNOWN:
                        arm.cancel(timeout=10.0)
                        arm.wait_for_task(timeout=30.0)
                        row |= {'answered': False, 'success': False, 'distance': math.nan,
                                'message': f'no result within {budget:g} s'}
                    else:
                        r = arm.result_detail()
                        row |= {'answered': True, 'success': bool(r.success), 'distance': float(r.distance),
                                'iterations': int(r.iterations), 'message': r.message}
                    row['refused'] = row['message'].startswith('unreachable')
                    rows.append(row)
                    print(f"{i:2d} γ {gamma:+.2f} {np.round(k, 2).tolist()}: {row['distance'] * 1e3:7.2f} mm "
                          f"{row['sim_s']:6.1f} s sim {row['wall_s']:6.1f} s wall  {row['message'][:150]}",
                          flush=True)
        finally:
            arm.destroy()
            ctx.try_shutdown()
    served = [r for r in rows if not r['refused']]
    d = np.array([r['distance'] for r in served], dtype=float)
    t_ok = np.array([r['sim_s'] for r in served if r['success']], dtype=float)
    w_ok = np.array([r['wall_s'] for r in served if r['success']], dtype=float)
    summary = {
        'targets': n, 'refused': len(rows) - len(served), 'served': len(served),
        'within_2mm': int(np.sum(d <= 0.002)), 'within_5mm': int(np.sum(d <= 0.005)),
        'unanswered': sum(not r['answered'] for r in rows),
        'distance_median_mm': float(np.nanmedian(d)) * 1e3 if d.size else math.nan,
        'distance_max_mm': float(np.nanmax(d)) * 1e3 if d.size else math.nan,
        'time_to_reach_median_sim_s': float(np.median(t_ok)) if t_ok.size else math.nan,
        'time_to_reach_p95_sim_s': float(np.percentile(t_ok, 95)) if t_ok.size else math.nan,
        'time_to_reach_median_wall_s': float(np.median(w_ok)) if w_ok.size else math.nan,
        'time_to_reach_p95_wall_s': float(np.percentile(w_ok, 95)) if w_ok.size else math.nan,
        'refusals': [r['message'] for r in rows if r['refused']],
        'misses': [r['message'] for r in served if not r['distance'] <= 0.005],
    }
    return {'scene': f'{scene_name}, stage 4 rad/s, sim_hardware lockstep', 'seed': seed, 'fraction': fraction,
            'budget_s': budget, 'positioner': params, 'summary': summary, 'rows': rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scene', choices=('kinematic', 'hanging'), default='kinematic')
    ap.add_argument('--targets', type=int, default=20)
    ap.add_argument('--seed', type=int, default=17)
    ap.add_argument('--fraction', type=float, default=None, help='of the limits (default 0.8 kinematic, 0.5 hanging)')
    ap.add_argument('--budget', type=float, default=180.0, help='wall time per goal, s')
    ap.add_argument('--param', action='append', default=[], metavar='NAME:=VALUE',
                    help='a positioner parameter (YAML value)')
    ap.add_argument('--name', default='')
    ap.add_argument('--log-dir', default=None, help="keep the nodes' logs here")
    a = ap.parse_args(argv)
    import yaml

    pos = {}
    for item in a.param:
        name, _, value = item.partition(':=')
        pos[name] = yaml.safe_load(value)
    fraction = a.fraction if a.fraction is not None else (0.8 if a.scene == 'kinematic' else 0.5)
    out = run(a.scene, a.targets, a.seed, fraction, a.budget, pos, a.log_dir)
    out['command'] = 'scripts/run.sh python bench/bench_positioning.py ' + ' '.join(argv or sys.argv[1:])
    print({k: v for k, v in out['summary'].items() if k not in ('refusals', 'misses')})
    for m in out['summary']['refusals']:
        print('refused:', m)
    for m in out['summary']['misses']:
        print('miss:', m)
    path = write_result(f'positioning_targets_{a.scene}' + (f'_{a.name}' if a.name else ''), out)
    print(f'-> {path}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
