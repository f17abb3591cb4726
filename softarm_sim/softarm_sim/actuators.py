"""The actuator back-ends of ``sim_hardware``: who moves the pistons and the stage, and their ROS side.

``sim_hardware`` (the adapter) owns the simulator, the clock, the mocap frames, the diagnostics
and the lockstep; a back-end owns what the actuators add to the node: its topics, services and
actions, its inputs and counters, and its part of the cylinders' diagnostic status. One is chosen
by the ``actuators`` parameter, a key of :data:`BACKENDS`; a new back-end is a subclass of
:class:`ActuatorBackend` added there, and the adapter needs no change:

.. code-block:: python

    class ActuatorBackend:
        wall_clock = False        # the actuators move on the wall clock (real time, no lockstep)
        publishes_state = False   # publish_state() is called at the scene's state rate

        def configure(self, node, sim, scene, qos) -> list: ...   # entities the node destroys
        def activate(self) -> None: ...
        def publish_state(self, stamp) -> None: ...               # stamp: builtin_interfaces/Time
        def after_step(self) -> None: ...                         # after every physics step
        def make_safe(self) -> None: ...                          # every motor it owns off
        def deactivate(self) -> None: ...
        def release(self) -> None: ...                            # before the node's entities go
        def counts(self) -> dict: ...                             # on /diagnostics
        def status(self) -> tuple[int, str]: ...                  # DiagnosticStatus level, message

:class:`InternalActuators` (``internal``) simulates the Jrk loops and the stage
(:class:`~softarm_sim.models.simulator.Simulator`) and stands in for ``jrk_driver`` and
``rotary_stage``: it subscribes ``cylinders/command``, publishes ``cylinders/state`` and
``stage/state``, serves ``stage/rotate`` and the latched ``cylinders/stop`` / ``stage/stop``
with ``cylinders/enable`` / ``stage/enable``. :class:`ExternalActuators` (``external``) takes
the piston displacements from ``cylinders/state`` and γ from ``stage/state``, published by the
real drivers against the serial emulators, which move on the wall clock.
"""
from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.action import CancelResponse, GoalResponse
from rclpy.task import Future
from softarm.protocols.jrk import ErrorBit
from softarm_msgs.action import RotateStage
from softarm_msgs.msg import CylinderCommand, CylinderState, StageState
from softarm_ros.actions import ActionServer, end_goal
from softarm_ros.safety import StopLatch, serve_stop

__all__ = ['ActuatorBackend', 'InternalActuators', 'ExternalActuators', 'BACKENDS']

#: ``CylinderState.error_flags`` bits the simulated Jrk loops set.
_AWAITING_COMMAND = 1 << ErrorBit.AWAITING_COMMAND
_SERIAL_TIMEOUT = 1 << ErrorBit.SERIAL_TIMEOUT


class ActuatorBackend:
    """What a back-end provides to the adapter; see the module docstring. Defaults do nothing.

    A back-end is made once per node and kind, and configured at every ``configure``: what it
    counts across a cleanup → configure is its own choice.
    """

    #: stamps on the system clock, real time only, lockstep ignored
    wall_clock = False
    #: :meth:`publish_state` is called at the scene's ``time.state_rate``
    publishes_state = False
    #: said in the log when the node activates
    description = ''

    def __init__(self) -> None:
        self.node = None
        self.sim = None
        self.scene = None
        self.active = False

    def configure(self, node, sim, scene, qos) -> list:
        """Make the back-end's ROS entities on ``node`` for ``sim`` (a configured
        :class:`~softarm_sim.models.simulator.Simulator`) and ``scene``; return the publishers,
        subscriptions and services, which the node destroys at cleanup."""
        self.node, self.sim, self.scene = node, sim, scene
        return []

    def activate(self) -> None:
        self.active = True

    def after_step(self) -> None:
        """Called after every physics step of the simulator (e.g. to step a scene model of its own)."""

    def publish_state(self, stamp) -> None:
        """The actuators' state, stamped ``stamp`` (``builtin_interfaces/Time``)."""

    def make_safe(self) -> None:
        """Every motor this back-end owns off now; its inputs are ignored until activate."""
        self.active = False

    def deactivate(self) -> None:
        """After :meth:`make_safe` on deactivate: end what runs."""

    def release(self) -> None:
        """Free what :meth:`configure` made beyond the returned entities; forget the simulator."""
        self.active = False
        self.sim = None

    def counts(self) -> dict:
        """Counters for the cylinders' diagnostic status."""
        return {}

    def status(self) -> tuple[int, str]:
        """Level and message of the cylinders' diagnostic status (no channel beyond its fill)."""
        return DiagnosticStatus.OK, 'ok'


class InternalActuators(ActuatorBackend):
    """The simulated Jrk loops and stage, behind the names of ``jrk_driver`` and ``rotary_stage``.

    Stops and goals behave as the drivers' (:mod:`softarm_ros.safety`): ``cylinders/stop`` turns
    every simulated Jrk off and latches: ``cylinders/command`` is refused (counted) until
    ``cylinders/enable`` or a deactivate → activate, and the pistons stay where they are until the
    next command; ``stage/stop`` stops the stage where it is, ends the running goal and latches the
    same way for ``stage/rotate``. Every ``stage/rotate`` goal is accepted and one that cannot run
    is aborted at once with the reason (not active, stopped, non-finite, or outside the scene's
    ``stage.min_angle`` / ``stage.max_angle``, rad); a running goal is untouched by it. The
    latches and the input counters live as long as the node.
    """

    publishes_state = True

    def __init__(self) -> None:
        super().__init__()
        self._goal = None          # (goal_handle, Future) of the running stage/rotate goal
        self._action = None
        self._pub_cyl = self._pub_stage = None
        self._cyl_latch, self._stage_latch = StopLatch(), StopLatch()
        self._input_counts = {'ignored_inactive': 0, 'refused_stopped': 0, 'goals_refused': 0}

    def configure(self, node, sim, scene, qos) -> list:
        super().configure(node, sim, scene, qos)
        self._pub_cyl = node.create_lifecycle_publisher(CylinderState, 'cylinders/state', qos)
        self._pub_stage = node.create_lifecycle_publisher(StageState, 'stage/state', qos)
        sub_cmd = node.create_subscription(CylinderCommand, 'cylinders/command', self._on_command, qos)
        services = (serve_stop(node, 'cylinders', self._cyl_latch, self._stop_cylinders_now)
                    + serve_stop(node, 'stage', self._stage_latch, self._stop_stage_now))
        # every goal accepted: _execute_rotate refuses one that cannot run, saying why
        self._action = ActionServer(node, RotateStage, 'stage/rotate', self._execute_rotate,
                                    goal_callback=lambda _: GoalResponse.ACCEPT,
                                    cancel_callback=lambda _: CancelResponse.ACCEPT)
        return [self._pub_cyl, self._pub_stage, sub_cmd, *services]

    def activate(self) -> None:
        """Lifts latched stops (deactivate → activate)."""
        self._cyl_latch.enable()
        self._stage_latch.enable()
        super().activate()

    def make_safe(self) -> None:
        super().make_safe()
        if self.sim is not None:
            self.sim.stop_cylinders()
            self.sim.stop_stage()

    def deactivate(self) -> None:
        self._finish_goal(False, 'deactivated')

    def release(self) -> None:
        self.active = False
        self._finish_goal(False, 'shutting down')
        if self._action is not None:
            self._action.destroy()
            self._action = None
        super().release()

    # -- state --------------------------------------------------------------------------------
    def publish_state(self, stamp) -> None:
        """``cylinders/state`` and ``stage/state``, then the running goal's feedback or end."""
        sim = self.sim
        c = CylinderState()
        c.header.stamp = stamp
        c.position = sim.cylinders.x.tolist()
        c.target = sim.cylinders.target.tolist()
        c.current = sim.cylinder_current().tolist()
        flags = np.zeros(sim.spec.n_channels, dtype=int)
        if sim.timed_out:
            flags |= _SERIAL_TIMEOUT
        flags |= np.where(sim.cylinders.enabled, 0, _AWAITING_COMMAND)
        c.error_flags = [int(v) for v in flags]
        c.connected = [True] * sim.spec.n_channels
        c.stopped = self._cyl_latch.stopped
        self._pub_cyl.publish(c)
        s = StageState()
        s.header.stamp = stamp
        s.angle = float(sim.stage.angle)
        s.velocity = float(sim.stage.velocity)
        s.moving = bool(sim.stage.moving)
        s.error_status = 0 if sim.stage.enabled else 1   # Tic "intentionally de-energized"
        s.target = float(sim.stage.target)
        s.stopped = self._stage_latch.stopped
        s.min_angle, s.max_angle = self.scene.stage.min_angle, self.scene.stage.max_angle
        self._pub_stage.publish(s)
        self._update_goal()

    def counts(self) -> dict:
        cnt = self.sim.counters.as_dict()
        cnt.update(self._input_counts)
        cnt.update({f'cylinders_{k}': v for k, v in self._cyl_latch.counts().items()})
        cnt.update({f'stage_{k}': v for k, v in self._stage_latch.counts().items()})
        return cnt

    def status(self) -> tuple[int, str]:
        c = self.sim.counters
        bad = c.refused_length + c.refused_non_finite + c.clamped
        if self._cyl_latch.stopped or self._stage_latch.stopped:
            which = ' and '.join(n for n, latch in (('cylinders', self._cyl_latch), ('stage', self._stage_latch))
                                 if latch.stopped)
            return DiagnosticStatus.WARN, f'stopped (latched): {which}, until */enable'
        if self.sim.timed_out:
            return DiagnosticStatus.WARN, 'command timeout: holding'
        if bad:
            return DiagnosticStatus.WARN, f'{bad} bad command(s) so far'
        return DiagnosticStatus.OK, 'ok'

    # -- inputs -------------------------------------------------------------------------------
    def _on_command(self, msg: CylinderCommand) -> None:
        if self.sim is None or not self.active:
            self._input_counts['ignored_inactive'] += 1
            return
        if not self._cyl_latch.admit():
            self._input_counts['refused_stopped'] += 1
            self.node.get_logger().warning('cylinders/command refused: stopped (latched) until cylinders/enable',
                                           throttle_duration_sec=1.0)
            return
        res = self.sim.command(msg.position)
        if not res.accepted or res.reason:
            self.node.get_logger().warning(f'cylinders/command: {res.reason}', throttle_duration_sec=2.0)

    def _stop_cylinders_now(self) -> tuple[bool, str]:
        """``cylinders/stop`` (the latch is already set): every simulated Jrk off now."""
        if self.sim is None:
            return False, 'not configured'
        self.sim.stop_cylinders()
        return True, 'all cylinder motors off'

    def _stop_stage_now(self) -> tuple[bool, str]:
        """``stage/stop`` (the latch is already set): the stage motor off now, the goal ended."""
        if self.sim is None:
            return False, 'not configured'
        self.sim.stop_stage()
        self._finish_goal(False, 'stopped (stage/stop)')
        return True, 'stage motor off'

    # -- stage/rotate -------------------------------------------------------------------------
    def _refusal(self, angle: float) -> str:
        """Why a stage/rotate goal of ``angle`` (rad) cannot run now ('' if it can)."""
        if not self.active or self.sim is None:
            return 'not active'
        if self._stage_latch.stopped:
            return 'stopped: stage/stop is latched until stage/enable'
        if not math.isfinite(angle):
            return f'non-finite angle {angle}'
        lo, hi = self.scene.stage.min_angle, self.scene.stage.max_angle
        if not lo <= angle <= hi:
            return (f'angle {angle:.6g} rad outside [min_angle, max_angle] = [{lo:.6g}, {hi:.6g}] rad '
                    '(the tubing through the stage must not wind up)')
        return ''

    def _execute_rotate(self, goal_handle) -> RotateStage.Result | Future:
        """Start the turn; the future of its result, completed by :meth:`_finish_goal` (the
        simulator reached the angle, a cancel, a new goal, a stop). One that cannot run: aborted,
        its result at once."""
        why = self._refusal(goal_handle.request.angle)
        if why:
            self._input_counts['goals_refused'] += 1
            self.node.get_logger().warning(f'stage/rotate goal refused: {why}')
            goal_handle.abort()
            return RotateStage.Result(success=False, message=why,
                                      angle=float(self.sim.stage.angle) if self.sim else math.nan)
        self._finish_goal(False, 'preempted by a new goal')
        done = Future()
        self._goal = (goal_handle, done)
        self.sim.rotate_stage(goal_handle.request.angle)
        return done

    def _update_goal(self) -> None:
        if self._goal is None:
            return
        gh, _ = self._goal
        st = self.sim.stage
        if gh.is_cancel_requested:
            st.set_target(st.angle)
            self._finish_goal(False, 'canceled')
            return
        gh.publish_feedback(RotateStage.Feedback(angle=float(st.angle)))
        if not st.moving:
            self._finish_goal(True, 'reached')

    def _finish_goal(self, success: bool, message: str) -> None:
        """End the running ``stage/rotate`` goal, if any: its terminal state, then its result."""
        if self._goal is None:
            return
        gh, fut = self._goal
        self._goal = None
        r = RotateStage.Result(success=success, message=message,
                               angle=float(self.sim.stage.angle) if self.sim else math.nan)
        end_goal(gh, success)
        fut.set_result(r)


class ExternalActuators(ActuatorBackend):
    """Pistons from ``cylinders/state`` (``position``, m; NaN = keep the last one) and γ from
    ``stage/state`` (``angle``, rad), as the real drivers measure them against the emulators.

    The drivers own the motors, the stops and ``stage/rotate``; this back-end publishes nothing.
    Its counters start again at every configure.
    """

    wall_clock = True
    description = ' (actuators external)'

    def __init__(self) -> None:
        super().__init__()
        self._counts = {'cylinder_states': 0, 'stage_states': 0, 'refused_cylinder_states': 0}

    def configure(self, node, sim, scene, qos) -> list:
        super().configure(node, sim, scene, qos)
        self._counts = dict.fromkeys(self._counts, 0)
        return [node.create_subscription(CylinderState, 'cylinders/state', self._on_cylinder_state, qos),
                node.create_subscription(StageState, 'stage/state', self._on_stage_state, qos)]

    def counts(self) -> dict:
        return dict(self._counts)

    def status(self) -> tuple[int, str]:
        bad = self._counts['refused_cylinder_states']
        if not self._counts['cylinder_states']:
            return DiagnosticStatus.WARN, 'actuators external: no cylinders/state yet'
        if bad:
            return DiagnosticStatus.WARN, f'{bad} cylinders/state message(s) refused'
        return DiagnosticStatus.OK, 'actuators external: pistons from cylinders/state'

    def _on_cylinder_state(self, msg: CylinderState) -> None:
        """The measured piston displacements (NaN = keep the last)."""
        if self.sim is None or not self.active:
            return
        if self.sim.set_actuators(pistons=msg.position):
            self._counts['cylinder_states'] += 1
        else:
            self._counts['refused_cylinder_states'] += 1
            self.node.get_logger().warning(f'cylinders/state: expected {self.sim.spec.n_channels} positions, '
                                           f'got {len(msg.position)}', throttle_duration_sec=2.0)

    def _on_stage_state(self, msg: StageState) -> None:
        """The measured stage angle γ."""
        if self.sim is None or not self.active:
            return
        self.sim.set_actuators(gamma=float(msg.angle))
        self._counts['stage_states'] += 1


#: ``actuators`` parameter value -> back-end class
BACKENDS: dict[str, type[ActuatorBackend]] = {'internal': InternalActuators, 'external': ExternalActuators}
