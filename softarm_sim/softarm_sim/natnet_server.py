"""``natnet_server``: a NatNet server standing in for OptiTrack Motive (paper Section 2's cameras).

It answers the command-port handshake (``NAT_CONNECT`` → ``NAT_SERVERINFO``,
``NAT_REQUEST_MODELDEF`` → ``NAT_MODELDEF``, ``NAT_REQUEST`` → ``NAT_RESPONSE``, keep-alives) and
streams ``NAT_FRAMEOFDATA`` at ``rate`` Hz over multicast (``multicast_group``:``data_port``, the
NatNet defaults) or, with ``multicast: false``, unicast to every client that connected (to the
address its ``NAT_CONNECT`` came from, as Motive does), in NatNet ``natnet_version`` 3.0 .. 4.1.
The codec is :mod:`softarm.protocols.natnet`, the one the real client uses.

Each endplate is streamed as a rigid body named ``rigid_bodies[n]`` with id ``rigid_body_ids[n]``
and, if ``marker_set`` is set, also as the marker ``rigid_bodies[n]`` of that marker set.
Positions come from

- ``source: scripted``: the arm of ``softarm.arm.ArmSpec.default()`` bending in the plane γ =
  ``gamma`` with κₙ(t) = ``kappa[n]`` + ``wave_amplitude`` · sin(2π ``wave_frequency`` t), through
  ``softarm.kinematics.endpoints_3d``; bodies listed in ``untracked`` are reported untracked;
- ``source: topic``: the latest ``softarm_msgs/SegmentEndpoints`` on ``truth_topic`` (arm_base, m;
  ``valid[n]`` false → body n untracked), e.g. ``sim_hardware``'s true endpoints, so that
  ``sim_hardware`` can run with the real ``mocap_endpoints`` in front of it. ``rate: 0`` streams
  one frame per received message instead of at a fixed rate.

Positions go from ``arm_base`` into Motive's frame through the inverse of ``base_calibration``
(the same YAML file ``mocap_endpoints`` reads). The server's high-resolution clock is the host's
``CLOCK_REALTIME`` in nanoseconds (``HighResClockFrequency`` = 1e9), so ``stamp_transmit`` is the
wall-clock time the frame left; ``stamp_camera_mid_exposure`` = ``stamp_transmit`` − ``latency``.

Sockets run on two threads of their own (command, stream); the ROS executor only carries the
truth subscription and the lifecycle transitions.
"""
from __future__ import annotations

import math
import socket
import struct
import threading
import time
from dataclasses import dataclass

from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.qos import qos_profile_sensor_data
from softarm_ros.lifecycle import ManagedNode
from softarm_ros.node import run
from softarm_ros.params import declare, param, read

from softarm.protocols import natnet as nn

NODE_NAME = 'natnet_server'

_TX = struct.Struct('<Q')


def _ids(v: tuple[int, ...]) -> tuple[int, ...]:
    return tuple(int(i) for i in v)


@dataclass(frozen=True)
class ServerConfig:
    """Parameters of :class:`NatNetServer`, read once on configure (units: s, Hz, rad, 1/m)."""

    local_address: str = param('127.0.0.1', 'interface address to bind and to send multicast from')
    command_port: int = param(nn.DEFAULT_COMMAND_PORT, 'UDP command port (NatNet default 1510)')
    data_port: int = param(nn.DEFAULT_DATA_PORT, 'UDP data port (NatNet default 1511)')
    multicast: bool = param(True, 'stream by multicast; false: unicast to each connected client')
    multicast_group: str = param(nn.DEFAULT_MULTICAST_GROUP, 'multicast group of the data stream')
    natnet_version: tuple[int, int] = param('4.1', 'NatNet stream version: 3.0, 3.1, 4.0 or 4.1 (string or number)',
                                            dynamic_typing=True, convert=lambda v: nn.parse_version(str(v)))
    rate: float = param(120.0, 'frame rate, Hz; 0 = one frame per truth message (source topic)')
    rigid_bodies: tuple[str, ...] = param(['segment1', 'segment2', 'segment3', 'segment4'],
                                          'rigid body name per endplate')
    rigid_body_ids: tuple[int, ...] = param([0], 'streaming id per rigid body; [0] = 1..N', convert=_ids)
    marker_set: str = param('', 'also stream the endplates as markers of this marker set ("" = no)')
    source: str = param('scripted', 'scripted | topic', choices=('scripted', 'topic'))
    truth_topic: str = param('sim/endpoints_truth', 'SegmentEndpoints in arm_base to stream (source topic)')
    base_calibration: str = param('', 'YAML Motive->arm_base calibration; its inverse is applied ("" = identity)')
    kappa: tuple[float, ...] = param([0.0], 'scripted curvature per segment, 1/m ([0.0] = straight)',
                                     convert=lambda v: tuple(float(k) for k in v))
    gamma: float = param(0.0, 'scripted sagittal plane angle, rad')
    wave_amplitude: float = param(0.0, 'scripted curvature oscillation amplitude, 1/m')
    wave_frequency: float = param(0.5, 'scripted curvature oscillation frequency, Hz')
    untracked: tuple[int, ...] = param([-1], 'indices of bodies reported untracked ([-1] = none)',
                                       convert=lambda v: tuple(int(i) for i in v if int(i) >= 0))
    latency: float = param(0.0, 'simulated capture-to-transmit latency, s')
    client_timeout: float = param(10.0, 'unicast: forget a client silent for this long, s')
    app_name: str = param('Motive', 'application name in the server info')

    def __post_init__(self) -> None:
        if self.rigid_body_ids == (0,):      # the default: 1..N
            object.__setattr__(self, 'rigid_body_ids', tuple(range(1, len(self.rigid_bodies) + 1)))
        if len(self.rigid_body_ids) != len(self.rigid_bodies):
            raise ValueError(f'rigid_body_ids has {len(self.rigid_body_ids)} entries for '
                             f'{len(self.rigid_bodies)} rigid bodies')


class NatNetServer(ManagedNode):
    """Lifecycle node serving NatNet on UDP; configure opens the sockets, activate streams."""

    def __init__(self, **node_kwargs) -> None:
        node_kwargs.setdefault('node_name', NODE_NAME)
        node_kwargs.setdefault('autostart', True)
        super().__init__(**node_kwargs)
        declare(self, ServerConfig, read=False)   # read (and checked) at configure
        self.config: ServerConfig | None = None
        self._cmd_sock: socket.socket | None = None
        self._data_sock: socket.socket | None = None
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self._streaming = threading.Event()
        self._lock = threading.Lock()
        self._natnet_clients: dict[tuple[str, int], float] = {}
        self._positions: list[tuple[float, float, float] | None] = []
        self._truth_event = threading.Event()
        self._calibration = None
        self._scripted = None
        self._sub = None
        self.frames_sent = 0
        self.requests_bad = 0
        self.start_autostart()

    # -- lifecycle ------------------------------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Read parameters, load the calibration, open and bind the sockets, start the threads."""
        from softarm.mocap_calibration import BaseCalibration

        try:
            cfg = read(self, ServerConfig)
            self._calibration = (BaseCalibration.from_yaml(cfg.base_calibration) if cfg.base_calibration
                                 else BaseCalibration.identity())
            if cfg.source == 'scripted':
                self._scripted = _ScriptedArm(cfg)
            self._cmd_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._cmd_sock.bind((cfg.local_address, cfg.command_port))
            self._cmd_sock.settimeout(0.2)
            self._data_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._data_sock.bind((cfg.local_address, 0))
            self._data_sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
            if cfg.multicast:
                self._data_sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF,
                                           socket.inet_aton(cfg.local_address))
                self._data_sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
                self._data_sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        except (OSError, ValueError) as exc:
            self.release()
            return self.configure_failed(str(exc))
        self.config = cfg
        self._positions = [None] * len(cfg.rigid_bodies)
        if cfg.source == 'topic':
            from softarm_msgs.msg import SegmentEndpoints

            self._sub = self.create_subscription(SegmentEndpoints, cfg.truth_topic, self._on_truth,
                                                 qos_profile_sensor_data)
        self._stop.clear()
        self._threads = [threading.Thread(target=self._command_loop, name='natnet-command', daemon=True),
                         threading.Thread(target=self._stream_loop, name='natnet-stream', daemon=True)]
        for t in self._threads:
            t.start()
        mode = f'multicast {cfg.multicast_group}:{cfg.data_port}' if cfg.multicast else 'unicast'
        self.get_logger().info(f'NatNet {cfg.natnet_version[0]}.{cfg.natnet_version[1]} server on '
                               f'{cfg.local_address}:{cfg.command_port}, {mode}, {cfg.rate:g} Hz, '
                               f'{len(cfg.rigid_bodies)} rigid bodies ({cfg.source})')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start streaming frames."""
        self._streaming.set()
        self.get_logger().info('streaming')
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop streaming (the command port keeps answering)."""
        self._streaming.clear()
        return super().on_deactivate(state)

    def release(self) -> None:
        """Stop the threads and close the sockets."""
        self._streaming.clear()
        self._stop.set()
        self._truth_event.set()
        for t in self._threads:
            t.join(2.0)
        self._threads = []
        for s in (self._cmd_sock, self._data_sock):
            if s is not None:
                s.close()
        self._cmd_sock = self._data_sock = None
        if self._sub is not None:
            self.destroy_subscription(self._sub)
            self._sub = None

    # -- model ----------------------------------------------------------------------------------

    def server_info(self) -> nn.ServerInfo:
        cfg = self.config
        return nn.ServerInfo(cfg.app_name, (3, 1, 0, 0), (*cfg.natnet_version, 0, 0), 1_000_000_000,
                             cfg.data_port, cfg.multicast, cfg.multicast_group)

    def model_definitions(self) -> nn.ModelDefinitions:
        cfg = self.config
        descs: list = []
        if cfg.marker_set:
            descs.append(nn.MarkerSetDescription(cfg.marker_set, cfg.rigid_bodies))
        for name, rid in zip(cfg.rigid_bodies, cfg.rigid_body_ids):
            descs.append(nn.RigidBodyDescription(name, rid, -1, (0.0, 0.0, 0.0), ((0.0, 0.0, 0.0),), (0,),
                                                 (f'{name}_1',)))
        return nn.ModelDefinitions(tuple(descs))

    def _on_truth(self, msg) -> None:
        cal = self._calibration
        pts = [(p.x, p.y, p.z) for p in msg.endpoints]
        motive = cal.inverse_apply(pts) if pts else []
        with self._lock:
            for n in range(min(len(self._positions), len(pts))):
                ok = n >= len(msg.valid) or bool(msg.valid[n])
                self._positions[n] = tuple(float(c) for c in motive[n]) if ok else None
        self._truth_event.set()

    def _current_positions(self, t: float) -> list:
        if self._scripted is not None:
            return self._scripted.positions(t, self._calibration)
        with self._lock:
            return list(self._positions)

    def make_frame(self, number: int, t: float, now_ns: int | None = None) -> nn.FrameOfData:
        """The frame ``number`` at scripted time ``t`` (s), stamped with host time ``now_ns``
        (``None`` = now, taken after the positions are computed: the scripted arm's kinematics
        cost ~0.2 ms, which a stamp taken before would add to every measured latency). A streamed
        frame's ``stamp_transmit`` is rewritten when it is sent (:meth:`_send`)."""
        cfg = self.config
        pos = self._current_positions(t)
        rbs = []
        markers = []
        for n, (rid, p) in enumerate(zip(cfg.rigid_body_ids, pos)):
            if p is None or n in cfg.untracked:
                rbs.append(nn.RigidBody(rid, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), 0.0, 0))
                markers.append((0.0, 0.0, 0.0))
            else:
                rbs.append(nn.RigidBody(rid, p, (0.0, 0.0, 0.0, 1.0), 0.0002, nn.RB_TRACKING_VALID))
                markers.append(p)
        sets = (nn.MarkerSet(cfg.marker_set, tuple(markers)),) if cfg.marker_set else ()
        lat = int(cfg.latency * 1e9)
        if now_ns is None:
            now_ns = time.time_ns()
        return nn.FrameOfData(number, marker_sets=sets, rigid_bodies=tuple(rbs), timestamp=t,
                              stamp_camera_mid_exposure=now_ns - lat, stamp_data_received=now_ns - lat // 2,
                              stamp_transmit=now_ns)

    # -- threads --------------------------------------------------------------------------------

    def _command_loop(self) -> None:
        sock = self._cmd_sock
        cfg = self.config
        version = cfg.natnet_version
        while not self._stop.is_set():
            try:
                data, addr = sock.recvfrom(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            try:
                msg = nn.decode(data, version, strict=False)
            except nn.NatNetError:
                self.requests_bad += 1
                if len(data) >= nn.HEADER_SIZE:       # a well-framed request we do not know: say so
                    try:
                        sock.sendto(nn._packet(nn.NAT_UNRECOGNIZED_REQUEST, b''), addr)
                    except OSError:
                        pass
                continue
            with self._lock:
                if msg.message_id == nn.NAT_CONNECT or addr in self._natnet_clients:
                    self._natnet_clients[addr] = time.monotonic()
            reply = None
            if msg.message_id == nn.NAT_CONNECT:
                reply = nn.encode_server_info(self.server_info())
            elif msg.message_id == nn.NAT_REQUEST_MODELDEF:
                reply = nn.encode_model_definitions(self.model_definitions(), version)
            elif msg.message_id == nn.NAT_REQUEST_FRAMEOFDATA:
                reply = nn.encode_frame(self.make_frame(self.frames_sent, 0.0), version)
            elif msg.message_id == nn.NAT_REQUEST:
                text = msg.value
                if text.startswith('Bitstream') and ',' not in text:
                    reply = nn.encode_response(text=f'Bitstream,{version[0]}.{version[1]}')
                else:
                    reply = nn.encode_response(code=0)
            elif msg.message_id == nn.NAT_DISCONNECT:
                with self._lock:
                    self._natnet_clients.pop(addr, None)
            elif msg.message_id not in (nn.NAT_KEEPALIVE,):
                reply = nn._packet(nn.NAT_UNRECOGNIZED_REQUEST, b'')
            if reply is not None:
                try:
                    sock.sendto(reply, addr)
                except OSError:
                    pass

    def _targets(self) -> list:
        cfg = self.config
        if cfg.multicast:
            return [(cfg.multicast_group, cfg.data_port)]
        now = time.monotonic()
        with self._lock:
            for a in [a for a, t in self._natnet_clients.items() if now - t > cfg.client_timeout]:
                del self._natnet_clients[a]
            return list(self._natnet_clients)

    def _send(self, frame: nn.FrameOfData) -> None:
        cfg = self.config
        datagram = bytearray(nn.encode_frame(frame, cfg.natnet_version))
        # unicast frames go from the command socket, to the address the client connected from
        sock = self._data_sock if cfg.multicast else self._cmd_sock
        targets = self._targets()
        # stamp_transmit = when the datagram leaves, as Motive's: written into the encoded frame
        # right before sendto, so that building and encoding the frame (~30 us) count as the
        # server's own capture-to-transmit latency, not as transport
        _TX.pack_into(datagram, nn.stamp_transmit_at(len(datagram), cfg.natnet_version), time.time_ns())
        for target in targets:
            try:
                sock.sendto(datagram, target)
            except OSError:
                pass
        self.frames_sent += 1

    def _stream_loop(self) -> None:
        cfg = self.config
        t0 = time.perf_counter()
        number = 0
        if cfg.rate <= 0.0:
            while not self._stop.is_set():
                if not self._truth_event.wait(0.2):
                    continue
                self._truth_event.clear()
                if self._stop.is_set() or not self._streaming.is_set():
                    continue
                self._send(self.make_frame(number, time.perf_counter() - t0))
                number += 1
            return
        period = 1.0 / cfg.rate
        next_t = time.perf_counter()
        while not self._stop.is_set():
            now = time.perf_counter()
            if now < next_t:
                time.sleep(min(next_t - now, 0.2))
                continue
            if next_t < now - 10 * period:       # fell far behind (suspended): resynchronise
                next_t = now
            next_t += period
            if not self._streaming.is_set():
                continue
            self._send(self.make_frame(number, now - t0))
            number += 1


class _ScriptedArm:
    """PCC arm of ``ArmSpec.default()`` with an oscillating curvature, in Motive coordinates."""

    def __init__(self, cfg: ServerConfig) -> None:
        import numpy as np

        from softarm.arm import ArmSpec

        spec = ArmSpec.default()
        n = len(cfg.rigid_bodies)
        if n != spec.n_segments:
            raise ValueError(f'scripted source has {spec.n_segments} segments, {n} rigid bodies given')
        k = np.zeros(n)
        k[:] = cfg.kappa if len(cfg.kappa) == n else cfg.kappa[0]
        self.kappa0 = k
        self.spec = spec
        self.cfg = cfg

    def positions(self, t: float, cal) -> list:
        from softarm.kinematics import endpoints_3d

        cfg = self.cfg
        k = self.kappa0 + cfg.wave_amplitude * math.sin(2.0 * math.pi * cfg.wave_frequency * t)
        pts = endpoints_3d(k, self.spec.lengths, cfg.gamma, passive_lengths=self.spec.passive_lengths)
        return [tuple(float(c) for c in p) for p in cal.inverse_apply(pts)]


def make_node(**node_kwargs) -> NatNetServer:
    """The node, for composition (``softarm_bringup``): kwargs go to the Node constructor."""
    return NatNetServer(**node_kwargs)


def main(args=None) -> int:
    return run(make_node, NODE_NAME, SingleThreadedExecutor, args)


if __name__ == '__main__':
    raise SystemExit(main())
