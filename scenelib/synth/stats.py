"""Calibration statistics of a SynthRooms image against NYU v2.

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

:func:`evaluation_stats` computes the same figures with the project's
evaluation code (``scenelib.evaluation``: the voxel scope of
``evaluation.voxels``, the ``sensor`` and ``bbox`` baselines of
``scenelib.baselines``) plus what only it measures: the ``bbox`` baseline's
occupancy precision / recall (NYU 0.537 / 0.262; with ε 0.754 / 0.536) and
the number of layout surfaces seen per image (NYU: typically 4-8).
"""

from __future__ import annotations

import numpy as np

from ..render import render
from ..scene import SceneModel
from ..voxel import VoxelGrid, voxelize_objects

__all__ = ["image_stats", "freespace_recall", "evaluation_stats", "summarize", "NYU_STATS"]

#: NYU v2's figures, read off the paper's tables (sensor and bbox rows).
NYU_STATS = {"occluded_frac": 0.66, "gap_m": 0.74, "visible_err_m": 0.059, "freespace_recall": 0.804,
             "layout_surfaces": (4, 8), "bbox_precision": 0.537, "bbox_recall": 0.262,
             "bbox_precision_eps": 0.754, "bbox_recall_eps": 0.536}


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


def evaluation_stats(frame, gt: SceneModel) -> dict:
    """The calibration figures of one image from the project's evaluation code.

    Parameters
    ----------
    frame : Frame, the observed frame (filled depth, GT instance map; its
        gravity, if any, is the only prior the ``bbox`` baseline's room frame gets)
    gt : SceneModel, the complete ground truth

    Returns
    -------
    dict of sums (pooled by :func:`summarize`): ``bbox_<metric>_num`` /
    ``_den`` for precision, recall, precision_eps, recall_eps (occupancy of
    the ``bbox`` baseline), ``sensor_free_num`` / ``_den`` (the ``sensor``
    baseline's freespace recall), ``sensor_visible_num`` / ``_den`` (its
    layout depth error on visible pixels, m), ``layout_surfaces`` (GT layout
    surfaces seen in the image), ``bbox_frame_err_deg`` (the room frame the
    ``bbox`` baseline estimated, against the GT, degrees) and
    ``bbox_by_category`` (``{category: [GT occupied voxels in scope, of them
    inside the bbox baseline's boxes]}``: which objects hold the occupied
    space and how much of each the boxes recall, strict).
    """
    from ..baselines import bbox, sensor
    from ..evaluation.registry import MethodInputs
    from ..evaluation.scoring import prepare_ground_truth, score_counts
    from ..evaluation.voxels import voxelize_in_scope

    g = prepare_ground_truth(frame, gt)
    out: dict = {}
    pb = bbox(MethodInputs(frame=frame))
    occ = score_counts(pb, g)["occupancy"]
    for k in ("precision", "recall", "precision_eps", "recall_eps"):
        out[f"bbox_{k}_num"], out[f"bbox_{k}_den"] = float(occ[k].num), float(occ[k].den)
    from ..evaluation.frame import frame_error_deg
    out["bbox_frame_err_deg"] = float(frame_error_deg(pb.scene.room_from_camera, gt.room_from_camera,
                                                      symmetries="vertical"))
    cs = score_counts(sensor(MethodInputs(frame=frame)), g)
    fr, ld = cs["freespace"]["recall"], cs["layout_depth"]["err_visible"]
    out.update(sensor_free_num=float(fr.num), sensor_free_den=float(fr.den),
               sensor_visible_num=float(ld.num), sensor_visible_den=float(ld.den))
    boxes = voxelize_in_scope(pb.scene.objects, g.scope)
    by_cat: dict[str, list[int]] = {}
    for cat in sorted({o.category for o in gt.objects}):
        v = voxelize_in_scope([o for o in gt.objects if o.category == cat], g.scope)
        if v.any():
            by_cat[cat] = [int(v.sum()), int((v & boxes).sum())]
    out["bbox_by_category"] = by_cat
    surf = render(gt, what="layout").surface
    out["layout_surfaces"] = int(len(np.unique(surf[surf >= 0])))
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
    if all("bbox_recall_den" in r for r in rows):
        for k in ("precision", "recall", "precision_eps", "recall_eps"):
            out[f"bbox_{k}"] = s(f"bbox_{k}_num") / max(s(f"bbox_{k}_den"), 1)
        out["sensor_freespace_recall"] = s("sensor_free_num") / max(s("sensor_free_den"), 1)
        out["sensor_visible_err_m"] = s("sensor_visible_num") / max(s("sensor_visible_den"), 1)
        out["layout_surfaces"] = s("layout_surfaces") / len(rows)
        out["bbox_frame_err_deg"] = s("bbox_frame_err_deg") / len(rows)
    if all("bbox_by_category" in r for r in rows):
        pooled: dict[str, list[int]] = {}
        for r in rows:
            for cat, (n, hit) in r["bbox_by_category"].items():
                acc = pooled.setdefault(cat, [0, 0])
                acc[0] += n
                acc[1] += hit
        total = sum(n for n, _ in pooled.values())
        # category -> (share of the occupied voxels, bbox recall of them), largest share first
        out["bbox_by_category"] = {cat: (n / max(total, 1), hit / max(n, 1))
                                   for cat, (n, hit) in sorted(pooled.items(), key=lambda kv: (-kv[1][0], kv[0]))}
    return out
