"""Closed mesh primitives for the procedural CAD-like library.

Every primitive is a *closed* triangle mesh (a loft between two convex rings
with both caps), so that an object built as a union of primitives voxelises
as a solid (``scenelib.voxel.voxelize_mesh`` fills each connected component).
Frames: object frame, x width, y up, z depth (front = +z), metres.
"""

from __future__ import annotations

import numpy as np

__all__ = ["loft", "box", "prism", "cylinder", "frustum", "circle", "ellipse",
           "rounded_rect", "transform", "Mesh"]

Mesh = tuple[np.ndarray, np.ndarray]


def loft(bottom: np.ndarray, top: np.ndarray) -> Mesh:
    """Closed mesh between two rings of equal vertex count, with fan caps.

    Parameters
    ----------
    bottom, top : (n, 3) float, metres, convex planar rings in the same order.

    Returns
    -------
    vertices : (2n, 3) float64
    faces : (4n - 4, 3) int64
    """
    bottom = np.asarray(bottom, np.float64).reshape(-1, 3)
    top = np.asarray(top, np.float64).reshape(-1, 3)
    n = len(bottom)
    if n < 3 or len(top) != n:
        raise ValueError(f"loft rings must both have n >= 3 vertices, got {len(bottom)} and {len(top)}")
    i = np.arange(n)
    j = (i + 1) % n
    side = np.concatenate([np.stack([i, j, j + n], 1), np.stack([i, j + n, i + n], 1)])
    k = np.arange(1, n - 1)
    cap0 = np.stack([np.zeros_like(k), k + 1, k], 1)
    cap1 = np.stack([np.full_like(k, n), k + n, k + 1 + n], 1)
    return np.vstack([bottom, top]), np.concatenate([side, cap0, cap1]).astype(np.int64)


def box(lo, hi) -> Mesh:
    """Axis-aligned closed box from corner ``lo`` (3,) to ``hi`` (3,)."""
    (x0, y0, z0), (x1, y1, z1) = np.asarray(lo, float), np.asarray(hi, float)
    ring = np.array([[x0, z0], [x1, z0], [x1, z1], [x0, z1]])
    return prism(ring, y0, y1)


def prism(poly_xz: np.ndarray, y0: float, y1: float) -> Mesh:
    """Extrude a convex (n, 2) polygon in the x–z plane from height y0 to y1."""
    p = np.asarray(poly_xz, np.float64).reshape(-1, 2)
    b = np.column_stack([p[:, 0], np.full(len(p), y0), p[:, 1]])
    t = np.column_stack([p[:, 0], np.full(len(p), y1), p[:, 1]])
    return loft(b, t)


def circle(r: float, n: int = 12, cx: float = 0.0, cz: float = 0.0) -> np.ndarray:
    """(n, 2) ring approximating a circle in the x–z plane."""
    return ellipse(r, r, n, cx, cz)


def ellipse(rx: float, rz: float, n: int = 12, cx: float = 0.0, cz: float = 0.0) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([cx + rx * np.cos(a), cz + rz * np.sin(a)])


def rounded_rect(w: float, d: float, r: float, n_corner: int = 3) -> np.ndarray:
    """(4·n_corner, 2) convex ring: a w × d rectangle with corner radius r, centred."""
    r = min(r, 0.49 * w, 0.49 * d)
    pts = []
    for (sx, sz), a0 in zip([(1, 1), (-1, 1), (-1, -1), (1, -1)], [0, 90, 180, 270]):
        cx, cz = sx * (w / 2 - r), sz * (d / 2 - r)
        for a in np.deg2rad(np.linspace(a0, a0 + 90, n_corner)):
            pts.append([cx + r * np.cos(a), cz + r * np.sin(a)])
    return np.array(pts)


def cylinder(r: float, y0: float, y1: float, cx: float = 0.0, cz: float = 0.0, n: int = 12) -> Mesh:
    """Vertical closed cylinder (n-gon prism)."""
    return prism(circle(r, n, cx, cz), y0, y1)


def frustum(r0: float, r1: float, y0: float, y1: float, cx: float = 0.0, cz: float = 0.0,
            n: int = 12) -> Mesh:
    """Vertical closed truncated cone, radius r0 at y0 and r1 at y1."""
    a = circle(1.0, n)
    b = np.column_stack([cx + r0 * a[:, 0], np.full(n, y0), cz + r0 * a[:, 1]])
    t = np.column_stack([cx + r1 * a[:, 0], np.full(n, y1), cz + r1 * a[:, 1]])
    return loft(b, t)


def transform(mesh: Mesh, R: np.ndarray | None = None, t=(0.0, 0.0, 0.0)) -> Mesh:
    """Apply ``p -> R p + t`` to a mesh's vertices."""
    v, f = mesh
    R = np.eye(3) if R is None else np.asarray(R, float)
    return v @ R.T + np.asarray(t, float), f
