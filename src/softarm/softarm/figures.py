"""The figures of the paper's design analyses, regenerated into one folder, and the envelope figure.

``python -m softarm.figures OUTDIR`` writes (PNG, Agg backend):

* ``fig8_deformation.png`` — Sec. 3.3 slice model on the Table 1 segment: neutral axis per
  iteration, the measured pressure input, and θ against fill beside Table 2 (θᴹ, θᴾ) and the
  simulator's fill → bend map (:func:`softarm.actuation.bend_angle_from_fill`);
* ``fig9_ecoflex.png`` — the outer rubber's true stress – true strain curve used (Fig. 9's role);
* ``deformation_wall_thickness.png`` — sensitivity of θ to the unprinted wall thickness t̄;
* ``fig18b_confinement.png`` — rigid and soft minimum confining spaces, aspect ratio 6:1, bend π/2;
* ``fig19_confinement_ratio.png`` — V_H / V_S against κ_e for several aspect ratios;
* ``fig23_shape_fitting.png`` — Algorithm 3: soft (blue) and rigid (red) backbones advanced along
  each path, link length 25 %, 33 %, 41 % of the path.

Also here: :func:`plot_envelope`, the statically reachable envelope of Sec. 6.3 with example
inverse-kinematics solutions (``python -m softarm.ik OUT.png`` draws it for the default arm).
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike

from softarm.kinematics import THETA0_HANGING

DPI = 80


def _plt():
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    plt.rcParams.update({'font.size': 8, 'axes.titlesize': 9, 'figure.dpi': DPI})
    return plt


def _save(fig, out: Path, name: str) -> Path:
    path = out / name
    fig.savefig(path, dpi=DPI, bbox_inches='tight')
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def fig8_deformation(out: Path) -> Path:
    """Fig. 8 analogue: neutral axis per iteration, pressure input, θ against fill."""
    from softarm import actuation
    from softarm.deformation import TABLE1, TABLE2, simulate

    plt = _plt()
    res = simulate(TABLE1)
    fig, ax = plt.subplots(1, 3, figsize=(10, 3.2))
    cmap = plt.get_cmap('viridis')
    for k in range(len(res.theta)):
        na = res.neutral_axis(k, theta0=-math.pi / 2) * 100
        ax[0].plot(na[:, 0], na[:, 1], color=cmap(k / (len(res.theta) - 1)), lw=1.2)
    ax[0].set_aspect('equal')
    ax[0].set_title('neutral axis per iteration (J = 15)')
    ax[0].set_xlabel('x, cm')
    ax[0].set_ylabel('z, cm')
    ax[1].plot(np.arange(len(res.pressure)), res.pressure / 1e3, 'o-', color='k')
    ax[1].set_title('input pressure (Table 2 rows)')
    ax[1].set_xlabel('iteration')
    ax[1].set_ylabel('p_c, kPa')
    v = np.linspace(0, 72, 145)
    uni = simulate(TABLE1, schedule='uniform')
    ax[2].plot(res.volume_ccm, np.degrees(res.theta), 'o-', label='slice model, Table 2 pressures')
    ax[2].plot(uni.volume_ccm, np.degrees(uni.theta), '.:', color='C1', label='slice model, 10 uniform steps')
    ax[2].plot([r[1] for r in TABLE2], [r[4] for r in TABLE2], 's', color='k', label='θᴹ measured (Table 2)')
    ax[2].plot([r[1] for r in TABLE2], [r[3] for r in TABLE2], 'x', color='r', label='θᴾ paper model')
    ax[2].plot(v, np.degrees(actuation.bend_angle_from_fill(v * 1e-6)), '--', color='gray',
               label='simulator map (actuation)')
    ax[2].set_xlabel('fill volume, cm³')
    ax[2].set_ylabel('θ, deg')
    ax[2].set_title(f't̄ = {TABLE1.wall_thickness * 1e3:.2f} mm, b = {TABLE1.b:g}')
    ax[2].legend(fontsize=7)
    return _save(fig, out, 'fig8_deformation.png')


def fig9_ecoflex(out: Path) -> Path:
    """The Ecoflex 00-30 curve used (true stress against true strain)."""
    from softarm.deformation import ECOFLEX_00_30

    plt = _plt()
    lam = np.linspace(1.0, 5.0, 200)
    fig, ax = plt.subplots(figsize=(4, 3))
    ax.plot(np.log(lam), ECOFLEX_00_30.true_stress(lam) / 1e3)
    ax.set_xlabel('true strain ln λ')
    ax.set_ylabel('true stress, kPa')
    ax.set_title('Ecoflex 00-30, Yeoh fit (uniaxial)')
    return _save(fig, out, 'fig9_ecoflex.png')


def deformation_wall_thickness(out: Path) -> Path:
    """θ against fill for t̄ around the chosen value."""
    from softarm.deformation import TABLE1, TABLE2, WALL_THICKNESS, simulate

    plt = _plt()
    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    for f in (0.8, 0.9, 1.0, 1.1, 1.2):
        res = simulate(replace(TABLE1, wall_thickness=WALL_THICKNESS * f))  # 'table2' schedule
        ax.plot(res.volume_ccm, np.degrees(res.theta), '-' if f == 1.0 else ':',
                label=f't̄ = {WALL_THICKNESS * f * 1e3:.2f} mm')
    ax.plot([r[1] for r in TABLE2], [r[4] for r in TABLE2], 's', color='k', label='θᴹ (Table 2)')
    ax.set_xlabel('fill volume, cm³')
    ax.set_ylabel('θ, deg')
    ax.set_title('sensitivity to the wall thickness t̄')
    ax.legend(fontsize=7)
    return _save(fig, out, 'deformation_wall_thickness.png')


def fig18b_confinement(out: Path) -> Path:
    """Rigid and soft minimum confining spaces for a 6:1 link, environment bend π/2."""
    from softarm.confinement import fig18b_numbers

    plt = _plt()
    n = fig18b_numbers()
    R = 1.0 / n['kappa_e']
    fig, axes = plt.subplots(1, 2, figsize=(8, 4))
    for ax, r_e, theta, title in ((axes[0], n['r_e_rigid'], n['theta_e'], 'rigid link: V_H'),
                                  (axes[1], n['r_e_soft'], n['theta_e'], 'soft link: V_S (same bend)')):
        a = np.linspace(-theta / 2, theta / 2, 100)
        for rr in (R - r_e, R + r_e):
            ax.plot(rr * np.sin(a), R - rr * np.cos(a), 'k-', lw=1)
        ax.plot(R * np.sin(a), R - R * np.cos(a), 'k:', lw=0.6)
        ax.fill(np.concatenate([(R - r_e) * np.sin(a), (R + r_e) * np.sin(a[::-1])]),
                np.concatenate([R - (R - r_e) * np.cos(a), R - (R + r_e) * np.cos(a[::-1])]), alpha=0.15)
        ax.set_aspect('equal')
        ax.set_title(f'{title}, r_e = {r_e:.2f} w_r')
    # the rigid link: inner side touching the inner wall at its middle, corners on the outer wall
    w, L = n['w_r'], n['L_r']
    y_in = (R - n['r_e_rigid'])
    rect = np.array([[-L / 2, y_in], [L / 2, y_in], [L / 2, y_in + w], [-L / 2, y_in + w], [-L / 2, y_in]])
    axes[0].plot(rect[:, 0], R - rect[:, 1], 'r-', lw=2)
    # the soft link of the same size bent along the centreline
    s = np.linspace(-L / 2, L / 2, 60) / R
    for off in (-w / 2, w / 2):
        axes[1].plot((R + off) * np.sin(s), R - (R + off) * np.cos(s), 'b-', lw=2)
    fig.suptitle(f"L_r : w_r = 6 : 1, bend π/2: V_H / V_S = {n['ratio_same_bend']:.2f} over the same bend "
                 f"({n['ratio_V_H_over_V_S']:.2f} with eq. 26 per link)")
    return _save(fig, out, 'fig18b_confinement.png')


def fig19_confinement_ratio(out: Path) -> Path:
    """V_H/V_S against κ_e w_r for aspect ratios 2…10."""
    from softarm.confinement import volume_ratio

    plt = _plt()
    kw = np.linspace(0.0, 2.0, 401)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for i, ar in enumerate((2, 4, 6, 8, 10)):
        c = f'C{i}'
        ax.plot(kw, volume_ratio(ar, kw, same_bend_angle=True), '-', color=c, label=f'{ar}:1')
        ax.plot(kw, volume_ratio(ar, kw), '--', color=c, lw=0.8)
    ax.set_yscale('log')
    ax.set_xlabel('κ_e w_r (environment curvature × link diameter)')
    ax.set_ylabel('V_H / V_S')
    ax.set_title('solid: same bend, = (2 r_e / w_r)²; dashed: eq. 26 per link')
    ax.legend(title='L_r : w_r', fontsize=7)
    return _save(fig, out, 'fig19_confinement_ratio.png')


def fig23_shape_fitting(out: Path, steps: int = 40) -> Path:
    """Fig. 23 style: for each path, the soft (blue) and rigid (red) robots at every other step."""
    from softarm.shape_fitting import LINK_FRACTIONS, _default_paths, advance

    plt = _plt()
    paths = _default_paths()
    fig, axes = plt.subplots(len(paths), 1 + len(LINK_FRACTIONS), figsize=(9, 2.3 * len(paths)))
    for r, path in enumerate(paths.values()):
        axes[r, 0].plot(path.xy[:, 0], path.xy[:, 1], 'k-', lw=1.5)
        axes[r, 0].set_ylabel(path.name)
        for c, f in enumerate(LINK_FRACTIONS, start=1):
            run = advance(path, f, steps)
            ax = axes[r, c]
            ax.plot(path.xy[:, 0], path.xy[:, 1], color='0.7', lw=3)
            for k in range(1, steps, 2):
                sb, rb = run.soft_backbone(k), run.rigid_backbone(k)
                ax.plot(sb[:, 0], sb[:, 1], 'b-', lw=0.6, alpha=0.5)
                ax.plot(rb[:, 0], rb[:, 1], 'r-', lw=0.6, alpha=0.5)
            s = run.summary()
            ax.set_title(f"{f:.0%}: soft {s['soft_error'] * 1e3:.2f} mm, rigid {s['rigid_error'] * 1e3:.2f} mm",
                         fontsize=7)
        for ax in axes[r]:
            ax.set_aspect('equal')
            ax.set_xticks([])
            ax.set_yticks([])
    axes[0, 0].set_title('path')
    return _save(fig, out, 'fig23_shape_fitting.png')


def plot_envelope(lengths: ArrayLike, kappa_bounds: tuple[ArrayLike, ArrayLike],
                  base_curvatures: Sequence[float] = (0.0,), ax=None, examples: int = 3,
                  theta0: float = THETA0_HANGING, title: str | None = None):
    """Draw statically reachable envelopes (one per base curvature) and example IK solutions.

    The axes are the sagittal plane, x_sag right and z_sag down (planar y = −z_sag), m.

    :param lengths: (N,) planar arc lengths, m.
    :param kappa_bounds: ``(kappa_min, kappa_max)``, 1/m.
    :param base_curvatures: measured base curvatures to draw an envelope for, 1/m.
    :param ax: matplotlib axes, or None for a new figure.
    :param examples: IK solutions drawn inside the first envelope.
    :return: the axes.
    """
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from softarm.ik import inverse_kin, reachable_envelope
    from softarm.kinematics import planar_backbone, planar_endpoints

    L = np.asarray(lengths, dtype=float)
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 5.2))
    colors = ['tab:blue', 'tab:orange', 'tab:green', 'tab:red', 'tab:purple']
    handles = []
    for j, k1 in enumerate(base_curvatures):
        env = reachable_envelope(L, k1, kappa_bounds, theta0=theta0)
        ny, nx = env.mask.shape
        xs = env.origin[0] + env.resolution * np.arange(nx)
        ys = env.origin[1] + env.resolution * np.arange(ny)
        c = colors[j % len(colors)]
        ax.contourf(xs, -ys, env.mask.astype(float), levels=[0.5, 1.5], colors=[c], alpha=0.18)
        ax.contour(xs, -ys, env.mask.astype(float), levels=[0.5], colors=[c], linewidths=1.2)
        handles.append(Line2D([], [], color=c, label=f'envelope, base κ₁ = {k1:+.1f} 1/m '
                                                     f'({env.area * 1e4:.0f} cm²)'))
        if j == 0 and examples:
            rng = np.random.default_rng(2)
            inside = env.samples[env.contains(env.samples, margin=0.02)]
            for p in inside[rng.choice(inside.shape[0], size=min(examples, inside.shape[0]),
                                       replace=False)]:
                r = inverse_kin(p[0], p[1], k1, L, kappa_bounds=kappa_bounds, theta0=theta0)
                if not r.success:
                    continue
                pts = np.vstack([[0.0, 0.0], planar_endpoints(r.kappa, L, theta0)])
                bb = planar_backbone(r.kappa, L, 11, theta0)      # each arc drawn finely
                ax.plot(bb[:, 0], -bb[:, 1], '-', color='0.25', lw=1.6)
                ax.plot(pts[1:-1, 0], -pts[1:-1, 1], 'o', color='0.25', ms=3)
                ax.plot(p[0], -p[1], 'k+', ms=9)
    handles.append(Line2D([], [], color='0.25', marker='o', ms=3,
                          label='minimal-strain IK solutions (+ goal)'))
    ax.plot([0.0], [0.0], 'ks', ms=6)
    ax.plot([0.0, 0.0], [0.0, L.sum()], ':', color='0.5', lw=1)
    ax.set_xlabel('x_sag  [m]')
    ax.set_ylabel('z_sag  [m]  (down, with gravity)')
    ax.invert_yaxis()
    ax.set_aspect('equal')
    ax.grid(True, alpha=0.3)
    ax.legend(handles=handles, loc='upper left', fontsize=7)
    ax.set_title(title or 'Statically reachable envelope in the sagittal plane (Sec. 6.3)',
                 fontsize=9)
    return ax


def envelope_figure(out: Path) -> Path:
    """The default arm's envelopes for a straight and a bent passive base, written to ``out`` (PNG)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from softarm.arm import ArmSpec
    from softarm.ik import planar_bounds_from_spec

    spec = ArmSpec.default()
    lo, hi = planar_bounds_from_spec(spec)
    ax = plot_envelope(spec.total_lengths, (lo, hi),
                       base_curvatures=(0.0, 0.6 * float(hi[0]), 0.6 * float(lo[0])))
    ax.figure.tight_layout()
    ax.figure.savefig(out, dpi=90)
    plt.close(ax.figure)
    return Path(out)


FIGURES = (fig8_deformation, fig9_ecoflex, deformation_wall_thickness, fig18b_confinement,
           fig19_confinement_ratio, fig23_shape_fitting)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m softarm.figures OUTDIR``: write every figure of the design analyses into OUTDIR."""
    ap = argparse.ArgumentParser(description='Regenerate the figures of the design analyses.')
    ap.add_argument('outdir', type=Path)
    args = ap.parse_args(argv)
    args.outdir.mkdir(parents=True, exist_ok=True)
    for fn in FIGURES:
        p = fn(args.outdir)
        print(f'{p}  {p.stat().st_size / 1024:.0f} kB')
    return 0


if __name__ == '__main__':
    sys.exit(main())
