"""Build time of the report dashboard: 600 images × 30 runs of metric rows.

    python benchmarks/bench_report.py [--workspace WS] [--images 600] [--runs 30] [--scenes 24]

Makes a workspace of ``--images`` SynthRooms images at 160×120 (``--scenes`` distinct
scenes, stored under every image id) with a composition output per image in the
latest run (the GT scene as the prediction), and ``--runs`` runs of synthetic metric
rows (the families, methods and metrics of a real run, random counts) with run
records whose configuration and code version change now and then. Then it times:

* the first build: per-image pictures rendered, plots drawn, every run's pooled sums read;
* a rebuild with everything cached (the target: under 20 s);
* a rebuild after one more run (that run's sums read, the trends and comparison redrawn).

Figures go to the workspace's metrics as ``timing`` rows of run ``bench-report-<time>``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, peak_rss_mb, run_id, write_timing  # noqa: E402

#: (method, family, metrics) of a real evaluation run (172 rows per image)
_RET = ["raw:3d+sift", "raw:3d", "raw:sift", "cca:3d+sift", "cca:3d", "cca:sift", "cca:3d+sift-color",
        "cca:3d+sift-normal", "cca:3d+sift-bbox", "cca:3d+sift-sift"]
_LAY = ["err_overall", "err_occluded", "err_visible"]
_VOX = ["precision", "recall", "precision_eps", "recall_eps"]
_SEG = ["mean_cov_weighted", "mean_cov_unweighted"]
_STAGES = ["preprocess", "layout", "regions", "retrieval", "retrieval_eval", "proposals_eval", "fitting",
           "composition", "scoring"]
_PROP = [f"{m}{s}{k}" for m in ("recall_iou50", "recall_iou70", "mean_best_iou") for s in ("", "_ge05pct", "_ge1pct")
         for k in ("", "_at10", "_at25", "_at50", "_at100", "_at200")]
SPEC = ([("ours_auto", "layout_label", _LAY), ("ours_auto", "layout_depth", _LAY), ("ours_auto", "frame", ["err_deg"]),
         ("ours_auto", "freespace", _VOX), ("ours_auto", "occupancy", _VOX), ("ours_auto", "segmentation", _SEG),
         ("ours_auto", "proposals", _PROP), ("ours_auto", "status", ["ok"]),
         ("ours_auto", "timing", _STAGES + ["predict", "score", "peak_rss_mb"])]
        + [(m, "layout_label", _LAY) for m in ("ours_layout", "visible_labeler", "box_layout", "gt_render")]
        + [(m, "layout_depth", _LAY) for m in ("ours_layout", "box_layout", "sensor", "gt_render")]
        + [(m, "frame", ["err_deg"]) for m in ("ours_layout", "box_layout", "gt_render")]
        + [(m, "freespace", _VOX) for m in ("sensor", "gt_render")]
        + [(m, "occupancy", _VOX) for m in ("bbox", "gt_render")]
        + [(m, "segmentation", _SEG) for m in ("cc_segments", "gt_render")]
        + [(m, "retrieval", ["top1_acc", "top10_acc"]) for m in _RET]
        + [(m, fam, mets) for m in ("ours_layout", "visible_labeler", "box_layout", "sensor", "bbox", "cc_segments",
                                     "gt_render") for fam, mets in (("status", ["ok"]), ("timing", ["predict", "score"]))])


def metric_rows(rng, image_ids: list[str], run: int, config_hash: str, code: str, when: dt.datetime) -> list[dict]:
    rows = []
    drift = 0.02 * np.sin(run / 4)
    for iid in image_ids:
        for method, fam, metrics in SPEC:
            for met in metrics:
                if fam == "timing":
                    v = float(rng.uniform(200, 900)) if met == "peak_rss_mb" else float(rng.lognormal(0, 1))
                    num, den = v, 1.0
                elif fam in ("segmentation", "frame", "status"):
                    v = 1.0 if fam == "status" else float(np.clip(rng.normal(0.5 + drift, 0.15), 0, 1))
                    num, den = v, 1.0
                else:
                    den = float(rng.integers(100, 5000))
                    num = float(np.clip(rng.normal(0.3 + drift, 0.1), 0, 1)) * den
                    v = num / den
                rows.append({"image_id": iid, "method": method, "family": fam, "metric": met, "value": v,
                             "num": num, "den": den, "dataset": "benchrooms", "split": "test",
                             "config_hash": config_hash, "code_version": code, "created_at": when})
    return rows


def make_workspace(root: str, n_images: int, n_runs: int, n_scenes: int, seed: int = 0) -> tuple[list[str], list[str]]:
    """The benchmark workspace; returns the image ids and the run ids (oldest first)."""
    from scenelib.config import stable_hash
    from scenelib.synth import SynthConfig, generate_scene
    from storage import Workspace

    ws = Workspace(root)
    ds = ws.dataset("benchrooms", create=True)
    cfg = SynthConfig(width=160, height=120)
    scenes = [generate_scene(seed, i, cfg) for i in range(n_scenes)]
    ids = [f"{i:06d}" for i in range(n_images)]
    for k, iid in enumerate(ids):
        s = scenes[k % n_scenes]
        ds.write_image(iid, s.frame, split="test", gt=s.gt, extra=s.extra(), attrs=s.attrs)
    rng = np.random.default_rng(seed)
    start = dt.datetime(2026, 11, 1, 2, 0, tzinfo=dt.timezone.utc)
    runs = []
    for r in range(n_runs):
        rid = f"nightly-benchrooms-{(start + dt.timedelta(days=r)):%Y%m%d}"
        config = {"stages": {"layout": {"nms_dist": 0.15 if r < n_runs // 2 else 0.2},
                             "fitting": {"keep": 3 if r % 10 else 2}}, "limit": None}
        code = f"0.1.0+bench{r // 8}"
        when = start + dt.timedelta(days=r)
        ws.write_metric_rows(metric_rows(rng, ids, r, stable_hash(config["stages"]), code, when), run_id=rid)
        ws.write_run_record({"run_id": rid, "dataset": "benchrooms", "split": "test", "config_json": json.dumps(config),
                             "code_version": code, "started_at": when, "ended_at": when + dt.timedelta(hours=1),
                             "n_ok": n_images, "n_failed": 0, "n_skipped": 0, "status": "completed"})
        runs.append(rid)
    for k, iid in enumerate(ids):
        s = scenes[k % n_scenes]
        ws.stage(runs[-1], iid, "composition").write({}, {"scene": s.gt.to_dict()}, key=f"bench-{k % n_scenes}-{iid}",
                                                     seconds=1.0)
    return ids, runs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--workspace", help="Where the timing rows go (default: none written).")
    ap.add_argument("--images", type=int, default=600)
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--scenes", type=int, default=24)
    ap.add_argument("--keep", help="Build the benchmark workspace here and keep it (reused if it exists: "
                                   "then 'first' re-renders only pictures not cached yet).")
    args = ap.parse_args()
    from service.report import build_report
    from storage import Workspace

    tmp = args.keep or tempfile.mkdtemp(prefix="scene3d-bench-report-")
    t = time.perf_counter()
    if args.keep and Path(f"{tmp}/ws/metrics").exists():      # made by an earlier run of the benchmark
        ws = Workspace(f"{tmp}/ws")
        ids = ws.dataset("benchrooms").image_ids()
        runs = sorted(r["run_id"] for r in ws.read_runs().to_pylist())    # the nightly runs (with records)
    else:
        ids, runs = make_workspace(f"{tmp}/ws", args.images, args.runs, args.scenes)
    setup = time.perf_counter() - t
    ws = Workspace(f"{tmp}/ws")
    out = f"{tmp}/out/report.html"
    res = {}
    for name in ("first", "cached"):
        t = time.perf_counter()
        rep = build_report(ws, [runs[-1], runs[-2]], out)
        res[name] = (time.perf_counter() - t, rep["seconds"], rep["image_pages"])
    # one more nightly run: its rows only are pooled anew
    extra = f"{runs[-1]}-next-{dt.datetime.now(dt.timezone.utc):%H%M%S}"
    rng = np.random.default_rng(1)
    when = dt.datetime.now(dt.timezone.utc)
    ws.write_metric_rows(metric_rows(rng, ids, len(runs), "next", "0.1.0+next", when), run_id=extra)
    t = time.perf_counter()
    rep = build_report(ws, [runs[-1], extra], out)
    res["new run"] = (time.perf_counter() - t, rep["seconds"], rep["image_pages"])
    print(f"machine: {machine()}")
    print(f"workspace: {len(ids)} images x {len(runs)} runs, "
          f"{len(SPEC and metric_rows(rng, ids[:1], 0, '', '', when))} metric rows per image and run "
          f"(set-up {setup:.0f} s)")
    for name, (total, phases, pages) in res.items():
        print(f"{name:8s} build: {total:6.1f} s  ({pages} image pages; "
              + ", ".join(f"{k} {v:.1f}" for k, v in phases.items() if k != "total") + ")")
    print(f"peak RSS {peak_rss_mb():.0f} MiB")
    if args.workspace:
        write_timing(args.workspace, run_id("report"), [
            ("report_first_build_s", "s", res["first"][0]), ("report_cached_build_s", "s", res["cached"][0]),
            ("report_new_run_build_s", "s", res["new run"][0]), ("bench_peak_rss_mb", "MiB", peak_rss_mb())])
    if not args.keep:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
