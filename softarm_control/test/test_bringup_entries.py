"""softarm_bringup's node entries: ``optional`` entries, two processes of one executable."""
from __future__ import annotations

import pytest
import yaml

from softarm_control.bringup import BringupError, GraphConfig, NodeEntry, ProcessGraph, resolve_entry


def test_optional_entries_are_parsed_and_checked():
    e = resolve_entry({'node': 'softarm_drivers/linear_stage', 'optional': True})
    assert e.optional and e.spec == 'softarm_drivers/linear_stage'
    assert not resolve_entry('softarm_drivers/rotary_stage').optional
    with pytest.raises(BringupError, match='optional must be true or false'):
        resolve_entry({'node': 'softarm_drivers/linear_stage', 'optional': 'yes'})
    with pytest.raises(BringupError, match="unknown key 'optonal'"):
        resolve_entry({'node': 'softarm_drivers/linear_stage', 'optonal': True})


def test_hardware_mode_has_the_linear_stage_as_optional_and_emulated_serves_it():
    hw = {n.spec: n for n in GraphConfig.load(None, 'hardware').nodes}
    assert hw['softarm_drivers/linear_stage'].optional and not hw['softarm_drivers/rotary_stage'].optional
    emu = GraphConfig.load(None, 'emulated', run_dir=__import__('pathlib').Path('/tmp/x'))
    tics = [n for n in emu.nodes if n.executable == 'tic_emulator']
    assert [t.args[t.args.index('--link') + 1] for t in tics] == ['/tmp/x/tic0', '/tmp/x/tic1']
    assert emu.parameters['linear_stage']['ros__parameters']['port'] == '/tmp/x/tic1'


def test_two_processes_of_one_executable_each_keep_their_process_and_log(tmp_path):
    """Two Tic emulators in one graph (the rotary and the linear stage's): each is a process of
    the graph with its own log, and stop ends both (the second one took the first's place, which
    then outlived the graph)."""
    entries = [resolve_entry({'node': 'softarm_sim/tic_emulator', 'args': ['--link', str(tmp_path / name),
                                                                            '--device-number', num]})
               for name, num in (('tic0', '14'), ('tic1', '15'))]
    graph = ProcessGraph(GraphConfig('test', entries, {}, False), tmp_path).start()
    try:
        assert sorted(graph.procs) == ['softarm_sim/tic_emulator', 'softarm_sim/tic_emulator-2']
        assert (tmp_path / 'tic0').exists() and (tmp_path / 'tic1').exists()
        procs = list(graph.procs.values())
    finally:
        graph.stop()
    assert all(p.poll() is not None for p in procs)
    assert 'device 15' in (tmp_path / 'tic_emulator-2.log').read_text()
    assert 'device 14' in (tmp_path / 'tic_emulator.log').read_text()


@pytest.mark.parametrize('composed', [True, False], ids=['composed', 'processes'])
def test_an_optional_node_that_cannot_start_leaves_the_graph_running(processes, executable, tmp_path, composed):
    """A linear stage that is not plugged in (optional) is reported and the graph runs on; the
    same node not optional ends the graph."""
    import subprocess

    for optional in (True, False):
        cfg = tmp_path / f'bringup_{optional}.yaml'
        cfg.write_text(yaml.safe_dump({
            'modes': {'hardware': {'use_sim_time': False, 'nodes': [
                {'node': 'softarm_drivers/rotary_stage'},
                {'node': 'softarm_drivers/linear_stage', 'optional': optional}]}},
            'parameters': {'/**': {'ros__parameters': {'autostart': True}},
                           'rotary_stage': {'ros__parameters': {'port': 'loop://', 'require_command_timeout': False}},
                           'linear_stage': {'ros__parameters': {'port': str(tmp_path / 'no_such_port')}}}}))
        cmd = [str(executable('softarm_control', 'softarm_bringup')), '--mode', 'hardware', '--config', str(cfg),
               '--log-dir', str(tmp_path / f'logs_{optional}_{composed}')] + ([] if composed else ['--processes'])
        proc = processes.start(cmd, name=f'bringup_{optional}')
        if optional:
            proc.wait_for_output(r'optional (softarm_drivers/)?linear_stage (did not start|ended)', timeout=60.0)
            with pytest.raises(subprocess.TimeoutExpired):   # it keeps running: nothing else ends it
                proc.popen.wait(2.0)
            assert processes.stop(proc) in (0, -2, 130), proc.output()
        else:
            assert proc.popen.wait(60) == 1, proc.output()
            assert 'no_such_port' in proc.output()
