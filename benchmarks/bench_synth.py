"""SynthRooms generation: scenes generated and stored per second (per core) at 640×480; bytes per frame.

    python benchmarks/bench_synth.py [--scenes 40] [--jobs 2] [--size 640x480] [--workspace WS]

Runs ``scene3d synth``'s engine (``service.synth.run_synth``) into a
temporary workspace, then writes ``timing`` metric rows (run id
``bench-synth-<date>``) into ``--workspace`` and prints them. Target: 40
scenes in under 2 minutes on a 2-core machine.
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

from service.synth import parse_size, run_synth  # noqa: E402


def _du(path: str) -> int:
    return sum(os.path.getsize(os.path.join(r, f)) for r, _, fs in os.walk(path) for f in fs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workspace", default=None, help="where the timing rows go (default $SCENE3D_WORKSPACE or ./workspace)")
    args = ap.parse_args()
    w, h = parse_size(args.size)
    tmp = tempfile.mkdtemp(prefix="bench_synth_")
    try:
        url = os.path.join(tmp, "ws")
        t0 = time.perf_counter()
        rows = run_synth(url, "synthrooms", args.scenes, args.seed, {"width": w, "height": h}, args.jobs)
        wall = time.perf_counter() - t0
        nbytes = _du(os.path.join(url, "store.zarr", "datasets", "synthrooms"))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    gen = np.array([r["generate_s"] for r in rows])
    store = np.array([r["store_s"] for r in rows])
    per_core = len(rows) / wall / args.jobs
    figures = [
        ("synth_scenes_per_s", "scenes/s", len(rows) / wall),
        ("synth_scenes_per_s_per_core", "scenes/s/core", per_core),
        ("synth_wall_s", "s", wall),
        ("synth_generate_s_mean", "s/scene", float(gen.mean())),
        ("synth_store_s_mean", "s/scene", float(store.mean())),
        ("synth_bytes_per_frame", "bytes", nbytes / len(rows)),
    ]
    print(f"# bench_synth on {machine()}: {len(rows)} scenes {w}x{h}, {args.jobs} jobs")
    for name, unit, v in figures:
        print(f"{name:32s} {v:12.3f} {unit}")
    print("target: 40 scenes < 120 s on 2 cores ->", "met" if len(rows) / wall * 120 >= 40 else "NOT met")
    try:
        write_timing(args.workspace, run_id("synth"), figures, dataset="synthrooms", method="synth")
    except Exception as e:  # storage unavailable: figures were printed
        print(f"(timing rows not written: {e})")


if __name__ == "__main__":
    main()
