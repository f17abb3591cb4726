"""The measurement step of Algorithm 2 as a ROS-free object: endpoints + γ → κ, L, θ, with the
safety rules of ``state_estimator`` (occlusion, outliers, hold, low-pass, twist).

The geometry is the core's measurement step (:func:`softarm.estimation.estimate_from_base`:
``to_sagittal``, ``single_seg_inv_kin``, ``out_of_plane``); this module only decides which frames
are believed.

Rules, per frame:

1. Any endpoint not valid → the frame is not used (``reason='occluded'``); a frame with another
   number of endpoints (or flags) than the arm has segments → not used (``'endpoint count'``,
   counted in ``wrong_count``, the count seen in :attr:`StateEstimatorCore.last_wrong_count`).
2. ``single_seg_inv_kin`` refuses the data (``ValueError``) → not used (``'inverse kinematics'``).
3. A segment's implied arc length departs from its reference length by more than
   ``outlier_fraction`` of it → not used, counted (``'outlier'``).
4. A used frame optionally passes a first-order low-pass on κ and L with cut-off
   ``filter_cutoff`` Hz (time constant τ = 1/(2π f_c), which is also its delay for slow signals);
   tip angles follow from the filtered values, θₙ = θ₀ + Σ κᵢLᵢ.
5. A frame not used yields ``valid=False`` (the controller holds) with the last good values, or,
   with ``hold_last_good``, the last good state with ``valid=True`` and its ``age`` while that age
   is at most ``max_hold_age``.
6. A frame the caller refuses before the geometry (:meth:`StateEstimatorCore.refuse`: the stage
   angle γ is unknown, ``'stage stale'`` or ``'stage not finite'``) is not used, counted
   (``stage_stale``, ``stage_nan``), and never held: without γ the plane of the endpoints is unknown.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from softarm.estimation import estimate_from_base
from softarm.kinematics import THETA0_HANGING


@dataclass(frozen=True)
class EstimatorConfig:
    """:ivar reference_lengths: (N,) length each implied arc is compared with, m (the actuated arc
        length L when ``passive_lengths`` are given; the whole endplate-to-endplate length when
        they are not).
    :ivar passive_lengths: (N,) straight passive length per segment, m, half at each end
        (``ArmSpec.passive_lengths``); ``None`` = the paper's Fig. 16 assumption L_P → 0, which
        biases κ by up to 4.6 m⁻¹ on the S shape of the default arm (bench_estimation)."""

    reference_lengths: tuple[float, ...]
    outlier_fraction: float = 0.25
    hold_last_good: bool = False
    max_hold_age: float = 0.5
    filter_cutoff: float = 0.0
    twist_warning: float = 0.01
    theta0: float = THETA0_HANGING
    passive_lengths: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        # a length <= 0 (or NaN) makes every frame an outlier: refuse it where it is given
        for i, x in enumerate(self.reference_lengths):
            if not (math.isfinite(x) and x > 0.0):
                raise ValueError(f'reference_lengths must all be > 0 m, entry {i + 1} of '
                                 f'{list(self.reference_lengths)} is {x!r}')

    @property
    def n_segments(self) -> int:
        return len(self.reference_lengths)

    @property
    def filter_delay(self) -> float:
        """Delay of the low-pass for slow signals, s (0 when off)."""
        return 1.0 / (2.0 * math.pi * self.filter_cutoff) if self.filter_cutoff > 0.0 else 0.0


@dataclass(frozen=True)
class Estimate:
    """One ``arm/state``: arrays (N,) in 1/m, m, rad, m; ``age`` s; ``reason`` why not fresh."""

    kappa: np.ndarray
    lengths: np.ndarray
    tip_angles: np.ndarray
    valid: bool
    age: float = 0.0
    out_of_plane: np.ndarray = field(default_factory=lambda: np.zeros(0))
    reason: str = ''
    held: bool = False


class StateEstimatorCore:
    """Stateful estimator; :meth:`update` once per ``mocap/endpoints`` frame."""

    def __init__(self, config: EstimatorConfig) -> None:
        self.config = config
        self.counts: Counter = Counter()
        self.last_out_of_plane = np.zeros(0)
        #: (endpoints, valid flags) of the last frame whose count was not the arm's, else None
        self.last_wrong_count: tuple[int, int] | None = None
        self._good: Estimate | None = None
        self._good_t: float | None = None
        self._filt_t: float | None = None
        self._kf: np.ndarray | None = None
        self._lf: np.ndarray | None = None

    def update(self, points_base: np.ndarray, valid: np.ndarray, gamma: float, t: float) -> Estimate:
        """Estimate from one frame.

        :param points_base: (N, 3) endpoints in ``arm_base``, m.
        :param valid: (N,) tracked flags.
        :param gamma: stage angle, rad.
        :param t: capture time of the frame, s (any epoch; differences matter).
        """
        cfg = self.config
        self.counts['frames'] += 1
        p = np.asarray(points_base, dtype=float)
        v = np.asarray(valid, dtype=bool)
        n = cfg.n_segments
        if p.shape != (n, 3) or v.shape != (n,):
            self.last_wrong_count = (len(p) if p.ndim else 0, len(v) if v.ndim else 0)
            return self._reject('endpoint count', t)
        if not v.all() or not np.all(np.isfinite(p)):
            return self._reject('occluded', t)
        try:
            meas = estimate_from_base(p, gamma, cfg.theta0, passive_lengths=cfg.passive_lengths)
        except ValueError:
            return self._reject('inverse kinematics', t)
        kappa, lengths, thetas, oop = meas.kappa, meas.lengths, meas.thetas, meas.out_of_plane
        self.last_out_of_plane = oop
        if meas.max_out_of_plane > cfg.twist_warning:
            self.counts['twist_warnings'] += 1
        ref = np.asarray(cfg.reference_lengths)
        if np.any(np.abs(lengths - ref) > cfg.outlier_fraction * ref):
            return self._reject('outlier', t)
        if cfg.filter_cutoff > 0.0:
            kappa, lengths = self._filter(kappa, lengths, t)
            thetas = cfg.theta0 + np.cumsum(kappa * lengths)
        est = Estimate(kappa, lengths, thetas, True, 0.0, oop)
        self._good, self._good_t = est, t
        self.counts['good'] += 1
        return est

    def refuse(self, reason: str, t: float) -> Estimate:
        """A frame not used for ``reason`` (``'stage stale'`` or ``'stage not finite'``): rule 6.

        :param t: capture time of the frame, s.
        """
        self.counts['frames'] += 1
        return self._reject(reason, t)

    def _filter(self, kappa: np.ndarray, lengths: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        if self._kf is None or self._filt_t is None or t - self._filt_t > cfg.max_hold_age or t < self._filt_t:
            self._kf, self._lf = kappa.copy(), lengths.copy()
        else:
            a = 1.0 - math.exp(-2.0 * math.pi * cfg.filter_cutoff * (t - self._filt_t))
            self._kf = self._kf + a * (kappa - self._kf)
            self._lf = self._lf + a * (lengths - self._lf)
        self._filt_t = t
        return self._kf.copy(), self._lf.copy()

    def _reject(self, reason: str, t: float) -> Estimate:
        cfg = self.config
        key = {'occluded': 'occluded', 'inverse kinematics': 'inverse_kinematics_failures',
               'outlier': 'outliers', 'endpoint count': 'wrong_count', 'stage stale': 'stage_stale',
               'stage not finite': 'stage_nan'}[reason]
        self.counts[key] += 1
        good = self._good
        if good is None:
            z = np.zeros(cfg.n_segments)
            return Estimate(z, np.asarray(cfg.reference_lengths, dtype=float), cfg.theta0 + z, False,
                            float('inf'), reason=reason)
        age = max(0.0, t - self._good_t)
        if cfg.hold_last_good and age <= cfg.max_hold_age and key not in ('stage_stale', 'stage_nan'):
            self.counts['held'] += 1
            return Estimate(good.kappa, good.lengths, good.tip_angles, True, age, good.out_of_plane, reason, True)
        return Estimate(good.kappa, good.lengths, good.tip_angles, False, age, good.out_of_plane, reason)
