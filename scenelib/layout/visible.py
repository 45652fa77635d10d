"""Per-pixel layout labels of the structure classifier alone: the visible-only baseline.

What a region classifier in the style of Silberman et al. (NYUParser)
predicts: every pixel's most likely floor / wall / ceiling class, walls named
by their normal, and no reasoning about what lies behind an object (paper
§4.1, Fig. 5).
"""

from __future__ import annotations

import numpy as np

from ..preprocess import Preprocessed

__all__ = ["visible_layout_labels"]


def visible_layout_labels(pre: Preprocessed, *, full: bool = True) -> np.ndarray:
    """Per-pixel layout labels of the structure classifier alone (NYUParser-style).

    Each pixel takes the most likely of floor / wall / ceiling (the object
    class is ignored: no reasoning about what lies behind an object); wall
    superpixels are named left / right / front by their mean normal in the
    room frame (+x → left, −x → right, +z → front, the GT naming rule), and
    by their image column when the normal is not a wall normal.

    Returns
    -------
    (H, W) (``full``) or (h, w) int16 labels 1..5
    """
    probs = np.where(np.isfinite(pre.sp_probs), pre.sp_probs, 0.0)
    cls = np.argmax(probs[:, :3], axis=1)          # 0 floor, 1 wall, 2 ceiling
    n = pre.sp_features[:, 0:3]
    col = pre.sp_features[:, 15]
    nx, nz = n[:, 0], n[:, 2]
    defined = (np.abs(n).max(1) <= 1.0) & (np.maximum(np.abs(nx), np.abs(nz)) > 0.7)
    wall = np.where(np.abs(nx) >= np.abs(nz), np.where(nx > 0, 3, 4), 5)
    by_col = np.where(col < 1 / 3, 3, np.where(col > 2 / 3, 4, 5))
    wall = np.where(defined, wall, by_col)
    sp_label = np.where(cls == 0, 1, np.where(cls == 2, 2, wall)).astype(np.int16)
    sp = pre.superpixels_full() if full else pre.superpixels
    return sp_label[sp]
