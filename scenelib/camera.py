"""Pinhole camera intrinsics, back-projection and per-pixel surface normals.

Conventions: camera frame x right, y down, z forward (OpenCV);
depth in metres, float32, ``0`` = missing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

__all__ = [
    "Camera",
    "NYU_CAMERA",
    "backproject",
    "depth_to_points",
    "estimate_normals",
]


@dataclass(frozen=True)
class Camera:
    """Pinhole intrinsics of an image of ``width`` × ``height`` pixels.

    Parameters
    ----------
    width, height : int
        Image size in pixels.
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels (pixel centres at integer coordinates).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(f"camera size must be positive, got {self.width}x{self.height}")
        if not (np.isfinite(self.fx) and np.isfinite(self.fy) and self.fx > 0 and self.fy > 0):
            raise ValueError(f"camera focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        for name in ("fx", "fy", "cx", "cy"):
            object.__setattr__(self, name, float(getattr(self, name)))

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(H, W)``."""
        return (self.height, self.width)

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, factor: float) -> "Camera":
        """The same camera for an image resized by ``factor`` (e.g. 0.25 for 160×120)."""
        return Camera(
            width=int(round(self.width * factor)),
            height=int(round(self.height * factor)),
            fx=self.fx * factor,
            fy=self.fy * factor,
            cx=(self.cx + 0.5) * factor - 0.5,
            cy=(self.cy + 0.5) * factor - 0.5,
        )

    def to_dict(self) -> dict:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy,
                "cx": self.cx, "cy": self.cy}

    @classmethod
    def from_dict(cls, d: dict) -> "Camera":
        missing = [k for k in ("width", "height", "fx", "fy", "cx", "cy") if k not in d]
        if missing:
            raise ValueError(f"camera intrinsics need width, height, fx, fy, cx, cy; missing {missing}")
        return cls(d["width"], d["height"], d["fx"], d["fy"], d["cx"], d["cy"])

    def rays(self, window: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """Ray directions with z = 1 for each pixel.

        Parameters
        ----------
        window : (row0, row1, col0, col1), optional
            Half-open pixel window; the whole image by default.

        Returns
        -------
        dirs : (h, w, 3) float32, camera frame, z = 1
        """
        r0, r1, c0, c1 = window if window is not None else (0, self.height, 0, self.width)
        v, u = np.mgrid[r0:r1, c0:c1].astype(np.float32)
        dirs = np.empty(v.shape + (3,), np.float32)
        dirs[..., 0] = (u - self.cx) / self.fx
        dirs[..., 1] = (v - self.cy) / self.fy
        dirs[..., 2] = 1.0
        return dirs

    def project(self, points: np.ndarray) -> np.ndarray:
        """Project (N, 3) camera-frame points to (N, 2) pixel coordinates (u, v)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        z = np.where(np.abs(p[:, 2]) < 1e-12, 1e-12, p[:, 2])
        return np.stack([self.fx * p[:, 0] / z + self.cx, self.fy * p[:, 1] / z + self.cy], axis=1)


NYU_CAMERA = Camera(640, 480, 518.8579, 519.4696, 325.5824, 253.7362)


def _check_depth(depth: np.ndarray, camera: Camera | None = None) -> np.ndarray:
    depth = np.asanyarray(depth)
    if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth must be (H, W) float metres, got {depth.shape} {depth.dtype}")
    if camera is not None and depth.shape != camera.shape:
        raise ValueError(f"depth shape {depth.shape} does not match camera {camera.shape}")
    return depth


def backproject(depth: np.ndarray, camera: Camera) -> np.ndarray:
    """Back-project a depth map to a per-pixel point image.

    Parameters
    ----------
    depth : (H, W) float, metres, 0 = missing
    camera : Camera

    Returns
    -------
    points : (H, W, 3) float32, metres, camera frame; missing pixels are 0.
    """
    depth = _check_depth(depth, camera).astype(np.float32, copy=False)
    return camera.rays() * depth[..., None]


def depth_to_points(depth: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Valid points of a depth map.

    Returns
    -------
    points : (N, 3) float32, metres, camera frame
    index : (N,) int64, flat pixel index of each point
    """
    pts = backproject(depth, camera).reshape(-1, 3)
    index = np.flatnonzero(depth.reshape(-1) > 0)
    return pts[index], index


def estimate_normals(depth: np.ndarray, camera: Camera, *, radius: int = 3,
                     min_valid: int = 6) -> np.ndarray:
    """Per-pixel surface normals by local PCA over a (2r+1)² window.

    Vectorised with box filters (integral images) of the point moments, so the
    cost is independent of ``radius``. Missing depth is excluded from every
    window; pixels with fewer than ``min_valid`` valid neighbours, or missing
    depth themselves, get a zero normal.

    Parameters
    ----------
    depth : (H, W) float, metres, 0 = missing
    camera : Camera
    radius : int
        Half window size in pixels.

    Returns
    -------
    normals : (H, W, 3) float32, unit length, camera frame, oriented towards
        the camera (n · p < 0); zero where undefined.
    """
    depth = _check_depth(depth, camera)
    valid = (depth > 0).astype(np.float64)
    pts = backproject(depth, camera).astype(np.float64)
    size = 2 * radius + 1

    def box(a: np.ndarray) -> np.ndarray:
        return ndimage.uniform_filter(a, size=size, mode="constant")

    n = box(valid)
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = np.where(n > 0, 1.0 / np.maximum(n, 1e-12), 0.0)
    mean = np.stack([box(pts[..., i] * valid) for i in range(3)], -1) * inv[..., None]
    cov = np.empty(depth.shape + (3, 3))
    for i in range(3):
        for j in range(i, 3):
            m = box(pts[..., i] * pts[..., j] * valid) * inv - mean[..., i] * mean[..., j]
            cov[..., i, j] = m
            cov[..., j, i] = m
    # eigh on (H·W, 3, 3) is vectorised in numpy; smallest eigenvector = normal
    w, v = np.linalg.eigh(cov.reshape(-1, 3, 3))
    normals = v[:, :, 0].reshape(depth.shape + (3,))
    flip = np.sum(normals * pts, axis=-1) > 0
    normals[flip] *= -1
    ok = (depth > 0) & (n * size * size >= min_valid - 0.5)
    normals[~ok] = 0
    return normals.astype(np.float32)
