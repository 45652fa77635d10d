"""Workspace storage: round-trips, completion markers, concurrency, corruption."""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os

import numpy as np
import pytest

from scenelib.scene import LayoutSurface, SceneModel, SceneObject
from storage import CorruptEntry, DatasetNotFound, EntryNotFound, Workspace

from .conftest import TINY_CAM, tiny_frame


def _frames_equal(a, b) -> None:
    for n in ("rgb", "depth", "depth_raw", "labels", "instances"):
        x, y = getattr(a, n), getattr(b, n)
        assert (x is None) == (y is None), n
        if x is not None:
            assert x.dtype == y.dtype and x.shape == y.shape, n
            np.testing.assert_array_equal(x, y, err_msg=n)
    assert a.camera == b.camera


def _gt_scene() -> SceneModel:
    floor = LayoutSurface(label=1, plane=[0, -1, 0, 1.2],
                          polygon=[[-2, 1.2, 1], [2, 1.2, 1], [2, 1.2, 5], [-2, 1.2, 5]], id=0)
    wall = LayoutSurface(label=5, plane=[0, 0, -1, 5], polygon=[[-2, -1.5, 5], [2, -1.5, 5], [2, 1.2, 5],
                                                                [-2, 1.2, 5]],
                         holes=[[[-0.5, -0.5, 5], [0.5, -0.5, 5], [0.5, 0.5, 5], [-0.5, 0.5, 5]]], id=1)
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) * 0.5
    f = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])
    T = np.eye(4)
    T[:3, 3] = [0.3, 0.7, 3.0]
    objs = [SceneObject(vertices=v, faces=f, object_to_camera=T, category="chair", exemplar="x/1", id=3),
            SceneObject(vertices=v * 2, faces=f[:2], category="table", id=4)]
    R = np.array([[1, 0, 0], [0, -0.98, -0.2], [0, 0.2, -0.98]])
    return SceneModel(camera=TINY_CAM, room_from_camera=R, layouts=[floor, wall], objects=objs)


def test_round_trip_frame_gt_extra_attrs(ws):
    ds = ws.dataset("synth", create=True)
    fr = tiny_frame(1, gravity=[0.0, -1.0, 0.0])
    gt = _gt_scene()
    extra = {"depth_clean": fr.depth * 2, "categories": np.arange(7, dtype=np.int16),
             "names": np.array(["a", "bc"]), "empty": np.empty((0, 3))}
    ds.write_image("0001", fr, split="train", gt=gt, extra=extra, attrs={"scene": "room_1", "k": [1, 2]})
    ds.write_image("0002", tiny_frame(2), split="test")

    assert ws.list_datasets() == ["synth"]
    assert ds.image_ids() == ["0001", "0002"]
    assert ds.image_ids("train") == ["0001"] and ds.image_ids("test") == ["0002"]
    assert ds.splits() == {"test": 1, "train": 1}

    back = ds.read_frame("0001")
    _frames_equal(fr, back)
    np.testing.assert_allclose(back.gravity, [0, -1, 0])
    assert back.image_id == "0001"
    assert ds.read_gt("0002") is None
    g2 = ds.read_gt("0001")
    assert g2.equals(gt)
    assert [len(h) for h in g2.layouts[1].holes] == [4]
    for name, arr in extra.items():
        assert ds.has_array("0001", name)
        got = ds.read_array("0001", name)
        assert got.shape == arr.shape and got.dtype == arr.dtype
        np.testing.assert_array_equal(got, arr)
    assert not ds.has_array("0002", "depth_clean")
    a = ds.image_attrs("0001")
    assert a["split"] == "train" and a["camera"] == TINY_CAM.to_dict()
    assert a["scene"] == "room_1" and a["k"] == [1, 2]
    with pytest.raises(EntryNotFound, match="no array 'nope'"):
        ds.read_array("0001", "nope")

    # A second Workspace object (another process) sees the same data.
    ws2 = Workspace(ws.url)
    _frames_equal(fr, ws2.dataset("synth").read_frame("0001"))


def test_rewrite_replaces_only_that_image(ws):
    ds = ws.dataset("d", create=True)
    ds.write_image("a", tiny_frame(1), split="train", extra={"x": np.ones(3)})
    ds.write_image("b", tiny_frame(2), split="train")
    ds.write_image("a", tiny_frame(3), split="test")
    assert not ds.has_array("a", "x")  # the old extra array is gone
    _frames_equal(ds.read_frame("a"), tiny_frame(3))
    _frames_equal(ds.read_frame("b"), tiny_frame(2))
    assert ds.image_ids("test") == ["a"]


def test_unknown_dataset_and_bad_names(ws):
    ws.dataset("present", create=True)
    with pytest.raises(DatasetNotFound, match="unknown dataset 'nyu'.*present"):
        ws.dataset("nyu")
    assert issubclass(DatasetNotFound, ValueError)
    with pytest.raises(ValueError, match="dataset name"):
        ws.dataset("../evil", create=True)
    ds = ws.dataset("present")
    with pytest.raises(ValueError, match="image id"):
        ds.write_image("a/b", tiny_frame(), split="train")
    with pytest.raises(EntryNotFound, match="image zz does not exist"):
        ds.read_frame("zz")
    with pytest.raises(ValueError, match="reserved"):
        ds.write_image("a", tiny_frame(), split="train", extra={"depth": np.zeros(2)})


def _write_images(url: str, ids: list[str]) -> list[str]:
    from storage import Workspace as W

    ds = W(url).dataset("shared", create=True)
    for iid in ids:
        ds.write_image(iid, tiny_frame(int(iid)), split="train" if int(iid) % 2 else "test",
                       extra={"big": np.full((200, 200), int(iid), np.float32)})
        ws_ = W(url)
        ws_.stage("run1", iid, "pre").write({"v": np.full(5, int(iid))}, {"i": iid}, key=f"k{iid}",
                                            seconds=0.1)
    return ids


def test_concurrent_writers_different_images(ws):
    """Three processes write different images (and stage outputs) of one dataset at once."""
    ids = [f"{i:02d}" for i in range(1, 10)]
    chunks = [ids[0::3], ids[1::3], ids[2::3]]
    with cf.ProcessPoolExecutor(3, mp_context=mp.get_context("spawn")) as ex:
        done = list(ex.map(_write_images, [ws.url] * 3, chunks))
    assert sorted(sum(done, [])) == ids
    ds = ws.dataset("shared")
    assert ds.image_ids() == ids
    assert ds.image_ids("train") == [i for i in ids if int(i) % 2]
    for iid in ids:
        _frames_equal(ds.read_frame(iid), tiny_frame(int(iid)))
        assert float(ds.read_array(iid, "big")[17, 3]) == int(iid)
        st = ws.stage("run1", iid, "pre")
        assert st.is_done(f"k{iid}")
        np.testing.assert_array_equal(st.read()[0]["v"], np.full(5, int(iid)))


def test_half_written_group_is_ignored(ws, monkeypatch):
    import storage.workspace as sw

    ds = ws.dataset("d", create=True)
    ds.write_image("good", tiny_frame(1), split="train")
    ds.write_image("redo", tiny_frame(2), split="train")

    real = sw.write_arrays
    calls = {"n": 0}

    def crash_after_first(group, arrays, *, what):
        calls["n"] += 1
        real(group, dict(list(arrays.items())[:1]), what=what)
        raise KeyboardInterrupt("killed mid-write")

    monkeypatch.setattr(sw, "write_arrays", crash_after_first)
    with pytest.raises(KeyboardInterrupt):
        ds.write_image("new", tiny_frame(3), split="train")
    with pytest.raises(KeyboardInterrupt):
        ds.write_image("redo", tiny_frame(4), split="train")  # a re-write killed half-way
    monkeypatch.setattr(sw, "write_arrays", real)

    assert calls["n"] == 2
    assert os.path.isdir(os.path.join(ws.root, "store.zarr/datasets/d/new/rgb"))  # data is there ...
    assert ds.image_ids() == ["good"]  # ... but neither half-written group counts
    assert "new" not in ds and "redo" not in ds
    with pytest.raises(EntryNotFound, match="incomplete"):
        ds.read_frame("new")
    with pytest.raises(EntryNotFound, match="incomplete"):
        ds.read_frame("redo")  # never a mix of the old and the new version
    ds.write_image("new", tiny_frame(3), split="train")  # a retry completes it
    assert ds.image_ids() == ["good", "new"]


def _chunk_file(ws, dataset, image_id, array):
    d = os.path.join(ws.root, "store.zarr", "datasets", dataset, image_id, array)
    files = [os.path.join(r, f) for r, _, fs in os.walk(d) for f in fs if f != "zarr.json"]
    assert len(files) == 1, files
    return files[0]


@pytest.mark.parametrize("damage", ["garbage", "truncate", "bitflip", "delete"])
def test_corrupt_chunk_names_image_and_array(ws, damage):
    ds = ws.dataset("d", create=True)
    ds.write_image("0007", tiny_frame(7), split="train")
    ds.write_image("0008", tiny_frame(8), split="train")
    path = _chunk_file(ws, "d", "0007", "depth")
    data = open(path, "rb").read()
    if damage == "garbage":
        open(path, "wb").write(b"\x00not zstd at all" * 10)
    elif damage == "truncate":
        open(path, "wb").write(data[: len(data) // 2])
    elif damage == "bitflip":
        b = bytearray(data)
        b[len(b) // 2] ^= 0xFF
        open(path, "wb").write(bytes(b))
    else:
        os.remove(path)
    with pytest.raises(CorruptEntry) as ei:
        ds.read_frame("0007")
    assert ei.value.image_id == "0007" and ei.value.array == "depth"
    assert "image 0007" in str(ei.value) and "'depth'" in str(ei.value)
    with pytest.raises(CorruptEntry):
        ds.read_array("0007", "depth")
    ds.read_array("0007", "rgb")  # the other arrays still read
    _frames_equal(ds.read_frame("0008"), tiny_frame(8))


def test_corrupt_metadata_reported(ws):
    ds = ws.dataset("d", create=True)
    ds.write_image("0001", tiny_frame(1), split="train")
    p = os.path.join(ws.root, "store.zarr/datasets/d/0001/zarr.json")
    open(p, "w").write("{ not json")
    with pytest.raises(CorruptEntry, match="image 0001"):
        ds.read_frame("0001")
    assert ds.image_ids() == []


def test_stage_outputs_markers_and_keys(ws):
    st = ws.stage("r1", "0001", "layout")
    assert st.marker() is None and not st.is_done("k1")
    with pytest.raises(EntryNotFound, match="no completed output"):
        st.read()
    st.write({"planes": np.arange(8.0).reshape(2, 4), "labels": np.array([1, 5])}, {"n": 2},
             key="k1", seconds=0.25)
    m = st.marker()
    assert m["key"] == "k1" and m["status"] == "ok" and m["seconds"] == 0.25 and "written_at" in m
    assert st.is_done("k1") and not st.is_done("k2")
    arrays, attrs = st.read()
    np.testing.assert_array_equal(arrays["planes"], np.arange(8.0).reshape(2, 4))
    assert attrs == {"n": 2} and st.attrs() == {"n": 2}
    np.testing.assert_array_equal(st.read_array("labels"), [1, 5])
    other = ws.stage("r1", "0001", "regions")
    other.write({"x": np.zeros(2)}, {}, key="kr", seconds=0)
    ws.stage("r1", "0002", "layout").write({}, {"empty": True}, key="k9", seconds=0)
    st.write_failure("k2", "no floor found")
    m = st.marker()
    assert m["status"] == "failed" and m["message"] == "no floor found" and m["key"] == "k2"
    assert not st.is_done("k2") and st.attrs() == {}
    with pytest.raises(EntryNotFound, match="no floor found"):
        st.read()
    assert other.is_done("kr")  # siblings untouched
    assert ws.stage("r1", "0002", "layout").read() == ({}, {"empty": True})
    assert ws.list_stage_runs() == ["r1"]


def test_models_round_trip(ws):
    assert ws.list_models() == [] and not ws.has_model("m1", "cca")
    W = np.random.default_rng(0).normal(size=(12, 4))
    ws.save_model("m1", "cca", {"W": W, "mean": W.mean(0)}, {"dims": 4, "features": ["3d", "sift"]})
    ws.save_model("m1", "svm_floor", {"w": np.ones(12)}, {"C": 1.0})
    ws.save_model("m2", "library", {"ids": np.arange(3)}, {})
    assert ws.list_models() == ["m1", "m2"]
    assert ws.model_parts("m1") == ["cca", "svm_floor"]
    arrays, meta = ws.load_model("m1", "cca")
    np.testing.assert_array_equal(arrays["W"], W)
    assert meta == {"dims": 4, "features": ["3d", "sift"]}
    with pytest.raises(EntryNotFound, match="model 'm1' has no complete part 'nope'"):
        ws.load_model("m1", "nope")
    with pytest.raises(ValueError, match="dtype object"):
        ws.save_model("m3", "bad", {"o": np.array([{}, 1], dtype=object)}, {})
    assert not ws.has_model("m3", "bad")


def test_fsspec_memory_workspace():
    """Any fsspec URL works: the in-memory filesystem stands in for s3:// here."""
    ws = Workspace("memory://scene3d-test-ws")
    ds = ws.dataset("m", create=True)
    ds.write_image("0001", tiny_frame(5), split="test", gt=_gt_scene())
    assert ds.image_ids("test") == ["0001"]
    _frames_equal(ds.read_frame("0001"), tiny_frame(5))
    assert ds.read_gt("0001").equals(_gt_scene())
    ws.stage("r", "0001", "s").write({"a": np.ones(2)}, {}, key="k", seconds=0)
    assert ws.stage("r", "0001", "s").is_done("k")
    ws.write_metric_rows([{"image_id": "0001", "method": "m", "family": "f", "metric": "x", "value": 1}],
                         run_id="r")
    assert ws.read_metrics().num_rows == 1
    assert ws.query("select count(*) as n from metrics").column("n").to_pylist() == [1]
    assert ws.reports_dir == "memory://scene3d-test-ws/reports"


def test_stage_output_every_chunk_written_and_rewrite_replaces(ws):
    """All arrays of an output are written in one pass (storage.zarr_io.write_arrays): dtypes and
    values survive, an all-zero array still has its chunk on disk (a missing one is damage), and
    writing the output again leaves none of the old arrays behind."""
    st = ws.stage("r1", "0001", "fitting")
    arrays = {"zeros": np.zeros((4, 3), np.float32), "ids": np.arange(5, dtype=np.int64),
              "mask": np.array([True, False, True]), "names": np.array(["chair", "bed"]),
              "empty": np.zeros((0, 3)), "depth": np.random.default_rng(0).random((48, 64)),
              "scalar": np.array(2.5), "count": np.int32(7)}
    st.write(arrays, {"n": 6}, key="k1", seconds=1.0)
    back, attrs = st.read()
    assert attrs == {"n": 6} and set(back) == set(arrays)
    for name, a in arrays.items():  # 0-d arrays stay 0-d
        assert back[name].dtype == a.dtype and back[name].shape == np.shape(a), name
        np.testing.assert_array_equal(back[name], a)
    zero_dir = os.path.join(ws.root, "store.zarr", "runs", "r1", "0001", "fitting", "zeros")
    chunks = [os.path.join(r, f) for r, _, fs in os.walk(zero_dir) for f in fs if f != "zarr.json"]
    assert len(chunks) == 1, chunks
    os.remove(chunks[0])
    with pytest.raises(CorruptEntry, match="'zeros'"):
        st.read()
    st.write({"ids": np.arange(2)}, {"n": 1}, key="k2", seconds=1.0)
    back, attrs = st.read()
    assert set(back) == {"ids"} and attrs == {"n": 1} and st.is_done("k2")
    assert sorted(os.listdir(os.path.dirname(zero_dir))) == ["ids", "zarr.json"]


def test_arrays_of_one_shape_share_a_metadata_template_and_match_create_array(ws, tmp_path):
    """storage.zarr_io keeps the metadata documents it made by (shape, dtype, chunks): an array
    written from a kept one is described exactly as ``zarr.create_array`` describes it."""
    import json

    import zarr

    from storage import zarr_io

    a = np.random.default_rng(1).random((7, 5)).astype(np.float32)
    ws.stage("r1", "0001", "layout").write({"x": a, "y": a + 1}, {}, key="k", seconds=0.0)
    assert ((7, 5), a.dtype.str, (7, 5)) in zarr_io._TEMPLATES
    st = ws.stage("r1", "0002", "layout")
    st.write({"z": a * 2}, {}, key="k", seconds=0.0)  # from the kept document
    back, _ = st.read()
    np.testing.assert_array_equal(back["z"], a * 2)
    ref = zarr.create_array(zarr.storage.LocalStore(str(tmp_path / "ref.zarr")), name="z", shape=a.shape,
                            dtype=a.dtype, chunks=a.shape, compressors=zarr_io._COMPRESSOR)
    ref[...] = a * 2
    doc = os.path.join(ws.root, "store.zarr", "runs", "r1", "0002", "layout", "z", "zarr.json")
    with open(doc) as f, open(tmp_path / "ref.zarr" / "z" / "zarr.json") as g:
        assert json.load(f) == json.load(g)
