"""``scene3d evaluate``: score registered methods (the baselines first) over a dataset split.

By default the orchestrated, resumable run (``flows.evaluate``: Prefect over Dask,
stage outputs stored); ``--plain`` runs the same stages with the same configs in
this process, one image after another (:func:`tasks.frame.run_frame`), storing
only the metric rows (``Workspace.write_metric_rows``) — for debugging a stage
or timing it without the orchestration.
"""

from __future__ import annotations

import datetime as _dt
import time

import typer

from ..app import UserError, WorkspaceOpt, app, workspace_url

DEFAULT_METHODS = "sensor,bbox,box_layout,gt_render"


#: Methods the scoring stage scores from the pipeline's own stage results (not registered
#: methods): our full model by its proposals, the layout stage alone, the structure labels
#: and their connected components.
PIPELINE_METHODS = ("ours_auto", "ours_annotated", "ours_layout", "visible_labeler", "cc_segments")


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat()


def _plain_plan(methods: list[str], proposals: str, overrides: dict | None):
    """(stages, configs, our method name or None) of a plain evaluation of ``methods``."""
    from scenelib.evaluation import get_method
    from tasks.frame import plan
    from tasks.registry import get_stage

    ours = [m for m in methods if m in PIPELINE_METHODS]
    for m in methods:
        if m not in PIPELINE_METHODS:
            get_method(m)  # unknown method -> ValueError naming the registered ones
    if "ours_auto" in ours and "ours_annotated" in ours:
        raise UserError("ours_auto and ours_annotated are two runs: one with --proposals auto, "
                        "one with --proposals annotated")
    want = {"ours_auto": "auto", "ours_annotated": "annotated"}
    for m in ours:
        if m in want and want[m] != proposals:
            raise UserError(f"method {m} is the pipeline with --proposals {want[m]}, but --proposals is {proposals}")
    overrides = {k: dict(v) for k, v in (overrides or {}).items()}
    baselines = [m for m in methods if m not in PIPELINE_METHODS]
    overrides.setdefault("scoring", {}).setdefault("baselines", baselines)
    if not ours:
        extra = sorted(set(overrides) - {"scoring"})
        if extra:
            raise UserError(f"--set/--config for stage(s) {extra}: the methods {', '.join(methods)} "
                            f"run no pipeline stage")
        return [], {"scoring": get_stage("scoring").make_config(overrides["scoring"])}, None
    stages, configs = plan(None, overrides, proposals)
    return stages, configs, ("ours_annotated" if proposals == "annotated" else "ours_auto")


def run_plain_evaluation(ws, dataset: str, split: str, methods: list[str], *, run_id: str,
                         limit: int | None = None, model_id: str | None = None, seed: int = 0,
                         proposals: str = "auto", overrides: dict | None = None, echo=print) -> dict:
    """Evaluate ``methods`` on every complete image of ``dataset``/``split`` in one process; return a summary.

    Methods of the pipeline (:data:`PIPELINE_METHODS`) run every stage of each image in
    memory (:func:`tasks.frame.run_frame`: the stages, configs and overrides of the
    orchestrated run, nothing stored); the scoring stage then scores them beside the
    registered ``methods``, and the rows are the ones the orchestrated run writes (the
    pipeline's evaluation stages' too). Failures
    are per image (recorded as ``status/ok = 0`` rows and error rows), never fatal.
    """
    from scenelib.config import config_to_dict, stable_hash
    from scenelib.evaluation import EvalConfig, evaluate_image
    from tasks.frame import run_frame
    from tasks.keys import run_code_version
    from tasks.run import StageOutcome

    from ..evaluate import resolve_model_id
    from ..records import metric_rows

    stages, configs, ours = _plain_plan(methods, proposals, overrides)
    ds = ws.dataset(dataset)
    ids = ds.image_ids(split=split)
    if not ids:
        raise UserError(f"dataset {dataset!r} has no complete images in split {split!r}")
    if limit is not None:
        if limit < 1:
            raise UserError(f"--limit must be a positive number of images, got {limit}")
        ids = ids[:limit]
    score_cfg = configs["scoring"]
    eval_cfg = EvalConfig(voxel_size=score_cfg.voxel_size, eps_rel=score_cfg.eps_rel)
    if ours:
        model_id = resolve_model_id(ws, model_id, [s.name for s in stages])
        if model_id not in ws.list_models():
            raise UserError(f"model {model_id!r} is not in workspace {ws.url} "
                            f"(models: {', '.join(ws.list_models()) or 'none'}; train with `scene3d train`)")
    models = (lambda name: ws.load_model(model_id, name)) if model_id else None
    stage_cfgs = {n: config_to_dict(c) for n, c in configs.items()}
    chash = stable_hash(stage_cfgs)
    code = run_code_version(stages) if stages else __import__("scenelib").__version__
    started = _now()
    extra = {"run_id": run_id, "dataset": dataset, "split": split, "config_hash": chash, "code_version": code}
    n_ok = n_failed = 0
    t_start = time.perf_counter()
    for i, image_id in enumerate(ids, 1):
        t0 = time.perf_counter()
        errors: list[dict] = []
        try:
            frame = ds.read_frame(image_id)
            gt = ds.read_gt(image_id)
            if gt is None:
                raise ValueError(f"image {image_id!r} has no 3D ground truth")
            if ours:
                done: list[str] = []
                try:
                    run = run_frame(frame, stages, configs, workspace=ws, model_id=model_id, seed=seed, gt=gt,
                                    progress=lambda name, sec: done.append(name))
                except Exception as e:  # noqa: BLE001 - a bad image fails alone
                    stage = next(s.name for s in stages if s.name not in done)
                    raise RuntimeError(f"{stage}: {type(e).__name__}: {e}") from e
                outcomes = []
                for s in stages:
                    o = StageOutcome(image_id=image_id, stage=s.name, status="ok", computed=True,
                                     seconds=run.seconds[s.name])
                    o.summary = s.summarize(run.results[s.name]) if s.summarize else {}
                    outcomes.append(o)
                rows = metric_rows(outcomes, run_id=run_id, dataset=dataset, split=split,
                                   config_hash=chash, code_version=code, method=ours)
                errors = [{"image_id": image_id, **e} for e in run.results["scoring"].errors]
            else:
                rows, errors = evaluate_image(frame, gt, methods, cfg=eval_cfg, models=models, seed=seed)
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
              "config": {"stages": stage_cfgs, "methods": methods, "model_id": model_id, "seed": seed,
                         "proposals": proposals, "limit": limit, "runner": "plain-loop"},
              "code_version": code, "started_at": started, "ended_at": _now(),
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
             plain: bool = typer.Option(False, "--plain", help="One process, nothing stored: the same stages and configs, no Prefect/Dask."),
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
    ignored = [flag for flag, v in (("--force", force), ("--workers", workers), ("--scheduler", scheduler),
                                    ("--granularity", granularity != "image")) if v]
    if ignored:
        raise UserError(f"--plain runs in this process and stores no stage output: "
                        f"{', '.join(ignored)} do not apply")
    from ..evaluate import parse_settings

    summary = run_plain_evaluation(ws, dataset, split, names, run_id=run_id, limit=limit, model_id=model_id,
                                   seed=seed, proposals=proposals,
                                   overrides=parse_settings(settings, config), echo=typer.echo)
    typer.echo(f"run {run_id}: {summary['ok']} ok, {summary['failed']} failed of {summary['images']} images "
               f"in {summary['seconds']:.1f} s")
    rows = ws.read_metrics([run_id]).to_pylist()
    typer.echo(to_text(summarize(rows)))
