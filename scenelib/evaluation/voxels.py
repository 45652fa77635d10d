"""Voxel occupancy and freespace precision / recall (paper §4.3).

A 0.03 m grid in the GT room frame. The *scope* is the voxels inside the
camera frustum, in front of the GT layout surfaces (rendered with their holes
closed, so that space behind a wall — or seen through a window — is out), i.e.
inside the GT layout. Occupied = union of the solid voxelisations of the
objects; free = scope minus occupied. The tolerant variants accept a voxel
within ε = 0.05·depth of the other side's voxels, computed with a Euclidean
distance transform.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..camera import Camera, backproject
from ..scene import SceneObject
from ..voxel import VoxelGrid, voxelize_mesh
from .base import CONSTANTS, Counts, DatasetEvaluator, Ratio

__all__ = ["VoxelScope", "voxel_scope", "voxel_counts", "distance_to", "voxelize_in_scope",
           "free_in_front_of", "OccupancyEvaluator", "FreespaceEvaluator"]


@dataclass
class VoxelScope:
    """The evaluated voxels of one image.

    Attributes
    ----------
    grid : VoxelGrid, room frame (GT ``R_room``), metres
    room_from_camera : (3, 3) float64, the GT ``R_room``
    mask : (nx, ny, nz) bool, voxels in scope
    depth : (nx, ny, nz) float32, camera-frame z of each voxel centre, metres
        (the "depth" of ε = 0.05·depth); 0 where behind the camera
    pixel : (nx, ny, nz) int32, flat index of the pixel the centre projects to
        (nearest pixel), -1 outside the image
    """

    grid: VoxelGrid
    room_from_camera: np.ndarray
    mask: np.ndarray
    depth: np.ndarray
    pixel: np.ndarray

    @property
    def n_voxels(self) -> int:
        return int(np.count_nonzero(self.mask))


def voxel_scope(layout_depth: np.ndarray, camera: Camera, room_from_camera: np.ndarray, *,
                voxel_size: float = 0.03) -> VoxelScope:
    """The voxel evaluation scope from the GT layout rendered alone.

    Parameters
    ----------
    layout_depth : (H, W) float, metres, z-depth of the GT layout surfaces
        rendered without objects and with holes closed; 0 = no surface (these
        rays are out of scope).
    camera : Camera
    room_from_camera : (3, 3) float, GT ``R_room`` (camera → room, y up).
    voxel_size : float, metres (the paper's 0.03).

    Returns
    -------
    VoxelScope
        The grid covers the camera centre and every back-projected layout
        point, snapped to multiples of ``voxel_size``; a voxel is in scope
        when its centre projects inside the image onto a layout pixel and lies
        in front of (closer than) that layout depth.
    """
    depth = np.asanyarray(layout_depth, dtype=np.float32)
    if depth.shape != camera.shape:
        raise ValueError(f"layout_depth must be {camera.shape} like the camera, got {depth.shape}")
    if not voxel_size > 0:
        raise ValueError(f"voxel_size must be positive metres, got {voxel_size}")
    R = np.asarray(room_from_camera, np.float64).reshape(3, 3)
    pts = backproject(depth, camera)[depth > CONSTANTS.min_depth].astype(np.float64) @ R.T
    if len(pts) == 0:
        grid = VoxelGrid((0.0, 0.0, 0.0), float(voxel_size), (1, 1, 1))
        z = np.zeros(grid.shape, np.float32)
        return VoxelScope(grid, R, np.zeros(grid.shape, bool), z, np.full(grid.shape, -1, np.int32))
    lo = np.minimum(pts.min(0), 0.0)
    hi = np.maximum(pts.max(0), 0.0)
    grid = VoxelGrid.around(lo, hi, voxel_size)
    cam = grid.centres().astype(np.float32) @ R.astype(np.float32)  # p_cam = R^T q, as rows
    z = cam[..., 2]
    front = z > CONSTANTS.min_voxel_depth
    zs = np.where(front, z, 1.0)
    u = np.rint(camera.fx * cam[..., 0] / zs + camera.cx)
    v = np.rint(camera.fy * cam[..., 1] / zs + camera.cy)
    del cam
    inside = front & (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
    pixel = np.where(inside, v * camera.width + u, -1).astype(np.int32)
    lay = depth.reshape(-1)[np.maximum(pixel, 0)]
    mask = inside & (lay > CONSTANTS.min_depth) & (z < lay)
    return VoxelScope(grid, R, mask, np.where(front, z, 0).astype(np.float32), pixel)


def voxelize_in_scope(objects: list[SceneObject], scope: VoxelScope) -> np.ndarray:
    """Solid voxelisation of camera-frame objects on the scope's grid.

    Parameters
    ----------
    objects : list of SceneObject (any scene's; transformed with the GT
        ``R_room`` of ``scope``, not their own scene's)
    scope : VoxelScope

    Returns
    -------
    occupied : (nx, ny, nz) bool, restricted to ``scope.mask``
    """
    occ = np.zeros(scope.grid.shape, bool)
    R = scope.room_from_camera
    for o in objects:
        if len(o.faces):
            voxelize_mesh(o.camera_vertices() @ R.T, o.faces, scope.grid, out=occ)
    return occ & scope.mask


def free_in_front_of(depth: np.ndarray, scope: VoxelScope) -> np.ndarray:
    """Voxels of the scope in front of a depth map (the ``sensor`` freespace).

    Parameters
    ----------
    depth : (H, W) float, metres, 0 = missing (nothing is called free there)
    scope : VoxelScope

    Returns
    -------
    free : (nx, ny, nz) bool
    """
    d = np.asanyarray(depth, np.float32).reshape(-1)
    at = d[np.maximum(scope.pixel, 0)]
    return scope.mask & (at > CONSTANTS.min_depth) & (scope.depth < at)


def distance_to(target: np.ndarray, voxel_size: float, *, query: np.ndarray | None = None,
                max_distance: float | None = None) -> np.ndarray:
    """Distance (metres) from every voxel centre to the nearest ``target`` voxel centre.

    Parameters
    ----------
    target : (nx, ny, nz) bool
    voxel_size : float, metres
    query : (nx, ny, nz) bool, optional
        Only these voxels' distances are needed: the transform is run on their
        bounding box padded by ``max_distance`` (exact for distances up to
        ``max_distance``, ``inf`` is returned beyond the crop).
    max_distance : float, optional, metres

    Returns
    -------
    dist : (nx, ny, nz) float64, 0 on target voxels, ``inf`` if there is none.
    """
    target = np.asarray(target, bool)
    out = np.full(target.shape, np.inf)
    if not target.any():
        return out
    sl = tuple(slice(0, s) for s in target.shape)
    if query is not None and max_distance is not None:
        if not query.any():
            return out
        pad = int(np.ceil(max_distance / voxel_size)) + 1
        idx = np.nonzero(query)
        sl = tuple(slice(max(int(i.min()) - pad, 0), min(int(i.max()) + pad + 1, s))
                   for i, s in zip(idx, target.shape))
    t = target[sl]
    if not t.any():
        return out
    out[sl] = ndimage.distance_transform_edt(~t) * voxel_size
    return out


def voxel_counts(pred: np.ndarray, gt: np.ndarray, scope: VoxelScope, *,
                 eps_rel: float = 0.05, gt_distance: np.ndarray | None = None) -> Counts:
    """True-positive counts of a predicted voxel set against the GT one.

    Parameters
    ----------
    pred, gt : (nx, ny, nz) bool on ``scope.grid`` (restricted to the scope here)
    scope : VoxelScope
    eps_rel : float
        ε = ``eps_rel`` · depth, the tolerance of the ``*_eps`` variants
        (paper: 0.05, the Kinect's resolution).
    gt_distance : (nx, ny, nz) float, optional
        Precomputed :func:`distance_to` of ``gt`` (cached per image).

    Returns
    -------
    counts : {"precision": Ratio(|P∩G|, |P|), "recall": Ratio(|P∩G|, |G|),
        "precision_eps": Ratio(|{p ∈ P: d(p, G) ≤ ε(p)}|, |P|),
        "recall_eps": Ratio(|{g ∈ G: d(g, P) ≤ ε(g)}|, |G|)}

    References
    ----------
    Guo, Zou, Hoiem, §4.3 "Occupancy and Freespace Evaluation", Fig. 6.
    """
    shape = scope.grid.shape
    for name, a in (("pred", pred), ("gt", gt)):
        if np.shape(a) != shape:
            raise ValueError(f"voxel_counts: {name} must be a {shape} bool grid, got {np.shape(a)}")
    P = np.asarray(pred, bool) & scope.mask
    G = np.asarray(gt, bool) & scope.mask
    eps = eps_rel * scope.depth.astype(np.float64)
    max_eps = float(eps[scope.mask].max()) if scope.mask.any() else 0.0
    tp = np.count_nonzero(P & G)
    nP, nG = np.count_nonzero(P), np.count_nonzero(G)
    if gt_distance is None:
        gt_distance = distance_to(G, scope.grid.size, query=P & ~G, max_distance=max_eps)
    d_pred = distance_to(P, scope.grid.size, query=G & ~P, max_distance=max_eps)
    # voxels in both sets are at distance 0 (the distance crops may omit them)
    tp_p = np.count_nonzero(P & (G | (gt_distance <= eps)))
    tp_r = np.count_nonzero(G & (P | (d_pred <= eps)))
    return {"precision": Ratio(tp, nP), "recall": Ratio(tp, nG),
            "precision_eps": Ratio(tp_p, nP), "recall_eps": Ratio(tp_r, nG)}


class OccupancyEvaluator(DatasetEvaluator):
    """Pooled occupied-voxel precision / recall (Σ over voxels of all images)."""

    family = "occupancy"

    def counts(self, pred, gt, scope, **kw) -> Counts:
        return voxel_counts(pred, gt, scope, **kw)


class FreespaceEvaluator(OccupancyEvaluator):
    """Pooled free-voxel precision / recall."""

    family = "freespace"
