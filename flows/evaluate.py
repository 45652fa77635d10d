"""The ``evaluate`` flow: every stage of every image of a dataset, then records.

    evaluate_dataset  (reads the dataset, resolves stages and configs)
      └─ evaluate_images  (Dask task runner: one task per image, ``image/{id}``)
           └─ its stage tasks, nested: preprocess/img ─► layout/img ─► … ─► scoring/img
              (or one Dask task per (image, stage) with ``granularity="stage"``)
      └─ the run's manifest, metric rows, errors, its attempt's runs row, a Prefect artifact

Stage outputs are stored once under their key (config, inputs, image, code,
models) and shared by every run: a run, whatever its id, loads every (image,
stage) whose output is stored under the key it computes and computes the rest —
after a config change, that stage and everything downstream; after new images,
only those; after a crash, what had no output. ``force`` recomputes from a stage
on. Each attempt is one row of the runs table (``running`` when it starts, then
``completed``, ``failed`` or ``interrupted``); at its end the run's metric, error
and manifest partitions hold one row per key, and an attempt that changed nothing
rewrites none of them.
"""

from __future__ import annotations

import time
from typing import Any

from prefect import flow, get_run_logger
from prefect.artifacts import create_markdown_artifact, create_table_artifact
from prefect.exceptions import ExternalSignal
from prefect.futures import as_completed

from scenelib.config import config_to_dict, stable_hash
from service.records import (attempt_row, headline_metrics, image_status, manifest_rows, metric_rows,
                             new_attempt_id, run_record, runs_row, stage_seconds_history, utc_now)
from service.runs import prepare_run
from storage import Workspace
from tasks.keys import run_code_version
from tasks.registry import missing_stages
from tasks.run import RunSpec, StageOutcome, run_image, run_stage, valid_outcomes

from flows.progress import RunProgress

__all__ = ["evaluate_dataset", "evaluate_images", "longest_first"]


def longest_first(pending: dict[str, list[str]], history: dict[tuple[str, str], float]) -> list[str]:
    """Images in the order to hand them out: the longest expected work first.

    Greedy list scheduling (each free worker takes the next image) ends with one worker
    idle while the other finishes its last image; handing out the longest first (LPT)
    leaves the short ones for the end and shrinks that tail. An image's expected work is
    the sum of the last measured seconds of its stages still to compute
    (:func:`service.records.stage_seconds_history`). An image with a stage never measured
    counts as the longest known (new images go early); ties keep the given order.

    Parameters
    ----------
    pending : dict image_id -> stage names still to compute, in the dataset's order
    history : dict (image_id, stage) -> seconds
    """
    est: dict[str, float | None] = {}
    for image_id, stages in pending.items():
        sec = [history.get((image_id, s)) for s in stages]
        est[image_id] = None if any(x is None for x in sec) else float(sum(sec))
    known = [v for v in est.values() if v is not None]
    top = max(known) if known else 0.0
    order = {image_id: k for k, image_id in enumerate(pending)}
    return sorted(pending, key=lambda i: (-(top if est[i] is None else est[i]), order[i]))


def _failed(image_id: str, stage: str, e: BaseException) -> StageOutcome:
    text = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    return StageOutcome(image_id=image_id, stage=stage, status="failed",
                        message=f"{stage}: {type(e).__name__}: {text}")


class _ManifestWriter:
    """Appends the manifest rows of computed outputs while a run goes on, at most one file
    per ``every`` seconds, so that an interrupted run still names what it wrote (the
    whole manifest is merged into one file when the run ends)."""

    def __init__(self, ws: Workspace, run_id: str, attempt: str, every: float = 2.0) -> None:
        self.ws, self.run_id, self.attempt, self.every = ws, run_id, attempt, every
        self.pending: list[StageOutcome] = []
        self.last = time.monotonic()

    def add(self, out: StageOutcome) -> None:
        if out.computed and out.key:
            self.pending.append(out)
        if self.pending and time.monotonic() - self.last >= self.every:
            self.flush()

    def flush(self) -> None:
        if self.pending:
            self.ws.write_manifest_rows(manifest_rows(self.pending, attempt=self.attempt), run_id=self.run_id)
            self.pending = []
        self.last = time.monotonic()


@flow(name="evaluate-images", validate_parameters=False, log_prints=False)
def evaluate_images(spec: RunSpec, image_ids: list[str], granularity: str = "image",
                    attempt: str = "") -> list[StageOutcome]:
    """Run every (image, stage) pair of the run over the flow's task runner; collect outcomes.

    Pairs whose stored output is already valid (:func:`tasks.run.valid_outcomes`)
    are taken as they are, without a task; an image with nothing left to do gets
    no task at all.

    Parameters
    ----------
    granularity : {"image", "stage"}
        What one Dask task is. ``"image"`` (default): one :data:`tasks.run.run_image`
        task per image, whose stages run as nested Prefect stage tasks on the same
        worker — a Prefect task shipped to a Dask worker costs ≈0.13 s here
        (README, Speed), so this keeps orchestration proper near 3.7 % of stage time.
        ``"stage"``: one :data:`tasks.run.run_stage` task per (image, stage),
        chained through their inputs, so the independent stages of one image can
        run on different workers (worth it only with fewer images than workers).

    A task that still fails after its retries (a transient fault that did not go
    away) fails only its image: the stage is recorded as ``failed`` and the
    image's downstream stages as ``skipped``; the run goes on.

    The outputs computed are appended to the run's manifest as they come (``attempt``
    names who computed them), every 2 s at most.
    """
    if granularity not in ("image", "stage"):
        raise ValueError(f"granularity must be 'image' or 'stage', got {granularity!r}")
    logger = get_run_logger()
    progress = RunProgress(spec.run_id, [s.name for s in spec.stages], len(image_ids))
    outcomes: dict[tuple[str, str], StageOutcome] = valid_outcomes(spec, image_ids)
    for (_, stage), out in outcomes.items():
        progress.update(stage, out.status, out.computed)
    manifest = _ManifestWriter(Workspace(spec.workspace), spec.run_id, attempt)

    def record(image_id: str, stage: str, out: StageOutcome) -> None:
        outcomes[(image_id, stage)] = out
        progress.update(stage, out.status, out.computed)
        manifest.add(out)
        if out.status == "failed":
            logger.warning("image %s failed: %s", image_id, out.message)

    pending = {i: [s.name for s in spec.stages if (i, s.name) not in outcomes] for i in image_ids}
    pending = {i: p for i, p in pending.items() if p}
    try:
        history = stage_seconds_history(Workspace(spec.workspace), spec.dataset, [s.name for s in spec.stages])
    except Exception as e:  # noqa: BLE001 - an ordering hint must never fail the run
        logger.warning("no stage timings to order the images by (%s: %s)", type(e).__name__, e)
        history = {}
    image_ids = longest_first(pending, history)

    if granularity == "image":
        futures: dict[Any, str] = {}
        for image_id in image_ids:
            done = {s.name: outcomes[(image_id, s.name)] for s in spec.stages if (image_id, s.name) in outcomes}
            futures[run_image.submit(spec, image_id, done)] = image_id
        for fut in as_completed(list(futures)):
            image_id = futures[fut]
            try:
                outs = fut.result()
                if not (isinstance(outs, list) and all(isinstance(o, StageOutcome) for o in outs)):
                    raise RuntimeError(f"task returned {type(outs).__name__}")
                by_stage = {o.stage: o for o in outs}
            except Exception as e:  # noqa: BLE001 - retries exhausted or the worker kept dying
                by_stage = _image_failed(spec, image_id, outcomes, e)
            for s in spec.stages:
                if (image_id, s.name) not in outcomes:  # valid ones were counted up front
                    record(image_id, s.name, by_stage[s.name])
    else:
        sfutures: dict[Any, tuple[str, str]] = {}
        by_key: dict[tuple[str, str], Any] = dict(outcomes)
        for image_id in image_ids:
            for s in spec.stages:
                if (image_id, s.name) in outcomes:
                    continue  # already valid: no task
                up = {n: by_key[(image_id, n)] for n in s.inputs}
                fut = run_stage.submit(spec, image_id, s.name, up)
                by_key[(image_id, s.name)] = fut
                sfutures[fut] = (image_id, s.name)
        for fut in as_completed(list(sfutures)):
            image_id, stage = sfutures[fut]
            try:
                out = fut.result()
                if not isinstance(out, StageOutcome):
                    raise RuntimeError(f"task returned {type(out).__name__}")
            except Exception as e:  # noqa: BLE001 - retries exhausted or an upstream task crashed
                failed_up = [n for n in spec.stage(stage).inputs
                             if (image_id, n) in outcomes and outcomes[(image_id, n)].status != "ok"]
                out = (StageOutcome(image_id=image_id, stage=stage, status="skipped",
                                    message=f"{stage}: skipped, input stage {failed_up[0]!r} failed")
                       if failed_up else _failed(image_id, stage, e))
            record(image_id, stage, out)
    manifest.flush()
    progress.finish()
    logger.info("run %s: %s", spec.run_id, progress.line())
    order = {s.name: i for i, s in enumerate(spec.stages)}
    return sorted(outcomes.values(), key=lambda o: (o.image_id, order[o.stage]))


def _image_failed(spec: RunSpec, image_id: str, known: dict, e: BaseException) -> dict[str, StageOutcome]:
    """Outcomes of an image whose task failed for good: its valid stages kept, the first
    other stage ``failed`` with the error, the rest ``skipped``."""
    out: dict[str, StageOutcome] = {}
    failed = None
    for s in spec.stages:
        if (image_id, s.name) in known:
            out[s.name] = known[(image_id, s.name)]
        elif failed is None:
            out[s.name] = _failed(image_id, s.name, e)
            failed = s.name
        else:
            out[s.name] = StageOutcome(image_id=image_id, stage=s.name, status="skipped",
                                       message=f"{s.name}: skipped, the image's task failed at {failed!r}")
    return out


def _artifact(run_id: str, record: dict, headline: list[dict]) -> None:
    key = "run-" + "".join(c if c.isalnum() else "-" for c in run_id.lower())
    create_table_artifact(key=key[:100], table=headline or [{"note": "no metric rows"}],
                          description=f"Headline metrics of run `{run_id}`")
    lines = [f"# Run `{run_id}`", "",
             f"dataset `{record['dataset']}` split `{record['split']}`, code `{record['code_version']}`", "",
             f"images: {record['images_ok']} ok, {record['images_failed']} failed, "
             f"{record['images_skipped']} up to date, of {record['images_total']}; "
             f"stages computed {record['stages_computed']}, reused {record['stages_reused']}", "",
             "| method | family | metric | value |", "|---|---|---|---|"]
    lines += [f"| {h['method']} | {h['family']} | {h['metric']} | {h['value']} |" for h in headline]
    create_markdown_artifact(key=(key + "-summary")[:100], markdown="\n".join(lines),
                             description=f"Summary of run `{run_id}`")


@flow(name="evaluate", log_prints=False)
def evaluate_dataset(dataset: str = "synthrooms", model_id: str | None = None, run_id: str | None = None,
                     limit: int | None = None, proposals: str = "auto", split: str | None = "test",
                     workers: int | None = None, scheduler: str | None = None,
                     force: list[str] | None = None, configs: dict[str, dict] | None = None,
                     stages: list[str] | None = None, seed: int = 0,
                     workspace: str | None = None, image_ids: list[str] | None = None,
                     granularity: str = "image", methods: list[str] | None = None) -> dict:
    """Run the pipeline over a dataset split and record metrics, errors and the run.

    Parameters
    ----------
    dataset : str
        Dataset in the workspace.
    model_id : str, optional
        Trained models (``scene3d train``) for the stages that need them.
    run_id : str, optional
        Resume / re-process this run; default a new id ``{dataset}-{split}-{time}``.
    limit : int, optional
        First ``limit`` images (sorted ids) only.
    proposals : {"auto", "annotated"}
    split : str or None
        ``"test"`` by default; ``None`` for every image.
    workers, scheduler
        A local Dask cluster of ``workers`` processes (default one per core), or
        an existing scheduler ``tcp://HOST:PORT``.
    force : list of str, optional
        Recompute these stages and what is downstream, ignoring markers.
    configs : dict, optional
        ``{stage: {field: value}}`` config overrides.
    stages : list of str, optional
        Subset of registered stages (plus their inputs).
    methods : list of str, optional
        Instead of ``stages``: the methods (pipeline methods, registered baselines) and
        evaluations (``retrieval_eval``, ``proposals_eval``) to score; the run executes
        the stages they read and loads models only for those
        (:func:`tasks.frame.plan_methods`). Default: every default stage.
    image_ids : list of str, optional
        Explicit images instead of the split.
    granularity : {"image", "stage"}
        One Dask task per image (default) or per (image, stage); see
        :func:`evaluate_images`.

    Returns
    -------
    dict
        The run record plus ``headline`` metrics and per-image ``statuses``.
    """
    from flows.runtime import task_runner

    logger = get_run_logger()
    ws, url, ids, run_id, model_id, spec = prepare_run(
        workspace=workspace, dataset=dataset, split=split, limit=limit, image_ids=image_ids, run_id=run_id,
        model_id=model_id, stages=stages, configs=configs, seed=seed, force=force, proposals=proposals,
        methods=methods)
    split = split or None
    if missing_stages():
        logger.info("stages not implemented (left out): %s", ", ".join(missing_stages()))
    config = {"stages": {s.name: config_to_dict(spec.configs[s.name]) for s in spec.stages},
              "model_id": model_id, "seed": seed, "proposals": proposals, "limit": limit,
              "force": sorted(spec.force)}
    if methods is not None:
        config["methods"] = list(methods)
    chash = stable_hash(config["stages"])
    code = run_code_version(spec.stages)
    started = utc_now()
    attempt = new_attempt_id(started)
    split_name = split or "all"
    moved = ws.migrate_legacy_outputs()
    if moved:
        logger.info("moved %d stage outputs of the older per-run layout to the shared store", moved)
    ws.write_run_record(attempt_row(run_id=run_id, attempt=attempt, dataset=dataset, split=split_name,
                                    started_at=started, status="running", code_version=code,
                                    config_hash=chash, config=config))
    try:
        runner = task_runner(workers=workers, scheduler=scheduler)
        outcomes = evaluate_images.with_options(task_runner=runner)(spec, ids, granularity, attempt)
        method = "ours_annotated" if proposals == "annotated" else "ours_auto"
        rows = metric_rows(outcomes, run_id=run_id, dataset=dataset, split=split_name,
                           config_hash=chash, code_version=code, method=method)
        ws.write_manifest_rows(manifest_rows(outcomes, attempt=attempt), run_id=run_id, tidy=True)
        ws.merge_metric_rows(rows, run_id=run_id)
        now = utc_now().isoformat()
        errors = [{"run_id": run_id, "image_id": o.image_id, "stage": o.stage, "message": o.message,
                   "created_at": now} for o in outcomes if o.status == "failed"]
        stage_errors = [{"run_id": run_id, "image_id": o.image_id, "stage": str(e.get("stage", o.stage)),
                         "message": str(e.get("message", "")), "created_at": now}
                        for o in outcomes if o.status == "ok" for e in (o.summary or {}).get("errors", [])]
        if errors or stage_errors:
            ws.merge_errors(errors + stage_errors, run_id=run_id)
        statuses = image_status(outcomes)
        record = run_record(run_id=run_id, dataset=dataset, split=split_name, config=config,
                            code_version=code, started_at=started, finished_at=utc_now(),
                            statuses=statuses, outcomes=outcomes, status="completed", attempt=attempt,
                            config_hash=chash)
        ws.write_run_record(runs_row(record))
    except BaseException as e:
        # SIGTERM arrives as SystemExit (flows.runtime.exit_on_sigterm) or, inside a flow run,
        # as Prefect's TerminationSignal; Ctrl-C as KeyboardInterrupt
        status = "interrupted" if isinstance(e, (KeyboardInterrupt, SystemExit, ExternalSignal)) else "failed"
        ws.write_run_record(attempt_row(run_id=run_id, attempt=attempt, dataset=dataset, split=split_name,
                                        started_at=started, status=status, code_version=code,
                                        config_hash=chash, config=config, ended_at=utc_now()))
        ws.compact_runs(run_id)
        raise
    ws.compact_runs(run_id)
    headline = headline_metrics(rows)
    _artifact(run_id, record, headline)
    logger.info("run %s: %d ok, %d failed, %d up to date; %d stages computed, %d reused",
                run_id, record["images_ok"], record["images_failed"], record["images_skipped"],
                record["stages_computed"], record["stages_reused"])
    return dict(record, headline=headline, statuses=statuses,
                outcomes=[o.to_dict() for o in outcomes], stages=[s.name for s in spec.stages],
                missing_stages=missing_stages())


if __name__ != "flows.evaluate":
    # Loaded from its file path (the prefect.yaml entrypoint ``flows/evaluate.py:evaluate_dataset``):
    # hand out the package module's flows, so that everything shipped to Dask workers
    # pickles by reference to the importable ``flows.evaluate``.
    from flows import evaluate as _package_module

    evaluate_dataset = _package_module.evaluate_dataset
    evaluate_images = _package_module.evaluate_images
