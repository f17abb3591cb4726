"""The pipe scene's actuator back-end of ``sim_hardware`` (paper Sec. 6.1.1): both stages, the load cell.

Chosen by ``sim_hardware`` for a scene with a ``pipe`` (``actuators: internal``). Everything of
:class:`~softarm_sim.actuators.InternalActuators` (simulated Jrk loops, ``stage/rotate``, the
latched ``cylinders/stop`` and ``stage/stop``), plus:

* the linear stage (the scene's ``linear_stage``: max speed, acceleration and travel, m): the
  trapezoidal profile of :class:`softarm_sim.models.stage.RotaryStage`, in metres; action
  ``stage/translate`` (``TranslateStage``: target m, optional speed limit m/s, feedback, cancel =
  hold where it is), topic ``stage/linear_state`` (``LinearStageState``), latched
  ``stage/linear_stop`` / ``stage/linear_enable`` as ``linear_stage``'s;
* the passive arm in the pipe (:class:`softarm_sim.models.pipe.PipeArm`), its base at the linear
  stage's position and the rotary stage's angle, stepped every ``rod.dt`` (a whole number of
  physics steps);
* ``stage/force`` (``geometry_msgs/WrenchStamped``, frame ``arm_base``): ``wrench.force.z`` is the
  load cell, the axial insertion force the stage pushes the arm with beyond its weight, N
  (positive into the pipe); the other components are 0 (a one-axis load cell);
* ``sim/pipe_truth`` (``softarm_msgs/PipeTruth``, simulator only): the model's ground truth (tip
  arc coordinate along the pipe, entered, exited, the backbone), which the experiment reads
  because the motion capture cannot see into an opaque pipe.

The motion capture (``mocap/endpoints``) and ``arm/state`` still come from the simulator's own,
unconfined arm model: in the pipe scene they do not show the arm in the pipe.
"""
from __future__ import annotations

import math
from dataclasses import replace

from geometry_msgs.msg import Point, WrenchStamped
from rclpy.action import CancelResponse, GoalResponse
from rclpy.task import Future
from softarm_msgs.action import TranslateStage
from softarm_msgs.msg import LinearStageState, PipeTruth
from softarm_ros.actions import ActionServer, end_goal
from softarm_ros.safety import StopLatch, serve_stop

from softarm_sim.actuators import InternalActuators
from softarm_sim.models.pipe import PipeArm
from softarm_sim.models.stage import RotaryStage, StageParams

__all__ = ['PipeActuators']


class PipeActuators(InternalActuators):
    """See the module docstring."""

    description = ', the pipe scene (linear stage, load cell on stage/force, sim/pipe_truth)'

    def __init__(self) -> None:
        super().__init__()
        self.linear: RotaryStage | None = None
        self.arm: PipeArm | None = None
        self._linear_latch = StopLatch()
        self._translate = None     # (goal_handle, Future) of the running stage/translate goal
        self._taction = None
        self._every = 1
        self._k = 0
        self._input_counts['translate_refused'] = 0

    def configure(self, node, sim, scene, qos) -> list:
        ls, rod = scene.linear_stage, scene.rod
        every = rod.dt / sim.dt
        if abs(every - round(every)) > 1e-9 or round(every) < 1:   # before any entity is made
            raise ValueError(f'rod.dt {rod.dt} s is not a whole number of physics steps ({sim.dt} s)')
        entities = super().configure(node, sim, scene, qos)
        self._every, self._k = int(round(every)), 0
        self._params = StageParams(ls.max_speed, ls.max_acceleration, ls.initial_position)
        self.linear = RotaryStage(self._params)      # the 1-D trapezoidal profile, here in m
        self.arm = PipeArm(scene.arm, scene.pipe, rod, max_depth=ls.max_position,
                           initial_depth=ls.initial_position)
        self._pub_linear = node.create_lifecycle_publisher(LinearStageState, 'stage/linear_state', qos)
        self._pub_force = node.create_lifecycle_publisher(WrenchStamped, 'stage/force', qos)
        self._pub_truth = node.create_lifecycle_publisher(PipeTruth, 'sim/pipe_truth', qos)
        services = serve_stop(node, 'stage', self._linear_latch, self._stop_linear_now,
                              stop_name='stage/linear_stop', enable_name='stage/linear_enable')
        self._taction = ActionServer(node, TranslateStage, 'stage/translate', self._execute_translate,
                                     goal_callback=lambda _: GoalResponse.ACCEPT,
                                     cancel_callback=lambda _: CancelResponse.ACCEPT)
        return [*entities, self._pub_linear, self._pub_force, self._pub_truth, *services]

    def activate(self) -> None:
        self._linear_latch.enable()
        super().activate()

    def make_safe(self) -> None:
        super().make_safe()
        if self.linear is not None:
            self.linear.stop()

    def deactivate(self) -> None:
        super().deactivate()
        self._finish_translate(False, 'deactivated')

    def release(self) -> None:
        self._finish_translate(False, 'shutting down')
        if self._taction is not None:
            self._taction.destroy()
            self._taction = None
        super().release()

    def after_step(self) -> None:
        """One physics step: the linear stage moves; every ``rod.dt`` the arm in the pipe follows."""
        if self.sim is None or self.linear is None:    # released while the node's last tick ran
            return
        dt = self.sim.dt
        if self.linear.moving:
            self.linear.step(dt)
        self._k += 1
        if self._k % self._every == 0:
            self.arm.step(self.linear.angle, self.sim.stage.angle)

    # -- state --------------------------------------------------------------------------------
    def publish_state(self, stamp) -> None:
        super().publish_state(stamp)
        ls, lin = self.scene.linear_stage, self.linear
        m = LinearStageState()
        m.header.stamp = stamp
        m.position, m.velocity, m.target = float(lin.angle), float(lin.velocity), float(lin.target)
        m.moving = bool(lin.moving)
        m.error_status = 0 if lin.enabled else 1   # Tic "intentionally de-energized"
        m.stopped = self._linear_latch.stopped
        m.min_position, m.max_position = ls.min_position, ls.max_position
        self._pub_linear.publish(m)
        tr = self.arm.truth()
        w = WrenchStamped()
        w.header.stamp, w.header.frame_id = stamp, 'arm_base'
        w.wrench.force.z = tr.axial_force
        self._pub_force.publish(w)
        t = PipeTruth()
        t.header.stamp, t.header.frame_id = stamp, 'arm_base'
        t.tip_arc, t.pipe_length = tr.tip_arc, self.arm.pipe.length
        t.entered, t.exited = tr.entered, tr.exited
        t.depth, t.angle = float(self.arm.depth), float(self.arm.angle)
        t.insertion_force, t.contact_nodes, t.max_penetration = tr.axial_force, tr.contact_nodes, tr.max_penetration
        t.backbone = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in tr.nodes]
        self._pub_truth.publish(t)
        self._update_translate()

    def counts(self) -> dict:
        cnt = super().counts()
        cnt.update({f'linear_stage_{k}': v for k, v in self._linear_latch.counts().items()})
        return cnt

    # -- stage/translate ----------------------------------------------------------------------
    def _stop_linear_now(self) -> tuple[bool, str]:
        """``stage/linear_stop`` (the latch is already set): the linear stage's motor off now."""
        if self.linear is None:
            return False, 'not configured'
        self.linear.stop()
        self._finish_translate(False, 'stopped (stage/linear_stop)')
        return True, 'linear stage motor off'

    def _translate_refusal(self, position: float, speed: float) -> str:
        """Why a stage/translate goal to ``position`` (m) at ``speed`` (m/s) cannot run now ('' if it can)."""
        if not self.active or self.linear is None:
            return 'not active'
        if self._linear_latch.stopped:
            return 'stopped: stage/linear_stop is latched until stage/linear_enable'
        if not math.isfinite(position):
            return f'non-finite position {position}'
        ls = self.scene.linear_stage
        if not ls.min_position <= position <= ls.max_position:
            return (f'position {position:.6g} m outside [min_position, max_position] = [{ls.min_position:.6g}, '
                    f'{ls.max_position:.6g}] m (the travel between the end stops)')
        if not (math.isfinite(speed) and speed >= 0.0):
            return f'max_speed {speed} m/s must be finite and >= 0 (0 = the scene\'s max_speed)'
        return ''

    def _execute_translate(self, goal_handle) -> TranslateStage.Result | Future:
        g = goal_handle.request
        why = self._translate_refusal(g.position, g.max_speed)
        if why:
            self._input_counts['translate_refused'] += 1
            self.node.get_logger().warning(f'stage/translate goal refused: {why}')
            goal_handle.abort()
            return TranslateStage.Result(success=False, message=why,
                                         position=float(self.linear.angle) if self.linear else math.nan)
        self._finish_translate(False, 'preempted by a new goal')
        done = Future()
        self._translate = (goal_handle, done)
        speed = self._params.max_speed if g.max_speed == 0.0 else min(g.max_speed, self._params.max_speed)
        self.linear.p = replace(self._params, max_speed=speed)
        self.linear.set_target(g.position)
        return done

    def _update_translate(self) -> None:
        if self._translate is None:
            return
        gh, _ = self._translate
        lin = self.linear
        if gh.is_cancel_requested:
            lin.set_target(lin.angle)
            lin.velocity = 0.0
            self._finish_translate(False, 'canceled')
            return
        gh.publish_feedback(TranslateStage.Feedback(position=float(lin.angle), velocity=float(lin.velocity)))
        if not lin.moving:
            self._finish_translate(True, 'reached')

    def _finish_translate(self, success: bool, message: str) -> None:
        if self._translate is None:
            return
        gh, fut = self._translate
        self._translate = None
        r = TranslateStage.Result(success=success, message=message,
                                  position=float(self.linear.angle) if self.linear else math.nan)
        end_goal(gh, success)
        fut.set_result(r)
