"""The superpixel graph of the region proposals and its learned merge weights.

Region proposals (paper §3.3) grow superpixel sets by randomized Prim's; Manen
et al. (2013) weight every edge of the superpixel graph by the *learned*
probability that the two superpixels belong to one object. This module builds
that graph and learns the weights:

- :func:`region_graph` over-segments the frame at the proposals' resolution
  (half of 640×480 by default, finer than pre-processing's 160×120 superpixels,
  which layout's classifiers are trained on and stay as they are) by SLIC on
  colour (Lab), log-depth and surface normals, and describes every adjacent
  pair by colour contrast, depth discontinuity, normal angle / convexity,
  pre-processing's learned boundary strength along the pair's shared boundary
  and the two superpixels' structure-class probabilities (``P_object``);
- :func:`pair_labels` turns GT instances into same-object labels of adjacent
  pairs (object–object pairs of one instance: 1; pairs across two instances or
  between an object and the layout / background: 0; background–background and
  impure superpixels: not used);
- :func:`train_merge_model` fits a random forest on the train split and
  :class:`MergeModel` stores it as arrays + JSON.

References
----------
Manen, Guillaumin, Van Gool, "Prime Object Proposals with Randomized Prim's
Algorithm", ICCV 2013 (the learned pairwise same-object probability).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np
from scipy import ndimage

from .config import config_to_dict
from .preprocess import (MISSING, PAIR_FEATURE_NAMES, Preprocessed, _boundary_pixels, _reduce_rgb, _rgb_to_lab,
                         pair_features, reduce_depth, work_camera)
from .scene import Frame

__all__ = ["RegionSegConfig", "RegionGraph", "MergeModel", "MergeTrainConfig", "MERGE_FEATURE_NAMES",
           "region_graph", "pair_labels", "train_merge_model", "candidate_best_iou", "SP_GEOMETRY_NAMES",
           "superpixel_geometry"]

#: Pair features of the merge model: pre-processing's pair features on the fine
#: superpixels, then the fine-specific ones.
MERGE_FEATURE_NAMES = PAIR_FEATURE_NAMES + (
    "coarse_boundary_mean", "coarse_boundary_max", "coarse_cross_frac",
    "pobj_min", "pobj_max", "pobj_absdiff", "class_agreement",
    "normal_angle_px", "ddepth_rel_max", "height_min", "height_max",
)


#: Columns of :attr:`RegionGraph.sp_geometry`.
SP_GEOMETRY_NAMES = ("depth", "metric_area", "x", "y", "z", "valid_frac")


def superpixel_geometry(sp: np.ndarray, depth: np.ndarray, points_room: np.ndarray, valid: np.ndarray,
                        pixel_area: float) -> np.ndarray:
    """Per-superpixel geometry (columns :data:`SP_GEOMETRY_NAMES`).

    Parameters
    ----------
    sp : (h, w) int superpixel labels 0..S-1; depth : (h, w) metres (0 missing);
    points_room : (h, w, 3) room-frame points; valid : (h, w) bool;
    pixel_area : float, ``1 / (fx * fy)`` of the labels' grid (a pixel at depth ``z`` covers
        ``z² · pixel_area`` m² facing the camera)

    Returns
    -------
    (S, 6) float64: mean depth, metric area (m²), mean room x / y / z of the valid points (NaN
    without any), fraction of valid pixels
    """
    L = np.asarray(sp).ravel()
    S = int(L.max()) + 1 if L.size else 0
    v = np.asarray(valid, bool).ravel()
    d = np.where(v, np.asarray(depth, np.float64).ravel(), 0.0)
    P = np.asarray(points_room, np.float64).reshape(-1, 3)
    cnt = np.bincount(L, minlength=S).astype(np.float64)
    nv = np.bincount(L, weights=v.astype(np.float64), minlength=S)
    cols = [np.bincount(L, weights=d, minlength=S), np.bincount(L, weights=d * d * float(pixel_area), minlength=S)]
    cols += [np.bincount(L, weights=np.where(v, P[:, k], 0.0), minlength=S) for k in range(3)]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = [c / nv for c in (cols[0], cols[2], cols[3], cols[4])]
    # pixels without a valid point count with the mean footprint of the valid ones
    area = np.where(nv > 0, cols[1] * cnt / np.maximum(nv, 1), np.nan)
    return np.column_stack([mean[0], area, mean[1], mean[2], mean[3], nv / np.maximum(cnt, 1)])


@dataclass(frozen=True)
class RegionSegConfig:
    """Over-segmentation of the region proposals.

    Attributes
    ----------
    scale : int
        Integer subsampling of the full image (2: 640×480 → 320×240).
    n_segments, compactness : int, float
        SLIC settings: ``n_segments`` superpixels for a 640×480 image, scaled with the
        image's area (so the superpixels cover the same share of any image).
    depth_weight, normal_weight : float
        Weights of log-depth and of the unit normal in the SLIC feature image
        (Lab colour has weight 1 per 10 units).
    """

    scale: int = 2
    n_segments: int = 4000
    compactness: float = 4.0
    depth_weight: float = 30.0
    normal_weight: float = 8.0


@dataclass
class RegionGraph:
    """Superpixel graph of one image at the proposals' resolution.

    Attributes
    ----------
    superpixels : (h, w) int32, labels 0..S-1 at resolution ``1 / scale``
    scale : int
    pairs : (E, 2) int32, adjacent superpixel pairs (i < j)
    features : (E, F) float64, :data:`MERGE_FEATURE_NAMES` (undefined → ``MISSING``)
    boundary_len : (E,) float64, pixels of shared boundary
    objectness : (S,) float64, pixel mean of ``P_object``
    points_room : (h, w, 3) float64, room frame (camera at 0; 0 where depth is missing)
    normals_room : (h, w, 3) float64
    valid : (h, w) bool, depth and normal defined
    floor_y : float, floor height in the room frame (NaN if unseen)
    full_shape : (H, W)
    sp_height : (S,) float64, mean height of each superpixel above the floor (NaN: unknown)
    sp_geometry : (S, 6) float64, per superpixel (columns :data:`SP_GEOMETRY_NAMES`): mean
        depth (m), metric area (m², each pixel's footprint at its depth facing the camera),
        the room-frame x / y / z of its valid points' mean (y as height above the floor
        when the floor is known) and the fraction of valid pixels; NaN where no point is
        valid (None on graphs built without it)
    """

    superpixels: np.ndarray
    scale: int
    pairs: np.ndarray
    features: np.ndarray
    boundary_len: np.ndarray
    objectness: np.ndarray
    points_room: np.ndarray
    normals_room: np.ndarray
    valid: np.ndarray
    floor_y: float
    full_shape: tuple
    sp_height: np.ndarray = None
    sp_geometry: np.ndarray = None

    @property
    def n_superpixels(self) -> int:
        return int(self.superpixels.max()) + 1 if self.superpixels.size else 0

    def superpixels_full(self) -> np.ndarray:
        """(H, W) int32 labels at full resolution (nearest)."""
        H, W = self.full_shape
        h, w = self.superpixels.shape
        r = np.minimum(np.arange(H) // self.scale, h - 1)
        c = np.minimum(np.arange(W) // self.scale, w - 1)
        return self.superpixels[np.ix_(r, c)]


def _work_index(n_out: int, scale_out: int, scale_in: int, n_in: int) -> np.ndarray:
    """Index into an image subsampled by ``scale_in`` of each pixel subsampled by ``scale_out``."""
    centre = np.arange(n_out) * scale_out + (scale_out - 1) / 2.0
    return np.clip((centre // scale_in).astype(np.int64), 0, n_in - 1)


def _upsample_normals(normals: np.ndarray, shape: tuple, scale_out: int, scale_in: int) -> np.ndarray:
    """Bilinear resampling of unit normals onto a finer grid, renormalised (0 where undefined)."""
    h, w = shape
    rr = (np.arange(h) * scale_out + (scale_out - 1) / 2.0 - (scale_in - 1) / 2.0) / scale_in
    cc = (np.arange(w) * scale_out + (scale_out - 1) / 2.0 - (scale_in - 1) / 2.0) / scale_in
    R, C = np.meshgrid(rr, cc, indexing="ij")
    out = np.stack([ndimage.map_coordinates(normals[..., k].astype(np.float64), [R, C], order=1, mode="nearest")
                    for k in range(3)], axis=-1)
    nrm = np.linalg.norm(out, axis=-1, keepdims=True)
    return np.where(nrm > 0.5, out / np.maximum(nrm, 1e-9), 0.0)


def _slic(lab: np.ndarray, depth: np.ndarray, normals: np.ndarray, cfg: RegionSegConfig) -> np.ndarray:
    from skimage.segmentation import slic

    valid = depth > 0
    logd = np.where(valid, np.log(np.maximum(depth, 1e-3)), 0.0)
    if valid.any():
        logd = np.where(valid, logd, np.median(logd[valid]))
    feat = np.concatenate([lab / 10.0, cfg.depth_weight * logd[..., None], cfg.normal_weight * normals],
                          axis=-1).astype(np.float64)
    span = float(feat.max() - feat.min()) or 1.0
    H, W = lab.shape[0] * cfg.scale, lab.shape[1] * cfg.scale
    n_seg = max(16, int(round(cfg.n_segments * H * W / (640 * 480))))
    seg = slic(feat, n_segments=n_seg, compactness=cfg.compactness / span, channel_axis=-1,
               convert2lab=False, start_label=0, enforce_connectivity=True)
    _, inv = np.unique(seg, return_inverse=True)
    return inv.reshape(seg.shape).astype(np.int32)


def region_graph(frame: Frame, pre: Preprocessed, cfg: RegionSegConfig = RegionSegConfig()) -> RegionGraph:
    """The proposals' superpixel graph of one frame.

    Parameters
    ----------
    frame : Frame (full-resolution RGB and depth; the filled depth where the frame has one)
    pre : Preprocessed with trained ``boundary`` and ``sp_probs`` (its room frame, floor
        height, working-resolution normals, boundary strengths and ``P_object``)
    cfg : RegionSegConfig

    Returns
    -------
    RegionGraph
    """
    if not isinstance(frame, Frame):
        raise ValueError(f"region_graph needs a scenelib Frame, got {type(frame).__name__}")
    s = int(cfg.scale)
    H, W = frame.camera.shape
    if s < 1 or H // s < 8 or W // s < 8:
        raise ValueError(f"RegionSegConfig.scale must leave at least 8×8 pixels, got {s} for {(H, W)}")
    probs = np.asarray(pre.sp_probs, np.float64)
    bnd = np.asarray(pre.boundary, np.float64)
    if (probs.size and not np.isfinite(probs).all()) or (bnd.size and not np.isfinite(bnd).all()):
        raise ValueError("region proposals need trained P_object and boundary strengths "
                         "(pre-processing ran without its classifiers)")
    cam = work_camera(frame.camera, s)
    depth = reduce_depth(np.where(np.isfinite(frame.depth), frame.depth, 0).astype(np.float32), s)
    lab = _rgb_to_lab(_reduce_rgb(frame.rgb, s))
    h, w = depth.shape
    normals = _upsample_normals(pre.normals, (h, w), s, pre.scale)
    sp = _slic(lab, depth, normals, cfg)
    n = int(sp.max()) + 1
    R = pre.R_room
    pts = (cam.rays() * depth[..., None]).astype(np.float64) @ R.T
    nrm = normals @ R.T
    valid = (depth > 0) & (np.linalg.norm(normals, axis=-1) > 0.5)
    pairs, pa, pb, edge = _boundary_pixels(sp)
    base = pair_features(sp, pairs, pa, pb, edge, lab, depth, pts, nrm, valid)
    E = len(pairs)
    L = sp.ravel()
    # pre-processing's superpixels, boundary strengths and class probabilities on this grid
    hw, ww = pre.superpixels.shape
    cl = pre.superpixels[np.ix_(_work_index(h, s, pre.scale, hw), _work_index(w, s, pre.scale, ww))].ravel()
    nc = int(pre.superpixels.max()) + 1
    cnt = np.bincount(L, minlength=n).astype(np.float64)
    cls = np.stack([np.bincount(L, weights=probs[cl, k], minlength=n) for k in range(probs.shape[1])], 1)
    cls /= np.maximum(cnt, 1)[:, None]
    pobj = cls[:, 3] if cls.shape[1] > 3 else np.zeros(n)
    if np.isfinite(pre.floor_y):
        hy = np.bincount(L, weights=np.where(valid.ravel(), pts.reshape(-1, 3)[:, 1] - pre.floor_y, 0), minlength=n)
        nv = np.bincount(L, weights=valid.ravel().astype(np.float64), minlength=n)
        with np.errstate(invalid="ignore", divide="ignore"):
            hgt = hy / nv
    else:
        hgt = np.full(n, np.nan)
    if E == 0:
        feats = np.empty((0, len(MERGE_FEATURE_NAMES)))
        blen = np.empty(0)
    else:
        ca, cb = cl[pa], cl[pb]
        cross = ca != cb
        lo, hi = np.minimum(ca, cb).astype(np.int64), np.maximum(ca, cb).astype(np.int64)
        ckeys = pre.pairs[:, 0].astype(np.int64) * nc + pre.pairs[:, 1] if len(pre.pairs) else np.empty(0, np.int64)
        order = np.argsort(ckeys)
        pos = np.searchsorted(ckeys[order], lo * nc + hi)
        pos = np.clip(pos, 0, max(len(ckeys) - 1, 0))
        found = cross & (len(ckeys) > 0)
        if len(ckeys):
            found &= ckeys[order][pos] == lo * nc + hi
        bpx = np.where(found, bnd[order][pos] if len(ckeys) else 0.0, 0.0)
        blen = np.bincount(edge, minlength=E).astype(np.float64)
        b_mean = np.bincount(edge, weights=bpx, minlength=E) / blen
        b_max = np.zeros(E)
        np.maximum.at(b_max, edge, bpx)
        cross_frac = np.bincount(edge, weights=cross.astype(np.float64), minlength=E) / blen
        i, j = pairs[:, 0], pairs[:, 1]
        agree = (cls[i] * cls[j]).sum(1)
        nf = nrm.reshape(-1, 3)
        vf = valid.ravel()
        both = vf[pa] & vf[pb]
        cosn = np.clip(np.einsum("ij,ij->i", nf[pa], nf[pb]), -1, 1)
        nb = np.bincount(edge, weights=both.astype(np.float64), minlength=E)
        with np.errstate(invalid="ignore", divide="ignore"):
            ang_px = np.degrees(np.bincount(edge, weights=np.where(both, np.arccos(cosn), 0.0), minlength=E) / nb)
        d = depth.ravel().astype(np.float64)
        dboth = (d[pa] > 0) & (d[pb] > 0)
        rel = np.where(dboth, np.abs(d[pa] - d[pb]) / np.maximum(np.minimum(d[pa], d[pb]), 1e-3), 0.0)
        rel_max = np.zeros(E)
        np.maximum.at(rel_max, edge, rel)
        h_min, h_max = np.fmin(hgt[i], hgt[j]), np.fmax(hgt[i], hgt[j])
        extra = np.column_stack([b_mean, b_max, cross_frac, np.minimum(pobj[i], pobj[j]),
                                 np.maximum(pobj[i], pobj[j]), np.abs(pobj[i] - pobj[j]), agree,
                                 ang_px, rel_max, h_min, h_max])
        extra = np.where(np.isfinite(extra), extra, MISSING)
        feats = np.concatenate([base, extra], axis=1)
    geom = superpixel_geometry(sp, depth, pts, valid, 1.0 / (cam.fx * cam.fy))
    if np.isfinite(pre.floor_y):
        geom[:, 3] -= pre.floor_y
    return RegionGraph(superpixels=sp, scale=s, pairs=pairs, features=feats, boundary_len=blen,
                       objectness=np.clip(pobj, 0, 1), points_room=pts, normals_room=nrm, valid=valid,
                       floor_y=float(pre.floor_y), full_shape=(H, W), sp_height=hgt, sp_geometry=geom)


def _instances_at(instances: np.ndarray, shape: tuple, scale: int) -> np.ndarray:
    """GT instance ids sampled at the centres of the ``scale``-subsampled grid."""
    h, w = shape
    H, W = instances.shape
    r = np.minimum(np.arange(h) * scale + scale // 2, H - 1)
    c = np.minimum(np.arange(w) * scale + scale // 2, W - 1)
    return np.asarray(instances)[np.ix_(r, c)]


def pair_labels(graph: RegionGraph, instances: np.ndarray, *, min_purity: float = 0.6) -> np.ndarray:
    """Same-object labels of the graph's adjacent pairs from a GT instance map.

    Parameters
    ----------
    graph : RegionGraph
    instances : (H, W) int, GT instance id per pixel (0 = no object)
    min_purity : float, a superpixel whose most frequent instance (or background)
        covers less than this fraction of it labels none of its pairs

    Returns
    -------
    (E,) int64: 1 both superpixels mostly the same object, 0 two different objects or an
    object and background, -1 not used (background–background or impure).
    """
    inst = np.asarray(instances)
    if inst.ndim != 2 or inst.shape != tuple(graph.full_shape):
        raise ValueError(f"instances must be an (H, W) = {tuple(graph.full_shape)} map, got {inst.shape}")
    g = _instances_at(inst, graph.superpixels.shape, graph.scale).ravel().astype(np.int64)
    L = graph.superpixels.ravel().astype(np.int64)
    n = graph.n_superpixels
    ids, gi = np.unique(g, return_inverse=True)
    cont = np.zeros((n, len(ids)))
    np.add.at(cont, (L, gi), 1.0)
    major = ids[np.argmax(cont, axis=1)]
    purity = cont.max(axis=1) / np.maximum(cont.sum(axis=1), 1)
    i, j = graph.pairs[:, 0], graph.pairs[:, 1]
    oi, oj = major[i] > 0, major[j] > 0
    y = np.where(oi & oj & (major[i] == major[j]), 1, 0).astype(np.int64)
    y[~oi & ~oj] = -1
    y[(purity[i] < min_purity) | (purity[j] < min_purity)] = -1
    return y


@dataclass(frozen=True)
class MergeTrainConfig:
    """Training of the merge model and of the proposals' ranking (random forests, as
    pre-processing's classifiers).

    Attributes
    ----------
    n_trees, max_depth, min_leaf : forest settings
    max_pairs : int, labelled pairs kept at most (uniform subsample)
    folds : int, image-grouped folds: the merge probabilities that the ranking is trained
        on, and the held-out figures, come from forests that did not see the image
    rank_images : int, images (the first ones) whose candidate regions train the ranking
    max_candidates : int, candidate regions kept at most for the ranking
    seed : int
    """

    n_trees: int = 30
    max_depth: int = 14
    min_leaf: int = 5
    max_pairs: int = 120000
    folds: int = 2
    rank_images: int = 60
    max_candidates: int = 60000
    seed: int = 0


@dataclass
class MergeModel:
    """P(two adjacent superpixels belong to one object) from their pair features, and the
    ranking of candidate regions.

    Attributes
    ----------
    forest : scenelib.training.TreeEnsemble over :data:`MERGE_FEATURE_NAMES`
    ranker : TreeEnsemble over :data:`scenelib.regions.CANDIDATE_FEATURE_NAMES` with classes
        0 (best IoU with a GT object < 0.5), 1 (0.5–0.7), 2 (≥ 0.7); None: heuristic ranking
    seg_cfg : RegionSegConfig the graphs were built with (used at test time)
    report : dict, training figures
    """

    forest: object
    ranker: object = None
    seg_cfg: RegionSegConfig = RegionSegConfig()
    report: dict = field(default_factory=dict)

    #: model part name (``ws.save_model(model_id, PART, ...)``)
    PART = "region_merge"
    FORMAT = "scene3d.region_merge/2"

    def predict(self, features: np.ndarray) -> np.ndarray:
        """(E,) float64 same-object probability of (E, F) pair features."""
        X = np.asarray(features, np.float64)
        if X.ndim != 2 or X.shape[1] != len(MERGE_FEATURE_NAMES):
            raise ValueError(f"merge features must be (E, {len(MERGE_FEATURE_NAMES)}), got {X.shape}")
        if len(X) == 0:
            return np.empty(0)
        p = self.forest.predict_proba(X)
        classes = list(self.forest.classes)
        return p[:, classes.index(1)] if 1 in classes else np.zeros(len(X))

    def rank(self, features: np.ndarray) -> np.ndarray:
        """(K,) score of (K, F) candidate features: P(IoU ≥ 0.5) + P(IoU ≥ 0.7) with a GT object."""
        from .regions import CANDIDATE_FEATURE_NAMES

        X = np.asarray(features, np.float64)
        if X.ndim != 2 or X.shape[1] != len(CANDIDATE_FEATURE_NAMES):
            raise ValueError(f"candidate features must be (K, {len(CANDIDATE_FEATURE_NAMES)}), got {X.shape}")
        if self.ranker is None:
            raise ValueError("this merge model has no trained ranking")
        if len(X) == 0:
            return np.empty(0)
        names = list(getattr(self.ranker, "feature_names", None) or CANDIDATE_FEATURE_NAMES)
        if names != list(CANDIDATE_FEATURE_NAMES):   # a ranking trained on an earlier subset of the features
            X = X[:, [CANDIDATE_FEATURE_NAMES.index(n) for n in names]]
        p = self.forest_proba(self.ranker, X)
        return p[:, 1] + 2.0 * p[:, 2]

    @staticmethod
    def forest_proba(forest, X) -> np.ndarray:
        """Class probabilities with columns 0, 1, 2 (classes the forest never saw: 0)."""
        p = forest.predict_proba(X)
        out = np.zeros((len(X), 3))
        for col, c in enumerate(forest.classes):
            out[:, int(c)] = p[:, col]
        return out

    def to_store(self) -> tuple[dict[str, np.ndarray], dict]:
        fa, fmeta = self.forest.to_store()
        arrays = {f"merge_{k}": v for k, v in fa.items()}
        rmeta = None
        if self.ranker is not None:
            ra, rmeta = self.ranker.to_store()
            arrays.update({f"rank_{k}": v for k, v in ra.items()})
        return arrays, {"format": self.FORMAT, "forest": fmeta, "ranker": rmeta,
                        "seg_cfg": config_to_dict(self.seg_cfg), "feature_names": list(MERGE_FEATURE_NAMES),
                        "report": self.report}

    @classmethod
    def from_store(cls, arrays: dict, attrs: dict) -> "MergeModel":
        from .regions import CANDIDATE_FEATURE_NAMES
        from .training import TreeEnsemble

        if attrs.get("format") != cls.FORMAT:
            raise ValueError(f"region merge model must have format {cls.FORMAT!r}, got {attrs.get('format')!r}: "
                             "retrain it with `scene3d train`")
        names = list(attrs.get("feature_names", []))
        if names != list(MERGE_FEATURE_NAMES):
            raise ValueError("region merge model was trained on other pair features "
                             f"({len(names)} columns): retrain it with `scene3d train`")
        known = set(RegionSegConfig.__dataclass_fields__)
        seg = RegionSegConfig(**{k: v for k, v in dict(attrs.get("seg_cfg") or {}).items() if k in known})
        forest = TreeEnsemble.from_store({k[6:]: v for k, v in arrays.items() if k.startswith("merge_")},
                                         attrs["forest"])
        ranker = None
        if attrs.get("ranker") is not None:
            ranker = TreeEnsemble.from_store({k[5:]: v for k, v in arrays.items() if k.startswith("rank_")},
                                             attrs["ranker"])
            unknown = sorted(set(ranker.feature_names) - set(CANDIDATE_FEATURE_NAMES))
            if unknown:
                raise ValueError(f"region ranking was trained on candidate features this code does not compute "
                                 f"({', '.join(unknown)}): retrain it with `scene3d train`")
        return cls(forest, ranker, seg, dict(attrs.get("report") or {}))


def _binary_figures(y: np.ndarray, p: np.ndarray) -> dict:
    pred = p >= 0.5
    tp = int(np.count_nonzero(pred & (y == 1)))
    fp = int(np.count_nonzero(pred & (y == 0)))
    fn = int(np.count_nonzero(~pred & (y == 1)))
    acc = float(np.mean(pred == (y == 1))) if len(y) else float("nan")
    return {"pairs": int(len(y)), "positives": int(np.count_nonzero(y == 1)), "accuracy": acc,
            "precision": tp / (tp + fp) if tp + fp else None, "recall": tp / (tp + fn) if tp + fn else None}


def candidate_best_iou(cands: np.ndarray, sp_full: np.ndarray, instances: np.ndarray) -> np.ndarray:
    """(K,) best pixel IoU of each superpixel-set candidate with a GT object (instances > 0)."""
    inst = np.asarray(instances)
    S = cands.shape[1]
    ids, inv = np.unique(inst.ravel(), return_inverse=True)
    cont = np.zeros((S, len(ids)))
    np.add.at(cont, (np.asarray(sp_full).ravel(), inv.ravel()), 1.0)
    obj = ids > 0
    if not obj.any() or len(cands) == 0:
        return np.zeros(len(cands))
    cf = cands.astype(np.float64)
    inter = cf @ cont[:, obj]
    area = cf @ cont.sum(axis=1)
    gt_area = cont[:, obj].sum(axis=0)
    iou = inter / np.maximum(area[:, None] + gt_area[None, :] - inter, 1e-12)
    return iou.max(axis=1)


def train_merge_model(samples: Iterable, cfg: MergeTrainConfig = MergeTrainConfig(),
                      seg_cfg: RegionSegConfig = RegionSegConfig(), region_cfg=None, *,
                      progress: Callable[[int], None] | None = None) -> MergeModel:
    """Learn the merge weights and the ranking of candidate regions from GT instances.

    Parameters
    ----------
    samples : iterable of (Frame with ``instances``, Preprocessed with trained classifiers)
    cfg : MergeTrainConfig
    seg_cfg : RegionSegConfig of the graphs (stored with the model)
    region_cfg : scenelib.regions.RegionConfig of the candidates the ranking learns from
        (default: the default config)
    progress : called with the number of images done

    Returns
    -------
    MergeModel with figures in its report: merge accuracy / precision / recall on pairs of
    images their forest did not see (``held_out``), the ranking's training classes.

    Raises
    ------
    ValueError
        If the samples give no labelled pair of either class.

    Notes
    -----
    The ranking is trained on the candidate regions of the first ``rank_images``
    images, generated exactly as at test time but with merge probabilities from the
    forest of the other folds (so they are as noisy as on unseen images); a candidate's
    class is its best IoU with a GT object (< 0.5, 0.5–0.7, ≥ 0.7).
    """
    from .regions import CANDIDATE_FEATURE_NAMES, RegionConfig, object_candidate_pool
    from .training import TrainConfig, train_forest

    rcfg = region_cfg if region_cfg is not None else RegionConfig()
    Xs, ys, gs, kept = [], [], [], []
    k = -1
    for k, (frame, pre) in enumerate(samples):
        if frame.instances is None:
            raise ValueError(f"image {frame.image_id!r} has no instance map: merge training needs GT instances")
        g = region_graph(frame, pre, seg_cfg)
        y = pair_labels(g, frame.instances)
        use = y >= 0
        Xs.append(g.features[use])
        ys.append(y[use])
        gs.append(np.full(int(use.sum()), k))
        if k < cfg.rank_images:
            kept.append((k, g, np.asarray(frame.instances)))
        if progress is not None:
            progress(k + 1)
    if not Xs:
        raise ValueError("merge training needs at least one image")
    X, y, grp = np.concatenate(Xs), np.concatenate(ys), np.concatenate(gs)
    if len(np.unique(y)) < 2:
        raise ValueError(f"merge training found labelled pairs of one class only ({len(y)} pairs, "
                         f"{int(np.count_nonzero(y == 1))} same-object) in {k + 1} images")
    rng = np.random.default_rng(cfg.seed)
    if len(y) > cfg.max_pairs:
        keep = np.sort(rng.choice(len(y), cfg.max_pairs, replace=False))
        X, y, grp = X[keep], y[keep], grp[keep]
    tcfg = TrainConfig(n_trees=cfg.n_trees, max_depth=cfg.max_depth, min_leaf=cfg.min_leaf, seed=cfg.seed)
    n_img = k + 1
    folds = min(max(int(cfg.folds), 2), n_img)
    fold_of = np.arange(n_img) % folds if n_img >= 2 else np.zeros(n_img, np.int64)
    report: dict = {"images": int(n_img), "pairs": int(len(y)), "positives": int(np.count_nonzero(y == 1))}
    fold_models: dict[int, MergeModel] = {}
    if n_img >= 2:
        p_held = np.full(len(y), np.nan)
        for f in range(folds):
            tr = fold_of[grp] != f
            if len(np.unique(y[tr])) < 2:
                continue
            fold_models[f] = MergeModel(train_forest(X[tr], y[tr], tcfg, MERGE_FEATURE_NAMES), None, seg_cfg)
            p_held[~tr] = fold_models[f].predict(X[~tr])
        ok = np.isfinite(p_held)
        if ok.any():
            report["held_out"] = {**_binary_figures(y[ok], p_held[ok]), "folds": int(folds)}
    forest = train_forest(X, y, tcfg, MERGE_FEATURE_NAMES)
    full = MergeModel(forest, None, seg_cfg)
    report["train"] = _binary_figures(y, full.predict(X))
    # the ranking, from candidates generated with merge probabilities of unseen-image quality
    RX, RY = [], []
    for k, g, inst in kept:
        m = fold_models.get(int(fold_of[k]), full)
        sp_full, _, cands, _, feats = object_candidate_pool(g, m.predict(g.features), rcfg,
                                                            np.random.default_rng([cfg.seed, k]))
        best = candidate_best_iou(cands, sp_full, inst)
        RX.append(feats)
        RY.append(np.where(best >= 0.7, 2, np.where(best >= 0.5, 1, 0)))
    ranker = None
    if RX:
        RXa, RYa = np.concatenate(RX), np.concatenate(RY)
        if len(RYa) > cfg.max_candidates:
            keep = np.sort(rng.choice(len(RYa), cfg.max_candidates, replace=False))
            RXa, RYa = RXa[keep], RYa[keep]
        report["ranking"] = {"images": len(kept), "candidates": int(len(RYa)),
                             "iou_ge50": int(np.count_nonzero(RYa >= 1)), "iou_ge70": int(np.count_nonzero(RYa == 2))}
        if len(np.unique(RYa)) >= 2:
            ranker = train_forest(RXa, RYa, tcfg, CANDIDATE_FEATURE_NAMES)
    return MergeModel(forest, ranker, seg_cfg, report)
