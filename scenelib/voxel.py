"""Solid voxelisation of scene objects on a regular grid in the room frame.

The paper's voxel evaluation (§4.3) uses a 0.03 m grid in the room frame and
the *solid* (filled) voxelisation of each object model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components

from .scene import SceneModel, SceneObject
from .threads import native_threads, raycasting_scene

__all__ = ["VoxelGrid", "voxelize_mesh", "voxelize_objects", "mesh_components"]


@dataclass(frozen=True)
class VoxelGrid:
    """An axis-aligned grid in the room frame.

    Voxel (i, j, k) has centre ``origin + (i + 0.5, j + 0.5, k + 0.5) * size``.

    Parameters
    ----------
    origin : (3,) float, metres, room frame (min corner)
    size : float, metres (the paper's 0.03)
    shape : (3,) int
    """

    origin: tuple[float, float, float]
    size: float
    shape: tuple[int, int, int]

    @classmethod
    def around(cls, lo: np.ndarray, hi: np.ndarray, size: float = 0.03) -> "VoxelGrid":
        """The grid of ``size`` covering the room-frame box [lo, hi], snapped to multiples of size."""
        lo = np.floor(np.asarray(lo, float) / size) * size
        hi = np.ceil(np.asarray(hi, float) / size) * size
        shape = np.maximum(np.round((hi - lo) / size).astype(int), 1)
        return cls(tuple(lo.tolist()), float(size), tuple(int(s) for s in shape))

    def centres(self, lo: np.ndarray | None = None, hi: np.ndarray | None = None) -> np.ndarray:
        """(nx, ny, nz, 3) float64 voxel centres (room frame), optionally an index sub-box."""
        lo = np.zeros(3, int) if lo is None else lo
        hi = np.array(self.shape) if hi is None else hi
        axes = [self.origin[a] + (np.arange(lo[a], hi[a]) + 0.5) * self.size for a in range(3)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)

    def index_box(self, pmin: np.ndarray, pmax: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Index range [lo, hi) of voxels whose centres may lie in the box [pmin, pmax]."""
        o = np.asarray(self.origin)
        lo = np.clip(np.floor((pmin - o) / self.size - 0.5).astype(int), 0, self.shape)
        hi = np.clip(np.ceil((pmax - o) / self.size + 0.5).astype(int), 0, self.shape)
        return lo, hi


def mesh_components(faces: np.ndarray, n_vertices: int) -> list[np.ndarray]:
    """Split faces into vertex-connected components; returns face index arrays."""
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return []
    rows = np.repeat(np.arange(len(faces)), 3)
    adj = sparse.coo_matrix((np.ones(rows.size), (rows, faces.ravel())),
                            shape=(len(faces), n_vertices)).tocsr()
    # faces sharing a vertex are connected: components of the bipartite graph
    n, lab = connected_components(sparse.bmat([[None, adj], [adj.T, None]]), directed=False)
    flab = lab[: len(faces)]
    return [np.flatnonzero(flab == c) for c in np.unique(flab)]


def voxelize_mesh(vertices: np.ndarray, faces: np.ndarray, grid: VoxelGrid,
                  out: np.ndarray | None = None) -> np.ndarray:
    """Mark the voxels whose centres lie inside a mesh (room frame).

    Each connected component is treated as one closed solid and filled by
    Open3D's ray-parity occupancy test; overlapping parts are united, so a
    mesh assembled from intersecting closed parts voxelises correctly.

    Parameters
    ----------
    vertices : (N, 3) float, metres, room frame
    faces : (M, 3) int
    grid : VoxelGrid
    out : (nx, ny, nz) bool, optional, updated in place

    Returns
    -------
    occupied : (nx, ny, nz) bool
    """
    import open3d as o3d

    occ = np.zeros(grid.shape, bool) if out is None else out
    vertices = np.asarray(vertices, np.float64).reshape(-1, 3)
    for comp in mesh_components(faces, len(vertices)):
        f = np.asarray(faces)[comp]
        used = np.unique(f)
        v = vertices[used]
        lo, hi = grid.index_box(v.min(0), v.max(0))
        if np.any(hi <= lo):
            continue
        remap = np.full(len(vertices), -1, np.int64)
        remap[used] = np.arange(len(used))
        rs = raycasting_scene()
        rs.add_triangles(o3d.core.Tensor(v.astype(np.float32)),
                         o3d.core.Tensor(remap[f].astype(np.uint32)))
        c = grid.centres(lo, hi).astype(np.float32)
        occupancy = rs.compute_occupancy(o3d.core.Tensor(c.reshape(-1, 3)), nthreads=native_threads())
        inside = occupancy.numpy().reshape(c.shape[:3]) > 0.5
        occ[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] |= inside
    return occ


def voxelize_objects(scene: SceneModel, grid: VoxelGrid,
                     objects: list[SceneObject] | None = None) -> np.ndarray:
    """Union of the solid voxelisations of a scene's objects, on a room-frame grid.

    Returns
    -------
    occupied : (nx, ny, nz) bool
    """
    R = scene.room_from_camera
    occ = np.zeros(grid.shape, bool)
    for o in scene.objects if objects is None else objects:
        voxelize_mesh(o.camera_vertices() @ R.T, o.faces, grid, out=occ)
    return occ
