"""``arm_visualizer``: the arm as ``visualization_msgs/MarkerArray`` on ``arm/markers`` for RViz and Foxglove.

Drawn (namespaces in brackets; geometry in :mod:`softarm_control.marker_geometry`, frame
``arm_base``, metres):

- [measured] the measured backbone from ``arm/state``: each segment's PCC arc in its colour, a
  line as wide as the segment's outer diameter, turned by the state's γ (stage angle plus the
  estimator's plane angle), so the arm turns on screen with the stage (straight passive ends
  added only when the state's lengths are the actuated arcs:
  :func:`~softarm_control.marker_geometry.passive_for`); a state marked not valid leaves the
  last valid one drawn;
- [reference] κ_target along the trajectory from ``arm/reference``, a thin red line;
- [goal] the configuration of the running ``arm/shape`` goal (``arm/shape/goal``, shown while
  ``arm/shape/_action/status`` has a goal accepted or executing), a thin grey line;
- [mocap] the mocap endpoints from ``mocap/endpoints`` as spheres, the occluded ones grey;
- [target] / [reached] the running ``arm/move_to_point`` goal's point (``target + offset``,
  from ``arm/move_to_point/goal``) and the point its last result reached
  (``arm/move_to_point/result``);
- the scene's objects as the simulator publishes them on ``scene/markers`` (latched), passed on.

The goal and result topics are the plain copies that :class:`softarm_ros.actions.ActionServer`
publishes beside every action. Inputs are taken raw and only the newest of each is decoded, at
the publishing rate (``rate``, default 30 Hz: what a viewer needs, not one per mocap frame).
A message that cannot be drawn (array sizes that do not match the arm, non-finite values) is
skipped, counted per topic and reported on ``/diagnostics``; the last good one stays drawn.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from action_msgs.msg import GoalStatus, GoalStatusArray
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.serialization import deserialize_message
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from softarm.arm import ArmSpec
from softarm_msgs.action import MoveToPoint, ShapeTarget
from softarm_msgs.msg import ArmState, SegmentEndpoints
from softarm_ros import diagnostics
from softarm_ros.executors import events_executor
from softarm_ros.node import run
from softarm_ros.params import declare, param

from softarm_control import marker_geometry as mg

FRAME = 'arm_base'
_KINDS = {mg.LINE_STRIP: Marker.LINE_STRIP, mg.SPHERE: Marker.SPHERE, mg.SPHERE_LIST: Marker.SPHERE_LIST}
_RUNNING = (GoalStatus.STATUS_ACCEPTED, GoalStatus.STATUS_EXECUTING, GoalStatus.STATUS_CANCELING)


@dataclass(frozen=True)
class VisualizerParams:
    """The visualizer's parameters, read once at construction."""

    rate: float = param(30.0, 'arm/markers publishing rate, Hz (of the node clock)', range=(0.5, 200.0))
    arm_file: str = param('', "ArmSpec YAML (lengths, passive lengths, outer diameters); '' = ArmSpec.default()")


class MarkerInputError(ValueError):
    """A message that cannot be drawn; the text says why."""


def to_marker(p: mg.Primitive, stamp=None, frame: str = FRAME) -> Marker:
    """One :class:`~softarm_control.marker_geometry.Primitive` as an ``ADD`` marker.

    :param stamp: ``builtin_interfaces/Time`` of the header (None = zero).
    """
    m = Marker(ns=p.ns, id=int(p.id), type=_KINDS[p.kind], action=Marker.ADD)
    m.header.frame_id = frame
    if stamp is not None:
        m.header.stamp = stamp
    m.pose.orientation.w = 1.0
    m.frame_locked = True
    m.lifetime = Duration()
    m.color = ColorRGBA(r=p.color[0], g=p.color[1], b=p.color[2], a=p.color[3])
    if p.kind == mg.SPHERE:
        c = p.points[0]
        m.pose.position = Point(x=float(c[0]), y=float(c[1]), z=float(c[2]))
        m.scale.x = m.scale.y = m.scale.z = p.width
    else:
        m.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in p.points]
        m.scale.x = p.width
        if p.kind == mg.SPHERE_LIST:
            m.scale.y = m.scale.z = p.width
        if p.colors:
            m.colors = [ColorRGBA(r=c[0], g=c[1], b=c[2], a=c[3]) for c in p.colors]
    return m


def _finite(*arrays) -> bool:
    return all(np.all(np.isfinite(np.asarray(a, dtype=float))) for a in arrays)


class ArmVisualizer(Node):
    """Publishes ``arm/markers``; see the module docstring."""

    def __init__(self, **node_kwargs) -> None:
        """:param node_kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``...)."""
        node_kwargs.setdefault('node_name', 'arm_visualizer')
        super().__init__(**node_kwargs)
        self.params = declare(self, VisualizerParams)
        self.spec = ArmSpec.from_yaml(self.params.arm_file) if self.params.arm_file else ArmSpec.default()
        self._raw: dict[str, bytes] = {}          # topic -> newest serialized message
        self._decoded: dict[str, list] = {}       # topic -> primitives of its last good message
        self._gamma = 0.0                         # rad, of the newest measured state
        self._shape_running = False
        self._point_running = False
        self._scene: list[Marker] = []
        self._shown: set[tuple[str, int]] = set()
        self.rejected: dict[str, int] = {}
        self.reasons: dict[str, str] = {}
        self.published = 0

        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._pub = self.create_publisher(MarkerArray, 'arm/markers', 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        for topic, msg_type, qos in (('arm/state', ArmState, qos_profile_sensor_data),
                                     ('arm/reference', ArmState, 10),
                                     ('mocap/endpoints', SegmentEndpoints, qos_profile_sensor_data),
                                     ('arm/shape/goal', ShapeTarget.Goal, latched),
                                     ('arm/move_to_point/goal', MoveToPoint.Goal, latched),
                                     ('arm/move_to_point/result', MoveToPoint.Result, latched)):
            # raw: only the newest of each is decoded, at the publishing rate
            self.create_subscription(msg_type, topic, lambda data, t=topic: self._raw.__setitem__(t, data),
                                     qos, raw=True)
        self.create_subscription(GoalStatusArray, 'arm/shape/_action/status',
                                 lambda m: setattr(self, '_shape_running', _any_running(m)), latched)
        self.create_subscription(GoalStatusArray, 'arm/move_to_point/_action/status',
                                 lambda m: setattr(self, '_point_running', _any_running(m)), latched)
        self.create_subscription(MarkerArray, 'scene/markers', self._on_scene, latched)
        self._timer = self.create_timer(1.0 / self.params.rate, self.publish_markers)
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics)

    # ------------------------------------------------------------------ inputs
    def _on_scene(self, msg: MarkerArray) -> None:
        self._scene = [m for m in msg.markers if m.action == Marker.ADD]

    def _take(self, topic: str, msg_type):
        """The newest message of ``topic`` decoded, or None if nothing new arrived."""
        data = self._raw.pop(topic, None)
        if data is None:
            return None
        try:
            return deserialize_message(data, msg_type)
        except Exception as exc:  # noqa: BLE001 - rclpy raises several types for bad CDR
            self._reject(topic, f'does not deserialize: {exc}')
            return None

    def _reject(self, topic: str, why: str) -> None:
        self.rejected[topic] = self.rejected.get(topic, 0) + 1
        if self.reasons.get(topic) != why:
            self.get_logger().warning(f'{topic}: not drawn: {why}')
        self.reasons[topic] = why

    def _arm_lines(self, topic: str, msg: ArmState) -> list[mg.Primitive]:
        n = self.spec.n_segments
        k = np.asarray(msg.curvature, dtype=float)
        L = np.asarray(msg.length, dtype=float) if len(msg.length) else np.asarray(self.spec.lengths)
        if k.size != n or L.size != n:
            raise MarkerInputError(f'{k.size} curvatures and {L.size} lengths for a {n}-segment arm')
        if not _finite(k, L, msg.gamma):
            raise MarkerInputError('non-finite curvature, length or gamma')
        passive = mg.passive_for(L, self.spec.lengths, self.spec.passive_lengths)
        if topic == 'arm/state' and not msg.valid:
            return self._decoded.get(topic, [])   # not estimated this frame: the last shape stays
        if topic == 'arm/state':
            self._gamma = float(msg.gamma)   # the goal is drawn in the plane the arm is in
            return mg.measured_arm(k, L, msg.gamma, self.spec.outer_diameters, passive)
        return [mg.shape_line('reference', k, L, msg.gamma, mg.REFERENCE_RED, passive)]

    def _primitives(self) -> list[mg.Primitive]:
        out: list[mg.Primitive] = []
        for topic, msg_type, build in (
                ('arm/state', ArmState, lambda m: self._arm_lines('arm/state', m)),
                ('arm/reference', ArmState, lambda m: self._arm_lines('arm/reference', m)),
                ('mocap/endpoints', SegmentEndpoints, self._endpoints),
                ('arm/shape/goal', ShapeTarget.Goal, self._goal_line),
                ('arm/move_to_point/goal', MoveToPoint.Goal, self._target),
                ('arm/move_to_point/result', MoveToPoint.Result, self._reached)):
            fresh = self._take(topic, msg_type)
            if fresh is not None:
                try:
                    prims = build(fresh)
                except (MarkerInputError, ValueError) as exc:
                    self._reject(topic, str(exc))
                else:
                    self._decoded[topic] = prims
            if topic == 'arm/shape/goal' and not self._shape_running:
                continue
            if topic == 'arm/move_to_point/goal' and not self._point_running:
                continue
            out += self._decoded.get(topic, [])
        return out

    def _endpoints(self, msg: SegmentEndpoints) -> list[mg.Primitive]:
        p = np.array([[e.x, e.y, e.z] for e in msg.endpoints], dtype=float).reshape(-1, 3)
        if len(msg.valid) not in (0, len(p)):
            raise MarkerInputError(f'{len(msg.valid)} valid flags for {len(p)} endpoints')
        valid = list(msg.valid) or [True] * len(p)
        # an occluded marker's coordinates may be anything (NaN): it is drawn at its last good place
        last = self._decoded.get('mocap/endpoints')
        prev = last[0].points if last and len(last[0].points) == len(p) else None
        for i in range(len(p)):
            if not (valid[i] and np.all(np.isfinite(p[i]))):
                valid[i] = False
                p[i] = prev[i] if prev is not None else np.zeros(3)
        return [mg.endpoint_spheres(p, valid)]

    def _goal_line(self, msg) -> list[mg.Primitive]:
        k = np.asarray(msg.curvature, dtype=float)
        if k.size != self.spec.n_segments or not _finite(k):
            raise MarkerInputError(f'goal of {k.size} curvatures for a {self.spec.n_segments}-segment arm')
        return [mg.shape_line('goal', k, self.spec.lengths, self._gamma, mg.GOAL_COLOUR,
                              self.spec.passive_lengths)]

    def _target(self, msg) -> list[mg.Primitive]:
        p = np.array([msg.target.x + msg.offset.x, msg.target.y + msg.offset.y, msg.target.z + msg.offset.z])
        if not _finite(p):
            raise MarkerInputError('non-finite target')
        return [mg.point_sphere('target', p, mg.TARGET_COLOUR)]

    def _reached(self, msg) -> list[mg.Primitive]:
        p = np.array([msg.reached.x, msg.reached.y, msg.reached.z])
        if not _finite(p):
            raise MarkerInputError('non-finite reached point')
        return [mg.point_sphere('reached', p, mg.REACHED_COLOUR)]

    # ------------------------------------------------------------------ output
    def markers(self) -> MarkerArray:
        """The ``MarkerArray`` of now: every primitive, the scene, and a ``DELETE`` for each marker
        shown before that is gone (a goal that ended)."""
        stamp = self.get_clock().now().to_msg()
        out = MarkerArray()
        shown = set()
        for p in self._primitives():
            out.markers.append(to_marker(p, stamp))
            shown.add((p.ns, p.id))
        for m in self._scene:
            out.markers.append(m)
            shown.add((m.ns, m.id))
        for ns, mid in sorted(self._shown - shown):
            gone = Marker(ns=ns, id=mid, action=Marker.DELETE)
            gone.header.frame_id = FRAME
            gone.header.stamp = stamp
            out.markers.append(gone)
        self._shown = shown
        return out

    def publish_markers(self) -> None:
        """Publish :meth:`markers` (the timer's callback)."""
        self._pub.publish(self.markers())
        self.published += 1

    def _publish_diagnostics(self) -> None:
        level = diagnostics.WARN if self.rejected else diagnostics.OK
        msg = '; '.join(f'{t}: {self.reasons[t]}' for t in sorted(self.rejected)) or \
            f'publishing arm/markers at {self.params.rate:g} Hz'
        values = {'published': self.published, **{f'rejected {t}': n for t, n in sorted(self.rejected.items())}}
        self._diag_pub.publish(diagnostics.array(self, [diagnostics.status(
            f'{self.get_name()}: markers', level, msg, values)]))


def _any_running(msg: GoalStatusArray) -> bool:
    return any(s.status in _RUNNING for s in msg.status_list)


def make_node(**node_kwargs) -> ArmVisualizer:
    """Factory for composition: ``node_kwargs`` go to the :class:`rclpy.node.Node` constructor."""
    return ArmVisualizer(**node_kwargs)


def main(args=None) -> int:
    """``ros2 run softarm_control arm_visualizer``; 2 when the parameters are refused."""
    return run(make_node, 'arm_visualizer', events_executor, args)


if __name__ == '__main__':
    raise SystemExit(main())
