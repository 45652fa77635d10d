"""The staged FittingCost (lattice casts, lower-bound culling) and the hull windows
give what the exhaustive evaluation gives."""

import numpy as np
import pytest
import trimesh

from scenelib import fitting
from scenelib.fitting import (FitConfig, ObjectCaster, _extreme_points, _model_costs, _model_costs_culled,
                              _prepare_region, fit_models, pose_to_camera)

from ._objects_scene import CAM, planted_scene

R_ROOM = np.diag([1.0, -1.0, -1.0])


def _jittered(truth, rng, n):
    poses = [truth]
    for _ in range(n - 1):
        p = truth.copy()
        p[:3, :3] *= rng.uniform(0.7, 1.35)
        p[:3, 3] += rng.normal(0, 0.15, 3)
        poses.append(p)
    return poses


def test_cast_lattices_equal_per_pose_full_window_casts():
    box = trimesh.creation.box([0.6, 0.4, 0.5])
    oc = ObjectCaster(box.vertices, box.faces)
    poses = [pose_to_camera(R_ROOM, s, th, c) for s, th, c in
             ((1.0, 0.0, [0.0, -0.2, -2.5]), (1.3, 45.0, [0.3, 0.1, -3.0]), (0.8, 90.0, [-1.0, -0.2, -2.0]))]
    wins = [(10, 110, 5, 150), (3, 64, 17, 99), (40, 91, 30, 101)]
    full = [oc.cast_flat([p], CAM, [w]).reshape(w[1] - w[0], w[3] - w[2]) for p, w in zip(poses, wins)]
    # every (row, column) offset of a 2-step lattice, and a 1-step one, of all poses in one call
    lat, want = [], []
    for k, w in enumerate(wins):
        for pr, pc in ((0, 0), (1, 1), (0, 1), (1, 0)):
            sub = full[k][pr::2, pc::2]
            lat.append((k, (w[0] + pr, sub.shape[0], w[2] + pc, sub.shape[1], 2)))
            want.append(sub.ravel())
        lat.append((k, (w[0], w[1] - w[0], w[2], w[3] - w[2], 1)))
        want.append(full[k].ravel())
    d = oc.cast_lattices([poses[k] for k, _ in lat], CAM, np.array([l for _, l in lat]))
    np.testing.assert_array_equal(d, np.concatenate(want))          # the same floats, ray by ray
    assert (d > 0).sum() > 1000
    # and the plain one-pose cast (float32 camera rays, transformed in float64) to float32 rounding
    for k, p in enumerate(poses):
        np.testing.assert_allclose(full[k], oc.cast(p, CAM, wins[k]), rtol=1e-6, atol=0)


@pytest.mark.parametrize("theta", [0.0, 90.0])
def test_culled_costs_keep_the_exhaustive_minimum_and_pose(theta):
    scene, r, (v, f, ext), centre = planted_scene(theta=theta)
    mask = r.instance == 7
    cfg = FitConfig()
    rd = _prepare_region(r.depth.astype(np.float64), CAM, mask, scene.room_from_camera, cfg)
    oc = ObjectCaster(v, f)
    rng = np.random.default_rng(int(theta))
    poses = _jittered(scene.objects[0].object_to_camera, rng, 40)
    poses.append(poses[3].copy())           # an exact tie: the first of the two must win, as exhaustively
    far = poses[0].copy()
    far[0, 3] += 40.0                       # out of view
    poses.append(far)
    full = _model_costs(oc, poses, rd, cfg)
    fitting.POSE_COUNTS.clear()
    got = _model_costs_culled(oc, poses, rd, cfg)
    assert sum(v for (t, k), v in fitting.POSE_COUNTS.items() if k.startswith("dropped")) > 0
    fin = [h for h, c in enumerate(got) if np.isfinite(c)]
    assert all(got[h] == full[h] for h in fin)                         # completed poses: the same floats
    assert all(full[h] > min(full) for h in range(len(poses)) if h not in fin)
    assert int(np.argmin(got)) == int(np.argmin(full)) and min(got) == min(full)
    assert got[-1] == full[-1]                                         # no window: every region pixel missing


def test_culled_costs_with_a_bound_keep_a_minimum_below_it():
    scene, r, (v, f, ext), centre = planted_scene(theta=90.0)
    mask = r.instance == 7
    cfg = FitConfig()
    rd = _prepare_region(r.depth.astype(np.float64), CAM, mask, scene.room_from_camera, cfg)
    oc = ObjectCaster(v, f)
    poses = _jittered(scene.objects[0].object_to_camera, np.random.default_rng(5), 20)
    full = np.array(_model_costs(oc, poses, rd, cfg))
    for bound in (float(np.sort(full)[5]), float(full.min())):
        got = np.array(_model_costs_culled(oc, poses, rd, cfg, bound))
        assert got.min() == full.min() and int(np.argmin(got)) == int(np.argmin(full))
        fin = np.isfinite(got)
        np.testing.assert_array_equal(got[fin], full[fin])
    # a bound below every cost: every pose is dropped or costs more than the bound
    none = np.array(_model_costs_culled(oc, poses, rd, cfg, float(full.min()) / 10))
    assert np.all(~np.isfinite(none) | (none == full))
    assert not np.isfinite(none).all()


def test_fit_models_equals_exhaustive_cost_evaluation(monkeypatch):
    scene, r, (v, f, ext), centre = planted_scene(theta=45.0, scale=1.1)
    mask = r.instance == 7

    class Ex:
        def __init__(self, i, s):
            self.id, self.vertices, self.faces, self.extents = f"e{i}", v * s, f, ext * s

    cands = [Ex(i, s) for i, s in enumerate((1.0, 0.8, 1.3, 0.6, 1.6))]
    args = (r.depth.astype(np.float32), CAM, mask, cands, FitConfig(keep=2, cull=True))
    kw = dict(room_from_camera=scene.room_from_camera, floor_y=-1.3)
    got = fit_models(*args, **kw)

    def exhaustive(caster, poses, rd, cfg, bound=float("inf"), *, tag="cost"):
        return _model_costs(caster, poses, rd, cfg)

    monkeypatch.setattr(fitting, "_model_costs_culled", exhaustive)
    want = fit_models(*args, **kw)
    assert len(got) == len(want) == 2
    for a, b in zip(got, want):
        assert (a.exemplar_id, a.cost, a.init_cost, a.scale, a.rotation) == \
            (b.exemplar_id, b.cost, b.init_cost, b.scale, b.rotation)
        np.testing.assert_array_equal(a.object_to_camera, b.object_to_camera)


def test_extreme_points_give_the_windows_of_every_vertex():
    rng = np.random.default_rng(0)
    v = np.vstack([rng.normal(0, 0.3, (300, 3)), trimesh.creation.icosphere(2, 0.5).vertices])
    f = np.zeros((1, 3), int)
    oc = ObjectCaster(v, f)
    assert len(oc._extreme) < len(v)
    poses = [pose_to_camera(R_ROOM, s, th, [x, y, z]) for s in (0.7, 1.2) for th in (-90, -30, 0, 60)
             for x, y, z in ((0.0, 0.0, -2.5), (1.5, -0.5, -1.2), (0.0, 0.0, -0.2), (0.0, 0.0, 3.0))]
    full = ObjectCaster.__new__(ObjectCaster)
    full.vertices, full._extreme = oc.vertices, oc.vertices
    assert oc.windows_of(poses, CAM) == full.windows_of(poses, CAM)
    # flat and tiny vertex sets keep every vertex
    flat = np.c_[rng.normal(size=(20, 2)), np.zeros(20)]
    assert len(_extreme_points(flat)) == 20 and len(_extreme_points(v[:5])) == 5


def test_windows_of_poses_straddling_the_camera_plane_hold_every_hit():
    box = trimesh.creation.box([1.2, 0.8, 1.0])
    oc = ObjectCaster(box.vertices, box.faces)
    rng = np.random.default_rng(2)
    poses, smaller = [], 0
    while len(poses) < 25:
        p = pose_to_camera(R_ROOM, rng.uniform(0.6, 2.0), rng.uniform(-90, 90),
                           [rng.uniform(-1.5, 1.5), rng.uniform(-0.8, 0.8), rng.uniform(-0.6, 0.3)])
        z = box.vertices @ p[:3, :3].T[:, 2] + p[2, 3]
        if (z <= 1e-3).any() and (z > 1e-3).any():
            poses.append(p)
    for p, w in zip(poses, oc.windows_of(poses, CAM)):
        d = oc.cast(p, CAM)
        inside = np.zeros(d.shape, bool)
        if w is not None:
            inside[w[0]:w[1], w[2]:w[3]] = True
            smaller += (w[1] - w[0]) * (w[3] - w[2]) < CAM.width * CAM.height
        assert not (d[~inside] > 0).any()
    assert smaller >= 5                     # the cut leaves much of the image out for many of them
