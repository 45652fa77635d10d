"""Region-retrieval category accuracy and top-k confusion (paper §4.2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import Counts, DatasetEvaluator, Ratio

__all__ = ["rank_database", "retrieval_counts", "topk_confusion", "RetrievalResult", "RetrievalEvaluator"]


def _check_feats(name: str, f: np.ndarray) -> np.ndarray:
    f = np.asarray(f, np.float64)
    if f.ndim != 2:
        raise ValueError(f"{name} must be (N, D) features, got shape {f.shape}")
    if not np.isfinite(f).all():
        raise ValueError(f"{name} has NaN or inf values")
    return f


def rank_database(query_feats: np.ndarray, db_feats: np.ndarray, k: int, *,
                  projection: np.ndarray | None = None) -> np.ndarray:
    """Indices of the ``k`` nearest database items per query (Euclidean).

    Parameters
    ----------
    query_feats : (Q, D) float, region features of the test regions
    db_feats : (N, D) float, features of the labelled (training) regions
    k : int, clipped to N
    projection : (D, d) float, optional
        A learned linear metric (e.g. the CCA projection): distances are
        measured between ``feats @ projection``. None = raw features.

    Returns
    -------
    ranks : (Q, min(k, N)) int64, nearest first; ties broken by database order.
    """
    q = _check_feats("query_feats", query_feats)
    db = _check_feats("db_feats", db_feats)
    if q.shape[1] != db.shape[1]:
        raise ValueError(f"query_feats ({q.shape[1]}-D) and db_feats ({db.shape[1]}-D) differ in dimension")
    if projection is not None:
        P = np.asarray(projection, np.float64)
        if P.ndim != 2 or P.shape[0] != q.shape[1]:
            raise ValueError(f"projection must be ({q.shape[1]}, d), got {P.shape}")
        q, db = q @ P, db @ P
    k = int(min(max(k, 1), len(db)))
    if len(q) == 0 or len(db) == 0:
        return np.empty((len(q), 0 if len(db) == 0 else k), np.int64)
    d2 = (q * q).sum(1)[:, None] - 2 * q @ db.T + (db * db).sum(1)[None, :]
    return np.argsort(d2, axis=1, kind="stable")[:, :k].astype(np.int64)


@dataclass
class RetrievalResult:
    """Per-query retrieval outcome: truth, top-ranked label, hit within top-k."""

    true: np.ndarray        # (Q,) labels
    top1: np.ndarray        # (Q,) label of the nearest database item
    hit1: np.ndarray        # (Q,) bool
    hitk: np.ndarray        # (Q,) bool, a correct label among the first k
    k: int


def _retrieve(query_feats, query_labels, db_feats, db_labels, k, projection) -> RetrievalResult:
    ql = np.asarray(query_labels)
    dl = np.asarray(db_labels)
    if len(ql) != len(np.asarray(query_feats)):
        raise ValueError(f"query_labels ({len(ql)}) and query_feats ({len(query_feats)}) differ in length")
    if len(dl) != len(np.asarray(db_feats)):
        raise ValueError(f"db_labels ({len(dl)}) and db_feats ({len(db_feats)}) differ in length")
    ranks = rank_database(query_feats, db_feats, k, projection=projection)
    if ranks.shape[1] == 0:
        z = np.zeros(len(ql), bool)
        return RetrievalResult(ql, np.full(len(ql), None, object), z, z, k)
    lab = dl[ranks]
    hits = lab == ql[:, None]
    return RetrievalResult(ql, lab[:, 0], hits[:, 0], hits.any(1), k)


def retrieval_counts(query_feats: np.ndarray, query_labels: np.ndarray, db_feats: np.ndarray,
                     db_labels: np.ndarray, *, k: int = 10, projection: np.ndarray | None = None) -> Counts:
    """Top-1 (1-NN) and top-k category accuracy of queries against a labelled database.

    Returns
    -------
    counts : {"top1_acc": Ratio(#1-NN correct, Q), f"top{k}_acc": Ratio(#correct in top k, Q)}

    References
    ----------
    Guo, Zou, Hoiem, §4.2 "Region Retrieval Evaluation", Fig. 5(a, b).
    """
    r = _retrieve(query_feats, query_labels, db_feats, db_labels, k, projection)
    n = len(r.true)
    return {"top1_acc": Ratio(np.count_nonzero(r.hit1), n), f"top{k}_acc": Ratio(np.count_nonzero(r.hitk), n)}


def topk_confusion(true: np.ndarray, top1: np.ndarray, hitk: np.ndarray,
                   categories: list | None = None) -> tuple[list, np.ndarray]:
    """The paper's top-k confusion matrix.

    A query counts as correct (on the diagonal) if a correct category is among
    its top k; otherwise it is confused with its top-ranked retrieval. Rows
    are normalised by the number of queries of the true category (a row sums
    to 1 when all predicted categories are listed).

    Parameters
    ----------
    true, top1 : (Q,) labels; hitk : (Q,) bool
    categories : list, optional, rows/columns to report (default: all seen)

    Returns
    -------
    categories : list
    matrix : (C, C) float64, row = true category, column = predicted; NaN rows
        for categories without queries.
    """
    true = np.asarray(true, object)
    pred = np.where(np.asarray(hitk, bool), true, np.asarray(top1, object))
    cats = list(categories) if categories is not None else sorted(set(true.tolist()) | set(pred.tolist()), key=str)
    pos = {c: i for i, c in enumerate(cats)}
    m = np.zeros((len(cats), len(cats)))
    n = np.zeros(len(cats))
    for t, p in zip(true.tolist(), pred.tolist()):
        if t in pos:
            n[pos[t]] += 1
            if p in pos:
                m[pos[t], pos[p]] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        return cats, m / n[:, None]


class RetrievalEvaluator(DatasetEvaluator):
    """Pooled top-1 / top-k accuracy over all query regions, plus the confusion data."""

    family = "retrieval"

    def __init__(self, k: int = 10) -> None:
        self.k = k
        super().__init__()

    def reset(self) -> None:
        super().reset()
        self._results: list[RetrievalResult] = []

    def counts(self, query_feats, query_labels, db_feats, db_labels, *, projection=None) -> Counts:
        r = _retrieve(query_feats, query_labels, db_feats, db_labels, self.k, projection)
        self._results.append(r)
        n = len(r.true)
        return {"top1_acc": Ratio(np.count_nonzero(r.hit1), n),
                f"top{self.k}_acc": Ratio(np.count_nonzero(r.hitk), n)}

    def confusion(self, *, top: int = 1, categories: list | None = None) -> tuple[list, np.ndarray]:
        """Top-1 (``top=1``) or top-k (``top=self.k``) confusion over all processed queries."""
        if top not in (1, self.k):
            raise ValueError(f"top must be 1 or {self.k}, got {top}")
        if not self._results:
            return list(categories or []), np.zeros((len(categories or []),) * 2)
        true = np.concatenate([r.true for r in self._results])
        top1 = np.concatenate([r.top1 for r in self._results])
        hit = np.concatenate([r.hit1 if top == 1 else r.hitk for r in self._results])
        return topk_confusion(true, top1, hit, categories)
