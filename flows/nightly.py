"""The ``nightly`` flow: evaluate a dataset, then build its report (the scheduled run).

Each night gets its own run id (``nightly-<dataset>-<date>``), so a re-trigger
on the same day resumes that night's run instead of starting over.
"""

from __future__ import annotations

from datetime import datetime, timezone

from prefect import flow

from flows.evaluate import evaluate_dataset
from flows.report import report_flow

__all__ = ["nightly"]


@flow(name="nightly")
def nightly(dataset: str = "synthrooms", model_id: str | None = None, split: str | None = "test",
            limit: int | None = None, proposals: str = "auto", workers: int | None = None,
            scheduler: str | None = None, run_id: str | None = None, configs: dict[str, dict] | None = None,
            workspace: str | None = None, methods: list[str] | None = None) -> dict:
    """Evaluate ``dataset`` (resumable) and write the report of that run.

    Stage outputs are shared by runs, so a night whose code, configs, models and images
    did not change computes nothing; ``methods`` limits the run to what they read (default:
    every default stage).

    Returns
    -------
    dict
        ``{"run": <evaluate summary without per-stage outcomes>, "report": <paths>}``
    """
    run_id = run_id or f"nightly-{dataset}-{datetime.now(timezone.utc):%Y%m%d}"
    res = evaluate_dataset(dataset=dataset, model_id=model_id, run_id=run_id, limit=limit, split=split,
                           proposals=proposals, workers=workers, scheduler=scheduler, configs=configs,
                           workspace=workspace, methods=methods)
    rep = report_flow(run_ids=[run_id], workspace=workspace)
    run = {k: v for k, v in res.items() if k not in ("outcomes",)}
    return {"run": run, "report": rep["paths"]}


if __name__ != "flows.nightly":
    # Loaded from its file path (prefect.yaml entrypoint): use the package module's flow
    # (see the end of flows/evaluate.py).
    from flows import nightly as _package_module

    nightly = _package_module.nightly
