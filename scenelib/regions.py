"""Object region proposals: randomized Prim's on a superpixel graph with learned merge weights,
plus 3D proposals, ranked together.

The paper (§3.3, "Region Proposals") builds a neighbourhood graph with
superpixels as nodes and runs the randomized Prim's algorithm of Manen et al.
(2013) on it. As in Manen et al., every edge carries the *learned* probability
that its two superpixels belong to one object
(:mod:`scenelib.region_learning`: colour, depth and normal discontinuities,
pre-processing's boundary strength and ``P_object``); seeds are sampled
according to superpixel objectness, so confidently-layout superpixels are never
seeds; a size target and a merging threshold are sampled per proposal and the
merge order is randomised, for diversity. The candidates are completed by the
connected components of the graph cut at several merge thresholds and by 3D
proposals (connected components of the non-layout points in the room frame at
several distance thresholds, split at support heights); all are ranked by one
learned score, and 100 are chosen greedily, each step taking the best score
discounted by the overlap with the regions already chosen (near-duplicates are
never chosen), so that the 100 cover many objects rather than many variants of
the most object-like ones.

In "annotated" mode the ground-truth instance masks are the regions
(:func:`annotated_regions`).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

__all__ = ["RegionConfig", "RegionProposals", "propose_regions", "propose_object_regions", "annotated_regions",
           "region_iou", "components_3d", "candidate_pool", "object_candidate_pool", "candidate_features",
           "heuristic_score", "select_regions", "CANDIDATE_FEATURE_NAMES", "SOURCES"]


@dataclass(frozen=True)
class RegionConfig:
    """Parameters of the region proposals.

    Attributes
    ----------
    num_proposals : int
        Number of regions to return (paper: 100), the best-ranked ones.
    min_seed_objectness : float
        Superpixels with ``P_object`` below this never seed a region; regions
        of lower mean ``P_object`` are not proposed.
    dup_iou : float
        A region whose pixel IoU with a better-ranked one exceeds this is a
        near-duplicate and is dropped.
    diversity : float
        Exponent of the soft suppression of the selection (:func:`select_regions`):
        a candidate's score is scaled by ``(1 − IoU_max)^diversity`` against the
        regions already kept (0: plain score order).
    size_range : (float, float)
        Target region size, as a fraction of the image's pixels, sampled
        log-uniformly per Prim's proposal (the "size constraint").
    threshold_range : (float, float)
        Merging threshold sampled uniformly per Prim's proposal: growth stops
        once the chosen frontier merge costs (``1 - P(same object)``) more.
    cost_noise : float
        Amplitude of the uniform noise added to every edge's merging cost per
        proposal, which randomises the merge order (Manen et al.).
    seed_balance : float
        Fraction of the seed distribution spread evenly over the segments of the
        graph cut at merge cost 0.5 (the rest is proportional to objectness), so
        that small objects are seeded as often as large ones.
    prim_draws : int
        Randomized Prim's proposals drawn (before ranking; independent of
        ``num_proposals``, so the first N of a longer list are the N-list).
    component_thresholds : tuple of float
        Merging costs at which the graph is cut into connected components,
        each a candidate.
    min_pixels : int
        Regions with fewer (full-resolution) pixels are discarded.
    max_fraction : float
        Regions covering more of the image are discarded.
    proposals_3d : bool
        Add the 3D proposals (:func:`components_3d`).
    object_threshold : float
        ``P_object`` from which a superpixel's points count as non-layout.
    voxel_sizes : tuple of float
        Distance thresholds (m) of the 3D connected components (voxel sizes).
    support_min_pixels : int
        Upward-facing non-layout pixels (proposal resolution) a height bin
        needs to count as a support surface (table top, seat, shelf).
    support_margin : float
        Points higher than a support surface by more than this (m) are "on" it.
    max_supports : int
        Support heights used at most (the most supported ones).
    """

    num_proposals: int = 100
    min_seed_objectness: float = 0.2
    dup_iou: float = 0.8
    diversity: float = 1.0
    size_range: tuple[float, float] = (0.0003, 0.35)
    threshold_range: tuple[float, float] = (0.3, 0.95)
    cost_noise: float = 0.15
    prim_draws: int = 300
    seed_balance: float = 0.5
    component_thresholds: tuple[float, ...] = (0.05, 0.15, 0.25, 0.35, 0.45, 0.55, 0.65, 0.75, 0.85, 0.95)
    min_pixels: int = 20
    max_fraction: float = 0.6
    proposals_3d: bool = True
    object_threshold: float = 0.3
    voxel_sizes: tuple[float, ...] = (0.03, 0.06, 0.12)
    support_min_pixels: int = 60
    support_margin: float = 0.02
    max_supports: int = 8

    def __post_init__(self) -> None:
        if not (np.isfinite(self.diversity) and self.diversity >= 0):
            raise ValueError(f"diversity must be a number >= 0 (0: plain score order), got {self.diversity!r}")
        if not (0 < self.dup_iou <= 1):
            raise ValueError(f"dup_iou must be an IoU in (0, 1], got {self.dup_iou!r}")
        if not (0 <= self.object_threshold <= 1):
            raise ValueError(f"object_threshold must be a probability in [0, 1], got {self.object_threshold!r}")


@dataclass
class RegionProposals:
    """A set of regions, each a set of superpixels.

    Attributes
    ----------
    superpixels : (H, W) int32, label 0..S-1 per pixel
    membership : (R, S) bool, ``membership[r, s]`` is True if superpixel s is in
        region r
    seeds : (R,) int64, seed superpixel of each region (-1 in annotated mode)
    scores : (R,) float64, region score (higher = more object-like)
    mode : {"auto", "annotated"}
    instance_ids : (R,) int64, GT instance id of each region (annotated mode),
        -1 otherwise
    """

    superpixels: np.ndarray
    membership: np.ndarray
    seeds: np.ndarray
    scores: np.ndarray
    mode: str = "auto"
    instance_ids: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.superpixels = np.asarray(self.superpixels, dtype=np.int32)
        self.membership = np.asarray(self.membership, dtype=bool)
        if self.membership.ndim != 2:
            raise ValueError(f"regions: membership must be (R, S) bool, got {self.membership.shape}")
        self.seeds = np.asarray(self.seeds, dtype=np.int64).reshape(-1)
        self.scores = np.asarray(self.scores, dtype=np.float64).reshape(-1)
        r = len(self.membership)
        if self.instance_ids is None:
            self.instance_ids = np.full(r, -1, np.int64)
        self.instance_ids = np.asarray(self.instance_ids, dtype=np.int64).reshape(-1)
        if not (len(self.seeds) == len(self.scores) == len(self.instance_ids) == r):
            raise ValueError(f"regions: membership has {r} rows but seeds/scores/instance_ids have "
                             f"{len(self.seeds)}/{len(self.scores)}/{len(self.instance_ids)}")

    def __len__(self) -> int:
        return len(self.membership)

    @property
    def shape(self) -> tuple[int, int]:
        return self.superpixels.shape

    def mask(self, r: int) -> np.ndarray:
        """(H, W) bool pixel mask of region ``r``."""
        return self.membership[r][self.superpixels]

    def masks(self) -> np.ndarray:
        """(R, H, W) bool pixel masks of all regions (computed on demand)."""
        if len(self) == 0:
            return np.zeros((0,) + self.shape, bool)
        return self.membership[:, self.superpixels]

    def boxes(self) -> np.ndarray:
        """(R, 4) int64 tight bounding box (r0, r1, c0, c1) of each region; (0, 0, 0, 0) for an empty one.

        The union of its superpixels' boxes (the box of a union of pixel sets is the union of their boxes).
        """
        from scipy.ndimage import find_objects

        S = self.membership.shape[1]
        sl = find_objects(self.superpixels + 1, max_label=S)
        sp = np.array([(s[0].start, s[0].stop, s[1].start, s[1].stop) if s is not None else (-1, -1, -1, -1)
                       for s in sl], np.int64).reshape(S, 4)
        out = np.zeros((len(self), 4), np.int64)
        present = sp[:, 0] >= 0
        for r in range(len(self)):
            b = sp[self.membership[r] & present]
            if len(b):
                out[r] = (b[:, 0].min(), b[:, 1].max(), b[:, 2].min(), b[:, 3].max())
        return out

    def pixel_counts(self) -> np.ndarray:
        """(R,) int64 pixels per region."""
        sizes = np.bincount(self.superpixels.ravel(), minlength=self.membership.shape[1])
        return self.membership.astype(np.int64) @ sizes

    def to_store(self) -> tuple[dict[str, np.ndarray], dict]:
        arrays = {"superpixels": self.superpixels, "membership": self.membership.astype(np.uint8),
                  "seeds": self.seeds, "scores": self.scores, "instance_ids": self.instance_ids}
        return arrays, {"mode": self.mode, "count": len(self), "format": "scene3d.regions/1"}

    @classmethod
    def from_store(cls, arrays: dict, attrs: dict) -> "RegionProposals":
        return cls(superpixels=arrays["superpixels"], membership=np.asarray(arrays["membership"]).astype(bool),
                   seeds=arrays["seeds"], scores=arrays["scores"], mode=attrs.get("mode", "auto"),
                   instance_ids=arrays.get("instance_ids"))


def _check_inputs(superpixels, edges, merge_prob, objectness, sizes):
    sp = np.asarray(superpixels)
    if sp.ndim != 2 or not np.issubdtype(sp.dtype, np.integer):
        raise ValueError(f"superpixels must be (H, W) integer labels, got {sp.shape} {sp.dtype}")
    obj = np.asarray(objectness, dtype=np.float64).reshape(-1)
    S = len(obj)
    if sp.size and (sp.min() < 0 or sp.max() >= S):
        raise ValueError(f"superpixels labels must lie in 0..{S - 1} (len(objectness)), "
                         f"got {sp.min()}..{sp.max()}")
    e = np.asarray(edges).reshape(-1, 2) if np.size(edges) else np.empty((0, 2), np.int64)
    if not np.issubdtype(e.dtype, np.integer):
        raise ValueError(f"edges must be (E, 2) integer superpixel pairs, got {e.dtype}")
    e = e.astype(np.int64)
    if len(e) and (e.min() < 0 or e.max() >= S):
        raise ValueError(f"edges must index superpixels 0..{S - 1}, got {e.min()}..{e.max()}")
    w = np.asarray(merge_prob, dtype=np.float64).reshape(-1)
    if len(w) != len(e):
        raise ValueError(f"merge_prob must be (E,) = ({len(e)},), got {w.shape}")
    if len(w) and (not np.isfinite(w).all() or w.min() < 0 or w.max() > 1):
        raise ValueError("merge probabilities must be finite and in [0, 1]")
    if not np.isfinite(obj).all() or (S and (obj.min() < 0 or obj.max() > 1)):
        raise ValueError("objectness must be finite and in [0, 1]")
    sz = np.asarray(sizes, dtype=np.int64).reshape(-1)
    if len(sz) != S:
        raise ValueError(f"sizes must be (S,) = ({S},), got {sz.shape}")
    return sp.astype(np.int32), e, w, obj, sz


def _grow(seed: int, nbr_ptr, nbr_idx, nbr_cost, sizes, target: int, threshold: float, noise: float,
          rand) -> np.ndarray:
    """Prim's growth from ``seed``: repeatedly add the frontier superpixel of smallest noisy cost
    (cost + ``noise`` × U(0, 1), drawn by ``rand()`` when the edge joins the frontier), until the
    region reaches ``target`` pixels or the chosen merge's cost exceeds ``threshold``."""
    S = len(sizes)
    inside = np.zeros(S, bool)
    inside[seed] = True
    total = int(sizes[seed])
    heap: list[tuple[float, float, int]] = []
    for k in range(nbr_ptr[seed], nbr_ptr[seed + 1]):
        c = nbr_cost[k]
        heapq.heappush(heap, (c + noise * rand(), c, nbr_idx[k]))
    while heap and total < target:
        _, c, m = heapq.heappop(heap)
        if inside[m]:
            continue
        if c > threshold:
            break
        inside[m] = True
        total += sizes[m]
        for k in range(nbr_ptr[m], nbr_ptr[m + 1]):
            n = nbr_idx[k]
            if not inside[n]:
                c = nbr_cost[k]
                heapq.heappush(heap, (c + noise * rand(), c, n))
    return inside


def region_iou(a: np.ndarray, b: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Pixel IoU between superpixel-set regions.

    Parameters
    ----------
    a : (S,) bool, one region; b : (R, S) bool, regions; sizes : (S,) pixels

    Returns
    -------
    iou : (R,) float64
    """
    w = np.asarray(sizes, np.float64)
    inter = (b & a) @ w
    union = (b | a) @ w
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def _prim_candidates(e, cost, obj, sz, eligible, cfg: "RegionConfig", rng) -> tuple[list, list]:
    S = len(obj)
    src = np.concatenate([e[:, 0], e[:, 1]])
    dst = np.concatenate([e[:, 1], e[:, 0]])
    dcost = np.concatenate([cost, cost])
    order = np.argsort(src, kind="stable")
    src, dst, dcost = src[order], dst[order], dcost[order]
    ptr = np.searchsorted(src, np.arange(S + 1)).tolist()
    dst_list = dst.tolist()
    cost_list = dcost.tolist()
    total_px = float(sz.sum())
    lo, hi = np.log(cfg.size_range[0]), np.log(cfg.size_range[1])
    p_seed = obj[eligible] / obj[eligible].sum()
    if cfg.seed_balance > 0 and len(e):
        # spread part of the seeds evenly over the segments of the graph cut at cost 0.5, so that
        # objects made of few superpixels are seeded as often as large ones
        seg = _components(e, cost, S, 0.5)[eligible]
        per_seg = np.bincount(seg)[seg].astype(np.float64)
        p_bal = obj[eligible] / per_seg
        p_seed = (1 - cfg.seed_balance) * p_seed + cfg.seed_balance * p_bal / p_bal.sum()
    seeds = rng.choice(eligible, size=int(cfg.prim_draws), p=p_seed)
    targets = np.ceil(np.exp(rng.uniform(lo, hi, int(cfg.prim_draws))) * total_px)
    thresholds = rng.uniform(*cfg.threshold_range, int(cfg.prim_draws))
    import random

    rand = random.Random(int(rng.integers(2**63))).random  # one stream, seeded from the stage's generator
    sizes = sz.tolist()
    out, used = [], []
    for seed, target, thr in zip(seeds.tolist(), targets.tolist(), thresholds.tolist()):
        out.append(_grow(seed, ptr, dst_list, cost_list, sizes, int(target), float(thr), float(cfg.cost_noise),
                         rand))
        used.append(seed)
    return out, used


def _components(e, cost, S: int, t: float) -> np.ndarray:
    """(S,) component label of every superpixel in the graph restricted to edges of cost ≤ t."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    keep = cost <= t
    g = coo_matrix((np.ones(int(keep.sum())), (e[keep, 0], e[keep, 1])), shape=(S, S))
    return connected_components(g, directed=False)[1]


def _component_candidates(e, cost, S: int, thresholds) -> list:
    """Components of at least two superpixels of the graph cut at each threshold (single
    superpixels are Prim's business: listing every one would swamp the ranking)."""
    out = []
    for t in thresholds:
        lab = _components(e, cost, S, t)
        multi = np.flatnonzero(np.bincount(lab) >= 2)
        out.append(lab[None, :] == multi[:, None])
    return [m for block in out for m in block]


#: Features of a candidate region for the learned ranking (:func:`candidate_features`).
CANDIDATE_FEATURE_NAMES = (
    "mean_obj", "min_obj", "outer_merge_mean", "outer_leak_frac", "inner_merge_mean", "inner_merge_min",
    "log_area", "log_superpixels", "perimeter_ratio", "bbox_fill", "border_frac", "aspect",
    "source_prim", "source_component", "source_3d", "outer_jump_frac", "height_min", "height_max",
    "log_metric_area", "depth_mean", "extent_horizontal", "extent_vertical", "outer_front_frac",
    "outer_behind_frac", "outer_merge_max", "outer_layout_frac", "log_count",
)
#: relative depth difference of two adjacent superpixels' means from which one is in front
FRONT_REL = 0.03
#: candidate sources (column order of the ``source_*`` features)
SOURCES = ("prim", "component", "3d")


class _Rows:
    """The True entries of a (K, N) bool matrix, row by row, for per-row reductions."""

    def __init__(self, mask: np.ndarray):
        self.K = mask.shape[0]
        rows, self.cols = np.nonzero(mask)
        self.starts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]]) if len(rows) else np.empty(0, np.int64)
        self.rows = rows[self.starts]

    def reduce(self, values: np.ndarray, ufunc, empty: float) -> np.ndarray:
        """``ufunc.reduce`` of ``values[j]`` over each row's True columns j (``empty`` for a row
        without any); ``values`` (N,) or (N, C)."""
        v = np.asarray(values, np.float64)[self.cols]
        out = np.full((self.K,) + v.shape[1:], empty, np.float64)
        if len(self.starts):
            out[self.rows] = ufunc.reduceat(v, self.starts, axis=0)
        return out


def _sp_geometry(sp: np.ndarray, S: int):
    """Per-superpixel bounding box (row/col min, max) and image-border pixel count."""
    from scipy import ndimage

    box = np.zeros((S, 4))
    for k, sl in enumerate(ndimage.find_objects(sp + 1, max_label=S)):
        if sl is not None:
            box[k] = (sl[0].start, sl[0].stop, sl[1].start, sl[1].stop)
    border = np.bincount(np.concatenate([sp[0], sp[-1], sp[1:-1, 0], sp[1:-1, -1]]), minlength=S)
    return box, border.astype(np.float64)


def candidate_features(cands: np.ndarray, source: np.ndarray, sp: np.ndarray, e: np.ndarray, w: np.ndarray,
                       blen: np.ndarray, obj: np.ndarray, sz: np.ndarray, edge_jump: np.ndarray | None = None,
                       sp_height: np.ndarray | None = None, sp_geometry: np.ndarray | None = None,
                       counts: np.ndarray | None = None) -> np.ndarray:
    """Features of candidate regions, columns :data:`CANDIDATE_FEATURE_NAMES`.

    Parameters
    ----------
    cands : (K, S) bool superpixel sets; source : (K,) int index into :data:`SOURCES`
    sp : (H, W) superpixel labels; e : (E, 2) pairs; w : (E,) merge probabilities;
    blen : (E,) shared boundary lengths; obj : (S,) objectness; sz : (S,) pixels
    edge_jump : (E,) optional fraction of each pair's boundary with a depth jump
    sp_height : (S,) optional height above the floor (m, NaN unknown)
    sp_geometry : (S, 6) optional, :attr:`scenelib.region_learning.RegionGraph.sp_geometry`
        (mean depth, metric area, room x / y / z, valid fraction)
    counts : (K,) optional, how many times each candidate was generated

    Returns
    -------
    (K, F) float64 (``scenelib.preprocess.MISSING`` where undefined)

    Notes
    -----
    Besides the region's objectness, boundary (merge probabilities across it and inside,
    depth jumps) and image shape, the metric ones: its area in m² (``log_metric_area``),
    mean depth, the horizontal and vertical extent of its superpixels' mean room-frame
    positions, the share of its outer boundary where it lies in front of the neighbour
    (mean depths differing by more than :data:`FRONT_REL`, relative) or behind it, and
    where the neighbour is layout (``P_object`` < 0.5); the strongest merge probability
    across the boundary; and ``log(1 + count)``, since regions that many randomized
    growths reach are stable.
    """
    from .preprocess import MISSING

    K, S = cands.shape
    cf = cands.astype(np.float32)
    szf = sz.astype(np.float64)
    area = (cf @ np.stack([szf, obj * szf], 1).astype(np.float32)).astype(np.float64)
    area, mean_obj = area[:, 0], area[:, 1] / np.maximum(area[:, 0], 1e-12)
    members = _Rows(cands)
    min_obj = members.reduce(obj, np.minimum, 2.0)
    ia = ib = outer = None
    if len(e):
        ia, ib = cands[:, e[:, 0]], cands[:, e[:, 1]]
        inner = ia & ib
        outer = ia ^ ib
        jump = np.zeros(len(e)) if edge_jump is None else np.clip(np.asarray(edge_jump, np.float64), 0, 1)
        o = (outer.astype(np.float32)
             @ np.stack([blen, blen * w, blen * (w > 0.5), blen * jump], 1).astype(np.float32)).astype(np.float64)
        lw = o[:, 0]
        ow, leak, ojump = (np.where(lw > 0, o[:, k] / np.maximum(lw, 1e-12), 0.0) for k in (1, 2, 3))
        i_ = (inner.astype(np.float32) @ np.stack([np.ones(len(e)), w], 1).astype(np.float32)).astype(np.float64)
        iw = np.where(i_[:, 0] > 0, i_[:, 1] / np.maximum(i_[:, 0], 1), 1.0)
        iwmin = _Rows(inner).reduce(w, np.minimum, 1.0)
    else:
        lw = ow = leak = ojump = np.zeros(K)
        iw = iwmin = np.ones(K)
    box, border = _sp_geometry(np.asarray(sp), S)
    big = 1e9
    r0, c0 = members.reduce(box[:, [0, 2]], np.minimum, big).T
    r1, c1 = members.reduce(box[:, [1, 3]], np.maximum, -big).T
    bh, bw = np.maximum(r1 - r0, 1), np.maximum(c1 - c0, 1)
    bfill = area / (bh * bw)
    bord = (cf @ border.astype(np.float32)).astype(np.float64)
    perim = lw + bord
    if sp_height is not None:
        hs = np.asarray(sp_height, np.float64)
        hmin = members.reduce(hs, np.fmin, np.nan)      # fmin / fmax skip unknown heights
        hmax = members.reduce(hs, np.fmax, np.nan)
    else:
        hmin = hmax = np.full(K, np.nan)
    src = np.zeros((K, len(SOURCES)))
    src[np.arange(K), np.asarray(source, np.int64)] = 1.0
    total = float(szf.sum()) or 1.0
    geo = _metric_features(cands, cf, e, w, blen, lw, obj, ia, ib, outer, members, sp_geometry)
    cnt = np.ones(K) if counts is None else np.asarray(counts, np.float64).reshape(-1)
    F = np.column_stack([mean_obj, min_obj, ow, leak, iw, iwmin, np.log(np.maximum(area, 1) / total),
                         np.log(cands.sum(axis=1).clip(1)), perim / np.sqrt(np.maximum(area, 1)), bfill,
                         bord / np.maximum(perim, 1e-12), np.log(bh / bw), src, ojump, hmin, hmax, geo,
                         np.log1p(cnt)])
    return np.where(np.isfinite(F), F, MISSING)


def _metric_features(cands, cf, e, w, blen, lw, obj, ia, ib, outer, members, geom) -> np.ndarray:
    """(K, 8) metric-area / depth / extent / boundary-order features of :func:`candidate_features`
    (``ia``, ``ib``: (K, E) membership of each edge's ends; ``outer = ia ^ ib``)."""
    K, S = cands.shape
    out = np.full((K, 8), np.nan)
    if len(e):
        a_in, b_in = (ia & outer).astype(np.float32), (ib & outer).astype(np.float32)
        oa, ob = obj[e[:, 0]], obj[e[:, 1]]
        out[:, 6] = _Rows(outer).reduce(w, np.maximum, 0.0)
        lay = (a_in @ (blen * (ob < 0.5)).astype(np.float32) + b_in @ (blen * (oa < 0.5)).astype(np.float32))
        out[:, 7] = np.where(lw > 0, lay / np.maximum(lw, 1e-12), 0.0)
    if geom is None:
        return out
    g = np.asarray(geom, np.float64)
    if g.shape != (S, 6):
        raise ValueError(f"sp_geometry must be (S, 6) = ({S}, 6), got {g.shape}")
    ok = np.isfinite(g[:, 1]) & np.isfinite(g[:, 0])
    marea = np.where(ok, g[:, 1], 0.0)
    A = cf @ np.stack([marea, marea * np.where(ok, g[:, 0], 0.0)], 1).astype(np.float32)
    A = A.astype(np.float64)
    out[:, 0] = np.where(A[:, 0] > 0, np.log(np.maximum(A[:, 0], 1e-12)), np.nan)
    out[:, 1] = np.where(A[:, 0] > 0, A[:, 1] / np.maximum(A[:, 0], 1e-12), np.nan)
    pos = np.where(np.isfinite(g[:, 2:5]).all(axis=1)[:, None], g[:, 2:5], np.nan)
    ext = list((members.reduce(pos, np.fmax, np.nan) - members.reduce(pos, np.fmin, np.nan)).T)
    out[:, 2] = np.hypot(ext[0], ext[2])
    out[:, 3] = ext[1]
    if len(e):
        da, db = g[e[:, 0], 0], g[e[:, 1], 0]
        with np.errstate(invalid="ignore"):
            rel = (db - da) / np.maximum(np.fmin(da, db), 1e-3)
        a_front = (blen * (rel > FRONT_REL)).astype(np.float32)     # a nearer than b
        b_front = (blen * (rel < -FRONT_REL)).astype(np.float32)
        front = a_in @ a_front + b_in @ b_front
        behind = a_in @ b_front + b_in @ a_front
        out[:, 4] = np.where(lw > 0, front / np.maximum(lw, 1e-12), 0.0)
        out[:, 5] = np.where(lw > 0, behind / np.maximum(lw, 1e-12), 0.0)
    return out


def heuristic_score(features: np.ndarray) -> np.ndarray:
    """Score without a learned ranking: mean objectness × (1 − mean merge probability across the
    outer boundary) — object-like and well separated from the surroundings."""
    f = np.asarray(features, np.float64)
    return f[:, 0] * (1.0 - f[:, 2])


def candidate_pool(superpixels: np.ndarray, edges: np.ndarray, merge_prob: np.ndarray,
                   objectness: np.ndarray, sizes: np.ndarray, cfg: "RegionConfig" = None, rng=None, *,
                   boundary_len: np.ndarray | None = None, extra: np.ndarray | None = None,
                   edge_jump: np.ndarray | None = None, sp_height: np.ndarray | None = None,
                   sp_geometry: np.ndarray | None = None):
    """All candidate regions of one image before ranking (see :func:`propose_regions`).

    Returns
    -------
    cands : (K, S) bool, distinct, each within the size limits and of mean objectness ≥
        ``min_seed_objectness``; seeds : (K,) int64; features : (K, F) float64
        (:func:`candidate_features`)
    """
    cfg = cfg if cfg is not None else RegionConfig()
    rng = np.random.default_rng(rng)
    sp, e, w, obj, sz = _check_inputs(superpixels, edges, merge_prob, objectness, sizes)
    S = len(obj)
    F = len(CANDIDATE_FEATURE_NAMES)
    none = (np.zeros((0, S), bool), np.empty(0, np.int64), np.empty((0, F)))
    blen = np.ones(len(e)) if boundary_len is None else np.asarray(boundary_len, np.float64).reshape(-1)
    if len(blen) != len(e):
        raise ValueError(f"boundary_len must be (E,) = ({len(e)},), got {blen.shape}")
    jump = None if edge_jump is None else np.asarray(edge_jump, np.float64).reshape(-1)
    if jump is not None and len(jump) != len(e):
        raise ValueError(f"edge_jump must be (E,) = ({len(e)},), got {jump.shape}")
    eligible = np.flatnonzero((obj >= cfg.min_seed_objectness) & (obj > 0) & (sz > 0))
    if len(eligible) == 0 or S == 0:
        return none
    loop = e[:, 0] == e[:, 1]
    e, w, blen = e[~loop], w[~loop], blen[~loop]
    jump = None if jump is None else jump[~loop]
    cost = 1.0 - w
    prim, prim_seeds = _prim_candidates(e, cost, obj, sz, eligible, cfg, rng)
    comps = _component_candidates(e, cost, S, cfg.component_thresholds)
    blocks = [np.asarray(prim, bool).reshape(-1, S), np.asarray(comps, bool).reshape(-1, S)]
    if extra is not None:
        ex = np.asarray(extra, bool)
        if ex.ndim != 2 or ex.shape[1] != S:
            raise ValueError(f"extra regions must be (K, {S}) bool, got {ex.shape}")
        blocks.append(ex)
    cands = np.concatenate(blocks)
    source = np.concatenate([np.full(len(b), k, np.int64) for k, b in enumerate(blocks)])
    other = cands[len(prim):]
    oseeds = np.argmax(np.where(other, obj[None, :], -1.0), axis=1) if len(other) else np.empty(0, np.int64)
    seeds = np.concatenate([np.asarray(prim_seeds, np.int64), oseeds.astype(np.int64)])
    szf = sz.astype(np.float64)
    area = cands.astype(np.float64) @ szf
    mean_obj = (cands.astype(np.float64) @ (obj * szf)) / np.maximum(area, 1e-12)
    ok = ((area >= cfg.min_pixels) & (area <= cfg.max_fraction * (float(szf.sum()) or 1.0))
          & (mean_obj >= cfg.min_seed_objectness))
    cands, seeds, source = cands[ok], seeds[ok], source[ok]
    if len(cands) == 0:
        return none
    # identical candidates: keep the first, count them all
    packed = np.ascontiguousarray(np.packbits(cands, axis=1))
    rows = packed.view(np.dtype((np.void, packed.shape[1]))).reshape(-1)   # one byte string per candidate
    _, first, inv = np.unique(rows, return_index=True, return_inverse=True)
    count = np.bincount(inv.reshape(-1))
    order = np.argsort(first)
    first, count = first[order], count[order]
    cands, seeds, source = cands[first], seeds[first], source[first]
    feats = candidate_features(cands, source, sp, e, w, blen, obj, sz, jump, sp_height, sp_geometry, count)
    return cands, seeds, feats


def select_regions(cands: np.ndarray, score: np.ndarray, sizes: np.ndarray, num: int, dup_iou: float,
                   diversity: float = 0.0, *, return_scores: bool = False):
    """Greedy choice of ``num`` candidates, best first.

    Parameters
    ----------
    cands : (K, S) bool superpixel sets; score : (K,) ranking score (≥ 0 when ``diversity`` > 0);
    sizes : (S,) pixels per superpixel; num : int, candidates to keep
    dup_iou : float, a candidate whose pixel IoU with a kept one exceeds this is never kept
        (near-duplicate)
    diversity : float ≥ 0, with 0 candidates are taken in score order; otherwise each step
        takes the candidate of largest ``score × (1 − IoU_max)^diversity``, ``IoU_max`` its
        largest pixel IoU with the ones kept so far, so that a region overlapping a kept one
        waits behind one that covers something new (a soft non-maximum suppression)

    return_scores : bool, also return each chosen candidate's score as discounted when it was
        chosen (non-increasing along the list)

    Returns
    -------
    (≤ num,) int64 indices into ``cands``, in the order chosen (and with ``return_scores``
    their (≤ num,) float64 discounted scores)
    """
    score = np.asarray(score, np.float64).reshape(-1)
    cands = np.asarray(cands, bool)
    if len(score) != len(cands):
        raise ValueError(f"score must be ({len(cands)},), got {score.shape}")
    if diversity < 0 or not np.isfinite(diversity):
        raise ValueError(f"diversity must be a finite number >= 0, got {diversity}")
    num = max(int(num), 0)
    szf = np.asarray(sizes, np.float64)
    if diversity == 0:
        order = np.argsort(-score, kind="stable")
        kept: list[int] = []
        kept_w = np.zeros((num, cands.shape[1]))   # kept regions, pixel-weighted
        kept_area = np.zeros(num)
        for k in order:
            if len(kept) >= num:
                break
            m = cands[k]
            area = float(szf[m].sum())
            if kept:
                n = len(kept)
                inter = kept_w[:n, m].sum(axis=1)
                if (inter / np.maximum(kept_area[:n] + area - inter, 1e-12)).max() > dup_iou:
                    continue
            kept_w[len(kept)] = np.where(m, szf, 0.0)
            kept_area[len(kept)] = area
            kept.append(int(k))
        idx = np.asarray(kept, np.int64)
        return (idx, score[idx]) if return_scores else idx
    if len(score) and score.min() < 0:
        raise ValueError("select_regions with diversity > 0 needs scores >= 0")
    W = cands * szf.astype(np.float32)[None, :]     # pixel-weighted membership (exact integers)
    area = W.sum(axis=1, dtype=np.float64)
    iou_max = np.zeros(len(score))
    open_ = np.ones(len(score), bool)
    kept, kept_eff = [], []
    while len(kept) < num and open_.any():
        eff = np.where(open_, score * (1.0 - iou_max) ** diversity, -1.0)
        k = int(np.argmax(eff))
        kept.append(k)
        kept_eff.append(float(eff[k]))
        open_[k] = False
        m = cands[k]
        inter = W[:, m].sum(axis=1, dtype=np.float64)
        iou = inter / np.maximum(area + area[k] - inter, 1e-12)
        iou_max = np.maximum(iou_max, iou)
        open_ &= iou_max <= dup_iou
    idx = np.asarray(kept, np.int64)
    return (idx, np.asarray(kept_eff, np.float64)) if return_scores else idx


def propose_regions(superpixels: np.ndarray, edges: np.ndarray, merge_prob: np.ndarray,
                    objectness: np.ndarray, sizes: np.ndarray, cfg: RegionConfig = RegionConfig(),
                    rng=None, *, boundary_len: np.ndarray | None = None,
                    extra: np.ndarray | None = None, edge_jump: np.ndarray | None = None,
                    sp_height: np.ndarray | None = None, sp_geometry: np.ndarray | None = None,
                    ranker=None) -> RegionProposals:
    """Object region proposals by randomized Prim's on a superpixel graph, ranked.

    Parameters
    ----------
    superpixels : (H, W) int32, superpixel label 0..S-1 per pixel
    edges : (E, 2) int, adjacent superpixel pairs
    merge_prob : (E,) float in [0, 1], probability that the pair belongs to one object
        (the learned merge weight, :class:`scenelib.region_learning.MergeModel`)
    objectness : (S,) float in [0, 1], ``P_object`` per superpixel
    sizes : (S,) int, pixels per superpixel
    cfg : RegionConfig
    rng : numpy.random.Generator or seed
    boundary_len : (E,) float, optional, shared boundary length of each pair (weights the
        boundary term of the score; 1 per edge without it)
    extra : (K, S) bool, optional, further candidate regions (e.g. 3D proposals) ranked
        together with the graph's
    edge_jump, sp_height, sp_geometry : optional inputs of the ranking's features
        (:func:`candidate_features`)
    ranker : callable (K, F) candidate features -> (K,) scores, optional (the learned
        ranking, :meth:`scenelib.region_learning.MergeModel.rank`); without it
        :func:`heuristic_score`

    Returns
    -------
    RegionProposals
        Up to ``cfg.num_proposals`` regions, best first, with their scores as
        discounted when chosen (non-increasing). Empty
        (0 regions) when no superpixel reaches ``cfg.min_seed_objectness``.

    Notes
    -----
    Candidates: (1) ``prim_draws`` randomized Prim's regions — a seed drawn with
    probability proportional to objectness among superpixels with objectness ≥
    ``min_seed_objectness``; a target size (log-uniform in ``size_range`` of the
    image) and a merging threshold (uniform in ``threshold_range``); every edge's
    merging cost ``1 - merge_prob`` gets uniform noise of amplitude ``cost_noise``
    that orders the merges; the region grows by Prim's rule until the target size
    is reached or the chosen merge costs more than the threshold. (2) The connected
    components of the graph restricted to edges of cost ≤ t, for t in
    ``component_thresholds``. (3) ``extra``. Score: ``ranker`` of the candidates'
    features, or the heuristic (mean objectness × (1 − mean merge probability
    across the outer boundary)). Regions smaller than ``min_pixels``, larger than ``max_fraction`` of the image
    or of mean objectness below ``min_seed_objectness`` are dropped; the rest are
    chosen by :func:`select_regions` (score discounted by ``(1 − IoU_max)^diversity``
    against the chosen ones; none of pixel IoU above ``dup_iou`` with a chosen one).

    References
    ----------
    Guo, Zou, Hoiem, §3.3 "Region Proposals"; Manen, Guillaumin, Van Gool,
    "Prime Object Proposals with Randomized Prim's Algorithm", ICCV 2013.
    """
    sp = np.asarray(superpixels)
    cands, seeds, feats = candidate_pool(superpixels, edges, merge_prob, objectness, sizes, cfg, rng,
                                         boundary_len=boundary_len, extra=extra, edge_jump=edge_jump,
                                         sp_height=sp_height, sp_geometry=sp_geometry)
    if len(cands) == 0:
        return RegionProposals(sp, np.zeros((0, len(np.asarray(objectness).reshape(-1))), bool),
                               np.empty(0, np.int64), np.empty(0))
    score = heuristic_score(feats) if ranker is None else np.asarray(ranker(feats), np.float64)
    keep, chosen = select_regions(cands, np.maximum(score, 0.0), np.asarray(sizes), cfg.num_proposals,
                                  cfg.dup_iou, cfg.diversity, return_scores=True)
    return RegionProposals(sp, cands[keep], seeds[keep], chosen)


def _support_heights(h: np.ndarray, up: np.ndarray, min_pixels: int, bin_size: float = 0.02) -> np.ndarray:
    """Heights of horizontal upward-facing surfaces among non-layout points (histogram peaks),
    most supported first."""
    hs = h[up]
    if len(hs) < min_pixels:
        return np.empty(0)
    lo = float(hs.min())
    bins = np.floor((hs - lo) / bin_size).astype(np.int64)
    cnt = np.bincount(bins)
    sm = cnt.astype(np.float64)
    sm[1:] += cnt[:-1]
    sm[:-1] += cnt[1:]
    peaks = [k for k in range(len(sm)) if sm[k] >= min_pixels and sm[k] == sm[max(k - 1, 0):k + 2].max()]
    heights, support = [], []
    for k in peaks:
        hk = lo + (k + 0.5) * bin_size
        if not heights or hk - heights[-1] > 2 * bin_size:
            heights.append(hk)
            support.append(sm[k])
    order = np.argsort(-np.asarray(support), kind="stable")
    return np.asarray(heights)[order] if heights else np.empty(0)


def components_3d(graph, objectness: np.ndarray, cfg: RegionConfig = RegionConfig()) -> np.ndarray:
    """3D proposals: connected components of the non-layout points in the room frame.

    Parameters
    ----------
    graph : scenelib.region_learning.RegionGraph (points, normals in the room frame, floor height)
    objectness : (S,) float, ``P_object`` per superpixel of the graph
    cfg : RegionConfig (``object_threshold``, ``voxel_sizes``, ``support_min_pixels``,
        ``support_margin``)

    Returns
    -------
    (K, S) bool superpixel sets

    Notes
    -----
    Non-layout points: valid points of superpixels with ``P_object ≥
    object_threshold`` higher than ``support_margin`` above the floor. They are
    voxelised at each size of ``voxel_sizes`` and labelled by 26-connectivity
    (``scipy.ndimage.label``): points closer than about one voxel join. Each
    component is also split at every support height (peaks of the height
    histogram of upward-facing non-layout points — table tops, seats, shelves):
    the points above it (what stands on the support) and those at or below it
    (the supporting furniture) are labelled separately. A superpixel belongs to
    a component when most of its non-layout points do.
    """
    from scipy import ndimage

    sp = graph.superpixels.ravel()
    S = graph.n_superpixels
    obj = np.asarray(objectness, np.float64).reshape(-1)
    if len(obj) != S:
        raise ValueError(f"objectness must be (S,) = ({S},), got {obj.shape}")
    P = graph.points_room.reshape(-1, 3)
    N = graph.normals_room.reshape(-1, 3)
    fy = graph.floor_y if np.isfinite(graph.floor_y) else (np.percentile(P[graph.valid.ravel(), 1], 1)
                                                          if graph.valid.any() else 0.0)
    h = P[:, 1] - fy
    nl = graph.valid.ravel() & (obj[sp] >= cfg.object_threshold) & (h > cfg.support_margin)
    idx = np.flatnonzero(nl)
    if len(idx) < 10:
        return np.zeros((0, S), bool)
    pts, hp, lab = P[idx], h[idx], sp[idx]
    per_sp = np.bincount(lab, minlength=S).astype(np.float64)
    supports = _support_heights(hp, N[idx, 1] > 0.95, cfg.support_min_pixels)[: cfg.max_supports]
    # point subsets: all; above / at-or-below each support height
    subsets = [np.ones(len(idx), bool)]
    for hs in supports:
        subsets += [hp > hs + cfg.support_margin, hp <= hs + cfg.support_margin]
    out = []
    for v in cfg.voxel_sizes:
        vox = np.floor((pts - pts.min(axis=0)) / v).astype(np.int64)
        for sub in subsets:
            if sub.sum() < 10:
                continue
            vs = vox[sub]
            vmin = vs.min(axis=0)
            vs = vs - vmin
            shape = tuple(int(x) + 1 for x in vs.max(axis=0))
            if np.prod(shape, dtype=np.float64) > 2e7:
                continue
            grid = np.zeros(shape, bool)
            grid[vs[:, 0], vs[:, 1], vs[:, 2]] = True
            labels, n = ndimage.label(grid, structure=np.ones((3, 3, 3), bool))
            if n == 0:
                continue
            comp = labels[vs[:, 0], vs[:, 1], vs[:, 2]] - 1
            # superpixel x component counts; a superpixel joins the component holding most of its points
            cont = np.bincount(lab[sub].astype(np.int64) * n + comp, minlength=S * n).reshape(S, n)
            best = np.argmax(cont, axis=1)
            frac = cont[np.arange(S), best] / np.maximum(per_sp, 1)
            member = frac >= 0.5
            for c in np.unique(best[member]):
                out.append(member & (best == c))
    if not out:
        return np.zeros((0, S), bool)
    return np.asarray(out, bool)


def _graph_inputs(graph, merge_prob, cfg: RegionConfig):
    from .preprocess import PAIR_FEATURE_NAMES

    sp_full = graph.superpixels_full()
    S = graph.n_superpixels
    sizes = np.bincount(sp_full.ravel(), minlength=S)
    jump = np.asarray(graph.features, np.float64)[:, PAIR_FEATURE_NAMES.index("jump_frac")]
    jump = np.where(jump >= 0, jump, 0.0)
    extra = components_3d(graph, graph.objectness, cfg) if cfg.proposals_3d else None
    return (sp_full, np.asarray(graph.pairs, np.int64).reshape(-1, 2),
            np.clip(np.asarray(merge_prob, np.float64), 0, 1), graph.objectness, sizes), \
        dict(boundary_len=graph.boundary_len, extra=extra, edge_jump=jump, sp_height=graph.sp_height,
             sp_geometry=getattr(graph, "sp_geometry", None))


def object_candidate_pool(graph, merge_prob: np.ndarray, cfg: RegionConfig = RegionConfig(), rng=None):
    """:func:`candidate_pool` of one image's proposals graph (with its 3D proposals).

    Returns
    -------
    sp_full : (H, W) int32 full-resolution superpixels; sizes : (S,) pixels;
    cands, seeds, features as :func:`candidate_pool`
    """
    args, kw = _graph_inputs(graph, merge_prob, cfg)
    return (args[0], args[4]) + candidate_pool(*args, cfg, rng, **kw)


def propose_object_regions(graph, merge_prob: np.ndarray, cfg: RegionConfig = RegionConfig(),
                           rng=None, ranker=None) -> RegionProposals:
    """Region proposals of one image from its proposals' superpixel graph.

    Parameters
    ----------
    graph : scenelib.region_learning.RegionGraph
    merge_prob : (E,) float, learned same-object probability of ``graph.pairs``
    cfg : RegionConfig
    rng : numpy Generator or seed
    ranker : callable (K, F) candidate features -> (K,) scores (the learned ranking), optional

    Returns
    -------
    RegionProposals with full-resolution (H, W) ``superpixels`` (the graph's, nearest-upsampled),
    best first
    """
    args, kw = _graph_inputs(graph, merge_prob, cfg)
    return propose_regions(*args, cfg, rng, ranker=ranker, **kw)


def annotated_regions(instances: np.ndarray) -> RegionProposals:
    """Ground-truth instance masks as regions ("annotated" mode).

    Parameters
    ----------
    instances : (H, W) int, instance id per pixel, 0 = no instance

    Returns
    -------
    RegionProposals
        One region per instance id > 0 (sorted by id), each a single
        "superpixel"; pixels without an instance form a last superpixel that
        belongs to no region. ``instance_ids`` gives each region's id; scores
        are 1 and seeds -1.
    """
    inst = np.asarray(instances)
    if inst.ndim != 2 or not np.issubdtype(inst.dtype, np.integer):
        raise ValueError(f"instances must be (H, W) integer ids, got {inst.shape} {inst.dtype}")
    ids = np.unique(inst[inst > 0])
    R = len(ids)
    lookup = np.searchsorted(ids, inst)
    sp = np.where(inst > 0, lookup, R).astype(np.int32)
    membership = np.zeros((R, R + 1), bool)
    membership[np.arange(R), np.arange(R)] = True
    return RegionProposals(sp, membership, np.full(R, -1, np.int64), np.ones(R), mode="annotated",
                           instance_ids=ids.astype(np.int64))
