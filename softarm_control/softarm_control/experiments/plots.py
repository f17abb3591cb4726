"""Plots in the paper's style (matplotlib, Agg backend, PNG).

- :func:`plot_curvature`: per active segment, κ_target (red) against κ_meas (black) over time,
  all trials overlaid (Figs. 24, 25a, 26a);
- :func:`plot_shape`: the arm in the sagittal plane at t = 20 s after each trial's start,
  reference (red, dashed) on the measured backbone (a wide grey band) (Figs. 25b, 26b);
- :func:`plot_positioning_configurations`: positioning, the first and second plans against the
  measured configurations at their ends, with the ball (Fig. 27a/b);
- :func:`plot_positioning_curvature`: positioning, κ_target against κ_meas over the first
  trial (Fig. 27d);
- :func:`plot_markers` / :func:`render_markers`: one frame of ``arm/markers`` (what RViz or
  Foxglove show) drawn in 3-D by matplotlib, for machines where no viewer runs.

Every plot is drawn from a :class:`~softarm_control.experiments.metrics.Run` (the bag).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from softarm_control.experiments.metrics import Run, Trial

RED, BLACK = '#d62728', 'black'
MEASURED_GREY = '#404040'
MEASURED_LW = 5.0
"""The measured backbone in the shape plot: a band wider than the reference line on it, pt."""


def _plt():
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def _title(run: Run) -> str:
    name = run.spec.name if run.spec else 'recorded goals'
    scene = run.meta.get('scene')
    return f"{name.replace('_', ' ')}" + (f' ({run.meta.get("mode", "")}, scene {scene})' if scene else '')


def _equal_limits(ax, points: np.ndarray, min_half: float, margin: float = 0.02) -> None:
    """Equal x and y scales with limits from the data (m): the box keeps its size, so matplotlib
    has no limits to override (``adjustable='datalim'`` with set limits warns that it ignores them)."""
    lo, hi = points.min(axis=0) - margin, points.max(axis=0) + margin
    mid, half = (lo + hi) / 2, (hi - lo) / 2
    w, h = ax.get_figure().get_size_inches() * ax.get_position().size
    # the half-ranges that fill the box at one scale and hold every point
    scale = max(half[0] / w, half[1] / h, min_half / w)
    ax.set_xlim(mid[0] - scale * w, mid[0] + scale * w)
    ax.set_ylim(mid[1] - scale * h, mid[1] + scale * h)
    ax.set_aspect('equal', adjustable='box')


def plot_curvature(run: Run, path: Path, dpi: int = 90) -> Path | None:
    """κ_target (red) and κ_meas (black) per active segment against time since trial start."""
    trials = [t for t in run.trials if t.measured is not None and t.measured.t.size]
    if not trials:
        return None
    plt = _plt()
    if run.spec is not None and run.spec.kind == 'sine':
        return _plot_sine(run, trials, path, dpi, plt)
    active = [i for i, a in enumerate(trials[0].active) if a] or list(range(trials[0].goal.size))
    fig, axes = plt.subplots(len(active), 1, figsize=(6.0, 1.8 * len(active) + 0.6), sharex=True, squeeze=False)
    for row, seg in zip(axes[:, 0], active):
        for tr in trials:
            if tr.reference is not None and tr.reference.t.size and tr.reference.kappa.shape[1] > seg:
                row.plot(tr.reference.t - tr.t0, tr.reference.kappa[:, seg], color=RED, lw=1.0, alpha=0.7)
            if tr.measured.kappa.shape[1] > seg:
                row.plot(tr.measured.t - tr.t0, tr.measured.kappa[:, seg], color=BLACK, lw=0.8, alpha=0.7)
        row.set_ylabel(f'κ{seg + 1} (1/m)')
        row.grid(alpha=0.3)
    axes[-1, 0].set_xlabel('t (s)')
    axes[0, 0].plot([], [], color=RED, label='κ_target')
    axes[0, 0].plot([], [], color=BLACK, label='κ_measured')
    axes[0, 0].legend(loc='best', fontsize=8)
    axes[0, 0].set_title(f'{_title(run)}: {len(trials)} trials', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _plot_sine(run: Run, trials: list[Trial], path: Path, dpi: int, plt) -> Path:
    omegas = sorted({t.condition.omega for t in trials if t.condition})
    exps = sorted({t.condition.experiment for t in trials if t.condition})
    fig, axes = plt.subplots(len(exps), len(omegas), figsize=(4.0 * len(omegas), 2.0 * len(exps) + 0.6),
                             squeeze=False)
    for tr in trials:
        c = tr.condition
        ax = axes[exps.index(c.experiment), omegas.index(c.omega)]
        t_rel = tr.measured.t - tr.t0
        tt = np.linspace(0, max(t_rel.max(), 1e-3), 400)
        ax.plot(tt, c.reference(tt), color=RED, lw=1.0)
        ax.plot(t_rel, tr.measured.kappa[:, c.segment], color=BLACK, lw=0.8)
        ax.set_title(f'Exp. {c.experiment}, ω = {c.omega:g} rad/s', fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel('t (s)')
    for ax in axes[:, 0]:
        ax.set_ylabel('κ (1/m)')
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_shape(run: Run, path: Path, lengths=None, passive_lengths=None, dpi: int = 90) -> Path | None:
    """The arm in the sagittal plane at ``spec.snapshot_time`` after each trial's start.

    Reference (red dashed line, from ``arm/reference``) drawn on the measured backbone (a wide
    grey band, from ``arm/state``), both by Algorithm 4 (``softarm.kinematics.planar_backbone``). A trial shorter than the snapshot
    time is drawn at its last sample; the title gives the time used.
    """
    from softarm.arm import ArmSpec
    from softarm.kinematics import planar_backbone

    trials = [t for t in run.trials if t.measured is not None and t.measured.t.size]
    if not trials:
        return None
    spec = ArmSpec.default()
    L = np.asarray(lengths if lengths is not None else spec.lengths, dtype=float)
    P = np.asarray(passive_lengths if passive_lengths is not None else spec.passive_lengths, dtype=float)
    t_snap = run.spec.snapshot_time if run.spec else 20.0
    plt = _plt()
    fig, ax = plt.subplots(figsize=(4.2, 5.0))
    used, drawn = [], [np.zeros((1, 2))]
    for tr in trials:
        t = min(tr.t0 + t_snap, tr.t1)
        used.append(t - tr.t0)
        km = tr.measured.at(t)
        if km is not None and km.size == L.size:
            bb = planar_backbone(km, L, passive_lengths=P)
            # a wide grey band under the reference: both stay visible where they coincide
            ax.plot(bb[:, 0], bb[:, 1], color=MEASURED_GREY, lw=MEASURED_LW, alpha=0.7,
                    solid_capstyle='round', zorder=2)
            drawn.append(bb[:, :2])
        kr = tr.reference.at(t) if tr.reference is not None else None
        if kr is None:
            kr = tr.goal
        if kr is not None and kr.size == L.size:
            bb = planar_backbone(kr, L, passive_lengths=P)
            ax.plot(bb[:, 0], bb[:, 1], color=RED, lw=1.2, ls='--', zorder=3)
            drawn.append(bb[:, :2])
    ax.plot([], [], color=RED, lw=1.2, ls='--', label='reference')
    ax.plot([], [], color=MEASURED_GREY, lw=MEASURED_LW, alpha=0.7, label='measured')
    ax.plot([0], [0], 'ks', ms=5)
    _equal_limits(ax, np.vstack(drawn), min_half=0.15)
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.grid(alpha=0.3)
    ax.legend(loc='lower left', fontsize=8)
    ts = f'{min(used):.1f}' if max(used) - min(used) < 0.05 else f'{min(used):.1f}–{max(used):.1f}'
    ax.set_title(f'{_title(run)}\nsagittal plane at t = {ts} s', fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_positioning_configurations(run: Run, path: Path, max_trials: int = 4, dpi: int = 90) -> Path | None:
    """Fig. 27a/b: the first plan (red) and the measured configuration when the second plan was
    made (blue, dotted), the second plan (red, dashed) and the measured configuration at the end
    (blue) in the trial's sagittal plane, with the ball and the goal point (+)."""
    from softarm.arm import ArmSpec
    from softarm.kinematics import planar_backbone
    from softarm.positioning import sagittal_target

    shown = [t for t in run.trials if t.plans and t.target is not None
             and t.measured is not None and t.measured.t.size][:max_trials]
    if not shown:
        return None
    plt = _plt()
    L = np.asarray(ArmSpec.default().total_lengths)
    radius = float(run.spec.meta.get('ball_radius', 0.02)) if run.spec else 0.02
    fig, axes = plt.subplots(1, len(shown), figsize=(3.2 * len(shown), 3.8), squeeze=False)
    for ax, t in zip(axes[0], shown):
        k_meas, gamma = t.measured.kappa[-1], float(t.measured.gamma[-1])
        lengths = t.measured.lengths
        lm = np.asarray(lengths) if lengths is not None and len(lengths) == len(L) else L
        curves = [(t.plans[0], 'tab:red', '-', 'plan 1')]
        if len(t.plans) > 1:
            # measured when the second plan was made: the end of the first move
            k1 = t.measured.at(t.plan_times[1]) if len(t.plan_times) > 1 else None
            if k1 is not None:
                curves.append((k1, 'tab:blue', ':', 'measured at plan 2'))
            curves.append((t.plans[1], 'tab:red', '--', 'plan 2'))
        curves.append((k_meas, 'tab:blue', '-', 'measured (end)'))
        for k, color, style, label in curves:
            bb = planar_backbone(np.asarray(k), lm, 12)
            ax.plot(bb[:, 0], -bb[:, 1], color=color, ls=style, lw=2, label=label)
        _, cx, cy = sagittal_target(t.target.ball_center, gamma)
        ax.add_patch(plt.Circle((cx, -cy), radius, color='orange', alpha=0.5))
        _, px, py = sagittal_target(t.target.target, gamma)
        ax.plot(px, -py, 'k+', ms=8)
        ax.set_aspect('equal')
        ax.invert_yaxis()
        distance = t.verdict.distance if t.verdict is not None else float('nan')
        ax.set_title(f'trial {t.index}: {distance * 1e3:.1f} mm', fontsize=8)
        ax.set_xlabel('x_sag [m]')
        ax.grid(True, alpha=0.3)
    axes[0][0].set_ylabel('z_sag [m] (down)')
    axes[0][0].legend(fontsize=7, loc='upper left')
    fig.suptitle('Positioning (Fig. 27a/b): planned vs measured configuration', fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_positioning_curvature(run: Run, path: Path, dpi: int = 90) -> Path | None:
    """Fig. 27d: κ_target (red) and κ_meas (black) over time per active segment, first trial."""
    t = next((t for t in run.trials if t.measured is not None and t.measured.t.size
              and t.reference is not None and t.reference.t.size), None)
    if t is None:
        return None
    plt = _plt()
    tm, km = t.measured.t, t.measured.kappa
    tr, kr = t.reference.t, t.reference.kappa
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
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


MARKERS_TOPIC = '/arm/markers'
_LINE_STRIP, _SPHERE, _CYLINDER, _SPHERE_LIST = 4, 2, 3, 7   # visualization_msgs/Marker types
_ADD = 0


def _stamp_s(m) -> float:
    return float(m.header.stamp.sec) + 1e-9 * float(m.header.stamp.nanosec)


def markers_at(bagdir: Path, t: float | None = None):
    """The ``arm/markers`` message of a bag nearest to graph time ``t`` (s; None = the last one),
    decoded by :func:`softarm_control.bag.read_messages`; None if the bag has none."""
    from softarm_control.bag import read_messages

    best, best_dt = None, math.inf
    for msg in read_messages(bagdir, topics=[MARKERS_TOPIC]):
        added = [m for m in msg.msg.markers if m.action == _ADD]
        if not added:
            continue
        dt = 0.0 if t is None else abs(_stamp_s(added[0]) - t)
        if dt <= best_dt:
            best, best_dt = msg.msg, dt
    return best


def render_markers(markers, path: Path, title: str = '', dpi: int = 110) -> Path:
    """One ``visualization_msgs/MarkerArray`` (``arm/markers``) drawn in 3-D by matplotlib, as a
    viewer would show it: line strips as lines of their width, spheres and sphere lists, the
    scene's cylinders by their axis. Frame ``arm_base`` (m), drawn with +z down (the hanging
    arm hangs). For a figure where no RViz or Foxglove can run; the title says so."""
    plt = _plt()

    def rgba(c):
        return (float(c.r), float(c.g), float(c.b), float(c.a))

    items = []     # (kind, points (M,3), width m, colours, namespace)
    for m in markers.markers:
        if m.action != _ADD:
            continue
        if m.type in (_LINE_STRIP, _SPHERE_LIST):
            p = np.array([[q.x, q.y, q.z] for q in m.points], dtype=float).reshape(-1, 3)
            cols = [rgba(c) for c in m.colors] if len(m.colors) == len(p) else [rgba(m.color)] * len(p)
            if len(p):
                items.append(('line' if m.type == _LINE_STRIP else 'dots', p, m.scale.x, cols, m.ns))
        elif m.type in (_SPHERE, _CYLINDER):
            c = np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])
            if m.type == _SPHERE:
                items.append(('dots', c[None], m.scale.x, [rgba(m.color)], m.ns))
            else:
                q = m.pose.orientation
                # the cylinder's axis: the marker's +z turned by its orientation
                axis = np.array([2 * (q.x * q.z + q.w * q.y), 2 * (q.y * q.z - q.w * q.x), 1 - 2 * (q.x ** 2 + q.y ** 2)])
                ends = np.array([c - 0.5 * m.scale.z * axis, c + 0.5 * m.scale.z * axis])
                items.append(('line', ends, m.scale.x, [rgba(m.color)] * 2, m.ns))
    pts = np.vstack([np.zeros((1, 3))] + [it[1] for it in items])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, half = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 0.1) + 0.03
    fig = plt.figure(figsize=(5.2, 5.6))
    ax = fig.add_subplot(projection='3d')
    # a width in m as points: the cube's edge (2 half) spans about half the figure's height
    pt_per_m = 0.5 * 5.6 * 72.0 / (2 * half)
    handles = {}
    for kind, p, width, cols, ns in items:
        if kind == 'line':
            h, = ax.plot(p[:, 0], p[:, 1], p[:, 2], color=cols[0], lw=max(0.8, width * pt_per_m),
                         solid_capstyle='round')
        else:
            h = ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=(width * pt_per_m) ** 2, c=cols, depthshade=False)
        handles.setdefault(ns, (kind, cols[0]))
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] + half, mid[2] - half)      # +z down: the hanging arm hangs
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.set_zlabel('z (m), down')
    ax.view_init(elev=12, azim=-60)
    from matplotlib.lines import Line2D

    ax.legend([Line2D([], [], color=c, lw=3) if k == 'line' else
               Line2D([], [], color=c, marker='o', ls='', ms=6) for k, c in handles.values()],
              list(handles), loc='upper left', fontsize=7)
    ax.set_title(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_markers(run: Run, bagdir: Path, path: Path, dpi: int = 110) -> Path | None:
    """The ``arm/markers`` frame at the shape plot's time of the first trial, rendered in 3-D by
    :func:`render_markers`; None if the bag has no markers."""
    trial = next((t for t in run.trials if t.measured is not None and t.measured.t.size), None)
    t_snap = run.spec.snapshot_time if run.spec else 20.0
    t = None if trial is None else min(trial.t0 + t_snap, trial.t1)
    markers = markers_at(bagdir, t)
    if markers is None:
        return None
    when = '' if t is None else f' at t = {t:.1f} s'
    return render_markers(markers, path, dpi=dpi, title=(
        f'{_title(run)}: arm/markers{when}\nrendered from the bag by softarm\'s matplotlib '
        '(not a viewer screenshot)'))
