"""SynthRooms scene generation: room -> camera -> furniture -> sensor -> ground truth.

Deterministic from ``(seed, index)``: every random stream is a child of
``numpy.random.SeedSequence([seed, index])`` (one per step), so a scene
never depends on other scenes, on the process that made it, or on how many
scenes are made.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace

import numpy as np

from ..camera import NYU_CAMERA, Camera
from ..render import render
from ..scene import Frame, LayoutSurface, SceneModel, SceneObject, triangulate_surface
from .library import CATEGORY_ID, TEX
from .placement import SCENE_TYPES, FurnishStyle, Placed, furnish
from .pose import sample_pose, wall_label
from .room import make_room
from .sensor import KinectModel, calibration_field, cast, fill_depth, kinect_depth, occluded, shade_rgb, texture

__all__ = ["DIFFICULTIES", "PRESETS", "VERSIONS", "GRAVITY_MODES", "SynthConfig", "SynthScene", "generate_scene",
           "split_of", "image_id_of", "GENERATOR_VERSION"]

#: 2: NYU-fitted camera pitch, re-tuned "nyu" preset; 3: lower camera, farther view;
#: 4: NYU-like object visibility (camera close to furniture, furniture in front of
#: furniture, covered tops, chairs under tables), surface-guided depth fill, Kinect
#: border bands and coherent far / dark dropout, no gravity stored by default.
#: 5: objects harder to see (tall closed storage across from the camera, big middle-ground
#: pieces, more in front of the wall furniture and on its tops), box-outs on the walls,
#: lower ceilings and no wall close to the lens (more layout surfaces in view).
#: 6: objects as hard to see as NYU's: tall closed storage placed first on the walls facing the
#: camera, in runs of equal depth, mostly fitted up to the ceiling, clear of the windows (the
#: scene type's own wardrobes join the runs); fewer pieces in the middle ground, near the camera
#: and in front of the wall furniture (and closer to it); dark surfaces lose their depth from a
#: higher albedo. 7: nothing seen through a door or window stands inside the room (in an L-shaped
#: room a hall or distant scenery drawn behind an opening could reach into the room's other arm,
#: in front of its walls); the presets are synthrooms/6's. 8: the Kinect's disparity calibration
#: error (a per-frame offset and a low-order distortion, ``sensor.calibration_field``), drawn from
#: a stream of its own; everything else is synthrooms/7's. 9: objects labelled as NYU labels them
#: (a kitchen counter's base cabinets are "cabinet" and its worktop "counter", a vanity's cabinet
#: "cabinet", ``library.ObjectShape.labelled_pieces``) and the Kinect's dropout where the
#: disparity is steep (``sensor.disparity_gradient``); the same draws as synthrooms/8.
#: 10: shot at NYU's close range: the wall straight ahead 1.8-3.8 m away (was 2.2-4.6 m), more
#: box-outs on the walls (Poisson mean 1.2 per room, was 0.8); otherwise synthrooms/9.
GENERATOR_VERSION = "synthrooms/10"
#: Generator versions that can still be produced by name (``SynthConfig(version=...)``).
VERSIONS = ("synthrooms/3", "synthrooms/4", "synthrooms/5", "synthrooms/6", "synthrooms/7", "synthrooms/8",
            "synthrooms/9", "synthrooms/10")
#: What a frame stores as its accelerometer "up": nothing (NYU's labelled frames), an
#: accelerometer-like reading 1-3° off, or (synthrooms/3 only) the old 0.5° reading.
GRAVITY_MODES = ("none", "noisy", "legacy")

#: Difficulty presets: clutter scales the number of objects, focus the share
#: placed in view, near_clear (m) the depth in front of the camera kept free,
#: view_range (m) the distance to the wall straight ahead, middle the mean
#: number of free-standing middle-ground pieces per unit of clutter. The "nyu"
#: preset was re-tuned (clutter 1.5 -> 2.0, view 1.5-3.4 -> 1.9-3.9 m, middle
#: 2 -> 3.5) when the camera pitch moved to NYU's real, near-level
#: distribution (see ``pose.sample_pose``).
#: "nyu" (the default) is calibrated to NYU v2; with the near-level
#: pitch its camera is held at 1.0-1.55 m (a subset of a hand-held 1.0-1.8 m) and
#: the wall ahead is 2.5-4.8 m away: a higher camera or a nearer wall leaves the
#: upper walls bare and the occluded fraction / gap fall below NYU's
#: (measured, 40 test scenes at 160x120: 0.545 / 0.537 m at 1.0-1.8 m).
_PRESETS_V3 = {"easy": {"clutter": 0.2, "focus": 0.45, "near_clear": 1.0, "view_range": (1.8, 4.2)},
                "nyu": {"clutter": 2.0, "focus": 0.9, "near_clear": 0.5, "view_range": (2.5, 4.8), "middle": 3.5,
                        "height": (1.0, 1.55)},
                "hard": {"clutter": 2.8, "focus": 0.95, "near_clear": 0.4, "view_range": (1.2, 2.8), "middle": 4.0,
                         "height": (1.0, 1.55)}}

#: synthrooms/4 presets. Besides the v3 knobs: big_clearance (m) the distance the
#: photographer keeps from big free-standing furniture (v3: 1.0), front the mean
#: number of pieces put in front of furniture standing at the walls per unit of
#: clutter, cover the mean number of extra small things on each support surface in
#: view, under the probability that a chair at a table or desk is pushed under it.
_PRESETS_V4 = {"easy": {"clutter": 0.2, "focus": 0.45, "near_clear": 1.0, "view_range": (1.8, 4.2)},
               "nyu": {"clutter": 2.0, "focus": 0.9, "near_clear": 0.3, "view_range": (2.2, 4.6), "middle": 3.5,
                       "height": (1.0, 1.55), "big_clearance": 0.35, "front": 3.0, "cover": 2.0, "under": 0.6,
                       "near": 1.0},
               "hard": {"clutter": 2.8, "focus": 0.95, "near_clear": 0.3, "view_range": (1.2, 2.8), "middle": 4.0,
                        "height": (1.0, 1.55), "big_clearance": 0.3, "front": 5.0, "cover": 4.0, "under": 0.7,
                        "near": 1.5, "big": 2.5}}
#: synthrooms/5 presets. Besides the v4 knobs: tall the mean number of tall closed storage
#: pieces (wardrobes, storage cabinets, refrigerators) per unit of clutter against the
#: walls facing the camera, jogs the mean number of box-outs on the room's walls,
#: ceiling (m) the range of the ceiling height, near_wall (m) the distance no wall may come
#: to the camera across its field of view, exact_supports things on turned supports lie on
#: the support's own rectangle. "hard" is "nyu" with more clutter, front and cover.
_PRESETS_V5 = {"easy": {"clutter": 0.2, "focus": 0.45, "near_clear": 1.0, "view_range": (1.8, 4.2),
                        "jogs": 0.8, "ceiling": (2.3, 3.0), "near_wall": 1.0, "exact_supports": 1.0},
               "nyu": {"clutter": 2.0, "focus": 0.9, "near_clear": 0.3, "view_range": (2.2, 4.6), "middle": 2.5,
                       "height": (1.0, 1.55), "big_clearance": 0.35, "front": 4.0, "cover": 3.0, "under": 0.6,
                       "near": 1.0, "big": 1.0, "tall": 3.0, "jogs": 0.8, "ceiling": (2.3, 3.0), "near_wall": 1.0, "exact_supports": 1.0},
               "hard": {"clutter": 2.8, "focus": 0.95, "near_clear": 0.3, "view_range": (2.2, 4.6), "middle": 2.5,
                        "height": (1.0, 1.55), "big_clearance": 0.3, "front": 5.0, "cover": 4.0, "under": 0.7,
                        "near": 1.5, "big": 1.0, "tall": 3.0, "jogs": 0.8, "ceiling": (2.3, 3.0), "near_wall": 1.0,
                        "exact_supports": 1.0}}
#: synthrooms/6 presets. Besides the v5 knobs (see ``placement.FurnishStyle``): tall_first places
#: the tall closed storage before the scene type's furniture, fitted the share of it fitted up to
#: the ceiling, front_gap (m) the largest gap between a piece in front of wall furniture and that
#: furniture (v4/v5: 0.5), tall_min_dist (m) the least distance from the camera to tall storage.
_V6_NYU = {"clutter": 2.0, "focus": 0.9, "near_clear": 0.3, "view_range": (2.2, 4.6), "middle": 1.0,
           "height": (1.0, 1.55), "big_clearance": 0.35, "front": 4.5, "front_gap": 0.3, "cover": 2.0,
           "under": 0.6, "near": 0.3, "big": 0.5, "tall": 4.5, "tall_first": 1.0, "fitted": 0.5,
           "tall_min_dist": 1.5,
           "jogs": 0.8, "ceiling": (2.3, 3.0),
           "near_wall": 1.0, "exact_supports": 1.0}
_PRESETS_V6 = {"easy": dict(_PRESETS_V5["easy"]),
               "nyu": _V6_NYU,
               "hard": {**_V6_NYU, "clutter": 2.8, "focus": 0.95, "front": 5.0, "cover": 4.0, "under": 0.7}}
#: synthrooms/10 presets: synthrooms/6's, shot closer. NYU's rooms are small apartment rooms
#: photographed from a few steps away: with the wall ahead at 1.8-3.8 m the sensor's freespace
#: recall rises towards NYU's and the `bbox` recall falls (the tall storage fills more of the
#: view, seen from the front); the extra box-outs keep the layout surfaces per image in NYU's 4-8.
_V10_NYU = {**_V6_NYU, "view_range": (1.8, 3.8), "jogs": 1.2}
_PRESETS_V10 = {"easy": dict(_PRESETS_V5["easy"]),
                "nyu": _V10_NYU,
                "hard": {**_V10_NYU, "clutter": 2.8, "focus": 0.95, "front": 5.0, "cover": 4.0, "under": 0.7}}
#: Difficulty presets of every generator version.
PRESETS = {"synthrooms/3": _PRESETS_V3, "synthrooms/4": _PRESETS_V4, "synthrooms/5": _PRESETS_V5,
           "synthrooms/6": _PRESETS_V6, "synthrooms/7": _PRESETS_V6,
           "synthrooms/8": _PRESETS_V6, "synthrooms/9": _PRESETS_V6,
           "synthrooms/10": _PRESETS_V10}
#: The current version's presets.
DIFFICULTIES = PRESETS[GENERATOR_VERSION]

_ROOM_SIZE = {"bedroom": ((3.0, 5.0), (3.2, 5.5)), "living_room": ((3.8, 7.0), (4.0, 7.0)),
              "kitchen": ((2.5, 4.8), (3.0, 5.5)), "office": ((3.0, 6.5), (3.2, 6.5)),
              "bathroom": ((2.5, 3.2), (2.5, 3.6)), "dining_room": ((3.2, 5.5), (3.5, 6.0)),
              "classroom": ((5.5, 7.0), (5.5, 7.0))}
_SHAPE_P = {"rectangle": 0.5, "l_shape": 0.25, "niche": 0.25}
#: Random streams of a scene (spawned in this order: a new stream goes last, so the others keep
#: their draws).
_STREAMS = ("style", "room", "pose", "furniture", "rgb", "depth", "calibration")


@dataclass(frozen=True)
class SynthConfig:
    """Configuration of SynthRooms.

    Parameters
    ----------
    width, height : image size (640×480 like NYU; 160×120 for fast tests)
    difficulty : "easy" | "nyu" | "hard"
    clutter : float, optional, overrides the preset's clutter
    train_fraction : fraction of images in the train split (NYU: 795/1449 ≈ 0.55)
    prefix : exemplar id prefix (``<prefix>/<split>/<image_id>/<object id>``)
    kinect : KinectModel, optional (default: the version's, ``KinectModel.for_version``)
    version : generator version (one of ``VERSIONS``); older versions reproduce
        their scenes exactly
    gravity : "none" (default: the frame stores no gravity, like NYU's labelled
        frames) | "noisy" (an accelerometer-like "up" 1-3° off the true one);
        synthrooms/3 has only its own reading ("legacy", its default)
    """

    width: int = 640
    height: int = 480
    difficulty: str = "nyu"
    clutter: float | None = None
    train_fraction: float = 0.55
    prefix: str = "synthrooms"
    kinect: KinectModel | None = None
    version: str = GENERATOR_VERSION
    gravity: str | None = None

    def __post_init__(self) -> None:
        if self.version not in VERSIONS:
            raise ValueError(f"version must be one of {list(VERSIONS)}, got {self.version!r}")
        if self.difficulty not in PRESETS[self.version]:
            raise ValueError(f"difficulty must be one of {sorted(PRESETS[self.version])}, got {self.difficulty!r}")
        legacy = self.version == "synthrooms/3"
        if self.gravity is None:
            object.__setattr__(self, "gravity", "legacy" if legacy else "none")
        allowed = ("legacy",) if legacy else ("none", "noisy")
        if self.gravity not in allowed:
            raise ValueError(f"gravity must be one of {list(allowed)} for {self.version}, got {self.gravity!r}")
        if self.kinect is None:
            object.__setattr__(self, "kinect", KinectModel.for_version(self.version))
        if self.width < 16 or self.height < 12 or self.width * 3 != self.height * 4:
            raise ValueError(f"image size must be 4:3 and at least 16x12 (e.g. 640x480, 160x120), "
                             f"got {self.width}x{self.height}")

    @property
    def camera(self) -> Camera:
        return NYU_CAMERA if self.width == 640 else NYU_CAMERA.scaled(self.width / 640.0)

    @property
    def preset(self) -> dict:
        return PRESETS[self.version][self.difficulty]

    @property
    def clutter_level(self) -> float:
        return self.preset["clutter"] if self.clutter is None else float(self.clutter)


@dataclass
class SynthScene:
    """One generated image with its complete ground truth.

    Attributes
    ----------
    frame : Frame — rgb, filled depth, raw depth, categories (labels),
        instances (object id + 1, 0 = layout/none)
    gt : SceneModel — the complete 3D ground truth, camera frame
    depth_clean : (H, W) float32, exact render of ``gt`` (0 = opening/none)
    categories : (H, W) int16, ids into ``library.CATEGORIES``
    layout : (H, W) int16, GT layout labels with objects removed (0 = opening)
    split : "train" | "test"
    attrs : dict, JSON-able description (scene type, room shape, pose, …);
        ``attrs["support"][k]`` is the id of the object GT object ``k`` stands
        on, -1 for the floor, -2 for a wall it hangs on.

    Notes
    -----
    GT objects are the placed objects seen in the image plus whatever
    supports them. Wall labels follow :func:`scenelib.synth.pose.wall_label`
    (the inward normal in the camera's yaw frame: facing the camera within
    45° = front, pointing to the camera's right = left wall, else right).
    What is seen through openings (corridors behind doors, scenery behind
    windows, shelving recesses) is sensor-only backdrop: it is in the RGB
    and the observed depth but not in ``gt`` (so ``depth_clean`` is 0 there
    and the categories are 0), like NYU's annotations.
    """

    frame: Frame
    gt: SceneModel
    depth_clean: np.ndarray
    categories: np.ndarray
    layout: np.ndarray
    split: str
    attrs: dict

    def extra(self) -> dict[str, np.ndarray]:
        """Arrays stored beside the frame (``write_image(..., extra=)``)."""
        return {"depth_clean": self.depth_clean, "categories": self.categories, "layout": self.layout}


def image_id_of(index: int) -> str:
    return f"{int(index):06d}"


def labelled_pieces(placed: list[Placed]) -> list[Placed]:
    """The placed objects as NYU's annotators label them: a shape whose parts carry other
    categories (``ObjectShape.labelled_pieces``) becomes one placed object per category, in the
    same pose, the piece of its own category first and still the support of what stands on it.
    A piece that does not reach down to the object's bottom (a worktop) stands on one that does
    (the base cabinets)."""
    out: list[Placed] = []
    first: list[int] = []          # placed index -> index of its first piece in ``out``
    on_piece: dict[int, int] = {}  # piece -> the piece it stands on
    for p in placed:
        first.append(len(out))
        pieces = p.shape.labelled_pieces()
        bottom = p.shape.lo[1] + 1e-9
        base = first[-1] + next(j for j, sh in enumerate(pieces) if sh.lo[1] <= bottom)
        for shape in pieces:
            if shape.lo[1] > bottom:
                on_piece[len(out)] = base
            out.append(replace(p, shape=shape, boxes=p.boxes[p.shape.parts_of(shape.category)]))
    for k, q in enumerate(out):
        if k in on_piece:
            q.support, q.role = on_piece[k], "on"
        elif q.support >= 0:
            q.support = first[q.support]
    return out


def split_of(index: int, train_fraction: float = 0.55) -> str:
    """Train/test split of image ``index`` by a hash of the index (seed independent)."""
    h = hashlib.sha256(f"synthrooms-split:{int(index)}".encode()).digest()
    u = int.from_bytes(h[:8], "big") / 2.0 ** 64
    return "train" if u < train_fraction else "test"


def _streams(seed: int, index: int) -> dict[str, np.random.Generator]:
    ss = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(index)])
    return {k: np.random.default_rng(c) for k, c in zip(_STREAMS, ss.spawn(len(_STREAMS)))}


def _surface_material(kind: str, rng: np.random.Generator) -> tuple[np.ndarray, int]:
    if kind == "wall":
        pal = np.array([(236, 232, 222), (225, 220, 205), (210, 215, 220), (240, 238, 235),
                        (220, 205, 180), (190, 205, 190), (200, 190, 200), (245, 240, 225)]) / 255
        return pal[rng.integers(len(pal))] * rng.uniform(0.9, 1.03, 3), TEX["plain"]
    if kind == "ceiling":
        return np.array([0.93, 0.93, 0.92]) * rng.uniform(0.95, 1.02), TEX["plain"]
    k = rng.choice([10, 11, 12])
    if k == 10:
        pal = np.array([(160, 115, 75), (190, 150, 105), (120, 80, 50), (200, 170, 130)]) / 255
    elif k == 11:
        pal = np.array([(210, 205, 195), (180, 170, 160), (150, 150, 150), (230, 225, 215)]) / 255
    else:
        pal = np.array([(140, 120, 100), (110, 110, 120), (160, 140, 120), (90, 80, 70), (150, 60, 60)]) / 255
    return pal[rng.integers(len(pal))] * rng.uniform(0.92, 1.05, 3), int(k)


def noisy_gravity(up: np.ndarray, rng: np.random.Generator, error_deg: tuple[float, float] = (1.0, 3.0)) -> np.ndarray:
    """An accelerometer-like reading of ``up``: tilted by 1-3° about a random axis normal to it."""
    up = np.asarray(up, float) / np.linalg.norm(up)
    a = rng.standard_normal(3)
    a -= (a @ up) * up
    a /= np.linalg.norm(a)
    t = np.radians(rng.uniform(*error_deg))
    return np.cos(t) * up + np.sin(t) * np.cross(a, up)


def generate_scene(seed: int, index: int, cfg: SynthConfig = SynthConfig()) -> SynthScene:
    """Generate SynthRooms image ``index`` of the benchmark with ``seed``.

    Parameters
    ----------
    seed : int, benchmark seed
    index : int, image index (its split is :func:`split_of`)
    cfg : SynthConfig

    Returns
    -------
    SynthScene
    """
    if int(index) < 0:
        raise ValueError(f"scene index must be >= 0, got {index}")
    rs = _streams(seed, index)
    cam = cfg.camera
    split = split_of(index, cfg.train_fraction)
    image_id = image_id_of(index)
    preset = cfg.preset
    v4 = cfg.version != "synthrooms/3"

    # -- room ----------------------------------------------------------------
    st_rng = rs["style"]
    types = list(SCENE_TYPES)
    scene_type = str(st_rng.choice(types, p=np.array([SCENE_TYPES[t] for t in types])))
    shapes = list(_SHAPE_P)
    shape = str(st_rng.choice(shapes, p=list(_SHAPE_P.values())))
    (w0, w1), (d0, d1) = _ROOM_SIZE[scene_type]
    size = (st_rng.uniform(w0, w1), st_rng.uniform(d0, d1))
    room_h = st_rng.uniform(*preset.get("ceiling", (2.4, 3.2)))
    rr = rs["room"]
    room = make_room(rr, shape=shape, size=size, height=room_h,
                     windows=int(rr.integers(0, 3)), doors=int(rr.integers(0, 2) + (rr.random() < 0.3)),
                     shelves=int(rr.random() < 0.2), soffit_prob=0.3,
                     jogs=int(rr.poisson(preset["jogs"])) if "jogs" in preset else 0)

    # -- camera ----------------------------------------------------------------
    R_wc, c, pose = sample_pose(room, rs["pose"], view_range=tuple(preset["view_range"]),
                                height=tuple(preset.get("height", (1.0, 1.8))),
                                near_wall=float(preset.get("near_wall", 0.0)))

    def world_to_cam(p: np.ndarray) -> np.ndarray:
        return (np.asarray(p, float) - c) @ R_wc

    def visible(pts: np.ndarray) -> np.ndarray:
        q = world_to_cam(pts)
        uv = cam.project(q)
        return (q[:, 2] > 0.6) & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)

    def floor_sampler(rng: np.random.Generator, n: int) -> np.ndarray:
        uv = rng.uniform([0, 0], [cam.width, cam.height], (4 * n, 2))
        d = np.column_stack([(uv[:, 0] - cam.cx) / cam.fx, (uv[:, 1] - cam.cy) / cam.fy, np.ones(len(uv))]) @ R_wc.T
        ok = d[:, 1] < -1e-3
        t = -c[1] / d[ok, 1]
        xz = c[[0, 2]] + t[:, None] * d[ok][:, [0, 2]]
        xz = xz[room.inside(xz[:, 0], xz[:, 1], margin=0.1)]
        return xz[:n] if len(xz) else rng.uniform(room.outline.min(0), room.outline.max(0), (n, 2))

    # the photographer's space, and a clear near field: hand-held shots keep ~0.9 m to the nearest thing
    near = np.array([[u, v, 1.0] for u in (-cam.cx / cam.fx, (cam.width - cam.cx) / cam.fx)
                     for v in (-cam.cy / cam.fy, (cam.height - cam.cy) / cam.fy)]) * preset["near_clear"]
    near = np.vstack([np.zeros((1, 3)), near]) @ R_wc.T + c
    obstacle = np.array([[[c[0] - 0.3, 0.0, c[2] - 0.3], [c[0] + 0.3, room_h, c[2] + 0.3]],
                         [near.min(0), near.max(0)]])
    placed = furnish(room, scene_type, rs["furniture"], clutter=cfg.clutter_level, visible=visible,
                     focus=preset["focus"], obstacles=obstacle, floor_sampler=floor_sampler,
                     camera_xz=c[[0, 2]], middle=preset.get("middle", 2.0),
                     style=FurnishStyle.from_preset(preset) if v4 else FurnishStyle(),
                     camera_yaw=np.deg2rad(pose["yaw_deg"]) if v4 else None)
    if VERSIONS.index(cfg.version) >= VERSIONS.index("synthrooms/9"):
        placed = labelled_pieces(placed)

    # -- camera-frame geometry ---------------------------------------------------
    T_cw = np.eye(4)
    T_cw[:3, :3] = R_wc.T
    T_cw[:3, 3] = -R_wc.T @ c
    yaw = np.deg2rad(pose["yaw_deg"])
    layouts = []
    mat_rng = rs["rgb"]
    lay_mats = []
    wall_mat = _surface_material("wall", mat_rng)
    for i, s in enumerate(room.surfaces()):
        n_cam = R_wc.T @ s["normal"]
        poly = world_to_cam(s["polygon"])
        label = {"floor": 1, "ceiling": 2}.get(s["kind"]) or wall_label(s["normal"], yaw)
        layouts.append(LayoutSurface(label=label, plane=np.r_[n_cam, -n_cam @ poly[0]], polygon=poly,
                                     holes=[world_to_cam(h) for h in s["holes"]], id=i))
        if s["kind"] == "wall":
            m = wall_mat if mat_rng.random() < 0.85 else _surface_material("wall", mat_rng)
        else:
            m = _surface_material(s["kind"], mat_rng)
        lay_mats.append((s["kind"], m))
    # synthrooms/7: nothing seen through a door or window stands inside the room (L-shapes)
    outside = VERSIONS.index(cfg.version) >= VERSIONS.index("synthrooms/7")
    backdrops = [(world_to_cam(v), f) for v, f in room.backdrops(rs["room"], outside=outside)]

    obj_meshes = []
    for p in placed:
        T = T_cw @ p.transform()
        obj_meshes.append((p.shape.vertices @ T[:3, :3].T + T[:3, 3], p.shape.faces))
    lay_meshes = [triangulate_surface(s) for s in layouts]
    meshes = lay_meshes + obj_meshes + backdrops
    hits, rscene = cast(meshes, cam)
    nL, nO = len(lay_meshes), len(obj_meshes)

    # keep the objects that are seen (as NYU annotates visible objects) and their supports
    seen = set(int(k) for k in np.unique(hits.mesh[(hits.mesh >= nL) & (hits.mesh < nL + nO)]) - nL)
    for k in list(seen):  # and whatever supports them, so support relations stay in the GT
        while placed[k].support >= 0:
            k = placed[k].support
            seen.add(k)
    keep = sorted(seen)
    new_id = {k: j for j, k in enumerate(keep)}
    objects = []
    for k in keep:
        p = placed[k]
        objects.append(SceneObject(vertices=p.shape.vertices, faces=p.shape.faces,
                                   object_to_camera=T_cw @ p.transform(), category=p.category,
                                   exemplar=f"{cfg.prefix}/{split}/{image_id}/{new_id[k]}", id=new_id[k]))
    gt = SceneModel(camera=cam, room_from_camera=R_wc, layouts=layouts, objects=objects)

    # -- RGB -------------------------------------------------------------------------
    H, W = cam.shape
    hit = hits.mesh >= 0
    albedo = np.zeros((H, W, 3))
    glossy = np.zeros((H, W))
    lum_ir = np.ones((H, W))
    pts = hits.points.reshape(-1, 3).astype(np.float64)
    mesh_flat = hits.mesh.ravel()
    prim_flat = hits.prim.ravel()
    alb = albedo.reshape(-1, 3)
    gl = glossy.ravel()
    ir = lum_ir.ravel()
    for k in np.unique(mesh_flat[mesh_flat >= 0]):
        sel = np.flatnonzero(mesh_flat == k)
        if k < nL:
            kind, (rgb, tex) = lay_mats[k]
            q = (pts[sel] @ R_wc.T) + c  # world coordinates
            kinds = np.full(len(sel), tex)
            base = np.broadcast_to(rgb, (len(sel), 3))
            tseed = np.full(len(sel), int(k) + 17)
        elif k < nL + nO:
            p = placed[k - nL]
            part = p.shape.face_part[prim_flat[sel]]
            mat = p.shape.part_material[part]
            base = p.shape.palette[mat]
            kinds = p.shape.palette_tex[mat]
            Tinv = np.linalg.inv(T_cw @ p.transform())
            q = pts[sel] @ Tinv[:3, :3].T + Tinv[:3, 3]
            tseed = np.full(len(sel), int(k) * 7 + 3)
            gl[sel] = np.isin(kinds, [TEX["glossy"], TEX["metal"], TEX["screen"]]) * 1.0
            ir[sel] = np.where(kinds == TEX["screen"], -1.0, base @ [0.3, 0.59, 0.11])
        else:
            q = pts[sel] @ R_wc.T + c
            kinds = np.zeros(len(sel), int)
            base = np.broadcast_to(np.array([0.55, 0.55, 0.5]) * (0.7 + 0.3 * ((k * 37) % 7) / 7), (len(sel), 3))
            tseed = np.full(len(sel), 99)
        m = texture(np.asarray(kinds), q, tseed)
        alb[sel] = np.clip(base * m, 0, 1)
        if k < nL:
            ir[sel] = (base @ [0.3, 0.59, 0.11]).mean() if np.ndim(base) else 0.7
    lights_w = []
    cx, cz = room.outline.mean(0)
    for j in range(1 + int(mat_rng.random() < 0.5)):
        for _ in range(20):
            lx, lz = mat_rng.uniform(room.outline.min(0), room.outline.max(0))
            if room.inside(lx, lz, margin=0.4):
                break
        lights_w.append((np.array([lx, room_h - 0.08, lz]), mat_rng.uniform(0.8, 1.6) * (1.0 if j == 0 else 0.5)))
    lights = [(world_to_cam(p[None])[0], pw) for p, pw in lights_w]
    shadows = [occluded(rscene, hits.points, L, hit) if j == 0 else np.zeros_like(hit)
               for j, (L, _) in enumerate(lights)]
    rgb = shade_rgb(albedo, hits.normal, hits.points, hit, glossy, lights, shadows, mat_rng,
                    ambient=float(mat_rng.uniform(0.25, 0.45)))

    # -- depth ---------------------------------------------------------------------
    dr = rs["depth"]
    projector = np.array([cfg.kinect.baseline, 0.0, 0.0])
    proj_shadow = occluded(rscene, hits.points, projector, hit)
    # the sensor's disparity calibration error (synthrooms/8's Kinect has one; its own stream:
    # every other draw is the same without it)
    calib, calib_terms = None, None
    if cfg.kinect.offset_sd > 0 or cfg.kinect.distortion_sd > 0:
        calib, calib_terms = calibration_field(rs["calibration"], hits.depth.shape, cfg.kinect)
    raw = kinect_depth(hits.depth, hits.normal, lum_ir, proj_shadow, cam, dr, cfg.kinect, calibration=calib)
    # NYU's colourisation fill follows colour edges, which are the surfaces' outlines
    filled = fill_depth(raw, guide=hits.mesh if v4 else None)

    # -- ground-truth maps ------------------------------------------------------------
    r = render(gt)
    lay_only = render(gt, what="layout")
    cat_table = np.array([CATEGORY_ID[o.category] for o in objects] + [0], np.int16)
    categories = np.zeros((H, W), np.int16)
    on_obj = r.instance >= 0
    categories[on_obj] = cat_table[r.instance[on_obj]]
    struct = np.array([0, CATEGORY_ID["floor"], CATEGORY_ID["ceiling"], CATEGORY_ID["wall"],
                       CATEGORY_ID["wall"], CATEGORY_ID["wall"]], np.int16)
    on_lay = r.layout > 0
    categories[on_lay] = struct[r.layout[on_lay]]
    instances = (r.instance + 1).astype(np.int32)
    up = R_wc.T @ np.array([0.0, 1.0, 0.0])
    gravity = None
    if cfg.gravity == "legacy":
        g = up + rs["pose"].normal(0, 0.008, 3)
        gravity = g / np.linalg.norm(g)
    elif cfg.gravity == "noisy":
        gravity = noisy_gravity(up, rs["pose"])
    frame = Frame(rgb=rgb, depth=filled, camera=cam, depth_raw=raw, labels=categories.astype(np.int32),
                  instances=instances, image_id=image_id, gravity=gravity)
    attrs = {"generator": cfg.version, "seed": int(seed), "index": int(index),
             "scene_type": scene_type, "room_shape": shape, "room_size": [float(size[0]), float(size[1])],
             "ceiling_height": float(room_h), "difficulty": cfg.difficulty, "clutter": cfg.clutter_level,
             "pose": pose, "n_objects": len(objects), "n_placed": len(placed),
             "openings": [{"kind": o.kind, "behind": o.behind} for w in room.walls for o in w.openings],
             "soffits": len(room.soffits),
             "placed_categories": sorted({p.category for p in placed}),
             "support": [int(new_id[placed[k].support]) if placed[k].support >= 0
                         else int(placed[k].support) for k in keep]}
    if v4:
        attrs["gravity_mode"] = cfg.gravity
    if calib_terms is not None:
        attrs["disparity_calibration_px"] = calib_terms
    return SynthScene(frame=frame, gt=gt, depth_clean=r.depth, categories=categories,
                      layout=lay_only.layout, split=split, attrs=attrs)
