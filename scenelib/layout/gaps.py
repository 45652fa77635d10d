"""Backing surfaces for observed pixels that no layout surface covers (not in the paper).

Where a cut-out reveals what lies beyond the room box of the kept planes (an
alcove), or the box is open on a side, :func:`fill_gaps` adds axis-aligned
surfaces behind the uncovered observed pixels, so that the layout is closed
wherever depth is observed. A room has one floor and one ceiling: gap surfaces
of those classes widen them or are dropped as object tops and undersides.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from ..preprocess import Preprocessed
from ..scene import LayoutSurface
from .config import FAMILIES, LayoutConfig
from .features import _floor_reference
from .geometry import _rect_room, _surface_bounds, room_plane_to_camera

__all__ = ["MIN_CEILING_HEIGHT", "fill_gaps"]


#: A gap surface facing down this close above the floor (metres) is an object's underside, not the ceiling.
MIN_CEILING_HEIGHT = 1.8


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
    from ..render import MeshSet
    from ..scene import triangulate_surface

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
