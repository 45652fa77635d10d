"""Fitting retrieved 3D exemplar models to a region's depth (paper §3.3).

For each region, each of the k = 10 retrieved exemplars is placed from its
source 3D box and the region's 3D points (objects stay upright: rotations are
about the room's y axis), scored by ``FittingCost``; the best 3 are aligned by
enumerating 6 scales × 5 rotations in [-90°, 90°], solving for translation with
ICP for each, and keeping the pose of least ``FittingCost``. The aligned
hypotheses of an exemplar are first ranked on a grid twice as coarse as the
cost grid; the few best are scored on the cost grid (``FitConfig.coarse_*``).

Support. The initial box sits on the region's lowest visible point; when
that bottom is hidden (an occluder in front of it, or the image border) and
above the floor, and the exemplar's source stood on the floor, the box may
instead rest on the floor and reach the region's top: the visible part of an
occluded object is not its extent. FittingCost decides between the two
(its third term charges a model that would stick out in front of observed
surfaces, e.g. of a floor seen below a floating object), and ICP ignores
model points hidden behind observed surfaces.

Rendering. Each exemplar's mesh is put into one Open3D ``RaycastingScene``
*in its own frame*, once; a pose ``p_cam = A p_obj + t`` is rendered by
transforming the camera rays into the object frame (origin ``-A⁻¹t``, direction
``A⁻¹d``) instead of rebuilding the scene (building one costs ~14 ms, a window
cast ~1 ms here). With camera directions of z = 1 the hit parameter is z-depth
(as in :class:`scenelib.render.MeshSet`, whose depth maps this reproduces).
Only the window of the model's projection is cast (a ray outside it cannot hit
the model); FittingCost charges the region's pixels outside it as missing.
Inside it, a pixel outside the region whose observed depth is missing or
nearer than the pose's nearest vertex is not cast either: a hit there adds
nothing to FittingCost (which sums the positive terms only) and is an
occluded point ICP drops, so the costs, points and poses stay the same floats.
Each ray is transformed as part of the window covering the region and the
model (so its float32 direction, hence every depth, cost and fitted pose, is
the one a cast of that whole window gives). The ray set-up with these pixel
rules and the translation ICP of all hypotheses of a region (brute-force
float64 distances) are compiled loops (:mod:`scenelib.kernels`). The exemplars' scenes are kept per process (:func:`_shared_caster`),
and the rays cast are counted by purpose (:data:`RAY_COUNTS`).
"""

from __future__ import annotations

import hashlib
import time
from collections import Counter, OrderedDict
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Sequence

import numpy as np

from . import kernels
from .camera import Camera
from .scene import SceneObject
from .threads import native_threads, raycasting_scene

__all__ = ["FitConfig", "FitCandidate", "FitResults", "ObjectCaster", "fitting_cost", "bottom_hidden", "source_on_floor",
           "fit_models", "icp_stride", "rotation_y", "pose_to_camera", "subsample", "subsample_camera"]

_MISS = np.uint32(0xFFFFFFFF)

#: Rays cast by :class:`ObjectCaster` in this process, by purpose ("screening", "icp", "cost",
#: "other"); read and reset by benchmarks (``RAY_COUNTS.clear()``).
RAY_COUNTS: Counter = Counter()
#: Seconds (``time.perf_counter``, wall: the CPU time of a one-thread cast on an idle core) spent
#: in Open3D's ``cast_rays`` by :class:`ObjectCaster`, by purpose.
RAY_SECONDS: Counter = Counter()


@dataclass(frozen=True)
class FitConfig:
    """Parameters of model fitting (paper defaults).

    Attributes
    ----------
    c_missing : float
        Cost of a region pixel the model does not cover (paper: 0.3).
    keep : int
        Exemplars aligned after the pre-alignment screening (paper: 3 of 10).
    scales : tuple of float
        Six scale factors, relative to the initial scale.
    rotations_deg : tuple of float
        Five rotations about the room's y axis, degrees, relative to the
        exemplar's source orientation (paper: -90..90).
    icp_iterations : int
    icp_max_dist : float, metres; correspondences farther apart are ignored
    icp_tol : float, metres; stop when the translation update is smaller
    max_points : int, evenly spaced subsample of region / model points used by ICP
    work_stride : int
        Cost maps are evaluated on every ``work_stride``-th pixel (exact
        nearest subsampling, 2 → 320×240 for NYU); 1 = full resolution.
    work_pixels : int
        Regions with more than this many pixels on the ``work_stride`` grid
        are evaluated on a coarser grid (stride up to ``max_work_stride``)
        that keeps about this many; costs are rescaled to ``work_stride``-grid
        pixel units, so they stay comparable between regions.
    max_work_stride : int
        The coarsest cost grid (full-resolution pixels per step): a region
        of 640×480 pixels keeps 1200 grid pixels at 8.
    icp_oversample : float
        The model points ICP uses (at most ``max_points``) are picked from
        renders on a grid whose stride adapts to the region (see
        :func:`icp_stride`): the coarsest grid on which the region still
        covers at least ``icp_oversample`` · ``max_points`` pixels, full
        resolution for regions smaller than that. A pose's render is its
        model's window on that grid, so a large region costs no more rays per
        pose than one of about ``icp_oversample`` · ``max_points`` pixels
        (the window / region area ratio times that; the cost grid is not
        affected).
    icp_max_window : float
        A pose whose model window on the ICP grid holds more than this many
        times ``max_points`` pixels is rendered for ICP on a coarser grid that
        brings it to about that (:func:`_icp_model_points`): a model close to
        the camera can otherwise cover most of the image at a small region's
        full resolution (300 k rays for 50 points).
    init_scale_range : (float, float)
        Clip of the initial scale (region box / source box).
    min_points : int
        Regions with fewer valid depth points are not fitted (empty result).
    support : bool
        Also try every scale × rotation resting on the floor when the
        region's bottom is hidden (see :func:`bottom_hidden`) and lies above
        the floor: the visible part of an occluded or truncated object is not
        its extent, and an object stands on something. The floor
        hypotheses compete with the others on FittingCost; they keep their bottom on the floor during ICP
        (horizontal translation only). Only exemplars whose source stood on
        the floor get them (:func:`source_on_floor`).
    support_both : bool
        Align both supports (6 × 5 hypotheses each) of an exemplar that has
        a floor hypothesis. False: the pre-alignment screening picks one
        (cheaper, but on 10 SynthRooms test images occupancy recall fell
        from 0.527 to 0.470 against True).
    support_gap : float, metres
        Floor hypotheses only for regions whose lowest point is at least this
        far above the floor.
    hidden_fraction : float
        The bottom is hidden when at least this fraction of the region's
        bottom-boundary columns have an occluder just below them (observed
        depth in front of the region) or run off the image.
    occlusion_tol : float
        ICP ignores rendered model points outside the region that lie behind
        the observed depth by more than ``occlusion_tol`` · depth (they are
        occluded, nothing observed can match them).
    stretch : str
        After alignment, stretch the best pose along the model's own axes so
        that its box covers the region's robust (2nd-98th percentile) visible
        extent: an exemplar of another size or proportions than the object
        (the six scales are uniform) otherwise leaves part of the object it
        explains uncovered. "cost": keep the stretched pose when its
        FittingCost is not higher; "always"; "off": the paper's uniform
        scales only.
    stretch_max : float
        No axis is stretched by more than this factor (that axis is left as
        is): a region much larger than the model is another object.
    stretch_min_thickness : float
        Flat models (smallest extent below this fraction of the largest:
        pictures, boards, screens) are not stretched: stretched over a
        large region they explain its visible surface as a billboard.
    size_margin : float or None
        No fitted object is larger than the largest training exemplar of its
        category (height, long side, short side: ``ExemplarLibrary.size_limits``)
        by more than this fraction: the largest scale it allows replaces those
        beyond it, and no axis is stretched past it. A region spanning several objects (a desk with its
        drawers and the shelf above it) otherwise gets one exemplar blown up over
        all of them. ``None``: no limit (the paper's scales alone).
    size_min_exemplars : int
        Only categories with at least this many exemplars in the library are
        limited: the largest of one or two is not the category's range.
    coarse_factor : int
        The aligned scale × rotation (× support) hypotheses of an exemplar
        are first ranked by their FittingCost on a grid ``coarse_factor``
        times coarser than the cost grid; only the ``coarse_keep`` best of
        them are scored on the cost grid, and the lowest of those costs is
        the fit's. 1 = every hypothesis on the cost grid (exhaustive).
    coarse_keep : int
        Hypotheses per exemplar re-scored on the cost grid.
    coarse_min_pixels : int
        Regions with fewer pixels than this on the coarse grid are scored
        exhaustively (too few pixels to rank by).
    """

    c_missing: float = 0.3
    keep: int = 3
    scales: tuple[float, ...] = (0.8, 0.9, 1.0, 1.1, 1.2, 1.35)
    rotations_deg: tuple[float, ...] = (-90.0, -45.0, 0.0, 45.0, 90.0)
    icp_iterations: int = 10
    icp_max_dist: float = 0.3
    icp_tol: float = 1e-3
    max_points: int = 50
    work_stride: int = 2
    work_pixels: int = 1250
    max_work_stride: int = 8
    icp_oversample: float = 4.0
    icp_max_window: float = 32.0
    init_scale_range: tuple[float, float] = (0.6, 1.6)
    min_points: int = 10
    support: bool = True
    support_both: bool = True
    support_gap: float = 0.05
    hidden_fraction: float = 0.5
    occlusion_tol: float = 0.05
    stretch: str = "cost"
    stretch_max: float = 1.5
    stretch_min_thickness: float = 0.15
    size_margin: float | None = 0.25
    size_min_exemplars: int = 3
    coarse_factor: int = 2
    coarse_keep: int = 5
    coarse_min_pixels: int = 150

    def __post_init__(self) -> None:
        if not (int(self.coarse_factor) == self.coarse_factor and self.coarse_factor >= 1):
            raise ValueError(f"FitConfig.coarse_factor must be a positive integer, got {self.coarse_factor!r}")
        if not (int(self.coarse_keep) == self.coarse_keep and self.coarse_keep >= 1):
            raise ValueError(f"FitConfig.coarse_keep must be a positive integer, got {self.coarse_keep!r}")
        if not (int(self.coarse_min_pixels) == self.coarse_min_pixels and self.coarse_min_pixels >= 0):
            raise ValueError(f"FitConfig.coarse_min_pixels must be a non-negative integer, "
                             f"got {self.coarse_min_pixels!r}")
        if self.stretch not in ("off", "cost", "always"):
            raise ValueError(f"FitConfig.stretch must be 'off', 'cost' or 'always', got {self.stretch!r}")
        if not self.stretch_max >= 1.0:
            raise ValueError(f"FitConfig.stretch_max must be at least 1, got {self.stretch_max!r}")
        if not 0.0 <= self.stretch_min_thickness < 1.0:
            raise ValueError(f"FitConfig.stretch_min_thickness must lie in [0, 1), got {self.stretch_min_thickness!r}")
        if self.size_margin is not None and not self.size_margin >= 0.0:
            raise ValueError(f"FitConfig.size_margin must be None or at least 0, got {self.size_margin!r}")
        if not (int(self.size_min_exemplars) == self.size_min_exemplars and self.size_min_exemplars >= 1):
            raise ValueError(f"FitConfig.size_min_exemplars must be a positive integer, "
                             f"got {self.size_min_exemplars!r}")


# --------------------------------------------------------------------------- geometry helpers
def rotation_y(theta_deg: float) -> np.ndarray:
    """(3, 3) rotation by ``theta_deg`` about the y axis (room frame: up)."""
    return _rotation_y(float(theta_deg)).copy()


@lru_cache(maxsize=256)
def _rotation_y(theta_deg: float) -> np.ndarray:
    t = np.deg2rad(theta_deg)
    c, s = np.cos(t), np.sin(t)
    r = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    r.flags.writeable = False
    return r


def pose_to_camera(room_from_camera: np.ndarray, scale: float, theta_deg: float,
                   centre_room: np.ndarray) -> np.ndarray:
    """object_to_camera (4, 4) of ``p_room = R_y(θ) · scale · p_obj + centre_room``."""
    R = np.asarray(room_from_camera, np.float64)
    T = np.eye(4)
    T[:3, :3] = R.T @ rotation_y(theta_deg) * float(scale)
    T[:3, 3] = R.T @ np.asarray(centre_room, np.float64)
    return T


def subsample_camera(camera: Camera, stride: int) -> Camera:
    """Camera whose pixel (i, j) is the full camera's pixel (stride·i + stride//2, stride·j + stride//2).

    Rendering with it gives maps that equal ``a[s//2::s, s//2::s]`` of the
    full-resolution render (exact nearest subsampling, see :func:`subsample`).
    """
    k = int(stride)
    if k == 1:
        return camera
    o = k // 2
    return Camera(len(range(o, camera.width, k)), len(range(o, camera.height, k)), camera.fx / k,
                  camera.fy / k, (camera.cx - o) / k, (camera.cy - o) / k)


def subsample(a: np.ndarray, stride: int) -> np.ndarray:
    """Every ``stride``-th pixel, starting at ``stride // 2`` (matches :func:`subsample_camera`)."""
    k = int(stride)
    return np.asarray(a)[k // 2::k, k // 2::k] if k > 1 else np.asarray(a)


class ObjectCaster:
    """Ray-cast one mesh under arbitrary affine poses without rebuilding it.

    Parameters
    ----------
    vertices : (N, 3) float, object frame
    faces : (M, 3) int
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        import open3d as o3d

        self.vertices = np.asarray(vertices, np.float64).reshape(-1, 3)
        self.faces = np.asarray(faces, np.int64).reshape(-1, 3)
        self._scene = raycasting_scene()
        self.empty = len(self.faces) == 0
        self._extreme = _extreme_points(self.vertices)
        if not self.empty:
            self._scene.add_triangles(o3d.core.Tensor(self.vertices.astype(np.float32)),
                                      o3d.core.Tensor(self.faces.astype(np.uint32)))

    def window_of(self, pose: np.ndarray, camera: Camera) -> tuple[int, int, int, int] | None:
        """Pixel window (r0, r1, c0, c1) bounding the posed mesh's projection, or None."""
        return self.windows_of([pose], camera)[0]

    def windows_of(self, poses: Sequence[np.ndarray], camera: Camera) -> list[tuple[int, int, int, int] | None]:
        """:meth:`window_of` of several poses at once (one vectorised projection of the mesh's vertices).

        The window holds every pixel whose ray can hit the posed mesh: pixels
        outside it are at least one pixel away from the projection of every
        vertex. A mesh that straddles the camera plane (some vertex at
        z ≤ 1 mm) is clipped there first (:func:`_clipped_window`).
        """
        return self.windows_and_near(poses, camera)[0]

    def windows_and_near(self, poses: Sequence[np.ndarray], camera: Camera
                         ) -> tuple[list[tuple[int, int, int, int] | None], np.ndarray]:
        """:meth:`windows_of` and, per pose, the smallest z of the posed mesh (n,) (a lower bound of every
        z-depth it renders; the extreme points of its hull attain it)."""
        n = len(poses)
        if n == 0:
            return [], np.zeros(0)
        if len(self.vertices) == 0:
            return [None] * n, np.full(n, np.inf)
        P = np.asarray(poses, np.float64).reshape(n, 4, 4)
        # the bounds of a projection (and the sign of z) are attained at extreme points of the mesh
        p = np.matmul(self._extreme[None], P[:, :3, :3].transpose(0, 2, 1)) + P[:, None, :3, 3]   # (n, V, 3)
        z = p[..., 2]
        behind = z <= 1e-3
        zz = np.where(np.abs(z) < 1e-12, 1e-12, z)
        u = camera.fx * p[..., 0] / zz + camera.cx
        v = camera.fy * p[..., 1] / zz + camera.cy
        c0 = np.maximum(np.floor(u.min(1)), 0)
        c1 = np.minimum(np.ceil(u.max(1)) + 1, camera.width)
        r0 = np.maximum(np.floor(v.min(1)), 0)
        r1 = np.minimum(np.ceil(v.max(1)) + 1, camera.height)
        out: list[tuple[int, int, int, int] | None] = []
        all_behind, any_behind = behind.all(1), behind.any(1)
        empty = (r0 >= r1) | (c0 >= c1)
        box = np.stack([r0, r1, c0, c1], 1).astype(np.int64).tolist()
        for k in range(n):
            if all_behind[k]:
                out.append(None)
            elif any_behind[k]:  # straddles the camera plane: the part in front of it
                out.append(_clipped_window(p[k], behind[k], camera))
            elif empty[k]:
                out.append(None)
            else:
                out.append(tuple(box[k]))
        return out, z.min(1)

    def cast(self, pose: np.ndarray, camera: Camera, window=None, *, back: bool = False) -> np.ndarray:
        """Depth of the posed mesh.

        Parameters
        ----------
        pose : (4, 4) object_to_camera (any invertible affine)
        camera : Camera
        window : (r0, r1, c0, c1), optional
        back : bool
            If True, the depth of the *farthest* surface along each ray (cast
            from beyond the object towards the camera) instead of the nearest.

        Returns
        -------
        depth : (h, w) float32 z-depth, metres; 0 on a miss
        """
        import open3d as o3d

        dirs = camera.rays(window).astype(np.float64)
        h, w = dirs.shape[:2]
        if self.empty:
            return np.zeros((h, w), np.float32)
        Ainv = np.linalg.inv(pose[:3, :3])
        t = pose[:3, 3]
        d = dirs.reshape(-1, 3)
        d_obj = d @ Ainv.T
        if back:
            zfar = float((self.vertices @ pose[:3, :3].T + t)[:, 2].max()) + 1.0
            o_obj = (zfar * d - t) @ Ainv.T
            rays = np.concatenate([o_obj, -d_obj], 1)
        else:
            o_obj = np.broadcast_to(-(Ainv @ t), d.shape)
            rays = np.concatenate([o_obj, d_obj], 1)
        RAY_COUNTS["other"] += len(rays)
        ans = self._scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)), nthreads=native_threads())
        th = ans["t_hit"].numpy().reshape(h, w)
        hit = np.isfinite(th) & (ans["geometry_ids"].numpy().reshape(h, w) != _MISS)
        if back:
            th = zfar - th
            hit &= th > 0
        return np.where(hit, th, 0).astype(np.float32)


    def cast_many(self, poses: Sequence[np.ndarray], camera: Camera,
                  windows: Sequence[tuple[int, int, int, int]], rays: np.ndarray | None = None) -> list[np.ndarray]:
        """Front depth of the mesh under several poses, in ONE ray-casting call.

        Parameters
        ----------
        poses : sequence of (4, 4) object_to_camera
        camera : Camera
        windows : sequence of (r0, r1, c0, c1), one per pose
        rays : (H, W, 3) float, optional, ``camera.rays()`` (see :meth:`cast_flat`)

        Returns
        -------
        list of (h_i, w_i) float32 z-depth maps (0 on a miss), equal to
        ``[self.cast(p, camera, w) for p, w in zip(poses, windows)]``.
        """
        shapes = [(int(w[1]) - int(w[0]), int(w[3]) - int(w[2])) for w in windows]
        if self.empty or not shapes:
            return [np.zeros(sh, np.float32) for sh in shapes]
        flat = self.cast_flat(poses, camera, windows, rays)
        out, start = [], 0
        for h, w in shapes:
            out.append(flat[start:start + h * w].reshape(h, w))
            start += h * w
        return out

    def cast_flat(self, poses: Sequence[np.ndarray], camera: Camera,
                  windows: Sequence[tuple[int, int, int, int]], rays: np.ndarray | None = None,
                  sub: Sequence[tuple[int, int, int, int] | None] | None = None, *,
                  tag: str = "other") -> np.ndarray:
        """:meth:`cast_many`'s depth maps, raveled and concatenated: one (Σ h_i·w_i,) float32 array.

        Parameters
        ----------
        rays : (H, W, 3) float, optional
            ``camera.rays()``: each window's directions are cropped from it
            and transformed to the object frame in float32. Without it, the
            object-frame direction of pixel (r, c) is built in float64 from
            the camera's intrinsics as x_c · A⁻¹e₀ + y_r · A⁻¹e₁ + A⁻¹e₂ (one
            term per column, one per row; A the pose's linear part), for
            the cast pixels only.
        sub : sequence of (r0, r1, c0, c1) or None, optional
            Cast only this sub-window of each window (None: nothing): the
            returned maps are those of the sub-windows. Each ray is the one
            :meth:`cast_many` would cast for that pixel of the full window,
            so the depths equal the corresponding crop of its maps.
        tag : str, the purpose :data:`RAY_COUNTS` counts these rays under
        """
        cw = list(windows) if sub is None else list(sub)
        sizes = [0 if w is None else (int(w[1]) - int(w[0])) * (int(w[3]) - int(w[2])) for w in cw]
        total = int(sum(sizes))
        if self.empty or total == 0:
            return np.zeros(total, np.float32)
        P = np.asarray(poses, np.float64).reshape(-1, 4, 4)
        Ainv = np.linalg.inv(P[:, :3, :3])
        if rays is None:
            return self._cast_rays(self._pixel_rays(P, Ainv, camera, cw, sizes, total, None)[0], tag)
        ray = np.empty((total, 6), np.float32)
        start = 0
        for k, (win, n) in enumerate(zip(windows, sizes)):
            if n == 0:
                continue
            blk = ray[start:start + n]
            blk[:, :3] = -(Ainv[k] @ P[k, :3, 3])
            d = rays[win[0]:win[1], win[2]:win[3]]
            h, w = d.shape[:2]
            dirs = d.reshape(-1, 3) @ Ainv[k].T.astype(np.float32)
            if sub is None:
                blk[:, 3:] = dirs
            else:
                s0, s1, s2, s3 = (int(x) for x in sub[k])
                blk.reshape(s1 - s0, s3 - s2, 6)[..., 3:] = \
                    dirs.reshape(h, w, 3)[s0 - win[0]:s1 - win[0], s2 - win[2]:s3 - win[2]]
            start += n
        return self._cast_rays(ray, tag)

    def cast_pixels(self, poses: Sequence[np.ndarray], camera: Camera, windows: Sequence[tuple[int, int, int, int]],
                    keep=None, *, tag: str = "other"):
        """The kept pixels of each pose's window, cast in ONE call: ``(k, rows, cols, depth)``.

        ``keep``: None (every pixel) or a rule whose ``keep.window(k, window)`` gives
        the bool map of window k's pixels to cast (:class:`_CostPixels`, :class:`_IcpPixels`). ``k`` (n,) is the pose of each cast pixel, ``rows`` / ``cols`` its
        camera-grid coordinates, ``depth`` (n,) float32 its front z-depth (0
        on a miss); pixels in pose order, row-major within a window. The rays
        and depths are those of :meth:`cast_flat` (without ``rays``).
        """
        cw = list(windows)
        sizes = [(int(w[1]) - int(w[0])) * (int(w[3]) - int(w[2])) for w in cw]
        total = int(sum(sizes))
        if self.empty or total == 0:
            z = np.zeros(0, np.int64)
            return z, z, z, np.zeros(0, np.float32)
        P = np.asarray(poses, np.float64).reshape(-1, 4, 4)
        Ainv = np.linalg.inv(P[:, :3, :3])
        ray, kp, rr, cc, _ = self._pixel_rays(P, Ainv, camera, cw, sizes, total, keep)
        d = self._cast_rays(ray, tag) if len(ray) else np.zeros(0, np.float32)
        return kp, rr, cc, d

    def _pixel_rays(self, P, Ainv, camera: Camera, cw, sizes, total: int, keep):
        """Object-frame rays (n, 6) float32 of the kept pixels of windows ``cw``, their pose, row, column
        (camera grid) and their flat indices into the concatenated windows (None: every pixel).

        The direction of pixel (r, c) is ``float32(y_r · A⁻¹e₁ + (x_c · A⁻¹e₀ + A⁻¹e₂))``, each
        component evaluated in float64 with the same operations whatever the window or the kept set
        (one compiled pass, :func:`scenelib.kernels.pixel_rays`).
        """
        n_win = len(cw)
        wa = np.array([w if w is not None else (0, 0, 0, 0) for w in cw], np.int64).reshape(n_win, 4)
        ww = wa[:, 3] - wa[:, 2]
        o = np.array([-(Ainv[i] @ P[i, :3, 3]) for i in range(len(P))]).reshape(-1, 3)    # object-frame origins
        Ainv = np.ascontiguousarray(Ainv, np.float64)
        intr = (float(camera.fx), float(camera.fy), float(camera.cx), float(camera.cy))
        args = getattr(keep, "kernel_args", None)
        if args is not None:             # a fitting rule: evaluated in the compiled pass itself
            ray = np.empty((total, 6), np.float32)
            kp, rows, cols, idx = (np.empty(total, np.int64) for _ in range(4))
            n = kernels.kept_pixel_rays(wa, *args(), Ainv, o, *intr, ray, rows, cols, kp, idx)
            return ray[:n], kp[:n], rows[:n], cols[:n], idx[:n]
        if keep is not None:             # a rule that gives each window's map: its kept pixels by np.nonzero
            rc = [np.nonzero(keep.window(j, w)) if n else (np.zeros(0, np.int64),) * 2
                  for j, (w, n) in enumerate(zip(cw, sizes))]
            cnt = np.array([len(r) for r, _ in rc], np.int64)
            r_loc = np.concatenate([r for r, _ in rc]).astype(np.int64, copy=False)
            c_loc = np.concatenate([c for _, c in rc]).astype(np.int64, copy=False)
            offs = np.concatenate([[0], np.cumsum((wa[:, 1] - wa[:, 0]) * ww)[:-1]])
            idx = np.repeat(offs, cnt) + r_loc * np.repeat(ww, cnt) + c_loc
        else:
            cnt = np.asarray(sizes, np.int64).reshape(n_win)
            r_loc = c_loc = np.zeros(0, np.int64)
            idx = None
        n = int(cnt.sum())
        ray = np.empty((n, 6), np.float32)
        kp, rows, cols = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.int64)
        kernels.pixel_rays(cnt, r_loc, c_loc, wa, keep is None, Ainv, o, *intr, ray, rows, cols, kp)
        return ray, kp, rows, cols, idx   # (keep None: every pixel, in order)

    def _cast_rays(self, ray: np.ndarray, tag: str) -> np.ndarray:
        """Front z-depth (0 on a miss) of (n, 6) float32 object-frame rays, one Open3D call."""
        import open3d as o3d

        RAY_COUNTS[tag] += len(ray)
        c0 = time.perf_counter()
        ans = self._scene.cast_rays(o3d.core.Tensor.from_numpy(ray), nthreads=native_threads())
        RAY_SECONDS[tag] += time.perf_counter() - c0
        th = ans["t_hit"].numpy()
        hit = np.isfinite(th) & (ans["geometry_ids"].numpy() != _MISS)
        return np.where(hit, th, np.float32(0)).astype(np.float32, copy=False)



def _clipped_window(p: np.ndarray, behind: np.ndarray, camera: Camera, near: float = 1e-3):
    """Window of the projection of the convex hull of points ``p`` (V, 3) cut at the plane z = ``near``.

    The cut hull's vertices are among the points in front (``~behind``) and
    the crossings of the plane by segments from a point in front to one
    behind (every such crossing lies in the cut hull, and each crossing edge
    of the hull is such a segment), so their projections bound it. A crossing
    projects far outside the image (its z is ``near``), which stretches the
    window to the image border on its side. Only hits within ``near`` of the
    camera plane (within ~1 mm of the camera centre, to be in view) can fall
    outside.
    """
    a, b = p[~behind], p[behind]
    if len(a) == 0:
        return None
    t = (near - a[:, None, 2]) / (b[None, :, 2] - a[:, None, 2])           # (F, B) in [0, 1)
    q = a[:, None, :] + t[..., None] * (b[None, :, :] - a[:, None, :])
    pts = np.concatenate([a, q.reshape(-1, 3)])
    z = np.maximum(pts[:, 2], near)
    u = camera.fx * pts[:, 0] / z + camera.cx
    v = camera.fy * pts[:, 1] / z + camera.cy
    c0, c1 = max(np.floor(u.min()), 0), min(np.ceil(u.max()) + 1, camera.width)
    r0, r1 = max(np.floor(v.min()), 0), min(np.ceil(v.max()) + 1, camera.height)
    if r0 >= r1 or c0 >= c1:
        return None
    return int(r0), int(r1), int(c0), int(c1)


def _extreme_points(vertices: np.ndarray) -> np.ndarray:
    """The vertices of the convex hull of ``vertices`` (all of them when it is flat or tiny).

    Every affine image of the mesh has its extreme z, and (in front of the
    camera) its extreme projected u and v, at these points: a perspective
    projection is linear-fractional, so its extrema over a convex set lie at
    the set's vertices.
    """
    v = np.asarray(vertices, np.float64).reshape(-1, 3)
    if len(v) <= 8:
        return v
    try:
        from scipy.spatial import ConvexHull

        return v[np.sort(ConvexHull(v).vertices)]
    except Exception:        # coplanar / degenerate: qhull has no 3-D hull
        return v


def icp_stride(n_pixels: int, max_points: int, oversample: float = 4.0) -> int:
    """Stride of the grid the ICP model points are rendered on, for a region of ``n_pixels`` (full resolution).

    The largest integer ``s`` ≥ 1 with ``n_pixels / s²`` ≥ ``oversample`` ·
    ``max_points``: the region keeps at least ``oversample`` · ``max_points``
    pixels on the grid (fewer than ``(s+1)²/s²`` times that), so a model that
    covers it offers ICP enough hits to pick ``max_points`` evenly spaced
    ones from; regions with fewer pixels are rendered at full resolution (s = 1).
    """
    if max_points < 1 or not oversample > 0:
        raise ValueError(f"icp_stride needs max_points >= 1 and oversample > 0, got {max_points}, {oversample}")
    return max(1, int(np.floor(np.sqrt(max(int(n_pixels), 0) / (float(oversample) * max_points)))))


@lru_cache(maxsize=64)
def _grid_rays(camera: Camera) -> np.ndarray:
    """``camera.rays()`` (read-only, cached: the regions of an image share their cameras)."""
    r = camera.rays().astype(np.float32)
    r.flags.writeable = False
    return r


# --------------------------------------------------------------------------- cost
def fitting_cost(observed: np.ndarray, rendered: np.ndarray, region: np.ndarray,
                 c_missing: float = 0.3, *, terms: bool = False):
    """The paper's FittingCost of a rendered model against a region.

    Parameters
    ----------
    observed : (h, w) float, observed depth I_d, metres, 0 = missing
    rendered : (h, w) float, rendered model depth d̂, metres, 0 = not rendered
    region : (h, w) bool, the region r
    c_missing : float
    terms : bool, also return the three terms

    Returns
    -------
    cost : float (sum over pixels; metres for terms 1 and 3)
    (t1, t2, t3) : floats, if ``terms``

    Notes
    -----
    ``Σ_{r∩s} |I_d - d̂| + Σ_{r∩¬s} C_missing + Σ_{¬r∩s} max(I_d - d̂, 0)``.
    The paper's equation writes the third term as ``max(d̂ - I_d, 0)`` but its
    text says it "penalizes pixels in the rendered model that are closer than
    the observed depth (so the object does not stick out into space known to
    be empty)"; a rendered pixel is closer when ``d̂ < I_d``, so we implement
    ``max(I_d - d̂, 0)``: a model rendered *behind* observed surfaces outside
    its region (occluded) costs nothing, one sticking out in front of them
    does. Pixels with missing observed depth add nothing to terms 1 and 3
    (they still count as region pixels for term 2). Term 3 is summed over
    its positive entries only, so pixels that add zero to it need not be
    rendered (:class:`_CostPixels`) for the sum to stay the same float.
    """
    I = np.asarray(observed, np.float64)
    d = np.asarray(rendered, np.float64)
    r = np.asarray(region, bool)
    s = d > 0
    obs = I > 0
    t1 = float(np.abs(I - d)[r & s & obs].sum())
    t2 = float(c_missing * np.count_nonzero(r & ~s))
    diff = I - d
    t3 = float(diff[~r & s & obs & (diff > 0)].sum())      # summed over its positive terms only
    cost = t1 + t2 + t3
    return (cost, (t1, t2, t3)) if terms else cost


# --------------------------------------------------------------------------- results
@dataclass
class FitCandidate:
    """One aligned exemplar for a region.

    Attributes
    ----------
    exemplar_id : str
    object_to_camera : (4, 4) float64
    cost : float, FittingCost in pixels of the ``work_stride`` grid (a large
        region evaluated on a coarser grid is rescaled, see ``FitConfig.work_pixels``)
    scale : float, absolute scale applied to the exemplar
    rotation : float, degrees about the room y axis, relative to the source
    region : int, index of the region proposal (-1 if unknown)
    rank : int, position of the exemplar in the retrieval list
    init_cost : float, FittingCost before alignment
    """

    exemplar_id: str
    object_to_camera: np.ndarray
    cost: float
    scale: float
    rotation: float
    region: int = -1
    rank: int = -1
    init_cost: float = float("nan")

    def to_scene_object(self, vertices: np.ndarray, faces: np.ndarray, *, category: str = "object",
                        id: int = 0) -> SceneObject:
        return SceneObject(vertices, faces, self.object_to_camera, category=category,
                           exemplar=self.exemplar_id, id=id, score=-float(self.cost),
                           source_region=int(self.region))


@dataclass
class FitResults:
    """Fits of all regions of an image (arrays + JSON via to_store)."""

    fits: list[FitCandidate] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.fits)

    def for_region(self, region: int) -> list[FitCandidate]:
        return [f for f in self.fits if f.region == region]

    def to_store(self) -> tuple[dict[str, np.ndarray], dict]:
        n = len(self.fits)
        arrays = {
            "object_to_camera": np.array([f.object_to_camera for f in self.fits]).reshape(n, 4, 4),
            "cost": np.array([f.cost for f in self.fits], np.float64),
            "scale": np.array([f.scale for f in self.fits], np.float64),
            "rotation": np.array([f.rotation for f in self.fits], np.float64),
            "region": np.array([f.region for f in self.fits], np.int64),
            "rank": np.array([f.rank for f in self.fits], np.int64),
            "init_cost": np.array([f.init_cost for f in self.fits], np.float64),
        }
        return arrays, {"exemplar_ids": [f.exemplar_id for f in self.fits], "format": "scene3d.fits/1"}

    @classmethod
    def from_store(cls, arrays: dict, attrs: dict) -> "FitResults":
        ids = list(attrs.get("exemplar_ids", []))
        T = np.asarray(arrays["object_to_camera"]).reshape(-1, 4, 4)
        if len(ids) != len(T):
            raise ValueError(f"fits: {len(T)} transforms but {len(ids)} exemplar ids")
        return cls([FitCandidate(ids[i], T[i], float(arrays["cost"][i]), float(arrays["scale"][i]),
                                 float(arrays["rotation"][i]), int(arrays["region"][i]),
                                 int(arrays["rank"][i]), float(arrays["init_cost"][i]))
                    for i in range(len(ids))])


# --------------------------------------------------------------------------- fitting
@dataclass
class _RegionData:
    cam: Camera                 # working-resolution camera
    depth: np.ndarray           # working-resolution observed depth
    mask: np.ndarray            # working-resolution region mask
    bbox: tuple[int, int, int, int]
    pts_cam: np.ndarray         # (N, 3) region points, camera frame (full resolution, subsampled)
    lo: np.ndarray              # robust room-frame box of the region
    hi: np.ndarray
    view_xz: np.ndarray         # horizontal unit viewing direction (room frame, x/z)
    n_mask: int = 0             # working-resolution region pixels
    icp_cam: Camera | None = None   # camera of the (coarser) renders whose points ICP uses
    unit: float = 1.0               # cost multiplier to work_stride-grid pixel units
    rays: np.ndarray | None = None      # (h, w, 3) float32 z = 1 rays of ``cam``
    icp_rays: np.ndarray | None = None  # (h', w', 3) of ``icp_cam``
    icp_depth: np.ndarray | None = None  # (h', w') observed depth on the ICP grid
    icp_mask: np.ndarray | None = None   # (h', w') region on the ICP grid
    R: np.ndarray | None = None          # (3, 3) room_from_camera
    floor: float = float("nan")          # room-frame height the floor hypotheses rest on (NaN: none)
    icp_stride: int = 1                  # stride of ``icp_cam`` (full-resolution pixels per step)
    coarse: "_RegionData | None" = None  # the same region on the ``coarse_factor`` times coarser cost grid


def _union(a, b):
    if b is None:
        return a
    return (min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3]))


def bottom_hidden(depth: np.ndarray, mask: np.ndarray, *, rows_below: int = 2, rel_tol: float = 0.05) -> float:
    """Fraction of a region's bottom-boundary columns whose bottom is not observed.

    Parameters
    ----------
    depth : (h, w) float, observed depth, metres, 0 = missing
    mask : (h, w) bool, the region
    rows_below : int, pixels below the boundary that are inspected
    rel_tol : float, an occluder is nearer than the region's boundary depth
        by more than ``rel_tol`` · depth

    Returns
    -------
    float in [0, 1]: over the columns the region occupies, the share whose
    lowest region pixel has, within ``rows_below`` pixels below it, either the
    image border (truncation) or an observed surface in front of the region
    (occlusion). 0 for an empty mask.
    """
    m = np.asarray(mask, bool)
    d = np.asarray(depth, np.float64)
    h = m.shape[0]
    cols = np.flatnonzero(m.any(0))
    if len(cols) == 0:
        return 0.0
    sub = m[:, cols]
    r_b = h - 1 - np.argmax(sub[::-1], axis=0)            # lowest region row per column
    ref = d[r_b, cols]
    med = float(np.median(d[m & (d > 0)])) if (m & (d > 0)).any() else 0.0
    ref = np.where(ref > 0, ref, med)
    hidden = r_b + 1 >= h
    for k in range(1, rows_below + 1):
        rr = np.minimum(r_b + k, h - 1)
        below = d[rr, cols]
        outside = ~m[rr, cols]
        hidden |= (r_b + k < h) & outside & (below > 0) & (below < ref * (1 - rel_tol))
    return float(hidden.mean())


def _prepare_region(depth, camera, region_mask, R, cfg, floor_y=float("nan")) -> _RegionData | None:
    valid = region_mask & (depth > 0)
    if valid.sum() < cfg.min_points:
        return None
    # back-projection of the region's pixels only (float32, as scenelib.camera.backproject)
    pts = (_grid_rays(camera)[valid] * depth[valid].astype(np.float32)[:, None]).astype(np.float64)
    if len(pts) > cfg.max_points:
        pts = pts[np.linspace(0, len(pts) - 1, cfg.max_points).astype(int)]
    room = pts @ R.T
    lo, hi = np.percentile(room, 2, axis=0), np.percentile(room, 98, axis=0)
    centre_cam = np.median(pts, axis=0)
    v = R @ (centre_cam / max(np.linalg.norm(centre_cam), 1e-9))
    vxz = np.array([v[0], v[2]])
    vxz = vxz / np.linalg.norm(vxz) if np.linalg.norm(vxz) > 1e-6 else np.array([0.0, 1.0])
    k0 = int(cfg.work_stride)
    n_full = int(region_mask.sum())
    k = int(np.clip(np.floor(np.sqrt(n_full / max(cfg.work_pixels, 1))), k0, max(k0, int(cfg.max_work_stride))))
    cam, d_w, m_w, bbox = _cost_grid(depth, camera, region_mask, k)
    # ICP needs only ≤ max_points model points: render them on the coarsest grid that still
    # gives the region icp_oversample·max_points pixels (rays per pose: a small multiple of that)
    s_icp = icp_stride(n_full, cfg.max_points, cfg.icp_oversample)
    icp_cam = subsample_camera(camera, s_icp)
    floor = float("nan")
    if (cfg.support and np.isfinite(floor_y) and lo[1] - floor_y >= cfg.support_gap
            and bottom_hidden(d_w, m_w) >= cfg.hidden_fraction):
        floor = float(floor_y)
    rd = _RegionData(cam, d_w, m_w, bbox, pts, lo, hi, vxz, int(m_w.sum()), icp_cam,
                     (k / k0) ** 2, _grid_rays(cam), _grid_rays(icp_cam),
                     subsample(depth, s_icp).astype(np.float32), subsample(region_mask, s_icp).astype(bool),
                     R, floor, int(s_icp))
    kc = k * int(cfg.coarse_factor)
    if kc > k:
        c_cam, c_d, c_m, c_bbox = _cost_grid(depth, camera, region_mask, kc)
        if int(c_m.sum()) >= cfg.coarse_min_pixels:
            rd.coarse = replace(rd, cam=c_cam, depth=c_d, mask=c_m, bbox=c_bbox, n_mask=int(c_m.sum()),
                                unit=(kc / k0) ** 2, rays=_grid_rays(c_cam))
    return rd


def _cost_grid(depth, camera, region_mask, k: int):
    """The FittingCost grid of stride ``k``: its camera, observed depth (float64), region mask and the
    region's bounding window on it (a region thinner than the grid keeps the grid pixels nearest to it)."""
    cam = subsample_camera(camera, k)
    d_w = subsample(depth, k).astype(np.float64)
    m_w = subsample(region_mask, k).astype(bool)
    if not m_w.any():  # a region thinner than the grid: the grid pixels nearest to it
        rr, cc = np.nonzero(region_mask)
        m_w[np.minimum(rr // k, m_w.shape[0] - 1), np.minimum(cc // k, m_w.shape[1] - 1)] = True
    rows, cols = np.nonzero(m_w)
    bbox = (int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1) if len(rows) else (0, 1, 0, 1)
    return cam, d_w, m_w, bbox


def source_on_floor(exemplar, tol: float = 0.1) -> bool:
    """Whether an exemplar's source object stood on the floor of its image.

    From the source region's ``bbox`` features (its visible top and bottom
    above the source floor, :mod:`scenelib.retrieval`) and the mesh height:
    a floor-standing object's visible top is at most its height above the
    floor (``hi − floor − h ≤ tol``) and either its top is seen there
    (``≥ −tol``) or its bottom is seen near the floor (``lo − floor ≤ tol``).
    ``tol`` is ``max(tol, 0.1 · h)``. Exemplars without these features
    (unknown source floor) count as standing on the floor.
    """
    from .retrieval import feature_groups

    g = feature_groups(0)["bbox"]
    f = np.asarray(getattr(exemplar, "features", ()), np.float64).reshape(-1)
    if len(f) < g.stop:
        return True
    lo, hi = f[g.start + 11], f[g.start + 12]
    h = float(np.asarray(exemplar.extents, float)[1])
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return True
    t = max(tol, 0.1 * h)
    gap = hi - h
    return bool(gap <= t and (gap >= -t or lo <= t))


def _initial_pose(ex_extents, rd: _RegionData, scale_rel: float, theta: float, cfg, base_scale: float,
                  on_floor: bool = False):
    """Scale and room-frame centre of the exemplar box for a rotation θ (bottom on the floor if ``on_floor``)."""
    s = base_scale * scale_rel
    Ry = np.abs(rotation_y(theta))
    ext = Ry @ (np.asarray(ex_extents, float) * s)      # room-axis extents of the rotated box
    vis = rd.hi - rd.lo
    c = (rd.lo + rd.hi) / 2
    # push the box centre back along the horizontal view direction so that its
    # front lies at the visible surface
    along = abs(rd.view_xz[0]) * ext[0] + abs(rd.view_xz[1]) * ext[2]
    along_vis = abs(rd.view_xz[0]) * vis[0] + abs(rd.view_xz[1]) * vis[2]
    push = max(0.0, (along - along_vis) / 2)
    c[0] += rd.view_xz[0] * push
    c[2] += rd.view_xz[1] * push
    # bottom on the lowest visible point, or on the floor
    c[1] = (rd.floor if on_floor else rd.lo[1]) + ext[1] / 2
    return s, c


def _base_scale(ex_extents, rd: _RegionData, cfg, on_floor: bool = False) -> float:
    """Initial scale: the larger of region height / source height and region width / source width.

    On the floor, the height is the region's top above the floor.
    """
    e = np.asarray(ex_extents, float)
    vis = rd.hi - rd.lo
    height = rd.hi[1] - rd.floor if on_floor else vis[1]
    ratios = [height / max(e[1], 1e-6), max(vis[0], vis[2]) / max(e[0], e[2], 1e-6)]
    return float(np.clip(max(ratios), *cfg.init_scale_range))


def _size_caps(ex, size_limits, cfg: FitConfig) -> tuple[float, np.ndarray] | None:
    """``(largest uniform scale, per-axis caps in metres)`` of an exemplar under ``cfg.size_margin``
    (its category's limits from ``size_limits``), or None when there is no limit."""
    if cfg.size_margin is None or not size_limits:
        return None
    lim = size_limits.get(str(getattr(ex, "category", "")))
    if lim is None:
        return None
    h, long_, short = (1.0 + float(cfg.size_margin)) * np.asarray(lim, np.float64)
    e = np.maximum(np.asarray(ex.extents, np.float64), 1e-6)
    caps = np.array([long_, h, short]) if e[0] >= e[2] else np.array([short, h, long_])
    return float(np.min(caps / e)), caps


def _capped_scales(s0: float, scales, s_cap: float | None) -> list[float]:
    """The relative scales whose absolute scale ``s0 · rel`` stays within ``s_cap``, and in place of
    those beyond it the cap itself (the largest object the limit allows)."""
    if s_cap is None:
        return list(scales)
    kept = [rel for rel in scales if s0 * rel <= s_cap * (1 + 1e-9)]
    if len(kept) < len(scales) and not (kept and np.isclose(s0 * kept[-1], s_cap)):
        kept.append(s_cap / s0)
    return kept


def _render(caster, pose, rd: _RegionData, *, extra=True):
    """Depth of the posed model in the window of region ∪ model projection."""
    win = rd.bbox
    if extra:
        win = _union(win, caster.window_of(pose, rd.cam))
    return caster.cast_many([pose], rd.cam, [win])[0], win


def _cost_of(d: np.ndarray, win, rd: _RegionData, cfg) -> float:
    """FittingCost of a model depth map ``d`` rendered in window ``win``."""
    r0, r1, c0, c1 = win
    # region pixels outside the window are all missing (the model is not there)
    outside = rd.n_mask - rd.mask[r0:r1, c0:c1].sum()
    cost = fitting_cost(rd.depth[r0:r1, c0:c1], d, rd.mask[r0:r1, c0:c1], cfg.c_missing)
    return (cost + cfg.c_missing * outside) * rd.unit


def _cost(caster, pose, rd: _RegionData, cfg) -> tuple[float, np.ndarray, tuple]:
    """FittingCost of one pose from a cast of the whole region ∪ model window (:func:`_model_costs` equals it)."""
    d, win = _render(caster, pose, rd)
    return _cost_of(d, win, rd, cfg), d, win


def _model_costs(caster, poses, rd: _RegionData, cfg, *, tag: str = "cost") -> list[float]:
    """FittingCost of each pose, as :func:`_cost` (the same value), casting only the model's window.

    A ray outside the window of the model's projection
    (:meth:`ObjectCaster.windows_of`) cannot hit it, so those pixels of
    region ∪ model are misses: region pixels there cost ``c_missing``, other
    pixels nothing; inside it only the pixels where a term can depend on the
    model are cast (:class:`_CostPixels`). The terms are summed over the
    rendered pixels in the same (row-major) order as :func:`fitting_cost`
    sums them over the larger window (:func:`_pixel_costs`).
    """
    wins, near = caster.windows_and_near(poses, rd.cam)
    ci = [i for i, w in enumerate(wins) if w is not None]
    out = [_window_cost(None, None, rd, cfg)] * len(poses)
    if ci:
        k, r, c, d = caster.cast_pixels([poses[i] for i in ci], rd.cam, [wins[i] for i in ci],
                                        keep=_CostPixels(near[ci], rd), tag=tag)
        for i, cost in zip(ci, _pixel_costs(k, r, c, d, len(ci), rd, cfg)):
            out[i] = cost
    return out


def _hypothesis_costs(caster, poses, rd: _RegionData, cfg) -> list[tuple[int, float]]:
    """``(index, FittingCost)`` of the poses that may be an exemplar's best, in pose order.

    Exhaustive (every pose on the cost grid) without a coarse grid
    (``rd.coarse``); otherwise the ``cfg.coarse_keep`` poses of lowest cost
    on the coarse grid (ties: the earlier pose), each with its cost on the
    cost grid.
    """
    if rd.coarse is None or len(poses) <= cfg.coarse_keep:
        return list(enumerate(_model_costs(caster, poses, rd, cfg)))
    rough = np.asarray(_model_costs(caster, poses, rd.coarse, cfg, tag="coarse"))
    top = np.sort(np.argsort(rough, kind="stable")[: cfg.coarse_keep])
    return list(zip(top.tolist(), _model_costs(caster, [poses[i] for i in top], rd, cfg)))


def _pixel_costs(k: np.ndarray, r: np.ndarray, c: np.ndarray, d: np.ndarray, n: int, rd: _RegionData,
                 cfg) -> list[float]:
    """:func:`_window_cost` of ``n`` poses from their cast pixels (pose ``k``, work-grid row ``r`` / column ``c``,
    depth ``d``; pose order, row-major within a pose), the same floats: each pose's terms are summed
    (``np.sum``) over its hits in the same order."""
    hit = d > 0
    k, d = k[hit], d[hit]
    g = r[hit] * rd.depth.shape[1] + c[hit]
    I = rd.depth.reshape(-1)[g]
    reg = rd.mask.reshape(-1)[g]
    diff = I - d.astype(np.float64)
    obs = I > 0
    m1 = reg & obs
    m3 = ~reg & obs & (diff > 0)
    a1, a3 = np.abs(diff[m1]), diff[m3]
    poses = np.arange(n + 1)
    b1, b3 = np.searchsorted(k[m1], poses), np.searchsorted(k[m3], poses)
    n_rs = np.bincount(k[reg], minlength=n)
    out = []
    for j in range(n):
        t1 = float(a1[b1[j]:b1[j + 1]].sum())
        t3 = float(a3[b3[j]:b3[j + 1]].sum())
        t2 = float(cfg.c_missing * (rd.n_mask - int(n_rs[j])))
        out.append((t1 + t2 + t3) * rd.unit)
    return out


#: Relative margin by which an observed depth must exceed a pose's nearest vertex depth for a pixel
#: outside the region to be cast (far above the float32 error of a rendered depth)
_NEAR_MARGIN = 1e-4


class _CostPixels:
    """The rule (:meth:`ObjectCaster.cast_pixels`) of the pixels where FittingCost can depend on the depth
    of pose ``k`` (nearest vertex depth ``near[k]``): ``rule.window(k, w)``, a map of window ``w``.

    Region pixels (terms 1 and 2) and the other pixels whose observed depth
    lies beyond the model's nearest vertex depth (term 3: only there can
    the model stick out in front of an observed surface). Elsewhere a hit
    adds nothing: no observed depth, or ``max(I_d − d̂, 0)`` = 0 since every
    rendered depth is at least ``near``; FittingCost sums only the positive
    terms, so leaving these pixels uncast changes no float.
    """

    def __init__(self, near: np.ndarray, rd: _RegionData):
        self.thr = np.asarray(near, np.float64) * (1.0 - _NEAR_MARGIN)
        self.mask, self.depth = rd.mask, rd.depth

    def window(self, k: int, w) -> np.ndarray:
        r0, r1, c0, c1 = w
        return self.mask[r0:r1, c0:c1] | (self.depth[r0:r1, c0:c1] > self.thr[k])

    def kernel_args(self):
        """The rule as :func:`scenelib.kernels.kept_pixel_rays` evaluates it (the same maps)."""
        return self.mask, self.depth, 1.0, self.thr, 0


def _window_cost(d: np.ndarray | None, w, rd: _RegionData, cfg) -> float:
    """FittingCost (work_stride-grid units) of a model depth map ``d`` cast in its projection window ``w``.

    The terms are summed over the rendered pixels in row-major order (as
    :func:`fitting_cost` over a larger window); region pixels outside ``w``
    (all of them for ``d`` None: the model is out of view) cost ``c_missing``.
    """
    t1 = t3 = 0.0
    n_rs = 0
    if d is not None:
        r0, r1, c0, c1 = w
        s = d > 0
        I = rd.depth[r0:r1, c0:c1][s]
        r = rd.mask[r0:r1, c0:c1][s]
        diff = I - d[s].astype(np.float64)
        obs = I > 0
        t1 = float(np.abs(diff)[r & obs].sum())
        t3 = float(diff[~r & obs & (diff > 0)].sum())       # the positive terms (as fitting_cost)
        n_rs = int(np.count_nonzero(r))
    t2 = float(cfg.c_missing * (rd.n_mask - n_rs))
    return (t1 + t2 + t3) * rd.unit


def _model_points(d: np.ndarray, win, cam, max_points: int, observed: np.ndarray | None = None,
                  region: np.ndarray | None = None, occlusion_tol: float = 0.05) -> np.ndarray:
    """Camera-frame points of a depth map rendered in ``win`` (``cam``: Camera or its full (H, W, 3) rays).

    With ``observed`` / ``region`` (full-grid maps), points outside the region
    that lie behind the observed depth by more than ``occlusion_tol`` · depth
    are dropped (occluded: nothing observed can correspond to them). At most
    ``max_points``, evenly spaced in row-major order; only those are back-projected.
    """
    r0, r1, c0, c1 = win
    hit = d > 0
    if observed is not None:
        o = observed[r0:r1, c0:c1]
        r = region[r0:r1, c0:c1]
        hit &= r | (o <= 0) | (d <= o * (1 + occlusion_tol))
    idx = np.flatnonzero(hit)
    if len(idx) > max_points:
        idx = idx[np.linspace(0, len(idx) - 1, max_points).astype(int)]
    rr, cc = np.divmod(idx, d.shape[1])
    rays = cam.rays(win) if isinstance(cam, Camera) else cam[r0:r1, c0:c1]
    return (rays[rr, cc] * d[rr, cc][:, None]).astype(np.float64)


class _IcpPixels:
    """The rule (:meth:`ObjectCaster.cast_pixels`, per window as :class:`_CostPixels`) of the pixels whose
    hits :func:`_model_points` can keep for pose ``k`` (nearest vertex depth ``near[k]``).

    Outside the region, a pixel whose observed depth (times 1 + ``occlusion_tol``)
    is nearer than the posed model's nearest vertex depth only ever has
    occluded hits, which are dropped; leaving it uncast keeps the same points.
    """

    def __init__(self, near: np.ndarray, observed: np.ndarray, region: np.ndarray, occlusion_tol: float):
        self.thr = np.asarray(near, np.float64) * (1.0 - _NEAR_MARGIN)
        self.obs, self.reg, self.f = observed, region, 1.0 + float(occlusion_tol)

    def window(self, k: int, w) -> np.ndarray:
        r0, r1, c0, c1 = w
        o = self.obs[r0:r1, c0:c1].astype(np.float64)
        return self.reg[r0:r1, c0:c1] | (o <= 0) | (o * self.f >= self.thr[k])

    def kernel_args(self):
        """The rule as :func:`scenelib.kernels.kept_pixel_rays` evaluates it (the same maps)."""
        return self.reg, self.obs, self.f, self.thr, 1


def _icp_model_points(cs: ObjectCaster, poses, rd: _RegionData, cfg, depth: np.ndarray, camera: Camera,
                      mask: np.ndarray) -> list[np.ndarray]:
    """The model points (≤ ``cfg.max_points`` each, camera frame) ICP aligns, one array per pose.

    Each pose is rendered in its model's window on the region's ICP grid
    (``rd.icp_cam``, stride s); a pose whose window there holds more than
    ``cfg.icp_max_window`` · ``max_points`` pixels (a model far larger on
    screen than the region, e.g. close to the camera) on the grid of stride
    s · ⌈√(window / that)⌉ instead, so no pose casts much more than that
    many rays. One cast per grid.
    """
    wins, near = cs.windows_and_near(poses, rd.icp_cam)
    cap = max(float(cfg.icp_max_window) * cfg.max_points, 1.0)
    groups: dict[int, list[int]] = {}
    for h, w in enumerate(wins):
        if w is not None:
            area = (w[1] - w[0]) * (w[3] - w[2])
            f = 1 if area <= cap else int(np.ceil(np.sqrt(area / cap)))
            groups.setdefault(f, []).append(h)
    pts = [np.zeros((0, 3)) for _ in poses]
    for f, hs in sorted(groups.items()):
        if f == 1:
            cam, rays, obs, reg, ws = rd.icp_cam, rd.icp_rays, rd.icp_depth, rd.icp_mask, [wins[h] for h in hs]
        else:
            k = rd.icp_stride * f
            cam = subsample_camera(camera, k)
            rays, obs, reg = _grid_rays(cam), subsample(depth, k).astype(np.float32), subsample(mask, k).astype(bool)
            ws = cs.windows_of([poses[h] for h in hs], cam)
        keep = [(h, w) for h, w in zip(hs, ws) if w is not None]
        if not keep:
            continue
        kk, rr, cc, d = cs.cast_pixels([poses[h] for h, _ in keep], cam, [w for _, w in keep], tag="icp",
                                       keep=_IcpPixels(near[[h for h, _ in keep]], obs, reg, cfg.occlusion_tol))
        for j, p in enumerate(_pixel_model_points(kk, rr, cc, d, len(keep), rays, cfg.max_points, obs, reg,
                                                  cfg.occlusion_tol)):
            pts[keep[j][0]] = p
    return pts


@lru_cache(maxsize=4096)
def _even_picks(n: int, m: int) -> np.ndarray:
    """``np.linspace(0, n - 1, m).astype(int)``: the evenly spaced positions :func:`_model_points` keeps."""
    a = np.linspace(0, n - 1, m).astype(int)
    a.flags.writeable = False
    return a


def _pixel_model_points(k, r, c, d, n: int, rays: np.ndarray, max_points: int, observed: np.ndarray,
                        region: np.ndarray, occlusion_tol: float) -> list[np.ndarray]:
    """:func:`_model_points` of ``n`` poses from their cast pixels (as :meth:`ObjectCaster.cast_pixels` gives
    them, on the grid of ``rays`` / ``observed`` / ``region``): the same points, one array per pose."""
    g = r * observed.shape[1] + c
    o = observed.reshape(-1)[g]
    hit = (d > 0) & (region.reshape(-1)[g] | (o <= 0) | (d <= o * (1 + occlusion_tol)))
    k, g, d = k[hit], g[hit], d[hit]
    b = np.searchsorted(k, np.arange(n + 1))
    pick = []
    for j in range(n):
        m = int(b[j + 1] - b[j])
        pick.append(np.arange(b[j], b[j + 1]) if m <= max_points else b[j] + _even_picks(m, max_points))
    sel = np.concatenate(pick) if pick else np.zeros(0, np.int64)
    P = (rays.reshape(-1, 3)[g[sel]] * d[sel][:, None]).astype(np.float64)
    cnt = np.minimum(np.diff(b), max_points)
    return np.split(P, np.cumsum(cnt)[:-1]) if n else []


def _icp_translation_batch(model_pts: Sequence[np.ndarray], rd: _RegionData, cfg,
                           fix_height: np.ndarray | None = None) -> np.ndarray:
    """Translation ICP (both directions, adaptively trimmed) of H hypotheses at once
    (brute-force neighbours, compiled: :func:`scenelib.kernels.icp_translations`).

    Parameters
    ----------
    model_pts : H arrays (N_h, 3) of rendered model points (camera frame)
    rd : the region (its points ``rd.pts_cam``, (M, 3))
    fix_height : (H,) bool, optional
        Hypotheses whose translation stays horizontal in the room frame
        (resting on a support): the room-vertical part of every step is removed.

    Returns
    -------
    t : (H, 3) translations; row h is that of hypothesis h aligned alone (the tests compare it
        with a k-d-tree formulation), up to rounding and ties between equidistant neighbours
        (hypotheses without ``fix_height``).
    """
    H = len(model_pts)
    t = np.zeros((H, 3))
    if H == 0:
        return t
    N = max(1, max(len(p) for p in model_pts))
    P = np.zeros((H, N, 3))
    n_pts = np.zeros(H, np.int64)
    for h, p in enumerate(model_pts):
        P[h, :len(p)] = p
        n_pts[h] = len(p)
    fix = np.zeros(H, bool) if fix_height is None else np.asarray(fix_height, bool)
    # camera-frame room-up direction: its component is removed from the steps of fixed hypotheses
    up = np.asarray(rd.R[1] if rd.R is not None else (0.0, -1.0, 0.0), np.float64)
    kernels.icp_translations(P, n_pts, np.ascontiguousarray(rd.pts_cam, np.float64), int(cfg.icp_iterations),
                             float(cfg.icp_max_dist), float(cfg.icp_tol), fix, up, t)
    return t


def _stretched_pose(pose: np.ndarray, vertices: np.ndarray, scale: float, theta: float, rd: _RegionData,
                    cfg: FitConfig, axis_caps: np.ndarray | None = None) -> np.ndarray | None:
    """The pose stretched along the model's own axes to cover the region's robust visible extent
    (no axis beyond ``cfg.stretch_max`` times its size, nor beyond ``axis_caps`` metres)."""
    v = np.asarray(vertices, np.float64)
    vmin, vmax = v.min(0), v.max(0)
    ext = vmax - vmin
    if ext.min() < cfg.stretch_min_thickness * ext.max():
        return None                 # a flat model stretched over a region is a billboard, not the object
    R = rd.R
    Ry = rotation_y(theta)
    c = R @ pose[:3, 3]
    L = (rd.pts_cam @ R.T - c) @ Ry / float(scale)      # object-frame coordinates of the visible points
    lo, hi = np.percentile(L, 2, axis=0), np.percentile(L, 98, axis=0)
    nlo, nhi = np.minimum(vmin, lo), np.maximum(vmax, hi)
    f = (nhi - nlo) / np.maximum(ext, 1e-6)
    bad = f > cfg.stretch_max
    if axis_caps is not None:
        bad |= float(scale) * (nhi - nlo) > axis_caps + 1e-9
    nlo[bad], nhi[bad], f[bad] = vmin[bad], vmax[bad], 1.0
    if np.all(f <= 1.0 + 1e-6) and np.allclose(nlo, vmin):
        return None
    o = nlo - vmin * f
    out = np.eye(4)
    out[:3, :3] = R.T @ (Ry * float(scale)) @ np.diag(f)
    out[:3, 3] = R.T @ (Ry @ (float(scale) * o) + c)
    return out


#: Ray-casting scenes of the exemplars fitted in this process, kept across images; the least
#: recently used are dropped beyond ``_SHARED_MAX``. Open3D 0.20 crashes (segmentation fault in
#: ``RaycastingScene``) once about 1000-1200 scenes are alive in a process, so the cache stays far
#: below that (an image retrieves ~340 distinct exemplars; composition builds its own, ≤ 300)
_SHARED_CASTERS: "OrderedDict[tuple, ObjectCaster]" = OrderedDict()
_SHARED_MAX = 256


def _shared_caster(exemplar) -> ObjectCaster:
    """The process-wide :class:`ObjectCaster` of an exemplar (keyed by id and a digest of its mesh: a
    sum would not tell two boxes of different sizes centred on the origin apart)."""
    v, f = np.asarray(exemplar.vertices), np.asarray(exemplar.faces)
    digest = hashlib.blake2b(np.ascontiguousarray(v, np.float64).tobytes(), digest_size=16)
    digest.update(np.ascontiguousarray(f, np.int64).tobytes())
    key = (str(exemplar.id), v.shape, f.shape, digest.hexdigest())
    cs = _SHARED_CASTERS.get(key)
    if cs is None:
        cs = _SHARED_CASTERS[key] = ObjectCaster(v, f)
        while len(_SHARED_CASTERS) > _SHARED_MAX:
            _SHARED_CASTERS.popitem(last=False)
    else:
        _SHARED_CASTERS.move_to_end(key)
    return cs


def fit_models(depth: np.ndarray, camera: Camera, region_mask: np.ndarray,
               candidates: Sequence, cfg: FitConfig = FitConfig(), *,
               room_from_camera: np.ndarray, region: int = -1,
               casters: dict | None = None, floor_y: float = float("nan"),
               size_limits: dict | None = None) -> list[FitCandidate]:
    """Fit retrieved exemplars to one region (paper §3.3 "Fitting 3D object models").

    Parameters
    ----------
    depth : (H, W) float32, observed depth, metres, 0 = missing
    camera : Camera
    region_mask : (H, W) bool
    candidates : sequence of :class:`scenelib.retrieval.Exemplar` (anything with
        ``id``, ``vertices`` (object frame), ``faces``, ``extents``), the
        retrieved exemplars in retrieval order (paper: 10)
    cfg : FitConfig
    room_from_camera : (3, 3) R_room (room y up)
    region : int, index of the region (recorded in the results)
    casters : dict, optional
        Cache ``exemplar id -> ObjectCaster`` shared across calls (the regions
        of one image retrieve the same exemplars again and again; building a
        ray-casting scene per call is the larger cost for small regions).
        Its entries come from a process-wide cache (:func:`_shared_caster`), so
        later images reuse the scenes too.
    floor_y : float, optional
        Room-frame height of the floor (``Preprocessed.floor_y``; NaN =
        unknown): enables the floor-supported hypotheses of ``cfg.support``.
    size_limits : dict, optional
        ``{category: (height, long side, short side)}``, the largest exemplar
        of each category (:meth:`scenelib.retrieval.ExemplarLibrary.size_limits`):
        with ``cfg.size_margin`` no fit exceeds it by more than that fraction.

    Returns
    -------
    fits : list of FitCandidate, the ``cfg.keep`` best aligned exemplars,
        best (lowest cost) first; empty if the region has fewer than
        ``cfg.min_points`` valid depth pixels or no candidates.

    Notes
    -----
    Initial pose per exemplar: rotation 0 (the source orientation in the room
    frame), scale = max(region height / source height, region horizontal
    extent / source horizontal extent) clipped to ``init_scale_range``, box
    bottom on the region's lowest point and its front on the visible surface.
    The ten are scored at that pose; the ``keep`` best are aligned: for each
    of ``scales`` × ``rotations_deg`` the box is re-initialised, its visible
    points rendered, translation solved by ICP (KD-tree on the region points
    built once; trimmed point-to-point residuals in both directions), and the
    result scored with FittingCost in the window of region ∪ model. Costs are
    evaluated on the ``work_stride`` grid.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.shape != camera.shape or not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth must be {camera.shape} float metres, got {depth.shape} {depth.dtype}")
    mask = np.asarray(region_mask)
    if mask.shape != depth.shape:
        raise ValueError(f"region_mask must be {depth.shape} bool, got {mask.shape}")
    R = np.asarray(room_from_camera, np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"room_from_camera must be (3, 3), got {R.shape}")
    if len(cfg.scales) == 0 or len(cfg.rotations_deg) == 0:
        raise ValueError("FitConfig needs at least one scale and one rotation")
    rd = _prepare_region(depth, camera, mask if mask.dtype == bool else mask.astype(bool), R, cfg, float(floor_y))
    if rd is None or len(candidates) == 0:
        return []
    cache = casters if casters is not None else {}
    casters = []
    for c in candidates:
        key = (str(c.id), len(c.vertices), len(c.faces))
        if key not in cache:
            cache[key] = _shared_caster(c)
        casters.append(cache[key])
    floor_ok = np.isfinite(rd.floor)
    init = []
    for k, (ex, cs) in enumerate(zip(candidates, casters)):
        poses, sup = [], ((False, True) if floor_ok and source_on_floor(ex) else (False,))
        cap = _size_caps(ex, size_limits, cfg)
        for fl in sup:
            s0 = _base_scale(ex.extents, rd, cfg, fl)
            if cap is not None:
                s0 = min(s0, cap[0])
            s, c = _initial_pose(ex.extents, rd, 1.0, 0.0, cfg, s0, fl)
            poses.append(pose_to_camera(R, s, 0.0, c))
        costs = _model_costs(cs, poses, rd, cfg, tag="screening")
        j = int(np.argmin(costs))
        # support_both=False: the screening also chooses the support, only the better one is aligned
        init.append((costs[j], k, sup if cfg.support_both else (sup[j],)))
    init.sort(key=lambda x: (x[0], x[1]))
    out: list[FitCandidate] = []
    # the scale × rotation (× support) hypotheses of the kept exemplars: their model points (one cast per
    # exemplar), one batched ICP for all of them (row-wise: each translation is that of its own ICP), then
    # one FittingCost cast per exemplar
    kept = []
    for init_cost, k, supports in init[: cfg.keep]:
        ex, cs = candidates[k], casters[k]
        cap = _size_caps(ex, size_limits, cfg)
        s0 = {fl: _base_scale(ex.extents, rd, cfg, fl) for fl in supports}
        hyps = [(rel, theta, fl) for fl in supports
                for rel in _capped_scales(s0[fl], cfg.scales, None if cap is None else cap[0])
                for theta in cfg.rotations_deg]
        poses, scales = [], []
        for rel, theta, fl in hyps:
            s, c = _initial_pose(ex.extents, rd, rel, theta, cfg, s0[fl], fl)
            poses.append(pose_to_camera(R, s, theta, c))
            scales.append(s)
        # the model points ICP needs (≤ max_points) are rendered on the region's ICP grid (icp_stride),
        # a pose whose window there is much larger than the region on a coarser one
        pts = _icp_model_points(cs, poses, rd, cfg, depth, camera, mask)
        kept.append((init_cost, k, hyps, poses, scales, pts, cap))
    T_all = _icp_translation_batch([p for *_, pts, _ in kept for p in pts], rd, cfg,
                                   np.array([h[2] for _, _, hyps, *_ in kept for h in hyps], bool))
    start = 0
    for init_cost, k, hyps, poses, scales, pts, cap in kept:
        ex, cs = candidates[k], casters[k]
        T = T_all[start:start + len(poses)]
        start += len(poses)
        aligned = []
        for p, t in zip(poses, T):
            p = p.copy()
            p[:3, 3] += t
            aligned.append(p)
        best = None
        for h, cost in _hypothesis_costs(cs, aligned, rd, cfg):
            if best is None or cost < best[0] - 1e-12:
                best = (cost, aligned[h], scales[h], hyps[h][1])
        if cfg.stretch != "off":
            st = _stretched_pose(best[1], ex.vertices, best[2], best[3], rd, cfg,
                                 None if cap is None else cap[1])
            if st is not None:
                c2 = _model_costs(cs, [st], rd, cfg)[0]
                if cfg.stretch == "always" or c2 <= best[0]:
                    best = (c2, st, best[2], best[3])
        out.append(FitCandidate(str(ex.id), best[1], float(best[0]), float(best[2]), float(best[3]),
                                region=int(region), rank=int(k), init_cost=float(init_cost)))
    out.sort(key=lambda f: (f.cost, f.rank))
    return out
