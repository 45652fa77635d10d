"""``scene3d evaluate``: score registered methods (the baselines first) over a dataset split.

By default the orchestrated, resumable run (``flows.evaluate``: Prefect over Dask,
stage outputs stored and shared by runs; ``--methods`` runs only the stages the methods
read); ``--plain`` runs the same stages with the same configs in
this process, one image after another (:func:`service.runs.run_plain_evaluation`),
storing only the metric rows (``Workspace.write_metric_rows``) — for debugging a
stage or timing it without the orchestration.
"""

from __future__ import annotations

import datetime as _dt

import typer

from service.errors import UserError
from service.workspace import workspace_url

from ..app import WorkspaceOpt, app

DEFAULT_METHODS = "sensor,bbox,box_layout,gt_render"


def run_from_cli(workspace: str, *, dataset: str, split: str | None, methods: list[str] | None,
                 run_id: str | None, limit: int | None, model_id: str | None, seed: int,
                 workers: int | None, scheduler: str | None, force: list[str] | None,
                 proposals: str, settings: list[str] | None = None, config_file: str | None = None,
                 echo=print, granularity: str = "image") -> dict:
    """What ``scene3d evaluate`` does: the flow with a live progress display.

    ``methods``: the methods and evaluations to score; the run executes only the stages
    they read (``None``: every default stage, scoring the pipeline's methods and the
    default baselines, with the retrieval and proposal evaluations).
    """
    from service.runs import parse_settings, prepare_run

    from ..display import live_progress
    from ..evaluate import evaluate_dataset
    from ..runtime import close_local_cluster, ensure_prefect_api

    configs = parse_settings(settings, config_file)
    if workers is not None and scheduler:
        raise ValueError("give either --workers or --scheduler, not both")
    if workers is not None and workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    if granularity not in ("image", "stage"):
        raise ValueError(f"--granularity must be 'image' or 'stage', got {granularity!r}")
    # bad input -> one clear error before Prefect starts (no flow-failure traceback)
    *_, run_id, model_id, _ = prepare_run(
        workspace=workspace, dataset=dataset, split=split, limit=limit, image_ids=None, run_id=run_id,
        model_id=model_id, stages=None, configs=configs, seed=seed, force=force, proposals=proposals,
        methods=methods)
    ensure_prefect_api()
    try:
        with live_progress(echo):
            return evaluate_dataset(dataset=dataset, model_id=model_id, run_id=run_id, limit=limit,
                                    proposals=proposals, split=split, workers=workers, scheduler=scheduler,
                                    force=force, configs=configs or None, seed=seed, workspace=workspace,
                                    granularity=granularity, methods=methods)
    finally:
        close_local_cluster()


def print_run_summary(res: dict, echo=print) -> None:
    """A few lines about a finished run (for the CLI)."""
    echo(f"run {res['run_id']}: {res['images_ok']} ok, {res['images_failed']} failed, "
         f"{res['images_skipped']} already up to date, of {res['images_total']} images; "
         f"stages computed {res['stages_computed']}, reused {res['stages_reused']}, "
         f"failed {res['stages_failed']}, skipped {res['stages_skipped']} ({res['seconds']:.1f} s)")
    if res.get("missing_stages"):
        echo(f"stages not implemented yet (not run): {', '.join(res['missing_stages'])}")
    bad = [o for o in res.get("outcomes", []) if o["status"] == "failed"]
    for o in bad[:10]:
        echo(f"  failed {o['image_id']}: {o['message']}")
    if len(bad) > 10:
        echo(f"  … and {len(bad) - 10} more (see the errors table)")


@app.command("evaluate")
def evaluate(dataset: str = typer.Option("synthrooms", "--dataset", "-d", help="Dataset name in the workspace."),
             split: str = typer.Option("test", "--split", help="Split to evaluate."),
             methods: str = typer.Option(
                 None, "--methods",
                 help="Comma-separated methods and evaluations to score (e.g. sensor,bbox or ours_auto,retrieval_eval); "
                      "only the stages they read run. Default: the whole pipeline and the baselines "
                      f"{DEFAULT_METHODS} (--plain: those baselines)."),
             run_id: str = typer.Option(None, "--run-id", help="Run id (default: eval-<dataset>-<split>-<time>)."),
             limit: int = typer.Option(None, "--limit", help="Evaluate only the first N images."),
             model_id: str = typer.Option(None, "--model-id", help="Trained models for methods that need them."),
             seed: int = typer.Option(0, "--seed"),
             workers: int = typer.Option(None, "--workers", help="Local Dask worker processes (default: one per core)."),
             scheduler: str = typer.Option(None, "--scheduler", help="Existing Dask scheduler tcp://HOST:PORT."),
             force: list[str] = typer.Option(None, "--force", help="Recompute from this stage on (repeatable)."),
             proposals: str = typer.Option("auto", "--proposals", help="Object proposals: auto | annotated."),
             settings: list[str] = typer.Option(None, "--set", help="Stage config override STAGE.FIELD=VALUE (repeatable)."),
             config: str = typer.Option(None, "--config", help="JSON file {stage: {field: value}} of config overrides."),
             granularity: str = typer.Option("image", "--granularity",
                                             help="One Dask task per image (default) or per image and stage: image | stage."),
             plain: bool = typer.Option(False, "--plain", help="One process, nothing stored: the same stages and configs, no Prefect/Dask."),
             workspace: str = WorkspaceOpt) -> None:
    """Run the pipeline (Prefect flow over Dask workers) and score it with the baselines on a dataset split.

    Re-running with the same --run-id computes only what changed or is missing.
    """
    from storage import Workspace

    from scenelib.evaluation.tables import summarize, to_text

    names = None if methods is None else [m.strip() for m in methods.split(",") if m.strip()]
    if names is not None and not names:
        raise UserError("--methods must name at least one method")
    run_id = run_id or f"eval-{dataset}-{split}-{_dt.datetime.now(_dt.timezone.utc):%Y%m%d-%H%M%S}"
    ws = Workspace(workspace_url(workspace))
    if not plain:  # the orchestrated run (flows.evaluate, owned by orchestration)
        res = run_from_cli(ws.url, dataset=dataset, split=split, methods=names, run_id=run_id, limit=limit,
                           model_id=model_id, seed=seed, workers=workers, scheduler=scheduler, force=force,
                           proposals=proposals, settings=settings, config_file=config, echo=typer.echo,
                           granularity=granularity)
        print_run_summary(res, echo=typer.echo)
        typer.echo(to_text(summarize(ws.read_metrics([res["run_id"]]).to_pylist())))
        return
    ignored = [flag for flag, v in (("--force", force), ("--workers", workers), ("--scheduler", scheduler),
                                    ("--granularity", granularity != "image")) if v]
    if ignored:
        raise UserError(f"--plain runs in this process and stores no stage output: "
                        f"{', '.join(ignored)} do not apply")
    from service.runs import parse_settings, run_plain_evaluation

    names = names if names is not None else DEFAULT_METHODS.split(",")
    summary = run_plain_evaluation(ws, dataset, split, names, run_id=run_id, limit=limit, model_id=model_id,
                                   seed=seed, proposals=proposals,
                                   overrides=parse_settings(settings, config), echo=typer.echo)
    typer.echo(f"run {run_id}: {summary['ok']} ok, {summary['failed']} failed of {summary['images']} images "
               f"in {summary['seconds']:.1f} s")
    rows = ws.read_metrics([run_id]).to_pylist()
    typer.echo(to_text(summarize(rows)))
