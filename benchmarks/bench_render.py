"""Render time of a 30-object scene at 640×480 and 160×120.

    python benchmarks/bench_render.py [--workspace WS] [--repeat 20]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, run_id, write_timing  # noqa: E402

from scenelib.camera import NYU_CAMERA
from scenelib.render import MeshSet, render
from scenelib.scene import LayoutSurface, SceneModel, SceneObject


def thirty_object_scene(seed: int = 0) -> SceneModel:
    rng = np.random.default_rng(seed)

    def rect(p0, du, dv):
        p0, du, dv = (np.asarray(a, float) for a in (p0, du, dv))
        return np.array([p0, p0 + du, p0 + du + dv, p0 + dv])

    L = [LayoutSurface(1, [0, -1, 0, 1.4], rect([-3, 1.4, 0], [6, 0, 0], [0, 0, 6]), id=0),
         LayoutSurface(2, [0, 1, 0, 1.3], rect([-3, -1.3, 0], [6, 0, 0], [0, 0, 6]), id=1),
         LayoutSurface(3, [1, 0, 0, 3], rect([-3, -1.3, 0], [0, 2.7, 0], [0, 0, 6]), id=2),
         LayoutSurface(4, [-1, 0, 0, 3], rect([3, -1.3, 0], [0, 2.7, 0], [0, 0, 6]), id=3),
         LayoutSurface(5, [0, 0, -1, 6], rect([-3, -1.3, 6], [6, 0, 0], [0, 2.7, 0]), id=4)]
    objs = []
    for i in range(30):
        # chair-like: 6 boxes per object (seat, back, 4 legs) = 72 triangles
        parts = [trimesh.creation.box([0.45, 0.05, 0.45]), trimesh.creation.box([0.45, 0.5, 0.05])]
        parts[1].apply_translation([0, -0.27, 0.2])
        for sx in (-0.2, 0.2):
            for sz in (-0.2, 0.2):
                leg = trimesh.creation.box([0.04, 0.45, 0.04])
                leg.apply_translation([sx, 0.25, sz])
                parts.append(leg)
        m = trimesh.util.concatenate(parts)
        T = np.eye(4)
        T[:3, 3] = [rng.uniform(-2.5, 2.5), 0.9, rng.uniform(1.0, 5.5)]
        objs.append(SceneObject(m.vertices, m.faces, T, "chair", id=i))
    return SceneModel(NYU_CAMERA, np.diag([1.0, -1.0, -1.0]), L, objs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--workspace", default=None)
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()
    scene = thirty_object_scene()
    render(scene)  # warm-up (Open3D import)
    rows = []
    for label, cam in (("640x480", NYU_CAMERA), ("160x120", NYU_CAMERA.scaled(0.25))):
        ts = []
        for _ in range(args.repeat):
            t = time.perf_counter()
            render(scene, cam)
            ts.append(time.perf_counter() - t)
        rows.append((f"render_{label}_s", "s", float(np.median(ts))))
        # cast only (mesh set built once), the form fitting/composition loops use
        ms = MeshSet([(o.camera_vertices(), o.faces) for o in scene.objects])
        ts = []
        for _ in range(args.repeat):
            t = time.perf_counter()
            ms.cast(cam)
            ts.append(time.perf_counter() - t)
        rows.append((f"cast_{label}_s", "s", float(np.median(ts))))
    ntri = sum(len(o.faces) for o in scene.objects)
    print(f"machine: {machine()}; scene: 30 objects, {ntri} object triangles + 5 layout surfaces")
    for m, _, v in rows:
        print(f"  {m:22s} {v * 1000:8.1f} ms")
    try:
        write_timing(args.workspace, run_id("render"), rows)
    except ImportError as e:  # storage not installed yet
        print(f"(timing rows not written: {e})")


if __name__ == "__main__":
    main()
