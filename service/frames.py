"""A user's RGB-D frame: read as sensors give it (a frame folder, or RGB and depth
files with the camera from ``camera.json``, ``fx,fy,cx,cy`` or NYU's Kinect), and
parsed into a complete 3D scene model with the models trained in a workspace.

A frame folder holds ``rgb.png``, ``depth.png`` and ``camera.json`` (the format
``scene3d import-frames`` reads); ``camera.json`` may carry SUN RGB-D's
``gravity_rotation_rows``; depth PNGs are in millimetres unless ``depth_scale``
says otherwise.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .errors import UserError

__all__ = ["load_frame", "load_frame_folder", "parse_frame"]


def _camera(intrinsics: str | None, camera_json: str | None, width: int, height: int):
    """The camera and optional gravity "up" of a ``width`` × ``height`` image."""
    from scenelib.camera import NYU_CAMERA, Camera

    if camera_json is not None and intrinsics is not None:
        raise UserError("give either --camera or --intrinsics, not both")
    if camera_json is not None:
        from scenelib.io.frames import camera_gravity, read_camera_json

        if not Path(camera_json).is_file():
            raise UserError(f"--camera {camera_json}: file not found")
        try:
            cam, meta = read_camera_json(camera_json)
            gravity = camera_gravity(meta, camera_json)
        except (ValueError, FileNotFoundError) as e:
            raise UserError(f"--camera {camera_json}: {e}") from None
        if (cam.width, cam.height) != (width, height):
            raise UserError(f"--camera {camera_json} is for {cam.width}x{cam.height} images, "
                            f"the image is {width}x{height}")
        return cam, gravity
    if intrinsics is None:
        if (width, height) == (NYU_CAMERA.width, NYU_CAMERA.height):
            return NYU_CAMERA, None
        raise UserError(f"a {width}x{height} image needs its intrinsics: --camera camera.json or "
                        f"--intrinsics fx,fy,cx,cy (the default, NYU's Kinect, is for 640x480 only)")
    try:
        fx, fy, cx, cy = (float(v) for v in intrinsics.split(","))
    except ValueError:
        raise UserError(f"--intrinsics must be four numbers fx,fy,cx,cy, got {intrinsics!r}") from None
    try:
        return Camera(width, height, fx, fy, cx, cy), None
    except ValueError as e:
        raise UserError(f"--intrinsics {intrinsics}: {e}") from None


def load_frame(rgb_path: str, depth_path: str, intrinsics: str | None = None, depth_scale: float = 1000.0,
               camera: str | None = None):
    """Read an RGB PNG/JPEG and a depth image into a Frame.

    Parameters
    ----------
    rgb_path, depth_path : str
        Depth: a 16-bit PNG in units of ``1 / depth_scale`` metres (0 = missing),
        or an (H, W) float ``.npy`` in metres.
    intrinsics : str, optional
        ``"fx,fy,cx,cy"`` in pixels.
    depth_scale : float
        Depth PNG units per metre (1000: millimetres).
    camera : str, optional
        A ``camera.json`` (``width, height, fx, fy, cx, cy`` and optional
        ``gravity_rotation_rows``); exclusive with ``intrinsics``. Neither: NYU's
        camera, for 640×480 only.
    """
    from PIL import Image

    from scenelib.scene import Frame

    if not (np.isfinite(depth_scale) and depth_scale > 0):
        raise UserError(f"--depth-scale must be a positive number of depth units per metre, got {depth_scale}")
    for p, what in ((rgb_path, "--rgb"), (depth_path, "--depth")):
        if not Path(p).is_file():
            raise UserError(f"{what} {p}: file not found")
    try:
        rgb = np.asarray(Image.open(rgb_path).convert("RGB"))
    except Exception as e:  # PIL raises many types for unreadable files
        raise UserError(f"--rgb {rgb_path}: not a readable image ({e})") from None
    if depth_path.lower().endswith(".npy"):
        try:
            depth = np.load(depth_path, allow_pickle=False)
        except Exception as e:
            raise UserError(f"--depth {depth_path}: not a readable .npy array ({e})") from None
        if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
            raise UserError(f"--depth {depth_path}: expected an (H, W) float array in metres, "
                            f"got {depth.shape} {depth.dtype}")
        depth = depth.astype(np.float32)
    else:
        try:
            raw = np.asarray(Image.open(depth_path))
        except Exception as e:
            raise UserError(f"--depth {depth_path}: not a readable image ({e})") from None
        if raw.ndim != 2 or raw.dtype not in (np.uint16, np.int32, np.uint32):
            raise UserError(f"--depth {depth_path}: expected a 16-bit single-channel PNG "
                            f"({depth_scale:g} units per metre), got {raw.shape} {raw.dtype}")
        depth = raw.astype(np.float32) / np.float32(depth_scale)
    if depth.shape != rgb.shape[:2]:
        raise UserError(f"--depth {depth_path}: size {depth.shape[::-1]} differs from --rgb {rgb.shape[1::-1]}")
    depth[~np.isfinite(depth)] = 0
    if not (depth > 0).any():
        raise UserError(f"--depth {depth_path}: depth is all zero (no measurement)")
    valid = depth[depth > 0]
    if np.median(valid) > 50:
        raise UserError(f"--depth {depth_path}: median depth {np.median(valid):.0f} m is implausible for a "
                        f"room; is --depth-scale ({depth_scale:g} units per metre) right?")
    cam, gravity = _camera(intrinsics, camera, rgb.shape[1], rgb.shape[0])
    return Frame(rgb=rgb, depth=depth, depth_raw=depth.copy(), camera=cam, image_id=Path(rgb_path).stem,
                 gravity=gravity)


def load_frame_folder(folder: str, intrinsics: str | None = None, depth_scale: float = 1000.0,
                      camera: str | None = None):
    """A frame folder: ``rgb.png``, ``depth.png`` and (unless ``intrinsics`` / ``camera`` say
    otherwise) ``camera.json``, the format ``scene3d import-frames`` reads."""
    from scenelib.io.frames import FRAME_FILES

    if not os.path.isdir(folder):
        raise UserError(f"frame folder {folder}: " + ("not a folder" if os.path.exists(folder) else "not found"))
    need = ["rgb.png", "depth.png"] + ([] if (intrinsics or camera) else ["camera.json"])
    missing = [f for f in need if not os.path.isfile(os.path.join(folder, f))]
    if missing:
        raise UserError(f"frame folder {folder} lacks {', '.join(missing)} "
                        f"(a frame folder holds {', '.join(FRAME_FILES)})")
    if camera is None and intrinsics is None:
        camera = os.path.join(folder, "camera.json")
    frame = load_frame(os.path.join(folder, "rgb.png"), os.path.join(folder, "depth.png"), intrinsics,
                       depth_scale, camera)
    frame.image_id = os.path.basename(os.path.abspath(folder))
    return frame


def parse_frame(frame, workspace: str, model_id: str = "default", *, seed: int = 0,
                progress=None, overrides: dict | None = None):
    """Run the model-producing stages on ``frame`` in memory (:func:`tasks.frame.run_frame`,
    the stages and configs the service uses); returns its :class:`tasks.frame.FrameRun`
    (``.scene`` the model, ``.seconds`` per stage, ``.results`` every stage's result).
    Composition keeps the objects inside the room's layout (``CompositionConfig.confine``).

    ``overrides`` maps a stage name to config fields (e.g. ``{"fitting": {...}}``).
    """
    from storage import Workspace
    from tasks.frame import MODEL_STAGES, plan, run_frame

    stages, configs = plan(MODEL_STAGES, overrides)
    ws = Workspace(workspace, create=False)
    return run_frame(frame, stages, configs, workspace=ws, model_id=model_id, seed=seed, progress=progress)
