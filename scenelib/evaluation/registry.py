"""Method registry: a name → a function ``MethodInputs -> Prediction``.

Baselines register themselves in :mod:`scenelib.baselines`; other stages
(e.g. the layout stage's ``ours_layout`` and ``visible_labeler``) register
theirs with :func:`register_method` in their own module, which is listed in
:data:`PLUGIN_MODULES` (or imported by the caller) — the evaluation loop
needs no edit.

A method states what it may read (``needs``): the loop hands it the GT scene
only if it needs ``"gt_scene"`` (``gt_render``), the frame's GT instance /
label maps only with ``"gt_segments"`` (``bbox``, annotated mode), trained
models only with ``"models"``. Every other method sees the observed frame
alone, so a baseline cannot read the answer it is scored against.
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from ..scene import Frame, SceneModel
from .prediction import Prediction

__all__ = ["MethodInputs", "MethodSpec", "register_method", "get_method", "list_methods",
           "predict", "PLUGIN_MODULES", "NEEDS"]

NEEDS = frozenset({"gt_scene", "gt_segments", "models"})
#: modules imported on first lookup, so that their methods register themselves
PLUGIN_MODULES = ["scenelib.baselines", "scenelib.layout.methods"]


class ModelLoader(Protocol):
    def __call__(self, name: str) -> tuple[dict[str, np.ndarray], dict]: ...


@dataclass
class MethodInputs:
    """What a method gets for one image.

    Attributes
    ----------
    frame : Frame, the observed RGB-D frame (GT instance / label maps removed
        unless the method needs ``"gt_segments"``)
    gt : SceneModel or None, only for methods that need ``"gt_scene"``
    models : callable ``name -> (arrays, meta)`` or None, the trained models
        (e.g. ``Workspace.load_model`` bound to a model id), only with ``"models"``
    seed : int, the run seed (derive ``np.random.default_rng`` from
        (seed, image id, method))
    options : dict, method options from the caller
    """

    frame: Frame
    gt: SceneModel | None = None
    models: ModelLoader | None = None
    seed: int = 0
    options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class MethodSpec:
    name: str
    fn: Callable[[MethodInputs], Prediction]
    needs: frozenset = frozenset()
    description: str = ""


_REGISTRY: dict[str, MethodSpec] = {}
_loaded = False


def register_method(name: str, *, needs: tuple[str, ...] | frozenset = (), description: str = "",
                    replace: bool = False):
    """Decorator registering ``fn(inputs: MethodInputs) -> Prediction`` as method ``name``."""
    needs = frozenset(needs)
    if needs - NEEDS:
        raise ValueError(f"method {name!r}: needs must be among {sorted(NEEDS)}, got {sorted(needs - NEEDS)}")

    def deco(fn):
        if name in _REGISTRY and not replace and _REGISTRY[name].fn is not fn:
            raise ValueError(f"method {name!r} is already registered")
        _REGISTRY[name] = MethodSpec(name, fn, needs, description or (fn.__doc__ or "").strip().split("\n")[0])
        return fn

    return deco


def _load_plugins() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for mod in PLUGIN_MODULES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as e:
            if e.name != mod:  # the module exists but one of its imports is missing
                raise


def list_methods() -> list[str]:
    _load_plugins()
    return sorted(_REGISTRY)


def get_method(name: str) -> MethodSpec:
    _load_plugins()
    if name not in _REGISTRY:
        raise ValueError(f"unknown method {name!r}; registered: {', '.join(sorted(_REGISTRY)) or 'none'}")
    return _REGISTRY[name]


def predict(name: str, frame: Frame, *, gt: SceneModel | None = None, models: ModelLoader | None = None,
            seed: int = 0, options: dict | None = None) -> Prediction:
    """Run method ``name`` on one frame, giving it only the inputs it declared."""
    spec = get_method(name)
    if "gt_segments" not in spec.needs:
        frame = dataclasses.replace(frame, instances=None, labels=None)
    if "gt_scene" in spec.needs and gt is None:
        raise ValueError(f"method {name!r} needs the GT scene of image {frame.image_id!r}, which is missing")
    if "gt_segments" in spec.needs and frame.instances is None:
        raise ValueError(f"method {name!r} needs the GT instance map of image {frame.image_id!r}, which is missing")
    if "models" in spec.needs and models is None:
        raise ValueError(f"method {name!r} needs trained models (pass a model id)")
    inputs = MethodInputs(frame=frame, gt=gt if "gt_scene" in spec.needs else None,
                          models=models if "models" in spec.needs else None,
                          seed=seed, options=dict(options or {}))
    pred = spec.fn(inputs)
    if not isinstance(pred, Prediction):
        raise TypeError(f"method {name!r} returned {type(pred).__name__}, expected Prediction")
    if pred.method != name:
        pred = dataclasses.replace(pred, method=name)
    return pred
