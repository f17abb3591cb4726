"""OptiTrack NatNet codec: the command-port handshake and frames of mocap data, NatNet 3.0 to 4.1.

Pure functions on ``bytes``, shared by the ``mocap_endpoints`` client and the ``natnet_server``
emulator; no socket, no ROS. Every ``decode_*`` and :func:`read_frame` either returns a complete
value or raises a :class:`NatNetError` (never ``struct.error``, ``IndexError`` or
``UnicodeDecodeError``) whose :attr:`~NatNetError.kind` names why, so that a receiver can count
and drop a bad datagram.

Frames are read by one bounds-checked walk over the datagram, with one set of count limits and
one byte layout per record (:data:`RIGID_BODY`, :data:`MARKER`, the suffix): :func:`decode_frame`
builds the whole :class:`FrameOfData` from it; :func:`read_frame`, a receiver's hot path, builds
only a :class:`FrameSummary` (the rigid-body block as one numpy array, the marker sets asked
for), and so refuses exactly the datagrams :func:`decode` refuses, for the same reason.

Layout sources (byte for byte, all little-endian, packed):

- NatNet SDK ``include/NatNetTypes.h`` (3.0.0.0): message ids, ``sSender``/``sSender_Server``
  (server info), ``MAX_NAMELENGTH`` = 256, default ports 1510/1511 and group 239.255.42.99,
  ``sRigidBodyData`` (id, x y z, qx qy qz qw, MeanError, int16 params; bit 0 = tracking valid),
  ``sMarker`` (id, x y z, size, int16 params, residual).
- NatNet SDK 4.x ``samples/PythonClient/NatNetClient.py`` (the SDK's depacketisation sample):
  ``send_request`` (the 270-byte ``NAT_CONNECT`` payload with the requested version at bytes
  265..268), ``__unpack_mocap_data`` (section order: prefix, marker sets, legacy unlabelled markers,
  rigid bodies, skeletons, [4.1: assets], labelled markers, force plates, devices, suffix),
  ``__unpack_data_size`` (4.1: an int32 byte count after every section count),
  ``__unpack_frame_suffix_data`` (timecode, sub-frame, double timestamp, three uint64 host-clock
  stamps; 4.1 adds uint32 precision seconds and fractional seconds before the int16 params),
  ``__unpack_data_descriptions`` (4.1: an int32 byte count after every description's type tag),
  ``__unpack_rigid_body_description`` (3.x: marker offsets and labels; 4.x adds marker names).

The SDK's own samples disagree about whether NatNet 4.0 carries the precision timestamps (the 4.0
sample reads them for ``major >= 4``, the current sample only from 4.1); this codec follows the
4.1 release notes and the current sample: 4.0 frames end like 3.x frames.

Units: as streamed by Motive (metres for positions when Motive streams in metres, quaternion
``(qx, qy, qz, qw)``, host-clock ticks for the ``stamp_*`` fields, seconds for ``timestamp``).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

# ---------------------------------------------------------------------------------------------
# Constants (NatNetTypes.h)

NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST = 2
NAT_RESPONSE = 3
NAT_REQUEST_MODELDEF = 4
NAT_MODELDEF = 5
NAT_REQUEST_FRAMEOFDATA = 6
NAT_FRAMEOFDATA = 7
NAT_MESSAGESTRING = 8
NAT_DISCONNECT = 9
NAT_KEEPALIVE = 10
NAT_DISCONNECTBYTIMEOUT = 11
NAT_ECHOREQUEST = 12
NAT_ECHORESPONSE = 13
NAT_DISCOVERY = 14
NAT_UNRECOGNIZED_REQUEST = 100

DEFAULT_COMMAND_PORT = 1510
DEFAULT_DATA_PORT = 1511
DEFAULT_MULTICAST_GROUP = '239.255.42.99'
MAX_NAMELENGTH = 256
#: Largest payload the 16-bit ``nDataBytes`` header field can declare.
MAX_PAYLOAD = 0xFFFF
HEADER_SIZE = 4

#: Data description type tags (``DataDescriptors`` in NatNetTypes.h; 5 camera and 6 asset from
#: the 4.x sample).
DESC_MARKERSET, DESC_RIGIDBODY, DESC_SKELETON, DESC_FORCEPLATE, DESC_DEVICE, DESC_CAMERA, DESC_ASSET = range(7)

#: NatNet stream versions this codec reads and writes, as ``(major, minor)``.
SUPPORTED_VERSIONS: tuple[tuple[int, int], ...] = ((3, 0), (3, 1), (4, 0), (4, 1))

#: Bit of ``RigidBody.params``: the rigid body was tracked in this frame.
RB_TRACKING_VALID = 0x01
#: Bits of ``LabeledMarker.params``.
MARKER_OCCLUDED = 0x01
MARKER_PC_SOLVED = 0x02
MARKER_MODEL_SOLVED = 0x04

#: Bits of ``FrameOfData.params`` / ``FrameSummary.params``.
FRAME_RECORDING = 0x01
FRAME_MODELS_CHANGED = 0x02

#: Bounds on the counts of a frame or a model definition (NatNetTypes.h ``MAX_*``): a count above
#: its bound is refused as oversized before anything is read.
MAX_MODELS = 1000
MAX_MARKERS = 10000
MAX_RIGIDBODIES = 1000
MAX_CHANNELS = 1000
MAX_SUBFRAMES = 1000

_NUMPY_CODES = {'i': '<i4', 'I': '<u4', 'h': '<i2', 'f': '<f4', 'd': '<f8', 'Q': '<u8'}


class Layout:
    """One packed little-endian record, from one list of ``(name, struct code, count)`` fields:
    :attr:`struct` packs and unpacks one record, :attr:`dtype` reads a block of them as a numpy
    structured array (fields of count > 1 as sub-arrays), :attr:`size` is its length in bytes."""

    __slots__ = ('struct', 'dtype', 'size')

    def __init__(self, *fields: tuple[str, str, int]) -> None:
        self.struct = struct.Struct('<' + ''.join(f'{n}{code}' for _, code, n in fields))
        self.dtype = np.dtype([(name, _NUMPY_CODES[code], (n,)) if n > 1 else (name, _NUMPY_CODES[code])
                               for name, code, n in fields])
        self.size = self.struct.size
        assert self.dtype.itemsize == self.size

    def offset(self, name: str) -> int:
        """Byte offset of field ``name`` in the record."""
        return self.dtype.fields[name][1]


#: ``sRigidBodyData`` of a NatNet >= 3 frame (38 bytes): in the rigid-body section, skeletons and assets.
RIGID_BODY = Layout(('id', 'i', 1), ('position', 'f', 3), ('orientation', 'f', 4), ('mean_error', 'f', 1),
                    ('params', 'h', 1))
#: ``sMarker`` of a NatNet >= 3 frame (26 bytes): labelled markers and asset markers.
MARKER = Layout(('id', 'i', 1), ('position', 'f', 3), ('size', 'f', 1), ('params', 'h', 1), ('residual', 'f', 1))
_STAMPS = (('timecode', 'I', 1), ('timecode_sub', 'I', 1), ('timestamp', 'd', 1),
           ('stamp_camera_mid_exposure', 'Q', 1), ('stamp_data_received', 'Q', 1), ('stamp_transmit', 'Q', 1))
#: The frame suffix up to the frame's params: 3.0 .. 4.0 (42 bytes), 4.1 with the precision stamps (50 bytes).
_SUFFIX_3 = Layout(*_STAMPS, ('params', 'h', 1))
_SUFFIX_4_1 = Layout(*_STAMPS, ('precision_timestamp_sec', 'I', 1), ('precision_timestamp_frac_sec', 'I', 1),
                    ('params', 'h', 1))
#: The end-of-data tag that the SDK's PacketClient reads after the suffix (written, never required).
_EOD_SIZE = 4

_HDR = struct.Struct('<HH')
_I32 = struct.Struct('<i')
_V3 = struct.Struct('<3f')
_SERVER_TAIL = struct.Struct('<QH?4B')    # HighResClockFrequency, DataPort, IsMulticast, group
_CONNECT_SIZE = 270                       # NatNetClient.py send_request: NAT_CONNECT payload
_CONNECT_VERSION_AT = 265


# ---------------------------------------------------------------------------------------------
# Errors

class NatNetError(ValueError):
    """A datagram that is not a valid NatNet message (base of the codec's exceptions).

    :cvar kind: the counter a receiver files the refusal under (``malformed`` for the base).
    """

    kind = 'malformed'


class TruncatedPacket(NatNetError):
    """The datagram ends before its header or a field inside it says it should."""

    kind = 'truncated'


class OversizedPacket(NatNetError):
    """The datagram is longer than its header declares, or a count exceeds the SDK's limits."""

    kind = 'oversized'


class MalformedPacket(NatNetError):
    """A field holds a value no NatNet sender produces (negative count, bad string, ...)."""

    kind = 'malformed'


class UnsupportedVersion(NatNetError):
    """A NatNet stream version outside :data:`SUPPORTED_VERSIONS`."""

    kind = 'unsupported'


def check_version(version: Sequence[int]) -> tuple[int, int]:
    """Return ``(major, minor)`` of ``version`` if this codec supports it.

    :param version: ``(major, minor[, build, revision])``.
    :raises UnsupportedVersion: for anything outside 3.0 .. 4.1.
    """
    v = (int(version[0]), int(version[1]))
    if v not in SUPPORTED_VERSIONS:
        raise UnsupportedVersion(f'NatNet {v[0]}.{v[1]} is not supported (3.0, 3.1, 4.0, 4.1 are)')
    return v


def parse_version(text: str) -> tuple[int, int]:
    """``'4.1'`` -> ``(4, 1)``, checked by :func:`check_version`.

    :raises UnsupportedVersion: for a version this codec does not speak or text that is none.
    """
    try:
        parts = [int(p) for p in text.strip().split('.')]
    except ValueError as exc:
        raise UnsupportedVersion(f'not a NatNet version: {text!r}') from exc
    if len(parts) < 2:
        parts.append(0)
    return check_version(parts)


def _has_sizes(v: tuple[int, int]) -> bool:
    return v >= (4, 1)


# ---------------------------------------------------------------------------------------------
# Values

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class ServerInfo:
    """``NAT_SERVERINFO`` payload (``sSender_Server``, 279 bytes).

    :ivar high_res_clock_frequency: ticks per second of the server's clock used by the frame's
        ``stamp_*`` fields.
    """

    app_name: str = 'Motive'
    app_version: tuple[int, int, int, int] = (3, 1, 0, 0)
    natnet_version: tuple[int, int, int, int] = (4, 1, 0, 0)
    high_res_clock_frequency: int = 1_000_000_000
    data_port: int = DEFAULT_DATA_PORT
    is_multicast: bool = True
    multicast_group: str = DEFAULT_MULTICAST_GROUP


@dataclass(frozen=True, slots=True)
class ConnectRequest:
    """``NAT_CONNECT`` payload: client name (``'Ping'`` in the SDK sample) and requested version."""

    client_name: str = 'Ping'
    requested_version: tuple[int, int, int, int] = (4, 1, 0, 0)


@dataclass(frozen=True, slots=True)
class RigidBody:
    """One rigid body of a frame. Position in Motive's frame (m), quaternion ``(qx, qy, qz, qw)``."""

    id: int
    position: Vec3
    orientation: Quat = (0.0, 0.0, 0.0, 1.0)
    mean_error: float = 0.0
    params: int = RB_TRACKING_VALID

    @property
    def tracking_valid(self) -> bool:
        """True if Motive tracked the body in this frame (bit 0 of ``params``)."""
        return bool(self.params & RB_TRACKING_VALID)


@dataclass(frozen=True, slots=True)
class MarkerSet:
    """Named marker set of a frame: marker positions in Motive's frame, m."""

    name: str
    markers: tuple[Vec3, ...] = ()


@dataclass(frozen=True, slots=True)
class LabeledMarker:
    """Labelled marker. ``id`` packs the model id (high 16 bits) and the marker id (low 16 bits)."""

    id: int
    position: Vec3
    size: float = 0.0
    params: int = 0
    residual: float = 0.0

    @property
    def model_id(self) -> int:
        return (self.id >> 16) & 0xFFFF

    @property
    def marker_id(self) -> int:
        return self.id & 0xFFFF

    @property
    def occluded(self) -> bool:
        return bool(self.params & MARKER_OCCLUDED)


@dataclass(frozen=True, slots=True)
class Skeleton:
    id: int
    rigid_bodies: tuple[RigidBody, ...] = ()


@dataclass(frozen=True, slots=True)
class AssetMarker:
    id: int
    position: Vec3
    size: float = 0.0
    params: int = 0
    residual: float = 0.0


@dataclass(frozen=True, slots=True)
class Asset:
    """NatNet 4.1 asset (e.g. a trained markerset): its rigid bodies and markers."""

    id: int
    rigid_bodies: tuple[RigidBody, ...] = ()
    markers: tuple[AssetMarker, ...] = ()


@dataclass(frozen=True, slots=True)
class AnalogDevice:
    """Force plate or peripheral device of a frame: one tuple of samples per channel."""

    id: int
    channels: tuple[tuple[float, ...], ...] = ()


class _FrameFlags:
    """The flags in a frame's ``params`` (:data:`FRAME_RECORDING`, :data:`FRAME_MODELS_CHANGED`)."""

    __slots__ = ()
    params: int

    @property
    def is_recording(self) -> bool:
        return bool(self.params & FRAME_RECORDING)

    @property
    def tracked_models_changed(self) -> bool:
        """Motive's tracked models changed: the model definitions are to be asked for again."""
        return bool(self.params & FRAME_MODELS_CHANGED)


@dataclass(frozen=True, slots=True)
class FrameOfData(_FrameFlags):
    """``NAT_FRAMEOFDATA`` (``sFrameOfMocapData``).

    ``stamp_camera_mid_exposure``, ``stamp_data_received`` and ``stamp_transmit`` are ticks of the
    server's high-resolution clock (:attr:`ServerInfo.high_res_clock_frequency` per second);
    ``stamp_camera_mid_exposure`` is 0 when the system latency is not available.
    ``precision_timestamp_*`` exist from NatNet 4.1 (0 when Motive has no precision clock).
    """

    frame_number: int
    marker_sets: tuple[MarkerSet, ...] = ()
    unlabeled_markers: tuple[Vec3, ...] = ()
    rigid_bodies: tuple[RigidBody, ...] = ()
    skeletons: tuple[Skeleton, ...] = ()
    assets: tuple[Asset, ...] = ()
    labeled_markers: tuple[LabeledMarker, ...] = ()
    force_plates: tuple[AnalogDevice, ...] = ()
    devices: tuple[AnalogDevice, ...] = ()
    timecode: int = 0
    timecode_sub: int = 0
    timestamp: float = 0.0
    stamp_camera_mid_exposure: int = 0
    stamp_data_received: int = 0
    stamp_transmit: int = 0
    precision_timestamp_sec: int = 0
    precision_timestamp_frac_sec: int = 0
    params: int = 0


class FrameSummary(_FrameFlags):
    """What a receiver that tracks rigid bodies needs of a ``NAT_FRAMEOFDATA``, as :func:`read_frame`
    reads it. ``frame_number``, ``params`` and the three ``stamp_*`` are those of
    :class:`FrameOfData` (so :func:`frame_latency_span` takes either).

    :ivar rigid_bodies: (R,) structured array of dtype ``RIGID_BODY.dtype``, in stream order: ``id``
        (int32), ``position`` ((R, 3) float32, m, Motive's frame), ``orientation`` ((R, 4) float32,
        ``qx qy qz qw``), ``mean_error`` (float32, m), ``params`` (int16, :data:`RB_TRACKING_VALID`);
        a read-only view of the datagram.
    :ivar marker_sets: name -> (M, 3) float32 marker positions (m, Motive's frame; read-only views)
        of the marker sets asked for that the frame carries.
    """

    __slots__ = ('frame_number', 'params', 'stamp_camera_mid_exposure', 'stamp_data_received',
                 'stamp_transmit', 'rigid_bodies', 'marker_sets')

    def __init__(self, frame_number: int, params: int, stamps: tuple[int, int, int], rigid_bodies: np.ndarray,
                 marker_sets: dict[str, np.ndarray]) -> None:
        self.frame_number = frame_number
        self.params = params
        self.stamp_camera_mid_exposure, self.stamp_data_received, self.stamp_transmit = stamps
        self.rigid_bodies = rigid_bodies
        self.marker_sets = marker_sets


@dataclass(frozen=True, slots=True)
class MarkerSetDescription:
    name: str
    marker_names: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class RigidBodyDescription:
    """Rigid body model: marker offsets (m, body frame), active labels and (4.x) names."""

    name: str
    id: int
    parent_id: int = -1
    offset: Vec3 = (0.0, 0.0, 0.0)
    marker_positions: tuple[Vec3, ...] = ()
    marker_labels: tuple[int, ...] = ()
    marker_names: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class SkeletonDescription:
    name: str
    id: int
    rigid_bodies: tuple[RigidBodyDescription, ...] = ()


@dataclass(frozen=True, slots=True)
class OtherDescription:
    """A description this codec reads past but does not interpret (force plate, device, camera,
    asset): its type tag and raw bytes."""

    type: int
    raw: bytes = b''


Description = MarkerSetDescription | RigidBodyDescription | SkeletonDescription | OtherDescription


@dataclass(frozen=True, slots=True)
class ModelDefinitions:
    """``NAT_MODELDEF``: every data description of the session, in Motive's order."""

    descriptions: tuple[Description, ...] = ()

    @property
    def rigid_bodies(self) -> dict[str, int]:
        """Rigid body name -> streaming id."""
        return {d.name: d.id for d in self.descriptions if isinstance(d, RigidBodyDescription)}

    @property
    def marker_sets(self) -> dict[str, tuple[str, ...]]:
        """Marker set name -> marker names, in streaming order."""
        return {d.name: d.marker_names for d in self.descriptions if isinstance(d, MarkerSetDescription)}


@dataclass(frozen=True, slots=True)
class Response:
    """``NAT_RESPONSE``: a 4-byte integer result or a string."""

    code: int | None = None
    text: str | None = None


@dataclass(frozen=True, slots=True)
class Message:
    """One decoded datagram: its id and its payload value (``None`` for empty requests)."""

    message_id: int
    value: object = None


# ---------------------------------------------------------------------------------------------
# Reading
#
# Positions are byte offsets into one buffer (bytes or bytearray) that end at ``end``; every read
# is checked against ``end`` before it is made, and every count against its bound and against the
# bytes left, so that no struct, numpy or index error can escape.

def _as_bytes(buf: bytes | bytearray | memoryview) -> bytes | bytearray:
    return buf.tobytes() if isinstance(buf, memoryview) else buf


def _i32(buf, pos: int, end: int) -> tuple[int, int]:
    if end - pos < 4:
        raise TruncatedPacket(f'needs 4 bytes at offset {pos}, {end - pos} left')
    return _I32.unpack_from(buf, pos)[0], pos + 4


def _count(buf, pos: int, end: int, what: str, limit: int, item_size: int, sized: bool = False) -> tuple[int, int]:
    """A count of ``what`` at ``pos``: at most ``limit``, and ``item_size`` bytes (the least one
    item takes) each within what is left; with ``sized`` (a frame section from NatNet 4.1) the
    section's byte count after it, checked against what is left and otherwise not relied on.

    :return: ``(count, position after it)``.
    """
    if end - pos < 4:
        raise TruncatedPacket(f'needs 4 bytes at offset {pos}, {end - pos} left')
    n = _I32.unpack_from(buf, pos)[0]
    pos += 4
    if n < 0:
        raise MalformedPacket(f'negative {what} count {n}')
    if n > limit:
        raise OversizedPacket(f'{what} count {n} exceeds {limit}')
    if n * item_size > end - pos:
        raise TruncatedPacket(f'{n} {what} need at least {n * item_size} bytes, {end - pos} left')
    if sized:
        if end - pos < 4:
            raise TruncatedPacket(f'needs 4 bytes at offset {pos}, {end - pos} left')
        size = _I32.unpack_from(buf, pos)[0]
        pos += 4
        if size < 0 or size > end - pos:
            raise TruncatedPacket(f'{what} section declares {size} bytes, {end - pos} left')
    return n, pos


def _string(buf, pos: int, end: int) -> tuple[str, int]:
    """A NUL-terminated UTF-8 string of fewer than :data:`MAX_NAMELENGTH` bytes."""
    nul = buf.find(b'\0', pos, min(end, pos + MAX_NAMELENGTH))
    if nul < 0:
        if end - pos < MAX_NAMELENGTH:
            raise TruncatedPacket(f'unterminated string at offset {pos}')
        raise MalformedPacket(f'string at offset {pos} longer than {MAX_NAMELENGTH - 1}')
    try:
        return buf[pos:nul].decode('utf-8'), nul + 1
    except UnicodeDecodeError as exc:
        raise MalformedPacket(f'string at offset {pos} is not UTF-8') from exc


class _Reader:
    """A cursor over ``buf[pos:end]`` for the messages read field by field (model definitions,
    server info), on the same checked reads as frames."""

    __slots__ = ('buf', 'pos', 'end')

    def __init__(self, buf: bytes | bytearray, pos: int = 0, end: int | None = None) -> None:
        self.buf = buf
        self.pos = pos
        self.end = len(buf) if end is None else end

    def need(self, n: int) -> int:
        p = self.pos
        if n < 0 or p + n > self.end:
            raise TruncatedPacket(f'needs {n} bytes at offset {p}, {self.end - p} left')
        self.pos = p + n
        return p

    def unpack(self, st: struct.Struct) -> tuple:
        return st.unpack_from(self.buf, self.need(st.size))

    def i32(self) -> int:
        value, self.pos = _i32(self.buf, self.pos, self.end)
        return value

    def count(self, what: str, limit: int, item_size: int = 1) -> int:
        n, self.pos = _count(self.buf, self.pos, self.end, what, limit, item_size)
        return n

    def string(self) -> str:
        text, self.pos = _string(self.buf, self.pos, self.end)
        return text

    def raw(self, n: int) -> bytes:
        p = self.need(n)
        return bytes(self.buf[p:p + n])


def parse_header(datagram: bytes | memoryview, strict: bool = True) -> tuple[int, int]:
    """``(message_id, n_data_bytes)`` of a datagram, with its length checked against the header.

    :param strict: refuse bytes after the declared payload. Servers read requests with
        ``strict=False``: the SDK sample sends its empty requests as a header declaring 0 bytes
        followed by one NUL.
    :raises TruncatedPacket: shorter than 4 bytes or than the declared payload.
    :raises OversizedPacket: longer than the declared payload (``strict`` only).
    """
    if len(datagram) < HEADER_SIZE:
        raise TruncatedPacket(f'{len(datagram)} bytes: shorter than the 4-byte header')
    msg_id, n = _HDR.unpack_from(datagram, 0)
    have = len(datagram) - HEADER_SIZE
    if have < n:
        raise TruncatedPacket(f'header declares {n} payload bytes, datagram carries {have}')
    if have > n and strict:
        raise OversizedPacket(f'header declares {n} payload bytes, datagram carries {have}')
    return msg_id, n


def _stream_version(version: Sequence[int] | None, what: str) -> tuple[int, int]:
    if version is None:
        raise UnsupportedVersion(f'{what} arrived before the server said its version')
    return version if version in SUPPORTED_VERSIONS else check_version(version)


def _vec3s(buf, pos: int, n: int) -> tuple[Vec3, ...]:
    flat = struct.unpack_from(f'<{3 * n}f', buf, pos)
    return tuple(flat[i:i + 3] for i in range(0, 3 * n, 3))


def _rigid_bodies(buf, pos: int, n: int) -> tuple[RigidBody, ...]:
    return tuple(RigidBody(rid, (x, y, z), (qx, qy, qz, qw), err, params)
                 for rid, x, y, z, qx, qy, qz, qw, err, params
                 in RIGID_BODY.struct.iter_unpack(buf[pos:pos + RIGID_BODY.size * n]))


def _markers(buf, pos: int, n: int, cls: type) -> tuple:
    return tuple(cls(mid, (x, y, z), size, params, residual) for mid, x, y, z, size, params, residual
                 in MARKER.struct.iter_unpack(buf[pos:pos + MARKER.size * n]))


def _analog(buf, pos: int, end: int, sized: bool, what: str, full: bool) -> tuple[tuple[AnalogDevice, ...], int]:
    """A force plate or device section: per device its id and channels, per channel its samples."""
    out = []
    n, pos = _count(buf, pos, end, what, MAX_RIGIDBODIES, 8, sized)
    for _ in range(n):
        did, pos = _i32(buf, pos, end)
        channels, pos = _count(buf, pos, end, what + ' channel', MAX_CHANNELS, 4)
        samples = []
        for _c in range(channels):
            nf, pos = _count(buf, pos, end, what + ' sample', MAX_SUBFRAMES, 4)
            if full:
                samples.append(struct.unpack_from(f'<{nf}f', buf, pos))
            pos += 4 * nf
        if full:
            out.append(AnalogDevice(did, tuple(samples)))
    return tuple(out), pos


def _frame(buf, pos: int, end: int, v: tuple[int, int],
           marker_sets: frozenset[str] | None) -> FrameOfData | FrameSummary:
    """The one walk over a ``NAT_FRAMEOFDATA`` payload at ``buf[pos:end]`` of stream ``v``, in
    ``__unpack_mocap_data``'s section order.

    :param marker_sets: ``None``: decode every field into a :class:`FrameOfData`; else read only
        into a :class:`FrameSummary` with the marker sets of these names.
    """
    full = marker_sets is None
    sized = _has_sizes(v)
    frame_number, pos = _i32(buf, pos, end)
    sets: list | dict = [] if full else {}
    n, pos = _count(buf, pos, end, 'marker set', MAX_MODELS, 5, sized)
    for _ in range(n):
        name, pos = _string(buf, pos, end)
        m, pos = _count(buf, pos, end, 'marker', MAX_MARKERS, _V3.size)
        if full:
            sets.append(MarkerSet(name, _vec3s(buf, pos, m)))
        elif name in marker_sets:
            sets[name] = np.frombuffer(buf, '<f4', 3 * m, pos).reshape(m, 3)
        pos += _V3.size * m
    n, pos = _count(buf, pos, end, 'unlabelled marker', MAX_MARKERS, _V3.size, sized)
    unlabeled = _vec3s(buf, pos, n) if full else ()
    pos += _V3.size * n
    n, pos = _count(buf, pos, end, 'rigid body', MAX_RIGIDBODIES, RIGID_BODY.size, sized)
    rigid_bodies = _rigid_bodies(buf, pos, n) if full else np.frombuffer(buf, RIGID_BODY.dtype, n, pos)
    pos += RIGID_BODY.size * n
    skeletons = []
    n, pos = _count(buf, pos, end, 'skeleton', MAX_MODELS, 8, sized)
    for _ in range(n):
        sid, pos = _i32(buf, pos, end)
        b, pos = _count(buf, pos, end, 'skeleton bone', MAX_RIGIDBODIES, RIGID_BODY.size)
        if full:
            skeletons.append(Skeleton(sid, _rigid_bodies(buf, pos, b)))
        pos += RIGID_BODY.size * b
    assets = []
    if sized:
        n, pos = _count(buf, pos, end, 'asset', MAX_MODELS, 12, sized)
        for _ in range(n):
            aid, pos = _i32(buf, pos, end)
            b, pos = _count(buf, pos, end, 'asset rigid body', MAX_RIGIDBODIES, RIGID_BODY.size)
            bodies = _rigid_bodies(buf, pos, b) if full else ()
            pos += RIGID_BODY.size * b
            m, pos = _count(buf, pos, end, 'asset marker', MAX_MARKERS, MARKER.size)
            if full:
                assets.append(Asset(aid, bodies, _markers(buf, pos, m, AssetMarker)))
            pos += MARKER.size * m
    n, pos = _count(buf, pos, end, 'labelled marker', MAX_MARKERS, MARKER.size, sized)
    labeled = _markers(buf, pos, n, LabeledMarker) if full else ()
    pos += MARKER.size * n
    force_plates, pos = _analog(buf, pos, end, sized, 'force plate', full)
    devices, pos = _analog(buf, pos, end, sized, 'device', full)
    suffix = _SUFFIX_4_1 if sized else _SUFFIX_3
    if end - pos < suffix.size:
        raise TruncatedPacket(f'the frame suffix needs {suffix.size} bytes at offset {pos}, {end - pos} left')
    tail = suffix.struct.unpack_from(buf, pos)
    # What follows (the SDK's PacketClient reads a 4-byte end-of-data tag) is ignored.
    if not full:
        return FrameSummary(frame_number, tail[-1], tail[3:6], rigid_bodies, sets)
    prec = tail[6:8] if sized else (0, 0)
    return FrameOfData(frame_number, tuple(sets), unlabeled, rigid_bodies, tuple(skeletons), tuple(assets),
                       labeled, force_plates, devices, *tail[:6], *prec, tail[-1])


def decode_frame(payload: bytes | memoryview, version: Sequence[int]) -> FrameOfData:
    """Decode a ``NAT_FRAMEOFDATA`` payload (the datagram without its 4-byte header).

    :param payload: the payload bytes.
    :param version: the stream's NatNet version ``(major, minor)``.
    :return: the frame.
    :raises NatNetError: for anything that is not a whole frame of that version.
    """
    v = check_version(version)
    buf = _as_bytes(payload)
    return _frame(buf, 0, len(buf), v, None)


def read_frame(datagram: bytes | memoryview, version: Sequence[int] | None, strict: bool = True,
               marker_sets: frozenset[str] = frozenset()) -> FrameSummary | None:
    """The :class:`FrameSummary` of a ``NAT_FRAMEOFDATA`` datagram (header included), or ``None``
    when the datagram carries another message (for :func:`decode`).

    Refuses what :func:`decode` refuses, with the same exception: the header is checked as
    :func:`parse_header` does and the frame walked as :func:`decode_frame` walks it; only less is
    built (no dataclass per rigid body or marker, only the marker sets in ``marker_sets``).

    :param datagram: the whole UDP payload (the summary's arrays are views of it, or of a copy of
        a memoryview).
    :param version: the stream's NatNet version ``(major, minor)``; ``None`` (not known yet)
        refuses a frame as unsupported.
    :param strict: see :func:`parse_header`.
    :param marker_sets: names of the marker sets whose markers the summary carries.
    :raises NatNetError: for a datagram that is not one whole message, or a frame that is not a
        whole frame of ``version``.
    """
    msg_id, n = parse_header(datagram, strict)
    if msg_id != NAT_FRAMEOFDATA:
        return None
    v = _stream_version(version, 'a frame of data')
    return _frame(_as_bytes(datagram), HEADER_SIZE, HEADER_SIZE + n, v, marker_sets)


def _read_rb_description(r: _Reader, v: tuple[int, int]) -> RigidBodyDescription:
    name = r.string()
    rid = r.i32()
    parent = r.i32()
    offset = r.unpack(_V3)
    n = r.count('rigid body marker', MAX_MARKERS, 16)
    p = r.need(12 * n)
    flat = struct.unpack_from(f'<{3 * n}f', r.buf, p)
    positions = tuple(flat[i:i + 3] for i in range(0, 3 * n, 3))
    p = r.need(4 * n)
    labels = struct.unpack_from(f'<{n}i', r.buf, p)
    names: tuple[str, ...] = ()
    if v >= (4, 0):
        names = tuple(r.string() for _ in range(n))
    return RigidBodyDescription(name, rid, parent, offset, positions, labels, names)


def _skip_description(r: _Reader, v: tuple[int, int], dtype: int) -> None:
    """Read past a force plate, device or camera description of a pre-4.1 stream."""
    if dtype == DESC_FORCEPLATE:
        r.i32()
        r.string()
        r.need(4 * (2 + 3 + 144 + 12))
        r.i32()
        r.i32()
        for _ in range(r.count('force plate channel', MAX_CHANNELS, 1)):
            r.string()
    elif dtype == DESC_DEVICE:
        r.i32()
        r.string()
        r.string()
        r.i32()
        r.i32()
        for _ in range(r.count('device channel', MAX_CHANNELS, 1)):
            r.string()
    elif dtype == DESC_CAMERA:
        r.string()
        r.need(12 + 16)
    else:
        raise MalformedPacket(f'unknown data description type {dtype} in a NatNet {v[0]}.{v[1]} stream')


def _read_description(r: _Reader, v: tuple[int, int], dtype: int) -> Description:
    if dtype == DESC_MARKERSET:
        name = r.string()
        n = r.count('marker name', MAX_MARKERS, 1)
        return MarkerSetDescription(name, tuple(r.string() for _ in range(n)))
    if dtype == DESC_RIGIDBODY:
        return _read_rb_description(r, v)
    if dtype == DESC_SKELETON:
        name = r.string()
        sid = r.i32()
        n = r.count('skeleton bone', MAX_RIGIDBODIES, 1)
        return SkeletonDescription(name, sid, tuple(_read_rb_description(r, v) for _ in range(n)))
    start = r.pos
    _skip_description(r, v, dtype)
    return OtherDescription(dtype, bytes(r.buf[start:r.pos]))


def decode_model_definitions(payload: bytes | memoryview, version: Sequence[int]) -> ModelDefinitions:
    """Decode a ``NAT_MODELDEF`` payload.

    From NatNet 4.1 every description carries its size, so descriptions of unknown type are
    skipped; before 4.1 force plates, devices and cameras are read past field by field.

    :raises NatNetError: for a payload that is not a whole description list of that version.
    """
    v = check_version(version)
    r = _Reader(_as_bytes(payload))
    out: list[Description] = []
    for _ in range(r.count('data description', MAX_MODELS, 4)):
        dtype = r.i32()
        if _has_sizes(v):
            size = r.i32()
            if size < 0 or size > r.end - r.pos:
                raise TruncatedPacket(f'description declares {size} bytes, {r.end - r.pos} left')
            sub = _Reader(r.buf, r.pos, r.pos + size)
            if dtype in (DESC_MARKERSET, DESC_RIGIDBODY, DESC_SKELETON):
                out.append(_read_description(sub, v, dtype))
            else:
                out.append(OtherDescription(dtype, sub.raw(size)))
            r.pos += size
        else:
            out.append(_read_description(r, v, dtype))
    return ModelDefinitions(tuple(out))


def decode_server_info(payload: bytes | memoryview) -> ServerInfo:
    """Decode a ``NAT_SERVERINFO`` payload (``sSender_Server``; a pre-3.0 ``sSender`` is refused).

    :raises NatNetError: for a payload that is not a whole ``sSender_Server``.
    """
    r = _Reader(_as_bytes(payload))
    p = r.need(MAX_NAMELENGTH)
    name_b = bytes(r.buf[p:p + MAX_NAMELENGTH]).split(b'\0', 1)[0]
    app_version = tuple(r.raw(4))
    natnet_version = tuple(r.raw(4))
    freq, port, multicast, a, b, c, d = r.unpack(_SERVER_TAIL)
    try:
        name = name_b.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise MalformedPacket('server name is not UTF-8') from exc
    return ServerInfo(name, app_version, natnet_version, freq, port, bool(multicast), f'{a}.{b}.{c}.{d}')


def decode_connect(payload: bytes | memoryview) -> ConnectRequest:
    """Decode a ``NAT_CONNECT`` payload: a short or empty one (older clients) requests nothing.

    :return: the request; ``requested_version`` is ``(0, 0, 0, 0)`` when none was sent.
    """
    data = bytes(payload)
    name_b = data[:MAX_NAMELENGTH].split(b'\0', 1)[0]
    name = name_b.decode('utf-8', errors='replace')
    ver = (0, 0, 0, 0)
    if len(data) >= _CONNECT_VERSION_AT + 4:
        ver = tuple(data[_CONNECT_VERSION_AT:_CONNECT_VERSION_AT + 4])
    return ConnectRequest(name, ver)


def decode_response(payload: bytes | memoryview) -> Response:
    """``NAT_RESPONSE``: 4 bytes are an int32 result code, anything else a NUL-ended string."""
    data = bytes(payload)
    if len(data) == 4:
        return Response(code=_I32.unpack(data)[0])
    return Response(text=data.split(b'\0', 1)[0].decode('utf-8', errors='replace'))


def decode(datagram: bytes | memoryview, version: Sequence[int] | None = None,
           strict: bool = True) -> Message:
    """Decode one datagram of either port.

    :param datagram: the whole UDP payload, header included.
    :param version: stream version for frames and model definitions (``None``: those raise).
    :param strict: see :func:`parse_header`.
    :raises NatNetError: for anything that is not one whole NatNet message.
    """
    msg_id, n = parse_header(datagram, strict)
    datagram = _as_bytes(datagram)
    if msg_id == NAT_FRAMEOFDATA:
        v = _stream_version(version, 'a frame of data')
        return Message(msg_id, _frame(datagram, HEADER_SIZE, HEADER_SIZE + n, v, None))
    payload = datagram[HEADER_SIZE:HEADER_SIZE + n]
    if msg_id == NAT_MODELDEF:
        return Message(msg_id, decode_model_definitions(payload, _stream_version(version, 'model definitions')))
    if msg_id == NAT_SERVERINFO:
        return Message(msg_id, decode_server_info(payload))
    if msg_id == NAT_CONNECT:
        return Message(msg_id, decode_connect(payload))
    if msg_id == NAT_RESPONSE:
        return Message(msg_id, decode_response(payload))
    if msg_id in (NAT_REQUEST, NAT_MESSAGESTRING):
        return Message(msg_id, bytes(payload).split(b'\0', 1)[0].decode('utf-8', errors='replace'))
    if msg_id in (NAT_REQUEST_MODELDEF, NAT_REQUEST_FRAMEOFDATA, NAT_KEEPALIVE, NAT_DISCONNECT,
                  NAT_UNRECOGNIZED_REQUEST, NAT_ECHOREQUEST, NAT_ECHORESPONSE, NAT_DISCONNECTBYTIMEOUT):
        return Message(msg_id, bytes(payload))
    raise MalformedPacket(f'unknown message id {msg_id}')


# ---------------------------------------------------------------------------------------------
# Writing

def _packet(msg_id: int, payload: bytes) -> bytes:
    if len(payload) > MAX_PAYLOAD:
        raise OversizedPacket(f'{len(payload)} payload bytes do not fit NatNet\'s 16-bit length')
    return _HDR.pack(msg_id, len(payload)) + payload


def _cstr(text: str) -> bytes:
    b = text.encode('utf-8')
    if b'\0' in b or len(b) >= MAX_NAMELENGTH:
        raise ValueError(f'NatNet strings are NUL-free and shorter than {MAX_NAMELENGTH} bytes: {text!r}')
    return b + b'\0'


def encode_connect(request: ConnectRequest = ConnectRequest()) -> bytes:
    """``NAT_CONNECT`` as the SDK 4.x Python sample sends it: 270 bytes + NUL, 271 declared."""
    body = bytearray(_CONNECT_SIZE)
    name = request.client_name.encode('utf-8')[:MAX_NAMELENGTH - 1]
    body[:len(name)] = name
    body[_CONNECT_VERSION_AT:_CONNECT_VERSION_AT + 4] = bytes(request.requested_version)
    return _packet(NAT_CONNECT, bytes(body) + b'\0')


def encode_request(msg_id: int, text: str = '') -> bytes:
    """A client request: ``NAT_REQUEST`` carries ``text``; model-definition, frame and keep-alive
    requests carry an empty string (one NUL byte after a header declaring 0, as the SDK sample)."""
    if msg_id == NAT_REQUEST:
        return _packet(NAT_REQUEST, _cstr(text))
    return _HDR.pack(msg_id, 0) + b'\0'


def encode_server_info(info: ServerInfo) -> bytes:
    """``NAT_SERVERINFO`` (``sSender_Server``)."""
    name = info.app_name.encode('utf-8')[:MAX_NAMELENGTH - 1]
    group = bytes(int(x) for x in info.multicast_group.split('.'))
    payload = (name.ljust(MAX_NAMELENGTH, b'\0') + bytes(info.app_version) + bytes(info.natnet_version)
               + _SERVER_TAIL.pack(info.high_res_clock_frequency, info.data_port, info.is_multicast, *group))
    return _packet(NAT_SERVERINFO, payload)


def encode_response(code: int | None = None, text: str | None = None) -> bytes:
    """``NAT_RESPONSE`` with an int32 result code or a string."""
    if code is not None:
        return _packet(NAT_RESPONSE, _I32.pack(code))
    return _packet(NAT_RESPONSE, _cstr(text or ''))


def encode_message_string(text: str) -> bytes:
    return _packet(NAT_MESSAGESTRING, _cstr(text))


def _pack_rbs(rbs: Iterable[RigidBody]) -> bytes:
    return b''.join(RIGID_BODY.struct.pack(rb.id, *rb.position, *rb.orientation, rb.mean_error, rb.params)
                    for rb in rbs)


def _pack_marker(m: LabeledMarker | AssetMarker) -> bytes:
    return MARKER.struct.pack(m.id, *m.position, m.size, m.params, m.residual)


def _section(v: tuple[int, int], count: int, body: bytes) -> bytes:
    return _I32.pack(count) + (_I32.pack(len(body)) if _has_sizes(v) else b'') + body


def _pack_analog(v: tuple[int, int], devices: Iterable[AnalogDevice]) -> bytes:
    devices = tuple(devices)
    body = b''.join(_I32.pack(d.id) + _I32.pack(len(d.channels))
                    + b''.join(_I32.pack(len(c)) + struct.pack(f'<{len(c)}f', *c) for c in d.channels)
                    for d in devices)
    return _section(v, len(devices), body)


def _pack_markers(markers: Sequence[Vec3]) -> bytes:
    return b''.join(_V3.pack(*m) for m in markers)


def encode_frame_payload(frame: FrameOfData, version: Sequence[int]) -> bytes:
    """The ``NAT_FRAMEOFDATA`` payload of ``frame`` in stream ``version``, with the 4-byte
    end-of-data tag (0) that the SDK's PacketClient reads after the suffix."""
    v = check_version(version)
    parts = [_I32.pack(frame.frame_number)]
    ms = b''.join(_cstr(m.name) + _I32.pack(len(m.markers)) + _pack_markers(m.markers) for m in frame.marker_sets)
    parts.append(_section(v, len(frame.marker_sets), ms))
    parts.append(_section(v, len(frame.unlabeled_markers), _pack_markers(frame.unlabeled_markers)))
    parts.append(_section(v, len(frame.rigid_bodies), _pack_rbs(frame.rigid_bodies)))
    sk = b''.join(_I32.pack(s.id) + _I32.pack(len(s.rigid_bodies)) + _pack_rbs(s.rigid_bodies) for s in frame.skeletons)
    parts.append(_section(v, len(frame.skeletons), sk))
    if v >= (4, 1):
        body = b''.join(_I32.pack(a.id) + _I32.pack(len(a.rigid_bodies)) + _pack_rbs(a.rigid_bodies)
                        + _I32.pack(len(a.markers)) + b''.join(_pack_marker(m) for m in a.markers)
                        for a in frame.assets)
        parts.append(_section(v, len(frame.assets), body))
    lm = b''.join(_pack_marker(m) for m in frame.labeled_markers)
    parts.append(_section(v, len(frame.labeled_markers), lm))
    parts.append(_pack_analog(v, frame.force_plates))
    parts.append(_pack_analog(v, frame.devices))
    stamps = (frame.timecode, frame.timecode_sub, frame.timestamp, frame.stamp_camera_mid_exposure,
              frame.stamp_data_received, frame.stamp_transmit)
    if _has_sizes(v):
        parts.append(_SUFFIX_4_1.struct.pack(*stamps, frame.precision_timestamp_sec,
                                            frame.precision_timestamp_frac_sec, frame.params))
    else:
        parts.append(_SUFFIX_3.struct.pack(*stamps, frame.params))
    parts.append(bytes(_EOD_SIZE))
    return b''.join(parts)


def encode_frame(frame: FrameOfData, version: Sequence[int]) -> bytes:
    """A whole ``NAT_FRAMEOFDATA`` datagram (see :func:`encode_frame_payload`)."""
    return _packet(NAT_FRAMEOFDATA, encode_frame_payload(frame, version))


def stamp_transmit_at(datagram_size: int, version: Sequence[int]) -> int:
    """Byte offset of the uint64 ``stamp_transmit`` in a ``datagram_size``-byte datagram that
    :func:`encode_frame` wrote in stream ``version``, for a server to stamp the moment it sends
    an encoded frame (and a listener to read it) without encoding it again."""
    suffix = _SUFFIX_4_1 if _has_sizes(check_version(version)) else _SUFFIX_3
    return datagram_size - _EOD_SIZE - suffix.size + suffix.offset('stamp_transmit')


def _pack_rb_description(v: tuple[int, int], d: RigidBodyDescription) -> bytes:
    n = len(d.marker_positions)
    labels = tuple(d.marker_labels) or (0,) * n
    out = (_cstr(d.name) + struct.pack('<ii', d.id, d.parent_id) + _V3.pack(*d.offset) + _I32.pack(n)
           + _pack_markers(d.marker_positions) + struct.pack(f'<{n}i', *labels))
    if v >= (4, 0):
        names = tuple(d.marker_names) or tuple(f'Marker{i + 1}' for i in range(n))
        out += b''.join(_cstr(s) for s in names)
    return out


def encode_model_definitions(defs: ModelDefinitions, version: Sequence[int]) -> bytes:
    """A whole ``NAT_MODELDEF`` datagram in stream ``version``."""
    v = check_version(version)
    parts = [_I32.pack(len(defs.descriptions))]
    for d in defs.descriptions:
        if isinstance(d, MarkerSetDescription):
            dtype, body = DESC_MARKERSET, (_cstr(d.name) + _I32.pack(len(d.marker_names))
                                           + b''.join(_cstr(s) for s in d.marker_names))
        elif isinstance(d, RigidBodyDescription):
            dtype, body = DESC_RIGIDBODY, _pack_rb_description(v, d)
        elif isinstance(d, SkeletonDescription):
            dtype, body = DESC_SKELETON, (_cstr(d.name) + struct.pack('<ii', d.id, len(d.rigid_bodies))
                                          + b''.join(_pack_rb_description(v, b) for b in d.rigid_bodies))
        else:
            dtype, body = d.type, d.raw
        parts.append(_I32.pack(dtype) + (_I32.pack(len(body)) if _has_sizes(v) else b'') + body)
    return _packet(NAT_MODELDEF, b''.join(parts))


# ---------------------------------------------------------------------------------------------
# Time

def frame_latency_span(frame: FrameOfData | FrameSummary, high_res_clock_frequency: int) -> float | None:
    """The frame's own capture-to-transmit span, s, as its stamps state it, or ``None`` when they
    state none (no clock frequency, or a zero ``stamp_transmit`` and start stamp).

    The system latency ``stamp_transmit - stamp_camera_mid_exposure`` when Motive reports the
    mid-exposure stamp (non-zero), else the software latency ``stamp_transmit -
    stamp_data_received`` (the two spans the SDK's SampleClient computes). Not checked: it is
    negative when the start stamp is after the transmit stamp and may be any size, so that a
    receiver can judge whether to believe it.
    """
    if high_res_clock_frequency <= 0 or frame.stamp_transmit == 0:
        return None
    start = frame.stamp_camera_mid_exposure or frame.stamp_data_received
    if start == 0:
        return None
    return (frame.stamp_transmit - start) / float(high_res_clock_frequency)


def frame_latency(frame: FrameOfData, high_res_clock_frequency: int) -> float:
    """Seconds from the frame's capture to its transmission by the server, s: the
    :func:`frame_latency_span`, and 0 when the server gave no clock frequency or the stamps are
    absent or inconsistent (start after transmit).
    """
    span = frame_latency_span(frame, high_res_clock_frequency)
    return span if span is not None and span >= 0.0 else 0.0
