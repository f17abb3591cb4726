"""The hardware graph with only the wires emulated, for fault injection and latency measurements.

In this process: the 16-Jrk bus and the Tic, the byte-exact emulators of :mod:`jrk_emulator` and
:mod:`tic_emulator` on pseudo-terminals (so a test can unplug them, silence one controller or put
noise on the line). As processes, each its installed executable, as ``hardware`` bringup starts
them: ``sim_hardware`` (actuators external: the physics, its mocap truth published on
``sim/endpoints_truth``) → ``natnet_server`` (streams it over UDP as Motive would) →
``mocap_endpoints`` → ``state_estimator`` → ``configuration_controller`` → ``jrk_driver`` and
``rotary_stage`` (→ the emulators); ``recorder`` optional. A client node in this process watches
``/diagnostics``, ``arm/state``, ``cylinders/state`` and ``cylinders/command`` and sends goals.

Used by ``bench/bench_faults.py`` and the fault system tests; every process is ended by
:meth:`Rig.stop` (also on error).
"""
from __future__ import annotations

import dataclasses
import math
import os
import random
import signal
import socket
import struct
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import yaml

__all__ = ['Rig', 'RigConfig', 'NoisyLine', 'free_udp_port', 'process_rss', 'fuzzed_datagrams', 'spoofed_frames']

#: Start order (a driver before the controller that commands it).
NODES = ('sim_hardware', 'natnet_server', 'mocap_endpoints', 'state_estimator', 'jrk_driver',
         'rotary_stage', 'configuration_controller', 'recorder')
PACKAGE = {'sim_hardware': 'softarm_sim', 'natnet_server': 'softarm_sim',
           'mocap_endpoints': 'softarm_perception', 'state_estimator': 'softarm_perception',
           'jrk_driver': 'softarm_drivers', 'rotary_stage': 'softarm_drivers',
           'configuration_controller': 'softarm_control', 'recorder': 'softarm_control'}


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def process_rss(pid: int) -> int:
    """Resident set size of ``pid``, bytes (0 if it is gone)."""
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def _exe(package: str, name: str) -> str:
    from ament_index_python.packages import get_package_prefix

    return str(Path(get_package_prefix(package)) / 'lib' / package / name)


class NoisyLine:
    """A serial line that flips bits: wraps an emulated device (``receive(byte, t)``).

    While :attr:`rate` > 0, each byte in either direction is replaced by a random byte with
    that probability (EMI on the wire). :attr:`tap` (if set) is called with every byte the
    device receives and its wire time, to timestamp what the driver sent.
    """

    def __init__(self, device, seed: int = 0) -> None:
        self.device = device
        self.rate = 0.0
        self.rng = random.Random(seed)
        self.corrupted = 0
        self.tap: Callable[[int, float], None] | None = None

    def _noise(self, b: int) -> int:
        if self.rate > 0 and self.rng.random() < self.rate:
            self.corrupted += 1
            return self.rng.randrange(256)
        return b

    def receive(self, byte: int, t: float) -> bytes:
        if self.tap is not None:
            self.tap(byte, t)
        out = self.device.receive(self._noise(byte), t)
        return bytes(self._noise(b) for b in out) if self.rate > 0 and out else out


@dataclass
class RigConfig:
    """What the rig runs (units: Hz, s)."""

    scene: str = 'hanging'
    mocap_rate: float = 120.0
    record: bool = False
    params: dict[str, dict[str, Any]] = field(default_factory=dict)   #: per node, over the defaults
    nodes: tuple[str, ...] = NODES
    crc: bool = False      #: CRC-7 on the Jrk line (the Jrks' "Enable CRC" and jrk_driver's crc)


class Rig:
    """Start the graph (:meth:`start`), inject faults, observe, :meth:`stop`.

    :param run_dir: where the ptys, logs, scene and bag go.
    :param config: :class:`RigConfig`.
    :param context: an initialised ``rclpy`` context on the domain the children inherit
        (``ROS_DOMAIN_ID`` of this process's environment).
    """

    def __init__(self, run_dir: Path, config: RigConfig, context) -> None:
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.config = config
        self.context = context
        self.procs: dict[str, subprocess.Popen] = {}
        self.killed: set[str] = set()
        self.jrk = self.tic = None
        self.jrk_line: NoisyLine | None = None
        self.command_port, self.data_port = free_udp_port(), free_udp_port()
        self.multicast_group = f'239.255.{random.randint(100, 200)}.{random.randint(1, 254)}'
        self._lock = threading.Lock()
        self.diagnostics: list[tuple[float, str, int, str]] = []   # (t, name, level, message)
        self.diag_last: dict[str, tuple[int, str, dict[str, str]]] = {}
        #: every arm/state: (time.monotonic() and time.time() at receipt, stamp s, valid, kappa)
        self.states: list[tuple[float, float, float, bool, tuple[float, ...]]] = []
        self.commands: list[float] = []                            # t recv of cylinders/command
        self.cylinder_state = None
        self.stage_state = None
        self._node = self._executor = self._spin = None
        self._shape = None

    # -- start / stop ------------------------------------------------------------------------
    def _scene_file(self) -> Path:
        from softarm_sim.models.scene import scene_path

        doc = yaml.safe_load(Path(scene_path(self.config.scene)).read_text())
        rate = float(self.config.mocap_rate)
        doc.setdefault('mocap', {})['rate'] = rate
        # the simulator takes a frame every round(physics_rate / rate) steps: a physics rate that
        # is a multiple of the mocap rate gives that rate exactly (1000 Hz would give 125 for 120)
        t = doc.setdefault('time', {})
        t['physics_rate'] = rate * max(1, round(float(t.get('physics_rate', rate)) / rate))
        path = self.run_dir / 'scene.yaml'
        path.write_text(yaml.safe_dump(doc))
        return path

    def _parameters(self) -> dict[str, dict[str, Any]]:
        net = {'command_port': self.command_port, 'data_port': self.data_port,
               'multicast_group': self.multicast_group}
        p: dict[str, dict[str, Any]] = {
            'sim_hardware': {'scene': str(self._scene_file()), 'actuators': 'external'},
            'natnet_server': {**net, 'source': 'topic', 'truth_topic': 'sim/endpoints_truth', 'rate': 0.0,
                              'local_address': '127.0.0.1'},
            'mocap_endpoints': {**net, 'server_address': '127.0.0.1'},
            'state_estimator': {},
            # the emulators are Python on a shared host: they answer late under load (bringup's
            # emulated mode uses the same values)
            'jrk_driver': {'port': self.jrk.url, 'response_timeout': 0.1, 'crc': self.config.crc},
            'rotary_stage': {'port': self.tic.url, 'homing': 'zero_here', 'response_timeout': 0.5},
            'configuration_controller': {},
            'recorder': {'output': str(self.run_dir / 'bag')},
        }
        for name, extra in self.config.params.items():
            p.setdefault(name, {}).update(extra)
        for v in p.values():
            v.setdefault('autostart', True)
        return {n: {'ros__parameters': v} for n, v in p.items()}

    def _command(self, name: str) -> list[str]:
        cmd = [_exe(PACKAGE[name], name), '--ros-args', '--params-file', str(self.run_dir / 'params.yaml')]
        if name == 'sim_hardware':
            cmd += ['-r', 'mocap/endpoints:=sim/endpoints_truth']
        return cmd

    def start_process(self, name: str) -> subprocess.Popen:
        """(Re)start node ``name`` as its own process; its output goes to ``run_dir/NAME.log``."""
        env = dict(os.environ, PYTHONUNBUFFERED='1', RCUTILS_LOGGING_BUFFERED_STREAM='0')
        with open(self.run_dir / f'{name}.log', 'ab') as log:
            p = subprocess.Popen(self._command(name), stdout=log, stderr=subprocess.STDOUT, env=env,
                                 start_new_session=True)
        self.procs[name] = p
        self.killed.discard(name)
        return p

    def start(self, timeout: float = 60.0) -> 'Rig':
        """Start emulators, processes and the client; return once ``arm/state`` flows and every
        driver answers (or raise with the logs' tails)."""
        from softarm_sim.jrk_emulator import JrkEmulator
        from softarm_sim.tic_emulator import TicEmulator

        self.jrk = JrkEmulator(range(16), mode='pty', link=self.run_dir / 'jrk0', initial_feedback=200.0,
                               crc=self.config.crc).start()
        self.jrk_line = NoisyLine(self.jrk.bus)
        self.jrk.server.device = self.jrk_line
        self.tic = TicEmulator(14, mode='pty', link=self.run_dir / 'tic0').start()
        (self.run_dir / 'params.yaml').write_text(yaml.safe_dump(self._parameters()))
        try:
            self._start_client()
            for name in self.config.nodes:
                self.start_process(name)
            self.wait_for(lambda: self.state_rate(1.0) > 0.5 * self.config.mocap_rate
                          and self.cylinder_state is not None and all(self.cylinder_state.connected),
                          timeout, 'arm/state at the mocap rate and all 16 Jrks answering')
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self) -> None:
        """End every process (SIGINT, then SIGKILL), the client and the emulators."""
        for name in reversed(list(self.procs)):
            p = self.procs[name]
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 10.0
        for p in self.procs.values():
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            p.wait(5)
        if self._executor is not None:
            self._executor.shutdown()
            self._spin.join(5.0)
            self._node.destroy_node()
            self._executor = None
        for emu in (self.jrk, self.tic):
            if emu is not None:
                emu.stop()

    def __enter__(self) -> 'Rig':
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- the client ------------------------------------------------------------------------------
    def _start_client(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from softarm_msgs.action import ShapeTarget
        from softarm_msgs.msg import ArmState, CylinderCommand, CylinderState, StageState

        from softarm_ros.actions import ActionClient
        from softarm_ros.executors import MultiThreadedExecutor

        node = rclpy.create_node(f'fault_rig_{os.getpid()}_{id(self) % 100000}', context=self.context)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 100)
        node.create_subscription(ArmState, 'arm/state', self._on_state, 100)
        node.create_subscription(CylinderState, 'cylinders/state', self._on_cylinders, 10)
        node.create_subscription(StageState, 'stage/state', self._on_stage, 10)
        node.create_subscription(CylinderCommand, 'cylinders/command',
                                 lambda m: self.commands.append(time.monotonic()), 100)
        self._shape = ActionClient(node, ShapeTarget, 'arm/shape')
        self._cmd_pub = node.create_publisher(CylinderCommand, 'cylinders/command', 10)
        self._node = node
        self._executor = MultiThreadedExecutor(num_threads=2, context=self.context)
        self._executor.add_node(node)
        self._spin = threading.Thread(target=self._executor.spin, name='rig-client', daemon=True)
        self._spin.start()

    def _on_diag(self, msg) -> None:
        t = time.monotonic()
        with self._lock:
            for st in msg.status:
                level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                prev = self.diag_last.get(st.name)
                if prev is None or prev[0] != level or prev[1] != st.message:
                    self.diagnostics.append((t, st.name, level, st.message))
                self.diag_last[st.name] = (level, st.message, {kv.key: kv.value for kv in st.values})

    def _on_state(self, msg) -> None:
        with self._lock:
            self.states.append((time.monotonic(), time.time(),
                                msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, bool(msg.valid),
                                tuple(msg.curvature)))

    def _on_cylinders(self, msg) -> None:
        self.cylinder_state = msg

    def _on_stage(self, msg) -> None:
        self.stage_state = msg

    # -- observations ------------------------------------------------------------------------------
    def wait_for(self, predicate: Callable[[], bool], timeout: float, what: str) -> float:
        """Wait until ``predicate()``; return the seconds it took; raise with the logs' tails."""
        t0 = time.monotonic()
        while not predicate():
            if time.monotonic() - t0 > timeout:
                raise TimeoutError(f'{what}: not within {timeout} s\n{self.log_tails()}')
            dead = [n for n, p in self.procs.items() if p.poll() is not None and n not in self.killed]
            if dead:
                raise RuntimeError(f'{dead} exited while waiting for {what}\n{self.log_tails()}')
            time.sleep(0.01)
        return time.monotonic() - t0

    def log_tails(self, n: int = 1500) -> str:
        out = []
        for name in self.procs:
            p = self.run_dir / f'{name}.log'
            if p.exists():
                out.append(f'--- {name}:\n' + p.read_text(errors='replace')[-n:])
        return '\n'.join(out)

    def wait_controller_takes_states(self, timeout: float) -> float:
        """Wait for two successive controller reports on ``/diagnostics`` (1/s) with more
        ``arm/state`` accepted and none refused, at level OK: a restarted node is discovered by
        this client before the controller sees it, and a goal sent earlier is refused."""
        name = 'configuration_controller: control'
        last: list = [None]

        def counts():
            report = self.diag_last.get(name)
            try:
                return int(report[2]['stamps_accepted']), int(report[2]['stamps_refused'])
            except (TypeError, KeyError, ValueError):
                return None

        last[0] = counts()

        def takes() -> bool:
            now = counts()
            if now is None or now == last[0]:
                return False
            before, last[0] = last[0], now
            return (before is not None and self.diag_last[name][0] == 0
                    and now[0] > before[0] and now[1] == before[1])

        return self.wait_for(takes, timeout, 'the controller taking arm/state')

    def state_rate(self, window: float) -> float:
        """``arm/state`` messages per second over the last ``window`` s."""
        t = time.monotonic()
        with self._lock:
            return sum(1 for s in self.states[-2000:] if s[0] > t - window) / window

    def died(self) -> list[str]:
        """Processes that ended although nobody killed them."""
        return [n for n, p in self.procs.items() if p.poll() is not None and n not in self.killed]

    def problems_since(self, t0: float) -> list[tuple[float, str, int, str]]:
        """Diagnostics that turned WARN/ERROR after ``t0``: (seconds after t0, name, level, message)."""
        with self._lock:
            return [(t - t0, n, lv, m) for t, n, lv, m in self.diagnostics if t >= t0 and lv >= 1]

    def motors(self) -> dict[str, Any]:
        """The emulated Jrks now: how many motors are energized, targets and feedback (units)."""
        from softarm.protocols import jrk

        devs = [self.jrk.device(n) for n in range(16)]
        return {'energized': sum(1 for d in devs if not d.error_flags_halting and not d.dead),
                'targets': [d.target for d in devs], 'feedback': [round(d.feedback, 1) for d in devs],
                'awaiting_command': sum(1 for d in devs
                                        if d.error_flags_halting & (1 << jrk.ErrorBit.AWAITING_COMMAND))}

    def watch_motors(self, seconds: float, period: float = 0.02) -> dict[str, Any]:
        """Sample :meth:`motors` for ``seconds``: energized min/max, largest target step (units)."""
        samples = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            samples.append(self.motors())
            time.sleep(period)
        steps = [max(abs(a - b) for a, b in zip(s1['targets'], s0['targets']))
                 for s0, s1 in zip(samples, samples[1:])] or [0]
        return {'energized_min': min(s['energized'] for s in samples),
                'energized_max': max(s['energized'] for s in samples),
                'largest_target_step_units': max(steps), 'samples': len(samples)}

    # -- actions -----------------------------------------------------------------------------------
    def send_shape(self, kappa, active=None, timeout: float = 10.0):
        """Send an ``arm/shape`` goal; return its goal handle once accepted."""
        from softarm_msgs.action import ShapeTarget

        if not self._shape.wait_for_server(timeout_sec=timeout):
            raise TimeoutError('arm/shape server not available')
        goal = ShapeTarget.Goal(curvature=[float(k) for k in kappa],
                                active=[bool(a) for a in active] if active is not None else [])
        fut = self._shape.send_goal_async(goal)
        self.wait_for(fut.done, timeout, 'arm/shape goal acceptance')
        handle = fut.result()
        if not handle.accepted:
            raise RuntimeError('arm/shape goal rejected')
        return handle

    def result(self, handle, timeout: float):
        """Wait for a goal's result (``ShapeTarget.Result``)."""
        fut = handle.get_result_async()
        self.wait_for(fut.done, timeout, 'arm/shape result')
        return fut.result().result

    def call_trigger(self, service: str, timeout: float = 5.0):
        from std_srvs.srv import Trigger

        cli = self._node.create_client(Trigger, service)
        try:
            if not cli.wait_for_service(timeout_sec=timeout):
                raise TimeoutError(f'{service} not available')
            fut = cli.call_async(Trigger.Request())
            self.wait_for(fut.done, timeout, service)
            return fut.result()
        finally:
            self._node.destroy_client(cli)

    def change_state(self, node: str, label: str, timeout: float = 5.0) -> bool:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        cli = self._node.create_client(ChangeState, f'/{node}/change_state')
        try:
            if not cli.wait_for_service(timeout_sec=timeout):
                raise TimeoutError(f'/{node}/change_state not available')
            fut = cli.call_async(ChangeState.Request(transition=Transition(label=label)))
            self.wait_for(fut.done, timeout, f'{node} {label}')
            return bool(fut.result().success)
        finally:
            self._node.destroy_client(cli)

    def publish_command(self, positions) -> None:
        """Publish a ``cylinders/command`` as any node on the graph could."""
        from softarm_msgs.msg import CylinderCommand

        self._cmd_pub.publish(CylinderCommand(position=[float(x) for x in positions]))

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        self.killed.add(name)
        try:
            os.killpg(self.procs[name].pid, sig)
        except ProcessLookupError:
            pass
        self.procs[name].wait(10)

    def rss(self) -> dict[str, int]:
        """Resident memory of every running process, bytes."""
        return {n: process_rss(p.pid) for n, p in self.procs.items() if p.poll() is None}

    def cpu_seconds(self) -> dict[str, float]:
        """User + system CPU time of every running process, s."""
        out = {}
        tick = os.sysconf('SC_CLK_TCK')
        for n, p in self.procs.items():
            try:
                fields = Path(f'/proc/{p.pid}/stat').read_text().rsplit(')', 1)[1].split()
                out[n] = (int(fields[11]) + int(fields[12])) / tick
            except (OSError, IndexError, ValueError):
                pass
        return out

    # -- mocap faults ------------------------------------------------------------------------------
    def capture_frame(self, timeout: float = 5.0) -> bytes:
        """One real NatNet frame datagram off the rig's multicast stream."""
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((self.multicast_group, self.data_port))
        s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                     socket.inet_aton(self.multicast_group) + socket.inet_aton('127.0.0.1'))
        s.settimeout(timeout)
        try:
            while True:
                data = s.recv(65536)
                if data[:2] == struct.pack('<H', 7):     # NAT_FRAMEOFDATA
                    return data
        finally:
            s.close()

    def natnet_socket(self, source: str = '127.0.0.1') -> socket.socket:
        """A UDP socket bound to ``source`` that sends to the mocap data stream."""
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(source))
        s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        s.bind((source, 0))
        return s

    def send_datagrams(self, datagrams, source: str = '127.0.0.1', rate: float = 0.0) -> int:
        """Send datagrams to the mocap data stream (multicast group : data port) from
        ``source``; ``rate`` per second (0 = as fast as the socket takes them)."""
        n = 0
        with self.natnet_socket(source) as s:
            t0 = time.monotonic()
            for d in datagrams:
                try:
                    s.sendto(d, (self.multicast_group, self.data_port))
                    n += 1
                except OSError:
                    time.sleep(0.001)
                if rate:
                    ahead = t0 + n / rate - time.monotonic()
                    if ahead > 0:
                        time.sleep(ahead)
        return n


def fuzzed_datagrams(template: bytes, n: int, seed: int = 0):
    """``n`` datagrams made from a real frame: truncations, bit flips, huge counts, NaN
    positions, random bytes, in turn."""
    rng = random.Random(seed)
    nan = struct.pack('<f', math.nan)
    for i in range(n):
        d = bytearray(template)
        kind = i % 5
        if kind == 0:
            d = d[:rng.randrange(len(d))]
        elif kind == 1:
            for _ in range(rng.randint(1, 8)):
                j = rng.randrange(len(d))
                d[j] ^= 1 << rng.randrange(8)
        elif kind == 2:
            j = rng.randrange(4, max(5, len(d) - 4))
            d[j:j + 4] = struct.pack('<i', rng.choice([2**31 - 1, -1, 2**20, 65535]))
        elif kind == 3:
            for _ in range(rng.randint(1, 6)):
                j = rng.randrange(8, max(9, len(d) - 4))
                d[j:j + 4] = nan
        else:
            d = bytearray(rng.randbytes(rng.randint(0, 600)))
        yield bytes(d)


def spoofed_frames(template: bytes, n: int):
    """Valid-looking frames with every rigid body moved 5 cm along x (another shape)."""
    from softarm.protocols import natnet as nn

    for v in nn.SUPPORTED_VERSIONS[::-1]:
        try:
            frame = nn.decode_frame(template[4:], v)
            break
        except nn.NatNetError:
            continue
    else:
        raise RuntimeError('captured frame decodes with no supported version')
    moved = tuple(dataclasses.replace(rb, position=(rb.position[0] + 0.05, *rb.position[1:]))
                  for rb in frame.rigid_bodies)
    for k in range(n):
        yield nn.encode_frame(dataclasses.replace(frame, frame_number=frame.frame_number + 1000 + k,
                                                  rigid_bodies=moved), v)
