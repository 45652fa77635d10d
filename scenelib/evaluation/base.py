"""Mergeable counts and the evaluator protocol (after detectron2 ``evaluation/``).

Every metric of the paper's §4 is a ratio ``num / den`` of counts that add up
over images: wrong pixels / counted pixels, |Δdepth| sums / pixels, true
positive voxels / predicted voxels, correct retrievals / queries. A per-image
task returns counts (:class:`Ratio`); the dataset figure is the reduction
Σnum / Σden — exactly what the metric rows' ``num`` and ``den`` columns carry.
Where the paper averages per-image values instead (RMRC
segmentation coverage), the evaluator says so with ``pooling = "mean"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Mapping

import numpy as np

__all__ = ["Ratio", "Counts", "DatasetEvaluator", "pool", "ratio_rows", "EvalConstants", "CONSTANTS"]


@dataclass(frozen=True)
class EvalConstants:
    """Tolerances used by the metrics, in one place (no inline epsilons)."""

    #: a predicted depth map value below this is "missing" (metres)
    min_depth: float = 1e-6
    #: voxel centres whose camera z is below this are behind / at the camera (metres)
    min_voxel_depth: float = 1e-3


CONSTANTS = EvalConstants()


@dataclass(frozen=True)
class Ratio:
    """A mergeable ratio ``num / den``; ``value`` is NaN when ``den == 0``.

    ``Ratio(a, b) + Ratio(c, d) == Ratio(a + c, b + d)``: the pooled figure.
    """

    num: float = 0.0
    den: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "num", float(self.num))
        object.__setattr__(self, "den", float(self.den))

    @property
    def value(self) -> float:
        return self.num / self.den if self.den > 0 else math.nan

    def __add__(self, other: "Ratio") -> "Ratio":
        return Ratio(self.num + other.num, self.den + other.den)


#: one image's (or a merged dataset's) counts of one family: metric -> Ratio
Counts = dict[str, Ratio]


def merge(a: Mapping[str, Ratio], b: Mapping[str, Ratio]) -> Counts:
    """Add two families' counts metric by metric (union of metric names)."""
    out = dict(a)
    for k, r in b.items():
        out[k] = out[k] + r if k in out else r
    return out


class DatasetEvaluator:
    """Accumulates one metric family over images: ``reset / process / evaluate``.

    Subclasses implement :meth:`counts` (one image → ``{metric: Ratio}``).
    ``pooling`` is ``"sum"`` (dataset figure Σnum/Σden, the paper's pooling of
    pixels and voxels) or ``"mean"`` (mean of per-image values, NaN images
    skipped — the RMRC segmentation protocol).
    """

    family: str = ""
    pooling: str = "sum"

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._total: Counts = {}
        self._per_image: list[tuple[str, Counts]] = []

    def counts(self, *args, **kwargs) -> Counts:  # pragma: no cover - abstract
        raise NotImplementedError

    def process(self, *args, image_id: str = "", **kwargs) -> Counts:
        """Score one image, accumulate, and return its counts."""
        c = self.counts(*args, **kwargs)
        self.add(c, image_id=image_id)
        return c

    def add(self, counts: Mapping[str, Ratio], *, image_id: str = "") -> None:
        """Accumulate counts computed elsewhere (e.g. by a worker)."""
        self._total = merge(self._total, counts)
        self._per_image.append((image_id, dict(counts)))

    def merge_from(self, other: "DatasetEvaluator") -> None:
        """Merge another evaluator's accumulated counts into this one."""
        for image_id, c in other._per_image:
            self.add(c, image_id=image_id)

    @property
    def per_image(self) -> list[tuple[str, Counts]]:
        return list(self._per_image)

    def evaluate(self) -> dict[str, float]:
        """Dataset figures ``{metric: value}``."""
        if self.pooling == "mean":
            names = sorted({k for _, c in self._per_image for k in c})
            out = {}
            for k in names:
                vals = [c[k].value for _, c in self._per_image if k in c and not math.isnan(c[k].value)]
                out[k] = float(np.mean(vals)) if vals else math.nan
            return out
        return {k: r.value for k, r in sorted(self._total.items())}


def pool(ratios: Iterable[Ratio]) -> Ratio:
    """Σnum / Σden of several ratios."""
    out = Ratio()
    for r in ratios:
        out = out + r
    return out


def ratio_rows(counts: Mapping[str, Ratio], *, method: str, family: str,
               image_id: str = "") -> list[dict]:
    """Flat metric rows ``{image_id, method, family, metric, value, num, den}``."""
    return [{"image_id": image_id, "method": method, "family": family, "metric": m,
             "value": r.value, "num": r.num, "den": r.den} for m, r in counts.items()]
