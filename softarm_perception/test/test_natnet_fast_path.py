"""The client's fast frame path (:func:`read_frame`) against the codec (no ROS, no sockets).

``read_frame`` walks a ``NAT_FRAMEOFDATA`` datagram without the codec's dataclasses; it must accept
exactly what :func:`softarm.protocols.natnet.decode` accepts and agree with it field by field
(the codec is the reference: its golden tests pin the SDK's byte layouts, src/softarm/test/
test_natnet.py). Frames it refuses go to the codec, which says why; so the node's counts of
malformed / truncated / oversized datagrams stay the codec's.
"""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from softarm.protocols import natnet as nn

from softarm_perception.natnet_client import EndpointMap, FrameSummary, read_frame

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


def _codec(datagram: bytes, version, strict: bool = True, sets=frozenset()) -> FrameSummary | None:
    try:
        msg = nn.decode(datagram, version, strict)
    except nn.NatNetError:
        return None
    assert msg.message_id == nn.NAT_FRAMEOFDATA
    return FrameSummary.from_frame(msg.value, sets)


def _same(a: FrameSummary | None, b: FrameSummary | None) -> None:
    assert (a is None) == (b is None)
    if a is None:
        return
    assert (a.frame_number, a.params) == (b.frame_number, b.params)
    assert (a.stamp_camera_mid_exposure, a.stamp_data_received, a.stamp_transmit) == \
           (b.stamp_camera_mid_exposure, b.stamp_data_received, b.stamp_transmit)
    assert a.rb_ids.tolist() == b.rb_ids.tolist() and a.rb_params.tolist() == b.rb_params.tolist()
    np.testing.assert_array_equal(a.rb_positions, b.rb_positions)     # exactly: both are the float32 values
    assert a.marker_sets.keys() == b.marker_sets.keys()
    for k in a.marker_sets:
        np.testing.assert_array_equal(a.marker_sets[k], b.marker_sets[k])


@settings(max_examples=150)
@given(frames, versions, st.data())
def test_every_frame_reads_as_the_codec_decodes_it(frame, version, data):
    datagram = nn.encode_frame(frame, version)
    wanted = frozenset(data.draw(st.lists(st.sampled_from([m.name for m in frame.marker_sets] + ['absent']),
                                          max_size=3)))
    got = read_frame(datagram, version, True, wanted)
    assert got is not None
    _same(got, _codec(datagram, version, True, wanted))
    assert got.frame_number == frame.frame_number and got.stamp_transmit == frame.stamp_transmit
    assert got.rb_positions.shape == (len(frame.rigid_bodies), 3)


@settings(max_examples=100)
@given(frames, versions, st.data())
def test_truncated_and_padded_datagrams_as_the_codec(frame, version, data):
    datagram = nn.encode_frame(frame, version)
    cut = data.draw(st.integers(0, len(datagram) - 1))
    assert read_frame(datagram[:cut], version) is None
    # a header that agrees with the shortened payload: refused where the codec refuses it
    short = struct.pack('<HH', nn.NAT_FRAMEOFDATA, max(cut - 4, 0)) + datagram[4:cut]
    _same(read_frame(short, version), _codec(short, version))
    # bytes after the declared payload: refused strictly, read past otherwise (never as payload)
    padded = datagram + bytes(data.draw(st.binary(min_size=1, max_size=40)))
    assert read_frame(padded, version, True) is None
    _same(read_frame(padded, version, False), _codec(padded, version, False))


@settings(max_examples=300)
@given(frames, versions, st.data())
def test_mutated_frames_are_accepted_exactly_when_the_codec_accepts_them(frame, version, data):
    datagram = bytearray(nn.encode_frame(frame, version))
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(4, len(datagram) - 1))
        datagram[i] = data.draw(st.integers(0, 255))
    strict = data.draw(st.booleans())
    sets = frozenset(m.name for m in frame.marker_sets)
    _same(read_frame(bytes(datagram), version, strict, sets), _codec(bytes(datagram), version, strict, sets))


@given(st.binary(max_size=400), versions)
def test_random_bytes_behind_a_frame_header(body, version):
    datagram = struct.pack('<HH', nn.NAT_FRAMEOFDATA, len(body)) + body
    _same(read_frame(datagram, version), _codec(datagram, version))


def test_other_messages_and_versions_are_left_to_the_codec():
    info = nn.encode_server_info(nn.ServerInfo())
    assert read_frame(info, (4, 1)) is None
    frame = nn.encode_frame(nn.FrameOfData(7), (4, 1))
    assert read_frame(frame, (2, 9)) is None
    assert read_frame(frame, (4, 1)).frame_number == 7


def test_extract_rigid_bodies_markers_occlusion_and_repeated_ids():
    frame = nn.FrameOfData(
        3, marker_sets=(nn.MarkerSet('arm', ((1.0, 2.0, 3.0), (0.0, 0.0, 0.0), (math.nan, 0.0, 1.0))),),
        rigid_bodies=(nn.RigidBody(1, (0.1, 0.2, 0.3)), nn.RigidBody(2, (9.0, 9.0, 9.0)),
                      nn.RigidBody(2, (0.4, 0.5, 0.6)), nn.RigidBody(3, (1.0, 1.0, 1.0), params=0),
                      nn.RigidBody(4, (math.inf, 0.0, 0.0))))
    m = EndpointMap(['id:1', 'id:2', 'id:3', 'id:4', 'id:5', 'arm/a', 'arm/b', 'arm/c', 'arm/d'])
    m.resolve(nn.ModelDefinitions((nn.MarkerSetDescription('arm', ('a', 'b', 'c')),)))
    datagram = nn.encode_frame(frame, (4, 1))
    for summary in (read_frame(datagram, (4, 1), True, m.marker_set_names),
                    FrameSummary.from_frame(nn.decode(datagram, (4, 1)).value)):
        pts, valid = m.extract(summary)
        assert pts.shape == (9, 3) and valid.dtype == bool
        # the last body of a repeated id, as the codec's id dict had it; untracked, non-finite,
        # absent, Motive's (0, 0, 0) for an occluded marker, NaN and an unknown marker: invalid
        assert valid.tolist() == [True, True, False, False, False, True, False, False, False]
        np.testing.assert_allclose(pts[[0, 1, 5]], [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [1.0, 2.0, 3.0]], rtol=1e-7)
        np.testing.assert_array_equal(pts[[4, 8]], 0.0)


@pytest.mark.parametrize('version', nn.SUPPORTED_VERSIONS)
def test_empty_frame(version):
    got = read_frame(nn.encode_frame(nn.FrameOfData(0), version), version)
    assert got.rb_ids.size == 0 and got.rb_positions.shape == (0, 3) and got.marker_sets == {}
