"""``/diagnostics`` the same way in every node: :func:`status` and :func:`array`.

A node says what it is doing as one or more ``diagnostic_msgs/DiagnosticStatus`` (a name
``'NODE: part'``, a level, a one-line message, key/value counts) and publishes them together as
one ``DiagnosticArray`` stamped with its clock (sim time under ``use_sim_time``).
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

__all__ = ['OK', 'WARN', 'ERROR', 'STALE', 'status', 'array', 'format_value']

OK, WARN, ERROR, STALE = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR,
                          DiagnosticStatus.STALE)


def format_value(v: object) -> str:
    """A value as a ``KeyValue`` string: floats with 6 significant digits, the rest ``str()``."""
    return f'{v:.6g}' if isinstance(v, float) else str(v)


def status(name: str, level: int | bytes, message: str, values: Mapping[str, object] | None = None,
           hardware_id: str = '') -> DiagnosticStatus:
    """A ``DiagnosticStatus``; ``values`` become key/value strings (:func:`format_value`).

    :param level: ``OK``, ``WARN``, ``ERROR`` or ``STALE`` (the message's bytes or 0..3).
    """
    return DiagnosticStatus(level=level if isinstance(level, bytes) else bytes([level]), name=name,
                            message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=format_value(v)) for k, v in (values or {}).items()])


def array(node, statuses: Iterable[DiagnosticStatus], stamp=None) -> DiagnosticArray:
    """The ``DiagnosticArray`` of ``statuses``, stamped ``stamp`` (default: ``node``'s clock now)."""
    arr = DiagnosticArray(status=list(statuses))
    arr.header.stamp = node.get_clock().now().to_msg() if stamp is None else stamp
    return arr
