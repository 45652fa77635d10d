"""SynthRooms generation: one scene generated and stored (:func:`make_one`, what a
worker runs), many in a process pool (:func:`run_synth`), whether a stored scene is
up to date, and the calibration statistics beside NYU's."""

from __future__ import annotations

import time

__all__ = ["calibration_report", "make_one", "parse_size", "run_synth"]

_WS = {}


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> (640, 480); only 4:3 sizes the generator supports."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--size must look like 640x480 or 160x120, got {text!r}") from None
    if w * 3 != h * 4 or w < 16:
        raise ValueError(f"--size must be a 4:3 size of at least 16x12 (640x480, 320x240, 160x120), got {text!r}")
    return w, h


def make_one(url: str, dataset: str, seed: int, index: int, cfg_kw: dict) -> dict:
    """Generate scene ``index`` and store it; runs in a worker process.

    Returns a small summary (split, seconds, calibration statistics). With
    ``calibrate`` the statistics include those of the project's evaluation
    code (``bbox`` occupancy, ``sensor`` freespace and visible error, layout
    surfaces per image; :func:`scenelib.synth.stats.evaluation_stats`).
    """
    from scenelib.synth import SynthConfig, generate_scene, image_id_of
    from scenelib.synth.stats import evaluation_stats, image_stats
    from storage import Workspace

    cfg_kw = dict(cfg_kw)
    calibrate = bool(cfg_kw.pop("calibrate", False))
    t0 = time.perf_counter()
    cfg = SynthConfig(**cfg_kw)
    s = generate_scene(seed, index, cfg)
    t1 = time.perf_counter()
    stats = image_stats(s.gt, s.frame.depth, freespace=False)
    if calibrate:
        stats.update(evaluation_stats(s.frame, s.gt))
    attrs = dict(s.attrs)
    attrs["calibration"] = {k: stats[k] for k in ("occluded_frac", "gap_m", "visible_err_m")}
    key = (url, dataset)
    if key not in _WS:
        _WS[key] = Workspace(url).dataset(dataset, create=True)
    _WS[key].write_image(image_id_of(index), s.frame, split=s.split, gt=s.gt, extra=s.extra(), attrs=attrs)
    t2 = time.perf_counter()
    return {"index": index, "split": s.split, "generate_s": t1 - t0, "store_s": t2 - t1, "stats": stats,
            "generator": s.attrs["generator"],
            "scene_type": s.attrs["scene_type"], "room_shape": s.attrs["room_shape"]}


def run_synth(url: str, dataset: str, scenes: int, seed: int, cfg_kw: dict, jobs: int,
              start: int = 0, progress=None) -> list[dict]:
    """Generate scenes ``start .. start+scenes-1`` with ``jobs`` processes; returns summaries by index."""
    out: list[dict] = []
    indices = list(range(start, start + scenes))
    if jobs <= 1:
        for k, i in enumerate(indices):
            out.append(make_one(url, dataset, seed, i, cfg_kw))
            if progress:
                progress(k + 1, len(indices))
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
            futs = [pool.submit(make_one, url, dataset, seed, i, cfg_kw) for i in indices]
            for k, f in enumerate(as_completed(futs)):
                out.append(f.result())
                if progress:
                    progress(k + 1, len(indices))
    return sorted(out, key=lambda r: r["index"])


def calibration_report(split: str, sm: dict) -> str:
    """One split's calibration statistics beside NYU's (``summarize`` output)."""
    from scenelib.synth.stats import NYU_STATS as N

    lines = [f"  {split}: {sm['images']} images",
             f"    occluded pixels      {sm['occluded_frac']:.3f}  (NYU {N['occluded_frac']})",
             f"    occluded depth gap   {sm['gap_m']:.3f} m (NYU {N['gap_m']})",
             f"    visible error        {sm['visible_err_m']:.3f} m (NYU {N['visible_err_m']})"]
    if "bbox_recall" in sm:
        lo, hi = N["layout_surfaces"]
        lines += [f"    freespace recall     {sm['sensor_freespace_recall']:.3f}  (NYU {N['freespace_recall']})",
                  f"    layout surfaces      {sm['layout_surfaces']:.2f} per image (NYU {lo}-{hi})",
                  f"    bbox occupancy       precision {sm['bbox_precision']:.3f} recall {sm['bbox_recall']:.3f}  "
                  f"(NYU {N['bbox_precision']} / {N['bbox_recall']})",
                  f"    bbox occupancy, eps  precision {sm['bbox_precision_eps']:.3f} recall {sm['bbox_recall_eps']:.3f}  "
                  f"(NYU {N['bbox_precision_eps']} / {N['bbox_recall_eps']})",
                  f"    bbox room frame err  {sm['bbox_frame_err_deg']:.2f} deg (no GT prior unless the frame has gravity)"]
        top = list(sm.get("bbox_by_category", {}).items())[:6]
        if top:
            lines.append("    occupied voxels by category (share / bbox recall): "
                         + ", ".join(f"{c} {sh:.2f}/{rc:.2f}" for c, (sh, rc) in top))
    return "\n".join(lines)


def _up_to_date(ds, image_id: str, seed: int, index: int, cfg_kw: dict) -> bool:
    from scenelib.synth import GENERATOR_VERSION

    if image_id not in ds:
        return False
    a = ds.image_attrs(image_id)
    version = cfg_kw.get("version", GENERATOR_VERSION)
    mode = cfg_kw.get("gravity") or ("legacy" if version == "synthrooms/3" else "none")
    if version != "synthrooms/3" and a.get("gravity_mode", "none") != mode:
        return False
    return (a.get("generator") == version and a.get("seed") == seed and a.get("index") == index
            and a.get("difficulty") == cfg_kw["difficulty"]
            and list(a.get("shape", [])) == [cfg_kw["height"], cfg_kw["width"]])
