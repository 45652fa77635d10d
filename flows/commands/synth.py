"""``scene3d synth``: generate the SynthRooms benchmark into the workspace."""

from __future__ import annotations

import os
import time
from typing import Optional

import typer

from ..app import WorkspaceOpt, app, workspace_url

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


@app.command("synth")
def synth_cmd(
    scenes: int = typer.Option(..., "--scenes", "-n", help="Number of scenes to generate."),
    seed: int = typer.Option(0, "--seed", "-s", help="Benchmark seed; scenes are deterministic in (seed, index)."),
    dataset: str = typer.Option("synthrooms", "--dataset", help="Dataset name in the workspace."),
    difficulty: str = typer.Option("nyu", "--difficulty", help="easy | nyu (default, calibrated to NYU v2) | hard."),
    size: str = typer.Option("640x480", "--size", help="Image size: 640x480 (NYU) or e.g. 160x120."),
    start: int = typer.Option(0, "--start", help="First scene index (to extend a dataset)."),
    gravity: str = typer.Option("none", "--gravity",
                                help="none (default: frames store no gravity, like NYU's) | noisy "
                                     "(an accelerometer-like up, 1-3° off)."),
    version: str = typer.Option("", "--version",
                                help="Generator version to reproduce (default: the current one)."),
    calibration: bool = typer.Option(True, "--calibration/--no-calibration",
                                     help="Report the NYU calibration statistics of the project's evaluation "
                                          "code (bbox occupancy, sensor freespace ...; ~2x the time)."),
    jobs: int = typer.Option(0, "--jobs", "-j", help="Worker processes (default: all cores)."),
    workspace: Optional[str] = WorkspaceOpt,
) -> None:
    """Generate the SynthRooms benchmark (rooms, furniture, Kinect RGB-D, complete 3D ground truth)."""
    from scenelib.synth import GENERATOR_VERSION, PRESETS, VERSIONS
    from scenelib.synth.stats import summarize

    if scenes < 1:
        raise ValueError(f"--scenes must be at least 1, got {scenes}")
    if start < 0:
        raise ValueError(f"--start must be >= 0, got {start}")
    version = version or GENERATOR_VERSION
    if version not in VERSIONS:
        raise ValueError(f"--version must be one of {', '.join(VERSIONS)}, got {version!r}")
    if difficulty not in PRESETS[version]:
        raise ValueError(f"--difficulty must be one of {', '.join(PRESETS[version])}, got {difficulty!r}")
    modes = ("legacy",) if version == "synthrooms/3" else ("none", "noisy")
    if version == "synthrooms/3" and gravity == "none":
        gravity = "legacy"  # that version's frames always carry its own gravity reading
    if gravity not in modes:
        raise ValueError(f"--gravity must be one of {', '.join(modes)} for {version}, got {gravity!r}")
    w, h = parse_size(size)
    jobs = jobs or (os.cpu_count() or 1)
    url = workspace_url(workspace)
    from storage import Workspace

    Workspace(url).dataset(dataset, create=True)  # fail early on a bad workspace / dataset name
    cfg_kw = {"width": w, "height": h, "difficulty": difficulty, "prefix": dataset, "version": version,
              "gravity": gravity, "calibrate": calibration}

    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    console = Console(stderr=True)
    t0 = time.perf_counter()
    with Progress(TextColumn("[bold]synth"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                  console=console, disable=not console.is_terminal) as bar:
        task = bar.add_task("synth", total=scenes)
        rows = run_synth(url, dataset, scenes, seed, cfg_kw, min(jobs, scenes), start,
                         progress=lambda done, total: bar.update(task, completed=done))
    dt = time.perf_counter() - t0
    gen = sum(r["generate_s"] for r in rows) / max(len(rows), 1)
    typer.echo(f"generated {len(rows)} scenes ({version}, gravity {gravity}) into dataset {dataset!r} in {dt:.1f} s "
               f"({len(rows) / dt:.2f} scenes/s with {min(jobs, scenes)} jobs, {w}x{h}; "
               f"{gen:.2f} s to generate a scene)")
    for split in sorted({r["split"] for r in rows}):
        sm = summarize([r["stats"] for r in rows if r["split"] == split])
        typer.echo(calibration_report(split, sm))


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
    return "\n".join(lines)
