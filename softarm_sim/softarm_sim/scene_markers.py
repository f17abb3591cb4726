"""The scene's objects as ``visualization_msgs/MarkerArray`` (``scene/markers``, latched).

``sim_hardware`` publishes this once per configure; ``arm_visualizer`` passes it on in
``arm/markers``. Frame ``arm_base``, metres (the scene file's units). Shapes drawn: a
``sphere`` object (the ball of Fig. 27b) as a sphere of its radius; an object with an ``axis``
and a ``length`` (a pipe, when a scene has one) as a cylinder of its radius around that axis,
centred on ``center``. Other object types are skipped (returned in :func:`scene_markers`'
second value, so the caller can say so).
"""
from __future__ import annotations

import math
from typing import Iterable

from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

NAMESPACE = 'scene'
FRAME = 'arm_base'
BALL_COLOUR = ColorRGBA(r=1.0, g=0.55, b=0.0, a=0.8)
PIPE_COLOUR = ColorRGBA(r=0.6, g=0.6, b=0.65, a=0.35)


def _quaternion_z_to(axis) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the rotation taking +z onto ``axis`` (any length > 0)."""
    ax, ay, az = (float(a) for a in axis)
    n = math.sqrt(ax * ax + ay * ay + az * az)
    ax, ay, az = ax / n, ay / n, az / n
    # half-way vector between +z and the axis; +z itself flips about x
    hx, hy, hz = ax, ay, az + 1.0
    h = math.sqrt(hx * hx + hy * hy + hz * hz)
    if h < 1e-12:
        return (1.0, 0.0, 0.0, 0.0)
    hx, hy, hz = hx / h, hy / h, hz / h
    # q = (z × h, z · h)
    return (-hy, hx, 0.0, hz)


def scene_markers(objects: Iterable, stamp=None) -> tuple[MarkerArray, list[str]]:
    """The markers of a scene's ``objects`` (``softarm_sim.models.scene.ObjectConfig``-like).

    :param objects: each with ``type``, ``center`` (m) and ``radius`` (m); a cylinder also has
        ``axis`` (direction) and ``length`` (m).
    :param stamp: ``builtin_interfaces/Time`` for the headers (default zero: "latest").
    :return: the array, and the types that could not be drawn.
    """
    out, skipped = MarkerArray(), []
    for i, obj in enumerate(objects):
        kind = getattr(obj, 'type', '')
        m = Marker(ns=NAMESPACE, id=i, action=Marker.ADD, frame_locked=True)
        m.header.frame_id = FRAME
        if stamp is not None:
            m.header.stamp = stamp
        cx, cy, cz = (float(c) for c in obj.center)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = cx, cy, cz
        m.pose.orientation.w = 1.0
        d = 2.0 * float(obj.radius)
        if kind == 'sphere':
            m.type = Marker.SPHERE
            m.scale.x = m.scale.y = m.scale.z = d
            m.color = BALL_COLOUR
        elif getattr(obj, 'axis', None) is not None and getattr(obj, 'length', None):
            m.type = Marker.CYLINDER
            m.scale.x = m.scale.y = d
            m.scale.z = float(obj.length)
            q = _quaternion_z_to(obj.axis)
            m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = q
            m.color = PIPE_COLOUR
        else:
            skipped.append(str(kind))
            continue
        out.markers.append(m)
    return out, skipped
