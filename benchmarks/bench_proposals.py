"""Recall of the GT objects by the region proposals, and seconds per image (one core).

    python benchmarks/bench_proposals.py --workspace WS [--model-id M] [--images 26]
        [--proposals 200] [--png DIR] [--split test] [--set FIELD=VALUE ...]

Runs pre-processing and the regions stage (no fitting) on the first N images of
the split of a workspace holding SynthRooms (``scene3d synth``) and trained models
(``scene3d train``), and prints recall at IoU 0.5 / 0.7 and the mean best IoU over
all GT objects and over those covering ≥ 0.5 % / ≥ 1 % of the image, the
recall-vs-number curve (the first 10 / 25 / 50 / 100 / 200 ranked proposals), and
the median seconds per image of each stage. Threads are pinned to one before numpy
loads. Writes ``timing`` rows (and the recall figures as ``proposals`` rows) into
the workspace's metrics. ``--png DIR`` saves an overlay per image: the GT objects
and, for each, its best proposal's outline. ``--set`` overrides fields of
:class:`scenelib.regions.RegionConfig` (e.g. ``--set diversity=0``, the plain score
order; ``--set dup_iou=0.7``).
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import datetime as _dt  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, parse_cli_overrides, peak_rss_mb, run_id, write_timing  # noqa: E402


def overlay_png(path: str, frame, regions, ids, iou) -> None:
    """RGB with, for every GT object, its best proposal filled in a colour (green IoU ≥ 0.7,
    yellow ≥ 0.5, red below) and the GT outline in white."""
    from PIL import Image
    from scipy import ndimage

    img = frame.rgb.astype(np.float64).copy()
    inst = np.asarray(frame.instances)
    for g, gid in enumerate(ids):
        if not len(iou):
            break
        r = int(np.argmax(iou[:, g]))
        best = iou[r, g]
        col = np.array([40, 200, 40]) if best >= 0.7 else np.array([230, 210, 0]) if best >= 0.5 else \
            np.array([220, 30, 30])
        m = regions.mask(r)
        img[m] = 0.55 * img[m] + 0.45 * col
        edge = m & ~ndimage.binary_erosion(m)
        img[edge] = col
    for gid in ids:
        g = inst == gid
        img[g & ~ndimage.binary_erosion(g)] = 255
    Image.fromarray(np.clip(img, 0, 255).astype(np.uint8)).save(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--workspace", required=True)
    ap.add_argument("--dataset", default="synthrooms")
    ap.add_argument("--split", default="test")
    ap.add_argument("--model-id", default="default")
    ap.add_argument("--merge-model-id", default=None,
                    help="model id of the region merge model (default: --model-id)")
    ap.add_argument("--images", type=int, default=26)
    ap.add_argument("--proposals", type=int, default=200, help="proposals per image (the curve's largest count)")
    ap.add_argument("--png", default=None, help="folder for overlay PNGs")
    ap.add_argument("--png-count", type=int, default=4)
    ap.add_argument("--no-write", action="store_true", help="do not write metric rows")
    ap.add_argument("--set", action="append", help="RegionConfig FIELD=VALUE")
    args = ap.parse_args()

    from storage import Workspace

    from scenelib.config import stage_rng
    from scenelib.evaluation.base import merge
    from scenelib.evaluation.proposals import CURVE_COUNTS, proposal_counts, proposal_iou_matrix
    from scenelib.objects_pipeline import RegionsStageConfig, regions_stage
    from scenelib.preprocess import preprocess
    from scenelib.training import TrainedModels

    ws = Workspace(args.workspace)
    ds = ws.dataset(args.dataset)
    ids = ds.image_ids(split=args.split)[: args.images]
    models = TrainedModels.from_parts(lambda n: ws.load_model(args.model_id, n))
    merge_model = None
    try:
        from scenelib.region_learning import MergeModel

        mid = args.merge_model_id or args.model_id
        if ws.has_model(mid, MergeModel.PART):
            merge_model = MergeModel.from_store(*ws.load_model(mid, MergeModel.PART))
    except ImportError:
        pass
    over = parse_cli_overrides(RegionsStageConfig, args.set, "--set")
    cfg = RegionsStageConfig(**{"num_proposals": args.proposals, **over})
    curve = tuple(n for n in CURVE_COUNTS if n <= args.proposals)
    if args.png:
        Path(args.png).mkdir(parents=True, exist_ok=True)
    totals: dict = {}
    t_pre, t_reg, c_reg, n_reg = [], [], [], []
    for k, image_id in enumerate(ids):
        frame = ds.read_frame(image_id)
        if frame.instances is None:
            continue
        t = time.perf_counter()
        pre = preprocess(frame, models.preprocess_models, models.preprocess_cfg)
        t_pre.append(time.perf_counter() - t)
        rng = stage_rng(0, image_id, "regions")
        t, c = time.perf_counter(), time.process_time()
        if merge_model is not None:
            regions = regions_stage(frame, pre, cfg, rng, merge_model=merge_model)
        else:
            regions = regions_stage(frame, pre, cfg, rng)
        t_reg.append(time.perf_counter() - t)
        c_reg.append(time.process_time() - c)
        n_reg.append(len(regions))
        masks = regions.masks()
        totals = merge(totals, proposal_counts(frame.instances, masks, curve=curve))
        if args.png and k < args.png_count:
            gids, _, iou = proposal_iou_matrix(frame.instances, masks)
            overlay_png(str(Path(args.png) / f"{image_id}.png"), frame, regions, gids, iou)
        print(f"  {image_id}: {len(regions)} regions, pre {t_pre[-1]:.2f} s, regions {t_reg[-1]:.2f} s "
              f"({c_reg[-1]:.2f} s CPU), "
              f"recall50 so far {totals['recall_iou50'].value:.3f}", flush=True)
    print(f"machine: {machine()}; {len(t_pre)} {args.dataset}/{args.split} images, one thread, "
          f"{args.proposals} proposals ({'learned merge model' if merge_model is not None else 'no merge model'})"
          + (f"; overrides {over}" if over else ""))
    for tag, name in (("", "all objects"), ("_ge05pct", "objects >= 0.5 % of the image"),
                      ("_ge1pct", "objects >= 1 % of the image")):
        r5, r7, mb = (totals[f"{m}{tag}"] for m in ("recall_iou50", "recall_iou70", "mean_best_iou"))
        print(f"  {name:32s} recall@0.5 {r5.value:.3f}  recall@0.7 {r7.value:.3f}  mean best IoU {mb.value:.3f}"
              f"  ({int(r5.den)} objects)")
    print("  recall vs number of proposals (all objects):")
    for n in curve:
        r5, r7, mb = (totals[f"{m}_at{n}"] for m in ("recall_iou50", "recall_iou70", "mean_best_iou"))
        r5b = totals[f"recall_iou50_ge1pct_at{n}"]
        print(f"    {n:4d}: recall@0.5 {r5.value:.3f}  recall@0.7 {r7.value:.3f}  mean best IoU {mb.value:.3f}"
              f"  (>= 1 %: recall@0.5 {r5b.value:.3f})")
    rows = [("preprocess_s", "s", float(np.median(t_pre))), ("regions_s", "s", float(np.median(t_reg))),
            ("regions_max_s", "s", float(np.max(t_reg))), ("regions_cpu_s", "s", float(np.median(c_reg))),
            ("regions_cpu_max_s", "s", float(np.max(c_reg))), ("peak_rss_mb", "MiB", peak_rss_mb())]
    for m, unit, v in rows:
        print(f"  {m:16s} {v:8.3f} {unit}")
    print(f"  regions per image {np.mean(n_reg):.1f}  (wall-clock seconds on a shared machine are upper bounds; "
          f"CPU seconds of this one-thread process are the cost)")
    if not args.no_write:
        run = run_id("proposals")
        write_timing(args.workspace, run, rows)
        import scenelib

        now = _dt.datetime.now(_dt.timezone.utc).isoformat()
        ws.write_metric_rows([
            {"run_id": run, "dataset": args.dataset, "split": args.split, "image_id": "",
             "method": "ours_auto", "family": "proposals", "metric": m, "value": r.value, "num": r.num,
             "den": r.den, "config_hash": "", "code_version": scenelib.__version__, "created_at": now}
            for m, r in totals.items()], run_id=run)


if __name__ == "__main__":
    main()
