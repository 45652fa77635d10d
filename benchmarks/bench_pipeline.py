"""The whole per-image pipeline, stage by stage, in one process on one thread.

    python benchmarks/bench_pipeline.py -w WS [--dataset synthrooms] [--images 20] [--skip 0]
        [--proposals auto] [--model-id default] [--fit FIELD=VALUE ...] [--out-workspace OUT]
        [--no-write] [--json OUT]

Runs the stages of ``scene3d parse`` — pre-processing, layout, regions,
retrieval, fitting, composition — through the task registry (the stage
functions, configs and trained models a Dask worker uses; nothing is read from
or written to the workspace's stage store) on the first ``--images`` test
images of a trained workspace, at the stages' default (paper) settings: 100
proposals, 10 retrieved exemplars, 3 aligned × 6 scales × 5 rotations with ICP.
One thread: ``OMP_NUM_THREADS`` / BLAS / Open3D threads are 1 (set before
numpy loads). The trained models are loaded before the clock starts (a worker
loads them once per process).

Figures, per image and as median / max over the images:

- ``stage_<name>_cpu_s`` (process CPU seconds) and ``stage_<name>_s`` (wall);
  ``pipeline_cpu_s`` / ``pipeline_s``, their sums;
- ``fitting_rays`` (rays cast by fitting, also by purpose: ``fitting_rays_screening``, ``_coarse``,
  ``_icp``, ``_cost``; ``composition_rays`` those of composition's renders), ``fitting_cast_s``
  (seconds inside Open3D's ``cast_rays``, one thread) and ``rays_per_s`` (their ratio: the ray
  rate here); ``fitting_cast_share`` = cast seconds / fitting CPU seconds — how close
  fitting is to the floor of casting its rays;
- ``rss_mb`` after each image and ``peak_rss_mb`` (``getrusage`` maximum
  resident set size of the process).

Written as ``timing`` metric rows (run id ``bench-pipeline-<date>``, one row
set per image plus ``median`` / ``max``) into ``--out-workspace`` (default: the
workspace itself). Timings on a machine shared with other work are upper bounds.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from common import machine, parse_cli_overrides, peak_rss_mb, run_id, write_timing  # noqa: E402

STAGES = ("preprocess", "layout", "regions", "retrieval", "fitting", "composition")


def _rss_mb() -> float:
    import psutil

    return psutil.Process().memory_info().rss / 2**20


def bench_pipeline(workspace: str, dataset: str = "synthrooms", images: int = 20, skip: int = 0,
                   proposals: str = "auto", model_id: str = "default", seed: int = 0, fit: dict | None = None):
    """Per-image stage timings of the whole pipeline.

    Returns
    -------
    rows : list of (image_id, metric, value)
    info : str
    """
    import open3d  # noqa: F401  (imported once per worker process: not charged to the first image)

    from scenelib import fitting
    from storage import Workspace
    from tasks.frame import compute_stage, stage_models
    from tasks.registry import get_stage, load_builtin_stages

    load_builtin_stages()
    ws = Workspace(workspace, create=False)
    ds = ws.dataset(dataset)
    stages = [get_stage(n) for n in STAGES]
    models = {st.name: stage_models(st, ws, model_id) for st in stages}
    cfgs = {st.name: st.config_cls() for st in stages}
    cfgs["regions"] = cfgs["regions"].__class__(proposals=proposals)
    cfgs["fitting"] = cfgs["fitting"].__class__(**(fit or {}))
    ids = ds.image_ids(split="test")[skip:skip + images]
    if not ids:
        raise SystemExit(f"no test images in dataset {dataset!r} of {workspace} (skip {skip})")
    rows: list[tuple[str, str, float]] = []
    for image_id in ids:
        frame = ds.read_frame(image_id)
        out, t = {}, {}
        counts = getattr(fitting, "RAY_COUNTS", Counter())     # (older code without the counters: zeros)
        secs = getattr(fitting, "RAY_SECONDS", Counter())
        counts.clear()
        secs.clear()
        for st in stages:
            w0, c0 = time.perf_counter(), time.process_time()
            out[st.name] = compute_stage(st, frame, {k: out[k] for k in st.inputs}, models[st.name],
                                         cfgs[st.name], seed, image_id)
            t[st.name] = (time.perf_counter() - w0, time.process_time() - c0)
        r = [(f"stage_{n}_cpu_s", c) for n, (_, c) in t.items()] + [(f"stage_{n}_s", w) for n, (w, _) in t.items()]
        r += [("pipeline_cpu_s", sum(c for _, c in t.values())), ("pipeline_s", sum(w for w, _ in t.values()))]
        tags = ("screening", "icp", "coarse", "cost")      # fitting's casts ("other": composition's renders)
        rays = int(sum(counts[k] for k in tags))
        cast_cpu = float(sum(secs[k] for k in tags))
        r += [("fitting_rays", rays)] + [(f"fitting_rays_{k}", counts[k]) for k in tags]
        r += [("composition_rays", counts["other"])]
        r += [("fitting_cast_s", cast_cpu), ("rays_per_s", rays / cast_cpu if cast_cpu > 0 else float("nan")),
              ("fitting_cast_share", cast_cpu / max(t["fitting"][1], 1e-9)), ("rss_mb", _rss_mb()),
              ("regions", len(out["regions"])), ("fits", len(out["fitting"]))]
        rows += [(image_id, m, float(v)) for m, v in r]
        print(f"  {image_id}: pipeline {sum(c for _, c in t.values()):.2f} s CPU ("
              + ", ".join(f"{n} {c:.2f}" for n, (_, c) in t.items())
              + f"); fitting {rays / 1e6:.1f} M rays, {cast_cpu:.2f} s casting; RSS {_rss_mb():.0f} MiB", flush=True)
    metrics = list(dict.fromkeys(m for _, m, _ in rows))
    for m in metrics:
        v = [x for _, mm, x in rows if mm == m]
        rows.append(("median", m, float(np.median(v))))
        rows.append(("max", m, float(np.max(v))))
    rows.append(("max", "peak_rss_mb", peak_rss_mb()))
    info = (f"{len(ids)} {dataset} test images of {workspace} ({proposals} proposals, model {model_id!r}), "
            f"one process, one thread")
    return rows, info


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-w", "--workspace", required=True, help="trained workspace (read only)")
    ap.add_argument("--dataset", default="synthrooms")
    ap.add_argument("--images", type=int, default=20)
    ap.add_argument("--skip", type=int, default=0)
    ap.add_argument("--proposals", default="auto", choices=("auto", "annotated"))
    ap.add_argument("--model-id", default="default")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out-workspace", default=None, help="where the timing rows go (default: --workspace)")
    ap.add_argument("--fit", action="append", help="fitting config override FIELD=VALUE (repeatable)")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--json", default=None, help="also write every row here")
    args = ap.parse_args()
    from scenelib.fitting import FitConfig

    fit = parse_cli_overrides(FitConfig, args.fit, "--fit")
    rows, info = bench_pipeline(args.workspace, args.dataset, args.images, args.skip, args.proposals,
                                args.model_id, args.seed, fit)
    if fit:
        info += f"; fitting overrides {fit}"
    print(f"machine: {machine()}\n{info}")
    print(f"  {'metric':28s} {'median':>12s} {'max':>12s}")
    med = {m: v for i, m, v in rows if i == "median"}
    mx = {m: v for i, m, v in rows if i == "max"}
    for m in mx:
        print(f"  {m:28s} {med.get(m, float('nan')):12.3f} {mx[m]:12.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps([{"image_id": i, "metric": m, "value": v} for i, m, v in rows],
                                              indent=0))
    if not args.no_write:
        rid = run_id("pipeline")
        try:
            for image_id in dict.fromkeys(i for i, _, _ in rows):
                write_timing(args.out_workspace or args.workspace, rid,
                             [(m, "", v) for i, m, v in rows if i == image_id],
                             dataset=args.dataset, image_id=image_id, method=f"pipeline_{args.proposals}")
        except Exception as exc:  # storage missing or unwritable: figures were printed
            print(f"(timing rows not written: {exc})")


if __name__ == "__main__":
    main()
