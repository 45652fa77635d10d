"""Seconds per 640×480 image of pre-processing and of layout proposals, one core.

    python benchmarks/bench_layout.py [--workspace WS] [--model-id M] [--images 8]

With ``--workspace`` holding SynthRooms (``scene3d synth``) and trained models
(``scene3d train``), the test images and those models are used; otherwise a
few SynthRooms scenes are generated in memory and the models are trained on
them first (not timed). Threads are pinned to one (``OMP_NUM_THREADS=1`` …)
before numpy loads. Writes ``timing`` rows when a workspace is given.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, peak_rss_mb, run_id, write_timing  # noqa: E402


def _frames_and_models(args):
    from scenelib.training import TrainedModels, train_models

    if args.workspace:
        from storage import Workspace

        ws = Workspace(args.workspace)
        ds = ws.dataset(args.dataset)
        ids = ds.image_ids(split="test")[: args.images]
        frames = [ds.read_frame(i) for i in ids]
        models = TrainedModels.from_parts(lambda n: ws.load_model(args.model_id, n))
        return frames, models
    from scenelib.synth import SynthConfig, generate_scene

    cfg = SynthConfig()
    train = [generate_scene(0, i, cfg) for i in range(6)]
    models = train_models([(s.frame, s.gt) for s in train])
    frames = [generate_scene(1, i, cfg).frame for i in range(args.images)]
    return frames, models


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--workspace", default=None)
    ap.add_argument("--dataset", default="synthrooms")
    ap.add_argument("--model-id", default="default")
    ap.add_argument("--images", type=int, default=8)
    args = ap.parse_args()

    from scenelib.layout import propose_layout
    from scenelib.preprocess import preprocess

    frames, models = _frames_and_models(args)
    frames = [f for f in frames if f.camera.shape == (480, 640)]
    if not frames:
        raise SystemExit("no 640x480 frames to time")
    # warm-up (imports, Open3D)
    pre = preprocess(frames[0], models.preprocess_models, models.preprocess_cfg)
    propose_layout(frames[0], pre, models.planes, models.layout_cfg)
    t_pre, t_lay, n_surf = [], [], []
    for f in frames:
        t = time.perf_counter()
        pre = preprocess(f, models.preprocess_models, models.preprocess_cfg)
        t_pre.append(time.perf_counter() - t)
        t = time.perf_counter()
        lp = propose_layout(f, pre, models.planes, models.layout_cfg)
        t_lay.append(time.perf_counter() - t)
        n_surf.append(len(lp.surfaces))
    tot = np.array(t_pre) + np.array(t_lay)
    rows = [("preprocess_s", "s", float(np.median(t_pre))), ("layout_s", "s", float(np.median(t_lay))),
            ("preprocess_layout_s", "s", float(np.median(tot))), ("peak_rss_mb", "MiB", peak_rss_mb())]
    print(f"machine: {machine()}; {len(frames)} images 640x480, one thread")
    for m, unit, v in rows:
        print(f"  {m:22s} {v:8.3f} {unit}  (median)")
    print(f"  max total              {tot.max():8.3f} s;  surfaces per image {np.mean(n_surf):.1f}")
    print("  target: < 3 s for pre-processing + layout")
    if args.workspace:
        write_timing(args.workspace, run_id("layout"), rows)


if __name__ == "__main__":
    main()
