"""softarm_bringup: modes from YAML, both ways of running, clean shutdown, clear errors."""
import os
import re
import signal
import time
from pathlib import Path

import pytest
import yaml

from softarm_control.bringup import BringupError, GraphConfig, parse_param_override


def test_config_modes_resolve_and_overrides_apply():
    cfg = GraphConfig.load(None, 'sim', scene='kinematic', overrides={'configuration_controller': {'rate': 60.0}})
    assert [n.spec for n in cfg.nodes][0] == 'softarm_sim/sim_hardware'
    assert cfg.parameters['/**']['ros__parameters']['use_sim_time'] is True
    assert cfg.parameters['sim_hardware']['ros__parameters']['scene'] == 'kinematic'
    assert cfg.parameters['configuration_controller']['ros__parameters']['rate'] == 60.0
    hw = GraphConfig.load(None, 'hardware')
    assert hw.parameters['/**']['ros__parameters']['use_sim_time'] is False
    assert {'softarm_drivers/jrk_driver', 'softarm_drivers/rotary_stage'} <= {n.spec for n in hw.nodes}


def test_bad_configs_name_the_problem(tmp_path):
    with pytest.raises(BringupError, match="unknown mode 'moon'"):
        GraphConfig.load(None, 'moon')
    bad = tmp_path / 'b.yaml'
    bad.write_text(yaml.safe_dump({'modes': {'sim': {'nodes': ['softarm_sim/no_such_exe']}}}))
    with pytest.raises(BringupError, match="has no executable 'no_such_exe'"):
        GraphConfig.load(bad, 'sim')
    bad.write_text('modes: [1, 2')
    with pytest.raises(BringupError, match='config'):
        GraphConfig.load(bad, 'sim')
    with pytest.raises(BringupError, match='NODE.NAME:=VALUE'):
        parse_param_override('rate=3')
    assert parse_param_override('sim_hardware.rate:=120.0') == ('sim_hardware', 'rate', 120.0)
    with pytest.raises(BringupError, match="mode 'hardware' has no node 'jrk_drivr'.*jrk_driver"):
        GraphConfig.load(None, 'hardware', overrides={'jrk_drivr': {'port': '/dev/ttyUSB0'}})
    all_nodes = GraphConfig.load(None, 'sim', overrides={'/**': {'autostart': False}})
    assert all_nodes.parameters['/**']['ros__parameters']['autostart'] is False


def test_cli_rejects_unknown_mode_config_at_once(processes, executable, tmp_path):
    bad = tmp_path / 'b.yaml'
    bad.write_text('parameters: {}\n')
    proc = processes.start([str(executable('softarm_control', 'softarm_bringup')), '--config', str(bad)])
    assert proc.popen.wait(30) == 2
    assert 'needs a mapping "modes"' in proc.output()


@pytest.mark.system
@pytest.mark.parametrize('composed', [True, False], ids=['composed', 'processes'])
def test_a_driver_that_cannot_start_ends_the_graph(processes, executable, composed):
    # a bad protocol fails jrk_driver's configure (and, without hardware here, rotary_stage finds
    # no /dev/ttyACM1): a graph whose drivers serve no cylinders/stop must not look alive; the
    # first driver to give up ends it, with its reason on the terminal
    cmd = [str(executable('softarm_control', 'softarm_bringup')), '--mode', 'hardware',
           '--param', 'jrk_driver.protocol:=G2'] + ([] if composed else ['--processes'])
    proc = processes.start(cmd)
    assert proc.popen.wait(60) != 0, proc.output()
    assert re.search(r"protocol must be 'g2' or 'legacy'|cannot open /dev/ttyACM1", proc.output()), proc.output()


def _live_node_names(cfg):
    return {n.executable for n in cfg.nodes if n.is_composable()}


@pytest.mark.system
@pytest.mark.parametrize('processes_mode', [True, False], ids=['processes', 'composed'])
def test_bringup_starts_the_sim_graph_and_stops_cleanly_on_sigint(processes, executable, rclpy_context,
                                                                   processes_mode, tmp_path):
    import rclpy

    cfg = GraphConfig.load(None, 'sim', scene='kinematic')
    cmd = [str(executable('softarm_control', 'softarm_bringup')), '--scene', 'kinematic', '--log-dir', str(tmp_path)]
    if processes_mode:
        cmd.append('--processes')
    bringup = processes.start(cmd, name='bringup')
    bringup.wait_for_output(r'mode sim:', timeout=30)
    expected = _live_node_names(cfg)
    node = rclpy.create_node('bringup_probe', context=rclpy_context)
    try:
        deadline = time.monotonic() + 40
        while not expected <= set(node.get_node_names()) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert expected <= set(node.get_node_names()), (expected, node.get_node_names(), bringup.output())
    finally:
        node.destroy_node()
    pids = [int(p) for p in re.findall(r'\(pid (\d+)\)', bringup.output())]
    os.killpg(bringup.popen.pid, signal.SIGINT)
    assert bringup.popen.wait(30) == 0, bringup.output()
    for pid in pids:  # no orphans: every child the bringup started is gone
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_an_emulator_that_never_serves_its_link_fails_the_start_cleanly(ros_domain, tmp_path):
    from softarm_control.bringup import launch_graph

    cfg = tmp_path / 'c.yaml'
    cfg.write_text(yaml.safe_dump({'modes': {'emulated': {'nodes': [
        {'node': 'softarm_sim/jrk_emulator', 'args': ['--link', '{run_dir}/jrk0', '--no-such-option']},
        'softarm_drivers/jrk_driver']}}}))
    with pytest.raises(BringupError, match=r'did not serve .*jrk0'):
        with launch_graph('emulated', config=cfg, log_dir=tmp_path / 'run'):
            pass
    assert not (tmp_path / 'run' / 'jrk_driver.log').exists()  # the driver was never started


# --- the ROS network a graph runs on ----------------------------------------------------------

def test_private_modes_pick_a_free_domain_and_localhost_unless_set(tmp_path, monkeypatch):
    """ROS's defaults (domain 0, the whole subnet) let anyone on the LAN command the arm: sim and
    emulated fill in what the user left unset, each run its own domain, outside the tests' 1..101."""
    from softarm_control.bringup import RUN_DOMAINS, ros_network

    monkeypatch.setenv('SOFTARM_DOMAIN_LOCK_DIR', str(tmp_path))
    env1, env2 = {}, {'ROS_LOCALHOST_ONLY': '0'}
    a = ros_network('sim', env1)
    b = ros_network('emulated', env2)
    try:
        assert a.domain_id in RUN_DOMAINS and b.domain_id in RUN_DOMAINS and a.domain_id != b.domain_id
        assert not set(RUN_DOMAINS) & set(range(1, 102))
        for net, env in ((a, env1), (b, env2)):
            assert net.discovery_range == 'LOCALHOST' and net.picked == ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')
            assert env['ROS_DOMAIN_ID'] == str(net.domain_id) and env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
            assert net.export_line() == (f'export ROS_DOMAIN_ID={net.domain_id} '
                                         'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST')
            assert net.warnings() == []
    finally:
        a.release()
        b.release()
    mine = {'ROS_DOMAIN_ID': '42', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'subnet', 'ROS_STATIC_PEERS': '10.0.0.7'}
    kept = ros_network('sim', mine)
    assert (kept.domain_id, kept.discovery_range, kept.picked) == (42, 'SUBNET', ())
    assert mine['ROS_DOMAIN_ID'] == '42' and mine['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'subnet'
    assert kept.export_line().endswith("ROS_STATIC_PEERS='10.0.0.7'") and len(kept.warnings()) == 1
    only_range = {'ROS_DOMAIN_ID': '7'}
    assert ros_network('sim', only_range).picked == ('ROS_AUTOMATIC_DISCOVERY_RANGE',)
    assert only_range == {'ROS_DOMAIN_ID': '7', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}


def test_hardware_keeps_the_environment_and_says_what_is_open():
    from softarm_control.bringup import ros_network

    env = {}
    net = ros_network('hardware', env)
    assert env == {} and (net.domain_id, net.discovery_range, net.picked) == (0, 'SUBNET', ())
    assert [w.split(' ')[0] for w in net.warnings()] == ['ROS_DOMAIN_ID', 'discovery']
    lab = ros_network('hardware', {'ROS_DOMAIN_ID': '17', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'})
    assert (lab.domain_id, lab.discovery_range, lab.warnings()) == (17, 'LOCALHOST', [])
    assert ros_network('hardware', {'ROS_LOCALHOST_ONLY': '1'}).discovery_range == 'LOCALHOST'
    for bad in ({'ROS_DOMAIN_ID': 'x'}, {'ROS_DOMAIN_ID': '233'}, {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LAN'}):
        with pytest.raises(BringupError, match='ROS_'):
            ros_network('sim', dict(bad))


def _unset_network(cmd):
    """``cmd`` run without the test's ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE (as a user's shell)."""
    return ['env', '-u', 'ROS_DOMAIN_ID', '-u', 'ROS_AUTOMATIC_DISCOVERY_RANGE', '-u', 'ROS_LOCALHOST_ONLY', *cmd]


def _export_line(proc):
    m = proc.wait_for_output(r'(?m)^export ROS_DOMAIN_ID=(\d+) ROS_AUTOMATIC_DISCOVERY_RANGE=(\w+)$', timeout=30)
    return int(m.group(1)), m.group(2)


@pytest.mark.system
def test_sim_bringup_without_a_domain_runs_on_its_own_and_says_how_to_join(processes, executable, wait, tmp_path):
    import rclpy
    from rclpy.context import Context

    from softarm_control.bringup import RUN_DOMAINS

    cfg = tmp_path / 'c.yaml'
    cfg.write_text(yaml.safe_dump({'modes': {'sim': {'use_sim_time': True, 'nodes': [
        'softarm_sim/sim_hardware', 'softarm_perception/state_estimator']}},
        'parameters': {'/**': {'ros__parameters': {'autostart': True}}}}))
    bringup = processes.start(_unset_network([str(executable('softarm_control', 'softarm_bringup')),
                                              '--config', str(cfg), '--scene', 'kinematic', '--processes',
                                              '--log-dir', str(tmp_path / 'graph')]), name='bringup')
    domain, discovery = _export_line(bringup)
    assert domain in RUN_DOMAINS and discovery == 'LOCALHOST', bringup.output()
    assert 'WARNING' not in bringup.output()
    # another shell that pasted the line sees the graph; the test's own domain does not
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)         # (and LOCALHOST, as in this test's environment)
    node = rclpy.create_node('joined', context=ctx)
    try:
        wait(lambda: {'sim_hardware', 'state_estimator'} <= set(node.get_node_names()), 40,
             what=f'the graph seen from its printed domain:\n{bringup.output()}')
    finally:
        node.destroy_node()
        ctx.try_shutdown()
    assert processes.stop(bringup) == 0, bringup.output()


@pytest.mark.system
def test_bringup_keeps_a_network_the_user_set_and_hardware_warns_on_defaults(processes, executable, ros_domain,
                                                                            tmp_path):
    cfg = tmp_path / 'c.yaml'
    cfg.write_text(yaml.safe_dump({'modes': {m: {'nodes': ['softarm_perception/state_estimator']}
                                             for m in ('sim', 'hardware')}}))
    exe = str(executable('softarm_control', 'softarm_bringup'))
    sim = processes.start([exe, '--config', str(cfg), '--mode', 'sim'], name='sim')
    assert _export_line(sim) == (ros_domain, 'LOCALHOST'), sim.output()
    assert processes.stop(sim) == 0
    # hardware on domain 0: said, and warned about (localhost here, so that nothing leaves this host)
    hw = processes.start(['env', '-u', 'ROS_DOMAIN_ID', exe, '--config', str(cfg), '--mode', 'hardware'],
                         name='hardware')
    assert _export_line(hw) == (0, 'LOCALHOST'), hw.output()
    hw.wait_for_output(r'WARNING: ROS_DOMAIN_ID is 0', timeout=10)
    assert 'discovery range' not in hw.output()
    assert processes.stop(hw) == 0


def test_launch_graph_picks_the_network_for_its_block_and_a_context_made_after_joins_it(tmp_path, monkeypatch, wait):
    """What softarm_experiment and the benches do: ros_network before their own context, then
    launch_graph's children on the same domain; without one set, launch_graph picks it for the block."""
    import rclpy
    from rclpy.context import Context

    from softarm_control.bringup import launch_graph

    monkeypatch.delenv('ROS_DOMAIN_ID', raising=False)
    monkeypatch.delenv('ROS_AUTOMATIC_DISCOVERY_RANGE', raising=False)
    monkeypatch.delenv('ROS_LOCALHOST_ONLY', raising=False)
    with launch_graph('sim', nodes=['softarm_perception/state_estimator'], log_dir=tmp_path / 'run'):
        domain = int(os.environ.get('ROS_DOMAIN_ID', '0'))
        assert domain != 0 and os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST'
        from softarm_control.bringup import RUN_DOMAINS

        assert domain in RUN_DOMAINS
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain)
        node = rclpy.create_node('caller', context=ctx)
        try:
            wait(lambda: 'state_estimator' in node.get_node_names(), 30, what='the graph from the picked domain')
        finally:
            node.destroy_node()
            ctx.try_shutdown()
    assert 'ROS_DOMAIN_ID' not in os.environ and 'ROS_AUTOMATIC_DISCOVERY_RANGE' not in os.environ


def _udp_bind_addresses(pid: int) -> set[str]:
    """Local IPv4 addresses of the UDP sockets process ``pid`` holds (``/proc``)."""
    import ipaddress

    inodes = set()
    for fd in Path(f'/proc/{pid}/fd').iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith('socket:['):
            inodes.add(target[8:-1])
    out = set()
    for line in Path(f'/proc/{pid}/net/udp').read_text().splitlines()[1:]:
        fields = line.split()
        if fields[9] in inodes:
            out.add(str(ipaddress.IPv4Address(bytes.fromhex(fields[1].split(':')[0])[::-1])))
    return out


@pytest.mark.system
def test_the_loopback_profile_of_the_network_docs_keeps_dds_on_loopback(processes, executable, rclpy_context, wait):
    """docs/network/fastdds_loopback_only.xml, selected by FASTRTPS_DEFAULT_PROFILES_FILE: the node
    is still found from this host, and binds its DDS sockets to 127.0.0.1 (and its multicast
    group), even with SUBNET discovery; without it they are bound to 0.0.0.0 (every interface)."""
    import ipaddress

    import rclpy

    profile = Path(__file__).resolve().parents[1] / 'docs' / 'network' / 'fastdds_loopback_only.xml'
    node = rclpy.create_node('probe', context=rclpy_context)
    try:
        for with_profile in (True, False):
            env = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
            if with_profile:
                env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
            proc = processes.start([str(executable('softarm_perception', 'state_estimator'))], env=env,
                                   name=f'estimator_profile_{with_profile}')
            wait(lambda: 'state_estimator' in node.get_node_names(), 30, what=f'the node:\n{proc.output()}')
            bound = _udp_bind_addresses(proc.popen.pid)
            unicast = {a for a in bound if not ipaddress.IPv4Address(a).is_multicast}
            if with_profile:
                assert unicast == {'127.0.0.1'}, bound
            else:
                assert '0.0.0.0' in unicast, bound
            assert processes.stop(proc) == 0
            wait(lambda: 'state_estimator' not in node.get_node_names(), 30, what='the node to leave')
    finally:
        node.destroy_node()
