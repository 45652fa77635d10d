"""``scene3d demo``: the whole system on a small SynthRooms set, with defaults.

synth → train → evaluate (orchestrated, Prefect + Dask) → report → parse one
test frame to ``.glb`` with a preview PNG. Every step is the public command,
so the demo is also a smoke test of the command line.
"""

from __future__ import annotations

import time
from pathlib import Path

import typer

from service.errors import UserError
from service.workspace import workspace_url

from ..app import WorkspaceOpt, app


def _step(title: str, argv: list[str]) -> None:
    from ..cli import main

    typer.secho(f"\n== {title}: scene3d {' '.join(argv)}", bold=True)
    t = time.perf_counter()
    rc = main(argv)
    if rc != 0:
        raise UserError(f"demo step '{title}' failed with exit code {rc}")
    typer.echo(f"   ({time.perf_counter() - t:.0f} s)")


@app.command()
def demo(
    scenes: int = typer.Option(30, "--scenes", "-n", help="SynthRooms scenes to generate."),
    seed: int = typer.Option(0, "--seed", "-s"),
    size: str = typer.Option("640x480", "--size", help="Image size of the generated frames."),
    limit: int = typer.Option(6, "--limit", help="Test images to evaluate."),
    workers: int = typer.Option(0, "--workers", help="Dask workers (default: one per core)."),
    dataset: str = typer.Option("synthrooms-demo", "--dataset"),
    workspace: str = WorkspaceOpt,
) -> None:
    """Run the whole pipeline on a small SynthRooms set: synth, train, evaluate, report, parse."""
    ws = workspace_url(workspace)
    run_id = f"demo-{dataset}-s{seed}"
    common = ["--workspace", ws]
    _step("generate SynthRooms", ["synth", "--scenes", str(scenes), "--seed", str(seed),
                                  "--dataset", dataset, "--size", size] + common)
    _step("train", ["train", "--dataset", dataset, "--model-id", run_id] + common)
    ev = ["evaluate", "--dataset", dataset, "--split", "test", "--model-id", run_id, "--run-id", run_id,
          "--limit", str(limit)] + (["--workers", str(workers)] if workers else [])
    _step("evaluate (Prefect flow on a Dask LocalCluster)", ev + common)
    out_dir = Path(ws) if "://" not in ws else Path("demo-output")
    _step("report", ["report", "--run-id", run_id, "--out", str(out_dir / "reports" / f"{run_id}.html")] + common)

    from storage import Workspace

    ds = Workspace(ws).dataset(dataset)
    first = ds.image_ids(split="test")[0]
    frame = ds.read_frame(first)
    tmp = out_dir / "demo"
    tmp.mkdir(parents=True, exist_ok=True)
    import numpy as np
    from PIL import Image

    Image.fromarray(frame.rgb).save(tmp / "rgb.png")
    Image.fromarray(np.round(frame.depth * 1000).astype(np.uint16)).save(tmp / "depth.png")
    cam = frame.camera
    _step("parse one frame", ["parse", "--rgb", str(tmp / "rgb.png"), "--depth", str(tmp / "depth.png"),
                              "--intrinsics", f"{cam.fx},{cam.fy},{cam.cx},{cam.cy}",
                              "--model-id", run_id, "--out", str(tmp / "scene.glb"),
                              "--preview", str(tmp / "preview.png")] + common)
    typer.secho(f"\ndemo done: workspace {ws}; model {tmp / 'scene.glb'}; report in {out_dir / 'reports'}",
                bold=True)
