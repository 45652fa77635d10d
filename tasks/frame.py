"""One frame through the stage registry, in memory: the single way to run the pipeline.

Every way of running the pipeline on an image goes through the registered
stages' own ``compute`` bodies with configs resolved by :func:`plan`:

- the service (``tasks.run.execute_stage``, one stage at a time, outputs
  stored under their keys);
- :func:`run_frame` here, all stages of one frame one after another with the
  results kept in memory — what ``scene3d parse``, ``scene3d evaluate --plain``
  and the benchmarks' sequential loops call.

:func:`run_frame` passes each result to the next stage the way the service
does: through its stored form (``to_store`` → the store's JSON conversion →
``from_store``), so an in-memory run and a stored run compute on identical
inputs and give identical outputs.

Trained models are loaded through :func:`stage_models`, the one per-process
model cache (keyed by workspace, model id, stage and the models'
fingerprint, so a retrained model under the same id is loaded again).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

from .cache import stored_form
from .keys import stage_rng
from .registry import EVALUATIONS, METHOD_STAGES, SCORING, Stage, default_stages, get_stage, order_stages

__all__ = ["FrameRun", "MODEL_STAGES", "PROPOSALS", "MethodPlan", "plan", "plan_methods", "run_frame", "stage_models",
           "stage_closure"]

#: The stages that produce the scene model (scoring needs ground truth).
MODEL_STAGES = ("preprocess", "layout", "regions", "retrieval", "fitting", "composition")
#: Object proposal modes (the ``proposals`` field of the stage configs that have one).
PROPOSALS = ("auto", "annotated")


def stage_closure(names: Iterable[str] | None = None) -> list[Stage]:
    """The stages ``names`` (default: every default stage) and their inputs, transitively,
    in dependency order. ``ValueError`` naming an unknown stage."""
    names = list(names) if names is not None else default_stages()
    chosen: dict[str, Stage] = {}
    todo = list(names)
    while todo:
        n = todo.pop()
        if n not in chosen:
            chosen[n] = get_stage(n)
            todo.extend(chosen[n].inputs)
    return order_stages(chosen.values())


@dataclass(frozen=True)
class MethodPlan:
    """What a run of some methods executes (:func:`plan_methods`).

    ``stages``: stage names to run (the scoring stage, the evaluations asked for and
    every stage the methods read, without inputs added yet); ``scoring_inputs``: the
    inputs the scoring stage gets (those of its declared inputs the methods read);
    ``scoring``: scoring config fields (``baselines``, ``pipeline_methods``);
    ``pipeline`` / ``baselines`` / ``evaluations``: the methods by kind.
    """

    stages: tuple[str, ...]
    scoring_inputs: tuple[str, ...]
    scoring: dict
    pipeline: tuple[str, ...]
    baselines: tuple[str, ...]
    evaluations: tuple[str, ...]


def plan_methods(methods: Iterable[str], proposals: str = "auto") -> MethodPlan:
    """The stages a run of ``methods`` executes: the scoring stage with the transitive
    inputs of what the methods read (:data:`tasks.registry.METHOD_STAGES`; a registered
    method — a baseline — reads no stage output), plus the evaluations named
    (:data:`tasks.registry.EVALUATIONS`).

    ``ValueError`` naming an unknown method, or ``ours_auto`` / ``ours_annotated``
    asked for against ``proposals``.
    """
    from scenelib.evaluation import get_method

    names = [m.strip() for m in methods if m and m.strip()]
    if not names:
        raise ValueError("--methods must name at least one method")
    want = {"ours_auto": "auto", "ours_annotated": "annotated"}
    pipeline, baselines, evaluations = [], [], []
    for m in dict.fromkeys(names):
        if m in EVALUATIONS:
            evaluations.append(m)
        elif m in METHOD_STAGES:
            if m in want and want[m] != proposals:
                raise ValueError(f"method {m} is the pipeline with --proposals {want[m]}, "
                                 f"but --proposals is {proposals}")
            pipeline.append(m)
        else:
            try:
                get_method(m)
            except ValueError:
                known = sorted(set(METHOD_STAGES) | set(EVALUATIONS))
                raise ValueError(f"--methods: unknown method {m!r} (pipeline methods and evaluations: "
                                 f"{', '.join(known)}; registered methods: "
                                 f"{', '.join(_registered_methods())})") from None
            baselines.append(m)
    read = {s for m in pipeline for s in METHOD_STAGES[m]}
    scoring = get_stage(SCORING)
    closure = {s.name for s in stage_closure(read)} if read else set()
    inputs = tuple(i for i in scoring.inputs if i in closure)
    stages = (SCORING,) + tuple(sorted(read)) + tuple(EVALUATIONS[e] for e in evaluations)
    return MethodPlan(stages=stages, scoring_inputs=inputs,
                      scoring={"baselines": tuple(baselines), "pipeline_methods": tuple(pipeline)},
                      pipeline=tuple(pipeline), baselines=tuple(baselines), evaluations=tuple(evaluations))


def _registered_methods() -> list[str]:
    from scenelib.evaluation import list_methods

    return [m for m in list_methods() if m not in METHOD_STAGES]


def plan(names: Iterable[str] | None = None, overrides: Mapping[str, Mapping[str, Any]] | None = None,
         proposals: str = "auto", methods: Iterable[str] | None = None) -> tuple[list[Stage], dict[str, Any]]:
    """The stages to run and their configs: the stages' defaults with ``overrides`` applied.

    Parameters
    ----------
    names : iterable of str, optional
        Stages wanted (their inputs are added); default every default stage.
    overrides : dict, optional
        ``{stage: {field: value}}``; a stage not in the plan is an error.
    proposals : {"auto", "annotated"}
        Sets the ``proposals`` field of every stage config that has one
        (unless ``overrides`` sets it).
    methods : iterable of str, optional
        Plan from methods instead of stage names (:func:`plan_methods`): the scoring
        stage reads only what they read, its ``baselines`` and ``pipeline_methods`` are
        set from them (an override of those is an error), and only the stages they
        need run. Exclusive with ``names``.

    Returns
    -------
    (stages in dependency order, {stage name: config instance})
    """
    if proposals not in PROPOSALS:
        raise ValueError(f"--proposals must be 'auto' or 'annotated', got {proposals!r}")
    overrides = {k: dict(v or {}) for k, v in (overrides or {}).items()}
    if methods is not None:
        if names is not None:
            raise ValueError("give the stages or the methods of a run, not both")
        mp = plan_methods(methods, proposals)
        clash = sorted(set(overrides.get(SCORING, {})) & set(mp.scoring))
        if clash:
            raise ValueError(f"--set scoring.{clash[0]}: set by --methods; name the methods there instead")
        overrides.setdefault(SCORING, {}).update(mp.scoring)
        scoring = dataclasses.replace(get_stage(SCORING), inputs=mp.scoring_inputs)
        chosen = {s.name: s for s in stage_closure([n for n in mp.stages if n != SCORING])}
        chosen[SCORING] = scoring
        stages = order_stages(chosen.values())
    else:
        stages = stage_closure(names)
    unknown = sorted(set(overrides) - {s.name for s in stages})
    if unknown:
        raise ValueError(f"config given for stage(s) {unknown} not in this run ({', '.join(s.name for s in stages)})")
    configs = {}
    for s in stages:
        over = overrides.get(s.name, {})
        if "proposals" in {f.name for f in dataclasses.fields(s.config_cls)}:
            over.setdefault("proposals", proposals)
        configs[s.name] = s.make_config(over)
    return stages, configs


_MODELS: dict[tuple, Any] = {}


def stage_models(stage: Stage, workspace, model_id: str | None, fingerprint: str | None = None) -> Any:
    """The trained models ``stage`` computes with, loaded once per process.

    ``workspace`` is a :class:`storage.Workspace`; ``fingerprint`` (the stage's
    ``model_fingerprint``, computed if not given) is part of the cache key.
    ``None`` for a stage without models.
    """
    if stage.load_models is None:
        return None
    if fingerprint is None:
        fingerprint = model_fingerprint(stage, workspace, model_id)
    k = (workspace.url, model_id, stage.name, fingerprint)
    if k not in _MODELS:
        _MODELS[k] = stage.load_models(workspace, model_id)
    return _MODELS[k]


def model_fingerprint(stage: Stage, workspace, model_id: str | None) -> str | None:
    """The part of a stage output's key that names its models (``None``: no models)."""
    if stage.model_fingerprint is None:
        return None if stage.load_models is None else str(model_id)
    return f"{model_id}:{stage.model_fingerprint(workspace, model_id)}"


def compute_stage(stage: Stage, frame, inputs: Mapping[str, Any], models, cfg, seed: int,
                  image_id: str | None = None) -> Any:
    """A stage's body on one frame, with the run's random stream of (seed, image, stage)
    (``image_id`` defaults to the frame's own)."""
    image_id = frame.image_id if image_id is None else image_id
    return stage.compute(frame, dict(inputs), models, cfg, stage_rng(seed, image_id, stage.name))


def as_stored(stage: Stage, result: Any) -> Any:
    """``result`` as the service's next stage gets it: written, then read back."""
    return stage.result_cls.from_store(*stored_form(*result.to_store()))


@dataclass
class FrameRun:
    """Every stage's result of one frame (as a downstream stage receives it) and its seconds."""

    results: dict[str, Any] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def scene(self):
        """The composed scene model (``composition``), or the layout's if there is no composition."""
        if "composition" in self.results:
            return self.results["composition"].scene
        return self.results["layout"].to_scene()


def run_frame(frame, stages: Iterable[Stage], configs: Mapping[str, Any], *, workspace=None,
              model_id: str | None = None, seed: int = 0, gt=None,
              progress: Callable[[str, float], None] | None = None) -> FrameRun:
    """Run ``stages`` (dependency order, e.g. from :func:`plan`) on ``frame`` in memory.

    Parameters
    ----------
    frame : scenelib.scene.Frame
    stages, configs : from :func:`plan`
    workspace : storage.Workspace, optional
        Where the trained models are (needed when a stage has ``load_models``).
    model_id : str, optional
    seed : int, the run seed
    gt : SceneModel, optional, for stages that need ground truth (``None`` is
        passed to them if not given: scoring then fails with a clear message)
    progress : callable(stage name, seconds), optional, called after each stage

    Returns
    -------
    FrameRun. Seconds are the stage's compute time (models loaded before the clock starts).
    Exceptions propagate: the caller decides whether a frame's failure is fatal.
    """
    stages = order_stages(stages)
    run = FrameRun()
    for s in stages:
        if s.load_models is not None and workspace is None:
            raise ValueError(f"stage {s.name!r} needs trained models: give the workspace that holds them")
        models = stage_models(s, workspace, model_id) if s.load_models is not None else None
        inputs = {n: run.results[n] for n in s.inputs}
        if s.needs_gt:
            inputs["gt"] = gt
        t = time.perf_counter()
        result = compute_stage(s, frame, inputs, models, configs[s.name], seed)
        run.results[s.name] = as_stored(s, result)
        run.seconds[s.name] = time.perf_counter() - t
        if progress is not None:
            progress(s.name, run.seconds[s.name])
    return run
