"""Tiny synthetic scenes shared by the objects tests (fitting, composition)."""

import numpy as np
import trimesh

from scenelib.camera import Camera
from scenelib.render import render
from scenelib.scene import LayoutSurface, SceneModel, SceneObject
from scenelib.fitting import pose_to_camera, rotation_y

CAM = Camera(160, 120, 130.0, 130.0, 79.5, 59.5)


def room_from_camera(pitch_deg=12.0):
    """Camera pitched down by ``pitch_deg``; room y up, the camera looking along room -z."""
    a = -np.deg2rad(pitch_deg)
    Rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    return np.diag([1.0, -1.0, -1.0]) @ Rx


def _surface(label, R, n_room, d, corners_room, id):
    Rt = R.T
    return LayoutSurface(label, np.r_[Rt @ np.asarray(n_room, float), d],
                         np.asarray(corners_room, float) @ Rt.T, id=id)


def layouts(R, floor_y=-1.3, wall_z=-5.0):
    """Floor at room y = floor_y and a front wall at room z = wall_z (camera at origin)."""
    f = _surface(1, R, [0, 1, 0], -floor_y,
                 [[-4, floor_y, 1], [4, floor_y, 1], [4, floor_y, wall_z], [-4, floor_y, wall_z]], 0)
    w = _surface(5, R, [0, 0, 1], -wall_z,
                 [[-4, floor_y, wall_z], [4, floor_y, wall_z], [4, 2.0, wall_z], [-4, 2.0, wall_z]], 1)
    return [f, w]


def chair_mesh():
    """An L-shaped 'chair' (seat block + backrest at -z), centred on its 3D box."""
    seat = trimesh.creation.box([0.5, 0.45, 0.5])
    seat.apply_translation([0, -0.2, 0])
    back = trimesh.creation.box([0.5, 0.5, 0.1])
    back.apply_translation([0, 0.275, -0.2])
    m = trimesh.util.concatenate([seat, back])
    lo, hi = m.bounds
    m.apply_translation(-(lo + hi) / 2)
    return np.asarray(m.vertices), np.asarray(m.faces), hi - lo


def planted_scene(theta=90.0, centre_xz=(0.2, -2.4), scale=1.0, floor_y=-1.3, obj_id=7):
    R = room_from_camera()
    v, f, ext = chair_mesh()
    centre = np.array([centre_xz[0], floor_y + scale * ext[1] / 2, centre_xz[1]])
    T = pose_to_camera(R, scale, theta, centre)
    obj = SceneObject(v, f, T, "chair", id=obj_id)
    scene = SceneModel(CAM, R, layouts(R, floor_y), [obj])
    r = render(scene)
    return scene, r, (v, f, ext), centre
