"""``scene3d evaluate``: score registered methods (the baselines first) over a dataset split.

A plain loop over images (the orchestrated, resumable run is ``flows.evaluate``);
the per-image work is :func:`scenelib.evaluation.evaluate_image`, rows go to
the workspace's metrics Parquet via ``Workspace.write_metric_rows``.
"""

from __future__ import annotations

import datetime as _dt
import time

import typer

from ..app import UserError, WorkspaceOpt, app, workspace_url

DEFAULT_METHODS = "sensor,bbox,box_layout,gt_render"


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat()


def run_plain_evaluation(ws, dataset: str, split: str, methods: list[str], *, run_id: str,
                         limit: int | None = None, model_id: str | None = None, seed: int = 0,
                         echo=print) -> dict:
    """Evaluate ``methods`` on every complete image of ``dataset``/``split``; return a summary.

    Failures are per image (recorded as ``status/ok = 0`` rows and error rows), never fatal.
    """
    import scenelib
    from scenelib.config import config_hash
    from scenelib.evaluation import EvalConfig, evaluate_image, get_method

    for m in methods:
        get_method(m)  # unknown method -> ValueError naming the registered ones
    ds = ws.dataset(dataset)
    ids = ds.image_ids(split=split)
    if not ids:
        raise UserError(f"dataset {dataset!r} has no complete images in split {split!r}")
    if limit is not None:
        if limit < 1:
            raise UserError(f"--limit must be a positive number of images, got {limit}")
        ids = ids[:limit]
    cfg = EvalConfig()
    chash = config_hash(cfg)
    models = (lambda name: ws.load_model(model_id, name)) if model_id else None
    started = _now()
    extra = {"run_id": run_id, "dataset": dataset, "split": split, "config_hash": chash,
             "code_version": scenelib.__version__}
    n_ok = n_failed = 0
    t_start = time.perf_counter()
    for i, image_id in enumerate(ids, 1):
        t0 = time.perf_counter()
        try:
            frame = ds.read_frame(image_id)
            gt = ds.read_gt(image_id)
            if gt is None:
                raise ValueError(f"image {image_id!r} has no 3D ground truth")
            rows, errors = evaluate_image(frame, gt, methods, cfg=cfg, models=models, seed=seed)
        except Exception as e:  # a bad image fails alone
            rows = [{"image_id": image_id, "method": m, "family": "status", "metric": "ok",
                     "value": 0.0, "num": 0.0, "den": 1.0} for m in methods]
            errors = [{"image_id": image_id, "stage": "evaluate:read", "message": f"{type(e).__name__}: {e}"}]
        now = _now()
        ws.write_metric_rows([{**r, **extra, "created_at": now} for r in rows], run_id=run_id)
        if errors:
            ws.write_errors([{**e, "created_at": now} for e in errors], run_id=run_id)
        bad = bool(errors)
        n_failed += bad
        n_ok += not bad
        echo(f"[{i}/{len(ids)}] {image_id}: {'failed: ' + errors[0]['message'] if bad else 'ok'} "
             f"({time.perf_counter() - t0:.1f} s)")
    record = {"run_id": run_id, "dataset": dataset, "split": split,
              "config": {"evaluation": {"voxel_size": cfg.voxel_size, "eps_rel": cfg.eps_rel},
                         "methods": methods, "model_id": model_id, "seed": seed, "limit": limit,
                         "runner": "plain-loop"},
              "code_version": scenelib.__version__, "started_at": started, "ended_at": _now(),
              "n_ok": n_ok, "n_failed": n_failed, "n_skipped": 0,
              "status": "ok" if n_failed == 0 else "partial"}
    ws.write_run_record(record)
    return {"run_id": run_id, "images": len(ids), "ok": n_ok, "failed": n_failed,
            "seconds": time.perf_counter() - t_start}


@app.command("evaluate")
def evaluate(dataset: str = typer.Option("synthrooms", "--dataset", "-d", help="Dataset name in the workspace."),
             split: str = typer.Option("test", "--split", help="Split to evaluate."),
             methods: str = typer.Option(DEFAULT_METHODS, "--methods", help="Comma-separated registered methods."),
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
             plain: bool = typer.Option(False, "--plain", help="Plain loop over the methods only (no pipeline, no Prefect/Dask)."),
             workspace: str = WorkspaceOpt) -> None:
    """Run the pipeline (Prefect flow over Dask workers) and score it with the baselines on a dataset split.

    Re-running with the same --run-id computes only what changed or is missing.
    """
    from storage import Workspace

    from scenelib.evaluation.tables import summarize, to_text

    names = [m.strip() for m in methods.split(",") if m.strip()]
    if not names:
        raise UserError("--methods must name at least one method")
    run_id = run_id or f"eval-{dataset}-{split}-{_dt.datetime.now(_dt.timezone.utc):%Y%m%d-%H%M%S}"
    ws = Workspace(workspace_url(workspace))
    if not plain:  # the orchestrated run (flows.evaluate, owned by orchestration)
        from ..evaluate import print_run_summary, run_from_cli

        res = run_from_cli(ws.url, dataset=dataset, split=split, baselines=names, run_id=run_id, limit=limit,
                           model_id=model_id, seed=seed, workers=workers, scheduler=scheduler, force=force,
                           proposals=proposals, settings=settings, config_file=config, echo=typer.echo,
                           granularity=granularity)
        print_run_summary(res, echo=typer.echo)
        typer.echo(to_text(summarize(ws.read_metrics([res["run_id"]]).to_pylist())))
        return
    summary = run_plain_evaluation(ws, dataset, split, names, run_id=run_id, limit=limit,
                                   model_id=model_id, seed=seed, echo=typer.echo)
    typer.echo(f"run {run_id}: {summary['ok']} ok, {summary['failed']} failed of {summary['images']} images "
               f"in {summary['seconds']:.1f} s")
    rows = ws.read_metrics([run_id]).to_pylist()
    typer.echo(to_text(summarize(rows)))
