"""Object region proposals: randomized Prim's on the superpixel graph.

The paper (§3.3, "Region Proposals") builds a neighbourhood graph with
superpixels as nodes and boundary strengths as edge weights, and runs the
randomized Prim's algorithm of Manen et al. (2013) on it. Seeds are sampled
according to superpixel objectness, so confidently-layout superpixels are never
seeds; size constraints and merging thresholds are sampled per proposal for
diversity; near-duplicate regions are suppressed; 100 proposals are kept.

In "annotated" mode the ground-truth instance masks are the regions
(:func:`annotated_regions`).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

__all__ = ["RegionConfig", "RegionProposals", "propose_regions", "annotated_regions",
           "merging_costs", "region_iou"]


@dataclass(frozen=True)
class RegionConfig:
    """Parameters of the randomized-Prim's region proposals.

    Attributes
    ----------
    num_proposals : int
        Number of regions to return (paper: 100).
    min_seed_objectness : float
        Superpixels with ``P_object`` below this never seed a region.
    dup_iou : float
        A new region whose pixel IoU with a kept one exceeds this is a
        near-duplicate and is dropped.
    size_range : (float, float)
        Target region size, as a fraction of the image's pixels, sampled
        log-uniformly per proposal (the "size constraint").
    threshold_range : (float, float)
        Merging threshold sampled uniformly per proposal: growth stops once
        the cheapest frontier merge costs more than it.
    cost_noise : float
        Amplitude of the uniform noise added to every edge's merging cost per
        proposal (the randomisation of Manen et al.).
    max_attempts : int
        Proposals tried at most, as a multiple of ``num_proposals``.
    min_pixels : int
        Regions with fewer pixels are discarded.
    """

    num_proposals: int = 100
    min_seed_objectness: float = 0.2
    dup_iou: float = 0.9
    size_range: tuple[float, float] = (0.003, 0.35)
    threshold_range: tuple[float, float] = (0.3, 0.95)
    cost_noise: float = 0.15
    max_attempts: int = 6
    min_pixels: int = 20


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


def _check_inputs(superpixels, edges, boundary, objectness, sizes):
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
    b = np.asarray(boundary, dtype=np.float64).reshape(-1)
    if len(b) != len(e):
        raise ValueError(f"boundary must be (E,) = ({len(e)},), got {b.shape}")
    if len(b) and (not np.isfinite(b).all() or b.min() < 0 or b.max() > 1):
        raise ValueError("boundary strengths must be finite and in [0, 1]")
    if not np.isfinite(obj).all() or (S and (obj.min() < 0 or obj.max() > 1)):
        raise ValueError("objectness must be finite and in [0, 1]")
    sz = np.asarray(sizes, dtype=np.int64).reshape(-1)
    if len(sz) != S:
        raise ValueError(f"sizes must be (S,) = ({S},), got {sz.shape}")
    return sp.astype(np.int32), e, b, obj, sz


def merging_costs(edges: np.ndarray, boundary: np.ndarray, objectness: np.ndarray) -> np.ndarray:
    """Directed merging cost of adding a superpixel across an edge.

    Parameters
    ----------
    edges : (E, 2) int, adjacent superpixel pairs (a, b)
    boundary : (E,) float in [0, 1], boundary strength of each edge
    objectness : (S,) float in [0, 1], ``P_object`` of each superpixel

    Returns
    -------
    cost : (E, 2) float64 in [0, 1]; ``cost[e, 0]`` is the cost of adding
        ``edges[e, 1]`` to a region holding ``edges[e, 0]`` and ``cost[e, 1]``
        the reverse.

    Notes
    -----
    The paper's Fig. 4 shows "the merging costs weighted by objectness"
    without a formula. We use ``1 - (1 - b) * P_object(added)``: across a weak
    boundary into an object-like superpixel the cost is the boundary strength
    ``b``; into a confident layout superpixel it is 1 whatever the boundary,
    so regions do not leak into walls and floor.
    """
    keep = 1.0 - np.asarray(boundary, float)
    o = np.asarray(objectness, float)
    return np.stack([1.0 - keep * o[edges[:, 1]], 1.0 - keep * o[edges[:, 0]]], axis=1)


def _grow(seed: int, nbr_ptr, nbr_idx, nbr_cost, sizes, target: int, threshold: float) -> np.ndarray:
    """Prim's growth from ``seed``: repeatedly add the cheapest frontier superpixel."""
    S = len(sizes)
    inside = np.zeros(S, bool)
    inside[seed] = True
    total = int(sizes[seed])
    heap: list[tuple[float, int]] = []
    for k in range(nbr_ptr[seed], nbr_ptr[seed + 1]):
        heapq.heappush(heap, (nbr_cost[k], int(nbr_idx[k])))
    while heap and total < target:
        c, m = heapq.heappop(heap)
        if inside[m]:
            continue
        if c > threshold:
            break
        inside[m] = True
        total += int(sizes[m])
        for k in range(nbr_ptr[m], nbr_ptr[m + 1]):
            n = int(nbr_idx[k])
            if not inside[n]:
                heapq.heappush(heap, (nbr_cost[k], n))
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


def propose_regions(superpixels: np.ndarray, edges: np.ndarray, boundary: np.ndarray,
                    objectness: np.ndarray, sizes: np.ndarray, cfg: RegionConfig = RegionConfig(),
                    rng=None) -> RegionProposals:
    """Object region proposals by randomized Prim's on the superpixel graph.

    Parameters
    ----------
    superpixels : (H, W) int32, superpixel label 0..S-1 per pixel
    edges : (E, 2) int, adjacent superpixel pairs
    boundary : (E,) float in [0, 1], boundary strength of each pair
    objectness : (S,) float in [0, 1], ``P_object`` per superpixel
    sizes : (S,) int, pixels per superpixel
    cfg : RegionConfig
    rng : numpy.random.Generator or seed

    Returns
    -------
    RegionProposals
        Up to ``cfg.num_proposals`` distinct regions, in the order found,
        scored by pixel-weighted mean objectness times the mean strength of
        the region's outer boundary. Empty (0 regions) when no superpixel
        reaches ``cfg.min_seed_objectness``.

    Notes
    -----
    Per proposal: a seed is drawn with probability proportional to
    objectness among superpixels with objectness >= ``min_seed_objectness``;
    a target size (log-uniform in ``size_range`` of the image) and a merging
    threshold (uniform in ``threshold_range``) are drawn; every directed
    merging cost (:func:`merging_costs`) gets uniform noise of amplitude
    ``cost_noise``; the region then grows by Prim's rule, adding the frontier
    superpixel with the smallest cost until the target size is reached or the
    cheapest cost exceeds the threshold. Regions with pixel IoU above
    ``dup_iou`` to a kept one are dropped.

    References
    ----------
    Guo, Zou, Hoiem, §3.3 "Region Proposals"; Manen, Guillaumin, Van Gool,
    "Prime Object Proposals with Randomized Prim's Algorithm", ICCV 2013.
    """
    rng = np.random.default_rng(rng)
    sp, e, b, obj, sz = _check_inputs(superpixels, edges, boundary, objectness, sizes)
    S = len(obj)
    empty = RegionProposals(sp, np.zeros((0, S), bool), np.empty(0, np.int64), np.empty(0))
    eligible = np.flatnonzero((obj >= cfg.min_seed_objectness) & (obj > 0) & (sz > 0))
    if len(eligible) == 0 or S == 0:
        return empty
    p_seed = obj[eligible] / obj[eligible].sum()
    # symmetric adjacency in CSR form, each directed entry with its merging cost
    loop = e[:, 0] == e[:, 1]
    e, b = e[~loop], b[~loop]
    cost = merging_costs(e, b, obj)
    src = np.concatenate([e[:, 0], e[:, 1]])
    dst = np.concatenate([e[:, 1], e[:, 0]])
    dcost = np.concatenate([cost[:, 0], cost[:, 1]])
    order = np.argsort(src, kind="stable")
    src, dst, dcost = src[order], dst[order], dcost[order]
    ptr = np.searchsorted(src, np.arange(S + 1))
    dst_list = dst.tolist()
    total_px = float(sz.sum())
    lo, hi = np.log(cfg.size_range[0]), np.log(cfg.size_range[1])
    # undirected boundary strength per directed entry, for scoring
    bnd = np.concatenate([b, b])[order]

    kept: list[np.ndarray] = []
    seeds: list[int] = []
    scores: list[float] = []
    members = np.zeros((0, S), bool)
    for _ in range(cfg.num_proposals * cfg.max_attempts):
        if len(kept) >= cfg.num_proposals:
            break
        seed = int(rng.choice(eligible, p=p_seed))
        target = int(np.ceil(np.exp(rng.uniform(lo, hi)) * total_px))
        threshold = float(rng.uniform(*cfg.threshold_range))
        noisy = (dcost + cfg.cost_noise * rng.random(len(dcost))).tolist()
        inside = _grow(seed, ptr, dst_list, noisy, sz, target, threshold)
        if sz[inside].sum() < cfg.min_pixels:
            continue
        if len(kept) and region_iou(inside, members, sz).max() > cfg.dup_iou:
            continue
        kept.append(inside)
        members = np.vstack([members, inside[None]])
        seeds.append(seed)
        w = sz[inside].astype(float)
        mean_obj = float((obj[inside] * w).sum() / w.sum())
        outer = inside[src] & ~inside[dst]
        mean_bnd = float(bnd[outer].mean()) if outer.any() else 1.0
        scores.append(mean_obj * mean_bnd)
    if not kept:
        return empty
    return RegionProposals(sp, members, np.array(seeds, np.int64), np.array(scores))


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
