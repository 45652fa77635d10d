"""Reader of RGB-D frame folders: ``rgb.png`` + ``depth.png`` + ``camera.json``.

The layout of ``shared/data/real/`` (its README): each folder holds

- ``rgb.png`` — 8-bit RGB (H, W, 3);
- ``depth.png`` — 16-bit unsigned, millimetres, 0 = missing (H, W);
- ``camera.json`` — ``width, height, fx, fy, cx, cy`` and optionally
  ``gravity_rotation_rows``: SUN RGB-D's tilt rotation ``Rtilt`` as rows
  (3×3 or 3×4; the first 3 columns are used).
"""

from __future__ import annotations

import json
import os

import numpy as np
from PIL import Image

from ..camera import Camera
from ..scene import Frame

__all__ = ["FRAME_FILES", "find_frame_folders", "gravity_from_rtilt", "read_camera_json",
           "camera_gravity", "read_frame_folder"]

#: The three files of a frame folder.
FRAME_FILES = ("rgb.png", "depth.png", "camera.json")
_INTRINSICS = ("width", "height", "fx", "fy", "cx", "cy")
#: SUN RGB-D re-orders OpenCV camera axes (x, y, z) to (x, z, -y) before applying Rtilt.
_SUNRGBD_AXES = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def is_frame_folder(path: str) -> bool:
    """Whether ``path`` is a folder holding all of :data:`FRAME_FILES`."""
    return os.path.isdir(path) and all(os.path.isfile(os.path.join(path, f)) for f in FRAME_FILES)


def find_frame_folders(path: str) -> list[str]:
    """Frame folders under ``path``: ``path`` itself if it is one, else its sub-folders that are.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist or holds no frame folder.
    """
    if not os.path.exists(path):
        raise FileNotFoundError(f"frames folder {path} does not exist")
    if not os.path.isdir(path):
        raise ValueError(f"frames folder {path} is not a folder (expected a folder of frame "
                         f"folders, each with {', '.join(FRAME_FILES)})")
    if is_frame_folder(path):
        return [os.path.abspath(path)]
    subs = sorted(os.path.join(path, d) for d in os.listdir(path) if os.path.isdir(os.path.join(path, d)))
    found = [os.path.abspath(s) for s in subs if is_frame_folder(s)]
    if not found:
        partial = [s for s in subs if any(os.path.exists(os.path.join(s, f)) for f in FRAME_FILES)]
        if partial:
            s = partial[0]
            missing = [f for f in FRAME_FILES if not os.path.isfile(os.path.join(s, f))]
            raise FileNotFoundError(f"frame folder {s} lacks {', '.join(missing)} "
                                    f"(each frame needs {', '.join(FRAME_FILES)})")
        raise FileNotFoundError(f"frames folder {path} holds no frame folder "
                                f"(expected sub-folders with {', '.join(FRAME_FILES)})")
    return found


def gravity_from_rtilt(rtilt: np.ndarray) -> np.ndarray:
    """The "up" direction in the OpenCV camera frame from SUN RGB-D's ``Rtilt``.

    SUN RGB-D maps a camera point p (x right, y down, z forward) to
    ``Rtilt @ A @ p`` with ``A`` = (x, z, −y) re-ordering, gravity-aligned with
    z up. So up (world ``e_z``) in camera axes is ``(Rtilt @ A)^T e_z``.

    Parameters
    ----------
    rtilt : (3, 3) or (3, 4) float
        The first three columns are used.

    Returns
    -------
    up : (3,) float64, unit, camera frame
    """
    R = np.asarray(rtilt, dtype=np.float64)
    if R.ndim != 2 or R.shape[0] != 3 or R.shape[1] < 3:
        raise ValueError(f"gravity rotation must be 3x3 or 3x4 rows, got shape {R.shape}")
    up = (R[:, :3] @ _SUNRGBD_AXES).T @ np.array([0.0, 0.0, 1.0])
    n = np.linalg.norm(up)
    if not np.isfinite(n) or n < 1e-6:
        raise ValueError("gravity rotation has a zero third row")
    return up / n


def read_camera_json(path: str) -> tuple[Camera, dict]:
    """Intrinsics and the raw JSON of a ``camera.json``.

    Raises
    ------
    FileNotFoundError, ValueError
        Missing file, invalid JSON, or missing / non-numeric intrinsics.
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"camera file {path} does not exist")
    try:
        with open(path, encoding="utf-8") as fh:
            meta = json.load(fh)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"camera file {path} is not valid JSON ({e})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"camera file {path} must hold a JSON object with {', '.join(_INTRINSICS)}")
    missing = [k for k in _INTRINSICS if k not in meta]
    if missing:
        raise ValueError(f"camera file {path} lacks intrinsics {', '.join(missing)} "
                         f"(expected {', '.join(_INTRINSICS)})")
    try:
        vals = {k: float(meta[k]) for k in _INTRINSICS}
    except (TypeError, ValueError):
        raise ValueError(f"camera file {path}: intrinsics {', '.join(_INTRINSICS)} must be numbers") from None
    if vals["width"] != int(vals["width"]) or vals["height"] != int(vals["height"]):
        raise ValueError(f"camera file {path}: width and height must be integers")
    try:
        cam = Camera(**vals)
    except ValueError as e:
        raise ValueError(f"camera file {path}: {e}") from None
    return cam, meta


def camera_gravity(meta: dict, path: str = "camera.json") -> np.ndarray | None:
    """The camera-frame "up" direction of a camera JSON's optional ``gravity_rotation_rows``.

    Returns None when the file carries no gravity rotation.

    Raises
    ------
    ValueError
        The rotation is not 3×3 / 3×4 numbers with a non-zero third row.
    """
    if meta.get("gravity_rotation_rows") is None:
        return None
    try:
        return gravity_from_rtilt(np.asarray(meta["gravity_rotation_rows"], dtype=np.float64))
    except (TypeError, ValueError) as e:
        raise ValueError(f"camera file {path}: gravity_rotation_rows invalid ({e})") from None


def _read_png(path: str, what: str) -> np.ndarray:
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{what} {path} does not exist")
    try:
        with Image.open(path) as im:
            im.load()
            if what == "rgb image" and im.mode not in ("RGB", "RGBA", "L", "P"):
                raise ValueError(f"rgb image {path} must be 8-bit RGB, got PIL mode {im.mode}")
            if what == "rgb image":
                im = im.convert("RGB")
            return np.asarray(im)
    except (OSError, SyntaxError) as e:  # PIL.UnidentifiedImageError is an OSError
        raise ValueError(f"{what} {path} cannot be read as PNG ({e})") from None


def read_frame_folder(path: str, *, image_id: str | None = None,
                      depth_scale: float = 1000.0) -> tuple[Frame, dict]:
    """Read one frame folder.

    Parameters
    ----------
    path : str
        Folder with :data:`FRAME_FILES`.
    image_id : str, optional
        Default: the folder's name.
    depth_scale : float
        Depth PNG units per metre (1000: millimetres; TUM RGB-D's own files use 5000).

    Returns
    -------
    frame : Frame
        ``rgb`` (H, W, 3) uint8; ``depth`` and ``depth_raw`` (H, W) float32 metres
        (both the sensor's depth: these folders carry no filled depth);
        ``gravity`` (3,) camera-frame up direction if ``gravity_rotation_rows`` is given.
    meta : dict
        The camera JSON (``note``, ``gravity_rotation_rows`` …) plus ``source``.

    Raises
    ------
    FileNotFoundError, ValueError
        Missing/unreadable files, wrong size or dtype, all-zero depth, no intrinsics.
    """
    path = os.path.abspath(path)
    image_id = image_id or os.path.basename(path.rstrip("/"))
    cam, meta = read_camera_json(os.path.join(path, "camera.json"))
    rgb = _read_png(os.path.join(path, "rgb.png"), "rgb image")
    if rgb.ndim == 2:
        rgb = np.repeat(rgb[:, :, None], 3, axis=2)
    dpath = os.path.join(path, "depth.png")
    draw = _read_png(dpath, "depth image")
    if draw.ndim != 2 or draw.dtype not in (np.uint16, np.int32, np.uint32):
        raise ValueError(f"depth image {dpath} must be a 16-bit single-channel PNG (millimetres), "
                         f"got shape {draw.shape} dtype {draw.dtype}")
    if draw.dtype != np.uint16 and (draw.min() < 0 or draw.max() > 65535):
        raise ValueError(f"depth image {dpath} has values outside 0..65535 mm")
    if rgb.shape[:2] != draw.shape:
        raise ValueError(f"frame {path}: rgb.png is {rgb.shape[1]}x{rgb.shape[0]} but depth.png is "
                         f"{draw.shape[1]}x{draw.shape[0]}; they must match")
    if draw.shape != cam.shape:
        raise ValueError(f"frame {path}: images are {draw.shape[1]}x{draw.shape[0]} but camera.json says "
                         f"{cam.width}x{cam.height}")
    if not (np.isfinite(depth_scale) and depth_scale > 0):
        raise ValueError(f"depth scale must be a positive number of units per metre, got {depth_scale}")
    depth = draw.astype(np.float32) / np.float32(depth_scale)
    if not (depth > 0).any():
        raise ValueError(f"depth image {dpath} is all zero (no measurement)")
    gravity = camera_gravity(meta, os.path.join(path, "camera.json"))
    frame = Frame(rgb=np.ascontiguousarray(rgb[:, :, :3], dtype=np.uint8), depth=depth, camera=cam,
                  depth_raw=depth.copy(), image_id=image_id, gravity=gravity)
    meta = dict(meta)
    meta["source"] = path
    return frame, meta
