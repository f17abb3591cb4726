"""scene/markers: the scene's objects as markers in arm_base (the ball; a pipe when a scene has one)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from softarm_sim.models.scene import load_scene
from softarm_sim.scene_markers import scene_markers


def test_the_ball_scene_draws_its_ball():
    scene = load_scene('ball')
    arr, skipped = scene_markers(scene.objects)
    assert skipped == [] and len(arr.markers) == 1
    ball = arr.markers[0]
    assert ball.type == ball.SPHERE and ball.header.frame_id == 'arm_base' and ball.ns == 'scene'
    obj = scene.objects[0]
    assert ball.scale.x == ball.scale.y == ball.scale.z == pytest.approx(2 * obj.radius)
    assert [ball.pose.position.x, ball.pose.position.y, ball.pose.position.z] == pytest.approx(list(obj.center))


@dataclass(frozen=True)
class _Pipe:
    type: str
    center: tuple
    radius: float
    axis: tuple
    length: float


@pytest.mark.parametrize('axis', [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, -2.0), (1.0, 1.0, 1.0)])
def test_a_pipe_is_a_cylinder_along_its_axis(axis):
    arr, skipped = scene_markers([_Pipe('pipe', (0.1, 0.0, 0.4), 0.03, axis, 0.2)])
    m = arr.markers[0]
    assert skipped == [] and m.type == m.CYLINDER and m.scale.z == 0.2 and m.scale.x == pytest.approx(0.06)
    q = np.array([m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w])
    assert np.linalg.norm(q) == pytest.approx(1.0)
    x, y, z, w = q
    # the marker's +z turned by its orientation is the pipe's axis
    zt = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    np.testing.assert_allclose(zt, np.asarray(axis) / np.linalg.norm(axis), atol=1e-12)


def test_an_object_it_cannot_draw_is_named():
    @dataclass(frozen=True)
    class Box:
        type: str = 'box'
        center: tuple = (0.0, 0.0, 0.0)
        radius: float = 0.1

    arr, skipped = scene_markers([Box()])
    assert arr.markers == [] and skipped == ['box']
