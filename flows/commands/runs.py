"""``scene3d nightly`` (evaluate + report, the scheduled flow, run by hand) and
``scene3d runs`` (the runs table)."""

from __future__ import annotations

import typer

from service.workspace import workspace_url

from ..app import WorkspaceOpt, app


@app.command("nightly")
def nightly_cmd(dataset: str = typer.Option("synthrooms", "--dataset", "-d", help="Dataset name in the workspace."),
                model_id: str = typer.Option(None, "--model-id", help="Trained models (default: the only one)."),
                split: str = typer.Option("test", "--split", help="Split to evaluate."),
                limit: int = typer.Option(None, "--limit", help="Only the first N images."),
                run_id: str = typer.Option(None, "--run-id", help="Default: nightly-<dataset>-<date> (resumable)."),
                workers: int = typer.Option(None, "--workers", help="Local Dask worker processes."),
                scheduler: str = typer.Option(None, "--scheduler", help="Existing Dask scheduler tcp://HOST:PORT."),
                workspace: str = WorkspaceOpt) -> None:
    """Evaluate a dataset (the orchestrated, resumable run) and build its report — what the
    `nightly` deployment of deploy/prefect.yaml runs on its schedule."""
    from datetime import datetime, timezone

    from service.runs import prepare_run

    from ..display import live_progress
    from ..nightly import nightly
    from ..runtime import close_local_cluster, ensure_prefect_api
    from .evaluate import print_run_summary

    url = workspace_url(workspace)
    run_id = run_id or f"nightly-{dataset}-{datetime.now(timezone.utc):%Y%m%d}"
    if workers is not None and scheduler:
        raise ValueError("give either --workers or --scheduler, not both")
    *_, model_id, _ = prepare_run(workspace=url, dataset=dataset, split=split, limit=limit, image_ids=None,
                                  run_id=run_id, model_id=model_id, stages=None, configs=None, seed=0,
                                  force=None, proposals="auto")
    ensure_prefect_api()
    try:
        with live_progress(typer.echo):
            res = nightly(dataset=dataset, model_id=model_id, split=split, limit=limit, workers=workers,
                          scheduler=scheduler, run_id=run_id, workspace=url)
    finally:
        close_local_cluster()
    print_run_summary(res["run"], echo=typer.echo)
    typer.echo(f"report: {res['report']['html']}")


@app.command("runs")
def runs_cmd(workspace: str = WorkspaceOpt) -> None:
    """List the runs of the workspace: id, dataset, images ok / failed / up to date, status, times."""
    from storage import Workspace

    rows = sorted(Workspace(workspace_url(workspace)).read_runs().to_pylist(),
                  key=lambda r: str(r.get("started_at") or ""))
    if not rows:
        typer.echo("no runs yet (scene3d evaluate)")
        return
    typer.echo(f"{'run':40s} {'dataset':14s} {'split':6s} {'ok':>5s} {'fail':>5s} {'uptd':>5s}  "
               f"{'status':24s} started")
    for r in rows:
        typer.echo(f"{str(r['run_id'])[:40]:40s} {str(r['dataset'])[:14]:14s} {str(r['split'])[:6]:6s} "
                   f"{r['n_ok'] or 0:5d} {r['n_failed'] or 0:5d} {r['n_skipped'] or 0:5d}  "
                   f"{str(r['status'])[:24]:24s} {r['started_at']}")
