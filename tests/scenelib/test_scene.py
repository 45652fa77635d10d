"""SceneModel export round-trips and validation."""

import io
import json

import numpy as np
import pytest
import trimesh

from scenelib.camera import NYU_CAMERA, Camera
from scenelib.scene import Frame, LayoutSurface, SceneModel, SceneObject, triangulate_surface

from .test_render import box_room


def _scene():
    s = box_room()
    s.layouts[4].holes = [np.array([[-0.5, -0.5, 4.0], [0.5, -0.5, 4.0], [0.5, 0.5, 4.0], [-0.5, 0.5, 4.0]])]
    box = trimesh.creation.box([0.5, 0.5, 0.5])
    T = np.eye(4)
    T[:3, 3] = [0.2, 0.9, 2.5]
    s.objects.append(SceneObject(box.vertices, box.faces, T, "chair", exemplar="synthrooms/train/0001/3", id=3))
    return s


def test_json_round_trip_equal():
    s = _scene()
    text = s.to_json()
    d = json.loads(text)
    assert d["format"] == "scene3d.scene/1"
    assert d["layouts"][0]["label"] == "floor" and d["objects"][0]["category"] == "chair"
    back = SceneModel.from_json(text)
    assert back.equals(s)
    back.objects[0].object_to_camera[0, 3] += 0.01
    assert not back.equals(s)


def test_glb_has_named_nodes(tmp_path):
    s = _scene()
    path = tmp_path / "scene.glb"
    s.save(str(path))
    loaded = trimesh.load(str(path))
    names = set(loaded.graph.nodes_geometry)
    assert names == {"layout_0_floor", "layout_1_ceiling", "layout_2_left_wall", "layout_3_right_wall",
                     "layout_4_front_wall", "object_3_chair"}
    ply = s.to_ply()
    mesh = trimesh.load(io.BytesIO(ply), file_type="ply")
    assert len(mesh.faces) > 12


def test_json_file_round_trip(tmp_path):
    s = _scene()
    s.save(str(tmp_path / "s.json"))
    assert SceneModel.load(str(tmp_path / "s.json")).equals(s)


def test_triangulated_area_excludes_hole():
    s = _scene()
    v, f = triangulate_surface(s.layouts[4])
    area = trimesh.Trimesh(v, f, process=False).area
    assert area == pytest.approx(4.5 * 2.7 - 1.0, rel=1e-9)


def test_l_shaped_polygon_area():
    poly = np.array([[0, 0, 5], [3, 0, 5], [3, 1, 5], [1, 1, 5], [1, 2, 5], [0, 2, 5]], float)
    v, f = triangulate_surface(LayoutSurface(5, [0, 0, -1, 5], poly))
    assert trimesh.Trimesh(v, f, process=False).area == pytest.approx(4.0)


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ValueError, match="format"):
        SceneModel.from_dict({"format": "other"})
    with pytest.raises(ValueError, match="not valid JSON"):
        SceneModel.from_json("{nope")
    with pytest.raises(ValueError, match="layout label"):
        LayoutSurface(9, [0, 1, 0, 0], np.zeros((4, 3)))
    with pytest.raises(ValueError, match="face indices"):
        SceneObject(np.zeros((3, 3)), [[0, 1, 5]])
    with pytest.raises(ValueError, match=r"\.glb, \.ply or \.json"):
        _scene().save("x.obj")
    cam = Camera(8, 6, 5, 5, 4, 3)
    with pytest.raises(ValueError, match="rgb must be"):
        Frame(np.zeros((6, 8), np.uint8), np.ones((6, 8), np.float32), cam)
    with pytest.raises(ValueError, match="does not match camera"):
        Frame(np.zeros((6, 8, 3), np.uint8), np.ones((6, 8), np.float32), NYU_CAMERA)
    f = Frame(np.zeros((6, 8, 3), np.uint8), np.zeros((6, 8), np.float32), cam, image_id="x1")
    with pytest.raises(ValueError, match="all zero"):
        f.validate_depth()
    with pytest.raises(ValueError, match="intrinsics"):
        Camera.from_dict({"width": 8})
