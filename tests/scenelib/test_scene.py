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


def _tilted_scene():
    """The box room seen by a camera pitched 20° down and yawed 10°, camera 1.4 m above the floor."""
    from .layout_rooms import box_room, rotation

    R = rotation(10, 20, 0)
    _, gt, _ = box_room(R, floor=-1.4, ceiling=1.3,
                        boxes=[([-0.5, -1.4, -3.0], [0.3, -0.6, -2.4], "cabinet")])
    return gt


def test_glb_is_y_up_room_frame_with_camera_node():
    from scenelib.scene import _glb_split

    s = _tilted_scene()
    data = s.to_glb()
    tree, _ = _glb_split(data)
    loaded = trimesh.load(trimesh.util.wrap_as_stream(data), file_type="glb", force="scene")
    verts = {}
    for node in loaded.graph.nodes_geometry:
        T, g = loaded.graph[node]
        verts[node] = trimesh.transform_points(loaded.geometry[g].vertices, T)
    # floor at y = 0, ceiling at 2.7 m, walls perpendicular to x / z, the box standing on the floor
    assert np.abs(verts["layout_0_floor"][:, 1]).max() < 1e-6
    assert np.allclose(verts["layout_1_ceiling"][:, 1], 2.7, atol=1e-6)
    assert np.ptp(verts["layout_2_left_wall"][:, 0]) < 1e-6 and np.ptp(verts["layout_4_front_wall"][:, 2]) < 1e-6
    assert verts["object_1_cabinet"][:, 1].min() == pytest.approx(0.0, abs=1e-6)
    assert verts["object_1_cabinet"][:, 1].max() == pytest.approx(0.8, abs=1e-6)
    # the camera node: at 1.4 m, looking along its −z pitched 20° down, yawed 10°; intrinsics kept
    assert loaded.has_camera
    C = np.asarray(loaded.camera_transform)
    assert np.allclose(C[:3, 3], [0, 1.4, 0], atol=1e-9)
    look = C[:3, :3] @ [0, 0, -1.0]
    assert np.degrees(np.arcsin(-look[1])) == pytest.approx(20, abs=1e-6)
    assert np.degrees(np.arctan2(-look[0], -look[2])) == pytest.approx(10, abs=1e-6)
    cam_node = next(n for n in tree["nodes"] if n.get("name") == "camera")
    assert cam_node["extras"]["intrinsics"] == s.camera.to_dict()
    persp = tree["cameras"][cam_node["camera"]]["perspective"]
    assert persp["aspectRatio"] == pytest.approx(s.camera.width / s.camera.height)
    assert persp["yfov"] == pytest.approx(2 * np.arctan(s.camera.height / (2 * s.camera.fy)))
    # named nodes with extras, one material per label / category
    obj = next(n for n in tree["nodes"] if n.get("name") == "object_1_cabinet")
    assert obj["extras"]["category"] == "cabinet" and obj["extras"]["kind"] == "object"
    assert {m["name"] for m in tree["materials"]} == {"floor", "ceiling", "left_wall", "right_wall",
                                                      "front_wall", "object:cabinet"}
    assert tree["scenes"][0]["extras"]["format"] == "scene3d.scene/1"
    assert np.allclose(np.asarray(tree["scenes"][0]["extras"]["room_from_camera"]), s.room_transform())


def test_room_transform_without_floor_puts_lowest_point_at_zero():
    s = _tilted_scene()
    s.layouts = [l for l in s.layouts if l.name != "floor"]
    T = s.room_transform()
    low = min((v @ T[:3, :3].T + T[:3, 3])[:, 1].min() for _, v, f in s.layout_meshes() if len(f))
    assert low == pytest.approx(0.0, abs=1e-9)
    # the JSON keeps the camera frame: the round trip is unchanged by the export frame
    assert SceneModel.from_json(s.to_json()).equals(s)


def test_confine_objects_compresses_hidden_parts_through_floor_and_wall():
    s = _tilted_scene()
    R = s.room_from_camera
    box = trimesh.creation.box([0.6, 0.6, 0.6])
    T = np.eye(4)
    T[:3, :3] = R.T
    # room frame: centre 0.2 m above the floor (bottom 0.1 m under it), back 0.15 m through the front wall (z = −4)
    T[:3, 3] = R.T @ np.array([0.0, -1.4 + 0.2, -4.0 + 0.15])
    s.objects.append(SceneObject(box.vertices, box.faces, T, "box", id=7))
    notes = s.confine_objects()
    assert len(notes) == 2 and any("floor" in n for n in notes) and any("front_wall" in n for n in notes)
    V = s.objects[-1].camera_vertices() @ R.T
    assert V[:, 1].min() == pytest.approx(-1.4, abs=1e-9) and V[:, 1].max() == pytest.approx(-0.9, abs=1e-9)
    assert V[:, 2].min() == pytest.approx(-4.0, abs=1e-9) and V[:, 2].max() == pytest.approx(-3.55, abs=1e-9)
    assert np.allclose(s.objects[-1].object_to_camera, T)                  # the pose stays rigid
    # the cabinet standing on the floor is untouched
    assert s.confine_objects() == []


def test_confine_objects_leaves_an_object_a_wall_would_crush():
    """A wall that would keep less than ``wall_min_factor`` of an object's depth is the likelier
    error (a wall placed at the fronts of a furniture run): the object is left, with a note; with
    0 the wall confines as before (the object is moved out)."""
    s = _tilted_scene()
    R = s.room_from_camera
    box = trimesh.creation.box([0.6, 0.6, 0.6])
    T = np.eye(4)
    T[:3, :3] = R.T
    # room frame: on the floor, back 0.27 m through the front wall (z = -4): 55 % of its depth in the room
    T[:3, 3] = R.T @ np.array([0.0, -1.4 + 0.3, -4.0 + 0.33 - 0.3])
    s.objects.append(SceneObject(box.vertices, box.faces, T, "cabinet", id=7))
    V0 = s.objects[-1].camera_vertices().copy()
    notes = s.confine_objects()
    assert len(notes) == 1 and "left" in notes[0] and "front_wall" in notes[0] and "55%" in notes[0]
    assert np.allclose(s.objects[-1].camera_vertices(), V0)
    assert len(s.confine_objects()) == 1 and np.allclose(s.objects[-1].camera_vertices(), V0)  # still left
    notes = s.confine_objects(wall_min_factor=0.0)
    assert len(notes) == 1 and "compressed to 55%" in notes[0]
    z = (s.objects[-1].camera_vertices() @ R.T)[:, 2]
    assert z.min() == pytest.approx(-4.0, abs=1e-9) and z.max() == pytest.approx(-3.67, abs=1e-9)
    with pytest.raises(ValueError, match="wall_min_factor"):
        s.confine_objects(wall_min_factor=1.5)
    # a wall the sensor confirms confines as the floor does, whatever it leaves of the object
    s2 = _tilted_scene()
    s2.objects.append(SceneObject(box.vertices, box.faces, T, "cabinet", id=7))
    notes = s2.confine_objects(placed=[True] * len(s2.layouts))
    assert len(notes) == 1 and "compressed to 55%" in notes[0]
    with pytest.raises(ValueError, match="one flag per layout surface"):
        s2.confine_objects(placed=[True])


def _room_box(s: SceneModel, centre, category: str, size: float = 0.6, id: int = 7) -> SceneObject:
    """A cube of side ``size`` at room-frame ``centre`` in scene ``s``, axis-aligned with the room."""
    R = s.room_from_camera
    box = trimesh.creation.box([size] * 3)
    T = np.eye(4)
    T[:3, :3] = R.T
    T[:3, 3] = R.T @ np.asarray(centre, float)
    return SceneObject(box.vertices, box.faces, T, category, id=id)


def test_confine_objects_leaves_an_object_whose_observed_surface_lies_on_the_wall():
    """A wall on which a large share of an object's observed points lie was placed at the
    object's front (a run of furniture hides the real wall): it does not bound the object's
    hidden back. An object seen in front of the wall is still confined by it."""
    s = _tilted_scene()
    R = s.room_from_camera
    centre = [0.0, -1.4 + 0.3, -4.0 + 0.2]                           # on the floor, back 0.1 m through the wall
    s.objects.append(_room_box(s, centre, "cabinet"))
    V0 = s.objects[-1].camera_vertices().copy()
    rng = np.random.default_rng(0)
    front = np.c_[rng.uniform(-0.3, 0.3, 40), rng.uniform(-1.4, -0.8, 40), rng.normal(-4.0, 0.01, 40)]
    side = np.c_[np.full(20, 0.3), rng.uniform(-1.4, -0.8, 20), rng.uniform(-3.9, -3.6, 20)]
    ev = [None] * (len(s.objects) - 1) + [np.vstack([front, side]) @ R]     # room -> camera
    notes = s.confine_objects(evidence=ev, touch=0.5)
    assert len(notes) == 1 and "through the front_wall: left (67% of its observed points lie on or behind it" in notes[0]
    assert np.allclose(s.objects[-1].camera_vertices(), V0)
    # the same points with the rule off (the default): compressed onto the wall
    notes = s.confine_objects(evidence=ev)
    assert len(notes) == 1 and "compressed" in notes[0]
    z = (s.objects[-1].camera_vertices() @ R.T)[:, 2]
    assert z.min() == pytest.approx(-4.0 - 0.03, abs=0.02)           # cut at the farthest observed point
    # an object seen in front of the wall (a side face reaching it) is confined with the rule on
    s2 = _tilted_scene()
    s2.objects.append(_room_box(s2, centre, "cabinet"))
    seen = np.vstack([front[:5], side, np.c_[rng.uniform(-0.3, 0.3, 40), rng.uniform(-1.4, -0.8, 40),
                                                np.full(40, -3.6)]]) @ R
    notes = s2.confine_objects(evidence=[None] * (len(s2.objects) - 1) + [seen], touch=0.5)
    assert len(notes) == 1 and "compressed" in notes[0]


def test_confine_objects_lifts_an_object_under_the_floor():
    s = _tilted_scene()
    R = s.room_from_camera
    box = trimesh.creation.box([0.4, 0.4, 0.4])
    T = np.eye(4)
    T[:3, :3] = R.T
    T[:3, 3] = R.T @ np.array([1.0, -1.4 - 0.1, -2.0])           # centre 0.1 m under the floor
    s.objects.append(SceneObject(box.vertices, box.faces, T, "books", id=8))
    notes = s.confine_objects()
    assert len(notes) == 1 and "moved 0.30 m" in notes[0]
    V = s.objects[-1].camera_vertices() @ R.T
    assert V[:, 1].min() == pytest.approx(-1.4, abs=1e-9) and np.ptp(V[:, 1]) == pytest.approx(0.4)


def test_confine_objects_under_a_floor_opening_ends_at_what_was_seen():
    """An object whose centre is under an opening of the floor (observed points lay below it there)
    keeps what was observed of it, and its hidden bottom ends at its lowest observed point; seen
    nowhere, it is left alone."""
    s = _tilted_scene()
    R = s.room_from_camera
    floor = next(l for l in s.layouts if l.name == "floor")
    # an opening of the floor at x 0.6-1.4, z -2.4..-1.6 (room frame), as cut_outs makes it
    floor.holes = [np.array([[0.6, -1.4, -2.4], [1.4, -1.4, -2.4], [1.4, -1.4, -1.6], [0.6, -1.4, -1.6]]) @ R]
    box = trimesh.creation.box([0.4, 0.4, 0.4])
    T = np.eye(4)
    T[:3, :3] = R.T
    T[:3, 3] = R.T @ np.array([1.0, -1.4 - 0.1, -2.0])           # 0.3 m under the floor, 0.1 m above it
    s.objects.append(SceneObject(box.vertices, box.faces, T, "books", id=8))
    seen = np.array([[0.9, -1.4 + 0.1, -2.2], [1.1, -1.4 - 0.1, -2.2]]) @ R   # down to 0.1 m under the floor
    notes = s.confine_objects(evidence=[None] * (len(s.objects) - 1) + [seen])
    assert len(notes) == 1 and "compressed" in notes[0]
    V = s.objects[-1].camera_vertices() @ R.T
    assert V[:, 1].min() == pytest.approx(-1.5, abs=1e-9) and V[:, 1].max() == pytest.approx(-1.3, abs=1e-9)
    assert s.confine_objects(evidence=[None] * (len(s.objects) - 1) + [seen]) == []
    # nothing observed of it: left where the fit put it
    s.objects[-1] = SceneObject(box.vertices, box.faces, T, "books", id=8)
    assert s.confine_objects() == []
    assert (s.objects[-1].camera_vertices() @ R.T)[:, 1].min() == pytest.approx(-1.7, abs=1e-9)


def test_confine_objects_evidence_does_not_move_the_floor():
    """Observed points under the floor are sensor noise (the floor is measured from the same
    depth): the object is still cut at the floor."""
    s = _tilted_scene()
    R = s.room_from_camera
    box = trimesh.creation.box([0.6, 0.6, 0.6])
    T = np.eye(4)
    T[:3, :3] = R.T
    T[:3, 3] = R.T @ np.array([0.0, -1.4 + 0.2, -2.0])             # bottom 0.1 m under the floor
    s.objects.append(SceneObject(box.vertices, box.faces, T, "box", id=7))
    seen = np.array([[0.0, -1.45, -1.7], [0.2, -1.2, -1.7]]) @ R    # room -> camera; one 5 cm under the floor
    ev = [None] * (len(s.objects) - 1) + [seen]
    notes = s.confine_objects(evidence=ev)
    assert len(notes) == 1 and "floor" in notes[0]
    V = s.objects[-1].camera_vertices() @ R.T
    assert V[:, 1].min() == pytest.approx(-1.4, abs=1e-9)            # cut at the floor
    assert V[:, 1].max() == pytest.approx(-1.4 + 0.5, abs=1e-9)
    assert s.confine_objects(evidence=ev) == []                      # a second call changes nothing
    with pytest.raises(ValueError, match="one entry per object"):
        s.confine_objects(evidence=[seen])


def test_confine_objects_evidence_behind_a_wall_moves_the_wall_back():
    """Observed points of the object behind a wall: the wall is misplaced there; the object
    is cut at the farthest observed point, not at the wall."""
    s = _tilted_scene()
    R = s.room_from_camera
    s.objects.append(_room_box(s, [0.0, -1.4 + 0.3, -4.0 + 0.15], "box"))   # on the floor, back 0.15 m through the wall
    seen = np.array([[0.0, -1.0, -4.05], [0.1, -0.9, -3.8]]) @ R     # one observed 5 cm behind the wall
    notes = s.confine_objects(evidence=[None] * (len(s.objects) - 1) + [seen])
    assert len(notes) == 1 and "front_wall" in notes[0]
    V = s.objects[-1].camera_vertices() @ R.T
    assert V[:, 2].min() == pytest.approx(-4.05, abs=1e-9)           # cut at the observed point
    assert V[:, 2].max() == pytest.approx(-4.0 + 0.45, abs=1e-9)     # the front (seen) side stays
