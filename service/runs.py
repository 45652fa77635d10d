"""Planning a run and the in-process evaluation.

A run's inputs (dataset, split, images, run id, model id, stages, config overrides,
``force``) are resolved here into a :class:`tasks.run.RunSpec`, with one clear
``ValueError`` for a bad one before any flow starts (:func:`prepare_run`); the
orchestrated run (``flows.evaluate``) then executes it. :func:`run_plain_evaluation`
runs the same stages with the same configs in this process, one image after another
(:func:`tasks.frame.run_frame`), storing only the metric rows — for debugging a stage
or timing it without the orchestration.
"""

from __future__ import annotations

import datetime as _dt
import time
from datetime import datetime

from storage import Workspace
from tasks.registry import default_stages, downstream, registered
from tasks.run import RunSpec

from .errors import UserError

__all__ = ["PIPELINE_METHODS", "build_spec", "default_run_id", "parse_settings", "prepare_run",
           "resolve_model_id", "run_plain_evaluation"]


def default_run_id(dataset: str, split: str | None) -> str:
    return f"{dataset}-{split or 'all'}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"


def build_spec(*, workspace: str, dataset: str, run_id: str, stages: list[str] | None = None,
               configs: dict[str, dict] | None = None, model_id: str | None = None, seed: int = 0,
               force: str | list[str] | None = None, proposals: str = "auto",
               methods: list[str] | None = None) -> RunSpec:
    """Resolve stage names (or methods), config overrides and ``force`` into a :class:`RunSpec`.

    Parameters
    ----------
    stages : list of str, optional
        Stages to run (their inputs are added); default every registered stage.
    methods : list of str, optional
        Instead of ``stages``: the methods (and evaluations) to score; the run has the
        stages they read (:func:`tasks.frame.plan_methods`).
    configs : dict, optional
        ``{stage: {field: value}}`` overrides of the stages' default configs.
    force : str or list of str, optional
        Recompute these stages and everything downstream of them.
    proposals : {"auto", "annotated"}
        Sets the ``proposals`` field of every stage config that has one.
    """
    from tasks.frame import plan

    ordered, cfgs = plan(stages, configs, proposals, methods)
    chosen = {s.name for s in ordered}
    forced: set[str] = set()
    for f in ([force] if isinstance(force, str) else list(force or [])):
        if f not in chosen:
            raise ValueError(f"--force {f!r}: not a stage of this run ({', '.join(s.name for s in ordered)})")
        forced |= downstream(ordered, f)
    return RunSpec(workspace=workspace, dataset=dataset, run_id=run_id, stages=tuple(ordered),
                   configs=cfgs, model_id=model_id, seed=seed, force=frozenset(forced))


def prepare_run(*, workspace: str | None, dataset: str, split: str | None, limit: int | None,
                image_ids: list[str] | None, run_id: str | None, model_id: str | None,
                stages: list[str] | None, configs: dict | None, seed: int, force, proposals: str,
                methods: list[str] | None = None):
    """Resolve a run's inputs, raising ``ValueError`` for any bad one *before* a flow starts.

    The model id is resolved only when a stage of the run uses trained models (a run of
    baselines needs none).

    Returns
    -------
    (workspace, url, image ids, run id, model id, RunSpec)
    """
    from .workspace import workspace_url

    url = workspace_url(workspace)
    ws = Workspace(url)
    ds = ws.dataset(dataset)
    split = split or None
    ids = list(image_ids) if image_ids else ds.image_ids(split=split)
    if limit is not None:
        if limit < 1:
            raise ValueError(f"--limit must be >= 1, got {limit}")
        ids = ids[:limit]
    if not ids:
        raise ValueError(f"dataset {dataset!r} has no complete images" + (f" in split {split!r}" if split else ""))
    run_id = run_id or default_run_id(dataset, split)
    from tasks.frame import plan

    planned, _ = plan(stages, configs, proposals, methods)
    model_id = resolve_model_id(ws, model_id, [s.name for s in planned])
    spec = build_spec(workspace=url, dataset=dataset, run_id=run_id, stages=stages, configs=configs,
                      model_id=model_id, seed=seed, force=force, proposals=proposals, methods=methods)
    if model_id and any(s.load_models is not None for s in spec.stages) and model_id not in ws.list_models():
        raise ValueError(f"model {model_id!r} is not in workspace {url} "
                         f"(models: {', '.join(ws.list_models()) or 'none'}; train with `scene3d train`)")
    return ws, url, ids, run_id, model_id, spec


def resolve_model_id(ws, model_id: str | None, stages: list[str] | None = None) -> str | None:
    """The model id to use: the given one, else — when a stage of the run needs
    trained models — the workspace's only model (or the one named ``default``);
    ``None`` when no stage of the run uses models."""
    reg = registered()
    names = list(stages) if stages is not None else default_stages()
    if not any(reg[n].load_models is not None for n in names if n in reg):
        return None
    if model_id:
        return model_id
    models = ws.list_models()
    if "default" in models:
        return "default"
    if len(models) == 1:
        return models[0]
    raise ValueError("no --model-id given and the workspace has "
                     + (f"several models ({', '.join(models)}): pick one" if models
                        else "no trained models: run `scene3d train` first"))


def parse_settings(settings: list[str] | None = None, config_file: str | None = None) -> dict[str, dict]:
    """Config overrides from ``--config FILE.json`` and ``--set stage.field=value``, each
    value checked and typed by its field (:func:`tasks.registry.parse_overrides`).

    >>> parse_settings(["layout.nms_dist=0.3", "scoring.baselines=sensor"])
    {'layout': {'nms_dist': 0.3}, 'scoring': {'baselines': ('sensor',)}}
    """
    from tasks.registry import parse_overrides

    return parse_overrides(settings, config_file)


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
    import scenelib
    from tasks.run import StageOutcome

    from .records import metric_rows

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
    code = run_code_version(stages) if stages else scenelib.__version__
    started = _now()
    extra = {"run_id": run_id, "dataset": dataset, "split": split, "config_hash": chash, "code_version": code}
    n_ok = n_failed = 0
    t_start = time.perf_counter()
    for i, image_id in enumerate(ids, 1):
        t0 = time.perf_counter()
        errors: list[dict] = []
        where = "evaluate:read"  # what failed, for the error row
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
                except Exception:
                    where = next(s.name for s in stages if s.name not in done)  # the stage that raised
                    raise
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
            errors = [{"image_id": image_id, "stage": where, "message": f"{type(e).__name__}: {e}"}]
        now = _now()
        ws.write_metric_rows([{**r, **extra, "created_at": now} for r in rows], run_id=run_id)
        if errors:
            ws.write_errors([{**e, "created_at": now} for e in errors], run_id=run_id)
        bad = bool(errors)
        n_failed += bad
        n_ok += not bad
        status = f"failed in {errors[0]['stage']}: {errors[0]['message']}" if bad else "ok"
        echo(f"[{i}/{len(ids)}] {image_id}: {status} ({time.perf_counter() - t0:.1f} s)")
    from .records import new_attempt_id

    ended = _dt.datetime.now(_dt.timezone.utc)
    begun = _dt.datetime.fromisoformat(started)
    config = {"stages": stage_cfgs, "methods": methods, "model_id": model_id, "seed": seed,
              "proposals": proposals, "limit": limit, "runner": "plain-loop"}
    ws.compact_metrics(run_id)  # the per-image files -> one row per key
    ws.write_run_record({"run_id": run_id, "attempt": new_attempt_id(begun), "dataset": dataset, "split": split,
                         "config_json": config, "config_hash": chash, "code_version": code,
                         "started_at": begun, "ended_at": ended, "duration_s": (ended - begun).total_seconds(),
                         "n_ok": n_ok, "n_failed": n_failed, "n_reused": 0,
                         "stages_computed": len(stages) * n_ok, "stages_reused": 0, "status": "completed"})
    return {"run_id": run_id, "images": len(ids), "ok": n_ok, "failed": n_failed,
            "seconds": time.perf_counter() - t_start}
