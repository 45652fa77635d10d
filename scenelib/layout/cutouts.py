"""Cut-outs (paper §3.2) and the layout surfaces of chosen planes.

Connected components of pixels observed at least 5 % behind a surface are
evidence of an opening; their points, projected onto the plane, give a
bounding rectangle that is cut out of the surface.
:func:`surfaces_from_planes` turns chosen planes into surfaces: extents,
then cut-outs.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from ..preprocess import Preprocessed
from ..scene import LayoutSurface
from .config import FAMILIES, LayoutConfig
from .extents import plane_extents
from .features import _point_set
from .geometry import _rect_room, room_plane_to_camera

__all__ = ["cut_outs", "surfaces_from_planes"]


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
    from ..render import MeshSet
    from ..scene import triangulate_surface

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
