"""Dropping kept planes that are no room boundary, by the layout's consistency with the depth.

Not in the paper, whose scene composition chooses among the proposals later;
here the layout is also scored alone. :func:`layout_consistency_cost` says
how badly a layout explains the observed depth; kept planes are dropped,
best first, while that cost falls (``LayoutConfig.drop_rule="consistency"``).
"""

from __future__ import annotations

import numpy as np

from ..preprocess import STRUCTURE_CLASSES, Preprocessed
from ..scene import LayoutSurface
from .config import LayoutConfig
from .cutouts import surfaces_from_planes
from .features import _floor_reference
from .scan import PlaneCandidates

__all__ = ["layout_consistency_cost"]


def layout_consistency_cost(pre: Preprocessed, surfaces: list[LayoutSurface],
                            cfg: LayoutConfig = LayoutConfig()) -> float:
    """How badly a layout explains the observed depth (mean over observed working pixels).

    With L the layout's depth (holes included) and D the observed depth at a
    pixel, r = (L − D) / D:

    * r < −``cutout_frac`` (the layout is seen through) or no layout: cost
      ``consistency_tau`` — a room boundary cannot be in front of what is seen;
    * otherwise (1 − P(object)) · min(|r|, ``consistency_tau``): a pixel the
      structure classifier calls floor / wall / ceiling should lie on the
      layout; one it calls object may be in front of it at no cost.
    """
    from ..render import MeshSet
    from ..scene import triangulate_surface

    D = pre.depth.astype(np.float64)
    obs = D > 0
    if not obs.any():
        return 0.0
    tau = cfg.consistency_tau
    if surfaces:
        L, _ = MeshSet([triangulate_surface(s) for s in surfaces]).cast(pre.work_camera)
        L = L.astype(np.float64)
    else:
        L = np.zeros_like(D)
    probs = pre.class_probs()
    p_obj = probs[..., STRUCTURE_CLASSES.index("object")].astype(np.float64)
    p_obj = np.where(np.isfinite(p_obj), p_obj, 0.5)
    r = np.where(L > 0, (L - D) / np.maximum(D, 1e-6), -np.inf)
    cost = np.where(r < -cfg.cutout_frac, tau, (1.0 - p_obj) * np.minimum(np.abs(r), tau))
    return float(cost[obs].mean())


def _select_consistent(pre: Preprocessed, cand: "PlaneCandidates", keep: np.ndarray, cfg: LayoutConfig):
    """Drop kept planes, best first, while that lowers :func:`layout_consistency_cost`.

    Each trial recomputes every surface's extent and cut-outs without the
    plane: a false plane (an object face taken for a wall) also truncates the
    true walls it crosses, which only the whole layout shows.

    Returns
    -------
    keep, surfaces, dropped (descriptions)
    """
    def build(k):
        return surfaces_from_planes(pre, cand.labels[k], cand.offsets[k], cand.scores[k], cfg)

    surfaces = build(keep)
    cost = layout_consistency_cost(pre, surfaces, cfg)
    dropped = []
    fy = _floor_reference(pre)
    while len(keep) > 1:
        trials = []
        for j in range(len(keep)):
            if cand.labels[keep[j]] == 1 and abs(cand.offsets[keep[j]] - fy) <= cfg.nms_dist:
                continue        # the floor the depth shows stays (an object on it may explain its pixels too)
            k2 = np.delete(keep, j)
            s2 = build(k2)
            trials.append((layout_consistency_cost(pre, s2, cfg), j, k2, s2))
        if not trials:
            break
        c2, j, k2, s2 = min(trials, key=lambda t: t[0])
        if c2 >= cost - cfg.consistency_min_gain:
            break
        dropped.append(f"{surfaces[j].name} at {cand.offsets[keep[j]]:+.2f} m (cost {cost:.4f} -> {c2:.4f})")
        keep, surfaces, cost = k2, s2, c2
    return keep, surfaces, dropped
