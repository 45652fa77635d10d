"""The object half of the per-image pipeline as stage compute functions.

Each function takes the frame, the upstream stage results, the trained
:class:`scenelib.training_objects.ObjectModels` and the stage config, and
returns a result type with ``to_store`` / ``from_store`` (arrays + JSON):

==============  ======================================  =====================
stage           function                                result
==============  ======================================  =====================
regions         :func:`regions_stage` (pre)             RegionProposals
retrieval       :func:`retrieval_stage` (pre, regions)  :class:`Retrievals`
fitting         :func:`fitting_stage` (+ retrievals)    FitResults
composition     :func:`composition_stage` (+ layout)    Composition
retrieval_eval  :func:`retrieval_eval_stage` (pre, gt)  :class:`RetrievalEval`
==============  ======================================  =====================

Region proposals run on their own, finer superpixel graph (half resolution,
:mod:`scenelib.region_learning`, with learned merge weights) but their masks are
full resolution (superpixels nearest-upsampled), which is what features, fitting
and composition use.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .composition import Composition, CompositionConfig, compose
from .evaluation.retrieval import rank_database
from .fitting import FitConfig, FitResults, fit_models
from .preprocess import Preprocessed
from .regions import RegionConfig, RegionProposals, annotated_regions, propose_object_regions
from .retrieval import retrieve
from .scene import Frame, SceneModel, SceneObject
from .training_objects import METHODS, ObjectModels, gt_object_regions, image_context
from .retrieval import region_features_batch

__all__ = ["RegionsStageConfig", "RetrievalStageConfig", "RetrievalEvalConfig", "Retrievals", "RetrievalEval",
           "regions_stage", "retrieval_stage", "fitting_stage", "composition_stage", "retrieval_eval_stage",
           "metric_projection", "ProposalsEvalConfig", "ProposalsEval", "proposals_eval_stage"]


# --------------------------------------------------------------------------- regions
@dataclass(frozen=True)
class RegionsStageConfig(RegionConfig):
    """:class:`scenelib.regions.RegionConfig` plus the proposal mode.

    Attributes
    ----------
    proposals : {"auto", "annotated"}
        ``auto``: randomized Prim's on the superpixel graph; ``annotated``: the
        GT instance masks (one region per instance).
    """

    proposals: str = "auto"


def regions_stage(frame: Frame, pre: Preprocessed, cfg: RegionsStageConfig = RegionsStageConfig(),
                  rng=None, merge_model=None) -> RegionProposals:
    """Object regions of one image from its pre-processing (or its GT instances).

    Parameters
    ----------
    frame : Frame (``instances`` needed in annotated mode)
    pre : Preprocessed with trained ``boundary`` and ``sp_probs``
    cfg : RegionsStageConfig
    rng : numpy Generator (the stage's)
    merge_model : scenelib.region_learning.MergeModel, the learned merge weights
        (needed in auto mode)

    Returns
    -------
    RegionProposals with full-resolution (H, W) ``superpixels``.
    """
    if cfg.proposals == "annotated":
        if frame.instances is None:
            raise ValueError(f"image {frame.image_id!r} has no instance map: annotated proposals need one")
        return annotated_regions(np.asarray(frame.instances))
    if cfg.proposals != "auto":
        raise ValueError(f"proposals must be 'auto' or 'annotated', got {cfg.proposals!r}")
    if merge_model is None:
        raise ValueError("automatic region proposals need the learned merge model (model part "
                         "'region_merge'): retrain the models with `scene3d train` or `scene3d train-objects`")
    from .region_learning import region_graph

    graph = region_graph(frame, pre, merge_model.seg_cfg)
    ranker = merge_model.rank if merge_model.ranker is not None else None
    return propose_object_regions(graph, merge_model.predict(graph.features), cfg, rng, ranker=ranker)


# --------------------------------------------------------------------------- retrieval
@dataclass(frozen=True)
class RetrievalStageConfig:
    """Retrieval settings.

    Attributes
    ----------
    k : int, exemplars retrieved per region (paper: 10)
    method : str, ``"cca:<feature set>"`` or ``"raw:<feature set>"``; the
        paper's choice is CCA on 3D + SIFT features
    """

    k: int = 10
    method: str = "cca:3d+sift"


@dataclass
class Retrievals:
    """The k nearest exemplars of every region.

    Attributes
    ----------
    features : (R, D) float64, region features (all groups)
    rows : (R, k) int64, exemplar-library rows, nearest first
    distances : (R, k) float64, ``dist_W``
    exemplar_ids : list of R lists of k str, the library ids of ``rows``
    method : str
    """

    features: np.ndarray
    rows: np.ndarray
    distances: np.ndarray
    exemplar_ids: list = field(default_factory=list)
    method: str = "cca:3d+sift"

    def __len__(self) -> int:
        return len(self.rows)

    def to_store(self) -> tuple[dict[str, np.ndarray], dict]:
        return ({"features": np.asarray(self.features, np.float64), "rows": np.asarray(self.rows, np.int64),
                 "distances": np.asarray(self.distances, np.float64)},
                {"format": "scene3d.retrievals/1", "exemplar_ids": self.exemplar_ids, "method": self.method})

    @classmethod
    def from_store(cls, arrays: dict, attrs: dict) -> "Retrievals":
        rows = np.asarray(arrays["rows"], np.int64)
        ids = [list(x) for x in attrs.get("exemplar_ids", [])]
        if len(ids) != len(rows):
            raise ValueError(f"retrievals: {len(rows)} regions but {len(ids)} exemplar id lists")
        return cls(np.asarray(arrays["features"], np.float64), rows.reshape(len(ids), -1),
                   np.asarray(arrays["distances"], np.float64).reshape(len(ids), -1), ids,
                   attrs.get("method", "cca:3d+sift"))


def retrieval_stage(frame: Frame, pre: Preprocessed, regions: RegionProposals, models: ObjectModels,
                    cfg: RetrievalStageConfig = RetrievalStageConfig()) -> Retrievals:
    """Features of every region and its ``cfg.k`` nearest library exemplars."""
    if models is None or len(models.library) == 0:
        raise ValueError("retrieval needs trained object models with a non-empty exemplar library "
                         "(run `scene3d train`)")
    if regions.shape != frame.depth.shape:
        raise ValueError(f"regions are {regions.shape}, frame is {frame.depth.shape}")
    D = models.library.features.shape[1]
    if len(regions) == 0:
        return Retrievals(np.zeros((0, D)), np.zeros((0, 0), np.int64), np.zeros((0, 0)), [], cfg.method)
    ctx = image_context(frame, pre, models.codebook)
    feats = region_features_batch(ctx, regions.masks(), regions.boxes())
    fs = cfg.method.partition(":")[2]
    rows, dist = retrieve(feats, models.library.features, models.metric(cfg.method), k=cfg.k,
                          columns=models.columns(fs))
    ids = [[models.library.ids[j] for j in r] for r in rows.tolist()]
    return Retrievals(feats, rows, dist, ids, cfg.method)


# --------------------------------------------------------------------------- fitting
def fitting_stage(frame: Frame, pre: Preprocessed, regions: RegionProposals, retrievals: Retrievals,
                  models: ObjectModels, cfg: FitConfig = FitConfig()) -> FitResults:
    """Fit each region's retrieved exemplars (best ``cfg.keep`` aligned) — :func:`scenelib.fitting.fit_models`."""
    if len(retrievals) != len(regions):
        raise ValueError(f"{len(regions)} regions but {len(retrievals)} retrieval lists")
    depth = np.where(np.isfinite(frame.depth), frame.depth, 0).astype(np.float32)
    fits = []
    lib = models.library
    casters: dict = {}  # one ray-casting scene per exemplar, shared by the regions
    limits = lib.size_limits(cfg.size_min_exemplars) if cfg.size_margin is not None else None
    for r in range(len(regions)):
        cands = [lib[int(j)] for j in retrievals.rows[r]]
        fits += fit_models(depth, frame.camera, regions.mask(r), cands, cfg, room_from_camera=pre.R_room, region=r,
                           casters=casters, floor_y=float(pre.floor_y), size_limits=limits)
    return FitResults(fits)


# --------------------------------------------------------------------------- composition
def composition_stage(frame: Frame, pre: Preprocessed, layouts, regions: RegionProposals, fits: FitResults,
                      models: ObjectModels, cfg: CompositionConfig = CompositionConfig()) -> Composition:
    """Choose layouts and fitted objects (paper §3.4) — :func:`scenelib.composition.compose`.

    Parameters
    ----------
    layouts : list of LayoutSurface (the layout stage's ``surfaces``)
    regions : RegionProposals; its ``mode`` ("annotated": one object per
        region) selects the search
    fits : FitResults; each candidate's mesh and category come from the library
    """
    lib = models.library
    row_of = {eid: i for i, eid in reversed(list(enumerate(lib.ids)))}
    cands = []
    masks: dict[int, np.ndarray] = {}  # one mask per region, shared by its candidates
    for f in fits.fits:
        j = row_of.get(f.exemplar_id)
        if j is None:
            raise ValueError(f"fitted exemplar {f.exemplar_id!r} is not in the exemplar library (retrained?)")
        if not 0 <= f.region < len(regions):
            raise ValueError(f"fit of exemplar {f.exemplar_id!r} names region {f.region}, "
                             f"but there are {len(regions)} regions")
        obj = SceneObject(lib.vertices[j], lib.faces[j], f.object_to_camera, category=lib.categories[j],
                          exemplar=f.exemplar_id, score=-float(f.cost), source_region=int(f.region))
        if f.region not in masks:
            masks[f.region] = regions.mask(f.region)
        cands.append((obj, masks[f.region]))
    depth = np.where(np.isfinite(frame.depth), frame.depth, 0).astype(np.float32)
    p_obj = np.clip(np.nan_to_num(pre.p_object(full=True).astype(np.float64), nan=0.0), 0, 1)
    return compose(depth, frame.camera, p_obj, list(layouts), cands, cfg, room_from_camera=pre.R_room,
                   mode="annotated" if regions.mode == "annotated" else "auto", floor_y=pre.floor_y)


# --------------------------------------------------------------------------- retrieval evaluation
@dataclass(frozen=True)
class RetrievalEvalConfig:
    """Retrieval evaluation (paper Fig. 6): GT test regions against the training library.

    Attributes
    ----------
    methods : tuple of str, ``raw:<set>`` / ``cca:<set>``
    k : int, the top-k of ``top10_acc`` (paper: 10)
    min_region_pixels, min_valid_depth : int, GT regions kept (as in training)
    """

    methods: tuple[str, ...] = METHODS
    k: int = 10
    min_region_pixels: int = 20
    min_valid_depth: int = 10


def metric_projection(metric) -> np.ndarray:
    """(D, d) linear map P with ``metric.distances(a, b) == ||(a - b) @ P||``.

    CCA: ``diag(1/scale) α``; z-scored Euclidean: ``diag(1/scale)``.
    """
    scale = np.asarray(metric.scale, np.float64)
    if hasattr(metric, "alpha"):
        return np.asarray(metric.alpha, np.float64) / scale[:, None]
    return np.diag(1.0 / scale)


@dataclass
class RetrievalEval:
    """Per-image retrieval-evaluation outcome.

    Attributes
    ----------
    methods : list of str
    true : list of Q str, GT category of each query region
    top1 : list (per method) of Q str, category of the nearest library region
    hit1, hitk : (M, Q) bool, correct at 1 / within the top k
    k : int
    rows : metric rows (``method, family="retrieval", metric, value, num, den``)
    """

    methods: list
    true: list
    top1: list
    hit1: np.ndarray
    hitk: np.ndarray
    k: int = 10
    rows: list = field(default_factory=list)

    def to_store(self) -> tuple[dict[str, np.ndarray], dict]:
        return ({"hit1": np.asarray(self.hit1, np.uint8), "hitk": np.asarray(self.hitk, np.uint8)},
                {"format": "scene3d.retrieval_eval/1", "methods": list(self.methods), "true": list(self.true),
                 "top1": [list(t) for t in self.top1], "k": int(self.k), "rows": self.rows})

    @classmethod
    def from_store(cls, arrays: dict, attrs: dict) -> "RetrievalEval":
        m, q = len(attrs["methods"]), len(attrs["true"])
        return cls(list(attrs["methods"]), list(attrs["true"]), [list(t) for t in attrs["top1"]],
                   np.asarray(arrays["hit1"]).astype(bool).reshape(m, q),
                   np.asarray(arrays["hitk"]).astype(bool).reshape(m, q), int(attrs.get("k", 10)),
                   list(attrs.get("rows", [])))


def retrieval_eval_stage(frame: Frame, pre: Preprocessed, gt: SceneModel | None, models: ObjectModels,
                         cfg: RetrievalEvalConfig = RetrievalEvalConfig()) -> RetrievalEval:
    """1-NN / top-k category accuracy of this image's GT object regions against the library.

    Rows per method: ``top1_acc`` and ``top{k}_acc`` with ``num`` = correct
    queries, ``den`` = queries (pooled over a dataset as Σnum/Σden). An image
    without GT objects gives rows with ``den = 0`` and NaN values.
    """
    if gt is None:
        raise ValueError(f"image {frame.image_id!r} has no ground truth: retrieval evaluation needs GT objects")
    if models is None or len(models.library) == 0:
        raise ValueError("retrieval evaluation needs trained object models (run `scene3d train`)")
    regs = gt_object_regions(frame, gt, min_pixels=cfg.min_region_pixels, min_valid_depth=cfg.min_valid_depth)
    true = [o.category for _, o in regs]
    Q = len(regs)
    M = len(cfg.methods)
    hit1 = np.zeros((M, Q), bool)
    hitk = np.zeros((M, Q), bool)
    top1: list = []
    feats = None
    if Q:
        ctx = image_context(frame, pre, models.codebook)
        feats = region_features_batch(ctx, np.stack([m for m, _ in regs]))
    lib_labels = np.asarray(models.library.categories, object)
    tl = np.asarray(true, object)
    rows = []
    for i, method in enumerate(cfg.methods):
        if Q:
            cols = models.columns(method.partition(":")[2])
            P = metric_projection(models.metric(method))
            ranks = rank_database(feats[:, cols], models.library.features[:, cols], cfg.k, projection=P)
            lab = lib_labels[ranks]
            hits = lab == tl[:, None]
            hit1[i], hitk[i] = hits[:, 0], hits.any(1)
            top1.append([str(x) for x in lab[:, 0]])
        else:
            top1.append([])
        for metric, h in (("top1_acc", hit1[i]), (f"top{cfg.k}_acc", hitk[i])):
            n = int(h.sum())
            rows.append({"method": method, "family": "retrieval", "metric": metric,
                         "value": n / Q if Q else float("nan"), "num": float(n), "den": float(Q)})
    return RetrievalEval(list(cfg.methods), true, top1, hit1, hitk, cfg.k, rows)


# --------------------------------------------------------------------------- proposal recall
@dataclass(frozen=True)
class ProposalsEvalConfig:
    """Region-proposal recall of GT objects (metric family ``proposals``).

    Attributes
    ----------
    proposals : {"auto", "annotated"}, names the rows' method ``ours_auto`` / ``ours_annotated``
    """

    proposals: str = "auto"


@dataclass
class ProposalsEval:
    """Best IoU of every GT object over the regions, and the ``proposals`` metric rows."""

    ids: np.ndarray
    best_iou: np.ndarray
    rows: list = field(default_factory=list)

    def to_store(self) -> tuple[dict[str, np.ndarray], dict]:
        return ({"ids": np.asarray(self.ids, np.int64), "best_iou": np.asarray(self.best_iou, np.float64)},
                {"format": "scene3d.proposals_eval/1", "rows": self.rows})

    @classmethod
    def from_store(cls, arrays: dict, attrs: dict) -> "ProposalsEval":
        return cls(np.asarray(arrays["ids"]), np.asarray(arrays["best_iou"]), list(attrs.get("rows", [])))


def proposals_eval_stage(frame: Frame, regions: RegionProposals,
                         cfg: ProposalsEvalConfig = ProposalsEvalConfig()) -> ProposalsEval:
    """``recall_iou50``, ``recall_iou70``, ``mean_best_iou`` of the GT instance masks over the regions
    (:func:`scenelib.evaluation.proposals.proposal_counts`), pooled over GT objects via num / den;
    also for objects ≥ 0.5 % / ≥ 1 % of the image (``_ge05pct`` / ``_ge1pct``) and over the first
    10 / 25 / 50 / 100 / 200 regions in rank order (``_at{N}``, the recall-vs-number curve)."""
    from .evaluation.proposals import CURVE_COUNTS, proposal_best_iou, proposal_counts

    if frame.instances is None:
        raise ValueError(f"image {frame.image_id!r} has no instance map: proposal recall needs GT instances")
    inst = np.asarray(frame.instances)
    masks = regions.masks()
    ids, best = proposal_best_iou(inst, masks)
    method = "ours_annotated" if cfg.proposals == "annotated" else "ours_auto"
    rows = [{"method": method, "family": "proposals", "metric": k, "value": r.value, "num": r.num, "den": r.den}
            for k, r in proposal_counts(inst, masks, curve=CURVE_COUNTS).items()]
    return ProposalsEval(ids, best, rows)
