"""What ``arm/markers`` draws, as plain geometry: no rclpy, so it is tested without a graph.

Everything is in ``arm_base`` (ARCHITECTURE.md: +z along the straight arm, down for the hanging
arm; the stage turns the arm about z by γ), in metres. The backbone of a configuration is the
PCC arc of every segment by :func:`softarm.kinematics.backbone_3d` (Algorithm 4 turned into
``arm_base`` by γ), so the last point of the last segment is the tip of eq. 20
(:func:`softarm.kinematics.arm_transform` with ``gammas = [γ, 0, …, 0]``).

A :class:`Primitive` maps one to one onto a ``visualization_msgs/Marker`` (see
:func:`softarm_control.arm_visualizer.to_marker`) and onto the matplotlib rendering of
:func:`softarm_control.experiments.plots.render_markers`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from softarm.kinematics import THETA0_HANGING, backbone_3d

LINE_STRIP, SPHERE, SPHERE_LIST = 'line_strip', 'sphere', 'sphere_list'

RGBA = tuple[float, float, float, float]
SEGMENT_COLOURS: tuple[RGBA, ...] = (
    (0.12, 0.47, 0.71, 0.9), (0.17, 0.63, 0.17, 0.9), (1.0, 0.50, 0.05, 0.9),
    (0.58, 0.40, 0.74, 0.9), (0.55, 0.34, 0.29, 0.9), (0.89, 0.47, 0.76, 0.9))
"""Measured backbone, one colour per segment (base first), cycled for longer arms."""
REFERENCE_RED: RGBA = (0.84, 0.15, 0.16, 1.0)
"""κ_target along the trajectory: red, as in the paper's Figs. 25b, 26b."""
GOAL_COLOUR: RGBA = (0.85, 0.85, 0.85, 0.6)
SEEN_COLOUR: RGBA = (0.0, 0.8, 0.8, 1.0)
OCCLUDED_COLOUR: RGBA = (0.5, 0.5, 0.5, 0.6)
TARGET_COLOUR: RGBA = (1.0, 0.0, 1.0, 1.0)
REACHED_COLOUR: RGBA = (0.0, 0.8, 0.0, 1.0)

REFERENCE_WIDTH = 0.006
"""Line width of the reference and goal backbones, m (thin: the measured tube stays visible)."""
ENDPOINT_DIAMETER = 0.015
"""Mocap marker spheres, m."""
POINT_DIAMETER = 0.02
"""move_to_point target and reached point, m."""


@dataclass(frozen=True)
class Primitive:
    """One marker: ``kind`` in :data:`LINE_STRIP`, :data:`SPHERE`, :data:`SPHERE_LIST`.

    :ivar ns: marker namespace (what a viewer lists and toggles).
    :ivar id: marker id within ``ns``.
    :ivar points: ``(M, 3)`` in ``arm_base``, m (one point for a sphere: its centre).
    :ivar width: line width or sphere diameter, m.
    :ivar color: RGBA in 0..1.
    :ivar colors: per-point RGBA (sphere lists), empty = ``color`` for all.
    """

    ns: str
    id: int
    kind: str
    points: np.ndarray
    width: float
    color: RGBA
    colors: tuple[RGBA, ...] = field(default=())


def segment_backbones(kappa: Sequence[float], lengths: Sequence[float], gamma: float,
                      passive_lengths: Sequence[float] | None = None,
                      points_per_segment: int = 16) -> list[np.ndarray]:
    """The backbone of every segment, each from its start to its end point.

    :param kappa: (N,) curvature per segment, 1/m.
    :param lengths: (N,) actuated arc length per segment, m.
    :param gamma: sagittal-plane angle (stage angle plus the estimator's plane angle), rad.
    :param passive_lengths: (N,) total passive length per segment, m (None = 0).
    :param points_per_segment: points per segment after its start point.
    :return: N arrays of shape ``(points_per_segment + 1, 3)`` in ``arm_base``, m; segment n's
        first point is segment n-1's last (the base origin for the first).
    :raises ValueError: if ``kappa`` and ``lengths`` differ in size or are empty.
    """
    k = np.asarray(kappa, dtype=float).ravel()
    L = np.asarray(lengths, dtype=float).ravel()
    if k.size == 0 or k.size != L.size:
        raise ValueError(f'{k.size} curvatures for {L.size} lengths')
    P = None if passive_lengths is None else np.asarray(passive_lengths, dtype=float).ravel()
    if P is not None and P.size != k.size:
        raise ValueError(f'{P.size} passive lengths for {k.size} segments')
    pts = backbone_3d(k, L, float(gamma), points_per_segment, THETA0_HANGING, P)
    n = int(points_per_segment)
    return [pts[i * n:(i + 1) * n + 1] for i in range(k.size)]


def passive_for(lengths, actuated_lengths, passive_lengths) -> np.ndarray | None:
    """The passive lengths to draw an ``ArmState`` with, m, or None.

    Its ``length`` is either each segment's actuated arc (the controller's ``arm/reference``,
    ``state_estimator`` with ``use_passive_lengths``): the straight passive ends are added; or
    the whole endplate-to-endplate arc (``state_estimator``'s default, the paper's L_P → 0): none
    are, so the drawn segment ends at its measured endpoint. Whichever the lengths are nearer to.

    :param lengths: (N,) the message's lengths, m.
    :param actuated_lengths: (N,) ``ArmSpec.lengths``, m.
    :param passive_lengths: (N,) ``ArmSpec.passive_lengths`` (total per segment), m.
    """
    L, A, P = (np.asarray(x, dtype=float).ravel() for x in (lengths, actuated_lengths, passive_lengths))
    return P if np.sum(np.abs(L - A)) <= np.sum(np.abs(L - (A + P))) else None


def measured_arm(kappa, lengths, gamma, outer_diameters, passive_lengths=None) -> list[Primitive]:
    """The measured backbone (``arm/state``): one line per segment in its colour, as wide as the
    segment's outer diameter (m), so the line is the arm's silhouette."""
    d = np.asarray(outer_diameters, dtype=float).ravel()
    out = []
    for i, seg in enumerate(segment_backbones(kappa, lengths, gamma, passive_lengths)):
        width = float(d[i] if i < d.size else d[-1])
        out.append(Primitive('measured', i, LINE_STRIP, seg, width, SEGMENT_COLOURS[i % len(SEGMENT_COLOURS)]))
    return out


def shape_line(ns: str, kappa, lengths, gamma, color: RGBA, passive_lengths=None,
               width: float = REFERENCE_WIDTH) -> Primitive:
    """A whole configuration as one thin line (reference, goal)."""
    segs = segment_backbones(kappa, lengths, gamma, passive_lengths)
    pts = np.vstack([segs[0]] + [s[1:] for s in segs[1:]])
    return Primitive(ns, 0, LINE_STRIP, pts, float(width), color)


def endpoint_spheres(points, valid) -> Primitive:
    """The mocap endpoints (``mocap/endpoints``) as spheres, the occluded ones grey.

    :param points: (N, 3) end of each segment in ``arm_base``, m.
    :param valid: (N,) false where the marker was not seen this frame (empty = all seen).
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    v = list(valid) if len(valid) else [True] * len(p)
    colors = tuple(SEEN_COLOUR if (i < len(v) and v[i]) else OCCLUDED_COLOUR for i in range(len(p)))
    return Primitive('mocap', 0, SPHERE_LIST, p, ENDPOINT_DIAMETER, SEEN_COLOUR, colors)


def point_sphere(ns: str, point, color: RGBA, diameter: float = POINT_DIAMETER) -> Primitive:
    """One point (a move_to_point target or reached point, m in ``arm_base``) as a sphere."""
    return Primitive(ns, 0, SPHERE, np.asarray(point, dtype=float).reshape(1, 3), float(diameter), color)
