"""Pipe insertion on the ROS-free pipe model (``python bench/bench_pipe.py [--trials N] [--quick]``).

Writes ``bench/results/pipe.json``:

1. ``paper`` — N trials of the paper's schedule (12 mm/s to 40 cm, 0.11 rev/s for 2.43 rev) in
   the paper's pipe (:func:`softarm_sim.models.pipe_trial.paper_pipe`), the rotation starting at a
   uniformly drawn 2.5 … 4.5 s (seeded: "a few seconds after the linear motion"): passes, peak
   insertion force (0.1 s mean) against the paper's 11.8 ± 1.2 N, time to exit, wall time and
   sim/wall on one core.
2. ``no_rotation`` — the same without base rotation.
3. ``friction`` — the peak force at μ = 0.15, 0.3, 0.6 (sensitivity; 0.3 is the model's value).
4. ``stiffness`` — the peak force with the arm's bending stiffness × 0.5 and × 2.
5. ``rigid_chain`` — a chain of rigid links of the arm's segments with free joints: where it jams.
6. ``quasi_static`` — the peak force at mass_scale 10 (step 0.8 ms) against the default 50
   (2 ms): the inertia the mass scaling adds does not set the force.

and the Fig. 21 plot ``docs/figures/pipe_insertion_fig21.png`` (``--plot-only`` redraws it from
the JSON): insertion force and depth against time for every trial (the no-rotation run and the
rigid chain dashed), the commanded base velocities below.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from common import table, write_result  # noqa: E402

from softarm.arm import ArmSpec  # noqa: E402
from softarm_sim.models.pipe import PipeArm, RodParams, rigid_chain_stiffness  # noqa: E402
from softarm_sim.models.pipe_trial import InsertionSchedule, paper_pipe, run_trial  # noqa: E402

PAPER_PEAK = (11.8, 1.2)   # N, mean and std over 10 trials (Sec. 6.1.1)


FIGURE = HERE.parent / 'docs' / 'figures' / 'pipe_insertion_fig21.png'


def _series(r, every=5):
    return {'t': r.t[::every].round(3).tolist(), 'force': r.force[::every].round(4).tolist(),
            'depth': r.depth[::every].round(5).tolist(), 'linear_velocity': r.linear_velocity[::every].round(5).tolist(),
            'rotary_velocity': r.rotary_velocity[::every].round(4).tolist()}


def plot(out: dict, path: Path = FIGURE) -> Path:
    """Fig. 21 from the results of :func:`main`: force and depth against time, velocities below."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, (ax, axv) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True, gridspec_kw={'height_ratios': [2.2, 1]})
    axd = ax.twinx()
    for i, s in enumerate(out['paper_series']):
        ax.plot(s['t'], s['force'], color='tab:blue', lw=0.8, alpha=0.7, label='insertion force (model, each trial)' if i == 0 else None)
        axd.plot(s['t'], [100 * d for d in s['depth']], color='tab:gray', lw=0.8, alpha=0.7,
                 label='insertion depth' if i == 0 else None)
    for key, colour, label in (('no_rotation_series', 'tab:orange', 'force, no base rotation'),
                               ('rigid_chain_series', 'tab:red', 'force, rigid-link chain (jams)')):
        if key in out:
            ax.plot(out[key]['t'], out[key]['force'], '--', color=colour, lw=1.0, label=label)
    mean, std = out['paper_peak_force_N']
    ax.axhspan(mean - std, mean + std, color='tab:green', alpha=0.15, label=f'paper: mean peak {mean} ± {std} N')
    ax.set_ylabel('insertion force, N')
    axd.set_ylabel('insertion depth, cm')
    ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]))
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = axd.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc='upper left', fontsize=8)
    p = out['paper']
    ax.set_title(f"Pipe insertion (Sec. 6.1.1, Fig. 21), model: {p['passes']}/{p['n']} passed, peak "
                 f"{p['peak_force_mean_N']:.2f} ± {p['peak_force_std_N']:.2f} N", fontsize=10)
    s = dict(out['paper_series'][0])
    if 'linear_velocity' not in s:     # a JSON from before the series held them: the schedule's
        sched = InsertionSchedule(rotation_start=out['paper']['trials'][0]['rotation_start_s'])
        s['linear_velocity'] = [sched.base(t)[2] for t in s['t']]
        s['rotary_velocity'] = [sched.base(t)[3] / (2 * math.pi) for t in s['t']]
    axv.plot(s['t'], [1000 * v for v in s['linear_velocity']], color='tab:purple', label='linear, mm/s')
    axv2 = axv.twinx()
    axv2.plot(s['t'], s['rotary_velocity'], color='tab:brown', label='rotation, rev/s (trial 1)')
    axv.set_ylabel('linear, mm/s')
    axv2.set_ylabel('rotation, rev/s')
    axv.set_xlabel('time, s')
    h1, l1 = axv.get_legend_handles_labels()
    h2, l2 = axv2.get_legend_handles_labels()
    axv.legend(h1 + h2, l1 + l2, loc='lower left', fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def one(spec, params=RodParams(), schedule=InsertionSchedule(), ei=None):
    arm = PipeArm(spec, paper_pipe(), params, bending_stiffness=ei)
    r = run_trial(arm, schedule)
    return {'exited': r.exited, 'reason': r.reason, 'peak_force_N': r.peak_force,
            'time_to_exit_s': r.time_to_exit, 'max_penetration_mm': 1e3 * r.max_penetration,
            'wall_s': r.wall, 'sim_s': r.sim_time, 'sim_per_wall': r.real_time_factor}, r


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--trials', type=int, default=10)
    ap.add_argument('--quick', action='store_true', help='2 trials, no sensitivity runs')
    ap.add_argument('--seed', type=int, default=1)
    ap.add_argument('--plot-only', action='store_true', help='redraw the figure from bench/results/pipe.json')
    ns = ap.parse_args(argv)
    if ns.plot_only:
        import json
        print('wrote', plot(json.loads((HERE / 'results' / 'pipe.json').read_text())))
        return 0
    spec = ArmSpec.default()
    rng = np.random.default_rng(ns.seed)
    n = 2 if ns.quick else ns.trials
    out: dict = {'command': 'python bench/bench_pipe.py ' + ' '.join(argv or sys.argv[1:]),
                 'paper_peak_force_N': PAPER_PEAK, 'rod': RodParams().__dict__}
    trials, series = [], []
    t0 = time.perf_counter()
    for i in range(n):
        start = float(rng.uniform(2.5, 4.5))
        row, r = one(spec, schedule=InsertionSchedule(rotation_start=start))
        row['rotation_start_s'] = start
        trials.append(row)
        series.append(_series(r))
    wall = time.perf_counter() - t0
    peaks = np.array([t['peak_force_N'] for t in trials])
    out['paper'] = {'trials': trials, 'passes': int(sum(t['exited'] for t in trials)), 'n': n,
                    'peak_force_mean_N': float(peaks.mean()), 'peak_force_std_N': float(peaks.std(ddof=1)) if n > 1 else 0.0,
                    'wall_s': wall, 'sim_s': float(sum(t['sim_s'] for t in trials)),
                    'sim_per_wall': float(sum(t['sim_s'] for t in trials)) / wall}
    out['paper_series'] = series
    print(table([{k: v for k, v in t.items() if k != 'reason'} for t in trials]))
    print(f"paper: {out['paper']['passes']}/{n} passed, peak {peaks.mean():.2f} +/- {out['paper']['peak_force_std_N']:.2f} N "
          f"(paper {PAPER_PEAK[0]} +/- {PAPER_PEAK[1]} N), {wall:.1f} s wall for {out['paper']['sim_s']:.0f} s sim "
          f"({out['paper']['sim_per_wall']:.1f}x real time)")
    if not ns.quick:
        out['no_rotation'], r = one(spec, schedule=InsertionSchedule(rotary_velocity=0.0))
        out['no_rotation_series'] = _series(r)
        out['friction'] = {str(mu): one(spec, RodParams(friction=mu))[0] for mu in (0.15, 0.3, 0.6)}
        arm0 = PipeArm(spec, paper_pipe())
        out['stiffness'] = {str(f): one(spec, ei=f * arm0.ei)[0] for f in (0.5, 2.0)}
        out['rigid_chain'], r = one(spec, RodParams(mass_scale=100.0, dt=0.001),
                                    ei=rigid_chain_stiffness(spec, arm0.s, 100.0))
        out['rigid_chain_series'] = _series(r)
        out['quasi_static'] = {'mass_scale_10': one(spec, RodParams(mass_scale=10.0, dt=0.0008))[0],
                               'mass_scale_50': one(spec)[0]}
        for k in ('no_rotation', 'rigid_chain'):
            print(k, out[k])
        for k in ('friction', 'stiffness', 'quasi_static'):
            for kk, v in out[k].items():
                print(k, kk, f"peak {v['peak_force_N']:.2f} N, exited {v['exited']}, {v['reason']}")
    path = write_result('pipe', out)
    print('wrote', path)
    if not ns.quick:
        print('wrote', plot(out))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
