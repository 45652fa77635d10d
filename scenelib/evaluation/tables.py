"""Metric rows → the paper's tables (one column per method), as text, Markdown, CSV, HTML.

Pooling follows the paper: pixels and voxels are pooled over the dataset
(Σnum / Σden); segmentation MeanCov is the mean of per-image values (RMRC).
Rows are plain dicts (as written to / read from the metrics Parquet).
"""

from __future__ import annotations

import csv
import html
import io
import math
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Iterable

__all__ = ["TableSpec", "TABLES", "Table", "summarize", "to_text", "to_markdown", "to_csv", "to_html",
           "METHOD_ORDER"]

#: columns appear in this order; other methods follow alphabetically
METHOD_ORDER = ("ours_auto", "ours_annotated", "ours_layout", "visible_labeler", "box_layout",
                "sensor", "bbox", "cc_segments", "gt_render")


@dataclass(frozen=True)
class TableSpec:
    family: str
    title: str
    metrics: tuple  # ((metric, row label), ...); empty = every metric present
    pooling: str = "sum"  # "sum": Σnum/Σden; "mean": mean of per-image values
    scale: float = 1.0
    digits: int = 3


TABLES = (
    TableSpec("layout_label", "Layout error (pixel %, 5 classes)",
              (("err_overall", "Overall"), ("err_occluded", "Occluded"), ("err_visible", "Visible")),
              scale=100.0, digits=1),
    TableSpec("layout_depth", "Layout depth error (m)",
              (("err_overall", "Overall"), ("err_occluded", "Occluded"), ("err_visible", "Visible"))),
    TableSpec("frame", "Room frame error (deg)", (("err_deg", "Mean error"),), pooling="mean", digits=2),
    TableSpec("freespace", "Freespace",
              (("precision", "Precision"), ("recall", "Recall"),
               ("precision_eps", "Prec.-eps"), ("recall_eps", "Recall-eps"))),
    TableSpec("occupancy", "Occupancy",
              (("precision", "Precision"), ("recall", "Recall"),
               ("precision_eps", "Prec.-eps"), ("recall_eps", "Recall-eps"))),
    TableSpec("segmentation", "Instance segmentation (RMRC, mean over images)",
              (("mean_cov_weighted", "MeanCovW"), ("mean_cov_unweighted", "MeanCovU")), pooling="mean"),
    TableSpec("retrieval", "Region retrieval accuracy",
              (("top1_acc", "Top-1 (1-NN)"), ("top10_acc", "Top-10"))),
    TableSpec("proposals", "Region proposals (GT objects recalled)",
              (("recall_iou50", "Recall@IoU0.5"), ("recall_iou70", "Recall@IoU0.7"),
               ("mean_best_iou", "Mean best IoU"))),
    TableSpec("timing", "Seconds per image", (), digits=3),
    TableSpec("status", "Images scored ok (fraction)", (("ok", "ok"),), digits=3),
)


@dataclass
class Table:
    spec: TableSpec
    columns: list[str]
    rows: list[tuple[str, str, list[float]]]  # (metric, label, values per column)
    n_images: list[int] = field(default_factory=list)

    @property
    def title(self) -> str:
        return self.spec.title


def _rank(method: str) -> tuple:
    return (METHOD_ORDER.index(method), "") if method in METHOD_ORDER else (len(METHOD_ORDER), method)


def _order(columns: Iterable[str]) -> list[str]:
    """Known methods first (METHOD_ORDER), then the rest; ``method [run]`` columns grouped by method."""
    return sorted(set(columns), key=lambda c: (_rank(c.split(" [")[0]), c))


def _is_nan(x) -> bool:
    return x is None or (isinstance(x, float) and math.isnan(x))


def summarize(rows: Iterable[dict], *, tables: tuple = TABLES) -> list[Table]:
    """The paper's tables from metric rows (dicts with method, family, metric, value, num, den).

    With rows of several runs (a ``run_id`` key), columns are ``method [run]``.
    Families without rows are left out.
    """
    rows = list(rows)
    runs = {r.get("run_id") for r in rows}
    multi = len(runs) > 1

    def col(r):
        return f"{r['method']} [{r.get('run_id')}]" if multi else r["method"]

    by_fam: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        by_fam[r["family"]].append(r)
    out = []
    for spec in tables:
        frows = by_fam.get(spec.family)
        if not frows:
            continue
        cols = _order(col(r) for r in frows)
        metrics = spec.metrics or tuple((m, m) for m in sorted({r["metric"] for r in frows}))
        acc: dict[tuple[str, str], list[dict]] = defaultdict(list)
        images: dict[str, set] = defaultdict(set)
        for r in frows:
            acc[(r["metric"], col(r))].append(r)
            images[col(r)].add(r.get("image_id"))
        table_rows = []
        for metric, label in metrics:
            vals = []
            for c in cols:
                rs = acc.get((metric, c), [])
                vals.append(_pool(rs, spec.pooling) * spec.scale if rs else math.nan)
            if any(not math.isnan(v) for v in vals):
                table_rows.append((metric, label, vals))
        if table_rows:
            out.append(Table(spec, cols, table_rows, [len(images[c]) for c in cols]))
    return out


def _pool(rs: list[dict], pooling: str) -> float:
    if pooling == "mean":
        vals = [float(r["value"]) for r in rs if not _is_nan(r.get("value"))]
        return sum(vals) / len(vals) if vals else math.nan
    num = sum(float(r["num"]) for r in rs if not _is_nan(r.get("num")))
    den = sum(float(r["den"]) for r in rs if not _is_nan(r.get("den")))
    return num / den if den > 0 else math.nan


def _fmt(v: float, digits: int) -> str:
    return "–" if math.isnan(v) else f"{v:.{digits}f}"


def _grid(t: Table) -> list[list[str]]:
    head = [t.spec.family] + t.columns
    body = [[label] + [_fmt(v, t.spec.digits) for v in vals] for _, label, vals in t.rows]
    body.append(["images"] + [str(n) for n in t.n_images])
    return [head] + body


def to_text(tables: list[Table]) -> str:
    """Aligned plain-text tables (what ``scene3d report`` prints)."""
    parts = []
    for t in tables:
        g = _grid(t)
        w = [max(len(r[i]) for r in g) for i in range(len(g[0]))]
        lines = [t.title, "  ".join(c.ljust(w[i]) if i == 0 else c.rjust(w[i]) for i, c in enumerate(g[0]))]
        lines.append("  ".join("-" * x for x in w))
        for r in g[1:]:
            lines.append("  ".join(c.ljust(w[i]) if i == 0 else c.rjust(w[i]) for i, c in enumerate(r)))
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + ("\n" if parts else "")


def to_markdown(tables: list[Table]) -> str:
    parts = []
    for t in tables:
        g = _grid(t)
        lines = [f"### {t.title}", "", "| " + " | ".join(g[0]) + " |",
                 "|" + "|".join(["---"] + ["---:"] * (len(g[0]) - 1)) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in g[1:]]
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"


def to_csv(tables: list[Table]) -> str:
    """Long form: ``family, metric, label, method, value, images`` (value already scaled)."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["family", "metric", "label", "method", "value", "images"])
    for t in tables:
        for metric, label, vals in t.rows:
            for c, v, n in zip(t.columns, vals, t.n_images):
                w.writerow([t.spec.family, metric, label, c, "" if math.isnan(v) else repr(v), n])
    return buf.getvalue()


def to_html(tables: list[Table], *, title: str = "scene3d report", notes: list[str] | None = None,
            images: dict[str, str] | None = None) -> str:
    """A static HTML page of the tables; ``images`` maps a family to a PNG data URI."""
    e = html.escape
    out = ["<!doctype html><html><head><meta charset='utf-8'>", f"<title>{e(title)}</title>",
           "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;margin:.5em 0 1.5em}"
           "td,th{border:1px solid #bbb;padding:.25em .6em;text-align:right}td:first-child,th:first-child"
           "{text-align:left}th{background:#eee}</style></head><body>", f"<h1>{e(title)}</h1>"]
    for n in notes or []:
        out.append(f"<p>{e(n)}</p>")
    for t in tables:
        g = _grid(t)
        out.append(f"<h2>{e(t.title)}</h2><table><tr>" + "".join(f"<th>{e(c)}</th>" for c in g[0]) + "</tr>")
        for r in g[1:]:
            out.append("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>")
        out.append("</table>")
        if images and t.spec.family in images:
            out.append(f"<img alt='{e(t.spec.family)}' src='{images[t.spec.family]}'>")
    out.append("</body></html>")
    return "\n".join(out)


def plot_pngs(tables: list[Table]) -> dict[str, str]:
    """Small bar charts as PNG data URIs, one per table, if matplotlib is installed (else {})."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return {}
    import base64

    out = {}
    for t in tables:
        if t.spec.family in ("timing", "status"):
            continue
        fig, ax = plt.subplots(figsize=(4.5, 2.4), dpi=80)
        n = len(t.columns)
        width = 0.8 / max(n, 1)
        for j, c in enumerate(t.columns):
            ax.bar([i + j * width for i in range(len(t.rows))],
                   [0 if math.isnan(v[j]) else v[j] for _, _, v in t.rows], width, label=c)
        ax.set_xticks([i + 0.4 - width / 2 for i in range(len(t.rows))], [lab for _, lab, _ in t.rows], fontsize=7)
        ax.legend(fontsize=6)
        ax.set_title(t.title, fontsize=8)
        buf = io.BytesIO()
        fig.tight_layout()
        fig.savefig(buf, format="png")
        plt.close(fig)
        out[t.spec.family] = "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()
    return out
