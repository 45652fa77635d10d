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


def runs_lines(rows: list[dict], width: int = 100) -> list[str]:
    """The runs table as text lines of at most ``width`` columns: per run one line (id in
    full, dataset / split, code version), then one line per attempt, oldest first."""
    from service.records import format_duration

    if not rows:
        return ["no runs yet (scene3d evaluate)"]
    low = "0000"

    def when(r: dict) -> str:
        t = r.get("started_at")
        return t.isoformat() if t is not None else low

    by_run: dict[str, list[dict]] = {}
    for r in sorted(rows, key=when):
        by_run.setdefault(str(r["run_id"]), []).append(r)
    head = (f"  {'attempt':22s} {'started (UTC)':16s} {'took':>7s} {'status':11s} "
            f"{'ok':>5s} {'fail':>5s} {'reused':>6s} {'computed':>8s} {'reused':>7s}")
    lines = [f"{'':61s} {'images':>18s} {'stages':>16s}", head.rstrip()]
    for run_id, attempts in by_run.items():
        last = attempts[-1]
        where = f"{last.get('dataset') or '?'}/{last.get('split') or '?'}"
        code = str(last.get("code_version") or "")
        first = f"{run_id}  {where}"
        if code and len(first) + 8 + len(code) <= width:
            first += f"  code {code}"
        lines.append(first)
        for r in attempts:
            t = r.get("started_at")
            started = f"{t:%Y-%m-%d %H:%M}" if t is not None else "-"
            dur = r.get("duration_s")
            if dur is None and r.get("started_at") is not None and r.get("ended_at") is not None:
                dur = (r["ended_at"] - r["started_at"]).total_seconds()

            def num(k: str) -> str:
                return "-" if r.get(k) is None else str(r[k])

            lines.append(f"  {str(r.get('attempt') or '-'):22s} {started:16s} {format_duration(dur):>7s} "
                         f"{str(r.get('status') or '-'):11s} {num('n_ok'):>5s} {num('n_failed'):>5s} "
                         f"{num('n_reused'):>6s} {num('stages_computed'):>8s} {num('stages_reused'):>7s}")
    return lines


@app.command("runs")
def runs_cmd(workspace: str = WorkspaceOpt) -> None:
    """List the runs of the workspace, each attempt on its own line: when it started, how long
    it took, its status, images ok / failed / reused (every stage reused), stages computed /
    reused."""
    from storage import Workspace

    for line in runs_lines(Workspace(workspace_url(workspace), create=False).read_runs().to_pylist()):
        typer.echo(line)
