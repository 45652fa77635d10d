"""The batched fitting machinery equals its one-hypothesis-at-a-time reference."""

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from scenelib.fitting import FitConfig, ObjectCaster, _icp_translation_batch, _prepare_region, pose_to_camera

from ._objects_scene import CAM, planted_scene


def test_cast_many_equals_single_casts():
    box = trimesh.creation.box([0.6, 0.4, 0.5])
    oc = ObjectCaster(box.vertices, box.faces)
    R = np.diag([1.0, -1.0, -1.0])
    poses = [pose_to_camera(R, s, th, [x, -0.2, -2.5]) for s, th, x in ((1.0, 0, 0.0), (1.2, 45, 0.3), (0.8, 90, -0.4))]
    wins = [(10, 90, 20, 140), (0, 120, 0, 160), (40, 60, 50, 70)]
    many = oc.cast_many(poses, CAM, wins)
    for p, w, m in zip(poses, wins, many):
        ref = oc.cast(p, CAM, w)
        assert m.shape == ref.shape
        # float32 rays: the same hits but for (at most) a grazing pixel, the same depths
        assert np.count_nonzero((m > 0) != (ref > 0)) <= 2
        both = (m > 0) & (ref > 0)
        np.testing.assert_allclose(m[both], ref[both], rtol=1e-5)
    assert any((m > 0).any() for m in many)


def _reference_icp(model_pts: np.ndarray, region_pts: np.ndarray, cfg) -> np.ndarray:
    """Translation ICP of one hypothesis with k-d trees: both directions, adaptive trimming."""
    t = np.zeros(3)
    if len(model_pts) < 3:
        return t
    rtree, mtree = cKDTree(region_pts), cKDTree(model_pts)
    for _ in range(cfg.icp_iterations):
        d1, i1 = rtree.query(model_pts + t, distance_upper_bound=cfg.icp_max_dist)
        ok1 = np.isfinite(d1)
        d2, i2 = mtree.query(region_pts - t, distance_upper_bound=cfg.icp_max_dist)
        ok2 = np.isfinite(d2)
        if ok1.sum() + ok2.sum() < 3:
            break
        res = []
        for dd, ok, rr in ((d1, ok1, lambda: region_pts[i1[ok1]] - (model_pts[ok1] + t)),
                           (d2, ok2, lambda: region_pts[ok2] - (model_pts[i2[ok2]] + t))):
            if ok.any():
                res.append(rr()[dd[ok] <= max(2.5 * np.median(dd[ok]), 0.02)])
        step = np.concatenate(res).mean(0)
        t = t + step
        if np.linalg.norm(step) < cfg.icp_tol:
            break
    return t


def test_batched_icp_equals_reference_icp():
    scene, r, (v, f, ext), centre = planted_scene(theta=90.0)
    mask = r.instance == 7
    cfg = FitConfig()
    rd = _prepare_region(r.depth.astype(np.float64), CAM, mask, scene.room_from_camera, cfg)
    rng = np.random.default_rng(1)
    # model points: the region's own points shifted by known offsets, subsampled, plus one degenerate set
    base = rd.pts_cam
    offsets = [np.array([0.05, 0.0, -0.04]), np.array([-0.1, 0.02, 0.08]), np.zeros(3), np.array([0.2, 0, 0])]
    sets = [base[rng.choice(len(base), 4 * len(base) // 5, replace=False)] + o for o in offsets] + [base[:2]]
    batch = _icp_translation_batch(sets, rd, cfg)
    for s, t in zip(sets, batch):
        np.testing.assert_allclose(t, _reference_icp(s, rd.pts_cam, cfg), atol=1e-5)
    # shifted copies of the region's points are pulled back (most of the way) by ICP
    for o, t in zip(offsets[:3], batch[:3]):
        assert np.linalg.norm(o + t) < 0.5 * max(np.linalg.norm(o), 0.01)
    np.testing.assert_array_equal(batch[4], 0)   # < 3 points: no translation
