"""softarm_ros.params: one frozen dataclass declares, types, ranges, reads and checks a node's parameters."""
from __future__ import annotations

import math
from dataclasses import FrozenInstanceError, dataclass

import pytest
import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.parameter import Parameter

from softarm_ros.params import REQUIRED, check_range, declare, param, ranges, read


@dataclass(frozen=True)
class _Params:
    port: str = param('/dev/ttyACM0', 'pyserial port or URL')
    rate: float = param(50.0, 'state rate, Hz', range=(1.0, 1000.0))
    reads: int = param(4, 'reads per cycle', range=(1, 16))
    mode: str = param('g2', 'g2 or legacy', choices=('g2', 'legacy'))
    ports: tuple[str, ...] = param([''], 'one port each; [""] = unused', convert=lambda v: tuple(p for p in v if p))
    offset: tuple[float, ...] = param([0.0, 0.0, 0.0], 'offset, m',
                                      validate=lambda v: None if len(v) == 3 else 'must be 3 numbers')
    timeout: float = param(0.5, 'serial timeout, s', name='jrk_serial_timeout')
    gain: float = param(1.0, 'run-time changeable gain', read_only=False)
    version: str = param('', 'a version, string or number', dynamic_typing=True, convert=lambda v: str(v or ''))
    low: float = param(0.0, 'lower limit')
    high: float = param(1.0, 'upper limit')

    def __post_init__(self) -> None:
        if not self.low < self.high:
            raise ValueError(f'low ({self.low}) must be below high ({self.high})')


def _node(ctx, cls=_Params, read_now=True, defaults=None, **overrides):
    node = rclpy.create_node('params_test', context=ctx,
                             parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
    try:
        return node, declare(node, cls, defaults=defaults, read=read_now)
    except BaseException:
        node.destroy_node()
        raise


def test_every_field_is_declared_with_its_descriptor(rclpy_context):
    node, p = _node(rclpy_context)
    try:
        assert p == _Params()                                       # the defaults, read back
        assert p.ports == () and p.offset == (0.0, 0.0, 0.0) and isinstance(p.offset, tuple)
        d = node.describe_parameter('rate')
        assert d.description == 'state rate, Hz' and d.read_only
        assert [(r.from_value, r.to_value) for r in d.floating_point_range] == [(1.0, 1000.0)]
        d = node.describe_parameter('reads')
        assert [(r.from_value, r.to_value, r.step) for r in d.integer_range] == [(1, 16, 1)]
        assert node.has_parameter('jrk_serial_timeout') and not node.has_parameter('timeout')
        assert not node.describe_parameter('gain').read_only
        assert node.describe_parameter('version').dynamic_typing
        assert node.get_parameter('ports').value == ['']           # declared as the ROS list it was
        with pytest.raises(FrozenInstanceError):
            p.rate = 1.0
    finally:
        node.destroy_node()


def test_overrides_are_read_and_converted(rclpy_context):
    node, p = _node(rclpy_context, rate=100.0, reads=16, mode='legacy', ports=['a', '', 'b'],
                    jrk_serial_timeout=0.2, version=4.1)
    try:
        assert (p.rate, p.reads, p.mode, p.ports, p.timeout, p.version) == (100.0, 16, 'legacy', ('a', 'b'), 0.2, '4.1')
    finally:
        node.destroy_node()


@pytest.mark.parametrize('name, value', [('rate', 0.5), ('rate', 2000.0), ('rate', math.nan), ('reads', 0),
                                         ('reads', 17)])
def test_an_override_outside_its_range_is_refused_when_declared_naming_it(rclpy_context, name, value):
    with pytest.raises(InvalidParameterValueException, match=name):
        _node(rclpy_context, **{name: value})


def test_an_override_of_another_type_is_refused(rclpy_context):
    with pytest.raises(InvalidParameterTypeException, match='rate'):
        _node(rclpy_context, rate=100)                               # declared 50.0: a float


@pytest.mark.parametrize('overrides, message', [
    ({'mode': 'G2'}, "mode must be 'g2' or 'legacy', got 'G2'"),
    ({'offset': [1.0, 2.0]}, r'offset must be 3 numbers, got \(1.0, 2.0\)'),
    ({'low': 2.0}, r'low \(2.0\) must be below high \(1.0\)'),
])
def test_choices_validators_and_cross_field_rules_raise_value_error_naming_the_parameter(rclpy_context, overrides,
                                                                                         message):
    with pytest.raises(ValueError, match=message):
        _node(rclpy_context, **overrides)


def test_a_lifecycle_node_declares_now_and_reads_later(rclpy_context):
    node, none = _node(rclpy_context, read_now=False, mode='G2')    # declared: nothing checked yet
    try:
        assert none is None and node.get_parameter('mode').value == 'G2'
        with pytest.raises(ValueError, match="mode must be 'g2' or 'legacy'"):
            read(node, _Params)
    finally:
        node.destroy_node()


@dataclass(frozen=True)
class _FromFile:
    kp: tuple[float, ...] = param(REQUIRED, 'gain per segment', read_only=False)
    rate: float = param(REQUIRED, 'Hz', range=(1.0, 100.0))


def test_required_defaults_come_from_the_defaults_mapping(rclpy_context):
    node, p = _node(rclpy_context, cls=_FromFile, defaults={'kp': [0.1, 0.2], 'rate': 10.0})
    try:
        assert p == _FromFile(kp=(0.1, 0.2), rate=10.0)
    finally:
        node.destroy_node()
    with pytest.raises(ValueError, match='parameter rate has no default'):
        _node(rclpy_context, cls=_FromFile, defaults={'kp': [0.1]})


def test_check_range_is_rclpys_rule():
    assert ranges(_Params) == {'rate': (1.0, 1000.0), 'reads': (1, 16)}
    check_range('rate', 1.0, (1.0, 1000.0))
    check_range('rate', 1000.0 * (1 + 1e-9), (1.0, 1000.0))          # at the edge, as rclpy's tolerance
    for bad in (0.99, 1001.0, math.nan, math.inf, 'x', True):
        with pytest.raises(ValueError, match=r'rate must be in \[1.0, 1000.0\]'):
            check_range('rate', bad, (1.0, 1000.0))
