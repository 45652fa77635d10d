"""Object models on the command line: ``scene3d train-objects`` and the retrieval
confusion matrices of ``scene3d report`` (paper Fig. 6c).

``scene3d train`` calls :func:`train_objects_workspace` after the layout models, so
one ``scene3d train`` trains everything; ``train-objects`` (re)trains only the
object models (codebook, CCA metrics, exemplar library) of a model id.
"""

from __future__ import annotations

import io
import json
import time

import numpy as np
import typer

from scenelib.jsonsafe import to_jsonable

from ..app import UserError, WorkspaceOpt, app, workspace_url

__all__ = ["train_objects_workspace", "write_retrieval_confusion", "confusion_png", "confusion_csv"]


class _TrainImages:
    """Re-iterable (frame, gt) pairs of a dataset's images, read lazily (training reads them twice)."""

    def __init__(self, ds, ids):
        self.ds, self.ids = ds, list(ids)

    def __len__(self) -> int:
        return len(self.ids)

    def __iter__(self):
        for i in self.ids:
            gt = self.ds.read_gt(i)
            yield self.ds.read_frame(i), gt


def train_objects_workspace(ws, dataset: str, model_id: str, *, limit: int | None = None, echo=print,
                            cfg=None) -> dict:
    """Train the object models on ``dataset``'s train split and store them under ``model_id``.

    Stores the parts of :class:`scenelib.training_objects.ObjectModels` (``object_codebook``,
    ``object_library``, ``object_metrics``, ``object_report`` and the region proposals' learned
    merge weights and ranking ``region_merge``, which need the model's pre-processing
    classifiers) and writes the training
    figures to ``reports/train-objects-<model-id>.json``.

    Returns
    -------
    dict, the object training report
    """
    from scenelib.training_objects import ObjectModels, ObjectTrainConfig, train_object_models

    ds = ws.dataset(dataset)
    ids = ds.image_ids(split="train")
    if limit is not None:
        ids = ids[: max(int(limit), 0)]
    if len(ids) < 2:
        raise UserError(f"dataset {dataset!r} has {len(ids)} complete train image(s); object training needs "
                        f"at least 2 (generate some with `scene3d synth`)")
    t0 = time.perf_counter()

    def progress(what: str, k: int) -> None:
        if k % 25 == 0 or k == len(ids):
            echo(f"  objects/{what}: {k}/{len(ids)} images ({time.perf_counter() - t0:.0f} s)")

    from scenelib.training import TrainedModels

    try:  # pre-processing's classifiers (trained by `scene3d train`): the region merge model needs them
        trained = TrainedModels.from_parts(lambda name: ws.load_model(model_id, name))
    except Exception as exc:  # noqa: BLE001
        raise UserError(f"model {model_id!r} has no pre-processing classifiers ({exc}); the region proposals' "
                        f"merge model needs them: run `scene3d train` first") from exc
    models = train_object_models(_TrainImages(ds, ids), cfg or ObjectTrainConfig(), progress=progress,
                                 preprocess_models=trained.preprocess_models, preprocess_cfg=trained.preprocess_cfg)
    models.report = to_jsonable({**models.report, "dataset": dataset, "split": "train", "model_id": model_id,
                                 "seconds": round(time.perf_counter() - t0, 2)}, nonfinite="none")
    for name, (arrays, meta) in models.to_parts().items():
        ws.save_model(model_id, name, arrays, to_jsonable(meta, nonfinite="none"))
    ObjectModels.from_parts(lambda name: ws.load_model(model_id, name))  # the stored form loads
    _write_json(ws, f"train-objects-{model_id}.json", models.report)
    return models.report


def _write_json(ws, name: str, obj) -> str:
    import fsspec

    base = str(ws.reports_dir).rstrip("/")
    fs, path = fsspec.core.url_to_fs(base)
    fs.makedirs(path, exist_ok=True)
    with fs.open(f"{path}/{name}", "w") as fh:
        json.dump(obj, fh, indent=1)
    return f"{base}/{name}"


def summary_lines(report: dict) -> list[str]:
    """Human-readable lines of an object training report."""
    out = [f"object models: {report['regions']} exemplars from {report['images']} images, "
           f"{len(report['categories'])} categories (chance top-1 {report['chance_top1']:.3f})"]
    rm = report.get("region_merge") or {}
    if rm.get("held_out"):
        h = rm["held_out"]
        out.append(f"  region merge weights (pairs of unseen images): accuracy {h['accuracy']:.3f}, precision "
                   f"{h['precision'] or 0:.3f}, recall {h['recall'] or 0:.3f} ({h['pairs']} pairs); ranking from "
                   f"{rm.get('ranking', {}).get('candidates', 0)} candidate regions")
    for m, r in report.get("train_retrieval_cv", {}).items():
        if r.get("top1_acc") is None:
            continue
        out.append(f"  retrieval {m:20s} held-out top-1 {r['top1_acc']:.3f}  top-{r['k']} {r['topk_acc']:.3f} "
                   f"({r['den']} regions)")
    return out


# --------------------------------------------------------------------------- confusion matrices
def confusion_csv(categories: list, top1: np.ndarray, topk: np.ndarray, k: int) -> str:
    """Both matrices as one CSV: ``which,true,<categories...>``."""
    lines = ["which,true," + ",".join(categories)]
    for name, m in (("top1", top1), (f"top{k}", topk)):
        for c, row in zip(categories, np.asarray(m, float)):
            lines.append(f"{name},{c}," + ",".join("" if not np.isfinite(v) else f"{v:.4f}" for v in row))
    return "\n".join(lines) + "\n"


def confusion_png(categories: list, top1: np.ndarray, topk: np.ndarray, k: int, cell: int = 14) -> bytes:
    """Side-by-side top-1 / top-k confusion heat maps (white 0 → black 1, NaN rows grey) as PNG bytes.

    Rows are true categories, columns predicted ones, numbered in the same order.
    """
    from PIL import Image, ImageDraw

    n = len(categories)
    label_w = 8 + 6 * max([len(str(c)) + 3 for c in categories] + [4])
    gap = 20
    W = label_w + 2 * n * cell + gap + 10
    top = 36  # title, then the column numbers (= the row numbers of the labels)
    H = top + n * cell + 10
    img = Image.new("RGB", (W, H), "white")
    d = ImageDraw.Draw(img)
    for p, (title, m) in enumerate((("top-1", top1), (f"top-{k}", topk))):
        x0 = label_w + p * (n * cell + gap)
        d.text((x0, 4), title, fill="black")
        for j in range(n):
            d.text((x0 + j * cell + 2, 20), str(j + 1)[-2:], fill=(90, 90, 90))
        m = np.asarray(m, float)
        for i in range(n):
            for j in range(n):
                v = m[i, j] if m.size else float("nan")
                col = (200, 200, 200) if not np.isfinite(v) else (int(255 * (1 - v)),) * 3
                d.rectangle([x0 + j * cell, top + i * cell, x0 + (j + 1) * cell - 1, top + (i + 1) * cell - 1],
                            fill=col, outline=(230, 230, 230))
    for i, c in enumerate(categories):
        d.text((4, top + i * cell + 1), f"{i + 1} {str(c)[:20]}", fill="black")
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


def write_retrieval_confusion(ws, run_ids: list[str], base: str, *, method: str = "cca:3d+sift",
                              top_categories: int = 15) -> dict:
    """Write the top-1 / top-10 confusion matrices of ``method`` over the runs' ``retrieval_eval`` outputs.

    Files ``<base>-retrieval-confusion.csv`` / ``.png`` / ``.json`` for the
    ``top_categories`` most frequent query categories (the paper shows a subset,
    so rows need not sum to 1). Returns ``{kind: path}``; empty when no run
    has retrieval evaluations.
    """
    import fsspec

    from tasks.retrieval import retrieval_confusion

    res = retrieval_confusion(ws, list(run_ids), method, top_categories=top_categories)
    if res["queries"] == 0:
        return {}
    cats = res["categories"]
    top1, topk = np.asarray(res["top1"], float), np.asarray(res["topk"], float)
    paths = {"csv": f"{base}-retrieval-confusion.csv", "png": f"{base}-retrieval-confusion.png",
             "json": f"{base}-retrieval-confusion.json"}
    with fsspec.open(paths["csv"], "w") as fh:
        fh.write(confusion_csv(cats, top1, topk, res["k"]))
    with fsspec.open(paths["png"], "wb") as fh:
        fh.write(confusion_png(cats, top1, topk, res["k"]))
    with fsspec.open(paths["json"], "w") as fh:
        json.dump(to_jsonable({**res, "runs": list(run_ids)}, nonfinite="none"), fh)
    return paths


@app.command("train-objects")
def train_objects(dataset: str = typer.Option("synthrooms", "--dataset", "-d", help="Dataset name in the workspace."),
                  model_id: str = typer.Option("default", "--model-id", "-m", help="Id to store the models under."),
                  limit: int = typer.Option(None, "--limit", help="Use only the first N train images."),
                  workspace: str = WorkspaceOpt) -> None:
    """Train only the object models (codebooks, CCA metrics, exemplar library) on the train split."""
    from storage import Workspace

    ws = Workspace(workspace_url(workspace))
    typer.echo(f"training object models {model_id!r} on {dataset}/train")
    report = train_objects_workspace(ws, dataset, model_id, limit=limit, echo=typer.echo)
    for line in summary_lines(report):
        typer.echo(line)
    typer.echo(f"stored model {model_id!r}: object_codebook, object_library, object_metrics, object_report, "
               f"region_merge")
