"""softarm_ros.lifecycle.ManagedNode: refused transitions, errors that end safe, autostart."""
from __future__ import annotations

import rclpy
from rclpy.lifecycle import TransitionCallbackReturn

from softarm_ros.lifecycle import ManagedNode


class _Toy(ManagedNode):
    def __init__(self, fail_activate=False, **kw):
        self.calls: list[str] = []
        self.fail_activate = fail_activate
        super().__init__('toy', **kw)
        self.start_autostart()

    def on_configure(self, state):
        self.calls.append('configure')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        self.calls.append('activate')
        if self.fail_activate:
            raise RuntimeError('motor driver said no')
        return super().on_activate(state)

    def make_safe(self):
        self.calls.append('make_safe')

    def release(self):
        self.calls.append('release')


def test_an_invalid_transition_is_refused_and_the_state_kept(rclpy_context):
    node = _Toy(context=rclpy_context)
    try:
        assert node.trigger_activate() == TransitionCallbackReturn.FAILURE    # unconfigured
        assert node.state_label == 'unconfigured' and node.calls == []
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE   # already inactive
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert node.trigger_cleanup() == TransitionCallbackReturn.FAILURE     # active
        assert node.state_label == 'active'
        assert node.trigger_shutdown() == TransitionCallbackReturn.SUCCESS
        assert node.state_label == 'finalized'
        assert node.trigger_shutdown() == TransitionCallbackReturn.FAILURE    # rclpy raised here
    finally:
        node.destroy_node()


def test_an_exception_in_a_transition_is_logged_and_ends_safe(rclpy_context, capfd):
    node = _Toy(fail_activate=True, context=rclpy_context)
    try:
        node.trigger_configure()
        assert node.trigger_activate() == TransitionCallbackReturn.ERROR
        # on_error: the hardware made safe and released, the node back to unconfigured
        assert node.calls == ['configure', 'activate', 'make_safe', 'release']
        assert node.state_label == 'unconfigured'
        err = capfd.readouterr().err
        assert 'on_activate raised' in err and 'motor driver said no' in err
        assert 'hardware made safe' in err
    finally:
        node.destroy_node()
    assert node.calls[-2:] == ['make_safe', 'release']      # destroy_node too


def test_autostart_configures_and_activates_and_a_failure_is_a_startup_error(rclpy_context):
    from rclpy.parameter import Parameter

    ok = _Toy(context=rclpy_context, parameter_overrides=[Parameter('autostart', value=True)])
    bad = _Toy(fail_activate=True, context=rclpy_context,
               parameter_overrides=[Parameter('autostart', value=True)])
    ex = rclpy.executors.SingleThreadedExecutor(context=rclpy_context)
    ex.add_node(ok)
    ex.add_node(bad)
    try:
        for _ in range(20):
            ex.spin_once(timeout_sec=0.05)
            if ok.state_label == 'active' and bad.startup_error:
                break
        assert ok.state_label == 'active' and ok.startup_error is None
        assert bad.startup_error == 'activate failed' and bad.state_label == 'unconfigured'
    finally:
        ex.shutdown()
        ok.destroy_node()
        bad.destroy_node()


def test_deactivate_makes_safe_and_cleanup_releases_by_default(rclpy_context):
    node = _Toy(context=rclpy_context)
    try:
        node.trigger_configure()
        node.trigger_activate()
        assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        assert node.calls == ['configure', 'activate', 'make_safe'] and node.state_label == 'inactive'
        assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        assert node.calls[-1] == 'release' and node.state_label == 'unconfigured'
    finally:
        node.destroy_node()
