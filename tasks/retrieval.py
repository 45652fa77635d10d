"""Task adapters of 3D region retrieval (paper §3.3) and of its evaluation (paper §4.2, Fig. 6).

``retrieval``: features of every region and its k = 10 nearest exemplars under
the CCA metric. ``retrieval_eval`` (outside the per-image chain, needs GT):
1-NN / top-10 category accuracy of the image's GT object regions against the
training library, for raw and CCA metrics on each feature set — its rows are
the ``retrieval`` metric family.
"""

from __future__ import annotations

from scenelib.objects_pipeline import (RetrievalEval, RetrievalEvalConfig, Retrievals, RetrievalStageConfig,
                                       retrieval_eval_stage, retrieval_stage)

from .object_models import load_object_models, object_models_fingerprint
from .registry import Stage, register

__all__ = ["STAGE", "EVAL_STAGE", "retrieval_confusion", "retrieval_outcomes"]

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
    summarize=summarize))

EVAL_STAGE = register(Stage(
    name="retrieval_eval", config_cls=RetrievalEvalConfig, inputs=("preprocess",), compute=compute_eval,
    result_cls=RetrievalEval, load_models=load_object_models, model_fingerprint=object_models_fingerprint,
    needs_gt=True, summarize=summarize_eval))


def retrieval_outcomes(ws, run_id: str, method: str = "cca:3d+sift", *, image_ids=None) -> dict:
    """Per-query retrieval outcomes of a run's ``retrieval_eval`` outputs.

    Parameters
    ----------
    ws : storage.Workspace
    run_id : str
    method : str, one of the evaluated methods
    image_ids : list of str, optional; default every image of the run with a
        ``retrieval`` metric row of ``method``

    Returns
    -------
    dict with lists ``true``, ``top1`` (categories), ``hit1``, ``hitk`` (bools),
    ``k`` and ``images`` (ids read).
    """
    if image_ids is None:
        tab = ws.read_metrics([run_id])
        rows = [r for r in tab.to_pylist() if r["family"] == "retrieval" and r["method"] == method]
        image_ids = sorted({r["image_id"] for r in rows})
    out = {"true": [], "top1": [], "hit1": [], "hitk": [], "k": 10, "images": []}
    for i in image_ids:
        st = ws.stage(run_id, i, "retrieval_eval")
        m = st.marker()
        if not m or m.get("status") != "ok":
            continue
        ev = RetrievalEval.from_store(*st.read())
        if method not in ev.methods:
            raise ValueError(f"method {method!r} was not evaluated in run {run_id!r} ({', '.join(ev.methods)})")
        j = ev.methods.index(method)
        out["true"] += ev.true
        out["top1"] += ev.top1[j]
        out["hit1"] += [bool(x) for x in ev.hit1[j]]
        out["hitk"] += [bool(x) for x in ev.hitk[j]]
        out["images"].append(i)
        out["k"] = ev.k
    return out


def retrieval_confusion(ws, run_ids, method: str = "cca:3d+sift", *, image_ids=None, categories=None,
                        top_categories: int | None = None) -> dict:
    """The paper's top-1 and top-k confusion matrices (Fig. 6c) over runs' ``retrieval_eval`` outputs.

    Parameters
    ----------
    ws : storage.Workspace
    run_ids : str or list of str, runs whose queries are pooled
    method : str
    image_ids : list of str, optional (with a single run): images to read
    categories : list of str, optional, rows / columns
    top_categories : int, optional: else the most frequent query categories
        (the paper shows such a subset, so rows need not sum to 1)

    Returns
    -------
    dict with ``categories``, ``top1`` and ``topk`` ((C, C) nested lists, row =
    true category, NaN rows without queries), ``k``, ``queries``, ``images``.
    """
    from collections import Counter

    import numpy as np

    from scenelib.evaluation.retrieval import topk_confusion

    runs = [run_ids] if isinstance(run_ids, str) else list(run_ids)
    true, top1, hit1, hitk, k, n_img = [], [], [], [], 10, 0
    for run in runs:
        o = retrieval_outcomes(ws, run, method, image_ids=image_ids)
        true += o["true"]
        top1 += o["top1"]
        hit1 += o["hit1"]
        hitk += o["hitk"]
        k = o["k"]
        n_img += len(o["images"])
    if categories is None and top_categories is not None:
        categories = [c for c, _ in sorted(Counter(true).items(), key=lambda x: (-x[1], x[0]))[:top_categories]]
    t, p = np.asarray(true, object), np.asarray(top1, object)
    cats, c1 = topk_confusion(t, p, np.asarray(hit1, bool), categories)
    _, ck = topk_confusion(t, p, np.asarray(hitk, bool), cats)
    return {"method": method, "categories": list(cats), "top1": c1.tolist(), "topk": ck.tolist(), "k": k,
            "queries": len(true), "images": n_img}
