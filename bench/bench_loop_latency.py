"""End-to-end loop latency: a camera's mid-exposure → the first "Set target" byte on the Jrk wire.

The ``hardware`` graph, every node its installed executable in its own process, as bringup starts
them: ``natnet_server`` (scripted arm, NatNet 4.1 multicast on loopback, ``latency`` 0: the
frame's ``stamp_camera_mid_exposure`` is the moment it is sent) → ``mocap_endpoints`` →
``state_estimator`` → ``configuration_controller`` (running an ``arm/shape`` goal this process
sends, ``goal_timeout`` long enough that it runs all the window) → ``jrk_driver`` → the byte-exact
16-Jrk emulator of :mod:`softarm_sim.jrk_emulator` on a pseudo-terminal in this process, paced at
115200 baud, behind :class:`softarm_sim.rig.NoisyLine` (no noise) whose ``tap`` stamps every byte
the driver sends with its wire time.

Against it, in the same run (``--modes graph echo``): the **echo floor**, the same chain with each
node replaced by a bare rclpy echo of the same message types on the same executor
(``softarm_ros.executors.events_executor``): a UDP reader that publishes the frame's stamp as
``mocap/endpoints``, two subscriber→publishers (``arm/state``, ``cylinders/command``) and a
subscriber that writes one "Set target" to the pty. What the floor costs is rclpy + Fast DDS +
Python + the wire on this machine; the graph's cost above it is the nodes' own.

What is measured, per answered frame (ns, ``CLOCK_REALTIME``; this process polls raw samples of
``mocap/endpoints``, ``arm/state`` and ``cylinders/command`` with their DDS ``source_timestamp``
(the publisher's write) and ``received_timestamp`` (arrival here), and sniffs the multicast
frames for their mid-exposure stamp):

- ``exposure_to_wire``: the wire time of the first byte of the first "Set target" packet that
  carries a value of the command answering the frame (a channel whose target differs from the
  previous command's), minus the frame's mid-exposure stamp;
- stages: ``udp_parse`` (exposure → ``mocap/endpoints`` written), ``hop1`` (→ received),
  ``estimate`` (→ ``arm/state`` written), ``hop2``, ``control`` (→ ``cylinders/command`` written),
  ``hop3``, ``serial_write`` (→ on the wire). Arrival here stands for arrival at the next node
  (both are readers of the same write on this host);
- ``frames``: sent in the window; ``answered`` (a "Set target" carried its command),
  ``skipped`` = frames − answered, split into ``no_command`` (no ``cylinders/command`` came for
  the frame: the controller answered a newer state, or something upstream lost it) and
  ``superseded`` (a command came, but a newer one reached the wire first);
- ``controller_states_skipped``: the controller's own count (``/diagnostics``) of ``arm/state``
  samples it did not answer because a newer one was already waiting;
- CPU % of one core per process over the window (utime + stime), and ``uptime``'s 1-minute load.

``controller_callback``: the controller's ``arm/state`` callback, CPU per cycle in this process
(the least of 15 batches of 300), against the core step alone and an echo callback.

``bus_only``: the serial write path alone (ROS-free, 8 s): the driver's bus worker on the same
emulator, all 16 targets changed 360 times a second; ``set_targets`` → the first "Set target" byte
carrying the new value, the bus cycles and reads it still makes per second.

Matching a packet to a command: the driver's calibration (the installed default, as the driver
loads it) turns each command into the 16 targets it sends; the driver runs with ``max_rate`` 0
(no slew limit: with it the targets on the wire ramp and carry no command's value).

    scripts/run.sh python bench/bench_loop_latency.py [--duration 20] [--rates 120 360] [--modes graph echo]

Writes ``bench/results/loop_latency.json``: per rate the graph's and the echo floor's figures and
``rates["360"]["p99_ratio_vs_echo"]`` (graph p99 / echo p99 of exposure → wire). The defaults run
in about 3 minutes.
"""
from __future__ import annotations

import argparse
import bisect
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import stop_process_groups, table, write_result  # noqa: E402

WARMUP = 4.0        # s after the first command before measuring (goal running, caches warm)
POLL = 0.01         # s between takes of the polled readers (depth 2000: 5.5 s at 360 Hz)
TAIL = 0.5          # s at the end of the window whose answers may still be in flight
SLACK_NS = 1_000_000   # a packet may precede this process's receipt of its command by this much
GRAPH = ('natnet_server', 'mocap_endpoints', 'state_estimator', 'configuration_controller', 'jrk_driver')
ECHO_ROLES = ('mocap', 'estimator', 'controller', 'driver')
STAGES = ('udp_parse', 'hop1', 'estimate', 'hop2', 'control', 'hop3', 'serial_write')
N_CYL = 16
GOAL = [1.0, -4.0, 8.0, 2.0]       # arm/shape goal, 1/m (the scripted arm waves around [2, -5, 10, 3])


def _exe(pkg: str, name: str) -> str:
    from ament_index_python.packages import get_package_prefix

    return str(Path(get_package_prefix(pkg)) / 'lib' / pkg / name)


def _cpu_seconds(pid: int) -> float:
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _hold_domain(domain: int) -> int:
    """Hold conftest.py's lock on ``domain`` so that no test picks it meanwhile."""
    import fcntl

    d = Path(os.environ.get('SOFTARM_DOMAIN_LOCK_DIR', '/tmp/softarm-domain-locks'))
    d.mkdir(parents=True, exist_ok=True)
    fd = os.open(d / f'{domain}.lock', os.O_CREAT | os.O_RDWR, 0o666)
    fcntl.flock(fd, fcntl.LOCK_EX)
    return fd


def _calibration():
    from softarm_drivers.calibration import Calibration, default_max_volume
    from softarm_drivers.jrk_driver import default_calibration_file

    return Calibration.from_yaml(default_calibration_file(), N_CYL, default_max_volume=default_max_volume(N_CYL))


# ------------------------------------------------------------------------------ the echo nodes

def _echo_position(stamp_ns: int) -> list[float]:
    """Cylinder positions (m) the echo controller sends: channel 0 changes with every stamp."""
    x0 = 0.005 + 0.06 * ((stamp_ns // 100_000) % 997) / 997.0
    return [x0] + [0.03] * (N_CYL - 1)


def echo_main(role: str, ns) -> int:
    """One bare echo node (``--echo ROLE``): the least rclpy + DDS work that passes a frame on."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from softarm_msgs.msg import ArmState, CylinderCommand, SegmentEndpoints

    from softarm_perception.conversions import sensor_qos
    from softarm_ros.executors import events_executor, spin_until_shutdown

    from softarm.protocols import jrk
    from softarm.protocols import natnet as nn

    rclpy.init()
    node = rclpy.create_node(f'echo_{role}')
    try:
        if role == 'mocap':
            pub = node.create_publisher(SegmentEndpoints, 'mocap/endpoints', sensor_qos(10))
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind((ns.group, ns.data_port))
            s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                         socket.inet_aton(ns.group) + socket.inet_aton('127.0.0.1'))
            s.settimeout(0.2)
            msg = SegmentEndpoints()
            msg.header.frame_id = 'arm_base'
            while rclpy.ok():
                try:
                    data = s.recv(65536)
                except socket.timeout:
                    continue
                if len(data) < 40 or data[0] != nn.NAT_FRAMEOFDATA:
                    continue
                at = nn.stamp_transmit_at(len(data), (4, 1)) - 16     # stamp_camera_mid_exposure
                t = int.from_bytes(data[at:at + 8], 'little')
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 1_000_000_000)
                msg.frame_number = int.from_bytes(data[4:8], 'little')
                pub.publish(msg)
            return 0
        ex = events_executor()
        if role == 'estimator':
            pub = node.create_publisher(ArmState, 'arm/state', 10)

            def on_endpoints(m):
                out = ArmState(header=m.header, curvature=[0.0] * 4, valid=True)
                pub.publish(out)
            node.create_subscription(SegmentEndpoints, 'mocap/endpoints', on_endpoints, sensor_qos(10))
        elif role == 'controller':
            pub = node.create_publisher(CylinderCommand, 'cylinders/command', 10)

            def on_state(m):
                t = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                pub.publish(CylinderCommand(header=m.header, position=_echo_position(t)))
            node.create_subscription(ArmState, 'arm/state', on_state, 1)
        elif role == 'driver':
            import serial

            cal = _calibration()
            port = serial.serial_for_url(ns.port, baudrate=115200, timeout=0.002, write_timeout=1.0)

            def on_command(m):
                units = cal.to_target(cal.clamp(np.asarray(m.position, float))[0])
                port.write(jrk.set_target(int(units[0]), 0))
            node.create_subscription(CylinderCommand, 'cylinders/command', on_command, 10)
        ex.add_node(node)
        spin_until_shutdown(ex, node.context)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# ------------------------------------------------------------------------------ one run

class Tap:
    """Bytes the emulated bus receives, with their wire times (monotonic s), for parsing after."""

    def __init__(self) -> None:
        self.bytes: list[tuple[int, float]] = []
        self.on = False

    def __call__(self, byte: int, t: float) -> None:
        if self.on:
            self.bytes.append((byte, t))

    def set_targets(self, mono_to_real_ns: int) -> list[tuple[int, int, int]]:
        """Every "Set target" on the wire: (wire ns of its first byte (CLOCK_REALTIME), device, target)."""
        from softarm.protocols import jrk
        from softarm.protocols.pololu import Packet

        parser = jrk.make_parser()
        out, start = [], 0.0
        for b, t in self.bytes:
            if b & 0x80:          # a command byte (0xAA in the Pololu protocol) starts a packet
                start = t
            for p in parser.feed(b):
                if isinstance(p, Packet) and jrk.Cmd.SET_TARGET <= p.command < jrk.Cmd.SET_TARGET + 32 and p.data:
                    out.append((int(start * 1e9) + mono_to_real_ns, p.device,
                                (p.command & 0x1F) | (p.data[0] << 5)))
        return out


def _graph_params(ns_net: dict, port: str, rate: float) -> dict:
    return {
        'natnet_server': {**ns_net, 'rate': float(rate), 'kappa': [2.0, -5.0, 10.0, 3.0], 'wave_amplitude': 2.0,
                          'latency': 0.0, 'local_address': '127.0.0.1'},
        'mocap_endpoints': {**ns_net, 'server_address': '127.0.0.1', 'autostart': True},
        'state_estimator': {},
        'configuration_controller': {'goal_timeout': 3600.0},
        # the emulator is Python on a shared host: it answers late under load (as in the rig)
        'jrk_driver': {'port': port, 'response_timeout': 0.1, 'max_rate': 0.0, 'autostart': True},
    }


def run_one(mode: str, rate: float, duration: float, log_dir: Path) -> dict:
    import rclpy
    import yaml
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from softarm_msgs.action import ShapeTarget
    from softarm_msgs.msg import ArmState, CylinderCommand, SegmentEndpoints

    from softarm_perception.conversions import sensor_qos
    from softarm_ros.actions import ActionClient
    from softarm_sim.jrk_emulator import JrkEmulator
    from softarm_sim.rig import NoisyLine

    from softarm.protocols import natnet as nn

    tag = f'{mode}-{int(rate)}'
    cmd_port, data_port = _free_port(), _free_port()
    group = f'239.255.{random.randint(100, 200)}.{random.randint(1, 254)}'
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    emu = JrkEmulator(range(N_CYL), mode='pty', link=log_dir / f'jrk-{tag}', initial_feedback=200.0).start()
    tap = Tap()
    line = NoisyLine(emu.bus)
    line.tap = tap
    emu.server.device = line
    net = {'command_port': cmd_port, 'data_port': data_port, 'multicast_group': group}
    params = _graph_params(net, emu.url, rate)
    (log_dir / f'params-{tag}.yaml').write_text(yaml.safe_dump(
        {n: {'ros__parameters': v} for n, v in params.items()}))
    pfile = ['--ros-args', '--params-file', str(log_dir / f'params-{tag}.yaml')]
    specs = {'natnet_server': [_exe('softarm_sim', 'natnet_server'), *pfile]}
    if mode == 'graph':
        for name in GRAPH[1:]:
            pkg = {'mocap_endpoints': 'softarm_perception', 'state_estimator': 'softarm_perception',
                   'configuration_controller': 'softarm_control', 'jrk_driver': 'softarm_drivers'}[name]
            specs[name] = [_exe(pkg, name), *pfile]
    else:
        for role in ECHO_ROLES:
            specs[f'echo_{role}'] = [sys.executable, str(Path(__file__).resolve()), '--echo', role,
                                     '--group', group, '--data-port', str(data_port), '--port', emu.url]

    sent: dict[int, tuple[int, int]] = {}     # frame number -> (mid exposure ns, transmit ns)
    stop = threading.Event()
    sniff = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sniff.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sniff.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sniff.bind((group, data_port))
    sniff.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, socket.inet_aton(group) + socket.inet_aton('127.0.0.1'))
    sniff.settimeout(0.2)

    def sniffer():
        while not stop.is_set():
            try:
                data = sniff.recv(65536)
            except socket.timeout:
                continue
            if len(data) < 40 or data[0] != nn.NAT_FRAMEOFDATA:
                continue
            at = nn.stamp_transmit_at(len(data), (4, 1))
            sent[int.from_bytes(data[4:8], 'little', signed=True)] = (
                int.from_bytes(data[at - 16:at - 8], 'little'), int.from_bytes(data[at:at + 8], 'little'))

    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env['ROS_DOMAIN_ID']))
    node = rclpy.create_node(f'bench_loop_{os.getpid()}', context=ctx)
    poller = rclpy.create_node(f'bench_loop_poll_{os.getpid()}', context=ctx)   # on no executor
    raw: dict[str, list] = {'endpoints': [], 'state': [], 'command': []}
    polled = [(poller.create_subscription(SegmentEndpoints, 'mocap/endpoints', lambda m: None, sensor_qos(2000),
                                          raw=True), raw['endpoints']),
              (poller.create_subscription(ArmState, 'arm/state', lambda m: None, 2000, raw=True), raw['state']),
              (poller.create_subscription(CylinderCommand, 'cylinders/command', lambda m: None, 2000, raw=True),
               raw['command'])]
    diag: dict[str, dict[str, str]] = {}

    def on_diag(msg) -> None:
        for st in msg.status:
            diag[st.name] = {kv.key: kv.value for kv in st.values}
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    shape = ActionClient(node, ShapeTarget, 'arm/shape')
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)

    def pump(seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            for sub, out in polled:
                with sub.handle:
                    while (got := sub.handle.take_message(sub.msg_type, True)) is not None:
                        out.append((int(got[1]['source_timestamp']), int(got[1]['received_timestamp']), got[0]))
            ex.spin_once(timeout_sec=0.0)
            if time.monotonic() >= end:
                return
            time.sleep(POLL)

    def wait(pred, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not pred():
            for n, p in procs.items():
                if p.poll() is not None:
                    raise RuntimeError(f'{n} exited ({p.returncode}) while waiting for {what}; logs in {log_dir}')
            if time.monotonic() > deadline:
                raise RuntimeError(f'{what}: not within {timeout} s; logs in {log_dir}')
            pump(0.05)

    procs: dict[str, subprocess.Popen] = {}
    th = threading.Thread(target=sniffer, daemon=True)
    goal_sent = None
    try:
        for name, cmd in specs.items():
            with open(log_dir / f'{name}-{tag}.log', 'wb') as log:
                procs[name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                                               start_new_session=True)
        th.start()
        wait(lambda: raw['state'], 60.0, 'arm/state')
        if mode == 'graph':
            wait(lambda: shape.server_is_ready(), 30.0, 'arm/shape server')
            goal_sent = shape.send_goal_async(ShapeTarget.Goal(curvature=GOAL))
            wait(goal_sent.done, 30.0, 'goal acceptance')
        wait(lambda: raw['command'], 30.0, 'cylinders/command')
        pump(WARMUP)
        for v in raw.values():
            v.clear()
        tap.on = True
        load = os.getloadavg()[0]
        w0 = time.time_ns()
        cpu0 = {n: _cpu_seconds(p.pid) for n, p in procs.items()}
        cpu0['bench'] = _cpu_seconds(os.getpid())
        skipped0 = _controller_skipped(diag)
        t0 = time.monotonic()
        pump(duration)
        wall = time.monotonic() - t0
        cpu1 = {n: _cpu_seconds(p.pid) for n, p in procs.items()}
        cpu1['bench'] = _cpu_seconds(os.getpid())
        w1 = time.time_ns()
        pump(1.5)                     # in-flight answers, one more /diagnostics
        tap.on = False
        skipped1 = _controller_skipped(diag)
        load = round((load + os.getloadavg()[0]) / 2, 2)
        dead = [n for n, p in procs.items() if p.poll() is not None]
    finally:
        stop.set()
        stop_process_groups(procs.values())
        th.join(1)
        sniff.close()
        ex.shutdown()
        node.destroy_node()
        poller.destroy_node()
        ctx.try_shutdown()
        emu.stop()
    if dead:
        raise RuntimeError(f'{dead} exited during the measurement; logs in {log_dir}')

    mono_to_real = time.time_ns() - time.monotonic_ns()
    packets = tap.set_targets(mono_to_real)
    return _analyse(mode, rate, wall, w0, w1, sent, raw, packets, cpu0, cpu1, load,
                    None if skipped0 is None or skipped1 is None else skipped1 - skipped0)


def bus_only(rate: float, duration: float, log_dir: Path) -> dict:
    """The serial write path alone, without ROS: :class:`softarm_drivers.jrk_bus.JrkBusWorker` on
    the paced emulator, all 16 targets changed ``rate`` times a second (a new value each time);
    latency = ``set_targets`` → the first "Set target" byte carrying the new value on the wire."""
    from softarm_drivers.jrk_bus import WRITE_LEAD, BusConfig, JrkBusWorker, PortConfig
    from softarm_sim.jrk_emulator import JrkEmulator
    from softarm_sim.rig import NoisyLine

    tap = Tap()
    with JrkEmulator(range(N_CYL), link=log_dir / 'jrk-bus-only') as emu:
        line = NoisyLine(emu.bus)
        line.tap = tap
        emu.server.device = line
        w = JrkBusWorker(PortConfig(emu.url, tuple(range(N_CYL)), tuple(range(N_CYL))),
                         BusConfig(reads_per_cycle=4, response_timeout=0.1))
        w.open()
        if not all(w.probe().values()):
            raise RuntimeError('the emulated Jrks did not answer')
        w.set_commanding(True)
        w.set_targets({i: 1000 for i in range(N_CYL)})
        w.start()
        try:
            while w.stats.cycles < 10:
                time.sleep(0.01)
            tap.on = True
            sets = []
            t0 = time.monotonic()
            c0, r0 = w.stats.cycles, w.stats.state_reads
            k = 0
            while time.monotonic() - t0 < duration:
                v = 1000 + k % 2000
                k += 1
                sets.append((time.monotonic_ns(), v))
                w.set_targets({i: v for i in range(N_CYL)})
                time.sleep(max(0.0, t0 + k / rate - time.monotonic()))     # the command rate
            wall = time.monotonic() - t0
            cycles, reads = w.stats.cycles - c0, w.stats.state_reads - r0
            time.sleep(0.2)                                  # the last answers onto the wire
            tap.on = False
        finally:
            w.stop()
    packets = tap.set_targets(0)
    times = [p[0] for p in packets]
    lat = []
    for ts, v in sets:
        j = bisect.bisect_left(times, ts)
        for q in range(j, min(j + 200, len(packets))):
            if packets[q][2] == v:
                lat.append(packets[q][0] - ts)
                break
    a = np.asarray(lat, float) * 1e-6
    return {'rate_hz': rate, 'write_lead_ms': WRITE_LEAD * 1e3, 'commands': len(sets), 'answered': int(a.size),
            'p50_ms': round(float(np.percentile(a, 50)), 3), 'p99_ms': round(float(np.percentile(a, 99)), 3),
            'max_ms': round(float(a.max()), 3), 'bus_cycles_per_s': round(cycles / wall, 1),
            'reads_per_s': round(reads / wall, 1), 'load_avg_1min': os.getloadavg()[0]}


def controller_callback(batches: int = 15, size: int = 300) -> dict:
    """CPU time of ``configuration_controller``'s ``arm/state`` callback per control cycle (a goal
    running, feed-forward on, both publishes), of the core step alone, and of an echo callback
    (build and publish a 16-entry ``CylinderCommand``) in the same process: the least thread CPU
    of ``batches`` batches of ``size`` calls each (the least disturbed by the other work on the
    machine), µs per call."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from softarm_msgs.msg import ArmState, CylinderCommand

    from softarm_control.configuration_controller import make_node

    ctx = Context()
    rclpy.init(context=ctx)
    node = make_node(context=ctx, parameter_overrides=[Parameter('goal_timeout', value=3600.0),
                                                       Parameter('stale_timeout', value=60.0)])
    try:
        def state(i):
            m = ArmState(curvature=[0.0, 0.05 * np.sin(i), -0.05 * np.cos(i), 0.1 * np.sin(0.3 * i)],
                         length=[0.1] * 4, valid=True)
            m.header.stamp = node.get_clock().now().to_msg()
            return m
        node._on_state(state(0))
        node.loop.start(np.array([0.0, 2.0, -2.0, 4.0]), np.array([False, True, True, True]), 0.01, 0.01, 0.05,
                        node._loop_time(node._now()), node._meas)
        echo_pub = node.create_publisher(CylinderCommand, 'bench/echo', 10)

        def echo(m):
            echo_pub.publish(CylinderCommand(header=m.header, position=[0.0] * N_CYL))

        def batch(f, args) -> float:
            t0 = time.thread_time()
            for x in args:
                f(x)
            return (time.thread_time() - t0) / len(args)
        cb, core, ech = [], [], []
        k = np.zeros(4)
        for b in range(batches):
            msgs = [state(i) for i in range(size)]
            c0 = node.cycles
            cb.append(batch(node._on_state, msgs))
            if node.cycles - c0 != size:
                raise RuntimeError(f'{node.cycles - c0} control cycles for {size} states')
            core.append(batch(lambda i: node.loop.step(1e6 + i / 120.0, k), range(b * size, (b + 1) * size)))
            ech.append(batch(echo, msgs))
        out = {'callback_us': round(min(cb) * 1e6, 1), 'callback_median_us': round(float(np.median(cb)) * 1e6, 1),
               'core_step_us': round(min(core) * 1e6, 1), 'echo_callback_us': round(min(ech) * 1e6, 1),
               'load_avg_1min': os.getloadavg()[0]}
        out['callback_over_echo'] = round(out['callback_us'] / out['echo_callback_us'], 2)
        return out
    finally:
        node.destroy_node()
        ctx.try_shutdown()


def _controller_skipped(diag: dict) -> int | None:
    for name, values in diag.items():
        if name.startswith('configuration_controller') and 'states_skipped' in values:
            return int(values['states_skipped'])
    return None


def _stamp_ns(m) -> int:
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def _analyse(mode, rate, wall, w0, w1, sent, raw, packets, cpu0, cpu1, load, ctrl_skipped) -> dict:
    from rclpy.serialization import deserialize_message
    from softarm_msgs.msg import ArmState, CylinderCommand, SegmentEndpoints

    cal = _calibration()
    ep = {}        # stamp -> (frame, source ns, received ns)
    for src, rcv, data in raw['endpoints']:
        m = deserialize_message(data, SegmentEndpoints)
        ep.setdefault(_stamp_ns(m), (int(m.frame_number), src, rcv))
    st = {}        # stamp -> (source, received)
    for src, rcv, data in raw['state']:
        st.setdefault(_stamp_ns(deserialize_message(data, ArmState)), (src, rcv))
    cmds = []      # (received ns, source ns, stamp, units (16,))
    for src, rcv, data in raw['command']:
        m = deserialize_message(data, CylinderCommand)
        x = np.asarray(m.position, float)
        if x.shape != (N_CYL,):
            continue
        cmds.append((rcv, src, _stamp_ns(m), cal.to_target(cal.clamp(x)[0]).astype(int)))
    cmds.sort(key=lambda c: c[0])
    recv_times = [c[0] for c in cmds]
    answered: dict[int, int] = {}    # index into cmds -> wire ns
    devices = {d: i for i, d in enumerate(range(N_CYL))}
    for wire, dev, target in packets:
        ch = devices.get(dev)
        if ch is None:
            continue
        j = bisect.bisect_right(recv_times, wire + SLACK_NS) - 1
        # the newest command before it that asked this channel for this value, new at that command
        for k in range(j, max(-1, j - 64), -1):
            u = cmds[k][3]
            if u[ch] == target:
                if (k == 0 or cmds[k - 1][3][ch] != target) and k not in answered:
                    answered[k] = wire
                break
    frames = sorted(n for n, (e, tx) in sent.items() if w0 <= tx <= w1 - int(TAIL * 1e9))
    cmd_of_stamp = {}
    for k, c in enumerate(cmds):
        cmd_of_stamp.setdefault(c[2], k)
    frame_of_stamp = {v[0]: s for s, v in ep.items()}
    rows = {s: [] for s in ('exposure_to_wire', 'exposure_to_state', *STAGES)}
    no_command = no_state = superseded = 0
    for n in frames:
        stamp = frame_of_stamp.get(n)
        k = cmd_of_stamp.get(stamp) if stamp is not None else None
        if k is None:
            no_command += 1
            no_state += stamp not in st
            continue
        if k not in answered:
            superseded += 1
            continue
        e = sent[n][0]
        wire = answered[k]
        _, p1, r1 = ep[stamp]
        p2, r2 = st.get(stamp, (np.nan, np.nan))
        r3, p3 = cmds[k][0], cmds[k][1]
        rows['exposure_to_wire'].append(wire - e)
        rows['exposure_to_state'].append(r2 - e)
        for name, v in zip(STAGES, (p1 - e, r1 - p1, p2 - r1, r2 - p2, p3 - r2, r3 - p3, wire - r3)):
            rows[name].append(v)

    def stats(v) -> dict:
        a = np.asarray(v, float) * 1e-6
        a = a[np.isfinite(a)]
        if not a.size:
            return {'p50_ms': float('nan'), 'p99_ms': float('nan'), 'max_ms': float('nan')}
        return {'p50_ms': round(float(np.percentile(a, 50)), 3), 'p99_ms': round(float(np.percentile(a, 99)), 3),
                'max_ms': round(float(a.max()), 3)}

    # NatNet -> arm/state as bench_perception measures it (from the packet leaving the server)
    to_state = [st[s][1] - sent[n][1] for n in frames if (s := frame_of_stamp.get(n)) in st]
    out = {'mode': mode, 'rate_hz': rate, 'duration_s': round(wall, 1), 'frames': len(frames),
           'answered': len(rows['exposure_to_wire']), 'skipped': len(frames) - len(rows['exposure_to_wire']),
           'no_command': no_command, 'no_state': no_state, 'superseded': superseded, 'controller_states_skipped': ctrl_skipped,
           **{f'exposure_to_wire_{k}': v for k, v in stats(rows['exposure_to_wire']).items()},
           **{f'natnet_to_state_{k}': v for k, v in stats(to_state).items()},
           'stages': {s: stats(rows[s]) for s in STAGES},
           'cpu_pct': {n: round(100.0 * (cpu1[n] - cpu0[n]) / wall, 1) for n in cpu1},
           'load_avg_1min': load}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=20.0, help='measurement window per run, s')
    ap.add_argument('--rates', type=float, nargs='+', default=[120.0, 360.0])
    ap.add_argument('--modes', nargs='+', default=['graph', 'echo'], choices=('graph', 'echo'))
    ap.add_argument('--name', default='loop_latency', help='result name (bench/results/NAME.json)')
    ap.add_argument('--no-bus', dest='bus', action='store_false',
                    help='skip the ROS-free measurement of the serial write path (8 s)')
    ap.add_argument('--echo', choices=ECHO_ROLES, help=argparse.SUPPRESS)
    ap.add_argument('--group', help=argparse.SUPPRESS)
    ap.add_argument('--data-port', type=int, help=argparse.SUPPRESS)
    ap.add_argument('--port', help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.echo:
        return echo_main(a.echo, a)
    os.environ['ROS_DOMAIN_ID'] = os.environ.get('ROS_DOMAIN_ID') or str(random.randint(102, 160))
    domain_fd = _hold_domain(int(os.environ['ROS_DOMAIN_ID']))  # noqa: F841 (held until exit)
    log_dir = Path(os.environ.get('TMPDIR', '/tmp')) / f'bench_loop_latency_{os.getpid()}'
    log_dir.mkdir(parents=True, exist_ok=True)
    uptime = Path('/proc/loadavg').read_text().split()[:3]
    bus = bus_only(360.0, 8.0, log_dir) if a.bus else None
    callback = controller_callback()
    runs, rates = [], {}
    for r in a.rates:
        per = {}
        for mode in a.modes:
            row = run_one(mode, r, a.duration, log_dir)
            runs.append(row)
            per[mode] = row
        entry = {m: row for m, row in per.items()}
        if 'graph' in per and 'echo' in per:
            g, e = per['graph'], per['echo']
            entry['p99_ratio_vs_echo'] = round(g['exposure_to_wire_p99_ms'] / e['exposure_to_wire_p99_ms'], 3)
            entry['p50_ratio_vs_echo'] = round(g['exposure_to_wire_p50_ms'] / e['exposure_to_wire_p50_ms'], 3)
        rates[str(int(r))] = entry
    path = write_result(a.name, {
        'what': 'NatNet mid-exposure stamp -> first "Set target" byte answering the frame on the Jrk wire '
                '(pty, 115200 baud paced); graph = the hardware nodes, one process each; echo = bare rclpy echoes',
        'goal': 'exposure->wire p99 <= 1.5 x echo at 360 Hz; NatNet->arm/state p99 <= 2 ms at 360 Hz',
        'command': 'scripts/run.sh python bench/bench_loop_latency.py ' + ' '.join(sys.argv[1:] if argv is None else argv),
        'load_avg_at_start': uptime, 'rates': rates, 'bus_only': bus, 'controller_callback': callback})
    flat = [{'mode': r['mode'], 'rate_hz': r['rate_hz'], 'frames': r['frames'], 'answered': r['answered'],
             'no_cmd': r['no_command'], 'superseded': r['superseded'], 'ctrl_skip': r['controller_states_skipped'],
             'p50_ms': r['exposure_to_wire_p50_ms'], 'p99_ms': r['exposure_to_wire_p99_ms'],
             'max_ms': r['exposure_to_wire_max_ms'], 'state_p99_ms': r['natnet_to_state_p99_ms'],
             'load': r['load_avg_1min']} for r in runs]
    print(table(flat))
    stage_rows = [{'mode': r['mode'], 'rate_hz': r['rate_hz'],
                   **{s: f"{r['stages'][s]['p50_ms']:.3g}/{r['stages'][s]['p99_ms']:.3g}" for s in STAGES}}
                  for r in runs]
    print('\nstages, p50/p99 ms')
    print(table(stage_rows))
    print('\nCPU % of one core')
    for mode in a.modes:
        print(table([{'mode': r['mode'], 'rate_hz': r['rate_hz'], **r['cpu_pct']} for r in runs if r['mode'] == mode]))
    print('\ncontroller arm/state callback, CPU per cycle (goal: <= 150 us)')
    print(table([callback]))
    if bus is not None:
        print('\nserial write path alone (jrk_bus, 360 commands/s, ROS-free)')
        print(table([bus]))
    for k, v in rates.items():
        if 'p99_ratio_vs_echo' in v:
            print(f'{k} Hz: exposure->wire p99 ratio vs echo {v["p99_ratio_vs_echo"]}')
    print(f'-> {path}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
