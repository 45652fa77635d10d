"""Task adapters of 3D region retrieval (paper §3.3) and of its evaluation (paper §4.2, Fig. 6).

``retrieval``: features of every region and its k = 10 nearest exemplars under
the CCA metric. ``retrieval_eval`` (outside the DESIGN §4 chain, needs GT):
1-NN / top-10 category accuracy of the image's GT object regions against the
training library, for raw and CCA metrics on each feature set — its rows are
the ``retrieval`` metric family.
"""

from __future__ import annotations

from scenelib.objects_pipeline import (RetrievalEval, RetrievalEvalConfig, Retrievals, RetrievalStageConfig,
                                       retrieval_eval_stage, retrieval_stage)

from .object_models import load_object_models, object_models_fingerprint
from .registry import Stage, register

__all__ = ["STAGE", "EVAL_STAGE", "retrieval_confusion"]

_CODE = ("scenelib.retrieval", "scenelib.training_objects", "scenelib.objects_pipeline")


def compute(frame, upstream, models, cfg: RetrievalStageConfig, rng) -> Retrievals:
    return retrieval_stage(frame, upstream["preprocess"], upstream["regions"], models, cfg)


def summarize(r: Retrievals) -> dict:
    return {"regions": len(r)}


def compute_eval(frame, upstream, models, cfg: RetrievalEvalConfig, rng) -> RetrievalEval:
    return retrieval_eval_stage(frame, upstream["preprocess"], upstream.get("gt"), models, cfg)


def summarize_eval(r: RetrievalEval) -> dict:
    return {"rows": r.rows, "queries": len(r.true)}


STAGE = register(Stage(
    name="retrieval", config_cls=RetrievalStageConfig, inputs=("preprocess", "regions"), compute=compute,
    result_cls=Retrievals, load_models=load_object_models, model_fingerprint=object_models_fingerprint,
    code=_CODE, summarize=summarize))

EVAL_STAGE = register(Stage(
    name="retrieval_eval", config_cls=RetrievalEvalConfig, inputs=("preprocess",), compute=compute_eval,
    result_cls=RetrievalEval, load_models=load_object_models, model_fingerprint=object_models_fingerprint,
    needs_gt=True, code=_CODE + ("scenelib.evaluation.retrieval",), summarize=summarize_eval))


def retrieval_confusion(ws, run_id: str, method: str = "cca:3d+sift", *, image_ids=None, categories=None):
    """The paper's top-1 and top-k confusion matrices (Fig. 6c) of a run's ``retrieval_eval`` outputs.

    Parameters
    ----------
    ws : storage.Workspace
    run_id : str
    method : str, one of the evaluated methods
    image_ids : list of str, optional; default every image of the run with a
        complete ``retrieval_eval`` output (found from the run's metric rows)
    categories : list of str, optional, rows / columns (default: every category seen)

    Returns
    -------
    dict with ``categories``, ``top1`` and ``topk`` ((C, C) float lists, row =
    true category, NaN rows without queries), ``k``, ``queries``, ``images``.
    """
    import numpy as np

    from scenelib.evaluation.retrieval import topk_confusion

    if image_ids is None:
        tab = ws.read_metrics([run_id])
        rows = [r for r in tab.to_pylist() if r["family"] == "retrieval" and r["method"] == method]
        image_ids = sorted({r["image_id"] for r in rows})
    true, top1, hit1, hitk, used, k = [], [], [], [], [], 10
    for i in image_ids:
        st = ws.stage(run_id, i, "retrieval_eval")
        m = st.marker()
        if not m or m.get("status") != "ok":
            continue
        ev = RetrievalEval.from_store(*st.read())
        if method not in ev.methods:
            raise ValueError(f"method {method!r} was not evaluated in run {run_id!r} ({', '.join(ev.methods)})")
        j = ev.methods.index(method)
        true += ev.true
        top1 += ev.top1[j]
        hit1 += ev.hit1[j].tolist()
        hitk += ev.hitk[j].tolist()
        used.append(i)
        k = ev.k
    t, p = np.asarray(true, object), np.asarray(top1, object)
    cats, c1 = topk_confusion(t, p, np.asarray(hit1, bool), categories)
    _, ck = topk_confusion(t, p, np.asarray(hitk, bool), cats)
    return {"method": method, "categories": list(cats), "top1": c1.tolist(), "topk": ck.tolist(), "k": k,
            "queries": len(true), "images": len(used)}
