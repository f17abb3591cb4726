"""End-to-end latency of the perception chain, NatNet packet → ``arm/state`` in another process.

Three processes from the install tree: ``natnet_server`` (scripted arm, NatNet 4.1 multicast on
loopback, capture-to-transmit latency 0), ``mocap_endpoints`` (real NatNet client) and
``state_estimator``; this process joins the same multicast group to see every frame leave the
server, and subscribes ``arm/state``.

- latency of a state = its arrival here (the DDS reader's ``received_timestamp`` of the sample,
  so that this process's own executor backlog is not counted) minus
  the ``stamp_transmit`` of the frame it came from; ``natnet_server``'s host clock is
  ``CLOCK_REALTIME`` in ns, so that stamp is the time the packet left it. A state is matched to
  its frame exactly: this process also subscribes ``mocap/endpoints`` (``frame_number`` ↔
  ``header.stamp``) and ``state_estimator`` copies that stamp into ``arm/state``. The same is
  reported for ``mocap/endpoints`` (packet → endpoints, one hop less).
- lost = frames seen leaving the server in the measurement window that produced no ``arm/state``.
- CPU = (utime + stime) of each node's process over the window / window length, % of one core;
  ``cpu_threads_pct`` splits the two nodes' CPU by thread name (Python's main thread, the NatNet
  client thread, Fast DDS's receive/event threads), which says where a node's time goes.
- ``estimator_executor``: the executor ``state_estimator`` ran on (``SOFTARM_EXECUTOR``).
- where a frame is lost: ``udp_drops_mocap`` (datagrams the kernel dropped at ``mocap_endpoints``'
  sockets, ``/proc/net/udp``), ``frames_missed_mocap`` (gaps in the frame numbers its client saw,
  from its ``/diagnostics``), then ``lost_endpoints`` (no ``mocap/endpoints`` here) and ``lost``.
- what the tail is made of: ``hop1`` = packet → ``mocap/endpoints`` here, ``hop2`` = that →
  ``arm/state`` here (both DDS receive stamps of this process); ``tail_hop1_share`` = the part of
  the latency of the frames above the p99 that is hop 1.
- ``--rt-priority N`` starts the three processes under ``chrt -f N`` (SCHED_FIFO; root), to tell
  scheduling delay on a busy machine from the nodes' own cost.

    scripts/run.sh python bench/bench_perception.py [--duration 20] [--rates 120 360]

``make bench`` runs the 20 s default; the issue's 2-minute run is ``--duration 120``.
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

WARMUP = 3.0       # s after the first arm/state before measuring
NODES = ('mocap_endpoints', 'state_estimator')   # per-thread CPU of these
POLL = 0.01       # s between takes of the polled readers (depth 1000: 2.7 s at 360 Hz)
TAIL = 0.5         # s of frames at the end of the window whose states may still be in flight


def _exe(pkg: str, name: str) -> str:
    from ament_index_python.packages import get_package_prefix

    return str(Path(get_package_prefix(pkg)) / 'lib' / pkg / name)


def _cpu_seconds(pid: int) -> float:
    return _cpu_seconds_of(Path(f'/proc/{pid}/stat'))


def _thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds per thread name of a process (Python's main thread, DDS's receive/event threads)."""
    out: dict[str, float] = {}
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            name = (task / 'comm').read_text().strip()
            out[name] = out.get(name, 0.0) + _cpu_seconds_of(task / 'stat')
        except (FileNotFoundError, ProcessLookupError):
            continue                    # a thread that ended meanwhile
    return out


def _cpu_seconds_of(stat: Path) -> float:
    fields = stat.read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _socket_inodes(pid: int) -> set[str]:
    out = set()
    for fd in Path(f'/proc/{pid}/fd').iterdir():
        try:
            link = os.readlink(fd)
        except OSError:
            continue
        if link.startswith('socket:['):
            out.add(link[8:-1])
    return out


def _udp_drops(pid: int) -> int:
    """Datagrams the kernel dropped at the UDP sockets of a process (last column of /proc/net/udp)."""
    inodes = _socket_inodes(pid)
    drops = 0
    for line in Path('/proc/net/udp').read_text().splitlines()[1:]:
        f = line.split()
        if len(f) >= 13 and f[9] in inodes:
            drops += int(f[12])
    return drops


def _executor(ctx):
    """The classic executor: rclpy's EventsExecutor (Jazzy) refuses callbacks that take the
    message info ("SystemError: null argument"), and the DDS receive stamp is in there."""
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor(context=ctx)


def _hold_domain(domain: int) -> int:
    """Hold the test suite's lock on ``domain`` (conftest.py's ``ros_domain``: a flock on
    ``/tmp/softarm-domain-locks/N.lock``) so that no test picks it meanwhile: a test's nodes on the
    bench's domain answered its topics (thousands of unmatched states, nonsense frame numbers)."""
    import fcntl

    d = Path(os.environ.get('SOFTARM_DOMAIN_LOCK_DIR', '/tmp/softarm-domain-locks'))
    d.mkdir(parents=True, exist_ok=True)
    fd = os.open(d / f'{domain}.lock', os.O_CREAT | os.O_RDWR, 0o666)
    fcntl.flock(fd, fcntl.LOCK_EX)       # waits for a test that holds it
    return fd


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def run_rate(rate: float, duration: float, log_dir: Path, rt_priority: int = 0) -> dict:
    import rclpy
    from rclpy.context import Context
    from rclpy.serialization import deserialize_message
    from softarm_msgs.msg import ArmState, SegmentEndpoints

    from softarm_perception.conversions import sensor_qos

    from softarm.protocols import natnet as nn

    cmd_port, data_port = _free_port(), _free_port()
    group = f'239.255.{random.randint(100, 200)}.{random.randint(1, 254)}'
    net = ['-p', f'command_port:={cmd_port}', '-p', f'data_port:={data_port}', '-p', f'multicast_group:={group}']
    domain = os.environ.get('ROS_DOMAIN_ID') or str(random.randint(102, 160))
    env = dict(os.environ, ROS_DOMAIN_ID=domain, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    specs = {
        'natnet_server': [_exe('softarm_sim', 'natnet_server'), '--ros-args', *net, '-p', f'rate:={rate}',
                          '-p', 'kappa:=[2.0,-5.0,10.0,3.0]', '-p', 'wave_amplitude:=4.0', '-p', 'latency:=0.0'],
        'mocap_endpoints': [_exe('softarm_perception', 'mocap_endpoints'), '--ros-args', *net],
        'state_estimator': [_exe('softarm_perception', 'state_estimator')],
    }
    if rt_priority:
        specs = {k: ['chrt', '-f', str(rt_priority), *v] for k, v in specs.items()}
    procs = {}
    diag: dict[str, dict[str, str]] = {}      # last /diagnostics values per node
    sent: list[tuple[int, int]] = []          # (stamp_transmit ns, frame number), in order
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
            # frame number: first payload int32; stamp_transmit: where the server writes it into
            # the encoded frame (natnet_server streams NatNet 4.1 by default)
            if len(data) < 40 or data[0] != nn.NAT_FRAMEOFDATA:
                continue
            number = int.from_bytes(data[4:8], 'little', signed=True)
            at = nn.stamp_transmit_at(len(data), (4, 1))
            transmit = int.from_bytes(data[at:at + 8], 'little')
            sent.append((transmit, number))

    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env['ROS_DOMAIN_ID']))
    node = rclpy.create_node('bench_perception', context=ctx)
    def received(info) -> int:
        return int(info.get('received_timestamp') or 0) or time.time_ns()

    # Raw (serialized) samples, taken every POLL s straight from the readers and decoded after
    # the run: this process's CPU competes with the nodes' on two cores (the classic executor
    # woken for every sample took ~45 % of one). The latency is the DDS receive stamp, which
    # the polling does not delay.
    raw_states: list[tuple[int, bytes]] = []
    raw_endpoints: list[tuple[int, bytes]] = []
    poller = rclpy.create_node('bench_perception_poll', context=ctx)      # on no executor
    polled = [(poller.create_subscription(ArmState, 'arm/state', lambda m: None, 1000, raw=True), raw_states),
              (poller.create_subscription(SegmentEndpoints, 'mocap/endpoints', lambda m: None, sensor_qos(1000),
                                          raw=True), raw_endpoints)]
    arrivals = raw_states
    from diagnostic_msgs.msg import DiagnosticArray

    def on_diag(msg) -> None:
        for st in msg.status:
            for n in NODES:
                if st.name.startswith(n):
                    diag[n] = {kv.key: kv.value for kv in st.values}

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    ex = _executor(ctx)
    ex.add_node(node)                 # /diagnostics

    def pump(seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            for sub, out in polled:
                with sub.handle:
                    while (got := sub.handle.take_message(sub.msg_type, True)) is not None:
                        out.append((received(got[1]), got[0]))
            ex.spin_once(timeout_sec=0.0)
            if time.monotonic() >= end:
                return
            time.sleep(POLL)
    th = threading.Thread(target=sniffer, daemon=True)
    try:
        for name, cmd in specs.items():
            log = open(log_dir / f'{name}-{int(rate)}.log', 'wb')
            procs[name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
            log.close()
        th.start()
        deadline = time.monotonic() + 30
        while not arrivals:
            if time.monotonic() > deadline:
                raise RuntimeError(f'no arm/state within 30 s; logs in {log_dir}')
            pump(0.05)
        end_warm = time.monotonic() + WARMUP
        pump(end_warm - time.monotonic())
        w0_ns = time.time_ns()
        cpu0 = {n: _cpu_seconds(p.pid) for n, p in procs.items()}
        cpu0['bench'] = _cpu_seconds(os.getpid())
        drops0 = _udp_drops(procs['mocap_endpoints'].pid)
        missed0 = int(diag.get('mocap_endpoints', {}).get('frames_missed', 0))
        thr0 = {n: _thread_cpu(procs[n].pid) for n in NODES}
        t0 = time.monotonic()
        pump(duration)
        cpu1 = {n: _cpu_seconds(p.pid) for n, p in procs.items()}
        cpu1['bench'] = _cpu_seconds(os.getpid())
        drops1 = _udp_drops(procs['mocap_endpoints'].pid)
        thr1 = {n: _thread_cpu(procs[n].pid) for n in NODES}
        wall = time.monotonic() - t0
        w1_ns = time.time_ns()
        end_drain = time.monotonic() + 1.5           # the states in flight, one more /diagnostics
        pump(end_drain - time.monotonic())
        missed1 = int(diag.get('mocap_endpoints', {}).get('frames_missed', 0))
    finally:
        stop.set()
        stop_process_groups(procs.values())
        th.join(1)
        sniff.close()
        ex.shutdown()
        node.destroy_node()
        poller.destroy_node()
        ctx.try_shutdown()

    def stamp_ns(m) -> int:
        return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec

    arrivals = []                                  # (arrival ns, header stamp ns, valid)
    for t, raw in raw_states:
        m = deserialize_message(raw, ArmState)
        arrivals.append((t, stamp_ns(m), m.valid))
    endpoints = []                                 # (arrival ns, header stamp ns, frame number)
    for t, raw in raw_endpoints:
        m = deserialize_message(raw, SegmentEndpoints)
        endpoints.append((t, stamp_ns(m), m.frame_number))
    tx_of = {n: s for s, n in sent}
    frame_of_stamp = {stamp: n for _, stamp, n in endpoints}
    window = [n for s, n in sent if w0_ns <= s <= w1_ns - int(TAIL * 1e9)]
    lat_ep = {n: arr - tx_of[n] for arr, _, n in endpoints if n in tx_of}
    lat_st: dict[int, int] = {}
    invalid = 0
    unmatched_states = 0
    for arr, stamp, valid in arrivals:
        n = frame_of_stamp.get(stamp)
        if n is None or n not in tx_of:
            unmatched_states += 1
            continue
        invalid += not valid
        lat_st.setdefault(n, arr - tx_of[n])
    lat = np.array([lat_st[n] for n in window if n in lat_st]) * 1e-6
    both = [n for n in window if n in lat_st and n in lat_ep]
    hop1 = np.array([lat_ep[n] for n in both]) * 1e-6
    hop2 = np.array([lat_st[n] - lat_ep[n] for n in both]) * 1e-6
    tail_share = float('nan')
    if hop1.size:
        total = hop1 + hop2
        top = total > np.percentile(total, 99)
        tail_share = float(hop1[top].sum() / total[top].sum()) if top.any() else float('nan')
    lat_e = np.array([lat_ep[n] for n in window if n in lat_ep]) * 1e-6
    lost = sum(1 for n in window if n not in lat_st)
    lost_ep = sum(1 for n in window if n not in lat_ep)
    gaps = (window[-1] - window[0] + 1 - len(window)) if window else 0

    threads = {n: {t: round(100.0 * (c - thr0[n].get(t, 0.0)) / wall, 1) for t, c in sorted(thr1[n].items())
                   if c - thr0[n].get(t, 0.0) > 0.0} for n in NODES}

    def pct(a, q):
        return float(np.percentile(a, q)) if a.size else float('nan')

    return {
        'rate_hz': rate, 'duration_s': round(wall, 1), 'frames_sent': len(window), 'states_matched': int(lat.size),
        'lost': int(lost), 'lost_endpoints': int(lost_ep), 'sniffer_gaps': int(gaps), 'invalid_states': invalid,
        'unmatched_states': unmatched_states,
        'p50_ms': pct(lat, 50), 'p99_ms': pct(lat, 99), 'max_ms': float(lat.max()) if lat.size else float('nan'),
        'endpoints_p50_ms': pct(lat_e, 50), 'endpoints_p99_ms': pct(lat_e, 99),
        'hop1_p50_ms': pct(hop1, 50), 'hop1_p99_ms': pct(hop1, 99), 'hop2_p50_ms': pct(hop2, 50),
        'hop2_p99_ms': pct(hop2, 99), 'tail_hop1_share': tail_share,
        'over_2ms': int((lat > 2.0).sum()), 'over_5ms': int((lat > 5.0).sum()),
        'udp_drops_mocap': drops1 - drops0, 'frames_missed_mocap': missed1 - missed0,
        'cpu_mocap_endpoints_pct': 100.0 * (cpu1['mocap_endpoints'] - cpu0['mocap_endpoints']) / wall,
        'cpu_state_estimator_pct': 100.0 * (cpu1['state_estimator'] - cpu0['state_estimator']) / wall,
        'cpu_natnet_server_pct': 100.0 * (cpu1['natnet_server'] - cpu0['natnet_server']) / wall,
        'cpu_bench_pct': 100.0 * (cpu1['bench'] - cpu0['bench']) / wall,
        'cpu_threads_pct': threads,
        'estimator_executor': os.environ.get('SOFTARM_EXECUTOR', 'events'),
        'rt_priority': rt_priority,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=20.0, help='measurement window per rate, s (issue: 120)')
    ap.add_argument('--rates', type=float, nargs='+', default=[120.0, 360.0])
    ap.add_argument('--name', default='perception', help='result name (bench/results/NAME.json)')
    ap.add_argument('--rt-priority', type=int, default=0, help='run the three processes SCHED_FIFO at this priority')
    a = ap.parse_args(argv)
    # the caller's ROS_DOMAIN_ID when set (a helper's own range), else one above the tests' 1..101;
    # held for the whole run
    os.environ['ROS_DOMAIN_ID'] = os.environ.get('ROS_DOMAIN_ID') or str(random.randint(102, 160))
    domain_fd = _hold_domain(int(os.environ['ROS_DOMAIN_ID']))  # noqa: F841 (closed at exit)
    log_dir = Path(os.environ.get('TMPDIR', '/tmp')) / f'bench_perception_{os.getpid()}'
    log_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for r in a.rates:
        load0 = os.getloadavg()[0]
        row = run_rate(r, a.duration, log_dir, a.rt_priority)
        row['load_avg_1min'] = round((load0 + os.getloadavg()[0]) / 2, 2)   # other work on the machine
        rows.append(row)
    path = write_result(a.name, {
        'what': 'NatNet packet leaving natnet_server -> arm/state arriving in another process '
                '(natnet_server, mocap_endpoints, state_estimator, this process: four processes, loopback, DDS)',
        'goal': 'p99 <= 2 ms at 360 Hz, no frame lost',
        'command': 'scripts/run.sh python bench/bench_perception.py ' + ' '.join(sys.argv[1:] if argv is None else argv),
        'rows': rows})
    print(table(rows, ['rate_hz', 'duration_s', 'frames_sent', 'lost', 'lost_endpoints', 'p50_ms', 'p99_ms', 'max_ms',
                       'endpoints_p50_ms', 'endpoints_p99_ms', 'hop2_p99_ms', 'tail_hop1_share', 'udp_drops_mocap',
                       'cpu_mocap_endpoints_pct', 'cpu_state_estimator_pct', 'cpu_natnet_server_pct', 'load_avg_1min']))
    print(f'-> {path}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
