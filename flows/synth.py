"""The ``synth`` flow: SynthRooms scenes generated in parallel on Dask workers.

One task per scene (``service.synth.make_one``: generate, then store).
Resumable: a scene already stored complete with the same generator version,
seed, index, difficulty and size is not generated again (``service.synth._up_to_date``).
"""

from __future__ import annotations

from prefect import flow, get_run_logger, task
from prefect.cache_policies import NO_CACHE
from prefect.futures import as_completed

__all__ = ["synth_dataset", "synth_scene"]


@task(name="synth-scene", task_run_name="synth/{index}", retries=2, retry_delay_seconds=1,
      cache_policy=NO_CACHE)
def synth_scene(url: str, dataset: str, seed: int, index: int, cfg_kw: dict) -> dict:
    """Generate and store scene ``index``; a small summary back (split, seconds, statistics)."""
    from service.synth import make_one

    return make_one(url, dataset, seed, index, cfg_kw)


@flow(name="synth-scenes", validate_parameters=False)
def _synth_scenes(url: str, dataset: str, seed: int, indices: list[int], cfg_kw: dict) -> list[dict]:
    futs = [synth_scene.submit(url, dataset, seed, i, cfg_kw) for i in indices]
    out = []
    for f in as_completed(futs):
        out.append(f.result())
    return sorted(out, key=lambda r: r["index"])


@flow(name="synth")
def synth_dataset(scenes: int, seed: int = 0, dataset: str = "synthrooms", size: str = "640x480",
                  difficulty: str = "nyu", start: int = 0, workers: int | None = None,
                  scheduler: str | None = None, workspace: str | None = None, gravity: str = "none",
                  version: str | None = None) -> dict:
    """Generate SynthRooms scenes ``start .. start+scenes-1`` into ``dataset``.

    ``gravity`` ("none" | "noisy") and ``version`` (default: the current
    generator) are :class:`scenelib.synth.SynthConfig`'s.

    Returns
    -------
    dict
        ``generated`` and ``skipped`` (already stored) counts and per-split image counts.
    """
    from scenelib.synth import image_id_of
    from service.synth import _up_to_date, parse_size
    from service.workspace import workspace_url
    from storage import Workspace

    from .runtime import task_runner

    if scenes < 1:
        raise ValueError(f"--scenes must be at least 1, got {scenes}")
    w, h = parse_size(size)
    url = workspace_url(workspace)
    ds = Workspace(url).dataset(dataset, create=True)
    from scenelib.synth import GENERATOR_VERSION, SynthConfig

    version = version or GENERATOR_VERSION
    cfg_kw = {"width": w, "height": h, "difficulty": difficulty, "prefix": dataset, "version": version,
              "gravity": "legacy" if version == "synthrooms/3" else gravity}
    SynthConfig(**cfg_kw)  # one clear error for a bad version / gravity / difficulty
    todo = [i for i in range(start, start + scenes) if not _up_to_date(ds, image_id_of(i), seed, i, cfg_kw)]
    rows = []
    if todo:
        rows = _synth_scenes.with_options(task_runner=task_runner(workers=workers, scheduler=scheduler))(
            url, dataset, seed, todo, cfg_kw)
    get_run_logger().info("synth: %d generated, %d already stored", len(rows), scenes - len(todo))
    return {"generated": len(rows), "skipped": scenes - len(todo), "splits": ds.splits(), "rows": rows}
