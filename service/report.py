"""The report of a run: the HTML dashboard (:mod:`service.dashboard`), the paper's tables as
CSV / Markdown beside it, and the object retrieval confusion matrices (paper Fig. 6c)."""

from __future__ import annotations

import io
import json

import numpy as np

from scenelib.jsonsafe import to_jsonable

from .errors import UserError

__all__ = ["build_report", "confusion_csv", "confusion_png", "write_retrieval_confusion"]


def build_report(ws, run_ids: list[str] | None = None, out: str | None = None, *, dataset: str | None = None,
                 images: bool = True) -> dict:
    """Write the dashboard of a run (:mod:`service.dashboard`) with ``.md`` / ``.csv`` tables beside it.

    Parameters
    ----------
    run_ids : the run reported, then the runs it is compared with (default: the latest
        run of ``dataset``, compared with the run before it)
    out : the ``.html`` file (default ``reports/<run>.html``); image pages go to ``<stem>_files/``
    images : whether to write the per-image pages

    Returns
    -------
    dict with ``paths`` (html, md, csv, files, confusion_*), ``text`` (the terminal tables,
    at most 100 columns), ``markdown`` (the headline table), ``tables``, ``run_id``,
    ``compared`` and ``seconds`` (build time per phase)
    """
    import fsspec

    from scenelib.evaluation.tables import to_csv, to_markdown

    from .dashboard import build_dashboard
    from .dashboard.build import resolve_runs

    if out is not None and not out.endswith(".html"):
        raise UserError(f"--out must name an .html file, got {out!r}")
    primary = resolve_runs(ws, list(run_ids or []), dataset)[0]
    base = out[: -len(".html")] if out else f"{ws.reports_dir}/{primary}"
    confusion = write_retrieval_confusion(ws, [primary], base)
    dash = build_dashboard(ws, list(run_ids or []), dataset=dataset, out=base + ".html", confusion=confusion,
                           images=images)
    paths = {"html": dash.html, "files": dash.folder, "md": base + ".md", "csv": base + ".csv"}
    texts = {"md": f"# scene3d report — {primary}\n\n" + to_markdown(dash.tables), "csv": to_csv(dash.tables)}
    for k, text in texts.items():
        with fsspec.open(paths[k], "w") as fh:
            fh.write(text)
    paths.update({f"confusion_{k}": v for k, v in confusion.items()})
    return {"paths": paths, "text": dash.text, "markdown": dash.headline_markdown, "tables": dash.tables,
            "run_id": primary, "compared": dash.compared, "image_pages": dash.image_pages, "seconds": dash.seconds}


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
