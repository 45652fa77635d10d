"""Training of the pre-processing classifiers and the layout plane SVMs.

Everything trained here serialises to numpy arrays + JSON (never pickle):

- :class:`TreeEnsemble` — a random forest exported from scikit-learn as
  flat node arrays (``feature, threshold, left, right, value``) and evaluated
  with numpy; used for the superpixel boundary strength and the
  floor / wall / ceiling / object structure classes;
- :class:`scenelib.layout.PlaneModels` — the five linear SVMs on f1…f12
  (coef / intercept / standardisation) and the plane-position prior f12.

Training data come from frames with ground truth (``SceneModel``): the
ground truth is rendered at the working resolution to give per-pixel
structure classes and segment ids (objects by id, layout surfaces by index).

References
----------
Guo, Zou, Hoiem, §3.1 (boundary likelihoods, P_object), §3.2 (one linear
SVM per layout class, trained on planes matched to ground-truth planes).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np

from .config import config_to_dict
from .layout import STANDARD_CLIP as _CLIP
from .layout import FAMILIES, LayoutConfig, PlaneModels, camera_plane_to_room, scan_planes, svm_input
from .preprocess import (PAIR_FEATURE_NAMES, SP_FEATURE_NAMES, STRUCTURE_CLASSES, PreprocessConfig,
                         Preprocessed, PreprocessModels, preprocess_features)
from .render import render
from .scene import Frame, SceneModel

__all__ = [
    "TreeEnsemble",
    "TrainConfig",
    "TrainedModels",
    "ImageSamples",
    "image_samples",
    "sensor_augment",
    "train_forest",
    "plane_prior",
    "label_candidates",
    "train_plane_svms",
    "train_models",
]


# --------------------------------------------------------------------------- forests as arrays
@dataclass
class TreeEnsemble:
    """A forest of binary decision trees stored as flat arrays.

    Node ``k`` splits on ``X[:, feature[k]] <= threshold[k]`` → ``left[k]``
    else ``right[k]``; leaves have ``left == -1`` and class distribution
    ``value[k]``. ``roots`` are the root node of each tree. Prediction is the
    mean leaf distribution over the trees (a random forest).

    Attributes
    ----------
    feature : (K,) int32, threshold : (K,) float64, left, right : (K,) int32
    value : (K, C) float64 (rows sum to 1 at leaves), roots : (T,) int32
    """

    feature: np.ndarray
    threshold: np.ndarray
    left: np.ndarray
    right: np.ndarray
    value: np.ndarray
    roots: np.ndarray
    classes: list = field(default_factory=list)
    feature_names: list = field(default_factory=list)

    @classmethod
    def from_sklearn(cls, forest, classes=None, feature_names=None) -> "TreeEnsemble":
        """Export a fitted ``RandomForestClassifier`` / ``ExtraTreesClassifier``."""
        feats, thr, lefts, rights, vals, roots = [], [], [], [], [], []
        off = 0
        for est in forest.estimators_:
            t = est.tree_
            n = t.node_count
            roots.append(off)
            leaf = t.children_left == -1
            feats.append(np.where(leaf, 0, t.feature).astype(np.int32))
            thr.append(np.where(leaf, 0.0, t.threshold))
            lefts.append(np.where(leaf, -1, t.children_left + off).astype(np.int32))
            rights.append(np.where(leaf, -1, t.children_right + off).astype(np.int32))
            v = t.value[:, 0, :].astype(np.float64)
            vals.append(v / np.maximum(v.sum(1, keepdims=True), 1e-12))
            off += n
        return cls(np.concatenate(feats), np.concatenate(thr), np.concatenate(lefts), np.concatenate(rights),
                   np.concatenate(vals), np.array(roots, np.int32),
                   list(classes if classes is not None else [int(c) for c in forest.classes_]),
                   list(feature_names or []))

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """Class probabilities of (N, F) samples → (N, C) float64."""
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2:
            raise ValueError(f"features must be (N, F), got {X.shape}")
        nf = int(self.feature.max()) + 1 if len(self.feature) else 0
        if self.feature_names and X.shape[1] != len(self.feature_names):
            raise ValueError(f"features must have {len(self.feature_names)} columns, got {X.shape[1]}")
        if X.shape[1] < nf:
            raise ValueError(f"features need at least {nf} columns, got {X.shape[1]}")
        if len(X) == 0:
            return np.empty((0, self.value.shape[1]))
        node = np.broadcast_to(self.roots[None, :], (len(X), len(self.roots))).copy()
        rows = np.arange(len(X))[:, None]
        for _ in range(64):
            lf = self.left[node]
            inner = lf >= 0
            if not inner.any():
                break
            go_left = X[rows, self.feature[node]] <= self.threshold[node]
            node = np.where(inner, np.where(go_left, lf, self.right[node]), node)
        return self.value[node].mean(axis=1)

    def to_store(self) -> tuple[dict[str, np.ndarray], dict]:
        return ({"feature": self.feature, "threshold": self.threshold, "left": self.left, "right": self.right,
                 "value": self.value, "roots": self.roots},
                {"format": "scene3d.forest/1", "classes": list(self.classes),
                 "feature_names": list(self.feature_names)})

    @classmethod
    def from_store(cls, arrays: dict, attrs: dict) -> "TreeEnsemble":
        if attrs.get("format") != "scene3d.forest/1":
            raise ValueError(f"forest model must have format 'scene3d.forest/1', got {attrs.get('format')!r}")
        return cls(np.asarray(arrays["feature"], np.int32), np.asarray(arrays["threshold"], np.float64),
                   np.asarray(arrays["left"], np.int32), np.asarray(arrays["right"], np.int32),
                   np.asarray(arrays["value"], np.float64), np.asarray(arrays["roots"], np.int32),
                   list(attrs.get("classes", [])), list(attrs.get("feature_names", [])))


# --------------------------------------------------------------------------- configuration / bundle
@dataclass(frozen=True)
class TrainConfig:
    """Training settings.

    Parameters
    ----------
    n_trees, max_depth, min_leaf : forest settings (both classifiers)
    folds : int, image-grouped folds for held-out figures and for the
        out-of-fold class probabilities the plane SVMs are trained on
    svm_c : float, LinearSVC C
    prior_bandwidth : float, metres, kernel width of the f12 position prior
    augment : int
        Sensor-corrupted copies of every training image (:func:`sensor_augment`:
        colour, depth noise, missing depth) added to the training samples of
        all classifiers, so that models trained on rendered frames hold on
        real sensors. Copies share their image's fold. 0: none.
    seed : int
    """

    n_trees: int = 40
    max_depth: int = 14
    min_leaf: int = 3
    folds: int = 3
    svm_c: float = 1.0
    prior_bandwidth: float = 0.15
    augment: int = 1
    seed: int = 0


@dataclass
class TrainedModels:
    """All models of pre-processing and layout, with their training figures."""

    boundary: TreeEnsemble
    structure: TreeEnsemble
    planes: PlaneModels
    report: dict = field(default_factory=dict)
    preprocess_cfg: PreprocessConfig = PreprocessConfig()
    layout_cfg: LayoutConfig = LayoutConfig()

    @property
    def preprocess_models(self) -> PreprocessModels:
        return PreprocessModels(self.boundary, self.structure)

    #: names under which the parts are stored (``ws.save_model(model_id, name, ...)``)
    PARTS = ("boundary", "structure", "plane_svms", "training_report")

    def to_parts(self) -> dict[str, tuple[dict[str, np.ndarray], dict]]:
        """``{name: (arrays, json-attrs)}`` for the model store."""
        b_a, b_m = self.boundary.to_store()
        s_a, s_m = self.structure.to_store()
        p_a, p_m = self.planes.to_store()
        cfgs = {"preprocess_cfg": config_to_dict(self.preprocess_cfg), "layout_cfg": config_to_dict(self.layout_cfg)}
        return {"boundary": (b_a, {**b_m, **cfgs}), "structure": (s_a, {**s_m, **cfgs}),
                "plane_svms": (p_a, {**p_m, **cfgs}), "training_report": ({}, dict(self.report))}

    @classmethod
    def from_parts(cls, load: Callable[[str], tuple[dict, dict]]) -> "TrainedModels":
        """Rebuild from a loader ``name -> (arrays, attrs)`` (e.g. ``lambda n: ws.load_model(mid, n)``)."""
        b_a, b_m = load("boundary")
        s_a, s_m = load("structure")
        p_a, p_m = load("plane_svms")
        try:
            _, rep = load("training_report")
        except Exception:  # noqa: BLE001 - the report is optional
            rep = {}
        pcfg = _config_from_dict(PreprocessConfig, b_m.get("preprocess_cfg", {}))
        lcfg = _config_from_dict(LayoutConfig, p_m.get("layout_cfg", {}))
        return cls(TreeEnsemble.from_store(b_a, b_m), TreeEnsemble.from_store(s_a, s_m),
                   PlaneModels.from_store(p_a, p_m), rep, pcfg, lcfg)


def _config_from_dict(cls, d: dict):
    """A frozen config from its stored JSON dict (lists back to tuples; fields
    the stored dict lacks keep their defaults)."""
    import dataclasses

    kw = {}
    for f in dataclasses.fields(cls):
        if f.name in d:
            v = d[f.name]
            kw[f.name] = tuple(v) if isinstance(v, list) else v
    unknown = sorted(set(d) - {f.name for f in dataclasses.fields(cls)})
    if unknown:
        raise ValueError(f"stored {cls.__name__} has unknown fields {unknown}; retrain with `scene3d train`")
    return cls(**kw)


# --------------------------------------------------------------------------- sensor augmentation
def _smooth_field(shape: tuple[int, int], scale: float, rng: np.random.Generator) -> np.ndarray:
    """A smooth random field in [0, 1] with blobs about ``scale`` pixels wide."""
    from scipy import ndimage

    f = ndimage.gaussian_filter(rng.standard_normal(shape), max(scale, 1.0))
    f -= f.min()
    return f / max(f.max(), 1e-12)


def sensor_augment(frame: Frame, rng: np.random.Generator | int | None = None) -> Frame:
    """A copy of a rendered frame corrupted as a real RGB-D sensor corrupts it.

    Colour: per-channel gains (white balance, 0.75–1.25), a gamma (0.6–1.6),
    brightness, and pixel noise (σ 2–8 grey levels). Depth (Kinect-like):
    noise with σ = k·z² (k 1–4 mm/m²), and missing depth — pixels beyond a
    maximum range (3.5–8 m), a band along depth discontinuities (the
    projector's shadow), dark surfaces (the IR pattern is lost on black),
    random blobs (reflective / absorbing materials), and a border band (the
    registered depth of a Kinect misses one or two image edges). The ground
    truth is unchanged (the geometry is).

    Returns
    -------
    Frame with the corrupted ``rgb``, ``depth`` = ``depth_raw`` (no filled depth,
    as from a sensor), the same camera, labels and instances; ``image_id`` gets
    an ``~aug`` suffix.
    """
    from scipy import ndimage

    rng = np.random.default_rng(rng)
    h, w = frame.depth.shape
    src = frame.depth_raw if frame.depth_raw is not None and (frame.depth_raw > 0).mean() > 0.2 else frame.depth
    z = np.asarray(src, np.float64).copy()
    # colour
    rgb = frame.rgb.astype(np.float64) / 255.0
    rgb = rgb * rng.uniform(0.75, 1.25, 3) * rng.uniform(0.7, 1.2)
    rgb = np.clip(rgb, 0, 1) ** rng.uniform(0.6, 1.6)
    rgb = rgb * 255.0 + rng.normal(0, rng.uniform(2, 8), rgb.shape)
    rgb = np.clip(rgb, 0, 255).astype(np.uint8)
    # depth noise growing with z²
    valid = z > 0
    z[valid] += rng.normal(0, 1, int(valid.sum())) * rng.uniform(0.001, 0.004) * z[valid] ** 2
    miss = ~valid | (z > rng.uniform(3.5, 8.0))
    # shadows along depth discontinuities
    zz = np.where(valid, z, 0)
    jump = np.zeros_like(valid)
    jump[:, 1:] |= np.abs(np.diff(zz, axis=1)) > 0.05 * np.maximum(zz[:, 1:], 1e-3)
    jump[1:, :] |= np.abs(np.diff(zz, axis=0)) > 0.05 * np.maximum(zz[1:, :], 1e-3)
    width = max(1, int(round(w / 160 * rng.uniform(0.3, 1.2))))
    miss |= ndimage.binary_dilation(jump, iterations=width)
    # dark surfaces
    grey = frame.rgb.mean(axis=2)
    miss |= (grey < rng.uniform(20, 60)) & (_smooth_field((h, w), w / 80, rng) > rng.uniform(0.2, 0.6))
    # blobs
    blobs = _smooth_field((h, w), w / rng.uniform(15, 40), rng)
    miss |= blobs > np.quantile(blobs, 1.0 - rng.uniform(0.02, 0.2))
    # registration border
    for side in rng.choice(4, size=int(rng.integers(0, 3)), replace=False):
        b = int(rng.uniform(0.01, 0.06) * (w if side < 2 else h))
        if side == 0:
            miss[:, :b] = True
        elif side == 1:
            miss[:, w - b:] = True
        elif side == 2:
            miss[:b] = True
        else:
            miss[h - b:] = True
    depth = np.where(miss, 0, z).astype(np.float32)
    if (depth > 0).mean() < 0.05:              # keep a usable frame
        depth = np.where(valid, np.asarray(src, np.float32), 0).astype(np.float32)
    return Frame(rgb=rgb, depth=depth, camera=frame.camera, depth_raw=depth.copy(), labels=frame.labels,
                 instances=frame.instances, image_id=f"{frame.image_id}~aug", gravity=frame.gravity)


# --------------------------------------------------------------------------- samples from ground truth
#: structure class index of each layout label (floor 0, wall 1, ceiling 2)
_LAYOUT_TO_CLASS = np.array([-1, 0, 2, 1, 1, 1])


@dataclass
class ImageSamples:
    """Training samples of one image."""

    pre: Preprocessed
    sp_class: np.ndarray        # (n,) int, structure class (-1 = ignore)
    pair_boundary: np.ndarray   # (E,) int, 1 if the pair straddles a GT segment boundary (-1 ignore)
    gt_planes: list             # [(label, offset, angle_deg)] under the estimated frame


def _majority(values: np.ndarray, groups: np.ndarray, n: int, ignore: int = -1) -> np.ndarray:
    """Most frequent value per group (ignoring ``ignore``); -1 where a group has none."""
    m = values != ignore
    out = np.full(n, -1, np.int64)
    if not m.any():
        return out
    v, g = values[m], groups[m]
    uv, inv = np.unique(v, return_inverse=True)
    counts = np.zeros((n, len(uv)), np.int64)
    np.add.at(counts, (g, inv), 1)
    has = counts.sum(1) > 0
    out[has] = uv[np.argmax(counts[has], axis=1)]
    return out


def image_samples(frame: Frame, gt: SceneModel, cfg: PreprocessConfig = PreprocessConfig()) -> ImageSamples:
    """Pre-process a training frame and derive its targets from the ground truth.

    Per-pixel targets come from rendering ``gt`` at the working resolution:
    an object pixel is class "object" and segment ``object id``; a layout
    pixel is floor / wall / ceiling and segment ``surface index``.
    Superpixel targets are majorities; a pair is a boundary when its two
    superpixels' majority segments differ.
    """
    pre = preprocess_features(frame, cfg)
    cam = pre.work_camera
    rend = render(gt, cam)
    cls_px = np.where(rend.instance >= 0, 3, _LAYOUT_TO_CLASS[np.clip(rend.layout, 0, 5)])
    cls_px = np.where((rend.instance < 0) & (rend.layout == 0), -1, cls_px)
    seg_px = np.where(rend.instance >= 0, rend.instance.astype(np.int64),
                      np.where(rend.surface >= 0, 1_000_000 + rend.surface.astype(np.int64), -1))
    sp = pre.superpixels.ravel()
    n = pre.n_superpixels
    sp_class = _majority(cls_px.ravel().astype(np.int64), sp, n)
    sp_seg = _majority(seg_px.ravel(), sp, n)
    i, j = pre.pairs[:, 0], pre.pairs[:, 1]
    pb = np.where((sp_seg[i] < 0) | (sp_seg[j] < 0), -1, (sp_seg[i] != sp_seg[j]).astype(np.int64))
    planes = []
    for s in gt.layouts:
        axis, off, ang = camera_plane_to_room(pre.R_room, s.plane)
        planes.append((int(s.label), float(off), float(ang), int(axis)))
    return ImageSamples(pre, sp_class, pb, planes)


# --------------------------------------------------------------------------- fitting
def train_forest(X: np.ndarray, y: np.ndarray, cfg: TrainConfig, feature_names=(), classes=None) -> TreeEnsemble:
    """Fit a random forest and export it as a :class:`TreeEnsemble`."""
    from sklearn.ensemble import RandomForestClassifier

    rf = RandomForestClassifier(n_estimators=cfg.n_trees, max_depth=cfg.max_depth, min_samples_leaf=cfg.min_leaf,
                                class_weight="balanced_subsample", n_jobs=1, random_state=cfg.seed)
    rf.fit(X, y)
    te = TreeEnsemble.from_sklearn(rf, feature_names=list(feature_names))
    if classes is not None and len(te.classes) != len(classes):
        # classes absent from y: pad the value columns so column k is class k
        full = np.zeros((len(te.value), len(classes)))
        for col, c in enumerate(te.classes):
            full[:, int(c)] = te.value[:, col]
        te.value = full
        te.classes = list(range(len(classes)))
    return te


def _folds(groups: np.ndarray, k: int) -> list[np.ndarray]:
    ug = np.unique(groups)
    k = max(2, min(k, len(ug)))
    return [np.isin(groups, ug[f::k]) for f in range(k)]


def _oof_proba(X, y, groups, cfg: TrainConfig, n_classes: int, names) -> np.ndarray:
    """Out-of-fold class probabilities (image-grouped folds)."""
    out = np.zeros((len(X), n_classes))
    if len(np.unique(groups)) < 2:
        return train_forest(X, y, cfg, names, list(range(n_classes))).predict_proba(X)
    for test in _folds(groups, cfg.folds):
        te = train_forest(X[~test], y[~test], cfg, names, list(range(n_classes)))
        out[test] = te.predict_proba(X[test])
    return out


def plane_prior(gt_offsets: dict[int, list[float]], bandwidth: float = 0.15,
                grid: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """f12: per-class Gaussian-kernel density of ground-truth plane offsets.

    Returns
    -------
    grid : (G,) float64 offsets (m), logpdf : (5, G) float64
    """
    grid = np.arange(-12.0, 12.0 + 1e-9, 0.02) if grid is None else np.asarray(grid, float)
    logpdf = np.zeros((5, len(grid)))
    for label in range(1, 6):
        o = np.asarray(gt_offsets.get(label, []), float)
        if len(o) == 0:
            logpdf[label - 1] = np.log(1e-6)
            continue
        z = (grid[:, None] - o[None, :]) / bandwidth
        pdf = np.exp(-0.5 * z * z).sum(1) / (len(o) * bandwidth * np.sqrt(2 * np.pi))
        logpdf[label - 1] = np.log(pdf + 1e-6)
    return grid, logpdf


def label_candidates(labels: np.ndarray, offsets: np.ndarray, gt_planes: list, cfg: LayoutConfig,
                     max_angle_deg: float = 10.0) -> np.ndarray:
    """1 where a candidate lies within ``match_dist`` of a GT plane of its class."""
    y = np.zeros(len(labels), np.int64)
    for k, (l, o) in enumerate(zip(labels, offsets)):
        axis = FAMILIES[int(l)][0]
        for gl, go, ga, gax in gt_planes:
            if gl == l and gax == axis and ga < max_angle_deg and abs(go - o) < cfg.match_dist:
                y[k] = 1
                break
    return y


_MIN_SCALE = 0.5


def _fit_svm(X: np.ndarray, y: np.ndarray, C: float, seed: int):
    from sklearn.svm import LinearSVC

    mean = X.mean(0)
    # a floor on the spread: a feature (nearly) constant in training must not
    # blow up on a test plane (the inputs are logs, so 0.5 is a factor of 1.6)
    scale = np.maximum(X.std(0), _MIN_SCALE)
    if len(np.unique(y)) < 2:
        # one class only: a constant decision (positive if all positive)
        return mean, scale, np.zeros(X.shape[1]), (1.0 if (len(y) and y[0] == 1) else -1.0)
    svm = LinearSVC(C=C, class_weight="balanced", max_iter=20000, random_state=seed)
    svm.fit(np.clip((X - mean) / scale, -_CLIP, _CLIP), y)
    return mean, scale, svm.coef_[0].astype(np.float64), float(svm.intercept_[0])


def _pr(y: np.ndarray, s: np.ndarray) -> dict:
    tp = int(((s > 0) & (y == 1)).sum())
    fp = int(((s > 0) & (y == 0)).sum())
    fn = int(((s <= 0) & (y == 1)).sum())
    return {"precision": tp / (tp + fp) if tp + fp else float("nan"),
            "recall": tp / (tp + fn) if tp + fn else float("nan"), "positives": int((y == 1).sum()),
            "candidates": int(len(y))}


def train_plane_svms(samples: list[ImageSamples], cfg: TrainConfig = TrainConfig(),
                     layout_cfg: LayoutConfig = LayoutConfig(),
                     groups: list[int] | None = None) -> tuple[PlaneModels, dict]:
    """Fit the f12 prior and one linear SVM per layout class.

    ``samples[i].pre.sp_probs`` must hold (out-of-fold) class probabilities;
    ``groups[i]`` is the fold group of sample set i (default: its index; the
    augmented copies of an image share the image's group).

    Returns
    -------
    PlaneModels, report : dict with per-class in-sample and held-out
    precision / recall of the candidates.
    """
    offs: dict[int, list[float]] = {}
    for s in samples:
        for gl, go, ga, gax in s.gt_planes:
            if ga < 10 and gax == FAMILIES[gl][0]:
                offs.setdefault(gl, []).append(go)
    grid, logpdf = plane_prior(offs, cfg.prior_bandwidth)
    stub = PlaneModels(np.zeros((5, 12)), np.zeros(5), np.zeros((5, 12)), np.ones((5, 12)), grid, logpdf)
    L, O, F, Y, G = [], [], [], [], []
    for gi, s in enumerate(samples):
        c = scan_planes(s.pre, layout_cfg, stub)
        L.append(c.labels)
        O.append(c.offsets)
        F.append(c.features)
        Y.append(label_candidates(c.labels, c.offsets, s.gt_planes, layout_cfg))
        G.append(np.full(len(c.labels), gi if groups is None else groups[gi]))
    L, O, F, Y, G = (np.concatenate(a) for a in (L, O, F, Y, G))
    coef, icpt, mean, scale = np.zeros((5, 12)), np.zeros(5), np.zeros((5, 12)), np.ones((5, 12))
    report: dict = {}
    for label in range(1, 6):
        m = L == label
        X, y, g = svm_input(F[m]), Y[m], G[m]
        if len(X) == 0:
            icpt[label - 1] = -1.0
            report[str(label)] = {"candidates": 0}
            continue
        mean[label - 1], scale[label - 1], coef[label - 1], icpt[label - 1] = _fit_svm(X, y, cfg.svm_c, cfg.seed)
        ins = np.clip((X - mean[label - 1]) / scale[label - 1], -_CLIP, _CLIP) @ coef[label - 1] + icpt[label - 1]
        held = np.zeros(len(X))
        if len(np.unique(g)) >= 2:
            for test in _folds(g, cfg.folds):
                if (~test).sum() == 0:
                    continue
                mu, sc, w, b = _fit_svm(X[~test], y[~test], cfg.svm_c, cfg.seed)
                held[test] = np.clip((X[test] - mu) / sc, -_CLIP, _CLIP) @ w + b
        else:
            held = ins
        report[str(label)] = {"in_sample": _pr(y, ins), "held_out": _pr(y, held)}
    models = PlaneModels(coef, icpt, mean, scale, grid, logpdf)
    return models, report


def _class_report(y: np.ndarray, p: np.ndarray, names) -> dict:
    pred = np.argmax(p, axis=1)
    out = {"overall_accuracy": float((pred == y).mean()) if len(y) else float("nan")}
    for k, nm in enumerate(names):
        m = y == k
        out[f"accuracy_{nm}"] = float((pred[m] == k).mean()) if m.any() else float("nan")
        out[f"count_{nm}"] = int(m.sum())
    return out


def train_models(samples: Iterable[tuple[Frame, SceneModel]], *, cfg: TrainConfig = TrainConfig(),
                 preprocess_cfg: PreprocessConfig = PreprocessConfig(),
                 layout_cfg: LayoutConfig = LayoutConfig(),
                 progress: Callable[[int], None] | None = None) -> TrainedModels:
    """Train the boundary classifier, the structure classifier and the plane SVMs.

    Parameters
    ----------
    samples : iterable of (Frame, SceneModel) — training frames and their ground truth
    cfg, preprocess_cfg, layout_cfg : settings
    progress : called with the number of images processed so far

    Returns
    -------
    TrainedModels, whose ``report`` holds the working-resolution width the
    models were trained at (``work_width``), the held-out (image-grouped
    folds) per-class accuracy of the structure classifier, accuracy /
    precision / recall of the boundary classifier and per-class SVM
    precision / recall.
    """
    imgs: list[ImageSamples] = []
    source: list[int] = []                  # the source image of each sample set (its fold group)
    augmented: list[bool] = []
    rng = np.random.default_rng([cfg.seed, 7919])
    n_src = 0
    widths: list[int] = []
    for k, (frame, gt) in enumerate(samples):
        if gt is None:
            continue
        widths.append(frame.camera.width // int(preprocess_cfg.work_scale))
        imgs.append(image_samples(frame, gt, preprocess_cfg))
        source.append(n_src)
        augmented.append(False)
        for _ in range(int(cfg.augment)):
            imgs.append(image_samples(sensor_augment(frame, rng), gt, preprocess_cfg))
            source.append(n_src)
            augmented.append(True)
        n_src += 1
        if progress is not None:
            progress(k + 1)
    if n_src < 2:
        raise ValueError(f"training needs at least 2 images with ground truth, got {n_src}")
    # structure classes
    Xs = np.concatenate([s.pre.sp_features for s in imgs])
    ys = np.concatenate([s.sp_class for s in imgs])
    gs = np.concatenate([np.full(len(s.sp_class), source[i]) for i, s in enumerate(imgs)])
    aug_s = np.concatenate([np.full(len(s.sp_class), augmented[i]) for i, s in enumerate(imgs)])
    ms = ys >= 0
    oof = np.full((len(Xs), 4), np.nan)
    oof[ms] = _oof_proba(Xs[ms], ys[ms], gs[ms], cfg, 4, SP_FEATURE_NAMES)
    structure = train_forest(Xs[ms], ys[ms], cfg, SP_FEATURE_NAMES, list(STRUCTURE_CLASSES))
    structure.classes = list(STRUCTURE_CLASSES)
    # unlabelled superpixels get the final model's probabilities (not used for the SVM targets)
    if (~ms).any():
        oof[~ms] = structure.predict_proba(Xs[~ms])
    start = 0
    for s in imgs:
        n = len(s.sp_class)
        s.pre.sp_probs = oof[start:start + n].astype(np.float32)
        start += n
    # boundaries
    Xb = np.concatenate([s.pre.pair_feats for s in imgs])
    yb = np.concatenate([s.pair_boundary for s in imgs])
    gb = np.concatenate([np.full(len(s.pair_boundary), source[i]) for i, s in enumerate(imgs)])
    mb = yb >= 0
    oofb = _oof_proba(Xb[mb], yb[mb], gb[mb], cfg, 2, PAIR_FEATURE_NAMES)
    boundary = train_forest(Xb[mb], yb[mb], cfg, PAIR_FEATURE_NAMES, [0, 1])
    boundary.classes = [0, 1]
    pred = oofb[:, 1] > 0.5
    yt = yb[mb] == 1
    b_rep = {"accuracy": float((pred == yt).mean()),
             "precision": float((pred & yt).sum() / max(pred.sum(), 1)),
             "recall": float((pred & yt).sum() / max(yt.sum(), 1)), "pairs": int(mb.sum()),
             "boundary_fraction": float(yt.mean())}
    planes, p_rep = train_plane_svms(imgs, cfg, layout_cfg, groups=source)
    report = {"images": n_src, "augmented_copies": int(cfg.augment),
              "work_width": int(np.median(widths)),
              "structure_held_out": _class_report(ys[ms], oof[ms], STRUCTURE_CLASSES),
              "boundary_held_out": b_rep,
              "plane_svms": {f"{lab}:{name}": p_rep[str(lab)] for lab, name in
                             zip(range(1, 6), ("floor", "ceiling", "left_wall", "right_wall", "front_wall"))},
              "train_cfg": config_to_dict(cfg)}
    if cfg.augment:
        report["structure_held_out_clean"] = _class_report(ys[ms & ~aug_s], oof[ms & ~aug_s], STRUCTURE_CLASSES)
        report["structure_held_out_sensor"] = _class_report(ys[ms & aug_s], oof[ms & aug_s], STRUCTURE_CLASSES)
    return TrainedModels(boundary, structure, planes, report, preprocess_cfg, layout_cfg)


_LOADED: dict[int, tuple[object, TrainedModels]] = {}


def trained_models_of(loader) -> TrainedModels:
    """:meth:`TrainedModels.from_parts` of a model loader, kept per loader object (the last 4):
    the evaluation methods that need trained models call this once per image."""
    hit = _LOADED.get(id(loader))
    if hit is not None and hit[0] is loader:
        return hit[1]
    models = TrainedModels.from_parts(loader)
    if len(_LOADED) >= 4:
        _LOADED.pop(next(iter(_LOADED)))
    _LOADED[id(loader)] = (loader, models)
    return models
