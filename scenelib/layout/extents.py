"""Extent of each kept plane from its intersections with the other kept planes (paper §3.2).

"The floor cuts off wall planes at the base": each side of a plane's
rectangle ends at the nearest perpendicular kept plane beyond its observed
support, or a margin beyond all observed points when there is none.
"""

from __future__ import annotations

import numpy as np

from .config import FAMILIES, LayoutConfig
from .features import _angle_weight, _point_set, _PointSet

__all__ = ["plane_extents"]


def _inlier_mask(ps: _PointSet, label: int, offset: float, cfg: LayoutConfig) -> np.ndarray:
    axis, sign = FAMILIES[label]
    gn = _angle_weight(ps, axis, sign, cfg.sigma_n)
    z = (ps.P[:, axis] - offset) / (np.maximum(ps.r, 1e-3) * cfg.sigma_p)
    return (np.abs(z) < 2.0) & (gn > np.exp(-0.5 * 3.0 ** 2))


def plane_extents(ps_or_pre, labels: np.ndarray, offsets: np.ndarray,
                  cfg: LayoutConfig = LayoutConfig()) -> np.ndarray:
    """Rectangular extent of each kept plane from its intersections with the others.

    Along each in-plane room axis b the plane's observed support (2nd–98th
    percentile of its inliers) is extended outwards to the nearest kept
    plane perpendicular to b (a crossing plane up to ``extent_tol`` inside
    the support still counts: the floor cuts walls off at their base even
    where the base is hidden); with no such plane the side ends
    ``extent_margin`` beyond all observed points (or the camera).

    Returns
    -------
    bounds : (P, 3, 2) float64, room-frame [lo, hi] per axis (the plane's own
        axis has lo = hi = offset)
    """
    ps = ps_or_pre if isinstance(ps_or_pre, _PointSet) else _point_set(ps_or_pre)
    labels = np.asarray(labels, int)
    offsets = np.asarray(offsets, float)
    allP = ps.P if len(ps.P) else np.zeros((1, 3))
    glo = np.minimum(allP.min(0), 0.0) - cfg.extent_margin
    ghi = np.maximum(allP.max(0), 0.0) + cfg.extent_margin
    bounds = np.zeros((len(labels), 3, 2))
    axes_of = np.array([FAMILIES[int(l)][0] for l in labels], int)
    signs_of = np.array([FAMILIES[int(l)][1] for l in labels], int)
    for k, (label, o) in enumerate(zip(labels, offsets)):
        a = axes_of[k]
        bounds[k, a] = (o, o)
        inl = _inlier_mask(ps, int(label), float(o), cfg)
        for b in range(3):
            if b == a:
                continue
            if inl.sum() >= 5:
                s_lo, s_hi = np.percentile(ps.P[inl, b], [2, 98])
            else:
                s_lo, s_hi = glo[b] + cfg.extent_margin, ghi[b] - cfg.extent_margin
            perp = axes_of == b
            if cfg.extent_rule == "half_spaces":
                # a plane facing +b bounds the room from below along b, one facing −b from above
                lo_cuts = np.sort(offsets[perp & (signs_of < 0)])
                hi_cuts = np.sort(offsets[perp & (signs_of > 0)])
            else:
                lo_cuts = hi_cuts = np.sort(offsets[perp])
            lo_c = lo_cuts[lo_cuts <= s_lo + cfg.extent_tol]
            lo = float(lo_c.max()) if len(lo_c) else float(min(glo[b], s_lo))
            hi_c = hi_cuts[(hi_cuts >= s_hi - cfg.extent_tol) & (hi_cuts > lo + 1e-3)]
            hi = float(hi_c.min()) if len(hi_c) else float(max(ghi[b], s_hi))
            bounds[k, b] = (lo, hi)
    return bounds
