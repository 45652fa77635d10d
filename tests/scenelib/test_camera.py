"""Camera back-projection and surface normals."""

import numpy as np
import pytest

from scenelib.camera import NYU_CAMERA, Camera, backproject, depth_to_points, estimate_normals


def test_backproject_inverts_project():
    cam = Camera(40, 30, 35.0, 36.0, 19.2, 14.7)
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 5.0, cam.shape).astype(np.float32)
    pts = backproject(depth, cam)
    uv = cam.project(pts.reshape(-1, 3))
    v, u = np.mgrid[0:30, 0:40]
    np.testing.assert_allclose(uv[:, 0], u.ravel(), atol=1e-3)
    np.testing.assert_allclose(uv[:, 1], v.ravel(), atol=1e-3)
    np.testing.assert_allclose(pts[..., 2], depth)


def test_depth_to_points_skips_missing():
    cam = Camera(4, 3, 3, 3, 1.5, 1)
    depth = np.ones(cam.shape, np.float32)
    depth[1, 2] = 0
    pts, idx = depth_to_points(depth, cam)
    assert len(pts) == 11 and 1 * 4 + 2 not in idx


def test_normals_of_tilted_plane():
    cam = Camera(80, 60, 60.0, 60.0, 39.5, 29.5)
    n_true = np.array([0.3, -0.8, -0.5])
    n_true /= np.linalg.norm(n_true)
    d = cam.rays()
    # plane n·p = -2 (in front of camera, facing it)
    t = -2.0 / (d @ n_true)
    depth = np.where(t > 0, t, 0).astype(np.float32)
    depth[20:25, 30:35] = 0  # missing depth is tolerated
    n = estimate_normals(depth, cam)
    ok = np.linalg.norm(n, axis=-1) > 0
    assert ok.mean() > 0.9 and not ok[22, 32]
    cosang = n[ok] @ n_true
    assert np.degrees(np.arccos(np.clip(cosang, -1, 1))).max() < 1.0


def test_scaled_camera_and_validation():
    small = NYU_CAMERA.scaled(0.25)
    assert small.shape == (120, 160) and small.fx == pytest.approx(NYU_CAMERA.fx / 4)
    with pytest.raises(ValueError, match="depth must be"):
        backproject(np.zeros((3, 4, 2), np.float32), Camera(4, 3, 3, 3, 1.5, 1))
    with pytest.raises(ValueError, match="focal"):
        Camera(4, 3, -1, 3, 1, 1)
