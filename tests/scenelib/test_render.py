"""Renderer: analytic depth of a box room, consistency of the maps, windows."""

import numpy as np
import pytest
import trimesh

from scenelib.camera import Camera
from scenelib.render import render
from scenelib.scene import LayoutSurface, SceneModel, SceneObject

CAM = Camera(80, 60, 60.0, 60.0, 39.5, 29.5)


def _rect(p0, du, dv):
    p0, du, dv = (np.asarray(a, float) for a in (p0, du, dv))
    return np.array([p0, p0 + du, p0 + du + dv, p0 + dv])


def box_room(floor_y=1.4, ceil_y=-1.3, left_x=-2.0, right_x=2.5, front_z=4.0):
    """A box room around the camera (camera frame: y down). Surfaces extend behind the camera."""
    W, H, back = right_x - left_x, floor_y - ceil_y, -1.0
    L = [
        LayoutSurface(1, [0, -1, 0, floor_y], _rect([left_x, floor_y, back], [W, 0, 0], [0, 0, front_z - back]), id=0),
        LayoutSurface(2, [0, 1, 0, -ceil_y], _rect([left_x, ceil_y, back], [W, 0, 0], [0, 0, front_z - back]), id=1),
        LayoutSurface(3, [1, 0, 0, -left_x], _rect([left_x, ceil_y, back], [0, H, 0], [0, 0, front_z - back]), id=2),
        LayoutSurface(4, [-1, 0, 0, right_x], _rect([right_x, ceil_y, back], [0, H, 0], [0, 0, front_z - back]), id=3),
        LayoutSurface(5, [0, 0, -1, front_z], _rect([left_x, ceil_y, front_z], [W, 0, 0], [0, H, 0]), id=4),
    ]
    return SceneModel(CAM, np.diag([1.0, -1.0, -1.0]), L, [])


def analytic_depth(cam, planes):
    """z-depth of the nearest plane hit along each pixel ray (z = 1 rays)."""
    d = cam.rays()
    best = np.full(cam.shape, np.inf)
    for n, off in planes:
        denom = d @ np.asarray(n, float)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -off / denom
        t[(denom == 0) | (t <= 0)] = np.inf
        best = np.minimum(best, t)
    return best


def test_box_room_depth_matches_analytic():
    scene = box_room()
    planes = [(s.plane[:3], s.plane[3]) for s in scene.layouts]
    r = render(scene)
    np.testing.assert_allclose(r.depth, analytic_depth(CAM, planes), rtol=1e-5, atol=1e-5)
    assert (r.instance == -1).all()
    assert set(np.unique(r.layout)) == {1, 2, 3, 4, 5}
    # the label at each pixel is the plane whose analytic depth is the minimum
    for s in scene.layouts:
        mask = r.layout == s.label
        own = analytic_depth(CAM, [(s.plane[:3], s.plane[3])])
        np.testing.assert_allclose(r.depth[mask], own[mask], rtol=1e-5)


def test_object_occludes_layout_and_maps_agree():
    scene = box_room()
    box = trimesh.creation.box([0.8, 0.8, 0.8])
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 2.0]
    scene.objects.append(SceneObject(box.vertices, box.faces, T, "box", id=5))
    r = render(scene)
    # centre pixel sees the front face of the box at z = 1.6
    assert r.depth[29, 39] == pytest.approx(1.6, abs=1e-5)
    assert r.instance[29, 39] == 5 and r.layout[29, 39] == 0
    obj = r.instance >= 0
    assert ((r.layout == 0) == obj).all()  # closed room: every non-object pixel is layout
    lay = render(scene, what="layout")
    assert (lay.instance == -1).all() and (lay.layout > 0).all()
    assert (r.depth[obj] < lay.depth[obj]).all()  # the object is in front of the layout it hides
    only = render(scene, what="objects")
    assert ((only.depth > 0) == obj).all() and (only.layout == 0).all()


def test_window_equals_crop_of_full_render():
    scene = box_room()
    box = trimesh.creation.box([0.5, 0.3, 0.4])
    T = np.eye(4)
    T[:3, 3] = [-0.4, 0.6, 2.4]
    scene.objects.append(SceneObject(box.vertices, box.faces, T, "box", id=2))
    full = render(scene)
    win = (10, 37, 20, 61)
    part = render(scene, window=win)
    for name in ("depth", "instance", "layout", "surface"):
        np.testing.assert_array_equal(getattr(part, name), getattr(full, name)[10:37, 20:61])


def test_hole_renders_as_opening():
    scene = box_room()
    front = scene.layouts[4]
    front.holes = [_rect([-0.5, -0.5, 4.0], [1.0, 0, 0], [0, 1.0, 0])]
    r = render(scene, what="layout")
    assert r.depth[29, 39] == 0 and r.layout[29, 39] == 0  # looking through the window
    u, v = CAM.project(np.array([[1.5, 0.8, 4.0]]))[0]
    assert r.layout[int(v), int(u)] == 5


def test_bad_window_rejected():
    with pytest.raises(ValueError, match="window"):
        render(box_room(), window=(0, 100, 0, 10))
