"""Calibration validation: every field of a calibration file is checked, and the error names it.

Guards against a NaN in ``target_at_*`` / ``feedback_at_*`` passing the ``a < 0 | a > 4095``
check and turning into an unencodable target in the serial thread, and a NaN, infinite or zero
``bore`` making the rupture-guard limit NaN or infinite: both are refused at configure.
"""
from __future__ import annotations

import math

import pytest
import yaml
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter

from softarm_drivers import jrk_driver
from softarm_drivers.calibration import Calibration, CalibrationError
from softarm_sim.jrk_emulator import JrkEmulator

GOOD = {'stroke': 0.0762, 'bore': 0.0635, 'target_at_zero': [200] * 16, 'target_at_stroke': [3320] * 16}


def _with(key, value, index=None):
    data = {k: (list(v) if isinstance(v, list) else v) for k, v in GOOD.items()}
    if index is None:
        data[key] = value
    else:
        data.setdefault(key, [200 if 'zero' in key else 3320] * 16)[index] = value
    return data


BAD = [
    (_with('target_at_zero', math.nan, 3), 'target_at_zero must be finite'),
    (_with('target_at_stroke', math.inf, 0), 'target_at_stroke must be finite'),
    (_with('feedback_at_zero', math.nan, 15), 'feedback_at_zero must be finite'),
    (_with('feedback_at_stroke', -math.inf, 2), 'feedback_at_stroke must be finite'),
    (_with('target_at_stroke', 4096, 1), 'target_at_stroke outside 0..4095'),
    (_with('feedback_at_zero', 3320, 5), 'zero span: feedback_at_zero equals feedback_at_stroke for cylinders [5]'),
    (_with('bore', math.nan), 'bore must be finite'),
    (_with('bore', 0.0), 'bore must be a length in (0, 1] m'),
    (_with('bore', 63.5), 'bore must be a length in (0, 1] m'),          # mm, not m
    (_with('bore', math.inf), 'bore must be finite'),
    (_with('stroke', math.nan), 'stroke must be finite'),
    (_with('stroke', -0.0762), 'stroke must be a length in (0, 1] m'),
    (_with('stroke', 'long'), 'stroke must be numbers'),
    (_with('target_at_zero', ['a'] * 16), 'target_at_zero must be numbers'),
    (_with('target_at_zero', [200] * 15), 'target_at_zero needs 16 values, got 15'),
]


@pytest.mark.parametrize('data, message', BAD)
def test_every_bad_field_is_refused_naming_it(tmp_path, data, message):
    p = tmp_path / 'cal.yaml'
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(CalibrationError) as e:
        Calibration.from_yaml(p, 16)
    assert message in str(e.value)


@pytest.mark.parametrize('text, message', [
    ('- 200\n- 3320\n', 'must be a mapping'),
    ('target_at_zero: [200\n', 'not YAML'),
    ('target_at_zer0: [200]\n', "unknown key(s) ['target_at_zer0']"),
    ('target_at_zero: [' + ', '.join(['200'] * 16) + ']\n', 'no target_at_stroke'),
])
def test_a_file_that_is_not_a_calibration_is_refused(tmp_path, text, message):
    p = tmp_path / 'cal.yaml'
    p.write_text(text)
    with pytest.raises(CalibrationError, match='cal.yaml') as e:
        Calibration.from_yaml(p, 16)
    assert message in str(e.value)


def test_the_shipped_calibration_is_good():
    cal = Calibration.from_yaml(jrk_driver.default_calibration_file(), 16)
    assert cal.n == 16 and cal.stroke == pytest.approx(0.0762)


def test_a_nan_calibration_fails_configure_and_nothing_is_sent(rclpy_context, tmp_path):
    p = tmp_path / 'cal.yaml'
    p.write_text(yaml.safe_dump(_with('target_at_stroke', math.nan, 7)))
    with JrkEmulator(range(16), link=tmp_path / 'jrk0') as emu:
        node = jrk_driver.make_node(context=rclpy_context, parameter_overrides=[
            Parameter('port', value=emu.url), Parameter('calibration_file', value=str(p))])
        try:
            assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
            assert 'target_at_stroke must be finite' in node.configure_error
            assert node._workers == [] and all(d.commands == 0 for d in emu.bus.devices)
        finally:
            node.destroy_node()
