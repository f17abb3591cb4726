"""Benchmark: does the controller reach every curvature the planner may ask for?

The limits sweep: each segment alone (the others held straight) to 25, 50, 80 and 100 % of
its curvature limit (``ArmSpec.kappa_min``/``kappa_max`` in the planar representation over the
total lengths, as :func:`softarm.ik.planar_bounds_from_spec` gives the IK), both signs, in the
``kinematic`` and ``hanging`` scenes. Algorithm 2 is closed in one process around the simulator
(:class:`softarm_sim.models.simulator.Simulator`), the estimator core and
:class:`softarm.control.ShapeController` with the ``configuration_controller``'s defaults
(``config/controller.yaml``): one loop step per motion-capture frame, as the node runs. A goal
is *settled* when the controller reports success (every active segment within the tolerance
for ``settle_time`` after t_f) before ``goal_timeout`` after t_f; the time is from the goal.

In the hanging scene the base is passive (as the positioner drives it) and is swept only in the
kinematic scene. Rows also record the largest channel fill and piston displacement reached and
the segment's final curvature, so that a goal that does not settle shows which limit held it.

``scripts/run.sh python bench/bench_limits.py [--scenes kinematic hanging] [--fractions ...]``
writes ``bench/results/limits.json`` (``--name SUFFIX``: ``limits_SUFFIX.json``).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from common import table, write_result  # noqa: E402


def one_goal(scene_name: str, segment: int, kappa_goal: float, seed: int = 1) -> dict:
    """One shape goal (segment ``segment`` to ``kappa_goal`` 1/m, planar over the total length)
    from the straight arm; whether and when it settled, in simulated seconds."""
    from softarm_perception.estimator_core import EstimatorConfig, StateEstimatorCore
    from softarm_sim.models.scene import load_scene
    from softarm_sim.models.simulator import Simulator

    from softarm.control import LoopOptions, LoopStatus, ShapeController
    from softarm_control.configuration_controller import GAS_VOLUME_FROM_ARM, default_parameters

    p = default_parameters()
    sc = load_scene(scene_name).with_(seed=seed)
    sim = Simulator(sc)
    spec = sc.arm
    n = spec.n_segments
    est = StateEstimatorCore(EstimatorConfig(tuple(spec.total_lengths)))
    gas = None if p['gas_volume0'] == GAS_VOLUME_FROM_ARM else p['gas_volume0']
    opts = LoopOptions(strategy=p['allocation'], gas_volume0=gas, settle_time=p['settle_time'],
                       goal_timeout=p['goal_timeout'], error_filter=p['error_filter'], max_dt=p['max_dt'],
                       max_duration=p['max_duration'])
    ctrl = ShapeController(spec, p['kp'], p['ki'], opts, feedforward=p['feedforward'])
    frames = sim.advance(1.0)
    e = est.update(frames[-1].endpoints, frames[-1].valid, 0.0, frames[-1].stamp)
    active = np.ones(n, bool)
    if segment != 0:
        active[0] = False              # the base passive, as the positioner drives it
    goal = np.zeros(n)
    goal[0] = e.kappa[0]
    goal[segment] = kappa_goal
    t0 = frames[-1].stamp
    row = {'scene': scene_name, 'segment': segment + 1, 'goal': float(kappa_goal)}
    try:
        traj = ctrl.start(goal, active, p['max_velocity'], p['max_acceleration'], p['tolerance'], t0, e.kappa)
    except Exception as exc:            # noqa: BLE001 - a refused goal is a row of the sweep
        return row | {'settled': False, 'why': f'refused: {exc}'}
    status, t_end, max_pos = None, None, 0.0
    kappa = e.kappa
    while status is None:
        for f in sim.step(1):
            e = est.update(f.endpoints, f.valid, 0.0, f.stamp)
            if not e.valid:
                continue
            kappa = e.kappa
            out = ctrl.step(f.stamp, e.kappa)
            if out is None:
                continue
            sim.command(out.positions)
            max_pos = max(max_pos, float(np.max(out.positions)))
            if out.status in (LoopStatus.SUCCEEDED, LoopStatus.TIMED_OUT):
                status, t_end = out.status, f.stamp - t0
                break
    ch = slice(4 * segment, 4 * segment + 4)
    row |= {'settled': status is LoopStatus.SUCCEEDED, 'time_s': float(t_end), 't_final_s': float(traj.duration),
            'final': float(kappa[segment]), 'final_error': float(kappa[segment] - kappa_goal),
            'max_piston_mm': 1e3 * max_pos, 'guard_mm': 1e3 * float(np.min(sim.x_guard[ch])),
            'peak_fill_ratio': float(np.max(sim.peak_fill_ratio()[ch]))}
    return row


def planner_limit(scene_name: str, segment: int, sign: float) -> float:
    """The largest curvature (1/m, planar, of sign ``sign``) of ``segment`` alone that the
    positioner's planner allows in the scene (:class:`softarm.positioning.ArmLimits` at its
    default ``max_fill_ratio``, the base sagged as predicted), by bisection."""
    from softarm_sim.models.scene import load_scene

    from softarm.ik import planar_bounds_from_spec
    from softarm.positioning import ArmLimits

    sc = load_scene(scene_name)
    spec = sc.arm
    gravity = 0.0 if sc.mechanics.mode == 'kinematic' else float(sc.mechanics.gravity)
    limits = ArmLimits(spec, gravity)
    L = np.asarray(spec.total_lengths, dtype=float)
    lo, hi = planar_bounds_from_spec(spec)

    def ok(k: float) -> bool:
        kappa = np.zeros(spec.n_segments)
        kappa[segment] = k
        if segment != 0:
            kappa[0] = limits.sagged_base(kappa, L)
        return bool(limits.fill_ratios(kappa, L)[segment] <= limits.max_fill_ratio)

    a, b = 0.0, float(hi[segment] if sign > 0 else lo[segment])
    if ok(b):
        return b
    for _ in range(30):
        m = 0.5 * (a + b)
        a, b = (m, b) if ok(m) else (a, m)
    return a


def sweep(scenes, fractions, segments=None, planner: bool = False) -> list[dict]:
    from softarm.arm import ArmSpec
    from softarm.ik import planar_bounds_from_spec

    spec = ArmSpec.default()
    lo, hi = planar_bounds_from_spec(spec)
    rows = []
    for scene in scenes:
        segs = segments if segments is not None else range(0 if scene == 'kinematic' else 1, spec.n_segments)
        for s in segs:
            for f in fractions:
                for bound in (hi, lo):
                    w0 = time.monotonic()
                    r = one_goal(scene, s, f * float(bound[s]))
                    r['fraction'] = f
                    r['wall_s'] = time.monotonic() - w0
                    rows.append(r)
                    _print(r)
            if planner:
                for sign in (1.0, -1.0):
                    k = planner_limit(scene, s, sign)
                    w0 = time.monotonic()
                    r = one_goal(scene, s, k)
                    r['fraction'] = 'planner'
                    r['limit_fraction'] = k / float((hi if sign > 0 else lo)[s])
                    r['wall_s'] = time.monotonic() - w0
                    rows.append(r)
                    _print(r)
    return rows


def _print(r: dict) -> None:
    f = r['fraction']
    f = f'{f * 100:5.0f}%' if isinstance(f, float) else f'{f} ({r["limit_fraction"] * 100:.0f}%)'
    print(f"{r['scene']:9s} seg {r['segment']} {f} {r['goal']:+7.2f} 1/m: "
                          f"{'settled' if r['settled'] else 'NOT settled'} "
                          f"{r.get('time_s', float('nan')):6.1f} s, final {r.get('final', float('nan')):+7.2f}, "
                          f"piston {r.get('max_piston_mm', float('nan')):5.1f}/{r.get('guard_mm', float('nan')):4.1f} mm, "
          f"fill {r.get('peak_fill_ratio', float('nan')):4.2f} of the tested fill {r.get('why', '')}", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scenes', nargs='+', default=['kinematic', 'hanging'])
    ap.add_argument('--fractions', nargs='*', type=float, default=[0.25, 0.5, 0.8, 1.0])
    ap.add_argument('--segments', nargs='+', type=int, default=None, help='1-based (default: all swept)')
    ap.add_argument('--planner', action='store_true',
                    help="also each segment to the positioner planner's limit in the scene, both signs")
    ap.add_argument('--name', default='')
    a = ap.parse_args(argv)
    segs = None if a.segments is None else [s - 1 for s in a.segments]
    rows = sweep(a.scenes, a.fractions, segs, a.planner)
    cols = ['scene', 'segment', 'fraction', 'goal', 'settled', 'time_s', 'final', 'max_piston_mm', 'guard_mm',
            'peak_fill_ratio']
    print(table(rows, cols, floatfmt='.3g'))
    out = {'command': 'scripts/run.sh python bench/bench_limits.py ' + ' '.join(argv or sys.argv[1:]),
           'settled': sum(r['settled'] for r in rows), 'goals': len(rows), 'rows': rows}
    path = write_result('limits' + (f'_{a.name}' if a.name else ''), out)
    print(f'-> {path}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
