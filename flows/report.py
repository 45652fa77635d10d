"""The ``report`` flow: the paper's tables and the HTML dashboard of some runs,
plus a Prefect markdown artifact with the tables."""

from __future__ import annotations

from prefect import flow, task
from prefect.artifacts import create_markdown_artifact
from prefect.cache_policies import NO_CACHE

__all__ = ["report_flow"]


@task(name="build-report", cache_policy=NO_CACHE)
def build_report_task(url: str, run_ids: list[str], out: str | None) -> dict:
    from service.report import build_report
    from storage import Workspace

    res = build_report(Workspace(url), run_ids, out)
    return {"paths": res["paths"], "text": res["text"]}


@flow(name="report")
def report_flow(run_ids: list[str] | None = None, out: str | None = None, workspace: str | None = None) -> dict:
    """Write ``reports/<runs>.html`` (+ .md, .csv) and return the paths and the text tables."""
    from service.workspace import workspace_url

    res = build_report_task(workspace_url(workspace), list(run_ids or []), out)
    key = "report-" + "".join(c if c.isalnum() else "-" for c in "-".join(run_ids or ["latest"]).lower())
    create_markdown_artifact(key=key[:100], markdown="```\n" + res["text"] + "\n```",
                             description=f"scene3d report: {res['paths']['html']}")
    return res
