"""The generic per-(image, stage) task: key, marker, load-or-compute, failure record.

Outputs are content-addressed (``Workspace.output(stage, key)``): any run whose key
matches loads the stored output, whatever its run id; the flow records in the run's
manifest which outputs it used.

:func:`execute_stage` is the whole logic as a plain function (also what the
benchmarks' sequential loop and unit tests call); :data:`run_stage` is the
Prefect task wrapping it, with retries for transient faults. A deterministic
failure (a ``ValueError`` for bad input, degenerate data, a corrupt store entry…)
is *not* retried: it writes a ``failed`` marker and returns an outcome with the
message, and every downstream stage of that image returns ``skipped``.
"""

from __future__ import annotations

import dataclasses
import functools
import gc
import json
import os
import resource
import time
from dataclasses import dataclass, field
from typing import Any, Mapping

from prefect import task
from prefect.cache_policies import NO_CACHE

from scenelib.jsonsafe import to_jsonable

from .cache import stored_form, worker_cache
from .frame import compute_stage, model_fingerprint, stage_models
from .keys import code_version, data_key, stage_key
from .registry import Stage, order_stages

__all__ = ["DETERMINISTIC_ERRORS", "RunSpec", "StageOutcome", "execute_stage", "run_image", "run_stage",
           "settle_heap", "valid_outcomes"]

#: Exceptions that mean "this input cannot be processed" — recorded, never retried.
#: Anything else escaping a stage (OSError, a lost worker, a timeout) is transient.
DETERMINISTIC_ERRORS: tuple[type[BaseException], ...] = (
    ValueError, ArithmeticError, LookupError, TypeError, AssertionError, NotImplementedError)


@dataclass(frozen=True)
class RunSpec:
    """Everything a worker needs to run any stage of one run (small, picklable).

    Parameters
    ----------
    workspace : str
        Workspace folder or fsspec URL.
    dataset : str
    run_id : str
    stages : tuple of Stage
        The run's stages, in dependency order.
    configs : dict
        Stage name -> config dataclass instance.
    model_id : str or None
        Trained models for the stages that use them.
    seed : int
        Run seed; each (image, stage) gets ``stage_rng(seed, image, stage)``.
    force : frozenset of str
        Stages recomputed even when a valid marker exists.
    """

    workspace: str
    dataset: str
    run_id: str
    stages: tuple[Stage, ...]
    configs: Mapping[str, Any]
    model_id: str | None = None
    seed: int = 0
    force: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        object.__setattr__(self, "stages", tuple(order_stages(self.stages)))
        missing = [s.name for s in self.stages if s.name not in self.configs]
        if missing:
            raise ValueError(f"run {self.run_id!r}: no config for stage(s) {missing}")
        object.__setattr__(self, "force", frozenset(self.force))

    def stage(self, name: str) -> Stage:
        for s in self.stages:
            if s.name == name:
                return s
        raise ValueError(f"run {self.run_id!r} has no stage {name!r} ({[s.name for s in self.stages]})")


@dataclass
class StageOutcome:
    """What a stage task returns to the flow (keys and small summaries only).

    ``status`` is ``"ok"``, ``"failed"`` (this stage failed: ``message`` says
    why) or ``"skipped"`` (an upstream stage of the image failed). ``computed``
    is False when a valid stored output was loaded instead.
    """

    image_id: str
    stage: str
    status: str
    key: str = ""
    computed: bool = False
    seconds: float = 0.0
    message: str = ""
    summary_json: str = "{}"
    pid: int = 0
    peak_rss_mb: float = 0.0

    @property
    def summary(self) -> dict:
        """The stage's small summary (stored as JSON text, so Prefect does not walk it)."""
        return json.loads(self.summary_json)

    @summary.setter
    def summary(self, value: dict) -> None:
        self.summary_json = json.dumps(to_jsonable(value), default=str)

    def to_dict(self) -> dict:
        """The outcome without its summary (which can hold many metric rows)."""
        d = dataclasses.asdict(self)
        d.pop("summary_json")
        return d


# --------------------------------------------------------------------- per-process caches
@functools.lru_cache(maxsize=8)
def _workspace(url: str):
    from storage import Workspace

    return Workspace(url)


@functools.lru_cache(maxsize=32)
def _dataset(url: str, name: str):
    return _workspace(url).dataset(name)


def _models(spec: RunSpec, stage: Stage) -> Any:
    return stage_models(stage, _workspace(spec.workspace), spec.model_id, _model_fingerprint(spec, stage))


def _model_fingerprint(spec: RunSpec, stage: Stage) -> str | None:
    return model_fingerprint(stage, _workspace(spec.workspace), spec.model_id)


def _stored_summary(st) -> dict:
    """The ``_summary`` attr of a stored output, without reading its arrays."""
    attrs = st.attrs() if hasattr(st, "attrs") else (
        st.ws.store.group_attrs(st.path, what=st.what) or {}).get("data", {})
    return dict((attrs or {}).get("_summary") or {})


def _output_key(spec: RunSpec, stage: str, key: str) -> tuple:
    """Cache key of a stored stage output: its content address (shared by every run)."""
    return ("stage", spec.workspace, stage, key)


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def _message(stage: str, e: BaseException) -> str:
    text = str(e).strip().splitlines()[0] if str(e).strip() else ""
    return f"{stage}: {type(e).__name__}: {text}" if text else f"{stage}: {type(e).__name__}"


# --------------------------------------------------------------------- the logic
def execute_stage(spec: RunSpec, image_id: str, stage_name: str,
                  upstream: Mapping[str, StageOutcome] | None = None) -> StageOutcome:
    """Load or compute one (image, stage) output.

    Parameters
    ----------
    spec : RunSpec
    image_id : str
    stage_name : str
    upstream : dict stage name -> StageOutcome
        Outcomes of the stage's inputs for this image.

    Returns
    -------
    StageOutcome
        ``status="ok"`` with ``computed`` telling whether it was computed now;
        ``"failed"`` for a deterministic failure (a failed marker is written);
        ``"skipped"`` when an input did not succeed. Transient errors raise.
    """
    stage = spec.stage(stage_name)
    upstream = dict(upstream or {})
    out = StageOutcome(image_id=image_id, stage=stage_name, status="ok", pid=os.getpid())
    for name in stage.inputs:
        up = upstream.get(name)
        if up is None or up.status != "ok":
            out.status = "skipped"
            out.message = f"{stage_name}: skipped, input stage {name!r} " + (
                "missing" if up is None else f"{up.status}")
            out.peak_rss_mb = _peak_rss_mb()
            return out

    ws = _workspace(spec.workspace)
    cfg = spec.configs[stage_name]
    try:
        ds = _dataset(spec.workspace, spec.dataset)
        dkey = data_key(spec.dataset, image_id, ds.image_attrs(image_id), ds.image_version(image_id))
        key = stage_key(stage, cfg, {n: upstream[n].key for n in stage.inputs}, dkey,
                        _model_fingerprint(spec, stage))
    except DETERMINISTIC_ERRORS as e:
        out.status, out.message = "failed", _message(stage_name, e)
        out.peak_rss_mb = _peak_rss_mb()
        return out
    out.key = key
    st = ws.output(stage_name, key, image_id)

    if stage_name not in spec.force:
        marker = st.marker()
        if marker and marker.get("status") == "ok" and marker.get("key") == key:
            out.seconds = float(marker.get("seconds") or 0.0)
            out.summary = _stored_summary(st)
            out.peak_rss_mb = _peak_rss_mb()
            return out

    t0 = time.perf_counter()
    cache = worker_cache()
    try:
        frame = cache.get(("frame", spec.workspace, spec.dataset, image_id, dkey),
                          lambda: ds.read_frame(image_id))
        inputs: dict[str, Any] = {}
        for name in stage.inputs:
            arrays, attrs = cache.get(_output_key(spec, name, upstream[name].key),
                                      ws.output(name, upstream[name].key, image_id).read)
            inputs[name] = spec.stage(name).result_cls.from_store(arrays, attrs)
        if stage.needs_gt:
            inputs["gt"] = cache.get(("gt", spec.workspace, spec.dataset, image_id, dkey),
                                     lambda: ds.read_gt(image_id))
        models = _models(spec, stage)
        result = compute_stage(stage, frame, inputs, models, cfg, spec.seed, image_id)
        arrays, attrs = result.to_store()
        summary = dict(stage.summarize(result)) if stage.summarize else {}
    except DETERMINISTIC_ERRORS as e:
        out.status, out.message = "failed", _message(stage_name, e)
        out.seconds = time.perf_counter() - t0
        st.write_failure(key, out.message)
        out.peak_rss_mb = _peak_rss_mb()
        return out
    seconds = time.perf_counter() - t0
    attrs = dict(attrs)
    attrs["_summary"] = summary
    attrs["_code_version"] = code_version(stage)
    st.write(arrays, attrs, key=key, seconds=seconds, overwrite=stage_name in spec.force)
    cache.put(_output_key(spec, stage_name, key), stored_form(arrays, attrs))
    out.computed, out.seconds, out.summary = True, seconds, summary
    out.peak_rss_mb = _peak_rss_mb()
    return out


_HEAP_SETTLED = False


def settle_heap() -> bool:
    """Once per Dask worker process, after its first image: collect, then hide every object
    alive from the cyclic garbage collector (``gc.freeze``). Returns ``True`` the time it
    does so; outside a Dask worker (a flow run in threads, a test) it does nothing. (With one
    Dask task per stage, "after its first image" is after the first last stage it ran.)

    What is alive then stays alive for the process's life: imported modules, trained models,
    Prefect's and Dask's state. A worker holds ~280 000 such objects, and every full
    collection walked all of them (~130 ms each, one per two images: ~0.3 % of stage time
    here, more than in a plain process with fewer imports; README, Speed). Frozen objects are
    still freed by reference counting; only cycles among them would never be collected, and
    the collection just before the freeze leaves none behind.
    """
    global _HEAP_SETTLED
    if _HEAP_SETTLED:
        return False
    from distributed import get_worker

    try:
        get_worker()
    except ValueError:
        return False
    _HEAP_SETTLED = True
    gc.collect()
    gc.freeze()
    return True


@task(name="stage", task_run_name="{stage_name}/{image_id}", retries=2, retry_delay_seconds=1,
      cache_policy=NO_CACHE, log_prints=False)
def run_stage(spec: RunSpec, image_id: str, stage_name: str,
              upstream: Mapping[str, StageOutcome] | None = None) -> StageOutcome:
    """Prefect task: :func:`execute_stage` for one (image, stage).

    Transient faults (anything but :data:`DETERMINISTIC_ERRORS`) are retried
    twice; deterministic failures come back as a ``failed`` outcome.
    """
    out = execute_stage(spec, image_id, stage_name, upstream)
    if stage_name == spec.stages[-1].name:
        settle_heap()
    return out


@task(name="image", task_run_name="image/{image_id}", retries=2, retry_delay_seconds=1,
      cache_policy=NO_CACHE, log_prints=False)
def run_image(spec: RunSpec, image_id: str,
              done: Mapping[str, StageOutcome] | None = None) -> list[StageOutcome]:
    """Prefect task: every stage of one image, in order, each as its own (nested) stage task.

    The unit the flow hands to Dask. Each stage still is one Prefect task run
    (:data:`run_stage`: its own state, retries and marker), but they run in
    this task's process and thread, so an image pays the cost of shipping a
    task to a worker once instead of once per stage (≈0.13 s per Dask-submitted
    Prefect task here, against ≈0.02 s per nested one — README, Speed), and the
    worker cache (:mod:`tasks.cache`) serves every input from memory.

    Parameters
    ----------
    done : dict stage -> StageOutcome, optional
        Stages already known valid (:func:`valid_outcomes`); not run again.

    Returns
    -------
    list of StageOutcome, one per stage of the run, in stage order. A
    deterministic failure comes back as a ``failed`` outcome and its downstream
    stages as ``skipped``; a transient fault that outlives the stage's retries
    raises, and this task is retried (its finished stages are then loaded from
    their markers).
    """
    outs: dict[str, StageOutcome] = dict(done or {})
    for s in spec.stages:
        if s.name not in outs:
            outs[s.name] = run_stage(spec, image_id, s.name, {n: outs[n] for n in s.inputs})
    settle_heap()
    return [outs[s.name] for s in spec.stages]


def valid_outcomes(spec: RunSpec, image_ids: list[str]) -> dict[tuple[str, str], StageOutcome]:
    """The (image, stage) pairs whose stored output is already valid, without running a task.

    Keys depend only on configs, code, data and models — not on results — so
    the flow can check every marker up front (a small JSON read each) and
    submit tasks only for the rest. A pair counts only if all its inputs are
    valid too, and never for a forced stage. The tasks still check their own
    markers: this is a shortcut, not the source of truth.

    Returns
    -------
    dict (image_id, stage) -> StageOutcome with ``computed=False``
    """
    ws = _workspace(spec.workspace)
    out: dict[tuple[str, str], StageOutcome] = {}
    try:
        ds = _dataset(spec.workspace, spec.dataset)
        fingerprints = {s.name: _model_fingerprint(spec, s) for s in spec.stages}
    except DETERMINISTIC_ERRORS:
        return out
    for image_id in image_ids:
        try:
            dkey = data_key(spec.dataset, image_id, ds.image_attrs(image_id), ds.image_version(image_id))
        except DETERMINISTIC_ERRORS:
            continue
        keys: dict[str, str] = {}
        for s in spec.stages:
            if s.name in spec.force or any(i not in keys for i in s.inputs):
                continue
            key = stage_key(s, spec.configs[s.name], {i: keys[i] for i in s.inputs}, dkey, fingerprints[s.name])
            st = ws.output(s.name, key)
            m = st.marker()
            if m and m.get("status") == "ok" and m.get("key") == key:
                keys[s.name] = key
                o = StageOutcome(image_id=image_id, stage=s.name, status="ok", key=key, computed=False,
                                 seconds=float(m.get("seconds") or 0.0))
                o.summary = _stored_summary(st)
                out[(image_id, s.name)] = o
    return out
