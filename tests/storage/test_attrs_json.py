"""Stage-output and image attributes go through scenelib.jsonsafe on the way into the store."""

from __future__ import annotations

import datetime

import numpy as np


def test_stage_attrs_with_numpy_tuples_and_dates_read_back_as_json(ws):
    st = ws.stage("r1", "0001", "layout")
    t = datetime.datetime(2026, 12, 17, 18, 0, tzinfo=datetime.timezone.utc)
    st.write({}, {"n": np.int64(2), "xy": (np.float32(0.5), 1), "m": np.eye(2, dtype=np.int8), 7: "seven",
                  "nan": float("nan"), "when": t}, key="k", seconds=0.1)
    _, attrs = st.read()
    assert {k: v for k, v in attrs.items() if k != "nan"} == {
        "n": 2, "xy": [0.5, 1], "m": [[1, 0], [0, 1]], "7": "seven", "when": "2026-12-17T18:00:00+00:00"}
    assert np.isnan(attrs["nan"])          # the store keeps NaN (its JSON writes NaN)
