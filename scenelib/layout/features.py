"""The twelve plane features f1…f12 and the linear SVMs that score them (paper §3.2).

For a plane P each valid point i gets ``p(p_i; P) = N(dist(p_i, P)/r_i; σp)
N(angle(n_i, n_P); σn)``; f1…f5 sum it (alone and weighted by the four
structure-class probabilities), f6 counts the points behind the plane, f7…f11
are f1…f5 per point behind and f12 is the log prior of the plane position.
:class:`PlaneModels` holds one linear SVM per layout class on these features
(with their standardisation) and the position prior.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..preprocess import Preprocessed
from .config import FAMILIES, LayoutConfig

__all__ = ["FEATURE_NAMES", "STANDARD_CLIP", "svm_input", "PlaneModels", "plane_features"]


FEATURE_NAMES = ("f1_support", "f2_floor", "f3_wall", "f4_ceiling", "f5_object", "f6_behind",
                 "f7_support_per_behind", "f8_floor_per_behind", "f9_wall_per_behind",
                 "f10_ceiling_per_behind", "f11_object_per_behind", "f12_position_prior")


#: standardised SVM inputs are clipped to ± this (robust to a test plane unlike any training plane)
STANDARD_CLIP = 6.0
#: floor of the log transform of the count features (fraction of valid points)
_LOG_EPS = 1e-3


def svm_input(features: np.ndarray) -> np.ndarray:
    """The SVMs' input: ``log(ε + f)`` of the count and ratio features f1…f11
    (heavy-tailed: a wall with nothing behind it has f7 ≈ f1·N), f12 as is.

    Parameters
    ----------
    features : (P, 12) float, f1…f12

    Returns
    -------
    (P, 12) float64
    """
    F = np.asarray(features, float).reshape(-1, 12)
    X = F.copy()
    X[:, :11] = np.log(_LOG_EPS + np.maximum(F[:, :11], 0.0))
    return X


@dataclass
class PlaneModels:
    """The five linear plane SVMs and the plane-position prior (f12).

    Attributes
    ----------
    coef : (5, 12) float64, per class (labels 1..5 in order), on the
        standardised :func:`svm_input` of the features
    intercept : (5,) float64
    mean, scale : (5, 12) float64, feature standardisation per class
    prior_grid : (G,) float64, offsets (m) at which the prior is tabulated
    prior_logpdf : (5, G) float64, log density of each class's GT plane offset
    """

    coef: np.ndarray
    intercept: np.ndarray
    mean: np.ndarray
    scale: np.ndarray
    prior_grid: np.ndarray
    prior_logpdf: np.ndarray

    def prior(self, label: int, offsets: np.ndarray) -> np.ndarray:
        """f12: log prior density of plane offsets for a class."""
        return np.interp(offsets, self.prior_grid, self.prior_logpdf[label - 1])

    def score(self, label: int, features: np.ndarray) -> np.ndarray:
        """SVM decision values of (P, 12) features for class ``label``."""
        k = label - 1
        X = np.clip((svm_input(features) - self.mean[k]) / self.scale[k], -STANDARD_CLIP, STANDARD_CLIP)
        return X @ self.coef[k] + self.intercept[k]

    def to_store(self) -> tuple[dict[str, np.ndarray], dict]:
        return ({"coef": self.coef, "intercept": self.intercept, "mean": self.mean, "scale": self.scale,
                 "prior_grid": self.prior_grid, "prior_logpdf": self.prior_logpdf},
                {"format": "scene3d.plane_svms/1", "labels": [1, 2, 3, 4, 5],
                 "features": list(FEATURE_NAMES)})

    @classmethod
    def from_store(cls, arrays: dict, attrs: dict) -> "PlaneModels":
        if attrs.get("format") != "scene3d.plane_svms/1":
            raise ValueError(f"plane model must have format 'scene3d.plane_svms/1', got {attrs.get('format')!r}")
        return cls(**{k: np.asarray(arrays[k], np.float64) for k in
                      ("coef", "intercept", "mean", "scale", "prior_grid", "prior_logpdf")})


@dataclass
class _PointSet:
    P: np.ndarray       # (N, 3) room frame
    Nrm: np.ndarray     # (N, 3) room frame unit normals (0 = undefined)
    r: np.ndarray       # (N,) distance to the camera
    probs: np.ndarray   # (N, 4) structure-class probabilities
    pix: np.ndarray     # (N,) flat working-pixel index


def _point_set(pre: Preprocessed) -> _PointSet:
    P = pre.points_room().reshape(-1, 3)
    Nr = pre.normals_room().reshape(-1, 3)
    valid = pre.depth.ravel() > 0
    probs = pre.class_probs().reshape(-1, 4).astype(np.float64)
    probs = np.where(np.isfinite(probs), probs, 0.25)
    idx = np.flatnonzero(valid)
    return _PointSet(P[idx], Nr[idx], np.linalg.norm(P[idx], axis=1), probs[idx], idx)


def _angle_weight(ps: _PointSet, axis: int, sign: int, sigma_n: float) -> np.ndarray:
    """N(angle(n_i, n_P); σn) (unnormalised) for the family's inward normal −sign·e_axis."""
    c = np.clip(-sign * ps.Nrm[:, axis], -1.0, 1.0)
    ang = np.arccos(c)
    w = np.exp(-0.5 * (ang / sigma_n) ** 2)
    w[np.linalg.norm(ps.Nrm, axis=1) < 0.5] = 0.0
    return w


def plane_features(ps: _PointSet, label: int, offsets: np.ndarray, cfg: LayoutConfig,
                   models: PlaneModels | None = None, *, gn: np.ndarray | None = None) -> np.ndarray:
    """The paper's features f1…f12 of planes of one class at given offsets.

    Parameters
    ----------
    ps : point set (room frame) of the image
    label : int, layout class 1..5 (fixes the axis and side)
    offsets : (P,) float, room coordinate of each plane along the class axis
    models : PlaneModels, optional — gives f12 (0 without it)

    Returns
    -------
    (P, 12) float64 features, columns :data:`FEATURE_NAMES`.

    Notes
    -----
    ``N`` is the unnormalised Gaussian (peak 1), and f1…f6 are divided by the
    number of valid points, so the features do not depend on the image
    resolution; the ratios f7…f11 use ``f6 + 1/N_valid`` so that a plane with
    nothing behind it has a finite value. Both are constant rescalings of the
    paper's features.
    """
    axis, sign = FAMILIES[label]
    offsets = np.asarray(offsets, float).reshape(-1)
    Nv = max(len(ps.P), 1)
    if gn is None:
        gn = _angle_weight(ps, axis, sign, cfg.sigma_n)
    sel = gn > 1e-4
    c = ps.P[sel, axis]
    r = np.maximum(ps.r[sel], 1e-3)
    W = ps.probs[sel] * gn[sel, None]                      # (M, 4)
    W = np.concatenate([gn[sel, None], W], axis=1)         # (M, 5): f1, then f2..f5
    F = np.zeros((len(offsets), 12))
    for start in range(0, len(offsets), 256):
        o = offsets[start:start + 256]
        z = (c[None, :] - o[:, None]) / (r[None, :] * cfg.sigma_p)
        K = np.exp(-0.5 * z * z)
        F[start:start + 256, 0:5] = K @ W
    # f6: points behind the plane by ≥ behind_frac of the plane depth: p_axis / offset > 1 + frac
    allc = np.sort(ps.P[:, axis] * sign)                    # sign·p > (1+frac)·|o|
    thr = (1 + cfg.behind_frac) * np.abs(offsets)
    F[:, 5] = len(allc) - np.searchsorted(allc, thr, side="right")
    F[:, 0:6] /= Nv
    F[:, 6:11] = F[:, 0:5] / (F[:, 5:6] + 1.0 / Nv)
    F[:, 11] = models.prior(label, offsets) if models is not None else 0.0
    return F


def _floor_reference(pre: Preprocessed) -> float:
    """The measured floor height (pre-processing's histogram peak of upward normals), NaN if none."""
    fy = float(pre.floor_y)
    return fy if np.isfinite(fy) and fy < 0 else float("nan")
