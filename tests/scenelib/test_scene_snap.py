"""SceneModel.snap_to_walls: hidden backs that stop short of a wall reach it."""

import numpy as np
import pytest
import trimesh

from scenelib.fitting import pose_to_camera
from scenelib.scene import SceneModel, SceneObject

from ._objects_scene import CAM, _surface, layouts, room_from_camera

FLOOR = -1.3


def _room(objects):
    R = room_from_camera()
    left = _surface(3, R, [1, 0, 0], 2.0, [[-2, FLOOR, 1], [-2, FLOOR, -5], [-2, 2, -5], [-2, 2, 1]], 2)
    return SceneModel(CAM, R, layouts(R, FLOOR, wall_z=-5.0) + [left], objects)


def _box(size, centre_room, id=0):
    b = trimesh.creation.box(size)
    return SceneObject(np.asarray(b.vertices), np.asarray(b.faces),
                       pose_to_camera(room_from_camera(), 1.0, 0.0, centre_room), "cabinet", id=id)


def _room_extent(scene, o):
    T = scene.room_transform()
    V = o.camera_vertices() @ T[:3, :3].T + T[:3, 3]
    return V.min(0), V.max(0)


def test_a_shallow_piece_reaches_the_wall_behind_it():
    # 0.4 m deep, its back 0.15 m in front of the front wall (room z = -5)
    scene = _room([_box([1.0, 0.8, 0.4], [0.3, FLOOR + 0.4, -4.65])])
    before = _room_extent(scene, scene.objects[0])
    notes = scene.snap_to_walls(0.25)
    lo, hi = _room_extent(scene, scene.objects[0])
    assert len(notes) == 1 and "front_wall" in notes[0]
    T = scene.room_transform()
    wall_z = T[2, 3] - 5.0                       # the wall in the (floor-shifted) room frame
    assert lo[2] == pytest.approx(wall_z, abs=1e-6)
    assert hi[2] == pytest.approx(before[1][2], abs=1e-6)   # the side the camera sees stays
    np.testing.assert_allclose(lo[[0, 1]], before[0][[0, 1]], atol=1e-6)
    assert scene.snap_to_walls(0.25) == []       # idempotent: it touches the wall now


def test_side_wall_snap_needs_the_wall_side_hidden():
    near = _box([0.5, 0.8, 0.5], [-1.6, FLOOR + 0.4, -3.0])          # 0.15 m from the left wall (x = -2)
    scene = _room([near])
    assert any("left_wall" in n for n in scene.snap_to_walls(0.25))
    # a piece that reaches past the camera's side of the room: its wall side could be seen
    long = _box([2.4, 0.8, 0.5], [-0.65, FLOOR + 0.4, -3.0])
    scene = _room([long])
    assert not any("left_wall" in n for n in scene.snap_to_walls(0.25))


def test_no_snap_when_far_touching_or_seen_nearer_the_wall():
    far = _room([_box([1.0, 0.8, 0.4], [0.3, FLOOR + 0.4, -4.4])])       # 0.4 m gap
    assert far.snap_to_walls(0.25) == []
    touching = _room([_box([1.0, 0.8, 0.4], [0.3, FLOOR + 0.4, -4.8])])
    assert touching.snap_to_walls(0.25) == []
    scene = _room([_box([1.0, 0.8, 0.4], [0.3, FLOOR + 0.4, -4.65])])
    R = scene.room_from_camera
    seen = (np.array([[0.3, FLOOR + 0.5, -4.9]]) @ R)          # an observed point behind the model, in camera coords
    assert scene.snap_to_walls(0.25, evidence=[seen]) == []
    with pytest.raises(ValueError, match="one entry per object"):
        scene.snap_to_walls(0.25, evidence=[])
