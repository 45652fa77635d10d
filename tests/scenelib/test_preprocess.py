"""Pre-processing: Manhattan frame, floor height, superpixels, classifiers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scenelib.camera import NYU_CAMERA, Camera, estimate_normals
from scenelib.preprocess import (PreprocessConfig, Preprocessed, adjacency, floor_height, manhattan_frame,
                                 preprocess, preprocess_features, reduce_depth, work_camera)
from scenelib.scene import Frame
from scenelib.training import TreeEnsemble

from .layout_rooms import box_room, rotation, trained  # noqa: F401 (fixture)

CAM = NYU_CAMERA.scaled(0.25)          # 160×120
CFG = PreprocessConfig(work_scale=2)   # 80×60 working resolution
from ..shared_data import SHARED

REAL = SHARED / "real"


def rot_angle(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(A @ B.T) - 1) / 2, -1, 1))))


@pytest.mark.parametrize("yaw,pitch,roll", [(0, 10, 0), (17, 22, -4), (-25, 5, 6), (33, 30, 2)])
def test_rotated_box_room_recovers_its_rotation(yaw, pitch, roll):
    R = rotation(yaw, pitch, roll)
    frame, gt, _ = box_room(R, camera=CAM, noise=0.003, boxes=[([-0.5, -1.3, -3.0], [0.4, -0.5, -2.3])])
    pre = preprocess_features(frame, CFG)
    assert pre.frame.found, pre.frame.message
    # yaw < 45° and the naming rule (x nearest the camera's right, y up) give R itself
    assert rot_angle(pre.R_room, R) < 1.0
    assert np.isclose(np.linalg.det(pre.R_room), 1.0)
    assert abs(pre.floor_y - (-1.3)) < 0.03


def test_gravity_prior_picks_up_even_when_camera_is_upside_down():
    R = rotation(10, 15, 178)              # rolled over: camera −y points down
    frame, _, _ = box_room(R, camera=CAM)
    up_cam = R.T @ np.array([0.0, 1.0, 0.0])
    frame.gravity = up_cam
    pre = preprocess_features(frame, CFG)
    assert pre.frame.found
    assert np.degrees(np.arccos(pre.R_room[1] @ up_cam)) < 1.0
    # without the prior the camera's −y is taken as up: the frame is upside down
    frame.gravity = None
    pre2 = preprocess_features(frame, CFG)
    assert pre2.R_room[1] @ up_cam < 0


def test_no_planes_gives_typed_not_found_result():
    rng = np.random.default_rng(3)
    # a bumpy blob: normals spread over the sphere, no dominant direction
    v, u = np.mgrid[0:60, 0:80]
    depth = (2.0 + 0.15 * np.sin(u / 2.3) * np.cos(v / 1.7) + rng.normal(0, 0.02, u.shape)).astype(np.float32)
    cam = work_camera(CAM, 2)
    mf = manhattan_frame(estimate_normals(depth, cam, radius=1), rng=0)
    assert not mf.found
    assert mf.message.startswith("no Manhattan frame found")
    assert np.allclose(mf.R_room @ mf.R_room.T, np.eye(3))
    # the whole stage does not crash either
    frame = Frame(np.zeros((120, 160, 3), np.uint8), np.kron(depth, np.ones((2, 2))).astype(np.float32), CAM)
    pre = preprocess_features(frame, CFG)
    assert not pre.frame.found and pre.n_superpixels > 0


@pytest.mark.parametrize("yaw,pitch", [(20, 0), (-35, 6)])
def test_one_wall_filling_the_view_fixes_the_yaw(yaw, pitch):
    # a storage front or a wall covers the whole view: one dominant direction, horizontal;
    # the frame takes its yaw from that normal and up from the camera (no frame was found before)
    from scenelib.evaluation.frame import frame_error_deg

    R = rotation(yaw, pitch, 0)
    rng = np.random.default_rng(1)
    wall = R.T @ np.array([0.0, 0.0, 1.0])              # room +z (towards the camera), camera frame
    n = wall + rng.normal(0, 0.03, (4000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    mf = manhattan_frame(n, rng=0)
    assert mf.found and mf.message.startswith("ok: one wall direction"), mf.message
    # yaw exact, up only as good as the camera's −y (off by the pitch)
    assert frame_error_deg(mf.R_room, R, symmetries="vertical") < pitch + 1.0
    assert np.degrees(np.arccos(abs(mf.R_room[2] @ wall))) < 1.0


def test_manhattan_frame_rejects_bad_gravity():
    with pytest.raises(ValueError, match="gravity"):
        manhattan_frame(np.zeros((10, 3)), gravity=np.zeros(3))


def test_reduce_depth_is_block_median_of_valid_pixels():
    d = np.zeros((4, 8), np.float32)
    d[:2, :2] = [[1.0, 2.0], [3.0, 0.0]]        # valid 1,2,3 -> median 2
    d[:2, 2:4] = [[5.0, 0.0], [0.0, 0.0]]       # one valid -> missing (min_valid 2)
    d[2:, 4:6] = [[4.0, 4.0], [6.0, 8.0]]       # 4,4,6,8 -> lower median 4
    r = reduce_depth(d, 2, min_valid=2)
    assert r.shape == (2, 4)
    assert r[0, 0] == 2.0 and r[0, 1] == 0.0 and r[1, 2] == 4.0 and r[0, 3] == 0.0


def test_floor_height_of_planted_noisy_plane():
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(-2, 2, 4000), rng.normal(-1.42, 0.01, 4000), rng.uniform(-4, -1, 4000)])
    N = np.tile([0.0, 1.0, 0.0], (4000, 1))
    # a table top above it with more points must not win
    T = np.column_stack([rng.uniform(-1, 1, 6000), rng.normal(-0.65, 0.01, 6000), rng.uniform(-3, -2, 6000)])
    fy = floor_height(np.vstack([P, T]), np.vstack([N, np.tile([0.0, 1.0, 0.0], (6000, 1))]))
    assert abs(fy - (-1.42)) < 0.01
    assert np.isnan(floor_height(T[:10], N[:10]))


def test_adjacency_of_hand_made_labels():
    lab = np.array([[0, 0, 1, 1],
                    [0, 0, 1, 1],
                    [2, 2, 3, 3]])
    pairs = adjacency(lab)
    assert pairs.tolist() == [[0, 1], [0, 2], [1, 3], [2, 3]]


def test_superpixels_follow_depth_edges():
    R = rotation(0, 12, 0)
    frame, _, _ = box_room(R, camera=CAM, boxes=[([-0.6, -1.3, -2.6], [0.3, -0.3, -2.0])])
    pre = preprocess_features(frame, CFG)
    sp = pre.superpixels
    assert sp.shape == (60, 80) and sp.min() == 0 and len(np.unique(sp)) == sp.max() + 1
    # most superpixels are pure: ≥ 90 % of their pixels on one side of the box silhouette
    from scenelib.render import render
    from scenelib.scene import SceneModel

    _, gt, _ = box_room(R, camera=pre.work_camera, boxes=[([-0.6, -1.3, -2.6], [0.3, -0.3, -2.0])])
    inst = render(gt).instance
    purity = []
    for k in range(sp.max() + 1):
        m = sp == k
        purity.append(max((inst[m] >= 0).mean(), (inst[m] < 0).mean()))
    assert np.mean(np.array(purity) >= 0.9) > 0.9


def test_invalid_inputs():
    frame = Frame(np.zeros((20, 20, 3), np.uint8), np.ones((20, 20), np.float32), Camera(20, 20, 20, 20, 10, 10))
    with pytest.raises(ValueError, match="work_scale"):
        preprocess_features(frame, PreprocessConfig(work_scale=4))
    with pytest.raises(ValueError, match="trained models"):
        preprocess(frame, None, PreprocessConfig(work_scale=1))
    with pytest.raises(ValueError, match="Frame"):
        preprocess_features("frame.png", CFG)


def test_tree_ensemble_matches_sklearn_and_round_trips():
    from sklearn.ensemble import RandomForestClassifier

    rng = np.random.default_rng(0)
    X = rng.normal(size=(400, 5))
    y = (X[:, 0] + X[:, 1] ** 2 > 1).astype(int) + (X[:, 2] > 1)
    rf = RandomForestClassifier(n_estimators=7, max_depth=6, random_state=0).fit(X, y)
    te = TreeEnsemble.from_sklearn(rf)
    Xt = rng.normal(size=(100, 5))
    assert np.allclose(te.predict_proba(Xt), rf.predict_proba(Xt))
    arrays, attrs = te.to_store()
    json.dumps(attrs)
    te2 = TreeEnsemble.from_store(arrays, attrs)
    assert np.allclose(te2.predict_proba(Xt), rf.predict_proba(Xt))


def test_preprocessed_round_trip(trained):
    frame, _, _ = box_room(rotation(5, 15, 0), camera=CAM)
    pre = preprocess(frame, trained.preprocess_models, trained.preprocess_cfg)
    arrays, attrs = pre.to_store()
    json.dumps(attrs)
    assert all(isinstance(a, np.ndarray) for a in arrays.values())
    back = Preprocessed.from_store(arrays, attrs)
    assert np.allclose(back.R_room, pre.R_room) and np.array_equal(back.superpixels, pre.superpixels)
    assert np.allclose(back.sp_probs, pre.sp_probs) and back.frame.found == pre.frame.found
    assert back.class_probs(full=True).shape == (120, 160, 4)
    assert np.allclose(pre.class_probs().sum(-1), 1, atol=1e-5)
    assert np.all((pre.boundary >= 0) & (pre.boundary <= 1))


def test_structure_classes_on_a_new_room(trained):
    frame, gt, _ = box_room(rotation(-8, 18, 2), camera=CAM, x=(-1.8, 2.0), floor=-1.35, front=-3.6,
                            boxes=[([-0.4, -1.35, -2.6], [0.5, -0.6, -2.0])])
    pre = preprocess(frame, trained.preprocess_models, trained.preprocess_cfg)
    from scenelib.render import render

    rend = render(gt, pre.work_camera)
    cls = np.where(rend.instance >= 0, 3, np.array([-1, 0, 2, 1, 1, 1])[rend.layout])
    pred = np.argmax(pre.class_probs(), -1)
    ok = cls >= 0
    assert (pred[ok] == cls[ok]).mean() > 0.85


@pytest.mark.skipif(not REAL.exists(), reason=f"real frames not found at {REAL}")
@pytest.mark.parametrize("name,floor", [("sunrgbd_kv1_office_0063", -1.11), ("sunrgbd_kv2_office", -1.31)])
def test_real_sunrgbd_gravity_and_floor(name, floor):
    from PIL import Image

    d = REAL / name
    cj = json.loads((d / "camera.json").read_text())
    cam = Camera.from_dict(cj)
    rgb = np.array(Image.open(d / "rgb.png").convert("RGB"))
    depth = np.array(Image.open(d / "depth.png")).astype(np.float32) / 1000.0
    pre = preprocess_features(Frame(rgb, depth, cam, image_id=name), PreprocessConfig())
    assert pre.frame.found
    Rt = np.array(cj["gravity_rotation_rows"])[:, :3]
    upp = Rt.T @ np.array([0.0, 0.0, 1.0])          # up in SUN's (x, z, -y) axes
    up_cam = np.array([upp[0], -upp[2], upp[1]])
    assert np.degrees(np.arccos(np.clip(pre.R_room[1] @ up_cam, -1, 1))) < 3.0
    assert abs(pre.floor_y - floor) < 0.05
