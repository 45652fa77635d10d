"""The grid ICP's model points are rendered on adapts to the region: few rays per pose, enough points."""

import numpy as np
import pytest
import trimesh

from scenelib.camera import Camera
from scenelib.fitting import FitConfig, ObjectCaster, _prepare_region, fit_models, icp_stride, pose_to_camera
from scenelib.retrieval import Exemplar

CAM640 = Camera(640, 480, 525.0, 525.0, 319.5, 239.5)
R_ROOM = np.diag([1.0, -1.0, -1.0])   # camera looking along room -z, y up


def test_icp_stride_is_the_coarsest_grid_keeping_oversample_times_max_points():
    assert icp_stride(225, 100) == 1            # small region: full resolution (the floor)
    assert icp_stride(0, 100) == 1
    assert icp_stride(399, 100) == 1 and icp_stride(1600, 100) == 2
    for n in (5_000, 60_000, 150_000, 307_200):
        s = icp_stride(n, 100, 4.0)
        assert n / s ** 2 >= 400 > n / (s + 1) ** 2
    assert icp_stride(60_000, 100) == 12
    assert icp_stride(60_000, 100, 8.0) == 8
    with pytest.raises(ValueError, match="max_points"):
        icp_stride(1000, 0)


def _box_scene(extents, centre, theta=20.0):
    mesh = trimesh.creation.box(extents=extents)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    pose = pose_to_camera(R_ROOM, 1.0, theta, centre)
    depth = ObjectCaster(v, f).cast(pose, CAM640).astype(np.float64)
    return v, f, depth


def test_large_region_gets_a_coarser_icp_grid_than_the_cost_grid_and_small_one_full_resolution():
    cfg = FitConfig()
    v, f, depth = _box_scene((1.6, 1.2, 0.6), [0.0, 0.0, -1.6])
    big = depth > 0
    assert big.sum() > 100_000
    rd = _prepare_region(depth, CAM640, big, R_ROOM, cfg)
    s_cost = CAM640.width // rd.cam.width
    s_icp = icp_stride(int(big.sum()), cfg.max_points, cfg.icp_oversample)
    assert s_icp > 2 * s_cost                   # coarser than the old cap of twice the cost grid
    assert rd.icp_cam.width == len(range(s_icp // 2, 640, s_icp))
    assert rd.icp_mask.sum() >= cfg.icp_oversample * cfg.max_points   # enough region pixels for ICP
    assert rd.icp_mask.sum() <= 2 * cfg.icp_oversample * cfg.max_points
    _, _, far = _box_scene((0.12, 0.12, 0.12), [0.0, 0.0, -5.0])
    small = far > 0
    assert 10 < small.sum() < cfg.icp_oversample * cfg.max_points
    rd = _prepare_region(far, CAM640, small, R_ROOM, cfg)
    assert rd.icp_cam == CAM640                 # the finest grid: every pixel
    assert rd.icp_mask.sum() == small.sum()


def test_rays_per_pose_on_the_icp_grid_are_bounded_and_the_fit_is_kept(monkeypatch):
    cfg = FitConfig(keep=1, support=False)
    v, f, depth = _box_scene((1.6, 1.2, 0.6), [0.0, 0.0, -1.6], theta=45.0)
    mask = depth > 0
    rd = _prepare_region(depth, CAM640, mask, R_ROOM, cfg)
    per_pose = []
    orig = ObjectCaster.cast_pixels

    def spy(self, poses, camera, windows, keep=None, **kw):
        if camera == rd.icp_cam and kw.get("tag") == "icp":
            per_pose.extend((w[1] - w[0]) * (w[3] - w[2]) for w in windows)
        return orig(self, poses, camera, windows, keep, **kw)

    monkeypatch.setattr(ObjectCaster, "cast_pixels", spy)
    ex = Exemplar("lib/0", "box", v, f, np.array([1.6, 1.2, 0.6]), np.zeros(1))
    fits = fit_models(depth, CAM640, mask, [ex], cfg, room_from_camera=R_ROOM, region=1)
    assert len(per_pose) == len(cfg.scales) * len(cfg.rotations_deg)
    # scales up to 1.35 and rotations widen the window; still a small multiple of the points ICP uses
    assert max(per_pose) <= 16 * cfg.max_points
    # every pose's render offers ICP more hits than it keeps
    assert min(per_pose) >= cfg.max_points
    assert len(fits) == 1 and fits[0].cost < 0.3 * fits[0].init_cost


def test_cast_flat_float64_row_column_directions_match_float32_rays_and_crop_exactly():
    box = trimesh.creation.box(extents=[0.6, 0.4, 0.5])
    oc = ObjectCaster(box.vertices, box.faces)
    cam = Camera(160, 120, 130.0, 130.0, 79.5, 59.5)
    poses = [pose_to_camera(R_ROOM, s, th, [x, -0.2, -2.5]) for s, th, x in ((1.0, 0, 0.0), (1.3, 45, 0.3))]
    wins = [(10, 110, 5, 150), (0, 120, 0, 160)]
    subs = [oc.window_of(poses[0], cam), (50, 80, 40, 120)]
    ref = oc.cast_flat(poses, cam, wins, cam.rays())        # float32 rays cropped and transformed
    got = oc.cast_flat(poses, cam, wins)                    # float64 per row / column
    assert np.count_nonzero((got > 0) != (ref > 0)) <= 2     # a grazing pixel at most
    both = (got > 0) & (ref > 0)
    assert both.sum() > 1000
    np.testing.assert_allclose(got[both], ref[both], rtol=1e-5)
    flat = oc.cast_flat(poses, cam, wins, sub=subs)
    start = 0
    full = oc.cast_many(poses, cam, wins)
    for f, w, s in zip(full, wins, subs):
        h, wd = s[1] - s[0], s[3] - s[2]
        np.testing.assert_array_equal(flat[start:start + h * wd].reshape(h, wd),
                                      f[s[0] - w[0]:s[1] - w[0], s[2] - w[2]:s[3] - w[2]])
        start += h * wd
    assert start == len(flat)


def test_poses_with_huge_windows_are_rendered_for_icp_on_a_coarser_grid():
    from scenelib import fitting
    from scenelib.fitting import _icp_model_points, _model_points

    cfg = FitConfig()
    v, f, far = _box_scene((0.12, 0.12, 0.12), [0.0, 0.0, -5.0])
    small = far > 0
    rd = _prepare_region(far, CAM640, small, R_ROOM, cfg)
    assert rd.icp_cam == CAM640 and rd.icp_stride == 1           # a small region: full resolution
    big = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    oc = ObjectCaster(big.vertices, big.faces)
    near = pose_to_camera(R_ROOM, 1.0, 20.0, [0.0, 0.0, -1.2])   # fills most of the image
    at_region = pose_to_camera(R_ROOM, 0.12, 20.0, [0.0, 0.0, -5.0])
    wins = oc.windows_of([near, at_region], CAM640)
    area = [(w[1] - w[0]) * (w[3] - w[2]) for w in wins]
    cap = cfg.icp_max_window * cfg.max_points
    assert area[0] > 50 * cap and area[1] <= cap
    fitting.RAY_COUNTS.clear()
    pts = _icp_model_points(oc, [near, at_region], rd, cfg, far.astype(np.float32), CAM640, small)
    assert fitting.RAY_COUNTS["icp"] <= 2 * cap + area[1]          # not the ~200 k rays of the full window
    assert len(pts[0]) == cfg.max_points
    # the small window is rendered as before, at the region's grid
    d = oc.cast_flat([at_region], CAM640, [wins[1]]).reshape(wins[1][1] - wins[1][0], wins[1][3] - wins[1][2])
    want = _model_points(d, wins[1], rd.icp_rays, cfg.max_points, rd.icp_depth, rd.icp_mask, cfg.occlusion_tol)
    np.testing.assert_array_equal(pts[1], want)
