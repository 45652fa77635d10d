"""A small Guo & Hoiem-style 3D annotation file (the documented layout), from a known scene.

The scene is built in the OpenCV camera frame; the file stores it in a y-up
annotation frame ``p_ann = (F R)^T p_cam`` (F = diag(1, -1, -1)) with
``model.camera.R = R``, the convention the reader is expected to recover.
"""

from __future__ import annotations

import numpy as np
import scipy.io

F = np.diag([1.0, -1.0, -1.0])


def rot_x(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def known_scene():
    """Camera-frame corners of floor, ceiling, left/right/front walls and a cube (metres)."""
    x0, x1, yf, yc, z0, z1 = -2.0, 2.5, 1.3, -1.4, 0.5, 4.0
    polys = {
        "floor": [[x0, yf, z0], [x1, yf, z0], [x1, yf, z1], [x0, yf, z1]],
        "ceiling": [[x0, yc, z0], [x1, yc, z0], [x1, yc, z1], [x0, yc, z1]],
        "left": [[x0, yc, z0], [x0, yc, z1], [x0, yf, z1], [x0, yf, z0]],
        "right": [[x1, yc, z0], [x1, yc, z1], [x1, yf, z1], [x1, yf, z0]],
        "front": [[x0, yc, z1], [x1, yc, z1], [x1, yf, z1], [x0, yf, z1]],
    }
    cube = np.array([[x, y, z] for x in (0.2, 0.8) for y in (0.7, 1.3) for z in (2.0, 2.6)])
    hull = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                     [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return {k: np.array(v, float) for k, v in polys.items()}, cube, hull


def _cell(items) -> np.ndarray:
    c = np.empty(len(items), dtype=object)
    for i, it in enumerate(items):
        c[i] = it
    return c


def write_annotation(path, R: np.ndarray, *, drop: str | None = None) -> None:
    """Write the known scene as ``model`` (with ``drop`` naming a field to leave out)."""
    M = F @ R  # cam_from_ann
    polys, cube, hull = known_scene()

    def to_ann(p):
        return np.asarray(p) @ M  # (M^T p) row-wise

    def surface(p):
        pa = to_ann(p)
        return {"polygon": {"pts": _cell([{"x": float(q[0]), "y": float(q[1]), "z": float(q[2])} for q in pa])}}

    objects = []
    for name in ("floor", "ceiling"):
        objects.append({"model": {"label": name, "surfaces": _cell([surface(polys[name])])}})
    objects.append({"model": {"label": "wall", "surfaces": _cell([surface(polys["left"])])}})
    objects.append({"model": {"label": "wall", "surfaces": _cell([surface(polys["right"]),
                                                                  surface(polys["front"])])}})
    va = to_ann(cube)
    # two mesh components (first 6 triangles, last 6) -> one object
    objects.append({"model": {"label": "chair", "surfaces": _cell([])},
                    "mesh": {"comp": _cell([{"vertices": va, "faces": (hull[:6] + 1).astype(float)},
                                            {"vertices": va, "faces": (hull[6:] + 1).astype(float)}])}})
    objects.append({"model": {"label": "picture", "surfaces": _cell([])}})  # no mesh: skipped
    model = {"camera": {"R": R, "K": np.array([[518.86, 0, 325.58], [0, 519.47, 253.74], [0, 0, 1]])},
             "objects": _cell(objects)}
    if drop == "camera":
        model.pop("camera")
    if drop == "model":
        scipy.io.savemat(path, {"other": np.ones(3)})
        return
    scipy.io.savemat(path, {"model": model})
