"""``scene3d train``: fit the pre-processing classifiers and the layout plane SVMs
on a dataset's train split and store them in the workspace (arrays + JSON).

The training figures (held-out per-class accuracy of the structure
classifier, boundary accuracy / precision / recall, per-class plane-SVM
precision / recall) are stored beside the models as the part
``training_report`` and written to ``reports/train-<model-id>.json``.
"""

from __future__ import annotations

import json
import time

import typer

from scenelib.jsonsafe import to_jsonable

from ..app import UserError, WorkspaceOpt, app, workspace_url


def train_workspace(ws, dataset: str, model_id: str, *, limit: int | None = None, echo=print) -> dict:
    """Train on ``dataset``'s train split of workspace ``ws`` and store the models.

    Returns
    -------
    dict, the training report (also stored as the model part ``training_report``)
    """
    from scenelib.training import TrainedModels, train_models

    ds = ws.dataset(dataset)
    ids = ds.image_ids(split="train")
    if limit is not None:
        ids = ids[: max(int(limit), 0)]
    if len(ids) < 2:
        raise UserError(f"dataset {dataset!r} has {len(ids)} complete train image(s); training needs at least 2 "
                        f"(generate some with `scene3d synth`)")
    t0 = time.perf_counter()

    def samples():
        for image_id in ids:
            gt = ds.read_gt(image_id)
            if gt is None:
                echo(f"  {image_id}: no ground truth, skipped")
                continue
            yield ds.read_frame(image_id), gt

    def progress(k: int) -> None:
        if k % 10 == 0 or k == len(ids):
            echo(f"  features: {k}/{len(ids)} images ({time.perf_counter() - t0:.0f} s)")

    models = train_models(samples(), progress=progress)
    models.report = to_jsonable({**models.report, "dataset": dataset, "split": "train", "model_id": model_id,
                                 "seconds": round(time.perf_counter() - t0, 2)}, nonfinite="none")
    for name, (arrays, meta) in models.to_parts().items():
        ws.save_model(model_id, name, arrays, to_jsonable(meta, nonfinite="none"))
    # check the stored form loads (arrays + JSON only)
    TrainedModels.from_parts(lambda name: ws.load_model(model_id, name))
    from .objects import train_objects_workspace  # the object models: codebooks, CCA metrics, exemplar library

    models.report["objects"] = train_objects_workspace(ws, dataset, model_id, limit=limit, echo=echo)
    _write_report(ws, model_id, models.report)
    return models.report


def _write_report(ws, model_id: str, report: dict) -> None:
    import fsspec

    base = str(ws.reports_dir).rstrip("/")
    fs, path = fsspec.core.url_to_fs(base)
    fs.makedirs(path, exist_ok=True)
    with fs.open(f"{path}/train-{model_id}.json", "w") as fh:
        json.dump(report, fh, indent=1)


def _summary(report: dict) -> str:
    s = report["structure_held_out"]
    b = report["boundary_held_out"]
    lines = [f"trained on {report['images']} images in {report['seconds']} s",
             "structure classes (held-out accuracy): " + ", ".join(
                 f"{c} {s.get('accuracy_' + c) if s.get('accuracy_' + c) is None else round(s['accuracy_' + c], 3)}"
                 for c in ("floor", "wall", "ceiling", "object")) + f"; overall {s['overall_accuracy']:.3f}",
             f"boundaries (held-out): accuracy {b['accuracy']:.3f}, precision {b['precision']:.3f}, "
             f"recall {b['recall']:.3f} ({b['pairs']} pairs)"]
    for k, v in report["plane_svms"].items():
        h = v.get("held_out", {})
        fmt = (lambda x: "n/a" if x is None else f"{x:.3f}")
        lines.append(f"plane SVM {k:14s} held-out precision {fmt(h.get('precision'))}, recall "
                     f"{fmt(h.get('recall'))} ({h.get('positives', 0)} of {h.get('candidates', 0)} candidates)")
    return "\n".join(lines)


@app.command("train")
def train(dataset: str = typer.Option("synthrooms", "--dataset", "-d", help="Dataset name in the workspace."),
          model_id: str = typer.Option("default", "--model-id", "-m", help="Id to store the models under."),
          limit: int = typer.Option(None, "--limit", help="Use only the first N train images."),
          workspace: str = WorkspaceOpt) -> None:
    """Train the boundary / structure-class classifiers and the five plane SVMs on the train split."""
    from storage import Workspace

    ws = Workspace(workspace_url(workspace))
    typer.echo(f"training model {model_id!r} on {dataset}/train")
    report = train_workspace(ws, dataset, model_id, limit=limit, echo=typer.echo)
    typer.echo(_summary(report))
    from .objects import summary_lines

    typer.echo("\n".join(summary_lines(report["objects"])))
    typer.echo(f"stored model {model_id!r}: boundary, structure, plane_svms, training_report")
