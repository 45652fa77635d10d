"""Synthetic box rooms with known answers for the pre-processing / layout tests.

A rectangular room (floor, ceiling, left/right/front walls) seen by a camera
with a known rotation, optionally furnished with boxes and a window cut out
of the front wall (with a backdrop behind it), rendered with
``scenelib.render``. Everything is built from explicit parameters so a test
knows the true frame, plane offsets and hole.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from scenelib.camera import NYU_CAMERA, Camera
from scenelib.render import render
from scenelib.scene import Frame, LayoutSurface, SceneModel, SceneObject


def rotation(yaw_deg: float = 0.0, pitch_deg: float = 0.0, roll_deg: float = 0.0) -> np.ndarray:
    """camera → room rotation of a camera yawed / pitched down / rolled in a level room."""
    def rx(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])

    def ry(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])

    def rz(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])

    level = np.diag([1.0, -1.0, -1.0])  # camera (x right, y down, z fwd) -> room (x right, y up, z back)
    # camera pose in the room: yaw about up, pitch about the camera x, roll about the optical axis
    cam_to_room = ry(np.radians(yaw_deg)) @ rx(-np.radians(pitch_deg)) @ rz(np.radians(roll_deg)) @ level
    return cam_to_room


def _rect(axis: int, off: float, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    b, c = [i for i in range(3) if i != axis]
    out = np.zeros((4, 3))
    out[:, axis] = off
    for i, (ib, ic) in enumerate(((0, 0), (1, 0), (1, 1), (0, 1))):
        out[i, b] = (lo[b], hi[b])[ib]
        out[i, c] = (lo[c], hi[c])[ic]
    return out


def box_room(R: np.ndarray, *, x=(-2.0, 2.2), floor=-1.3, ceiling=1.4, front=-4.0, back=1.5,
             window: tuple | None = None, boxes: list | None = None, camera: Camera | None = None,
             noise: float = 0.0, rng=0, image_id: str = "room") -> tuple[Frame, SceneModel, dict]:
    """Render a box room.

    Parameters
    ----------
    R : (3, 3) camera → room rotation (room y up, z backwards)
    x : (left, right) wall x, room frame (m); floor, ceiling : y; front : z (< 0)
    window : (x0, x1, y0, y1) window rectangle in the front wall (room frame), with a
        backdrop 1 m behind it
    boxes : list of (lo (3,), hi (3,)[, category]) room-frame object boxes
    noise : depth noise std (m) added to every pixel
    """
    rng = np.random.default_rng(rng)
    cam = camera or NYU_CAMERA.scaled(0.25)
    lo = np.array([x[0], floor, front])
    hi = np.array([x[1], ceiling, back])
    specs = [(1, 1, floor, +1), (2, 1, ceiling, -1), (3, 0, x[0], +1), (4, 0, x[1], -1), (5, 2, front, +1)]
    layouts = []
    for k, (label, axis, off, nsign) in enumerate(specs):
        poly_room = _rect(axis, off, lo, hi)
        n_room = np.zeros(3)
        n_room[axis] = nsign
        d = -n_room @ poly_room[0]
        holes = []
        if window is not None and label == 5:
            wx0, wx1, wy0, wy1 = window
            holes.append(_rect(2, front, np.array([wx0, wy0, 0]), np.array([wx1, wy1, 0])) @ R)
        layouts.append(LayoutSurface(label, np.r_[R.T @ n_room, d], poly_room @ R, holes, id=k))
    objects = []
    for i, spec in enumerate(boxes or []):
        blo, bhi = np.asarray(spec[0], float), np.asarray(spec[1], float)
        category = spec[2] if len(spec) > 2 else "box"
        m = trimesh.creation.box(bhi - blo)
        T = np.eye(4)
        T[:3, :3] = R.T
        T[:3, 3] = R.T @ ((blo + bhi) / 2)
        objects.append(SceneObject(m.vertices, m.faces, T, category, id=i + 1))
    gt = SceneModel(cam, R, layouts, objects)
    extra = []
    if window is not None:
        wx0, wx1, wy0, wy1 = window
        bd = _rect(2, front - 1.0, np.array([wx0 - 1, wy0 - 1, 0]), np.array([wx1 + 1, wy1 + 1, 0])) @ R
        extra.append(SceneObject(bd, np.array([[0, 1, 2], [0, 2, 3]]), np.eye(4), "backdrop", id=999))
    shown = SceneModel(cam, R, layouts, objects + extra)
    rend = render(shown)
    depth = rend.depth.copy()
    if noise > 0:
        depth = np.where(depth > 0, depth + rng.normal(0, noise, depth.shape), 0).astype(np.float32)
    palette = {1: (150, 110, 80), 2: (235, 235, 230), 3: (180, 190, 205), 4: (185, 200, 190), 5: (205, 195, 175)}
    rgb = np.zeros(depth.shape + (3,), np.float64)
    for lab, col in palette.items():
        rgb[rend.layout == lab] = col
    for o in objects + extra:
        rgb[rend.instance == o.id] = rng.integers(30, 230, 3)
    rgb = np.clip(rgb + rng.normal(0, 4, rgb.shape), 0, 255).astype(np.uint8)
    inst = np.where(rend.instance >= 0, rend.instance, 0).astype(np.int32)
    frame = Frame(rgb, depth.astype(np.float32), cam, instances=inst, image_id=image_id)
    info = {"lo": lo, "hi": hi, "window": window}
    return frame, gt, info


def random_room(seed: int, camera: Camera | None = None, noise: float = 0.005,
                window: bool = True) -> tuple[Frame, SceneModel, dict]:
    """A random furnished box room (for training the classifiers in tests)."""
    rng = np.random.default_rng(seed)
    R = rotation(rng.uniform(-20, 20), rng.uniform(5, 25), rng.uniform(-5, 5))
    x = (-rng.uniform(1.5, 2.8), rng.uniform(1.5, 2.8))
    floor, ceiling, front = -rng.uniform(1.1, 1.6), rng.uniform(1.0, 1.6), -rng.uniform(3.0, 5.5)
    boxes = []
    for k in range(rng.integers(2, 6)):
        w, d, h = rng.uniform(0.3, 1.2), rng.uniform(0.3, 0.9), rng.uniform(0.3, 1.4)
        cx = rng.uniform(x[0] + w / 2, x[1] - w / 2)
        cz = rng.uniform(front + d / 2, -1.0)
        boxes.append(([cx - w / 2, floor, cz - d / 2], [cx + w / 2, floor + h, cz + d / 2],
                      ("box", "cabinet")[k % 2]))
    win = None
    if window:
        wx0 = rng.uniform(x[0] + 0.2, 0.0)
        win = (wx0, wx0 + rng.uniform(0.6, 1.2), floor + 1.0, floor + 1.0 + rng.uniform(0.6, 0.9))
    return box_room(R, x=x, floor=floor, ceiling=ceiling, front=front, window=win, boxes=boxes,
                    camera=camera, noise=noise, rng=seed, image_id=f"room{seed}")


@pytest.fixture(scope="session")
def trained():
    """Models trained on 14 random furnished rooms at 160×120 (working 80×60), without
    sensor-augmented copies: the rooms are clean renders and the tests know their answers."""
    from scenelib.preprocess import PreprocessConfig
    from scenelib.training import TrainConfig, train_models

    cam = NYU_CAMERA.scaled(0.25)
    data = [random_room(s, camera=cam)[:2] for s in range(14)]
    return train_models(data, cfg=TrainConfig(n_trees=20, augment=0), preprocess_cfg=PreprocessConfig(work_scale=2))
