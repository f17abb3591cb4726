"""``recorder``: records the graph's topics to a rosbag2 bag in MCAP storage.

``ros2 bag`` is not available from PyPI, so this node does its job with the ``rosbags``
library (see :mod:`softarm_control.bag`): MCAP profile ``ros2``, one schema per type with the
message definition embedded, a rosbag2 ``metadata.yaml`` — what ``ros2 bag info``/``play``,
Foxglove and PlotJuggler read.

- Topics (parameter ``topics``; default :data:`DEFAULT_TOPICS`: every topic of ARCHITECTURE.md,
  ``/diagnostics`` and the actions' feedback and status topics) are subscribed as soon as a
  publisher appears, with a QoS matched to the publishers (best effort if any publisher is best
  effort, as the sensor-data ``mocap/endpoints``; transient local only if all are), like
  ``ros2 bag record``'s adaptive QoS.
- Messages are received serialized (``raw=True``) and handed to a writer thread through a
  bounded queue that the writer drains every ``WRITE_PERIOD`` s (a wake-up per message would
  cost more than the write); the executor never waits for the disk. The writer flushes every
  ``flush_period`` seconds: a recorder killed with SIGKILL leaves a bag readable up to the
  last flush.
- Messages it could not keep (writer queue full, lost in transport as reported by the
  middleware, write errors) are counted per topic and reason, published on ``/diagnostics``,
  written to ``metadata.yaml`` (``custom_data: softarm.dropped_messages``) and logged at the end.
- A discovered topic it cannot type (a type name that is not ``pkg/msg|srv|action/Name``, as a
  foreign DDS participant announces, a package not installed, no definition) is skipped and
  reported once: logged, and named with the reason on ``/diagnostics`` (WARN); the other topics
  go on being recorded.
"""
from __future__ import annotations

import collections
import importlib
import re
import sys
import threading
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from softarm_ros import diagnostics
from softarm_ros.executors import events_executor
from softarm_ros.node import run
from softarm_ros.params import declare, param

from softarm_control.bag import BagError, BagWriter, MessageDefinitions, UnknownMessageType, make_qos

DEFAULT_TOPICS: tuple[str, ...] = (
    'mocap/endpoints', 'arm/state', 'arm/reference', 'cylinders/command', 'cylinders/state',
    'stage/state', '/diagnostics',
    'arm/shape/_action/feedback', 'arm/shape/_action/status',
    'arm/move_to_point/_action/feedback', 'arm/move_to_point/_action/status',
    'stage/rotate/_action/feedback', 'stage/rotate/_action/status',
    'stage/linear_state', 'stage/force', 'sim/pipe_truth',       # the pipe insertion's (sim_hardware --scene pipe)
    'stage/translate/_action/feedback', 'stage/translate/_action/status',
    # the actions' plain goal and result copies (softarm_ros.actions): decodable by every reader
    'arm/shape/goal', 'arm/shape/result', 'arm/move_to_point/goal', 'arm/move_to_point/result',
    'stage/rotate/goal', 'stage/rotate/result', 'stage/translate/goal', 'stage/translate/result',
    'arm/markers', 'scene/markers',
)
"""Topics recorded by default (relative names resolve in the recorder's namespace)."""


@dataclass(frozen=True)
class RecorderParams:
    """The recorder's parameters, read once at construction (units: s, messages)."""

    output: str = param('', "bag directory to create (must not exist); '' = rosbag2_YYYY_MM_DD-HH_MM_SS here")
    topics: tuple[str, ...] = param(list(DEFAULT_TOPICS), 'topics to record (relative names resolve in this namespace)')
    flush_period: float = param(1.0, 'seconds between flushes to disk; a SIGKILL loses at most this much',
                                range=(0.01, 60.0))
    discovery_period: float = param(0.5, 'seconds between looks for new publishers of the recorded topics',
                                    range=(0.01, 60.0))
    queue_depth: int = param(1000, 'history depth of each subscription', range=(1, 100000))
    max_pending: int = param(100000, 'messages waiting for the writer thread before new ones are counted as dropped',
                             range=(1, 10000000))


_TYPE_NAME = re.compile(r'[A-Za-z][A-Za-z0-9_]*/(msg|srv|action)/[A-Za-z][A-Za-z0-9_]*')


def import_message_type(type_name: str):
    """The Python class of a ROS 2 type name (``pkg/msg/Name``, ``pkg/action/Name_FeedbackMessage``).

    :raises ImportError: if the name is not of that form, or the package or type is not installed.
    """
    if not _TYPE_NAME.fullmatch(type_name):
        raise ImportError(f'{type_name!r} is not a ROS 2 type name (pkg/msg/Name)')
    pkg, kind, name = type_name.split('/')
    mod = importlib.import_module(f'{pkg}.{kind}')
    if hasattr(mod, name):
        return getattr(mod, name)
    base, _, part = name.rpartition('_')
    if kind == 'action' and hasattr(mod, base):
        action = getattr(mod, base)
        if part in ('Goal', 'Result', 'Feedback'):
            return getattr(action, part)
        impl = getattr(action, 'Impl')
        if hasattr(impl, part):
            return getattr(impl, part)
    raise ImportError(f'{type_name}: no such type in {pkg}.{kind}')


WRITE_PERIOD = 0.02
"""s between the writer thread's drains of the queue."""


class Recorder(Node):
    """Records topics to a rosbag2 MCAP bag; see the module docstring."""

    def __init__(self, **node_kwargs) -> None:
        """:param node_kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``...)."""
        node_kwargs.setdefault('node_name', 'recorder')
        super().__init__(**node_kwargs)
        self.params = declare(self, RecorderParams)
        out = self.params.output or datetime.now().strftime('rosbag2_%Y_%m_%d-%H_%M_%S')
        self.bag_path = Path(out).resolve()
        # Create the bag now: a bad output directory fails the node at once, with the reason.
        try:
            self._bag = BagWriter(self.bag_path, MessageDefinitions())
        except BagError:
            super().destroy_node()
            raise
        self._bag.custom_data['softarm.recorder'] = self.get_fully_qualified_name()
        # deque appends and pops are atomic: the callback and the writer thread need no lock
        self._queue: collections.deque = collections.deque()
        self._stop = threading.Event()
        self._wanted = {self.resolve_topic_name(t) for t in self.params.topics}
        self._subs: dict[str, object] = {}
        self._unrecordable: dict[str, str] = {}
        self._lock = threading.Lock()  # guards drop counting from both threads
        self._pending_drops: list[tuple[str, str, int]] = []
        self._write_error: str | None = None
        self._closed = False
        self._writer = threading.Thread(target=self._write_loop, name='recorder-writer', daemon=True)
        self._writer.start()

        steady = Clock(clock_type=ClockType.STEADY_TIME)  # works before /clock arrives
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._discovery_timer = self.create_timer(self.params.discovery_period, self._discover, clock=steady)
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self._discover()
        self.get_logger().info(f'recording {len(self._wanted)} topics to {self.bag_path}')

    # ---------------------------------------------------------------- discovery (executor)

    def _qos_for(self, topic: str):
        infos = self.get_publishers_info_by_topic(topic)
        if not infos:
            return None, [], None
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.params.queue_depth,
                         reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        offered = [make_qos(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE,
                            i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL,
                            max(1, int(i.qos_profile.depth))) for i in infos]
        type_hash = str(infos[0].topic_type_hash) if getattr(infos[0], 'topic_type_hash', None) else None
        if type_hash and not type_hash.startswith('RIHS01_'):
            type_hash = None
        return qos, offered, type_hash

    def _discover(self) -> None:
        if self._closed:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic not in self._wanted or topic in self._subs or topic in self._unrecordable:
                continue
            if not types:
                continue
            type_name = types[0]
            qos, offered, type_hash = self._qos_for(topic)
            if qos is None:
                continue  # only subscribers so far: wait for a publisher to match its QoS
            try:
                msg_class = import_message_type(type_name)
                self._bag.definitions.get(type_name)  # fails here, not in the writer thread
            except (ImportError, UnknownMessageType) as exc:
                self._unrecordable[topic] = f'{type_name}: {exc}'
                self.get_logger().error(f'cannot record {topic}: {exc}')
                continue
            self._queue.append(('topic', topic, type_name, offered, type_hash))  # before any message
            events = SubscriptionEventCallbacks(
                message_lost=lambda st, t=topic: self._count_drop(t, 'lost in transport',
                                                                  st.total_count_change))
            self._subs[topic] = self.create_subscription(
                msg_class, topic, lambda data, t=topic: self._on_message(t, data), qos,
                raw=True, event_callbacks=events)
            self.get_logger().info(f'recording {topic} [{type_name}] '
                                   f'({qos.reliability.name.lower()}, {qos.durability.name.lower()})')

    def _on_message(self, topic: str, data: bytes) -> None:
        if len(self._queue) >= self.params.max_pending:
            self._count_drop(topic, 'writer queue full', 1)
            return
        self._queue.append(('msg', topic, self.get_clock().now().nanoseconds, data))

    def _count_drop(self, topic: str, reason: str, n: int) -> None:
        if n <= 0:
            return
        with self._lock:
            self._pending_drops.append((topic, reason, int(n)))

    # ---------------------------------------------------------------- writer thread

    def _apply_drops(self) -> None:
        with self._lock:
            drops, self._pending_drops = self._pending_drops, []
        for topic, reason, n in drops:
            self._bag.count_dropped(topic, reason, n)

    def _drain(self) -> None:
        q = self._queue
        while q:
            self._handle(q.popleft())

    def _write_loop(self) -> None:
        bag = self._bag
        next_flush = time.monotonic() + self.params.flush_period
        while not self._stop.wait(WRITE_PERIOD):
            self._drain()
            if time.monotonic() >= next_flush:
                self._apply_drops()
                try:
                    bag.flush()
                except OSError as exc:
                    self._write_error = f'flush failed: {exc}'
                next_flush = time.monotonic() + self.params.flush_period
        self._drain()  # what is still queued, then close the bag
        self._apply_drops()
        try:
            bag.close()
        except OSError as exc:
            self._write_error = f'close failed: {exc}'

    def _handle(self, item) -> None:
        kind, topic = item[0], item[1]
        if kind == 'topic':
            _, _, type_name, offered, type_hash = item
            try:
                self._bag.add_topic(topic, type_name, offered, type_hash)
            except (BagError, OSError) as exc:
                self._write_error = f'{topic}: {exc}'
            return
        _, _, stamp, data = item
        if not self._bag.has_topic(topic):
            self._bag.count_dropped(topic, 'no channel', 1)
            return
        try:
            self._bag.write(topic, stamp, data)
        except OSError as exc:
            self._write_error = str(exc)
            self._bag.count_dropped(topic, f'write error: {exc.strerror or exc}', 1)

    # ---------------------------------------------------------------- reporting

    def stats(self) -> dict:
        """Counts so far: ``written``, ``dropped`` (both totals), ``per_topic`` and ``unrecordable``.

        Written counts are the writer thread's; drops not yet applied by it are included.
        """
        with self._lock:
            pending = sum(n for _, _, n in self._pending_drops)
        per_topic = {c.topic: {'written': c.written, 'dropped': c.dropped, 'reasons': dict(c.reasons)}
                     for c in list(self._bag.counts.values())}
        return {'written': self._bag.written, 'dropped': self._bag.dropped + pending,
                'per_topic': per_topic, 'unrecordable': dict(self._unrecordable),
                'error': self._write_error, 'bag': str(self.bag_path)}

    def _publish_diagnostics(self) -> None:
        st = self.stats()
        problems = []
        if st['dropped']:
            problems.append(f"{st['dropped']} messages not kept")
        if st['unrecordable']:
            problems.append(f"{len(st['unrecordable'])} topics not recordable")
        if st['error']:
            problems.append(st['error'])
        level = DiagnosticStatus.ERROR if st['error'] else (DiagnosticStatus.WARN if problems else DiagnosticStatus.OK)
        values = {'written': st['written'], 'dropped': st['dropped'], 'topics': len(self._subs),
                  **{f'dropped {t}': v['dropped'] for t, v in st['per_topic'].items() if v['dropped']},
                  **{f'not recorded {t}': why for t, why in st['unrecordable'].items()}}
        self._diag_pub.publish(diagnostics.array(self, [diagnostics.status(
            f'{self.get_name()}: bag', level, '; '.join(problems) or f"recording {len(self._subs)} topics", values,
            hardware_id=str(self.bag_path))]))

    def close(self) -> dict:
        """Stop recording, write the bag's index and metadata, log and return :meth:`stats`."""
        if not self._closed:
            self._closed = True
            for sub in self._subs.values():
                self.destroy_subscription(sub)
            self._stop.set()
            self._writer.join()
            st = self.stats()
            text = (f"bag {self.bag_path}: {st['written']} messages written, "
                    f"{st['dropped']} not kept")
            if st['dropped']:
                detail = {t: v['reasons'] for t, v in st['per_topic'].items() if v['dropped']}
                self.get_logger().warning(f'{text}: {detail}')
            else:
                self.get_logger().info(text)
            for t, why in st['unrecordable'].items():
                self.get_logger().warning(f'not recorded: {t} ({why})')
        return self.stats()

    def destroy_node(self) -> None:
        """Close the bag, then destroy the node."""
        self.close()
        super().destroy_node()


def make_node(**node_kwargs) -> Recorder:
    """Factory for composition: ``node_kwargs`` go to the :class:`rclpy.node.Node` constructor."""
    return Recorder(**node_kwargs)


def main(args=None) -> int:
    """``ros2 run softarm_control recorder --ros-args -p output:=BAGDIR``; 2 when the parameters
    are refused (an ``output`` that exists or cannot be made, a value out of range)."""
    # Shorter GIL slices for the writer thread: on the EventsExecutor the recorder fell behind
    # the publishers' KEEP_LAST 10 history when the simulator ran at ~3x real time (a 10-trial
    # kinematic run lost 358 messages in transport; none on the classic executor, which was 4x
    # the CPU). Our reading, not proven: the executor's middleware callbacks wait for the GIL
    # while the writer holds it for Python's default 5 ms. With 0.5 ms slices: 0 lost in 3 runs.
    sys.setswitchinterval(0.0005)
    return run(make_node, 'recorder', events_executor, args, refused=(BagError,))


if __name__ == '__main__':
    raise SystemExit(main())
