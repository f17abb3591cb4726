"""Shared pytest fixtures: ROS isolation and process hygiene for every test tier.

Every test that starts ROS gets its own ``ROS_DOMAIN_ID`` (held by a file lock, so parallel
pytest runs on one machine never share one) and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``;
every process a test starts is ended when the test ends, whatever its outcome.
"""
from __future__ import annotations

import fcntl
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

import pytest

try:  # one hypothesis profile for every tier: reproducible (derandomized), no flaky deadlines
    from hypothesis import HealthCheck, settings

    settings.register_profile('softarm', derandomize=True, deadline=None, max_examples=200,
                              suppress_health_check=[HealthCheck.too_slow])
    settings.load_profile(os.environ.get('HYPOTHESIS_PROFILE', 'softarm'))
except ImportError:  # pragma: no cover - hypothesis is in requirements.txt
    pass

ROOT = Path(__file__).resolve().parent

# pytest's importlib mode names a test file after its folders (softarm_sim/test/test_x.py ->
# softarm_sim.test.test_x) and registers each missing parent as a namespace module of the
# *source* folder, which then hides the installed package of the same name. Importing the
# installed packages first leaves nothing missing to register.
for _pkg in ('softarm_control', 'softarm_drivers', 'softarm_perception', 'softarm_ros', 'softarm_sim'):
    try:
        __import__(_pkg)
    except ImportError:  # not built yet (make build): the tests that need it will say so
        pass
_LOCK_DIR = Path(os.environ.get('SOFTARM_DOMAIN_LOCK_DIR', '/tmp/softarm-domain-locks'))
# 1..101 are valid domain ids on Linux with the default port mapping; 0 is everyone's default.
_DOMAINS = range(1, 102)


def _acquire_domain() -> tuple[int, int]:
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    start = (os.getpid() * 7919 + time.monotonic_ns()) % len(_DOMAINS)
    for k in range(len(_DOMAINS)):
        dom = _DOMAINS[(start + k) % len(_DOMAINS)]
        fd = os.open(_LOCK_DIR / f'{dom}.lock', os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return dom, fd
        except OSError:
            os.close(fd)
    raise RuntimeError('no free ROS_DOMAIN_ID: every one of 1..101 is held by a running test')


@pytest.fixture
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> Iterator[int]:
    """A ROS domain id unique on this machine while the test runs; set in ``os.environ``."""
    dom, fd = _acquire_domain()
    monkeypatch.setenv('ROS_DOMAIN_ID', str(dom))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.delenv('ROS_LOCALHOST_ONLY', raising=False)
    try:
        yield dom
    finally:
        os.close(fd)


@pytest.fixture
def other_ros_domain() -> Iterator[int]:
    """A second unique domain id (not set in the environment), for isolation tests."""
    dom, fd = _acquire_domain()
    try:
        yield dom
    finally:
        os.close(fd)


@pytest.fixture
def rclpy_context(ros_domain: int):
    """A private, initialised ``rclpy.context.Context`` on the test's domain; shut down after."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    try:
        yield ctx
    finally:
        # (not ctx.destroy(): a test's spin thread may still be checking ctx.ok(), which then
        # raises InvalidHandle; the fds and DDS threads go at garbage collection)
        ctx.try_shutdown()


@dataclass
class ManagedProcess:
    name: str
    popen: subprocess.Popen
    log_path: Path

    def output(self) -> str:
        return self.log_path.read_text(errors='replace') if self.log_path.exists() else ''

    def wait_for_output(self, pattern: str, timeout: float = 20.0) -> re.Match:
        """Wait until the process's combined output matches ``pattern``; fail with its log."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = rx.search(self.output())
            if m:
                return m
            if self.popen.poll() is not None:
                m = rx.search(self.output())
                if m:
                    return m
                raise AssertionError(f'{self.name} exited with {self.popen.returncode} before '
                                     f'printing {pattern!r}:\n{self.output()[-4000:]}')
            time.sleep(0.05)
        raise AssertionError(f'{self.name}: {pattern!r} not seen in {timeout} s:\n{self.output()[-4000:]}')


@dataclass
class ProcessGroup:
    """Processes started by one test; :meth:`stop_all` ends them (SIGINT, then SIGKILL)."""

    log_dir: Path
    procs: list[ManagedProcess] = field(default_factory=list)

    def start(self, cmd: list[str], name: str | None = None, env: dict | None = None,
              cwd: Path | None = None, sigint_ignored: bool = False) -> ManagedProcess:
        """Start ``cmd`` in a session of its own, its output in ``log_dir``; ``sigint_ignored``
        starts it the way a shell starts a background job (SIGINT ignored, inherited)."""
        name = name or Path(cmd[0]).name
        log_path = self.log_dir / f'{name}-{len(self.procs)}.log'
        full_env = dict(os.environ)
        full_env.setdefault('PYTHONUNBUFFERED', '1')
        full_env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
        if env:
            full_env.update(env)
        fh = open(log_path, 'wb')
        disposition = signal.SIG_IGN if sigint_ignored else signal.SIG_DFL
        popen = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=full_env, cwd=cwd,
                                 start_new_session=True,
                                 preexec_fn=lambda: signal.signal(signal.SIGINT, disposition))
        fh.close()
        proc = ManagedProcess(name, popen, log_path)
        self.procs.append(proc)
        return proc

    def stop(self, proc: ManagedProcess, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Signal ``proc``'s whole process group, wait, escalate to SIGKILL; return its status."""
        if proc.popen.poll() is None:
            try:
                os.killpg(proc.popen.pid, sig)
            except ProcessLookupError:
                pass
            try:
                proc.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                pass
        # Whatever the leader did, nothing of its group may outlive the test.
        try:
            os.killpg(proc.popen.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        return proc.popen.wait(5)

    def stop_all(self) -> None:
        for proc in reversed(self.procs):
            self.stop(proc)


@pytest.fixture
def processes(ros_domain: int, tmp_path: Path) -> Iterator[ProcessGroup]:
    """Start processes on the test's ROS domain; all of them are ended after the test."""
    group = ProcessGroup(tmp_path)
    try:
        yield group
    finally:
        group.stop_all()


def wait_until(predicate: Callable[[], bool], timeout: float, spin: Callable[[], None] | None = None,
               what: str = 'condition') -> None:
    """Call ``spin`` (e.g. one ``executor.spin_once``) until ``predicate()`` holds, or fail."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout} s waiting for {what}')
        if spin is not None:
            spin()
        else:
            time.sleep(0.01)


@pytest.fixture
def wait() -> Callable[..., None]:
    """:func:`wait_until` as a fixture, for tests that cannot import this conftest."""
    return wait_until


def lib_executable(package: str, executable: str) -> Path:
    """Resolve ``ros2 run PACKAGE EXECUTABLE``: ament index prefix + ``lib/PACKAGE/EXECUTABLE``."""
    from ament_index_python.packages import get_package_prefix

    return Path(get_package_prefix(package)) / 'lib' / package / executable


@pytest.fixture
def executable() -> Callable[[str, str], Path]:
    """Resolve an executable of the install tree as ``ros2 run`` does."""
    return lib_executable


@pytest.fixture(scope='session')
def python_exe() -> str:
    return sys.executable
