"""NatNet client for OptiTrack Motive: sockets, handshake and endplate lookup (no ROS).

:class:`NatNetClient` runs one thread that owns both UDP sockets. It sends ``NAT_CONNECT`` to
``server_address:command_port`` until ``NAT_SERVERINFO`` answers, then (multicast) joins
``multicast_group`` on ``local_address`` and binds ``data_port``, or (unicast) receives frames on
its command socket and sends a keep-alive every second, as the SDK's NatNetClient.py does. It then
asks for the model definitions (again whenever a frame says the tracked models changed), so that
:class:`EndpointMap` can find the endplates by name, and hands every decoded frame with its
receive time (``time.time_ns()``, taken right after ``recvfrom``) to a callback on that thread.

Only the server is trusted: a datagram on either socket (command or data, unicast or multicast)
whose source address is not the address ``server_address`` resolves to (IPv4, resolved once on
:meth:`NatNetClient.start`) is dropped before it is decoded and counted as ``foreign``, with its
source kept in :attr:`NatNetClient.last_foreign`. So a spoofed ``NAT_SERVERINFO`` cannot connect
the client, a spoofed ``NAT_MODELDEF`` cannot remap the endplates and a spoofed frame never
becomes a measurement. The source *port* is not checked: Motive answers commands from its command
port but streams from another socket (multicast from its data socket, whose port is its own), and
multicast frames leave from the address of the interface Motive streams on. ``server_address``
must therefore be that interface's address (Motive's *Local Interface*), not another address of
a multi-homed Motive host. A forged source address is not caught here (UDP carries no proof of
origin): that is the network's part (a dedicated interface, a firewall; ``docs/network.md``).

Frames are read by the codec's :func:`~softarm.protocols.natnet.read_frame` (its hot path: the
rigid-body block as one numpy array and only the marker sets an endplate is mapped to, no
dataclass per body), every other message by :func:`~softarm.protocols.natnet.decode`. A datagram
either refuses is dropped and counted under the refusal's
:attr:`~softarm.protocols.natnet.NatNetError.kind` (``truncated``, ``oversized``, ``malformed``,
``unsupported``); one longer than ``max_packet_size`` is dropped unread as ``oversized``.
"""
from __future__ import annotations

import ctypes
import math
import selectors
import socket
import threading
import time
from collections import Counter
from dataclasses import dataclass
from typing import Callable

import numpy as np

from softarm.protocols import natnet as nn


@dataclass(frozen=True)
class ClientConfig:
    """Connection settings (parameter names of ``mocap_endpoints``)."""

    server_address: str = '127.0.0.1'
    local_address: str = '127.0.0.1'
    multicast_group: str = nn.DEFAULT_MULTICAST_GROUP
    command_port: int = nn.DEFAULT_COMMAND_PORT
    data_port: int = nn.DEFAULT_DATA_PORT
    connection_type: str = 'auto'        # auto (as the server says) | multicast | unicast
    natnet_version: str = ''             # '' = as the server says
    max_packet_size: int = 65507         # bytes; longer datagrams are counted oversized
    strict_packet_length: bool = True
    reconnect_period: float = 1.0        # s between NAT_CONNECT attempts
    keepalive_period: float = 1.0        # s (unicast)


@dataclass(frozen=True)
class _RigidBodyRef:
    name: str | None
    id: int | None


@dataclass(frozen=True)
class _MarkerRef:
    marker_set: str
    marker: str


class EndpointMap:
    """Which NatNet object is each endplate: parsed from the ``rigid_bodies`` parameter.

    Entry grammar: ``NAME`` (rigid body by name), ``id:K`` or ``K`` (rigid body streaming id K),
    ``SET/MARKER`` (marker MARKER of marker set SET, e.g. a labelled marker on the endplate).
    Rigid bodies are valid when Motive flags them tracked and their position is finite; markers
    when finite and not exactly ``(0, 0, 0)`` (how Motive streams an occluded marker-set marker).
    A non-finite position is returned as ``(0, 0, 0)``, not valid.
    """

    def __init__(self, entries: list[str] | tuple[str, ...]) -> None:
        self.entries = tuple(entries)
        self.refs: list[_RigidBodyRef | _MarkerRef] = []
        for e in self.entries:
            e = e.strip()
            if e.startswith('id:') or e.isdigit():
                self.refs.append(_RigidBodyRef(None, int(e[3:] if e.startswith('id:') else e)))
            elif '/' in e:
                s, m = e.split('/', 1)
                self.refs.append(_MarkerRef(s, m))
            elif e:
                self.refs.append(_RigidBodyRef(e, None))
            else:
                raise ValueError('empty endplate entry in rigid_bodies')
        self._rb_ids: list[int | None] = [r.id if isinstance(r, _RigidBodyRef) else None for r in self.refs]
        self._marker_idx: list[tuple[str, int] | None] = [None] * len(self.refs)
        self.unresolved: list[str] = [e for e, r in zip(self.entries, self.refs) if self._needs_defs(r)]

    @staticmethod
    def _needs_defs(r) -> bool:
        return isinstance(r, _MarkerRef) or r.id is None

    def __len__(self) -> int:
        return len(self.refs)

    def resolve(self, defs: nn.ModelDefinitions) -> list[str]:
        """Look names up in the model definitions; return the entries still unresolved."""
        rbs = defs.rigid_bodies
        sets = defs.marker_sets
        unresolved = []
        for n, (e, r) in enumerate(zip(self.entries, self.refs)):
            if isinstance(r, _RigidBodyRef):
                if r.id is None:
                    self._rb_ids[n] = rbs.get(r.name)
                    if self._rb_ids[n] is None:
                        unresolved.append(e)
            else:
                names = sets.get(r.marker_set)
                if names is not None and r.marker in names:
                    self._marker_idx[n] = (r.marker_set, names.index(r.marker))
                else:
                    self._marker_idx[n] = None
                    unresolved.append(e)
        self.unresolved = unresolved
        return unresolved

    @property
    def marker_set_names(self) -> frozenset[str]:
        """The marker sets an endplate is mapped to (the only ones a frame summary is to carry)."""
        return frozenset(r.marker_set for r in self.refs if isinstance(r, _MarkerRef))

    def extract(self, frame: nn.FrameSummary) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) positions in Motive's frame (m) and (N,) validity of the endplates in ``frame``."""
        pts = []
        valid = []
        bodies = frame.rigid_bodies
        row = {rid: k for k, rid in enumerate(bodies['id'].tolist())}    # a repeated id: the last
        positions = bodies['position'].tolist()
        params = bodies['params'].tolist()
        for i, r in enumerate(self.refs):
            p, ok = _ORIGIN, False
            if isinstance(r, _RigidBodyRef):
                k = row.get(self._rb_ids[i])
                if k is not None:
                    p = positions[k]
                    ok = bool(params[k] & nn.RB_TRACKING_VALID)
            else:
                ref = self._marker_idx[i]
                markers = frame.marker_sets.get(ref[0]) if ref is not None else None
                if markers is not None and ref[1] < len(markers):
                    p = markers[ref[1]].tolist()
                    ok = p[0] != 0.0 or p[1] != 0.0 or p[2] != 0.0      # Motive's occluded marker
            if not (math.isfinite(p[0]) and math.isfinite(p[1]) and math.isfinite(p[2])):
                p, ok = _ORIGIN, False          # a tracked flag does not make NaN a position
            pts.append(p)
            valid.append(ok)
        return np.array(pts, dtype=float).reshape(-1, 3), np.array(valid, dtype=bool)


_ORIGIN = [0.0, 0.0, 0.0]


def _name_this_thread(name: str) -> None:
    """The OS name of the calling thread (Linux ``prctl(PR_SET_NAME)``), so that per-thread CPU
    (bench_perception, ``top -H``) tells this thread from Python's main thread."""
    try:
        ctypes.CDLL(None).prctl(15, name.encode()[:15], 0, 0, 0)
    except (OSError, AttributeError):
        pass


class NatNetClient:
    """Threaded NatNet client; see the module docstring.

    :param config: connection settings.
    :param on_frame: called on the client thread as ``on_frame(frame, recv_time_ns)`` with a
        :class:`~softarm.protocols.natnet.FrameSummary`.
    :param marker_sets: names of the marker sets whose markers the frames should carry.
    :param on_event: called on the client thread with a short text when the connection changes.
    """

    def __init__(self, config: ClientConfig, on_frame: Callable[[nn.FrameSummary, int], None],
                 on_event: Callable[[str], None] | None = None,
                 on_model: Callable[[nn.ModelDefinitions], None] | None = None,
                 marker_sets: frozenset[str] = frozenset()) -> None:
        self.config = config
        self.marker_sets = frozenset(marker_sets)
        self.on_frame = on_frame
        self.on_event = on_event or (lambda text: None)
        self.on_model = on_model or (lambda defs: None)
        self.server_info: nn.ServerInfo | None = None
        self.model: nn.ModelDefinitions | None = None
        self.version: tuple[int, int] | None = None
        self.multicast: bool | None = None
        self.counts: Counter = Counter()
        #: ``(address, port)`` of the last datagram from a source other than the server
        self.last_foreign: tuple[str, int] | None = None
        self.last_frame_number: int | None = None
        self._server_ip: str | None = None
        self._cmd: socket.socket | None = None
        self._data: socket.socket | None = None
        self._sel: selectors.DefaultSelector | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()

    # -- life ------------------------------------------------------------------------------------

    def start(self) -> None:
        """Open the command socket and start the client thread.

        :raises OSError: ``server_address`` does not resolve, or the socket cannot be bound.
        """
        cfg = self.config
        self._server_ip = socket.gethostbyname(cfg.server_address)
        self._cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._cmd.bind((cfg.local_address, 0))
        self._cmd.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self._sel = selectors.DefaultSelector()
        self._sel.register(self._cmd, selectors.EVENT_READ, 'command')
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name='natnet-client', daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Say goodbye to the server, stop the thread, close the sockets."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        if self._cmd is not None and self.server_info is not None:
            try:
                self._cmd.sendto(nn.encode_request(nn.NAT_DISCONNECT), self._server())
            except OSError:
                pass
        for s in (self._cmd, self._data):
            if s is not None:
                s.close()
        if self._sel is not None:
            self._sel.close()
        self._cmd = self._data = self._sel = None

    @property
    def connected(self) -> bool:
        return self.server_info is not None

    @property
    def local_command_port(self) -> int:
        return self._cmd.getsockname()[1] if self._cmd is not None else 0

    @property
    def server_ip(self) -> str | None:
        """The only source address whose datagrams are read (``server_address`` resolved)."""
        return self._server_ip

    def _server(self) -> tuple[str, int]:
        return (self._server_ip, self.config.command_port)

    def _open_data_socket(self, group: str, port: int) -> None:
        cfg = self.config
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        # Bound to the group address (Linux delivers only that group's datagrams to it).
        s.bind((group, port))
        s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                     socket.inet_aton(group) + socket.inet_aton(cfg.local_address))
        self._data = s
        self._sel.register(s, selectors.EVENT_READ, 'data')

    # -- thread ----------------------------------------------------------------------------------

    def _send(self, datagram: bytes) -> None:
        try:
            self._cmd.sendto(datagram, self._server())
        except OSError as exc:
            self.counts['send_errors'] += 1
            self.on_event(f'send failed: {exc}')

    def _run(self) -> None:
        _name_this_thread('natnet-client')
        cfg = self.config
        next_connect = 0.0
        next_keepalive = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if self.server_info is None and now >= next_connect:
                self._send(nn.encode_connect())
                next_connect = now + cfg.reconnect_period
            if self.server_info is not None and not self.multicast and now >= next_keepalive:
                self._send(nn.encode_request(nn.NAT_KEEPALIVE))
                next_keepalive = now + cfg.keepalive_period
            try:
                events = self._sel.select(0.1)
            except OSError:
                return
            server_ip = self._server_ip
            for key, _ in events:
                while True:
                    try:
                        data, source = key.fileobj.recvfrom(65536, socket.MSG_DONTWAIT)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        self.counts['recv_errors'] += 1
                        break
                    if source[0] != server_ip:
                        self.counts['foreign'] += 1
                        self.last_foreign = source
                        continue
                    self._handle(data, time.time_ns())

    def _handle(self, data: bytes, recv_ns: int) -> None:
        cfg = self.config
        self.counts['packets'] += 1
        if len(data) > cfg.max_packet_size:
            self.counts['oversized'] += 1
            return
        try:
            frame = nn.read_frame(data, self.version, cfg.strict_packet_length, self.marker_sets)
            msg = nn.decode(data, self.version, cfg.strict_packet_length) if frame is None else None
        except nn.NatNetError as exc:
            self.counts[exc.kind] += 1
            return
        if frame is not None:
            self._on_frame_summary(frame, recv_ns)
            return
        mid = msg.message_id
        if mid == nn.NAT_SERVERINFO:
            if self.server_info is None:
                self._on_server_info(msg.value)
        elif mid == nn.NAT_MODELDEF:
            self.model = msg.value
            self.counts['model_definitions'] += 1
            self.on_model(msg.value)
        elif mid in (nn.NAT_RESPONSE, nn.NAT_MESSAGESTRING, nn.NAT_UNRECOGNIZED_REQUEST):
            self.counts['responses'] += 1
        else:
            self.counts['unexpected'] += 1

    def _on_frame_summary(self, frame: nn.FrameSummary, recv_ns: int) -> None:
        self.counts['frames'] += 1
        last = self.last_frame_number
        if last is not None and frame.frame_number > last + 1:
            self.counts['frames_missed'] += frame.frame_number - last - 1
        self.last_frame_number = frame.frame_number
        if frame.tracked_models_changed:
            self._send(nn.encode_request(nn.NAT_REQUEST_MODELDEF))
        self.on_frame(frame, recv_ns)

    def _on_server_info(self, info: nn.ServerInfo) -> None:
        cfg = self.config
        try:
            version = (nn.parse_version(cfg.natnet_version) if cfg.natnet_version
                       else nn.check_version(info.natnet_version))
        except nn.UnsupportedVersion as exc:
            self.counts[exc.kind] += 1
            self.on_event(f'server {info.app_name} speaks NatNet {info.natnet_version}: {exc}')
            return
        multicast = info.is_multicast if cfg.connection_type == 'auto' else cfg.connection_type == 'multicast'
        if multicast:
            group = cfg.multicast_group or info.multicast_group
            try:
                self._open_data_socket(group, cfg.data_port or info.data_port)
            except OSError as exc:
                self.on_event(f'cannot join {group}:{cfg.data_port}: {exc}')
                return
        self.version = version
        self.multicast = multicast
        self.server_info = info
        self._send(nn.encode_request(nn.NAT_REQUEST_MODELDEF))
        mode = 'multicast' if multicast else 'unicast'
        self.on_event(f'connected to {info.app_name} {".".join(map(str, info.app_version))} '
                      f'(NatNet {version[0]}.{version[1]}, {mode})')
