"""``scene3d train-objects``: (re)train only the object models (codebook, CCA metrics,
exemplar library, region merge model) of a model id.

``scene3d train`` trains them after the layout models, so one ``scene3d train``
trains everything (:func:`service.train.train_objects_workspace`).
"""

from __future__ import annotations

import typer

from service.workspace import workspace_url

from ..app import WorkspaceOpt, app


@app.command("train-objects")
def train_objects(dataset: str = typer.Option("synthrooms", "--dataset", "-d", help="Dataset name in the workspace."),
                  model_id: str = typer.Option("default", "--model-id", "-m", help="Id to store the models under."),
                  limit: int = typer.Option(None, "--limit", help="Use only the first N train images."),
                  workspace: str = WorkspaceOpt) -> None:
    """Train only the object models (codebooks, CCA metrics, exemplar library) on the train split."""
    from service.train import summary_lines, train_objects_workspace
    from storage import Workspace

    ws = Workspace(workspace_url(workspace))
    typer.echo(f"training object models {model_id!r} on {dataset}/train")
    report = train_objects_workspace(ws, dataset, model_id, limit=limit, echo=typer.echo)
    for line in summary_lines(report):
        typer.echo(line)
    typer.echo(f"stored model {model_id!r}: object_codebook, object_library, object_metrics, object_report, "
               f"region_merge")
