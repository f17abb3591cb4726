"""softarm_ros.stamps: every conversion refuses what a builtin_interfaces/Time cannot carry."""
from __future__ import annotations

import math

import pytest
from builtin_interfaces.msg import Time
from hypothesis import given, strategies as st
from rclpy.serialization import deserialize_message, serialize_message

from softarm_ros.stamps import (STAMP_MAX_NS, StampOutOfRange, ns_from_parts, ns_from_time, seconds_from_time,
                                stamp_from_ns, time_from_ns, time_from_seconds)


@given(st.integers(0, STAMP_MAX_NS))
def test_ns_survive_the_wire_exactly(ns):
    wire = deserialize_message(serialize_message(time_from_ns(ns)), Time)
    assert ns_from_time(wire) == ns and ns_from_parts(*stamp_from_ns(ns)) == ns


@given(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999))
def test_seconds_round_trip_to_the_nanosecond_while_a_double_holds_them(sec, nanosec):
    t = seconds_from_time(Time(sec=sec, nanosec=nanosec))
    back = ns_from_time(time_from_seconds(t))
    assert abs(back - (sec * 1_000_000_000 + nanosec)) <= max(1, int(math.ulp(t) * 1e9))


def test_what_no_stamp_can_carry_is_refused():
    for bad in (-1, STAMP_MAX_NS + 1):
        with pytest.raises(StampOutOfRange):
            time_from_ns(bad)
    for bad in (-1e-9, 2.0**31, math.inf, -math.inf, math.nan):
        with pytest.raises(StampOutOfRange):
            time_from_seconds(bad)
    for sec, nanosec in ((-1, 0), (0, 1_000_000_000), (0, -1)):
        with pytest.raises(StampOutOfRange):
            ns_from_parts(sec, nanosec)
    assert isinstance(StampOutOfRange('x'), ValueError)
    assert time_from_seconds(1.5) == Time(sec=1, nanosec=500_000_000)
    assert time_from_seconds(2.0**31 - 1e-6).sec == 2**31 - 1           # in the last second of 2038
