"""``scene3d train``: fit the pre-processing classifiers and the layout plane SVMs,
then the object models, on a dataset's train split and store them in the workspace
(:func:`service.train.train_workspace`; arrays + JSON).

The training figures (held-out per-class accuracy of the structure
classifier, boundary accuracy / precision / recall, per-class plane-SVM
precision / recall) are stored beside the models as the part
``training_report`` and written to ``reports/train-<model-id>.json``.
"""

from __future__ import annotations

import typer

from service.workspace import workspace_url

from ..app import WorkspaceOpt, app


@app.command("train")
def train(dataset: str = typer.Option("synthrooms", "--dataset", "-d", help="Dataset name in the workspace."),
          model_id: str = typer.Option("default", "--model-id", "-m", help="Id to store the models under."),
          limit: int = typer.Option(None, "--limit", help="Use only the first N train images."),
          workspace: str = WorkspaceOpt) -> None:
    """Train the boundary / structure-class classifiers and the five plane SVMs on the train split."""
    from service.train import _summary, summary_lines, train_workspace
    from storage import Workspace

    ws = Workspace(workspace_url(workspace))
    typer.echo(f"training model {model_id!r} on {dataset}/train")
    report = train_workspace(ws, dataset, model_id, limit=limit, echo=typer.echo)
    typer.echo(_summary(report))
    typer.echo("\n".join(summary_lines(report["objects"])))
    typer.echo(f"stored model {model_id!r}: boundary, structure, plane_svms, training_report")
