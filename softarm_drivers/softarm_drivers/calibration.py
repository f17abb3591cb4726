"""Cylinder position (m) ↔ Jrk target / feedback units, with the stroke and rupture-guard clamp.

ROS-free: the node reads the YAML once and hands the :class:`Calibration` to the bus worker.
Every field is checked before anything is sent (a :class:`CalibrationError` names the field):
numbers, finite, Jrk units within 0..4095, a non-zero span, ``stroke`` and ``bore`` within
(0, 1] m; a file that is not a mapping of the known keys is refused.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from softarm.actuation import guard_displacement
from softarm.arm import ArmSpec
from softarm.protocols.jrk import TARGET_MAX


#: m, the stroke when neither the file nor the caller gives one: the arm's (``ArmSpec``).
DEFAULT_STROKE = ArmSpec.default().cylinder_stroke
#: m, the drive cylinder bore when the file gives none: the arm's.
DEFAULT_BORE = ArmSpec.default().cylinder_bore
#: m, the largest stroke or bore taken as plausible (a value in mm would be 76.2).
LENGTH_MAX = 1.0
#: The keys a calibration file may have (``config/jrk_calibration.yaml``).
KNOWN_KEYS = ('stroke', 'bore', 'target_at_zero', 'target_at_stroke', 'feedback_at_zero',
              'feedback_at_stroke', 'max_volume', 'gas_volume0')


class CalibrationError(ValueError):
    """A calibration that cannot be used (wrong lengths, zero span, out-of-range units)."""


def _numbers(name: str, values) -> np.ndarray:
    """``values`` as a float array; :raises CalibrationError: naming ``name`` for what is not numbers."""
    try:
        a = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise CalibrationError(f'{name} must be numbers, got {values!r}') from None
    if not np.all(np.isfinite(a)):
        raise CalibrationError(f'{name} must be finite, got {np.asarray(values).tolist()}')
    return a


def _length(name: str, value) -> float:
    """A stroke or bore, m: a finite number in (0, LENGTH_MAX]."""
    if isinstance(value, bool):
        raise CalibrationError(f'{name} must be a length in m, got {value!r}')
    v = _numbers(name, value)
    if v.shape != () or not 0.0 < float(v) <= LENGTH_MAX:
        raise CalibrationError(f'{name} must be a length in (0, {LENGTH_MAX:g}] m, got {value!r}')
    return float(v)


@dataclass(frozen=True)
class Calibration:
    """Linear per-cylinder maps and limits.

    :ivar stroke: cylinder stroke, m.
    :ivar target_at_zero: (N,) Jrk target units at displacement 0.
    :ivar target_at_stroke: (N,) Jrk target units at displacement ``stroke``.
    :ivar feedback_at_zero: (N,) feedback units at displacement 0.
    :ivar feedback_at_stroke: (N,) feedback units at ``stroke``.
    :ivar x_max: (N,) largest displacement allowed, m: the rupture guard of each cylinder's
        channel fill limit ``max_volume`` (:func:`softarm.actuation.guard_displacement`), ≤ ``stroke``.
    """

    stroke: float
    target_at_zero: np.ndarray
    target_at_stroke: np.ndarray
    feedback_at_zero: np.ndarray
    feedback_at_stroke: np.ndarray
    x_max: np.ndarray

    @property
    def n(self) -> int:
        return len(self.target_at_zero)

    @classmethod
    def build(cls, stroke: float, target_at_zero, target_at_stroke, feedback_at_zero=None,
              feedback_at_stroke=None, max_volume=None, bore: float = DEFAULT_BORE,
              n: int | None = None, gas_volume0: float | None = None) -> 'Calibration':
        """Check and assemble a calibration.

        :param stroke: m, in (0, 1].
        :param target_at_zero: (N,) Jrk target units (0..4095) at displacement 0.
        :param target_at_stroke: (N,) units at displacement ``stroke``.
        :param feedback_at_zero: (N,) feedback units at 0, or ``None`` / empty = the targets'.
        :param feedback_at_stroke: (N,) feedback units at ``stroke``, or ``None`` / empty.
        :param max_volume: (N,) largest fill of each cylinder's channel, m³ (``None``: the stroke
            is the only limit); converted into ``x_max`` with the gas model and margin of
            :func:`softarm.actuation.guard_displacement`, the limit the controller allocates within.
        :param bore: m, in (0, 1].
        :param gas_volume0: closed gas volume per channel with the piston fully retracted, m³;
            ``None`` = ``ArmSpec.default().gas_volume0``.
        :raises CalibrationError: naming the field, for input that is not numbers, not finite,
            of the wrong length, out of range or of zero span.
        """
        stroke = _length('stroke', stroke)
        bore = _length('bore', bore)
        tz = _numbers('target_at_zero', target_at_zero)
        ts = _numbers('target_at_stroke', target_at_stroke)
        n = n or tz.size
        empty = lambda v: v is None or (hasattr(v, '__len__') and len(v) == 0)  # noqa: E731
        fz = tz if empty(feedback_at_zero) else _numbers('feedback_at_zero', feedback_at_zero)
        fs = ts if empty(feedback_at_stroke) else _numbers('feedback_at_stroke', feedback_at_stroke)
        for name, a in (('target_at_zero', tz), ('target_at_stroke', ts),
                        ('feedback_at_zero', fz), ('feedback_at_stroke', fs)):
            if a.shape != (n,):
                raise CalibrationError(f'{name} needs {n} values, got {a.size}')
            if np.any(a < 0) or np.any(a > TARGET_MAX):
                raise CalibrationError(f'{name} outside 0..{TARGET_MAX}: {a.tolist()}')
        for name, a, b in (('target', tz, ts), ('feedback', fz, fs)):
            if np.any(a == b):
                raise CalibrationError(f'zero span: {name}_at_zero equals {name}_at_stroke for cylinders '
                                       f'{np.flatnonzero(a == b).tolist()}')
        x_max = np.full(n, float(stroke))
        if max_volume is not None and len(max_volume):
            mv = np.asarray(max_volume, dtype=float)
            if mv.shape != (n,) or not np.all(np.isfinite(mv) & (mv > 0)):
                raise CalibrationError(f'max_volume needs {n} finite positive values (m^3)')
            try:
                x_max = guard_displacement(mv, default_gas_volume() if gas_volume0 is None else gas_volume0,
                                           math.pi * (0.5 * bore) ** 2, float(stroke))
            except ValueError as exc:
                raise CalibrationError(f'rupture guard: {exc}') from exc
        return cls(float(stroke), tz, ts, fz, fs, x_max)

    @classmethod
    def from_yaml(cls, path: str | Path, n: int = 16, default_max_volume=None,
                  **override) -> 'Calibration':
        """Load ``path`` (see ``config/jrk_calibration.yaml``); ``override`` replaces keys (a
        ``None`` or empty value does not: ``stroke=None`` keeps the file's stroke).

        :param default_max_volume: (N,) m³ (fill) used when neither the file nor ``override``
            has ``max_volume``. An optional ``gas_volume0`` key (m³) replaces the arm's.
        """
        try:
            data = yaml.safe_load(Path(path).read_text()) or {}
        except yaml.YAMLError as e:
            raise CalibrationError(f'{path}: not YAML: {e}') from None
        if not isinstance(data, dict):
            raise CalibrationError(f'{path}: must be a mapping of {", ".join(KNOWN_KEYS)}, got {type(data).__name__}')
        unknown = sorted(set(map(str, data)) - set(KNOWN_KEYS))
        if unknown:
            raise CalibrationError(f'{path}: unknown key(s) {unknown} (known: {", ".join(KNOWN_KEYS)})')
        data.update({k: v for k, v in override.items() if v is not None and not (
            hasattr(v, '__len__') and not isinstance(v, str) and len(v) == 0)})
        mv = data.get('max_volume', default_max_volume)
        for key in ('target_at_zero', 'target_at_stroke'):
            if key not in data:
                raise CalibrationError(f'{path}: no {key}')
        return cls.build(data.get('stroke', DEFAULT_STROKE), data['target_at_zero'],
                         data['target_at_stroke'], data.get('feedback_at_zero'),
                         data.get('feedback_at_stroke'), mv, data.get('bore', DEFAULT_BORE), n,
                         data.get('gas_volume0'))

    def clamp(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Clamp displacements to ``[0, x_max]``.

        :param x: (N,) m, finite.
        :return: (clamped (N,) m, mask of the entries that were changed).
        """
        c = np.clip(x, 0.0, self.x_max)
        return c, c != x

    def to_target(self, x: np.ndarray) -> np.ndarray:
        """(N,) displacement, m (already clamped) → (N,) Jrk target units (int)."""
        u = self.target_at_zero + (self.target_at_stroke - self.target_at_zero) * np.asarray(x) / self.stroke
        return np.clip(np.rint(u), 0, TARGET_MAX).astype(int)

    def target_to_position(self, units) -> np.ndarray:
        """Jrk target units → displacement, m."""
        u = np.asarray(units, dtype=float)
        return (u - self.target_at_zero) * self.stroke / (self.target_at_stroke - self.target_at_zero)

    def feedback_to_position(self, units) -> np.ndarray:
        """Jrk feedback units → displacement, m."""
        u = np.asarray(units, dtype=float)
        return (u - self.feedback_at_zero) * self.stroke / (self.feedback_at_stroke - self.feedback_at_zero)

    def units_per_metre(self) -> np.ndarray:
        """(N,) target units per metre of displacement (for a rate limit in units/s)."""
        return np.abs(self.target_at_stroke - self.target_at_zero) / self.stroke


def default_gas_volume() -> float:
    """``ArmSpec.default().gas_volume0``, m³ (0, the incompressible guard, if it cannot be read)."""
    try:
        from softarm.arm import ArmSpec
        return float(ArmSpec.default().gas_volume0)
    except (ImportError, AttributeError, ValueError, TypeError, OSError):
        return 0.0


def default_max_volume(n: int = 16):
    """Per-cylinder fill limit (m³) from ``ArmSpec.default().channel_max_volume``, or ``None``.

    ArmSpec gives one value per segment (N,); cylinder ``c`` feeds a channel of segment
    ``c // (n / N)`` (four channels per segment, cylinders numbered segment by segment), so each
    value is repeated for its segment's cylinders. A length that neither equals ``n`` nor divides
    it gives ``None`` (no guard from ArmSpec).
    """
    try:
        from softarm.arm import ArmSpec
        mv = getattr(ArmSpec.default(), 'channel_max_volume', None)
    except (ImportError, AttributeError, ValueError, TypeError, OSError):
        return None
    if mv is None:
        return None
    mv = np.asarray(mv, dtype=float).ravel()
    if mv.size == n:
        return mv
    if mv.size and n % mv.size == 0:
        return np.repeat(mv, n // mv.size)
    return None
