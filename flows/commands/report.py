"""``scene3d report``: the paper's tables from the metrics Parquet, printed and written as
CSV / Markdown / a static HTML dashboard (``reports/<run>.html``)."""

from __future__ import annotations

import typer

from ..app import UserError, WorkspaceOpt, app, workspace_url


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
    from .objects import write_retrieval_confusion  # paper Fig. 6c: top-1 / top-10 retrieval confusion

    paths.update({f"confusion_{k}": v for k, v in write_retrieval_confusion(ws, run_ids, base).items()})
    return {"paths": paths, "text": to_text(tables), "tables": tables}


@app.command("report")
def report(run_id: list[str] = typer.Option(None, "--run-id", help="Run(s) to report (default: the latest)."),
           out: str = typer.Option(None, "--out", help="HTML file to write (default: reports/<run>.html)."),
           workspace: str = WorkspaceOpt) -> None:
    """Print the paper's tables (one column per method) and write the HTML/Markdown/CSV report."""
    from storage import Workspace

    res = build_report(Workspace(workspace_url(workspace)), list(run_id or []), out)
    typer.echo(res["text"])
    typer.echo(f"report: {res['paths']['html']} (+ .md, .csv)")
