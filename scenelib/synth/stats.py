"""Calibration statistics of a SynthRooms image against NYU v2 (DESIGN §5).

A small, self-contained implementation for calibrating the generator; the
official metrics (with tolerances, pooled rows) live in
``scenelib.evaluation``.

- occlusion: fraction of image pixels where an object lies in front of the
  GT layout (NYU ≈ 0.66);
- gap: mean of (GT layout depth − observed depth) over those pixels
  (NYU ≈ 0.74 m);
- visible error: mean |observed depth − GT layout depth| where the layout is
  seen (NYU 0.059 m, which includes annotation error);
- free-space recall of the observed depth (NYU ≈ 0.80): 0.03 m voxels in the
  room frame; scope = in the camera frustum and in front of the GT layout
  surfaces (which implies inside the GT layout, the camera being inside the
  room); free = scope minus the solid voxelisation of the GT objects;
  sensor-free = scope voxels in front of the observed depth at their pixel.
"""

from __future__ import annotations

import numpy as np

from ..render import render
from ..scene import SceneModel
from ..voxel import VoxelGrid, voxelize_objects

__all__ = ["image_stats", "freespace_recall", "summarize"]


def freespace_recall(gt: SceneModel, observed: np.ndarray, *, voxel: float = 0.03,
                     layout_depth: np.ndarray | None = None) -> tuple[int, int]:
    """Free-space voxels recalled by the observed depth.

    Parameters
    ----------
    gt : SceneModel, the ground truth (camera frame, ``room_from_camera``)
    observed : (H, W) float32, metres, observed depth (0 = missing)
    voxel : float, voxel size in metres (the paper's 0.03)

    Returns
    -------
    (recalled, free) : ints — free voxels in front of observed depth, and all
        free voxels in scope. Recall = recalled / free.
    """
    cam = gt.camera
    R = gt.room_from_camera
    if layout_depth is None:
        layout_depth = render(gt, what="layout").depth
    pts = np.concatenate([s.polygon for s in gt.layouts]) if gt.layouts else np.zeros((1, 3))
    room = pts @ R.T
    grid = VoxelGrid.around(room.min(0), room.max(0), voxel)
    occ = voxelize_objects(gt, grid)
    recalled = free = 0
    H, W = cam.shape
    for i in range(grid.shape[0]):
        c = grid.centres(np.array([i, 0, 0]), np.array([i + 1, grid.shape[1], grid.shape[2]])).reshape(-1, 3)
        p = c @ R  # room -> camera (R orthonormal)
        z = p[:, 2]
        ok = z > 1e-3
        uv = np.full((len(p), 2), -1.0)
        uv[ok] = cam.project(p[ok])
        u = np.round(uv[:, 0]).astype(np.int64)
        v = np.round(uv[:, 1]).astype(np.int64)
        ok &= (u >= 0) & (u < W) & (v >= 0) & (v < H)
        lay = np.zeros(len(p))
        obs = np.zeros(len(p))
        lay[ok] = layout_depth[v[ok], u[ok]]
        obs[ok] = observed[v[ok], u[ok]]
        scope = ok & (lay > 0) & (z < lay)
        fr = scope & ~occ[i].reshape(-1)
        free += int(fr.sum())
        recalled += int((fr & (obs > 0) & (z < obs)).sum())
    return recalled, free


def image_stats(gt: SceneModel, observed: np.ndarray, *, freespace: bool = True) -> dict:
    """Calibration statistics of one image (see the module notes).

    Parameters
    ----------
    gt : SceneModel
    observed : (H, W) float32, metres, the observed (filled) depth
    freespace : bool, also compute the (slower) free-space recall

    Returns
    -------
    dict with ``occluded_frac``, ``gap_m`` (+ ``gap_sum``, ``occluded_px``),
    ``visible_err_m`` (+ sums), ``freespace_recall`` (+ ``free_recalled``,
    ``free_total``), ``n_pixels``.
    """
    both = render(gt)
    lay = render(gt, what="layout").depth
    obj = (both.instance >= 0) & (lay > 0)
    seen = obj & (observed > 0)
    vis = (both.instance < 0) & (both.layout > 0) & (observed > 0)
    gap = float((lay[seen] - observed[seen]).sum())
    verr = float(np.abs(observed[vis] - lay[vis]).sum())
    out = {"n_pixels": int(obj.size), "occluded_px": int(obj.sum()),
           "occluded_frac": float(obj.mean()),
           "gap_sum": gap, "gap_px": int(seen.sum()), "gap_m": gap / max(int(seen.sum()), 1),
           "visible_err_sum": verr, "visible_px": int(vis.sum()),
           "visible_err_m": verr / max(int(vis.sum()), 1)}
    if freespace:
        r, f = freespace_recall(gt, observed, layout_depth=lay)
        out.update(free_recalled=r, free_total=f, freespace_recall=r / max(f, 1))
    return out


def summarize(rows: list[dict]) -> dict:
    """Pool per-image stats (pixel- and voxel-weighted, like the paper)."""
    if not rows:
        return {"images": 0}
    s = lambda k: sum(r.get(k, 0) for r in rows)  # noqa: E731
    out = {"images": len(rows),
           "occluded_frac": s("occluded_px") / max(s("n_pixels"), 1),
           "gap_m": s("gap_sum") / max(s("gap_px"), 1),
           "visible_err_m": s("visible_err_sum") / max(s("visible_px"), 1)}
    if all("free_total" in r for r in rows):
        out["freespace_recall"] = s("free_recalled") / max(s("free_total"), 1)
    return out
