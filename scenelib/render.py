"""Ray-cast rendering of a :class:`SceneModel` to depth, instance and layout maps.

Uses Open3D's ``RaycastingScene`` (the fastest ray caster measured, docs/benchmarks.md). Rays
from ``Camera.rays`` have z = 1, so the hit distance ``t_hit`` is z-depth.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

import numpy as np

from .camera import Camera
from .scene import SceneModel, SceneObject, triangulate_surface
from .threads import native_threads, raycasting_scene

__all__ = ["Rendering", "MeshSet", "render", "render_meshes"]

_MISS = np.uint32(0xFFFFFFFF)
Window = tuple[int, int, int, int]


@dataclass
class Rendering:
    """Maps rendered for a camera (or a pixel window of it).

    Attributes
    ----------
    depth : (h, w) float32, metres; 0 where no surface is hit.
    instance : (h, w) int32, the hit object's ``id``; -1 on layout or miss.
    layout : (h, w) int16, layout label (1..5) where a layout surface is hit
        first; 0 on objects, openings and misses.
    surface : (h, w) int32, index into ``scene.layouts`` of the first-hit
        layout surface; -1 elsewhere.
    """

    depth: np.ndarray
    instance: np.ndarray
    layout: np.ndarray
    surface: np.ndarray


class MeshSet:
    """A set of triangle meshes in the camera frame, ready to ray-cast.

    Build it once and cast several windows or cameras against it.

    Parameters
    ----------
    meshes : sequence of ((N, 3) vertices, (M, 3) faces)
    """

    def __init__(self, meshes: Sequence[tuple[np.ndarray, np.ndarray]]):
        import open3d as o3d

        self._scene = raycasting_scene()
        self._geom_to_mesh: dict[int, int] = {}
        for k, (v, f) in enumerate(meshes):
            v = np.ascontiguousarray(v, dtype=np.float32).reshape(-1, 3)
            f = np.ascontiguousarray(f, dtype=np.uint32).reshape(-1, 3)
            if len(f) == 0:
                continue
            gid = self._scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(f))
            self._geom_to_mesh[int(gid)] = k
        n = (max(self._geom_to_mesh) + 1) if self._geom_to_mesh else 1
        self._lut = np.full(n + 1, -1, np.int64)
        for g, k in self._geom_to_mesh.items():
            self._lut[g] = k

    def cast(self, camera: Camera, window: Window | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Cast the camera's pixel rays.

        Returns
        -------
        depth : (h, w) float32 z-depth, 0 on a miss
        mesh : (h, w) int64 index of the hit mesh, -1 on a miss
        """
        import open3d as o3d

        dirs = camera.rays(window)
        h, w = dirs.shape[:2]
        if not self._geom_to_mesh:
            return np.zeros((h, w), np.float32), np.full((h, w), -1, np.int64)
        rays = np.concatenate([np.zeros_like(dirs), dirs], axis=-1).reshape(-1, 6)
        ans = self._scene.cast_rays(o3d.core.Tensor(rays), nthreads=native_threads())
        t = ans["t_hit"].numpy().reshape(h, w)
        gid = ans["geometry_ids"].numpy().reshape(h, w)
        hit = np.isfinite(t) & (gid != _MISS)
        depth = np.where(hit, t, 0).astype(np.float32)
        mesh = np.full((h, w), -1, np.int64)
        mesh[hit] = self._lut[np.minimum(gid[hit].astype(np.int64), len(self._lut) - 1)]
        return depth, mesh


def _check_window(camera: Camera, window: Window | None) -> Window | None:
    if window is None:
        return None
    r0, r1, c0, c1 = (int(x) for x in window)
    if not (0 <= r0 < r1 <= camera.height and 0 <= c0 < c1 <= camera.width):
        raise ValueError(f"window (row0, row1, col0, col1) must lie inside {camera.shape}, got {window}")
    return (r0, r1, c0, c1)


def render(scene: SceneModel, camera: Camera | None = None, *,
           what: Literal["both", "layout", "objects"] = "both",
           window: Window | None = None,
           objects: Sequence[SceneObject] | None = None) -> Rendering:
    """Render a scene model to depth, instance-id and layout-label maps.

    Parameters
    ----------
    scene : SceneModel
    camera : Camera, optional
        Defaults to ``scene.camera``.
    what : {"both", "layout", "objects"}
        Layout surfaces alone, objects alone, or both.
    window : (row0, row1, col0, col1), optional
        Render only this half-open pixel window (equals the crop of the full
        render).
    objects : sequence of SceneObject, optional
        Render these instead of ``scene.objects``.

    Returns
    -------
    Rendering
    """
    camera = camera or scene.camera
    window = _check_window(camera, window)
    if what not in ("both", "layout", "objects"):
        raise ValueError(f"what must be 'both', 'layout' or 'objects', got {what!r}")
    objs = list(scene.objects if objects is None else objects)
    meshes: list[tuple[np.ndarray, np.ndarray]] = []
    kinds: list[tuple[int, int]] = []  # (0, layout index) or (1, object id)
    if what in ("both", "layout"):
        for i, s in enumerate(scene.layouts):
            v, f = triangulate_surface(s)
            meshes.append((v, f))
            kinds.append((0, i))
    if what in ("both", "objects"):
        for o in objs:
            meshes.append((o.camera_vertices(), o.faces))
            kinds.append((1, o.id))
    depth, mesh = MeshSet(meshes).cast(camera, window)
    kind = np.array([k for k, _ in kinds] + [-1], np.int64)
    ref = np.array([r for _, r in kinds] + [-1], np.int64)
    labels = np.array([scene.layouts[r].label if k == 0 else 0 for k, r in kinds] + [0], np.int16)
    is_obj = kind[mesh] == 1
    is_lay = kind[mesh] == 0
    instance = np.where(is_obj, ref[mesh], -1).astype(np.int32)
    surface = np.where(is_lay, ref[mesh], -1).astype(np.int32)
    layout = np.where(is_lay, labels[mesh], 0).astype(np.int16)
    return Rendering(depth=depth, instance=instance, layout=layout, surface=surface)


def render_meshes(meshes: Sequence[tuple[np.ndarray, np.ndarray]], camera: Camera,
                  window: Window | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Render bare camera-frame meshes: ``(depth, mesh index)`` maps."""
    return MeshSet(meshes).cast(camera, _check_window(camera, window))
