"""The paper's baselines (§4), each computed from its inputs, never from the answer.

=============  ==========================================================  ===========================
method         what it predicts                                            reads
=============  ==========================================================  ===========================
``sensor``     layout depth = observed depth; free = in front of it        observed depth
``bbox``       occupancy = 3D boxes around GT segments' points (10 %       depth + GT instance map
               outlier rejection), in the room frame it estimates itself
``box_layout`` one cuboid room fitted to the depth points (after Zhang et   observed depth (+ gravity
               al. 2013), in a room frame it estimates from the normals     prior if the frame has one)
``gt_render``  the GT 3D model rendered (segmentation upper bound)          GT scene
``cc_segments`` instances = connected components of the pre-processing's    observed frame + trained
               per-pixel structure-class map (after Gupta et al. 2013's      structure classifier
               semantic map, paper §4.4)
=============  ==========================================================  ===========================

Each registers itself in :mod:`scenelib.evaluation.registry`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import Camera, backproject, estimate_normals
from .evaluation.prediction import Prediction
from .evaluation.registry import MethodInputs, register_method
from .scene import LAYOUT_LABELS, Frame, LayoutSurface, SceneModel, SceneObject

__all__ = ["BaselineConfig", "RoomFrameEstimate", "estimate_room_frame", "fit_box_layout",
           "segment_boxes", "class_map_segments", "sensor", "bbox", "box_layout", "gt_render", "cc_segments"]


@dataclass(frozen=True)
class BaselineConfig:
    """Tunables of the baselines.

    Attributes
    ----------
    outlier_fraction : float, fraction of a segment's points farthest from
        its median dropped before the box is fitted (paper: 10 %)
    up_angle_deg : float, normals within this angle of ±up vote for "up"
    wall_angle_deg : float, normals within this angle of horizontal vote for walls
    axis_angle_deg : float, a point supports a box face if its normal is within
        this angle of the face's inward normal
    bin_m : float, histogram bin of the face offsets, metres
    support : float, a face is the farthest bin holding ≥ this fraction of the
        fullest bin's points (objects lie in front of the walls)
    min_points : int, fewest supporting points for a face (else a percentile
        of all points is used)
    max_beyond : float, a candidate face with more than this fraction of all
        points behind it is an object's face, not the room's
    bound_percentile : float, an unsupported face bounds this percentile of
        the points along its axis
    max_normal_pixels : int, normals are estimated on a strided depth map with
        at most this many pixels (speed)
    """

    outlier_fraction: float = 0.10
    up_angle_deg: float = 30.0
    wall_angle_deg: float = 20.0
    axis_angle_deg: float = 30.0
    bin_m: float = 0.05
    support: float = 0.2
    min_points: int = 30
    max_beyond: float = 0.10
    bound_percentile: float = 99.5
    max_normal_pixels: int = 80_000


@dataclass
class RoomFrameEstimate:
    """``room_from_camera`` (3, 3) (rows: room x, y = up, z in camera coords) and support counts."""

    room_from_camera: np.ndarray
    n_up: int
    n_wall: int

    @property
    def found(self) -> bool:
        return self.n_up > 0 and self.n_wall > 0


def _strided(depth: np.ndarray, camera: Camera, max_pixels: int) -> tuple[np.ndarray, Camera]:
    s = int(np.ceil(np.sqrt(depth.size / max_pixels))) if depth.size > max_pixels else 1
    if s == 1:
        return depth, camera
    d = np.ascontiguousarray(depth[::s, ::s])
    cam = Camera(d.shape[1], d.shape[0], camera.fx / s, camera.fy / s, camera.cx / s, camera.cy / s)
    return d, cam


def estimate_room_frame(depth: np.ndarray, camera: Camera, *, gravity: np.ndarray | None = None,
                        normals: np.ndarray | None = None, use_preprocess: bool = True,
                        cfg: BaselineConfig = BaselineConfig()) -> RoomFrameEstimate:
    """A Manhattan room frame from depth normals, for the baselines.

    Uses the pre-processing stage's :func:`scenelib.preprocess.manhattan_frame`
    (seeded, deterministic) when it is available and finds a frame, else the
    small estimator below (``use_preprocess=False`` forces the latter).
    Either way the room axes are then renamed so that y is up and z is the
    wall direction nearest the camera's forward view (x = y × z).

    The small estimator: "up" is the dominant normal direction near the prior (``gravity`` or the
    camera's −y), refined by the principal axis of the normals within
    ``up_angle_deg`` of it; the wall directions are the 4-fold circular mean
    of the horizontal normals' azimuths. Room z is the wall direction nearest
    the camera's forward view, x = y × z (det +1).

    Parameters
    ----------
    depth : (H, W) float, metres, 0 = missing
    camera : Camera
    gravity : (3,) float, optional, "up" prior in the camera frame
    normals : (H, W, 3) float, optional, precomputed camera-frame normals

    Returns
    -------
    RoomFrameEstimate
        With ``found`` False (and the prior's frame) if no normal supports it.
    """
    depth = np.asanyarray(depth, np.float32)
    if depth.shape != camera.shape:
        raise ValueError(f"depth must be {camera.shape} like the camera, got {depth.shape}")
    if normals is None:
        d, cam = _strided(depth, camera, cfg.max_normal_pixels)
        normals = estimate_normals(d, cam)
    N = np.asarray(normals, np.float64).reshape(-1, 3)
    N = N[np.linalg.norm(N, axis=1) > 0.5]
    up0 = np.array([0.0, -1.0, 0.0]) if gravity is None else np.asarray(gravity, float).reshape(3)
    up0 = up0 / np.linalg.norm(up0)
    if use_preprocess:
        est = _preprocess_frame(N, gravity, up0)
        if est is not None:
            return est
    up = up0.copy()
    n_up = 0
    for cos_t in np.cos(np.radians(cfg.up_angle_deg * np.array([1.0, 0.5, 0.25, 0.125]))):  # mean shift to the mode
        sel = np.abs(N @ up) > cos_t
        if np.count_nonzero(sel) < 3:
            break
        w, v = np.linalg.eigh(N[sel].T @ N[sel])
        up = v[:, -1] * np.sign(v[:, -1] @ up0 or 1.0)
        n_up = int(np.count_nonzero(sel))
    fwd = np.array([0.0, 0.0, 1.0]) - up[2] * up
    if np.linalg.norm(fwd) < 1e-6:
        fwd = np.array([1.0, 0.0, 0.0]) - up[0] * up
    e1 = fwd / np.linalg.norm(fwd)
    e2 = np.cross(up, e1)
    horiz = np.abs(N @ up) < np.sin(np.radians(cfg.wall_angle_deg))
    theta0, n_wall = 0.0, 0
    if np.count_nonzero(horiz) >= 3:
        h = N[horiz]
        th = np.arctan2(h @ e2, h @ e1)
        theta0 = np.angle(np.exp(4j * th).sum()) / 4.0
        for _ in range(3):  # refine on the normals within 15° of one of the 4 directions
            dev = np.angle(np.exp(4j * (th - theta0))) / 4.0
            near = np.abs(dev) < np.radians(15 if _ == 0 else 5)
            if not near.any():
                break
            theta0 += float(np.mean(dev[near]))
            n_wall = int(np.count_nonzero(near))
    a = np.cos(theta0) * e1 + np.sin(theta0) * e2
    return RoomFrameEstimate(_name_room_axes(up, a), n_up, n_wall)


def _name_room_axes(up: np.ndarray, wall: np.ndarray) -> np.ndarray:
    """Room rotation with rows (x, y = up, z): z the wall axis nearest the view, x = y × z."""
    up = up / np.linalg.norm(up)
    fwd = np.array([0.0, 0.0, 1.0]) - up[2] * up
    if np.linalg.norm(fwd) < 1e-6:
        fwd = np.array([1.0, 0.0, 0.0]) - up[0] * up
    a = wall - (wall @ up) * up
    a /= np.linalg.norm(a)
    b = np.cross(up, a)
    z = max([a, -a, b, -b], key=lambda c: c @ fwd)
    R = np.stack([np.cross(up, z), up, z])
    u, _, vt = np.linalg.svd(R)
    return u @ vt


def _preprocess_frame(N: np.ndarray, gravity, up0: np.ndarray) -> RoomFrameEstimate | None:
    """The pre-processing stage's Manhattan frame, renamed for the baselines; None if unavailable."""
    try:
        from .preprocess import manhattan_frame
    except ImportError:
        return None
    mf = manhattan_frame(N, gravity=gravity, rng=0)
    if not mf.found:
        return None
    axes = np.asarray(mf.R_room, float)  # rows: the three room axes in camera coordinates
    k = int(np.argmax(np.abs(axes @ up0)))
    up = axes[k] * np.sign(axes[k] @ up0)
    wall = axes[(k + 1) % 3]
    cos_t = np.cos(np.radians(20))
    n_up = int(np.count_nonzero(np.abs(N @ up) > cos_t))
    n_wall = int(np.count_nonzero(np.abs(N @ wall) > cos_t) + np.count_nonzero(np.abs(N @ np.cross(up, wall)) > cos_t))
    return RoomFrameEstimate(_name_room_axes(up, wall), n_up, n_wall)


def _face_offset(coord: np.ndarray, aligned: np.ndarray, cfg: BaselineConfig) -> float | None:
    """Offset of a box face: the farthest well-supported plane along one direction.

    ``coord`` : signed distances of all points along the face's outward axis;
    ``aligned`` : which points have a normal facing the camera along it.
    """
    c = coord[aligned & (coord > 0)]
    pos = coord[coord > 0]
    if len(c) >= cfg.min_points:
        edges = np.arange(0.0, c.max() + 2 * cfg.bin_m, cfg.bin_m)
        hist, edges = np.histogram(c, edges)
        thr = max(cfg.min_points, cfg.support * hist.max())
        k = int(np.flatnonzero(hist >= thr).max()) if (hist >= thr).any() else int(np.argmax(hist))
        near = np.abs(c - 0.5 * (edges[k] + edges[k + 1])) <= cfg.bin_m
        off = float(np.median(c[near]))
        # a room face bounds the observed points (windows aside): else it is an object's face
        if np.count_nonzero(pos > off + 2 * cfg.bin_m) <= cfg.max_beyond * len(coord):
            return off
    if len(pos) >= cfg.min_points:
        return float(np.percentile(pos, cfg.bound_percentile))
    return None


def _box_surfaces(lo: np.ndarray, hi: np.ndarray, R: np.ndarray, present: dict) -> list[LayoutSurface]:
    """Layout surfaces (camera frame) of the room box [lo, hi] (room frame), labelled for the view."""
    fwd = R @ np.array([0.0, 0.0, 1.0])
    right = R @ np.array([1.0, 0.0, 0.0])
    fwd[1] = right[1] = 0.0
    fwd /= max(np.linalg.norm(fwd), 1e-12)
    right /= max(np.linalg.norm(right), 1e-12)
    out = []
    for axis in range(3):
        for side in (0, 1):
            if not present.get((axis, side), True):
                continue
            n_room = np.zeros(3)
            n_room[axis] = 1.0 if side == 0 else -1.0  # inward
            off = (lo if side == 0 else hi)[axis]
            if axis == 1:
                label = LAYOUT_LABELS["floor"] if side == 0 else LAYOUT_LABELS["ceiling"]
            else:
                f = n_room @ fwd
                if f > np.cos(np.radians(45)):
                    continue  # behind the camera: not a visible layout surface
                if f < -np.cos(np.radians(45)):
                    label = LAYOUT_LABELS["front_wall"]
                else:
                    label = LAYOUT_LABELS["left_wall"] if n_room @ right > 0 else LAYOUT_LABELS["right_wall"]
            u, v = [a for a in range(3) if a != axis]
            corners = []
            for cu, cv in ((lo[u], lo[v]), (hi[u], lo[v]), (hi[u], hi[v]), (lo[u], hi[v])):
                p = np.zeros(3)
                p[axis], p[u], p[v] = off, cu, cv
                corners.append(p)
            poly_cam = np.array(corners) @ R  # p_cam = Rᵀ p_room
            n_cam = R.T @ n_room
            d = -float(n_cam @ poly_cam[0])
            out.append(LayoutSurface(label, np.r_[n_cam, d], poly_cam, id=len(out)))
    return out


def fit_box_layout(depth: np.ndarray, camera: Camera, *, gravity: np.ndarray | None = None,
                   cfg: BaselineConfig = BaselineConfig()) -> SceneModel:
    """A single cuboid room fitted to the observed depth (after Zhang et al. 2013).

    The room frame comes from :func:`estimate_room_frame`; each of the six
    faces is placed at the farthest plane along its axis with enough points
    whose normals face the camera (objects stand in front of walls), else at
    the 99th percentile of all points. Faces never observed (typically behind
    the camera) bound the box but are not returned as surfaces.

    Returns
    -------
    SceneModel
        Layout surfaces only (camera frame) and the estimated ``R_room``;
        no surfaces if the depth has too few points (a legal "nothing found").

    References
    ----------
    Zhang, Kohli et al., "Estimating the 3D layout of indoor scenes and its
    clutter from depth sensors", ICCV 2013 (the paper's layout baseline).
    """
    depth = np.asanyarray(depth, np.float32)
    if depth.shape != camera.shape:
        raise ValueError(f"depth must be {camera.shape} like the camera, got {depth.shape}")
    d, cam = _strided(depth, camera, cfg.max_normal_pixels)
    normals = estimate_normals(d, cam)
    est = estimate_room_frame(d, cam, gravity=gravity, normals=normals, cfg=cfg)
    R = est.room_from_camera
    ok = (d > 0) & (np.linalg.norm(normals, axis=-1) > 0.5)
    if np.count_nonzero(ok) < cfg.min_points:
        return SceneModel(camera, R, [], [])
    P = backproject(d, cam)[ok].astype(np.float64) @ R.T
    N = normals[ok].astype(np.float64) @ R.T
    cos_a = np.cos(np.radians(cfg.axis_angle_deg))
    lo, hi = np.zeros(3), np.zeros(3)
    present = {}
    default = 0.5
    for axis in range(3):
        for side, sgn in ((0, -1.0), (1, 1.0)):
            # a face on the +axis side has an inward normal pointing −axis, towards the camera
            off = _face_offset(sgn * P[:, axis], -sgn * N[:, axis] > cos_a, cfg)
            present[(axis, side)] = off is not None
            off = default if off is None else max(off, 0.05)
            if side == 0:
                lo[axis] = -off
            else:
                hi[axis] = off
    return SceneModel(camera, R, _box_surfaces(lo, hi, R, present), [])


def segment_boxes(depth: np.ndarray, instances: np.ndarray, camera: Camera, room_from_camera: np.ndarray, *,
                  outlier_fraction: float = 0.10) -> list[SceneObject]:
    """Room-aligned 3D boxes around each segment's observed points.

    Parameters
    ----------
    depth : (H, W) float, metres
    instances : (H, W) int, segment ids (0 = none); the box of segment k gets id k − 1
    camera : Camera
    room_from_camera : (3, 3) float, the frame the boxes are aligned with
    outlier_fraction : float, the fraction of points farthest from the
        segment's median dropped first (paper: 10 %)

    Returns
    -------
    boxes : list of SceneObject, vertices in the camera frame (identity pose)
    """
    import trimesh

    depth = np.asanyarray(depth, np.float32)
    inst = np.asanyarray(instances)
    if depth.shape != camera.shape or inst.shape != camera.shape:
        raise ValueError(f"depth and instances must be {camera.shape}, got {depth.shape} and {inst.shape}")
    R = np.asarray(room_from_camera, float)
    pts = backproject(depth, camera)
    unit = trimesh.creation.box([1.0, 1.0, 1.0])
    out = []
    for k in np.unique(inst[inst > 0]):
        sel = (inst == k) & (depth > 0)
        p = pts[sel].astype(np.float64) @ R.T
        if len(p) < 4:
            continue
        if outlier_fraction > 0 and len(p) >= 10:
            dist = np.linalg.norm(p - np.median(p, axis=0), axis=1)
            keep = int(np.ceil(len(p) * (1 - outlier_fraction)))
            p = p[np.argsort(dist, kind="stable")[:keep]]
        lo, hi = p.min(0), p.max(0)
        v_room = (unit.vertices + 0.5) * (hi - lo) + lo
        out.append(SceneObject(v_room @ R, unit.faces, np.eye(4), "bbox", id=int(k) - 1, source_region=int(k)))
    return out


def class_map_segments(classes: np.ndarray, *, connectivity: int = 1, none: int = -1) -> np.ndarray:
    """Instance map of the connected components of a per-pixel class map.

    Parameters
    ----------
    classes : (H, W) int, a class per pixel; ``none`` = unlabelled (never part
        of a segment)
    connectivity : 1 (4-neighbours) or 2 (8-neighbours)

    Returns
    -------
    (H, W) int64, segment ids 0..n-1 (each a 4- / 8-connected set of pixels of
    one class), ``-1`` where ``classes == none``.
    """
    from skimage.measure import label

    c = np.asarray(classes)
    if c.ndim != 2 or not np.issubdtype(c.dtype, np.integer):
        raise ValueError(f"classes must be an (H, W) integer class map, got {c.shape} {c.dtype}")
    if connectivity not in (1, 2):
        raise ValueError(f"connectivity must be 1 or 2, got {connectivity}")
    # skimage labels connected pixels of equal value; shift so that ``none`` is its background 0
    shifted = np.where(c == none, 0, c.astype(np.int64) - int(c.min()) + 1)
    return label(shifted, background=0, connectivity=connectivity).astype(np.int64) - 1


def structure_class_map(pre) -> np.ndarray:
    """(H, W) int64 most likely structure class per pixel (index into
    :data:`scenelib.preprocess.STRUCTURE_CLASSES`), -1 where the class
    probabilities are undefined."""
    probs = np.asarray(pre.class_probs(full=True), np.float64)
    ok = np.isfinite(probs).all(-1)
    return np.where(ok, np.argmax(np.where(np.isfinite(probs), probs, -1.0), axis=-1), -1).astype(np.int64)


def cc_segments_prediction(pre) -> Prediction:
    """The ``cc_segments`` prediction from a pre-processing result (segmentation family only)."""
    if not np.isfinite(pre.sp_probs).any():
        raise ValueError("cc_segments needs structure-class probabilities: pre-process with trained models")
    inst = class_map_segments(structure_class_map(pre))
    return Prediction("cc_segments", instances=inst, room_from_camera=pre.R_room,
                      families=frozenset({"segmentation"}), info={"segments": int(inst.max()) + 1})


# -- registered methods ---------------------------------------------------------

@register_method("sensor", description="observed depth as layout depth; free space in front of it")
def sensor(inputs: MethodInputs) -> Prediction:
    """Layout depth = observed depth; freespace = what lies in front of it."""
    d = inputs.frame.depth
    return Prediction("sensor", layout_depth=d, free_depth=d, families=frozenset({"layout_depth", "freespace"}))


@register_method("bbox", needs=("gt_segments",), description="3D boxes around GT segments' points")
def bbox(inputs: MethodInputs) -> Prediction:
    """Occupancy from room-aligned boxes around GT segments' points (10 % outlier rejection)."""
    f: Frame = inputs.frame
    cfg = inputs.options.get("config", BaselineConfig())
    R = estimate_room_frame(f.depth, f.camera, gravity=f.gravity, cfg=cfg).room_from_camera
    boxes = segment_boxes(f.depth, f.instances, f.camera, R, outlier_fraction=cfg.outlier_fraction)
    return Prediction("bbox", scene=SceneModel(f.camera, R, [], boxes), families=frozenset({"occupancy"}))


@register_method("box_layout", description="one cuboid room fitted to the depth (Zhang et al.)")
def box_layout(inputs: MethodInputs) -> Prediction:
    """A single cuboid room fitted to the depth points, in its own estimated room frame."""
    f: Frame = inputs.frame
    cfg = inputs.options.get("config", BaselineConfig())
    scene = fit_box_layout(f.depth, f.camera, gravity=f.gravity, cfg=cfg)
    return Prediction.from_scene(scene, "box_layout", layout=True, objects=False)


@register_method("gt_render", needs=("gt_scene",), description="the GT 3D model rendered (upper bound)")
def gt_render(inputs: MethodInputs) -> Prediction:
    """The GT 3D models rendered: the segmentation upper bound ("3D GT")."""
    return Prediction.from_scene(inputs.gt, "gt_render", layout=True, objects=True)


@register_method("cc_segments", needs=("models",),
                 description="connected components of the structure-class map (after Gupta et al.)")
def cc_segments(inputs: MethodInputs) -> Prediction:
    """Instances = connected components of the pre-processing's per-pixel structure classes."""
    from .preprocess import preprocess
    from .training import trained_models_of

    tm = trained_models_of(inputs.models)
    return cc_segments_prediction(preprocess(inputs.frame, tm.preprocess_models, tm.preprocess_cfg))
