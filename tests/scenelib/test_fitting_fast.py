"""The fast paths of fitting equal the plain formulas they replace (bit for bit; the compiled ICP to rounding)."""

from types import SimpleNamespace

import numpy as np
import trimesh

from scenelib.fitting import (FitConfig, ObjectCaster, _cost, _icp_translation_batch, _model_costs,
                              _model_points, _prepare_region, pose_to_camera)

from ._objects_scene import CAM, planted_scene

R_ROOM = np.diag([1.0, -1.0, -1.0])


def _window_reference(vertices, pose, camera):
    """The projection window as one pose at a time: project every vertex, floor / ceil its bounds."""
    p = vertices @ pose[:3, :3].T + pose[:3, 3]
    if (p[:, 2] <= 1e-3).all():
        return None
    if (p[:, 2] <= 1e-3).any():
        return (0, camera.height, 0, camera.width)
    uv = camera.project(p)
    c0, r0 = np.floor(uv.min(0)).astype(int)
    c1, r1 = np.ceil(uv.max(0)).astype(int) + 1
    r0, r1, c0, c1 = max(r0, 0), min(r1, camera.height), max(c0, 0), min(c1, camera.width)
    return None if r0 >= r1 or c0 >= c1 else (r0, r1, c0, c1)


def _poses():
    # in view, rotated / scaled, half off the image, straddling the camera plane, behind the camera
    return [pose_to_camera(R_ROOM, s, th, c) for s, th, c in
            ((1.0, 0.0, [0.0, -0.2, -2.5]), (1.3, 45.0, [0.3, 0.1, -3.0]), (0.8, 90.0, [-1.6, -0.2, -2.0]),
             (1.0, 30.0, [0.0, 0.0, -0.1]), (1.0, 0.0, [0.0, 0.0, 3.0]), (1.0, 0.0, [9.0, 0.0, -2.0]))]


def test_windows_of_equals_per_pose_projection():
    box = trimesh.creation.box([0.6, 0.4, 0.5])
    oc = ObjectCaster(box.vertices, box.faces)
    poses = _poses()
    want = [_window_reference(oc.vertices, p, CAM) for p in poses]
    got = oc.windows_of(poses, CAM)
    assert [oc.window_of(p, CAM) for p in poses] == got
    assert want[3] == (0, CAM.height, 0, CAM.width) and want[4] is None and want[5] is None
    # straddling the camera plane: the part in front is projected (hits are checked below)
    assert [g for k, g in enumerate(got) if k != 3] == [w for k, w in enumerate(want) if k != 3]
    want = got
    # every hit of a full-image cast lies inside the window
    for p, w in zip(poses, want):
        d = oc.cast(p, CAM)
        inside = np.zeros(d.shape, bool)
        if w is not None:
            inside[w[0]:w[1], w[2]:w[3]] = True
        assert not (d[~inside] > 0).any()


def test_cast_flat_sub_windows_are_crops_of_cast_many():
    box = trimesh.creation.box([0.6, 0.4, 0.5])
    oc = ObjectCaster(box.vertices, box.faces)
    poses = _poses()[:3]
    wins = [(10, 110, 5, 150), (0, 120, 0, 160), (40, 90, 30, 100)]
    subs = [oc.window_of(poses[0], CAM), (60, 61, 0, 160), (40, 90, 30, 100)]
    assert all(s[0] >= w[0] and s[1] <= w[1] and s[2] >= w[2] and s[3] <= w[3] for s, w in zip(subs, wins))
    rays = CAM.rays()
    full = oc.cast_many(poses, CAM, wins, rays=rays)
    flat = oc.cast_flat(poses, CAM, wins, rays, sub=subs)
    start = 0
    for f, w, s in zip(full, wins, subs):
        h, wd = s[1] - s[0], s[3] - s[2]
        np.testing.assert_array_equal(flat[start:start + h * wd].reshape(h, wd),
                                      f[s[0] - w[0]:s[1] - w[0], s[2] - w[2]:s[3] - w[2]])
        start += h * wd
    assert start == len(flat) and (flat > 0).any()


def test_model_costs_equal_region_union_model_costs():
    scene, r, (v, f, ext), centre = planted_scene(theta=90.0)
    mask = r.instance == 7
    rd = _prepare_region(r.depth.astype(np.float64), CAM, mask, scene.room_from_camera, FitConfig())
    oc = ObjectCaster(v, f)
    truth = scene.objects[0].object_to_camera
    poses = [truth]
    for dx, s in ((0.1, 1.0), (-0.3, 1.2), (0.0, 0.7), (40.0, 1.0)):   # the last one is off the image
        p = truth.copy()
        p[:3, :3] *= s
        p[0, 3] += dx
        poses.append(p)
    got = _model_costs(oc, poses, rd, FitConfig())
    want = [_cost(oc, p, rd, FitConfig())[0] for p in poses]
    assert got == want                     # the same floats, not merely close
    assert got[0] < min(got[1:])
    assert got[-1] == FitConfig().c_missing * rd.n_mask * rd.unit


def test_model_points_equal_backprojecting_every_hit():
    scene, r, (v, f, ext), centre = planted_scene(theta=90.0)
    rays = CAM.rays()
    win = (20, 100, 30, 130)
    d = r.depth[win[0]:win[1], win[2]:win[3]]
    region = r.instance == 7
    observed = np.where(region, r.depth, r.depth * 0.9).astype(np.float32)   # everything else is in front
    hit = (d > 0) & (region[win[0]:win[1], win[2]:win[3]] | (d <= observed[win[0]:win[1], win[2]:win[3]] * 1.05))
    every = (rays[win[0]:win[1], win[2]:win[3]] * d[..., None])[hit].astype(np.float64)
    want = every[np.linspace(0, len(every) - 1, 50).astype(int)]
    got = _model_points(d, win, rays, 50, observed, region, 0.05)
    assert len(every) > 50
    np.testing.assert_array_equal(got, want)


def _icp_reference(pts, R, cfg, fix, up):
    """Translation ICP of one hypothesis written plainly: full float64 distance matrix, numpy arg-min and
    median, boolean masks."""
    t = np.zeros(3)
    if len(pts) < 3:
        return t
    for _ in range(cfg.icp_iterations):
        Q = pts + t
        D2 = ((Q[:, None, :] - R[None, :, :]) ** 2).sum(2)
        j1, i2 = np.argmin(D2, axis=1), np.argmin(D2, axis=0)
        d1, d2 = np.sqrt(D2.min(1)), np.sqrt(D2.min(0))
        ok1, ok2 = d1 < cfg.icp_max_dist, d2 < cfg.icp_max_dist
        if ok1.sum() + ok2.sum() < 3:
            break
        k1 = ok1 & (d1 <= max(2.5 * (np.median(d1[ok1]) if ok1.any() else np.inf), 0.02))
        k2 = ok2 & (d2 <= max(2.5 * (np.median(d2[ok2]) if ok2.any() else np.inf), 0.02))
        res = np.concatenate([(R[j1] - Q)[k1], (R - Q[i2])[k2]])
        step = res.sum(0) / max(len(res), 1)
        if fix:
            step = step - (step @ up) * up
        t = t + step
        if np.linalg.norm(step) < cfg.icp_tol:
            break
    return t


def test_batched_icp_equals_plain_formula_with_coincident_points():
    rng = np.random.default_rng(3)
    cfg = FitConfig()
    R = rng.normal(size=(60, 3)) * 0.3 + [0.2, 0.5, 3.0]
    R[30:40] = R[20:30]                       # duplicated region points: equal distances (first index wins)
    A, N = 12, 50
    P = R[rng.integers(0, len(R), size=(A, N))]                # model points ON region points ...
    P = P + rng.normal(size=(A, 1, 3)) * 0.05 * (np.arange(A) % 3 != 0)[:, None, None]   # ... some shifted
    valid = rng.random((A, N)) > 0.1
    valid[1, 2:] = False                      # fewer than 3 points
    fix = np.arange(A) % 2 == 0
    rd = SimpleNamespace(pts_cam=R, R=np.diag([1.0, -1.0, -1.0]))
    up = rd.R[1]
    pts = [P[h][valid[h]] for h in range(A)]
    got = _icp_translation_batch(pts, rd, cfg, fix)
    want = np.array([_icp_reference(p, R, cfg, f, up) for p, f in zip(pts, fix)])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert np.abs(got).max() > 0.01 and np.all(got[1] == 0)
    assert np.abs(got[fix] @ up).max() < 1e-12      # resting hypotheses move horizontally only
