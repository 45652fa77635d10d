"""The batched fitting machinery equals its one-hypothesis-at-a-time reference."""

import numpy as np
import trimesh

from scenelib.fitting import (FitConfig, ObjectCaster, _icp_translation, _icp_translation_batch,
                              _prepare_region, pose_to_camera)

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
        np.testing.assert_allclose(t, _icp_translation(s, rd, cfg), atol=1e-5)
    # shifted copies of the region's points are pulled back (most of the way) by ICP
    for o, t in zip(offsets[:3], batch[:3]):
        assert np.linalg.norm(o + t) < 0.5 * max(np.linalg.norm(o), 0.01)
    np.testing.assert_array_equal(batch[4], 0)   # < 3 points: no translation
