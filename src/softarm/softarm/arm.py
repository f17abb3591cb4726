"""N-segment arm description: geometry, masses, limits, channels and drive cylinders.

:class:`ArmSpec` is a frozen, validated value object. It is read from YAML
(:meth:`ArmSpec.from_yaml`) or a dict (:meth:`ArmSpec.from_dict`); :meth:`ArmSpec.default` is
the paper's 4-segment, 50 cm, 600 g tapered arm (Marchese & Rus 2016, Sec. 3.1; the file
``softarm/data/arm_default.yaml`` states, next to each number, where it comes from or which
assumption was made). Nothing here assumes N = 4.

Conventions (ARCHITECTURE.md, "Frames, units, signs"):

* Segment index 0 is the base segment (the paper's segment 1); arrays are ordered base → tip.
* ``lengths`` are the actuated, constant-curvature arc lengths L [m] (Fig. 7, eq. 16).
* ``passive_lengths`` are the *total* passive lengths per segment [m] (inlet, occlusion and
  connector), split **half at each end**: eq. 16's ``L_P = passive_lengths / 2``, so the
  segment's whole length is ``L + passive_lengths`` (Table 1: L + 2 L_P = 9.7 cm).
* ``channel_angles`` [rad] give each of the 4 channels' angle about the segment's z axis from the
  segment frame's +x (the sagittal bending direction). A filled channel bends the segment away
  from itself. Channel index = ``4 * segment + k``.
* ``channel_max_volume`` is the rupture guard as a *fill* (the channel's growth from rest, m³);
  ``gas_volume0`` is the closed gas per channel that turns a fill into the piston's displaced
  volume (:func:`softarm.actuation.guard_displacement` makes the two one displacement limit).
"""
from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, fields
from importlib import resources
from os import PathLike
from typing import Any, Mapping

import numpy as np

__all__ = ['ArmSpec', 'ArmSpecError', 'CHANNELS_PER_SEGMENT', 'ACTUATOR_SPEED', 'ACTUATOR_STROKE']

#: Fluidic channels per segment (Sec. 3.1: four, spaced at 90 degrees).
CHANNELS_PER_SEGMENT = 4
#: Linear actuator (Pololu 2319) pushing each drive cylinder: no-load speed, m/s (paper Sec. 4,
#: ``paper_facts.yaml`` drive_cylinder); the driver's rate limit and the simulated Jrk loop.
ACTUATOR_SPEED = 0.043
#: That actuator's stroke, m: the Jrk's feedback span. The air cylinder it pushes has its own,
#: shorter stroke (:attr:`ArmSpec.cylinder_stroke`).
ACTUATOR_STROKE = 0.100

_PER_SEGMENT = ('lengths', 'passive_lengths', 'masses', 'outer_diameters', 'kappa_min',
                'kappa_max', 'channel_max_volume')


class ArmSpecError(ValueError):
    """An arm description is invalid; ``field`` names the offending entry."""

    def __init__(self, field: str, reason: str):
        self.field = field
        super().__init__(f'ArmSpec field {field!r}: {reason}')


def _vector(name: str, value: Any, n: int | None) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ArmSpecError(name, f'must be a list of numbers, got {value!r}') from exc
    if arr.ndim != 1:
        raise ArmSpecError(name, f'must be a 1-D list, got shape {arr.shape}')
    if n is not None and arr.shape[0] != n:
        raise ArmSpecError(name, f'must have one entry per segment ({n}), got {arr.shape[0]}')
    if not np.all(np.isfinite(arr)):
        raise ArmSpecError(name, f'must be finite, got {arr.tolist()}')
    arr.setflags(write=False)
    return arr


def _positive_scalar(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ArmSpecError(name, f'must be a number, got {value!r}') from exc
    if not (math.isfinite(x) and x > 0.0):
        raise ArmSpecError(name, f'must be a finite number > 0, got {value!r}')
    return x


@dataclass(frozen=True, eq=False)
class ArmSpec:
    """An N-segment soft arm (base segment first). All arrays are read-only ``float64``.

    :ivar name: a label for the arm.
    :ivar n_segments: N ≥ 1.
    :ivar lengths: (N,) actuated arc length L per segment, m (> 0).
    :ivar passive_lengths: (N,) total passive length per segment, m (≥ 0), half at each end.
    :ivar masses: (N,) mass per segment, kg (> 0).
    :ivar outer_diameters: (N,) outer diameter at each segment's base end, m (> 0).
    :ivar kappa_min: (N,) lowest admissible signed curvature, 1/m.
    :ivar kappa_max: (N,) highest admissible signed curvature, 1/m (> ``kappa_min``).
    :ivar channel_angles: (4,) channel angle about the segment z axis from +x, rad, distinct
        modulo 2π.
    :ivar cylinder_bore: drive cylinder bore, m (Sec. 4: 0.0635).
    :ivar cylinder_stroke: drive cylinder stroke, m (Sec. 4: 0.0762).
    :ivar channel_max_volume: (N,) rupture guard, the largest fill of one channel (its growth from
        rest, the quantity of Table 2), m³ (> 0).
    :ivar gas_volume0: closed gas volume per channel with the piston fully retracted and the
        channel at rest (cylinder dead volume + swept stroke + line + channel), sealed at
        atmospheric pressure there, m³ (≥ 0). Optional in :meth:`from_dict`: 0, the gas taken as
        incompressible, gives the smallest (most conservative) rupture guard.
    """

    name: str
    n_segments: int
    lengths: np.ndarray
    passive_lengths: np.ndarray
    masses: np.ndarray
    outer_diameters: np.ndarray
    kappa_min: np.ndarray
    kappa_max: np.ndarray
    channel_angles: np.ndarray
    cylinder_bore: float
    cylinder_stroke: float
    channel_max_volume: np.ndarray
    gas_volume0: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ArmSpecError('name', f'must be a non-empty string, got {self.name!r}')
        n = self.n_segments
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ArmSpecError('n_segments', f'must be an integer >= 1, got {n!r}')
        object.__setattr__(self, 'n_segments', int(n))
        for f in _PER_SEGMENT:
            object.__setattr__(self, f, _vector(f, getattr(self, f), n))
        object.__setattr__(self, 'channel_angles',
                           _vector('channel_angles', self.channel_angles, CHANNELS_PER_SEGMENT))
        for f in ('cylinder_bore', 'cylinder_stroke'):
            object.__setattr__(self, f, _positive_scalar(f, getattr(self, f)))
        try:
            v0 = float(self.gas_volume0)
        except (TypeError, ValueError) as exc:
            raise ArmSpecError('gas_volume0', f'must be a number, got {self.gas_volume0!r}') from exc
        if not (math.isfinite(v0) and v0 >= 0.0):
            raise ArmSpecError('gas_volume0', f'must be a finite number >= 0, got {self.gas_volume0!r}')
        object.__setattr__(self, 'gas_volume0', v0)
        for f in ('lengths', 'masses', 'outer_diameters', 'channel_max_volume'):
            bad = np.flatnonzero(getattr(self, f) <= 0.0)
            if bad.size:
                raise ArmSpecError(f, f'must be > 0, segment {int(bad[0])} is {getattr(self, f)[bad[0]]!r}')
        bad = np.flatnonzero(self.passive_lengths < 0.0)
        if bad.size:
            raise ArmSpecError('passive_lengths',
                               f'must be >= 0, segment {int(bad[0])} is {self.passive_lengths[bad[0]]!r}')
        bad = np.flatnonzero(self.kappa_min >= self.kappa_max)
        if bad.size:
            i = int(bad[0])
            raise ArmSpecError('kappa_max', f'must exceed kappa_min, segment {i}: '
                                            f'{self.kappa_min[i]!r} >= {self.kappa_max[i]!r}')
        wrapped = np.sort(np.mod(self.channel_angles, 2.0 * math.pi))
        gaps = np.diff(np.append(wrapped, wrapped[0] + 2.0 * math.pi))
        if np.any(gaps < 1e-6):
            raise ArmSpecError('channel_angles', f'must be distinct modulo 2*pi, got '
                                                 f'{self.channel_angles.tolist()}')

    # --- derived -------------------------------------------------------------------------
    @property
    def n_channels(self) -> int:
        """Number of fluidic channels, ``4 * n_segments`` (index ``4 * segment + k``)."""
        return CHANNELS_PER_SEGMENT * self.n_segments

    @property
    def total_lengths(self) -> np.ndarray:
        """(N,) whole segment lengths ``lengths + passive_lengths``, m."""
        return self.lengths + self.passive_lengths

    @property
    def total_length(self) -> float:
        """Length of the straight arm, base connector to tip, m."""
        return float(np.sum(self.total_lengths))

    @property
    def cylinder_area(self) -> float:
        """Drive cylinder piston area π (bore/2)², m²."""
        return math.pi * (0.5 * self.cylinder_bore) ** 2

    @property
    def cylinder_volume(self) -> float:
        """Drive cylinder swept volume, area × stroke, m³."""
        return self.cylinder_area * self.cylinder_stroke

    # --- construction --------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> 'ArmSpec':
        """Build and validate an arm from a mapping with the field names of this class.

        :param d: mapping; every field is required except those with a default
            (``gas_volume0``), unknown keys are refused.
        :raises ArmSpecError: (a ``ValueError``) naming the missing, unknown or bad field.
        """
        if not isinstance(d, Mapping):
            raise ArmSpecError('<root>', f'must be a mapping, got {type(d).__name__}')
        names = [f.name for f in fields(cls)]
        optional = {f.name for f in fields(cls) if f.default is not MISSING}
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ArmSpecError(unknown[0], 'unknown field')
        for f in names:
            if f not in d and f not in optional:
                raise ArmSpecError(f, 'missing')
        return cls(**{f: d[f] for f in names if f in d})

    @classmethod
    def from_yaml(cls, path: str | PathLike) -> 'ArmSpec':
        """Load and validate an arm from a YAML file (the layout of ``data/arm_default.yaml``).

        :raises ArmSpecError: naming the bad field; also for YAML that is not a mapping.
        :raises OSError: when the file cannot be read.
        """
        import yaml

        with open(path, encoding='utf-8') as fh:
            d = yaml.safe_load(fh)
        return cls.from_dict(d)

    @classmethod
    def default(cls) -> 'ArmSpec':
        """The paper's arm: 4 tapered segments, 50 cm, 600 g (``data/arm_default.yaml``)."""
        import yaml

        text = resources.files('softarm').joinpath('data/arm_default.yaml').read_text(encoding='utf-8')
        return cls.from_dict(yaml.safe_load(text))

    def to_dict(self) -> dict[str, Any]:
        """Plain Python types (lists, floats), so that ``from_dict(to_dict())`` round-trips."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ArmSpec):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]  # holds arrays; compare with ==
