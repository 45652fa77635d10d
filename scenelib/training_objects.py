"""Training of the object models: codebooks, CCA metrics, exemplar library (paper §3.3).

From every training image with ground truth:

- the GT object regions (instance masks; the SynthRooms / storage contract is
  ``instance value = object id + 1``, 0 = no object) and each object's category;
- the region features of all groups (:mod:`scenelib.retrieval`: normal, bbox,
  color, sift), computed exactly as at test time (same Manhattan-frame
  estimate, same full-resolution depth, working-resolution normals upsampled);
- k-means codebooks of the dense RGB / depth descriptors (first pass over the
  images), before any feature is computed (second pass);
- one CCA metric per feature set (paper: X = region features, Z = category
  indicators, ``W = α αᵀ``): the full set ``3d+sift`` used by retrieval and the
  sets of the paper's Fig. 6 (``3d``, ``sift`` and the ablations);
- the exemplar library: every training object's mesh in its object frame
  (axes of the *estimated* source room frame, centred on its 3D box), category,
  source 3D box extents (room frame) and features.

Everything serialises to arrays + JSON (:meth:`ObjectModels.to_parts`). The
training report holds leave-one-image-out retrieval accuracy on the training
regions (top-1 / top-10 category accuracy, raw vs CCA, per feature set).

CNN features (the paper's third feature family) need a pre-trained network,
which is not available offline; they are not implemented.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable, Sequence

import numpy as np

from .camera import backproject
from .config import config_to_dict
from .preprocess import PreprocessConfig, Preprocessed, preprocess_features
from .retrieval import (CCAMetric, Codebook, EuclideanMetric, Exemplar, ExemplarLibrary, ImageContext,
                        _filled_depth, _gray, dense_descriptors, exemplar_geometry, feature_columns,
                        feature_groups, prepare_image, region_features_batch)
from .scene import Frame, SceneModel, SceneObject

__all__ = ["ObjectTrainConfig", "ObjectModels", "FEATURE_SETS", "METHODS", "gt_object_regions",
           "image_context", "learn_codebook_streaming", "train_object_models", "retrieval_methods",
           "loo_retrieval_accuracy", "cv_retrieval_accuracy"]

#: Feature sets of the paper's Fig. 6 (a: 3D, SIFT, 3D+SIFT; b: ablations of 3D+SIFT).
FEATURE_SETS = ("3d+sift", "3d", "sift", "3d+sift-color", "3d+sift-normal", "3d+sift-bbox", "3d+sift-sift")
#: Retrieval-evaluation methods: raw (z-scored Euclidean) on the first three sets, CCA on all.
METHODS = tuple([f"raw:{s}" for s in FEATURE_SETS[:3]] + [f"cca:{s}" for s in FEATURE_SETS])


@dataclass(frozen=True)
class ObjectTrainConfig:
    """Settings of object-model training.

    Attributes
    ----------
    codebook_k : int, visual words per codebook (RGB and depth)
    descriptor_step : int, pixels between dense descriptors
    max_descriptors : int, descriptors (per modality) k-means is fitted on
    cca_reg : float, relative ridge of the CCA covariances (used when
        ``cca_reg_grid`` is empty)
    cca_reg_grid : tuple of float, ridges tried per feature set; the one with
        the best image-grouped cross-validated top-1 accuracy (ties: top-k,
        then the smaller ridge) is used. The paper does not say how its CCA
        was regularised; with few training regions per feature dimension a
        weak ridge overfits.
    feature_sets : tuple of str, sets a CCA metric is trained for (the first
        is the one retrieval uses by default)
    min_region_pixels : int, GT regions with fewer pixels are not used
    min_valid_depth : int, GT regions with fewer valid depth pixels are not
        used (no 3D box, nothing to fit to)
    k : int, retrieval list length for the top-k figures
    cv_folds : int, image-grouped folds of the held-out training figures
    seed : int
    """

    codebook_k: int = 64
    descriptor_step: int = 8
    max_descriptors: int = 20000
    cca_reg: float = 1e-3
    cca_reg_grid: tuple[float, ...] = (1e-3, 1e-2, 0.1, 1.0, 10.0, 100.0)
    feature_sets: tuple[str, ...] = FEATURE_SETS
    min_region_pixels: int = 20
    min_valid_depth: int = 10
    k: int = 10
    cv_folds: int = 3
    seed: int = 0


# --------------------------------------------------------------------------- per image
def gt_object_regions(frame: Frame, gt: SceneModel, *, min_pixels: int = 1,
                      min_valid_depth: int = 0) -> list[tuple[np.ndarray, SceneObject]]:
    """Ground-truth object regions of one image.

    Parameters
    ----------
    frame : Frame with ``instances`` (H, W) int, ``object id + 1`` per pixel, 0 = none
    gt : SceneModel, the ground truth (objects with ``id``, ``category``)
    min_pixels : int, regions with fewer pixels are dropped
    min_valid_depth : int, regions with fewer pixels of valid depth are dropped

    Returns
    -------
    list of (mask (H, W) bool, SceneObject), sorted by object id; instance
    values without a GT object are ignored.
    """
    if frame.instances is None:
        raise ValueError(f"image {frame.image_id!r} has no instance map (needed for GT object regions)")
    inst = np.asarray(frame.instances)
    if inst.shape != frame.depth.shape:
        raise ValueError(f"image {frame.image_id!r}: instances {inst.shape} do not match depth {frame.depth.shape}")
    by_id = {int(o.id): o for o in gt.objects}
    vals, counts = np.unique(inst[inst > 0], return_counts=True)
    out = []
    for v, c in zip(vals.tolist(), counts.tolist()):
        o = by_id.get(int(v) - 1)
        if o is None or c < min_pixels:
            continue
        m = inst == v
        if min_valid_depth and np.count_nonzero(m & (frame.depth > 0)) < min_valid_depth:
            continue
        out.append((m, o))
    return out


def image_context(frame: Frame, pre: Preprocessed, codebook: Codebook) -> ImageContext:
    """Per-image feature context at full resolution from a frame and its pre-processing.

    Points are the full-resolution back-projected depth in the estimated room
    frame ``pre.R_room``; normals are pre-processing's working-resolution
    normals, nearest-upsampled.
    """
    cam = frame.camera
    depth = np.where(np.isfinite(frame.depth), frame.depth, 0).astype(np.float32)
    R = pre.R_room
    pts = backproject(depth, cam).astype(np.float64) @ R.T
    r, c = pre.full_index()
    nrm = pre.normals_room()[np.ix_(r, c)]
    return prepare_image(frame.rgb, depth, pts, nrm, codebook)


def learn_codebook_streaming(images: Iterable[tuple[np.ndarray, np.ndarray]], *, k: int = 64, step: int = 8,
                             max_descriptors: int = 20000, per_image: int = 2000, rng=None) -> Codebook:
    """k-means codebooks of dense RGB / depth descriptors, one image at a time.

    Like :func:`scenelib.retrieval.learn_codebook`, but keeps at most
    ``per_image`` random descriptors of each image (so a dataset never sits
    in memory) and fits k-means on at most ``max_descriptors`` of them.
    Flat (all-zero) descriptors are not used.
    """
    from sklearn.cluster import KMeans

    rng = np.random.default_rng(rng)
    parts: dict[str, list] = {"rgb": [], "depth": []}
    for rgb, depth in images:
        for name, img in (("rgb", _gray(rgb)), ("depth", _filled_depth(depth))):
            d = dense_descriptors(img, step=step)[1]
            d = d[np.abs(d).sum(1) > 0]
            if len(d) > per_image:
                d = d[rng.choice(len(d), per_image, replace=False)]
            parts[name].append(d)
    centres = {}
    for name, ds in parts.items():
        X = np.concatenate(ds) if ds else np.empty((0, 128), np.float32)
        if len(X) == 0:
            raise ValueError(f"codebook: no textured {name} descriptor in the training images")
        if len(X) > max_descriptors:
            X = X[rng.choice(len(X), max_descriptors, replace=False)]
        kk = int(min(k, len(np.unique(X.round(4), axis=0))))
        km = KMeans(n_clusters=kk, n_init=1, max_iter=100, random_state=int(rng.integers(2**31)))
        C = km.fit(X).cluster_centers_
        if kk < k:  # pad so both books have k words (the copies stay empty)
            C = np.vstack([C, np.repeat(C[:1], k - kk, 0)])
        centres[name] = C
    return Codebook(centres["rgb"], centres["depth"], step)


# --------------------------------------------------------------------------- the bundle
def retrieval_methods(feature_sets: Sequence[str]) -> list[str]:
    """Evaluation method names for trained feature sets (``raw:`` for the plain sets, ``cca:`` for all)."""
    return [f"raw:{s}" for s in feature_sets if "-" not in s] + [f"cca:{s}" for s in feature_sets]


@dataclass
class ObjectModels:
    """Trained object models: codebook, exemplar library, CCA metrics per feature set.

    Attributes
    ----------
    codebook : Codebook
    library : ExemplarLibrary (``features`` (M, D), all groups)
    metrics : dict feature set -> CCAMetric (fitted on that set's columns)
    report : dict, training figures
    cfg : ObjectTrainConfig
    merge : scenelib.region_learning.MergeModel or None, the region proposals' learned merge
        weights and ranking (trained when pre-processing's classifiers are given)
    """

    codebook: Codebook
    library: ExemplarLibrary
    metrics: dict[str, CCAMetric]
    report: dict = field(default_factory=dict)
    cfg: ObjectTrainConfig = ObjectTrainConfig()
    merge: object = None

    #: names under which the parts are stored (``ws.save_model(model_id, name, ...)``)
    PARTS = ("object_codebook", "object_library", "object_metrics", "object_report")

    @property
    def groups(self) -> dict[str, slice]:
        return feature_groups(self.codebook.size)

    def columns(self, feature_set: str) -> np.ndarray:
        """Feature columns of ``feature_set`` (e.g. ``"3d+sift-color"``)."""
        return feature_columns(self.groups, feature_set)

    def metric(self, method: str):
        """Metric of ``"cca:<set>"`` or ``"raw:<set>"`` (raw: z-scored Euclidean on the library)."""
        kind, _, fs = method.partition(":")
        if kind == "cca":
            if fs not in self.metrics:
                raise ValueError(f"no CCA metric trained for feature set {fs!r} (trained: {sorted(self.metrics)})")
            return self.metrics[fs]
        if kind == "raw":
            return EuclideanMetric.fit(self.library.features[:, self.columns(fs)])
        raise ValueError(f"retrieval method must be 'cca:<set>' or 'raw:<set>', got {method!r}")

    def to_parts(self) -> dict[str, tuple[dict[str, np.ndarray], dict]]:
        """``{part name: (arrays, JSON attrs)}`` for the model store."""
        cb_a, cb_m = self.codebook.to_store()
        lib_a, lib_m = self.library.to_store()
        met_a: dict[str, np.ndarray] = {}
        sets = list(self.metrics)
        cats = []
        for i, fs in enumerate(sets):
            a, m = self.metrics[fs].to_store()
            cats.append(m["categories"])
            for name, arr in a.items():
                met_a[f"cca{i}_{name}"] = np.asarray(arr, np.float64)
        cfg = config_to_dict(self.cfg)
        return {"object_codebook": (cb_a, {**cb_m, "format": "scene3d.codebook/1", "train_cfg": cfg}),
                "object_library": (lib_a, {**lib_m, "codebook_size": self.codebook.size, "train_cfg": cfg}),
                "object_metrics": (met_a, {"format": "scene3d.cca_metrics/1", "feature_sets": sets,
                                           "categories": cats, "train_cfg": cfg}),
                "object_report": ({}, {"format": "scene3d.object_report/1", **self.report}),
                **({} if self.merge is None else {self.merge.PART: self.merge.to_store()})}

    @classmethod
    def from_parts(cls, load: Callable[[str], tuple[dict, dict]]) -> "ObjectModels":
        """Rebuild from a loader ``name -> (arrays, attrs)`` (e.g. ``lambda n: ws.load_model(mid, n)``)."""
        cb_a, cb_m = load("object_codebook")
        lib_a, lib_m = load("object_library")
        met_a, met_m = load("object_metrics")
        try:
            _, rep = load("object_report")
        except Exception:  # noqa: BLE001 - the report is optional
            rep = {}
        codebook = Codebook.from_store(cb_a, cb_m)
        library = ExemplarLibrary.from_store(lib_a, lib_m)
        if int(lib_m.get("codebook_size", codebook.size)) != codebook.size:
            raise ValueError(f"object models: library built with a {lib_m.get('codebook_size')}-word codebook, "
                             f"stored codebook has {codebook.size}")
        metrics = {}
        for i, fs in enumerate(met_m.get("feature_sets", [])):
            a = {n: met_a[f"cca{i}_{n}"] for n in ("mean", "scale", "alpha", "correlations")}
            metrics[fs] = CCAMetric.from_store(a, {"categories": met_m["categories"][i]})
        tc = dict(cb_m.get("train_cfg") or {})
        tc = {k: tuple(v) if isinstance(v, list) else v for k, v in tc.items()}  # JSON lists -> tuples
        known = set(ObjectTrainConfig.__dataclass_fields__)
        cfg = ObjectTrainConfig(**{k: v for k, v in tc.items() if k in known})
        rep = {k: v for k, v in dict(rep).items() if k not in ("format", "_summary", "_code_version")}
        from .region_learning import MergeModel

        try:
            merge_parts = load(MergeModel.PART)
        except Exception:  # noqa: BLE001 - models trained without pre-processing classifiers have none
            merge_parts = None
        merge = None if merge_parts is None else MergeModel.from_store(*merge_parts)
        return cls(codebook, library, metrics, rep, cfg, merge)


# --------------------------------------------------------------------------- figures
def loo_retrieval_accuracy(X: np.ndarray, labels: np.ndarray, groups: np.ndarray, *, k: int = 10,
                           chunk: int = 1024) -> dict:
    """Leave-one-image-out top-1 / top-k category accuracy of embedded regions.

    Parameters
    ----------
    X : (N, d) float, region features already in the metric's space (z-scored
        or CCA-projected): Euclidean distances between rows are the metric
    labels : (N,) categories
    groups : (N,) image index of each region; neighbours from the same
        image are excluded

    Returns
    -------
    dict with ``top1_acc``, ``topk_acc``, ``num1``, ``numk``, ``den`` (queries
    that have at least one neighbour in another image) and ``k``.
    """
    X = np.asarray(X, np.float64)
    labels = np.asarray(labels).astype(str)
    groups = np.asarray(groups)
    n1 = nk = den = 0
    sq = (X ** 2).sum(1)
    for s in range(0, len(X), chunk):
        q = X[s:s + chunk]
        d = (q ** 2).sum(1)[:, None] - 2 * q @ X.T + sq[None]
        d[groups[s:s + chunk, None] == groups[None]] = np.inf
        kk = min(k, len(X))
        part = np.argpartition(d, kk - 1, axis=1)[:, :kk]
        dp = np.take_along_axis(d, part, 1)
        order = np.argsort(dp, axis=1, kind="stable")
        idx = np.take_along_axis(part, order, 1)
        ok = np.isfinite(np.take_along_axis(dp, order, 1))
        hit = (labels[idx] == labels[s:s + chunk, None]) & ok
        has = ok[:, 0]
        den += int(has.sum())
        n1 += int(hit[has, 0].sum())
        nk += int(hit[has].any(1).sum())
    return {"top1_acc": n1 / den if den else float("nan"), "topk_acc": nk / den if den else float("nan"),
            "num1": n1, "numk": nk, "den": den, "k": int(k)}


def cv_retrieval_accuracy(features: np.ndarray, labels: np.ndarray, image_of: np.ndarray, method: str,
                          groups: dict[str, slice], cfg: ObjectTrainConfig, reg: float | None = None) -> dict:
    """Held-out retrieval accuracy of ``method`` by image-grouped cross-validation.

    For each of ``cfg.cv_folds`` folds of images, the metric (CCA or z-scored
    Euclidean) is fitted on the other folds' regions, which are also the
    database; the fold's regions are the queries (1-NN and top-k category).

    Returns
    -------
    dict ``top1_acc``, ``topk_acc``, ``num1``, ``numk``, ``den``, ``k``, ``folds``
    """
    kind, _, fs = method.partition(":")
    cols = feature_columns(groups, fs)
    X = np.asarray(features, np.float64)[:, cols]
    labels = np.asarray(labels).astype(str)
    images = np.unique(image_of)
    nf = int(min(max(cfg.cv_folds, 2), len(images)))
    n1 = nk = den = 0
    for f in range(nf):
        test = np.isin(image_of, images[f::nf])
        if not test.any() or test.all():
            continue
        if kind == "cca":
            if len(np.unique(labels[~test])) < 2 or (~test).sum() < 3:
                continue
            met = CCAMetric.fit(X[~test], labels[~test], reg=cfg.cca_reg if reg is None else reg)
        else:
            met = EuclideanMetric.fit(X[~test])
        D = met.distances(X[test], X[~test])
        kk = min(cfg.k, D.shape[1])
        idx = np.argsort(D, axis=1, kind="stable")[:, :kk]
        hit = labels[~test][idx] == labels[test][:, None]
        den += int(test.sum())
        n1 += int(hit[:, 0].sum())
        nk += int(hit.any(1).sum())
    return {"top1_acc": n1 / den if den else float("nan"), "topk_acc": nk / den if den else float("nan"),
            "num1": n1, "numk": nk, "den": den, "k": int(cfg.k), "folds": nf}


# --------------------------------------------------------------------------- training
def _check_reiterable(samples) -> None:
    if iter(samples) is samples:
        raise ValueError("train_object_models needs a re-iterable collection of samples (a list or a "
                         "sequence; it is read twice), not a one-shot iterator")


def _unpack(sample):
    if len(sample) == 3:
        return sample
    frame, gt = sample
    return frame, gt, None


def train_object_models(samples: Iterable, cfg: ObjectTrainConfig = ObjectTrainConfig(), *,
                        preprocess_cfg: PreprocessConfig = PreprocessConfig(),
                        progress: Callable[[str, int], None] | None = None,
                        preprocess_models=None) -> ObjectModels:
    """Train codebooks, CCA metrics and the exemplar library from GT images.

    Parameters
    ----------
    samples : re-iterable of (Frame, SceneModel) or (Frame, SceneModel, Preprocessed)
        Training frames (with ``instances``: object id + 1) and their ground
        truth; the optional Preprocessed (of :func:`scenelib.preprocess.preprocess`
        or ``preprocess_features``) gives the room frame and normals, else
        :func:`scenelib.preprocess.preprocess_features` is run. Read twice
        (codebook pass, feature pass); samples whose GT is None are skipped.
    cfg : ObjectTrainConfig
    preprocess_cfg : PreprocessConfig, used when no Preprocessed is given
    progress : called with (pass name, images done)
    preprocess_models : scenelib.preprocess.PreprocessModels, optional: pre-processing's
        trained classifiers; with them the region proposals' merge weights and ranking
        are trained too (:func:`scenelib.region_learning.train_merge_model`, a third pass)

    Returns
    -------
    ObjectModels

    Raises
    ------
    ValueError
        If fewer than 2 GT object regions or fewer than 2 categories are found.
    """
    _check_reiterable(samples)
    rng = np.random.default_rng(cfg.seed)
    try:
        n_images = len(samples)  # type: ignore[arg-type]
    except TypeError:
        n_images = 0
    per_image = max(256, cfg.max_descriptors // n_images) if n_images else 2000

    def images():
        for k, s in enumerate(samples):
            frame, gt, _ = _unpack(s)
            if gt is None:
                continue
            if progress is not None:
                progress("codebook", k + 1)
            yield frame.rgb, np.where(np.isfinite(frame.depth), frame.depth, 0)

    codebook = learn_codebook_streaming(images(), k=cfg.codebook_k, step=cfg.descriptor_step,
                                        max_descriptors=cfg.max_descriptors, per_image=per_image, rng=rng)
    library = ExemplarLibrary()
    group_of: list[int] = []
    skipped = {"small": 0, "images_without_gt": 0}
    n_used = 0
    for k, s in enumerate(samples):
        frame, gt, pre = _unpack(s)
        if gt is None:
            skipped["images_without_gt"] += 1
            continue
        regs = gt_object_regions(frame, gt, min_pixels=cfg.min_region_pixels, min_valid_depth=cfg.min_valid_depth)
        n_inst = len(np.unique(np.asarray(frame.instances)[np.asarray(frame.instances) > 0]))
        skipped["small"] += n_inst - len(regs)
        if progress is not None:
            progress("features", k + 1)
        if not regs:
            continue
        if pre is None:
            pre = preprocess_features(frame, preprocess_cfg)
        ctx = image_context(frame, pre, codebook)
        feats = region_features_batch(ctx, np.stack([m for m, _ in regs]))
        for (m, o), f in zip(regs, feats):
            v, ext = exemplar_geometry(o.camera_vertices(), pre.R_room)
            ex_id = o.exemplar or f"{frame.image_id}/{o.id}"
            library.add(Exemplar(ex_id, o.category, v, o.faces, ext, f))
            group_of.append(n_used)
        n_used += 1
    if len(library) < 2:
        raise ValueError(f"object training needs at least 2 GT object regions, found {len(library)} "
                         f"in {n_used} images")
    labels = np.asarray(library.categories)
    cats, counts = np.unique(labels, return_counts=True)
    if len(cats) < 2:
        raise ValueError(f"object training needs at least 2 object categories, found {list(cats)}")
    groups = feature_groups(codebook.size)
    g = np.asarray(group_of)
    metrics: dict[str, CCAMetric] = {}
    regs: dict[str, float] = {}
    acc: dict[str, dict] = {}
    for fs in cfg.feature_sets:
        cols = feature_columns(groups, fs)
        best = None
        grid = tuple(cfg.cca_reg_grid) if len(np.unique(g)) >= 2 else ()
        for reg in grid or (cfg.cca_reg,):
            r = cv_retrieval_accuracy(library.features, labels, g, f"cca:{fs}", groups, cfg, reg=reg)
            score = (np.nan_to_num(r["top1_acc"], nan=-1.0), np.nan_to_num(r["topk_acc"], nan=-1.0))
            if best is None or score > best[0]:
                best = (score, reg, r)
        regs[fs] = float(best[1])
        acc[f"cca:{fs}"] = best[2]
        metrics[fs] = CCAMetric.fit(library.features[:, cols], labels, reg=regs[fs])
    merge = None
    if preprocess_models is not None:
        from .preprocess import preprocess
        from .region_learning import train_merge_model

        def merge_samples():
            for k, s in enumerate(samples):
                frame, gt, _ = _unpack(s)
                if gt is None or frame.instances is None:
                    continue
                if progress is not None:
                    progress("merge", k + 1)
                yield frame, preprocess(frame, preprocess_models, preprocess_cfg)

        merge = train_merge_model(merge_samples())
    models = ObjectModels(codebook, library, metrics, {}, cfg, merge)
    # figures: image-grouped cross-validation on the training regions (CCA: at the chosen ridge)
    for m in retrieval_methods(cfg.feature_sets):
        if m not in acc:
            acc[m] = cv_retrieval_accuracy(library.features, labels, g, m, groups, cfg)
    acc = {m: acc[m] for m in retrieval_methods(cfg.feature_sets)}
    top = cats[np.argsort(-counts, kind="stable")]
    models.report = {
        "images": n_used, "regions": len(library), "categories": {str(c): int(n) for c, n in zip(cats, counts)},
        "chance_top1": float(((counts / counts.sum()) ** 2).sum()),
        "majority_top1": float(counts.max() / counts.sum()), "most_frequent": [str(c) for c in top[:10]],
        "skipped_regions": int(skipped["small"]), "images_without_gt": int(skipped["images_without_gt"]),
        "feature_dim": int(library.features.shape[1]), "codebook_k": int(codebook.size),
        "train_retrieval_cv": acc, "cca_reg": regs,
        "region_merge": None if merge is None else merge.report,
        "note": f"{cfg.cv_folds}-fold image-grouped cross-validation on the training regions (metric and "
                "database from the other folds). "
                "CNN features are not available offline (not implemented).",
    }
    return models
