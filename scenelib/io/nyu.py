"""Reader of NYU Depth v2's labelled set and its standard split.

``nyu_depth_v2_labeled.mat`` is MATLAB v7.3, i.e. HDF5. MATLAB stores arrays
column-major, so h5py sees every array with its axes reversed:

============  ==========================  ============================
field          h5py shape (N images)        per image after transpose
============  ==========================  ============================
images         (N, 3, W, H) uint8           (H, W, 3) RGB
depths         (N, W, H) float32, metres    (H, W) filled depth
rawDepths      (N, W, H) float32, metres    (H, W) sensor depth, 0 = missing
labels         (N, W, H) uint16             (H, W) class id into ``names`` (1-based, 0 = none)
instances      (N, W, H) uint8              (H, W) instance number *within* its class
names          (1, C) object references     C class names (MATLAB char = uint16 codes)
scenes         (1, N) object references     scene name of each image (e.g. ``kitchen_0028b``)
============  ==========================  ============================

``splits.mat`` (MATLAB v5) holds ``trainNdxs`` (795×1) and ``testNdxs`` (654×1),
1-based indices into the 1449 images.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..camera import NYU_CAMERA, Camera
from ..scene import Frame

__all__ = ["NYU_REQUIRED", "NYULabeled", "NYUImage", "read_splits", "unique_instances"]

#: Fields the importer needs; ``rawDepths`` and ``scenes`` are used when present.
NYU_REQUIRED = ("images", "depths", "labels", "instances", "names")
_OPTIONAL = ("rawDepths", "scenes")


@dataclass
class NYUImage:
    """One image of the labelled set.

    Attributes
    ----------
    index : int
        0-based position in the file; the NYU image number is ``index + 1``.
    frame : Frame
        ``labels`` (H, W) int32 NYU class ids; ``instances`` (H, W) int32 ids
        unique in the image (1..K, 0 = none), one per (class, NYU instance) pair.
    scene : str
    instance_classes : dict[int, int]
        Instance id -> NYU class id.
    instance_numbers : dict[int, int]
        Instance id -> NYU's per-class instance number.
    """

    index: int
    frame: Frame
    scene: str
    instance_classes: dict[int, int]
    instance_numbers: dict[int, int]


def image_id_of(index: int) -> str:
    """Image id of the 0-based ``index``: NYU's 1-based number, 4 digits (``"0001"``)."""
    return f"{index + 1:04d}"


def unique_instances(labels: np.ndarray, instances: np.ndarray) -> tuple[np.ndarray, dict, dict]:
    """Per-image unique instance ids from NYU's (class, per-class instance) pairs.

    Parameters
    ----------
    labels : (H, W) int, class id (0 = unlabelled)
    instances : (H, W) int, instance number within the class (0 = none)

    Returns
    -------
    ids : (H, W) int32, 1..K in order of (class, instance number); 0 where
        either the class or the instance number is 0.
    classes, numbers : dict[int, int]
        For each id its NYU class and its NYU instance number.
    """
    labels = np.asarray(labels, dtype=np.int64)
    instances = np.asarray(instances, dtype=np.int64)
    valid = (labels > 0) & (instances > 0)
    code = labels * 65536 + instances
    ids = np.zeros(labels.shape, np.int32)
    if not valid.any():
        return ids, {}, {}
    uniq, inv = np.unique(code[valid], return_inverse=True)
    ids[valid] = (inv + 1).astype(np.int32)
    classes = {i + 1: int(c // 65536) for i, c in enumerate(uniq)}
    numbers = {i + 1: int(c % 65536) for i, c in enumerate(uniq)}
    return ids, classes, numbers


def _decode_string(f, ref, what: str) -> str:
    try:
        codes = np.asarray(f[ref][()]).ravel()
    except Exception as e:
        raise ValueError(f"{what}: cannot follow a cell reference ({e})") from None
    if codes.dtype.kind not in "ui":
        if codes.dtype.kind == "S":
            return b"".join(codes.tolist()).decode("utf-8", "replace")
        raise ValueError(f"{what}: expected MATLAB char data (uint16), got {codes.dtype}")
    if codes.size == 2 and codes.dtype == np.uint64:  # MATLAB empty char stores its dims
        return ""
    return "".join(map(chr, codes.tolist()))


class NYULabeled:
    """Streaming reader of ``nyu_depth_v2_labeled.mat`` (one image in memory at a time).

    Parameters
    ----------
    path : str
        The ``.mat`` file (MATLAB v7.3 / HDF5).
    camera : Camera
        Intrinsics of the images (default NYU's colour camera).

    Raises
    ------
    FileNotFoundError
        The file does not exist.
    ValueError
        Not HDF5 (e.g. a MATLAB v5 file), a required field missing, or fields
        with the wrong shapes or dtypes.

    Examples
    --------
    >>> with NYULabeled("nyu_depth_v2_labeled.mat") as nyu:   # doctest: +SKIP
    ...     img = nyu.read(0)
    """

    def __init__(self, path: str, *, camera: Camera = NYU_CAMERA) -> None:
        import h5py

        self.path = str(path)
        if not os.path.isfile(self.path):
            raise FileNotFoundError(f"NYU file {self.path} does not exist")
        try:
            self._f = h5py.File(self.path, "r")
        except OSError as e:
            raise ValueError(f"NYU file {self.path} is not a MATLAB v7.3 (HDF5) file as "
                             f"nyu_depth_v2_labeled.mat is ({e})") from None
        try:
            self._check(camera)
        except Exception:
            self._f.close()
            raise
        self.camera = camera

    # -- validation -----------------------------------------------------------------
    def _check(self, camera: Camera) -> None:
        import h5py

        f, p = self._f, self.path
        missing = [k for k in NYU_REQUIRED if k not in f or not isinstance(f[k], h5py.Dataset)]
        if missing:
            raise ValueError(f"NYU file {p} lacks field(s) {', '.join(missing)} "
                             f"(expected {', '.join(NYU_REQUIRED + _OPTIONAL)})")
        W, H = camera.width, camera.height
        im = f["images"]
        if im.ndim != 4 or im.shape[1] != 3 or im.shape[2:] != (W, H):
            raise ValueError(f"NYU file {p}: images must be (N, 3, {W}, {H}) as h5py reads it "
                             f"(MATLAB {H}x{W}x3xN), got {im.shape}")
        if im.dtype != np.uint8:
            raise ValueError(f"NYU file {p}: images must be uint8, got {im.dtype}")
        n = im.shape[0]
        if n == 0:
            raise ValueError(f"NYU file {p}: images holds no image")
        for k, kinds in (("depths", "f"), ("rawDepths", "f"), ("labels", "ui"), ("instances", "ui")):
            if k not in f:
                continue
            d = f[k]
            if d.shape != (n, W, H):
                raise ValueError(f"NYU file {p}: {k} must be ({n}, {W}, {H}) as h5py reads it, got {d.shape}")
            if d.dtype.kind not in kinds:
                want = "float" if kinds == "f" else "integer"
                raise ValueError(f"NYU file {p}: {k} must be {want}, got {d.dtype}")
        names = f["names"]
        if names.dtype != h5py.ref_dtype:
            raise ValueError(f"NYU file {p}: names must be a cell array (object references), got {names.dtype}")
        if "scenes" in f:
            sc = f["scenes"]
            if sc.dtype != h5py.ref_dtype or sc.size != n:
                raise ValueError(f"NYU file {p}: scenes must be a cell array of {n} names, "
                                 f"got {sc.shape} {sc.dtype}")
        self.n = n

    # -- access ---------------------------------------------------------------------
    def __len__(self) -> int:
        return self.n

    def __enter__(self) -> "NYULabeled":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._f.close()

    @property
    def has_raw_depth(self) -> bool:
        return "rawDepths" in self._f

    def names(self) -> list[str]:
        """Class names; ``names()[c - 1]`` is the name of label ``c``."""
        refs = np.asarray(self._f["names"][()]).ravel()
        return [_decode_string(self._f, r, f"NYU file {self.path}: names[{i}]") for i, r in enumerate(refs)]

    def scene(self, index: int) -> str:
        if "scenes" not in self._f:
            return ""
        ref = np.asarray(self._f["scenes"][()]).ravel()[index]
        return _decode_string(self._f, ref, f"NYU file {self.path}: scenes[{index}]")

    def read(self, index: int) -> NYUImage:
        """Image ``index`` (0-based), read by h5py slicing (only this image is loaded).

        Raises
        ------
        ValueError
            If its depth is all zero or not finite.
        """
        if not 0 <= index < self.n:
            raise IndexError(f"NYU file {self.path}: image index {index} outside 0..{self.n - 1}")
        f = self._f
        iid = image_id_of(index)
        rgb = np.ascontiguousarray(f["images"][index].transpose(2, 1, 0))
        depth = np.ascontiguousarray(f["depths"][index].T, dtype=np.float32)
        raw = np.ascontiguousarray(f["rawDepths"][index].T, dtype=np.float32) if self.has_raw_depth else None
        labels = np.ascontiguousarray(f["labels"][index].T).astype(np.int32)
        inst_nyu = np.ascontiguousarray(f["instances"][index].T).astype(np.int32)
        if not np.isfinite(depth).all():
            raise ValueError(f"NYU file {self.path}: image {iid}: depths has NaN or inf values")
        if not (depth > 0).any():
            raise ValueError(f"NYU file {self.path}: image {iid}: depths is all zero (no measurement)")
        inst, classes, numbers = unique_instances(labels, inst_nyu)
        frame = Frame(rgb=rgb, depth=depth, camera=self.camera, depth_raw=raw, labels=labels,
                      instances=inst, image_id=iid)
        return NYUImage(index=index, frame=frame, scene=self.scene(index),
                        instance_classes=classes, instance_numbers=numbers)


def read_splits(path: str) -> dict[str, np.ndarray]:
    """The standard split from NYU's ``splits.mat``.

    Returns
    -------
    dict
        ``{"train": (795,) int64, "test": (654,) int64}``, 0-based image indices, sorted.

    Raises
    ------
    FileNotFoundError, ValueError
        Missing file, not a MATLAB file, fields ``trainNdxs`` / ``testNdxs``
        missing, not positive integers, or overlapping.
    """
    import scipy.io

    if not os.path.isfile(path):
        raise FileNotFoundError(f"splits file {path} does not exist")
    try:
        m = scipy.io.loadmat(path)
    except NotImplementedError:
        raise ValueError(f"splits file {path} is MATLAB v7.3; expected NYU's splits.mat (MATLAB v5)") from None
    except Exception as e:
        raise ValueError(f"splits file {path} is not a readable MATLAB file ({e})") from None
    out = {}
    for split, key in (("train", "trainNdxs"), ("test", "testNdxs")):
        if key not in m:
            raise ValueError(f"splits file {path} lacks {key} (expected trainNdxs and testNdxs)")
        a = np.asarray(m[key])
        if a.dtype.kind not in "uif" or a.size == 0:
            raise ValueError(f"splits file {path}: {key} must be a non-empty numeric column, got {a.dtype}")
        a = a.ravel()
        if not np.all(a == np.round(a)) or a.min() < 1:
            raise ValueError(f"splits file {path}: {key} must hold 1-based integer indices")
        out[split] = np.sort(a.astype(np.int64) - 1)
    both = np.intersect1d(out["train"], out["test"])
    if len(both):
        raise ValueError(f"splits file {path}: {len(both)} images are in both trainNdxs and testNdxs "
                         f"(e.g. {int(both[0]) + 1})")
    return out
