"""The stage registry: what each pipeline stage needs, computes and stores.

A :class:`Stage` names a scenelib entry point, its frozen config dataclass, the
upstream stages whose results it consumes and the result type (which knows how
to turn itself into arrays + JSON attrs and back). The orchestration (``tasks.run``, ``flows.evaluate``) is generic over
stages: it only reads this registry.

Each built-in stage registers itself when its module ``tasks/<stage>.py``
imports. A built-in stage module that fails to import is an error
(:class:`StageImportError`, naming the module), never a stage left out in
silence; :func:`missing_stages` lists pipeline stages that no module registers.
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

from scenelib.config import coerce_config, coerce_field

__all__ = [
    "EVALUATIONS",
    "METHOD_STAGES",
    "PIPELINE",
    "SCORING",
    "Stage",
    "StageImportError",
    "default_stages",
    "downstream",
    "get_stage",
    "load_builtin_stages",
    "missing_stages",
    "order_stages",
    "parse_overrides",
    "register",
    "registered",
]

#: The per-image pipeline, in order.
PIPELINE = ("preprocess", "layout", "regions", "retrieval", "fitting", "composition", "scoring")

#: The stage that scores every method of a run (its inputs are what the run's methods read).
SCORING = "scoring"

#: What each method of the pipeline is scored from: the stage outputs the scoring stage
#: reads for it (each with its own inputs, transitively). A method registered in
#: ``scenelib.evaluation`` (the baselines) reads the frame and its declared ground truth
#: only, no stage output; a new pipeline method is declared here.
METHOD_STAGES: dict[str, tuple[str, ...]] = {
    "ours_auto": ("composition",),       # the full model, automatic regions
    "ours_annotated": ("composition",),  # the full model, ground-truth regions
    "ours_layout": ("preprocess", "layout"),  # the layout stage alone
    "visible_labeler": ("preprocess",),  # pre-processing's structure classes per pixel
    "cc_segments": ("preprocess",),      # connected components of the structure-class map
}

#: Evaluations a run includes only when asked for (by name, beside the methods): the
#: stage computing each one's metric rows.
EVALUATIONS: dict[str, str] = {"retrieval_eval": "retrieval_eval", "proposals_eval": "proposals_eval"}

#: Module that registers each built-in stage (imported lazily).
_BUILTIN_MODULES = {name: f"tasks.{name}" for name in PIPELINE}

_REGISTRY: dict[str, "Stage"] = {}


class StageImportError(ImportError):
    """A built-in stage module could not be imported (its stage would be missing)."""


@dataclass(frozen=True)
class Stage:
    """One per-image pipeline stage.

    Parameters
    ----------
    name : str
        Stage name; also the folder of its outputs, ``outputs/{name}/{key}``.
    config_cls : type
        Frozen dataclass of the stage's tunables (defaults are the paper's).
    inputs : tuple of str
        Names of the upstream stages whose results ``compute`` receives.
    compute : callable
        ``compute(frame, upstream, models, cfg, rng) -> result``. ``upstream``
        maps each input stage name to its loaded result object (plus ``"gt"``,
        the ground-truth ``SceneModel`` or ``None``, if ``needs_gt``).
    result_cls : type
        Has ``to_store() -> (arrays, attrs)`` and ``from_store(arrays, attrs)``.
    load_models : callable, optional
        ``load_models(workspace, model_id) -> models`` for stages that use trained
        models; ``None`` gives ``models=None``. Called once per worker process
        and model id (cached).
    model_fingerprint : callable, optional
        ``model_fingerprint(workspace, model_id) -> str``: part of the key, so
        that retraining a model under the same id invalidates the outputs.
    needs_gt : bool
        Whether ``compute`` needs the ground-truth scene (``upstream["gt"]``).
    code : tuple of str
        Optional extra modules whose source is part of the stage's code version.
        Not needed for what the stage imports: the code version covers the source
        of every project module the stage's own modules import, transitively
        (:func:`tasks.keys.code_modules`); list here only modules it reaches
        otherwise (e.g. by a name computed at run time).
    version : str
        Manual code-version bump (e.g. for a change outside the project's source
        that alters results).
    summarize : callable, optional
        ``summarize(result) -> dict`` of a few JSON scalars, stored with the
        output and returned to the flow (never large arrays).
    default : bool
        Part of a run when no stage list is given (False for stages that must
        be asked for by name, e.g. test stages).
    """

    name: str
    config_cls: type
    inputs: tuple[str, ...]
    compute: Callable[..., Any]
    result_cls: type
    load_models: Callable[[Any, str | None], Any] | None = None
    model_fingerprint: Callable[[Any, str | None], str] | None = None
    needs_gt: bool = False
    code: tuple[str, ...] = ()
    version: str = "1"
    summarize: Callable[[Any], dict] | None = None
    default: bool = True

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name:
            raise ValueError(f"stage name must be a non-empty name without '/', got {self.name!r}")
        if not (dataclasses.is_dataclass(self.config_cls) and isinstance(self.config_cls, type)):
            raise ValueError(f"stage {self.name!r}: config_cls must be a dataclass type, got {self.config_cls!r}")
        for attr in ("to_store", "from_store"):
            if not hasattr(self.result_cls, attr):
                raise ValueError(f"stage {self.name!r}: result type {self.result_cls.__name__} has no {attr}()")
        object.__setattr__(self, "inputs", tuple(self.inputs))
        object.__setattr__(self, "code", tuple(self.code))

    def make_config(self, overrides: Mapping[str, Any] | None = None) -> Any:
        """The stage config with ``overrides`` (field -> value) applied, each value
        turned into its field's type (:func:`scenelib.config.coerce_field`: ``350`` for a
        float field is ``350.0``, a list is a tuple).

        Raises ``ValueError`` naming the stage and field for an unknown field or a
        value that does not fit the field's type.
        """
        overrides = dict(overrides or {})
        self.check_fields(overrides)
        return self.config_cls(**coerce_config(self.config_cls, overrides, where=self.name))

    def check_fields(self, names: Iterable[str], where: str | None = None) -> None:
        """``ValueError`` (prefixed by ``where``) unless every name is a field of the config."""
        fields = {f.name for f in dataclasses.fields(self.config_cls)}
        unknown = sorted(set(names) - fields)
        if unknown:
            raise ValueError(f"{where + ': ' if where else ''}stage {self.name!r}: unknown config field(s) "
                             f"{unknown} (fields of {self.config_cls.__name__}: {', '.join(sorted(fields))})")


def register(stage: Stage, *, replace: bool = False) -> Stage:
    """Add ``stage`` to the registry (``replace=True`` to redefine it)."""
    if stage.name in _REGISTRY and not replace and _REGISTRY[stage.name] is not stage:
        raise ValueError(f"stage {stage.name!r} is already registered")
    _REGISTRY[stage.name] = stage
    return stage


def load_builtin_stages() -> None:
    """Import the ``tasks.<stage>`` module of every pipeline stage.

    Raises
    ------
    StageImportError
        naming the module and the error, when one of them fails to import (a
        broken stage would otherwise vanish from every run).
    """
    for name, mod in _BUILTIN_MODULES.items():
        if name in _REGISTRY:
            continue
        try:
            importlib.import_module(mod)
        except Exception as e:  # ImportError, SyntaxError, an error at import time: all fatal
            raise StageImportError(f"stage module {mod} (stage {name!r}) failed to import: "
                                   f"{type(e).__name__}: {e}") from e


def registered() -> dict[str, Stage]:
    """All registered stages (built-in ones loaded first), by name."""
    load_builtin_stages()
    return dict(_REGISTRY)


def default_stages() -> list[str]:
    """Names of the stages a run has when no stage list is given."""
    return [n for n, s in registered().items() if s.default]


def get_stage(name: str) -> Stage:
    """The registered stage ``name``; ``ValueError`` listing the known ones."""
    stages = registered()
    if name not in stages:
        raise ValueError(f"unknown stage {name!r} (registered: {', '.join(stages) or 'none'}; "
                         f"not implemented: {', '.join(missing_stages()) or 'none'})")
    return stages[name]


def missing_stages() -> list[str]:
    """Pipeline stages that no module registers (yet)."""
    stages = registered()
    return [n for n in PIPELINE if n not in stages]


def order_stages(stages: Iterable[Stage]) -> list[Stage]:
    """``stages`` in dependency order (inputs first).

    Raises ``ValueError`` for a stage whose input is not among ``stages`` or a cycle.
    """
    todo = {s.name: s for s in stages}
    done: list[Stage] = []
    seen: set[str] = set()
    for s in todo.values():
        for i in s.inputs:
            if i not in todo:
                raise ValueError(f"stage {s.name!r} needs stage {i!r}, which is not in the pipeline "
                                 f"({', '.join(todo)})")
    while len(done) < len(todo):
        ready = [s for n, s in todo.items() if n not in seen and all(i in seen for i in s.inputs)]
        if not ready:
            raise ValueError(f"stage inputs form a cycle among {sorted(set(todo) - seen)}")
        # keep PIPELINE order among the ready ones, then registration order
        ready.sort(key=lambda s: PIPELINE.index(s.name) if s.name in PIPELINE else len(PIPELINE))
        for s in ready:
            done.append(s)
            seen.add(s.name)
    return done


def downstream(stages: Iterable[Stage], name: str) -> set[str]:
    """``name`` and every stage of ``stages`` that depends on it, transitively."""
    stages = list(stages)
    out = {name}
    changed = True
    while changed:
        changed = False
        for s in stages:
            if s.name not in out and any(i in out for i in s.inputs):
                out.add(s.name)
                changed = True
    return out


def parse_overrides(settings: Iterable[str] | None = None, config_file: str | None = None,
                    configs: Mapping[str, Mapping[str, Any]] | None = None) -> dict[str, dict]:
    """Stage config overrides of the command line, checked and typed: the one parser of
    ``--config FILE.json`` (``{stage: {field: value}}``), ``--set STAGE.FIELD=VALUE``
    (repeatable; later ones win) and an already-built ``configs`` mapping.

    Each value is turned into its field's type (:func:`scenelib.config.coerce_field`):
    ``--set layout.nms_dist=0.3``, ``fitting.scales=0.9,1.0,1.1`` or ``[0.9, 1.0]``,
    ``regions.use_merge_model=false``, ``scoring.baselines=sensor,bbox``.

    Raises
    ------
    ValueError
        one line naming the option, the stage / field and the value, for a malformed
        item, an unknown stage or field, or a value that does not fit the field's type —
        before any work is done.

    >>> parse_overrides(["layout.nms_dist=350"])
    {'layout': {'nms_dist': 350.0}}
    """
    import json

    out: dict[str, dict] = {}

    def _stage(name: str, where: str) -> Stage:
        stages = registered()
        if name not in stages:
            raise ValueError(f"{where}: unknown stage {name!r} (stages: {', '.join(stages)})")
        return stages[name]

    def _add(source: Mapping, what: str) -> None:
        if not isinstance(source, Mapping) or not all(isinstance(v, Mapping) for v in source.values()):
            raise ValueError(f"{what}: must be a JSON object {{stage: {{field: value}}}}")
        for name, fields in source.items():
            st = _stage(str(name), what)
            st.check_fields(fields, what)
            for k, v in fields.items():
                out.setdefault(st.name, {})[k] = coerce_field(st.config_cls, k, v, where=f"{what}: {name}.{k}")

    if configs:
        _add(configs, "configs")
    if config_file:
        import fsspec

        try:
            with fsspec.open(config_file, "r") as fh:
                data = json.load(fh)
        except FileNotFoundError:
            raise ValueError(f"--config {config_file}: file not found") from None
        except ValueError as e:
            raise ValueError(f"--config {config_file}: not valid JSON ({e})") from None
        _add(data, f"--config {config_file}")
    for item in settings or []:
        name, sep, value = item.partition("=")
        stage, dot, fld = name.strip().partition(".")
        if not sep or not dot or not stage or not fld:
            raise ValueError(f"--set {item!r}: expected STAGE.FIELD=VALUE, e.g. layout.nms_dist=0.2")
        st = _stage(stage, f"--set {item}")
        st.check_fields([fld], f"--set {item}")
        out.setdefault(stage, {})[fld] = coerce_field(st.config_cls, fld, value, text=True, where=f"--set {name}")
    return out
