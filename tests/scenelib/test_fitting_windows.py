"""Model windows: the convex-hull points give every vertex's window, and a pose straddling the
camera plane is cut there, holding every pixel the mesh is hit at."""

import numpy as np
import trimesh

from scenelib.fitting import ObjectCaster, _extreme_points, pose_to_camera

from ._objects_scene import CAM

R_ROOM = np.diag([1.0, -1.0, -1.0])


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
