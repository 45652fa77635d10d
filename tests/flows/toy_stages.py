"""Two small test stages for the orchestration machinery (not pipeline stages).

``toy_pre``: depth statistics of the frame (fails on all-zero depth, like every
real first stage must). ``toy_post``: uses ``toy_pre``'s array. ``toy_score``:
metric rows from ``toy_post`` (like the scoring stage). ``sleep`` makes a stage
last long enough to kill a process in the middle of it.

Importable by Dask workers (the test puts this folder on their path).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from tasks.registry import Stage, register


@dataclass(frozen=True)
class PreConfig:
    scale: float = 1.0
    sleep: float = 0.0


@dataclass(frozen=True)
class PostConfig:
    offset: float = 0.0
    sleep: float = 0.0


@dataclass(frozen=True)
class ScoreConfig:
    sleep: float = 0.0


@dataclass
class Arrays:
    arrays: dict
    attrs: dict

    def to_store(self):
        return self.arrays, self.attrs

    @classmethod
    def from_store(cls, arrays, attrs):
        return cls(dict(arrays), dict(attrs))


def pre(frame, upstream, models, cfg, rng):
    frame.validate_depth()
    time.sleep(cfg.sleep)
    d = frame.depth.astype(np.float64) * cfg.scale
    noise = rng.normal(size=3)
    return Arrays({"scaled": d.astype(np.float32)}, {"mean": float(d.mean()), "noise": noise.tolist()})


def post(frame, upstream, models, cfg, rng):
    time.sleep(cfg.sleep)
    s = upstream["toy_pre"].arrays["scaled"] + np.float32(cfg.offset)
    return Arrays({"shifted": s}, {"max": float(s.max())})


def score(frame, upstream, models, cfg, rng):
    time.sleep(cfg.sleep)
    s = upstream["toy_post"].arrays["shifted"]
    valid = frame.depth > 0
    rows = [{"method": "toy", "family": "toy", "metric": "mean_shifted",
             "value": float(s[valid].mean()), "num": float(s[valid].sum()), "den": float(valid.sum())}]
    return Arrays({}, {"rows": rows})


def _rows(result):
    return {"rows": result.attrs["rows"]}


STAGES = [  # default=False: only runs that name them get them
    Stage("toy_pre", PreConfig, (), pre, Arrays, summarize=lambda r: {"mean": r.attrs["mean"]}, default=False),
    Stage("toy_post", PostConfig, ("toy_pre",), post, Arrays, default=False),
    Stage("toy_score", ScoreConfig, ("toy_post",), score, Arrays, summarize=_rows, default=False),
]
for _s in STAGES:
    register(_s, replace=True)
NAMES = [s.name for s in STAGES]
