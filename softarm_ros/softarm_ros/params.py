"""Typed node parameters from one frozen dataclass: :func:`param`, :func:`declare`, :func:`read`.

A node's parameters are the fields of a frozen dataclass, each made with :func:`param` (its
default, description, range, choices, read-only flag, an optional per-value validator and a
conversion of the ROS value into the field's value); cross-field rules go in the class's
``__post_init__`` and raise ``ValueError`` naming the parameters::

    @dataclass(frozen=True)
    class StageParams:
        port: str = param('/dev/ttyACM1', 'pyserial port or URL')
        max_speed: float = param(1.0, 'rad/s', range=(1e-4, 100.0))
        homing: str = param('none', 'homing procedure', choices=('none', 'zero_here'))

    params = declare(node, StageParams)          # declared, read once, checked

Every field becomes a ROS parameter of the same name (or ``name=``), typed by its default (a
parameter declared ``0.5`` refuses ``1`` from YAML), its ``range`` a descriptor range, so that
rclpy refuses an override outside it (``InvalidParameterValueException``, naming it) when the node
is made. :func:`read` takes the values once, converts lists to tuples, checks each value against
its range again (rclpy's own rule) and its choices and validator, then builds the frozen instance,
which runs the cross-field rules: any refusal is a ``ValueError`` that names the parameter. A
lifecycle node declares in ``__init__`` (``declare(node, cls, read=False)``) and reads at
configure; :func:`softarm_ros.node.run` turns a refusal at construction into exit status 2.

A parameter that may change at run time (``read_only=False``) keeps its initial value in the
instance; the node validates later changes in its own set-parameters callback.
"""
from __future__ import annotations

import dataclasses
import math
from array import array
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeVar

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

__all__ = ['param', 'declare', 'read', 'descriptor', 'check_range', 'ranges', 'parameters', 'Param', 'REQUIRED']

T = TypeVar('T')
#: ``param``'s default when the value comes from :func:`declare`'s ``defaults`` (e.g. a YAML file).
REQUIRED = dataclasses.MISSING
#: relative tolerance at a range's edges, as rclpy's (``Node.PARAM_REL_TOL``)
_REL_TOL = 1e-6


@dataclasses.dataclass(frozen=True)
class Param:
    """What :func:`param` records about one parameter (in the field's ``metadata['ros']``)."""

    default: Any
    description: str
    range: tuple[float, float] | None = None
    choices: tuple[Any, ...] | None = None
    read_only: bool = True
    dynamic_typing: bool = False
    name: str | None = None
    convert: Callable[[Any], Any] | None = None
    validate: Callable[[Any], str | None] | None = None


def param(default: Any = REQUIRED, description: str = '', *, range: tuple[float, float] | None = None,
          choices: Sequence[Any] | None = None, read_only: bool = True, dynamic_typing: bool = False,
          name: str | None = None, convert: Callable[[Any], Any] | None = None,
          validate: Callable[[Any], str | None] | None = None) -> Any:
    """A dataclass field that is a ROS parameter.

    :param default: the parameter's default; its type is the parameter's type (a list or tuple
        is an array parameter; the field holds a tuple). :data:`REQUIRED`: given by
        :func:`declare`'s ``defaults``.
    :param description: the descriptor's description (units in it).
    :param range: ``(lo, hi)``, inclusive: a descriptor range (integer for an int default).
    :param choices: the values allowed (checked by :func:`read`).
    :param read_only: ``False`` for a parameter the node lets change at run time.
    :param dynamic_typing: the parameter takes any type (e.g. ``'4.1'`` or ``4.1``).
    :param name: the ROS parameter's name when it is not the field's.
    :param convert: the ROS value (lists already tuples) → the field's value.
    :param validate: the converted value → ``None`` if fine, else why not (``'must be ...'``: the
        refusal reads ``NAME must be ..., got VALUE``).
    """
    p = Param(default, description, None if range is None else (range[0], range[1]),
              None if choices is None else tuple(choices), read_only, dynamic_typing, name, convert, validate)
    meta = {'ros': p}
    if default is REQUIRED:
        return dataclasses.field(metadata=meta)
    value = tuple(default) if isinstance(default, (list, tuple)) else default
    if convert is not None:
        value = convert(value)
    return dataclasses.field(default=value, metadata=meta)


def parameters(cls: type) -> list[tuple[dataclasses.Field, Param]]:
    """The fields of ``cls`` that are parameters, with their :class:`Param`, in field order."""
    return [(f, f.metadata['ros']) for f in dataclasses.fields(cls) if 'ros' in f.metadata]


def _ros_name(f: dataclasses.Field, p: Param) -> str:
    return p.name or f.name


def _ros_default(value: Any) -> Any:
    return list(value) if isinstance(value, (list, tuple)) else value


def descriptor(p: Param, default: Any) -> ParameterDescriptor:
    """The ``ParameterDescriptor`` of ``p`` (its range typed by ``default``)."""
    d = ParameterDescriptor(description=p.description, read_only=p.read_only, dynamic_typing=p.dynamic_typing)
    if p.range is not None:
        lo, hi = p.range
        if isinstance(default, int) and not isinstance(default, bool):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    return d


def declare(node, cls: type[T], *, defaults: Mapping[str, Any] | None = None, read: bool = True) -> T | None:
    """Declare every parameter of ``cls`` on ``node`` with its descriptor; then (``read``) read them.

    :param defaults: ROS parameter name → default, over the fields' own (e.g. a YAML file's).
    :return: the instance :func:`read` makes, or ``None`` with ``read=False``.
    :raises rclpy.exceptions.ParameterException: an override outside a range or of another type.
    :raises ValueError: a missing default, or a value :func:`read` refuses.
    """
    for f, p in parameters(cls):
        name = _ros_name(f, p)
        if defaults is not None and name in defaults:
            default = defaults[name]
        elif p.default is not REQUIRED:
            default = p.default
        else:
            raise ValueError(f'parameter {name} has no default')
        node.declare_parameter(name, _ros_default(default), descriptor(p, default))
    return _read(node, cls) if read else None


def _python(value: Any) -> Any:
    if isinstance(value, (list, tuple, array)):
        return tuple(value)
    return value


def _in_range(value: Any, lo: float, hi: float) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    if isinstance(value, float) and any(math.isclose(value, edge, rel_tol=_REL_TOL) for edge in (lo, hi)):
        return True
    return lo <= value <= hi      # (NaN is not)


def check_range(name: str, value: Any, bounds: tuple[float, float]) -> None:
    """:raises ValueError: ``value`` of parameter ``name`` is not a number in ``bounds`` (inclusive)."""
    lo, hi = bounds
    if not _in_range(value, lo, hi):
        raise ValueError(f'{name} must be in [{lo}, {hi}], got {value!r}')


def ranges(cls: type) -> dict[str, tuple[float, float]]:
    """ROS parameter name → ``(lo, hi)`` of every ranged parameter of ``cls``."""
    return {_ros_name(f, p): p.range for f, p in parameters(cls) if p.range is not None}


def _alternatives(choices: tuple[Any, ...]) -> str:
    words = [repr(c) for c in choices]
    return words[0] if len(words) == 1 else ', '.join(words[:-1]) + ' or ' + words[-1]


def _read(node, cls: type[T]) -> T:
    values = {}
    for f, p in parameters(cls):
        name = _ros_name(f, p)
        raw = _python(node.get_parameter(name).value)
        if p.range is not None:
            check_range(name, raw, p.range)
        value = p.convert(raw) if p.convert is not None else raw
        if p.choices is not None and value not in p.choices:
            raise ValueError(f'{name} must be {_alternatives(p.choices)}, got {value!r}')
        if p.validate is not None:
            why = p.validate(value)
            if why:
                raise ValueError(f'{name} {why}, got {value!r}')
        values[f.name] = value
    return cls(**values)


def read(node, cls: type[T]) -> T:
    """Read the parameters of ``cls`` from ``node`` (declared with :func:`declare`) once.

    :return: the frozen instance (its ``__post_init__`` has checked the cross-field rules).
    :raises ValueError: naming the parameter: outside its range, not one of its choices, refused
        by its validator or by a cross-field rule.
    """
    return _read(node, cls)
