"""Fixtures of the storage tests: tiny frames, a tiny NYU labelled-set file, shared data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from scenelib.camera import Camera
from scenelib.scene import Frame

from ..shared_data import SHARED


def shared_path(*parts: str) -> Path:
    """A path under the shared data (``../shared/data`` or ``$SCENE3D_SHARED_DATA``); skips when absent."""
    p = SHARED.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"shared data {p} is absent (a clone without ../shared)")
    return p


TINY_CAM = Camera(width=80, height=60, fx=70.0, fy=70.0, cx=39.5, cy=29.5)


def tiny_frame(seed: int = 0, image_id: str = "", *, gravity=None) -> Frame:
    """An 80×60 frame with random but reproducible content."""
    rng = np.random.default_rng(seed)
    H, W = TINY_CAM.shape
    depth = rng.uniform(0.5, 5.0, (H, W)).astype(np.float32)
    raw = depth.copy()
    raw[rng.random((H, W)) < 0.2] = 0
    return Frame(rgb=rng.integers(0, 256, (H, W, 3), dtype=np.uint8), depth=depth, camera=TINY_CAM,
                 depth_raw=raw, labels=rng.integers(0, 40, (H, W)).astype(np.int32),
                 instances=rng.integers(0, 5, (H, W)).astype(np.int32), image_id=image_id,
                 gravity=gravity)


@pytest.fixture
def ws(tmp_path):
    from storage import Workspace

    return Workspace(str(tmp_path / "ws"))


# -- a tiny nyu_depth_v2_labeled.mat ---------------------------------------------------
NYU_W, NYU_H = 640, 480


def nyu_image_content(i: int) -> dict[str, np.ndarray]:
    """Ground truth of image ``i`` (0-based) in (H, W) layout, as the test file stores it."""
    yy, xx = np.mgrid[0:NYU_H, 0:NYU_W]
    rgb = np.stack([(xx + 7 * i) % 256, (yy + 3 * i) % 256, ((xx // 8 + yy // 8 + i) % 2) * 200],
                   axis=2).astype(np.uint8)
    depth = (1.0 + 0.004 * xx + 0.002 * yy + 0.25 * i).astype(np.float32)
    raw = depth.copy()
    raw[(xx < 16) | (yy % 37 == 0)] = 0.0
    labels = np.zeros((NYU_H, NYU_W), np.uint16)
    labels[yy > 300] = 11            # floor-like region
    labels[(xx > 100) & (xx < 200) & (yy < 250)] = 5
    labels[(xx > 400) & (xx < 500) & (yy < 250)] = 5
    labels[(xx > 250) & (xx < 350) & (yy < 100)] = 3
    inst = np.zeros((NYU_H, NYU_W), np.uint8)
    inst[labels == 11] = 1
    inst[(labels == 5) & (xx < 300)] = 1
    inst[(labels == 5) & (xx >= 300)] = 2
    inst[labels == 3] = 1
    return {"rgb": rgb, "depth": depth, "depth_raw": raw, "labels": labels, "instances": inst}


NYU_NAMES = ["bed", "books", "ceiling", "chair", "table", "window", "bookshelf", "picture",
             "counter", "blinds", "floor"]


def write_nyu_mat(path, n: int, *, fields=None, zero_depth_index: int | None = None,
                  images_shape=None, images_dtype=np.uint8) -> None:
    """Write ``n`` images in exactly the layout h5py sees in ``nyu_depth_v2_labeled.mat``.

    MATLAB v7.3 stores column-major arrays, so an H×W×3×N MATLAB array appears
    to h5py as (N, 3, W, H); cell arrays of strings are (1, C) object
    references into ``#refs#`` pointing to (len, 1) uint16 char arrays.
    """
    import h5py

    fields = set(fields or ("images", "depths", "rawDepths", "labels", "instances", "names",
                            "scenes", "accelData"))
    with h5py.File(path, "w", userblock_size=512) as f:
        refs = f.create_group("#refs#")

        def char_ref(s: str, key: str):
            d = refs.create_dataset(key, data=np.array([ord(c) for c in s], np.uint16).reshape(-1, 1))
            d.attrs["MATLAB_class"] = np.bytes_("char")
            return d.ref

        shape_img = images_shape or (n, 3, NYU_W, NYU_H)
        dsets = {}
        if "images" in fields:
            dsets["images"] = f.create_dataset("images", shape=shape_img, dtype=images_dtype)
        for k, dt in (("depths", np.float32), ("rawDepths", np.float32), ("labels", np.uint16),
                      ("instances", np.uint8)):
            if k in fields:
                dsets[k] = f.create_dataset(k, shape=(n, NYU_W, NYU_H), dtype=dt, chunks=(1, NYU_W, NYU_H))
        for i in range(n):
            c = nyu_image_content(i)
            if zero_depth_index == i:
                c["depth"][:] = 0
            if "images" in dsets and shape_img == (n, 3, NYU_W, NYU_H):
                dsets["images"][i] = c["rgb"].transpose(2, 1, 0)
            for k, src in (("depths", "depth"), ("rawDepths", "depth_raw"), ("labels", "labels"),
                           ("instances", "instances")):
                if k in dsets:
                    dsets[k][i] = c[src].T
        if "names" in fields:
            nm = f.create_dataset("names", shape=(1, len(NYU_NAMES)), dtype=h5py.ref_dtype)
            for j, s in enumerate(NYU_NAMES):
                nm[0, j] = char_ref(s, f"n{j}")
            nm.attrs["MATLAB_class"] = np.bytes_("cell")
        if "scenes" in fields:
            sc = f.create_dataset("scenes", shape=(1, n), dtype=h5py.ref_dtype)
            for i in range(n):
                sc[0, i] = char_ref(f"kitchen_{i:04d}", f"s{i}")
            sc.attrs["MATLAB_class"] = np.bytes_("cell")
        if "accelData" in fields:
            f.create_dataset("accelData", data=np.zeros((4, n), np.float32))
    with open(path, "r+b") as fh:  # MATLAB's text header in the user block
        fh.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5 schema 1.00 .")


@pytest.fixture(scope="session")
def nyu_mat(tmp_path_factory):
    p = tmp_path_factory.mktemp("nyu") / "nyu_depth_v2_labeled.mat"
    write_nyu_mat(p, 6)
    return p
