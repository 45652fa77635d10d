"""The synth flow (per-scene tasks, resumable) and the nightly flow (evaluate + report)."""

from __future__ import annotations

import os

from helpers import FAST

from flows.nightly import nightly
from flows.synth import synth_dataset
from storage import Workspace


def test_synth_flow_generates_then_skips(tmp_path):
    ws = Workspace(str(tmp_path / "ws"))
    res = synth_dataset(scenes=3, seed=1, dataset="sr", size="160x120", workers=2, workspace=ws.url)
    assert res["generated"] == 3 and res["skipped"] == 0
    ds = ws.dataset("sr")
    assert sorted(ds.image_ids()) == ["000000", "000001", "000002"]
    assert ds.read_frame("000001").depth.shape == (120, 160) and ds.read_gt("000001") is not None
    res = synth_dataset(scenes=4, seed=1, dataset="sr", size="160x120", workers=2, workspace=ws.url)
    assert res["generated"] == 1 and res["skipped"] == 3  # only the new scene
    res = synth_dataset(scenes=1, seed=2, dataset="sr", size="160x120", workers=2, workspace=ws.url)
    assert res["generated"] == 1  # another seed is another scene


def test_nightly_evaluates_then_reports(synth_ws):
    res = nightly(dataset="synthrooms", limit=1, workers=2, run_id="night1", configs=FAST, workspace=synth_ws.url)
    assert res["run"]["images_ok"] == 1
    html = res["report"]["html"]
    assert os.path.isfile(html) and "night1" in open(html).read()
    assert any(r["run_id"] == "night1" for r in synth_ws.read_runs().to_pylist())
