"""The paper's experiments as data: goals, allocation, references, targets (Secs. 6.2–6.3,
Figs. 24–27).

No ROS here: the runner (:mod:`~softarm_control.experiments.runner`) executes these specs, and
the analysis (:mod:`~softarm_control.experiments.metrics`) reads them back from the bag's event
stream, so a report from a recorded bag needs nothing but the bag.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from importlib import resources
from typing import Any

import numpy as np
import yaml

from softarm_control.experiments.positioning import PAPER as POSITIONING_PAPER
from softarm_control.experiments.positioning import ball_for_target, random_targets

EXPERIMENTS = ('s_shape', 'c_shape', 'sine_tracking', 'positioning')
"""Names accepted by ``softarm_experiment`` (contract)."""

N_SEGMENTS = 4
PASSIVE_BASE = [False, True, True, True]
"""Figs. 25–26: the base segment is left passive, segments 2–4 are controlled."""


class ExperimentError(ValueError):
    """An experiment name or its options are invalid; the message says why."""


def paper_reference() -> dict[str, Any]:
    """The paper's numbers (``data/paper_reference.yaml``, with citations).

    Falls back on nothing: the file ships with the package.
    """
    text = resources.files('softarm_control').joinpath('data/paper_reference.yaml').read_text()
    return yaml.safe_load(text)


@dataclass(frozen=True)
class ShapeTrial:
    """One shape trial: drive from hanging straight to ``goal`` (all N segments, 1/m)."""

    goal: tuple[float, ...]
    active: tuple[bool, ...]
    label: str = ''


@dataclass(frozen=True)
class SineCondition:
    """One Fig. 24 condition: a sine reference on one segment.

    κ_ref(t) = offset(t) + amplitude · sin(ω t), with offset(t) ramping linearly from 0 to
    ``offset_final`` over ``offset_ramp`` seconds (Experiment 3) and holding.
    """

    experiment: int
    omega: float
    """rad/s"""
    amplitude: float
    offset_final: float
    offset_ramp: float
    prefill_volume: float
    """m³ in each channel of the used pair (Experiment 2: 50 ccm)."""
    segment: int
    """0-based index of the tracked segment."""
    duration: float

    @property
    def label(self) -> str:
        return f'exp{self.experiment}_w{self.omega:g}'

    def reference(self, t: np.ndarray | float) -> np.ndarray:
        """κ_ref at times ``t`` (s since the condition's start), 1/m."""
        t = np.asarray(t, dtype=float)
        if self.offset_ramp > 0:
            offset = self.offset_final * np.clip(t / self.offset_ramp, 0.0, 1.0)
        else:
            offset = np.full_like(t, self.offset_final)
        return offset + self.amplitude * np.sin(self.omega * t)

    @property
    def ramp_rate(self) -> float:
        """Slope of the offset while it ramps, 1/(m s) (0 without a ramp)."""
        return self.offset_final / self.offset_ramp if self.offset_ramp > 0 else 0.0

    def rate(self, t: np.ndarray | float) -> np.ndarray:
        """κ̇_ref at times ``t``, 1/(m s) (the offset ramp's slope while it ramps)."""
        t = np.asarray(t, dtype=float)
        ramp = np.where((t >= 0.0) & (t < self.offset_ramp), self.ramp_rate, 0.0)
        return ramp + self.amplitude * self.omega * np.cos(self.omega * t)

    @property
    def peak_rate(self) -> float:
        """Bound on |κ̇_ref|, 1/(m s): the wave's peak slope plus the offset ramp's."""
        return abs(self.amplitude * self.omega) + abs(self.ramp_rate)

    @property
    def peak_acceleration(self) -> float:
        """Peak |κ̈_ref| of the wave, 1/(m s²) (the ramp's two corners are velocity steps)."""
        return abs(self.amplitude) * self.omega ** 2

    def goal_at(self, t: float, n_segments: int = N_SEGMENTS) -> list[float]:
        """The full curvature vector to command at ``t``: the tracked segment's κ_ref, 0 elsewhere."""
        g = [0.0] * n_segments
        g[self.segment] = float(self.reference(t))
        return g

    def active(self, n_segments: int = N_SEGMENTS) -> list[bool]:
        """Only the tracked segment is controlled."""
        return [i == self.segment for i in range(n_segments)]


@dataclass(frozen=True)
class PositioningTarget:
    """One Fig. 27 trial: bring the end effector onto a ball (Sec. 6.3.2), ``arm_base``, m.

    The goal is the ball's centre with T_offset (centre → end-effector point) in the goal's
    ``offset``, as ``moveToObject`` does; ``target`` = ``ball_center`` + ``offset``.
    """

    target: tuple[float, float, float]
    ball_center: tuple[float, float, float]
    offset: tuple[float, float, float]
    gamma: float = 0.0
    """Stage angle the point was drawn at, rad."""


@dataclass(frozen=True)
class ExperimentSpec:
    """An experiment: its trials and the controller configuration it needs."""

    name: str
    kind: str
    """``shape``, ``sine`` or ``positioning``."""
    controller: dict[str, Any]
    """configuration_controller parameters (allocation, plane_angle, prefill_volume)."""
    trials: int
    shape_trials: tuple[ShapeTrial, ...] = ()
    sine_conditions: tuple[SineCondition, ...] = ()
    positioning_targets: tuple[PositioningTarget, ...] = ()
    hold: float = 1.0
    """s the goal is held after the controller reports success (steady-state window source)."""
    steady_window: float = 1.0
    """s at the end of the hold over which the steady-state error is averaged."""
    snapshot_time: float = 20.0
    """s after a trial's start at which the arm is drawn (Figs. 25b, 26b)."""
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def items(self) -> tuple[ShapeTrial | SineCondition | PositioningTarget, ...]:
        """The trials in the order they run, whatever the kind."""
        return {'shape': self.shape_trials, 'sine': self.sine_conditions,
                'positioning': self.positioning_targets}[self.kind]

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form, recorded in the bag's ``experiment/events`` stream."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ExperimentSpec:
        """Inverse of :meth:`to_dict`."""
        d = dict(d)
        d['shape_trials'] = tuple(ShapeTrial(tuple(t['goal']), tuple(t['active']), t.get('label', ''))
                                  for t in d.get('shape_trials', ()))
        d['sine_conditions'] = tuple(SineCondition(**c) for c in d.get('sine_conditions', ()))
        d['positioning_targets'] = tuple(
            PositioningTarget(tuple(t['target']), tuple(t['ball_center']), tuple(t['offset']), t.get('gamma', 0.0))
            for t in d.get('positioning_targets', ()))
        return cls(**d)


def _ref(name: str) -> dict[str, Any]:
    return paper_reference()[name]


def sine_labels() -> list[str]:
    """The labels of the sine-tracking conditions, in the order they run (``exp1_w0.16``, ...)."""
    return [c.label for c in make_spec('sine_tracking', 1).sine_conditions]


def make_spec(name: str, trials: int | None = None, duration: float | None = None,
              conditions: Sequence[str] | None = None, *, seed: int = 0,
              ball: tuple[float, float] = (0.02, 0.01), press: float = 0.003,
              contact_tolerance: float = 0.002, position_tolerance: float = 0.005) -> ExperimentSpec:
    """The spec of a named experiment.

    - ``s_shape`` (Fig. 25): κ_f = [5, −10, 20] on segments 2–4, base passive; ``single``
      allocation (one agonist pair in the sagittal plane).
    - ``c_shape`` (Fig. 26): κ_f = [−5, 5, 20]; of 12 trials the paper ran 2 with [−5, 10, 20] —
      here trials 11 and 12 of a 12-trial run use that goal; ``paired`` allocation, 45° each side.
    - ``sine_tracking`` (Fig. 24): Experiments 1–3 at ω = 0.16 and 0.63 rad/s on the tip
      segment, each condition run ``trials`` times. ASSUMPTION (the paper gives no number):
      amplitude 7.5 m⁻¹; Experiment 3's offset ramps over one period of the slow wave. Each
      condition lasts one period of its wave but at least 20 s, Experiment 3 one slow period more.

    :param trials: number of trials (per condition for ``sine_tracking``); ``None`` = the paper's.
    :param duration: ``sine_tracking`` only: every condition lasts ``duration`` s instead (e.g. a
        short run in CI; the reference is the same function of time, so Experiment 3's offset
        ramp is then cut short). Recorded in ``meta['condition_duration_s']``.
    - ``positioning`` (Fig. 27, Sec. 6.3.2): ``trials`` (default 10, as the paper's) balls,
      each ahead of a random statically reachable end-effector point
      (:func:`~softarm_control.experiments.positioning.random_targets`, seeded by ``seed``)
      along the tip's tangent there, its surface ``press`` short of the point, so that the
      goal lies just inside the ball. Success (the paper's "made contact with the ball"): the
      end effector ends touching the ball (its surface within ``contact_tolerance``) within
      ``position_tolerance`` of the goal, or the positioner reached the goal. ``meta`` records
      the seed, the ball and the tolerances (the report judges from them).

    :param conditions: ``sine_tracking`` only: run just these conditions (labels as
        :func:`sine_labels`), in the standard order. Recorded in ``meta['conditions']``.
    :param seed: ``positioning`` only: seeds the targets.
    :param ball: ``positioning`` only: (ball radius, end-effector radius), m (the scene's).
    :param press: ``positioning`` only: how far the ball's surface lies short of the goal, m.
    :param contact_tolerance: ``positioning`` only: touching within this of the surface, m.
    :param position_tolerance: ``positioning`` only: a touching end effector within this of
        the goal succeeds, m.
    :raises ExperimentError: unknown name, ``trials < 1``, a duration that is not a finite
        number > 0, an unknown condition, either sine option for another experiment.
    """
    if name not in EXPERIMENTS:
        raise ExperimentError(f'unknown experiment {name!r}; choose one of {", ".join(EXPERIMENTS)}')
    if trials is not None and trials < 1:
        raise ExperimentError(f'--trials must be >= 1, got {trials}')
    if name != 'sine_tracking':
        for opt, val in (('--duration', duration), ('--conditions', conditions)):
            if val is not None:
                raise ExperimentError(f'{opt} applies to sine_tracking only, not to {name}')
    if name == 's_shape':
        ref = _ref('s_shape')
        n = trials or int(ref['trials'])
        goal = (0.0,) + tuple(float(k) for k in ref['goal_kappa'])
        return ExperimentSpec(name, 'shape', {'allocation': 'single', 'plane_angle': 0.0,
                                              'prefill_volume': 0.0}, n,
                              shape_trials=tuple(ShapeTrial(goal, tuple(PASSIVE_BASE), 'S') for _ in range(n)),
                              snapshot_time=float(ref['snapshot_time_s']))
    if name == 'c_shape':
        ref = _ref('c_shape')
        n = trials or int(ref['trials'])
        main = (0.0, -5.0, 5.0, 20.0)
        alt = (0.0, -5.0, 10.0, 20.0)
        goals = [main if (n < 12 or i < 10) else alt for i in range(n)]
        return ExperimentSpec(name, 'shape', {'allocation': 'paired', 'plane_angle': math.pi / 4,
                                              'prefill_volume': 0.0}, n,
                              shape_trials=tuple(ShapeTrial(g, tuple(PASSIVE_BASE), 'C') for g in goals),
                              snapshot_time=float(ref['snapshot_time_s']))
    if name == 'sine_tracking':
        if duration is not None:
            try:
                duration = float(duration)
            except (TypeError, ValueError):
                raise ExperimentError(f'--duration must be a number of seconds > 0, got {duration!r}') from None
            if not (math.isfinite(duration) and duration > 0.0):
                raise ExperimentError(f'--duration must be a finite number of seconds > 0, got {duration:g}')
        ref = _ref('sine_tracking')
        n = trials or 1
        conds = []
        for exp in (1, 2, 3):
            for w in ref['angular_frequencies_rad_s']:
                period = 2 * math.pi / float(w)
                slow_period = 2 * math.pi / min(ref['angular_frequencies_rad_s'])
                conds.append(SineCondition(
                    experiment=exp, omega=float(w), amplitude=7.5,
                    offset_final=float(ref['offset_final']) if exp == 3 else 0.0,
                    offset_ramp=slow_period if exp == 3 else 0.0,
                    prefill_volume=float(ref['prefill_volume_m3']) if exp == 2 else 0.0,
                    segment=N_SEGMENTS - 1,
                    duration=duration if duration is not None
                    else max(period, 20.0) + (slow_period if exp == 3 else 0.0)))
        labels = [c.label for c in conds]
        if conditions is not None:
            wanted = list(dict.fromkeys(conditions))
            unknown = [c for c in wanted if c not in labels]
            if unknown or not wanted:
                raise ExperimentError(f'--conditions: unknown condition(s) {", ".join(unknown) or "(none given)"}; '
                                      f'choose from {", ".join(labels)}')
            conds = [c for c in conds if c.label in wanted]
        conds = [c for c in conds for _ in range(n)]
        return ExperimentSpec(name, 'sine', {'allocation': 'single', 'plane_angle': 0.0}, n,
                              sine_conditions=tuple(conds),
                              meta={'condition_duration_s': duration,
                                    'conditions': list(dict.fromkeys(c.label for c in conds))})
    n = trials or int(POSITIONING_PAPER['trials'])
    radius, effector_radius = (float(b) for b in ball)
    targets = []
    for point, tangent, gamma in random_targets(n, seed):
        centre, offset = ball_for_target(point, tangent, radius, effector_radius, press)
        targets.append(PositioningTarget(tuple(float(v) for v in point), tuple(float(v) for v in centre),
                                         tuple(float(v) for v in offset), float(gamma)))
    return ExperimentSpec(name, 'positioning', {}, n, positioning_targets=tuple(targets),
                          meta={'seed': int(seed), 'ball_radius': radius, 'effector_radius': effector_radius,
                                'press': float(press), 'contact_tolerance': float(contact_tolerance),
                                'position_tolerance': float(position_tolerance)})
