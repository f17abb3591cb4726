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
    return {n.executable for n in cfg.nodes if not n.is_placeholder() and n.is_composable()}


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
    for entry in cfg.nodes:
        if entry.is_placeholder():
            bringup.wait_for_output(re.escape(f'skipping {entry.spec}: placeholder'), timeout=30)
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
