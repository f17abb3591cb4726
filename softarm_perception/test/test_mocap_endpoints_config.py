"""``mocap_endpoints``' configuration: the automatic ``local_address``, parameter ranges, and a
configure that fails under ``autostart`` ending the process (the installed executable).

A remote Motive is played by ``203.0.113.10`` (TEST-NET-3, RFC 5737: routed by the default route,
owned by nobody): the node's NAT_CONNECT datagrams leave through the real interface and nothing
answers, which is all these tests need.
"""
from __future__ import annotations

import ipaddress
import re
import socket
import subprocess
import time

import pytest

REMOTE = '203.0.113.10'


def _routed_address(host: str) -> str | None:
    """This host's source address towards ``host``, or None without a route."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect((host, 1510))
        except OSError:
            return None
        return s.getsockname()[0]


needs_route = pytest.mark.skipif(_routed_address(REMOTE) is None or
                                 ipaddress.ip_address(_routed_address(REMOTE)).is_loopback,
                                 reason='no route from a non-loopback interface to TEST-NET-3 here')


def _node(graph, *params):
    from rclpy.parameter import Parameter

    from softarm_perception.mocap_endpoints import make_node

    return graph.add(make_node(context=graph.context, parameter_overrides=[Parameter(k, value=v) for k, v in params]))


# --- local_address -----------------------------------------------------------------------------

def test_automatic_local_address_is_loopback_for_a_loopback_server():
    from softarm_perception.mocap_endpoints import resolve_local_address

    assert resolve_local_address('127.0.0.1', '', 1510) == '127.0.0.1'
    assert resolve_local_address('localhost', '', 1510) == '127.0.0.1'
    assert resolve_local_address('127.0.0.1', '127.0.0.1', 1510) == '127.0.0.1'   # explicit: kept


@needs_route
def test_automatic_local_address_is_the_routed_interface_for_a_remote_server():
    from softarm_perception.mocap_endpoints import resolve_local_address

    got = resolve_local_address(REMOTE, '', 1510)
    assert got == _routed_address(REMOTE) and not ipaddress.ip_address(got).is_loopback


@pytest.mark.parametrize('bad, why', [(('',), 'server_address is empty'),
                                      (('no.such.host.invalid',), 'does not resolve'),
                                      ((REMOTE, '127.0.0.1'), 'loopback'),
                                      ((REMOTE, 'localhost'), 'loopback')])
def test_unusable_addresses_are_refused_with_a_reason(bad, why):
    from softarm_perception.mocap_endpoints import resolve_local_address

    server, local = (bad + ('',))[:2]
    with pytest.raises(ValueError, match=why):
        resolve_local_address(server, local, 1510)


@needs_route
def test_remote_server_is_reached_from_the_routed_interface_not_loopback(graph):
    """A command socket bound to 127.0.0.1 would make every send to a remote Motive fail with
    EINVAL while /diagnostics said only 'no answer': the socket is on the routed interface and
    the NAT_CONNECT datagrams leave (nobody answers at TEST-NET-3: still 'no answer')."""
    node = _node(graph, ('server_address', REMOTE), ('connection_type', 'unicast'), ('stream_timeout', 60.0))
    graph.spin_until(lambda: node._client is not None, 5, 'configure')
    graph.spin_for(1.3)                       # >= 2 NAT_CONNECT attempts (1 s apart)
    client = node._client
    assert client._cmd.getsockname()[0] == _routed_address(REMOTE)
    assert client.counts['send_errors'] == 0, node._event_log
    status = node.diagnostics()
    d = {kv.key: kv.value for kv in status.values}
    assert d['local_address'] == _routed_address(REMOTE) and d['send_errors'] == '0'
    assert status.level == b'\x02' and status.message == 'no answer from the NatNet server'


def test_failing_sends_are_named_on_diagnostics(graph):
    """Sends that fail are this side's fault, not a silent server: /diagnostics says so."""
    from softarm_perception.natnet_client import ClientConfig, NatNetClient

    node = _node(graph, ('autostart', False))
    node.trigger_configure()
    # swap in a client whose sends fail for sure: port 0 is refused by sendto (EINVAL)
    node._client.stop()
    node._client = NatNetClient(ClientConfig(server_address='127.0.0.1', command_port=0), lambda f, t: None,
                                node._on_event)
    node._client.start()
    graph.spin_until(lambda: node._client.counts['send_errors'] >= 1, 5, 'a failed send')
    status = node.diagnostics()
    assert status.level == b'\x02' and 'sends from 127.0.0.1 failed' in status.message


def test_explicit_loopback_with_a_remote_server_fails_configure(graph):
    node = _node(graph, ('server_address', REMOTE), ('local_address', '127.0.0.1'))
    graph.spin_until(lambda: node.startup_error is not None, 5, 'the autostart configure to fail')
    assert 'local_address 127.0.0.1 is loopback' in node.startup_error
    assert node._client is None and node.config is None


# --- ranges ------------------------------------------------------------------------------------

@pytest.mark.parametrize('name, value', [('command_port', 70000), ('command_port', -1), ('command_port', 0),
                                         ('data_port', 65536), ('data_port', -5),
                                         ('max_packet_size', 0), ('max_packet_size', -1),
                                         ('max_packet_size', 70000),
                                         ('diagnostics_period', 0.0), ('diagnostics_period', -1.0),
                                         ('stream_timeout', 0.0), ('pose_timeout', -0.1)])
def test_parameters_outside_their_range_are_refused_when_the_node_is_made(rclpy_context, name, value):
    from rclpy.exceptions import InvalidParameterValueException
    from rclpy.parameter import Parameter

    from softarm_perception.mocap_endpoints import make_node

    with pytest.raises(InvalidParameterValueException, match=name):
        make_node(context=rclpy_context, parameter_overrides=[Parameter(name, value=value)])


def test_range_check_on_configure():
    from softarm_perception.mocap_endpoints import MocapParams
    from softarm_ros.params import check_range, ranges

    bounds = ranges(MocapParams)
    assert set(bounds) == {'command_port', 'data_port', 'max_packet_size', 'max_latency', 'stream_timeout',
                           'pose_timeout', 'diagnostics_period'}
    for name, (lo, hi) in bounds.items():
        check_range(name, lo, (lo, hi))
        check_range(name, hi, (lo, hi))
        for bad in (lo - 1, hi + 1, float('nan'), 'x'):
            with pytest.raises(ValueError, match=f'{name} must be in'):
                check_range(name, bad, (lo, hi))


def test_edge_values_are_accepted(graph):
    node = _node(graph, ('autostart', False), ('data_port', 0), ('command_port', 65535), ('max_packet_size', 1),
                 ('diagnostics_period', 0.01))
    from rclpy.lifecycle import TransitionCallbackReturn

    assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS


# --- the process -------------------------------------------------------------------------------

def _run_until_exit(processes, executable, *args, timeout=20.0):
    proc = processes.start([str(executable('softarm_perception', 'mocap_endpoints')), '--ros-args', *args],
                           name='mocap_endpoints')
    try:
        rc = proc.popen.wait(timeout)
    except subprocess.TimeoutExpired:
        raise AssertionError(f'still running after {timeout} s:\n{proc.output()[-3000:]}') from None
    return rc, proc.output()


def _error_lines(out: str) -> list[str]:
    return [ln for ln in out.splitlines() if re.search(r'ERROR|Traceback|Error:', ln)]


@pytest.mark.parametrize('args, what', [
    (('-p', f'server_address:={REMOTE}', '-p', 'local_address:=127.0.0.1'), 'local_address 127.0.0.1 is loopback'),
    (('-p', 'base_calibration:=/nonexistent/calibration.yaml'), 'configure: [Errno 2] No such file'),
    (('-p', 'command_port:=70000'), 'command_port'),
    (('-p', 'diagnostics_period:=0.0'), 'diagnostics_period'),
])
def test_process_exits_2_with_one_error_line_when_it_cannot_start(processes, executable, args, what):
    rc, out = _run_until_exit(processes, executable, *args)
    errors = _error_lines(out)
    assert rc == 2, out
    assert len(errors) == 1 and what in errors[0], out


def test_process_that_configures_keeps_running(processes, executable, natnet_endpoint):
    """The positive control: loopback defaults, no server: configured, up, 'no answer'."""
    proc = processes.start([str(executable('softarm_perception', 'mocap_endpoints')), '--ros-args',
                            *natnet_endpoint.server_args()], name='mocap_endpoints')
    time.sleep(4.0)
    assert proc.popen.poll() is None, proc.output()
    assert not _error_lines(proc.output()), proc.output()
    assert processes.stop(proc) == 0, proc.output()
