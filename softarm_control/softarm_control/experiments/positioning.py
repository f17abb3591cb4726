"""Sec. 6.3's positioning experiment (Fig. 27) without ROS: targets, the ball, the verdict.

Each trial places the ``ball`` scene's 4 cm ball (Sec. 6.3.2: a table-tennis ball) ahead of a
random statically reachable end-effector point (:func:`random_targets`), along the tip's
tangent there, its surface ``press`` short of the point (:func:`ball_for_target`); the
positioner is given the **ball's centre** with T_offset (centre → point) in the goal's
``offset``, as ``moveToObject`` does. The goal thus lies just inside the ball, as the paper
tuned T_offset "to continually improve the contact": contact stops the tip before it (Fig.
27b), and the action ends "stopped approaching (contact?)" with the distance. The simulator
reads its objects from the scene at configure, so each trial runs on a graph of its own with
:func:`scene_with_ball`'s scene.

**Success** follows the paper's (10 of 10 "made contact with the ball"): the end effector ended
touching the ball (its surface within ``contact_tolerance``) near the goal (within
``position_tolerance``), or the positioner reached the goal (:func:`judge`).

The runner is :mod:`~softarm_control.experiments.runner`; the trials' numbers come from the bag
(:mod:`~softarm_control.experiments.metrics`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ['PAPER', 'random_targets', 'ball_for_target', 'scene_with_ball', 'ball_geometry',
           'Verdict', 'judge']

PAPER = {'trials': 10, 'successes': 10, 'source': 'Sec. 6.3.2 (paper_facts.yaml positioning_fig27)'}
DEFAULT_BALL = {'type': 'sphere', 'radius': 0.02, 'stiffness': 2000.0, 'damping': 5.0, 'effector_radius': 0.01}
"""The object of a scene that has none (m, N/m, N s/m)."""


def random_targets(n: int, seed: int, fraction: float = 0.35, base_margin: float = 0.3,
                   gravity: float = 9.80665):
    """``n`` statically reachable tip points with their tip tangent (the hanging arm, Sec. 6.3.2).

    *Statically reachable* (the paper's term) for the heavy arm: the active segments are drawn
    within ``fraction`` of their curvature limits, and the passive base is where gravity leaves
    it for that shape (:meth:`softarm.statics.ArmStatics.equilibrium`, only the base free), not
    straight: a point drawn with a straight base moves out of reach as the base sags under the
    bent arm (seen: −2.2 1/m, 12 mm outside the envelope). Point and tangent are those of that
    equilibrium (connectors included, as the simulator's arm).

    :param fraction: of the curvature limits for the active segments.
    :param base_margin: the point must also be reachable (IK in the estimator's L_P → 0
        representation) with the base bent ± this from its equilibrium, 1/m.
    The shape must also be one the channels hold within the rupture guard, and the point one the
    positioner's planner reaches from rest (:class:`softarm.positioning.ArmLimits`,
    :func:`~softarm.positioning.plan_within_limits`).
    :return: list of ``(point (3,), tangent (3,), gamma)`` in ``arm_base``.
    """
    from softarm.arm import ArmSpec
    from softarm.ik import inverse_kin, planar_bounds_from_spec
    from softarm.kinematics import THETA0_HANGING
    from softarm.positioning import ArmLimits, plan_within_limits, sagittal_target
    from softarm.statics import ArmStatics, StaticsError, mass_point_positions

    spec = ArmSpec.default()
    statics = ArmStatics(spec, gravity=gravity)
    limits = ArmLimits(spec, gravity)
    L = np.asarray(spec.total_lengths)
    lo, hi = planar_bounds_from_spec(spec)
    free = np.zeros(2 * spec.n_segments, bool)
    free[:2] = True                                   # the passive base's bend vector
    rng = np.random.default_rng(seed)
    out = []
    for _attempt in range(20000):
        if len(out) == n:
            break
        k = np.concatenate([[0.0], rng.uniform(fraction * lo[1:], fraction * hi[1:])])
        q = np.zeros(2 * spec.n_segments)
        q[0::2] = k * L                               # bend angle of each segment in the x-z plane
        try:
            q = statics.equilibrium(np.zeros_like(q), q0=q, free=free)
        except StaticsError:
            continue
        k[0] = q[0] / L[0]
        ang = THETA0_HANGING + np.cumsum(k * L)
        if not np.all(np.abs(ang - THETA0_HANGING) < 0.35 * math.pi):
            continue
        points, ends = mass_point_positions(spec, q)
        tip = np.array(ends[-1])
        tangent = tip - np.array(points[-1])          # the last connector's axis
        if tip[0] < 0.03 or not np.linalg.norm(tangent) > 0:
            continue
        _, x, y = sagittal_target(tip, 0.0)
        if not all(inverse_kin(x, y, k[0] + b, L, kappa_bounds=(lo, hi)).success
                   for b in (-base_margin, 0.0, base_margin)):
            continue
        # the channels must hold the shape within the rupture guard, and the positioner's
        # planner (the same limits, the base's sag predicted) must reach the point from rest
        if np.any(limits.fill_ratios(k, L) > limits.max_fill_ratio) or not plan_within_limits(
                (x, y), np.zeros(spec.n_segments), L, (lo, hi), limits).ok:
            continue
        gamma = float(rng.uniform(-math.pi, math.pi))
        c, si = math.cos(gamma), math.sin(gamma)
        rot = np.array([[c, -si, 0.0], [si, c, 0.0], [0.0, 0.0, 1.0]])
        out.append((rot @ tip, rot @ (tangent / np.linalg.norm(tangent)), gamma))
    if len(out) < n:
        raise RuntimeError(f'random_targets: only {len(out)} of {n} targets found')
    return out


def ball_for_target(point, tangent, radius: float, effector_radius: float, press: float = 0.0):
    """Ball centre ahead of the tip along its tangent, touching the effector ``press`` before
    ``point`` (so that the end effector bears on the ball when the goal is ``point``).

    :return: ``(centre (3,), T_offset (3,) = point − centre)``, m.
    """
    c = np.asarray(point) + (radius + effector_radius - press) * np.asarray(tangent)
    return c, np.asarray(point) - c


def _ball_scene(src: Path) -> tuple[dict, dict]:
    import yaml

    scene = yaml.safe_load(Path(src).read_text())
    objs = scene.get('objects') or [dict(DEFAULT_BALL)]
    return scene, dict(objs[0])


def ball_geometry(src: Path) -> tuple[float, float]:
    """(ball radius, end-effector radius) of the scene file ``src``'s first object, m."""
    _, obj = _ball_scene(src)
    return float(obj.get('radius', 0.02)), float(obj.get('effector_radius', 0.0))


def scene_with_ball(src: Path, center, path: Path) -> Path:
    """Write ``src``'s scene to ``path`` with its first object (the ball) centred at ``center``
    (3,), ``arm_base``, m; a scene without objects gets :data:`DEFAULT_BALL`."""
    import yaml

    scene, obj = _ball_scene(src)
    obj['center'] = [float(v) for v in center]
    scene['objects'] = [obj] + list((scene.get('objects') or [])[1:])
    Path(path).write_text(yaml.safe_dump(scene))
    return Path(path)


@dataclass(frozen=True)
class Verdict:
    """How a positioning trial ended, by the paper's rule (m)."""

    success: bool
    distance: float
    """End effector (``reached``) to the goal point."""
    surface_distance: float
    """End-effector surface to the ball's surface (< 0: pressed in)."""
    touching: bool


def judge(reached, target, ball_center, radius: float, effector_radius: float, server_success: bool,
          contact_tolerance: float = 0.002, position_tolerance: float = 0.005) -> Verdict:
    """The paper's verdict on a trial that ended with the end effector at ``reached`` (3,), m.

    :param server_success: the positioner reported the goal reached.
    """
    reached = np.asarray(reached, dtype=float)
    distance = float(np.linalg.norm(reached - np.asarray(target, dtype=float)))
    surface = float(np.linalg.norm(reached - np.asarray(ball_center, dtype=float))) - radius - effector_radius
    touching = surface <= contact_tolerance
    return Verdict(bool(server_success or (touching and distance <= position_tolerance)), distance, surface,
                   bool(touching))
