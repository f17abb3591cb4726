"""The client's endplate lookup (:class:`EndpointMap`) on frames as the codec's
:func:`~softarm.protocols.natnet.read_frame` summarises them (no ROS, no sockets)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from softarm.protocols import natnet as nn

from softarm_perception.natnet_client import EndpointMap


@pytest.mark.parametrize('version', nn.SUPPORTED_VERSIONS)
def test_extract_rigid_bodies_markers_occlusion_and_repeated_ids(version):
    frame = nn.FrameOfData(
        3, marker_sets=(nn.MarkerSet('arm', ((1.0, 2.0, 3.0), (0.0, 0.0, 0.0), (math.nan, 0.0, 1.0))),),
        rigid_bodies=(nn.RigidBody(1, (0.1, 0.2, 0.3)), nn.RigidBody(2, (9.0, 9.0, 9.0)),
                      nn.RigidBody(2, (0.4, 0.5, 0.6)), nn.RigidBody(3, (1.0, 1.0, 1.0), params=0),
                      nn.RigidBody(4, (math.inf, 0.0, 0.0))))
    m = EndpointMap(['id:1', 'id:2', 'id:3', 'id:4', 'id:5', 'arm/a', 'arm/b', 'arm/c', 'arm/d'])
    m.resolve(nn.ModelDefinitions((nn.MarkerSetDescription('arm', ('a', 'b', 'c')),)))
    summary = nn.read_frame(nn.encode_frame(frame, version), version, True, m.marker_set_names)
    pts, valid = m.extract(summary)
    assert pts.shape == (9, 3) and valid.dtype == bool
    # the last body of a repeated id, as the codec's id dict had it; untracked, non-finite,
    # absent, Motive's (0, 0, 0) for an occluded marker, NaN and an unknown marker: invalid
    assert valid.tolist() == [True, True, False, False, False, True, False, False, False]
    np.testing.assert_allclose(pts[[0, 1, 5]], [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [1.0, 2.0, 3.0]], rtol=1e-7)
    np.testing.assert_array_equal(pts[[4, 8]], 0.0)
