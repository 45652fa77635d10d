"""The ``train`` flow: the pre-processing classifiers and plane SVMs on a train split.

Training pools every image's samples into one fit, so it is one task
(``service.train.train_workspace``); it runs on the flow's own process.
"""

from __future__ import annotations

from prefect import flow, task
from prefect.cache_policies import NO_CACHE

__all__ = ["train_flow"]


@task(name="train-models", cache_policy=NO_CACHE)
def train_task(url: str, dataset: str, model_id: str, limit: int | None) -> dict:
    from service.train import train_workspace
    from storage import Workspace

    return train_workspace(Workspace(url), dataset, model_id, limit=limit, echo=lambda *_: None)


@flow(name="train")
def train_flow(dataset: str = "synthrooms", model_id: str = "default", limit: int | None = None,
               workspace: str | None = None) -> dict:
    """Train and store model ``model_id`` from ``dataset``'s train split; returns the training report."""
    from service.workspace import workspace_url

    return train_task(workspace_url(workspace), dataset, model_id, limit)
