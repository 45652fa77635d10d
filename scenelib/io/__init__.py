"""File readers for datasets and frames (no storage knowledge).

- :mod:`scenelib.io.frames` — folders of ``rgb.png`` + 16-bit ``depth.png`` (mm) + ``camera.json``.
- :mod:`scenelib.io.nyu` — NYU Depth v2 labelled set (MATLAB v7.3 / HDF5) and ``splits.mat``.
- :mod:`scenelib.io.nyu3d` — Guo & Hoiem's 3D annotations of NYU (one ``.mat`` per image).
"""

from .frames import find_frame_folders, read_camera_json, read_frame_folder
from .nyu import NYULabeled, read_splits

__all__ = ["NYULabeled", "find_frame_folders", "read_camera_json", "read_frame_folder", "read_splits"]
