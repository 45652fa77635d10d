"""Pre-processing of an RGB-D frame (paper §3.1).

Gives every later stage its per-image inputs:

- the Manhattan frame ``R_room`` (camera → room, y up) from surface normals,
  robust to clutter and missing depth, with the floor height;
- an over-segmentation into superpixels from RGB + depth + normals, their
  adjacency graph and a learned boundary strength per adjacent pair;
- per-superpixel (hence per-pixel) structure-class probabilities
  (floor / wall / ceiling / object), including ``P_object``.

Everything is computed at a reduced *working* resolution (the image
subsampled by ``PreprocessConfig.work_scale``, 160×120 for NYU's 640×480);
per-pixel maps at full resolution are nearest-neighbour look-ups of the
working-resolution superpixels.

References
----------
Guo, Zou, Hoiem, "Predicting Complete 3D Models of Indoor Scenes", §3.1
(pre-processing: over-segmentation with boundary likelihoods, P_object,
major orthogonal scene orientations).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from .camera import Camera, estimate_normals
from .scene import Frame

__all__ = [
    "STRUCTURE_CLASSES",
    "PreprocessConfig",
    "ManhattanFrame",
    "Preprocessed",
    "PreprocessModels",
    "reduce_depth",
    "adaptive_normals",
    "work_camera",
    "manhattan_frame",
    "floor_height",
    "oversegment",
    "adjacency",
    "superpixel_features",
    "pair_features",
    "preprocess_features",
    "preprocess",
    "SP_FEATURE_NAMES",
    "PAIR_FEATURE_NAMES",
]

#: Structure classes of the per-pixel classifier, in column order of ``class_probs``.
STRUCTURE_CLASSES = ("floor", "wall", "ceiling", "object")
#: Level camera: room frame x right, y up, z backwards (towards the viewer).
LEVEL_ROOM_FROM_CAMERA = np.diag([1.0, -1.0, -1.0])
#: Value that stands in for an undefined feature (trees cannot take NaN once exported).
MISSING = -999.0


@dataclass(frozen=True)
class PreprocessConfig:
    """Pre-processing settings.

    Parameters
    ----------
    work_scale : int
        Integer subsampling factor of the working resolution (4: 640×480 → 160×120).
    normal_radii, normal_depths : tuple of int, tuple of float
        Half windows (working pixels) of the PCA normals, growing with depth:
        ``normal_radii[k]`` is used up to ``normal_depths[k]`` metres (the last
        beyond). Kinect depth noise grows with depth², so far walls need a
        wider window for a usable normal.
    mf_inlier_deg : float
        A normal within this angle of a Manhattan axis supports it.
    mf_min_support : float
        Minimum fraction of valid normals supporting the dominant axis, and
        (half of it) the second axis, for a frame to count as found.
    mf_seeds : int
        Random normals tried as axis seeds (mode seeking on the normal sphere).
    mf_max_normals : int
        Normals sub-sampled for the frame search.
    mf_refine_iters : int
        Least-squares (Procrustes) refinement iterations.
    gravity_prior_deg : float
        With an accelerometer prior, candidate up axes further than this from
        it are rejected.
    mf_area_weighted : bool
        Weight each normal by depth² (the surface area its pixel covers) in
        the frame search.
    use_raw_depth : bool
        Use the sensor's raw depth (holes stay missing) rather than the filled
        depth when the frame has one with ≥ 20 % valid pixels: hole filling
        invents depth at edges and far surfaces that the normals and the plane
        scan would trust.
    n_segments, compactness : int, float
        SLIC settings at the working resolution.
    depth_weight, normal_weight : float
        Weights of log-depth and of the normal in the SLIC feature image
        (Lab colour has weight 1 per unit / 10).
    floor_bin : float
        Height histogram bin (m) of the floor search.
    seed : int
        Seed of the frame search's random sampling (combined with the image id).
    """

    work_scale: int = 4
    normal_radii: tuple = (2, 4, 6)
    normal_depths: tuple = (2.5, 4.0)
    mf_inlier_deg: float = 10.0
    mf_min_support: float = 0.08
    mf_seeds: int = 300
    mf_max_normals: int = 6000
    mf_refine_iters: int = 6
    gravity_prior_deg: float = 20.0
    mf_area_weighted: bool = True
    use_raw_depth: bool = True
    n_segments: int = 350
    compactness: float = 4.0
    depth_weight: float = 15.0
    normal_weight: float = 8.0
    floor_bin: float = 0.02
    seed: int = 0


@dataclass
class ManhattanFrame:
    """Result of the Manhattan-frame search.

    Attributes
    ----------
    R_room : (3, 3) float64
        camera → room rotation (rows are the room axes x, y=up, z in camera
        coordinates). When ``found`` is False: the gravity prior's frame if
        one was given, else the level camera ``diag(1, -1, -1)``.
    found : bool
    message : str
        ``"ok"`` or why no frame was found (``"no Manhattan frame found: ..."``).
    support : (3,) float64
        Fraction of valid normals within ``mf_inlier_deg`` of each axis.
    """

    R_room: np.ndarray
    found: bool
    message: str = "ok"
    support: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class PreprocessModels:
    """Trained pre-processing classifiers (see :mod:`scenelib.training`).

    Attributes
    ----------
    boundary : TreeEnsemble — P(boundary) of an adjacent superpixel pair.
    structure : TreeEnsemble — floor / wall / ceiling / object per superpixel.
    """

    boundary: object
    structure: object


# --------------------------------------------------------------------------- resolution
def work_camera(camera: Camera, scale: int) -> Camera:
    """The camera of an image subsampled by the integer ``scale`` (block centres)."""
    h, w = camera.height // scale, camera.width // scale
    return Camera(w, h, camera.fx / scale, camera.fy / scale,
                  (camera.cx + 0.5) / scale - 0.5, (camera.cy + 0.5) / scale - 0.5)


def reduce_depth(depth: np.ndarray, scale: int, *, min_valid: int = 4) -> np.ndarray:
    """Block median of the valid depths of each ``scale``×``scale`` block.

    Parameters
    ----------
    depth : (H, W) float, metres, 0 = missing
    scale : int
    min_valid : int
        Blocks with fewer valid pixels are missing (0) in the result.

    Returns
    -------
    (H // scale, W // scale) float32, metres, 0 = missing
    """
    depth = np.asarray(depth, dtype=np.float32)
    if scale == 1:
        return depth.copy()
    h, w = depth.shape[0] // scale, depth.shape[1] // scale
    blocks = depth[: h * scale, : w * scale].reshape(h, scale, w, scale).transpose(0, 2, 1, 3)
    blocks = blocks.reshape(h, w, scale * scale)
    valid = blocks > 0
    nvalid = valid.sum(-1)
    srt = np.sort(np.where(valid, blocks, np.inf), axis=-1)
    mid = np.clip((nvalid - 1) // 2, 0, scale * scale - 1)
    med = np.take_along_axis(srt, mid[..., None], -1)[..., 0]
    return np.where(nvalid >= min(min_valid, scale * scale), med, 0).astype(np.float32)


def _reduce_rgb(rgb: np.ndarray, scale: int) -> np.ndarray:
    h, w = rgb.shape[0] // scale, rgb.shape[1] // scale
    r = rgb[: h * scale, : w * scale].reshape(h, scale, w, scale, 3).astype(np.float32)
    return r.mean(axis=(1, 3))


# --------------------------------------------------------------------------- Manhattan frame
def _axis_support(normals: np.ndarray, axes: np.ndarray, cos_t: float) -> np.ndarray:
    return (np.abs(normals @ axes.T) > cos_t).mean(axis=0)


def _mode_seek(normals: np.ndarray, seed: np.ndarray, cos_t: float, iters: int = 4) -> tuple[np.ndarray, int]:
    """Axial mean shift of one seed direction on the normal sphere."""
    a = seed / np.linalg.norm(seed)
    count = 0
    for _ in range(iters):
        d = normals @ a
        m = np.abs(d) > cos_t
        count = int(m.sum())
        if count == 0:
            break
        s = (normals[m] * np.sign(d[m])[:, None]).sum(0)
        a = s / max(np.linalg.norm(s), 1e-12)
    return a, count


def _orthonormal_from(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a)
    b = b - (b @ a) * a
    b /= max(np.linalg.norm(b), 1e-12)
    return np.stack([a, b, np.cross(a, b)])


def _refine_axes(normals: np.ndarray, axes: np.ndarray, cos_t: float, iters: int) -> np.ndarray:
    """Least-squares refinement: snap inlier normals to their nearest signed
    axis and solve the orthogonal Procrustes problem, repeatedly."""
    R = axes.copy()
    for _ in range(iters):
        d = normals @ R.T                      # (N, 3) room-frame components
        k = np.argmax(np.abs(d), axis=1)
        best = np.abs(d[np.arange(len(d)), k])
        m = best > cos_t
        if m.sum() < 3:
            break
        target = np.zeros((int(m.sum()), 3))
        target[np.arange(len(target)), k[m]] = np.sign(d[m, k[m]])
        M = target.T @ normals[m]             # Σ a_i n_iᵀ
        U, _, Vt = np.linalg.svd(M)
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
        R = U @ D @ Vt
    return R


def _name_axes(axes: np.ndarray, up_hint: np.ndarray) -> tuple[np.ndarray, int]:
    """Order three orthonormal axes as room (x, y=up, z) from an up hint.

    y is the axis closest to ``up_hint`` (sign towards it); x is the
    remaining axis with the largest camera-x component (sign +x); z = x × y.
    """
    up_hint = up_hint / np.linalg.norm(up_hint)
    iy = int(np.argmax(np.abs(axes @ up_hint)))
    y = axes[iy] * np.sign(axes[iy] @ up_hint)
    rest = [i for i in range(3) if i != iy]
    ix = max(rest, key=lambda i: abs(axes[i][0]))
    x = axes[ix] - (axes[ix] @ y) * y
    x /= np.linalg.norm(x)
    if x[0] < 0:
        x = -x
    return np.stack([x, y, np.cross(x, y)]), iy


def _frame_from_up(up: np.ndarray) -> np.ndarray:
    """A room frame with the given up direction and x nearest the camera x."""
    y = up / np.linalg.norm(up)
    x = np.array([1.0, 0.0, 0.0]) - y[0] * y
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 0.0, 1.0]) - y[2] * y
    x /= np.linalg.norm(x)
    return np.stack([x, y, np.cross(x, y)])


def adaptive_normals(depth: np.ndarray, camera: Camera, *, radii=(2, 4, 6), depths=(2.5, 4.0)) -> np.ndarray:
    """PCA normals whose window grows with depth.

    Parameters
    ----------
    depth : (h, w) float, metres, 0 = missing
    camera : Camera of ``depth``
    radii : half windows in pixels; ``radii[k]`` applies below ``depths[k]``
    depths : increasing depth limits (metres), ``len(radii) - 1`` of them

    Returns
    -------
    (h, w, 3) float32 unit normals towards the camera, camera frame, 0 = undefined
    """
    radii, depths = tuple(int(r) for r in radii), tuple(float(d) for d in depths)
    if len(radii) != len(depths) + 1 or list(depths) != sorted(depths):
        raise ValueError(f"normal radii must be one more than increasing depth limits, got {radii}, {depths}")
    out = estimate_normals(depth, camera, radius=radii[0])
    for r, lo in zip(radii[1:], depths):
        far = depth > lo
        if far.any():
            n = estimate_normals(depth, camera, radius=r)
            out[far] = n[far]
    return out


def manhattan_frame(normals: np.ndarray, *, gravity: np.ndarray | None = None,
                    weights: np.ndarray | None = None,
                    cfg: PreprocessConfig = PreprocessConfig(),
                    rng: np.random.Generator | int | None = None) -> ManhattanFrame:
    """Find the room's three orthogonal directions from surface normals.

    Mode seeking on the normal sphere (axial mean shift from random normal
    seeds) gives the dominant directions; the best near-orthogonal pair,
    scored by how many normals lie within ``mf_inlier_deg`` of any of the
    three axes it spans, is refined by least squares (orthogonal Procrustes
    on the inlier normals snapped to their nearest axis). Gravity is the axis
    closest to the camera's up (−y) or to the accelerometer prior. With one
    dominant direction only: if it is near the up hint it is up (the yaw from
    the camera); otherwise it is a wall's normal (e.g. a storage front filling
    the view), refined on its inliers, and fixes the yaw, up being the hint made
    orthogonal to it.

    Parameters
    ----------
    normals : (..., 3) float, unit or zero (undefined), camera frame
    gravity : (3,) float, optional
        "Up" direction in the camera frame from an accelerometer.
    weights : (...,) float, optional
        Weight of each normal (e.g. depth², the surface area a pixel covers,
        so that large far walls outweigh near clutter); applied by weighted
        resampling of the normals.
    cfg : PreprocessConfig
    rng : numpy Generator or seed

    Returns
    -------
    ManhattanFrame
        ``found=False`` with a "no Manhattan frame found" message when the
        normals show no dominant plane direction (no exception).

    References
    ----------
    Paper §3.1 ("major orthogonal scene orientations", code of Guo & Hoiem 2013).
    """
    rng = np.random.default_rng(rng)
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    if gravity is not None:
        gravity = np.asarray(gravity, dtype=np.float64).reshape(3)
        if not np.isfinite(gravity).all() or np.linalg.norm(gravity) < 1e-9:
            raise ValueError(f"gravity prior must be a finite non-zero (3,) vector, got {gravity}")
        gravity = gravity / np.linalg.norm(gravity)
    up_hint = gravity if gravity is not None else np.array([0.0, -1.0, 0.0])
    fallback = _frame_from_up(gravity) if gravity is not None else LEVEL_ROOM_FROM_CAMERA.copy()
    norm = np.linalg.norm(n, axis=1)
    w = None
    if weights is not None:
        w = np.asarray(weights, dtype=np.float64).reshape(-1)
        if w.shape != norm.shape or not np.isfinite(w).all() or (w < 0).any():
            raise ValueError(f"weights must be ({len(norm)},) finite and ≥ 0, got {w.shape}")
        w = w[norm > 0.5]
    n = n[norm > 0.5] / norm[norm > 0.5, None]
    if len(n) < 50:
        return ManhattanFrame(fallback, False, f"no Manhattan frame found: only {len(n)} valid normals")
    if w is not None and w.sum() > 0:
        # weighted resampling: every count below becomes a weighted count
        n = n[rng.choice(len(n), cfg.mf_max_normals, replace=True, p=w / w.sum())]
    elif len(n) > cfg.mf_max_normals:
        n = n[rng.choice(len(n), cfg.mf_max_normals, replace=False)]
    cos_t = np.cos(np.radians(cfg.mf_inlier_deg))
    sin_t = np.sin(np.radians(cfg.mf_inlier_deg))
    N = len(n)
    # 1. dominant directions by mode seeking from random seeds
    seeds = n[rng.choice(N, min(cfg.mf_seeds, N), replace=False)]
    counts = (np.abs(seeds @ n.T) > cos_t).sum(1)
    order = np.argsort(-counts)
    modes: list[tuple[np.ndarray, int]] = []
    for i in order:
        if counts[i] < cfg.mf_min_support * 0.5 * N:
            break
        if any(abs(seeds[i] @ m) > cos_t for m, _ in modes):
            continue
        a, c = _mode_seek(n, seeds[i], cos_t)
        if not any(abs(a @ m) > cos_t for m, _ in modes):
            modes.append((a, c))
        if len(modes) >= 8:
            break
    if not modes or max(c for _, c in modes) < cfg.mf_min_support * N:
        return ManhattanFrame(fallback, False,
                              "no Manhattan frame found: no dominant plane direction in the normals")
    # 2. best near-orthogonal pair
    best, best_score = None, -1.0
    for i, (a, ca) in enumerate(modes):
        for b, cb in modes[i + 1:]:
            if abs(a @ b) > sin_t * 1.5:
                continue
            axes = _orthonormal_from(a, b) if ca >= cb else _orthonormal_from(b, a)
            if gravity is not None and np.max(np.abs(axes @ gravity)) < np.cos(np.radians(cfg.gravity_prior_deg)):
                continue
            score = float((np.max(np.abs(n @ axes.T), axis=1) > cos_t).mean())
            if score > best_score:
                best, best_score = axes, score
    if best is None:
        # one dominant direction only: up if it is plausibly vertical; otherwise a wall (or a
        # storage front filling the view) whose normal fixes the yaw, with up from the camera
        # (or the prior) made orthogonal to it
        a = modes[0][0]
        if abs(a @ up_hint) >= np.cos(np.radians(45.0)):
            R = _frame_from_up(a * np.sign(a @ up_hint))
            sup = _axis_support(n, R, cos_t)
            return ManhattanFrame(R, True, "ok: wall directions not observed, yaw from the camera", sup)
        for deg in (cfg.mf_inlier_deg, 0.6 * cfg.mf_inlier_deg, 0.4 * cfg.mf_inlier_deg):
            a, _ = _mode_seek(n, a, np.cos(np.radians(deg)), iters=1)
        up = up_hint - (up_hint @ a) * a
        up /= np.linalg.norm(up)
        R, _ = _name_axes(np.stack([a, up, np.cross(a, up)]), up_hint)
        sup = _axis_support(n, R, cos_t)
        return ManhattanFrame(R, True, "ok: one wall direction observed, up from the "
                              + ("gravity prior" if gravity is not None else "camera"), sup)
    axes = best
    for deg in (cfg.mf_inlier_deg, 0.6 * cfg.mf_inlier_deg, 0.4 * cfg.mf_inlier_deg):
        axes = _refine_axes(n, axes, np.cos(np.radians(deg)), cfg.mf_refine_iters)
    R, _ = _name_axes(axes, up_hint)
    sup = _axis_support(n, R, cos_t)
    if sup.max() < cfg.mf_min_support:
        return ManhattanFrame(fallback, False,
                              "no Manhattan frame found: too few normals support the refined axes")
    if np.sort(sup)[-2] < cfg.mf_min_support * 0.25:
        return ManhattanFrame(fallback, False,
                              "no Manhattan frame found: the second plane direction has too little support")
    return ManhattanFrame(R, True, "ok", sup)


def floor_height(points_room: np.ndarray, normals_room: np.ndarray, *, bin_size: float = 0.02,
                 max_normal_deg: float = 15.0, min_below: float = 0.3, max_below_frac: float = 0.01) -> float:
    """Height (room y, camera at 0) of the floor: the lowest significant peak
    of the heights of upward-facing points below the camera that no observed
    point lies under.

    The tops of desks, tables and shelves face up too; where the floor itself
    shows few upward normals (far, at a grazing angle, or hidden by
    furniture) they form the lowest peak. A floor cannot be seen through: a
    peak with more than ``max_below_frac`` of all points more than 5 % of
    their distance (and at least two bins) below it is no floor, and the
    next lower peak (any local maximum with 10 points) is tried.

    Parameters
    ----------
    points_room, normals_room : (N, 3) float, room frame (y up)

    Returns
    -------
    float, metres (negative: below the camera); NaN when no floor is seen.
    """
    up = normals_room[:, 1] > np.cos(np.radians(max_normal_deg))
    h = points_room[up, 1]
    h = h[h < -min_below]
    if len(h) < 20:
        return float("nan")
    lo, hi = h.min(), h.max()
    nb = max(int(np.ceil((hi - lo) / bin_size)), 1)
    hist, edges = np.histogram(h, bins=nb, range=(lo, lo + nb * bin_size))
    hist = ndimage.uniform_filter1d(hist.astype(float), 3, mode="constant")
    sig = np.flatnonzero(hist >= max(10.0, 0.2 * hist.max()))
    if len(sig) == 0:
        return float("nan")
    all_y = points_room[:, 1]
    all_r = np.linalg.norm(points_room, axis=1)

    def clear_below(y: float) -> bool:
        return float(np.mean(all_y < y - np.maximum(0.05 * all_r, 2 * bin_size))) <= max_below_frac

    def peak(k: int) -> float:
        while k + 1 < len(hist) and hist[k + 1] > hist[k]:     # climb to the local maximum
            k += 1
        c = 0.5 * (edges[k] + edges[k + 1])
        near = h[np.abs(h - c) < 2.5 * bin_size]
        return float(np.median(near)) if len(near) else float(c)

    y = peak(int(sig[0]))
    if clear_below(y):
        return y
    # the lowest strong peak has points under it: a lower, weaker peak that has none is the floor
    maxima = np.flatnonzero((hist >= 10) & (hist >= np.r_[0, hist[:-1]]) & (hist >= np.r_[hist[1:], 0]))
    for k in maxima[maxima < sig[0]]:
        y = peak(int(k))
        if clear_below(y):
            return y
    return float("nan")


# --------------------------------------------------------------------------- superpixels
def _rgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    from skimage.color import rgb2lab

    return rgb2lab(np.clip(rgb / 255.0, 0, 1)).astype(np.float32)


def oversegment(lab: np.ndarray, depth: np.ndarray, normals: np.ndarray, *,
                cfg: PreprocessConfig = PreprocessConfig()) -> np.ndarray:
    """SLIC superpixels on colour + log-depth + normals.

    Parameters
    ----------
    lab : (h, w, 3) float, CIE Lab colour
    depth : (h, w) float, metres, 0 = missing
    normals : (h, w, 3) float, camera frame (0 = undefined)

    Returns
    -------
    labels : (h, w) int32, 0..n-1, every label a connected region
    """
    from skimage.segmentation import slic

    valid = depth > 0
    logd = np.where(valid, np.log(np.maximum(depth, 1e-3)), 0.0)
    if valid.any():
        logd = np.where(valid, logd, np.median(logd[valid]))
    feat = np.concatenate([lab / 10.0, cfg.depth_weight * logd[..., None] / 1.0,
                           cfg.normal_weight * normals], axis=-1).astype(np.float64)
    # slic rescales the image globally to [0, 1]; scale the compactness alike
    span = float(feat.max() - feat.min()) or 1.0
    seg = slic(feat, n_segments=cfg.n_segments, compactness=cfg.compactness / span, channel_axis=-1,
               convert2lab=False, start_label=0, enforce_connectivity=True)
    # relabel to consecutive ids
    _, inv = np.unique(seg, return_inverse=True)
    return inv.reshape(seg.shape).astype(np.int32)


def adjacency(labels: np.ndarray) -> np.ndarray:
    """Adjacent superpixel pairs (4-connectivity).

    Parameters
    ----------
    labels : (h, w) int superpixel labels 0..n-1

    Returns
    -------
    pairs : (E, 2) int32, i < j, sorted, unique
    """
    return _boundary_pixels(np.asarray(labels))[0]


def _boundary_pixels(labels: np.ndarray):
    h, w = labels.shape
    idx = np.arange(h * w).reshape(h, w)
    a = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    b = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    lf = labels.ravel()
    m = lf[a] != lf[b]
    a, b = a[m], b[m]
    la, lb = lf[a], lf[b]
    lo, hi = np.minimum(la, lb), np.maximum(la, lb)
    n = int(labels.max()) + 1
    key = lo.astype(np.int64) * n + hi
    ukey, edge = np.unique(key, return_inverse=True)
    pairs = np.stack([ukey // n, ukey % n], 1).astype(np.int32)
    return pairs, a, b, edge


# --------------------------------------------------------------------------- features
SP_FEATURE_NAMES = (
    "nx", "ny", "nz", "normal_coherence",
    "h_mean", "h_min", "h_max", "below_ceiling",
    "L", "a", "b", "L_std", "a_std", "b_std",
    "row", "col", "row_min", "row_max",
    "log_size", "depth", "valid_frac",
    "x_std", "y_std", "z_std",
    "from_xmin", "to_xmax", "from_zmin", "planarity",
)

PAIR_FEATURE_NAMES = (
    "log_len", "dlab_boundary", "dlab_region", "ddepth_rel", "jump_frac", "missing_frac",
    "normal_angle", "convexity", "plane_dist", "log_size_min", "log_size_max", "dheight",
)


def _region_mean(values: np.ndarray, lab: np.ndarray, w: np.ndarray, n: int) -> np.ndarray:
    """Weighted per-region mean of (P,) or (P, k) values."""
    values = values.reshape(len(lab), -1)
    den = np.bincount(lab, weights=w, minlength=n)
    out = np.stack([np.bincount(lab, weights=values[:, k] * w, minlength=n) for k in range(values.shape[1])], 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = out / den[:, None]
    return out


def superpixel_features(sp: np.ndarray, lab: np.ndarray, points_room: np.ndarray,
                        normals_room: np.ndarray, valid: np.ndarray, floor_y: float) -> np.ndarray:
    """Per-superpixel features of the structure-class classifier.

    Parameters
    ----------
    sp : (h, w) int32 superpixel labels (working resolution)
    lab : (h, w, 3) Lab colour
    points_room, normals_room : (h, w, 3) room frame (y up, camera at 0)
    valid : (h, w) bool, depth available and normal defined
    floor_y : float, floor height (room y); NaN if unknown

    Returns
    -------
    (n, F) float64, columns :data:`SP_FEATURE_NAMES`; undefined → ``MISSING``.
    """
    h, w = sp.shape
    n = int(sp.max()) + 1
    L = sp.ravel()
    ones = np.ones(L.size)
    vw = valid.ravel().astype(float)
    P = points_room.reshape(-1, 3).astype(np.float64)
    Nr = normals_room.reshape(-1, 3).astype(np.float64)
    size = np.bincount(L, minlength=n).astype(float)
    nvalid = np.bincount(L, weights=vw, minlength=n)
    nm = _region_mean(Nr, L, vw, n)
    coh = np.linalg.norm(np.nan_to_num(nm), axis=1)
    nmu = nm / np.maximum(coh, 1e-9)[:, None]
    if np.isfinite(floor_y):
        fy = floor_y
    else:
        fy = np.percentile(P[vw > 0, 1], 1) if vw.any() else 0.0
    ceil_y = np.percentile(P[vw > 0, 1], 99) if vw.any() else 0.0
    hgt = P[:, 1] - fy
    h_mean = _region_mean(hgt, L, vw, n)[:, 0]
    big = 1e9
    h_min = np.full(n, big)
    np.minimum.at(h_min, L[vw > 0], hgt[vw > 0])
    h_max = np.full(n, -big)
    np.maximum.at(h_max, L[vw > 0], hgt[vw > 0])
    h_min[h_min == big] = np.nan
    h_max[h_max == -big] = np.nan
    below_ceiling = (ceil_y - fy) - h_mean
    labf = lab.reshape(-1, 3).astype(np.float64)
    lm = _region_mean(labf, L, ones, n)
    lsq = _region_mean(labf ** 2, L, ones, n)
    lstd = np.sqrt(np.maximum(lsq - lm ** 2, 0))
    rr, cc = np.mgrid[0:h, 0:w]
    rr = rr.ravel() / h
    cc = cc.ravel() / w
    row = _region_mean(rr, L, ones, n)[:, 0]
    col = _region_mean(cc, L, ones, n)[:, 0]
    row_min = np.full(n, 2.0)
    np.minimum.at(row_min, L, rr)
    row_max = np.full(n, -1.0)
    np.maximum.at(row_max, L, rr)
    depth = np.linalg.norm(P, axis=1)
    dmean = _region_mean(depth, L, vw, n)[:, 0]
    pm = _region_mean(P, L, vw, n)
    psq = _region_mean(P ** 2, L, vw, n)
    pstd = np.sqrt(np.maximum(psq - pm ** 2, 0))
    if vw.any():
        Pv = P[vw > 0]
        xmin, xmax = np.percentile(Pv[:, 0], [1, 99])
        zmin = np.percentile(Pv[:, 2], 1)
    else:
        xmin = xmax = zmin = 0.0
    # planarity: spread of the points along the mean normal
    off = np.einsum("ij,ij->i", P, nmu[L])
    om = _region_mean(off, L, vw, n)[:, 0]
    osq = _region_mean(off ** 2, L, vw, n)[:, 0]
    planarity = np.sqrt(np.maximum(osq - om ** 2, 0))
    F = np.column_stack([
        nmu, coh, h_mean, h_min, h_max, below_ceiling,
        lm, lstd, row, col, row_min, row_max,
        np.log(size / (h * w)), dmean, nvalid / size,
        pstd, pm[:, 0] - xmin, xmax - pm[:, 0], pm[:, 2] - zmin, planarity,
    ])
    geometric = [0, 1, 2, 3, 4, 5, 6, 7, 19, 21, 22, 23, 24, 25, 26, 27]
    F[np.ix_(nvalid < 3, geometric)] = np.nan
    return np.where(np.isfinite(F), F, MISSING)


def pair_features(sp: np.ndarray, pairs: np.ndarray, pix_a: np.ndarray, pix_b: np.ndarray,
                  edge: np.ndarray, lab: np.ndarray, depth: np.ndarray,
                  points_room: np.ndarray, normals_room: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Features of each adjacent superpixel pair for the boundary classifier:
    colour contrast, depth discontinuity, normal angle and convexity.

    Returns
    -------
    (E, F) float64, columns :data:`PAIR_FEATURE_NAMES`; undefined → ``MISSING``.
    """
    E = len(pairs)
    if E == 0:
        return np.empty((0, len(PAIR_FEATURE_NAMES)))
    n = int(sp.max()) + 1
    L = sp.ravel()
    vw = valid.ravel().astype(float)
    labf = lab.reshape(-1, 3).astype(np.float64)
    d = depth.ravel().astype(np.float64)
    P = points_room.reshape(-1, 3).astype(np.float64)
    Nr = normals_room.reshape(-1, 3).astype(np.float64)
    cnt = np.bincount(edge, minlength=E).astype(float)
    dl = np.linalg.norm(labf[pix_a] - labf[pix_b], axis=1)
    dlab_b = np.bincount(edge, weights=dl, minlength=E) / cnt
    both = (d[pix_a] > 0) & (d[pix_b] > 0)
    rel = np.where(both, np.abs(d[pix_a] - d[pix_b]) / np.maximum(np.minimum(d[pix_a], d[pix_b]), 1e-3), 0)
    nb = np.bincount(edge, weights=both.astype(float), minlength=E)
    with np.errstate(invalid="ignore", divide="ignore"):
        ddepth = np.bincount(edge, weights=rel, minlength=E) / nb
        jump = np.bincount(edge, weights=(rel > 0.03).astype(float), minlength=E) / nb
    missing = 1 - nb / cnt
    ones = np.ones(L.size)
    lm = _region_mean(labf, L, ones, n)
    size = np.bincount(L, minlength=n).astype(float)
    cm = _region_mean(P, L, vw, n)
    nm = _region_mean(Nr, L, vw, n)
    nm = nm / np.maximum(np.linalg.norm(np.nan_to_num(nm), axis=1), 1e-9)[:, None]
    i, j = pairs[:, 0], pairs[:, 1]
    dlab_r = np.linalg.norm(lm[i] - lm[j], axis=1)
    ang = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", nm[i], nm[j]), -1, 1)))
    dc = cm[i] - cm[j]
    dist = np.linalg.norm(dc, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        convex = np.einsum("ij,ij->i", nm[i] - nm[j], dc) / dist
        rng_ = np.maximum(np.minimum(np.linalg.norm(cm[i], axis=1), np.linalg.norm(cm[j], axis=1)), 0.1)
        pdist = 0.5 * (np.abs(np.einsum("ij,ij->i", nm[i], dc)) + np.abs(np.einsum("ij,ij->i", nm[j], dc))) / rng_
    F = np.column_stack([
        np.log(cnt), dlab_b, dlab_r, ddepth, jump, missing, ang, convex, pdist,
        np.log(np.minimum(size[i], size[j])), np.log(np.maximum(size[i], size[j])),
        np.abs(dc[:, 1]),
    ])
    return np.where(np.isfinite(F), F, MISSING)


# --------------------------------------------------------------------------- the stage
@dataclass
class Preprocessed:
    """Everything pre-processing computes for one image.

    Attributes
    ----------
    camera : Camera — full-resolution camera
    scale : int — working subsampling factor
    depth : (h, w) float32, metres, working-resolution depth (block median)
    normals : (h, w, 3) float32, camera frame, working resolution (0 = undefined)
    lab : (h, w, 3) float32, Lab colour at working resolution
    frame : ManhattanFrame — ``frame.R_room`` maps camera → room (y up)
    floor_y : float — floor height in the room frame (camera at 0), NaN if unseen
    superpixels : (h, w) int32 superpixel labels at working resolution
    pairs : (E, 2) int32 adjacent superpixel pairs (i < j)
    boundary : (E,) float32 P(boundary) per pair (NaN without a trained model)
    sp_features : (n, F) float64, :data:`SP_FEATURE_NAMES`
    pair_feats : (E, Fp) float64, :data:`PAIR_FEATURE_NAMES`
    sp_probs : (n, 4) float32, :data:`STRUCTURE_CLASSES` probabilities
        (NaN without a trained model)
    """

    camera: Camera
    scale: int
    depth: np.ndarray
    normals: np.ndarray
    lab: np.ndarray
    frame: ManhattanFrame
    floor_y: float
    superpixels: np.ndarray
    pairs: np.ndarray
    boundary: np.ndarray
    sp_features: np.ndarray
    pair_feats: np.ndarray
    sp_probs: np.ndarray

    @property
    def R_room(self) -> np.ndarray:
        return self.frame.R_room

    @property
    def work_camera(self) -> Camera:
        return work_camera(self.camera, self.scale)

    @property
    def n_superpixels(self) -> int:
        return int(self.superpixels.max()) + 1 if self.superpixels.size else 0

    def points(self) -> np.ndarray:
        """(h, w, 3) float32 working-resolution points, camera frame (0 = missing)."""
        return self.work_camera.rays() * self.depth[..., None]

    def points_room(self) -> np.ndarray:
        """(h, w, 3) float64 working-resolution points, room frame."""
        return self.points().astype(np.float64) @ self.R_room.T

    def normals_room(self) -> np.ndarray:
        return self.normals.astype(np.float64) @ self.R_room.T

    def full_index(self) -> tuple[np.ndarray, np.ndarray]:
        """Working-resolution (row, col) of every full-resolution pixel."""
        h, w = self.superpixels.shape
        r = np.minimum(np.arange(self.camera.height) // self.scale, h - 1)
        c = np.minimum(np.arange(self.camera.width) // self.scale, w - 1)
        return r, c

    def superpixels_full(self) -> np.ndarray:
        """(H, W) int32 superpixel labels at full resolution (nearest)."""
        r, c = self.full_index()
        return self.superpixels[np.ix_(r, c)]

    def class_probs(self, full: bool = False) -> np.ndarray:
        """(h, w, 4) (or (H, W, 4) with ``full``) float32 structure-class probabilities."""
        sp = self.superpixels_full() if full else self.superpixels
        return self.sp_probs[sp]

    def p_object(self, full: bool = False) -> np.ndarray:
        """(h, w) (or (H, W)) float32 ``P_object``."""
        return self.class_probs(full)[..., 3]

    # -- storage contract ---------------------------------------------------
    def to_store(self) -> tuple[dict[str, np.ndarray], dict]:
        arrays = {
            "depth": self.depth.astype(np.float32), "normals": self.normals.astype(np.float32),
            "lab": self.lab.astype(np.float32), "superpixels": self.superpixels.astype(np.int32),
            "pairs": self.pairs.astype(np.int32), "boundary": self.boundary.astype(np.float32),
            "sp_features": self.sp_features.astype(np.float64),
            "pair_feats": self.pair_feats.astype(np.float64),
            "sp_probs": self.sp_probs.astype(np.float32),
            "R_room": self.frame.R_room.astype(np.float64),
            "frame_support": np.asarray(self.frame.support, np.float64),
        }
        attrs = {"format": "scene3d.preprocessed/1", "camera": self.camera.to_dict(),
                 "scale": int(self.scale), "frame_found": bool(self.frame.found),
                 "frame_message": self.frame.message,
                 "floor_y": None if not np.isfinite(self.floor_y) else float(self.floor_y)}
        return arrays, attrs

    @classmethod
    def from_store(cls, arrays: dict, attrs: dict) -> "Preprocessed":
        fy = attrs.get("floor_y")
        frame = ManhattanFrame(np.asarray(arrays["R_room"], np.float64), bool(attrs["frame_found"]),
                               attrs.get("frame_message", "ok"), np.asarray(arrays["frame_support"]))
        return cls(camera=Camera.from_dict(attrs["camera"]), scale=int(attrs["scale"]),
                   depth=np.asarray(arrays["depth"]), normals=np.asarray(arrays["normals"]),
                   lab=np.asarray(arrays["lab"]), frame=frame,
                   floor_y=float("nan") if fy is None else float(fy),
                   superpixels=np.asarray(arrays["superpixels"]), pairs=np.asarray(arrays["pairs"]),
                   boundary=np.asarray(arrays["boundary"]), sp_features=np.asarray(arrays["sp_features"]),
                   pair_feats=np.asarray(arrays["pair_feats"]), sp_probs=np.asarray(arrays["sp_probs"]))


def _frame_rng(cfg: PreprocessConfig, image_id: str) -> np.random.Generator:
    from .config import stable_hash

    return np.random.default_rng([cfg.seed, int(stable_hash([image_id, "preprocess"], 8), 16)])


#: Working width (pixels) of pre-processing for models that do not record theirs
#: (160: NYU's 640×480 at 1/4, the paper's setting).
WORK_WIDTH = 160


def work_scale_for(width: int, work_width: int = WORK_WIDTH) -> int:
    """The subsampling factor giving an image ``width`` pixels wide a working image about
    ``work_width`` pixels wide (the width the models were trained at), at least 1."""
    return max(1, int(round(int(width) / max(int(work_width), 1))))


def preprocess_features(frame: Frame, cfg: PreprocessConfig = PreprocessConfig()) -> Preprocessed:
    """Pre-processing without the learned classifiers: Manhattan frame,
    floor height, superpixels, adjacency and the classifiers' features.

    ``boundary`` and ``sp_probs`` are NaN; :func:`preprocess` fills them.
    """
    if not isinstance(frame, Frame):
        raise ValueError(f"preprocess needs a scenelib Frame, got {type(frame).__name__}")
    s = int(cfg.work_scale)
    if s < 1 or frame.camera.height // s < 8 or frame.camera.width // s < 8:
        raise ValueError(f"work_scale must leave at least 8×8 working pixels, got {s} for {frame.camera.shape}")
    src = frame.depth
    if cfg.use_raw_depth and frame.depth_raw is not None and np.mean(frame.depth_raw > 0) >= 0.2:
        src = frame.depth_raw
    depth_in = np.where(np.isfinite(src), src, 0).astype(np.float32)
    cam = work_camera(frame.camera, s)
    depth = reduce_depth(depth_in, s)
    normals = adaptive_normals(depth, cam, radii=cfg.normal_radii, depths=cfg.normal_depths)
    lab = _rgb_to_lab(_reduce_rgb(frame.rgb, s))
    rng = _frame_rng(cfg, frame.image_id)
    mf = manhattan_frame(normals, gravity=frame.gravity, cfg=cfg, rng=rng,
                         weights=depth.astype(np.float64) ** 2 if cfg.mf_area_weighted else None)
    R = mf.R_room
    pts = (cam.rays() * depth[..., None]).astype(np.float64) @ R.T
    nrm = normals.astype(np.float64) @ R.T
    valid = (depth > 0) & (np.linalg.norm(normals, axis=-1) > 0.5)
    fy = floor_height(pts[valid], nrm[valid], bin_size=cfg.floor_bin)
    sp = oversegment(lab, depth, normals, cfg=cfg)
    pairs, pa, pb, edge = _boundary_pixels(sp)
    spf = superpixel_features(sp, lab, pts, nrm, valid, fy)
    pf = pair_features(sp, pairs, pa, pb, edge, lab, depth, pts, nrm, valid)
    n = int(sp.max()) + 1
    return Preprocessed(camera=frame.camera, scale=s, depth=depth, normals=normals, lab=lab, frame=mf,
                        floor_y=fy, superpixels=sp, pairs=pairs,
                        boundary=np.full(len(pairs), np.nan, np.float32), sp_features=spf, pair_feats=pf,
                        sp_probs=np.full((n, 4), np.nan, np.float32))


def preprocess(frame: Frame, models: PreprocessModels, cfg: PreprocessConfig = PreprocessConfig()) -> Preprocessed:
    """Pre-process one RGB-D frame (paper §3.1).

    Parameters
    ----------
    frame : Frame
        ``frame.gravity`` (camera-frame up), if set, is used as a prior.
    models : PreprocessModels
        Trained boundary and structure-class classifiers
        (:func:`scenelib.training.train_preprocess_models`).
    cfg : PreprocessConfig

    Returns
    -------
    Preprocessed
        Always returned for legal input; ``frame.found`` is False (with a
        "no Manhattan frame found" message) when the depth shows no planes.
    """
    if models is None or getattr(models, "boundary", None) is None or getattr(models, "structure", None) is None:
        raise ValueError("preprocess needs trained models (boundary and structure classifiers); "
                         "run `scene3d train` first")
    frame.validate_depth()
    pre = preprocess_features(frame, cfg)
    if len(pre.pairs):
        pre.boundary = models.boundary.predict_proba(pre.pair_feats)[:, 1].astype(np.float32)
    pre.sp_probs = models.structure.predict_proba(pre.sp_features).astype(np.float32)
    return pre
