"""``scene3d report``: the dashboard of a run (:func:`service.report.build_report`) and its
tables in the terminal, at most 100 columns wide."""

from __future__ import annotations

import typer

from service.workspace import workspace_url

from ..app import WorkspaceOpt, app


@app.command("report")
def report(run_id: list[str] = typer.Option(None, "--run-id",
                                            help="The run to report, then runs to compare it with "
                                                 "(default: the latest run, compared with the one before)."),
           dataset: str = typer.Option(None, "--dataset", "-d",
                                       help="Without --run-id: the latest run of this dataset; its trends."),
           out: str = typer.Option(None, "--out", help="HTML file to write (default: reports/<run>.html); "
                                                       "image pages go to <name>_files/."),
           images: bool = typer.Option(True, "--images/--no-images", help="Write the per-image pages."),
           workspace: str = WorkspaceOpt) -> None:
    """Print the paper's tables and the comparison, write the HTML dashboard (+ .md, .csv)."""
    from service.report import build_report
    from storage import Workspace

    res = build_report(Workspace(workspace_url(workspace)), list(run_id or []), out, dataset=dataset,
                       images=images)
    typer.echo(res["text"])
    typer.echo(f"report: {res['paths']['html']} ({res['image_pages']} image pages in "
               f"{res['paths']['files']}; + .md, .csv)")
