"""``softarm_bringup``: start the softarm graph for a mode from one YAML config.

ROS 2's ``launch`` is not on PyPI, so softarm brings its own bringup. Two ways to run:

* composed (default): every node in one process on a ``MultiThreadedExecutor``;
* ``--processes``: one process per node, each the installed executable
  (``lib/PKG/EXE``, as ``ros2 run`` would start it).

Ctrl-C (SIGINT) or SIGTERM shuts everything down and exits 0; no process outlives bringup.
The same machinery is offered to scripts and tests as :func:`launch_graph`::

    with launch_graph('sim', scene='kinematic') as graph:
        ...   # the graph runs in child processes on the current ROS_DOMAIN_ID

The ROS network (:func:`ros_network`): ROS's own defaults are domain 0 and discovery on the whole
subnet, where anyone on the LAN could publish ``cylinders/command``, send goals or set
parameters. ``sim`` and ``emulated`` therefore run, unless the user set them, with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a free domain of :data:`RUN_DOMAINS` held by a lock
file for the run; ``hardware`` runs on what the environment says, and warns when that is a
default. Bringup prints the domain and range as one line to paste into other shells
(``export ROS_DOMAIN_ID=... ROS_AUTOMATIC_DISCOVERY_RANGE=...``), e.g. for ``softarm_experiment
--attach``. What the graph exposes and how to isolate it further: ``docs/network.md``.
"""
from __future__ import annotations

import argparse
import contextlib
import fcntl
import importlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Iterator

import yaml

MODES = ('sim', 'hardware', 'emulated')
#: modes that default to a private ROS network (a picked domain, localhost discovery)
PRIVATE_MODES = ('sim', 'emulated')
#: domains a private run picks from: valid with Fast DDS's default port mapping (its ports
#: 7400 + 250·id + ... stay below 65536 up to 232) and above Linux's ephemeral ports
#: (32768..60999, which 102..214 overlap); the tests hold 1..101 (conftest.py), bench_perception
#: 102..160, in the same lock directory
RUN_DOMAINS = range(215, 233)
DISCOVERY_RANGES = ('LOCALHOST', 'SUBNET', 'OFF', 'SYSTEM_DEFAULT')


class BringupError(RuntimeError):
    """The configuration or a node could not be brought up; the message says which and why."""


@dataclass
class RosNetwork:
    """The ROS network a graph runs on, as its processes see it in their environment.

    :ivar domain_id: ``ROS_DOMAIN_ID`` (0 when unset, as rcl reads it).
    :ivar discovery_range: ``ROS_AUTOMATIC_DISCOVERY_RANGE`` (``SUBNET`` when unset: rcl's
        default, or ``LOCALHOST`` for the deprecated ``ROS_LOCALHOST_ONLY=1``).
    :ivar static_peers: ``ROS_STATIC_PEERS`` ('' = none).
    :ivar picked: the variables :func:`ros_network` set (the user had not).
    """

    domain_id: int
    discovery_range: str
    static_peers: str = ''
    picked: tuple[str, ...] = ()
    _lock_fd: int | None = field(default=None, repr=False)

    def export_line(self) -> str:
        """One shell line that puts another shell on this network."""
        line = f'export ROS_DOMAIN_ID={self.domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE={self.discovery_range}'
        return line + (f" ROS_STATIC_PEERS='{self.static_peers}'" if self.static_peers else '')

    def warnings(self) -> list[str]:
        """What makes this network reachable from other hosts by default."""
        out = []
        if self.domain_id == 0:
            out.append('ROS_DOMAIN_ID is 0, every ROS install\'s default')
        if self.discovery_range in ('SUBNET', 'SYSTEM_DEFAULT'):
            out.append(f'discovery range {self.discovery_range}: every host of the subnet on this domain '
                       'can publish cylinders/command, send goals, set parameters and change lifecycle states')
        return out

    def release(self) -> None:
        """Give the picked domain back (close its lock file)."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None


def _domain_lock_dir() -> Path:
    return Path(os.environ.get('SOFTARM_DOMAIN_LOCK_DIR', '/tmp/softarm-domain-locks'))


def _hold_free_domain(domains: range) -> tuple[int, int]:
    """A domain of ``domains`` no other softarm run holds, and the fd of the lock that holds it.

    :raises BringupError: every one is held.
    """
    d = _domain_lock_dir()
    d.mkdir(parents=True, exist_ok=True)
    start = os.getpid() % len(domains)
    for k in range(len(domains)):
        dom = domains[(start + k) % len(domains)]
        fd = os.open(d / f'{dom}.lock', os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return dom, fd
        except OSError:
            os.close(fd)
    raise BringupError(f'no free ROS domain in {domains.start}..{domains.stop - 1} (each is held by a running '
                       'graph); set ROS_DOMAIN_ID yourself')


def network_from_environ(environ: dict | None = None) -> RosNetwork:
    """The network that ``environ`` (default ``os.environ``) puts a ROS process on.

    :raises BringupError: a ``ROS_DOMAIN_ID`` or ``ROS_AUTOMATIC_DISCOVERY_RANGE`` that rcl refuses.
    """
    env = os.environ if environ is None else environ
    text = env.get('ROS_DOMAIN_ID', '').strip()
    try:
        domain = int(text) if text else 0
    except ValueError:
        raise BringupError(f'ROS_DOMAIN_ID={text!r} is not a number') from None
    if not 0 <= domain <= 232:
        raise BringupError(f'ROS_DOMAIN_ID={domain}: Fast DDS takes 0..232')
    rng = env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '').strip().upper()
    if not rng:
        rng = 'LOCALHOST' if env.get('ROS_LOCALHOST_ONLY', '').strip() == '1' else 'SUBNET'
    elif rng not in DISCOVERY_RANGES:
        raise BringupError(f'ROS_AUTOMATIC_DISCOVERY_RANGE={rng!r}: one of {", ".join(DISCOVERY_RANGES)}')
    return RosNetwork(domain, rng, env.get('ROS_STATIC_PEERS', '').strip())


def ros_network(mode: str, environ: dict | None = None) -> RosNetwork:
    """Put this process (and every child it starts, which inherits ``environ``) on the ROS
    network of ``mode``, before any rclpy context of this process is made.

    ``sim`` and ``emulated``: a ``ROS_DOMAIN_ID`` that is unset becomes a free domain of
    :data:`RUN_DOMAINS`, held by a lock file until :meth:`RosNetwork.release` (or the process
    ends), and an unset ``ROS_AUTOMATIC_DISCOVERY_RANGE`` becomes ``LOCALHOST`` (unless the
    deprecated ``ROS_LOCALHOST_ONLY=1`` already says so). What the user set is kept. ``hardware``:
    nothing is changed (the network is the lab's choice; :meth:`RosNetwork.warnings` says what is
    open).

    :param environ: the environment to read and fill in (default ``os.environ``).
    :raises BringupError: no free domain, or values rcl would refuse.
    """
    env = os.environ if environ is None else environ
    current = network_from_environ(env)
    if mode not in PRIVATE_MODES:
        return current
    picked: list[str] = []
    fd = None
    if not env.get('ROS_DOMAIN_ID', '').strip():
        dom, fd = _hold_free_domain(RUN_DOMAINS)
        env['ROS_DOMAIN_ID'] = str(dom)
        picked.append('ROS_DOMAIN_ID')
    if not env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '').strip():
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        picked.append('ROS_AUTOMATIC_DISCOVERY_RANGE')
    net = network_from_environ(env)
    net.picked, net._lock_fd = tuple(picked), fd
    return net


def announce_network(net: RosNetwork, log=None) -> None:
    """Say which network the graph runs on: a line on stderr (``log``), warnings for what is
    open to the subnet, and :meth:`RosNetwork.export_line` alone on stdout, to paste."""
    log = log or _log
    how = f' (set here: {", ".join(net.picked)} was not set)' if net.picked else ''
    peers = f', static peers {net.static_peers}' if net.static_peers else ''
    log(f'ROS network: domain {net.domain_id}, discovery {net.discovery_range}{peers}{how}; '
        'other shells join it with:')
    print(net.export_line(), flush=True)
    for w in net.warnings():
        log(f'WARNING: {w} (docs/network.md)')


def default_config_path() -> Path:
    """The installed ``share/softarm_control/config/bringup.yaml`` (or the source copy)."""
    from softarm_ros.paths import share_path

    return share_path('softarm_control', 'config', 'bringup.yaml')


@dataclass(frozen=True)
class NodeEntry:
    """One executable of the graph: ``package/executable``, the module behind it, the
    command-line arguments a non-ROS entry (a serial emulator) gets, and whether the graph runs
    on without it (``optional``: hardware that may not be plugged in, e.g. the linear stage)."""

    package: str
    executable: str
    module: str
    args: tuple[str, ...] = ()
    optional: bool = False

    @property
    def spec(self) -> str:
        return f'{self.package}/{self.executable}'

    def load(self) -> Any:
        return importlib.import_module(self.module)

    def is_composable(self) -> bool:
        return callable(getattr(self.load(), 'make_node', None))


def resolve_entry(spec: str | dict, run_dir: Path | None = None) -> NodeEntry:
    """``PACKAGE/EXECUTABLE`` (or ``{node: PACKAGE/EXECUTABLE, args: [...], optional: true}``) → its
    console-script module, as installed. ``{run_dir}`` in an argument becomes the graph's run
    directory.

    :raises BringupError: malformed spec or an executable no package provides.
    """
    args: tuple[str, ...] = ()
    optional = False
    if isinstance(spec, dict):
        if 'node' not in spec:
            raise BringupError(f'node entry {spec!r}: needs "node: PACKAGE/EXECUTABLE"')
        unknown = set(spec) - {'node', 'args', 'optional'}
        if unknown:
            raise BringupError(f'node entry {spec!r}: unknown key {sorted(unknown)[0]!r} (node, args, optional)')
        if not isinstance(spec.get('optional', False), bool):
            raise BringupError(f'node entry {spec!r}: optional must be true or false')
        optional = spec.get('optional', False)
        args = tuple(_substitute(str(a), run_dir) for a in spec.get('args') or [])
        spec = str(spec['node'])
    try:
        package, executable = spec.split('/')
    except ValueError:
        raise BringupError(f'node {spec!r}: expected PACKAGE/EXECUTABLE') from None
    for ep in entry_points(group='console_scripts', name=executable):
        module = ep.value.split(':')[0]
        if module.split('.')[0] == package:
            return NodeEntry(package, executable, module, args, optional)
    raise BringupError(f'node {spec!r}: package {package!r} has no executable {executable!r}')


def _substitute(value: Any, run_dir: Path | None) -> Any:
    """Replace ``{run_dir}`` in strings (recursively in lists and dicts)."""
    if isinstance(value, str) and '{run_dir}' in value:
        if run_dir is None:
            raise BringupError(f'{value!r} needs a run directory')
        return value.replace('{run_dir}', str(run_dir))
    if isinstance(value, list):
        return [_substitute(v, run_dir) for v in value]
    if isinstance(value, dict):
        return {k: _substitute(v, run_dir) for k, v in value.items()}
    return value


def scene_gravity(scene: str | None) -> float | None:
    """Gravity of a simulator scene (name or file), m/s²: 0 for ``mechanics.mode: kinematic``;
    None when there is no scene or it cannot be read (the positioner keeps its default)."""
    if not scene:
        return None
    from softarm_ros.paths import share_dir

    path = Path(scene)
    if path.suffix not in ('.yaml', '.yml'):
        share = share_dir('softarm_sim')
        if share is None:
            return None
        path = share / 'scenes' / f'{scene}.yaml'
    try:
        mech = (yaml.safe_load(path.read_text()) or {}).get('mechanics') or {}
    except (OSError, yaml.YAMLError, AttributeError):
        return None
    return 0.0 if mech.get('mode') == 'kinematic' else float(mech.get('gravity', 9.80665))


@dataclass
class GraphConfig:
    """A mode's node list and the parameters file content for all nodes."""

    mode: str
    nodes: list[NodeEntry]
    parameters: dict[str, Any]
    use_sim_time: bool

    @classmethod
    def load(cls, path: Path | None, mode: str, scene: str | None = None,
             overrides: dict[str, dict[str, Any]] | None = None,
             run_dir: Path | None = None) -> 'GraphConfig':
        """Read mode ``mode`` of the bringup YAML ``path``; ``modes.<mode>.parameters`` are merged
        over the global ``parameters``, then ``scene`` and ``overrides``; ``{run_dir}`` is replaced
        by ``run_dir`` (where the graph's sockets, links and logs go)."""
        path = Path(path) if path else default_config_path()
        try:
            raw = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise BringupError(f'config {path}: {exc}') from exc
        if not isinstance(raw, dict) or not isinstance(raw.get('modes'), dict):
            raise BringupError(f'config {path}: needs a mapping "modes"')
        if mode not in raw['modes']:
            raise BringupError(f'config {path}: unknown mode {mode!r} (have {sorted(raw["modes"])})')
        m = raw['modes'][mode] or {}
        if not isinstance(m.get('nodes'), list) or not m['nodes']:
            raise BringupError(f'config {path}: modes.{mode}.nodes must be a non-empty list')
        nodes = [resolve_entry(s, run_dir) for s in m['nodes']]
        params: dict[str, Any] = {}
        for where, layer in (('parameters', raw.get('parameters')),
                             (f'modes.{mode}.parameters', m.get('parameters'))):
            if layer is None:
                continue
            if not isinstance(layer, dict):
                raise BringupError(f'config {path}: "{where}" must be a mapping of node names')
            for k, v in layer.items():
                params.setdefault(k, {'ros__parameters': {}})
                params[k]['ros__parameters'].update(_substitute(dict((v or {}).get('ros__parameters') or {}), run_dir))
        use_sim_time = bool(m.get('use_sim_time', False))
        params.setdefault('/**', {'ros__parameters': {}})
        params['/**']['ros__parameters']['use_sim_time'] = use_sim_time
        if scene is not None:
            params.setdefault('sim_hardware', {'ros__parameters': {}})
            params['sim_hardware']['ros__parameters']['scene'] = scene
        names = [e.executable for e in nodes]      # each node is named after its executable
        gravity = scene_gravity(params.get('sim_hardware', {}).get('ros__parameters', {}).get('scene'))
        if 'positioner' in names and 'sim_hardware' in names and gravity is not None:
            # the positioner plans against the gravity the simulated arm has
            params.setdefault('positioner', {'ros__parameters': {}})
            params['positioner']['ros__parameters'].setdefault('gravity', gravity)
        for node, values in (overrides or {}).items():
            if node not in names and node != '/**':
                # a typo (jrk_drivr.port) would otherwise be dropped and the default port opened
                raise BringupError(f'--param {node}.{next(iter(values), "NAME")}: mode {mode!r} has no '
                                   f'node {node!r} (its nodes: {", ".join(names)}; "/**" for all)')
            params.setdefault(node, {'ros__parameters': {}})
            params[node]['ros__parameters'].update(values)
        return cls(mode, nodes, params, use_sim_time)

    def write_params(self, directory: Path) -> Path:
        path = Path(directory) / f'softarm_{self.mode}_params.yaml'
        path.write_text(yaml.safe_dump(self.parameters, sort_keys=False))
        return path


def parse_param_override(text: str) -> tuple[str, str, Any]:
    """``NODE.NAME:=VALUE`` → (node, name, value); VALUE is parsed as YAML (``1.0``, ``true``, ``[1, 2]``)."""
    if ':=' not in text or '.' not in text.split(':=')[0]:
        raise BringupError(f'--param {text!r}: expected NODE.NAME:=VALUE')
    key, value = text.split(':=', 1)
    node, name = key.split('.', 1)
    return node, name, yaml.safe_load(value)


def _log(msg: str) -> None:
    print(f'[softarm_bringup] {msg}', file=sys.stderr, flush=True)


@dataclass
class ProcessGraph:
    """The graph as child processes (one per executable). :meth:`stop` ends all of them."""

    config: GraphConfig
    log_dir: Path
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    _entries: dict[str, NodeEntry] = field(default_factory=dict)

    def start(self, env: dict[str, str] | None = None) -> 'ProcessGraph':
        from ament_index_python.packages import get_package_prefix

        params_file = self.config.write_params(self.log_dir)
        for entry in self.config.nodes:
            exe = Path(get_package_prefix(entry.package)) / 'lib' / entry.package / entry.executable
            cmd = [str(exe), *entry.args]
            if entry.is_composable():
                cmd += ['--ros-args', '--params-file', str(params_file)]
            key = self._key(entry)
            log = open(self.log_dir / f'{key.split("/")[-1]}.log', 'wb')
            self.procs[key] = subprocess.Popen(
                cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                env={**os.environ, 'PYTHONUNBUFFERED': '1', **(env or {})})
            self._entries[key] = entry
            log.close()
            _log(f'started {key} (pid {self.procs[key].pid})')
            try:
                self._wait_for_link(entry, key)
            except BringupError:
                self.stop()   # nothing started so far outlives the failed start
                raise
        return self

    def _key(self, entry: NodeEntry) -> str:
        """``PACKAGE/EXECUTABLE``, with ``-2``, ``-3``, ... for a second, third process of the same
        executable (two Tic emulators): the name of its process and of its log."""
        key, n = entry.spec, 1
        while key in self.procs:
            n += 1
            key = f'{entry.spec}-{n}'
        return key

    def _wait_for_link(self, entry: NodeEntry, key: str, timeout: float = 15.0) -> None:
        """An emulator started with ``--link PATH`` serves its port there: wait for it before the
        driver that opens it starts (a driver that finds no port at configure would fail)."""
        if '--link' not in entry.args:
            return
        link = Path(entry.args[entry.args.index('--link') + 1])
        proc = self.procs[key]
        deadline = time.monotonic() + timeout
        while not link.exists():
            if proc.poll() is not None or time.monotonic() > deadline:
                text = (self.log_dir / f'{key.split("/")[-1]}.log').read_text(errors='replace')[-2000:]
                raise BringupError(f'{key} did not serve {link} (exit {proc.poll()}):\n{text}')
            time.sleep(0.05)

    def log_tail(self, spec: str, lines: int = 5) -> str:
        """The last ``lines`` lines of the output of process ``spec`` (``PACKAGE/EXECUTABLE``)."""
        path = self.log_dir / f'{spec.split("/")[-1]}.log'
        try:
            return '\n'.join(path.read_text(errors='replace').splitlines()[-lines:])
        except OSError as exc:
            return f'(no log: {exc})'

    def is_optional(self, spec: str) -> bool:
        """Whether the entry ``spec`` (``PACKAGE/EXECUTABLE``) is optional: the graph runs on without it."""
        entry = self._entries.get(spec)
        return entry is not None and entry.optional

    def poll(self) -> dict[str, int]:
        """Exit codes of the processes that have ended."""
        return {k: p.returncode for k, p in self.procs.items() if p.poll() is not None}

    def stop(self, timeout: float = 10.0) -> dict[str, int]:
        """SIGINT every process group (reverse start order), then SIGKILL what is left."""
        for p in reversed(list(self.procs.values())):
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGINT)
        deadline = time.monotonic() + timeout
        for p in self.procs.values():
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(max(0.0, deadline - time.monotonic()))
        for p in self.procs.values():
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        return {k: p.returncode for k, p in self.procs.items()}


@contextlib.contextmanager
def launch_graph(mode: str = 'sim', scene: str | None = None, config: Path | None = None,
                 params: dict[str, dict[str, Any]] | None = None, log_dir: Path | None = None,
                 nodes: list[str] | None = None, env: dict[str, str] | None = None
                 ) -> Iterator[ProcessGraph]:
    """Start the graph of ``mode`` as child processes for the duration of a ``with`` block.

    :param mode: ``sim``, ``hardware`` or ``emulated``.
    :param scene: simulator scene (sets ``sim_hardware.scene``).
    :param config: bringup YAML; default the installed ``config/bringup.yaml``.
    :param params: extra parameters, ``{node_name: {param: value}}``.
    :param log_dir: where each process's output goes (default: a temporary directory).
    :param nodes: only these ``PACKAGE/EXECUTABLE`` entries of the mode (default: all).
    :param env: extra environment for the children (the ROS network is inherited).
    :return: the running :class:`ProcessGraph`; stopped when the block ends.
    :raises BringupError: the configuration, a node, or no free ROS domain.

    The graph runs on :func:`ros_network` of ``mode``: for ``sim`` and ``emulated`` without
    ``ROS_DOMAIN_ID`` / ``ROS_AUTOMATIC_DISCOVERY_RANGE`` in ``os.environ`` it picks them for the
    block (and takes them out again after). A caller that talks to the graph from an rclpy context
    of its own calls :func:`ros_network` first and makes that context after, on the same domain.
    """
    net = ros_network(mode)
    with contextlib.ExitStack() as stack:
        stack.callback(_forget_network, net)
        if log_dir is None:
            log_dir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix='softarm-graph-')))
        log_dir = Path(log_dir)
        log_dir.mkdir(parents=True, exist_ok=True)
        cfg = GraphConfig.load(config, mode, scene=scene, overrides=params, run_dir=log_dir)
        if nodes is not None:
            wanted = {resolve_entry(s).spec for s in nodes}
            cfg.nodes = [n for n in cfg.nodes if n.spec in wanted]
        graph = ProcessGraph(cfg, log_dir)
        try:
            yield graph.start(env)
        finally:
            graph.stop()


def _forget_network(net: RosNetwork) -> None:
    """Undo what :func:`ros_network` set in ``os.environ`` and give its domain back."""
    for name in net.picked:
        os.environ.pop(name, None)
    net.release()


def run_composed(cfg: GraphConfig, log_dir: Path, stop_event: threading.Event) -> int:
    """All composable nodes of ``cfg`` in this process on one MultiThreadedExecutor.

    Entries that are not ROS nodes (no ``make_node``) run as child processes beside it.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    # not rclpy's: its 7.1 MultiThreadedExecutor busy-loops with the GIL held (rclpy#1452)
    from softarm_ros.executors import MultiThreadedExecutor

    params_file = cfg.write_params(log_dir)
    children = GraphConfig(cfg.mode, [], cfg.parameters, cfg.use_sim_time)
    composable = []
    for entry in cfg.nodes:
        if entry.is_composable():
            composable.append(entry)
        else:
            children.nodes.append(entry)
    try:
        side = ProcessGraph(children, log_dir).start()
    except BringupError as exc:
        _log(f'ERROR: {exc}')
        return 1
    context = rclpy.context.Context()
    # Our own SIGINT/SIGTERM handler decides when to stop; rclpy's would shut the context first.
    # The composed nodes' domain is the one the side processes inherit (ros_network).
    rclpy.init(context=context, domain_id=network_from_environ().domain_id,
               signal_handler_options=SignalHandlerOptions.NO)
    executor = MultiThreadedExecutor(context=context)
    made = []
    optional_names: set[str] = set()    # nodes of optional entries: the graph runs on without them
    skipped: set[str] = set()           # optional nodes that did not start (said once)
    status = 0
    try:
        for entry in composable:
            node = entry.load().make_node(context=context,
                                          cli_args=['--ros-args', '--params-file', str(params_file)])
            executor.add_node(node)
            made.append(node)
            if entry.optional:
                optional_names.add(node.get_name())
            _log(f'composed {entry.spec} as node {node.get_fully_qualified_name()}')
        spin = threading.Thread(target=_spin_quietly, args=(executor, ExternalShutdownException), daemon=True)
        spin.start()
        while not stop_event.wait(0.2):
            if not spin.is_alive():
                _log('ERROR: executor stopped unexpectedly')
                status = 1
                break
            # a node whose autostart failed serves nothing (a driver without its stop service):
            # end the graph, as its own process would have ended
            failed = [(n.get_name(), n.startup_error) for n in made if getattr(n, 'startup_error', None)]
            for name, why in failed:
                if name in optional_names and name not in skipped:
                    _log(f'WARNING: optional {name} did not start, running without it: {why}')
                    skipped.add(name)
            failed = [f for f in failed if f[0] not in optional_names]
            if failed:
                for name, why in failed:
                    _log(f'ERROR: {name} did not start: {why}')
                status = 1
                break
    except Exception as exc:  # noqa: BLE001 - report which node failed, then shut down cleanly
        _log(f'ERROR: {exc!r}')
        status = 1
    finally:
        executor.shutdown(timeout_sec=2.0)
        for node in made:
            with contextlib.suppress(Exception):
                node.destroy_node()
        context.try_shutdown()
        side.stop()
    return status


def _spin_quietly(executor, shutdown_exc) -> None:
    with contextlib.suppress(KeyboardInterrupt, shutdown_exc):
        executor.spin()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='softarm_bringup', description=__doc__.split('\n\n')[0])
    p.add_argument('--mode', choices=MODES, default='sim', help='which graph to start (default: sim)')
    p.add_argument('--config', type=Path, default=None, help='bringup YAML (default: installed config/bringup.yaml)')
    p.add_argument('--scene', default=None, help='simulator scene name or file (sim/emulated modes)')
    p.add_argument('--processes', action='store_true', help='one process per node instead of one composed process')
    p.add_argument('--param', action='append', default=[], metavar='NODE.NAME:=VALUE',
                   help='override a node parameter (repeatable)')
    p.add_argument('--log-dir', type=Path, default=None, help='where --processes writes each node\'s output')
    return p


def main(args: list[str] | None = None) -> int:
    opts = build_parser().parse_args(args)
    overrides: dict[str, dict[str, Any]] = {}
    tmp = tempfile.TemporaryDirectory(prefix='softarm-bringup-')
    log_dir = opts.log_dir or Path(tmp.name)
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
        for text in opts.param:
            node, name, value = parse_param_override(text)
            overrides.setdefault(node, {})[name] = value
        cfg = GraphConfig.load(opts.config, opts.mode, scene=opts.scene, overrides=overrides, run_dir=log_dir)
        net = ros_network(cfg.mode)       # held (its domain's lock) until this process ends
    except (BringupError, OSError) as exc:
        _log(f'ERROR: {exc}')
        tmp.cleanup()
        return 2
    stop = threading.Event()

    def on_signal(signum, _frame) -> None:
        _log(f'{signal.Signals(signum).name}: shutting down')
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    with tmp:
        _log(f'mode {cfg.mode}: {", ".join(n.spec for n in cfg.nodes)}')
        announce_network(net)
        if not opts.processes:
            return run_composed(cfg, log_dir, stop)
        try:
            graph = ProcessGraph(cfg, log_dir).start()
        except BringupError as exc:
            _log(f'ERROR: {exc}')
            return 1
        _log(f'node output in {log_dir}')
        status = 0
        skipped: set[str] = set()
        while not stop.wait(0.2):
            ended = graph.poll()
            for spec in [e for e in ended if graph.is_optional(e) and e not in skipped]:
                _log(f'WARNING: optional {spec} ended ({ended[spec]}), running without it:\n{graph.log_tail(spec)}')
                skipped.add(spec)
            ended = {k: v for k, v in ended.items() if not graph.is_optional(k)}
            if ended:
                _log(f'ERROR: ended unexpectedly: {ended}; shutting down')
                for spec in ended:   # why, without making the user open the log directory
                    _log(f'last lines of {spec}:\n{graph.log_tail(spec)}')
                status = 1
                break
        graph.stop()
        _log('all processes ended')
        return status


if __name__ == '__main__':
    sys.exit(main())
