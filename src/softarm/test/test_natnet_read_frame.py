"""The codec's hot path for frames, :func:`read_frame`, against its full decoder (no ROS, no sockets).

``read_frame`` walks a ``NAT_FRAMEOFDATA`` datagram as :func:`softarm.protocols.natnet.decode` does
but builds only a :class:`FrameSummary`; it must accept exactly what ``decode`` accepts, refuse the
rest with the same exception (the receiver's count of malformed / truncated / oversized /
unsupported datagrams is filed by it) and agree with the decoded frame field by field (``decode``
is pinned to the SDK's byte layouts by the golden tests of test_natnet.py).
"""
from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from softarm.protocols import natnet as nn
from softarm.protocols.natnet import FrameSummary, read_frame

finite = st.floats(-10.0, 10.0, allow_nan=False, width=32)
vec3 = st.tuples(finite, finite, finite)
names = st.text(st.characters(min_codepoint=33, max_codepoint=126), min_size=1, max_size=12)
rbs = st.builds(nn.RigidBody, st.integers(0, 20), vec3, st.tuples(finite, finite, finite, finite), finite,
                st.integers(0, 3))
markers = st.builds(nn.LabeledMarker, st.integers(0, 2**31 - 1), vec3, finite, st.integers(0, 7), finite)
analog = st.lists(st.builds(nn.AnalogDevice, st.integers(0, 9),
                            st.lists(st.lists(finite, max_size=3).map(tuple), max_size=2).map(tuple)),
                  max_size=2).map(tuple)
frames = st.builds(
    nn.FrameOfData, st.integers(-2**31, 2**31 - 1),
    marker_sets=st.lists(st.builds(nn.MarkerSet, names, st.lists(vec3, max_size=4).map(tuple)), max_size=3).map(tuple),
    unlabeled_markers=st.lists(vec3, max_size=3).map(tuple),
    rigid_bodies=st.lists(rbs, max_size=6).map(tuple),
    skeletons=st.lists(st.builds(nn.Skeleton, st.integers(0, 100), st.lists(rbs, max_size=2).map(tuple)),
                       max_size=2).map(tuple),
    assets=st.lists(st.builds(nn.Asset, st.integers(0, 100), st.lists(rbs, max_size=2).map(tuple),
                              st.lists(st.builds(nn.AssetMarker, st.integers(0, 99), vec3, finite, st.integers(0, 7),
                                                 finite), max_size=2).map(tuple)), max_size=2).map(tuple),
    labeled_markers=st.lists(markers, max_size=3).map(tuple),
    force_plates=analog, devices=analog,
    stamp_camera_mid_exposure=st.integers(0, 2**64 - 1), stamp_data_received=st.integers(0, 2**64 - 1),
    stamp_transmit=st.integers(0, 2**64 - 1), timestamp=st.floats(0, 1e6), params=st.integers(-2**15, 2**15 - 1))
versions = st.sampled_from(nn.SUPPORTED_VERSIONS)


def _outcome(call, *args):
    """What ``call(*args)`` returns, or the class of the NatNetError it raises."""
    try:
        return call(*args)
    except nn.NatNetError as exc:
        return type(exc)


def _decoded(datagram: bytes, version, strict: bool = True):
    msg = _outcome(nn.decode, datagram, version, strict)
    if isinstance(msg, nn.Message):
        assert msg.message_id == nn.NAT_FRAMEOFDATA
        return msg.value
    return msg


def _same(got: FrameSummary | type, frame: nn.FrameOfData | type, sets: frozenset = frozenset()) -> None:
    """``got`` (read_frame's outcome) is ``frame`` (decode's) summarised, or the same refusal."""
    if isinstance(frame, type):
        assert got is frame
        return
    assert isinstance(got, FrameSummary)
    assert (got.frame_number, got.params) == (frame.frame_number, frame.params)
    assert (got.stamp_camera_mid_exposure, got.stamp_data_received, got.stamp_transmit) == \
           (frame.stamp_camera_mid_exposure, frame.stamp_data_received, frame.stamp_transmit)
    bodies = got.rigid_bodies
    assert bodies['id'].tolist() == [rb.id for rb in frame.rigid_bodies]
    assert bodies['params'].tolist() == [rb.params for rb in frame.rigid_bodies]
    # exactly: both are the float32 values on the wire
    np.testing.assert_array_equal(bodies['position'], np.array([rb.position for rb in frame.rigid_bodies],
                                                               dtype=float).reshape(-1, 3))
    np.testing.assert_array_equal(bodies['orientation'], np.array([rb.orientation for rb in frame.rigid_bodies],
                                                                  dtype=float).reshape(-1, 4))
    np.testing.assert_array_equal(bodies['mean_error'], [rb.mean_error for rb in frame.rigid_bodies])
    wanted = {m.name: np.array(m.markers, dtype=float).reshape(-1, 3) for m in frame.marker_sets if m.name in sets}
    assert got.marker_sets.keys() == wanted.keys()
    for k in wanted:
        np.testing.assert_array_equal(got.marker_sets[k], wanted[k])


@settings(max_examples=150)
@given(frames, versions, st.data())
def test_every_frame_reads_as_the_codec_decodes_it(frame, version, data):
    datagram = nn.encode_frame(frame, version)
    wanted = frozenset(data.draw(st.lists(st.sampled_from([m.name for m in frame.marker_sets] + ['absent']),
                                          max_size=3)))
    got = read_frame(datagram, version, True, wanted)
    assert got is not None
    _same(got, _decoded(datagram, version), wanted)
    assert got.frame_number == frame.frame_number and got.stamp_transmit == frame.stamp_transmit
    assert got.rigid_bodies['position'].shape == (len(frame.rigid_bodies), 3)


@settings(max_examples=100)
@given(frames, versions, st.data())
def test_truncated_and_padded_datagrams_as_the_codec(frame, version, data):
    datagram = nn.encode_frame(frame, version)
    cut = data.draw(st.integers(0, len(datagram) - 1))
    with pytest.raises(nn.TruncatedPacket):
        read_frame(datagram[:cut], version)
    # a header that agrees with the shortened payload: refused where the codec refuses it
    short = struct.pack('<HH', nn.NAT_FRAMEOFDATA, max(cut - 4, 0)) + datagram[4:cut]
    _same(_outcome(read_frame, short, version), _decoded(short, version))
    # bytes after the declared payload: refused strictly, read past otherwise (never as payload)
    padded = datagram + bytes(data.draw(st.binary(min_size=1, max_size=40)))
    with pytest.raises(nn.OversizedPacket):
        read_frame(padded, version, True)
    _same(_outcome(read_frame, padded, version, False), _decoded(padded, version, False))


@settings(max_examples=300)
@given(frames, versions, st.data())
def test_mutated_frames_are_accepted_exactly_when_the_codec_accepts_them(frame, version, data):
    datagram = bytearray(nn.encode_frame(frame, version))
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(4, len(datagram) - 1))
        datagram[i] = data.draw(st.integers(0, 255))
    strict = data.draw(st.booleans())
    sets = frozenset(m.name for m in frame.marker_sets)
    _same(_outcome(read_frame, bytes(datagram), version, strict, sets), _decoded(bytes(datagram), version, strict),
          sets)


@given(st.binary(max_size=400), versions)
def test_random_bytes_behind_a_frame_header(body, version):
    datagram = struct.pack('<HH', nn.NAT_FRAMEOFDATA, len(body)) + body
    _same(_outcome(read_frame, datagram, version), _decoded(datagram, version))


def test_other_messages_are_left_to_decode_and_unknown_versions_refused():
    info = nn.encode_server_info(nn.ServerInfo())
    assert read_frame(info, (4, 1)) is None
    frame = nn.encode_frame(nn.FrameOfData(7), (4, 1))
    with pytest.raises(nn.UnsupportedVersion):
        read_frame(frame, (2, 9))
    with pytest.raises(nn.UnsupportedVersion):      # the server has not said its version yet
        read_frame(frame, None)
    assert read_frame(frame, (4, 1)).frame_number == 7


@pytest.mark.parametrize('version', nn.SUPPORTED_VERSIONS)
def test_empty_frame(version):
    got = read_frame(nn.encode_frame(nn.FrameOfData(0), version), version)
    assert got.rigid_bodies.size == 0 and got.rigid_bodies['position'].shape == (0, 3) and got.marker_sets == {}


def test_a_memoryview_reads_as_its_bytes():
    datagram = nn.encode_frame(nn.FrameOfData(9, rigid_bodies=(nn.RigidBody(3, (0.5, 0.25, 0.125)),)), (4, 1))
    got = read_frame(memoryview(datagram), (4, 1))
    assert got.frame_number == 9 and got.rigid_bodies['position'].tolist() == [[0.5, 0.25, 0.125]]
    with pytest.raises(nn.TruncatedPacket):
        read_frame(memoryview(datagram)[:-30], (4, 1))
