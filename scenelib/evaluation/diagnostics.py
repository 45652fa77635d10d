"""Where fitted object models lose occupancy: a per-object, per-cause breakdown.

For every GT object that has a region (annotated proposals: the GT instance
masks), the fitted model of that region is compared with the GT object alone
on the evaluation's voxel grid (0.03 m, GT room frame, restricted to the
scope), and then re-scored under *oracle substitutions* that each replace one
part of the fit by the truth:

``fit``
    the model composition selected for the region (or, if composition
    selected none, the region's lowest-cost fit; the object is then counted
    as ``dropped``);
``lowest_cost``
    the region's fit of least FittingCost (differs from ``fit`` where
    composition chose another of the region's candidates);
``oracle_bottom``
    the fit moved vertically so that its lowest point is the GT's (support);
``oracle_ray``
    the fit moved along the horizontal viewing ray through the GT centre
    until its box centre's depth along that ray is the GT's;
``oracle_centre``
    the fit's room-frame box centre moved onto the GT's (all translation);
``oracle_box``
    the fit's room-frame box stretched per axis onto the GT box (scale and
    translation; the mesh keeps its yaw, so a wrong yaw still shows);
``oracle_pose``
    the retrieved exemplar's own mesh in *its* object frame (needs
    ``source_shape``) placed with the GT object's pose and stretched to the
    GT's object-frame extents: everything right but the shape;
``best_of_k``
    the best recall among the region's fitted candidates (the fitting-cost /
    composition choice).

Recall of an object = |fit ∩ GT object| / |GT object| (voxels in scope);
precision = |fit ∩ any GT object| / |fit|. Pooled figures sum voxels over
objects. Per-object geometry figures: category right, room-frame box extent
ratios, centre error along / across the horizontal viewing ray and vertical,
yaw error (if ``source_shape`` is given), the fraction of the GT object's
rendered pixels that are visible (occlusion) and the fraction of its voxels
outside the camera frustum (truncation).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..scene import SceneModel, SceneObject
from ..voxel import voxelize_mesh
from .voxels import VoxelScope

__all__ = ["ORACLES", "ObjectDiagnosis", "diagnose_fits", "summarize_diagnoses", "format_breakdown"]

#: the oracle substitutions, in the order of the table
ORACLES = ("fit", "lowest_cost", "oracle_bottom", "oracle_ray", "oracle_centre", "oracle_box", "oracle_pose", "best_of_k")


@dataclass
class ObjectDiagnosis:
    """The breakdown of one GT object's fit (see the module docstring)."""

    image_id: str
    object_id: int
    category: str
    fit_category: str
    n_gt: int                   # GT voxels in scope
    dropped: bool               # composition selected no model for the region
    fitted: bool                # the region had any fit
    visible_fraction: float     # visible pixels / pixels of the object rendered alone
    truncated_fraction: float   # voxels outside the frustum / all voxels of the object
    extent_ratio: tuple         # fit / GT room-frame box size (x, y, z)
    err_along: float            # metres, fit centre − GT centre along the horizontal ray (+ = farther)
    err_across: float           # metres, horizontal, across the ray
    err_bottom: float           # metres, fit bottom − GT bottom (+ = floating)
    yaw_error: float            # degrees in [0, 180] (NaN without ``source_shape``)
    hits: dict                  # oracle -> voxels of the GT object recalled
    sizes: dict                 # oracle -> voxels of the substituted model in scope
    correct: dict               # oracle -> voxels of the model inside any GT object

    @property
    def category_ok(self) -> bool:
        return self.category == self.fit_category

    def recall(self, oracle: str = "fit") -> float:
        return self.hits[oracle] / self.n_gt if self.n_gt else float("nan")

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d["extent_ratio"] = [float(x) for x in self.extent_ratio]
        return d


# --------------------------------------------------------------------------- geometry
def _room_vertices(obj: SceneObject, R: np.ndarray) -> np.ndarray:
    return obj.camera_vertices() @ np.asarray(R, np.float64).T


def _with_room_map(obj: SceneObject, R: np.ndarray, A: np.ndarray, b: np.ndarray) -> SceneObject:
    """``obj`` followed by the room-frame affine map ``q -> A q + b``."""
    R = np.asarray(R, np.float64)
    M = np.eye(4)
    M[:3, :3] = R.T @ A @ R
    M[:3, 3] = R.T @ b
    return SceneObject(obj.vertices, obj.faces, M @ obj.object_to_camera, category=obj.category,
                       exemplar=obj.exemplar, id=obj.id)


def _yaw(L: np.ndarray) -> float:
    """Yaw (degrees) of a room-frame linear map's x axis about room y."""
    x = L[:, 0]
    return float(np.degrees(np.arctan2(-x[2], x[0])))


def _voxels(obj: SceneObject, scope: VoxelScope) -> np.ndarray:
    occ = np.zeros(scope.grid.shape, bool)
    if len(obj.faces):
        voxelize_mesh(_room_vertices(obj, scope.room_from_camera), obj.faces, scope.grid, out=occ)
    return occ


def _frustum(scope: VoxelScope) -> np.ndarray:
    return (scope.pixel >= 0) & (scope.depth > 0)


# --------------------------------------------------------------------------- breakdown
def diagnose_fits(image_id: str, gt: SceneModel, instances: np.ndarray, scope: VoxelScope,
                  region_instance_ids: np.ndarray, fits: list[SceneObject], selected: set[int], *,
                  source_shape: Callable[[str], tuple[np.ndarray, np.ndarray] | None] | None = None,
                  ) -> list[ObjectDiagnosis]:
    """Per-object, per-cause breakdown of one image's fits (annotated regions).

    Parameters
    ----------
    image_id : str
    gt : SceneModel, the GT scene (camera frame; its ``room_from_camera`` is the GT frame)
    instances : (H, W) int, GT instance map (object id + 1, 0 = none)
    scope : VoxelScope of the image (GT frame, 0.03 m)
    region_instance_ids : (R,) int, the instance id of each region
    fits : list of SceneObject, every fitted candidate (``source_region`` = region index,
        ``score`` = −FittingCost), in the order composition indexes them
    selected : set of int, indices into ``fits`` that composition selected
    source_shape : callable ``exemplar id -> (vertices, faces)`` in the exemplar's
        object frame (the frame its GT pose maps from), or None when unknown;
        enables ``oracle_pose`` and the yaw error

    Returns
    -------
    list of ObjectDiagnosis, one per GT object with a region and ≥ 1 voxel in scope
    """
    from ..render import render

    R = np.asarray(gt.room_from_camera, np.float64)
    inst = np.asarray(instances)
    if inst.shape != gt.camera.shape:
        raise ValueError(f"instances must be {gt.camera.shape}, got {inst.shape}")
    region_of = {int(v): r for r, v in enumerate(np.asarray(region_instance_ids).tolist())}
    gt_occ = np.zeros(scope.grid.shape, bool)
    gt_vox = {}
    for o in gt.objects:
        v = _voxels(o, scope)
        gt_vox[o.id] = v
        gt_occ |= v
    gt_occ &= scope.mask
    frustum = _frustum(scope)
    out = []
    for o in gt.objects:
        full = gt_vox[o.id]
        G = full & scope.mask
        n_gt = int(G.sum())
        r = region_of.get(int(o.id) + 1)
        if n_gt == 0 or r is None:
            continue
        mine = [i for i, f in enumerate(fits) if f.source_region == r]
        n_alone = int(np.count_nonzero(render(gt, gt.camera, what="objects", objects=[o]).depth > 0))
        vis = float(np.count_nonzero(inst == o.id + 1) / n_alone) if n_alone else 0.0
        n_full = int(full.sum())
        trunc = float(1 - np.count_nonzero(full & frustum) / n_full) if n_full else 0.0
        q = _room_vertices(o, R)
        glo, ghi = q.min(0), q.max(0)
        gc = (glo + ghi) / 2
        ray = np.array([gc[0], 0.0, gc[2]])
        ray = ray / max(np.linalg.norm(ray), 1e-9)
        across = np.cross([0.0, 1.0, 0.0], ray)
        hits, sizes, correct = {k: 0 for k in ORACLES}, {k: 0 for k in ORACLES}, {k: 0 for k in ORACLES}
        if not mine:
            out.append(ObjectDiagnosis(image_id, int(o.id), o.category, "", n_gt, True, False, vis, trunc,
                                       (0.0, 0.0, 0.0), np.nan, np.nan, np.nan, np.nan, hits, sizes, correct))
            continue
        sel = [i for i in mine if i in selected]
        dropped = not sel
        main = sel[0] if sel else max(mine, key=lambda i: fits[i].score)
        f = fits[main]
        p = _room_vertices(f, R)
        flo, fhi = p.min(0), p.max(0)
        fc = (flo + fhi) / 2
        d = fc - gc
        I3 = np.eye(3)
        low = max(mine, key=lambda i: fits[i].score)
        models = {
            "fit": f,
            "lowest_cost": fits[low],
            "oracle_bottom": _with_room_map(f, R, I3, np.array([0.0, glo[1] - flo[1], 0.0])),
            "oracle_ray": _with_room_map(f, R, I3, -np.dot(d, ray) * ray),
            "oracle_centre": _with_room_map(f, R, I3, -d),
        }
        S = np.diag((ghi - glo) / np.maximum(fhi - flo, 1e-6))
        models["oracle_box"] = _with_room_map(f, R, S, gc - S @ fc)
        yaw_err = np.nan
        src = source_shape(f.exemplar) if source_shape is not None else None
        if src is not None:
            sv, sf = (np.asarray(a) for a in src)
            # the exemplar's mesh is the source object's, vertex for vertex: its frame's map
            # into the fit's room frame by least squares
            X = np.c_[sv, np.ones(len(sv))]
            B = np.linalg.lstsq(X, f.vertices, rcond=None)[0].T[:, :3]
            L_fit = R @ f.object_to_camera[:3, :3] @ B
            L_gt = R @ o.object_to_camera[:3, :3]
            e = abs((_yaw(L_fit) - _yaw(L_gt) + 180.0) % 360.0 - 180.0)
            yaw_err = float(e)
            ext_s = np.maximum(np.ptp(sv, 0), 1e-6)
            ext_g = np.ptp(o.vertices, 0)
            T = o.object_to_camera.copy()
            T[:3, :3] = T[:3, :3] @ np.diag(ext_g / ext_s)
            # the source's frame origin may sit elsewhere in its box: align box centres
            cs = (sv.min(0) + sv.max(0)) / 2 * (ext_g / ext_s)
            cg = (o.vertices.min(0) + o.vertices.max(0)) / 2
            T[:3, 3] += o.object_to_camera[:3, :3] @ (cg - cs)
            models["oracle_pose"] = SceneObject(sv, sf, T, category=f.category, exemplar=f.exemplar)
        for k, m in models.items():
            V = _voxels(m, scope) & scope.mask
            hits[k], sizes[k], correct[k] = int((V & G).sum()), int(V.sum()), int((V & gt_occ).sum())
        if "oracle_pose" not in models:
            hits["oracle_pose"], sizes["oracle_pose"], correct["oracle_pose"] = hits["oracle_box"], \
                sizes["oracle_box"], correct["oracle_box"]
        best = (hits["fit"], sizes["fit"], correct["fit"])
        for i in mine:
            if i == main:
                continue
            V = _voxels(fits[i], scope) & scope.mask
            h = int((V & G).sum())
            if h > best[0]:
                best = (h, int(V.sum()), int((V & gt_occ).sum()))
        hits["best_of_k"], sizes["best_of_k"], correct["best_of_k"] = best
        out.append(ObjectDiagnosis(image_id, int(o.id), o.category, f.category, n_gt, dropped, True, vis, trunc,
                                   tuple((fhi - flo) / np.maximum(ghi - glo, 1e-6)),
                                   float(np.dot(d, ray)), float(np.dot(d, across)), float(flo[1] - glo[1]),
                                   yaw_err, hits, sizes, correct))
    return out


def summarize_diagnoses(diags: list[ObjectDiagnosis]) -> dict:
    """Pooled figures of a list of object diagnoses.

    Returns
    -------
    dict with ``objects``, ``gt_voxels``, per-oracle pooled ``recall`` /
    ``precision``, and over the fitted objects: ``category_acc``, ``dropped``
    (voxel-weighted share of GT voxels in objects composition dropped), medians of
    the extent ratios, |along|, |across|, bottom errors and yaw error (and the shares, by count
    and by GT voxels, of yaw errors above 30° modulo 180°), and the
    recall of objects split by visibility (< 0.5 / ≥ 0.5) and truncation (> 0.2).
    """
    n = sum(d.n_gt for d in diags)
    s: dict = {"objects": len(diags), "gt_voxels": n}
    rec, prec = {}, {}
    for k in ORACLES:
        rec[k] = sum(d.hits[k] for d in diags) / n if n else float("nan")
        sz = sum(d.sizes[k] for d in diags)
        prec[k] = sum(d.correct[k] for d in diags) / sz if sz else float("nan")
    s["recall"], s["precision"] = rec, prec
    fitted = [d for d in diags if d.fitted]
    if fitted:
        s["category_acc"] = float(np.mean([d.category_ok for d in fitted]))
        s["category_acc_voxels"] = sum(d.n_gt for d in fitted if d.category_ok) / max(sum(d.n_gt for d in fitted), 1)
        er = np.array([d.extent_ratio for d in fitted], float)
        s["median_extent_ratio"] = [float(x) for x in np.median(er, 0)]
        s["median_abs_err_along"] = float(np.nanmedian([abs(d.err_along) for d in fitted]))
        s["median_err_along"] = float(np.nanmedian([d.err_along for d in fitted]))
        s["median_abs_err_across"] = float(np.nanmedian([abs(d.err_across) for d in fitted]))
        s["median_err_bottom"] = float(np.nanmedian([d.err_bottom for d in fitted]))
        yaw = [d.yaw_error for d in fitted if np.isfinite(d.yaw_error)]
        s["median_yaw_error"] = float(np.median(yaw)) if yaw else float("nan")
        s["yaw_error_gt_30"] = float(np.mean(np.array(yaw) > 30)) if yaw else float("nan")
        # modulo 180°: a box, a table or a bottle turned half way round has the same shape
        # (most of the raw errors near 90°-180° are of small, symmetric objects)
        half = [(d.n_gt, min(d.yaw_error % 180.0, 180.0 - d.yaw_error % 180.0)) for d in fitted
                if np.isfinite(d.yaw_error)]
        if half:
            w, e = np.array(half, float).T
            s["yaw_error_mod180_gt_30"] = float(np.mean(e > 30))
            s["yaw_error_mod180_gt_30_voxels"] = float(w[e > 30].sum() / w.sum())
    s["unfitted_voxels"] = sum(d.n_gt for d in diags if not d.fitted) / n if n else float("nan")
    s["dropped_voxels"] = sum(d.n_gt for d in diags if d.dropped and d.fitted) / n if n else float("nan")
    for name, sub in (("visible<0.5", [d for d in diags if d.visible_fraction < 0.5]),
                      ("visible>=0.5", [d for d in diags if d.visible_fraction >= 0.5]),
                      ("truncated>0.2", [d for d in diags if d.truncated_fraction > 0.2]),
                      ("wrong_category", [d for d in fitted if not d.category_ok]),
                      ("right_category", [d for d in fitted if d.category_ok])):
        m = sum(d.n_gt for d in sub)
        s[f"recall[{name}]"] = (sum(d.hits["fit"] for d in sub) / m if m else float("nan"), len(sub), m / n if n else 0)
    return s


def format_breakdown(summary: dict) -> str:
    """The summary as a plain-text table."""
    lines = [f"objects {summary['objects']}, GT voxels {summary['gt_voxels']}",
             f"{'substitution':<16}{'recall':>8}{'precision':>11}"]
    for k in ORACLES:
        lines.append(f"{k:<16}{summary['recall'][k]:>8.3f}{summary['precision'][k]:>11.3f}")
    for k, v in summary.items():
        if k in ("objects", "gt_voxels", "recall", "precision"):
            continue
        if isinstance(v, tuple):
            lines.append(f"{k:<28} recall {v[0]:.3f}  ({v[1]} objects, {100 * v[2]:.0f} % of GT voxels)")
        elif isinstance(v, list):
            lines.append(f"{k:<28} " + " ".join(f"{x:.2f}" for x in v))
        else:
            lines.append(f"{k:<28} {v:.3f}")
    return "\n".join(lines)
