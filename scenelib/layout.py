"""Layout proposals: axis-aligned layout planes, their extents and cut-outs (paper §3.2).

Planes are scanned along the three room axes of the Manhattan frame. Each
family of planes (axis, side of the camera) is one layout class:

======  =====  ======  =========================================
label   axis   offset  inward normal (room frame)
======  =====  ======  =========================================
floor   y      < 0     +y (up)
ceiling y      > 0     −y
left    x      < 0     +x (the wall is on the left, faces right)
right   x      > 0     −x
front   z      < 0     +z (faces the camera; room z points back)
======  =====  ======  =========================================

which is the naming rule of the ground truth: a wall's label comes from
its inward normal in the camera's yaw-aligned room frame (+x → left,
−x → right, towards the camera → front).

For a plane P each valid point i gets ``p(p_i; P) = N(dist(p_i, P)/r_i; σp)
N(angle(n_i, n_P); σn)`` and the twelve features f1…f12 of the paper are
aggregated from it; one linear SVM per class scores the candidate planes
(local maxima of f1 along the scan), non-maximum suppression removes weaker
planes within 0.15 m of a stronger one, and the planes above the score
threshold are kept. Their extents come from their intersections with the
other kept planes; cut-outs are bounding rectangles of connected components
of pixels observed ≥ 5 % behind the plane.

References
----------
Guo, Zou, Hoiem, "Predicting Complete 3D Models of Indoor Scenes", §3.2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .camera import Camera
from .preprocess import STRUCTURE_CLASSES, Preprocessed
from .scene import Frame, LayoutSurface, SceneModel

__all__ = [
    "FAMILIES",
    "FEATURE_NAMES",
    "LayoutConfig",
    "PlaneCandidates",
    "LayoutProposals",
    "PlaneModels",
    "scan_planes",
    "plane_features",
    "nms_planes",
    "plane_extents",
    "cut_outs",
    "fill_gaps",
    "propose_layout",
    "room_plane_to_camera",
    "camera_plane_to_room",
]

#: label -> (room axis, sign of the offset)
FAMILIES = {1: (1, -1), 2: (1, +1), 3: (0, -1), 4: (0, +1), 5: (2, -1)}
FEATURE_NAMES = ("f1_support", "f2_floor", "f3_wall", "f4_ceiling", "f5_object", "f6_behind",
                 "f7_support_per_behind", "f8_floor_per_behind", "f9_wall_per_behind",
                 "f10_ceiling_per_behind", "f11_object_per_behind", "f12_position_prior")


@dataclass(frozen=True)
class LayoutConfig:
    """Layout-proposal settings; defaults are the paper's values where it gives one.

    Parameters
    ----------
    sigma_p : float
        σp of the point-to-plane term; the distance is divided by the
        distance to the point (relative, unitless). Paper: 0.025.
    sigma_n : float
        σn of the normal-angle term, radians. Paper: 0.0799.
    behind_frac : float
        f6 counts points behind the plane by at least this fraction of the
        plane depth. Paper: 3 %.
    nms_dist : float
        Non-maximum suppression radius, metres. Paper: 0.15 m.
    score_threshold : float
        Planes with an SVM score above it are kept.
    cutout_frac : float
        Pixels at least this fraction of the plane depth behind the plane
        are evidence of an opening. Paper: 5 %.
    scan_step : float
        Offset step of the plane scan, metres.
    min_offset, max_offset : float
        Scanned |offset| range from the camera, metres.
    min_support : float
        Candidate planes need at least this f1 (fraction of valid points).
    extent_tol : float
        A crossing plane within this distance inside a plane's observed
        support still bounds it (metres).
    extent_margin : float
        Unbounded sides end this far beyond all observed points (metres).
    extent_rule : {"half_spaces", "any"}
        Which crossing planes may bound a side: ``"half_spaces"`` — the room
        is the intersection of the planes' inner half-spaces, so a plane
        facing +b (floor, left wall, front wall) bounds others only from
        below along b and one facing −b (ceiling, right wall) only from
        above; ``"any"`` — any perpendicular plane on either side.
    min_cutout_pixels : int
        Minimum connected component size (working pixels) of a cut-out.
    min_cutout_area : float
        Minimum cut-out rectangle area, m².
    match_dist : float
        Training: a candidate within this distance of a ground-truth plane of
        its class is a positive (metres).
    drop_rule : {"consistency", "open_fraction"}
        How kept planes that are no room boundary (object faces, planes that
        would hide the true wall) are removed after NMS and the threshold (not
        in the paper, whose scene composition chooses among proposals later;
        here the layout is also scored alone). ``"consistency"`` (default):
        drop planes, the one whose removal helps most first, while the whole
        layout's :func:`layout_consistency_cost` against the observed depth
        falls by more than ``consistency_min_gain``; ``"open_fraction"``: drop
        the plane through which the largest fraction of the observed pixels it
        covers are seen (≥ ``cutout_frac`` behind it) while that fraction
        exceeds ``max_open_fraction``.
    max_open_fraction : float
        Threshold of the ``"open_fraction"`` rule.
    consistency_tau : float
        Truncation of the relative depth disagreement in
        :func:`layout_consistency_cost` (and the cost of a seen-through or
        uncovered pixel).
    consistency_min_gain : float
        Smallest decrease of the cost for which a plane is dropped.
    close_room : bool
        Close the room on every side (not in the paper, whose later scene
        composition chooses among proposals; here the layout is scored
        alone): the farthest candidate of each class with f1 ≥
        ``close_min_support`` and f6 ≤ ``close_max_behind`` (nothing seen
        behind it, as for a room boundary) is added unless a kept plane of
        that class lies as far (beyond a kept plane it needs f1 ≥
        ``close_min_support_beyond``); a missing floor falls back to the prior's most
        likely floor height below all points.
    fill_gaps : bool
        Guarantee closure where depth is observed (not in the paper; see
        :func:`fill_gaps`): every connected component (≥ ``fill_min_pixels``
        working pixels) of observed pixels that no surface covers — mostly
        what a cut-out reveals beyond the room box of the kept planes, e.g.
        an alcove — gets a backing surface of the room-axis family its
        normals agree with, at the median offset of its points, spanning the
        component's points (projected onto it along the viewing rays)
        ``fill_margin`` metres wider on every side. With
        ``fill_split_families`` the gap pixels facing one family (within 3 σn)
        first get one surface per connected set (an alcove seen through a
        cut-out shows a floor and two walls; sets are opened with a 3×3
        square and must be planar, so the thin lines of normals along depth
        jumps are not taken for surfaces), the rest as above. A room has one
        floor and one ceiling: a horizontal gap surface at the floor's
        (ceiling's) height within ``nms_dist`` widens that surface instead of
        adding one; one at another height is an object's top (a desk, a shelf)
        or underside and gets no layout surface.
    without_frame : {"assumed", "empty"}
        Without a Manhattan frame (the normals show no two orthogonal plane
        directions, e.g. a frame filled by one shelf front): ``"assumed"``
        scans the planes in the assumed frame pre-processing fell back to (the
        gravity prior's, else the level camera's) and says so in ``message``;
        ``"empty"`` proposes no layout.
    range_margin : float
        No surface lies entirely farther from the camera than the observed
        depth range (99.5th percentile of the point distances) plus this
        margin (metres); gap surfaces are clipped to the observed points'
        room-frame box widened by it.
    """

    sigma_p: float = 0.025
    sigma_n: float = 0.0799
    behind_frac: float = 0.03
    nms_dist: float = 0.15
    score_threshold: float = 0.0
    cutout_frac: float = 0.05
    scan_step: float = 0.01
    min_offset: float = 0.2
    max_offset: float = 12.0
    min_support: float = 0.002
    extent_tol: float = 0.25
    extent_margin: float = 0.3
    min_cutout_pixels: int = 6
    min_cutout_area: float = 0.03
    match_dist: float = 0.10
    max_open_fraction: float = 0.6
    drop_rule: str = "consistency"
    consistency_tau: float = 0.1
    consistency_min_gain: float = 1e-4
    extent_rule: str = "half_spaces"
    close_room: bool = True
    close_min_support: float = 0.004
    close_max_behind: float = 0.02
    close_min_support_beyond: float = 0.004
    fill_gaps: bool = True
    fill_min_pixels: int = 6
    fill_margin: float = 0.05
    fill_split_families: bool = True
    without_frame: str = "assumed"
    range_margin: float = 0.5


#: A gap surface facing down this close above the floor (metres) is an object's underside, not the ceiling.
MIN_CEILING_HEIGHT = 1.8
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


# --------------------------------------------------------------------------- frames
def room_plane_to_camera(R_room: np.ndarray, axis: int, sign: int, offset: float) -> np.ndarray:
    """Camera-frame plane ``(n, d)`` (n into the room) of the room plane
    ``p_axis = offset`` whose camera lies on the other side of ``sign``."""
    n_room = np.zeros(3)
    n_room[axis] = -sign
    n_cam = R_room.T @ n_room
    return np.concatenate([n_cam, [sign * offset]])


def camera_plane_to_room(R_room: np.ndarray, plane: np.ndarray) -> tuple[int, float, float]:
    """Nearest room axis of a camera-frame plane.

    Returns
    -------
    axis : int, offset : float (room coordinate of the plane on that axis),
    angle_deg : float (angle between the plane normal and the axis)
    """
    n = R_room @ np.asarray(plane[:3], float)
    nn = np.linalg.norm(n)
    n = n / nn
    d = float(plane[3]) / nn
    axis = int(np.argmax(np.abs(n)))
    # n·p + d = 0 with p = offset·e_axis  ->  offset = -d / n_axis
    offset = -d / n[axis]
    angle = float(np.degrees(np.arccos(min(1.0, abs(n[axis])))))
    return axis, float(offset), angle


# --------------------------------------------------------------------------- features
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


# --------------------------------------------------------------------------- extents and holes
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


def _rect_room(bounds: np.ndarray, axis: int) -> np.ndarray:
    """(4, 3) room-frame corners of the rectangle ``bounds`` on its plane."""
    b, c = [i for i in range(3) if i != axis]
    out = np.zeros((4, 3))
    out[:, axis] = bounds[axis, 0]
    for i, (ib, ic) in enumerate(((0, 0), (1, 0), (1, 1), (0, 1))):
        out[i, b] = bounds[b, ib]
        out[i, c] = bounds[c, ic]
    return out


def cut_outs(pre: Preprocessed, surfaces: list[LayoutSurface], bounds: np.ndarray,
             labels: np.ndarray, cfg: LayoutConfig = LayoutConfig(),
             open_fraction: np.ndarray | None = None) -> list[list[np.ndarray]]:
    """Rectangular holes of each surface from points observed behind it.

    Renders the surfaces (without holes) at working resolution; on the pixels
    where surface k is the first layout surface hit, those observed at least
    ``cutout_frac`` of the plane depth behind it form connected components;
    each large enough component's points, projected onto the plane along
    their viewing rays (a perspective camera sees an opening's far side
    spread wider than the opening), give a bounding rectangle (clipped to
    the surface) that is cut out.

    open_fraction : (P,) float array, optional, filled in place with the
        fraction of each surface's first-hit pixels with depth that lie behind it

    Returns
    -------
    holes : list (per surface) of lists of (4, 3) camera-frame rectangles
    """
    from .render import MeshSet
    from .scene import triangulate_surface

    cam = pre.work_camera
    R = pre.R_room
    holes: list[list[np.ndarray]] = [[] for _ in surfaces]
    if not surfaces:
        return holes
    ld, idx = MeshSet([triangulate_surface(s) for s in surfaces]).cast(cam)
    obs = pre.depth
    # points behind the plane are projected onto it along their viewing rays
    P = (cam.rays() * ld[..., None]).astype(np.float64) @ R.T
    for k, s in enumerate(surfaces):
        axis, _ = FAMILIES[int(labels[k])]
        m = (idx == k) & (obs > 0) & (ld > 0) & (obs > (1 + cfg.cutout_frac) * ld)
        seen = (idx == k) & (obs > 0)
        if open_fraction is not None:
            open_fraction[k] = m.sum() / max(int(seen.sum()), 1)
        if m.sum() < cfg.min_cutout_pixels:
            continue
        comp, nc = ndimage.label(m, structure=np.ones((3, 3)))
        sizes = np.bincount(comp.ravel(), minlength=nc + 1)
        b, c = [i for i in range(3) if i != axis]
        for j in range(1, nc + 1):
            if sizes[j] < cfg.min_cutout_pixels:
                continue
            Q = P[comp == j]                       # room frame, on the plane
            hb = np.clip([Q[:, b].min(), Q[:, b].max()], *bounds[k, b])
            hc = np.clip([Q[:, c].min(), Q[:, c].max()], *bounds[k, c])
            if (hb[1] - hb[0]) * (hc[1] - hc[0]) < cfg.min_cutout_area:
                continue
            hbnd = bounds[k].copy()
            hbnd[b] = hb
            hbnd[c] = hc
            holes[k].append(_rect_room(hbnd, axis) @ R)
    return holes


# --------------------------------------------------------------------------- the stage
@dataclass
class LayoutProposals:
    """Layout proposals of one image.

    Attributes
    ----------
    surfaces : list of LayoutSurface, camera frame, with extents and holes
    R_room : (3, 3) float64, camera → room used
    candidates : PlaneCandidates, every scanned plane with its score
    kept : (K,) int64, indices of ``candidates`` that became ``surfaces``
    camera : Camera (full resolution)
    """

    surfaces: list[LayoutSurface]
    R_room: np.ndarray
    candidates: PlaneCandidates
    kept: np.ndarray
    camera: Camera
    message: str = "ok"

    def to_scene(self) -> SceneModel:
        """A layout-only :class:`SceneModel` (renders to layout labels and depth)."""
        return SceneModel(self.camera, self.R_room, list(self.surfaces), [])

    def to_store(self) -> tuple[dict[str, np.ndarray], dict]:
        c = self.candidates
        arrays = {"cand_labels": np.asarray(c.labels, np.int32), "cand_offsets": np.asarray(c.offsets, np.float64),
                  "cand_features": np.asarray(c.features, np.float64),
                  "cand_scores": np.asarray(c.scores, np.float64), "kept": np.asarray(self.kept, np.int64),
                  "R_room": np.asarray(self.R_room, np.float64)}
        attrs = {"format": "scene3d.layout/1", "camera": self.camera.to_dict(), "message": self.message,
                 "surfaces": [s.to_dict() for s in self.surfaces]}
        return arrays, attrs

    @classmethod
    def from_store(cls, arrays: dict, attrs: dict) -> "LayoutProposals":
        if attrs.get("format") != "scene3d.layout/1":
            raise ValueError(f"layout proposals must have format 'scene3d.layout/1', got {attrs.get('format')!r}")
        cand = PlaneCandidates(np.asarray(arrays["cand_labels"]).astype(int), np.asarray(arrays["cand_offsets"]),
                               np.asarray(arrays["cand_features"]).reshape(-1, 12),
                               np.asarray(arrays["cand_scores"]))
        return cls([LayoutSurface.from_dict(s) for s in attrs.get("surfaces", [])],
                   np.asarray(arrays["R_room"]), cand, np.asarray(arrays["kept"]).astype(np.int64),
                   Camera.from_dict(attrs["camera"]), attrs.get("message", "ok"))


def surfaces_from_planes(pre: Preprocessed, labels: np.ndarray, offsets: np.ndarray, scores: np.ndarray,
                         cfg: LayoutConfig = LayoutConfig(), *, return_open_fraction: bool = False):
    """Layout surfaces (extents + cut-outs) of chosen room-axis planes.

    Returns
    -------
    surfaces : list of LayoutSurface (and, with ``return_open_fraction``, the
    (P,) fraction of each surface's observed pixels that lie behind it)
    """
    R = pre.R_room
    ps = _point_set(pre)
    bounds = plane_extents(ps, labels, offsets, cfg)
    surfaces = []
    for k, (label, o) in enumerate(zip(labels, offsets)):
        axis, sign = FAMILIES[int(label)]
        poly = _rect_room(bounds[k], axis) @ R       # room → camera: p_cam = Rᵀ p_room
        surfaces.append(LayoutSurface(int(label), room_plane_to_camera(R, axis, sign, float(o)), poly,
                                      id=k, score=float(scores[k])))
    frac = np.zeros(len(surfaces))
    holes = cut_outs(pre, surfaces, bounds, labels, cfg, open_fraction=frac)
    for s, h in zip(surfaces, holes):
        s.holes = h
    if return_open_fraction:
        return surfaces, frac
    return surfaces


def _floor_reference(pre: Preprocessed) -> float:
    """The measured floor height (pre-processing's histogram peak of upward normals), NaN if none."""
    fy = float(pre.floor_y)
    return fy if np.isfinite(fy) and fy < 0 else float("nan")


def _one_floor_ceiling(pre: Preprocessed, cand: PlaneCandidates, keep: np.ndarray,
                       cfg: LayoutConfig) -> tuple[np.ndarray, list[str]]:
    """At most one floor and one ceiling among the kept planes.

    Several planes of the floor class that survive the 0.15 m NMS are the
    floor and the tops of desks, beds or shelves (all face up, below the
    camera). The floor is the kept floor plane nearest the measured floor
    height (:func:`_floor_reference`) or, without one, the lowest; the
    ceiling is the highest kept ceiling plane. The others are dropped
    (objects explain them).
    """
    keep = np.asarray(keep, np.int64)
    dropped: list[str] = []
    fy = _floor_reference(pre)
    out = []
    for label, pick in ((1, "floor"), (2, "ceiling")):
        m = keep[cand.labels[keep] == label]
        if len(m) <= 1:
            continue
        if label == 1:
            best = m[np.argmin(np.abs(cand.offsets[m] - fy))] if np.isfinite(fy) else m[np.argmin(cand.offsets[m])]
        else:
            best = m[np.argmax(cand.offsets[m])]
        for k in m:
            if k != best:
                out.append(int(k))
                dropped.append(f"{pick}-class plane at {cand.offsets[k]:+.2f} m (one {pick}: "
                               f"{cand.offsets[best]:+.2f} m)")
    return np.array([k for k in keep if int(k) not in out], np.int64), dropped


def _surface_bounds(R: np.ndarray, s: LayoutSurface) -> tuple[int, np.ndarray]:
    """(axis, (3, 2) room-frame box) of an axis-aligned rectangular surface."""
    P = s.polygon @ R.T
    axis = FAMILIES[s.label][0]
    return axis, np.stack([P.min(0), P.max(0)], axis=1)


def _merge_horizontal(pre: Preprocessed, surfaces: list[LayoutSurface], extra: list[LayoutSurface],
                      cfg: LayoutConfig) -> tuple[list[LayoutSurface], list[LayoutSurface], list[str]]:
    """Gap surfaces of the floor / ceiling class: merged into the one floor (ceiling) or dropped.

    A gap surface within ``nms_dist`` of the floor's (ceiling's) height widens
    that surface's rectangle to cover it; a floor-class gap surface at another
    height is an object's top and is dropped, and so is a ceiling-class one
    below the ceiling. With no floor yet, the gap surface nearest the measured
    floor height (within ``nms_dist``) becomes the floor; with no ceiling, the
    highest ceiling-class gap surface becomes the ceiling.
    """
    R = pre.R_room
    surfaces = list(surfaces)
    notes: list[str] = []
    kept_extra = [e for e in extra if e.label not in (1, 2)]
    fy = _floor_reference(pre)
    for label in (1, 2):
        pieces = [e for e in extra if e.label == label]
        if not pieces:
            continue
        off = np.array([_surface_bounds(R, e)[1][1, 0] for e in pieces])
        main = next((k for k, t in enumerate(surfaces) if t.label == label), None)
        if main is None:
            if label == 1:
                if not np.isfinite(fy) or np.min(np.abs(off - fy)) > cfg.nms_dist:
                    notes.append(f"{len(pieces)} floor-class gap surface(s) off the floor height dropped")
                    continue
                j = int(np.argmin(np.abs(off - fy)))
            else:
                floor = next((t for t in surfaces if t.label == 1), None)
                base = _surface_bounds(R, floor)[1][1, 0] if floor is not None else fy
                if np.isfinite(base) and np.max(off) - base < MIN_CEILING_HEIGHT:
                    notes.append(f"{len(pieces)} ceiling-class gap surface(s) less than "
                                 f"{MIN_CEILING_HEIGHT} m above the floor dropped")
                    continue
                j = int(np.argmax(off))
            surfaces.append(pieces[j])
            main = len(surfaces) - 1
        _, box = _surface_bounds(R, surfaces[main])
        h = box[1, 0]
        merged = 0
        for e, o in zip(pieces, off):
            if e is surfaces[main]:
                continue
            if abs(o - h) <= cfg.nms_dist:
                _, eb = _surface_bounds(R, e)
                box[:, 0] = np.minimum(box[:, 0], eb[:, 0])
                box[:, 1] = np.maximum(box[:, 1], eb[:, 1])
                merged += 1
        box[1] = (h, h)
        t = surfaces[main]
        if merged:
            t.polygon = _rect_room(box, 1) @ R
        dropped = len(pieces) - merged - (1 if any(e is t for e in pieces) else 0)
        if merged:
            notes.append(f"{merged} gap piece(s) merged into the {t.name}")
        if dropped:
            notes.append(f"{dropped} {t.name}-class gap surface(s) at another height dropped (object tops)")
    return surfaces, kept_extra, notes


def _within_range(pre: Preprocessed, surfaces: list[LayoutSurface],
                  cfg: LayoutConfig) -> tuple[list[LayoutSurface], list[str]]:
    """Keep the surfaces within the observed depth range plus ``range_margin``.

    Every rectangle is clipped to the room-frame box of the observed points
    (and the camera) widened by ``range_margin``; a surface whose nearest point
    is farther from the camera than the 99.5th percentile of the observed
    point distances plus ``range_margin`` is dropped.
    """
    R = pre.R_room
    P = pre.points_room().reshape(-1, 3)[pre.depth.ravel() > 0]
    if not len(P):
        return surfaces, []
    r_max = float(np.percentile(np.linalg.norm(P, axis=1), 99.5)) + cfg.range_margin
    lo = np.minimum(P.min(0), 0.0) - cfg.range_margin
    hi = np.maximum(P.max(0), 0.0) + cfg.range_margin
    out, notes = [], []
    for s in surfaces:
        axis, box = _surface_bounds(R, s)
        if len(s.polygon) == 4:
            for b in range(3):
                if b != axis:
                    box[b] = np.clip(box[b], lo[b], hi[b])
            if any(box[b, 1] - box[b, 0] < 1e-3 for b in range(3) if b != axis):
                notes.append(f"{s.name} outside the observed box")
                continue
            s.polygon = _rect_room(box, axis) @ R
        near = float(np.linalg.norm(np.clip(0.0, box[:, 0], box[:, 1])))   # the camera is the room origin
        if near > r_max:
            notes.append(f"{s.name} {near:.1f} m away (observed range {r_max:.1f} m with margin)")
            continue
        out.append(s)
    return out, notes


def propose_layout(frame: Frame, pre: Preprocessed, models: PlaneModels,
                   cfg: LayoutConfig = LayoutConfig()) -> LayoutProposals:
    """Propose the layout surfaces of one image (paper §3.2).

    Parameters
    ----------
    frame : Frame (only its camera is used; the depth comes through ``pre``)
    pre : Preprocessed, with structure-class probabilities
    models : PlaneModels, the five trained plane SVMs and the position prior
    cfg : LayoutConfig

    Returns
    -------
    LayoutProposals
        Without a Manhattan frame, or with no plane above the threshold, the
        surfaces list is empty and ``message`` says why (no exception).
    """
    if not isinstance(models, PlaneModels):
        raise ValueError("propose_layout needs trained PlaneModels (run `scene3d train` first), "
                         f"got {type(models).__name__}")
    if not isinstance(pre, Preprocessed):
        raise ValueError(f"propose_layout needs a Preprocessed result, got {type(pre).__name__}")
    if frame.camera != pre.camera:
        raise ValueError(f"frame camera {frame.camera} differs from the pre-processed camera {pre.camera}")
    R = pre.R_room
    message = "ok"
    if not pre.frame.found:
        if cfg.without_frame != "assumed":
            empty = PlaneCandidates(np.empty(0, int), np.empty(0), np.empty((0, 12)), np.empty(0))
            return LayoutProposals([], R, empty, np.empty(0, np.int64), pre.camera,
                                   f"no layout: {pre.frame.message}")
        message = f"ok in an assumed room frame ({pre.frame.message})"
    cand = scan_planes(pre, cfg, models)
    keep = nms_planes(cand.labels, cand.offsets, cand.scores, cfg.nms_dist)
    keep = keep[cand.scores[keep] > cfg.score_threshold]
    # a floor cannot be seen through: a floor-class plane with points under it is a desk or table top
    see_through = (cand.labels[keep] == 1) & (cand.features[keep, 5] > cfg.close_max_behind)
    if see_through.any():
        message += "; not the floor (points under it): " + ", ".join(
            f"{o:+.2f} m" for o in cand.offsets[keep[see_through]])
        keep = keep[~see_through]
    if cfg.close_room:
        cand, keep, closed = _close_room(pre, cand, keep, models, cfg)
        if closed:
            message += "; closed with " + ", ".join(closed)
    keep, dropped = _one_floor_ceiling(pre, cand, keep, cfg)
    if len(keep) == 0:
        return LayoutProposals([], R, cand, keep, pre.camera, "no layout plane scored above the threshold")
    if cfg.drop_rule == "consistency":
        keep, surfaces, dropped2 = _select_consistent(pre, cand, keep, cfg)
        dropped += dropped2
    else:
        while True:
            surfaces, frac = surfaces_from_planes(pre, cand.labels[keep], cand.offsets[keep], cand.scores[keep],
                                                  cfg, return_open_fraction=True)
            # a "layout surface" through which most of what it covers is seen is no room boundary
            worst = int(np.argmax(frac))
            if frac[worst] <= cfg.max_open_fraction or len(keep) == 1:
                break
            dropped.append(f"{surfaces[worst].name} at {cand.offsets[keep[worst]]:+.2f} m "
                           f"({frac[worst]:.0%} seen behind)")
            keep = np.delete(keep, worst)
    if dropped:
        message += "; dropped " + ", ".join(dropped)
    if cfg.fill_gaps:
        extra = fill_gaps(pre, surfaces, cfg)
        surfaces, extra, notes = _merge_horizontal(pre, surfaces, extra, cfg)
        if extra:
            message += f"; filled {len(extra)} gap(s) with " + ", ".join(f"{e.name}" for e in extra)
            surfaces = surfaces + extra
        if notes:
            message += "; " + ", ".join(notes)
    surfaces, far = _within_range(pre, surfaces, cfg)
    if far:
        message += "; dropped beyond the observed range: " + ", ".join(far)
    for i, s in enumerate(surfaces):
        s.id = i
    return LayoutProposals(surfaces, R, cand, keep, pre.camera, message)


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
    from .render import MeshSet
    from .scene import triangulate_surface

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


def fill_gaps(pre: Preprocessed, surfaces: list[LayoutSurface],
              cfg: LayoutConfig = LayoutConfig()) -> list[LayoutSurface]:
    """Backing surfaces for observed pixels that no layout surface covers.

    A pixel with observed depth whose ray hits no predicted surface (the
    rectangle of a cut-out reveals what lies beyond the room box of the kept
    planes, or the box is open on that side) would have no layout at all.
    Each 8-connected component of such working pixels with at least
    ``cfg.fill_min_pixels`` pixels gets one axis-aligned surface of the
    family (label, i.e. room axis and side) on whose plane most of its
    points lie (ties: the one most normals face within 3 σn), at the median
    room coordinate of the points facing it (of all points when fewer than 3
    do); its rectangle spans the component's points projected onto it along
    their viewing rays (those within a factor 1.5 of the plane along the
    ray), ``cfg.fill_margin`` metres wider on each side. With
    ``cfg.fill_split_families`` the gap pixels that face one family first get
    one planar surface per connected set (opened with a 3×3 square), the
    remaining gaps as above. Known artefact: a depth jump wide enough to
    survive the opening (e.g. the edge of a window without a jamb) can give
    a thin surface along the jump.

    Parameters
    ----------
    pre : Preprocessed (working-resolution depth, normals, room frame)
    surfaces : list of LayoutSurface, camera frame, already with their holes
    cfg : LayoutConfig

    Returns
    -------
    list of new LayoutSurface (camera frame, ``score`` 0 — no SVM scored them — ids continuing
    after ``surfaces``), possibly empty
    """
    from .render import MeshSet
    from .scene import triangulate_surface

    cam = pre.work_camera
    R = pre.R_room
    obs = pre.depth
    if surfaces:
        ld, _ = MeshSet([triangulate_surface(s) for s in surfaces]).cast(cam)
    else:
        ld = np.zeros(obs.shape, np.float32)
    gap = (obs > 0) & ~(ld > 0)
    if gap.sum() < cfg.fill_min_pixels:
        return []
    P = pre.points_room().astype(np.float64)
    Nr = pre.normals_room().astype(np.float64)
    thr = np.cos(3 * cfg.sigma_n)
    out: list[LayoutSurface] = []
    next_id = max((s.id for s in surfaces), default=-1) + 1

    def add(m: np.ndarray, label: int | None) -> None:
        nonlocal next_id
        sf = _backing_surface(P[m], Nr[m], label, R, thr, cfg, next_id)
        if sf is not None:
            out.append(sf)
            next_id += 1

    if cfg.fill_split_families:
        # first one surface per connected set of gap pixels facing one family ...
        for label, (axis, sign) in FAMILIES.items():
            fam = gap & (sign * P[..., axis] > 0) & (-sign * Nr[..., axis] > thr)
            fam = ndimage.binary_opening(fam, structure=np.ones((3, 3)))   # no 1–2 px lines along depth jumps
            comp, nc = ndimage.label(fam, structure=np.ones((3, 3)))
            sizes = np.bincount(comp.ravel(), minlength=nc + 1)
            for j in np.flatnonzero(sizes >= cfg.fill_min_pixels):
                if j:
                    add(comp == j, label)
        if out:
            ld, _ = MeshSet([triangulate_surface(s) for s in list(surfaces) + out]).cast(cam)
            gap = (obs > 0) & ~(ld > 0)
    # ... then one per remaining connected gap, of the family most of its normals face
    comp, nc = ndimage.label(gap, structure=np.ones((3, 3)))
    sizes = np.bincount(comp.ravel(), minlength=nc + 1)
    for j in np.flatnonzero(sizes >= cfg.fill_min_pixels):
        if j:
            add(comp == j, None)
    return out


def _backing_surface(Q: np.ndarray, Nq: np.ndarray, label: int | None, R: np.ndarray, thr: float,
                     cfg: LayoutConfig, sid: int) -> LayoutSurface | None:
    """One axis-aligned surface behind the room-frame points ``Q`` (normals ``Nq``) of a gap (see :func:`fill_gaps`).

    With a given ``label`` the points must be planar along its axis (half of
    them within 2 σp of the distance of their median), else None: normals
    across a depth jump face a family without lying on one of its planes.
    """
    sel = np.ones(len(Q), bool)
    r = np.maximum(np.linalg.norm(Q, axis=1), 1e-3)

    def planar(axis: int) -> float:
        return float(np.mean(np.abs(Q[:, axis] - np.median(Q[:, axis])) < 2 * cfg.sigma_p * r))

    if label is not None and planar(FAMILIES[label][0]) < 0.5:
        return None
    if label is None:
        # the family whose plane most points lie on (ties: the one most normals face)
        best = (0.0, 0)
        for lab, (axis, sign) in FAMILIES.items():
            if np.median(sign * Q[:, axis]) <= 0:
                continue
            agree = (sign * Q[:, axis] > 0) & (-sign * Nq[:, axis] > thr)
            key = (round(planar(axis), 2), int(agree.sum()))
            if key > best:
                label, best = lab, key
                sel = agree if agree.sum() >= 3 else np.ones(len(Q), bool)
    if label is None:
        mn = Nq.mean(0)
        axis = int(np.argmax(np.abs(mn))) if np.abs(mn).max() > 0 else 2
        cands = [lab for lab, (a, sg) in FAMILIES.items() if a == axis and np.median(sg * Q[:, a]) > 0]
        if not cands:
            return None
        label = cands[0]
    axis, sign = FAMILIES[label]
    o = float(np.median(Q[sel, axis]))
    if sign * o <= cfg.min_offset * 0.5:
        return None
    # every point of the gap seen along its ray, where the ray meets the plane
    # (only points within a factor 1.5 of it along their ray: a ray grazing the plane would
    # stretch the rectangle without bound)
    t = o / np.where(np.abs(Q[:, axis]) > 1e-6, Q[:, axis], np.nan)
    ok = np.isfinite(t) & (t > 1 / 1.5) & (t < 1.5)
    if ok.sum() < 3:
        return None
    Qp = Q[ok] * t[ok, None]
    bnd = np.zeros((3, 2))
    bnd[axis] = (o, o)
    for b in range(3):
        if b != axis:
            bnd[b] = (Qp[:, b].min() - cfg.fill_margin, Qp[:, b].max() + cfg.fill_margin)
    return LayoutSurface(int(label), room_plane_to_camera(R, axis, sign, o), _rect_room(bnd, axis) @ R,
                         id=sid, score=0.0)


def _close_room(pre: Preprocessed, cand: PlaneCandidates, keep: np.ndarray, models: PlaneModels,
                cfg: LayoutConfig) -> tuple[PlaneCandidates, np.ndarray, list[str]]:
    """Add a closing plane for each class without a kept plane (see ``LayoutConfig.close_room``)."""
    from .scene import LAYOUT_NAMES

    kept_labels = set(int(x) for x in cand.labels[keep])
    keep = list(int(k) for k in keep)
    closed: list[str] = []
    for label in (1, 3, 4, 5, 2):
        m = np.flatnonzero((cand.labels == label) & (cand.features[:, 0] >= cfg.close_min_support)
                           & (cand.features[:, 5] <= cfg.close_max_behind))
        kept_far = max((abs(cand.offsets[k]) for k in keep if cand.labels[k] == label), default=-1.0)
        if kept_far > 0:
            # beyond a kept plane only a well-supported boundary (not a backdrop seen through a window)
            m = m[cand.features[m, 0] >= cfg.close_min_support_beyond]
        if len(m):
            k = int(m[np.argmax(np.abs(cand.offsets[m]))])
            if kept_far >= abs(cand.offsets[k]) - cfg.nms_dist:
                continue                      # the room is already closed on this side
            keep.append(k)
            closed.append(f"{LAYOUT_NAMES[label]} candidate at {cand.offsets[k]:+.2f} m")
        elif label == 1 and label not in kept_labels and np.isfinite(_floor_reference(pre)):
            fy = _floor_reference(pre)
            near = np.flatnonzero((cand.labels == 1) & (np.abs(cand.offsets - fy) <= cfg.nms_dist))
            if len(near):
                k = int(near[np.argmin(np.abs(cand.offsets[near] - fy))])
            else:
                ps = _point_set(pre)
                F = plane_features(ps, 1, np.array([fy]), cfg, models)
                cand = PlaneCandidates(np.r_[cand.labels, 1], np.r_[cand.offsets, fy], np.vstack([cand.features, F]),
                                       np.r_[cand.scores, models.score(1, F)])
                k = len(cand.labels) - 1
            keep.append(k)
            closed.append(f"the measured floor at {cand.offsets[k]:+.2f} m")
        elif label == 1 and label not in kept_labels:
            ps = _point_set(pre)
            if len(ps.P) == 0:
                continue
            prior = models.prior_grid[int(np.argmax(models.prior_logpdf[0]))]
            lowest = float(np.percentile(ps.P[:, 1], 0.5))
            o = min(prior, lowest - cfg.nms_dist) if prior < 0 else lowest - cfg.nms_dist
            if o >= -cfg.min_offset:
                continue
            F = plane_features(ps, 1, np.array([o]), cfg, models)
            cand = PlaneCandidates(np.r_[cand.labels, 1], np.r_[cand.offsets, o], np.vstack([cand.features, F]),
                                   np.r_[cand.scores, models.score(1, F)])
            keep.append(len(cand.labels) - 1)
            closed.append(f"floor from the prior at {o:+.2f} m")
    return cand, np.array(keep, np.int64), closed


# --------------------------------------------------------------------------- evaluation methods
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


_MODEL_CACHE: dict[int, tuple[object, object]] = {}


def _trained(loader):
    """TrainedModels of a model loader, cached per loader object (kept alive in the cache)."""
    from .training import TrainedModels

    hit = _MODEL_CACHE.get(id(loader))
    if hit is not None and hit[0] is loader:
        return hit[1]
    models = TrainedModels.from_parts(loader)
    if len(_MODEL_CACHE) >= 4:
        _MODEL_CACHE.pop(next(iter(_MODEL_CACHE)))
    _MODEL_CACHE[id(loader)] = (loader, models)
    return models


def _register_methods() -> None:
    from .evaluation.prediction import Prediction
    from .evaluation.registry import MethodInputs, register_method
    from .preprocess import preprocess

    @register_method("ours_layout", needs=("models",), replace=True,
                     description="layout proposals alone (paper §3.2): planes, extents, cut-outs")
    def ours_layout(inputs: MethodInputs) -> Prediction:
        """Layout proposals alone (paper §3.2), scored on layout labels / depth and the room frame."""
        tm = _trained(inputs.models)
        frame = inputs.frame
        pre = preprocess(frame, tm.preprocess_models, tm.preprocess_cfg)   # the features the models know
        # selection / extent settings are inference-time: the current defaults or the caller's options
        lcfg = LayoutConfig(**inputs.options.get("layout", {}))
        lp = propose_layout(frame, pre, tm.planes, lcfg)
        return Prediction.from_scene(lp.to_scene(), "ours_layout", layout=True, objects=False, frame=True,
                                     info={"message": lp.message, "surfaces": len(lp.surfaces),
                                           "frame_found": bool(pre.frame.found)})

    @register_method("visible_labeler", needs=("models",), replace=True,
                     description="structure classifier's per-pixel layout labels, no occluded reasoning")
    def visible_labeler(inputs: MethodInputs) -> Prediction:
        """NYUParser-style baseline: each pixel's most likely layout class, walls named by normal."""
        tm = _trained(inputs.models)
        pre = preprocess(inputs.frame, tm.preprocess_models, tm.preprocess_cfg)
        return Prediction(method="visible_labeler", layout_labels=visible_layout_labels(pre),
                          room_from_camera=pre.R_room, families=frozenset({"layout_label"}))


_register_methods()
