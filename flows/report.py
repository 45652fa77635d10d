"""The ``report`` flow: the dashboard of a run (:func:`service.report.build_report`), published on
the flow run as a Markdown artifact (the headline table) and a link artifact (the HTML file)."""

from __future__ import annotations

from prefect import flow, task
from prefect.artifacts import create_link_artifact, create_markdown_artifact
from prefect.cache_policies import NO_CACHE

__all__ = ["report_flow", "artifact_key", "file_link"]


@task(name="build-report", cache_policy=NO_CACHE)
def build_report_task(url: str, run_ids: list[str], out: str | None, dataset: str | None) -> dict:
    from service.report import build_report
    from storage import Workspace

    res = build_report(Workspace(url), run_ids, out, dataset=dataset)
    return {k: res[k] for k in ("paths", "text", "markdown", "run_id", "compared", "image_pages", "seconds")}


def artifact_key(run_id: str) -> str:
    """A Prefect artifact key for a run's report (lowercase letters, digits and dashes)."""
    return ("report-" + "".join(c if c.isalnum() else "-" for c in run_id.lower()))[:100]


def file_link(path: str) -> str:
    """A link to a report: URLs stay, local paths become ``file://`` URLs."""
    from pathlib import Path

    return path if "://" in path else Path(path).resolve().as_uri()


@flow(name="report")
def report_flow(run_ids: list[str] | None = None, out: str | None = None, workspace: str | None = None,
                dataset: str | None = None) -> dict:
    """Write the dashboard of a run (default: the latest, compared with the one before) and
    publish its headline table and a link to it as artifacts of this flow run."""
    from service.workspace import workspace_url

    res = build_report_task(workspace_url(workspace), list(run_ids or []), out, dataset)
    key = artifact_key(res["run_id"])
    create_markdown_artifact(key=key, markdown=res["markdown"],
                             description=f"scene3d headline figures of run {res['run_id']}")
    create_link_artifact(key=key + "-html", link=file_link(res["paths"]["html"]),
                         link_text=f"dashboard of run {res['run_id']}",
                         description="the HTML report (tables, comparison, trends, per-image pages)")
    return res
