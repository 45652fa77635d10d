"""Fitting casts only the pixels that can change a result; the results are the same floats."""

import numpy as np
import trimesh

from scenelib import fitting
from scenelib.fitting import (FitConfig, ObjectCaster, _cost, _icp_model_points, _model_costs, _model_points,
                              _prepare_region, pose_to_camera)

from ._objects_scene import CAM, planted_scene

R_ROOM = np.diag([1.0, -1.0, -1.0])


def _plain_rays(P, cam, win):
    """The object-frame rays of a window as first written: broadcast rows + columns in float64, one cast."""
    A = np.linalg.inv(P[:3, :3])
    r0, r1, c0, c1 = win
    x = (np.arange(c0, c1, dtype=np.float64) - cam.cx) / cam.fx
    y = (np.arange(r0, r1, dtype=np.float64) - cam.cy) / cam.fy
    ray = np.empty((r1 - r0, c1 - c0, 6), np.float32)
    ray[..., :3] = -(A @ P[:3, 3])
    np.add((y[:, None] * A[:, 1])[:, None, :], (x[:, None] * A[:, 0] + A[:, 2])[None, :, :], out=ray[..., 3:],
           casting="same_kind")
    return ray.reshape(-1, 6)


class _Maps:
    """A keep rule of fixed per-window maps."""

    def __init__(self, masks):
        self.masks = masks

    def window(self, k, w):
        return self.masks[k]


def test_pixel_rays_equal_the_plain_formula_for_kept_pixels_and_rules():
    box = trimesh.creation.box([0.6, 0.4, 0.5])
    oc = ObjectCaster(box.vertices, box.faces)
    rng = np.random.default_rng(3)
    poses = [pose_to_camera(R_ROOM, s, th, c) for s, th, c in
             ((1.0, 0.0, [0.0, -0.2, -2.5]), (1.3, 45.0, [0.3, 0.1, -3.0]), (0.7, -30.0, [-0.4, 0.0, -1.5]))]
    P = np.asarray(poses)
    wins = [(10, 70, 5, 150), (0, 1, 0, 160), (40, 90, 30, 31)]
    sizes = [(w[1] - w[0]) * (w[3] - w[2]) for w in wins]
    masks = [rng.random((w[1] - w[0], w[3] - w[2])) < 0.6 for w in wins]
    want = [_plain_rays(p, CAM, w) for p, w in zip(P, wins)]
    Ainv = np.linalg.inv(P[:, :3, :3])
    # every pixel
    ray, k, r, c, idx = oc._pixel_rays(P, Ainv, CAM, wins, sizes, sum(sizes), None)
    np.testing.assert_array_equal(ray, np.concatenate(want))          # the same float32 rays
    assert idx is None
    rows = np.concatenate([np.repeat(np.arange(w[0], w[1]), w[3] - w[2]) for w in wins])
    cols = np.concatenate([np.tile(np.arange(w[2], w[3]), w[1] - w[0]) for w in wins])
    np.testing.assert_array_equal(r, rows)
    np.testing.assert_array_equal(c, cols)
    # kept pixels given by a rule of per-window maps (as the cost and ICP rules give them)
    rule = _Maps(masks)
    sel = np.concatenate([m.ravel() for m in masks])
    ray_m, k_m, r_m, c_m, idx_m = oc._pixel_rays(P, Ainv, CAM, wins, sizes, sum(sizes), rule)
    np.testing.assert_array_equal(ray_m, np.concatenate(want)[sel])
    np.testing.assert_array_equal(idx_m, np.flatnonzero(sel))
    np.testing.assert_array_equal(k_m, np.repeat(np.arange(len(wins)), [m.sum() for m in masks]))
    np.testing.assert_array_equal(r_m, rows[sel])
    np.testing.assert_array_equal(c_m, cols[sel])
    # cast: the kept pixels have the depth of the full cast
    full = oc.cast_flat(poses, CAM, wins)
    assert (full[sel] > 0).sum() > 150
    kk, rr, cc, d = oc.cast_pixels(poses, CAM, wins, rule)
    np.testing.assert_array_equal(d, full[sel])
    np.testing.assert_array_equal(rr, rows[sel])

def _occluded_region():
    """The planted chair's region, with observed depth in front of the model (an occluder) on part of the
    window outside the region, missing depth on another part, the room behind it elsewhere."""
    scene, r, (v, f, ext), centre = planted_scene(theta=90.0)
    mask = r.instance == 7
    depth = r.depth.astype(np.float64).copy()
    rows, cols = np.nonzero(mask)
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    outside = ~mask
    band = np.zeros_like(mask)
    band[r0:r1, max(c0 - 12, 0):c0 + 6] = True
    depth[band & outside] = 0.8                 # an occluder well in front of the chair
    hole = np.zeros_like(mask)
    hole[max(r0 - 8, 0):r0 + 4, c0:c1] = True
    depth[hole & outside] = 0.0                 # no observed depth
    return scene, depth, mask, (v, f)


def _perturbed(pose, moves):
    """Copies of ``pose`` moved by (dx, dz) metres in the camera frame and scaled by s."""
    out = []
    for dx, dz, s in moves:
        p = pose.copy()
        p[:3, :3] *= s
        p[0, 3] += dx
        p[2, 3] += dz
        out.append(p)
    return out


def test_culled_fitting_costs_equal_full_window_costs_with_occluders_and_holes():
    scene, depth, mask, (v, f) = _occluded_region()
    cfg = FitConfig()
    rd = _prepare_region(depth, CAM, mask, scene.room_from_camera, cfg)
    oc = ObjectCaster(v, f)
    truth = scene.objects[0].object_to_camera
    poses = [truth] + _perturbed(truth, ((0.15, 0.0, 1.0), (-0.3, 0.2, 1.2), (0.0, -0.4, 0.7), (0.0, 1.2, 1.35),
                                          (40.0, 0.0, 1.0)))
    fitting.RAY_COUNTS.clear()
    got = _model_costs(oc, poses, rd, cfg)
    cast = fitting.RAY_COUNTS["cost"]
    want = [_cost(oc, p, rd, cfg)[0] for p in poses]     # the whole region ∪ model window, every pixel
    assert got == want                                   # the same floats
    wins = oc.windows_of(poses, rd.cam)
    assert 0 < cast < sum((w[1] - w[0]) * (w[3] - w[2]) for w in wins if w is not None)
    assert got[0] < min(got[1:])


def test_culled_icp_points_equal_points_of_full_window_renders():
    scene, depth, mask, (v, f) = _occluded_region()
    cfg = FitConfig(max_points=50, icp_oversample=1.0)
    rd = _prepare_region(depth, CAM, mask, scene.room_from_camera, cfg)
    oc = ObjectCaster(v, f)
    truth = scene.objects[0].object_to_camera
    poses = _perturbed(truth, ((0.0, 0.0, 1.0), (0.2, -0.3, 1.1), (-0.2, 0.5, 0.8)))
    fitting.RAY_COUNTS.clear()
    got = _icp_model_points(oc, poses, rd, cfg, depth.astype(np.float32), CAM, mask)
    cast = fitting.RAY_COUNTS["icp"]
    wins = oc.windows_of(poses, rd.icp_cam)
    full = oc.cast_many(poses, rd.icp_cam, wins)
    assert cast < sum(d.size for d in full)              # some pixels were not cast
    for g, d, w in zip(got, full, wins):
        want = _model_points(d, w, rd.icp_rays, cfg.max_points, rd.icp_depth, rd.icp_mask, cfg.occlusion_tol)
        assert len(want) > 10
        np.testing.assert_array_equal(g, want)


def test_compiled_rules_keep_the_pixels_of_their_maps():
    scene, depth, mask, (v, f) = _occluded_region()
    cfg = FitConfig()
    rd = _prepare_region(depth, CAM, mask, scene.room_from_camera, cfg)
    oc = ObjectCaster(v, f)
    poses = _perturbed(scene.objects[0].object_to_camera, ((0.0, 0.0, 1.0), (0.2, -0.3, 1.1), (-0.1, 0.9, 0.8)))
    P = np.asarray(poses)
    Ainv = np.linalg.inv(P[:, :3, :3])
    for cam, rule in ((rd.cam, fitting._CostPixels(np.array([1.5, 2.0, 3.2]), rd)),
                      (rd.icp_cam, fitting._IcpPixels(np.array([1.5, 2.0, 3.2]), rd.icp_depth, rd.icp_mask, 0.05))):
        wins = oc.windows_of(poses, cam)
        sizes = [(w[1] - w[0]) * (w[3] - w[2]) for w in wins]
        got = oc._pixel_rays(P, Ainv, cam, wins, sizes, sum(sizes), rule)             # evaluated compiled
        want = oc._pixel_rays(P, Ainv, cam, wins, sizes, sum(sizes), _Maps([rule.window(k, w)
                                                                           for k, w in enumerate(wins)]))
        kept = [m.sum() for m in _Maps([rule.window(k, w) for k, w in enumerate(wins)]).masks]
        assert 0 < sum(kept) < sum(sizes)                  # the rule drops some pixels, keeps others
        for g, w_ in zip(got, want):
            np.testing.assert_array_equal(g, w_)
