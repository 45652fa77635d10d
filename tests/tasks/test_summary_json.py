"""JSON texts the tasks write through scenelib.jsonsafe: stage summaries and the stored form of attrs."""

from __future__ import annotations

import numpy as np

from tasks.cache import stored_form
from tasks.run import StageOutcome


def test_stage_summary_text_unchanged():
    o = StageOutcome.__new__(StageOutcome)
    o.summary = {"rows": [{"v": np.float64(0.25), "n": np.int64(3), "m": float("nan")}], "a": np.arange(3),
                 "t": (1, "x")}
    assert o.summary_json == '{"rows": [{"v": 0.25, "n": 3, "m": NaN}], "a": [0, 1, 2], "t": [1, "x"]}'


def test_stored_form_of_attrs():
    _, attrs = stored_form({}, {"t": (1, 2), "f": np.float32(0.25), "k": {4: np.bool_(False)}, "nan": float("nan")})
    assert attrs["t"] == [1, 2] and attrs["f"] == 0.25 and attrs["k"] == {"4": False} and np.isnan(attrs["nan"])
