"""Seconds per image of the full metric set at 640×480 with 0.03 m voxels, and peak memory.

    python benchmarks/bench_metrics.py [--workspace WS] [--images 3]

Scene: the 30-chair 6 × 2.7 × 6 m room of bench_render (≈3.6 M voxels in the
grid). Timed per image: GT preparation (renders, scope, GT voxels, distance
transforms), scoring ``gt_render`` on every image family (the full metric set
for one full-scene prediction), and predicting + scoring each baseline.
Target: < 5 s per image on one core, < 1.5 GB.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_render import thirty_object_scene  # noqa: E402
from common import machine, peak_rss_mb, run_id, write_timing  # noqa: E402

from scenelib.evaluation import Prediction, evaluate_image, predict, prepare_ground_truth, score_prediction
from scenelib.render import render
from scenelib.scene import Frame


def frame_of(scene, image_id):
    r = render(scene)
    inst = np.where(r.instance >= 0, r.instance + 1, 0).astype(np.int32)
    return Frame(np.zeros(scene.camera.shape + (3,), np.uint8), r.depth, scene.camera,
                 instances=inst, image_id=image_id)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--workspace", default=None)
    ap.add_argument("--images", type=int, default=3)
    args = ap.parse_args()
    scenes = [thirty_object_scene(seed) for seed in range(args.images)]
    frames = [frame_of(s, f"bench{i}") for i, s in enumerate(scenes)]
    render(scenes[0])  # warm-up
    t_gt, t_full, t_all = [], [], []
    per_method: dict[str, list[float]] = {}
    nvox = 0
    for s, f in zip(scenes, frames):
        t0 = time.perf_counter()
        gt = prepare_ground_truth(f, s)
        _ = gt.occupied_distance, gt.free_distance
        t1 = time.perf_counter()
        score_prediction(Prediction.from_scene(s, "gt_render"), gt)
        t2 = time.perf_counter()
        t_gt.append(t1 - t0)
        t_full.append(t2 - t0)
        nvox = int(np.prod(gt.scope.grid.shape))
        t3 = time.perf_counter()
        rows, errors = evaluate_image(f, s, ["sensor", "bbox", "box_layout", "gt_render"])
        t_all.append(time.perf_counter() - t3)
        assert not errors, errors
        for r in rows:
            if r["family"] == "timing":
                per_method.setdefault(f"{r['method']}_{r['metric']}_s", []).append(r["value"])
    figures = [("metrics_gt_prepare_s", "s", float(np.median(t_gt))),
               ("metrics_full_set_s", "s", float(np.median(t_full))),
               ("metrics_four_baselines_s", "s", float(np.median(t_all)))]
    figures += [(k, "s", float(np.median(v))) for k, v in sorted(per_method.items())]
    figures.append(("peak_rss_mb", "MiB", peak_rss_mb()))
    print(f"machine: {machine()}; 640x480, 0.03 m voxels, grid {nvox / 1e6:.2f} M voxels, {args.images} images")
    for m, unit, v in figures:
        print(f"  {m:34s} {v:9.3f} {unit}")
    try:
        write_timing(args.workspace, run_id("metrics"), figures)
    except ImportError as e:
        print(f"(timing rows not written: {e})")


if __name__ == "__main__":
    main()
