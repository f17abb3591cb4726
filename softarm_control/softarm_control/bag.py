"""rosbag2 bags in MCAP storage: write them crash-safely with ``rosbags``, read them back with ``mcap``.

No rclpy here: the :mod:`softarm_control.recorder` node hands this module serialized CDR
bytes, and ``softarm_experiment report`` reads bags with it, so that a live run and a
report from any recorded bag (simulated or hardware) share one code path.

Layout written (rosbag2 version 9, what ``ros2 bag record -s mcap`` writes)::

    BAGDIR/metadata.yaml      # rosbag2_bagfile_information, rewritten atomically at every flush
    BAGDIR/BAGDIR.mcap        # profile "ros2", one schema (ros2msg, definition embedded) per type

Crash safety: :meth:`BagWriter.flush` closes the pending MCAP chunk (with its message
indexes), flushes and ``fsync``\\ s the file and rewrites ``metadata.yaml``. A process killed
with SIGKILL therefore leaves an MCAP file that is a valid sequence of complete records up to
the last flush, only without the summary section and footer. :func:`read_messages` reads such
a file by a linear scan, as the MCAP C++ reader used by ``ros2 bag`` does with its fallback
scan. A file cut at any byte (killed while a chunk was being written, or copied short) is read
up to its last complete record: the tail after it is left, and :class:`BagReadReport` says how
many bytes that was and counts the messages read, per topic (``metadata.yaml``'s counts are the
last flush's, not what the file holds).

Readers: every recorded topic decodes with ``rosbags`` (:func:`read_messages_rosbags`) and with
:func:`read_messages`; with the stock ``mcap`` Python reader (``mcap_ros2``) every one but the
actions' ``NAME/_action/feedback`` (type ``pkg/action/X_FeedbackMessage``, a name that reader
rejects), which :func:`decoder_factory` teaches it.
"""
from __future__ import annotations

import io
import os
import struct
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from io import StringIO
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from ruamel.yaml import YAML

from softarm_ros.paths import share_dir

BAG_VERSION = 9
"""rosbag2 metadata version written (Jazzy's)."""

_MCAP_MAGIC = b'\x89MCAP0\r\n'


class BagError(RuntimeError):
    """A bag could not be written or read; the message says why."""


class UnknownMessageType(BagError):
    """No message definition could be found for a type (not installed, not in the typestore)."""


# --------------------------------------------------------------------------------------------
# Message definitions
# --------------------------------------------------------------------------------------------

class MessageDefinitions:
    """Message definitions (``ros2msg`` text with dependencies) and RIHS01 hashes for any type.

    Types come from rosbags' Jazzy typestore (standard interfaces), else from the installed
    interface files of the type's package found through the ament index (``msg/*.msg``,
    ``action/*.action``). Action topic types (``pkg/action/X_FeedbackMessage``) are synthesised as
    rosidl does: ``unique_identifier_msgs/UUID goal_id`` + ``pkg/action/X_Feedback feedback``.
    """

    def __init__(self, share_dirs: dict[str, Path] | None = None) -> None:
        """:param share_dirs: package name -> share directory, overriding the ament index."""
        self._store = get_typestore(Stores.ROS2_JAZZY)
        self._share = dict(share_dirs or {})
        self._cache: dict[str, tuple[str, str]] = {}

    def _share_of(self, package: str) -> Path | None:
        if package not in self._share:
            d = share_dir(package)
            if d is None:
                return None
            self._share[package] = d
        return self._share[package]

    @staticmethod
    def _alias(msgtype: str) -> str:
        # rosbags' msgdef generator only writes ``pkg/msg/X`` names; an action's sub-messages
        # are embedded under ``pkg/X_Feedback`` then, which decoders resolve inside the schema.
        pkg, kind, name = msgtype.split('/')
        return f'{pkg}/msg/{name}' if kind != 'msg' else msgtype

    def _unalias_text(self, msgdef: str) -> str:
        # give the action sub-messages their real names back (pkg/action/X_Feedback), so that
        # readers that re-hash the embedded definition (rosbags) find the recorded RIHS01 hash
        import re

        for name in list(self._store.fielddefs):
            pkg, kind, base = name.split('/')
            if kind != 'action':
                continue
            short = f'{pkg}/{base}'
            msgdef = re.sub(rf'(?m)^(MSG: ){re.escape(short)}$', rf'\g<1>{name}', msgdef)
            msgdef = re.sub(rf'(?m)^{re.escape(short)}(\[\d*\])? ', lambda m: f'{name}{m.group(1) or ""} ', msgdef)
        return msgdef

    def _register(self, types: dict) -> None:
        self._store.register(types)
        aliased = {}
        for name, (consts, fields) in types.items():
            aliased[self._alias(name)] = (consts, [(fname, self._alias_field(f)) for fname, f in fields])
        self._store.register(aliased)

    def _alias_field(self, fdesc):
        # fdesc is a rosbags field description: (Nodetype, payload); rewrite nested names.
        kind, payload = fdesc
        if isinstance(payload, str) and payload.count('/') == 2:
            return (kind, self._alias(payload))
        if isinstance(payload, tuple) and payload and isinstance(payload[0], tuple):
            inner = payload[0]
            if isinstance(inner[1], str) and inner[1].count('/') == 2:
                return (kind, ((inner[0], self._alias(inner[1])),) + payload[1:])
        return fdesc

    def _missing_deps(self, msgtype: str) -> list[str]:
        out = []
        for _, (kind, payload) in self._store.fielddefs[msgtype][1]:
            names = []
            if isinstance(payload, str):
                names.append(payload)
            elif isinstance(payload, tuple) and payload and isinstance(payload[0], tuple):
                if isinstance(payload[0][1], str):
                    names.append(payload[0][1])
            out += [n for n in names if n.count('/') == 2 and n not in self._store.fielddefs]
        return out

    def _load(self, msgtype: str) -> None:
        if msgtype in self._store.fielddefs:
            for dep in self._missing_deps(msgtype):
                self._load(dep)
            return
        try:
            pkg, kind, name = msgtype.split('/')
        except ValueError:
            raise UnknownMessageType(f'{msgtype!r} is not a ROS 2 type name (pkg/msg/Name)') from None
        share = self._share_of(pkg)
        if kind == 'msg':
            path = share / 'msg' / f'{name}.msg' if share else None
            if path is None or not path.exists():
                raise UnknownMessageType(f'no definition for {msgtype}: {pkg} is not installed '
                                         'or has no such message')
            self._register(get_types_from_msg(path.read_text(), msgtype))
        elif kind == 'action':
            action, _, part = name.rpartition('_')
            if not action:
                raise UnknownMessageType(f'{msgtype}: not an action message type')
            path = share / 'action' / f'{action}.action' if share else None
            if path is None or not path.exists():
                raise UnknownMessageType(f'no definition for {msgtype}: no {pkg}/action/{action}.action')
            # goal --- result --- feedback, each in .msg syntax (rosbags' IDL parser does not
            # accept rosidl's @verbatim comment annotations, so the .action file is used)
            parts = [[]]
            for line in path.read_text().splitlines():
                if line.strip() == '---':
                    parts.append([])
                else:
                    parts[-1].append(line)
            if len(parts) != 3:
                raise UnknownMessageType(f'{path}: expected goal --- result --- feedback')
            for suffix, lines in zip(('Goal', 'Result', 'Feedback'), parts):
                self._register(get_types_from_msg('\n'.join(lines), f'{pkg}/action/{action}_{suffix}'))
            if part == 'FeedbackMessage':
                self._register(get_types_from_msg(
                    f'unique_identifier_msgs/UUID goal_id\n{pkg}/action/{action}_Feedback feedback',
                    msgtype))
            if msgtype not in self._store.fielddefs:
                raise UnknownMessageType(f'no definition for {msgtype}')
        else:
            raise UnknownMessageType(f'{msgtype}: only msg and action message types are recorded')
        for dep in self._missing_deps(msgtype):
            self._load(dep)

    def get(self, msgtype: str) -> tuple[str, str]:
        """Return ``(msgdef, rihs01)`` for ``msgtype``.

        :param msgtype: e.g. ``softarm_msgs/msg/ArmState`` or
            ``softarm_msgs/action/ShapeTarget_FeedbackMessage``.
        :return: the ``ros2msg`` definition text with every dependency embedded (the MCAP
            schema data rosbag2 writes) and the RIHS01 type hash.
        :raises UnknownMessageType: if no definition can be found.
        """
        if msgtype not in self._cache:
            try:
                self._load(msgtype)
                alias = self._alias(msgtype)
                if alias not in self._store.fielddefs:
                    self._load(alias)
                msgdef, _ = self._store.generate_msgdef(alias, ros_version=2)
                msgdef = self._unalias_text(msgdef)
                self._cache[msgtype] = (msgdef, self._store.hash_rihs01(msgtype))
            except UnknownMessageType:
                raise
            except Exception as exc:  # rosbags' parsers raise their own error types
                raise UnknownMessageType(f'{msgtype}: cannot build its definition: {exc}') from exc
        return self._cache[msgtype]


# --------------------------------------------------------------------------------------------
# QoS
# --------------------------------------------------------------------------------------------

_ZERO = QosTime(0, 0)
_INF = QosTime(0x7FFFFFFF, 0xFFFFFFFF)  # rmw's "infinite" as rosbag2 writes it


def make_qos(reliable: bool, transient_local: bool, depth: int = 10) -> Qos:
    """A rosbags :class:`~rosbags.interfaces.Qos` for ``offered_qos_profiles`` in the metadata.

    :param reliable: reliable (``True``) or best effort.
    :param transient_local: transient-local (``True``) or volatile durability.
    :param depth: history depth (keep last).
    """
    return Qos(QosHistory.KEEP_LAST, int(depth),
               QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
               _INF, _INF, QosLiveliness.AUTOMATIC, _INF, False)


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------

@dataclass
class TopicCount:
    """Per-topic bookkeeping of a :class:`BagWriter`."""

    topic: str
    msgtype: str
    written: int = 0
    dropped: int = 0
    reasons: dict[str, int] = field(default_factory=dict)


class BagWriter:
    """A rosbag2 (MCAP) bag being written; flush it periodically, close it at the end.

    Not thread-safe: call it from one thread (the recorder's writer thread).
    """

    def __init__(self, path: str | os.PathLike, definitions: MessageDefinitions | None = None) -> None:
        """Create the bag directory ``path`` (it must not exist) and open the MCAP file.

        :raises BagError: if ``path`` exists or cannot be created.
        """
        self.path = Path(path)
        self.definitions = definitions or MessageDefinitions()
        try:
            self._writer = Writer(self.path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
            self._writer.open()
        except Exception as exc:  # rosbags raises WriterError or OSError
            raise BagError(f'cannot create bag {self.path}: {exc}') from exc
        self._conns: dict[str, Any] = {}
        self.counts: dict[str, TopicCount] = {}
        self.custom_data: dict[str, str] = {}
        self._closed = False
        self.flushes = 0
        self.flush()

    @property
    def mcap_path(self) -> Path:
        """The MCAP file inside the bag directory."""
        return self.path / f'{self.path.name}.mcap'

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos] = (), type_hash: str | None = None) -> None:
        """Add a channel (with its schema) for ``topic``.

        :param topic: fully qualified topic name, e.g. ``/arm/state``.
        :param msgtype: ROS 2 type name.
        :param qos: the publishers' offered QoS profiles (written to the metadata).
        :param type_hash: RIHS01 hash as discovered on the graph; defaults to the computed one.
        :raises UnknownMessageType: if the type's definition cannot be found.
        """
        if topic in self._conns:
            return
        msgdef, rihs01 = self.definitions.get(msgtype)
        self._conns[topic] = self._writer.add_connection(
            topic, msgtype, msgdef=msgdef, rihs01=type_hash or rihs01, offered_qos_profiles=list(qos))
        self.counts.setdefault(topic, TopicCount(topic, msgtype))

    def has_topic(self, topic: str) -> bool:
        """Whether a channel for ``topic`` exists."""
        return topic in self._conns

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Append one serialized (CDR) message, received at ``timestamp_ns``.

        :raises KeyError: if :meth:`add_topic` was not called for ``topic``.
        """
        self._writer.write(self._conns[topic], int(timestamp_ns), data)
        self.counts[topic].written += 1

    def write_message(self, topic: str, timestamp_ns: int, msg: Any) -> None:
        """Serialize an rclpy message (as it would travel over DDS) and append it.

        For scripts and tests that write bags themselves; the recorder writes what DDS delivered.
        """
        from rclpy.serialization import serialize_message

        self.write(topic, timestamp_ns, trim_cdr(serialize_message(msg), self.counts[topic].msgtype,
                                                  self.definitions))

    def count_dropped(self, topic: str, reason: str, n: int = 1, msgtype: str = '') -> None:
        """Count ``n`` messages of ``topic`` that could not be kept, with the reason."""
        c = self.counts.setdefault(topic, TopicCount(topic, msgtype))
        c.dropped += n
        c.reasons[reason] = c.reasons.get(reason, 0) + n

    @property
    def written(self) -> int:
        """Messages written so far."""
        return sum(c.written for c in self.counts.values())

    @property
    def dropped(self) -> int:
        """Messages counted as not kept so far."""
        return sum(c.dropped for c in self.counts.values())

    def _dropped_report(self) -> str:
        parts = [f'{c.topic}: {c.dropped} ({", ".join(f"{k} {v}" for k, v in sorted(c.reasons.items()))})'
                 for c in self.counts.values() if c.dropped]
        return '; '.join(parts) if parts else 'none'

    def _metadata(self) -> dict:
        w = self._writer
        count = sum(w.counts.values())
        start = w.min_timestamp if count else 0
        duration = max(0, w.max_timestamp - w.min_timestamp) if count else 0
        custom = dict(self.custom_data)
        custom['softarm.dropped_messages'] = str(self.dropped)
        custom['softarm.dropped_detail'] = self._dropped_report()
        return {'rosbag2_bagfile_information': {
            'version': BAG_VERSION,
            'storage_identifier': 'mcap',
            'relative_file_paths': [self.mcap_path.name],
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': {'name': c.topic, 'type': c.msgtype,
                                    'serialization_format': 'cdr',
                                    'offered_qos_profiles': dump_qos_v9(c.ext.offered_qos_profiles),
                                    'type_description_hash': c.digest},
                 'message_count': w.counts[c.id]}
                for c in w.connections],
            'compression_format': '',
            'compression_mode': '',
            'files': [{'path': self.mcap_path.name,
                       'starting_time': {'nanoseconds_since_epoch': start},
                       'duration': {'nanoseconds': duration},
                       'message_count': count}],
            'custom_data': custom,
            'ros_distro': 'jazzy',
        }}

    def _write_metadata(self) -> None:
        yaml = YAML(typ='safe')
        yaml.default_flow_style = False
        buf = StringIO()
        yaml.dump(self._metadata(), buf)
        tmp = self.path / 'metadata.yaml.tmp'
        with open(tmp, 'w', encoding='utf8') as fh:
            fh.write(buf.getvalue())
            fh.flush()
            os.fsync(fh.fileno())
        tmp.replace(self.path / 'metadata.yaml')

    def flush(self) -> None:
        """Make everything written so far durable: close the MCAP chunk, fsync, rewrite metadata.

        After this returns, a SIGKILL loses nothing written before the call.
        """
        if self._closed:
            return
        storage = self._writer.storage  # rosbags McapWriter (pinned rosbags 0.11.x internals)
        if storage.chunk.bio.tell():
            storage.close_chunk()
        storage.bio.flush()
        os.fsync(storage.bio.fileno())
        self._write_metadata()
        self.flushes += 1

    def close(self) -> None:
        """Write the MCAP summary and footer and the final ``metadata.yaml``."""
        if self._closed:
            return
        self._writer.custom_data.update(self.custom_data)
        self._writer.close()
        self._closed = True
        self._write_metadata()  # rosbags' metadata plus our drop counts

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def trim_cdr(data: bytes, msgtype: str, definitions: MessageDefinitions) -> bytes:
    """``data`` without the bytes after the end of its CDR message.

    rmw_fastrtps' ``serialize_message`` returns a buffer padded to the type's 8-byte alignment
    without saying so in the encapsulation options; DDS puts only the message (4-byte aligned)
    on the wire. rosbags rejects more than 3 trailing bytes ("CDR message size mismatch"), so a
    message serialized in-process is cut to its real length before it goes into a bag.
    """
    definitions.get(msgtype)  # registers the type and its dependencies
    store = definitions._store
    msgdef = store.get_msgdef(msgtype)
    little = bool(data[1] & 1)
    func = msgdef.deserialize_cdr_le if little else msgdef.deserialize_cdr_be
    _, pos = func(memoryview(data)[4:], 0, msgdef.cls, store)
    end = 4 + pos + (-pos % 4)  # the wire payload: the message, padded to 4 bytes
    return bytes(data[:end])


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------

@dataclass
class BagFileRead:
    """What :func:`read_messages` found in one MCAP file.

    :ivar path: the file. :ivar size: its length, bytes.
    :ivar finished: it ends with its footer (closed cleanly; read through its index).
    :ivar complete_bytes: bytes up to the end of its last complete record (``size`` if finished).
    :ivar messages: message records per topic in the file (all topics, read or not).
    """

    path: Path
    size: int
    finished: bool
    complete_bytes: int
    messages: dict[str, int] = field(default_factory=dict)

    @property
    def cut_bytes(self) -> int:
        """Bytes after the last complete record: a truncated tail that is not read."""
        return self.size - self.complete_bytes


@dataclass
class BagReadReport:
    """Filled by :func:`read_messages` as it reads (pass one in): per file, and in total."""

    files: list[BagFileRead] = field(default_factory=list)

    @property
    def truncated(self) -> bool:
        """Some file was not closed cleanly (no footer: its writer was killed, or it was cut)."""
        return any(not f.finished for f in self.files)

    @property
    def cut_bytes(self) -> int:
        """Bytes left unread after the last complete record, over all files."""
        return sum(f.cut_bytes for f in self.files)

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages per topic in the bag as read."""
        out: dict[str, int] = {}
        for f in self.files:
            for t, n in f.messages.items():
                out[t] = out.get(t, 0) + n
        return out

    @property
    def message_count(self) -> int:
        """Messages in the bag as read."""
        return sum(self.message_counts.values())

    def as_dict(self) -> dict[str, Any]:
        """For ``summary.json``."""
        return {'truncated': self.truncated, 'cut_bytes': self.cut_bytes,
                'message_count': self.message_count, 'message_counts': self.message_counts,
                'files': [{'path': f.path.name, 'finished': f.finished, 'size': f.size,
                           'cut_bytes': f.cut_bytes} for f in self.files]}


@dataclass
class BagMessage:
    """One decoded message of a bag."""

    topic: str
    msgtype: str
    log_time_ns: int
    msg: Any


def bag_files(bagdir: str | os.PathLike) -> list[Path]:
    """The MCAP files of a bag directory (from ``metadata.yaml``, else ``*.mcap``).

    :raises BagError: if there is none.
    """
    bagdir = Path(bagdir)
    if bagdir.is_file() and bagdir.suffix == '.mcap':
        return [bagdir]
    meta = bagdir / 'metadata.yaml'
    files: list[Path] = []
    if meta.exists():
        info = YAML(typ='safe').load(meta.read_text())['rosbag2_bagfile_information']
        if info.get('storage_identifier') != 'mcap':
            raise BagError(f'{bagdir}: storage {info.get("storage_identifier")!r}, only mcap is read')
        files = [bagdir / p for p in info.get('relative_file_paths', [])]
    if not files:
        files = sorted(bagdir.glob('*.mcap'))
    files = [f for f in files if f.exists()]
    if not files:
        raise BagError(f'{bagdir}: no MCAP file (is it a rosbag2 bag directory?)')
    return files


def is_finished(mcap_path: str | os.PathLike) -> bool:
    """Whether an MCAP file ends with its footer and magic (closed cleanly)."""
    with open(mcap_path, 'rb') as fh:
        fh.seek(0, os.SEEK_END)
        if fh.tell() < 2 * len(_MCAP_MAGIC) + 29:
            return False
        fh.seek(-len(_MCAP_MAGIC), os.SEEK_END)
        return fh.read() == _MCAP_MAGIC


def decoder_factory():
    """mcap-ros2-support's decoder factory, taught action message names.

    Its vendored rosidl parser rejects ``_`` in message names, so the topic types of actions
    (``pkg/action/X_FeedbackMessage``) do not decode as written by rosbag2. The wire format
    does not depend on names: such schemas are decoded under names with the ``_`` removed.
    For users of the ``mcap`` reader:
    ``make_reader(fh, decoder_factories=[decoder_factory()]).iter_decoded_messages()`` decodes
    every topic of our bags, ``_action/feedback`` included (every other recorded topic, the
    actions' plain ``NAME/goal`` and ``NAME/result`` copies among them, decodes with the stock
    ``mcap_ros2.decoder.DecoderFactory`` too).
    """
    import re

    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    class _Factory(DecoderFactory):
        def decoder_for(self, message_encoding, schema):
            if schema is not None and '_' in schema.name.rsplit('/', 1)[-1]:
                text = schema.data.decode()
                text = re.sub(r'(?m)^(MSG: )?([A-Za-z0-9_]+/)(?:(?:msg|action|srv)/)?([A-Za-z0-9_]+)',
                              lambda m: (m.group(1) or '') + m.group(2) + m.group(3).replace('_', ''), text)
                pkg, *_, name = schema.name.split('/')
                schema = Schema(id=schema.id, name=f'{pkg}/msg/{name.replace("_", "")}',
                                encoding=schema.encoding, data=text.encode())
            return super().decoder_for(message_encoding, schema)

    return _Factory()


def read_messages(bagdir: str | os.PathLike, topics: Iterable[str] | None = None,
                  report: BagReadReport | None = None) -> Iterator[BagMessage]:
    """Decode the messages of a bag in log-time order, with the definitions embedded in it.

    Works on bags closed cleanly (indexed read) and on bags whose writer was killed or whose file
    was cut at any byte (linear scan of the complete records; the tail after the last complete
    one is not read, and ``report`` says how long it was).

    :param bagdir: the bag directory (or one ``.mcap`` file).
    :param topics: fully qualified topic names to keep; ``None`` = all.
    :param report: filled as the files are read: finished or not, bytes cut, messages per topic.
    :raises BagError: if the bag cannot be read (no MCAP file, not MCAP, a corrupt record).
    """
    from mcap.reader import make_reader

    wanted = set(topics) if topics is not None else None
    for path in bag_files(bagdir):
        size = path.stat().st_size
        with open(path, 'rb') as fh:
            if is_finished(path):
                reader = make_reader(fh, decoder_factories=[decoder_factory()])
                info = BagFileRead(path, size, True, size)
                summary = reader.get_summary()
                if summary is not None and summary.statistics is not None:
                    for cid, n in summary.statistics.channel_message_counts.items():
                        ch = summary.channels.get(cid)
                        if ch is not None:
                            info.messages[ch.topic] = info.messages.get(ch.topic, 0) + n
                if report is not None:
                    report.files.append(info)
                if wanted is not None and not wanted:
                    continue
                it = reader.iter_decoded_messages(topics=list(wanted) if wanted else None,
                                                  log_time_order=True)
                for schema, channel, message, decoded in it:
                    yield BagMessage(channel.topic, schema.name, message.log_time, decoded)
            else:
                info = BagFileRead(path, size, False, _complete_end(fh, path))
                if report is not None:
                    report.files.append(info)
                yield from _read_unfinished(fh, wanted, info)


def _complete_end(fh, path) -> int:
    """Offset of the end of the last complete MCAP record (after the magic; 0 if that is cut).

    :raises BagError: if the file does not start with the MCAP magic.
    """
    size = fh.seek(0, os.SEEK_END)
    fh.seek(0)
    magic = fh.read(len(_MCAP_MAGIC))
    if magic != _MCAP_MAGIC:
        if len(magic) < len(_MCAP_MAGIC) and _MCAP_MAGIC.startswith(magic):
            return 0        # cut inside the magic: nothing complete
        raise BagError(f'{path}: not an MCAP file')
    end = len(_MCAP_MAGIC)
    while True:
        head = fh.read(9)
        if len(head) < 9:
            return end
        _, length = struct.unpack('<BQ', head)
        if end + 9 + length > size:
            return end
        end = fh.seek(end + 9 + length)


class _Prefix(io.RawIOBase):
    """The first ``end`` bytes of a binary file, read from its start."""

    def __init__(self, fh, end: int) -> None:
        super().__init__()
        self._fh, self._end = fh, end
        fh.seek(0)

    def readable(self) -> bool:
        return True

    def readinto(self, buf) -> int:
        n = min(len(buf), self._end - self._fh.tell())
        if n <= 0:
            return 0
        data = self._fh.read(n)
        buf[:len(data)] = data
        return len(data)


def _read_unfinished(fh, wanted, info: BagFileRead) -> Iterator[BagMessage]:
    """Linear scan of the complete records of an MCAP file without summary/footer."""
    from mcap.exceptions import EndOfFile, McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    factory = decoder_factory()
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, Any] = {}
    out: list[BagMessage] = []
    if info.complete_bytes == 0:
        return
    stream = io.BufferedReader(_Prefix(fh, info.complete_bytes))
    try:
        for rec in StreamReader(stream, skip_magic=False, emit_chunks=False, validate_crcs=False).records:
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None:
                    continue
                info.messages[ch.topic] = info.messages.get(ch.topic, 0) + 1
                if wanted is not None and ch.topic not in wanted:
                    continue
                schema = schemas[ch.schema_id]
                if ch.id not in decoders:
                    decoders[ch.id] = factory.decoder_for(ch.message_encoding, schema)
                out.append(BagMessage(ch.topic, schema.name, rec.log_time, decoders[ch.id](rec.data)))
    except EndOfFile:
        pass  # the end of the complete records
    except (McapError, struct.error, ValueError, KeyError) as exc:
        raise BagError(f'{info.path}: a complete record does not parse: {type(exc).__name__}: {exc}') from exc
    out.sort(key=lambda m: m.log_time_ns)
    yield from out


def bag_report(bagdir: str | os.PathLike) -> BagReadReport:
    """What the bag holds as read (finished or not, bytes cut, messages per topic); decodes nothing.

    :raises BagError: as :func:`read_messages`.
    """
    report = BagReadReport()
    for _ in read_messages(bagdir, topics=(), report=report):
        pass
    return report


def bag_summary(bagdir: str | os.PathLike) -> dict:
    """``metadata.yaml``'s information as a dict (what ``ros2 bag info`` prints)."""
    meta = Path(bagdir) / 'metadata.yaml'
    if not meta.exists():
        raise BagError(f'{bagdir}: no metadata.yaml')
    return YAML(typ='safe').load(meta.read_text())['rosbag2_bagfile_information']


def rosbags_typestore(bagdir: str | os.PathLike):
    """A ``rosbags`` typestore of every type embedded in a bag (no installed interfaces needed).

    For reading our bags with ``rosbags``: ``rosbags.rosbag2.Reader`` plus this store's
    ``deserialize_cdr``. ``rosbags.highlevel.AnyReader`` refuses bags with action topics: its
    ``.msg`` parser files ``pkg/action/X_Feedback`` under ``pkg/msg/``, so its re-hash of
    ``X_FeedbackMessage`` cannot match the RIHS01 hash the graph announced (and ``ros2 bag
    record`` stores the same hash).

    :raises BagError: if the bag cannot be opened.
    """
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    try:
        with Reader(Path(bagdir)) as reader:
            for conn in reader.connections:
                store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
    except Exception as exc:  # rosbags raises its own error types
        raise BagError(f'{bagdir}: rosbags cannot open it: {exc}') from exc
    return store


def read_messages_rosbags(bagdir: str | os.PathLike, topics: Iterable[str] | None = None
                          ) -> Iterator[BagMessage]:
    """:func:`read_messages` through ``rosbags`` (its dataclass messages), for cross-checks.

    :raises BagError: if the bag cannot be read or a message does not decode.
    """
    from rosbags.rosbag2 import Reader

    store = rosbags_typestore(bagdir)
    with Reader(Path(bagdir)) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in set(topics)]
        for conn, t, raw in reader.messages(connections=conns):
            try:
                msg = store.deserialize_cdr(raw, conn.msgtype)
            except Exception as exc:
                raise BagError(f'{conn.topic} at {t}: {exc}') from exc
            yield BagMessage(conn.topic, conn.msgtype, t, msg)
