"""Iterative slice model of a pressurised channel: Sections 3.3.1–3.3.4, eqs. 1–15, Table 1, Fig. 8.

One channel of a segment's outer layer, of undeformed length ``L`` [m], is cut into ``J`` slices
of wall length ``w̄ = L/J`` [m]. Slice ``i`` (1-based, ``i = 1`` at the inlet) has a deformed channel
diameter ``ĥ_i``, distal (outer) wall length ``ŵ_i`` and wall thickness ``t̂_i`` [m]; ``ĥ_0`` is the
inlet's diameter, which the stiff inlet insert holds at its undeformed value ``h̄``. Each iteration
``k`` takes the next measured pressure ``p_k`` [Pa] and the previous iteration's geometry:

* stresses, eq. 2 and eq. 4 (``b`` = 4, the model's one free parameter)::

      σ_c,i = p (ĥ_{i-1} + ĥ_i) / (4 t̂_i)          σ_L,i = p ĥ_{i-1}² / (4 b t̂_i (t̂_i + ĥ_{i-1}))

* strains from the outer rubber's uniaxial true stress – true strain relation (Fig. 9; here a
  published Yeoh fit of Ecoflex 00-30, :data:`ECOFLEX_00_30`);
* geometry, eqs. 5–11: ``ŵ = w̄ (ε_L + 1)``, mid-wall circumference ``ĉ = π (h̄ + t̄)(ε_c + 1)``,
  ``ĥ = ĉ/π − t̂`` and incompressibility of the slice's rubber ``Ā w̄ = Â (w̄ + ŵ)/2`` with
  ``A = π((h/2 + t)² − (h/2)²) = π t (h + t)``. Since ``ĥ + t̂ = ĉ/π`` these two equations solve in
  closed form: ``t̂ = Ā w̄ / (w̃ ĉ)``, ``w̃ = (w̄ + ŵ)/2``;
* bend angle, eq. 12, read with the arctangent **inside** the sum (see :func:`slice_bend_angles`).

``ε + 1`` in eqs. 5 and 7 is a stretch. The paper looks ``ε`` up on a *true* strain curve, so read
literally the stretch is ``1 + ε_true = 1 + ln λ`` (``strain_reading='literal'``, the default, as
printed); ``strain_reading='stretch'`` uses the material's stretch ``λ = exp(ε_true)`` itself.

Eq. 12. The slice is the quadrilateral with the inextensible side ``w̄`` (neutral axis), the two
channel sides ``ĥ_{i-1}`` (normal to the previous slice's neutral axis) and ``ĥ_i``, and the outer
wall ``ŵ_i``. The law of cosines in the triangle (``ĥ_{i-1}``-corner, far corner, ``ĥ_i``-top)
with the diagonal ``√(ĥ_{i-1}² + w̄²)`` gives the angle at the far neutral-axis corner, and
the slice's bend is that angle minus the right angle a straight slice would have there::

    θ̄_i = arccos((ĥ_{i-1}² + w̄² + ĥ_i² − ŵ_i²) / (2 ĥ_i √(ĥ_{i-1}² + w̄²))) − arctan(w̄ / ĥ_{i-1})
    θ = Σ_i θ̄_i

At ``ŵ = w̄``, ``ĥ_{i-1} = ĥ_i`` the arccos equals ``arctan(w̄/ĥ)``: zero bend. The printed grouping
(the arctangent once, outside the sum) gives ``(J − 1) arctan(w̄/h̄)`` ≈ 780° for the unpressurised
Table 1 channel, so it cannot be the intended one (``eq12_reading='printed'`` evaluates it).

The model's goal (within 5° of θᴹ on Table 2's rows B–F, 10° on row A) and the modelling choices
evaluated for it, each with t̄ recalibrated (minimax, ``calibrate_wall_thickness``; t̄ is the one
calibrated parameter, nothing else is fitted). Errors θ − θᴹ in degrees, rows F E D C B A:

* the 17 kPa Yeoh fit (:data:`ECOFLEX_00_30_STIFF`), inextensible inner layer, stiff
  inlet, b = 4, ``'table2'`` schedule: t̄ 1.24 mm, −5.1 −3.8 −0.9 +2.7 +5.3 +10.3 (misses on F, B,
  A by ≤ 0.3°; no t̄ does better than 1.05× the tolerances);
* (1) other published Ecoflex 00-30 fits: SOROTOKI's 8.4 kPa preset (:data:`ECOFLEX_00_30`, the
  **default**): t̄ 2.17 mm, −1.9 +0.3 +2.1 +1.5 −1.2 +2.6, **meets**; SOROTOKI's commented
  7.61 kPa fit: t̄ 2.32 mm, −3.6 +0.4 +3.6 +3.3 −0.8 +1.7, meets; a neo-Hookean solid matched to
  Smooth-On's 69 kPa 100 % modulus (C1 = 19.7 kPa): t̄ 1.08 mm, −7.7 −5.2 −0.5 +4.6 +7.7 +12.1,
  misses. What decides is the modulus level, not the curve's shape: the 17 kPa curve scaled by
  0.5, 0.65, 0.8 meets (t̄ 2.17, 1.80, 1.51 mm; largest error +3.2, +5.1 (A), +7.7 (A)), scaled by
  1.0 it misses: the goal needs an Ecoflex whose 100 % stress is about 0.42–0.67 of the bulletin's
  69 kPa (the range tested). The softer material takes a thicker wall, and the thicker wall's
  thinning steepens θ against the fill. SOROTOKI's Ogden preset (Ecoflex0030_Ogden.m: C1 = 1.241,
  A1 = 3.034, C2 = 7.89e-9, A2 = 13.02) was not used: in the toolkit's MPa units its shear modulus
  is 0.62 MPa, some 20 times Ecoflex 00-30's or more. Marechal et al. (2021, Soft Robotics,
  "Toward a common framework and database of materials for soft robotics") could not be retrieved
  here, so its data are not in this comparison. The ``'stretch'`` strain reading misses with every
  material (17 kPa fit: t̄ 1.61 mm, −23.9 … +2.3; with the 8.4 kPa fit the slices leave the
  model's domain for every t̄ in 0.6–3 mm);
* (2) the inner Mold Star 15 layer 5.5 times stiffer than the outer rubber (Section 3.3.1; the
  paper's model takes it inextensible), ``inner_modulus_ratio=5.5``, its strain from the same eq.
  4 stress of the previous geometry as the outer wall: 17 kPa fit, t̄ 1.02 mm, −5.1 −1.1 +2.5 +5.0
  +5.9 +10.1, misses; 8.4 kPa fit, t̄ 1.73 mm, −7.4 0.0 +6.3 +7.4 +3.1 +4.1, misses. (Driving the
  inner layer with the stress of the *updated* geometry instead meets the goal with the 17 kPa fit
  — t̄ 0.98 mm, −1.7 +0.1 +1.7 +1.6 −0.5 +1.5 — but then the two layers of one slice would be
  strained by stresses of different iterations, against the paper's update rule, so it is not
  offered);
* (3) b and the inlet: the text's "longitudinal stress ... approximately one eighth of the
  circumferential stress" read as σ_L = σ_c / 8 instead of eq. 4 with b = 4: 17 kPa fit t̄ 1.37
  mm, −10.2 −7.4 −2.0 +4.5 +10.2 +17.8; 8.4 kPa fit t̄ 2.46 mm, −7.0 −3.3 +1.0 +4.1 +6.3 +13.9;
  both miss. A free inlet (ĥ_0 = ĥ_1, no stiff insert): 17 kPa fit t̄ 1.41 mm, −5.5 −4.8 −1.7 +2.6
  +5.5 +10.0, misses; 8.4 kPa fit t̄ 2.72 mm, −1.6 −1.1 −0.1 +0.2 −0.8 +3.1, meets, but the
  paper's crush-resistant inlet insert (Fig. 5(f), Section 3.3.4) supports the stiff inlet, which
  stays;
* (4) how the pressures enter: ``'uniform'`` (Table 1's 10 iterations, interpolated pressures): 17
  kPa fit, best t̄ 1.35 mm, A +29; 8.4 kPa fit t̄ 2.41 mm, −15.6 −8.7 +0.2 +8.9 +15.6 +25.3.
  Adding Table 3's 24 cm³ point as one more iteration: 17 kPa t̄ 1.32 mm, −12.9 … +23.2; 8.4 kPa
  t̄ 2.31 mm, −9.9 −4.6 +1.8 +7.2 +9.9 +16.4. Iterating each pressure to the geometry's fixed
  point (a static reading; converges in 14–32 steps) makes θ nearly flat in the fill (θ_F/θ_A
  1.2–1.8 for t̄ 1–3 mm and both fits, against 8.9 measured), so it misses by far: the model's
  steepness comes from its one step per measured pressure, and the measured six are the input.

Units: SI inside (m, Pa, rad); the CLI and :func:`table2` print cm³, kPa and degrees like Table 2.
Reference: Marchese & Rus (2016), Sections 3.3.1–3.3.7 (shared/reference/); numbers from
shared/data/paper_facts.yaml (``segment_model_table1``, ``table2_unloaded``, ``table3_loaded``).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

__all__ = [
    'YeohMaterial', 'ECOFLEX_00_30', 'ECOFLEX_00_30_STIFF', 'INNER_MODULUS_RATIO', 'PRESETS', 'ChannelGeometry',
    'TABLE1', 'WALL_THICKNESS', 'WALL_THICKNESS_STIFF', 'TABLE2',
    'pressure_profile', 'TABLE2_SCHEDULE', 'SliceState', 'initial_state', 'step', 'slice_bend_angles', 'DeformationResult',
    'simulate', 'table2', 'calibrate_wall_thickness', 'bend_angle_at_volume', 'DeformationError',
]


class DeformationError(ValueError):
    """The slice model left its domain (non-positive thickness, a slice that does not close)."""


@dataclass(frozen=True)
class YeohMaterial:
    """Incompressible Yeoh solid, ``W = Σ C_k (I₁ − 3)^k``; uniaxial true (Cauchy) stress.

    :ivar c1: Pa. :ivar c2: Pa. :ivar c3: Pa.
    :ivar source: where the constants come from.
    """

    c1: float
    c2: float
    c3: float
    source: str = ''

    def true_stress(self, stretch):
        """Uniaxial true stress at stretch ``λ`` (>= 1 in tension), Pa; shape of ``stretch``.

        ``σ = 2 (λ² − 1/λ) (C1 + 2 C2 (I₁−3) + 3 C3 (I₁−3)²)``, ``I₁ = λ² + 2/λ``.
        """
        lam = np.asarray(stretch, dtype=float)
        x = lam**2 + 2.0 / lam - 3.0
        return 2.0 * (lam**2 - 1.0 / lam) * (self.c1 + 2.0 * self.c2 * x + 3.0 * self.c3 * x**2)

    def true_strain_for_stress(self, sigma):
        """Inverse of the true stress – true strain curve: ``ε_true = ln λ`` at true stress ``σ`` [Pa].

        Vectorised safeguarded Newton on ``ln λ`` (the curve is monotone for these constants).
        :param sigma: true stress, Pa (array), >= 0.
        :return: true strain, same shape.
        """
        s = np.asarray(sigma, dtype=float)
        if np.any(s < 0):
            raise DeformationError('negative stress: the slice model is for an inflating channel')
        e = np.log1p(s / (6.0 * self.c1))  # small-strain guess (E = 6 C1), exact to first order
        lo = np.zeros_like(s)
        hi = np.full_like(s, 5.0)  # λ = e^5 ≈ 148: far past rupture
        for _ in range(60):
            lam = np.exp(e)
            f = self.true_stress(lam) - s
            lo = np.where(f < 0, e, lo)
            hi = np.where(f >= 0, e, hi)
            dlam = 1e-6 * lam
            dfde = (self.true_stress(lam + dlam) - self.true_stress(lam - dlam)) / (2 * dlam) * lam
            e_new = e - f / np.where(dfde > 0, dfde, 1.0)
            bad = (e_new <= lo) | (e_new >= hi) | ~np.isfinite(e_new)
            e_new = np.where(bad, 0.5 * (lo + hi), e_new)
            if np.all(np.abs(e_new - e) < 1e-13):
                e = e_new
                break
            e = e_new
        return e


#: Ecoflex 00-30 (the outer rubber, Table 4 item 2), the default: Yeoh C1 = 8.4 kPa, C2 = 0.1 kPa,
#: C3 = 0, the ``Ecoflex0030`` preset of the SOROTOKI soft-robotics toolkit (B. J. Caasenbrood et
#: al., github.com/BJCaasenbrood/SorotokiCode, src/fem/materials/samples/Ecoflex0030.m at commit
#: d062777fe52c902c402f41bedabd1d56385f2094; the 17 kPa fit below is a comment there). Initial
#: Young's modulus 6 C1 = 50 kPa; engineering stress at 100 % strain 30.8 kPa, 0.45 of the 69 kPa
#: (10 psi) "100 % modulus" of Smooth-On's Ecoflex 00-30 bulletin. A second toolkit fit, a
#: commented "Yeoh" alternative in Ecoflex0030.m at commit 0eaf60d100c635a89751edf5bac6421a34d786f4
#: (C1 = 7.61 kPa, C2 = 0.242 kPa, C3 = -0.62 Pa), has nearly the same curve (29.9 kPa at 100 %).
#: Provenance caveat: the toolkit names no test data for either, and its Ecoflex 00-50 preset uses
#: the same C2 = 0.1 kPa, C3 = 0 (with C1 = 14.5 kPa).
ECOFLEX_00_30 = YeohMaterial(8.4e3, 0.1e3, 0.0,
                             source='Yeoh fit, SOROTOKI Ecoflex0030.m @ d062777 (Caasenbrood et al.); '
                                    'E0 = 50 kPa, 30.8 kPa at 100% (Smooth-On bulletin: 69 kPa)')

#: The stiffer fit: Yeoh C1 = 17 kPa, C2 = -0.2 kPa, C3 = 0.023 kPa, the same toolkit's other
#: Ecoflex 00-30 preset (active in Ecoflex0030.m at 0eaf60d and in +preset/+material/Ecoflex0030.m
#: at f3c63b6083f7930e0285da4efbae19b992a866a6; the same C2, C3 with C1 = 3 kPa make its Ecoflex
#: 00-10 preset). Engineering stress at 100 % strain 57.7 kPa against the bulletin's 69 kPa;
#: initial Young's modulus 6 C1 = 102 kPa. Selectable with ``material=ECOFLEX_00_30_STIFF`` and
#: t̄ = :data:`WALL_THICKNESS_STIFF` (CLI ``--preset stiff``).
ECOFLEX_00_30_STIFF = YeohMaterial(17.0e3, -0.2e3, 0.023e3,
                                   source='Yeoh fit, SOROTOKI Ecoflex0030.m @ 0eaf60d / +preset (Caasenbrood '
                                          'et al.); cf. Smooth-On Ecoflex 00-30 bulletin, 100% modulus 69 kPa')

#: Modulus of the inner layer (Mold Star 15, Table 4 item 4) over the outer one: "approximately 5.5
#: times greater" (Section 3.3.1). The paper, and the default channel, take the inner layer as
#: inextensible; ``ChannelGeometry(inner_modulus_ratio=INNER_MODULUS_RATIO)`` stretches it instead.
INNER_MODULUS_RATIO = 5.5

#: Channel wall thickness t̄ [m] chosen for the Table 1 segment: not printed (Table 1 lost it).
#: Calibrated on Table 2 with the default model (:data:`ECOFLEX_00_30`, inextensible inner layer,
#: ``'table2'`` schedule; ``--calibrate``: minimax of the error over the goal's tolerances,
#: 2.171 mm; least squares 2.174 mm) and rounded; it lies within the 1–3 mm that a 3.2 mm channel
#: in the tip segment's ≈ 3.6 cm outer diameter allows. The goal holds for t̄ in about 2.13–2.21 mm
#: (−1.9 %, +1.8 %); θ falls by about 1.5 % per 1 % of t̄ (``--sensitivity``).
WALL_THICKNESS = 2.17e-3

#: t̄ [m] for :data:`ECOFLEX_00_30_STIFF` (inextensible inner layer), calibrated
#: the same way (minimax 1.241 mm, least squares 1.229 mm) and rounded: rows C–E meet the goal, A,
#: B and F miss it by ≤ 0.3° (+10.3°, +5.3°, −5.1°).
WALL_THICKNESS_STIFF = 1.24e-3

#: Model presets of the CLI: name → (material, inner-layer modulus ratio, t̄ [m]).
PRESETS = {'default': (ECOFLEX_00_30, None, WALL_THICKNESS),
           'stiff': (ECOFLEX_00_30_STIFF, None, WALL_THICKNESS_STIFF),
           'stiff-inner5.5': (ECOFLEX_00_30_STIFF, INNER_MODULUS_RATIO, 1.02e-3)}


@dataclass(frozen=True)
class ChannelGeometry:
    """Undeformed channel of one segment (Table 1), SI units.

    :ivar length: actuated channel length ``L``, m.
    :ivar n_slices: ``J``.
    :ivar diameter: channel diameter ``h̄``, m (uniform, eq. 14) or (J,) per slice.
    :ivar wall_thickness: ``t̄``, m (uniform, eq. 15) or (J,) per slice.
    :ivar b: free parameter of eq. 4.
    :ivar inlet_diameter: ``ĥ_0``, m; ``None`` = ``h̄`` of slice 1 (the stiff inlet does not expand);
        ``'free'`` = ``ĥ_1`` of the current geometry (no inlet constraint, the ideal of eqs. 13–15).
    :ivar inner_modulus_ratio: ``None`` (default): the paper's inextensible inner layer. A number
        (e.g. :data:`INNER_MODULUS_RATIO` = 5.5, Section 3.3.1): the inner layer's modulus over the
        outer rubber's; the neutral side of slice i then stretches to ``w̄ (ε_in + 1)``, ``ε_in`` the
        outer rubber's strain at ``σ_L,i / ratio`` (the outer rubber's curve scaled by the ratio,
        under the same eq. 4 stress of the previous iteration's geometry).
    """

    length: float = 0.071
    n_slices: int = 15
    diameter: float | tuple = 0.0032
    wall_thickness: float | tuple = WALL_THICKNESS
    b: float = 4.0
    inlet_diameter: float | str | None = None
    inner_modulus_ratio: float | None = None

    @property
    def slice_length(self) -> float:
        """``w̄ = L / J``, m (Table 1: 0.47 cm)."""
        return self.length / self.n_slices

    def per_slice(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(w̄, h̄, t̄), each (J,), m."""
        J = self.n_slices
        h = np.broadcast_to(np.asarray(self.diameter, dtype=float), (J,)).copy()
        t = np.broadcast_to(np.asarray(self.wall_thickness, dtype=float), (J,)).copy()
        w = np.full(J, self.slice_length)
        if np.any(h <= 0) or np.any(t <= 0):
            raise DeformationError('channel diameter and wall thickness must be positive')
        return w, h, t


#: Table 1's segment: L + 2 L_P = 9.7 cm, L = 7.1 cm, J = 15, w̄ = 0.47 cm, h̄ = 0.32 cm, b = 4.
TABLE1 = ChannelGeometry()

#: Table 2 (unloaded, Fig. 10a): label, volume [cm³], pressure [kPa], θᴾ [deg], θᴹ [deg].
TABLE2 = (('F', 72, 40.6, 121, 122.5), ('E', 64, 39.0, 104, 105.6), ('D', 56, 35.7, 83, 83.6),
          ('C', 48, 32.8, 61, 61.4), ('B', 40, 31.5, 39, 40.2), ('A', 32, 29.7, 16, 13.8))

# The measured fill → pressure profile: Table 2's rows, Table 3's extra row (24 cm³, 23.0 kPa; its
# other pressures equal Table 2's, so the same profile) and the empty channel (0, 0).
_PROFILE_V = np.array([0.0, 24.0, 32.0, 40.0, 48.0, 56.0, 64.0, 72.0])      # cm³
_PROFILE_P = np.array([0.0, 23.0, 29.7, 31.5, 32.8, 35.7, 39.0, 40.6])      # kPa


def pressure_profile(volume_ccm):
    """Measured channel pressure at a fill volume, Pa (linear between the measured points).

    :param volume_ccm: fill volume, cm³, in [0, 72].
    :return: pressure, Pa, same shape.
    """
    v = np.asarray(volume_ccm, dtype=float)
    if np.any(v < 0) or np.any(v > _PROFILE_V[-1] + 1e-9):
        raise ValueError(f'fill volume outside the measured profile [0, {_PROFILE_V[-1]}] cm^3')
    return np.interp(v, _PROFILE_V, _PROFILE_P) * 1e3


@dataclass(frozen=True)
class SliceState:
    """Deformed geometry of the J slices, each (J,), m.

    ``w_inner``: length of each slice's neutral (inner-layer) side; ``None`` = ``w̄`` (inextensible).
    """

    h: np.ndarray
    w: np.ndarray
    t: np.ndarray
    w_inner: np.ndarray | None = None


def initial_state(geom: ChannelGeometry) -> SliceState:
    """The undeformed channel."""
    w, h, t = geom.per_slice()
    return SliceState(h=h, w=w, t=t, w_inner=None if geom.inner_modulus_ratio is None else w.copy())


def _inlet(geom: ChannelGeometry, state: SliceState) -> float:
    if geom.inlet_diameter == 'free':
        return float(state.h[0])
    if geom.inlet_diameter is None:
        return float(geom.per_slice()[1][0])
    return float(geom.inlet_diameter)


def step(geom: ChannelGeometry, state: SliceState, pressure: float, material: YeohMaterial = ECOFLEX_00_30,
         strain_reading: str = 'literal') -> SliceState:
    """One iteration: stresses from ``state`` at ``pressure`` (eqs. 2, 4), strains, new geometry (eqs. 5–11).

    :param geom: the undeformed channel.
    :param state: the previous iteration's deformed geometry.
    :param pressure: channel pressure ``p_c``, Pa (>= 0).
    :param material: the outer rubber.
    :param strain_reading: ``'literal'`` (``ε + 1`` with the true strain) or ``'stretch'`` (``λ``).
    :return: the new :class:`SliceState`.
    :raises DeformationError: if the wall thickness leaves (0, ∞).
    """
    if pressure < 0:
        raise DeformationError('negative pressure')
    w_bar, h_bar, t_bar = geom.per_slice()
    h_prev = np.concatenate(([_inlet(geom, state)], state.h[:-1]))
    sigma_c = pressure * (h_prev + state.h) / (4.0 * state.t)                                  # eq. 2
    sigma_l = pressure * h_prev**2 / (4.0 * geom.b * state.t * (state.t + h_prev))            # eq. 4
    e_c = material.true_strain_for_stress(sigma_c)
    e_l = material.true_strain_for_stress(sigma_l)
    if strain_reading not in ('literal', 'stretch'):
        raise ValueError(f'unknown strain_reading {strain_reading!r}')
    to_stretch = (lambda e: 1.0 + e) if strain_reading == 'literal' else np.exp
    s_c, s_l = to_stretch(e_c), to_stretch(e_l)
    w_inner = None
    if geom.inner_modulus_ratio is not None:  # the inner layer: same σ_L, modulus × ratio (Sec. 3.3.1)
        w_inner = w_bar * to_stretch(material.true_strain_for_stress(sigma_l / geom.inner_modulus_ratio))
    w_new = w_bar * s_l                                                                        # eq. 5
    c_new = math.pi * (h_bar + t_bar) * s_c                                                    # eqs. 7-8
    a_bar = math.pi * t_bar * (h_bar + t_bar)                                                  # eq. 10
    a_new = a_bar * w_bar / (0.5 * (w_bar + w_new))                                            # eq. 9
    t_new = a_new / c_new                    # eq. 11 with ĥ + t̂ = ĉ/π: Â = π t̂ (ĥ + t̂) = t̂ ĉ
    h_new = c_new / math.pi - t_new                                                            # eq. 6
    if np.any(~np.isfinite(t_new)) or np.any(t_new <= 0) or np.any(h_new <= 0):
        raise DeformationError('slice geometry left its domain')
    return SliceState(h=h_new, w=w_new, t=t_new, w_inner=w_inner)


def slice_bend_angles(geom: ChannelGeometry, state: SliceState, eq12_reading: str = 'grouped') -> np.ndarray:
    """Bend angle of each slice, eq. 12, rad, (J,).

    :param geom: the undeformed channel (for ``w̄`` and ``ĥ_0``).
    :param state: the deformed slices; the neutral side is ``state.w_inner`` where given (the
        stretched inner layer), else ``w̄``.
    :param eq12_reading: ``'grouped'`` (the arctangent per slice, derived in the module
        docstring); ``'printed'`` returns per-slice arccos terms with the single arctangent
        subtracted from the first, so that the sum is the printed grouping.
    :return: (J,) angles; their sum is θ.
    :raises DeformationError: if a slice's four sides do not close (triangle inequality).
    """
    w_bar = geom.slice_length if state.w_inner is None else np.asarray(state.w_inner, dtype=float)
    h_prev = np.concatenate(([_inlet(geom, state)], state.h[:-1]))
    diag = np.sqrt(h_prev**2 + w_bar**2)
    arg = (-state.w**2 + h_prev**2 + w_bar**2 + state.h**2) / (2.0 * state.h * diag)
    if np.any(np.abs(arg) > 1 + 1e-9):
        raise DeformationError('a slice does not close: outer wall longer than the other three sides allow')
    acos = np.arccos(np.clip(arg, -1.0, 1.0))
    if eq12_reading == 'grouped':
        return acos - np.arctan(w_bar / h_prev)
    if eq12_reading == 'printed':
        out = acos.copy()
        out[0] -= math.atan(np.broadcast_to(w_bar, h_prev.shape)[0] / h_prev[0])
        return out
    raise ValueError(f'unknown eq12_reading {eq12_reading!r}')


@dataclass
class DeformationResult:
    """A run of the slice model over a fill schedule.

    :ivar volume_ccm: (K,) fill volume per iteration, cm³ (iteration 0 = empty).
    :ivar pressure: (K,) input pressure, Pa.
    :ivar theta: (K,) accumulated bend angle θ, rad.
    :ivar slice_theta: (K, J) bend angle per slice, rad.
    :ivar h, w, t: (K, J) deformed geometry per iteration, m.
    :ivar w_inner: (K, J) length of each slice's neutral (inner-layer) side, m; ``None`` = ``w̄``.
    """

    volume_ccm: np.ndarray
    pressure: np.ndarray
    theta: np.ndarray
    slice_theta: np.ndarray
    h: np.ndarray
    w: np.ndarray
    t: np.ndarray
    geometry: ChannelGeometry = field(default_factory=ChannelGeometry)
    w_inner: np.ndarray | None = None

    def neutral_axis(self, k: int = -1, theta0: float = 0.0) -> np.ndarray:
        """Neutral axis of iteration ``k`` as a polyline of J+1 points, (J+1, 2), m.

        The inner layer: J straight pieces of length ``w̄`` (or the stretched ``w_inner``), each
        turned by its slice's bend. Starts at the origin along ``theta0`` (rad from +x).
        """
        ang = theta0 + np.concatenate(([0.0], np.cumsum(self.slice_theta[k])))[:-1]
        d = self.geometry.slice_length if self.w_inner is None else self.w_inner[k]
        steps = np.stack([d * np.cos(ang), d * np.sin(ang)], axis=1)
        return np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])


#: Fill volumes [cm³] of the ``'table2'`` schedule: the empty channel, then Table 2's rows A … F.
TABLE2_SCHEDULE = (0.0, 32.0, 40.0, 48.0, 56.0, 64.0, 72.0)


def simulate(geom: ChannelGeometry = TABLE1, n_iterations: int | None = None, max_volume_ccm: float = 72.0,
             material: YeohMaterial = ECOFLEX_00_30, strain_reading: str = 'literal',
             eq12_reading: str = 'grouped', pressures=None, schedule: str = 'table2') -> DeformationResult:
    """Run the slice model: iteration k applies ``p_k`` to the geometry of iteration k − 1.

    Schedules (the paper gives the pressures as "measured ... successively input each
    iteration" and Table 1 says 10 iterations, but prints only Table 2's six pressures):

    * ``'table2'`` (default): the empty channel, then one iteration per Table 2 row at its
      measured pressure, ``V = 0, 32, 40, …, 72`` cm³ (7 states, 6 pressure iterations);
    * ``'uniform'``: ``K = n_iterations`` (default 10, Table 1) states at equal volume steps
      ``V_k = V_max k / (K − 1)`` (10 give 0, 8, …, 72 cm³; rows A … F are iterations 4 … 9), the
      pressure from :func:`pressure_profile` (which adds Table 3's 24 cm³ point and 0 at 0).

    The iterations are part of the model, not a discretisation: each applies its pressure to
    the previous geometry once, so fewer, larger steps lag further behind equilibrium.

    :param geom: undeformed channel.
    :param n_iterations: K >= 2 for ``'uniform'`` (default 10); must be ``None`` or 7 for ``'table2'``.
    :param max_volume_ccm: last fill volume of ``'uniform'``, cm³ (<= 72).
    :param material: outer rubber.
    :param strain_reading: see :func:`step`.
    :param eq12_reading: see :func:`slice_bend_angles`.
    :param pressures: optional (K,) pressures, Pa, replacing the schedule's (then ``volume_ccm``
        is the nominal ``'uniform'`` schedule).
    :param schedule: ``'table2'`` or ``'uniform'``.
    :return: :class:`DeformationResult`.
    """
    if pressures is not None:
        schedule = 'uniform'
        n_iterations = len(pressures)
    if schedule == 'table2':
        if n_iterations not in (None, len(TABLE2_SCHEDULE)):
            raise ValueError("the 'table2' schedule has 7 states; use schedule='uniform' to vary them")
        vol = np.array(TABLE2_SCHEDULE)
        n_iterations = len(vol)
    elif schedule == 'uniform':
        n_iterations = 10 if n_iterations is None else int(n_iterations)
        if n_iterations < 2:
            raise ValueError('n_iterations must be >= 2')
        vol = max_volume_ccm * np.arange(n_iterations) / (n_iterations - 1)
    else:
        raise ValueError(f'unknown schedule {schedule!r}')
    p = pressure_profile(vol) if pressures is None else np.asarray(pressures, dtype=float)
    if p.shape != vol.shape:
        raise ValueError('pressures must have n_iterations entries')
    state = initial_state(geom)
    J = geom.n_slices
    hs, ws, ts, th, wi = (np.empty((n_iterations, J)) for _ in range(5))
    for k in range(n_iterations):
        if k > 0:
            state = step(geom, state, float(p[k]), material, strain_reading)
        hs[k], ws[k], ts[k] = state.h, state.w, state.t
        wi[k] = geom.slice_length if state.w_inner is None else state.w_inner
        th[k] = slice_bend_angles(geom, state, eq12_reading)
    return DeformationResult(volume_ccm=vol, pressure=p, theta=th.sum(axis=1), slice_theta=th,
                             h=hs, w=ws, t=ts, geometry=geom,
                             w_inner=None if geom.inner_modulus_ratio is None else wi)


def bend_angle_at_volume(result: DeformationResult, volume_ccm):
    """θ [rad] at fill volumes [cm³], linear between iterations."""
    return np.interp(np.asarray(volume_ccm, dtype=float), result.volume_ccm, result.theta)


def table2(geom: ChannelGeometry = TABLE1, **kwargs) -> list[dict]:
    """Table 2 regenerated: one dict per row (F … A) with the model's θ beside the paper's.

    :param geom: channel (default Table 1 with :data:`WALL_THICKNESS`).
    :param kwargs: passed to :func:`simulate`.
    :return: rows with ``label, volume_ccm, pressure_kPa, theta_pred_deg, theta_paper_pred_deg,
        theta_meas_deg, error_deg`` (ours − measured).
    """
    res = simulate(geom, **kwargs)
    rows = []
    for label, v, p_kpa, th_p, th_m in TABLE2:
        th = math.degrees(float(bend_angle_at_volume(res, v)))
        rows.append({'label': label, 'volume_ccm': v, 'pressure_kPa': p_kpa, 'theta_pred_deg': round(th, 2),
                     'theta_paper_pred_deg': th_p, 'theta_meas_deg': th_m, 'error_deg': round(th - th_m, 2)})
    return rows


#: Tolerances of the model's goal per Table 2 row, deg (10 on row A, 5 on B–F).
GOAL_TOLERANCE_DEG = {'A': 10.0, 'B': 5.0, 'C': 5.0, 'D': 5.0, 'E': 5.0, 'F': 5.0}


def calibrate_wall_thickness(geom: ChannelGeometry = TABLE1, bounds=(0.5e-3, 3.0e-3), objective: str = 'minimax',
                             **kwargs) -> float:
    """t̄ [m] fitting Table 2's θᴹ (rows A–F).

    :param objective: ``'minimax'`` (default): the largest error relative to the goal's
        tolerance (:data:`GOAL_TOLERANCE_DEG`); ``'lsq'``: the sum of squared errors.
    :param bounds: search interval, m (coarse scan, then golden section).
    :param kwargs: passed to :func:`simulate`.
    """
    meas = np.array([r[4] for r in TABLE2])
    tol = np.array([GOAL_TOLERANCE_DEG[r[0]] for r in TABLE2])
    vols = [r[1] for r in TABLE2]

    def cost(t):
        try:
            res = simulate(replace(geom, wall_thickness=float(t)), **kwargs)
        except DeformationError:
            return math.inf
        err = np.degrees(bend_angle_at_volume(res, vols)) - meas
        return float(np.max(np.abs(err) / tol)) if objective == 'minimax' else float(np.sum(err**2))

    grid = np.linspace(bounds[0], bounds[1], 51)
    costs = [cost(t) for t in grid]
    i = int(np.argmin(costs))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    g = (math.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = cost(c), cost(d)
    for _ in range(40):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = cost(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = cost(d)
    return 0.5 * (a + b)


def sensitivity(t_values=None, geom: ChannelGeometry = TABLE1, **kwargs) -> list[dict]:
    """θ at Table 2's volumes for several wall thicknesses t̄ (m) of ``geom``; rows with the max |error|."""
    t_values = t_values if t_values is not None else WALL_THICKNESS * np.array([0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.2])
    out = []
    for t in t_values:
        try:
            rows = table2(replace(geom, wall_thickness=float(t)), **kwargs)
        except DeformationError as exc:
            out.append({'t_bar_mm': float(t) * 1e3, 'error': str(exc)})
            continue
        errs = {r['label']: r['error_deg'] for r in rows}
        out.append({'t_bar_mm': round(float(t) * 1e3, 4), 'theta_F_deg': rows[0]['theta_pred_deg'],
                    'theta_A_deg': rows[-1]['theta_pred_deg'],
                    'max_abs_error_BF_deg': max(abs(errs[k]) for k in 'BCDEF'), 'abs_error_A_deg': abs(errs['A'])})
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m softarm.deformation [--table2] [--json] [--calibrate] [--sensitivity] ...``."""
    ap = argparse.ArgumentParser(description='Slice deformation model of Sec. 3.3 (Table 2, Fig. 8).')
    ap.add_argument('--table2', action='store_true', help='regenerate Table 2 (default action)')
    ap.add_argument('--json', action='store_true', help='one JSON object per row')
    ap.add_argument('--preset', choices=tuple(PRESETS), default='default',
                    help="'default' (ECOFLEX_00_30, t̄ 2.17 mm), 'stiff' (the 17 kPa fit ECOFLEX_00_30_STIFF, "
                         "t̄ 1.24 mm), 'stiff-inner5.5' (that material, inner layer 5.5x stiffer, t̄ 1.02 mm)")
    ap.add_argument('--wall-thickness', type=float, default=None, help="t̄, m (default: the preset's calibrated t̄)")
    ap.add_argument('--slices', type=int, default=TABLE1.n_slices, help='J')
    ap.add_argument('--schedule', choices=('table2', 'uniform'), default='table2',
                    help="'table2': Table 2's six pressures; 'uniform': K equal volume steps")
    ap.add_argument('--iterations', type=int, default=None, help="K of the 'uniform' schedule (default 10)")
    ap.add_argument('--b', type=float, default=TABLE1.b, help='eq. 4 free parameter')
    ap.add_argument('--strain-reading', choices=('literal', 'stretch'), default='literal')
    ap.add_argument('--eq12', choices=('grouped', 'printed'), default='grouped')
    ap.add_argument('--calibrate', action='store_true', help='fit t̄ to Table 2 and print it')
    ap.add_argument('--sensitivity', action='store_true', help='θ against t̄ ± 20 %%')
    args = ap.parse_args(argv)
    material, ratio, t_preset = PRESETS[args.preset]
    t_bar = t_preset if args.wall_thickness is None else args.wall_thickness
    geom = replace(TABLE1, wall_thickness=t_bar, n_slices=args.slices, b=args.b, inner_modulus_ratio=ratio)
    kw = {'n_iterations': args.iterations, 'strain_reading': args.strain_reading, 'eq12_reading': args.eq12,
          'schedule': args.schedule, 'material': material}
    if args.calibrate:
        out = {}
        for obj in ('minimax', 'lsq'):
            t = calibrate_wall_thickness(geom, objective=obj, **kw)
            out[obj] = {'t_bar_m': t, 'rows': table2(replace(geom, wall_thickness=t), **kw)}
        print(json.dumps({'schedule': args.schedule, 'strain_reading': args.strain_reading, 'preset': args.preset,
                          **out}))
        return 0
    if args.sensitivity:
        rows = sensitivity(t_bar * np.array([0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.2]), geom, **kw)
        for r in rows:
            print(json.dumps(r) if args.json else r)
        return 0
    rows = table2(geom, **kw)
    if args.json:
        for r in rows:
            print(json.dumps(r))
    else:
        print(f"{'row':4s}{'V cm3':>7s}{'p kPa':>7s}{'θ model':>9s}{'θP paper':>9s}{'θM':>7s}{'err':>7s}")
        for r in rows:
            print(f"{r['label']:4s}{r['volume_ccm']:7.0f}{r['pressure_kPa']:7.1f}{r['theta_pred_deg']:9.1f}"
                  f"{r['theta_paper_pred_deg']:9.1f}{r['theta_meas_deg']:7.1f}{r['error_deg']:7.1f}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
