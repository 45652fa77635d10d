"""``scene3d import-nyu``, ``scene3d import-frames`` and ``scene3d datasets``."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Optional

import typer

from service.workspace import workspace_url

from ..app import WorkspaceOpt, app


@contextmanager
def _progress(label: str):
    """A rich progress bar on stderr; yields a ``progress(done, total, image_id)`` callback."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    console = Console(stderr=True)
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), TextColumn("{task.fields[image]}"), console=console,
                  transient=False, disable=not console.is_terminal) as bar:
        task = bar.add_task(label, total=None, image="")

        def update(done: int, total: int, image_id: str) -> None:
            bar.update(task, completed=done, total=total, image=image_id)

        yield update


def _report(summary) -> None:
    splits = ", ".join(f"{k}: {v}" for k, v in sorted(summary.splits.items())) or "none"
    typer.echo(f"imported {summary.n_images} images into dataset {summary.dataset!r} ({splits})"
               + (f"; {summary.n_gt} with 3D ground truth" if summary.n_gt else ""))
    for note in summary.notes:
        typer.echo(f"note: {note}")


@app.command("import-nyu")
def import_nyu_cmd(
    mat: str = typer.Option(..., "--mat", help="nyu_depth_v2_labeled.mat (MATLAB v7.3 / HDF5)."),
    splits: Optional[str] = typer.Option(None, "--splits", help="NYU splits.mat (795 train / 654 test)."),
    annotations: Optional[str] = typer.Option(None, "--annotations",
                                              help="Folder of Guo & Hoiem 3D annotation .mat files."),
    dataset: str = typer.Option("nyu", "--dataset", help="Dataset name in the workspace."),
    limit: Optional[int] = typer.Option(None, "--limit", min=1, help="Import only the first N images."),
    workspace: Optional[str] = WorkspaceOpt,
) -> None:
    """Import NYU Depth v2's labelled set (streamed, one image at a time)."""
    from storage import Workspace
    from storage.importers import import_nyu

    ws = Workspace(workspace_url(workspace))
    with _progress("import-nyu") as cb:
        summary = import_nyu(ws, mat, splits=splits, annotations=annotations, dataset=dataset,
                             limit=limit, progress=cb)
    _report(summary)


@app.command("import-frames")
def import_frames_cmd(
    directory: str = typer.Argument(..., metavar="DIR",
                                    help="A frame folder (rgb.png, depth.png, camera.json) or a folder of them."),
    dataset: str = typer.Option("frames", "--dataset", help="Dataset name in the workspace."),
    split: str = typer.Option("all", "--split", help="Split given to the imported frames."),
    workspace: Optional[str] = WorkspaceOpt,
) -> None:
    """Import RGB-D frame folders (rgb + 16-bit depth PNG in mm + camera.json)."""
    from storage import Workspace
    from storage.importers import import_frames

    ws = Workspace(workspace_url(workspace))
    with _progress("import-frames") as cb:
        summary = import_frames(ws, directory, dataset=dataset, split=split, progress=cb)
    _report(summary)


@app.command("datasets")
def datasets_cmd(
    dataset: Optional[str] = typer.Option(None, "--dataset", help="Show one dataset's images per split."),
    workspace: Optional[str] = WorkspaceOpt,
) -> None:
    """List the workspace's datasets and their images per split."""
    from storage import Workspace

    ws = Workspace(workspace_url(workspace))
    names = [dataset] if dataset else ws.list_datasets()
    if not names:
        typer.echo(f"no datasets in workspace {ws.url}")
    for name in names:
        ds = ws.dataset(name)  # DatasetNotFound names the dataset
        counts = ds.splits()
        total = sum(counts.values())
        detail = ", ".join(f"{k}: {v}" for k, v in counts.items()) or "no complete images"
        typer.echo(f"{name}: {total} images ({detail})")
