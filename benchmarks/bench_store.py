"""Workspace store: write / read time and bytes per 640×480 frame; stage outputs; metric rows.

    python benchmarks/bench_store.py [--workspace WS] [--frames 20]

Frames are the real TUM 640×480 frame from ``../shared/data/real/tum_desk``
(realistic compressibility), with a label and an instance map; a synthetic
smooth frame stands in when the shared data is absent. Results are written as
``timing`` metric rows (run id ``bench-store-<date>``) and printed.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, run_id, write_timing  # noqa: E402

from scenelib.camera import NYU_CAMERA
from scenelib.scene import Frame
from storage import Workspace

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def bench_frame() -> tuple[Frame, str]:
    src = SHARED / "real" / "tum_desk"
    if src.exists():
        from scenelib.io.frames import read_frame_folder

        fr, _ = read_frame_folder(str(src))
        what = "real TUM frame"
    else:
        yy, xx = np.mgrid[0:480, 0:640]
        fr = Frame(rgb=np.stack([xx % 256, yy % 256, (xx + yy) % 256], 2).astype(np.uint8),
                   depth=(1 + 0.004 * xx).astype(np.float32), camera=NYU_CAMERA)
        what = "synthetic smooth frame"
    H, W = fr.depth.shape
    yy, xx = np.mgrid[0:H, 0:W]
    labels = ((xx // 80) + 8 * (yy // 120)).astype(np.int32)
    fr = Frame(rgb=fr.rgb, depth=fr.depth, camera=fr.camera, depth_raw=fr.depth_raw, labels=labels,
               instances=(labels % 7).astype(np.int32), image_id="bench")
    return fr, what


def _du(path: str) -> int:
    return sum(os.path.getsize(os.path.join(r, f)) for r, _, fs in os.walk(path) for f in fs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workspace", default=None, help="where the timing rows go (default $SCENE3D_WORKSPACE or ./workspace)")
    ap.add_argument("--frames", type=int, default=20)
    args = ap.parse_args()

    fr, what = bench_frame()
    tmp = tempfile.mkdtemp(prefix="bench_store_")
    try:
        ws = Workspace(os.path.join(tmp, "ws"))
        ds = ws.dataset("bench", create=True)
        ids = [f"{i:04d}" for i in range(args.frames)]
        tw, tr, tdepth, tstage_w, tstage_r = [], [], [], [], []
        for iid in ids:
            t = time.perf_counter()
            ds.write_image(iid, fr, split="test")
            tw.append(time.perf_counter() - t)
        for iid in ids:
            t = time.perf_counter()
            ds.read_frame(iid)
            tr.append(time.perf_counter() - t)
            t = time.perf_counter()
            ds.read_array(iid, "depth")
            tdepth.append(time.perf_counter() - t)
        t = time.perf_counter()
        listed = ds.image_ids("test")
        t_list = time.perf_counter() - t
        assert listed == ids
        pre = {"points": np.zeros((480 * 640, 3), np.float32), "normals": np.zeros((480 * 640, 3), np.float32),
               "superpixels": fr.labels}
        for iid in ids:
            st = ws.stage("bench", iid, "preprocess")
            t = time.perf_counter()
            st.write(pre, {"n": 1}, key="k", seconds=0.0)
            tstage_w.append(time.perf_counter() - t)
            t = time.perf_counter()
            assert st.is_done("k")
            st.read()
            tstage_r.append(time.perf_counter() - t)
        img_bytes = np.mean([_du(os.path.join(ws.root, "store.zarr/datasets/bench", i)) for i in ids])
        raw_bytes = sum(getattr(fr, n).nbytes for n in ("rgb", "depth", "depth_raw", "labels", "instances"))
        rows_100 = [{"image_id": f"{i:04d}", "method": "m", "family": "f", "metric": f"x{j}", "value": 0.5}
                    for i in range(10) for j in range(10)]
        tm = []
        for _ in range(10):
            t = time.perf_counter()
            ws.write_metric_rows(rows_100, run_id="bench")
            tm.append(time.perf_counter() - t)
        t = time.perf_counter()
        ws.read_metrics()
        t_read_metrics = time.perf_counter() - t
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    ms = lambda v: 1000 * float(np.median(v))  # noqa: E731
    results = [
        ("store_write_frame_ms", "ms", ms(tw)),
        ("store_read_frame_ms", "ms", ms(tr)),
        ("store_read_depth_ms", "ms", ms(tdepth)),
        ("store_bytes_per_frame", "bytes", float(img_bytes)),
        ("store_raw_bytes_per_frame", "bytes", float(raw_bytes)),
        ("store_list_images_ms", "ms", 1000 * t_list),
        ("stage_write_preprocess_ms", "ms", ms(tstage_w)),
        ("stage_read_preprocess_ms", "ms", ms(tstage_r)),
        ("metrics_write_100_rows_ms", "ms", ms(tm)),
        ("metrics_read_1000_rows_ms", "ms", 1000 * t_read_metrics),
    ]
    rid = run_id("store")
    write_timing(args.workspace, rid, results, dataset="bench", method="storage")
    print(f"bench_store ({machine()}); {args.frames} frames of {fr.depth.shape[1]}x{fr.depth.shape[0]}, {what}")
    print(f"{'metric':32s} {'value':>12s}")
    for m, unit, v in results:
        txt = f"{v / 1e6:.2f} MB" if unit == "bytes" else f"{v:.1f} ms"
        print(f"{m:32s} {txt:>12s}")
    print(f"compression: {raw_bytes / img_bytes:.1f}x; timing rows written as run {rid}")


if __name__ == "__main__":
    main()
