"""``scene3d synth``: generate the SynthRooms benchmark into the workspace
(:func:`service.synth.run_synth`: a process pool of :func:`service.synth.make_one`)."""

from __future__ import annotations

import os
import time
from typing import Optional

import typer

from service.workspace import workspace_url

from ..app import WorkspaceOpt, app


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
    from service.synth import calibration_report, parse_size, run_synth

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
