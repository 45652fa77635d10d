"""The layout proposals of one image (paper §3.2): :func:`propose_layout`.

Scan the candidate planes, keep the local winners of non-maximum suppression
above the score threshold, close the room on every side, keep one floor and
one ceiling, drop planes that are no room boundary, build the surfaces
(extents and cut-outs), fill the gaps and keep what lies within the observed
depth range.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..preprocess import Preprocessed
from ..scene import Frame, LayoutSurface, SceneModel
from .config import LayoutConfig
from .consistency import _select_consistent
from .cutouts import surfaces_from_planes
from .features import PlaneModels, _floor_reference, _point_set, plane_features
from .gaps import _merge_horizontal, fill_gaps
from .geometry import _rect_room, _surface_bounds
from .scan import PlaneCandidates, nms_planes, scan_planes

__all__ = ["LayoutProposals", "propose_layout"]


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


def _close_room(pre: Preprocessed, cand: PlaneCandidates, keep: np.ndarray, models: PlaneModels,
                cfg: LayoutConfig) -> tuple[PlaneCandidates, np.ndarray, list[str]]:
    """Add a closing plane for each class without a kept plane (see ``LayoutConfig.close_room``)."""
    from ..scene import LAYOUT_NAMES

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
            o = min(prior, lowest) if prior < 0 else lowest
            if o >= -cfg.min_offset:
                continue
            F = plane_features(ps, 1, np.array([o]), cfg, models)
            cand = PlaneCandidates(np.r_[cand.labels, 1], np.r_[cand.offsets, o], np.vstack([cand.features, F]),
                                   np.r_[cand.scores, models.score(1, F)])
            keep.append(len(cand.labels) - 1)
            closed.append(f"floor from the prior at {o:+.2f} m")
    return cand, np.array(keep, np.int64), closed
