"""``scene3d parse`` on the real sensor frames of ``../shared/data/real`` (Kinect v1 / v2, TUM, NYU).

No ground truth: these check robustness and plausibility. Each frame is parsed
(models trained on SynthRooms only), written as ``.glb`` and loaded back with
trimesh: y up with the floor at y = 0 (± 2 cm) where a floor is visible, at most
one floor and one ceiling, objects resting on or above the floor and not through
a wall. The SUN RGB-D frames carry the dataset's gravity rotation: the floor's
height and normal must agree with the floor it implies (5 cm, 2°).

Proposal settings are reduced (fewer regions, poses and ICP steps) to keep the
four frames within about a minute on two cores; layout and pre-processing run
at their defaults.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from service.frames import load_frame_folder, parse_frame

from ..shared_data import SHARED

REAL = SHARED / "real"
pytestmark = pytest.mark.skipif(not REAL.is_dir(), reason=f"real frames not found at {REAL} "
                                                          f"(a clone without ../shared/data)")

#: Frames whose floor is visible (carpet / floor at the bottom of the image).
FLOOR_VISIBLE = {"sunrgbd_kv1_office_0063", "sunrgbd_kv2_office", "tum_desk"}
FRAMES = ["nyu_bookstore_small", "sunrgbd_kv1_office_0063", "sunrgbd_kv2_office", "tum_desk"]
FAST = {"regions": {"num_proposals": 8},
        "fitting": {"keep": 1, "scales": (1.0,), "rotations_deg": (0.0, 90.0), "icp_iterations": 2}}
#: Tolerances: an object may sink this far into the floor or a wall (fitted meshes are approximate).
SINK_TOL = 0.05
WALL_TOL = 0.10


def _sunrgbd_floor(folder: Path) -> tuple[float, np.ndarray]:
    """The floor SUN RGB-D's gravity rotation implies: (height below the camera, camera-frame up).

    Points (OpenCV camera axes) are re-ordered to (x, z, −y) and rotated by ``Rtilt``
    (gravity-aligned, z up); the floor is the lowest strong peak of their heights.
    """
    from scenelib.io.frames import gravity_from_rtilt

    meta = json.loads((folder / "camera.json").read_text())
    R = np.asarray(meta["gravity_rotation_rows"], float)[:, :3]
    from PIL import Image

    d = np.asarray(Image.open(folder / "depth.png")).astype(float) / 1000.0
    v, u = np.nonzero(d > 0)
    z = d[v, u]
    p = np.stack([(u - meta["cx"]) / meta["fx"] * z, (v - meta["cy"]) / meta["fy"] * z, z], 1)
    A = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    h = (p @ (R @ A).T)[:, 2]
    hist, edges = np.histogram(h, bins=np.arange(h.min(), 0.0, 0.01))
    k = int(np.flatnonzero(hist >= 0.3 * hist.max())[0])
    while k + 1 < len(hist) and hist[k + 1] > hist[k]:
        k += 1
    return float(-(edges[k] + 0.005)), gravity_from_rtilt(R)


def _nodes(scene: trimesh.Scene) -> dict[str, np.ndarray]:
    out = {}
    for node in scene.graph.nodes_geometry:
        T, g = scene.graph[node]
        out[node] = trimesh.transform_points(scene.geometry[g].vertices, T)
    return out


@pytest.fixture(scope="module")
def trained_640(tmp_path_factory):
    """Models trained on 5 SynthRooms scenes at 640×480 (working width 160, as ``scene3d train``;
    no sensor-augmented copies, for time)."""
    from scenelib.synth import SynthConfig, generate_scene, image_id_of
    from scenelib.training import TrainConfig, train_models
    from scenelib.training_objects import ObjectTrainConfig, train_object_models
    from storage import Workspace

    ws = Workspace(str(tmp_path_factory.mktemp("synth640") / "ws"))
    ds = ws.dataset("synthrooms", create=True)
    cfg = SynthConfig(width=640, height=480)
    for i in range(5):
        sc = generate_scene(0, i, cfg)
        ds.write_image(image_id_of(i), sc.frame, split=sc.split, gt=sc.gt, extra=sc.extra(), attrs=sc.attrs)
    train = [(ds.read_frame(i), ds.read_gt(i)) for i in ds.image_ids()]
    tm = train_models(train, cfg=TrainConfig(n_trees=20, augment=0))
    for name, (arrays, meta) in tm.to_parts().items():
        ws.save_model("default", name, arrays, meta)
    objects = train_object_models(train, ObjectTrainConfig(codebook_k=16), preprocess_models=tm.preprocess_models,
                                  preprocess_cfg=tm.preprocess_cfg)
    for name, (arrays, meta) in objects.to_parts().items():
        ws.save_model("default", name, arrays, meta)
    return ws


@pytest.fixture(scope="module")
def parsed(trained_640, tmp_path_factory):
    """Every real frame parsed once: name -> (frame, scene, seconds, glb path)."""
    out = {}
    tmp = tmp_path_factory.mktemp("real")
    import time

    for name in FRAMES:
        frame = load_frame_folder(str(REAL / name))
        t = time.perf_counter()
        run = parse_frame(frame, trained_640.url, overrides=FAST)
        scene, secs = run.scene, run.seconds
        print(f"{name}: parsed in {time.perf_counter() - t:.1f} s ({len(scene.layouts)} surfaces, "
              f"{len(scene.objects)} objects)")
        path = tmp / f"{name}.glb"
        scene.save(str(path))
        out[name] = (frame, scene, secs, path)
    return out


@pytest.mark.parametrize("name", FRAMES)
def test_real_frame_glb(parsed, name):
    frame, scene, secs, path = parsed[name]
    loaded = trimesh.load(str(path), force="scene")
    nodes = _nodes(loaded)
    floors = [n for n in nodes if n.startswith("layout_") and n.endswith("_floor")]
    ceilings = [n for n in nodes if n.startswith("layout_") and n.endswith("_ceiling")]
    objects = [n for n in nodes if n.startswith("object_")]
    assert len(floors) <= 1 and len(ceilings) <= 1, sorted(nodes)
    # the camera node: glTF camera at the input camera's pose, above the floor
    assert loaded.has_camera
    cam = np.asarray(loaded.camera_transform)
    assert np.allclose(cam[:3, :3] @ cam[:3, :3].T, np.eye(3), atol=1e-6)
    if name in FLOOR_VISIBLE:
        assert floors, f"{name}: no floor although the floor is visible ({sorted(nodes)})"
    from scenelib.camera import backproject

    T = scene.room_transform()
    depth = np.nan_to_num(np.asarray(frame.depth, float), nan=0.0)
    seen = backproject(depth, frame.camera)[depth > 0] @ T[:3, :3].T + T[:3, 3]
    if floors:
        fy = nodes[floors[0]][:, 1]
        assert np.abs(fy).max() <= 0.02, f"{name}: floor y in [{fy.min():.3f}, {fy.max():.3f}]"
        assert 0.3 < cam[1, 3] < 3.0, f"{name}: camera {cam[1, 3]:.2f} m above the floor"
        # y up: the camera looks roughly horizontally or down, never with the room upside down
        assert (cam[:3, :3] @ [0, 1.0, 0])[1] > 0.3
        # no object sinks into the floor, unless the sensor saw points below the floor under it (the
        # floor lies above what was observed there and is cut open): then no deeper than those points
        # (SceneModel.confine_objects)
        for o in objects:
            P = nodes[o]
            at = np.all((seen[:, [0, 2]] >= P[:, [0, 2]].min(0)) & (seen[:, [0, 2]] <= P[:, [0, 2]].max(0)), axis=1)
            below = seen[at, 1][seen[at, 1] < -SINK_TOL / 2]
            floor_there = float(below.min()) if len(below) >= 20 else 0.0
            assert P[:, 1].min() >= floor_there - SINK_TOL, \
                f"{name}: {o} sinks {-P[:, 1].min():.2f} m into the floor ({len(below)} points seen below it)"
    # no object through a wall: an object on the room side reaches no farther than WALL_TOL beyond its plane,
    # unless the sensor saw points behind that wall there (the wall is misplaced in front of what was
    # observed; confinement keeps what was observed of an object, SceneModel.confine_objects)
    for w in (n for n in nodes if n.startswith("layout_") and n.endswith("_wall")):
        V = nodes[w]
        axis = int(np.argmin(np.ptp(V, axis=0)))
        c = float(V[:, axis].mean())
        others = [a for a in range(3) if a != axis]
        lo, hi = V[:, others].min(0), V[:, others].max(0)
        inward = 1.0 if (w.endswith("left_wall") or w.endswith("front_wall")) else -1.0
        for o in objects:
            P = nodes[o]
            inside = np.all((P[:, others] >= lo) & (P[:, others] <= hi), axis=1)
            # an object wholly behind a wall is seen through an opening of it, not through it
            if inside.any() and inward * (P[:, axis].mean() - c) > 0:
                through = float(np.max(inward * (c - P[inside, axis])))
                at = np.all((seen[:, others] >= P[:, others].min(0)) & (seen[:, others] <= P[:, others].max(0)), axis=1)
                seen_behind = int(np.sum(inward * (c - seen[at, axis]) > WALL_TOL / 2))
                assert through <= WALL_TOL or seen_behind >= 20, f"{name}: {o} is {through:.2f} m through {w}"


@pytest.mark.parametrize("name", ["sunrgbd_kv1_office_0063", "sunrgbd_kv2_office"])
def test_sunrgbd_floor_matches_gravity_rotation(parsed, name):
    frame, scene, secs, path = parsed[name]
    height, up = _sunrgbd_floor(REAL / name)
    assert 0.8 < height < 2.0                               # the reference itself is a floor
    floor = scene.floor_surface()
    assert floor is not None
    n = floor.plane[:3] / np.linalg.norm(floor.plane[:3])
    angle = np.degrees(np.arccos(np.clip(n @ up, -1, 1)))
    model_height = floor.plane[3] / np.linalg.norm(floor.plane[:3])
    assert abs(model_height - height) <= 0.05, (model_height, height)
    assert angle <= 2.0, angle

