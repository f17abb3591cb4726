"""Every executable of ARCHITECTURE.md resolves the way ``ros2 run`` does, and has a ``main``.

``ros2 run PKG EXE`` looks up PKG's prefix in the ament index and runs ``<prefix>/lib/PKG/EXE``.
"""
import importlib
import os
from importlib.metadata import entry_points

import pytest

# ARCHITECTURE.md, "Executables (contract)".
EXECUTABLES = [
    ('softarm_perception', 'mocap_endpoints'), ('softarm_perception', 'state_estimator'),
    ('softarm_control', 'configuration_controller'), ('softarm_control', 'positioner'),
    ('softarm_control', 'recorder'), ('softarm_control', 'softarm_experiment'),
    ('softarm_control', 'softarm_bringup'), ('softarm_control', 'arm_visualizer'),
    ('softarm_drivers', 'jrk_driver'), ('softarm_drivers', 'rotary_stage'),
    ('softarm_sim', 'sim_hardware'), ('softarm_sim', 'jrk_emulator'), ('softarm_sim', 'natnet_server'),
]


def _module(package, exe):
    for ep in entry_points(group='console_scripts', name=exe):
        if ep.value.startswith(package + '.'):
            return importlib.import_module(ep.value.split(':')[0])
    raise AssertionError(f'no console script {exe} in {package}')


@pytest.mark.parametrize('package,exe', EXECUTABLES)
def test_executable_resolves_like_ros2_run(package, exe, executable):
    path = executable(package, exe)
    assert path.is_file(), f'{path} missing: `ros2 run {package} {exe}` would fail'
    assert os.access(path, os.X_OK), f'{path} is not executable'


@pytest.mark.parametrize('package,exe', EXECUTABLES)
def test_every_executable_has_a_main(package, exe):
    module = _module(package, exe)
    assert callable(getattr(module, 'main', None))


def test_the_ament_index_knows_every_package():
    from ament_index_python.packages import get_packages_with_prefixes

    pkgs = get_packages_with_prefixes()
    for name in ['softarm', 'softarm_msgs', 'softarm_perception', 'softarm_control',
                 'softarm_drivers', 'softarm_sim']:
        assert name in pkgs


def _error_lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if '[ERROR]' in ln or 'Traceback' in ln or ln.startswith('ERROR')]


@pytest.mark.parametrize('package, exe, param, what', [
    ('softarm_control', 'configuration_controller', 'allocation:=triple', "allocation must be 'single' or 'paired'"),
    ('softarm_control', 'configuration_controller', 'plane_angle:=9.0', 'plane_angle'),
    ('softarm_control', 'positioner', 'target_offset:=[0.1]', 'target_offset must be 3 finite numbers'),
    ('softarm_control', 'recorder', 'flush_period:=100.0', 'flush_period'),
    ('softarm_control', 'arm_visualizer', 'rate:=0.0', 'rate'),
    ('softarm_control', 'recorder', 'output:={existing}', 'exists'),
    ('softarm_perception', 'state_estimator', 'reference_lengths:=[0.1, 0.1, -0.1, 0.1]', 'reference_lengths'),
    ('softarm_sim', 'sim_hardware', 'actuators:=both', "actuators must be 'internal' or 'external'"),
])
def test_a_refused_parameter_ends_the_process_with_status_2_and_one_line(processes, executable, tmp_path,
                                                                        package, exe, param, what):
    """Every node's main is one: a parameter it cannot work with is one error line and exit 2
    (no traceback, no node left up serving nothing)."""
    proc = processes.start([str(executable(package, exe)), '--ros-args',
                            '-p', param.format(existing=tmp_path)], name=exe)
    rc = proc.popen.wait(60)
    out = proc.output()
    errors = _error_lines(out)
    assert rc == 2, out
    assert len(errors) == 1 and what in errors[0], out
