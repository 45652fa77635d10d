"""Importers: NYU labelled set (tiny file in the real layout) + real splits.mat,
3D annotations, real frame folders, and every bad-input case through the CLI."""

from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pytest
import scipy.io

from flows.cli import main
from scenelib.camera import NYU_CAMERA
from scenelib.scene import LAYOUT_LABELS
from storage import Workspace
from storage.importers import import_frames, import_nyu

from .conftest import NYU_NAMES, nyu_image_content, shared_path, write_nyu_mat
from .nyu3d_files import F, known_scene, rot_x, write_annotation


# -- NYU ---------------------------------------------------------------------------------
def test_import_nyu_tiny_file_with_real_splits(tmp_path, nyu_mat):
    splits = shared_path("nyu", "splits.mat")
    ws = Workspace(str(tmp_path / "ws"))
    rc = main(["import-nyu", "--mat", str(nyu_mat), "--splits", str(splits), "--workspace", ws.url])
    assert rc == 0
    ds = ws.dataset("nyu")
    # Expected membership straight from the real file: 1-based indices <= 6.
    m = scipy.io.loadmat(str(splits))
    train = sorted(f"{int(i):04d}" for i in m["trainNdxs"].ravel() if i <= 6)
    test = sorted(f"{int(i):04d}" for i in m["testNdxs"].ravel() if i <= 6)
    assert test == ["0001", "0002"] and train == ["0003", "0004", "0005", "0006"]  # NYU's first six
    assert ds.image_ids("train") == train and ds.image_ids("test") == test
    assert ds.image_ids() == [f"{i:04d}" for i in range(1, 7)]
    assert ds.attrs["label_names"] == NYU_NAMES
    for i in (0, 4):
        c = nyu_image_content(i)
        fr = ds.read_frame(f"{i + 1:04d}")
        assert fr.rgb.shape == (480, 640, 3) and fr.camera == NYU_CAMERA
        np.testing.assert_array_equal(fr.rgb, c["rgb"])
        np.testing.assert_array_equal(fr.depth, c["depth"])
        np.testing.assert_array_equal(fr.depth_raw, c["depth_raw"])
        np.testing.assert_array_equal(fr.labels, c["labels"].astype(np.int32))
        # NYU's per-class instance numbers become one id per (class, instance):
        # class 3 inst 1 -> 1, class 5 inst 1 -> 2, class 5 inst 2 -> 3, class 11 inst 1 -> 4
        exp = np.zeros_like(fr.instances)
        for cls, num, iid in ((3, 1, 1), (5, 1, 2), (5, 2, 3), (11, 1, 4)):
            exp[(c["labels"] == cls) & (c["instances"] == num)] = iid
        np.testing.assert_array_equal(fr.instances, exp)
        a = ds.image_attrs(f"{i + 1:04d}")
        assert a["scene"] == f"kitchen_{i:04d}" and a["nyu_index"] == i + 1
        assert a["instance_classes"] == {"1": 3, "2": 5, "3": 5, "4": 11}
    # Re-import is idempotent (same ids, replaced in place).
    assert main(["import-nyu", "--mat", str(nyu_mat), "--workspace", ws.url, "--dataset", "nyu2", "--limit", "2"]) == 0
    assert ws.dataset("nyu2").image_ids("all") == ["0001", "0002"]


def test_import_nyu_streams_one_image_at_a_time(tmp_path, nyu_mat, monkeypatch):
    """h5py is asked for one image per read, never the whole dataset."""
    import h5py

    seen = []
    real = h5py.Dataset.__getitem__

    def spy(self, key):
        if self.ndim >= 3:
            seen.append(key)
        return real(self, key)

    monkeypatch.setattr(h5py.Dataset, "__getitem__", spy)
    import_nyu(Workspace(str(tmp_path / "ws")), str(nyu_mat), limit=3)
    assert seen and all(isinstance(k, (int, np.integer)) for k in seen), seen[:5]


def test_import_nyu_with_annotations(tmp_path, nyu_mat):
    ann = tmp_path / "NYUCAD_3D" / "mat"
    ann.mkdir(parents=True)
    R = rot_x(12.0)
    write_annotation(ann / "2_kitchen_0002_0001_1.mat", R)
    ws = Workspace(str(tmp_path / "ws"))
    s = import_nyu(ws, str(nyu_mat), annotations=str(ann), limit=3)
    assert s.n_gt == 1
    ds = ws.dataset("nyu")
    assert ds.read_gt("0001") is None and ds.read_gt("0003") is None
    gt = ds.read_gt("0002")
    polys, cube, hull = known_scene()
    labels = sorted(l.label for l in gt.layouts)
    assert labels == sorted(LAYOUT_LABELS[k] for k in ("floor", "ceiling", "left_wall", "right_wall", "front_wall"))
    by = {l.label: l for l in gt.layouts}
    np.testing.assert_allclose(by[1].polygon, polys["floor"], atol=1e-9)
    np.testing.assert_allclose(by[1].plane, [0, -1, 0, 1.3], atol=1e-9)  # floor y=1.3, normal up (-y)
    np.testing.assert_allclose(by[2].plane, [0, 1, 0, 1.4], atol=1e-9)   # ceiling y=-1.4, normal down
    np.testing.assert_allclose(by[3].plane, [1, 0, 0, 2.0], atol=1e-9)   # left wall x=-2, normal +x
    np.testing.assert_allclose(by[4].plane, [-1, 0, 0, 2.5], atol=1e-9)  # right wall x=2.5
    np.testing.assert_allclose(by[5].plane, [0, 0, -1, 4.0], atol=1e-9)  # front wall z=4
    assert len(gt.objects) == 1
    o = gt.objects[0]
    assert o.category == "chair" and o.exemplar == "nyu/0002/5"
    np.testing.assert_allclose(o.camera_vertices(), np.vstack([cube, cube]), atol=1e-9)
    np.testing.assert_array_equal(o.faces, np.vstack([hull[:6], hull[6:] + 8]))
    # the room frame is the annotation's, y up: R_room @ (camera up = -y) is +y
    np.testing.assert_allclose(gt.room_from_camera, (F @ R).T, atol=1e-12)
    assert (gt.room_from_camera @ np.array([0, -1.0, 0]))[1] > 0.95
    a = ds.image_attrs("0002")
    assert a["annotation_convention"] == "F@R" and any("picture" in x for x in a["annotation_skipped"])


# -- frames ------------------------------------------------------------------------------
def test_import_frames_real(tmp_path):
    real = shared_path("real")
    ws = Workspace(str(tmp_path / "ws"))
    assert main(["import-frames", str(real), "--workspace", ws.url]) == 0
    ds = ws.dataset("frames")
    names = sorted(d for d in os.listdir(real) if os.path.isdir(real / d))
    assert ds.image_ids() == names and ds.image_ids("all") == names
    from PIL import Image

    for n in names:
        fr = ds.read_frame(n)
        cam = json.loads((real / n / "camera.json").read_text())
        assert fr.camera.shape == (cam["height"], cam["width"]) and fr.camera.fx == cam["fx"]
        mm = np.asarray(Image.open(real / n / "depth.png"))
        np.testing.assert_allclose(fr.depth, mm / 1000.0, rtol=1e-6)
        assert (fr.depth > 0).mean() > 0.3
        attrs = ds.image_attrs(n)
        assert attrs["camera_json"]["fx"] == cam["fx"]
        if "gravity_rotation_rows" in cam:
            assert attrs["camera_json"]["gravity_rotation_rows"] == cam["gravity_rotation_rows"]
            assert fr.gravity is not None and abs(np.linalg.norm(fr.gravity) - 1) < 1e-9
        else:
            assert fr.gravity is None
    assert ds.read_frame("nyu_bookstore_small").rgb.shape == (120, 160, 3)
    # DIR may be one frame folder
    assert main(["import-frames", str(real / "tum_desk"), "--dataset", "one", "--workspace", ws.url]) == 0
    assert ws.dataset("one").image_ids() == ["tum_desk"]


# -- bad input through the CLI ------------------------------------------------------------
def _snapshot(root: str) -> dict:
    out = {}
    for r, _, fs in os.walk(root):
        for f in fs:
            p = os.path.join(r, f)
            out[p] = (os.path.getsize(p), os.path.getmtime(p))
    return out


@pytest.fixture
def populated(tmp_path, nyu_mat):
    """A workspace holding a 2-image NYU dataset, and a snapshot of its files."""
    ws = Workspace(str(tmp_path / "ws"))
    import_nyu(ws, str(nyu_mat), limit=2)
    return ws


def _frame_dir(tmp_path, name="f1", *, camera=None, depth=None, rgb_size=(80, 60)):
    from PIL import Image

    d = tmp_path / "frames" / name
    d.mkdir(parents=True)
    W, H = rgb_size
    Image.fromarray(np.full((H, W, 3), 90, np.uint8)).save(d / "rgb.png")
    dep = np.full((60, 80), 1500, np.uint16) if depth is None else depth
    Image.fromarray(dep).save(d / "depth.png")
    cam = {"width": 80, "height": 60, "fx": 70, "fy": 70, "cx": 40, "cy": 30} if camera is None else camera
    (d / "camera.json").write_text(json.dumps(cam))
    return d.parent


def _bad_cases(tmp_path, nyu_mat):
    """(name, argv, expected substring of the error line)."""
    t = tmp_path
    garbage = t / "garbage.mat"
    garbage.write_bytes(b"\x89HDF not really" * 20)
    wrong_shape = t / "wrong_shape.mat"
    write_nyu_mat(wrong_shape, 2, images_shape=(2, 3, 320, 240))
    wrong_dtype = t / "wrong_dtype.mat"
    write_nyu_mat(wrong_dtype, 2, images_dtype=np.float32)
    zero = t / "zero_depth.mat"
    write_nyu_mat(zero, 2, zero_depth_index=0)
    nodepth = t / "no_depths.mat"
    write_nyu_mat(nodepth, 2, fields=("images", "labels", "instances", "names"))
    splits_v5 = shared_path("nyu", "splits.mat")
    ann_bad = t / "ann"
    ann_bad.mkdir()
    write_annotation(ann_bad / "1_x_0001_1.mat", rot_x(5), drop="camera")
    nocam = _frame_dir(t / "a", camera={"width": 80, "height": 60, "note": "no intrinsics"})
    zero_frames = _frame_dir(t / "b", depth=np.zeros((60, 80), np.uint16))
    size_mismatch = _frame_dir(t / "c", rgb_size=(40, 30))
    rgb_depth = _frame_dir(t / "d", depth=np.zeros((60, 80, 3), np.uint8))
    missing_file = _frame_dir(t / "e")
    os.remove(missing_file / "f1" / "depth.png")
    return [
        ("missing mat", ["import-nyu", "--mat", str(t / "nope.mat")], "nope.mat does not exist"),
        ("unreadable mat", ["import-nyu", "--mat", str(garbage)], "is not a MATLAB v7.3 (HDF5) file"),
        ("v5 mat as labelled set", ["import-nyu", "--mat", str(splits_v5)], "is not a MATLAB v7.3 (HDF5)"),
        ("wrong image shape", ["import-nyu", "--mat", str(wrong_shape)], "images must be (N, 3, 640, 480)"),
        ("wrong image dtype", ["import-nyu", "--mat", str(wrong_dtype)], "images must be uint8"),
        ("all-zero depth", ["import-nyu", "--mat", str(zero), "--dataset", "z"], "image 0001: depths is all zero"),
        ("missing fields", ["import-nyu", "--mat", str(nodepth)], "lacks field(s) depths"),
        ("splits missing", ["import-nyu", "--mat", str(nyu_mat), "--splits", str(t / "s.mat")], "s.mat does not exist"),
        ("splits not splits", ["import-nyu", "--mat", str(nyu_mat), "--splits", str(garbage)], "is not a readable MATLAB file"),
        ("annotations missing", ["import-nyu", "--mat", str(nyu_mat), "--annotations", str(t / "nodir")], "does not exist"),
        ("annotation without camera", ["import-nyu", "--mat", str(nyu_mat), "--annotations", str(ann_bad), "--dataset", "a"],
         "lacks field 'camera'"),
        ("bad dataset name", ["import-nyu", "--mat", str(nyu_mat), "--dataset", "../x"], "dataset name"),
        ("unknown dataset", ["datasets", "--dataset", "nyu_v3"], "unknown dataset 'nyu_v3'"),
        ("frames dir missing", ["import-frames", str(t / "nodir")], "does not exist"),
        ("camera.json without intrinsics", ["import-frames", str(nocam)], "lacks intrinsics fx, fy, cx, cy"),
        ("frames all-zero depth", ["import-frames", str(zero_frames)], "is all zero"),
        ("frames rgb/depth size", ["import-frames", str(size_mismatch)], "they must match"),
        ("frames depth not 16-bit", ["import-frames", str(rgb_depth)], "must be a 16-bit single-channel PNG"),
        ("frames missing depth.png", ["import-frames", str(missing_file)], "lacks depth.png"),
    ]


def test_bad_inputs_one_error_line_nothing_damaged(tmp_path, nyu_mat, populated, capsys):
    ws = populated
    before = _snapshot(ws.root)
    cases = _bad_cases(tmp_path, nyu_mat)
    capsys.readouterr()
    for name, argv, expect in cases:
        rc = main(argv + ["--workspace", ws.url])
        err = capsys.readouterr().err
        lines = [l for l in err.splitlines() if l.strip()]
        assert rc != 0, name
        assert len(lines) == 1 and lines[0].startswith("error: "), (name, err)
        assert expect in lines[0], (name, lines[0])
    # the 'all-zero depth' case failed on its first image: nothing was committed
    ds = ws.dataset("nyu")
    assert ds.image_ids() == ["0001", "0002"]
    np.testing.assert_array_equal(ds.read_frame("0002").depth, nyu_image_content(1)["depth"])
    after = _snapshot(ws.root)
    changed = [p for p in before if after.get(p) != before[p]]
    assert changed == [], changed
    assert ws.list_datasets() == ["nyu"]  # failed imports created no dataset
