"""ROS time ↔ numbers, checked: what a ``builtin_interfaces/Time`` can carry and nothing else.

A stamp is ``sec`` (int32 on the wire: a larger value wraps to a negative one, 2038) and
``nanosec`` (``[0, 10⁹)``); ROS time is never negative. Every conversion here refuses what no
stamp can carry with :class:`StampOutOfRange` (a ``ValueError``), so a node counts and drops such
input instead of publishing a wrapped stamp or computing with an invalid one. Units: integer
nanoseconds, or seconds as a float where stated.
"""
from __future__ import annotations

from builtin_interfaces.msg import Time

__all__ = ['STAMP_MAX_NS', 'StampOutOfRange', 'stamp_from_ns', 'time_from_ns', 'ns_from_time', 'ns_from_parts',
           'time_from_seconds', 'seconds_from_time']

#: the last nanosecond a ``builtin_interfaces/Time`` holds
STAMP_MAX_NS = (2**31) * 1_000_000_000 - 1


class StampOutOfRange(ValueError):
    """A time that no ``builtin_interfaces/Time`` stamp can carry (negative, beyond 2038, or a
    ``nanosec`` of a second or more)."""


def stamp_from_ns(ns: int) -> tuple[int, int]:
    """``(sec, nanosec)`` of ``ns`` nanoseconds of ROS time.

    :raises StampOutOfRange: ``ns`` outside ``[0, STAMP_MAX_NS]``.
    """
    ns = int(ns)
    if not 0 <= ns <= STAMP_MAX_NS:
        raise StampOutOfRange(f'{ns} ns is outside the range of a builtin_interfaces/Time '
                              f'(0 .. {STAMP_MAX_NS} ns)')
    return divmod(ns, 1_000_000_000)


def time_from_ns(ns: int) -> Time:
    """``builtin_interfaces/Time`` from integer nanoseconds (ROS time).

    :raises StampOutOfRange: see :func:`stamp_from_ns`.
    """
    sec, nanosec = stamp_from_ns(ns)
    return Time(sec=sec, nanosec=nanosec)


def time_from_seconds(t: float) -> Time:
    """``builtin_interfaces/Time`` from ROS time ``t`` in seconds, rounded to the nanosecond.

    :raises StampOutOfRange: see :func:`stamp_from_ns` (also for a NaN or infinite ``t``).
    """
    try:
        ns = round(t * 1e9)
    except (OverflowError, ValueError):          # inf, NaN
        raise StampOutOfRange(f'{t} s is not a ROS time') from None
    return time_from_ns(ns)


def ns_from_parts(sec: int, nanosec: int) -> int:
    """Integer nanoseconds of a stamp's ``sec`` and ``nanosec`` (ROS time).

    :raises StampOutOfRange: a negative ``sec`` or a ``nanosec`` outside ``[0, 10⁹)`` (no valid stamp).
    """
    if sec < 0 or not 0 <= nanosec < 1_000_000_000:
        raise StampOutOfRange(f'stamp sec={sec} nanosec={nanosec} is not a valid ROS time')
    return sec * 1_000_000_000 + nanosec


def ns_from_time(t: Time) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time`` (ROS time).

    :raises StampOutOfRange: see :func:`ns_from_parts`.
    """
    return ns_from_parts(int(t.sec), int(t.nanosec))


def seconds_from_time(t: Time) -> float:
    """A ``builtin_interfaces/Time`` in seconds (a float: to within 0.5 µs until 2038).

    Unchecked, as the generated message class guarantees ``sec`` and ``nanosec`` fit their wire
    types; use :func:`ns_from_time` where an invalid stamp must be refused.
    """
    return t.sec + 1e-9 * t.nanosec
