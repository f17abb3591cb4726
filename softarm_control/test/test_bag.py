"""Bags written by :class:`~softarm_control.bag.BagWriter` read back with both readers.

The ``mcap`` reader (what ``report`` uses) and ``rosbags`` (with the definitions embedded in the
bag only) must decode every message to the same values, custom types and action topics included.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softarm_control.bag import (BagError, BagWriter, MessageDefinitions, make_qos, read_messages,
                                 read_messages_rosbags, trim_cdr)

floats = st.floats(-1e3, 1e3, allow_nan=False)


def _arm_state(k, length, valid, frame):
    from softarm_msgs.msg import ArmState

    m = ArmState(curvature=list(k), length=list(length), tip_angle=[1.0] * len(k), valid=valid, age=0.5)
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = 12, 345
    return m


@settings(max_examples=60, deadline=None)
@given(k=st.lists(floats, min_size=0, max_size=6), n_len=st.integers(0, 5), valid=st.booleans(),
       frame=st.text('abc_', max_size=7))
def test_trim_cdr_leaves_exactly_the_message(k, n_len, valid, frame):
    from rclpy.serialization import deserialize_message, serialize_message
    from softarm_msgs.msg import ArmState

    defs = _DEFS
    raw = serialize_message(_arm_state(k, [0.1] * n_len, valid, frame))
    cut = trim_cdr(raw, 'softarm_msgs/msg/ArmState', defs)
    assert len(cut) % 4 == 0 and len(cut) <= len(raw) and raw.startswith(cut)
    # nothing of the message is lost: rclpy decodes the cut payload to the same message
    back = deserialize_message(cut, ArmState)
    assert list(back.curvature) == list(k) and back.valid == valid and back.header.frame_id == frame
    # and rosbags accepts it (at most 3 padding bytes after the message)
    store = defs._store
    msg = store.deserialize_cdr(cut, 'softarm_msgs/msg/ArmState')
    np.testing.assert_array_equal(msg.curvature, k)


_DEFS = MessageDefinitions()


def test_rosbags_and_mcap_read_the_same_messages(tmp_path: Path):
    from softarm_msgs.action import ShapeTarget
    from std_msgs.msg import String

    FeedbackMessage = ShapeTarget.Impl.FeedbackMessage
    bag = tmp_path / 'bag'
    with BagWriter(bag) as w:
        w.add_topic('/arm/state', 'softarm_msgs/msg/ArmState', [make_qos(False, False)])
        w.add_topic('/arm/shape/_action/feedback', 'softarm_msgs/action/ShapeTarget_FeedbackMessage')
        w.add_topic('/experiment/events', 'std_msgs/msg/String', [make_qos(True, True)])
        for i in range(20):
            w.write_message('/arm/state', 1000 + i, _arm_state([0.5 * i, -1.0, 2.0, 20.0], [0.1] * 4,
                                                                 i % 2 == 0, 'arm_base'))
            fb = FeedbackMessage()
            fb.goal_id.uuid = [i] * 16
            fb.feedback.curvature_reference = [float(i)] * 4
            fb.feedback.curvature_measured = [float(i) + 0.25] * 4
            fb.feedback.error_norm = 0.5
            w.write_message('/arm/shape/_action/feedback', 1000 + i, fb)
            w.write_message('/experiment/events', 1000 + i, String(data=f'event {i}' * (i % 3)))

    via_mcap = list(read_messages(bag))
    via_rosbags = list(read_messages_rosbags(bag))
    assert len(via_mcap) == len(via_rosbags) == 60
    key = lambda m: (m.log_time_ns, m.topic)  # noqa: E731
    for a, b in zip(sorted(via_mcap, key=key), sorted(via_rosbags, key=key)):
        assert a.topic == b.topic
        if a.topic == '/arm/state':
            np.testing.assert_array_equal(a.msg.curvature, b.msg.curvature)
            assert a.msg.valid == b.msg.valid and a.msg.header.frame_id == b.msg.header.frame_id == 'arm_base'
        elif a.topic == '/experiment/events':
            assert a.msg.data == b.msg.data
        else:
            assert list(a.msg.goal_id.uuid) == list(b.msg.goal_id.uuid)
            np.testing.assert_array_equal(a.msg.feedback.curvature_measured, b.msg.feedback.curvature_measured)


def test_rosbags_reader_says_what_is_wrong(tmp_path: Path):
    with pytest.raises(BagError, match='rosbags cannot open'):
        list(read_messages_rosbags(tmp_path / 'missing'))


def _chunk_ends(data: bytes) -> list[int]:
    """End offsets of the Chunk records (opcode 0x06) of an MCAP file, from its record framing
    (opcode u8, length u64 little-endian; MCAP specification)."""
    import struct

    ends, pos = [], 8
    while pos + 9 <= len(data):
        op, length = struct.unpack_from('<BQ', data, pos)
        pos += 9 + length
        if pos > len(data):
            break
        if op == 0x06:
            ends.append(pos)
    return ends


def test_a_bag_cut_at_any_byte_reads_every_complete_chunk_and_nothing_else(tmp_path: Path):
    """A writer killed while it wrote a chunk left a file cut mid-record, on which the reader
    raised struct.error. Copies of a real bag (left open as by SIGKILL, and closed) are cut at
    200 seeded random offsets each: every copy reads, the messages are exactly those of the
    chunks complete before the cut (all flushed ones among them), decoded, and the report says
    what was cut."""
    import random
    import shutil

    from softarm_msgs.action import ShapeTarget
    from std_msgs.msg import String

    from softarm_control.bag import BagReadReport

    bag = tmp_path / 'bag'
    w = BagWriter(bag)
    w.add_topic('/arm/state', 'softarm_msgs/msg/ArmState', [make_qos(True, False)])
    w.add_topic('/arm/shape/_action/feedback', 'softarm_msgs/action/ShapeTarget_FeedbackMessage')
    w.add_topic('/experiment/events', 'std_msgs/msg/String', [make_qos(True, True)])
    written: list[tuple[str, int]] = []        # (topic, sequence number) in write order
    flushed_at: list[tuple[int, int]] = []     # (file size after the flush, messages written before it)
    mcap = bag / 'bag.mcap'
    seq = 0
    for batch in range(12):
        for _ in range(25 + 7 * batch):
            w.write_message('/arm/state', 1000 + seq, _arm_state([0.1 * seq, 0.0, 1.0, 2.0], [0.1] * 4,
                                                                   True, str(seq)))
            written.append(('/arm/state', seq))
            seq += 1
            if seq % 5 == 0:
                fb = ShapeTarget.Impl.FeedbackMessage()
                fb.feedback.error_norm = float(seq)
                w.write_message('/arm/shape/_action/feedback', 1000 + seq, fb)
                written.append(('/arm/shape/_action/feedback', seq))
        w.write_message('/experiment/events', 1000 + seq, String(data=f'batch {batch}'))
        written.append(('/experiment/events', batch))
        w.flush()
        flushed_at.append((mcap.stat().st_size, len(written)))
    for extra in range(30):      # written after the last flush: still in the writer's memory
        w.write_message('/arm/state', 10_000 + extra, _arm_state([0.0] * 4, [0.1] * 4, True, 'late'))
    open_bytes = mcap.read_bytes()                # the file as a SIGKILL now would leave it
    w.close()
    closed_bytes = mcap.read_bytes()
    rng = random.Random(20260518)

    def seq_of(m):
        if m.topic == '/arm/state':
            return m.msg.header.frame_id if m.msg.header.frame_id == 'late' else int(m.msg.header.frame_id)
        if m.topic == '/experiment/events':
            return int(m.msg.data.split()[1])
        return int(m.msg.feedback.error_norm)

    for name, data in (('killed', open_bytes), ('closed', closed_bytes)):
        ends = _chunk_ends(data)
        assert len(ends) >= 12
        # each flush closed one chunk (nothing else closes one here); closing wrote the 13th
        per_chunk = [written[:n] for _, n in flushed_at] + [written + [('/arm/state', 'late')] * 30]
        cuts = sorted(rng.randrange(0, len(data) + 1) for _ in range(200)) + [0, 5, 8, len(data)]
        for cut in cuts:
            d = tmp_path / f'{name}_{cut}'
            d.mkdir()
            shutil.copy(bag / 'metadata.yaml', d / 'metadata.yaml')
            (d / 'bag.mcap').write_bytes(data[:cut])
            report = BagReadReport()
            got = list(read_messages(d, report=report))
            n_chunks = sum(e <= cut for e in ends)
            expected = per_chunk[n_chunks - 1] if n_chunks else []
            flushed = max((n for size, n in flushed_at if size <= cut), default=0)
            assert len(got) >= flushed, (name, cut)          # everything flushed before the cut
            assert sorted(((m.topic, seq_of(m)) for m in got), key=str) == sorted(expected, key=str), (name, cut)
            assert [m.log_time_ns for m in got] == sorted(m.log_time_ns for m in got)
            assert report.truncated == (cut < len(data) or name == 'killed')
            assert report.message_count == len(got)
            if report.truncated:
                assert 0 <= report.cut_bytes <= len(data) - max([8] + [e for e in ends if e <= cut])
            shutil.rmtree(d)


def _one_of_each_recorded_type():
    """(topic, type name, message) for every topic the recorder records by default."""
    from action_msgs.msg import GoalStatus, GoalStatusArray
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import Point
    from geometry_msgs.msg import WrenchStamped
    from softarm_msgs.action import MoveToPoint, RotateStage, ShapeTarget, TranslateStage
    from softarm_msgs.msg import (CylinderCommand, CylinderState, LinearStageState, PipeTruth, SegmentEndpoints,
                                  StageState)
    from visualization_msgs.msg import Marker, MarkerArray

    from softarm_control.arm_visualizer import to_marker
    from softarm_control.marker_geometry import REFERENCE_RED, shape_line

    line = to_marker(shape_line('reference', [1.0, 2.0, 3.0, 4.0], [0.1] * 4, 0.2, REFERENCE_RED), None)
    ball = Marker(ns='scene', id=0, type=Marker.SPHERE)
    out = [('/mocap/endpoints', 'softarm_msgs/msg/SegmentEndpoints',
            SegmentEndpoints(endpoints=[Point(x=0.1)] * 4, valid=[True, False, True, True])),
           ('/arm/state', 'softarm_msgs/msg/ArmState', _arm_state([1.0] * 4, [0.1] * 4, True, 'arm_base')),
           ('/arm/reference', 'softarm_msgs/msg/ArmState', _arm_state([2.0] * 4, [0.1] * 4, True, 'arm_base')),
           ('/cylinders/command', 'softarm_msgs/msg/CylinderCommand', CylinderCommand(position=[0.01] * 16)),
           ('/cylinders/state', 'softarm_msgs/msg/CylinderState', CylinderState(position=[0.01] * 16)),
           ('/stage/state', 'softarm_msgs/msg/StageState', StageState(angle=0.3)),
           ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', DiagnosticArray(status=[DiagnosticStatus(
               name='x: y', values=[KeyValue(key='k', value='v')])])),
           ('/arm/markers', 'visualization_msgs/msg/MarkerArray', MarkerArray(markers=[line, ball])),
           ('/scene/markers', 'visualization_msgs/msg/MarkerArray', MarkerArray(markers=[ball])),
           ('/stage/linear_state', 'softarm_msgs/msg/LinearStageState', LinearStageState(position=0.1)),
           ('/stage/force', 'geometry_msgs/msg/WrenchStamped', WrenchStamped()),
           ('/sim/pipe_truth', 'softarm_msgs/msg/PipeTruth', PipeTruth())]
    for name, action, goal, result, fb in (
            ('arm/shape', 'ShapeTarget', ShapeTarget.Goal(curvature=[1.0] * 4), ShapeTarget.Result(success=True),
             ShapeTarget.Impl.FeedbackMessage()),
            ('arm/move_to_point', 'MoveToPoint', MoveToPoint.Goal(target=Point(x=0.07)),
             MoveToPoint.Result(reached=Point(x=0.069)), MoveToPoint.Impl.FeedbackMessage()),
            ('stage/rotate', 'RotateStage', RotateStage.Goal(angle=0.5), RotateStage.Result(angle=0.5),
             RotateStage.Impl.FeedbackMessage()),
            ('stage/translate', 'TranslateStage', TranslateStage.Goal(position=0.2),
             TranslateStage.Result(position=0.2), TranslateStage.Impl.FeedbackMessage())):
        out += [(f'/{name}/goal', f'softarm_msgs/action/{action}_Goal', goal),
                (f'/{name}/result', f'softarm_msgs/action/{action}_Result', result),
                (f'/{name}/_action/status', 'action_msgs/msg/GoalStatusArray',
                 GoalStatusArray(status_list=[GoalStatus(status=GoalStatus.STATUS_EXECUTING)])),
                (f'/{name}/_action/feedback', f'softarm_msgs/action/{action}_FeedbackMessage', fb)]
    return out


def test_every_recorded_topic_decodes_with_mcap_rosbags_and_ours(tmp_path: Path):
    """Each topic the recorder records by default decodes with rosbags and with our reader;
    with the stock ``mcap_ros2`` decoder every one but the actions' ``_action/feedback`` (whose
    type name ``X_FeedbackMessage`` that reader rejects: their content is on plain topics too),
    and those with :func:`~softarm_control.bag.decoder_factory`."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from softarm_control.bag import decoder_factory
    from softarm_control.recorder import DEFAULT_TOPICS

    msgs = _one_of_each_recorded_type()
    recorded = {t if t.startswith('/') else '/' + t for t in DEFAULT_TOPICS}
    assert {t for t, _, _ in msgs} == recorded
    bag = tmp_path / 'bag'
    with BagWriter(bag) as w:
        for i, (topic, msgtype, msg) in enumerate(msgs):
            w.add_topic(topic, msgtype)
            w.write_message(topic, 1000 + i, msg)
    internal = {t for t in recorded if t.endswith('/_action/feedback')}
    with open(bag / 'bag.mcap', 'rb') as fh:
        stock = {ch.topic: dec for _, ch, _, dec in
                 make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                     topics=sorted(recorded - internal))}
    assert set(stock) == recorded - internal
    assert stock['/arm/markers'].markers[0].points[-1].z > 0.3
    assert stock['/arm/move_to_point/result'].reached.x == pytest.approx(0.069)
    with open(bag / 'bag.mcap', 'rb') as fh:
        taught = {ch.topic for _, ch, _, _ in
                  make_reader(fh, decoder_factories=[decoder_factory()]).iter_decoded_messages()}
    assert taught == recorded
    assert {m.topic for m in read_messages(bag)} == recorded
    via_rosbags = {m.topic: m.msg for m in read_messages_rosbags(bag)}
    assert set(via_rosbags) == recorded
    assert via_rosbags['/arm/shape/goal'].curvature.tolist() == [1.0] * 4
