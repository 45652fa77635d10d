"""Candidate planes: the scan along the room axes and non-maximum suppression (paper §3.2).

Planes of each layout class are scanned along their room axis; the local
maxima of f1 are the candidates, refined by weighted least squares on their
inliers, described by f1…f12 and scored by the class's SVM. Non-maximum
suppression drops a plane with a stronger plane of its class within 0.15 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..preprocess import Preprocessed
from .config import FAMILIES, LayoutConfig
from .features import PlaneModels, _angle_weight, _point_set, _PointSet, plane_features

__all__ = ["PlaneCandidates", "scan_planes", "nms_planes"]


@dataclass
class PlaneCandidates:
    """Scanned candidate planes of one image.

    Attributes
    ----------
    labels : (P,) int, class of each candidate
    offsets : (P,) float64, room coordinate along the class axis (m)
    features : (P, 12) float64
    scores : (P,) float64, SVM scores (NaN without models)
    """

    labels: np.ndarray
    offsets: np.ndarray
    features: np.ndarray
    scores: np.ndarray


def _refine_offset(ps: _PointSet, axis: int, o: float, gn: np.ndarray, cfg: LayoutConfig) -> float:
    """Weighted least-squares offset of the plane's inliers (a few re-weightings)."""
    c = ps.P[:, axis]
    r = np.maximum(ps.r, 1e-3)
    for _ in range(3):
        w = gn * np.exp(-0.5 * ((c - o) / (r * cfg.sigma_p)) ** 2)
        w = w * (np.abs(c - o) < 2 * cfg.sigma_p * r)
        if w.sum() < 1e-6:
            break
        # weights 1/r² turn relative residuals into the least-squares objective
        ww = w / r ** 2
        o = float((ww * c).sum() / ww.sum())
    return o


def scan_planes(pre: Preprocessed, cfg: LayoutConfig = LayoutConfig(),
                models: PlaneModels | None = None) -> PlaneCandidates:
    """Scan planes along the room axes and keep the local maxima of f1.

    For each class the offset is scanned from ``min_offset`` to the furthest
    point in ``scan_step`` steps; every local maximum of f1 above
    ``min_support`` is refined by weighted least squares on its inliers and
    described by f1…f12 (scored when ``models`` is given).

    Returns
    -------
    PlaneCandidates (possibly empty, typed arrays)
    """
    ps = _point_set(pre)
    labels, offsets, feats = [], [], []
    for label, (axis, sign) in FAMILIES.items():
        if len(ps.P) == 0:
            break
        gn = _angle_weight(ps, axis, sign, cfg.sigma_n)
        far = float(np.max(sign * ps.P[:, axis])) if len(ps.P) else 0.0
        far = min(far + 0.1, cfg.max_offset)
        if far <= cfg.min_offset:
            continue
        grid = sign * np.arange(cfg.min_offset, far + cfg.scan_step, cfg.scan_step)
        f1 = plane_features(ps, label, grid, cfg, None, gn=gn)[:, 0]
        pk = np.flatnonzero((f1 >= cfg.min_support) & (f1 >= np.r_[-1, f1[:-1]]) & (f1 > np.r_[f1[1:], -1]))
        seen: list[float] = []
        for k in pk:
            o = _refine_offset(ps, axis, float(grid[k]), gn, cfg)
            if sign * o <= 0 or any(abs(o - q) < 0.5 * cfg.scan_step for q in seen):
                continue
            seen.append(o)
        if not seen:
            continue
        o = np.array(seen)
        labels.append(np.full(len(o), label))
        offsets.append(o)
        feats.append(plane_features(ps, label, o, cfg, models, gn=gn))
    if not labels:
        return PlaneCandidates(np.empty(0, int), np.empty(0), np.empty((0, 12)), np.empty(0))
    L = np.concatenate(labels)
    O = np.concatenate(offsets)
    F = np.concatenate(feats)
    S = np.full(len(L), np.nan)
    if models is not None:
        for label in FAMILIES:
            m = L == label
            if m.any():
                S[m] = models.score(label, F[m])
    return PlaneCandidates(L, O, F, S)


def nms_planes(labels: np.ndarray, offsets: np.ndarray, scores: np.ndarray, radius: float = 0.15) -> np.ndarray:
    """Non-maximum suppression of parallel planes of the same class.

    A plane is dropped when a higher-scoring plane of its class lies within
    ``radius`` metres of it.

    Returns
    -------
    keep : (P,) int64 indices of the kept planes, by decreasing score
    """
    labels = np.asarray(labels)
    offsets = np.asarray(offsets, float)
    scores = np.asarray(scores, float)
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    for i in order:
        if any(labels[j] == labels[i] and abs(offsets[j] - offsets[i]) < radius for j in keep):
            continue
        keep.append(int(i))
    return np.array(keep, dtype=np.int64)
