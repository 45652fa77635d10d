"""Tiny hand-made scenes for the evaluation tests (box rooms + box objects at 80×60)."""

from __future__ import annotations

import numpy as np
import trimesh

from scenelib.camera import Camera
from scenelib.render import render
from scenelib.scene import Frame, LayoutSurface, SceneModel, SceneObject

CAM = Camera(80, 60, 60.0, 60.0, 39.5, 29.5)
#: camera (x right, y down, z forward) -> room (y up): level camera
R_LEVEL = np.diag([1.0, -1.0, -1.0])


def axis_rotation(axis: int, deg: float) -> np.ndarray:
    """(3, 3) rotation by ``deg`` about camera/room axis ``axis`` (0 x, 1 y, 2 z)."""
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    i, j = [k for k in range(3) if k != axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def rect(p0, du, dv):
    p0, du, dv = (np.asarray(a, float) for a in (p0, du, dv))
    return np.array([p0, p0 + du, p0 + du + dv, p0 + dv])


def box_room(floor_y=1.2, ceil_y=-1.2, left_x=-1.5, right_x=1.5, front_z=3.0, back_z=-0.6,
             cam=CAM, holes=None):
    """A closed box room around the camera (camera frame: y down)."""
    W, H, D = right_x - left_x, floor_y - ceil_y, front_z - back_z
    L = [
        LayoutSurface(1, [0, -1, 0, floor_y], rect([left_x, floor_y, back_z], [W, 0, 0], [0, 0, D]), id=0),
        LayoutSurface(2, [0, 1, 0, -ceil_y], rect([left_x, ceil_y, back_z], [W, 0, 0], [0, 0, D]), id=1),
        LayoutSurface(3, [1, 0, 0, -left_x], rect([left_x, ceil_y, back_z], [0, H, 0], [0, 0, D]), id=2),
        LayoutSurface(4, [-1, 0, 0, right_x], rect([right_x, ceil_y, back_z], [0, H, 0], [0, 0, D]), id=3),
        LayoutSurface(5, [0, 0, -1, front_z], rect([left_x, ceil_y, front_z], [W, 0, 0], [0, H, 0]),
                      holes=list(holes or []), id=4),
    ]
    return SceneModel(cam, R_LEVEL, L, [])


def box_object(lo, hi, id=0, category="box"):
    """An axis-aligned box object with corners lo, hi (camera frame), identity pose."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    m = trimesh.creation.box(hi - lo)
    return SceneObject(m.vertices + (lo + hi) / 2, m.faces, np.eye(4), category, id=id)


def frame_of(scene: SceneModel, image_id="img0", depth=None):
    """The frame a perfect sensor sees: depth and instances (k = id + 1) from the render."""
    r = render(scene)
    inst = np.where(r.instance >= 0, r.instance + 1, 0).astype(np.int32)
    rgb = np.zeros(scene.camera.shape + (3,), np.uint8)
    return Frame(rgb, r.depth if depth is None else depth, scene.camera, instances=inst, image_id=image_id)
