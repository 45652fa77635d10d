"""Room-frame ↔ camera-frame geometry of axis-aligned layout planes and rectangles.

A layout plane is ``p_axis = offset`` in the room frame (the Manhattan frame
of pre-processing, camera at the origin) and ``n·p + d = 0`` with ``n`` into
the room in the camera frame; its surface is a room-axis-aligned rectangle.
"""

from __future__ import annotations

import numpy as np

from ..scene import LayoutSurface
from .config import FAMILIES

__all__ = ["room_plane_to_camera", "camera_plane_to_room"]


def room_plane_to_camera(R_room: np.ndarray, axis: int, sign: int, offset: float) -> np.ndarray:
    """Camera-frame plane ``(n, d)`` (n into the room) of the room plane
    ``p_axis = offset`` whose camera lies on the other side of ``sign``."""
    n_room = np.zeros(3)
    n_room[axis] = -sign
    n_cam = R_room.T @ n_room
    return np.concatenate([n_cam, [sign * offset]])


def camera_plane_to_room(R_room: np.ndarray, plane: np.ndarray) -> tuple[int, float, float]:
    """Nearest room axis of a camera-frame plane.

    Returns
    -------
    axis : int, offset : float (room coordinate of the plane on that axis),
    angle_deg : float (angle between the plane normal and the axis)
    """
    n = R_room @ np.asarray(plane[:3], float)
    nn = np.linalg.norm(n)
    n = n / nn
    d = float(plane[3]) / nn
    axis = int(np.argmax(np.abs(n)))
    # n·p + d = 0 with p = offset·e_axis  ->  offset = -d / n_axis
    offset = -d / n[axis]
    angle = float(np.degrees(np.arccos(min(1.0, abs(n[axis])))))
    return axis, float(offset), angle


def _rect_room(bounds: np.ndarray, axis: int) -> np.ndarray:
    """(4, 3) room-frame corners of the rectangle ``bounds`` on its plane."""
    b, c = [i for i in range(3) if i != axis]
    out = np.zeros((4, 3))
    out[:, axis] = bounds[axis, 0]
    for i, (ib, ic) in enumerate(((0, 0), (1, 0), (1, 1), (0, 1))):
        out[i, b] = bounds[b, ib]
        out[i, c] = bounds[c, ic]
    return out


def _surface_bounds(R: np.ndarray, s: LayoutSurface) -> tuple[int, np.ndarray]:
    """(axis, (3, 2) room-frame box) of an axis-aligned rectangular surface."""
    P = s.polygon @ R.T
    axis = FAMILIES[s.label][0]
    return axis, np.stack([P.min(0), P.max(0)], axis=1)
