"""File readers of scenelib.io (no storage): frame folders, NYU splits, instance ids."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scenelib.camera import backproject
from scenelib.io.frames import find_frame_folders, gravity_from_rtilt, read_camera_json, read_frame_folder
from scenelib.io.nyu import read_splits, unique_instances

from ..shared_data import SHARED


def _shared(*parts):
    p = SHARED.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"shared data {p} is absent (a clone without ../shared)")
    return p


def test_real_splits_are_the_standard_795_654():
    s = read_splits(str(_shared("nyu", "splits.mat")))
    assert len(s["train"]) == 795 and len(s["test"]) == 654
    assert np.array_equal(np.sort(np.concatenate([s["train"], s["test"]])), np.arange(1449))
    assert list(s["test"][:3]) == [0, 1, 8]  # 1-based 1, 2, 9


@pytest.mark.parametrize("folder,floor", [("sunrgbd_kv1_office_0063", -1.11), ("sunrgbd_kv2_office", -1.31)])
def test_gravity_prior_puts_the_floor_at_the_documented_height(folder, floor):
    """Heights along the gravity prior peak at the floor heights the data README states."""
    fr, meta = read_frame_folder(str(_shared("real", folder)))
    assert meta["gravity_rotation_rows"]
    pts = backproject(fr.depth, fr.camera)[fr.depth > 0]
    h = pts @ fr.gravity
    hist, edges = np.histogram(h, bins=np.arange(-2.5, 0.0, 0.01))
    assert abs(edges[hist.argmax()] + 0.005 - floor) < 0.02
    assert fr.gravity[1] < -0.9  # roughly camera -y: the sensor is held upright


def test_gravity_from_rtilt_identity_and_pitch():
    # Rtilt = I: SUN's (x, z, -y) frame is already upright -> up is camera -y
    np.testing.assert_allclose(gravity_from_rtilt(np.eye(3)), [0, -1, 0], atol=1e-12)
    a = np.deg2rad(20)  # 3x4 rows accepted, first 3 columns used
    R = np.array([[1, 0, 0, 5], [0, np.cos(a), -np.sin(a), 5], [0, np.sin(a), np.cos(a), 5]])
    up = gravity_from_rtilt(R)
    # up = A^T (third row of Rtilt) with A^T v = (v0, -v2, v1)
    np.testing.assert_allclose(up, [0, -np.cos(a), np.sin(a)], atol=1e-12)
    with pytest.raises(ValueError, match="3x3 or 3x4"):
        gravity_from_rtilt(np.eye(2))


def test_camera_json_errors(tmp_path):
    p = tmp_path / "camera.json"
    p.write_text(json.dumps({"width": 80, "height": 60, "fx": 70, "fy": 70}))
    with pytest.raises(ValueError, match="lacks intrinsics cx, cy"):
        read_camera_json(str(p))
    p.write_text("{oops")
    with pytest.raises(ValueError, match="not valid JSON"):
        read_camera_json(str(p))
    p.write_text(json.dumps({"width": 80, "height": 60, "fx": -1, "fy": 70, "cx": 1, "cy": 1}))
    with pytest.raises(ValueError, match="focal lengths must be positive"):
        read_camera_json(str(p))
    with pytest.raises(FileNotFoundError):
        read_camera_json(str(tmp_path / "none.json"))
    with pytest.raises(FileNotFoundError, match="holds no frame folder"):
        find_frame_folders(str(tmp_path / "empty") if (tmp_path / "empty").mkdir() is None else "")


def test_unique_instances_pairs_class_and_number():
    labels = np.array([[0, 4, 4, 9], [9, 4, 2, 2]])
    inst = np.array([[1, 1, 2, 1], [1, 1, 0, 3]])
    ids, classes, numbers = unique_instances(labels, inst)
    # pairs sorted: (2,3) -> 1, (4,1) -> 2, (4,2) -> 3, (9,1) -> 4; (0,1) and (2,0) are none
    np.testing.assert_array_equal(ids, [[0, 2, 3, 4], [4, 2, 0, 1]])
    assert classes == {1: 2, 2: 4, 3: 4, 4: 9} and numbers == {1: 3, 2: 1, 3: 2, 4: 1}
    ids0, c0, _ = unique_instances(np.zeros((2, 2)), np.ones((2, 2)))
    assert not ids0.any() and c0 == {}
