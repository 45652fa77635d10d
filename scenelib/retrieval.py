"""3D region retrieval: region features, CCA metric learning, exemplar library.

The paper (§3.3 "3D Region Retrieval", §4 "Region Retrieval Evaluation")
matches each region proposal to training regions with a learned Mahalanobis
distance ``dist_W(x_i, x_j) = sqrt((x_i - x_j)^T W (x_i - x_j))``, ``W = α αᵀ``,
where α are the CCA projections between the region features X and the
category indicator matrix Z; the ten nearest exemplars are retrieved and their
3D models transferred.

Features (named groups, so ablations can drop them):

``normal``
    histograms of surface normals in the room frame (elevation of the normal
    and its horizontal azimuth folded into the Manhattan quadrant).
``bbox``
    2D box size / position / fill, 3D box extents in the room frame, and
    relative depth / height above the floor (the paper's "bounding box
    features, such as size and location").
``color``
    HSV colour histograms.
``sift``
    a cheap stand-in for RGB-D SIFT: bags of words of dense SIFT-like
    gradient-orientation descriptors (4×4 cells × 8 orientations) on the
    intensity image and on the depth image, each with a k-means codebook
    learned on the training split.

``3d`` in a feature-set name means normal + bbox + color (the paper's "3D
features" of Silberman et al.).
"""

from __future__ import annotations

from functools import lru_cache
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

__all__ = [
    "GROUP_ORDER", "Codebook", "ImageContext", "CCAMetric", "EuclideanMetric", "Exemplar",
    "ExemplarLibrary", "dense_descriptors", "learn_codebook", "prepare_image", "region_features",
    "region_features_batch", "feature_groups", "feature_columns", "retrieve", "exemplar_geometry",
    "box_dims",
]

GROUP_ORDER = ("normal", "bbox", "color", "sift")
_N_ELEV, _N_AZIM = 8, 6
_N_BBOX = 13
_N_HUE, _N_SAT, _N_VAL = 12, 6, 6
_EPS = 1e-12


# --------------------------------------------------------------------------- dense descriptors
def dense_descriptors(image: np.ndarray, *, step: int = 8, cell: int = 4,
                      bins: int = 8, sigma: float = 1.0,
                      min_contrast: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Dense SIFT-like descriptors on a regular grid.

    Parameters
    ----------
    image : (H, W) float, intensity or depth
    step : int, grid spacing in pixels
    cell : int, cell size in pixels (4×4 cells per descriptor)
    bins : int, orientation bins (signed, 0..2π)
    min_contrast : float
        Descriptors whose raw norm is below ``min_contrast · cell²`` (mean
        gradient per pixel, image units) are flat and set to zero rather than
        normalising noise up.

    Returns
    -------
    positions : (N, 2) int64, (row, col) of each descriptor centre
    descriptors : (N, 16·bins) float32, L2-normalised, clipped at 0.2 and
        renormalised (as SIFT); all-zero for flat patches.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2:
        raise ValueError(f"image must be (H, W), got {img.shape}")
    H, W = img.shape
    half = 2 * cell
    rs = np.arange(half, H - half + 1, step)
    cs = np.arange(half, W - half + 1, step)
    if len(rs) == 0 or len(cs) == 0:
        return np.empty((0, 2), np.int64), np.empty((0, 16 * bins), np.float32)
    sm = ndimage.gaussian_filter(img, sigma) if sigma > 0 else img
    gy, gx = np.gradient(sm)
    mag = np.hypot(gx, gy)
    ang = (np.arctan2(gy, gx) % (2 * np.pi)) / (2 * np.pi) * bins
    b0 = np.floor(ang).astype(np.int64) % bins
    frac = ang - np.floor(ang)
    # each pixel's magnitude split linearly between its two nearest orientation bins
    chans = np.zeros((bins, H, W))
    ii, jj = np.indices((H, W), sparse=True)
    chans[b0, ii, jj] = mag * (1 - frac)
    chans[(b0 + 1) % bins, ii, jj] += mag * frac
    # cell sums: box filter of size `cell` (rows, then columns), sampled at cell centres
    sums = ndimage.uniform_filter1d(chans, size=cell, axis=1, mode="constant")
    sums = ndimage.uniform_filter1d(sums, size=cell, axis=2, mode="constant") * cell * cell
    # cell i covers [centre - 2·cell + i·cell, + cell); uniform_filter stores its
    # sum at start + cell // 2 (for odd and even sizes alike)
    offs = -2 * cell + np.arange(4) * cell + cell // 2
    rr, cc = np.meshgrid(rs, cs, indexing="ij")
    pos = np.stack([rr.ravel(), cc.ravel()], 1)
    oi, oj = np.meshgrid(offs, offs, indexing="ij")
    pr = np.clip(pos[:, 0:1] + oi.ravel()[None], 0, H - 1)
    pc = np.clip(pos[:, 1:2] + oj.ravel()[None], 0, W - 1)
    desc = sums[:, pr, pc]                      # (bins, N, 16)
    desc = desc.transpose(1, 2, 0).reshape(len(pos), 16 * bins)
    flat = np.linalg.norm(desc, axis=1) < min_contrast * cell * cell
    desc = _sift_normalise(desc)
    desc[flat] = 0
    return pos.astype(np.int64), desc.astype(np.float32)


def _sift_normalise(d: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(d, axis=1, keepdims=True)
    d = np.where(n > 1e-9, d / np.maximum(n, _EPS), 0)
    d = np.minimum(d, 0.2)
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return np.where(n > 1e-9, d / np.maximum(n, _EPS), 0)


def _gray(rgb: np.ndarray) -> np.ndarray:
    return np.asarray(rgb, np.float64) @ np.array([0.299, 0.587, 0.114]) / 255.0


def _filled_depth(depth: np.ndarray) -> np.ndarray:
    d = np.asarray(depth, np.float64)
    valid = d > 0
    if not valid.any():
        return np.zeros_like(d)
    if valid.all():
        return d
    idx = ndimage.distance_transform_edt(~valid, return_distances=False, return_indices=True)
    return d[tuple(idx)]


@dataclass
class Codebook:
    """k-means visual words for the RGB and depth dense descriptors.

    Attributes
    ----------
    rgb : (k, 128) float32 cluster centres of intensity descriptors
    depth : (k, 128) float32 cluster centres of depth descriptors
    step : int, grid spacing the descriptors were computed with
    """

    rgb: np.ndarray
    depth: np.ndarray
    step: int = 8

    def __post_init__(self) -> None:
        self.rgb = np.asarray(self.rgb, np.float32)
        self.depth = np.asarray(self.depth, np.float32)
        if self.rgb.ndim != 2 or self.depth.ndim != 2 or self.rgb.shape[1] != self.depth.shape[1]:
            raise ValueError(f"codebook centres must be (k, D) arrays, got {self.rgb.shape}, {self.depth.shape}")

    @property
    def size(self) -> int:
        return len(self.rgb)

    def assign(self, desc: np.ndarray, which: str) -> np.ndarray:
        """(N,) int64 nearest word of each descriptor."""
        C = self.rgb if which == "rgb" else self.depth
        if len(desc) == 0:
            return np.empty(0, np.int64)
        d2 = (desc ** 2).sum(1)[:, None] - 2 * desc @ C.T + (C ** 2).sum(1)[None]
        return np.argmin(d2, axis=1).astype(np.int64)

    def to_store(self) -> tuple[dict[str, np.ndarray], dict]:
        return {"rgb": self.rgb, "depth": self.depth}, {"step": int(self.step), "k": self.size}

    @classmethod
    def from_store(cls, arrays: dict, attrs: dict) -> "Codebook":
        return cls(arrays["rgb"], arrays["depth"], int(attrs.get("step", 8)))


def learn_codebook(images: list[tuple[np.ndarray, np.ndarray]], *, k: int = 64, step: int = 8,
                   max_descriptors: int = 20000, rng=None) -> Codebook:
    """Learn RGB and depth codebooks by k-means on dense descriptors.

    Parameters
    ----------
    images : list of (rgb (H, W, 3) uint8, depth (H, W) float metres), training images
    k : int, words per codebook (fewer if there are fewer distinct descriptors)
    max_descriptors : int, random subsample of descriptors per modality
    rng : numpy.random.Generator or seed
    """
    from sklearn.cluster import KMeans

    rng = np.random.default_rng(rng)
    parts = {"rgb": [], "depth": []}
    for rgb, depth in images:
        parts["rgb"].append(dense_descriptors(_gray(rgb), step=step)[1])
        parts["depth"].append(dense_descriptors(_filled_depth(depth), step=step)[1])
    centres = {}
    for name, ds in parts.items():
        X = np.concatenate(ds) if ds else np.empty((0, 128), np.float32)
        if len(X) == 0:
            raise ValueError("learn_codebook needs at least one image large enough for a descriptor")
        if len(X) > max_descriptors:
            X = X[rng.choice(len(X), max_descriptors, replace=False)]
        kk = int(min(k, len(np.unique(X.round(4), axis=0))))
        km = KMeans(n_clusters=kk, n_init=1, max_iter=100, random_state=int(rng.integers(2**31)))
        centres[name] = km.fit(X).cluster_centers_
        if kk < k:  # pad with copies so both books have k words (unused words stay empty)
            centres[name] = np.vstack([centres[name], np.repeat(centres[name][:1], k - kk, 0)])
    return Codebook(centres["rgb"], centres["depth"], step)


# --------------------------------------------------------------------------- region features
def feature_groups(codebook_size: int) -> dict[str, slice]:
    """Column slices of each named feature group in a region feature vector."""
    sizes = {"normal": _N_ELEV + _N_AZIM, "bbox": _N_BBOX, "color": _N_HUE + _N_SAT + _N_VAL,
             "sift": 2 * int(codebook_size)}
    out, start = {}, 0
    for g in GROUP_ORDER:
        out[g] = slice(start, start + sizes[g])
        start += sizes[g]
    return out


def feature_columns(groups: dict[str, slice], feature_set: str) -> np.ndarray:
    """Column indices of a feature set such as ``"3d+sift-color"``.

    ``+`` adds groups, ``-`` drops them; ``3d`` is normal + bbox + color;
    ``all`` is every group. Group names are case-insensitive ("-SIFT").
    """
    import re

    tokens = re.findall(r"([+-]?)([A-Za-z0-9_]+)", feature_set.strip())
    if not tokens:
        raise ValueError(f"feature set must look like '3d+sift-color', got {feature_set!r}")
    chosen: list[str] = []
    alias = {"3d": ["normal", "bbox", "color"], "all": list(GROUP_ORDER)}
    for sign, name in tokens:
        name = name.lower()
        names = alias.get(name, [name])
        for n in names:
            if n not in groups:
                raise ValueError(f"unknown feature group {n!r} in {feature_set!r}; known: {sorted(groups)} + 3d, all")
        if sign == "-":
            chosen = [c for c in chosen if c not in names]
        else:
            chosen += [n for n in names if n not in chosen]
    if not chosen:
        raise ValueError(f"feature set {feature_set!r} selects no group")
    return np.concatenate([np.arange(groups[g].start, groups[g].stop) for g in GROUP_ORDER if g in chosen])


@dataclass
class ImageContext:
    """Per-image quantities shared by all regions' features (compute once)."""

    depth: np.ndarray
    points_room: np.ndarray
    normals_room: np.ndarray
    hsv: np.ndarray
    positions: np.ndarray
    words_rgb: np.ndarray
    words_depth: np.ndarray
    codebook_size: int
    floor_y: float


def prepare_image(rgb: np.ndarray, depth: np.ndarray, points_room: np.ndarray,
                  normals_room: np.ndarray, codebook: Codebook) -> ImageContext:
    """Compute the per-image part of region features.

    Parameters
    ----------
    rgb : (H, W, 3) uint8
    depth : (H, W) float32, metres, 0 = missing
    points_room : (H, W, 3) float, metres, room frame (y up); ignored where depth is 0
    normals_room : (H, W, 3) float, unit normals, room frame; 0 = undefined
    codebook : Codebook
    """
    rgb = np.asarray(rgb)
    depth = np.asarray(depth, np.float64)
    H, W = depth.shape if depth.ndim == 2 else (-1, -1)
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H, W) float metres, got {depth.shape}")
    if rgb.shape != (H, W, 3):
        raise ValueError(f"rgb must be {(H, W, 3)} uint8, got {rgb.shape}")
    for name, a in (("points_room", points_room), ("normals_room", normals_room)):
        if np.shape(a) != (H, W, 3):
            raise ValueError(f"{name} must be {(H, W, 3)}, got {np.shape(a)}")
    import cv2

    hsv = cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2HSV).astype(np.float64)
    hsv[..., 0] /= 180.0
    hsv[..., 1:] /= 255.0
    pos, d_rgb = dense_descriptors(_gray(rgb), step=codebook.step)
    _, d_dep = dense_descriptors(_filled_depth(depth), step=codebook.step)
    pts = np.asarray(points_room, np.float64)
    valid = depth > 0
    floor_y = float(np.percentile(pts[..., 1][valid], 1)) if valid.any() else 0.0
    return ImageContext(depth=depth, points_room=pts, normals_room=np.asarray(normals_room, np.float64),
                        hsv=hsv, positions=pos, words_rgb=codebook.assign(d_rgb, "rgb"),
                        words_depth=codebook.assign(d_dep, "depth"), codebook_size=codebook.size,
                        floor_y=floor_y)


@lru_cache(maxsize=64)
def _bin_edges(bins: int, lo: float, hi: float) -> np.ndarray:
    e = np.linspace(lo, hi, bins + 1, endpoint=True)
    e.flags.writeable = False
    return e


def _hist(x: np.ndarray, bins: int, lo: float, hi: float) -> np.ndarray:
    """L1-normalised ``np.histogram(x, bins, range=(lo, hi))`` counts, by numpy's own equal-bin rule.

    The bin of each value in [lo, hi] is computed as numpy computes it (scaled
    offset, then corrected against the ``linspace`` edges; the last bin holds
    ``hi``), without its per-call overhead: the same counts.
    """
    lo, hi = float(lo), float(hi)
    x = np.asarray(x).ravel()
    x = x[(x >= lo) & (x <= hi)].astype(np.float64, copy=False)
    if len(x) == 0:
        return np.zeros(bins)
    edges = _bin_edges(int(bins), lo, hi)
    idx = ((x - lo) / (hi - lo) * bins).astype(np.intp)
    idx[idx == bins] -= 1
    idx[x < edges[idx]] -= 1
    idx[(x >= edges[idx + 1]) & (idx != bins - 1)] += 1
    h = np.bincount(idx, minlength=bins).astype(np.float64)
    return h / max(h.sum(), 1.0)


def _one_region(ctx: ImageContext, mask: np.ndarray, bbox=None) -> np.ndarray:
    H, W = ctx.depth.shape
    k = ctx.codebook_size
    g = feature_groups(k)
    feats = np.zeros(g["sift"].stop)
    if bbox is None:
        flat = np.flatnonzero(mask)
        if len(flat) == 0:
            return feats
        rows, cols = np.divmod(flat, W)
        r0, r1 = int(rows[0]), int(rows[-1]) + 1
        c0, c1 = int(cols.min()), int(cols.max()) + 1
    else:                 # a box holding the region: its pixels (row-major) are the same in the same order
        r0, r1, c0, c1 = (int(x) for x in bbox)
        rr, cc = np.nonzero(mask[r0:r1, c0:c1])
        if len(rr) == 0:
            return feats
        rows, cols = rr + r0, cc + c0
        r0, r1, c0, c1 = r0 + int(rr[0]), r0 + int(rr[-1]) + 1, c0 + int(cc.min()), c0 + int(cc.max()) + 1
    # everything below reads the region's bounding box only (the same pixels in the same order)
    box = (slice(r0, r1), slice(c0, c1))
    m = mask[box]
    depth = ctx.depth[box]
    valid = m & (depth > 0)
    # normals
    n = ctx.normals_room[box][m]
    n = n[np.linalg.norm(n, axis=1) > 0.5]
    if len(n):
        elev = _hist(n[:, 1], _N_ELEV, -1.0, 1.0)
        azim = np.arctan2(n[:, 2], n[:, 0]) % (np.pi / 2)
        horiz = np.hypot(n[:, 0], n[:, 2]) > 0.5
        feats[g["normal"]] = np.concatenate([elev, _hist(azim[horiz], _N_AZIM, 0, np.pi / 2)])
    # 2D box (rows, cols: the region's pixels in row-major order)
    h2 = (rows.max() - rows.min() + 1) / H
    w2 = (cols.max() - cols.min() + 1) / W
    area = m.sum() / (H * W)
    bb = [h2, w2, area, area / max(h2 * w2, _EPS), rows.mean() / H, cols.mean() / W]
    # 3D box (robust) and relative depth / height
    if valid.sum() >= 3:
        p = ctx.points_room[box][valid]
        lo, hi = np.percentile(p, 5, axis=0), np.percentile(p, 95, axis=0)
        ext = hi - lo
        horiz = np.sort([ext[0], ext[2]])[::-1]
        bb += [ext[1], horiz[0], horiz[1], float(np.prod(ext)) ** (1 / 3), float(np.median(depth[valid])),
               lo[1] - ctx.floor_y, hi[1] - ctx.floor_y]
    else:
        bb += [0.0] * 7
    feats[g["bbox"]] = bb
    # colour
    hsv = ctx.hsv[box][m]
    feats[g["color"]] = np.concatenate([_hist(hsv[:, 0], _N_HUE, 0, 1), _hist(hsv[:, 1], _N_SAT, 0, 1),
                                        _hist(hsv[:, 2], _N_VAL, 0, 1)])
    # bag of words (Hellinger: sqrt of L1-normalised counts)
    if len(ctx.positions):
        inside = mask[ctx.positions[:, 0], ctx.positions[:, 1]]
        if not inside.any():  # tiny region: the grid point nearest its centroid
            c = np.array([rows.mean(), cols.mean()])
            inside = np.zeros(len(ctx.positions), bool)
            inside[np.argmin(((ctx.positions - c) ** 2).sum(1))] = True
        s = g["sift"]
        feats[s.start:s.start + k] = np.sqrt(_hist(ctx.words_rgb[inside], k, -0.5, k - 0.5))
        feats[s.start + k:s.stop] = np.sqrt(_hist(ctx.words_depth[inside], k, -0.5, k - 0.5))
    return feats


def region_features_batch(ctx: ImageContext, masks: np.ndarray, boxes: np.ndarray | None = None) -> np.ndarray:
    """(R, D) float64 features of R region masks ((R, H, W) bool) of one image.

    ``boxes`` (R, 4) (r0, r1, c0, c1), optional: a window holding each region
    (:meth:`scenelib.regions.RegionProposals.boxes`); only it is searched for the
    region's pixels (the same features, without a pass over the whole image).
    """
    masks = np.asarray(masks, bool)
    if masks.ndim != 3 or masks.shape[1:] != ctx.depth.shape:
        raise ValueError(f"masks must be (R, {ctx.depth.shape[0]}, {ctx.depth.shape[1]}) bool, got {masks.shape}")
    if boxes is not None and np.shape(boxes) != (len(masks), 4):
        raise ValueError(f"boxes must be ({len(masks)}, 4) (r0, r1, c0, c1), got {np.shape(boxes)}")
    D = feature_groups(ctx.codebook_size)["sift"].stop
    out = np.zeros((len(masks), D))
    for i, m in enumerate(masks):
        out[i] = _one_region(ctx, m, None if boxes is None else boxes[i])
    return out


def region_features(rgb: np.ndarray, depth: np.ndarray, points_room: np.ndarray,
                    normals_room: np.ndarray, mask: np.ndarray, codebook: Codebook,
                    *, context: ImageContext | None = None) -> tuple[np.ndarray, dict[str, slice]]:
    """Feature vector of one region.

    Parameters
    ----------
    rgb : (H, W, 3) uint8
    depth : (H, W) float32, metres, 0 = missing
    points_room : (H, W, 3) float, metres, room frame (y up)
    normals_room : (H, W, 3) float, room frame, 0 = undefined
    mask : (H, W) bool, the region
    codebook : Codebook
    context : ImageContext, optional
        From :func:`prepare_image`; pass it when computing many regions of
        one image (the dense descriptors are then computed once).

    Returns
    -------
    features : (D,) float64; D = 14 + 13 + 24 + 2·codebook.size
    groups : dict name -> slice of ``features`` (see module docstring)
    """
    ctx = context or prepare_image(rgb, depth, points_room, normals_room, codebook)
    mask = np.asarray(mask, bool)
    if mask.shape != ctx.depth.shape:
        raise ValueError(f"mask must be {ctx.depth.shape} bool, got {mask.shape}")
    return _one_region(ctx, mask), feature_groups(ctx.codebook_size)


# --------------------------------------------------------------------------- metrics
def _as_2d(X: np.ndarray, name: str = "X") -> np.ndarray:
    X = np.asarray(X, np.float64)
    if X.ndim == 1:
        X = X[None]
    if X.ndim != 2 or not np.isfinite(X).all():
        raise ValueError(f"{name} must be a finite (N, D) feature matrix, got {X.shape}")
    return X


def _sqdist(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    d = (A ** 2).sum(1)[:, None] - 2 * A @ B.T + (B ** 2).sum(1)[None]
    return np.maximum(d, 0)


@dataclass
class EuclideanMetric:
    """Raw-feature baseline: Euclidean distance after per-column z-scoring on train."""

    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def fit(cls, X: np.ndarray) -> "EuclideanMetric":
        X = _as_2d(X)
        sd = X.std(0)
        return cls(X.mean(0), np.where(sd > 1e-9, sd, 1.0))

    def transform(self, X: np.ndarray) -> np.ndarray:
        return (_as_2d(X) - self.mean) / self.scale

    def distances(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        return np.sqrt(_sqdist(self.transform(A), self.transform(B)))

    def to_store(self):
        return {"mean": self.mean, "scale": self.scale}, {"kind": "euclidean"}

    @classmethod
    def from_store(cls, arrays, attrs):
        return cls(np.asarray(arrays["mean"]), np.asarray(arrays["scale"]))


@dataclass
class CCAMetric:
    """Mahalanobis metric ``W = α αᵀ`` from CCA between features and categories.

    Attributes
    ----------
    mean : (D,) feature mean on train; scale : (D,) feature std on train
    alpha : (D, dim) CCA projections of the (z-scored) features
    correlations : (dim,) canonical correlations
    categories : list of str, the categories Z indicated

    Notes
    -----
    ``dist_W(x_i, x_j) = sqrt((x_i - x_j)ᵀ α αᵀ (x_i - x_j)) = ||αᵀ(x_i - x_j)||``
    (paper §3.3), computed on z-scored features. CCA by regularised whitening
    and SVD: ``C_xx + λ_x I`` and ``C_zz + λ_z I`` are whitened by their inverse
    square roots (eigh), and the SVD of the whitened cross-covariance gives the
    canonical directions; ``λ = reg · trace(C)/dim`` (relative ridge).
    """

    mean: np.ndarray
    scale: np.ndarray
    alpha: np.ndarray
    correlations: np.ndarray
    categories: list[str] = field(default_factory=list)

    @classmethod
    def fit(cls, X: np.ndarray, labels, dim: int | None = None, reg: float = 1e-3) -> "CCAMetric":
        """Fit CCA between X (N, D) and the one-hot matrix of ``labels`` (N,).

        ``dim`` defaults to min(D, C - 1) for C categories (the rank of the
        centred indicator matrix).
        """
        X = _as_2d(X)
        labels = np.asarray(labels)
        if len(labels) != len(X):
            raise ValueError(f"labels must have one entry per row of X ({len(X)}), got {len(labels)}")
        cats, y = np.unique(labels.astype(str), return_inverse=True)
        C = len(cats)
        if C < 2 or len(X) < 3:
            raise ValueError(f"CCA needs at least 2 categories and 3 samples, got {C} and {len(X)}")
        base = EuclideanMetric.fit(X)
        Xs = base.transform(X)
        Xs = Xs - Xs.mean(0)
        Z = np.zeros((len(X), C))
        Z[np.arange(len(X)), y] = 1.0
        Z -= Z.mean(0)
        n = len(X) - 1
        Cxx, Czz, Cxz = Xs.T @ Xs / n, Z.T @ Z / n, Xs.T @ Z / n
        Wx = _inv_sqrt(Cxx + reg * np.trace(Cxx) / len(Cxx) * np.eye(len(Cxx)))
        Wz = _inv_sqrt(Czz + max(reg, 1e-6) * np.trace(Czz) / len(Czz) * np.eye(len(Czz)))
        U, s, _ = np.linalg.svd(Wx @ Cxz @ Wz, full_matrices=False)
        dmax = min(Xs.shape[1], C - 1)
        dim = dmax if dim is None else int(dim)
        if not 1 <= dim <= Xs.shape[1]:
            raise ValueError(f"dim must be in 1..{Xs.shape[1]}, got {dim}")
        dim = min(dim, len(s))
        alpha = Wx @ U[:, :dim]
        return cls(base.mean, base.scale, alpha, s[:dim], [str(c) for c in cats])

    @property
    def W(self) -> np.ndarray:
        """(D, D) the metric matrix α αᵀ (on z-scored features)."""
        return self.alpha @ self.alpha.T

    def transform(self, X: np.ndarray) -> np.ndarray:
        """(N, dim) CCA embedding αᵀ x of z-scored features."""
        return ((_as_2d(X) - self.mean) / self.scale) @ self.alpha

    def distances(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """(N, M) ``dist_W`` between rows of A and rows of B."""
        return np.sqrt(_sqdist(self.transform(A), self.transform(B)))

    def to_store(self):
        return ({"mean": self.mean, "scale": self.scale, "alpha": self.alpha, "correlations": self.correlations},
                {"kind": "cca", "categories": list(self.categories)})

    @classmethod
    def from_store(cls, arrays, attrs):
        return cls(np.asarray(arrays["mean"]), np.asarray(arrays["scale"]), np.asarray(arrays["alpha"]),
                   np.asarray(arrays["correlations"]), list(attrs.get("categories", [])))


def _inv_sqrt(C: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh((C + C.T) / 2)
    w = np.maximum(w, 1e-12 * max(w.max(), 1e-12))
    return (V / np.sqrt(w)) @ V.T


def retrieve(features: np.ndarray, library_features: np.ndarray, metric=None, k: int = 10,
             columns: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The k nearest library entries of each query.

    Parameters
    ----------
    features : (N, D) or (D,) query region features
    library_features : (M, D) exemplar features
    metric : CCAMetric or EuclideanMetric, optional (plain Euclidean if None)
    k : int (paper: 10)
    columns : (D',) int, optional, feature columns to use (ablations); the
        metric must have been fitted on the same columns.

    Returns
    -------
    ids : (N, min(k, M)) int64, library rows, nearest first
    distances : (N, min(k, M)) float64
    """
    Q = _as_2d(features, "features")
    L = _as_2d(library_features, "library_features")
    if Q.shape[1] != L.shape[1]:
        raise ValueError(f"features have {Q.shape[1]} columns but library_features {L.shape[1]}")
    if columns is not None:
        Q, L = Q[:, columns], L[:, columns]
    if len(L) == 0:
        return np.empty((len(Q), 0), np.int64), np.empty((len(Q), 0))
    D = metric.distances(Q, L) if metric is not None else np.sqrt(_sqdist(Q, L))
    k = min(int(k), len(L))
    part = np.argpartition(D, k - 1, axis=1)[:, :k]
    dpart = np.take_along_axis(D, part, 1)
    order = np.argsort(dpart, axis=1, kind="stable")
    ids = np.take_along_axis(part, order, 1)
    return ids.astype(np.int64), np.take_along_axis(dpart, order, 1)


# --------------------------------------------------------------------------- exemplar library
@dataclass
class Exemplar:
    """One training object: mesh in its own frame, category, source 3D box.

    Attributes
    ----------
    id : str, ``dataset/split/image/object``
    category : str
    vertices : (N, 3) float64, metres, object frame: axes parallel to the
        source room frame (y up), origin at the centre of the source 3D box
    faces : (M, 3) int64
    extents : (3,) float64, source 3D box size in the room frame (x, y, z)
    features : (D,) float64, the source region's features
    """

    id: str
    category: str
    vertices: np.ndarray
    faces: np.ndarray
    extents: np.ndarray
    features: np.ndarray


def exemplar_geometry(camera_vertices: np.ndarray, room_from_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exemplar-frame vertices and source box extents of a placed object.

    Parameters
    ----------
    camera_vertices : (N, 3) float, metres, camera frame
    room_from_camera : (3, 3) R_room

    Returns
    -------
    vertices : (N, 3) float64, room-aligned, centred on the 3D box
    extents : (3,) float64, room-frame box size
    """
    p = np.asarray(camera_vertices, np.float64) @ np.asarray(room_from_camera, np.float64).T
    lo, hi = p.min(0), p.max(0)
    return p - (lo + hi) / 2, hi - lo


@dataclass
class ExemplarLibrary:
    """All training objects available for retrieval (arrays + JSON only)."""

    ids: list[str] = field(default_factory=list)
    categories: list[str] = field(default_factory=list)
    vertices: list[np.ndarray] = field(default_factory=list)
    faces: list[np.ndarray] = field(default_factory=list)
    extents: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    features: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    def __len__(self) -> int:
        return len(self.ids)

    def add(self, ex: Exemplar) -> None:
        f = np.asarray(ex.features, np.float64).reshape(1, -1)
        if len(self) and f.shape[1] != self.features.shape[1]:
            raise ValueError(f"exemplar {ex.id}: {f.shape[1]} features, library has {self.features.shape[1]}")
        self.ids.append(str(ex.id))
        self.categories.append(str(ex.category))
        self.vertices.append(np.asarray(ex.vertices, np.float64).reshape(-1, 3))
        self.faces.append(np.asarray(ex.faces, np.int64).reshape(-1, 3))
        self.extents = np.vstack([self.extents, np.asarray(ex.extents, np.float64).reshape(1, 3)])
        self.features = f if self.features.size == 0 else np.vstack([self.features, f])

    def __getitem__(self, i: int) -> Exemplar:
        return Exemplar(self.ids[i], self.categories[i], self.vertices[i], self.faces[i],
                        self.extents[i], self.features[i])

    def size_limits(self, min_count: int = 1) -> dict[str, np.ndarray]:
        """The largest source box of each category with at least ``min_count`` exemplars:
        ``{category: (height, long side, short side)}``, each the maximum over the category's
        exemplars (see :func:`box_dims`)."""
        out: dict[str, np.ndarray] = {}
        if not len(self):
            return out
        dims = box_dims(self.extents)
        cats = np.asarray(self.categories)
        for c in np.unique(cats):
            sel = cats == c
            if np.count_nonzero(sel) >= min_count:
                out[str(c)] = dims[sel].max(axis=0)
        return out

    def to_store(self) -> tuple[dict[str, np.ndarray], dict]:
        nv = np.array([len(v) for v in self.vertices], np.int64)
        nf = np.array([len(f) for f in self.faces], np.int64)
        arrays = {
            "vertices": np.concatenate(self.vertices).astype(np.float32) if len(self) else np.zeros((0, 3), np.float32),
            "faces": np.concatenate(self.faces).astype(np.int32) if len(self) else np.zeros((0, 3), np.int32),
            "vertex_offsets": np.concatenate([[0], np.cumsum(nv)]).astype(np.int64),
            "face_offsets": np.concatenate([[0], np.cumsum(nf)]).astype(np.int64),
            "extents": self.extents.astype(np.float64),
            "features": self.features.astype(np.float64),
        }
        return arrays, {"ids": list(self.ids), "categories": list(self.categories),
                        "format": "scene3d.exemplars/1"}

    @classmethod
    def from_store(cls, arrays: dict, attrs: dict) -> "ExemplarLibrary":
        vo, fo = np.asarray(arrays["vertex_offsets"]), np.asarray(arrays["face_offsets"])
        V, F = np.asarray(arrays["vertices"], np.float64), np.asarray(arrays["faces"], np.int64)
        n = len(vo) - 1
        ids, cats = list(attrs["ids"]), list(attrs["categories"])
        if not (len(ids) == len(cats) == n):
            raise ValueError(f"exemplar library: {n} meshes but {len(ids)} ids and {len(cats)} categories")
        return cls(ids=ids, categories=cats, vertices=[V[vo[i]:vo[i + 1]] for i in range(n)],
                   faces=[F[fo[i]:fo[i + 1]] for i in range(n)],
                   extents=np.asarray(arrays["extents"], np.float64).reshape(-1, 3),
                   features=np.asarray(arrays["features"], np.float64).reshape(n, -1))


def box_dims(extents: np.ndarray) -> np.ndarray:
    """(…, 3) room-frame box extents (x, y up, z) → (height, long side, short side): the sizes of
    an object that do not depend on its heading."""
    e = np.asarray(extents, np.float64)
    return np.stack([e[..., 1], np.maximum(e[..., 0], e[..., 2]), np.minimum(e[..., 0], e[..., 2])], axis=-1)
