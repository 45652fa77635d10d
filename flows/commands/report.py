"""``scene3d report``: the paper's tables from the metrics Parquet, printed and written as
CSV / Markdown / a static HTML dashboard (``reports/<run>.html``; :func:`service.report.build_report`)."""

from __future__ import annotations

import typer

from service.workspace import workspace_url

from ..app import WorkspaceOpt, app


@app.command("report")
def report(run_id: list[str] = typer.Option(None, "--run-id", help="Run(s) to report (default: the latest)."),
           out: str = typer.Option(None, "--out", help="HTML file to write (default: reports/<run>.html)."),
           workspace: str = WorkspaceOpt) -> None:
    """Print the paper's tables (one column per method) and write the HTML/Markdown/CSV report."""
    from service.report import build_report
    from storage import Workspace

    res = build_report(Workspace(workspace_url(workspace)), list(run_id or []), out)
    typer.echo(res["text"])
    typer.echo(f"report: {res['paths']['html']} (+ .md, .csv)")
