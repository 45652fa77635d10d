"""Solid voxelisation."""

import numpy as np
import trimesh

from scenelib.voxel import VoxelGrid, voxelize_mesh, voxelize_objects
from scenelib.scene import SceneModel, SceneObject
from scenelib.camera import Camera


def test_unit_cube_count_at_3cm():
    cube = trimesh.creation.box([1.0, 1.0, 1.0])
    grid = VoxelGrid.around(np.array([-0.8, -0.8, -0.8]), np.array([0.8, 0.8, 0.8]), 0.03)
    occ = voxelize_mesh(cube.vertices + 0.0123, cube.faces, grid)
    # 1 m / 0.03 m = 33.3 centres per axis -> 33 or 34 per axis (±1 layer)
    assert 33 ** 3 <= occ.sum() <= 34 ** 3
    assert occ.sum() > 0.9 * (1 / 0.03) ** 3
    # solid, not a shell: the centre voxel is filled
    c = np.floor((np.array([0.0123] * 3) - np.array(grid.origin)) / 0.03).astype(int)
    assert occ[tuple(c)]


def test_overlapping_parts_are_united():
    a = trimesh.creation.box([0.6, 0.3, 0.3])
    b = trimesh.creation.box([0.3, 0.6, 0.3])
    v = np.vstack([a.vertices, b.vertices])
    f = np.vstack([a.faces, b.faces + len(a.vertices)])
    grid = VoxelGrid.around(np.array([-0.5] * 3), np.array([0.5] * 3), 0.03)
    occ = voxelize_mesh(v, f, grid)
    ca = voxelize_mesh(a.vertices, a.faces, grid)
    cb = voxelize_mesh(b.vertices, b.faces, grid)
    assert (occ == (ca | cb)).all() and occ.sum() < ca.sum() + cb.sum()


def test_scene_objects_voxelised_in_room_frame():
    cam = Camera(8, 6, 5, 5, 4, 3)
    R = np.diag([1.0, -1.0, -1.0])  # camera y down -> room y up
    box = trimesh.creation.box([0.3, 0.3, 0.3])
    T = np.eye(4)
    T[:3, 3] = [0.0, 1.0, 2.0]  # 1 m below the camera, 2 m ahead
    scene = SceneModel(cam, R, [], [SceneObject(box.vertices, box.faces, T)])
    grid = VoxelGrid.around(np.array([-0.5, -1.5, -2.5]), np.array([0.5, -0.5, -1.5]), 0.03)
    occ = voxelize_objects(scene, grid)
    centres = grid.centres()[occ]
    np.testing.assert_allclose(centres.mean(0), [0.0, -1.0, -2.0], atol=0.02)
