"""The report of a recorded run: ``summary.json``, ``trials.csv``, the plots and the terminal table.

:func:`write_report` is what ``softarm_experiment`` runs after an experiment and what
``softarm_experiment report BAGDIR`` runs on any recorded bag: everything comes from the bag
(:func:`~softarm_control.experiments.metrics.load_run`).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from softarm_control.experiments import metrics, plots

POSITIONING_COLUMNS = ('distance', 'surface_distance', 'iterations', 'sim_time_s', 'wall_time_s')
"""Per-trial columns of a positioning run's ``trials.csv`` (m, m, -, s, s)."""


def write_report(bagdir: Path, out: Path, wall_time_s: float | None = None,
                 extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Compute metrics from ``bagdir`` and write ``summary.json``, ``trials.csv`` and plots to ``out``.

    :return: the summary.
    :raises softarm_control.bag.BagError: if the bag cannot be read.
    :raises ValueError: if it holds no ``arm/state``.
    """
    run = metrics.load_run(bagdir)
    summary = metrics.summarize(run, wall_time_s=wall_time_s)
    summary.update(extra or {})
    summary['bag'] = str(Path(bagdir).resolve())
    name = summary['experiment'] if summary['experiment'] != 'unknown' else 'recorded'
    kind = run.spec.kind if run.spec is not None else 'shape'
    figures = {'shape': ((plots.plot_curvature, 'curvature'), (plots.plot_shape, 'shape')),
               'sine': ((plots.plot_curvature, 'curvature'),),
               'positioning': ((plots.plot_positioning_configurations, 'configuration'),
                               (plots.plot_positioning_curvature, 'curvature'))}[kind]
    pngs = []
    for fn, suffix in figures:
        p = fn(run, out / f'{name}_{suffix}.png')
        if p is not None:
            pngs.append(str(p))
    p = plots.plot_markers(run, Path(bagdir), out / f'{name}_markers.png')   # bags with arm/markers
    if p is not None:
        pngs.append(str(p))
    summary['plots'] = pngs
    write_summary(summary, out)
    _write_csv(summary, out / 'trials.csv')
    return summary


def write_summary(summary: dict[str, Any], out: Path) -> Path:
    """``out/summary.json``."""
    path = Path(out) / 'summary.json'
    path.write_text(json.dumps(summary, indent=2) + '\n')
    return path


def _write_csv(summary: dict[str, Any], path: Path) -> None:
    trials = summary.get('trials', [])
    n = max((len(t.get('goal') or []) for t in trials), default=0)
    cols = ['index', 'label', 'success', 'reason', 't_start', 't_end', 'duration_s', 'samples']
    extra = [c for c in POSITIONING_COLUMNS if any(c in t for t in trials)]
    metric = 'rms_tracking_error' if any('rms_tracking_error' in t for t in trials) else 'steady_state_error'
    cols += extra + [f'goal_{i + 1}' for i in range(n)] + [f'{metric}_{i + 1}' for i in range(n)]
    k = 8 + len(extra)
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for t in trials:
            goal = list(t.get('goal') or []) + [None] * n
            err = list(t.get(metric) or []) + [None] * n
            w.writerow([t.get(c) for c in cols[:k]] + goal[:n] + err[:n])


def print_result(summary: dict[str, Any], out: Path) -> None:
    """Print the table and where the results are."""
    print(table(summary))
    print(f'bag:     {summary.get("bag")}')
    print(f'summary: {out / "summary.json"}   trials: {out / "trials.csv"}')
    for p in summary.get('plots', []):
        print(f'plot:    {p}')


def positioning_line(summary: dict[str, Any]) -> str:
    """One line: succeeded and on the ball against the paper, distance and time medians."""
    n, paper = summary.get('n_trials', 0), summary.get('paper') or {}
    return (f"{summary.get('n_succeeded', 0)}/{n} succeeded, {summary.get('n_contact', 0)}/{n} ended on "
            f"the ball (paper: {paper.get('successes', '—')}/{paper.get('trials', '—')}), distance median "
            f"{_mm(summary.get('distance_median'))} mm, time to contact median "
            f"{_num(summary.get('time_to_contact_median_s'), '.1f')} s sim (p95 "
            f"{_num(summary.get('time_to_contact_p95_s'), '.1f')}), time to reach median "
            f"{_num(summary.get('time_to_reach_median_s'), '.1f')} s sim")


def _num(x, fmt: str) -> str:
    return 'nan' if x is None else format(x, fmt)


def _mm(x) -> str:
    return 'nan' if x is None else f'{x * 1e3:.2f}'


def _fmt(m, s) -> str:
    if m is None:
        return '—'
    return f'{m:+.2f} ± {s:.2f}' if s is not None else f'{m:+.2f}'


def table(summary: dict[str, Any]) -> str:
    """The terminal table: measured against the paper's numbers, segment by segment.

    Only the tables that mean something for the run: the steady-state table when the summary has
    a steady-state error (shape experiments), its success row when the paper gives a success
    count, the RMS table for sine tracking, the positioning line for positioning.
    """
    lines = []
    name = summary.get('experiment', '?')
    bag = summary.get('bag_contents') or {}
    scene = summary.get('scene', '')
    mode = summary.get('mode', '')
    paper = summary.get('paper') or {}
    if name == 'positioning':
        lines.append(f'positioning: {positioning_line(summary)}')
    else:
        head = f"{name}: {summary.get('n_succeeded', 0)}/{summary.get('n_trials', 0)} trials succeeded"
        if mode or scene:
            head += f"  ({mode}{', scene ' + scene if scene else ''})"
        lines.append(head)
    # the steady-state table only where there is a steady state (not for sine tracking, whose
    # summary holds no mean: its RMS table follows)
    if name != 'positioning' and any(m is not None for m in summary.get('steady_state_error_mean') or []):
        lines.append('steady-state curvature error, 1/m (mean ± std over succeeded trials)')
        lines.append(f"{'segment':>8}  {'goal':>6}  {'softarm':>14}  {'paper':>14}")
        mean = summary.get('steady_state_error_mean')
        std = summary.get('steady_state_error_std')
        segs = summary.get('active_segments') or []
        pref = dict(zip(paper.get('segments', []), paper.get('steady_state_error', [])))
        goal = summary['trials'][0]['goal'] if summary.get('trials') else []
        for s in segs:
            m = mean[s - 1] if mean else None
            sd = std[s - 1] if std else None
            p = pref.get(s)
            g = goal[s - 1] if len(goal) >= s else float('nan')
            lines.append(f'{s:>8}  {g:>6.1f}  {_fmt(m, sd):>14}  {(_fmt(*p) if p else "—"):>14}')
        if paper.get('successes') is not None:
            lines.append(f"{'success':>8}  {'':>6}  {summary.get('n_succeeded', 0):>6}/{summary.get('n_trials', 0):<7}"
                         f"  {paper.get('successes', '—'):>6}/{paper.get('trials', '—'):<7}")
    if 'rms_tracking_error' in summary:
        lines.append('RMS tracking error of the tracked segment, 1/m (paper: plots only, Fig. 24)')
        segs = {t['condition']['label'] if 'label' in t['condition'] else '': t['condition']['segment']
                for t in summary.get('trials', []) if t.get('condition')}
        for label, r in summary['rms_tracking_error'].items():
            seg = segs.get(label, len(r) - 1)
            lines.append(f'  {label:>14}: segment {seg + 1}: {r[seg]:.2f}')
    if paper.get('citation') and name != 'positioning':
        lines.append(f"paper: {paper['citation']}")
    failed = [t for t in summary.get('trials', []) if not t['success']]
    for t in failed:
        lines.append(f"  trial {t['index']}: FAILED: {t['reason']}")
    st, wt = summary.get('sim_time_s'), summary.get('wall_time_s')
    if st is not None and wt:
        lines.append(f'sim time {st:.1f} s, wall time {wt:.1f} s (sim/wall {st / wt:.2f})')
    if summary.get('interrupted'):
        lines.append('INTERRUPTED: partial results')
    if bag.get('truncated'):
        meta = bag.get('metadata_message_count')
        lines.append(f"bag TRUNCATED (not closed by its writer): {bag.get('cut_bytes', 0)} bytes after the "
                     f"last complete record not read; {bag.get('message_count', 0)} messages read"
                     + (f' (metadata.yaml, as of the last flush: {meta})' if meta is not None else ''))
    return '\n'.join(lines)
