"""The report of some runs: the paper's tables from the metrics Parquet, written as
CSV / Markdown / a static HTML dashboard (``reports/<run>.html``), and the object
retrieval confusion matrices (paper Fig. 6c)."""

from __future__ import annotations

import io
import json

import numpy as np

from scenelib.jsonsafe import to_jsonable

from .errors import UserError

__all__ = ["build_report", "confusion_csv", "confusion_png", "write_retrieval_confusion"]


def _latest_run(table) -> str:
    import pyarrow.compute as pc

    i = pc.index(table["created_at"], pc.max(table["created_at"])).as_py()
    return table["run_id"][i].as_py()


def build_report(ws, run_ids: list[str] | None = None, out: str | None = None) -> dict:
    """Read rows, make the tables, write ``.html``/``.md``/``.csv``; return paths and the text."""
    import fsspec

    from scenelib.evaluation.tables import plot_pngs, summarize, to_csv, to_html, to_markdown, to_text

    table = ws.read_metrics(run_ids or None)
    if table.num_rows == 0:
        which = f"runs {', '.join(run_ids)}" if run_ids else "the workspace"
        raise UserError(f"no metric rows in {which} (run `scene3d evaluate` first)")
    if not run_ids:
        run_ids = [_latest_run(table)]
        table = ws.read_metrics(run_ids)
    missing = sorted(set(run_ids) - set(table["run_id"].to_pylist()))
    if missing:
        raise UserError(f"no metric rows for run(s) {', '.join(missing)}")
    tables = summarize(table.to_pylist())
    name = "+".join(run_ids)
    base = out[: -len(".html")] if out and out.endswith(".html") else (out or f"{ws.reports_dir}/{name}")
    notes = [f"runs: {', '.join(run_ids)}",
             "Pixels and voxels are pooled over the dataset (Σnum/Σden); segmentation MeanCov is the "
             "mean of per-image values (RMRC); layout error is in percent."]
    paths = {"html": base + ".html", "md": base + ".md", "csv": base + ".csv"}
    texts = {"html": to_html(tables, title=f"scene3d report — {name}", notes=notes, images=plot_pngs(tables)),
             "md": f"# scene3d report — {name}\n\n" + to_markdown(tables), "csv": to_csv(tables)}
    for k, p in paths.items():
        with fsspec.open(p, "w") as fh:
            fh.write(texts[k])
    # paper Fig. 6c: top-1 / top-10 retrieval confusion
    paths.update({f"confusion_{k}": v for k, v in write_retrieval_confusion(ws, run_ids, base).items()})
    return {"paths": paths, "text": to_text(tables), "tables": tables}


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
