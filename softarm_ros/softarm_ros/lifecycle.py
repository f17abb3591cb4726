"""The lifecycle behaviour every softarm lifecycle node shares (drivers, motion capture, simulator).

rclpy's ``LifecycleNode`` has three gaps that are safety problems on hardware:

* a ``change_state`` request for a transition that does not leave the current state (e.g.
  ``configure`` to an active node, as a lifecycle manager may send) raises
  ``RCLError: Transition is not registered`` out of the service callback, and the executor, and
  the process, end; here it is answered ``success = false`` and logged with the current state;
* an exception inside a transition callback is swallowed without a word (the transition becomes
  ``ERROR``); here it is logged with its traceback;
* after that error rclpy's default ``on_error`` returns the node to *unconfigured* with its
  motors as they were; here ``on_error`` (and ``on_shutdown``, and ``destroy_node``) call the
  node's :meth:`ManagedNode.make_safe` (motors off) and :meth:`ManagedNode.release` (ports,
  threads, publishers), and say so.

Plus the ``autostart`` parameter (configure and activate on start; a failure sets
:attr:`ManagedNode.startup_error`, which makes :func:`softarm_ros.node.run` end the process with
status 2 rather than leave a node up that serves nothing).
"""
from __future__ import annotations

import traceback
from typing import Callable

import lifecycle_msgs.msg
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

__all__ = ['ManagedNode', 'TransitionCallbackReturn', 'LifecycleState']

_T = lifecycle_msgs.msg.Transition


class ManagedNode(LifecycleNode):
    """A ``LifecycleNode`` that never dies of a lifecycle request and ends its errors safe.

    Subclasses override ``on_configure`` / ``on_activate`` and two hooks, both idempotent and
    callable in any state:

    * :meth:`make_safe`: put the hardware in its safe state now (motors off, stage de-energized);
    * :meth:`release`: free what configure made (threads, ports, publishers, timers).

    ``on_deactivate`` calls :meth:`make_safe` (then rclpy's, which deactivates the lifecycle
    publishers) and ``on_cleanup`` calls :meth:`release`; a node that does more overrides them.

    Call :meth:`configure_failed` to fail ``on_configure`` with a reason, and
    :meth:`start_autostart` at the end of ``__init__`` (after every parameter is declared).

    :param node_name: the node's name.
    :param autostart: the ``autostart`` parameter's default.
    :param kwargs: passed to :class:`rclpy.lifecycle.LifecycleNode` (``context``,
        ``parameter_overrides``, ...).
    """

    def __init__(self, node_name: str, *, autostart: bool = False, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self.declare_parameter('autostart', autostart, ParameterDescriptor(
            description='configure and activate on start', read_only=True))
        #: why the last configure failed (None after a success)
        self.configure_error: str | None = None
        #: set when autostart's configure or activate failed: run() then ends the process (2)
        self.startup_error: str | None = None
        self._autostarting = False
        self._autostart_timer = None
        # rclpy registered the bound on_* methods: log what they raise instead of dropping it
        self._callbacks = {sid: self._logged(cb) for sid, cb in self._callbacks.items()}
        self._service_change_state.callback = self._on_change_state_request

    # -- hooks ------------------------------------------------------------------------------
    def make_safe(self) -> None:
        """Put the hardware in its safe state now (default: nothing to do)."""

    def release(self) -> None:
        """Free what ``on_configure`` made (default: nothing)."""

    # -- transitions ------------------------------------------------------------------------
    @property
    def state_label(self) -> str:
        """The current lifecycle state, e.g. ``'active'``."""
        return self._state_machine.current_state[1]

    def transition_allowed(self, transition_id: int) -> bool:
        """Whether ``transition_id`` leaves the current state."""
        return any(t[0] == transition_id for t in self._state_machine.available_transitions)

    def _refuse(self, what: str) -> TransitionCallbackReturn:
        allowed = ', '.join(sorted({t[1] for t in self._state_machine.available_transitions})) or 'none'
        self.get_logger().warning(f'lifecycle: {what} refused in state {self.state_label!r} '
                                  f'(transitions from it: {allowed})')
        return TransitionCallbackReturn.FAILURE

    def _change(self, transition_id: int, what: str) -> TransitionCallbackReturn:
        if not self.transition_allowed(transition_id):
            return self._refuse(what)
        # rclpy's private __change_state runs the transition and its callbacks; only its check
        # of the transition's validity is missing, which is done above
        return self._LifecycleNodeMixin__change_state(transition_id)

    def trigger_configure(self) -> TransitionCallbackReturn:
        return self._change(_T.TRANSITION_CONFIGURE, 'configure')

    def trigger_activate(self) -> TransitionCallbackReturn:
        return self._change(_T.TRANSITION_ACTIVATE, 'activate')

    def trigger_deactivate(self) -> TransitionCallbackReturn:
        return self._change(_T.TRANSITION_DEACTIVATE, 'deactivate')

    def trigger_cleanup(self) -> TransitionCallbackReturn:
        return self._change(_T.TRANSITION_CLEANUP, 'cleanup')

    def trigger_shutdown(self) -> TransitionCallbackReturn:
        for tid in (_T.TRANSITION_UNCONFIGURED_SHUTDOWN, _T.TRANSITION_INACTIVE_SHUTDOWN,
                    _T.TRANSITION_ACTIVE_SHUTDOWN):
            if self.transition_allowed(tid):
                return self._change(tid, 'shutdown')
        return self._refuse('shutdown')

    def _on_change_state_request(self, req, resp):
        tid, what = req.transition.id, req.transition.label or f'transition {req.transition.id}'
        if req.transition.label:
            match = [t[0] for t in self._state_machine.available_transitions if t[1] == req.transition.label]
            if not match:
                self._refuse(f"change_state '{req.transition.label}'")
                resp.success = False
                return resp
            tid = match[0]
        resp.success = self._change(tid, f'change_state {what}') == TransitionCallbackReturn.SUCCESS
        return resp

    def _logged(self, callback: Callable[[LifecycleState], TransitionCallbackReturn]):
        def run(state: LifecycleState) -> TransitionCallbackReturn:
            try:
                return callback(state)
            except Exception:  # noqa: BLE001 - rclpy would swallow it: say what failed
                self.get_logger().error(f'lifecycle: {callback.__name__} raised; the transition fails:\n'
                                        + traceback.format_exc().rstrip())
                return TransitionCallbackReturn.ERROR
        return run

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Motors off (:meth:`make_safe`), lifecycle publishers deactivated."""
        self.make_safe()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Free what configure made (:meth:`release`)."""
        self.release()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition failed with an error: motors safe, resources freed, back to unconfigured."""
        self._safe_and_released('error processing')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._safe_and_released(None)
        return TransitionCallbackReturn.SUCCESS

    def _safe_and_released(self, why: str | None) -> None:
        for hook in (self.make_safe, self.release):
            try:
                hook()
            except Exception:  # noqa: BLE001 - the other hook must still run
                self.get_logger().error(f'lifecycle: {hook.__name__} raised:\n' + traceback.format_exc().rstrip())
        if why:
            self.get_logger().error(f'lifecycle: {why}: hardware made safe and released; now unconfigured')

    def destroy_node(self) -> None:
        self._safe_and_released(None)
        super().destroy_node()

    # -- autostart --------------------------------------------------------------------------
    def start_autostart(self) -> None:
        """With ``autostart`` true, configure and activate once the executor spins."""
        if self.get_parameter('autostart').value:
            # steady: a simulated /clock that has not started must not hold the start back
            self._autostart_timer = self.create_timer(0.0, self._autostart,
                                                      clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _autostart(self) -> None:
        self._autostart_timer.cancel()
        self.destroy_timer(self._autostart_timer)
        self._autostart_timer = None
        self._autostarting = True
        try:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                self.startup_error = self.configure_error or 'configure failed'
                return
        finally:
            self._autostarting = False
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            self.startup_error = 'activate failed'
            self.get_logger().error('autostart: activate failed; exiting')

    def configure_failed(self, msg: str) -> TransitionCallbackReturn:
        """Fail ``on_configure`` with reason ``msg`` (logged once; kept in :attr:`configure_error`)."""
        self.configure_error = msg
        self.get_logger().error(f'configure: {msg}' + ('; autostart: exiting' if self._autostarting else ''))
        return TransitionCallbackReturn.FAILURE
