"""Message ↔ numpy at the edge of softarm_control's nodes, and ``arm/shape`` goal validation.

Messages become numpy arrays here, once; the nodes and the core work on arrays. Units as in the
messages (ARCHITECTURE.md): curvature 1/m, piston displacement m, time s.
"""
from __future__ import annotations

import array
import math
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from softarm_msgs.action import ShapeTarget
from softarm_msgs.msg import ArmState, CylinderCommand
from softarm_ros.stamps import seconds_from_time

from softarm.arm import ArmSpec

__all__ = ['MeasuredState', 'ShapeGoal', 'GoalError', 'arm_state_to_numpy', 'reference_msg',
           'cylinder_command_msg', 'float64_array', 'shape_goal_from_msg', 'validate_shape_goal', 'feedback_msg',
           'result_msg']


class GoalError(ValueError):
    """An ``arm/shape`` goal is invalid; the message says why (it becomes the result message)."""


@dataclass(frozen=True, eq=False)
class MeasuredState:
    """One ``arm/state`` message as arrays.

    :ivar curvature: (N,) measured κ per segment, 1/m.
    :ivar length: (N,) arc length per segment, m (may be empty).
    :ivar gamma: sagittal plane angle, rad.
    :ivar valid: the estimator's validity flag (False: do not control on it).
    :ivar age: age of the measurement behind it, s (0 = fresh).
    :ivar stamp: ``header.stamp``, s (the capture time; 0 when unstamped).
    """

    curvature: np.ndarray
    length: np.ndarray
    gamma: float
    valid: bool
    age: float
    stamp: float = 0.0


def arm_state_to_numpy(msg: ArmState, n_segments: int) -> MeasuredState:
    """Convert ``arm/state``; a wrong length or a non-finite value makes it invalid.

    :param msg: the message.
    :param n_segments: N of the arm.
    """
    k = np.asarray(msg.curvature, dtype=float)
    ok = bool(msg.valid) and k.shape == (n_segments,) and bool(np.all(np.isfinite(k)))
    age = float(msg.age) if math.isfinite(msg.age) and msg.age >= 0.0 else math.inf
    return MeasuredState(k if k.shape == (n_segments,) else np.full(n_segments, np.nan),
                         np.asarray(msg.length, dtype=float), float(msg.gamma), ok, age,
                         seconds_from_time(msg.header.stamp))


def float64_array(values) -> array.array:
    """``values`` as the ``array('d')`` a ``float64[]`` message field holds: assigned as is, where a
    list is checked element by element (the control loop's hot path, twice a cycle)."""
    return array.array('d', np.ascontiguousarray(values, dtype=float).tobytes())


def reference_msg(kappa: np.ndarray, stamp: Time, gamma: float = 0.0, lengths=None,
                  out: ArmState | None = None) -> ArmState:
    """``arm/reference``: κ_target along the trajectory (frame ``arm_base``).

    :param out: a message to fill instead of a new one (a publisher's, reused every cycle:
        rclpy serializes on ``publish``).
    """
    msg = ArmState() if out is None else out
    msg.header.stamp = stamp
    msg.header.frame_id = 'arm_base'
    msg.gamma = float(gamma)
    msg.curvature = float64_array(kappa)
    if lengths is not None:
        msg.length = float64_array(lengths)
    msg.valid = True
    return msg


def cylinder_command_msg(positions: np.ndarray, stamp: Time, out: CylinderCommand | None = None) -> CylinderCommand:
    """``cylinders/command``: piston displacement per cylinder from fully retracted, m.

    :param out: a message to fill instead of a new one (see :func:`reference_msg`).
    """
    msg = CylinderCommand() if out is None else out
    msg.header.stamp = stamp
    msg.position = float64_array(positions)
    return msg


@dataclass(frozen=True, eq=False)
class ShapeGoal:
    """A validated ``arm/shape`` goal with defaults applied.

    :ivar curvature: (N,) goal κ_f, 1/m.
    :ivar active: (N,) bool, segments to actuate (the others are left at the neutral volume).
    :ivar max_velocity: κ̇_max, 1/(m s). :ivar max_acceleration: κ̈_max, 1/(m s²).
    :ivar tolerance: success tolerance on |κ_meas − κ_f|, 1/m.
    """

    curvature: np.ndarray
    active: np.ndarray
    max_velocity: float
    max_acceleration: float
    tolerance: float


def validate_shape_goal(spec: ArmSpec, curvature, active, max_velocity: float, max_acceleration: float,
                        tolerance: float, default_velocity: float, default_acceleration: float,
                        default_tolerance: float, velocity_limit: float = math.inf,
                        acceleration_limit: float = math.inf) -> ShapeGoal:
    """Check a goal against the arm and fill in defaults.

    Rules: one finite curvature per segment; ``active`` empty (all active) or one per segment, at
    least one true; each active segment's goal within ``[kappa_min, kappa_max]`` of the ArmSpec
    (a passive segment's value is not used, but must be finite); limits and tolerance finite and
    ≥ 0 (0 = the configured default); κ̇_max at most ``velocity_limit`` and κ̈_max at most
    ``acceleration_limit`` (the hard limits: above them the goal is refused, not clamped).

    :param velocity_limit: largest κ̇_max a goal may ask for, 1/(m s).
    :param acceleration_limit: largest κ̈_max a goal may ask for, 1/(m s²).
    :raises GoalError: naming the first rule broken.
    """
    n = spec.n_segments
    k = np.asarray(list(curvature), dtype=float)
    if k.shape != (n,):
        raise GoalError(f'curvature must have one entry per segment ({n}), got {k.size}')
    if not np.all(np.isfinite(k)):
        raise GoalError(f'curvature must be finite, got {k.tolist()}')
    act = np.asarray(list(active), dtype=bool)
    if act.size == 0:
        act = np.ones(n, bool)
    if act.shape != (n,):
        raise GoalError(f'active must be empty or have one entry per segment ({n}), got {act.size}')
    if not act.any():
        raise GoalError('active: no segment is active')
    out = act & ((k < spec.kappa_min) | (k > spec.kappa_max))
    if out.any():
        i = int(np.flatnonzero(out)[0])
        raise GoalError(f'curvature of segment {i} ({k[i]:g} 1/m) is outside its limits '
                        f'[{spec.kappa_min[i]:g}, {spec.kappa_max[i]:g}] 1/m')
    vals = {}
    for name, v, dflt in (('max_velocity', max_velocity, default_velocity),
                          ('max_acceleration', max_acceleration, default_acceleration),
                          ('tolerance', tolerance, default_tolerance)):
        if not (math.isfinite(v) and v >= 0.0):
            raise GoalError(f'{name} must be finite and >= 0 (0 = default), got {v!r}')
        vals[name] = float(v) if v > 0.0 else float(dflt)
    for name, limit in (('max_velocity', velocity_limit), ('max_acceleration', acceleration_limit)):
        if vals[name] > limit:
            raise GoalError(f'{name} {vals[name]:g} is above its limit {limit:g} '
                            f'({name}_limit of the controller)')
    k.setflags(write=False)
    act.setflags(write=False)
    return ShapeGoal(k, act, vals['max_velocity'], vals['max_acceleration'], vals['tolerance'])


def shape_goal_from_msg(goal: ShapeTarget.Goal, spec: ArmSpec, default_velocity: float,
                        default_acceleration: float, default_tolerance: float,
                        velocity_limit: float = math.inf, acceleration_limit: float = math.inf) -> ShapeGoal:
    """:func:`validate_shape_goal` on a ``ShapeTarget.Goal``. :raises GoalError: see there."""
    return validate_shape_goal(spec, goal.curvature, goal.active, goal.max_velocity,
                               goal.max_acceleration, goal.tolerance, default_velocity,
                               default_acceleration, default_tolerance, velocity_limit,
                               acceleration_limit)


def feedback_msg(reference: np.ndarray, measured: np.ndarray, active: np.ndarray) -> ShapeTarget.Feedback:
    """Feedback: κ_target, κ_meas and ‖κ_meas − κ_target‖ over the active segments."""
    fb = ShapeTarget.Feedback()
    fb.curvature_reference = [float(x) for x in reference]
    fb.curvature_measured = [float(x) for x in measured]
    fb.error_norm = float(np.linalg.norm((measured - reference)[active]))
    return fb


def result_msg(success: bool, message: str, measured: np.ndarray | None, goal: np.ndarray | None,
               elapsed: float) -> ShapeTarget.Result:
    """The result; ``error`` = measured − goal (empty when either is unknown)."""
    res = ShapeTarget.Result()
    res.success = bool(success)
    res.message = message
    res.elapsed = float(elapsed)
    if measured is not None and np.all(np.isfinite(measured)):
        res.curvature_final = [float(x) for x in measured]
        if goal is not None and len(goal) == len(measured):
            res.error = [float(x) for x in np.asarray(measured) - np.asarray(goal)]
    return res
